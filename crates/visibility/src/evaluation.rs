//! The paper's Table 1: mean relative error of the estimated visibility by range of true
//! visibility.
//!
//! For each range 0–X m (X = 400, 1000, 5000, 10000, 15000, the applications of the paper's
//! reference [2]: road safety to air quality) the mean of |V̂ − V| / V over the images whose
//! true V is at most X. Flagged estimates (above or below the measurable range) are counted
//! separately, and the table is made three ways ([`Table1Way`]): every image at its point
//! estimate (the paper's way, what a user of estimates.csv reads), flagged images at their
//! bound, and flagged images left out.

use serde::Serialize;

use crate::model::Flag;

/// Upper ends of the ranges of Table 1, metres.
pub const TABLE1_RANGES_M: [f64; 5] = [400.0, 1000.0, 5000.0, 10000.0, 15000.0];

/// The paper's "Our method" row of Table 1 (mean relative errors, 0–400 m … 0–15000 m).
pub const PAPER_TABLE1: [f64; 5] = [0.09, 0.105, 0.285, 0.558, 0.553];

/// One image's truth and estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scored {
    /// True V, metres.
    pub truth_m: f64,
    /// The point estimate, metres.
    pub estimate_m: f64,
    /// The estimate's flag.
    pub flag: Flag,
    /// The bound a flagged estimate names, metres.
    pub bound_m: Option<f64>,
}

/// How Table 1 counts flagged estimates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Table1Way {
    /// Every image at its point estimate `visibility_m` (the paper's way).
    PointEstimates,
    /// Flagged images at the bound they name.
    FlaggedAtBound,
    /// Flagged images left out.
    FlaggedLeftOut,
}

impl Table1Way {
    /// The three ways, the paper's first.
    pub const ALL: [Table1Way; 3] = [
        Table1Way::PointEstimates,
        Table1Way::FlaggedAtBound,
        Table1Way::FlaggedLeftOut,
    ];

    /// Its name in table1_ways.csv.
    pub fn name(&self) -> &'static str {
        match self {
            Table1Way::PointEstimates => "point_estimates",
            Table1Way::FlaggedAtBound => "flagged_at_bound",
            Table1Way::FlaggedLeftOut => "flagged_left_out",
        }
    }

    /// In words, for table1.md.
    pub fn describe(&self) -> &'static str {
        match self {
            Table1Way::PointEstimates => "every image at visibility_m",
            Table1Way::FlaggedAtBound => "flagged images at their bound",
            Table1Way::FlaggedLeftOut => "flagged images left out",
        }
    }

    /// The value `s` is scored at, `None` when it is left out.
    fn value(&self, s: &Scored) -> Option<f64> {
        match (self, s.flag) {
            (_, Flag::Ok) | (Table1Way::PointEstimates, _) => Some(s.estimate_m),
            (Table1Way::FlaggedAtBound, _) => Some(s.bound_m.unwrap_or(s.estimate_m)),
            (Table1Way::FlaggedLeftOut, _) => None,
        }
    }
}

/// One cell of Table 1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RangeError {
    /// The range is 0 to this, metres.
    pub max_m: f64,
    /// Images with truth in the range.
    pub count: usize,
    /// Mean relative error (NaN without images).
    pub mean_relative_error: f64,
    /// Of them, estimates flagged above the measurable range.
    pub above_range: usize,
    /// Of them, estimates flagged below it.
    pub below_range: usize,
}

/// Table 1 over `scored` images (those with a finite positive truth and estimate), the
/// paper's way.
pub fn table1(scored: &[Scored]) -> Vec<RangeError> {
    table1_as(scored, Table1Way::PointEstimates)
}

/// Table 1 over `scored` images counted `way`.
pub fn table1_as(scored: &[Scored], way: Table1Way) -> Vec<RangeError> {
    TABLE1_RANGES_M
        .iter()
        .map(|&max_m| {
            let inside: Vec<(&Scored, f64)> = scored
                .iter()
                .filter_map(|s| way.value(s).map(|v| (s, v)))
                .filter(|(s, v)| s.truth_m > 0.0 && s.truth_m <= max_m && v.is_finite() && *v > 0.0)
                .collect();
            let sum: f64 = inside
                .iter()
                .map(|(s, v)| (v - s.truth_m).abs() / s.truth_m)
                .sum();
            RangeError {
                max_m,
                count: inside.len(),
                mean_relative_error: if inside.is_empty() {
                    f64::NAN
                } else {
                    sum / inside.len() as f64
                },
                above_range: inside
                    .iter()
                    .filter(|(s, _)| s.flag == Flag::AboveRange)
                    .count(),
                below_range: inside
                    .iter()
                    .filter(|(s, _)| s.flag == Flag::BelowRange)
                    .count(),
            }
        })
        .collect()
}

