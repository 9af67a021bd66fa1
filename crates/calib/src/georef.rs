//! Georeferenced camera pose from GPS-tagged target views: the camera's centre and
//! orientation in the site CRS, with the intrinsics refined jointly.
//!
//! Each view of `views.json` shows the planar target and carries the GPS position of an
//! antenna fixed to it (`target.antenna_offset`, in the target frame). What is computed:
//!
//! 1. **Positions in the site CRS.** Every GPS position (antennas, and the camera's own
//!    `camera_position` when given) is converted from `gps_crs` (default EPSG:4979) to the
//!    site CRS with [`sitecast_geo::Transformer`]. Heights: when PROJ really transforms them
//!    (compound site CRS with the geoid grid installed, checked with
//!    [`Transformer::transforms_heights_at`]) that is used; otherwise
//!    [`HeightReference::GeoidOffset`] turns ellipsoidal into orthometric heights; an
//!    ellipsoidal height left as it is into a site CRS without a vertical datum is reported
//!    in the warnings (DTMs are orthometric: ≈ 45–50 m apart in France). What was done is
//!    recorded in the pose's `vertical_reference`. All numerics then run in a local `f64`
//!    frame centred on the mean antenna position (Lambert-93 northings are ≈ 6.8e6 m).
//! 2. **Closed-form start that blunders cannot outvote.** The antenna positions in the camera
//!    frame (board pose from the intrinsic calibration applied to the antenna offset) are
//!    matched to the measured ones, the camera's own GPS position being one more pair (it is
//!    the camera frame's origin): first by the least median of squares over triples of pairs
//!    ([`crate::consensus`]), which names the pairs that disagree, then by the least-squares
//!    rigid motion of Umeyama (1991) without scale (Kabsch) on the agreeing ones — about the
//!    camera's GPS position when it agrees. This alone is the classic two-step route
//!    (intrinsics fixed, rigid fit), kept as [`GeorefResult::initial_camera`]. A least-squares
//!    fit of all pairs is pulled by a blunder in proportion to its size: one antenna 500 m off
//!    turned the bundled camera from yaw 20.5° to 339.3° (issue 15).
//! 3. **Joint maximum-likelihood adjustment** ([`crate::lm`], block-sparse
//!    Levenberg–Marquardt): global parameters = the intrinsics (unless
//!    [`GeorefOptions::joint`] is off) and the camera pose in the local world frame; one block
//!    per view = the target's pose in the world frame. Residuals: every corner's reprojection
//!    through camera ∘ target pose (whitened by the pixel σ), every antenna's GPS position
//!    (target pose · antenna offset − measured, whitened by the GPS σ) and the camera's GPS
//!    position as a prior. The GPS positions tie all target poses to one rigid camera, which
//!    is information about the principal point and distortion that the target views alone
//!    lack: a cy error that a per-view pose would absorb as a tilt is now contradicted by the
//!    antennas.
//!
//! 4. **GPS outliers.** The pairs the consensus named are left out of the first adjustment;
//!    then each GPS position is tested against the adjusted rest (a likelihood ratio per
//!    antenna, a χ² of the residual for the camera's position; [`OUTLIER_SIGMAS`]), those in
//!    and out of the solution alike, and the adjustment is solved again from the consensus
//!    start until the set left out settles. The result is that of the same views with the
//!    blunders deleted. With rejection off (`--keep-gps-outliers`) they are named and kept.
//!
//! Uncertainties are propagated from the adjustment's covariance (the a-priori σs; see
//! [`GeorefResult::variance_factor`] to rescale), yaw/pitch/roll through a numeric Jacobian
//! of the angle conversion. A solution that leaves a corner unprojectable, or whose normal
//! matrix is singular (no σ), is an error, never a camera.

use std::collections::HashSet;

use nalgebra::{
    DMatrix, DVector, Isometry3, Matrix3, Matrix3x6, Matrix6, Point2, Point3, Rotation3, Vector3,
};
use serde_json::json;
use sitecast_camera::{CameraFile, GeoPose, Pose};
use sitecast_geo::{Crs, Transformer};

use crate::consensus::{kept_pairs, rigid_consensus, CHI2_3_MEDIAN};
use crate::error::CalibError;
use crate::intrinsics::IntrinsicsResult;
use crate::lm::{self, BlockProblem, Evaluation, Settings};
use crate::projection::{
    intrinsic_vector, model_from_intrinsics, pose_from_vector, pose_vector, project_with_model,
    update_pose_vector, INTRINSIC_DIM,
};
use crate::views::{GpsPosition, ViewsFile};

/// CRS of GPS positions when `views.json` names none: WGS 84 with ellipsoidal heights.
pub const DEFAULT_GPS_CRS: &str = "EPSG:4979";
/// GPS σ used when neither the options nor the file give one, metres (RTK-class receiver).
pub const DEFAULT_GPS_SIGMA_M: f64 = 0.02;
/// GPS positions beyond this many robust standard deviations of the adjusted rest (a
/// likelihood ratio beyond its square) are GPS outliers.
pub const OUTLIER_SIGMAS: f64 = 4.0;
/// Floor of the pixel σ, pixels: noise-free synthetic corners give an intrinsic RMS of ~0,
/// which must not become an infinite weight.
const MIN_PIXEL_SIGMA_PX: f64 = 1e-3;
/// Whitened residual standing in for a corner that cannot be projected (behind the camera or
/// outside the lens model) at a trial step: large, so LM rejects the step.
const UNPROJECTABLE_RESIDUAL: f64 = 1e3;
/// Rounds of outlier exclusion and re-solving.
const MAX_REJECTION_ROUNDS: usize = 5;
/// A view-by-view outlier statistic beyond this many times its limit is a blunder whatever the
/// camera and intrinsics do; below, the whole adjustment is solved again to decide.
const CLEAR_CUT: f64 = 100.0;

/// How heights are brought to the site's vertical reference when PROJ cannot do it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HeightReference {
    /// Heights pass as the CRS transformation leaves them.
    AsGiven,
    /// The input heights are ellipsoidal and the geoid undulation N (metres) is known:
    /// orthometric = ellipsoidal − N (N ≈ 44–50 m in mainland France). Ignored, with a
    /// warning, when PROJ already transforms the heights.
    GeoidOffset(f64),
}

/// Options of [`georeference`].
#[derive(Debug, Clone, PartialEq)]
pub struct GeorefOptions {
    /// The site CRS, e.g. `"EPSG:2154"` or `"EPSG:2154+5720"`.
    pub site_crs: String,
    /// Height handling (see [`HeightReference`]).
    pub height: HeightReference,
    /// σ of each GPS coordinate, metres; overrides `views.json`'s `gps_sigma_m`.
    pub gps_sigma_m: Option<f64>,
    /// σ of each corner coordinate, pixels; default the intrinsic calibration's RMS / √2 (its
    /// RMS is of point distances).
    pub pixel_sigma_px: Option<f64>,
    /// Refine the intrinsics jointly with the pose (default true).
    pub joint: bool,
    /// Which intrinsics ([`crate::projection::intrinsic_vector`] layout) the joint adjustment
    /// refines; `None`: those the intrinsic calibration estimated (σ > 0). Needed when the
    /// board poses came from known, fixed intrinsics (a camera calibrated elsewhere).
    pub free_intrinsics: Option<[bool; INTRINSIC_DIM]>,
    /// Exclude flagged GPS outliers and solve again.
    pub reject_gps_outliers: bool,
}

