//! Synthetic photographs of the calibration chessboard, for testing detection and calibration.
//!
//! # The printed board
//!
//! A [`Target`] with `inner_corners = [cols, rows]` and square side `s` is printed as a
//! (cols + 1) × (rows + 1)-square chessboard whose inner corners are exactly the target's
//! corners: in the target frame (origin at inner corner (row 0, col 0), x along the columns,
//! y along the rows) the squares cover x ∈ [−s, cols·s], y ∈ [−s, rows·s]. Square (i, j)
//! (i = column index from 0 at x = −s, j = row index from 0 at y = −s) is **black when i + j is
//! even**, so the square diagonally before corner (row 0, col 0) is black, and all four corner
//! squares are black when cols and rows are both even (odd square counts, e.g. the common 8×6
//! board). Around it runs a white margin one square wide, as on a real print; beyond that is the
//! background. Albedos: black 0.08, white 0.85.
//!
//! # Image formation
//!
//! For every pixel (centre at integer coordinates, as everywhere in sitecast) the renderer
//! averages N × N sub-samples (`supersampling`), one in each cell of an N × N grid over the
//! pixel's footprint, shifted within its cell so that the N² samples have distinct abscissae
//! and ordinates (the "N-rooks" layout: a regular grid would quantise the position of edges
//! parallel to the pixel axes to 1/N px, biasing corners by up to 1/(2N) px).
//! Each sample is unprojected **through the camera model with its distortion** to a ray,
//! intersected with the board plane and given the albedo there; rays missing the board see a
//! textured background (smooth value noise in image coordinates, mean `background_dn`).
//! Illumination then multiplies the albedo: a linear ramp across the image (relative amplitude
//! `light_gradient`, direction drawn from the seed) and cos⁴ vignetting scaled so that the
//! farthest image corner loses `vignetting` of its light. The lens blur is a separable Gaussian
//! (`blur_sigma_px`), then Gaussian sensor noise (`noise_sigma_dn`, from a `ChaCha8Rng` seeded
//! with `seed`) is added and the result is mapped linearly (no gamma) to 8 bits with rounding and
//! clamping. A white square under full light gives ≈ 212 DN, a black one ≈ 20 DN.
//!
//! # Speed
//!
//! Unprojection (a Newton inversion of the distortion) is only done inside the board's
//! projected bounding box, and only on the lattice of pixel corners: sub-samples interpolate
//! that lattice bilinearly (the distortion is smooth, so the error is far below 10⁻³ px). A pixel
//! is only super-sampled when its four corners do not all see the same region (black, white or
//! background); every other pixel takes one sample at its centre. A 1920×1080 frame renders in
//! well under a second in release builds.

use image::GrayImage;
use nalgebra::{Isometry3, Matrix3, Point2, Point3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;
use sitecast_calib::detect::gaussian_blur;
use sitecast_calib::views::Target;
use sitecast_camera::CameraModel;

/// Albedo of the black squares.
pub const BLACK_ALBEDO: f64 = 0.08;
/// Albedo of the white squares and of the margin.
pub const WHITE_ALBEDO: f64 = 0.85;
/// Digital number of an albedo of 1 under full light (white paper ≈ 212 DN, leaving headroom
/// for noise before clipping as a well-exposed photo does).
const FULL_SCALE_DN: f64 = 250.0;
/// Relative amplitude of the background texture (± around `background_dn`).
const BACKGROUND_TEXTURE: f64 = 0.35;
/// Cell sizes in pixels of the two octaves of background value noise: low-frequency only, like
/// out-of-focus scenery behind the board.
const BACKGROUND_CELLS_PX: [f64; 2] = [96.0, 24.0];
/// Number of projected points per edge of the board outline when bounding it; edges are curved
/// by the distortion, so the corners alone are not enough.
const OUTLINE_SAMPLES_PER_EDGE: usize = 64;
/// Pixels added around the projected outline's bounding box.
const BOX_MARGIN_PX: f64 = 2.0;

/// How the synthetic photo is degraded; see the [module documentation](self).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoardImageOptions {
    /// Standard deviation of the Gaussian lens blur, pixels (0 = none).
    pub blur_sigma_px: f64,
    /// Standard deviation of the additive sensor noise, digital numbers (0 = none).
    pub noise_sigma_dn: f64,
    /// Relative amplitude of the linear light gradient across the image, in [0, 1]: the darkest
    /// side gets `1 − light_gradient` of the light of the brightest.
    pub light_gradient: f64,
    /// Relative light lost at the farthest image corner through cos⁴ vignetting, in [0, 1].
    pub vignetting: f64,
    /// Mean level of the background under full light, digital numbers.
    pub background_dn: f64,
    /// Seed of the noise, the background texture and the gradient direction.
    pub seed: u64,
    /// Sub-samples per pixel side near the board (1 = none); values below 1 count as 1.
    pub supersampling: u32,
}

