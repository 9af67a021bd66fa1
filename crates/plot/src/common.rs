//! What every chart shares: the embedded font, rendering into a buffer and writing the PNG,
//! sizes of text, ranges, tick labels and notes.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;
use std::sync::OnceLock;

use image::codecs::png::PngEncoder;
use image::{ExtendedColorType, ImageEncoder};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::canvas::Canvas;
use crate::{PlotError, Size};

/// DejaVu Sans (see `assets/DejaVuSans-LICENSE.txt`).
static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// The family every text style uses; also plotters' own default, so its defaults find it.
pub(crate) const FAMILY: &str = "sans-serif";

pub(crate) type Area<'a> = DrawingArea<Canvas<'a>, Shift>;
pub(crate) type DrawResult = Result<(), Box<dyn std::error::Error>>;

pub(crate) const BACKGROUND: RGBColor = WHITE;
pub(crate) const USED: RGBColor = RGBColor(31, 119, 180);
pub(crate) const REJECTED: RGBColor = RGBColor(214, 39, 40);
pub(crate) const GRID: RGBColor = RGBColor(225, 225, 225);
pub(crate) const NOTE: RGBColor = RGBColor(110, 110, 110);

/// Values beyond this magnitude are treated like non-finite ones: plotters cannot lay out an
/// axis whose span overflows.
const LARGEST: f64 = 1e100;

/// A value that can go on a chart.
pub(crate) fn usable(v: f64) -> bool {
    v.is_finite() && v.abs() <= LARGEST
}

/// The embedded font, registered with plotters (which measures text with it) and parsed for
/// [`Canvas`] (which draws it).
fn font() -> Result<&'static ab_glyph::FontRef<'static>, String> {
    static PARSED: OnceLock<Option<ab_glyph::FontRef<'static>>> = OnceLock::new();
    PARSED
        .get_or_init(|| {
            let registered =
                plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_ok();
            let parsed = ab_glyph::FontRef::try_from_slice(FONT).ok();
            parsed.filter(|_| registered)
        })
        .as_ref()
        .ok_or_else(|| "the embedded font could not be loaded".to_string())
}

/// Checks the size, renders with `draw` into a white RGB buffer, encodes it as PNG and writes
/// it atomically to `path`. A panic inside plotters becomes [`PlotError::Draw`].
pub(crate) fn render(
    path: &Path,
    size: Size,
    draw: impl FnOnce(&Area<'_>, &Theme) -> DrawResult,
) -> Result<(), PlotError> {
    let sides = Size::MIN_SIDE..=Size::MAX_SIDE;
    if !sides.contains(&size.width) || !sides.contains(&size.height) {
        return Err(PlotError::InvalidSize {
            path: path.to_path_buf(),
            width: size.width,
            height: size.height,
        });
    }
    let draw_error = |reason: String| PlotError::Draw {
        path: path.to_path_buf(),
        reason,
    };
    let font = font().map_err(draw_error)?;

    let (w, h) = (size.width, size.height);
    let mut buffer = vec![255u8; w as usize * h as usize * 3];
    let theme = Theme::for_size(size);
    let drawn = catch_unwind(AssertUnwindSafe(|| -> DrawResult {
        let bitmap = BitMapBackend::with_buffer(&mut buffer, (w, h));
        let root = Canvas::new(bitmap, font).into_drawing_area();
        root.fill(&BACKGROUND)?;
        draw(&root, &theme)?;
        root.present()?;
        Ok(())
    }));
    match drawn {
        Ok(Ok(())) => {}
        Ok(Err(e)) => return Err(draw_error(e.to_string())),
        Err(panic) => {
            let what = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".to_string());
            return Err(draw_error(format!("plotters panicked: {what}")));
        }
    }

    let mut png = Vec::new();
    PngEncoder::new(&mut png)
        .write_image(&buffer, w, h, ExtendedColorType::Rgb8)
        .map_err(|source| PlotError::Encode {
            path: path.to_path_buf(),
            source,
        })?;
    sitecast_output::write_bytes(path, &png).map_err(|source| PlotError::Write {
        path: path.to_path_buf(),
        source,
    })
}

/// Text sizes and spacing scaled to the chart size.
pub(crate) struct Theme {
    /// Axis descriptions and legend, pixels.
    pub label: f64,
    /// Tick labels, pixels.
    pub tick: f64,
    /// Title, pixels.
    pub title: f64,
    /// Margin around the plot, pixels.
    pub margin: u32,
    /// Line width of series, pixels.
    pub line: u32,
}

impl Theme {
    fn for_size(size: Size) -> Self {
        let side = size.width.min(size.height) as f64;
        let label = (side / 38.0).clamp(10.0, 32.0);
        Theme {
            label,
            tick: (label * 0.85).max(9.0),
            title: label * 1.3,
            margin: (label * 0.8).round() as u32,
            line: ((side / 400.0).round() as u32).clamp(1, 4),
        }
    }

    pub fn label_font(&self) -> TextStyle<'static> {
        TextStyle::from((FAMILY, self.label).into_font())
    }

    pub fn tick_font(&self) -> TextStyle<'static> {
        TextStyle::from((FAMILY, self.tick).into_font())
    }

    /// Width of the y label area: tick labels of `chars` characters plus the description.
    pub fn y_label_area(&self, chars: usize) -> u32 {
        (self.tick * 0.62 * chars.max(3) as f64 + self.label * 1.6 + 8.0).round() as u32
    }

    /// Height of the x label area: tick labels plus the description.
    pub fn x_label_area(&self) -> u32 {
        (self.tick * 1.4 + self.label * 1.6 + 6.0).round() as u32
    }
}

