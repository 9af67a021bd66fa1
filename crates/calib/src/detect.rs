//! Chessboard inner-corner detection in calibration photos, and `gps.csv` tables.
//!
//! # What is returned
//!
//! [`detect_chessboard`] returns the `cols × rows` inner corners of the target in the order of
//! `views.json`: row by row, row 0 first, and within a row col 0 first, as sub-pixel `(u, v)`
//! with pixel centres at integer coordinates (docs/conventions.md).
//!
//! The order is fixed by these rules:
//!
//! * **Front view.** The board is seen from its printed side, so the target frame's z axis
//!   (x along the columns × y along the rows) points away from the camera, as in OpenCV: the
//!   labelling is never mirrored.
//! * **Pattern size.** When `cols ≠ rows` the grid axis holding `cols` corners is the column
//!   axis, whatever the board's rotation in the image (an 8×6 board held in portrait is still
//!   reported with 8 corners per row).
//! * **Upright board.** A chessboard looks the same after a 180° turn (and a square pattern after
//!   90°), so among the labellings left, the one whose row direction (row 0 → last row) points
//!   most nearly down the image is chosen: row 0 is the row nearer the top of the image and col 0
//!   the corner nearer the left. This assumes the board is held less than 90° from upright
//!   (45° for square patterns), as the field protocol does (antenna on top). Square colours are
//!   not used to disambiguate, so any chessboard works.
//!
//! # Algorithm
//!
//! 1. [`luminance`] (Rec. 709 weights on the stored values, scaled to [0, 1]).
//! 2. **Saddle response** at several Gaussian scales: an X-junction is a saddle of the
//!    intensity, so −det(Hessian) = I_xy² − I_xx·I_yy, scale-normalised by σ⁴, is large there
//!    and near zero along straight edges and in flat areas. Local maxima above a threshold
//!    (relative to the strongest) are candidates; several scales cover both sharp small squares
//!    and blurred large ones.
//! 3. **Local checker structure**: the intensity around each candidate, on circles of a few
//!    radii, must alternate dark/bright exactly four times with enough contrast, be nearly
//!    point-symmetric (opposite sectors alike), and its four transitions must lie on two lines
//!    through the candidate. This rejects L-corners, T-junctions, blobs and noise, and yields
//!    the two edge directions of each corner.
//! 4. **Grid growing** from seeds (strongest candidates first): a seed takes the nearest
//!    candidate along each of its four edge half-lines (adjacent chessboard corners lie on the
//!    shared edge), then the grid grows cell by cell, predicting each new corner with a
//!    homography fitted to the nearby grid cells (perspective-exact, and local so that lens
//!    distortion does not matter) and accepting the nearest candidate within 30 % of the
//!    local spacing whose edge directions agree, provided the four squares around the
//!    predicted corner continue the checker colouring (this keeps grids out of texture and
//!    noise). The grown grid must contain exactly one fully detected `cols × rows` (or
//!    `rows × cols`) window.
//! 5. **Sub-pixel refinement** as OpenCV's `cornerSubPix`: inside a window scaled to the local
//!    square size, the corner q minimises Σ w (∇I(p) · (p − q))², since the gradient at every
//!    edge pixel p is orthogonal to p − q; iterated to convergence. This is what brings the
//!    error below 0.1 px; blur does not bias it because a blurred X-junction stays
//!    point-symmetric about its centre.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use image::{DynamicImage, ImageBuffer, Luma};
use nalgebra::{Matrix2, Matrix3, Point2, SymmetricEigen, Vector2, Vector3};
use rayon::prelude::*;

use crate::views::{GpsPosition, Target, View};

/// A single-channel `f32` image (luminance in [0, 1]).
pub type GrayF32 = ImageBuffer<Luma<f32>, Vec<f32>>;

/// Smallest image side in pixels worth searching.
const MIN_IMAGE_SIDE: u32 = 16;
/// Samples on each circle of the local structure test.
const RING_SAMPLES: usize = 32;
/// Radii in pixels of the structure-test circles: the smallest fits squares of ~5 px, the
/// largest gives better edge directions on big squares.
const RING_RADII_PX: [f64; 3] = [3.0, 5.0, 8.0];
/// Angular tolerance between a neighbour's direction and an edge direction.
const EDGE_ANGLE_TOLERANCE: f64 = 0.35; // ≈ 20°
/// A new corner must lie within this fraction of the local spacing from its prediction.
const PREDICTION_TOLERANCE: f64 = 0.3;
/// Refinement window radius as a fraction of the distance to the nearest grid neighbour, so
/// that the window holds only the four edges through the corner.
const REFINE_WINDOW_FRACTION: f64 = 0.45;
/// Refinement window radius limits, pixels.
const REFINE_WINDOW_PX: [f64; 2] = [2.0, 12.0];
const REFINE_MAX_ITERATIONS: usize = 40;
const REFINE_CONVERGED_PX: f64 = 1e-3;

/// Detection settings; [`DetectOptions::new`] gives good defaults for a pattern size.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectOptions {
    /// Inner corners `[cols, rows]` (as `target.inner_corners`).
    pub inner_corners: [usize; 2],
    /// Gaussian scales (σ, pixels) of the saddle response.
    pub saddle_scales_px: Vec<f64>,
    /// Minimum difference between the mean bright and mean dark luminance around a corner, in
    /// [0, 1] (the default 0.05 accepts dim, low-contrast boards; raise it for cluttered scenes).
    pub min_contrast: f64,
    /// Candidates kept per scale, strongest first (bounds the time on cluttered images).
    pub max_candidates: usize,
    /// Seeds tried before giving up.
    pub max_seeds: usize,
}

impl DetectOptions {
    /// Defaults for a target with `inner_corners = [cols, rows]`.
    pub fn new(inner_corners: [usize; 2]) -> Self {
        Self {
            inner_corners,
            saddle_scales_px: vec![1.0, 2.0, 3.5],
            min_contrast: 0.05,
            max_candidates: 3000,
            max_seeds: 60,
        }
    }
}

