//! The subset of OpenCV FileStorage YAML that holds camera intrinsics.
//!
//! This is what `cv::FileStorage` writes for
//! `fs << "image_width" << w << "image_height" << h << "camera_matrix" << K
//! << "distortion_coefficients" << d` (the layout of OpenCV's calibration sample):
//!
//! ```text
//! %YAML:1.0
//! ---
//! image_width: 1920
//! image_height: 1080
//! camera_matrix: !!opencv-matrix
//!    rows: 3
//!    cols: 3
//!    dt: d
//!    data: [ 1000., 0., 9.5950000000000000e+02, 0., 1000.,
//!        5.3950000000000000e+02, 0., 0., 1. ]
//! distortion_coefficients: !!opencv-matrix
//!    rows: 1
//!    cols: 5
//!    dt: d
//!    data: [ -1.0000000000000001e-01, 1.0000000000000000e-02, 0., 0., 0. ]
//! ```
//!
//! A focused parser is used because the `%YAML:1.0` directive and the `!!opencv-matrix`
//! tag are not accepted by standard YAML crates. It reads:
//!
//! * top-level `key: value` entries, a value continuing on the following indented lines;
//!   `#` comments; the `%YAML` directive and `---` / `...` document markers;
//! * `!!opencv-matrix` values in block form (above, `data` may span lines) or flow form
//!   (`!!opencv-matrix {rows: 3, cols: 3, dt: d, data: [...]}`), with `dt` `d` or `f`;
//! * `camera_matrix` (3×3), `distortion_coefficients` (or `dist_coeffs`; 1×N or N×1,
//!   N = 4 or 5), and the image size as `image_width` + `image_height` or as
//!   `image_size: [w, h]` (or a 2-element matrix).
//!
//! Other top-level keys (e.g. `calibration_time`, `avg_reprojection_error`) are skipped.
//! Written files hold the intrinsics only: a camera pose has no place in this layout.
//! Numbers are written as OpenCV does — integral values as `1000.`, others with `%.16e`
//! — which parses back to the same f64 bit for bit.

use crate::file::{CameraFileError, FileFormat};
use crate::{CameraModel, Distortion};
use nalgebra::Matrix3;

/// A top-level entry: key, 1-based line, and the value text (rest of the key's line
/// plus its continuation lines, comments removed).
struct Entry<'a> {
    key: &'a str,
    line: usize,
    content: String,
}

/// Parses the intrinsics; `file` names the source in errors.
pub(crate) fn parse(text: &str, file: &str) -> Result<CameraModel, CameraFileError> {
    let entries = split_entries(text, file)?;
    let ctx = Ctx { file, entries };

    let image_size = ctx.image_size()?;
    let k_entry = ctx.require(
        "camera_matrix",
        "add the 3x3 camera matrix as an !!opencv-matrix",
    )?;
    let k = ctx.matrix(k_entry)?;
    if (k.rows, k.cols) != (3, 3) {
        return Err(ctx.invalid(
            k_entry,
            format!("expected a 3x3 matrix, got {}x{}", k.rows, k.cols),
        ));
    }
    let k_matrix = Matrix3::from_row_slice(&k.data);

    let d_entry = match (ctx.get("distortion_coefficients"), ctx.get("dist_coeffs")) {
        (Some(e), None) | (None, Some(e)) => e,
        (Some(e), Some(_)) => {
            return Err(ctx.invalid(
                e,
                "both distortion_coefficients and dist_coeffs are given; keep one",
            ))
        }
        (None, None) => {
            return Err(ctx.missing(
                "distortion_coefficients",
                "add it as a 1x5 !!opencv-matrix [k1, k2, p1, p2, k3] (all zeros for none)",
            ))
        }
    };
    let d = ctx.matrix(d_entry)?;
    if d.rows != 1 && d.cols != 1 {
        return Err(ctx.invalid(
            d_entry,
            format!("expected a 1xN or Nx1 matrix, got {}x{}", d.rows, d.cols),
        ));
    }
    let distortion =
        Distortion::from_slice(&d.data).map_err(|e| ctx.invalid(d_entry, e.to_string()))?;

    // Image size and coefficients are validated above, so what is left is about K.
    CameraModel::from_matrix(image_size, &k_matrix, distortion)
        .map_err(|e| ctx.invalid(k_entry, e.to_string()))
}