impl Default for BoardImageOptions {
    /// Values typical of a field photo: slightly soft, mildly noisy, unevenly lit.
    fn default() -> Self {
        Self {
            blur_sigma_px: 0.8,
            noise_sigma_dn: 2.0,
            light_gradient: 0.3,
            vignetting: 0.25,
            background_dn: 110.0,
            seed: 0,
            supersampling: 4,
        }
    }
}

/// What a sample sees; pixels whose four corners see the same region need a single sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Region {
    Background,
    White,
    Black,
}

/// The board plane as seen from the camera.
struct BoardPlane {
    /// Maps camera normalized coordinates (x/z, y/z, 1) to homogeneous target-frame (x, y, 1);
    /// `None` when the camera centre lies in the board plane (the board is seen edge-on).
    normalized_to_board: Option<Matrix3<f64>>,
    square: f64,
    cols: f64,
    rows: f64,
}

impl BoardPlane {
    fn new(board_to_camera: &Isometry3<f64>, target: &Target) -> Self {
        let r = board_to_camera.rotation.to_rotation_matrix();
        let t = board_to_camera.translation.vector;
        // A target point (x, y, 0) maps to x·r1 + y·r2 + t: the plane's homography.
        let h = Matrix3::from_columns(&[
            r.matrix().column(0).into_owned(),
            r.matrix().column(1).into_owned(),
            t,
        ]);
        Self {
            normalized_to_board: h.try_inverse(),
            square: target.square_size,
            cols: target.inner_corners[0] as f64,
            rows: target.inner_corners[1] as f64,
        }
    }

    /// Region seen along the ray through normalized coordinates `n`.
    fn region(&self, n: [f64; 2]) -> Region {
        let Some(h) = &self.normalized_to_board else {
            return Region::Background;
        };
        let q = h * Vector3::new(n[0], n[1], 1.0);
        // q.z = 1 / depth of the plane point: non-positive means the plane is behind the camera
        // along this ray.
        if q.z <= 0.0 {
            return Region::Background;
        }
        let i = (q.x / q.z / self.square).floor() + 1.0;
        let j = (q.y / q.z / self.square).floor() + 1.0;
        if i < -1.0 || j < -1.0 || i > self.cols + 1.0 || j > self.rows + 1.0 {
            Region::Background
        } else if i < 0.0 || j < 0.0 || i > self.cols || j > self.rows {
            Region::White
        } else if (i + j) % 2.0 == 0.0 {
            Region::Black
        } else {
            Region::White
        }
    }

    /// The target-frame outline of the margin's outer edge, sampled densely.
    fn outline(&self) -> Vec<Point3<f64>> {
        let s = self.square;
        let (x0, x1, y0, y1) = (
            -2.0 * s,
            (self.cols + 1.0) * s,
            -2.0 * s,
            (self.rows + 1.0) * s,
        );
        let n = OUTLINE_SAMPLES_PER_EDGE;
        (0..n)
            .flat_map(|k| {
                let f = k as f64 / n as f64;
                let x = x0 + f * (x1 - x0);
                let y = y0 + f * (y1 - y0);
                [
                    Point3::new(x, y0, 0.0),
                    Point3::new(x1, y, 0.0),
                    Point3::new(x1 + x0 - x, y1, 0.0),
                    Point3::new(x0, y1 + y0 - y, 0.0),
                ]
            })
            .collect()
    }
}