/// Why no chessboard (or no views) came out.
#[derive(Debug, thiserror::Error)]
pub enum DetectError {
    /// No complete board in the image.
    #[error("chessboard not found: {reason}")]
    NotFound {
        /// What was seen and what to try.
        reason: String,
    },
    /// Several boards, or more corners than the target has, fit.
    #[error("chessboard ambiguous: {reason}")]
    Ambiguous {
        /// What was seen and what to check.
        reason: String,
    },
    /// The options are unusable.
    #[error("invalid detection options: {reason}")]
    Options {
        /// What is wrong.
        reason: String,
    },
    /// An image could not be read.
    #[error("image '{}': {reason}", path.display())]
    Image {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A GPS table could not be read or has a bad entry.
    #[error("GPS table '{}'{}: {reason}", path.display(), location(*line, column))]
    Gps {
        /// The file.
        path: PathBuf,
        /// 1-based line, 0 for the whole file.
        line: usize,
        /// The column's header name, if one column is at fault.
        column: Option<String>,
        /// What is wrong.
        reason: String,
    },
}

fn location(line: usize, column: &Option<String>) -> String {
    match (line, column) {
        (0, _) => String::new(),
        (l, None) => format!(" line {l}"),
        (l, Some(c)) => format!(" line {l}, column '{c}'"),
    }
}

/// Luminance of an image as `f32` in [0, 1]: grey values as they are, colour through the
/// Rec. 709 weights (0.2126 R + 0.7152 G + 0.0722 B) on the stored (gamma-encoded) values; 8-
/// and 16-bit samples are scaled by 1/255 and 1/65535, float samples taken as they are. Alpha
/// is ignored.
pub fn luminance(image: &DynamicImage) -> GrayF32 {
    let (w, h) = (image.width(), image.height());
    let data: Vec<f32> = match image {
        DynamicImage::ImageLuma8(g) => g.as_raw().iter().map(|&v| f32::from(v) / 255.0).collect(),
        DynamicImage::ImageLuma16(g) => {
            g.as_raw().iter().map(|&v| f32::from(v) / 65535.0).collect()
        }
        // `to_rgb32f` scales every integer depth to [0, 1] and replicates grey to RGB, where the
        // weights (summing to 1) give the grey value back.
        other => other
            .to_rgb32f()
            .pixels()
            .map(|p| 0.2126 * p[0] + 0.7152 * p[1] + 0.0722 * p[2])
            .collect(),
    };
    GrayF32::from_raw(w, h, data).expect("one value per pixel")
}

/// Finds the target's inner corners, ordered as in `views.json` (see the
/// [module documentation](self) for the order and the algorithm).
///
/// # Errors
/// [`DetectError::NotFound`] with the reason (nothing corner-like, or only part of the
/// board: partly outside the image, too blurred or too small), [`DetectError::Ambiguous`] if
/// the corner grid is larger than the target (wrong `inner_corners`?),
/// [`DetectError::Options`] for a pattern smaller than 2×2 or no saddle scale.
pub fn detect_chessboard(
    image: &DynamicImage,
    options: &DetectOptions,
) -> Result<Vec<Point2<f64>>, DetectError> {
    let [cols, rows] = options.inner_corners;
    if cols < 2 || rows < 2 {
        return Err(DetectError::Options {
            reason: format!("the pattern needs at least 2×2 inner corners, got [{cols}, {rows}]"),
        });
    }
    let scales: Vec<f64> = options
        .saddle_scales_px
        .iter()
        .copied()
        .filter(|s| s.is_finite() && *s > 0.0)
        .collect();
    if scales.is_empty() {
        return Err(DetectError::Options {
            reason: "saddle_scales_px needs at least one positive scale".into(),
        });
    }
    let (w, h) = (image.width(), image.height());
    if w < MIN_IMAGE_SIDE || h < MIN_IMAGE_SIDE {
        return Err(DetectError::NotFound {
            reason: format!("the image is only {w}×{h} pixels"),
        });
    }
    let lum = Plane::from_gray(&luminance(image));
    // The finest scale also serves the structure test and the refinement: light smoothing
    // removes most sensor noise without moving corners.
    let smoothed: Vec<Plane> = scales.iter().map(|&s| lum.blurred(s)).collect();
    let fine = smoothed
        .iter()
        .zip(&scales)
        .min_by(|a, b| a.1.total_cmp(b.1))
        .map(|(p, _)| p)
        .expect("at least one scale");

    let mut points: Vec<[f64; 2]> = Vec::new();
    for (plane, &sigma) in smoothed.iter().zip(&scales) {
        points.extend(saddle_maxima(plane, sigma, options.max_candidates));
    }
    let candidates = structured_candidates(fine, &points, options.min_contrast);
    if candidates.len() < 4 {
        return Err(DetectError::NotFound {
            reason: format!(
                "no chessboard-like corners in the {w}×{h} image ({} candidate(s)): is the \
                 board in view, lit and in focus?",
                candidates.len()
            ),
        });
    }
    let grid = find_grid(fine, &candidates, options)?;
    let ordered = order_corners(&grid, cols, rows);
    Ok(refine_corners(fine, &ordered, cols, rows))
}

/// A row-major `f32` image with bilinear sampling.
struct Plane {
    w: usize,
    h: usize,
    data: Vec<f32>,
}

impl Plane {
    fn from_gray(g: &GrayF32) -> Self {
        Self {
            w: g.width() as usize,
            h: g.height() as usize,
            data: g.as_raw().clone(),
        }
    }

    fn at(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.w + x]
    }

    /// Bilinear value at (x, y), `None` outside the pixel-centre grid.
    fn sample(&self, x: f64, y: f64) -> Option<f64> {
        if !(x >= 0.0 && y >= 0.0 && x <= (self.w - 1) as f64 && y <= (self.h - 1) as f64) {
            return None;
        }
        let (x0, y0) = (
            (x.floor() as usize).min(self.w - 2),
            (y.floor() as usize).min(self.h - 2),
        );
        let (fx, fy) = (x - x0 as f64, y - y0 as f64);
        let v = |dx, dy| f64::from(self.at(x0 + dx, y0 + dy));
        let top = v(0, 0) + fx * (v(1, 0) - v(0, 0));
        let bottom = v(0, 1) + fx * (v(1, 1) - v(0, 1));
        Some(top + fy * (bottom - top))
    }

    /// The plane blurred by [`gaussian_blur`].
    fn blurred(&self, sigma: f64) -> Plane {
        Plane {
            w: self.w,
            h: self.h,
            data: gaussian_blur(&self.data, self.w, self.h, sigma),
        }
    }
}