/// Renders the intrinsics in the layout OpenCV writes.
pub(crate) fn format(model: &CameraModel) -> String {
    let mut out = format!(
        "%YAML:1.0\n---\nimage_width: {}\nimage_height: {}\n",
        model.width(),
        model.height()
    );
    let k = model.camera_matrix();
    let k_rows: Vec<f64> = k.transpose().iter().copied().collect();
    write_matrix(&mut out, "camera_matrix", 3, 3, &k_rows);
    write_matrix(
        &mut out,
        "distortion_coefficients",
        1,
        5,
        &model.distortion().to_array(),
    );
    out
}

fn write_matrix(out: &mut String, key: &str, rows: usize, cols: usize, data: &[f64]) {
    out.push_str(&format!(
        "{key}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n"
    ));
    // Wrap long data lists like OpenCV does, continuation lines indented by 7.
    let mut line = String::from("   data: [ ");
    for (i, &x) in data.iter().enumerate() {
        let item = if i + 1 < data.len() {
            format!("{}, ", format_double(x))
        } else {
            format!("{} ]", format_double(x))
        };
        if line.len() + item.len() > 76 && !line.ends_with("[ ") {
            out.push_str(line.trim_end());
            out.push('\n');
            line = String::from("       ");
        }
        line.push_str(&item);
    }
    out.push_str(&line);
    out.push('\n');
}

/// OpenCV's double formatting: integral values that fit an `int` as `"%d."`, everything
/// else as C's `"%.16e"` (17 significant digits, enough to round-trip any f64).
fn format_double(x: f64) -> String {
    if x.fract() == 0.0 && x.abs() < 2_147_483_648.0 {
        // `{:.0}` keeps the sign of −0, so it round-trips too.
        format!("{x:.0}.")
    } else {
        let s = format!("{x:.16e}");
        // Rust writes "9.595e2"; C writes "9.595e+02".
        match s.split_once('e') {
            Some((mantissa, exp)) => {
                let (sign, digits) = match exp.strip_prefix('-') {
                    Some(d) => ('-', d),
                    None => ('+', exp),
                };
                format!("{mantissa}e{sign}{digits:0>2}")
            }
            None => s,
        }
    }
}

fn split_entries<'a>(text: &'a str, file: &str) -> Result<Vec<Entry<'a>>, CameraFileError> {
    let syntax = |line: usize, message: String| CameraFileError::Syntax {
        format: FileFormat::OpenCvYaml,
        file: file.to_owned(),
        line,
        message: format!("line {line}: {message}"),
    };
    let mut entries: Vec<Entry<'a>> = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line_no = i + 1;
        let line = strip_comment(raw);
        if line.trim().is_empty() {
            continue;
        }
        if line.starts_with(char::is_whitespace) {
            match entries.last_mut() {
                Some(entry) => {
                    entry.content.push('\n');
                    entry.content.push_str(line);
                }
                None => {
                    return Err(syntax(
                        line_no,
                        "indented line before any top-level key".into(),
                    ))
                }
            }
            continue;
        }
        let trimmed = line.trim_end();
        if trimmed.starts_with('%') || trimmed == "---" {
            continue;
        }
        if trimmed == "..." {
            break;
        }
        let Some((key, rest)) = trimmed.split_once(':') else {
            return Err(syntax(
                line_no,
                format!("expected a top-level \"key: value\" entry, got \"{trimmed}\""),
            ));
        };
        if key.is_empty()
            || key.contains(char::is_whitespace)
            || !rest.is_empty() && !rest.starts_with(' ')
        {
            return Err(syntax(
                line_no,
                format!("expected a top-level \"key: value\" entry, got \"{trimmed}\""),
            ));
        }
        if entries.iter().any(|e| e.key == key) {
            return Err(syntax(line_no, format!("key \"{key}\" appears twice")));
        }
        entries.push(Entry {
            key,
            line: line_no,
            content: rest.to_owned(),
        });
    }
    Ok(entries)
}