/// Draws the title (if any) and returns the area below it.
pub(crate) fn titled<'a>(
    root: &Area<'a>,
    theme: &Theme,
    title: &str,
) -> Result<Area<'a>, Box<dyn std::error::Error>> {
    if title.trim().is_empty() {
        return Ok(root.clone());
    }
    Ok(root.titled(title, (FAMILY, theme.title))?)
}

/// Smallest and largest of the values, if there are any.
/// Splits a polyline into runs of the points `keep` accepts (a rejected point breaks the
/// line); returns the runs and how many points were rejected.
pub(crate) fn usable_runs(
    points: &[(f64, f64)],
    keep: impl Fn(f64, f64) -> bool,
) -> (Vec<Vec<(f64, f64)>>, usize) {
    let mut runs = Vec::new();
    let mut run = Vec::new();
    let mut rejected = 0;
    for &(x, y) in points {
        if keep(x, y) {
            run.push((x, y));
        } else {
            rejected += 1;
            if !run.is_empty() {
                runs.push(std::mem::take(&mut run));
            }
        }
    }
    if !run.is_empty() {
        runs.push(run);
    }
    (runs, rejected)
}

pub(crate) fn span(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    values.into_iter().fold(None, |acc, v| match acc {
        None => Some((v, v)),
        Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
    })
}

/// A linear axis range around `lo..hi`, padded by `frac` of the span on each side; a span
/// that is (nearly) zero is widened.
pub(crate) fn pad_linear((lo, hi): (f64, f64), frac: f64) -> (f64, f64) {
    let magnitude = lo.abs().max(hi.abs());
    if hi - lo <= magnitude * 1e-9 {
        let d = if magnitude == 0.0 {
            1.0
        } else {
            magnitude * 0.1
        };
        return (lo - d, hi + d);
    }
    let d = (hi - lo) * frac;
    (lo - d, hi + d)
}

/// A logarithmic axis range around `lo..hi` (both > 0), padded by `frac` of the span in
/// decades. A span under two decades is widened to whole decades, so that the axis has labels
/// (plotters labels powers of ten only).
pub(crate) fn pad_log((lo, hi): (f64, f64), frac: f64) -> (f64, f64) {
    let (l0, l1) = (lo.log10(), hi.log10());
    if l1 - l0 < 2.0 {
        let (d0, mut d1) = (l0.floor(), l1.ceil());
        if d1 <= d0 {
            d1 = d0 + 1.0;
        }
        return (10f64.powf(d0), 10f64.powf(d1));
    }
    let d = (l1 - l0) * frac;
    (10f64.powf(l0 - d), 10f64.powf(l1 + d))
}

/// A tick label: round numbers without trailing zeros, scientific notation for very large or
/// small magnitudes.
pub(crate) fn fmt_tick(v: f64) -> String {
    let a = v.abs();
    if a < 1e-12 {
        return "0".to_string();
    }
    if !(1e-3..1e6).contains(&a) {
        let s = format!("{v:.2e}");
        // "1.50e3" -> "1.5e3"
        return match s.split_once('e') {
            Some((m, e)) => {
                let m = trim_zeros(m);
                format!("{m}e{e}")
            }
            None => s,
        };
    }
    trim_zeros(&format!("{v:.6}")).to_string()
}

/// A value shown in a legend: three significant digits.
pub(crate) fn fmt_value(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        return "0".to_string();
    }
    if !(1e-3..1e6).contains(&a) {
        return fmt_tick(v);
    }
    let decimals = (2 - a.log10().floor() as i32).max(0) as usize;
    trim_zeros(&format!("{v:.decimals$}")).to_string()
}

fn trim_zeros(s: &str) -> &str {
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.')
    } else {
        s
    }
}

/// The longest tick label on an axis over `lo..hi`, in characters (for sizing label areas).
pub(crate) fn tick_chars(lo: f64, hi: f64) -> usize {
    let step = (hi - lo) / 10.0;
    let mut longest = 0;
    for i in 0..=10 {
        let v = lo + step * i as f64;
        let rounded = if step > 0.0 {
            let unit = 10f64.powf(step.log10().floor());
            (v / unit).round() * unit
        } else {
            v
        };
        longest = longest.max(fmt_tick(rounded).chars().count());
    }
    longest
}