/// Separable Gaussian blur of a row-major `width × height` plane, standard deviation `sigma`
/// pixels, edges clamped, kernel ±3.5σ (the truncated tails hold under 0.05 % of the weight).
/// Shared by the detector's scale space and the synthetic board renderer's optics.
pub fn gaussian_blur(data: &[f32], width: usize, height: usize, sigma: f64) -> Vec<f32> {
    let radius = (3.5 * sigma).ceil() as usize;
    let mut kernel: Vec<f32> = (0..=2 * radius)
        .map(|k| {
            let d = k as f64 - radius as f64;
            (-(d * d) / (2.0 * sigma * sigma)).exp() as f32
        })
        .collect();
    let total: f32 = kernel.iter().sum();
    kernel.iter_mut().for_each(|k| *k /= total);
    let mut horizontal = vec![0.0f32; width * height];
    horizontal
        .par_chunks_mut(width)
        .zip(data.par_chunks(width))
        .for_each(|(out, row)| {
            for (x, o) in out.iter_mut().enumerate() {
                *o = kernel
                    .iter()
                    .enumerate()
                    .map(|(k, c)| c * row[(x + k).saturating_sub(radius).min(width - 1)])
                    .sum();
            }
        });
    let mut blurred = vec![0.0f32; width * height];
    blurred
        .par_chunks_mut(width)
        .enumerate()
        .for_each(|(y, out)| {
            for (k, c) in kernel.iter().enumerate() {
                let src = (y + k).saturating_sub(radius).min(height - 1);
                let src = &horizontal[src * width..(src + 1) * width];
                out.iter_mut().zip(src).for_each(|(o, s)| *o += c * s);
            }
        });
    blurred
}

/// Local maxima of the scale-normalised saddle measure σ⁴ (I_xy² − I_xx I_yy), strongest
/// first, at most `max_count`.
fn saddle_maxima(plane: &Plane, sigma: f64, max_count: usize) -> Vec<[f64; 2]> {
    let (w, h) = (plane.w, plane.h);
    let norm = (sigma * sigma * sigma * sigma) as f32;
    let mut response = vec![0.0f32; w * h];
    response
        .par_chunks_mut(w)
        .enumerate()
        .skip(1)
        .take(h - 2)
        .for_each(|(y, out)| {
            for (x, o) in out.iter_mut().enumerate().skip(1).take(w - 2) {
                let p = |dx: isize, dy: isize| {
                    plane.at((x as isize + dx) as usize, (y as isize + dy) as usize)
                };
                let ixx = p(1, 0) - 2.0 * p(0, 0) + p(-1, 0);
                let iyy = p(0, 1) - 2.0 * p(0, 0) + p(0, -1);
                let ixy = (p(1, 1) - p(-1, 1) - p(1, -1) + p(-1, -1)) / 4.0;
                *o = ((ixy * ixy - ixx * iyy) * norm).max(0.0);
            }
        });
    let strongest = response.iter().copied().fold(0.0f32, f32::max);
    // Weak saddles (noise, texture) are rejected relative to the strongest, with an absolute
    // floor so that a blank image yields nothing.
    let threshold = (0.01 * strongest).max(1e-5);
    let nms = (1.5 * sigma).round().max(2.0) as usize;
    let mut maxima: Vec<(f32, [f64; 2])> = (nms..h.saturating_sub(nms))
        .into_par_iter()
        .flat_map_iter(|y| {
            let response = &response;
            (nms..w.saturating_sub(nms)).filter_map(move |x| {
                let r = response[y * w + x];
                if r < threshold {
                    return None;
                }
                for yy in y - nms..=y + nms {
                    for xx in x - nms..=x + nms {
                        let o = response[yy * w + xx];
                        // Ties go to the first pixel in raster order, so a plateau gives one.
                        if o > r || (o == r && (yy, xx) < (y, x)) {
                            return None;
                        }
                    }
                }
                Some((r, [x as f64, y as f64]))
            })
        })
        .collect();
    maxima.sort_by(|a, b| b.0.total_cmp(&a.0));
    maxima.truncate(max_count);
    maxima.into_iter().map(|(_, p)| p).collect()
}

/// A candidate that passed the structure test.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    p: Vector2<f64>,
    /// Unit directions of the two edges through the corner (each up to sign).
    edges: [Vector2<f64>; 2],
    /// Contrast × symmetry: orders the seeds.
    score: f64,
}

impl Candidate {
    /// Whether one of the edges is parallel (either sense) to `d` within the tolerance.
    fn has_edge_along(&self, d: &Vector2<f64>) -> bool {
        self.edges
            .iter()
            .any(|e| line_angle(e, d) < EDGE_ANGLE_TOLERANCE)
    }
}

/// Angle in [0, π/2] between two lines with directions `a` and `b`.
fn line_angle(a: &Vector2<f64>, b: &Vector2<f64>) -> f64 {
    let c = a.dot(b).abs() / (a.norm() * b.norm());
    c.min(1.0).acos()
}

/// Keeps the points with a chessboard-corner structure around them, merging duplicates found
/// at several scales.
fn structured_candidates(plane: &Plane, points: &[[f64; 2]], min_contrast: f64) -> Vec<Candidate> {
    let mut found: Vec<Candidate> = points
        .par_iter()
        .filter_map(|p| corner_structure(plane, Vector2::new(p[0], p[1]), min_contrast))
        .collect();
    found.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut kept: Vec<Candidate> = Vec::with_capacity(found.len());
    let index_cell = 4.0;
    let mut index: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
    for c in found {
        let key = ((c.p.x / index_cell) as i64, (c.p.y / index_cell) as i64);
        let duplicate = (-1..=1).any(|dy| {
            (-1..=1).any(|dx| {
                index
                    .get(&(key.0 + dx, key.1 + dy))
                    .is_some_and(|ids| ids.iter().any(|&i| (kept[i].p - c.p).norm() < 2.5))
            })
        });
        if !duplicate {
            index.entry(key).or_default().push(kept.len());
            kept.push(c);
        }
    }
    kept
}

/// The structure test of step 3 of the module documentation; the edge directions come from the
/// largest radius that passes.
fn corner_structure(plane: &Plane, p: Vector2<f64>, min_contrast: f64) -> Option<Candidate> {
    RING_RADII_PX
        .iter()
        .rev()
        .find_map(|&r| ring_structure(plane, p, r, min_contrast))
}