impl GeorefOptions {
    /// Defaults for a site CRS: heights as given, σs from the inputs, joint adjustment, GPS
    /// outliers flagged but kept.
    pub fn new(site_crs: &str) -> Self {
        GeorefOptions {
            site_crs: site_crs.to_string(),
            height: HeightReference::AsGiven,
            gps_sigma_m: None,
            pixel_sigma_px: None,
            joint: true,
            free_intrinsics: None,
            reject_gps_outliers: false,
        }
    }
}

/// The georeferenced camera and what is known about it.
#[derive(Debug, Clone)]
pub struct GeorefResult {
    /// Refined intrinsics and the pose in the site CRS (`vertical_reference` says what was
    /// done to the heights); `extra["calibration"]` summarises the adjustment.
    pub camera: CameraFile,
    /// The closed-form two-step answer (intrinsics of the intrinsic calibration, rigid fit
    /// of the target poses to the GPS positions): the adjustment's start, kept for comparison.
    pub initial_camera: CameraFile,
    /// σ of the camera centre along east, north, up, metres.
    pub position_std_m: [f64; 3],
    /// σ of yaw, pitch, roll, degrees.
    pub ypr_std_deg: [f64; 3],
    /// σ of `[fx, fy, cx, cy, k1, k2, p1, p2, k3]` (pixels, then unitless), 0 for parameters
    /// held fixed; the intrinsic calibration's own when `joint` is off.
    pub intrinsic_std: [f64; INTRINSIC_DIM],
    /// One entry per view with an antenna position and a target pose: (view id, adjusted
    /// antenna position − measured along east, north, up in metres, its length in metres,
    /// flagged as a GPS outlier — and excluded from the solution if rejection was asked).
    pub antenna_residuals_m: Vec<(String, [f64; 3], f64, bool)>,
    /// RMS reprojection error over all corners, pixels.
    pub rms_px: f64,
    /// `(view id, RMS reprojection error in pixels)` per view used.
    pub per_view_rms_px: Vec<(String, f64)>,
    /// Adjusted camera centre − its measured GPS position (east, north, up), metres.
    pub camera_gps_residual_m: Option<[f64; 3]>,
    /// The camera's own GPS position is a GPS outlier (and excluded from the solution if
    /// rejection was asked), like an antenna's.
    pub camera_position_outlier: bool,
    /// χ²/(m − n) of the adjustment: ≈ 1 when the pixel and GPS σs are right; multiply the
    /// standard deviations by its square root to use the a-posteriori noise instead.
    pub variance_factor: f64,
    /// Things the user should know (heights, outliers, skipped views, defaults used).
    pub warnings: Vec<String>,
}

/// Positions converted to the site CRS, and what was done to their heights.
#[derive(Debug, Clone)]
pub(crate) struct SitePositions {
    /// `[x, y, z]` in the site CRS.
    pub points: Vec<[f64; 3]>,
    /// The vertical reference of the converted z, as recorded in camera.json.
    pub vertical_reference: Option<String>,
    /// Height warnings.
    pub warnings: Vec<String>,
}

/// Converts points (traditional GIS order of `source_crs`) into `site_crs`, handling heights as
/// described in the module documentation; `what` names the points in messages.
pub(crate) fn positions_to_site(
    source_crs: &str,
    site_crs: &str,
    height: HeightReference,
    points: &[[f64; 3]],
    what: &str,
) -> Result<SitePositions, CalibError> {
    let geo_error = |source| CalibError::GeoTransform {
        what: what.to_string(),
        src_crs: source_crs.to_string(),
        site_crs: site_crs.to_string(),
        source: Box::new(source),
    };
    let src = Crs::from_user_input(source_crs).map_err(geo_error)?;
    let dst = Crs::from_user_input(site_crs).map_err(geo_error)?;
    let transformer = Transformer::new(&src, &dst).map_err(geo_error)?;
    let mut out = points.to_vec();
    transformer.transform_points(&mut out).map_err(geo_error)?;
    let proj_heights = match points.first() {
        Some(p) => transformer.transforms_heights_at(*p).map_err(geo_error)?,
        None => false,
    };
    let mut warnings = Vec::new();
    let dst_datum = dst.vertical_datum();
    let vertical_reference = if proj_heights {
        if let HeightReference::GeoidOffset(n) = height {
            warnings.push(format!(
                "{what}: the geoid offset {n} m was not applied: PROJ already transforms the \
                 heights from {src} to {dst}"
            ));
        }
        Some(format!(
            "{} (heights transformed by PROJ from {src})",
            dst_datum.unwrap_or_else(|| dst.to_string())
        ))
    } else if let HeightReference::GeoidOffset(n) = height {
        for p in &mut out {
            p[2] -= n;
        }
        Some(format!(
            "{} (ellipsoidal height − {n} m geoid offset)",
            dst_datum.unwrap_or_else(|| "orthometric".to_string())
        ))
    } else {
        if src.has_ellipsoidal_height() {
            warnings.push(format!(
                "{what}: heights are ellipsoidal ({src}) and pass unchanged into {dst}, which \
                 {}: they are ~45–50 m above the orthometric heights of French DTMs; give the \
                 geoid offset (orthometric = ellipsoidal − N) or a compound site CRS such as \
                 EPSG:2154+5720 with the IGN geoid grid installed",
                if dst_datum.is_some() {
                    "PROJ cannot reach here (geoid grid missing)"
                } else {
                    "has no vertical datum"
                }
            ));
        }
        // Heights pass as measured: say in whose terms, even when the CRS names no datum.
        Some(
            src.vertical_datum()
                .unwrap_or_else(|| format!("heights as given in {source_crs}")),
        )
    };
    Ok(SitePositions {
        points: out,
        vertical_reference,
        warnings,
    })
}

