//! Camera resection from ground control points (GCPs): the pose of a camera with known
//! intrinsics from pixels whose world positions were surveyed or read off a map.
//!
//! What is computed, for a camera model held fixed:
//!
//! 1. **Robust start.** Every GCP pixel is undistorted to a unit viewing ray. Random triples
//!    (seeded, so runs are repeatable) are solved by the P3P method of Grunert as given by
//!    Fischler & Bolles (1981) — the quartic in the ratio of two ray lengths, here built by
//!    exact polynomial elimination — and each of its up to four poses is scored by how many
//!    GCPs it reprojects within the threshold (RANSAC, Fischler & Bolles 1981, with the
//!    adaptive number of draws for 99.9 % confidence). P3P is used as the minimal solver
//!    instead of EPnP (Lepetit et al. 2009) because it needs one point fewer per draw, works
//!    unchanged for planar GCP sets (all on flat ground) where EPnP needs a separate planar
//!    case, and its exact solutions are what RANSAC scores; the consensus set is then refined
//!    directly by step 2, which makes the EPnP-on-inliers stage of the usual pipeline
//!    unnecessary for convergence.
//! 2. **Refinement.** Levenberg–Marquardt ([`crate::lm`], the 6 pose parameters as globals, no
//!    blocks) minimises the reprojection error of the inliers through the full lens model; the
//!    inlier set is re-evaluated with the refined pose until it is stable.
//!
//! Uncertainties come from the refinement's covariance scaled by the a-posteriori variance of
//! the inlier residuals (the GCP pixel noise is not known beforehand).
//!
//! GCP files are CSV with a header: `u,v,x,y,z` (projected coordinates, metres) or
//! `u,v,lat,lon,h` (degrees, metres, in a geographic `gps_crs`), in any column order, with an
//! optional `id` column; other columns are ignored. Blank lines and lines starting with `#`
//! are skipped.

use std::collections::HashSet;
use std::path::Path;

use nalgebra::{DMatrix, DVector, Matrix6, Point2, Point3, Rotation3, Unit, Vector3};
use sitecast_camera::{CameraFile, CameraModel, GeoPose, Pose};
use sitecast_geo::Crs;

use crate::error::CalibError;
use crate::georef::{
    cross_matrix, pose_uncertainty, positions_to_site, rigid_fit, HeightReference, DEFAULT_GPS_CRS,
};
use crate::lm::{self, BlockProblem, Evaluation, Settings};
use crate::projection::{pose_from_vector, pose_vector, update_pose_vector};

/// Fewest GCPs a resection accepts: three give up to four poses, the fourth decides.
pub const MIN_GCPS: usize = 4;
/// RANSAC stops once a draw free of outliers has been made with this probability.
const RANSAC_CONFIDENCE: f64 = 0.999;
/// A GCP set whose second principal extent is below this fraction of the first is collinear:
/// the rotation about the line is then undetermined.
const COLLINEAR_RATIO: f64 = 1e-3;
/// Triples whose triangle is flatter than this (sine of its largest-angle complement) are not
/// tried: P3P is ill-conditioned on nearly collinear points.
const MIN_TRIANGLE_SINE: f64 = 1e-3;
/// Reprojection error standing in for a GCP behind the camera, pixels.
const UNPROJECTABLE_PX: f64 = 1e4;
/// Rounds of re-evaluating the inliers after refinement.
const MAX_REFINEMENT_ROUNDS: usize = 5;

/// A ground control point: where a known world point appears in the image.
#[derive(Debug, Clone, PartialEq)]
pub struct Gcp {
    /// The `id` column, or the 1-based line number in the file when there is none.
    pub id: String,
    /// Pixel, OpenCV convention (pixel centres at integer coordinates).
    pub pixel: Point2<f64>,
    /// World position in the site CRS, metres.
    pub world: [f64; 3],
}

/// Options of [`resect`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PnpOptions {
    /// A GCP is an inlier when it reprojects within this distance, pixels (default 4).
    pub ransac_threshold_px: f64,
    /// Largest number of RANSAC draws (default 1000; fewer are made once the consensus is
    /// certain to 99.9 %).
    pub iterations: usize,
    /// Seed of the random draws.
    pub seed: u64,
}

