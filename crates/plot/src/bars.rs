//! Bar charts with labelled categories.

use std::path::Path;

use plotters::coord::ranged1d::SegmentValue;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::common::{
    draw_empty, draw_note, fmt_tick, fmt_value, pad_linear, render, skipped_note, span, tick_chars,
    titled, usable, Area, DrawResult, Theme, FAMILY, GRID, REJECTED, USED,
};
use crate::{Bar, PlotError, Size};

const REFERENCE: RGBColor = RGBColor(50, 50, 50);

/// Labels longer than this are shortened with "…".
const MAX_LABEL_CHARS: usize = 18;

/// A bar chart with one labelled category per bar (e.g. the RMS error of each view), bars
/// flagged as rejected in red (the others blue), and an optional horizontal reference line
/// `(value, label)` (e.g. the overall RMS; the legend shows "label = value"). Bars start at
/// zero, so negative values hang down. Labels that do not fit side by side are turned
/// upright, and thinned out if even that is too tight. A non-finite value leaves its slot
/// empty and is counted in a note.
///
/// Errors: a size outside [`Size::MIN_SIDE`]..=[`Size::MAX_SIDE`] or a failure to write `path`.
pub fn bars(
    path: &Path,
    title: &str,
    y_label: &str,
    bars: &[Bar],
    reference: Option<(f64, &str)>,
    size: Size,
) -> Result<(), PlotError> {
    render(path, size, |root, theme| {
        draw(root, theme, title, y_label, bars, reference)
    })
}

fn short_label(label: &str) -> String {
    let chars: Vec<char> = label.chars().collect();
    if chars.len() <= MAX_LABEL_CHARS {
        label.to_string()
    } else {
        elide(&chars, MAX_LABEL_CHARS - 1)
    }
}

/// The first and last characters of `chars`, `keep` in all, around "…" (the end of a view
/// name, often its number, tells views apart).
fn elide(chars: &[char], keep: usize) -> String {
    let tail = keep / 2;
    let head = keep - tail;
    let mut text: String = chars[..head].iter().collect();
    text.push('…');
    text.extend(&chars[chars.len() - tail..]);
    text
}

/// `label` shortened with "…" until it is at most `max` pixels wide.
fn fit_width(label: &str, max: f64, width: &dyn Fn(&str) -> f64) -> String {
    let chars: Vec<char> = label.chars().collect();
    let mut text = short_label(label);
    let mut keep = chars.len().min(MAX_LABEL_CHARS - 1);
    while width(&text) > max && keep > 2 {
        keep -= 1;
        text = elide(&chars, keep);
    }
    text
}