/// Renders a synthetic 8-bit photo of `target` through `model` (distortion included).
///
/// `board_to_camera` is `T_cam_board`: it maps target-frame points to camera-frame points, so
/// the true image of corner k is `model.project(&(board_to_camera * object_points[k]).coords)`.
/// The same inputs always give the same image. See the [module documentation](self) for the
/// board layout and the image formation.
pub fn render_board(
    model: &CameraModel,
    board_to_camera: &Isometry3<f64>,
    target: &Target,
    options: &BoardImageOptions,
) -> GrayImage {
    let (width, height) = (model.width() as usize, model.height() as usize);
    let plane = BoardPlane::new(board_to_camera, target);
    let background = Background::new(options);
    let mut radiance = vec![0.0f32; width * height];

    // Everything outside the board's box sees the background.
    radiance
        .par_chunks_mut(width)
        .enumerate()
        .for_each(|(v, row)| {
            for (u, out) in row.iter_mut().enumerate() {
                *out = background.albedo(u as f64, v as f64) as f32;
            }
        });
    if let Some(bbox) = board_box(model, board_to_camera, &plane) {
        render_box(
            model,
            &plane,
            &background,
            options,
            bbox,
            width,
            &mut radiance,
        );
    }

    let light = Light::new(options, model);
    radiance
        .par_chunks_mut(width)
        .enumerate()
        .for_each(|(v, row)| {
            for (u, out) in row.iter_mut().enumerate() {
                *out = (f64::from(*out) * FULL_SCALE_DN * light.factor(u as f64, v as f64)) as f32;
            }
        });

    let sigma = options.blur_sigma_px.max(0.0);
    if sigma > 0.0 {
        radiance = gaussian_blur(&radiance, width, height, sigma);
    }

    let noise_sigma = options.noise_sigma_dn.max(0.0);
    if noise_sigma > 0.0 {
        // Sequential on purpose: one RNG stream in raster order makes the noise independent of
        // the thread count.
        let normal = Normal::new(0.0f32, noise_sigma as f32).expect("finite sigma ≥ 0");
        let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
        for value in &mut radiance {
            *value += normal.sample(&mut rng);
        }
    }

    let pixels = radiance
        .iter()
        .map(|&dn| dn.round().clamp(0.0, 255.0) as u8)
        .collect();
    GrayImage::from_raw(width as u32, height as u32, pixels).expect("buffer matches the size")
}

/// Inclusive pixel range `[u0, u1] × [v0, v1]` that may see the board.
#[derive(Debug, Clone, Copy)]
struct PixelBox {
    u0: usize,
    u1: usize,
    v0: usize,
    v1: usize,
}

/// Bounding box of the board's projected outline, clipped to the image; the whole image if some
/// of the outline cannot be projected (behind the camera or outside the lens model's valid
/// region), `None` if the board is certainly not in the image.
fn board_box(
    model: &CameraModel,
    board_to_camera: &Isometry3<f64>,
    plane: &BoardPlane,
) -> Option<PixelBox> {
    let (w, h) = (f64::from(model.width()), f64::from(model.height()));
    let whole = PixelBox {
        u0: 0,
        u1: model.width() as usize - 1,
        v0: 0,
        v1: model.height() as usize - 1,
    };
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for p in plane.outline() {
        let Some(px) = model.project(&(board_to_camera * p).coords) else {
            return Some(whole);
        };
        lo = [lo[0].min(px.x), lo[1].min(px.y)];
        hi = [hi[0].max(px.x), hi[1].max(px.y)];
    }
    let (u0, v0) = (lo[0] - BOX_MARGIN_PX, lo[1] - BOX_MARGIN_PX);
    let (u1, v1) = (hi[0] + BOX_MARGIN_PX, hi[1] + BOX_MARGIN_PX);
    if u1 < 0.0 || v1 < 0.0 || u0 > w - 1.0 || v0 > h - 1.0 {
        return None;
    }
    Some(PixelBox {
        u0: u0.max(0.0).floor() as usize,
        u1: u1.min(w - 1.0).ceil() as usize,
        v0: v0.max(0.0).floor() as usize,
        v1: v1.min(h - 1.0).ceil() as usize,
    })
}