/// Table 1 as CSV: `range_m,count,mean_relative_error,above_range,below_range,paper`.
pub fn table1_csv(rows: &[RangeError]) -> String {
    let mut s = String::from("range_m,count,mean_relative_error,above_range,below_range,paper\n");
    for (r, paper) in rows.iter().zip(PAPER_TABLE1) {
        s.push_str(&format!(
            "0-{},{},{:.4},{},{},{}\n",
            r.max_m, r.count, r.mean_relative_error, r.above_range, r.below_range, paper
        ));
    }
    s
}

/// Table 1 as CSV made each way: `way,range_m,count,mean_relative_error,above_range,below_range`.
pub fn table1_ways_csv(tables: &[(Table1Way, Vec<RangeError>)]) -> String {
    let mut s = String::from("way,range_m,count,mean_relative_error,above_range,below_range\n");
    for (way, rows) in tables {
        for r in rows {
            s.push_str(&format!(
                "{},0-{},{},{:.4},{},{}\n",
                way.name(),
                r.max_m,
                r.count,
                r.mean_relative_error,
                r.above_range,
                r.below_range
            ));
        }
    }
    s
}

/// Table 1 as a Markdown table, one row per `(label, cells)`, with the paper's row below.
/// A cell reads `error % (images[, flagged])`.
pub fn table1_markdown(tables: &[(String, Vec<RangeError>)]) -> String {
    let Some((_, first)) = tables.first() else {
        return String::new();
    };
    let mut s = String::from("| range (m) |");
    for r in first {
        s.push_str(&format!(" 0–{} |", r.max_m));
    }
    s.push_str("\n|---|");
    s.push_str(&"---|".repeat(first.len()));
    for (label, rows) in tables {
        s.push_str(&format!("\n| {label} |"));
        for r in rows {
            let flagged = r.above_range + r.below_range;
            if flagged > 0 {
                s.push_str(&format!(
                    " {:.1} % ({}, {flagged} flagged) |",
                    100.0 * r.mean_relative_error,
                    r.count
                ));
            } else {
                s.push_str(&format!(
                    " {:.1} % ({}) |",
                    100.0 * r.mean_relative_error,
                    r.count
                ));
            }
        }
    }
    s.push_str("\n| paper, \"Our method\" |");
    for p in PAPER_TABLE1.iter().take(first.len()) {
        s.push_str(&format!(" {:.1} % |", 100.0 * p));
    }
    s.push('\n');
    s
}

/// How well a Lambertian map separates Lambertian from other surfaces against a known truth
/// (a simulator's, or a surveyed mask): a pixel is called Lambertian where r ≥ the threshold.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ClassScores {
    /// Pixels evaluated: a finite r and a truth.
    pub evaluated: usize,
    /// Called Lambertian and Lambertian.
    pub true_positive: usize,
    /// Called Lambertian but not.
    pub false_positive: usize,
    /// Lambertian but not called so.
    pub false_negative: usize,
    /// TP / (TP + FP); NaN when nothing is called Lambertian.
    pub precision: f64,
    /// TP / (TP + FN); NaN without Lambertian pixels.
    pub recall: f64,
}