impl Default for PnpOptions {
    fn default() -> Self {
        PnpOptions {
            ransac_threshold_px: 4.0,
            iterations: 1000,
            seed: 0,
        }
    }
}

/// The resected camera.
#[derive(Debug, Clone)]
pub struct PnpResult {
    /// The input model with the pose in the site CRS (`vertical_reference` is left unset:
    /// the caller knows the GCPs' heights).
    pub camera: CameraFile,
    /// Per GCP, in input order: used in the final solution.
    pub inliers: Vec<bool>,
    /// Per GCP, in input order: reprojection error with the final pose, pixels.
    pub residuals_px: Vec<f64>,
    /// RMS reprojection error of the inliers, pixels.
    pub rms_px: f64,
    /// σ of the camera centre along east, north, up, metres.
    pub position_std_m: [f64; 3],
    /// σ of yaw, pitch, roll, degrees.
    pub ypr_std_deg: [f64; 3],
}

/// Reads a GCP CSV file (format in the [module documentation](self)) and converts the world
/// positions to `site_crs`.
///
/// `gps_crs` is the CRS of the world columns: for `lat,lon,h` it defaults to EPSG:4979 and must
/// be geographic; for `x,y,z` it defaults to the site CRS and must not be geographic. Heights
/// are handled as in [`crate::georef`]; an ellipsoidal height left unconverted is logged as a
/// warning.
///
/// # Errors
/// [`CalibError::GcpRead`] if the file cannot be read; [`CalibError::GcpFile`] naming the line
/// and column for a missing header or column, a wrong field count, a value that is not a
/// finite number, a duplicate id, or a CRS of the wrong kind; [`CalibError::GeoTransform`]
/// if the conversion fails.
pub fn read_gcp_csv(
    path: &Path,
    gps_crs: Option<&str>,
    site_crs: &str,
    height: HeightReference,
) -> Result<Vec<Gcp>, CalibError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| CalibError::GcpRead {
        file: file.clone(),
        source,
    })?;
    let err = |line: usize, column: &str, reason: String| CalibError::GcpFile {
        file: file.clone(),
        line,
        column: column.to_string(),
        reason,
    };
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
    let (header_line, header) = lines.next().ok_or_else(|| {
        err(
            1,
            "(header)",
            "the file is empty; expected a header u,v,x,y,z or u,v,lat,lon,h".into(),
        )
    })?;
    let names: Vec<String> = header
        .split(',')
        .map(|h| h.trim().to_ascii_lowercase())
        .collect();
    let find = |name: &str| names.iter().position(|n| n == name);
    let geodetic = find("lat").is_some() || find("lon").is_some();
    let wanted: [&str; 5] = if geodetic {
        ["u", "v", "lon", "lat", "h"]
    } else {
        ["u", "v", "x", "y", "z"]
    };
    let mut columns = [0usize; 5];
    for (slot, name) in columns.iter_mut().zip(wanted) {
        *slot = find(name).ok_or_else(|| {
            err(
                header_line,
                name,
                format!(
                    "missing column; the header must name u,v,x,y,z (projected) or \
                     u,v,lat,lon,h (geographic), found {header:?}"
                ),
            )
        })?;
    }
    if geodetic && find("x").is_some() {
        return Err(err(
            header_line,
            "x",
            "both lat/lon and x columns: give either u,v,x,y,z or u,v,lat,lon,h".into(),
        ));
    }
    let id_column = find("id");

    let source_crs = gps_crs.unwrap_or(if geodetic { DEFAULT_GPS_CRS } else { site_crs });
    let source_is_geographic = Crs::from_user_input(source_crs)
        .map_err(|source| CalibError::GeoTransform {
            what: format!("GCP file '{file}'"),
            src_crs: source_crs.to_string(),
            site_crs: site_crs.to_string(),
            source: Box::new(source),
        })?
        .is_geographic();
    if geodetic != source_is_geographic {
        return Err(err(
            header_line,
            wanted[2],
            if geodetic {
                format!("lat/lon columns need a geographic CRS, but the GPS CRS is {source_crs}")
            } else {
                format!(
                    "x/y/z columns need a projected CRS, but {source_crs} is geographic; \
                     name the columns lat,lon,h"
                )
            },
        ));
    }

    let mut ids = HashSet::new();
    let mut rows = Vec::new();
    for (line, l) in lines {
        let fields: Vec<&str> = l.split(',').map(str::trim).collect();
        if fields.len() != names.len() {
            return Err(err(
                line,
                "(row)",
                format!("{} fields, the header has {}", fields.len(), names.len()),
            ));
        }
        let mut values = [0.0; 5];
        for (k, (&c, name)) in columns.iter().zip(wanted).enumerate() {
            let v: f64 = fields[c]
                .parse()
                .map_err(|_| err(line, name, format!("{:?} is not a number", fields[c])))?;
            if !v.is_finite() {
                return Err(err(line, name, format!("{v} is not a finite number")));
            }
            values[k] = v;
        }
        if geodetic && !(-90.0..=90.0).contains(&values[3]) {
            return Err(err(
                line,
                "lat",
                format!("{} is not a latitude in degrees", values[3]),
            ));
        }
        let id = match id_column {
            Some(c) if !fields[c].is_empty() => fields[c].to_string(),
            _ => line.to_string(),
        };
        if !ids.insert(id.clone()) {
            return Err(err(line, "id", format!("duplicate GCP id {id:?}")));
        }
        rows.push((
            id,
            Point2::new(values[0], values[1]),
            [values[2], values[3], values[4]],
        ));
    }
    let world: Vec<[f64; 3]> = rows.iter().map(|r| r.2).collect();
    let converted = positions_to_site(
        source_crs,
        site_crs,
        height,
        &world,
        &format!("GCP file '{file}'"),
    )?;
    for w in &converted.warnings {
        tracing::warn!("{w}");
    }
    Ok(rows
        .into_iter()
        .zip(converted.points)
        .map(|((id, pixel, _), world)| Gcp { id, pixel, world })
        .collect())
}