/// Renders the albedo of the pixels inside `bbox` into `radiance` (row length `width`).
fn render_box(
    model: &CameraModel,
    plane: &BoardPlane,
    background: &Background,
    options: &BoardImageOptions,
    bbox: PixelBox,
    width: usize,
    radiance: &mut [f32],
) {
    // Lattice of pixel corners: corner (a, b) is at u = u0 + a − 0.5, v = v0 + b − 0.5.
    let lattice_w = bbox.u1 - bbox.u0 + 2;
    let lattice_h = bbox.v1 - bbox.v0 + 2;
    let lattice: Vec<Option<([f64; 2], Region)>> = (0..lattice_h)
        .into_par_iter()
        .flat_map_iter(|b| {
            (0..lattice_w).map(move |a| {
                let pixel = Point2::new((bbox.u0 + a) as f64 - 0.5, (bbox.v0 + b) as f64 - 0.5);
                model.unproject(&pixel).ok().map(|ray| {
                    let n = [ray.x / ray.z, ray.y / ray.z];
                    (n, plane.region(n))
                })
            })
        })
        .collect();

    let n = options.supersampling.max(1) as usize;
    let albedo_of = |region: Region, u: f64, v: f64| match region {
        Region::Background => background.albedo(u, v),
        Region::White => WHITE_ALBEDO,
        Region::Black => BLACK_ALBEDO,
    };
    radiance
        .par_chunks_mut(width)
        .enumerate()
        .skip(bbox.v0)
        .take(bbox.v1 - bbox.v0 + 1)
        .for_each(|(v, row)| {
            let b = v - bbox.v0;
            for (a, out) in row[bbox.u0..=bbox.u1].iter_mut().enumerate() {
                let u = bbox.u0 + a;
                let (uf, vf) = (u as f64, v as f64);
                let corners = [
                    lattice[b * lattice_w + a],
                    lattice[b * lattice_w + a + 1],
                    lattice[(b + 1) * lattice_w + a],
                    lattice[(b + 1) * lattice_w + a + 1],
                ];
                let value = match corners {
                    [Some((_, r00)), Some((_, r10)), Some((_, r01)), Some((_, r11))]
                        if r00 == r10 && r00 == r01 && r00 == r11 =>
                    {
                        albedo_of(r00, uf, vf)
                    }
                    [Some((n00, _)), Some((n10, _)), Some((n01, _)), Some((n11, _))] => {
                        let mut sum = 0.0;
                        for sy in 0..n {
                            for sx in 0..n {
                                // One sample per cell of the N × N grid, offset inside its cell
                                // so that all N² abscissae (and ordinates) differ: an edge
                                // along a pixel axis is then located to 1/N² px, not 1/N.
                                let fx = (sx as f64 + (sy as f64 + 0.5) / n as f64) / n as f64;
                                let fy = (sy as f64 + (sx as f64 + 0.5) / n as f64) / n as f64;
                                let lerp = |k: usize| {
                                    let top = n00[k] + fx * (n10[k] - n00[k]);
                                    let bottom = n01[k] + fx * (n11[k] - n01[k]);
                                    top + fy * (bottom - top)
                                };
                                sum += albedo_of(plane.region([lerp(0), lerp(1)]), uf, vf);
                            }
                        }
                        sum / (n * n) as f64
                    }
                    // Part of the footprint cannot be unprojected (beyond the lens model's valid
                    // region): take the pixel centre alone, or the background.
                    _ => match model.unproject(&Point2::new(uf, vf)) {
                        Ok(ray) => albedo_of(plane.region([ray.x / ray.z, ray.y / ray.z]), uf, vf),
                        Err(_) => background.albedo(uf, vf),
                    },
                };
                *out = value as f32;
            }
        });
}

/// Textured background: two octaves of smooth value noise in image coordinates.
struct Background {
    mean: f64,
    seed: u64,
}

impl Background {
    fn new(options: &BoardImageOptions) -> Self {
        Self {
            mean: options.background_dn.max(0.0) / FULL_SCALE_DN,
            seed: options.seed,
        }
    }

    /// Albedo (relative to full scale) at pixel (u, v).
    fn albedo(&self, u: f64, v: f64) -> f64 {
        let coarse = value_noise(
            u / BACKGROUND_CELLS_PX[0],
            v / BACKGROUND_CELLS_PX[0],
            self.seed,
        );
        let fine = value_noise(
            u / BACKGROUND_CELLS_PX[1],
            v / BACKGROUND_CELLS_PX[1],
            self.seed ^ 0x9e37_79b9_7f4a_7c15,
        );
        self.mean * (1.0 + BACKGROUND_TEXTURE * (0.7 * coarse + 0.3 * fine))
    }
}