/// Removes a `#` comment: YAML starts one at a `#` that begins the line or follows
/// whitespace (the values read here never contain `#`).
fn strip_comment(line: &str) -> &str {
    let bytes = line.as_bytes();
    let hash = (0..bytes.len())
        .find(|&i| bytes[i] == b'#' && (i == 0 || bytes[i - 1].is_ascii_whitespace()));
    hash.map_or(line, |i| &line[..i])
}

struct Matrix {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
}

struct Ctx<'a> {
    file: &'a str,
    entries: Vec<Entry<'a>>,
}

impl Ctx<'_> {
    fn get(&self, key: &str) -> Option<&Entry<'_>> {
        self.entries.iter().find(|e| e.key == key)
    }

    fn require(&self, key: &str, hint: &str) -> Result<&Entry<'_>, CameraFileError> {
        self.get(key).ok_or_else(|| self.missing(key, hint))
    }

    fn missing(&self, key: &str, hint: &str) -> CameraFileError {
        CameraFileError::Invalid {
            format: FileFormat::OpenCvYaml,
            file: self.file.to_owned(),
            key: key.to_owned(),
            message: format!("missing; {hint}"),
        }
    }

    fn invalid(&self, entry: &Entry<'_>, message: impl Into<String>) -> CameraFileError {
        CameraFileError::Invalid {
            format: FileFormat::OpenCvYaml,
            file: self.file.to_owned(),
            key: entry.key.to_owned(),
            message: format!("{} (line {})", message.into(), entry.line),
        }
    }

    fn image_size(&self) -> Result<[u32; 2], CameraFileError> {
        let hint = "add image_width and image_height (pixels), as OpenCV's calibration \
                    sample writes them";
        match (
            self.get("image_width"),
            self.get("image_height"),
            self.get("image_size"),
        ) {
            (Some(w), Some(h), None) => Ok([
                self.dimension(w, w.content.trim())?,
                self.dimension(h, h.content.trim())?,
            ]),
            (None, None, Some(size)) => {
                let content = size.content.trim();
                let words: Vec<String> = if content.starts_with("!!opencv-matrix") {
                    self.matrix(size)?.data.iter().map(f64::to_string).collect()
                } else {
                    let mut cursor = Cursor::new(content);
                    cursor
                        .sequence()
                        .and_then(|seq| cursor.end().map(|()| seq))
                        .map_err(|e| self.invalid(size, e))?
                        .into_iter()
                        .map(str::to_owned)
                        .collect()
                };
                match words.as_slice() {
                    [w, h] => Ok([self.dimension(size, w)?, self.dimension(size, h)?]),
                    _ => Err(self.invalid(
                        size,
                        format!("expected [width, height], got {} values", words.len()),
                    )),
                }
            }
            (None, None, None) => Err(self.missing("image_width", hint)),
            (Some(_), None, None) => Err(self.missing("image_height", hint)),
            (None, Some(_), None) => Err(self.missing("image_width", hint)),
            (_, _, Some(size)) => Err(self.invalid(
                size,
                "image_size and image_width/image_height are both given; keep one",
            )),
        }
    }

    fn dimension(&self, entry: &Entry<'_>, word: &str) -> Result<u32, CameraFileError> {
        word.parse::<u32>().ok().filter(|&d| d > 0).ok_or_else(|| {
            self.invalid(
                entry,
                format!("expected a positive integer number of pixels, got \"{word}\""),
            )
        })
    }

    fn matrix(&self, entry: &Entry<'_>) -> Result<Matrix, CameraFileError> {
        let body = entry
            .content
            .trim_start()
            .strip_prefix("!!opencv-matrix")
            .ok_or_else(|| self.invalid(entry, "expected an !!opencv-matrix"))?;
        parse_matrix(body).map_err(|e| self.invalid(entry, e))
    }
}