/// "3 non-finite values skipped" and similar, in small grey type at the bottom left.
pub(crate) fn draw_note(root: &Area<'_>, theme: &Theme, note: &str) -> DrawResult {
    if note.is_empty() {
        return Ok(());
    }
    let (_, h) = root.dim_in_pixel();
    let style = (FAMILY, theme.tick)
        .into_text_style(root)
        .color(&NOTE)
        .pos(Pos::new(HPos::Left, VPos::Bottom));
    root.draw_text(note, &style, (theme.margin as i32, h as i32 - 3))?;
    Ok(())
}

/// The note for `count` skipped values, e.g. "2 points skipped (not finite)".
pub(crate) fn skipped_note(count: usize, what: &str, why: &str) -> String {
    match count {
        0 => String::new(),
        1 => format!("1 {what} skipped ({why})"),
        n => format!("{n} {what}s skipped ({why})"),
    }
}

/// "no data" in the middle of a plotting area.
pub(crate) fn draw_no_data<DB: DrawingBackend, CT: CoordTranslate>(
    area: &DrawingArea<DB, CT>,
    theme: &Theme,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let (w, h) = area.dim_in_pixel();
    let style = (FAMILY, theme.title)
        .into_text_style(area)
        .color(&NOTE)
        .pos(Pos::new(HPos::Center, VPos::Center));
    area.strip_coord_spec()
        .draw_text("no data", &style, (w as i32 / 2, h as i32 / 2))
}

/// An empty chart (axes over 0..1 and "no data") for inputs with nothing to draw.
pub(crate) fn draw_empty(body: &Area<'_>, theme: &Theme, x_desc: &str, y_desc: &str) -> DrawResult {
    let mut chart = ChartBuilder::on(body)
        .margin(theme.margin)
        .x_label_area_size(theme.x_label_area())
        .y_label_area_size(theme.y_label_area(3))
        .build_cartesian_2d(0f64..1f64, 0f64..1f64)?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .x_label_formatter(&|v| fmt_tick(*v))
        .y_label_formatter(&|v| fmt_tick(*v))
        .label_style(theme.tick_font())
        .axis_desc_style(theme.label_font())
        .bold_line_style(GRID)
        .max_light_lines(0)
        .draw()?;
    draw_no_data(chart.plotting_area(), theme)?;
    Ok(())
}

/// Clips the segment `a`–`b` to the rectangle `x` × `y` (Liang–Barsky).
pub(crate) fn clip_segment(
    a: (f64, f64),
    b: (f64, f64),
    x: (f64, f64),
    y: (f64, f64),
) -> Option<((f64, f64), (f64, f64))> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let mut t0 = 0.0f64;
    let mut t1 = 1.0f64;
    for (p, q) in [
        (-dx, a.0 - x.0),
        (dx, x.1 - a.0),
        (-dy, a.1 - y.0),
        (dy, y.1 - a.1),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
            if t0 > t1 {
                return None;
            }
        }
    }
    Some((
        (a.0 + t0 * dx, a.1 + t0 * dy),
        (a.0 + t1 * dx, a.1 + t1 * dy),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_short() {
        assert_eq!(fmt_tick(0.30000000000000004), "0.3");
        assert_eq!(fmt_tick(100.0), "100");
        assert_eq!(fmt_tick(-2.5), "-2.5");
        assert_eq!(fmt_tick(1e-15), "0");
        assert_eq!(fmt_tick(1.5e7), "1.5e7");
        assert_eq!(fmt_tick(2e-5), "2e-5");
        assert_eq!(fmt_value(0.42345), "0.423");
        assert_eq!(fmt_value(12.0), "12");
        assert_eq!(fmt_value(1234.6), "1235");
    }

    #[test]
    fn ranges_are_padded() {
        assert_eq!(pad_linear((0.0, 0.0), 0.05), (-1.0, 1.0));
        assert_eq!(pad_linear((5.0, 5.0), 0.05), (4.5, 5.5));
        assert_eq!(pad_linear((0.0, 10.0), 0.1), (-1.0, 11.0));
        assert_eq!(pad_log((10.0, 10.0), 0.05), (10.0, 100.0));
        assert_eq!(pad_log((2.0, 4.0), 0.05), (1.0, 10.0));
        assert_eq!(pad_log((0.2, 15.0), 0.05), (0.1, 100.0));
        let (lo, hi) = pad_log((1.0, 1000.0), 0.05);
        assert!((lo.log10() + 0.15).abs() < 1e-9 && (hi.log10() - 3.15).abs() < 1e-9);
        assert_eq!(span([3.0, -1.0, 2.0]), Some((-1.0, 3.0)));
        assert_eq!(span([]), None);
    }

    #[test]
    fn segments_are_clipped_to_the_box() {
        let b = ((0.0, 10.0), (0.0, 10.0));
        let ((x0, y0), (x1, y1)) = clip_segment((5.0, 5.0), (15.0, 5.0), b.0, b.1).unwrap();
        assert_eq!((x0, y0, x1, y1), (5.0, 5.0, 10.0, 5.0));
        assert!(clip_segment((11.0, 0.0), (12.0, 5.0), b.0, b.1).is_none());
        assert_eq!(
            clip_segment((1.0, 1.0), (2.0, 2.0), b.0, b.1),
            Some(((1.0, 1.0), (2.0, 2.0)))
        );
    }
}
