//! The visibility step's CSV files: `estimates.csv` and the evaluation's `table1.csv`
//! (docs/formats.md, "Estimates" and "Evaluation"). Columns are found by name, so a producer
//! may add columns; a missing column, a bad number or time, or an unknown flag is an error
//! naming the file, the line and the reason.

use std::collections::HashMap;
use std::path::Path;

use chrono::{DateTime, FixedOffset};
use sitecast_visibility::model::Flag;
use sitecast_visibility::parse_time;
use sitecast_visibility::series::split_csv_line;

use crate::error::ReportError;

/// One image's estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct EstimateRow {
    /// The image, as named in the index.
    pub file: String,
    /// When it was taken.
    pub time: DateTime<FixedOffset>,
    /// The point estimate, metres (inside what the flag allows).
    pub visibility_m: f64,
    /// The 95 % interval, metres (the upper end is infinite above the range).
    pub low_m: f64,
    /// See `low_m`.
    pub high_m: f64,
    /// What the value means.
    pub flag: Flag,
    /// The scene contrast m_s = √(m² − f²) the estimate was inverted from.
    pub m_scene: f64,
    /// The camera's noise floor f of this image, descriptor units.
    pub noise_floor: f64,
    /// The bound a flagged row names (V ≥ it above the range, V ≤ it below), metres; `None`
    /// on `ok` rows and in files written before the column existed.
    pub bound_m: Option<f64>,
}

/// estimates.csv: the estimates, and the number of rows flagged `error: …` (images that could
/// not be measured).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Estimates {
    /// Rows with an estimate, in file order.
    pub rows: Vec<EstimateRow>,
    /// Rows flagged as errors.
    pub errors: usize,
}

impl Estimates {
    /// Estimates flagged `flag`.
    pub fn count(&self, flag: Flag) -> usize {
        self.rows.iter().filter(|r| r.flag == flag).count()
    }

    /// The median noise floor of the estimated images; 0 without any.
    pub fn median_noise_floor(&self) -> f64 {
        let mut floors: Vec<f64> = self.rows.iter().map(|r| r.noise_floor).collect();
        if floors.is_empty() {
            return 0.0;
        }
        floors.sort_by(f64::total_cmp);
        let mid = floors.len() / 2;
        if floors.len() % 2 == 1 {
            floors[mid]
        } else {
            0.5 * (floors[mid - 1] + floors[mid])
        }
    }
}

/// One cell of Table 1 as evaluated (`table1.csv`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Table1Row {
    /// The range is 0 to this, metres.
    pub upper_m: f64,
    /// Images with their true V in the range.
    pub count: u64,
    /// Mean relative error (NaN without images).
    pub mean_relative_error: f64,
    /// Of them, estimates flagged above and below the measurable range.
    pub above_range: u64,
    /// See `above_range`.
    pub below_range: u64,
    /// The paper's value for this range.
    pub paper: f64,
}

/// A CSV file's header and data lines, with the position of each named column.
struct Csv<'a> {
    path: &'a Path,
    columns: Vec<String>,
    lines: Vec<(usize, &'a str)>,
}

impl<'a> Csv<'a> {
    fn new(text: &'a str, path: &'a Path) -> Result<Self, ReportError> {
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l))
            .filter(|(_, l)| !l.trim().is_empty());
        let (_, header) = lines.next().ok_or_else(|| ReportError::Malformed {
            path: path.to_path_buf(),
            reason: "empty file: no header line".into(),
        })?;
        let columns = split_csv_line(header)
            .map_err(|e| malformed(path, 1, &e))?
            .into_iter()
            .map(|c| c.trim().to_ascii_lowercase())
            .collect();
        Ok(Csv {
            path,
            columns,
            lines: lines.collect(),
        })
    }

    /// The index of each of `names`, or an error naming the first one missing.
    fn find<const N: usize>(&self, names: [&str; N]) -> Result<[usize; N], ReportError> {
        let mut at = [0; N];
        for (slot, name) in at.iter_mut().zip(names) {
            *slot = self.columns.iter().position(|c| c == name).ok_or_else(|| {
                ReportError::Malformed {
                    path: self.path.to_path_buf(),
                    reason: format!("the header has no column '{name}'"),
                }
            })?;
        }
        Ok(at)
    }
}

fn malformed(path: &Path, line: usize, reason: &str) -> ReportError {
    ReportError::Malformed {
        path: path.to_path_buf(),
        reason: format!("line {line}: {reason}"),
    }
}

/// The fields of one data line, and typed access to them.
struct Fields<'a> {
    path: &'a Path,
    line: usize,
    fields: Vec<String>,
}