/// Least-squares rigid motion (no scale) taking `src` onto `dst`: `dst ≈ R src + t`
/// (Umeyama 1991 with the scale fixed at 1, i.e. Kabsch). Also returns the singular values
/// of the cross-covariance, descending, so callers can detect degenerate (collinear) sets.
/// `None` if fewer than 3 pairs or the SVD fails.
pub(crate) fn rigid_fit(
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
) -> Option<(Rotation3<f64>, Vector3<f64>, [f64; 3])> {
    if src.len() < 3 || src.len() != dst.len() {
        return None;
    }
    let n = src.len() as f64;
    let mu_s = src.iter().sum::<Vector3<f64>>() / n;
    let mu_d = dst.iter().sum::<Vector3<f64>>() / n;
    let h: Matrix3<f64> = src
        .iter()
        .zip(dst)
        .map(|(s, d)| (d - mu_d) * (s - mu_s).transpose())
        .sum();
    let svd = h.try_svd(true, true, 1e-15, 200)?;
    let (u, v_t) = (svd.u?, svd.v_t?);
    // Order the singular values (nalgebra does not sort them) to report them descending; the
    // reflection fix must flip the axis of the smallest one.
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| svd.singular_values[b].total_cmp(&svd.singular_values[a]));
    let mut d = Matrix3::identity();
    if (u * v_t).determinant() < 0.0 {
        d[(order[2], order[2])] = -1.0;
    }
    let r = Rotation3::from_matrix_unchecked(u * d * v_t);
    let t = mu_d - r * mu_s;
    let sv = order.map(|k| svd.singular_values[k]);
    Some((r, t, sv))
}

/// Covariance of the centre (metres) and yaw/pitch/roll (degrees) — in that order — of a
/// world → camera pose vector `v` (left-perturbation parameters) with covariance `cov`,
/// through a numeric Jacobian of the conversion.
pub(crate) fn centre_and_angles_covariance(v: &[f64; 6], cov: &Matrix6<f64>) -> Matrix6<f64> {
    let state = |delta: &[f64; 6]| {
        let (r, t) = pose_from_vector(&update_pose_vector(v, delta));
        let c = -(r.inverse() * t);
        let ypr = Pose::new(r, Point3::from(c)).yaw_pitch_roll_deg();
        [c.x, c.y, c.z, ypr[0], ypr[1], ypr[2]]
    };
    let mut jac = Matrix6::zeros();
    let h = 1e-7;
    for k in 0..6 {
        let (mut dp, mut dm) = ([0.0; 6], [0.0; 6]);
        dp[k] = h;
        dm[k] = -h;
        let (fp, fm) = (state(&dp), state(&dm));
        for row in 0..6 {
            let mut diff = fp[row] - fm[row];
            if row >= 3 {
                // Angles wrap (yaw at 0/360, roll at ±180).
                diff = (diff + 180.0).rem_euclid(360.0) - 180.0;
            }
            jac[(row, k)] = diff / (2.0 * h);
        }
    }
    jac * cov * jac.transpose()
}

/// Standard deviations of the centre (metres) and of yaw/pitch/roll (degrees) of a
/// world → camera pose vector `v` (left-perturbation parameters) with covariance `cov`.
pub(crate) fn pose_uncertainty(v: &[f64; 6], cov: &Matrix6<f64>) -> ([f64; 3], [f64; 3]) {
    let out = centre_and_angles_covariance(v, cov);
    let sd = |k: usize| out[(k, k)].max(0.0).sqrt();
    ([sd(0), sd(1), sd(2)], [sd(3), sd(4), sd(5)])
}

/// `[a]×`, the cross-product matrix: `[a]× b = a × b`.
pub(crate) fn cross_matrix(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// One view in the adjustment.
struct ViewData {
    id: String,
    /// (index into the target's corners, observed pixel) of the corners in use: those the
    /// intrinsic calibration rejected as outliers are left out.
    corners: Vec<(usize, Point2<f64>)>,
    /// Measured antenna position (local frame); `None` without GPS or when excluded.
    antenna: Option<Vector3<f64>>,
}

/// The joint adjustment as a [`BlockProblem`]. Globals: the free intrinsics, then the camera
/// pose `[ω, t]` (world → camera, local frame); blocks: each target's pose `[ω, t]`
/// (target → world).
struct Adjustment {
    image_size: [u32; 2],
    base_intrinsics: [f64; INTRINSIC_DIM],
    free: Vec<usize>,
    object_points: Vec<Point3<f64>>,
    antenna_offset: Point3<f64>,
    views: Vec<ViewData>,
    camera_prior: Option<Vector3<f64>>,
    sigma_px: f64,
    sigma_gps: f64,
}

impl Adjustment {
    fn intrinsics(&self, global: &DVector<f64>) -> [f64; INTRINSIC_DIM] {
        let mut k = self.base_intrinsics;
        for (j, &idx) in self.free.iter().enumerate() {
            k[idx] = global[j];
        }
        k
    }

    fn camera_pose(&self, global: &DVector<f64>) -> (Rotation3<f64>, Vector3<f64>) {
        pose_from_vector(&global.as_slice()[self.free.len()..])
    }

    /// Unwhitened corner residuals (pixels) of view `i`; `None` for unprojectable corners.
    fn pixel_residuals(
        &self,
        global: &DVector<f64>,
        i: usize,
        block: &DVector<f64>,
    ) -> Vec<Option<f64>> {
        let e = self.evaluate_block(global, i, block);
        let n = 2 * self.views[i].corners.len();
        e.residuals
            .iter()
            .take(n)
            .map(|&r| (r.abs() < UNPROJECTABLE_RESIDUAL).then_some(r * self.sigma_px))
            .collect()
    }

    /// The whitened residual of an antenna measured at `measured` (local frame) on the target
    /// at pose (`rb`, `tb`) — (target pose · antenna offset − measured) / σ_GPS — and its
    /// Jacobian in the target's left perturbation [δω, δt].
    fn antenna_rows(
        &self,
        rb: &Rotation3<f64>,
        tb: &Vector3<f64>,
        measured: &Vector3<f64>,
    ) -> (Vector3<f64>, Matrix3x6<f64>) {
        let ro = rb * self.antenna_offset.coords;
        let mut j = Matrix3x6::zeros();
        j.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(-cross_matrix(&ro) / self.sigma_gps));
        j.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(Matrix3::identity() / self.sigma_gps));
        ((ro + tb - measured) / self.sigma_gps, j)
    }
}

impl BlockProblem for Adjustment {
    fn global_dim(&self) -> usize {
        self.free.len() + 6
    }
    fn block_count(&self) -> usize {
        self.views.len()
    }
    fn block_dim(&self) -> usize {
        6
    }