fn resection_error(reason: impl Into<String>) -> CalibError {
    CalibError::Resection {
        reason: reason.into(),
    }
}

/// Resects the camera `model` (held fixed) from GCPs in `site_crs` (method in the
/// [module documentation](self)).
///
/// # Errors
/// [`CalibError::Resection`] for fewer than [`MIN_GCPS`] GCPs, non-finite values, a pixel the
/// lens model cannot undistort, collinear GCPs, or when no pose explains at least
/// [`MIN_GCPS`] GCPs within the threshold.
pub fn resect(
    model: &CameraModel,
    gcps: &[Gcp],
    site_crs: &str,
    options: &PnpOptions,
) -> Result<PnpResult, CalibError> {
    if gcps.len() < MIN_GCPS {
        return Err(resection_error(format!(
            "{} GCP(s) given, at least {MIN_GCPS} are needed (8 or more, spread over the \
             image and in depth, to detect blunders)",
            gcps.len()
        )));
    }
    if !(options.ransac_threshold_px.is_finite() && options.ransac_threshold_px > 0.0) {
        return Err(resection_error(format!(
            "the RANSAC threshold must be a positive number of pixels, got {}",
            options.ransac_threshold_px
        )));
    }
    if let Some(g) = gcps
        .iter()
        .find(|g| !(g.pixel.iter().chain(&g.world).all(|v| v.is_finite())))
    {
        return Err(resection_error(format!(
            "GCP {:?} has a non-finite coordinate",
            g.id
        )));
    }
    // Local frame at the GCPs' centroid: site coordinates are ≈ 6.8e6 m.
    let origin = gcps
        .iter()
        .map(|g| Vector3::from(g.world))
        .sum::<Vector3<f64>>()
        / gcps.len() as f64;
    let world: Vec<Vector3<f64>> = gcps
        .iter()
        .map(|g| Vector3::from(g.world) - origin)
        .collect();
    check_not_collinear(&world)?;
    let rays: Vec<Unit<Vector3<f64>>> = gcps
        .iter()
        .map(|g| {
            model.unproject(&g.pixel).map_err(|e| {
                resection_error(format!(
                    "GCP {:?} at pixel ({}, {}): {e}",
                    g.id, g.pixel.x, g.pixel.y
                ))
            })
        })
        .collect::<Result<_, _>>()?;

    let threshold = options.ransac_threshold_px;
    let (r0, t0) = ransac(model, gcps, &world, &rays, options).ok_or_else(|| {
        resection_error(format!(
            "no pose reprojects at least {MIN_GCPS} GCPs within {threshold} px: check the \
             pixel and world columns (u = column, v = row; x = east), the CRS and the camera \
             model, or raise the threshold"
        ))
    })?;

    let mut pose = pose_vector(&r0, &t0);
    let mut inliers = inliers_of(&reprojection_errors(model, gcps, &world, &pose), threshold);
    let mut solution = None;
    for _ in 0..MAX_REFINEMENT_ROUNDS {
        let problem = PoseProblem {
            model,
            points: select(&world, &inliers),
            pixels: select(&gcps.iter().map(|g| g.pixel).collect::<Vec<_>>(), &inliers),
        };
        let s = lm::minimise(
            &problem,
            DVector::from_column_slice(&pose),
            Vec::new(),
            &Settings::default(),
        );
        pose = std::array::from_fn(|k| s.global[k]);
        solution = Some(s);
        let new = inliers_of(&reprojection_errors(model, gcps, &world, &pose), threshold);
        if new == inliers {
            break;
        }
        if new.iter().filter(|&&b| b).count() < MIN_GCPS {
            // The refinement moved away from a consensus; keep the last one that had it.
            break;
        }
        inliers = new;
    }
    let residuals_px = reprojection_errors(model, gcps, &world, &pose);
    let used: Vec<f64> = residuals_px
        .iter()
        .zip(&inliers)
        .filter(|(_, &b)| b)
        .map(|(r, _)| *r)
        .collect();
    let rms_px = (used.iter().map(|r| r * r).sum::<f64>() / used.len() as f64).sqrt();
    let (position_std_m, ypr_std_deg) = match solution.as_ref().and_then(|s| {
        s.global_covariance
            .as_ref()
            .map(|c| (c, s.variance_factor()))
    }) {
        Some((cov, factor)) if factor.is_finite() => {
            let cov: Matrix6<f64> = cov.fixed_view::<6, 6>(0, 0) * factor;
            pose_uncertainty(&pose, &cov)
        }
        _ => ([f64::NAN; 3], [f64::NAN; 3]),
    };
    let (r, t) = pose_from_vector(&pose);
    let centre = Point3::from(origin - r.inverse() * t);
    Ok(PnpResult {
        camera: CameraFile {
            model: model.clone(),
            pose: Some(GeoPose {
                crs: site_crs.to_string(),
                vertical_reference: None,
                pose: Pose::new(r, centre),
            }),
            extra: Default::default(),
        },
        inliers,
        residuals_px,
        rms_px,
        position_std_m,
        ypr_std_deg,
    })
}