fn draw(
    root: &Area<'_>,
    theme: &Theme,
    title: &str,
    y_label: &str,
    bars: &[Bar],
    reference: Option<(f64, &str)>,
) -> DrawResult {
    let body = titled(root, theme, title)?;
    let skipped_values = bars.iter().filter(|b| !usable(b.value)).count();
    let mut note = skipped_note(skipped_values, "bar", "not finite");
    if reference.is_some_and(|(v, _)| !usable(v)) {
        let sep = if note.is_empty() { "" } else { "; " };
        note = format!("{note}{sep}reference line skipped (not finite)");
    }
    let reference = reference.filter(|(v, _)| usable(*v));
    if bars.is_empty() {
        draw_empty(&body, theme, "", y_label)?;
        return draw_note(root, theme, &note);
    }

    let n = bars.len() as u32;
    let values = bars.iter().map(|b| b.value).filter(|&v| usable(v));
    let (lo, hi) = span(values.chain(reference.map(|r| r.0)).chain([0.0])).unwrap_or((0.0, 1.0));
    let any_flagged = bars.iter().any(|b| b.flagged && usable(b.value));
    let legend = any_flagged || reference.is_some();
    let (lo, hi) = if hi - lo <= hi.abs().max(lo.abs()) * 1e-9 {
        pad_linear((lo, hi), 0.0)
    } else {
        (lo, hi)
    };
    let headroom = if legend { 0.25 } else { 0.08 };
    let y_lo = if lo < 0.0 { lo - 0.05 * (hi - lo) } else { lo };
    let y_hi = if hi > 0.0 {
        hi + headroom * (hi - lo)
    } else {
        hi
    };

    // Lay out the category labels: side by side, upright, or upright and thinned out.
    let font = (FAMILY, theme.tick).into_font();
    let text_width = |t: &str| font.box_size(t).map(|(w, _)| w as f64).unwrap_or(0.0);
    let (body_w, body_h) = body.dim_in_pixel();
    let y_area = theme.y_label_area(tick_chars(y_lo, y_hi));
    let plot_w = (body_w as f64 - y_area as f64 - 2.0 * theme.margin as f64).max(1.0);
    let slot = plot_w / n as f64;
    let mut labels: Vec<String> = bars.iter().map(|b| short_label(&b.label)).collect();
    let widest = labels.iter().map(|l| text_width(l)).fold(0.0, f64::max);
    let upright = widest > 0.9 * slot;
    let every = if upright {
        (1.3 * theme.tick / slot).ceil().max(1.0) as usize
    } else {
        1
    };
    let tick = 5.0;
    let x_area = if upright {
        let room = (0.35 * body_h as f64).max(theme.tick * 3.0);
        for (l, b) in labels.iter_mut().zip(bars) {
            *l = fit_width(&b.label, room - tick - 8.0, &text_width);
        }
        let widest = labels.iter().map(|l| text_width(l)).fold(0.0, f64::max);
        (widest + tick + 8.0).round() as u32
    } else {
        (theme.tick * 1.4 + tick + 8.0).round() as u32
    };

    // plotters' integer ranges include their end: n bars are 0..=n-1.
    let mut chart = ChartBuilder::on(&body)
        .margin(theme.margin)
        .x_label_area_size(x_area)
        .y_label_area_size(y_area)
        .build_cartesian_2d((0u32..n - 1).into_segmented(), y_lo..y_hi)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        // The category labels are drawn below, where plotters cannot put upright ones.
        .x_label_formatter(&|_| String::new())
        .set_tick_mark_size(LabelAreaPosition::Bottom, 0)
        .y_desc(y_label)
        .y_label_formatter(&|v| fmt_tick(*v))
        .y_label_style(theme.tick_font())
        .axis_desc_style(theme.label_font())
        .bold_line_style(GRID)
        // Not `max_light_lines(0)`: plotters' integer key points loop forever (overflow) on a
        // request for zero points.
        .light_line_style(TRANSPARENT)
        .draw()?;
    let label_style = if upright {
        theme
            .tick_font()
            .transform(FontTransform::Rotate270)
            .pos(Pos::new(HPos::Right, VPos::Center))
    } else {
        theme.tick_font().pos(Pos::new(HPos::Center, VPos::Top))
    };
    for (i, label) in labels.iter().enumerate().step_by(every) {
        let (x, y) = chart.backend_coord(&(SegmentValue::CenterOf(i as u32), y_lo));
        root.draw(&PathElement::new(
            vec![(x, y), (x, y + tick as i32)],
            BLACK.stroke_width(1),
        ))?;
        root.draw_text(label, &label_style, (x, y + tick as i32 + 3))?;
    }

    let margin = ((slot * 0.15).round() as u32).min(40);
    for flagged in [false, true] {
        let colour = if flagged { REJECTED } else { USED };
        let data: Vec<(u32, f64)> = bars
            .iter()
            .enumerate()
            .filter(|(_, b)| b.flagged == flagged && usable(b.value))
            .map(|(i, b)| (i as u32, b.value))
            .collect();
        if data.is_empty() {
            continue;
        }
        let series = chart.draw_series(
            Histogram::vertical(&chart)
                .style(colour.filled())
                .margin(margin)
                .data(data),
        )?;
        if legend && (any_flagged || !flagged) {
            series
                .label(if flagged { "rejected" } else { "used" })
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 14, y + 5)], colour.filled())
                });
        }
    }
    if let Some((value, label)) = reference {
        let line = theme.line.max(2);
        chart
            .draw_series(DashedLineSeries::new(
                [(SegmentValue::Exact(0), value), (SegmentValue::Last, value)],
                10,
                6,
                REFERENCE.stroke_width(line),
            ))?
            .label(
                format!("{label} = {}", fmt_value(value))
                    .trim_start()
                    .to_string(),
            )
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], REFERENCE.stroke_width(line))
            });
    }
    if legend {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font((FAMILY, theme.label))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()?;
    }
    draw_note(root, theme, &note)
}
