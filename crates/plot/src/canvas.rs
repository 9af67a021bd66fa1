//! The drawing backend: plotters' bitmap backend with text drawn here.
//!
//! plotters' own ab_glyph text renderer (0.3.7) places each glyph by its bounding box rather
//! than by its bearings and the baseline, so descenders sit on the baseline and letters
//! overlap ("jpg" reads "pg"). Text is drawn here instead, glyph by glyph on a common baseline
//! with ab_glyph; plotters still measures text (for legends and titles) with the same font, so
//! layouts agree. Everything else goes to [`BitMapBackend`].

use ab_glyph::{Font, FontRef, ScaleFont};
use plotters::prelude::BitMapBackend;
use plotters_backend::text_anchor::{HPos, VPos};
use plotters_backend::{
    BackendColor, BackendCoord, BackendStyle, BackendTextStyle, DrawingBackend, DrawingErrorKind,
};
use plotters_bitmap::BitMapBackendError;

pub(crate) struct Canvas<'a> {
    inner: BitMapBackend<'a>,
    font: &'a FontRef<'static>,
}

impl<'a> Canvas<'a> {
    pub fn new(inner: BitMapBackend<'a>, font: &'a FontRef<'static>) -> Self {
        Canvas { inner, font }
    }
}

type Result<T = ()> = std::result::Result<T, DrawingErrorKind<BitMapBackendError>>;

impl DrawingBackend for Canvas<'_> {
    type ErrorType = BitMapBackendError;

    fn get_size(&self) -> (u32, u32) {
        self.inner.get_size()
    }

    fn ensure_prepared(&mut self) -> Result {
        self.inner.ensure_prepared()
    }

    fn present(&mut self) -> Result {
        self.inner.present()
    }

    fn draw_pixel(&mut self, point: BackendCoord, color: BackendColor) -> Result {
        self.inner.draw_pixel(point, color)
    }

    fn draw_line<S: BackendStyle>(
        &mut self,
        from: BackendCoord,
        to: BackendCoord,
        style: &S,
    ) -> Result {
        self.inner.draw_line(from, to, style)
    }

    fn draw_rect<S: BackendStyle>(
        &mut self,
        upper_left: BackendCoord,
        bottom_right: BackendCoord,
        style: &S,
        fill: bool,
    ) -> Result {
        self.inner.draw_rect(upper_left, bottom_right, style, fill)
    }

    fn draw_path<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        path: I,
        style: &S,
    ) -> Result {
        self.inner.draw_path(path, style)
    }

    fn draw_circle<S: BackendStyle>(
        &mut self,
        center: BackendCoord,
        radius: u32,
        style: &S,
        fill: bool,
    ) -> Result {
        self.inner.draw_circle(center, radius, style, fill)
    }

    fn fill_polygon<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        vert: I,
        style: &S,
    ) -> Result {
        self.inner.fill_polygon(vert, style)
    }

    fn blit_bitmap(&mut self, pos: BackendCoord, size: (u32, u32), src: &[u8]) -> Result {
        self.inner.blit_bitmap(pos, size, src)
    }

    fn draw_text<S: BackendTextStyle>(
        &mut self,
        text: &str,
        style: &S,
        pos: BackendCoord,
    ) -> Result {
        let colour = style.color();
        if colour.alpha == 0.0 || text.is_empty() {
            return Ok(());
        }
        let px = style.size() as f32;
        let font = self.font.as_scaled(px);

        // Lay out along a baseline at y = 0, starting at x = 0.
        let mut glyphs = Vec::with_capacity(text.len());
        let mut pen = 0f32;
        let mut previous = None;
        for c in text.chars() {
            let id = font.glyph_id(c);
            if let Some(p) = previous {
                pen += font.kern(p, id);
            }
            glyphs.push(id.with_scale_and_position(px, ab_glyph::point(pen, 0.0)));
            pen += font.h_advance(id);
            previous = Some(id);
        }

        // Anchor: the box plotters measures is `pen` wide and px / 1.24 high; digits and
        // capitals are centred in it vertically.
        let height = px / 1.24;
        let cap = font.ascent() * 0.75;
        let anchor = style.anchor();
        let dx = match anchor.h_pos {
            HPos::Left => 0.0,
            HPos::Center => -pen / 2.0,
            HPos::Right => -pen,
        };
        let centre_y = match anchor.v_pos {
            VPos::Top => height / 2.0,
            VPos::Center => 0.0,
            VPos::Bottom => -height / 2.0,
        };
        let baseline = centre_y + cap / 2.0;

        let transform = style.transform();
        let (w, h) = self.get_size();
        let mut result = Ok(());
        for glyph in glyphs {
            let Some(outline) = self.font.outline_glyph(glyph) else {
                continue; // a space
            };
            let bounds = outline.px_bounds();
            outline.draw(|x, y, coverage| {
                if result.is_err() || coverage <= 0.0 {
                    return;
                }
                let gx = (bounds.min.x + x as f32 + dx).round() as i32;
                let gy = (bounds.min.y + y as f32 + baseline).round() as i32;
                let (tx, ty) = transform.transform(gx, gy);
                let (x, y) = (pos.0 + tx, pos.1 + ty);
                if x >= 0 && y >= 0 && (x as u32) < w && (y as u32) < h {
                    let c = BackendColor {
                        alpha: colour.alpha * coverage.min(1.0) as f64,
                        rgb: colour.rgb,
                    };
                    result = self.inner.draw_pixel((x, y), c);
                }
            });
            std::mem::replace(&mut result, Ok(()))?;
        }
        Ok(())
    }
}
