//! Residual vectors over the image frame.

use std::path::Path;

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::canvas::Canvas;
use crate::common::{
    clip_segment, draw_no_data, draw_note, fmt_tick, fmt_value, render, skipped_note, tick_chars,
    titled, usable, Area, DrawResult, Theme, GRID, REJECTED, USED,
};
use crate::{PlotError, ResidualArrow, Size};

const IMAGE_FILL: RGBColor = RGBColor(246, 246, 246);

/// Residual vectors over the image: an arrow from each observed point along its residual
/// multiplied by `scale` (the legend says "×scale"), blue for used points and red for
/// rejected ones. The axes are image pixels, `u` to the right and `v` increasing **down**
/// (image convention), with the same scale on both so directions are true; the image border
/// is drawn. Points with a non-finite coordinate or residual are skipped and counted in a
/// note; arrows leaving the plot are clipped.
///
/// Errors: a size outside [`Size::MIN_SIDE`]..=[`Size::MAX_SIDE`], a `scale` that is not a
/// positive finite number, or a failure to write `path`.
pub fn residual_vectors(
    path: &Path,
    title: &str,
    image_size: [u32; 2],
    points: &[ResidualArrow],
    scale: f64,
    size: Size,
) -> Result<(), PlotError> {
    if !(scale.is_finite() && scale > 0.0) {
        return Err(PlotError::InvalidInput {
            path: path.to_path_buf(),
            reason: format!("the arrow scale must be a positive number, not {scale}"),
        });
    }
    render(path, size, |root, theme| {
        draw(root, theme, title, image_size, points, scale)
    })
}

/// A line segment in chart coordinates.
type Segment = ((f64, f64), (f64, f64));

/// An arrow in chart coordinates `(u, -v)`.
struct Arrow {
    from: (f64, f64),
    to: (f64, f64),
    rejected: bool,
}

fn draw(
    root: &Area<'_>,
    theme: &Theme,
    title: &str,
    image_size: [u32; 2],
    points: &[ResidualArrow],
    scale: f64,
) -> DrawResult {
    let width = image_size[0].max(1) as f64;
    let height = image_size[1].max(1) as f64;

    let mut skipped = 0;
    let mut arrows = Vec::with_capacity(points.len());
    for p in points {
        let tip = [
            p.at[0] + scale * p.residual[0],
            p.at[1] + scale * p.residual[1],
        ];
        if p.at
            .iter()
            .chain(&p.residual)
            .chain(&tip)
            .all(|&v| usable(v))
        {
            arrows.push(Arrow {
                from: (p.at[0], -p.at[1]),
                to: (tip[0], -tip[1]),
                rejected: p.rejected,
            });
        } else {
            skipped += 1;
        }
    }

    let titled_area = titled(root, theme, title)?;
    // A strip under the chart holds the legend (over the image it would hide arrows) and
    // leaves room for the note.
    let strip_height = (theme.label * 2.0 + theme.tick * 1.3).round() as u32;
    let (_, titled_height) = titled_area.dim_in_pixel();
    let (body, strip) =
        titled_area.split_vertically(titled_height.saturating_sub(strip_height).max(1));
    let y_area = theme.y_label_area(tick_chars(0.0, height));
    let x_area = theme.x_label_area();

    // Same pixels per image pixel on both axes: fit the padded image into the plotting area.
    let (pw, ph) = builder(&body, theme, x_area, y_area)
        .build_cartesian_2d(0f64..1f64, 0f64..1f64)?
        .plotting_area()
        .dim_in_pixel();
    let pad = 0.03 * width.max(height);
    let per_pixel =
        ((width + 2.0 * pad) / pw.max(1) as f64).max((height + 2.0 * pad) / ph.max(1) as f64);
    let half_u = pw.max(1) as f64 * per_pixel / 2.0;
    let half_v = ph.max(1) as f64 * per_pixel / 2.0;
    let u_range = (width / 2.0 - half_u, width / 2.0 + half_u);
    // The chart's y is -v, so v grows downwards.
    let y_range = (-height / 2.0 - half_v, -height / 2.0 + half_v);

    let mut chart = builder(&body, theme, x_area, y_area)
        .build_cartesian_2d(u_range.0..u_range.1, y_range.0..y_range.1)?;

    chart.draw_series(std::iter::once(Rectangle::new(
        [(0.0, 0.0), (width, -height)],
        IMAGE_FILL.filled(),
    )))?;
    chart
        .configure_mesh()
        .x_desc("u (px)")
        .y_desc("v (px)")
        .x_label_formatter(&|u| fmt_tick(*u))
        .y_label_formatter(&|y| fmt_tick(-*y))
        .label_style(theme.tick_font())
        .axis_desc_style(theme.label_font())
        .bold_line_style(GRID)
        .max_light_lines(0)
        .draw()?;
    chart.draw_series(std::iter::once(Rectangle::new(
        [(0.0, 0.0), (width, -height)],
        BLACK.stroke_width(theme.line),
    )))?;

    if arrows.is_empty() {
        draw_no_data(chart.plotting_area(), theme)?;
    } else {
        let mut legend = Vec::new();
        let head = theme.label * 0.7 * per_pixel;
        let marker = theme.line as i32 + 1;
        for rejected in [false, true] {
            let colour = if rejected { REJECTED } else { USED };
            let style = colour.stroke_width(theme.line);
            let group: Vec<&Arrow> = arrows.iter().filter(|a| a.rejected == rejected).collect();
            if group.is_empty() {
                continue;
            }
            let mut segments = Vec::new();
            for a in &group {
                arrow_segments(a, head, per_pixel, &mut segments);
            }
            let clipped = segments
                .into_iter()
                .filter_map(|(a, b)| clip_segment(a, b, u_range, y_range))
                .map(|(a, b)| PathElement::new(vec![a, b], style));
            legend.push((
                Some(colour),
                format!(
                    "{} ({})",
                    if rejected { "rejected" } else { "used" },
                    group.len()
                ),
            ));
            chart.draw_series(clipped)?;
            let inside = |&(u, y): &(f64, f64)| {
                (u_range.0..=u_range.1).contains(&u) && (y_range.0..=y_range.1).contains(&y)
            };
            chart.draw_series(
                group
                    .iter()
                    .map(|a| a.from)
                    .filter(inside)
                    .map(|p| Circle::new(p, marker, colour.filled())),
            )?;
        }
        legend.push((None, format!("arrows: residual ×{}", fmt_value(scale))));
        draw_legend(&strip, theme, y_area + theme.margin, &legend)?;
    }

    draw_note(root, theme, &skipped_note(skipped, "point", "not finite"))
}