fn ring_structure(
    plane: &Plane,
    p: Vector2<f64>,
    radius: f64,
    min_contrast: f64,
) -> Option<Candidate> {
    let step = std::f64::consts::TAU / RING_SAMPLES as f64;
    let mut ring = [0.0f64; RING_SAMPLES];
    for (k, v) in ring.iter_mut().enumerate() {
        let a = k as f64 * step;
        *v = plane.sample(p.x + radius * a.cos(), p.y + radius * a.sin())?;
    }
    let mean = ring.iter().sum::<f64>() / RING_SAMPLES as f64;
    let d: Vec<f64> = ring.iter().map(|v| v - mean).collect();
    let (bright, dark): (Vec<f64>, Vec<f64>) = ring.iter().partition(|&&v| v > mean);
    if bright.is_empty() || dark.is_empty() {
        return None;
    }
    let contrast = bright.iter().sum::<f64>() / bright.len() as f64
        - dark.iter().sum::<f64>() / dark.len() as f64;
    if contrast < min_contrast {
        return None;
    }
    // Opposite sectors of an X-junction have the same colour.
    let energy: f64 = d.iter().map(|v| v * v).sum();
    let symmetry = (0..RING_SAMPLES)
        .map(|k| d[k] * d[(k + RING_SAMPLES / 2) % RING_SAMPLES])
        .sum::<f64>()
        / energy;
    if symmetry < 0.5 {
        return None;
    }
    let mut crossings = Vec::with_capacity(4);
    for k in 0..RING_SAMPLES {
        let (a, b) = (d[k], d[(k + 1) % RING_SAMPLES]);
        if (a > 0.0) != (b > 0.0) {
            crossings.push((k as f64 + a / (a - b)) * step);
        }
    }
    if crossings.len() != 4 {
        return None;
    }
    let mut edges = [Vector2::zeros(); 2];
    for (e, pair) in edges.iter_mut().zip([[0, 2], [1, 3]]) {
        let (a, b) = (crossings[pair[0]], crossings[pair[1]]);
        // Both transitions of one edge line must be (nearly) opposite on the circle.
        let gap = (b - a - std::f64::consts::PI).abs();
        if gap > EDGE_ANGLE_TOLERANCE {
            return None;
        }
        // Average the two directions modulo π through doubled angles.
        let doubled = Vector2::new(
            (2.0 * a).cos() + (2.0 * b).cos(),
            (2.0 * a).sin() + (2.0 * b).sin(),
        );
        let angle = doubled.y.atan2(doubled.x) / 2.0;
        *e = Vector2::new(angle.cos(), angle.sin());
    }
    // Under strong perspective the edges still cross at a clear angle.
    if line_angle(&edges[0], &edges[1]) < 0.35 {
        return None;
    }
    Some(Candidate {
        p,
        edges,
        score: contrast * symmetry,
    })
}

/// Buckets of candidates for radius queries.
struct SpatialIndex {
    cell: f64,
    buckets: HashMap<(i64, i64), Vec<usize>>,
}

impl SpatialIndex {
    fn new(candidates: &[Candidate], cell: f64) -> Self {
        let mut buckets: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
        for (i, c) in candidates.iter().enumerate() {
            buckets.entry(Self::key(cell, &c.p)).or_default().push(i);
        }
        Self { cell, buckets }
    }

    fn key(cell: f64, p: &Vector2<f64>) -> (i64, i64) {
        ((p.x / cell).floor() as i64, (p.y / cell).floor() as i64)
    }

    /// Candidates within `radius` of `p` satisfying `accept`, nearest first.
    fn nearest(
        &self,
        candidates: &[Candidate],
        p: &Vector2<f64>,
        radius: f64,
        accept: impl Fn(usize) -> bool,
    ) -> Option<usize> {
        let (k0, k1) = (
            Self::key(self.cell, &(p - Vector2::repeat(radius))),
            Self::key(self.cell, &(p + Vector2::repeat(radius))),
        );
        let mut best: Option<(f64, usize)> = None;
        for ky in k0.1..=k1.1 {
            for kx in k0.0..=k1.0 {
                for &i in self.buckets.get(&(kx, ky)).into_iter().flatten() {
                    let d = (candidates[i].p - p).norm();
                    if d <= radius && best.is_none_or(|(bd, _)| d < bd) && accept(i) {
                        best = Some((d, i));
                    }
                }
            }
        }
        best.map(|(_, i)| i)
    }
}

/// Grid cell (i, j) → candidate index.
type Cells = HashMap<(i32, i32), usize>;

/// A fully detected window of the grid: `corners[i][j]`, `i` along the first grid axis.
struct GridWindow {
    corners: Vec<Vec<Vector2<f64>>>,
}

/// Grows grids from the best seeds until one holds the whole pattern.
fn find_grid(
    plane: &Plane,
    candidates: &[Candidate],
    options: &DetectOptions,
) -> Result<GridWindow, DetectError> {
    let [cols, rows] = options.inner_corners;
    let total = cols * rows;
    let index = SpatialIndex::new(candidates, 16.0);
    let mut tried = vec![false; candidates.len()];
    let mut best_partial: Option<(usize, i32, i32)> = None;
    let mut seeds = 0;
    for seed in 0..candidates.len() {
        if tried[seed] {
            continue;
        }
        if seeds == options.max_seeds {
            break;
        }
        seeds += 1;
        tried[seed] = true;
        let Some(cells) = grow_grid(plane, candidates, &index, seed, options) else {
            continue;
        };
        for &c in cells.values() {
            tried[c] = true;
        }
        let (ni, nj) = extent(&cells);
        match full_window(candidates, &cells, cols, rows) {
            Windows::One(window) => return Ok(window),
            Windows::Several => {
                return Err(DetectError::Ambiguous {
                    reason: format!(
                        "found a {ni}×{nj} grid of chessboard corners, larger than the target's \
                         {cols}×{rows} inner corners: check target.inner_corners (inner corners, \
                         not squares)"
                    ),
                })
            }
            Windows::None => {
                if best_partial.is_none_or(|(n, _, _)| cells.len() > n) {
                    best_partial = Some((cells.len(), ni, nj));
                }
            }
        }
    }
    Err(DetectError::NotFound {
        reason: match best_partial {
            Some((n, ni, nj)) => format!(
                "found {n} of {total} corners (a grid of {ni}×{nj}): the board is partly \
                 outside the image, hidden, too blurred or too small"
            ),
            None => format!(
                "{} corner-like points but no chessboard grid among them: is the board in view \
                 and in focus?",
                candidates.len()
            ),
        },
    })
}