/// Scores the map `r` at `threshold` against `truth` (Lambertian or not) over the pixels
/// `considered` (e.g. not sky) where r is finite.
pub fn classification_scores(
    r: &[f32],
    threshold: f32,
    truth: &[bool],
    considered: &[bool],
) -> ClassScores {
    let (mut tp, mut fp, mut fn_, mut n) = (0usize, 0usize, 0usize, 0usize);
    for ((&r, &t), &c) in r.iter().zip(truth).zip(considered) {
        if !c || !r.is_finite() {
            continue;
        }
        n += 1;
        match (r >= threshold, t) {
            (true, true) => tp += 1,
            (true, false) => fp += 1,
            (false, true) => fn_ += 1,
            (false, false) => {}
        }
    }
    let ratio = |a: usize, b: usize| {
        if b == 0 {
            f64::NAN
        } else {
            a as f64 / b as f64
        }
    };
    ClassScores {
        evaluated: n,
        true_positive: tp,
        false_positive: fp,
        false_negative: fn_,
        precision: ratio(tp, tp + fp),
        recall: ratio(tp, tp + fn_),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn precision_and_recall_count_only_considered_finite_pixels() {
        let r = [0.95, 0.95, 0.2, 0.99, f32::NAN, 0.97];
        let truth = [true, false, true, true, true, true];
        let considered = [true, true, true, true, true, false];
        let s = classification_scores(&r, 0.9, &truth, &considered);
        assert_eq!(
            (
                s.evaluated,
                s.true_positive,
                s.false_positive,
                s.false_negative
            ),
            (4, 2, 1, 1)
        );
        assert!((s.precision - 2.0 / 3.0).abs() < 1e-12 && (s.recall - 2.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn ranges_are_nested_and_errors_relative() {
        let s = |t: f64, e: f64| Scored {
            truth_m: t,
            estimate_m: e,
            flag: Flag::Ok,
            bound_m: None,
        };
        let rows = table1(&[
            s(100.0, 110.0),
            s(800.0, 600.0),
            s(12000.0, 6000.0),
            s(30000.0, 1.0),
        ]);
        assert_eq!(
            rows.iter().map(|r| r.count).collect::<Vec<_>>(),
            [1, 2, 2, 2, 3]
        );
        assert!((rows[0].mean_relative_error - 0.1).abs() < 1e-12);
        assert!((rows[1].mean_relative_error - 0.175).abs() < 1e-12);
        assert!((rows[4].mean_relative_error - (0.1 + 0.25 + 0.5) / 3.0).abs() < 1e-12);
        let md = table1_markdown(&[("sitecast".into(), rows.clone())]);
        assert!(md.contains("| 0–400 |") && md.contains("10.0 % (1)") && md.contains("9.0 %"));
        assert!(table1_csv(&rows)
            .lines()
            .nth(1)
            .unwrap()
            .starts_with("0-400,1,0.1000"));
    }

    #[test]
    fn issue_14_table1_is_made_three_ways() {
        let rows = [
            Scored {
                truth_m: 100.0,
                estimate_m: 110.0,
                flag: Flag::Ok,
                bound_m: None,
            },
            // Dense fog at the floor: V ≤ 60 m, point estimate 30 m.
            Scored {
                truth_m: 50.0,
                estimate_m: 30.0,
                flag: Flag::BelowRange,
                bound_m: Some(60.0),
            },
            Scored {
                truth_m: 4000.0,
                estimate_m: 3000.0,
                flag: Flag::AboveRange,
                bound_m: Some(1500.0),
            },
        ];
        let point = table1_as(&rows, Table1Way::PointEstimates);
        let bound = table1_as(&rows, Table1Way::FlaggedAtBound);
        let left_out = table1_as(&rows, Table1Way::FlaggedLeftOut);
        assert_eq!((point[0].count, point[0].below_range), (2, 1));
        assert!((point[0].mean_relative_error - (0.1 + 0.4) / 2.0).abs() < 1e-12);
        assert!((bound[0].mean_relative_error - (0.1 + 0.2) / 2.0).abs() < 1e-12);
        assert!((bound[2].mean_relative_error - (0.1 + 0.2 + 0.625) / 3.0).abs() < 1e-12);
        assert_eq!((left_out[2].count, left_out[2].above_range), (1, 0));
        assert_eq!(point, table1(&rows));
        let tables: Vec<_> = Table1Way::ALL
            .iter()
            .map(|&w| (w, table1_as(&rows, w)))
            .collect();
        let csv = table1_ways_csv(&tables);
        assert_eq!(csv.lines().count(), 1 + 3 * 5);
        assert!(csv.contains("flagged_at_bound,0-400,2,0.1500,0,1"));
        let md = table1_markdown(&[("a".into(), point), ("b".into(), left_out)]);
        assert!(md.contains("25.0 % (2, 1 flagged)") && md.contains("| b | 10.0 % (1) |"));
    }
}