impl Fields<'_> {
    fn get(&self, at: usize) -> Result<&str, ReportError> {
        self.fields
            .get(at)
            .map(|f| f.trim())
            .ok_or_else(|| malformed(self.path, self.line, &format!("no field {}", at + 1)))
    }

    fn number(&self, at: usize, name: &str) -> Result<f64, ReportError> {
        let field = self.get(at)?;
        field.parse().map_err(|_| {
            malformed(
                self.path,
                self.line,
                &format!("{name} '{field}' is not a number"),
            )
        })
    }

    /// A number that must be positive (> 0, or infinite), as a visibility is.
    fn positive(&self, at: usize, name: &str) -> Result<f64, ReportError> {
        self.number_where(at, name, |v| v > 0.0, "a positive number (> 0, or inf)")
    }

    /// A number that must be ≥ 0 and finite, as a contrast is.
    fn non_negative(&self, at: usize, name: &str) -> Result<f64, ReportError> {
        self.number_where(
            at,
            name,
            |v| v.is_finite() && v >= 0.0,
            "a finite number ≥ 0",
        )
    }

    fn number_where(
        &self,
        at: usize,
        name: &str,
        accept: impl Fn(f64) -> bool,
        expected: &str,
    ) -> Result<f64, ReportError> {
        let v = self.number(at, name)?;
        if accept(v) {
            Ok(v)
        } else {
            Err(malformed(
                self.path,
                self.line,
                &format!(
                    "{name} {} is out of range: expected {expected}",
                    self.get(at)?
                ),
            ))
        }
    }

    fn count(&self, at: usize, name: &str) -> Result<u64, ReportError> {
        let field = self.get(at)?;
        field.parse().map_err(|_| {
            malformed(
                self.path,
                self.line,
                &format!("{name} '{field}' is not a count"),
            )
        })
    }
}

fn each_line<'a, T>(
    csv: &'a Csv<'a>,
    mut parse: impl FnMut(Fields<'a>) -> Result<Option<T>, ReportError>,
) -> Result<Vec<T>, ReportError> {
    let mut out = Vec::new();
    for &(line, text) in &csv.lines {
        let fields = split_csv_line(text).map_err(|e| malformed(csv.path, line, &e))?;
        if fields.len() != csv.columns.len() {
            return Err(malformed(
                csv.path,
                line,
                &format!(
                    "{} fields where the header has {}",
                    fields.len(),
                    csv.columns.len()
                ),
            ));
        }
        if let Some(row) = parse(Fields {
            path: csv.path,
            line,
            fields,
        })? {
            out.push(row);
        }
    }
    Ok(out)
}

/// Parses estimates.csv text; `path` names it in errors.
pub fn parse_estimates(text: &str, path: &Path) -> Result<Estimates, ReportError> {
    let csv = Csv::new(text, path)?;
    let [file, time, v, low, high, flag, m_scene, floor] = csv.find([
        "file",
        "time",
        "visibility_m",
        "visibility_low_m",
        "visibility_high_m",
        "flag",
        "m_scene",
        "noise_floor",
    ])?;
    let bound = csv.columns.iter().position(|c| c == "bound_m");
    let mut errors = 0;
    // The line of each image's row: an image estimated twice would be scored twice.
    let mut lines: HashMap<String, usize> = HashMap::new();
    let rows = each_line(&csv, |f| {
        if let Some(first) = lines.insert(f.get(file)?.to_string(), f.line) {
            return Err(malformed(
                path,
                f.line,
                &format!("'{}' already has a row, on line {first}", f.get(file)?),
            ));
        }
        let flag = match f.get(flag)? {
            "ok" => Flag::Ok,
            "above_range" => Flag::AboveRange,
            "below_range" => Flag::BelowRange,
            other if other.starts_with("error") => {
                errors += 1;
                return Ok(None);
            }
            other => {
                return Err(malformed(
                    path,
                    f.line,
                    &format!("unknown flag '{other}' (ok, above_range, below_range or error: …)"),
                ))
            }
        };
        let time = parse_time(f.get(time)?).map_err(|e| malformed(path, f.line, &e.to_string()))?;
        Ok(Some(EstimateRow {
            file: f.get(file)?.to_string(),
            time,
            visibility_m: f.positive(v, "visibility_m")?,
            low_m: f.number_where(low, "visibility_low_m", |v| v >= 0.0, "a number ≥ 0")?,
            high_m: f.positive(high, "visibility_high_m")?,
            flag,
            m_scene: f.non_negative(m_scene, "m_scene")?,
            noise_floor: f.non_negative(floor, "noise_floor")?,
            bound_m: match bound {
                Some(at) if !f.get(at)?.is_empty() => Some(f.positive(at, "bound_m")?),
                _ => None,
            },
        }))
    })?;
    Ok(Estimates { rows, errors })
}