/// Number of cells spanned along each grid axis.
fn extent(cells: &Cells) -> (i32, i32) {
    let (mut lo, mut hi) = ((i32::MAX, i32::MAX), (i32::MIN, i32::MIN));
    for &(i, j) in cells.keys() {
        lo = (lo.0.min(i), lo.1.min(j));
        hi = (hi.0.max(i), hi.1.max(j));
    }
    (hi.0 - lo.0 + 1, hi.1 - lo.1 + 1)
}

enum Windows {
    None,
    One(GridWindow),
    Several,
}

/// The fully detected `cols × rows` or `rows × cols` windows of a grown grid.
fn full_window(candidates: &[Candidate], cells: &Cells, cols: usize, rows: usize) -> Windows {
    let mut shapes = vec![(cols as i32, rows as i32)];
    if cols != rows {
        shapes.push((rows as i32, cols as i32));
    }
    let (mut lo_i, mut lo_j) = (i32::MAX, i32::MAX);
    for &(i, j) in cells.keys() {
        lo_i = lo_i.min(i);
        lo_j = lo_j.min(j);
    }
    let (ni, nj) = extent(cells);
    let mut found = Vec::new();
    for (a, b) in shapes {
        for i0 in lo_i..=lo_i + ni - a {
            for j0 in lo_j..=lo_j + nj - b {
                if (i0..i0 + a).all(|i| (j0..j0 + b).all(|j| cells.contains_key(&(i, j)))) {
                    found.push((i0, j0, a, b));
                }
            }
        }
    }
    match found.as_slice() {
        [] => Windows::None,
        [(i0, j0, a, b)] => Windows::One(GridWindow {
            corners: (*i0..i0 + a)
                .map(|i| {
                    (*j0..j0 + b)
                        .map(|j| candidates[cells[&(i, j)]].p)
                        .collect()
                })
                .collect(),
        }),
        _ => Windows::Several,
    }
}

/// Grows a grid from `seed`; `None` if the seed has no consistent cross of neighbours.
fn grow_grid(
    plane: &Plane,
    candidates: &[Candidate],
    index: &SpatialIndex,
    seed: usize,
    options: &DetectOptions,
) -> Option<Cells> {
    let [cols, rows] = options.inner_corners;
    // Let the grid grow a little past the pattern so that a wrong pattern size is reported as
    // such rather than as a partial board.
    let limit = cols.max(rows) as i32 + 2;
    let s = &candidates[seed];
    let mut used = vec![false; candidates.len()];
    used[seed] = true;
    let mut cells = Cells::new();
    cells.insert((0, 0), seed);
    for (axis, e) in s.edges.iter().enumerate() {
        let mut pair = [0usize; 2];
        for (k, sign) in [1.0, -1.0].into_iter().enumerate() {
            let dir = e * sign;
            let n = seed_neighbour(candidates, s, &dir, &used)?;
            used[n] = true;
            pair[k] = n;
        }
        let forward = candidates[pair[0]].p - s.p;
        let backward = s.p - candidates[pair[1]].p;
        let ratio = forward.norm() / backward.norm();
        if !(0.6..=1.0 / 0.6).contains(&ratio) || line_angle(&forward, &backward) > 0.26 {
            return None;
        }
        let cell = |sign: i32| if axis == 0 { (sign, 0) } else { (0, sign) };
        cells.insert(cell(1), pair[0]);
        cells.insert(cell(-1), pair[1]);
    }
    let cross: Vec<((i32, i32), Vector2<f64>)> =
        cells.iter().map(|(&c, &k)| (c, candidates[k].p)).collect();
    let seed_sign = checker_sign(
        plane,
        &fit_homography(&cross)?,
        (0, 0),
        options.min_contrast,
    )?;

    // Cells that failed, with the number of filled neighbours they had then: retried only when
    // that number grows.
    let mut failed: HashMap<(i32, i32), usize> = HashMap::new();
    loop {
        let mut frontier: Vec<((i32, i32), usize)> = Vec::new();
        let (mut lo, mut hi) = ((i32::MAX, i32::MAX), (i32::MIN, i32::MIN));
        for &(i, j) in cells.keys() {
            lo = (lo.0.min(i), lo.1.min(j));
            hi = (hi.0.max(i), hi.1.max(j));
        }
        for &(i, j) in cells.keys() {
            for c in [(i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)] {
                let within =
                    hi.0.max(c.0) - lo.0.min(c.0) < limit && hi.1.max(c.1) - lo.1.min(c.1) < limit;
                if !within || cells.contains_key(&c) || frontier.iter().any(|f| f.0 == c) {
                    continue;
                }
                let neighbours = (-1..=1)
                    .flat_map(|dj| (-1..=1).map(move |di| (c.0 + di, c.1 + dj)))
                    .filter(|n| cells.contains_key(n))
                    .count();
                if failed.get(&c).is_none_or(|&n| neighbours > n) {
                    frontier.push((c, neighbours));
                }
            }
        }
        if frontier.is_empty() {
            break;
        }
        // Best-supported cells first; cell order breaks ties so the result is deterministic.
        frontier.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        let mut grew = false;
        for (cell, neighbours) in frontier {
            match extend_cell(
                plane,
                candidates,
                index,
                &cells,
                &used,
                cell,
                seed_sign,
                options.min_contrast,
            ) {
                Some(n) => {
                    used[n] = true;
                    cells.insert(cell, n);
                    grew = true;
                }
                None => {
                    failed.insert(cell, neighbours);
                }
            }
        }
        if !grew {
            break;
        }
    }
    Some(cells)
}

/// The checker parity at grid corner `cell`: whether the two squares on its (+i, +j) diagonal
/// are brighter than the other two, flipped when i + j is odd, so that it is the same at every
/// corner of one chessboard. The squares are sampled at their centres through `h` (grid →
/// pixel). `None` if the four squares do not look like a checker (diagonal squares unlike, or
/// less than `min_contrast` between the diagonals).
fn checker_sign(
    plane: &Plane,
    h: &Matrix3<f64>,
    cell: (i32, i32),
    min_contrast: f64,
) -> Option<bool> {
    let at = |di: f64, dj: f64| {
        let q = h * Vector3::new(f64::from(cell.0) + di, f64::from(cell.1) + dj, 1.0);
        plane.sample(q.x / q.z, q.y / q.z)
    };
    let (pp, mm) = (at(0.5, 0.5)?, at(-0.5, -0.5)?);
    let (pm, mp) = (at(0.5, -0.5)?, at(-0.5, 0.5)?);
    let diff = (pp + mm - pm - mp) / 2.0;
    if diff.abs() < min_contrast || (pp - mm).abs() > diff.abs() || (pm - mp).abs() > diff.abs() {
        return None;
    }
    Some((diff > 0.0) != ((cell.0 + cell.1) % 2 != 0))
}

