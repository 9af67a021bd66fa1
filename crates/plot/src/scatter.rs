//! Scatter plots of point and line series, with optional logarithmic axes.

use std::path::Path;

use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::prelude::*;

use crate::common::{
    draw_empty, draw_note, fmt_tick, pad_linear, pad_log, render, skipped_note, span, tick_chars,
    titled, usable, usable_runs, Area, DrawResult, Theme, FAMILY, GRID,
};
use crate::{PlotError, Series, SeriesStyle, Size};

/// Series colours, in order (the "tab10" palette).
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// A scatter plot of `series` (markers or polylines, coloured in turn, named in the legend
/// unless their label is empty) with optional logarithmic axes, e.g. estimated against true
/// visibility with the line y = x and a model curve. Points that are not finite, or not
/// positive on a logarithmic axis, are skipped and counted in a note (a skipped point breaks
/// a line).
///
/// Errors: a size outside [`Size::MIN_SIDE`]..=[`Size::MAX_SIDE`] or a failure to write `path`.
#[allow(clippy::too_many_arguments)]
pub fn scatter(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    log_x: bool,
    log_y: bool,
    size: Size,
) -> Result<(), PlotError> {
    render(path, size, |root, theme| {
        let labels = Labels {
            title,
            x: x_label,
            y: y_label,
        };
        draw(root, theme, &labels, series, log_x, log_y)
    })
}

struct Labels<'a> {
    title: &'a str,
    x: &'a str,
    y: &'a str,
}

/// A series reduced to what can be drawn: runs of usable points.
struct Prepared<'a> {
    series: &'a Series,
    runs: Vec<Vec<(f64, f64)>>,
    colour: RGBColor,
}

fn draw(
    root: &Area<'_>,
    theme: &Theme,
    labels: &Labels<'_>,
    series: &[Series],
    log_x: bool,
    log_y: bool,
) -> DrawResult {
    let body = titled(root, theme, labels.title)?;
    // On a log axis, also nothing below 1e-100: plotters' log key points need the ratio of
    // the ends to be finite.
    let fits = |v: f64, log: bool| usable(v) && (!log || v >= 1e-100);

    let mut skipped = 0;
    let mut prepared = Vec::with_capacity(series.len());
    for (i, s) in series.iter().enumerate() {
        let (runs, rejected) = usable_runs(&s.points, |x, y| fits(x, log_x) && fits(y, log_y));
        skipped += rejected;
        prepared.push(Prepared {
            series: s,
            runs,
            colour: PALETTE[i % PALETTE.len()],
        });
    }
    let why = match (log_x, log_y) {
        (false, false) => "not finite",
        _ => "not finite, or not positive on a log axis",
    };
    let note = skipped_note(skipped, "point", why);

    let all = || {
        prepared
            .iter()
            .flat_map(|p| p.runs.iter().flatten().copied())
    };
    let (Some(x_span), Some(y_span)) = (span(all().map(|p| p.0)), span(all().map(|p| p.1))) else {
        draw_empty(&body, theme, labels.x, labels.y)?;
        return draw_note(root, theme, &note);
    };
    let pad = |s, log| {
        if log {
            pad_log(s, 0.04)
        } else {
            pad_linear(s, 0.04)
        }
    };
    let (x0, x1) = pad(x_span, log_x);
    let (y0, y1) = pad(y_span, log_y);
    let y_chars = if log_y {
        fmt_tick(y0).len().max(fmt_tick(y1).len())
    } else {
        tick_chars(y0, y1)
    };
    let y_area = theme.y_label_area(y_chars);
    match (log_x, log_y) {
        (false, false) => draw_in(&body, theme, labels, &prepared, x0..x1, y0..y1, y_area)?,
        (true, false) => draw_in(
            &body,
            theme,
            labels,
            &prepared,
            (x0..x1).log_scale(),
            y0..y1,
            y_area,
        )?,
        (false, true) => draw_in(
            &body,
            theme,
            labels,
            &prepared,
            x0..x1,
            (y0..y1).log_scale(),
            y_area,
        )?,
        (true, true) => draw_in(
            &body,
            theme,
            labels,
            &prepared,
            (x0..x1).log_scale(),
            (y0..y1).log_scale(),
            y_area,
        )?,
    }
    draw_note(root, theme, &note)
}

fn draw_in<X, Y>(
    body: &Area<'_>,
    theme: &Theme,
    labels: &Labels<'_>,
    prepared: &[Prepared<'_>],
    x: X,
    y: Y,
    y_area: u32,
) -> DrawResult
where
    X: AsRangedCoord<Value = f64>,
    Y: AsRangedCoord<Value = f64>,
    X::CoordDescType: ValueFormatter<f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let mut chart = ChartBuilder::on(body)
        .margin(theme.margin)
        .x_label_area_size(theme.x_label_area())
        .y_label_area_size(y_area)
        .build_cartesian_2d(x, y)?;
    chart
        .configure_mesh()
        .x_desc(labels.x)
        .y_desc(labels.y)
        .x_label_formatter(&|v| fmt_tick(*v))
        .y_label_formatter(&|v| fmt_tick(*v))
        .label_style(theme.tick_font())
        .axis_desc_style(theme.label_font())
        .bold_line_style(GRID)
        .max_light_lines(0)
        .draw()?;

    let mut legend = false;
    for p in prepared {
        let colour = p.colour;
        let named = !p.series.label.is_empty();
        legend |= named;
        match p.series.style {
            SeriesStyle::Points => {
                let radius = theme.line as i32 + 2;
                let points = p.runs.iter().flatten().copied();
                let drawn = chart
                    .draw_series(points.map(move |pt| Circle::new(pt, radius, colour.filled())))?;
                if named {
                    drawn
                        .label(p.series.label.as_str())
                        .legend(move |(x, y)| Circle::new((x + 9, y), radius, colour.filled()));
                }
            }
            SeriesStyle::Line => {
                let style = colour.stroke_width(theme.line + 1);
                if p.runs.is_empty() && named {
                    // Nothing to draw, but keep the name in the legend.
                    chart
                        .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())?
                        .label(p.series.label.as_str())
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], style));
                }
                for (i, run) in p.runs.iter().enumerate() {
                    let drawn = chart.draw_series(LineSeries::new(run.iter().copied(), style))?;
                    if i == 0 && named {
                        drawn.label(p.series.label.as_str()).legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 18, y)], style)
                        });
                    }
                }
            }
        }
    }
    if legend {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .label_font((FAMILY, theme.label))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()?;
    }
    Ok(())
}