/// Smoothly interpolated lattice noise in [−1, 1] (smoothstep between hashed lattice values).
fn value_noise(x: f64, y: f64, seed: u64) -> f64 {
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let smooth = |t: f64| t * t * (3.0 - 2.0 * t);
    let (sx, sy) = (smooth(fx), smooth(fy));
    let at = |dx: f64, dy: f64| lattice_value((x0 + dx) as i64, (y0 + dy) as i64, seed);
    let top = at(0.0, 0.0) + sx * (at(1.0, 0.0) - at(0.0, 0.0));
    let bottom = at(0.0, 1.0) + sx * (at(1.0, 1.0) - at(0.0, 1.0));
    top + sy * (bottom - top)
}

/// A value in [−1, 1] hashed from a lattice point (SplitMix64 finaliser): stateless, so the
/// texture does not depend on the evaluation order.
fn lattice_value(i: i64, j: i64, seed: u64) -> f64 {
    let mut z = seed
        .wrapping_add((i as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15))
        .wrapping_add((j as u64).wrapping_mul(0xc2b2_ae3d_27d4_eb4f));
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
}

/// Illumination factor in (0, 1]: linear gradient times cos⁴ vignetting.
struct Light {
    gradient: f64,
    /// Unit direction of increasing light, image coordinates.
    direction: [f64; 2],
    /// Image centre and half the image's extent along `direction`.
    centre: [f64; 2],
    half_extent: f64,
    vignetting: f64,
    /// 1 − cos⁴θ at the farthest image corner (normalises the vignetting).
    corner_falloff: f64,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
}

impl Light {
    fn new(options: &BoardImageOptions, model: &CameraModel) -> Self {
        let angle = (lattice_value(0, 0, options.seed ^ 0x5bd1_e995) + 1.0) * std::f64::consts::PI;
        let direction = [angle.cos(), angle.sin()];
        let (w, h) = (f64::from(model.width()), f64::from(model.height()));
        let mut this = Self {
            gradient: options.light_gradient.clamp(0.0, 1.0),
            direction,
            centre: [(w - 1.0) / 2.0, (h - 1.0) / 2.0],
            half_extent: (w / 2.0 * direction[0].abs() + h / 2.0 * direction[1].abs()).max(1.0),
            vignetting: options.vignetting.clamp(0.0, 1.0),
            corner_falloff: 0.0,
            fx: model.fx(),
            fy: model.fy(),
            cx: model.cx(),
            cy: model.cy(),
        };
        this.corner_falloff = [
            (-0.5, -0.5),
            (w - 0.5, -0.5),
            (-0.5, h - 0.5),
            (w - 0.5, h - 0.5),
        ]
        .iter()
        .map(|&(u, v)| 1.0 - this.cos4(u, v))
        .fold(0.0, f64::max);
        this
    }

    /// cos⁴ of the angle off the optical axis (distortion ignored: illumination is smooth).
    fn cos4(&self, u: f64, v: f64) -> f64 {
        let tan2 = ((u - self.cx) / self.fx).powi(2) + ((v - self.cy) / self.fy).powi(2);
        (1.0 / (1.0 + tan2)).powi(2)
    }

    fn factor(&self, u: f64, v: f64) -> f64 {
        let t = ((u - self.centre[0]) * self.direction[0]
            + (v - self.centre[1]) * self.direction[1])
            / self.half_extent;
        let ramp = 1.0 - self.gradient * (1.0 - t.clamp(-1.0, 1.0)) / 2.0;
        let vignette = if self.corner_falloff > 0.0 {
            1.0 - self.vignetting * (1.0 - self.cos4(u, v)) / self.corner_falloff
        } else {
            1.0
        };
        ramp * vignette
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};
    use sitecast_camera::Distortion;

    fn target() -> Target {
        Target {
            pattern: "chessboard".into(),
            inner_corners: [4, 2],
            square_size: 0.1,
            antenna_offset: None,
        }
    }

    fn camera(distortion: Distortion) -> CameraModel {
        CameraModel::new([320, 240], 400.0, 400.0, 159.5, 119.5, 0.0, distortion).unwrap()
    }