/// Parses table1.csv text; `path` names it in errors.
pub fn parse_table1(text: &str, path: &Path) -> Result<Vec<Table1Row>, ReportError> {
    let csv = Csv::new(text, path)?;
    let [range, count, error, above, below, paper] = csv.find([
        "range_m",
        "count",
        "mean_relative_error",
        "above_range",
        "below_range",
        "paper",
    ])?;
    each_line(&csv, |f| {
        let range_text = f.get(range)?;
        let upper_m = range_text
            .strip_prefix("0-")
            .and_then(|u| u.parse::<f64>().ok())
            .ok_or_else(|| {
                malformed(
                    path,
                    f.line,
                    &format!("range_m '{range_text}' is not of the form 0-UPPER"),
                )
            })?;
        Ok(Some(Table1Row {
            upper_m,
            count: f.count(count, "count")?,
            mean_relative_error: f.number(error, "mean_relative_error")?,
            above_range: f.count(above, "above_range")?,
            below_range: f.count(below, "below_range")?,
            paper: f.number(paper, "paper")?,
        }))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const ESTIMATES: &str = "\
file,time,m,visibility_m,visibility_low_m,visibility_high_m,flag,m_scene,noise_floor
0001.png,2026-03-21T08:01:00+01:00,3.21e-2,412.3,371.0,458.9,ok,3.05e-2,9.6e-3
0002.png,2026-03-21T08:02:00+01:00,7.02e-2,9400.0,9400.0,inf,above_range,6.95e-2,9.8e-3
0003.png,2026-03-21T08:03:00+01:00,1.0e-2,80.0,1.0,80.0,below_range,0,1.2e-2
missing.png,,,,,,\"error: line 62: missing file\",,
";

    #[test]
    fn estimates_are_read_with_flags_bounds_and_errors() {
        let e = parse_estimates(ESTIMATES, Path::new("estimates.csv")).unwrap();
        assert_eq!(e.rows.len(), 3);
        assert_eq!(e.errors, 1);
        assert_eq!(e.count(Flag::Ok), 1);
        assert_eq!(e.count(Flag::AboveRange), 1);
        assert!(e.rows[1].high_m.is_infinite());
        assert_eq!(e.rows[0].time.to_rfc3339(), "2026-03-21T08:01:00+01:00");
        assert_eq!(e.median_noise_floor(), 9.8e-3);
        assert_eq!(Estimates::default().median_noise_floor(), 0.0);
    }

    #[test]
    fn bad_estimates_name_the_file_line_and_reason() {
        let path = Path::new("run/visibility/estimates.csv");
        let bad_number = ESTIMATES.replace("412.3", "four hundred");
        let err = parse_estimates(&bad_number, path).unwrap_err().to_string();
        assert_eq!(
            err,
            "'run/visibility/estimates.csv' is malformed: line 2: visibility_m 'four hundred' \
             is not a number"
        );
        let bad_flag = ESTIMATES.replace(",ok,", ",fine,");
        let err = parse_estimates(&bad_flag, path).unwrap_err().to_string();
        assert!(err.contains("line 2: unknown flag 'fine'"), "{err}");
        let no_column = ESTIMATES.replace("noise_floor", "floor");
        let err = parse_estimates(&no_column, path).unwrap_err().to_string();
        assert!(err.contains("no column 'noise_floor'"), "{err}");
        let bad_time = ESTIMATES.replace("2026-03-21T08:01:00+01:00", "2026-03-21T08:01:00");
        let err = parse_estimates(&bad_time, path).unwrap_err().to_string();
        assert!(err.contains("line 2:"), "{err}");
        assert!(parse_estimates("", path).unwrap_err().is_bad_input());
    }

    #[test]
    fn issue15_impossible_repeated_and_short_estimates_are_refused() {
        let path = Path::new("estimates.csv");
        let err = |text: String| parse_estimates(&text, path).unwrap_err().to_string();
        assert_eq!(
            err(ESTIMATES.replace(",412.3,", ",-5,")),
            "'estimates.csv' is malformed: line 2: visibility_m -5 is out of range: expected a \
             positive number (> 0, or inf)"
        );
        assert!(
            err(ESTIMATES.replace(",412.3,", ",NaN,")).contains("visibility_m NaN is out of range")
        );
        assert!(err(ESTIMATES.replace(",3.05e-2,", ",-1,")).contains("m_scene -1 is out of range"));
        assert!(err(ESTIMATES.replace(",371.0,", ",-1,")).contains("visibility_low_m -1"));
        assert_eq!(
            err(ESTIMATES.replace("0002.png", "0001.png")),
            "'estimates.csv' is malformed: line 3: '0001.png' already has a row, on line 2"
        );
        assert_eq!(
            err(ESTIMATES.replace(",ok,3.05e-2,9.6e-3", ",ok,3.05e-2")),
            "'estimates.csv' is malformed: line 2: 8 fields where the header has 9"
        );
    }

    #[test]
    fn table1_rows_keep_their_ranges_and_the_papers_values() {
        let text = "range_m,count,mean_relative_error,above_range,below_range,paper\n\
                    0-400,12,0.0832,0,1,0.09\n0-1000,20,NaN,0,0,0.105\n";
        let rows = parse_table1(text, Path::new("table1.csv")).unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0].upper_m, 400.0);
        assert_eq!(rows[0].below_range, 1);
        assert!(rows[1].mean_relative_error.is_nan());
        let err = parse_table1(&text.replace("0-400", "400"), Path::new("table1.csv"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("line 2: range_m '400'"), "{err}");
    }
}