    fn evaluate_block(&self, global: &DVector<f64>, i: usize, block: &DVector<f64>) -> Evaluation {
        let view = &self.views[i];
        let nf = self.free.len();
        let corner_rows = 2 * view.corners.len();
        let rows = corner_rows + if view.antenna.is_some() { 3 } else { 0 };
        let mut residuals = DVector::zeros(rows);
        let mut jg = DMatrix::zeros(rows, nf + 6);
        let mut jb = DMatrix::zeros(rows, 6);
        let (rc, tc) = self.camera_pose(global);
        let (rb, tb) = pose_from_vector(block.as_slice());
        // A trial step can make the intrinsics invalid (fx ≤ 0): every corner then counts as
        // unprojectable and LM rejects the step.
        let model = model_from_intrinsics(self.image_size, &self.intrinsics(global)).ok();
        let s = self.sigma_px;
        for (j, (corner, obs)) in view.corners.iter().enumerate() {
            let x = &self.object_points[*corner];
            let rx = rb * x.coords;
            let p_world = Point3::from(rx + tb);
            let row = 2 * j;
            let Some(p) = model
                .as_ref()
                .and_then(|m| project_with_model(m, &rc, &tc, &p_world))
            else {
                residuals[row] = UNPROJECTABLE_RESIDUAL;
                residuals[row + 1] = UNPROJECTABLE_RESIDUAL;
                continue;
            };
            residuals[row] = (p.pixel.x - obs.x) / s;
            residuals[row + 1] = (p.pixel.y - obs.y) / s;
            for (c, &idx) in self.free.iter().enumerate() {
                jg[(row, c)] = p.d_intrinsics[(0, idx)] / s;
                jg[(row + 1, c)] = p.d_intrinsics[(1, idx)] / s;
            }
            // ∂p_world/∂(δω, δt) of the target's left perturbation: [−[R x]×, I].
            let d_rot = -p.d_point * cross_matrix(&rx);
            for c in 0..6 {
                jg[(row, nf + c)] = p.d_pose[(0, c)] / s;
                jg[(row + 1, nf + c)] = p.d_pose[(1, c)] / s;
            }
            for c in 0..3 {
                for k in 0..2 {
                    jb[(row + k, c)] = d_rot[(k, c)] / s;
                    jb[(row + k, 3 + c)] = p.d_point[(k, c)] / s;
                }
            }
        }
        if let Some(measured) = view.antenna {
            let (r, j) = self.antenna_rows(&rb, &tb, &measured);
            residuals.rows_mut(corner_rows, 3).copy_from(&r);
            jb.view_mut((corner_rows, 0), (3, 6)).copy_from(&j);
        }
        Evaluation {
            residuals,
            jacobian_global: jg,
            jacobian_block: jb,
        }
    }

    fn evaluate_global(&self, global: &DVector<f64>) -> Option<Evaluation> {
        let measured = self.camera_prior?;
        let nf = self.free.len();
        let (rc, tc) = self.camera_pose(global);
        let rt = rc.inverse();
        let centre = -(rt * tc);
        // C = −Rᵀt; under R ← exp([δω]×)R, t ← t + δt: δC = −Rᵀ[t]× δω − Rᵀ δt.
        let d_rot = -(rt.matrix() * cross_matrix(&tc)) / self.sigma_gps;
        let d_t = -rt.matrix() / self.sigma_gps;
        let mut jg = DMatrix::zeros(3, nf + 6);
        jg.view_mut((0, nf), (3, 3)).copy_from(&d_rot);
        jg.view_mut((0, nf + 3), (3, 3)).copy_from(&d_t);
        Some(Evaluation {
            residuals: DVector::from_column_slice(
                ((centre - measured) / self.sigma_gps).as_slice(),
            ),
            jacobian_global: jg,
            jacobian_block: DMatrix::zeros(3, 0),
        })
    }

    fn update_global(&self, global: &DVector<f64>, delta: &DVector<f64>) -> DVector<f64> {
        let nf = self.free.len();
        let mut out = global.clone();
        for k in 0..nf {
            out[k] += delta[k];
        }
        let pose = update_pose_vector(&global.as_slice()[nf..], &delta.as_slice()[nf..]);
        out.as_mut_slice()[nf..].copy_from_slice(&pose);
        out
    }

    fn update_block(&self, block: &DVector<f64>, delta: &DVector<f64>) -> DVector<f64> {
        DVector::from_column_slice(&update_pose_vector(block.as_slice(), delta.as_slice()))
    }
}

fn invalid(item: impl Into<String>, reason: impl Into<String>) -> CalibError {
    CalibError::Georef {
        item: item.into(),
        reason: reason.into(),
    }
}

