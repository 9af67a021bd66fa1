//! The descriptor's scale: the image, and the maps its weights are built from, averaged over
//! blocks of s × s pixels before the Sobel gradient.
//!
//! In dense fog the scene's gradient energy sinks under the camera's noise energy at full
//! resolution (on `../shared/validation/site-b`, m²/f² ≈ 1 at V = 50 m: the scene contrast is
//! a difference of two nearly equal numbers). Averaging s × s pixels divides the variance of
//! white noise by s², while surfaces many pixels wide keep most of their contrast, so fog
//! stays measurable to smaller V. The noise model stays exact at every scale: the noise
//! energy is measured on the sky of the same averaged image, with the same operator
//! (`docs/contrast-descriptor.md`). Averages are taken of linear intensities (after gamma),
//! which is what a larger pixel of the same sensor would have collected.

use super::Image;

/// The block sizes a calibration chooses among (see `sitecast visibility calibrate --scale`).
pub const SCALES: [usize; 3] = [1, 2, 4];

/// The averaged image is at least this many pixels wide, or the scale is not offered: the
/// noise is measured on sky tiles of [`super::NOISE_TILE`] averaged pixels.
pub const MIN_SCALED_WIDTH: usize = 128;

/// The scales of [`SCALES`] an image `width` pixels wide can be averaged at.
pub fn scales_for(width: usize) -> Vec<usize> {
    SCALES
        .iter()
        .copied()
        .filter(|&s| s == 1 || width / s >= MIN_SCALED_WIDTH)
        .collect()
}

/// The size of an image of `width` × `height` pixels averaged over blocks of `scale`²: the
/// last `width % scale` columns and `height % scale` rows are left out.
pub fn scaled_size(width: usize, height: usize, scale: usize) -> (usize, usize) {
    (width / scale, height / scale)
}

/// The per-pixel maps of a camera (Lambertian confidence, range, sky mask) at a scale.
#[derive(Debug, Clone, PartialEq)]
pub struct ScaledMaps {
    /// Width, averaged pixels.
    pub width: usize,
    /// Height, averaged pixels.
    pub height: usize,
    /// The mean confidence of the block (NaN counts 0: no evidence of a Lambertian surface).
    pub lambertian: Vec<f32>,
    /// The mean range of the block, metres; NaN when any of its pixels has no surface.
    pub range: Vec<f32>,
    /// Whether every pixel of the block is sky.
    pub sky: Vec<bool>,
}

/// The maps of a `width` × `height` camera averaged over blocks of `scale`² pixels. A block
/// straddling the skyline is neither sky nor surface, so it measures neither the noise nor
/// the scene (as the full-scale skyline pixels do not).
pub fn scale_maps(
    width: usize,
    height: usize,
    scale: usize,
    lambertian: &[f32],
    range: &[f32],
    sky: &[bool],
) -> ScaledMaps {
    let (w, h) = scaled_size(width, height, scale);
    let mut out = ScaledMaps {
        width: w,
        height: h,
        lambertian: vec![0.0; w * h],
        range: vec![0.0; w * h],
        sky: vec![true; w * h],
    };
    let area = (scale * scale) as f64;
    for by in 0..h {
        for bx in 0..w {
            let (mut r, mut d) = (0.0f64, 0.0f64);
            let mut all_sky = true;
            for y in by * scale..(by + 1) * scale {
                for x in bx * scale..(bx + 1) * scale {
                    let i = y * width + x;
                    if lambertian[i].is_finite() {
                        r += f64::from(lambertian[i]);
                    }
                    d += f64::from(range[i]);
                    all_sky &= sky[i];
                }
            }
            let b = by * w + bx;
            out.lambertian[b] = (r / area) as f32;
            // A NaN range anywhere in the block makes the sum NaN.
            out.range[b] = (d / area) as f32;
            out.sky[b] = all_sky;
        }
    }
    out
}

/// Unit surface normals of a `width` × `height` camera averaged over blocks of `scale`²
/// pixels and renormalised; NaN where any pixel of the block has none.
pub fn scale_normals(
    width: usize,
    height: usize,
    scale: usize,
    normals: &[[f32; 3]],
) -> Vec<[f32; 3]> {
    let (w, h) = scaled_size(width, height, scale);
    let mut out = vec![[f32::NAN; 3]; w * h];
    for by in 0..h {
        for bx in 0..w {
            let mut sum = [0.0f32; 3];
            for y in by * scale..(by + 1) * scale {
                for n in &normals[y * width + bx * scale..y * width + (bx + 1) * scale] {
                    for (s, v) in sum.iter_mut().zip(n) {
                        *s += v;
                    }
                }
            }
            let norm = sum.iter().map(|v| v * v).sum::<f32>().sqrt();
            if norm > 0.0 && norm.is_finite() {
                out[by * w + bx] = sum.map(|v| v / norm);
            }
        }
    }
    out
}

