//! Histograms given by bin edges, with an optional overlaid curve.

use std::path::Path;

use plotters::prelude::*;

use crate::common::{
    draw_empty, draw_note, fmt_tick, pad_linear, render, skipped_note, span, tick_chars, titled,
    usable, usable_runs, Area, DrawResult, Theme, FAMILY, GRID, REJECTED,
};
use crate::{PlotError, Size};

const BIN_FILL: RGBColor = RGBColor(120, 160, 215);
const BIN_EDGE: RGBColor = RGBColor(40, 80, 140);

/// A histogram: bin `i` spans `edges[i]..edges[i + 1]` with height `values[i]` (counts, or a
/// density), so `edges.len() == values.len() + 1` (bins may have different widths). An
/// optional `curve` `(points, label)` is drawn over the bins as a line and named in the legend
/// (e.g. a fitted exponential density). Bins with a non-finite edge or value, or edges not
/// increasing, and non-finite curve points (which break the line) are skipped and counted.
///
/// Errors: edges that do not match the values (no values with zero or one edge is an empty
/// chart), a size outside [`Size::MIN_SIDE`]..=[`Size::MAX_SIDE`], or a failure to write `path`.
#[allow(clippy::too_many_arguments)]
pub fn histogram(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    edges: &[f64],
    values: &[f64],
    curve: Option<(&[(f64, f64)], &str)>,
    size: Size,
) -> Result<(), PlotError> {
    let empty = values.is_empty() && edges.len() <= 1;
    if !empty && edges.len() != values.len() + 1 {
        return Err(PlotError::InvalidInput {
            path: path.to_path_buf(),
            reason: format!(
                "a histogram of {} bins needs {} edges, not {}",
                values.len(),
                values.len() + 1,
                edges.len()
            ),
        });
    }
    render(path, size, |root, theme| {
        draw(root, theme, title, x_label, y_label, edges, values, curve)
    })
}

#[allow(clippy::too_many_arguments)]
fn draw(
    root: &Area<'_>,
    theme: &Theme,
    title: &str,
    x_label: &str,
    y_label: &str,
    edges: &[f64],
    values: &[f64],
    curve: Option<(&[(f64, f64)], &str)>,
) -> DrawResult {
    let body = titled(root, theme, title)?;

    let bins: Vec<(f64, f64, f64)> = edges
        .windows(2)
        .zip(values)
        .map(|(e, &v)| (e[0], e[1], v))
        .filter(|&(a, b, v)| usable(a) && usable(b) && usable(v) && b > a)
        .collect();
    let skipped_bins = values.len() - bins.len();

    // The curve as runs of usable points (a skipped point breaks the line).
    let (runs, skipped_points) = match curve {
        Some((points, _)) => usable_runs(points, |x, y| usable(x) && usable(y)),
        None => (Vec::new(), 0),
    };
    let mut note = skipped_note(skipped_bins, "bin", "not finite or empty width");
    let curve_note = skipped_note(skipped_points, "curve point", "not finite");
    if !curve_note.is_empty() {
        note = if note.is_empty() {
            curve_note
        } else {
            format!("{note}; {curve_note}")
        };
    }

    let curve_points = || runs.iter().flatten().copied();
    let xs = bins
        .iter()
        .flat_map(|&(a, b, _)| [a, b])
        .chain(curve_points().map(|p| p.0));
    let Some(x_span) = span(xs) else {
        draw_empty(&body, theme, x_label, y_label)?;
        return draw_note(root, theme, &note);
    };
    let (x_lo, x_hi) = if x_span.1 - x_span.0 <= x_span.0.abs().max(x_span.1.abs()) * 1e-9 {
        pad_linear(x_span, 0.0)
    } else {
        let d = 0.02 * (x_span.1 - x_span.0);
        (x_span.0 - d, x_span.1 + d)
    };
    let ys = bins
        .iter()
        .map(|b| b.2)
        .chain(curve_points().map(|p| p.1))
        .chain([0.0]);
    let (lo, hi) = span(ys).unwrap_or((0.0, 1.0));
    let (lo, hi) = if hi - lo <= hi.abs().max(lo.abs()) * 1e-9 {
        (0.0, 1.0)
    } else {
        (lo, hi)
    };
    let y_lo = if lo < 0.0 { lo - 0.05 * (hi - lo) } else { lo };
    let y_hi = if hi > 0.0 { hi + 0.08 * (hi - lo) } else { hi };

    let mut chart = ChartBuilder::on(&body)
        .margin(theme.margin)
        .x_label_area_size(theme.x_label_area())
        .y_label_area_size(theme.y_label_area(tick_chars(y_lo, y_hi)))
        .build_cartesian_2d(x_lo..x_hi, y_lo..y_hi)?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .x_label_formatter(&|v| fmt_tick(*v))
        .y_label_formatter(&|v| fmt_tick(*v))
        .label_style(theme.tick_font())
        .axis_desc_style(theme.label_font())
        .bold_line_style(GRID)
        .max_light_lines(0)
        .draw()?;

    chart.draw_series(
        bins.iter()
            .map(|&(a, b, v)| Rectangle::new([(a, 0.0), (b, v)], BIN_FILL.filled())),
    )?;
    chart.draw_series(
        bins.iter()
            .map(|&(a, b, v)| Rectangle::new([(a, 0.0), (b, v)], BIN_EDGE.stroke_width(1))),
    )?;

    if let Some((_, label)) = curve {
        let style = REJECTED.stroke_width(theme.line + 1);
        for (i, run) in runs.iter().enumerate() {
            let series = chart.draw_series(LineSeries::new(run.iter().copied(), style))?;
            if i == 0 && !label.is_empty() {
                series
                    .label(label)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], style));
            }
        }
        if !label.is_empty() && !runs.is_empty() {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .label_font((FAMILY, theme.label))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()?;
        }
    }
    draw_note(root, theme, &note)
}