/// The georeferenced camera from GPS-tagged target views and their intrinsic calibration
/// (method in the [module documentation](self)).
///
/// # Errors
/// [`CalibError::Georef`] when the inputs cannot determine a pose (no antenna offset, fewer
/// than 3 views with both an antenna position and a target pose, collinear antennas, sizes
/// that do not match, a σ that is not positive, a GPS position of the wrong kind for
/// `gps_crs`), [`CalibError::GeoTransform`] when a CRS or a conversion fails.
pub fn georeference(
    views: &ViewsFile,
    intrinsics: &IntrinsicsResult,
    options: &GeorefOptions,
) -> Result<GeorefResult, CalibError> {
    let mut warnings = Vec::new();
    if intrinsics.board_to_camera.len() != views.views.len() {
        return Err(invalid(
            "intrinsics",
            format!(
                "{} target poses for {} views: pass the intrinsic calibration of this views file",
                intrinsics.board_to_camera.len(),
                views.views.len()
            ),
        ));
    }
    if intrinsics.model.image_size() != views.image_size {
        return Err(invalid(
            "image_size",
            format!(
                "the views are {:?} px but the intrinsics are for {:?} px",
                views.image_size,
                intrinsics.model.image_size()
            ),
        ));
    }
    let offset = views.target.antenna_offset.ok_or_else(|| {
        invalid(
            "target.antenna_offset",
            "missing: the GPS antenna's position on the target (metres, target frame) is \
             needed to relate the antenna positions to the target poses",
        )
    })?;
    let sigma_gps = options
        .gps_sigma_m
        .or(views.gps_sigma_m)
        .unwrap_or_else(|| {
            warnings.push(format!(
                "no GPS σ given (gps_sigma_m): {DEFAULT_GPS_SIGMA_M} m assumed; the weights \
                 and standard deviations depend on it"
            ));
            DEFAULT_GPS_SIGMA_M
        });
    // The intrinsic RMS is of point distances (≈ √2 σ for a per-axis σ).
    let sigma_px = options
        .pixel_sigma_px
        .unwrap_or(intrinsics.rms_px / std::f64::consts::SQRT_2)
        .max(MIN_PIXEL_SIGMA_PX);
    for (name, v) in [("gps_sigma_m", sigma_gps), ("pixel_sigma_px", sigma_px)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(invalid(
                name,
                format!("must be positive and finite, got {v}"),
            ));
        }
    }

    // (1) GPS positions into the site CRS: the antennas of the usable views, then the camera.
    let gps_crs = views.gps_crs.as_deref().unwrap_or(DEFAULT_GPS_CRS);
    let geographic = Crs::from_user_input(gps_crs)
        .map_err(|source| CalibError::GeoTransform {
            what: "gps_crs".into(),
            src_crs: gps_crs.into(),
            site_crs: options.site_crs.clone(),
            source: Box::new(source),
        })?
        .is_geographic();
    let check_kind = |p: &GpsPosition, item: String| match (p, geographic) {
        (GpsPosition::Geodetic { .. }, false) => Err(invalid(
            item,
            format!("lat/lon/h given but gps_crs {gps_crs} is not geographic; give x/y/z"),
        )),
        (GpsPosition::Projected { .. }, true) => Err(invalid(
            item,
            format!("x/y/z given but gps_crs {gps_crs} is geographic; give lat/lon/h"),
        )),
        _ => Ok(p.gis_order()),
    };
    let mut used = Vec::new(); // (view index, board_to_camera)
    let mut raw = Vec::new();
    let mut has_antenna = Vec::new();
    for (i, (v, pose)) in views
        .views
        .iter()
        .zip(&intrinsics.board_to_camera)
        .enumerate()
    {
        let Some(pose) = pose else {
            // The intrinsic calibration says why it left the view out (collinear or repeated
            // corners, a reprojection outlier…).
            let reason = intrinsics
                .per_view
                .get(i)
                .and_then(|r| r.rejected.as_deref())
                .unwrap_or("the intrinsic calibration has no target pose for it");
            warnings.push(format!("view \"{}\" skipped: {reason}", v.id));
            continue;
        };
        used.push((i, *pose));
        has_antenna.push(v.antenna.is_some());
        if let Some(a) = &v.antenna {
            raw.push(check_kind(a, format!("views[{i}] \"{}\".antenna", v.id))?);
        }
    }
    if raw.len() < 3 {
        return Err(invalid(
            "views",
            format!(
                "{} view(s) with both an antenna position and a target pose; at least 3 (better \
                 20 or more, spread over the field of view and in depth) are needed",
                raw.len()
            ),
        ));
    }
    let camera_raw = views
        .camera_position
        .as_ref()
        .map(|p| check_kind(p, "camera_position".into()))
        .transpose()?;
    raw.extend(camera_raw);
    let converted = positions_to_site(
        gps_crs,
        &options.site_crs,
        options.height,
        &raw,
        "GPS positions",
    )?;
    warnings.extend(converted.warnings.iter().cloned());
    let mut site_points = converted.points.clone();
    let camera_site = camera_raw.and_then(|_| site_points.pop());
    let n_ant = site_points.len() as f64;
    let origin = site_points
        .iter()
        .map(|p| Vector3::from(*p))
        .sum::<Vector3<f64>>()
        / n_ant;
    let local = |p: &[f64; 3]| Vector3::from(*p) - origin;
    let camera_local = camera_site.as_ref().map(local);

    // (2) Closed-form start: antennas in the camera frame vs in the world.
    let antenna_offset = Point3::from(offset);
    let mut views_data = Vec::with_capacity(used.len());
    let (mut in_camera, mut in_world) = (Vec::new(), Vec::new());
    let rejected: HashSet<(usize, usize)> = intrinsics
        .rejected_corners
        .iter()
        .map(|&(v, c, _)| (v, c))
        .collect();
    let mut measured = site_points.iter();
    for (&(i, pose), &antenna) in used.iter().zip(&has_antenna) {
        let v = &views.views[i];
        let a_world = if antenna {
            measured.next().map(local)
        } else {
            None
        };
        if let Some(w) = a_world {
            in_camera.push((pose * antenna_offset).coords);
            in_world.push(w);
        }
        views_data.push(ViewData {
            id: v.id.clone(),
            corners: v
                .image_points()
                .into_iter()
                .enumerate()
                .filter(|(c, _)| !rejected.contains(&(i, *c)))
                .collect(),
            antenna: a_world,
        });
    }
    let start = robust_start(&in_world, &in_camera, camera_local.as_ref(), sigma_gps)?;
    let (r_init, t_init) = (start.rotation, start.translation);

    // (3) Joint ML adjustment.
    let base_intrinsics = intrinsic_vector(&intrinsics.model);
    // Parameters the intrinsic calibration held fixed (σ = 0) stay fixed.
    let prior_std = intrinsics.std_dev.to_array();
    let free: Vec<usize> = if options.joint {
        (0..INTRINSIC_DIM)
            .filter(|&k| match options.free_intrinsics {
                Some(free) => free[k],
                None => prior_std[k] > 0.0,
            })
            .collect()
    } else {
        Vec::new()
    };
    let mut global: Vec<f64> = free.iter().map(|&k| base_intrinsics[k]).collect();
    global.extend(pose_vector(&r_init, &t_init));
    let blocks: Vec<DVector<f64>> = used
        .iter()
        .map(|&(_, b)| board_in_world(&r_init, &t_init, &b))
        .collect();
    let mut problem = Adjustment {
        image_size: views.image_size,
        base_intrinsics,
        free,
        object_points: views.target.object_points(),
        antenna_offset,
        views: views_data,
        camera_prior: camera_local,
        sigma_px,
        sigma_gps,
    };
    let all_antennas: Vec<Option<Vector3<f64>>> = problem.views.iter().map(|v| v.antenna).collect();
    let settings = Settings {
        max_iterations: 200,
        ..Settings::default()
    };
    // Blunders found by the consensus are left out from the first solution, so they cannot
    // pull it; then the adjusted residuals decide, and every re-solution starts again from the
    // consensus (a solution pulled into a wrong minimum is not a start to keep).
    let reject = options.reject_gps_outliers;
    let mut start_outliers = Vec::with_capacity(problem.views.len());
    let mut inliers = start.antenna_inliers.iter();
    for view in &problem.views {
        start_outliers.push(view.antenna.is_some() && !inliers.next().copied().unwrap_or(true));
    }
    let mut excluded = if reject {
        start_outliers
    } else {
        vec![false; problem.views.len()]
    };
    let mut camera_excluded = reject && !start.camera_inlier;
    let mut round = 0;
    let (solution, flags, camera_flag) = loop {
        for (view, (&all, &out)) in problem
            .views
            .iter_mut()
            .zip(all_antennas.iter().zip(&excluded))
        {
            view.antenna = if out { None } else { all };
        }
        problem.camera_prior = if camera_excluded { None } else { camera_local };
        if problem.views.iter().filter(|v| v.antenna.is_some()).count() < 3 {
            return Err(invalid(
                "views",
                "fewer than 3 antenna positions are left after excluding GPS outliers; \
                 check the GPS log and the antenna offset",
            ));
        }
        let solution = lm::minimise(
            &problem,
            DVector::from_vec(global.clone()),
            blocks.clone(),
            &settings,
        );
        let (flags, camera_flag) = flag_outliers(
            &mut problem,
            &solution,
            &all_antennas,
            camera_local,
            &settings,
        );
        let settled = flags == excluded && camera_flag == camera_excluded;
        if !reject || settled || round == MAX_REJECTION_ROUNDS {
            if reject && !settled {
                warnings.push(format!(
                    "the GPS outliers did not settle in {MAX_REJECTION_ROUNDS} rounds of \
                     exclusion: the solution leaves out those of the last round"
                ));
            }
            let flags = if reject { excluded } else { flags };
            let camera_flag = if reject { camera_excluded } else { camera_flag };
            break (solution, flags, camera_flag);
        }
        excluded = flags;
        camera_excluded = camera_flag;
        round += 1;
    };

    // Report.
    let nf = problem.free.len();
    let pose_vec: [f64; 6] = std::array::from_fn(|k| solution.global[nf + k]);
    let (rc, tc) = pose_from_vector(&pose_vec);
    let centre_local = -(rc.inverse() * tc);
    let centre = Point3::from(origin + centre_local);
    let (position_std_m, ypr_std_deg, intrinsic_std) = match &solution.global_covariance {
        Some(cov) => {
            let pose_cov: Matrix6<f64> = cov.fixed_view::<6, 6>(nf, nf).into_owned();
            let (p, a) = pose_uncertainty(&pose_vec, &pose_cov);
            let mut k_std = if nf > 0 {
                [0.0; INTRINSIC_DIM]
            } else {
                prior_std
            };
            for (j, &idx) in problem.free.iter().enumerate() {
                k_std[idx] = cov[(j, j)].max(0.0).sqrt();
            }
            (p, a, k_std)
        }
        None => {
            return Err(invalid(
                "views",
                "the adjustment's normal matrix is singular, so the pose has no standard \
                 deviation: the views do not determine every parameter (add views spread \
                 over the field of view and in depth, or hold intrinsics fixed)",
            ))
        }
    };
    let model = if nf > 0 {
        model_from_intrinsics(views.image_size, &problem.intrinsics(&solution.global))
            .map_err(|e| invalid("intrinsics", format!("the adjustment diverged: {e}")))?
    } else {
        intrinsics.model.clone()
    };

    let mut antenna_residuals_m = Vec::new();
    let mut per_view_rms_px = Vec::new();
    let (mut sum_sq, mut count) = (0.0, 0usize);
    for (k, view) in problem.views.iter().enumerate() {
        let res = problem.pixel_residuals(&solution.global, k, &solution.blocks[k]);
        let vals: Vec<f64> = res.iter().flatten().copied().collect();
        let ss: f64 = vals.iter().map(|r| r * r).sum();
        let pairs = vals.len() / 2;
        if res.len() != vals.len() {
            return Err(invalid(
                format!("view \"{}\"", view.id),
                format!(
                    "{} of its {} corners cannot be projected by the adjusted camera (behind \
                     it or outside its lens model): the adjustment found no camera that sees \
                     the target; check the GPS positions, their CRS and the antenna offset",
                    (res.len() - vals.len()) / 2,
                    res.len() / 2
                ),
            ));
        }
        sum_sq += ss;
        count += pairs;
        per_view_rms_px.push((view.id.clone(), (ss / pairs.max(1) as f64).sqrt()));
        if let Some(a) = all_antennas[k] {
            let r = antenna_residual(&problem, &solution.blocks[k], &a);
            antenna_residuals_m.push((view.id.clone(), [r.x, r.y, r.z], r.norm(), flags[k]));
        }
    }
    let outliers: Vec<&str> = antenna_residuals_m
        .iter()
        .filter(|a| a.3)
        .map(|a| a.0.as_str())
        .collect();
    if !outliers.is_empty() {
        warnings.push(format!(
            "GPS outlier(s) beyond {OUTLIER_SIGMAS} robust σ at view(s) {}: {}",
            outliers.join(", "),
            if options.reject_gps_outliers {
                "excluded from the solution"
            } else {
                "kept in the solution; check the GPS log or ask for their rejection"
            }
        ));
    }
    let camera_gps_residual_m = camera_local.map(|c| {
        let r = centre_local - c;
        if camera_flag {
            warnings.push(format!(
                "GPS outlier beyond {OUTLIER_SIGMAS} robust σ at the camera's own position \
                 (camera_position): {:.3} m from the adjusted centre; {}",
                r.norm(),
                if reject {
                    "excluded from the solution"
                } else {
                    "kept in the solution; check that position and its CRS"
                }
            ));
        }
        [r.x, r.y, r.z]
    });
    let rms_px = (sum_sq / count.max(1) as f64).sqrt();
    let vertical_reference = converted.vertical_reference.clone();
    let geo = |pose: Pose| GeoPose {
        crs: options.site_crs.clone(),
        vertical_reference: vertical_reference.clone(),
        pose,
    };
    let mut extra = serde_json::Map::new();
    extra.insert(
        "calibration".into(),
        json!({
            "method": if nf > 0 { "joint ML adjustment of intrinsics, camera pose and target poses with GPS" }
                      else { "ML adjustment of camera pose and target poses with GPS, intrinsics fixed" },
            "rms_px": rms_px,
            "views": problem.views.len(),
            "pixel_sigma_px": sigma_px,
            "gps_sigma_m": sigma_gps,
            "position_std_m": position_std_m,
            "yaw_pitch_roll_std_deg": ypr_std_deg,
        }),
    );
    let initial_centre = Point3::from(origin - r_init.inverse() * t_init);
    Ok(GeorefResult {
        camera: CameraFile {
            model,
            pose: Some(geo(Pose::new(rc, centre))),
            extra,
        },
        initial_camera: CameraFile {
            model: intrinsics.model.clone(),
            pose: Some(geo(Pose::new(r_init, initial_centre))),
            extra: serde_json::Map::new(),
        },
        position_std_m,
        ypr_std_deg,
        intrinsic_std,
        antenna_residuals_m,
        rms_px,
        per_view_rms_px,
        camera_gps_residual_m,
        camera_position_outlier: camera_flag,
        variance_factor: solution.variance_factor(),
        warnings,
    })
}