/// A rectangle `[x0, y0, x1, y1)` of image pixels in averaged pixels: the blocks wholly
/// inside it; `None` when none is.
pub fn scale_region([x0, y0, x1, y1]: [usize; 4], scale: usize) -> Option<[usize; 4]> {
    let r = [
        x0.div_ceil(scale),
        y0.div_ceil(scale),
        x1 / scale,
        y1 / scale,
    ];
    (r[0] < r[2] && r[1] < r[3]).then_some(r)
}

/// `image` (`width` × `height` pixels) averaged over blocks of `scale`², in linear fractions
/// of full scale, row-major. A block holding a pixel at or above `limit` (row units) is set to
/// 1, full scale: a saturated block, which the descriptor then leaves out with its neighbours.
pub(super) fn scale_image(
    image: &Image<'_>,
    width: usize,
    height: usize,
    scale: usize,
    limit: Option<f32>,
) -> Vec<f32> {
    let mut out = Vec::new();
    scale_image_into(image, width, height, scale, limit, &mut out);
    out
}

/// [`scale_image`] into `out` (resized), so that a thread estimating a series reuses one
/// buffer: a fresh one is page-faulted and cleared on every image.
pub(super) fn scale_image_into(
    image: &Image<'_>,
    width: usize,
    height: usize,
    scale: usize,
    limit: Option<f32>,
    out: &mut Vec<f32>,
) {
    let (w, h) = scaled_size(width, height, scale);
    out.resize(w * h, 0.0);
    if w == 0 {
        return;
    }
    // Row units to linear fractions of full scale, and the block's mean.
    let unit = 1.0 / (image.full_scale() * (scale * scale) as f32);
    if let Some(levels) = image.linear_bytes() {
        scale_bytes(levels, width, w, scale, limit, unit, out);
        return;
    }
    let mut row = vec![0.0f32; width];
    // Per image column: the sum and the brightest value of the block row's pixels, each a
    // contiguous pass the compiler vectorises; blocks are then summed across their columns.
    let (mut column_sum, mut column_peak) = (vec![0.0f32; width], vec![0.0f32; width]);
    for (by, block_row) in out.chunks_exact_mut(w).enumerate() {
        for (k, y) in (by * scale..(by + 1) * scale).enumerate() {
            if k == 0 {
                image.read(y * width, &mut column_sum);
                column_peak.copy_from_slice(&column_sum);
                continue;
            }
            image.read(y * width, &mut row);
            for ((sum, peak), &v) in column_sum.iter_mut().zip(&mut column_peak).zip(&row) {
                // Sums of up to 16 levels of 16 bits are exact in f32.
                *sum += v;
                *peak = peak.max(v);
            }
        }
        let blocks = column_sum
            .chunks_exact(scale)
            .zip(column_peak.chunks_exact(scale));
        for (value, (sums, peaks)) in block_row.iter_mut().zip(blocks) {
            let clipped = limit.is_some_and(|l| peaks.iter().any(|&p| p >= l));
            *value = if clipped {
                1.0
            } else {
                sums.iter().sum::<f32>() * unit
            };
        }
    }
}