fn select<T: Clone>(items: &[T], keep: &[bool]) -> Vec<T> {
    items
        .iter()
        .zip(keep)
        .filter(|(_, &k)| k)
        .map(|(x, _)| x.clone())
        .collect()
}

fn inliers_of(errors: &[f64], threshold: f64) -> Vec<bool> {
    errors.iter().map(|&e| e < threshold).collect()
}

fn check_not_collinear(world: &[Vector3<f64>]) -> Result<(), CalibError> {
    let scatter: nalgebra::Matrix3<f64> = world.iter().map(|w| w * w.transpose()).sum();
    let mut ev: Vec<f64> = scatter
        .symmetric_eigenvalues()
        .iter()
        .map(|e| e.max(0.0).sqrt())
        .collect();
    ev.sort_by(|a, b| b.total_cmp(a));
    if ev[1].is_nan() || ev[1] <= COLLINEAR_RATIO * ev[0] {
        return Err(resection_error(
            "the GCPs are (nearly) collinear, so the camera's rotation about their line is \
             undetermined: add GCPs away from that line",
        ));
    }
    Ok(())
}

/// Reprojection error of every GCP for a local-frame pose, pixels ([`UNPROJECTABLE_PX`] when
/// the point cannot be projected).
fn reprojection_errors(
    model: &CameraModel,
    gcps: &[Gcp],
    world: &[Vector3<f64>],
    pose: &[f64; 6],
) -> Vec<f64> {
    let (r, t) = pose_from_vector(pose);
    gcps.iter()
        .zip(world)
        .map(|(g, w)| {
            model
                .project(&(r * w + t))
                .map_or(UNPROJECTABLE_PX, |p| (p - g.pixel).norm())
        })
        .collect()
}