/// The nearest unused candidate from `s` along the half-line `dir` with a matching edge.
fn seed_neighbour(
    candidates: &[Candidate],
    s: &Candidate,
    dir: &Vector2<f64>,
    used: &[bool],
) -> Option<usize> {
    candidates
        .iter()
        .enumerate()
        .filter(|(i, c)| {
            let d = c.p - s.p;
            !used[*i]
                && d.norm() > 2.0
                && d.dot(dir) > 0.0
                && line_angle(&d, dir) < EDGE_ANGLE_TOLERANCE
                && c.has_edge_along(&d)
        })
        .min_by(|a, b| (a.1.p - s.p).norm().total_cmp(&(b.1.p - s.p).norm()))
        .map(|(i, _)| i)
}

/// Predicts `cell` from the grid around it and returns the candidate that fits, if any.
#[allow(clippy::too_many_arguments)]
fn extend_cell(
    plane: &Plane,
    candidates: &[Candidate],
    index: &SpatialIndex,
    cells: &Cells,
    used: &[bool],
    cell: (i32, i32),
    seed_sign: bool,
    min_contrast: f64,
) -> Option<usize> {
    let mut near: Vec<((i32, i32), Vector2<f64>)> = Vec::new();
    for reach in [2, 3, i32::MAX] {
        near = cells
            .iter()
            .filter(|(c, _)| (c.0 - cell.0).abs().max((c.1 - cell.1).abs()) <= reach)
            .map(|(&c, &k)| (c, candidates[k].p))
            .collect();
        if near.len() >= 5 && !collinear(&near) {
            break;
        }
    }
    let h = fit_homography(&near)?;
    let q = h * Vector3::new(f64::from(cell.0), f64::from(cell.1), 1.0);
    if q.z.abs() < 1e-12 {
        return None;
    }
    let predicted = Vector2::new(q.x / q.z, q.y / q.z);
    // The squares around the new corner must continue the checker: this is what stops a grid
    // from growing into texture or noise that happens to have saddles at the right places.
    if checker_sign(plane, &h, cell, min_contrast)? != seed_sign {
        return None;
    }
    // The adjacent filled cell gives the spacing and the direction the new corner's edge must
    // follow.
    let (_, neighbour) = [(1, 0), (-1, 0), (0, 1), (0, -1)]
        .iter()
        .filter_map(|d| cells.get(&(cell.0 + d.0, cell.1 + d.1)))
        .map(|&k| candidates[k].p)
        .map(|p| ((p - predicted).norm(), p))
        .min_by(|a, b| a.0.total_cmp(&b.0))?;
    let spacing = (predicted - neighbour).norm();
    let radius = (PREDICTION_TOLERANCE * spacing).max(1.5);
    index.nearest(candidates, &predicted, radius, |i| {
        !used[i] && candidates[i].has_edge_along(&(candidates[i].p - neighbour))
    })
}

/// Whether all grid cells lie on one line (a homography needs four points in general position).
fn collinear(points: &[((i32, i32), Vector2<f64>)]) -> bool {
    let Some(&(a, _)) = points.first() else {
        return true;
    };
    let Some(&(b, _)) = points.iter().find(|(c, _)| *c != a) else {
        return true;
    };
    points
        .iter()
        .all(|(c, _)| (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0) == 0)
}

/// Least-squares homography grid (i, j) → pixel by normalised DLT; `None` if degenerate.
fn fit_homography(points: &[((i32, i32), Vector2<f64>)]) -> Option<Matrix3<f64>> {
    if points.len() < 4 || collinear(points) {
        return None;
    }
    // Normalise the pixels (centroid, mean distance √2) for conditioning.
    let n = points.len() as f64;
    let centroid = points.iter().map(|(_, p)| p).sum::<Vector2<f64>>() / n;
    let spread = points
        .iter()
        .map(|(_, p)| (p - centroid).norm())
        .sum::<f64>()
        / n;
    let scale = if spread > 0.0 {
        std::f64::consts::SQRT_2 / spread
    } else {
        1.0
    };
    let mut ata = nalgebra::SMatrix::<f64, 9, 9>::zeros();
    for ((i, j), p) in points {
        let (x, y) = (f64::from(*i), f64::from(*j));
        let u = (p.x - centroid.x) * scale;
        let v = (p.y - centroid.y) * scale;
        let rows = [
            [x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y, -u],
            [0.0, 0.0, 0.0, x, y, 1.0, -v * x, -v * y, -v],
        ];
        for r in rows {
            let r = nalgebra::SVector::<f64, 9>::from_row_slice(&r);
            ata += r * r.transpose();
        }
    }
    let eigen = SymmetricEigen::new(ata);
    let (k, _) = eigen
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let hv = eigen.eigenvectors.column(k);
    let hn = Matrix3::new(
        hv[0], hv[1], hv[2], hv[3], hv[4], hv[5], hv[6], hv[7], hv[8],
    );
    let denormalise = Matrix3::new(
        1.0 / scale,
        0.0,
        centroid.x,
        0.0,
        1.0 / scale,
        centroid.y,
        0.0,
        0.0,
        1.0,
    );
    let h = denormalise * hn;
    h.iter().all(|v| v.is_finite()).then_some(h)
}

/// Labels a full window as `views.json` rows (see the order rules in the module docs):
/// returns `corners[row][col]`.
fn order_corners(window: &GridWindow, cols: usize, rows: usize) -> Vec<Vec<Vector2<f64>>> {
    let (a, b) = (window.corners.len(), window.corners[0].len());
    let mut best: Option<(f64, Vec<Vec<Vector2<f64>>>)> = None;
    for transpose in [false, true] {
        if (if transpose { (b, a) } else { (a, b) }) != (cols, rows) {
            continue;
        }
        for flip_col in [false, true] {
            for flip_row in [false, true] {
                let at = |c: usize, r: usize| {
                    let c = if flip_col { cols - 1 - c } else { c };
                    let r = if flip_row { rows - 1 - r } else { r };
                    if transpose {
                        window.corners[r][c]
                    } else {
                        window.corners[c][r]
                    }
                };
                let labelled: Vec<Vec<Vector2<f64>>> = (0..rows)
                    .map(|r| (0..cols).map(|c| at(c, r)).collect())
                    .collect();
                let d_col: Vector2<f64> = labelled.iter().map(|row| row[cols - 1] - row[0]).sum();
                let d_row: Vector2<f64> = (0..cols)
                    .map(|c| labelled[rows - 1][c] - labelled[0][c])
                    .sum();
                // Front view: x (columns) × y (rows) points into the image (image axes are
                // x right, y down), so the labelling is not mirrored.
                if d_col.x * d_row.y - d_col.y * d_row.x <= 0.0 {
                    continue;
                }
                let upright = d_row.y / d_row.norm();
                if best.as_ref().is_none_or(|(s, _)| upright > *s) {
                    best = Some((upright, labelled));
                }
            }
        }
    }
    best.map(|(_, l)| l)
        .expect("a full window has a right-handed labelling")
}