/// [`scale_image`] of 8-bit levels that are their own row values (γ = 1, the cameras' case):
/// the same sums in 16-bit integers (16 levels of 255 fit), 16 or 32 columns to an
/// instruction, and the block rows' peaks as bytes.
fn scale_bytes(
    levels: &[u8],
    width: usize,
    w: usize,
    scale: usize,
    limit: Option<f32>,
    unit: f32,
    out: &mut [f32],
) {
    // A level is at or above the limit (row units = levels) from this level up.
    let clip = limit.map(|l| l.max(0.0).ceil().min(256.0) as u16);
    let mut column_sum = vec![0u16; width];
    let mut column_peak = vec![0u8; if clip.is_some() { width } else { 0 }];
    let mut block_sum = vec![0u16; w];
    for (by, block_row) in out.chunks_exact_mut(w).enumerate() {
        column_sum.fill(0);
        column_peak.fill(0);
        for y in by * scale..(by + 1) * scale {
            let row = &levels[y * width..(y + 1) * width];
            for (sum, &v) in column_sum.iter_mut().zip(row) {
                *sum += u16::from(v);
            }
            for (peak, &v) in column_peak.iter_mut().zip(row) {
                *peak = (*peak).max(v);
            }
        }
        // Across each block's columns, one column offset at a time (a strided pass each).
        block_sum.fill(0);
        for k in 0..scale {
            for (b, &c) in block_sum
                .iter_mut()
                .zip(column_sum[k..].iter().step_by(scale))
            {
                *b += c;
            }
        }
        for (value, &sum) in block_row.iter_mut().zip(&block_sum) {
            *value = f32::from(sum) * unit;
        }
        if let Some(c) = clip {
            for (value, peaks) in block_row.iter_mut().zip(column_peak.chunks_exact(scale)) {
                if peaks.iter().any(|&p| u16::from(p) >= c) {
                    *value = 1.0;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::series::LuminanceLevels;

    #[test]
    fn blocks_average_linear_intensity_and_saturated_blocks_are_full_scale() {
        // 5 × 4 8-bit image, scale 2: a 2 × 2 result, the last column left out.
        let values: Vec<u8> = vec![
            10, 20, 30, 40, 99, //
            30, 40, 50, 60, 99, //
            0, 0, 250, 255, 99, //
            0, 4, 250, 250, 99,
        ];
        let levels = LuminanceLevels::Eight {
            width: 5,
            height: 4,
            values,
        };
        let linear = Image::levels(&levels, 1.0);
        let binned = scale_image(&linear, 5, 4, 2, None);
        let expect = [25.0, 45.0, 1.0, 251.25].map(|v: f32| v / 255.0);
        for (b, e) in binned.iter().zip(expect) {
            assert!((b - e).abs() < 1e-7, "{binned:?}");
        }
        // The byte path (used here) and the f32 path of linear values give the same blocks.
        let linear_values: Vec<f32> = [
            10u8, 20, 30, 40, 99, 30, 40, 50, 60, 99, 0, 0, 250, 255, 99, 0, 4, 250, 250, 99,
        ]
        .iter()
        .map(|&v| f32::from(v) / 255.0)
        .collect();
        let via_f32 = scale_image(&Image::linear(&linear_values), 5, 4, 2, None);
        for (a, b) in binned.iter().zip(&via_f32) {
            assert!((a - b).abs() < 1e-7, "{binned:?} vs {via_f32:?}");
        }
        // With a clip at 255 the bottom-right block is saturated.
        let clipped = scale_image(&linear, 5, 4, 2, Some(linear.saturation_limit(1.0)));
        assert_eq!(clipped[3], 1.0);
        assert_eq!(clipped[..3], binned[..3]);
        // γ = 2: the mean of the linearised levels, not of the levels.
        let gamma = Image::levels(&levels, 2.0);
        let g = scale_image(&gamma, 5, 4, 2, None);
        let mean = [10.0f32, 20.0, 30.0, 40.0]
            .iter()
            .map(|l| (l / 255.0).powi(2))
            .sum::<f32>()
            / 4.0;
        assert!((g[0] - mean).abs() < 1e-6);
    }

    #[test]
    fn maps_keep_a_block_only_when_it_is_wholly_sky_or_wholly_surface() {
        let (w, h) = (4, 4);
        // Sky on the top row only: no averaged block is wholly sky, the top ones have a pixel
        // without surface.
        let sky: Vec<bool> = (0..w * h).map(|i| i < w).collect();
        let range: Vec<f32> = (0..w * h)
            .map(|i| if i < w { f32::NAN } else { 100.0 + i as f32 })
            .collect();
        let mut lambertian = vec![0.5f32; w * h];
        lambertian[15] = f32::NAN;
        let m = scale_maps(w, h, 2, &lambertian, &range, &sky);
        assert_eq!((m.width, m.height), (2, 2));
        assert_eq!(m.sky, vec![false; 4]);
        assert!(m.range[0].is_nan() && m.range[1].is_nan());
        assert_eq!(m.range[2], 100.0 + (8.0 + 9.0 + 12.0 + 13.0) / 4.0);
        assert_eq!(m.lambertian[3], 0.375);
        let mut normals = vec![[0.0, 0.0, 1.0f32]; w * h];
        normals[1] = [1.0, 0.0, 0.0];
        normals[15] = [f32::NAN; 3];
        let n = scale_normals(w, h, 2, &normals);
        let s = 1.0 / 10f32.sqrt();
        assert!((n[0][0] - s).abs() < 1e-6 && (n[0][2] - 3.0 * s).abs() < 1e-6);
        assert!(n[3][0].is_nan() && n[1] == [0.0, 0.0, 1.0]);
        assert_eq!(scale_region([1, 0, 4, 4], 2), Some([1, 0, 2, 2]));
        assert_eq!(scale_region([1, 0, 3, 4], 2), None);
        assert_eq!(scales_for(640), vec![1, 2, 4]);
        assert_eq!(scales_for(300), vec![1, 2]);
    }
}