    /// Fronto-parallel at 2 m with corner (row 0, col 0) on the pixel (140.5, 110.0): half-way
    /// between two pixel centres horizontally, on a pixel centre vertically.
    fn fronto_parallel() -> Isometry3<f64> {
        let (u, v) = (140.5, 110.0);
        let z = 2.0;
        Isometry3::from_parts(
            Translation3::new((u - 159.5) / 400.0 * z, (v - 119.5) / 400.0 * z, z),
            UnitQuaternion::identity(),
        )
    }

    fn clean() -> BoardImageOptions {
        BoardImageOptions {
            blur_sigma_px: 0.0,
            noise_sigma_dn: 0.0,
            light_gradient: 0.0,
            vignetting: 0.0,
            ..BoardImageOptions::default()
        }
    }

    /// The pixel nearest to (u, v).
    fn value(image: &GrayImage, u: f64, v: f64) -> f64 {
        f64::from(image.get_pixel(u.round() as u32, v.round() as u32)[0])
    }

    #[test]
    fn the_same_seed_gives_the_same_image() {
        let model = camera(Distortion::default());
        let options = BoardImageOptions::default();
        let a = render_board(&model, &fronto_parallel(), &target(), &options);
        let b = render_board(&model, &fronto_parallel(), &target(), &options);
        assert_eq!(a, b);
        let other_seed = BoardImageOptions { seed: 1, ..options };
        assert_ne!(
            a,
            render_board(&model, &fronto_parallel(), &target(), &other_seed)
        );
    }

    #[test]
    fn corners_sit_at_their_projections_with_black_corner_squares() {
        let model = camera(Distortion::default());
        let t = fronto_parallel();
        let options = BoardImageOptions {
            blur_sigma_px: 0.7,
            ..clean()
        };
        let image = render_board(&model, &t, &target(), &options);
        let corner = model.project(&(t * Point3::origin()).coords).unwrap();
        assert!((corner.x - 140.5).abs() < 1e-9 && (corner.y - 110.0).abs() < 1e-9);
        // An X-junction is point-symmetric about its centre, and reflecting pixel (u, v) through
        // (140.5, 110) gives pixel (281 − u, 220 − v) exactly (pixel centres at integers): a
        // half-pixel slip of the convention would break the symmetry.
        for v in 104..=116u32 {
            for u in 134..=147u32 {
                let a = i32::from(image.get_pixel(u, v)[0]);
                let b = i32::from(image.get_pixel(281 - u, 220 - v)[0]);
                assert!((a - b).abs() <= 1, "({u}, {v}): {a} vs {b}");
            }
        }
        // Square (0, 0), up-left of corner (row 0, col 0), is black; its neighbours white.
        let dark = value(&image, corner.x - 10.0, corner.y - 10.0);
        let light = value(&image, corner.x + 10.0, corner.y - 10.0);
        assert!((dark - BLACK_ALBEDO * FULL_SCALE_DN).abs() < 1.0, "{dark}");
        assert!(
            (light - WHITE_ALBEDO * FULL_SCALE_DN).abs() < 1.0,
            "{light}"
        );
        // With even cols and rows all four corner squares are black (20 px per square); the
        // margin beyond them is white.
        let far = model
            .project(&(t * Point3::new(0.3, 0.1, 0.0)).coords)
            .unwrap();
        assert!(value(&image, far.x + 10.0, far.y + 10.0) < 30.0);
        assert!(value(&image, far.x + 30.0, far.y + 30.0) > 200.0);
    }

    #[test]
    fn the_board_is_seen_through_the_distortion() {
        let distortion = Distortion {
            k1: -0.4,
            ..Distortion::default()
        };
        let (model, pinhole) = (camera(distortion), camera(Distortion::default()));
        // Off to the lower right, where k1 = −0.4 pulls the image several pixels inwards.
        let t = Isometry3::from_parts(
            Translation3::new(0.2, 0.15, 1.5),
            UnitQuaternion::identity(),
        );
        let image = render_board(&model, &t, &target(), &clean());
        // Points a quarter square inside each of the four squares around corner (row 1, col 3)
        // have their colour at their distorted projection; at their ideal (pinhole) projection,
        // several pixels away, some do not.
        let mut wrong_at_ideal = 0;
        for (dx, dy, black) in [
            (-0.025, -0.025, true),
            (0.025, -0.025, false),
            (0.025, 0.025, true),
            (-0.025, 0.025, false),
        ] {
            let p = (t * Point3::new(0.3 + dx, 0.1 + dy, 0.0)).coords;
            let (distorted, ideal) = (model.project(&p).unwrap(), pinhole.project(&p).unwrap());
            assert!((distorted - ideal).norm() > 5.0, "{distorted} {ideal}");
            let expected = if black { BLACK_ALBEDO } else { WHITE_ALBEDO } * FULL_SCALE_DN;
            assert!((value(&image, distorted.x, distorted.y) - expected).abs() < 1.0);
            if (value(&image, ideal.x, ideal.y) - expected).abs() > 50.0 {
                wrong_at_ideal += 1;
            }
        }
        assert!(wrong_at_ideal > 0);
    }