/// World → camera pose from antenna positions in the world (`world`) and in the camera frame
/// (`camera`), optionally about a known camera centre (all in the local frame).
fn closed_form_pose(
    world: &[Vector3<f64>],
    camera: &[Vector3<f64>],
    centre: Option<&Vector3<f64>>,
) -> Result<(Rotation3<f64>, Vector3<f64>), CalibError> {
    let degenerate = || {
        invalid(
            "views",
            "the antenna positions are (nearly) collinear, so the camera's rotation about \
             their line is undetermined: move the target across the field of view and in depth",
        )
    };
    let fit = match centre {
        // Rotation only: the camera centre is the camera frame's origin, so the vectors from
        // the known centre to the antennas must rotate onto the camera-frame antennas.
        Some(c) => {
            let mut src: Vec<Vector3<f64>> = world.iter().map(|w| w - c).collect();
            let mut dst = camera.to_vec();
            // The centre itself, as a pair, pins the fit's translation to zero.
            src.push(Vector3::zeros());
            dst.push(Vector3::zeros());
            rigid_fit(&src, &dst).map(|(r, _, sv)| (r, -(r * c), sv))
        }
        None => rigid_fit(world, camera),
    };
    let (r, t, sv) = fit.ok_or_else(degenerate)?;
    if sv[1].is_nan() || sv[1] <= 1e-6 * sv[0] {
        return Err(degenerate());
    }
    Ok((r, t))
}