/// Sub-pixel refinement of every corner (step 5 of the module docs), row by row.
fn refine_corners(
    plane: &Plane,
    grid: &[Vec<Vector2<f64>>],
    cols: usize,
    rows: usize,
) -> Vec<Point2<f64>> {
    let mut out = Vec::with_capacity(cols * rows);
    for r in 0..rows {
        for c in 0..cols {
            let p = grid[r][c];
            let nearest = [(0i64, 1i64), (0, -1), (1, 0), (-1, 0)]
                .iter()
                .filter_map(|(dr, dc)| {
                    let (rr, cc) = (r as i64 + dr, c as i64 + dc);
                    (rr >= 0 && cc >= 0 && rr < rows as i64 && cc < cols as i64)
                        .then(|| (grid[rr as usize][cc as usize] - p).norm())
                })
                .fold(f64::INFINITY, f64::min);
            let radius =
                (REFINE_WINDOW_FRACTION * nearest).clamp(REFINE_WINDOW_PX[0], REFINE_WINDOW_PX[1]);
            let q = refine_corner(plane, p, radius).unwrap_or(p);
            out.push(Point2::new(q.x, q.y));
        }
    }
    out
}

/// Gradient-orthogonality refinement in a Gaussian-weighted disc of `radius`; `None` if the
/// system is singular or the estimate leaves the window.
fn refine_corner(plane: &Plane, start: Vector2<f64>, radius: f64) -> Option<Vector2<f64>> {
    let mut q = start;
    let weight_sigma2 = 2.0 * (radius / 2.0).powi(2);
    for _ in 0..REFINE_MAX_ITERATIONS {
        let mut g = Matrix2::zeros();
        let mut b = Vector2::zeros();
        let (x0, x1) = ((q.x - radius).ceil() as i64, (q.x + radius).floor() as i64);
        let (y0, y1) = ((q.y - radius).ceil() as i64, (q.y + radius).floor() as i64);
        for y in y0.max(1)..=y1.min(plane.h as i64 - 2) {
            for x in x0.max(1)..=x1.min(plane.w as i64 - 2) {
                let p = Vector2::new(x as f64, y as f64);
                let d2 = (p - q).norm_squared();
                if d2 > radius * radius {
                    continue;
                }
                let (xu, yu) = (x as usize, y as usize);
                let gx = f64::from(plane.at(xu + 1, yu) - plane.at(xu - 1, yu)) / 2.0;
                let gy = f64::from(plane.at(xu, yu + 1) - plane.at(xu, yu - 1)) / 2.0;
                let w = (-d2 / weight_sigma2).exp();
                let gg = Matrix2::new(gx * gx, gx * gy, gx * gy, gy * gy) * w;
                g += gg;
                b += gg * p;
            }
        }
        let next = g.try_inverse()? * b;
        if (next - start).norm() > radius {
            return None;
        }
        let moved = (next - q).norm();
        q = next;
        if moved < REFINE_CONVERGED_PX {
            break;
        }
    }
    Some(q)
}

/// `gps.csv`: one antenna position per image.
///
/// The header is `image,lat,lon,h` (degrees, degrees, metres) or `image,x,y,z` (projected
/// metres), case-insensitive; fields are comma-separated, may be surrounded by spaces or double
/// quotes, and blank lines are skipped. `image` is the file name as given on the command line
/// or its base name.
#[derive(Debug, Clone, PartialEq)]
pub struct GpsTable {
    entries: Vec<(String, GpsPosition)>,
}

impl GpsTable {
    /// Reads and validates a `gps.csv`.
    ///
    /// # Errors
    /// [`DetectError::Gps`] naming the file, the line and the column: unreadable file, unknown
    /// header, wrong field count, a number that does not parse or is not finite, a latitude or
    /// longitude out of range, a duplicate image.
    pub fn read(path: &Path) -> Result<Self, DetectError> {
        let text = std::fs::read_to_string(path).map_err(|e| DetectError::Gps {
            path: path.to_path_buf(),
            line: 0,
            column: None,
            reason: format!("cannot read: {e}"),
        })?;
        Self::parse(&text, path)
    }

