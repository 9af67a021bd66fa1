//! The charts the report draws itself (the other figures are the steps' own PNGs): the
//! estimates over time and the predicted error curve, rendered by [`sitecast_plot::scatter`]
//! into a temporary folder and embedded.

use std::collections::HashMap;
use std::path::Path;

use sitecast_plot::{scatter, Series, SeriesStyle, Size};
use sitecast_visibility::model::Flag;
use sitecast_visibility::prediction::ErrorPrediction;

use crate::embed::Embedded;
use crate::error::ReportError;
use crate::inputs::read_bytes;
use crate::tables::{EstimateRow, Estimates};

/// The size of the report's own charts, pixels.
const CHART_SIZE: Size = Size::new(1000, 520);

/// Spans longer than this are plotted in days rather than hours.
const DAYS_ABOVE_HOURS: f64 = 72.0;

/// One of the report's scatter charts: its file name in the temporary folder, labels and axes.
struct Chart<'a> {
    name: &'a str,
    title: &'a str,
    x_label: &'a str,
    y_label: &'a str,
    log_x: bool,
    log_y: bool,
}

impl Chart<'_> {
    /// Draws `series` into `dir` and embeds the chart.
    fn draw(&self, dir: &Path, series: Vec<Series>) -> Result<Embedded, ReportError> {
        let path = dir.join(self.name);
        // Empty series would shift the palette and add empty legend entries.
        let series: Vec<Series> = series
            .into_iter()
            .filter(|s| !s.points.is_empty())
            .collect();
        scatter(
            &path,
            self.title,
            self.x_label,
            self.y_label,
            &series,
            self.log_x,
            self.log_y,
            CHART_SIZE,
        )?;
        let bytes = read_bytes(&path)?.ok_or_else(|| ReportError::Read {
            path: path.clone(),
            reason: "the chart just drawn is not there".into(),
        })?;
        Embedded::png(&bytes, &path)
    }
}

/// Visibility (log y, metres) against time since the first estimate (hours, or days over
/// 72 h): the estimates, their 95 % intervals' ends, the bounds of flagged estimates and, when
/// known, the true V of each image (`truth` by file name). `None` without estimates.
pub(crate) fn estimates_over_time(
    dir: &Path,
    estimates: &Estimates,
    truth: Option<&HashMap<String, f64>>,
) -> Result<Option<Embedded>, ReportError> {
    let Some(first) = estimates.rows.iter().map(|r| r.time).min() else {
        return Ok(None);
    };
    let hours = |r: &EstimateRow| (r.time - first).num_seconds() as f64 / 3600.0;
    let span = estimates.rows.iter().map(hours).fold(0.0, f64::max);
    let (unit, per_hour) = if span > DAYS_ABOVE_HOURS {
        ("days", 1.0 / 24.0)
    } else {
        ("hours", 1.0)
    };
    let t = |r: &EstimateRow| hours(r) * per_hour;
    let with_flag = |flag: Flag| -> Vec<(f64, f64)> {
        estimates
            .rows
            .iter()
            .filter(|r| r.flag == flag)
            .map(|r| (t(r), r.visibility_m))
            .collect()
    };
    let interval: Vec<(f64, f64)> = estimates
        .rows
        .iter()
        .filter(|r| r.flag == Flag::Ok)
        .flat_map(|r| [(t(r), r.low_m), (t(r), r.high_m)])
        .collect();
    let true_v: Vec<(f64, f64)> = truth
        .map(|truth| {
            estimates
                .rows
                .iter()
                .filter_map(|r| truth.get(&r.file).map(|&v| (t(r), v)))
                .collect()
        })
        .unwrap_or_default();
    let points = |label: &str, points: Vec<(f64, f64)>| Series {
        label: label.into(),
        points,
        style: SeriesStyle::Points,
    };
    Chart {
        name: "estimates_over_time.png",
        title: "Visibility estimates over time",
        x_label: &format!("{unit} since the first image ({})", first.to_rfc3339()),
        y_label: "visibility (m)",
        log_x: false,
        log_y: true,
    }
    .draw(
        dir,
        vec![
            points("estimate", with_flag(Flag::Ok)),
            points("true V", true_v),
            points("95 % interval (ends)", interval),
            points("above range: lower bound", with_flag(Flag::AboveRange)),
            points("below range: upper bound", with_flag(Flag::BelowRange)),
        ],
    )
    .map(Some)
}

/// The predicted relative error and the probability of a flagged estimate against V (log x),
/// with the measurable limit as a vertical line.
pub(crate) fn predicted_error(
    dir: &Path,
    prediction: &ErrorPrediction,
) -> Result<Embedded, ReportError> {
    let curve = |f: fn(&sitecast_visibility::prediction::ErrorCurvePoint) -> f64| {
        prediction
            .curve
            .iter()
            .map(|p| (p.visibility_m, f(p)))
            .collect::<Vec<_>>()
    };
    let top = prediction
        .curve
        .iter()
        .map(|p| p.expected_relative_error.max(p.probability_flagged))
        .fold(0.0, f64::max);
    let line = |label: &str, points: Vec<(f64, f64)>| Series {
        label: label.into(),
        points,
        style: SeriesStyle::Line,
    };
    let limit = prediction.measurable_limit_m;
    let in_view = prediction
        .curve
        .first()
        .zip(prediction.curve.last())
        .is_some_and(|(a, b)| (a.visibility_m..=b.visibility_m).contains(&limit));
    Chart {
        name: "predicted_error.png",
        title: "Predicted relative error of the estimates",
        x_label: "true visibility V (m)",
        y_label: "relative error, probability",
        log_x: true,
        log_y: false,
    }
    .draw(
        dir,
        vec![
            line(
                "expected relative error",
                curve(|p| p.expected_relative_error),
            ),
            line(
                "probability of a flagged estimate",
                curve(|p| p.probability_flagged),
            ),
            line(
                "measurable limit",
                if in_view {
                    vec![(limit, 0.0), (limit, top)]
                } else {
                    Vec::new()
                },
            ),
        ],
    )
}