    #[test]
    fn blur_softens_edges_and_noise_has_the_requested_sigma() {
        let model = camera(Distortion::default());
        let t = fronto_parallel();
        let max_step = |image: &GrayImage| {
            (0..image.width() - 1)
                .map(|u| {
                    (i32::from(image.get_pixel(u + 1, 100)[0])
                        - i32::from(image.get_pixel(u, 100)[0]))
                    .abs()
                })
                .max()
                .unwrap()
        };
        let sharp = render_board(&model, &t, &target(), &clean());
        let soft = render_board(
            &model,
            &t,
            &target(),
            &BoardImageOptions {
                blur_sigma_px: 2.0,
                ..clean()
            },
        );
        assert!(
            max_step(&soft) * 2 < max_step(&sharp),
            "{} vs {}",
            max_step(&soft),
            max_step(&sharp)
        );

        let noisy = render_board(
            &model,
            &t,
            &target(),
            &BoardImageOptions {
                noise_sigma_dn: 3.0,
                ..clean()
            },
        );
        // Differences inside the black square (0, 0) (20 × 20 px up-left of (140.5, 110)).
        let d: Vec<f64> = (123..137)
            .flat_map(|v| (123..137).map(move |u| (u, v)))
            .map(|(u, v)| f64::from(noisy.get_pixel(u, v)[0]) - f64::from(sharp.get_pixel(u, v)[0]))
            .collect();
        let mean = d.iter().sum::<f64>() / d.len() as f64;
        let sigma = (d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / d.len() as f64).sqrt();
        assert!((sigma - 3.0).abs() < 0.4, "{sigma}");
    }

    #[test]
    fn light_falls_off_with_gradient_and_vignetting() {
        let model = camera(Distortion::default());
        // A board far off to the side leaves the background alone in the middle.
        let away = Isometry3::from_parts(
            Translation3::new(100.0, 0.0, 2.0),
            UnitQuaternion::identity(),
        );
        let mean = |image: &GrayImage, u0: u32, v0: u32| {
            (v0..v0 + 20)
                .flat_map(|v| (u0..u0 + 20).map(move |u| (u, v)))
                .map(|(u, v)| f64::from(image.get_pixel(u, v)[0]))
                .sum::<f64>()
                / 400.0
        };
        let flat = render_board(&model, &away, &target(), &clean());
        let vignetted = render_board(
            &model,
            &away,
            &target(),
            &BoardImageOptions {
                vignetting: 0.5,
                ..clean()
            },
        );
        let ratio_centre = mean(&vignetted, 150, 110) / mean(&flat, 150, 110);
        let ratio_corner = mean(&vignetted, 0, 0) / mean(&flat, 0, 0);
        assert!(
            ratio_centre > 0.98 && (0.45..0.6).contains(&ratio_corner),
            "{ratio_centre} {ratio_corner}"
        );
        let graded = render_board(
            &model,
            &away,
            &target(),
            &BoardImageOptions {
                light_gradient: 0.4,
                ..clean()
            },
        );
        let ratios: Vec<f64> = [(0, 0), (300, 0), (0, 220), (300, 220)]
            .iter()
            .map(|&(u, v)| mean(&graded, u, v) / mean(&flat, u, v))
            .collect();
        let (lo, hi) = ratios
            .iter()
            .fold((f64::MAX, 0.0f64), |(lo, hi), &r| (lo.min(r), hi.max(r)));
        assert!(hi > 0.9 && lo < 0.75 && lo > 0.55, "{ratios:?}");
    }
}