/// SplitMix64: a tiny, well-mixed generator, enough to draw RANSAC samples repeatably
/// without a dependency.
struct SplitMix64(u64);

impl SplitMix64 {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in 0..n (the modulo bias is below 1e-17 for GCP counts).
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// The pose with the largest consensus over seeded random triples, `None` if no pose has at
/// least [`MIN_GCPS`] inliers. Ties go to the smaller truncated squared error (MSAC).
fn ransac(
    model: &CameraModel,
    gcps: &[Gcp],
    world: &[Vector3<f64>],
    rays: &[Unit<Vector3<f64>>],
    options: &PnpOptions,
) -> Option<(Rotation3<f64>, Vector3<f64>)> {
    let n = gcps.len();
    let thr = options.ransac_threshold_px;
    let mut rng = SplitMix64(options.seed);
    let mut best: Option<(usize, f64, Rotation3<f64>, Vector3<f64>)> = None;
    let mut needed = options.iterations.max(1);
    let mut draw = 0;
    while draw < needed.min(options.iterations.max(1)) {
        draw += 1;
        let i = rng.below(n);
        let mut j = rng.below(n - 1);
        if j >= i {
            j += 1;
        }
        let mut k = rng.below(n - 2);
        for m in [i.min(j), i.max(j)] {
            if k >= m {
                k += 1;
            }
        }
        let idx = [i, j, k];
        if !well_shaped(&idx.map(|m| world[m])) {
            continue;
        }
        for (r, t) in p3p(&idx.map(|m| rays[m]), &idx.map(|m| world[m])) {
            let pose = pose_vector(&r, &t);
            let errors = reprojection_errors(model, gcps, world, &pose);
            let count = errors.iter().filter(|&&e| e < thr).count();
            let score: f64 = errors.iter().map(|e| (e * e).min(thr * thr)).sum();
            let better = best
                .as_ref()
                .is_none_or(|b| count > b.0 || (count == b.0 && score < b.1));
            if better {
                best = Some((count, score, r, t));
                let w = count as f64 / n as f64;
                let p_good = w.powi(3);
                needed = if p_good >= 1.0 - 1e-12 {
                    draw
                } else {
                    ((1.0 - RANSAC_CONFIDENCE).ln() / (1.0 - p_good).ln()).ceil() as usize
                };
            }
        }
    }
    best.filter(|b| b.0 >= MIN_GCPS).map(|b| (b.2, b.3))
}

/// Whether three points form a triangle that is not too flat for P3P.
fn well_shaped(p: &[Vector3<f64>; 3]) -> bool {
    let (a, b, c) = (p[1] - p[0], p[2] - p[0], p[2] - p[1]);
    let longest = a.norm().max(b.norm()).max(c.norm());
    // 2·area / longest² bounds the sine of the triangle's smallest angle from below.
    a.cross(&b).norm() > MIN_TRIANGLE_SINE * longest * longest
}

/// Polynomial product, coefficients in ascending powers.
fn poly_mul(a: &[f64], b: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; a.len() + b.len() - 1];
    for (i, x) in a.iter().enumerate() {
        for (j, y) in b.iter().enumerate() {
            out[i + j] += x * y;
        }
    }
    out
}

fn poly_add(a: &[f64], b: &[f64], scale_b: f64) -> Vec<f64> {
    let mut out = vec![0.0; a.len().max(b.len())];
    for (i, x) in a.iter().enumerate() {
        out[i] += x;
    }
    for (i, y) in b.iter().enumerate() {
        out[i] += scale_b * y;
    }
    out
}

fn poly_eval(c: &[f64], x: f64) -> f64 {
    c.iter().rev().fold(0.0, |acc, &k| acc * x + k)
}