    /// Parses `gps.csv` text; `path` names the source in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, DetectError> {
        let error = |line: usize, column: Option<&str>, reason: String| DetectError::Gps {
            path: path.to_path_buf(),
            line,
            column: column.map(str::to_string),
            reason,
        };
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(k, l)| (k + 1, l))
            .filter(|(_, l)| !l.trim().is_empty());
        let Some((header_line, header)) = lines.next() else {
            return Err(error(
                0,
                None,
                "empty file; expected a header `image,lat,lon,h` or `image,x,y,z`".into(),
            ));
        };
        let names: Vec<String> = split_fields(header)
            .iter()
            .map(|f| f.to_ascii_lowercase())
            .collect();
        let geodetic = match names
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>()
            .as_slice()
        {
            ["image", "lat", "lon", "h"] => true,
            ["image", "x", "y", "z"] => false,
            _ => {
                return Err(error(
                    header_line,
                    None,
                    format!(
                        "header `{}` is neither `image,lat,lon,h` nor `image,x,y,z`",
                        header.trim()
                    ),
                ))
            }
        };
        let mut entries: Vec<(String, GpsPosition)> = Vec::new();
        for (line, text) in lines {
            let fields = split_fields(text);
            if fields.len() != 4 {
                return Err(error(
                    line,
                    None,
                    format!("{} fields, expected 4 ({})", fields.len(), names.join(",")),
                ));
            }
            let image = fields[0].to_string();
            if image.is_empty() {
                return Err(error(line, Some("image"), "empty image name".into()));
            }
            if entries.iter().any(|(i, _)| *i == image) {
                return Err(error(
                    line,
                    Some("image"),
                    format!("'{image}' is listed twice"),
                ));
            }
            let mut values = [0.0; 3];
            for (k, v) in values.iter_mut().enumerate() {
                let name = &names[k + 1];
                *v = fields[k + 1]
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| {
                        error(
                            line,
                            Some(name),
                            format!("'{}' is not a finite number", fields[k + 1]),
                        )
                    })?;
            }
            let position = if geodetic {
                let [lat, lon, h] = values;
                if !(-90.0..=90.0).contains(&lat) {
                    return Err(error(
                        line,
                        Some("lat"),
                        format!("{lat} is not a latitude in [-90, 90] degrees"),
                    ));
                }
                if !(-180.0..=360.0).contains(&lon) {
                    return Err(error(
                        line,
                        Some("lon"),
                        format!("{lon} is not a longitude in [-180, 360] degrees"),
                    ));
                }
                GpsPosition::Geodetic { lat, lon, h }
            } else {
                let [x, y, z] = values;
                GpsPosition::Projected { x, y, z }
            };
            entries.push((image, position));
        }
        Ok(Self { entries })
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether the table has no rows.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// The position of `image`: the row naming it exactly as given, else the row naming its
    /// base name (or whose base name is its base name).
    pub fn position_for(&self, image: &Path) -> Option<GpsPosition> {
        let given = image.to_string_lossy();
        if let Some((_, p)) = self.entries.iter().find(|(i, _)| *i == given) {
            return Some(*p);
        }
        let base = image.file_name()?;
        self.entries
            .iter()
            .find(|(i, _)| Path::new(i).file_name() == Some(base))
            .map(|(_, p)| *p)
    }
}

fn split_fields(line: &str) -> Vec<&str> {
    line.split(',')
        .map(|f| {
            let f = f.trim();
            f.strip_prefix('"')
                .and_then(|f| f.strip_suffix('"'))
                .unwrap_or(f)
        })
        .collect()
}

/// An image that gave no view, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectFailure {
    /// The image as given.
    pub image: PathBuf,
    /// Why it gave no view (the detection error, a read error, a size mismatch or a missing
    /// GPS row).
    pub reason: String,
}

/// The outcome of [`detect_in_files`].
#[derive(Debug, Clone, PartialEq)]
pub struct DetectReport {
    /// One view per image whose board was found, in the order of the images.
    pub views: Vec<View>,
    /// `[width, height]` shared by the images, `None` if none could be read.
    pub image_size: Option<[u32; 2]>,
    /// The images that gave no view, in the order of the images.
    pub failures: Vec<DetectFailure>,
}

/// One image's detection: its size and corners, or its size (if it could be read) and why it
/// failed.
type FileOutcome = Result<([u32; 2], Vec<Point2<f64>>), (Option<[u32; 2]>, String)>;

/// Detects the target in every image (in parallel) and collects the views.
///
/// Each view's `id` is the file stem (made unique with a `_2`, `_3`... suffix), `image` the path
/// as given (the caller makes it relative to the `views.json` folder) and `antenna` the GPS
/// table's row for it. With a GPS table, an image without a row is a failure, since the
/// georeferenced pose needs every view tagged. With `image_size_check`, every image must have
/// the size of the first readable one; a differently sized image is a failure.
pub fn detect_in_files(
    images: &[PathBuf],
    target: &Target,
    gps: Option<&GpsTable>,
    image_size_check: bool,
) -> DetectReport {
    let options = DetectOptions::new(target.inner_corners);
    let results: Vec<FileOutcome> = images
        .par_iter()
        .map(|path| {
            if target.pattern != "chessboard" {
                return Err((
                    None,
                    format!("unsupported target pattern \"{}\"", target.pattern),
                ));
            }
            let image = image::ImageReader::open(path)
                .map_err(|e| e.to_string())
                .and_then(|r| r.with_guessed_format().map_err(|e| e.to_string()))
                .and_then(|r| r.decode().map_err(|e| e.to_string()))
                .map_err(|reason| {
                    (
                        None,
                        DetectError::Image {
                            path: path.clone(),
                            reason,
                        }
                        .to_string(),
                    )
                })?;
            let size = [image.width(), image.height()];
            detect_chessboard(&image, &options)
                .map(|corners| (size, corners))
                .map_err(|e| (Some(size), e.to_string()))
        })
        .collect();

    let image_size = results.iter().find_map(|r| match r {
        Ok((size, _)) | Err((Some(size), _)) => Some(*size),
        Err((None, _)) => None,
    });
    let mut report = DetectReport {
        views: Vec::new(),
        image_size,
        failures: Vec::new(),
    };
    let mut ids: HashMap<String, usize> = HashMap::new();
    for (path, result) in images.iter().zip(results) {
        let fail = |reason: String| DetectFailure {
            image: path.clone(),
            reason,
        };
        let size = match &result {
            Ok((size, _)) | Err((Some(size), _)) => Some(*size),
            Err((None, _)) => None,
        };
        if let (true, Some(size), Some(expected)) = (image_size_check, size, image_size) {
            if size != expected {
                report.failures.push(fail(format!(
                    "the image is {}×{} but the first image is {}×{}: all views must come from \
                     the same camera at the same resolution",
                    size[0], size[1], expected[0], expected[1]
                )));
                continue;
            }
        }
        let corners = match result {
            Ok((_, corners)) => corners,
            Err((_, reason)) => {
                report.failures.push(fail(reason));
                continue;
            }
        };
        let antenna = match gps {
            None => None,
            Some(table) => match table.position_for(path) {
                Some(p) => Some(p),
                None => {
                    report.failures.push(fail(format!(
                        "the GPS table has no row for it (add a row named '{}')",
                        path.file_name()
                            .unwrap_or(path.as_os_str())
                            .to_string_lossy()
                    )));
                    continue;
                }
            },
        };
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "view".into());
        let count = ids.entry(stem.clone()).or_insert(0);
        *count += 1;
        let id = if *count == 1 {
            stem
        } else {
            format!("{stem}_{count}")
        };
        report.views.push(View {
            id,
            image: Some(path.to_string_lossy().into_owned()),
            antenna,
            corners: corners.iter().map(|p| [p.x, p.y]).collect(),
        });
    }
    report
}