/// The adjustment's start, and which GPS positions agree with it.
struct Start {
    rotation: Rotation3<f64>,
    translation: Vector3<f64>,
    /// Per antenna (in the order given): consistent with the start.
    antenna_inliers: Vec<bool>,
    /// The camera's own GPS position is consistent with the start (true without one).
    camera_inlier: bool,
}

/// World → camera pose that GPS blunders cannot outvote: the least-median rigid fit
/// ([`rigid_consensus`]) of the antennas' world positions, and the camera's own GPS position
/// as one more pair (it is the camera frame's origin), onto their camera-frame positions; then
/// [`closed_form_pose`] on the agreeing ones, about the camera's position when it agrees.
/// With only three antennas and no camera position nothing can vote: all are used.
fn robust_start(
    world: &[Vector3<f64>],
    camera: &[Vector3<f64>],
    centre: Option<&Vector3<f64>>,
    sigma_gps: f64,
) -> Result<Start, CalibError> {
    let mut src = world.to_vec();
    let mut dst = camera.to_vec();
    if let Some(c) = centre {
        src.push(*c);
        dst.push(Vector3::zeros());
    }
    let (antenna_inliers, camera_inlier) = match rigid_consensus(&src, &dst, sigma_gps) {
        Some(fit) => {
            let camera_inlier = centre.is_none() || fit.inliers[world.len()];
            (fit.inliers[..world.len()].to_vec(), camera_inlier)
        }
        None => (vec![true; world.len()], true),
    };
    let (w, c) = kept_pairs(world, camera, &antenna_inliers);
    if w.len() < 3 {
        return Err(invalid(
            "views",
            format!(
                "only {} of the {} antenna positions agree on one camera pose: the GPS \
                 positions are mostly wrong, or the antenna offset or gps_crs is",
                w.len(),
                world.len()
            ),
        ));
    }
    let (rotation, translation) = closed_form_pose(&w, &c, centre.filter(|_| camera_inlier))?;
    Ok(Start {
        rotation,
        translation,
        antenna_inliers,
        camera_inlier,
    })
}

/// Target → world pose vector from world → camera (R, t) and target → camera.
fn board_in_world(
    r_cam: &Rotation3<f64>,
    t_cam: &Vector3<f64>,
    board_to_camera: &Isometry3<f64>,
) -> DVector<f64> {
    // p_world = Rᵀ (p_cam − t) with p_cam = R_b p + t_b.
    let rt = r_cam.inverse();
    let r = rt * board_to_camera.rotation.to_rotation_matrix();
    let t = rt * (board_to_camera.translation.vector - t_cam);
    DVector::from_column_slice(&pose_vector(&r, &t))
}

/// Adjusted antenna position − measured, metres.
fn antenna_residual(
    problem: &Adjustment,
    block: &DVector<f64>,
    measured: &Vector3<f64>,
) -> Vector3<f64> {
    let (rb, tb) = pose_from_vector(block.as_slice());
    rb * problem.antenna_offset.coords + tb - measured
}

/// Flags the GPS positions that the rest of the adjustment contradicts, by a likelihood-ratio
/// test per antenna (Baarda's data snooping): twice the cost difference of the adjustment with
/// and without the antenna follows χ²₃ when its GPS position is right. The ratio is first
/// taken view by view — the view's target pose fitted, the camera and intrinsics held, to its
/// corners and antenna, then to its corners alone from there (a small distant target's tilt is
/// ambiguous from its corners; the antenna picks the branch) — and where that is not clear-cut
/// (below [`CLEAR_CUT`] times the limit) the whole adjustment is solved again without (or
/// with) the antenna, the camera and intrinsics free. A blunder is a ratio beyond
/// [`OUTLIER_SIGMAS`]² times the robust variance factor s² = max(1, median / 2.366) of the
/// antennas in the solution, so that an understated GPS σ does not flag every antenna. Antennas
/// in and out of the solution are judged alike, so one wrongly left out comes back. The
/// camera's own GPS position is judged on its residual r = adjusted centre − measured, of
/// covariance G − Σ while it is in the solution (G = s² σ²_GPS I, Σ the adjusted centre's
/// covariance) and G + Σ while it is out: a blunder when rᵀ C⁻¹ r exceeds [`OUTLIER_SIGMAS`]².
fn flag_outliers(
    problem: &mut Adjustment,
    solution: &lm::Solution,
    antennas: &[Option<Vector3<f64>>],
    camera_gps: Option<Vector3<f64>>,
    settings: &Settings,
) -> (Vec<bool>, bool) {
    let statistics: Vec<Option<f64>> = antennas
        .iter()
        .enumerate()
        .map(|(i, a)| {
            let measured = (*a)?;
            let block = &solution.blocks[i];
            let (with, pose) = fit_view_pose(
                problem,
                &solution.global,
                i,
                block,
                Some(measured),
                settings,
            )?;
            let (without, _) = fit_view_pose(problem, &solution.global, i, &pose, None, settings)?;
            Some((with - without).max(0.0))
        })
        .collect();
    let mut in_solution: Vec<f64> = statistics
        .iter()
        .zip(&problem.views)
        .filter(|(_, v)| v.antenna.is_some())
        .filter_map(|(t, _)| *t)
        .collect();
    in_solution.sort_by(f64::total_cmp);
    let median = in_solution
        .get(in_solution.len() / 2)
        .copied()
        .unwrap_or(0.0);
    let variance_factor = (median / CHI2_3_MEDIAN).max(1.0);
    let limit = OUTLIER_SIGMAS * OUTLIER_SIGMAS * variance_factor;
    let flags = statistics
        .iter()
        .enumerate()
        .map(|(k, t)| match (antennas[k], *t) {
            (None, _) => false,
            // Corners that no longer fit a pose cannot vouch for the antenna.
            (Some(_), None) => true,
            (Some(_), Some(t)) if t <= limit => false,
            (Some(a), Some(t)) if t < CLEAR_CUT * limit => {
                adjusted_likelihood_ratio(problem, solution, k, a, settings) > limit
            }
            (Some(_), Some(_)) => true,
        })
        .collect();
    let camera_flag = camera_gps.is_some_and(|measured| {
        let nf = problem.free.len();
        let v: [f64; 6] = std::array::from_fn(|k| solution.global[nf + k]);
        let (rc, tc) = pose_from_vector(&v);
        let r = -(rc.inverse() * tc) - measured;
        let centre_cov = solution.global_covariance.as_ref().map(|cov| {
            let pose_cov: Matrix6<f64> = cov.fixed_view::<6, 6>(nf, nf).into_owned();
            centre_and_angles_covariance(&v, &pose_cov)
                .fixed_view::<3, 3>(0, 0)
                .into_owned()
        });
        let g = Matrix3::identity() * (variance_factor * problem.sigma_gps.powi(2));
        let c = match centre_cov {
            Some(s) if problem.camera_prior.is_some() => g - s,
            Some(s) => g + s,
            None => g,
        };
        let t = c
            .cholesky()
            .map_or_else(|| r.norm_squared() / g[(0, 0)], |l| r.dot(&l.solve(&r)));
        t > OUTLIER_SIGMAS * OUTLIER_SIGMAS
    });
    (flags, camera_flag)
}