/// Real roots of a polynomial of degree ≤ 4 (ascending coefficients), from the eigenvalues of
/// its companion matrix, polished by two Newton steps.
fn real_roots(c: &[f64]) -> Vec<f64> {
    let scale = c.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let Some(deg) = (1..c.len()).rev().find(|&d| c[d].abs() > 1e-12 * scale) else {
        return Vec::new();
    };
    let mut companion = DMatrix::zeros(deg, deg);
    for k in 0..deg {
        companion[(0, k)] = -c[deg - 1 - k] / c[deg];
        if k + 1 < deg {
            companion[(k + 1, k)] = 1.0;
        }
    }
    let derivative: Vec<f64> = (1..=deg).map(|k| k as f64 * c[k]).collect();
    companion
        .complex_eigenvalues()
        .iter()
        .filter(|z| z.im.abs() <= 1e-6 * z.re.abs().max(1.0))
        .map(|z| {
            let mut x = z.re;
            for _ in 0..2 {
                let d = poly_eval(&derivative, x);
                if d != 0.0 {
                    x -= poly_eval(&c[..=deg], x) / d;
                }
            }
            x
        })
        .collect()
}

/// P3P (Grunert's solution, as in Fischler & Bolles 1981): the poses `p_cam = R p + t` that
/// see world points `p` along unit rays `f`, up to four.
///
/// With distances s₁, s₂ = u s₁, s₃ = v s₁ from the centre, the law of cosines on the three
/// sides a = |p₂p₃|, b = |p₁p₃|, c = |p₁p₂| gives u as a rational function of v and a quartic
/// in v, built here by polynomial arithmetic rather than from hand-expanded coefficients.
fn p3p(f: &[Unit<Vector3<f64>>; 3], p: &[Vector3<f64>; 3]) -> Vec<(Rotation3<f64>, Vector3<f64>)> {
    let a2 = (p[1] - p[2]).norm_squared();
    let b2 = (p[0] - p[2]).norm_squared();
    let c2 = (p[0] - p[1]).norm_squared();
    let cos_alpha = f[1].dot(&f[2]);
    let cos_beta = f[0].dot(&f[2]);
    let cos_gamma = f[0].dot(&f[1]);
    let q = (a2 - c2) / b2;
    // u = N(v) / D(v) from subtracting the a² and c² equations (each divided by s₁²).
    let num = [1.0 + q, -2.0 * q * cos_beta, q - 1.0];
    let den = [2.0 * cos_gamma, -2.0 * cos_alpha];
    // c² equation × D²: b²(D² + N² − 2 cosγ N D) − c²(1 + v² − 2v cosβ) D² = 0.
    let d2 = poly_mul(&den, &den);
    let n2 = poly_mul(&num, &num);
    let nd = poly_mul(&num, &den);
    let lhs = poly_add(&poly_add(&d2, &n2, 1.0), &nd, -2.0 * cos_gamma);
    let side = poly_mul(&[1.0, -2.0 * cos_beta, 1.0], &d2);
    let quartic = poly_add(&lhs.iter().map(|x| x * b2).collect::<Vec<_>>(), &side, -c2);
    let mut out = Vec::new();
    for v in real_roots(&quartic) {
        let d = poly_eval(&den, v);
        if v <= 0.0 || d.abs() < 1e-12 {
            continue;
        }
        let u = poly_eval(&num, v) / d;
        let denom = 1.0 + v * v - 2.0 * v * cos_beta;
        if u <= 0.0 || denom <= 0.0 {
            continue;
        }
        let s1 = (b2 / denom).sqrt();
        let cam = [
            f[0].into_inner() * s1,
            f[1].into_inner() * (u * s1),
            f[2].into_inner() * (v * s1),
        ];
        if let Some((r, t, _)) = rigid_fit(p, &cam) {
            out.push((r, t));
        }
    }
    out
}

/// Reprojection of GCPs for a pose `[ω, t]` (world → camera, local frame), the globals of an
/// [`lm`] problem without blocks. Residuals are in pixels (σ = 1 px): the covariance is scaled
/// by the a-posteriori variance factor afterwards.
struct PoseProblem<'a> {
    model: &'a CameraModel,
    points: Vec<Vector3<f64>>,
    pixels: Vec<Point2<f64>>,
}