/// Parses the body of an `!!opencv-matrix` in block or flow form.
fn parse_matrix(body: &str) -> Result<Matrix, String> {
    let mut c = Cursor::new(body);
    let braced = c.eat(Tok::Sym('{'));
    let (mut rows, mut cols, mut dt, mut data) = (None, None, None, None);
    loop {
        match c.next() {
            None if braced => return Err("unclosed '{'".into()),
            None => break,
            Some(Tok::Sym('}')) if braced => {
                c.end()?;
                break;
            }
            Some(Tok::Sym(',')) => {}
            Some(Tok::Word(name)) => {
                c.expect(':')?;
                let duplicate = match name {
                    "rows" => rows.replace(c.count("rows")?).is_some(),
                    "cols" => cols.replace(c.count("cols")?).is_some(),
                    "dt" => dt.replace(c.word()?).is_some(),
                    "data" => data.replace(c.sequence()?).is_some(),
                    other => {
                        return Err(format!(
                            "unknown field \"{other}\" in !!opencv-matrix (expected rows, \
                             cols, dt, data)"
                        ))
                    }
                };
                if duplicate {
                    return Err(format!("field \"{name}\" appears twice"));
                }
            }
            Some(tok) => return Err(format!("unexpected {tok} in !!opencv-matrix")),
        }
    }
    let missing = |field: &str| format!("!!opencv-matrix has no \"{field}\" field");
    let rows = rows.ok_or_else(|| missing("rows"))?;
    let cols = cols.ok_or_else(|| missing("cols"))?;
    let dt = dt.ok_or_else(|| missing("dt"))?;
    let data = data.ok_or_else(|| missing("data"))?;
    if dt != "d" && dt != "f" {
        return Err(format!(
            "dt \"{dt}\" is not supported: only d (double) and f (float) matrices are read"
        ));
    }
    // rows × cols of huge numbers overflows: such a matrix cannot match any data.
    let needed = rows.checked_mul(cols);
    if needed != Some(data.len()) {
        return Err(format!(
            "rows x cols = {rows}x{cols} needs {} values, data has {}",
            needed.map_or_else(|| "more".to_string(), |n| n.to_string()),
            data.len()
        ));
    }
    let data = data
        .iter()
        .map(|w| match w.parse::<f64>() {
            Ok(x) if x.is_finite() => Ok(x),
            Ok(_) => Err(format!(
                "non-finite value \"{w}\" in data; only finite numbers are allowed"
            )),
            Err(_) => Err(format!("\"{w}\" in data is not a number")),
        })
        .collect::<Result<Vec<f64>, String>>()?;
    Ok(Matrix { rows, cols, data })
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Tok<'a> {
    Word(&'a str),
    Sym(char),
}

impl std::fmt::Display for Tok<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Tok::Word(w) => write!(f, "\"{w}\""),
            Tok::Sym(c) => write!(f, "'{c}'"),
        }
    }
}

/// Token stream of a flow/block value: words and the symbols `: , [ ] { }`, with all
/// whitespace (including line breaks) as separator.
struct Cursor<'a> {
    tokens: Vec<Tok<'a>>,
    pos: usize,
}

impl<'a> Cursor<'a> {
    fn new(s: &'a str) -> Self {
        let mut tokens = Vec::new();
        let mut start = None;
        for (i, ch) in s.char_indices() {
            let symbol = matches!(ch, ':' | ',' | '[' | ']' | '{' | '}');
            if symbol || ch.is_whitespace() {
                if let Some(st) = start.take() {
                    tokens.push(Tok::Word(&s[st..i]));
                }
                if symbol {
                    tokens.push(Tok::Sym(ch));
                }
            } else if start.is_none() {
                start = Some(i);
            }
        }
        if let Some(st) = start {
            tokens.push(Tok::Word(&s[st..]));
        }
        Self { tokens, pos: 0 }
    }