/// Twice the cost difference of the whole adjustment with and without antenna `k` (at
/// `antenna`), solved again from `solution` with it toggled, the other GPS positions as they
/// are: the likelihood-ratio statistic of that antenna with the camera and intrinsics free.
fn adjusted_likelihood_ratio(
    problem: &mut Adjustment,
    solution: &lm::Solution,
    k: usize,
    antenna: Vector3<f64>,
    settings: &Settings,
) -> f64 {
    let current = problem.views[k].antenna;
    problem.views[k].antenna = if current.is_some() {
        None
    } else {
        Some(antenna)
    };
    let other = lm::minimise(
        problem,
        solution.global.clone(),
        solution.blocks.clone(),
        settings,
    );
    problem.views[k].antenna = current;
    let (with, without) = if current.is_some() {
        (solution.cost, other.cost)
    } else {
        (other.cost, solution.cost)
    };
    (2.0 * (with - without)).max(0.0)
}

/// View `i`'s target pose alone, the camera and intrinsics held: its corners' residuals and,
/// when given, those of its antenna at `antenna` (local frame) — a one-block problem for
/// [`lm::minimise`].
struct ViewPose<'a> {
    adjustment: &'a Adjustment,
    global: &'a DVector<f64>,
    view: usize,
    antenna: Option<Vector3<f64>>,
}

impl BlockProblem for ViewPose<'_> {
    fn global_dim(&self) -> usize {
        0
    }
    fn block_count(&self) -> usize {
        1
    }
    fn block_dim(&self) -> usize {
        6
    }

    fn evaluate_block(&self, _: &DVector<f64>, _: usize, block: &DVector<f64>) -> Evaluation {
        let a = self.adjustment;
        let e = a.evaluate_block(self.global, self.view, block);
        let corner_rows = 2 * a.views[self.view].corners.len();
        let rows = corner_rows + if self.antenna.is_some() { 3 } else { 0 };
        let mut residuals = DVector::zeros(rows);
        let mut jb = DMatrix::zeros(rows, 6);
        residuals
            .rows_mut(0, corner_rows)
            .copy_from(&e.residuals.rows(0, corner_rows));
        jb.rows_mut(0, corner_rows)
            .copy_from(&e.jacobian_block.rows(0, corner_rows));
        if let Some(measured) = self.antenna {
            let (rb, tb) = pose_from_vector(block.as_slice());
            let (r, j) = a.antenna_rows(&rb, &tb, &measured);
            residuals.rows_mut(corner_rows, 3).copy_from(&r);
            jb.view_mut((corner_rows, 0), (3, 6)).copy_from(&j);
        }
        Evaluation {
            residuals,
            jacobian_global: DMatrix::zeros(rows, 0),
            jacobian_block: jb,
        }
    }

    fn update_block(&self, block: &DVector<f64>, delta: &DVector<f64>) -> DVector<f64> {
        self.adjustment.update_block(block, delta)
    }
}

/// View `i`'s target pose fitted to its corners — and to its antenna at `antenna` (local frame)
/// when given — the camera and intrinsics held at `global`, from `block`: the least sum of
/// squared whitened residuals and the pose reaching it; `None` when the corners cannot be
/// projected from the start.
fn fit_view_pose(
    problem: &Adjustment,
    global: &DVector<f64>,
    i: usize,
    block: &DVector<f64>,
    antenna: Option<Vector3<f64>>,
    settings: &Settings,
) -> Option<(f64, DVector<f64>)> {
    let start = problem.evaluate_block(global, i, block);
    let corner_rows = 2 * problem.views[i].corners.len();
    if start
        .residuals
        .rows(0, corner_rows)
        .iter()
        .any(|x| x.abs() >= UNPROJECTABLE_RESIDUAL)
    {
        return None;
    }
    let view = ViewPose {
        adjustment: problem,
        global,
        view: i,
        antenna,
    };
    let solution = lm::minimise(&view, DVector::zeros(0), vec![block.clone()], settings);
    let pose = solution.blocks.into_iter().next()?;
    Some((2.0 * solution.cost, pose))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rigid_fit_recovers_a_motion_and_reports_degeneracy() {
        let r = Rotation3::from_euler_angles(0.4, -1.2, 2.5);
        let t = Vector3::new(3.0, -7.0, 12.0);
        let src = [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(5.0, 1.0, 0.0),
            Vector3::new(-2.0, 4.0, 0.0),
            Vector3::new(1.0, 1.0, 0.0),
        ];
        let dst: Vec<Vector3<f64>> = src.iter().map(|p| r * p + t).collect();
        // Coplanar points: the reflection fix must pick the right sign.
        let (rf, tf, sv) = rigid_fit(&src, &dst).unwrap();
        assert!((rf.matrix() - r.matrix()).norm() < 1e-12 && (tf - t).norm() < 1e-12);
        assert!(sv[0] >= sv[1] && sv[1] >= sv[2] && sv[2] < 1e-9);
        let line = [Vector3::zeros(), Vector3::x(), Vector3::x() * 2.0];
        let (_, _, sv) = rigid_fit(&line, &line).unwrap();
        assert!(sv[1] < 1e-12 * sv[0]);
    }

    #[test]
    fn ellipsoidal_heights_into_a_crs_without_vertical_datum_warn() {
        let p = [[2.0092, 48.7745, 212.6]];
        let as_given = positions_to_site(
            "EPSG:4979",
            "EPSG:2154",
            HeightReference::AsGiven,
            &p,
            "GPS",
        )
        .unwrap();
        assert_eq!(as_given.points[0][2], 212.6);
        assert!(as_given.warnings[0].contains("ellipsoidal"));
        assert!(as_given.vertical_reference.unwrap().contains("ellipsoidal"));
        let offset = positions_to_site(
            "EPSG:4979",
            "EPSG:2154",
            HeightReference::GeoidOffset(44.6),
            &p,
            "GPS",
        )
        .unwrap();
        assert!((offset.points[0][2] - 168.0).abs() < 1e-9 && offset.warnings.is_empty());
    }

    #[test]
    fn pose_uncertainty_of_a_pure_translation_covariance() {
        // Camera at the origin looking north: σ(t) = 1 cm maps to σ(C) = 1 cm on each axis.
        let pose = Pose::from_yaw_pitch_roll_deg(0.0, 0.0, 0.0, Point3::origin());
        let v = pose_vector(pose.rotation_world_to_camera(), &Vector3::zeros());
        let mut cov = Matrix6::zeros();
        for k in 3..6 {
            cov[(k, k)] = 1e-4;
        }
        let (p, a) = pose_uncertainty(&v, &cov);
        for s in p {
            assert!((s - 0.01).abs() < 1e-6, "{p:?}");
        }
        assert!(a.iter().all(|s| *s < 1e-9), "{a:?}");
    }
}