impl BlockProblem for PoseProblem<'_> {
    fn global_dim(&self) -> usize {
        6
    }
    fn block_count(&self) -> usize {
        0
    }
    fn block_dim(&self) -> usize {
        0
    }
    fn evaluate_block(&self, _global: &DVector<f64>, _i: usize, _b: &DVector<f64>) -> Evaluation {
        // There are no blocks, so the solver never asks.
        Evaluation {
            residuals: DVector::zeros(0),
            jacobian_global: DMatrix::zeros(0, 6),
            jacobian_block: DMatrix::zeros(0, 0),
        }
    }
    fn evaluate_global(&self, global: &DVector<f64>) -> Option<Evaluation> {
        let (r, t) = pose_from_vector(global.as_slice());
        let n = self.points.len();
        let mut residuals = DVector::zeros(2 * n);
        let mut jac = DMatrix::zeros(2 * n, 6);
        for (k, (p, obs)) in self.points.iter().zip(&self.pixels).enumerate() {
            let rp = r * p;
            match self.model.project_with_jacobian(&(rp + t)) {
                Some((px, d_cam)) => {
                    residuals[2 * k] = px.x - obs.x;
                    residuals[2 * k + 1] = px.y - obs.y;
                    // Left perturbation: ∂p_cam/∂δω = −[R p]×, ∂p_cam/∂δt = I.
                    let d_rot = -d_cam * cross_matrix(&rp);
                    jac.view_mut((2 * k, 0), (2, 3)).copy_from(&d_rot);
                    jac.view_mut((2 * k, 3), (2, 3)).copy_from(&d_cam);
                }
                None => {
                    // Behind the camera at a trial step: a large cost makes LM reject it.
                    residuals[2 * k] = UNPROJECTABLE_PX;
                    residuals[2 * k + 1] = UNPROJECTABLE_PX;
                }
            }
        }
        Some(Evaluation {
            residuals,
            jacobian_global: jac,
            jacobian_block: DMatrix::zeros(2 * n, 0),
        })
    }
    fn update_global(&self, global: &DVector<f64>, delta: &DVector<f64>) -> DVector<f64> {
        DVector::from_column_slice(&update_pose_vector(global.as_slice(), delta.as_slice()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sitecast_camera::Distortion;

    fn model() -> CameraModel {
        CameraModel::new(
            [1920, 1080],
            1660.0,
            1658.0,
            962.0,
            541.0,
            0.0,
            Distortion {
                k1: -0.12,
                k2: 0.05,
                p1: 3e-4,
                p2: -2e-4,
                k3: 0.0,
            },
        )
        .unwrap()
    }

    #[test]
    fn p3p_recovers_an_exact_pose_among_its_solutions() {
        let r = Rotation3::from_euler_angles(0.3, -0.2, 1.1);
        let t = Vector3::new(0.5, -1.0, 30.0);
        for pts in [
            [
                Vector3::new(3.0, 1.0, 2.0),
                Vector3::new(-4.0, 2.0, -1.0),
                Vector3::new(1.0, -5.0, 0.5),
            ],
            // Right-angled and in a plane through the camera's depth axis.
            [
                Vector3::new(0.0, 0.0, 0.0),
                Vector3::new(10.0, 0.0, 0.0),
                Vector3::new(0.0, 0.0, 10.0),
            ],
        ] {
            let rays = pts.map(|p| Unit::new_normalize(r * p + t));
            let sols = p3p(&rays, &pts);
            assert!(!sols.is_empty() && sols.len() <= 4);
            let best = sols
                .iter()
                .map(|(rs, ts)| ((rs.matrix() - r.matrix()).norm(), (ts - t).norm()))
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .unwrap();
            assert!(best.0 < 1e-8 && best.1 < 1e-6, "{best:?}");
        }
    }

    #[test]
    fn real_roots_of_a_quartic() {
        // (x − 1)(x − 2)(x + 3)(x² + 1) has degree 5: use the quartic (x − 1)(x − 2)(x + 3)(x − 0.5).
        let c = poly_mul(
            &poly_mul(&[-1.0, 1.0], &[-2.0, 1.0]),
            &poly_mul(&[3.0, 1.0], &[-0.5, 1.0]),
        );
        let mut roots = real_roots(&c);
        roots.sort_by(f64::total_cmp);
        let expected = [-3.0, 0.5, 1.0, 2.0];
        assert_eq!(roots.len(), 4);
        for (r, e) in roots.iter().zip(expected) {
            assert!((r - e).abs() < 1e-12, "{roots:?}");
        }
        assert!(real_roots(&[1.0, 0.0, 1.0]).is_empty());
    }

    #[test]
    fn exact_gcps_resect_exactly_with_lm_uncertainty() {
        let m = model();
        let truth = Pose::from_yaw_pitch_roll_deg(
            20.0,
            -2.5,
            0.4,
            Point3::new(628_000.0, 6_848_000.0, 172.0),
        );
        let gcps: Vec<Gcp> = [
            (100.0, 800.0, 30.0),
            (900.0, 1000.0, 25.0),
            (1800.0, 700.0, 60.0),
            (300.0, 200.0, 45.0),
            (1500.0, 150.0, 80.0),
            (960.0, 540.0, 120.0),
        ]
        .iter()
        .map(|&(u, v, d)| {
            let pixel = Point2::new(u, v);
            let ray = truth.ray_to_world(&m.unproject(&pixel).unwrap());
            let w = truth.centre() + ray * d;
            Gcp {
                id: format!("{u}"),
                pixel,
                world: [w.x, w.y, w.z],
            }
        })
        .collect();
        let r = resect(&m, &gcps, "EPSG:2154", &PnpOptions::default()).unwrap();
        let est = &r.camera.pose.as_ref().unwrap().pose;
        assert!((est.centre() - truth.centre()).norm() < 1e-6);
        assert!(est.rotation_angle_to_deg(&truth) < 1e-7);
        assert!(r.inliers.iter().all(|&b| b) && r.rms_px < 1e-6);
        assert_eq!(r.camera.pose.as_ref().unwrap().crs, "EPSG:2154");
    }

    fn write(text: &str) -> (tempfile::TempDir, std::path::PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("gcp.csv");
        std::fs::write(&path, text).unwrap();
        (dir, path)
    }

    #[test]
    fn csv_errors_name_the_line_and_column() {
        let cases = [
            ("", "line 1", "empty"),
            ("u,v,x,y\n1,2,3,4\n", "column 'z'", "missing column"),
            ("u,v,x,y,z\n1,2,3,4,5\n1,2,3,4\n", "line 3", "4 fields"),
            (
                "u,v,x,y,z\n1,2,3,4,5\n\n# c\n1,abc,3,4,5\n",
                "line 5, column 'v'",
                "not a number",
            ),
            ("u,v,x,y,z\n1,2,NaN,4,5\n", "line 2, column 'x'", "finite"),
            (
                "id,u,v,x,y,z\na,1,2,3,4,5\na,1,2,3,4,5\n",
                "line 3, column 'id'",
                "duplicate",
            ),
            (
                "u,v,lat,lon,h\n1,2,95,2,100\n",
                "line 2, column 'lat'",
                "latitude",
            ),
        ];
        for (text, place, reason) in cases {
            let (_dir, path) = write(text);
            let e = read_gcp_csv(&path, None, "EPSG:2154", HeightReference::AsGiven)
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("gcp.csv") && e.contains(place) && e.contains(reason),
                "{e}"
            );
        }
        let (_dir, path) = write("u,v,x,y,z\n1,2,3,4,5\n");
        let e = read_gcp_csv(
            &path,
            Some("EPSG:4979"),
            "EPSG:2154",
            HeightReference::AsGiven,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("column 'x'") && e.contains("lat,lon,h"), "{e}");
    }

    #[test]
    fn geodetic_gcps_are_converted_with_the_geoid_offset() {
        let (_dir, path) = write("u,v,lat,lon,h\n10,20,48.7745,2.0092,212.6\n");
        let g = read_gcp_csv(&path, None, "EPSG:2154", HeightReference::GeoidOffset(44.6)).unwrap();
        assert_eq!(g[0].id, "2");
        assert!((g[0].world[2] - 168.0).abs() < 1e-9);
        // Lambert-93 near Trappes (PROJ's value; a wrong axis order would be ~1000 km off).
        assert!((g[0].world[0] - 627_188.66).abs() < 0.1, "{:?}", g[0].world);
        assert!(
            (g[0].world[1] - 6_853_168.33).abs() < 0.1,
            "{:?}",
            g[0].world
        );
    }
}