/// The chart layout: u labels on top (like an image viewer), v labels on the left.
fn builder<'a, 'b>(
    body: &'a Area<'b>,
    theme: &Theme,
    x_area: u32,
    y_area: u32,
) -> ChartBuilder<'a, 'static, Canvas<'b>> {
    let mut b = ChartBuilder::on(body);
    b.margin(theme.margin)
        .top_x_label_area_size(x_area)
        .x_label_area_size(0)
        .y_label_area_size(y_area);
    b
}

/// The shaft and the two barbs of an arrow; `head` and `per_pixel` are in chart units.
fn arrow_segments(a: &Arrow, head: f64, per_pixel: f64, out: &mut Vec<Segment>) {
    let (dx, dy) = (a.to.0 - a.from.0, a.to.1 - a.from.1);
    let length = dx.hypot(dy);
    if length < 0.5 * per_pixel {
        return; // shorter than half a pixel on the chart: the marker alone shows the point
    }
    out.push((a.from, a.to));
    let head = head.min(0.4 * length);
    let (ux, uy) = (dx / length, dy / length);
    let (s, c) = 28f64.to_radians().sin_cos();
    for sign in [1.0, -1.0] {
        let bx = ux * c - sign * uy * s;
        let by = sign * ux * s + uy * c;
        out.push((a.to, (a.to.0 - head * bx, a.to.1 - head * by)));
    }
}

/// The legend in one row: an arrow in each colour with its text, then plain text.
fn draw_legend(
    strip: &Area<'_>,
    theme: &Theme,
    left: u32,
    entries: &[(Option<RGBColor>, String)],
) -> DrawResult {
    let style = theme.label_font().pos(Pos::new(HPos::Left, VPos::Center));
    let y = (theme.label * 1.1).round() as i32;
    let gap = (theme.label * 1.5).round() as i32;
    let mut x = left as i32;
    for (colour, text) in entries {
        if let Some(colour) = colour {
            let s = colour.stroke_width(theme.line + 1);
            let len = (theme.label * 1.6).round() as i32;
            let barb = (theme.label * 0.4).round() as i32;
            strip.draw(&PathElement::new(vec![(x, y), (x + len, y)], s))?;
            strip.draw(&PathElement::new(
                vec![
                    (x + len - barb, y - barb),
                    (x + len, y),
                    (x + len - barb, y + barb),
                ],
                s,
            ))?;
            x += len + (theme.label * 0.5).round() as i32;
        }
        strip.draw_text(text, &style, (x, y))?;
        x += strip.estimate_text_size(text, &style)?.0 as i32 + gap;
    }
    Ok(())
}