    fn next(&mut self) -> Option<Tok<'a>> {
        let tok = self.tokens.get(self.pos).copied();
        self.pos += 1;
        tok
    }

    fn eat(&mut self, tok: Tok<'_>) -> bool {
        let found = self.tokens.get(self.pos) == Some(&tok);
        if found {
            self.pos += 1;
        }
        found
    }

    fn expect(&mut self, sym: char) -> Result<(), String> {
        match self.next() {
            Some(Tok::Sym(c)) if c == sym => Ok(()),
            Some(tok) => Err(format!("expected '{sym}', got {tok}")),
            None => Err(format!("expected '{sym}', got the end of the value")),
        }
    }

    fn word(&mut self) -> Result<&'a str, String> {
        match self.next() {
            Some(Tok::Word(w)) => Ok(w),
            Some(tok) => Err(format!("expected a value, got {tok}")),
            None => Err("expected a value, got the end of the value".into()),
        }
    }

    fn count(&mut self, field: &str) -> Result<usize, String> {
        let w = self.word()?;
        w.parse::<usize>()
            .ok()
            .filter(|&n| n > 0)
            .ok_or_else(|| format!("{field} must be a positive integer, got \"{w}\""))
    }

    /// A `[a, b, ...]` flow sequence of plain words.
    fn sequence(&mut self) -> Result<Vec<&'a str>, String> {
        self.expect('[')?;
        let mut items = Vec::new();
        if self.eat(Tok::Sym(']')) {
            return Ok(items);
        }
        loop {
            items.push(self.word()?);
            match self.next() {
                Some(Tok::Sym(',')) => {}
                Some(Tok::Sym(']')) => return Ok(items),
                Some(tok) => return Err(format!("expected ',' or ']' in a list, got {tok}")),
                None => return Err("unclosed '[' in a list".into()),
            }
        }
    }

    fn end(&mut self) -> Result<(), String> {
        match self.next() {
            None => Ok(()),
            Some(tok) => Err(format!("unexpected {tok} after the value")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn doubles_are_formatted_like_opencv_and_round_trip() {
        assert_eq!(format_double(0.0), "0.");
        assert_eq!(format_double(-0.0), "-0.");
        assert_eq!(format_double(1000.0), "1000.");
        assert_eq!(format_double(-3.0), "-3.");
        assert_eq!(format_double(959.5), "9.5950000000000000e+02");
        assert_eq!(format_double(-0.1), "-1.0000000000000001e-01");
        assert_eq!(format_double(2_147_483_648.0), "2.1474836480000000e+09");
        assert_eq!(format_double(1e-300), "1.0000000000000000e-300");
        for x in [
            0.1 + 0.2,
            1.0 / 3.0,
            -7.25e-12,
            6.02214076e23,
            f64::MIN_POSITIVE,
            -0.0,
        ] {
            let back: f64 = format_double(x).parse().unwrap();
            assert_eq!(back.to_bits(), x.to_bits(), "{x}");
        }
    }

    /// Issue 15 (found by fuzzing): rows × cols overflowed (a panic in a debug build).
    #[test]
    fn issue15_a_matrix_too_large_to_count_is_an_error() {
        let Err(err) =
            parse_matrix("\n  rows: 9223372036854775808\n  cols: 3\n  dt: f\n  data: [ 1, 2 ]\n")
        else {
            panic!("a matrix of 2^63 × 3 values was read");
        };
        assert_eq!(
            err,
            "rows x cols = 9223372036854775808x3 needs more values, data has 2"
        );
    }

    #[test]
    fn comments_start_at_a_hash_after_whitespace() {
        assert_eq!(strip_comment("a: 1 # note"), "a: 1 ");
        assert_eq!(strip_comment("# whole line"), "");
        assert_eq!(strip_comment("a: b#c"), "a: b#c");
    }
}
