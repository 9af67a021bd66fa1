//! Intrinsic calibration from planar-target views: Zhang's method (Zhang 2000, §3) refined by
//! a joint maximum-likelihood adjustment (§3.2, eq. 14 extended by the distortion of §3.3,
//! eq. 18) with robust exclusion of outlying corners and views.
//!
//! The adjustment minimises Σ_views Σ_corners ‖m_ij − m̂(K, k, R_i, t_i, M_j)‖² over the
//! intrinsics [fx, fy, cx, cy, k1, k2, p1, p2, k3] (the global parameters of the block-sparse
//! Levenberg–Marquardt of [`crate::lm`]) and one 6-parameter pose per view (its blocks), with
//! residuals whitened by a nominal σ = 1 px. Fixed parameters are removed from the global
//! vector (a linear map reduced → full), so they stay exactly at their values and get a zero
//! standard deviation. The reported covariance is the solver's marginal covariance of the
//! intrinsics scaled by the a-posteriori variance factor χ²/(m − n), i.e. with the corner
//! noise σ estimated from the residuals.
//!
//! Robustness: the initialisation fits each view's homography robustly
//! ([`zhang::robust_homography`]), and the corners it leaves out stay out of the linear
//! distortion estimate and the first solve. After each solve the residuals give a robust
//! per-axis noise estimate σ̂ = 1.4826·MAD (the median absolute residual, zero-centred); whole
//! views whose typical (median) corner error is a gross outlier (> [`VIEW_RMS_FACTOR`]× the
//! median over the views) are excluded first, also before the first joint solve, as they bias
//! everything else, then every corner with ‖e‖ > threshold·σ̂; the problem is re-solved from
//! the previous solution until the exclusions no longer change (at most [`MAX_ROUNDS`]).

use nalgebra::{
    DMatrix, DVector, Isometry3, Matrix3, Point2, Point3, Rotation3, Translation3, UnitQuaternion,
    Vector2, Vector3,
};
use sitecast_camera::CameraModel;

use crate::error::CalibError;
use crate::lm::{self, BlockProblem, Evaluation, Settings, Termination};
use crate::projection::{
    model_from_intrinsics, pose_from_vector, pose_vector, project_with_model, update_pose_vector,
    INTRINSIC_DIM, INTRINSIC_NAMES,
};
use crate::views::{ViewsFile, MIN_VIEWS};
use crate::zhang::{self, KConstraints};

/// Before the first joint solve, with the approximate initial intrinsics, only views this
/// far off are excluded: a single displaced corner can raise its view's median error several
/// times there, through the pose it pulls.
const PRESCREEN_VIEW_FACTOR: f64 = 20.0;
/// Rounds of solve / exclude before the exclusions are taken as final.
pub const MAX_ROUNDS: usize = 5;
/// A view whose median corner error exceeds this multiple of the median over the views is
/// excluded.
pub const VIEW_RMS_FACTOR: f64 = 5.0;
/// Fewer views than this give a warning: distortion and principal point are then poorly
/// determined even when the solution exists.
pub const RECOMMENDED_VIEWS: usize = 10;
/// Boards whose normals all lie within this angle of the optical axis (degrees) give a
/// warning: the focal length is then poorly constrained (Zhang §5, fig. 4).
const FRONTO_PARALLEL_DEG: f64 = 15.0;
/// The union of the corners should span at least this fraction of the width and height.
const COVERAGE_FRACTION: f64 = 0.6;
/// A pair of parameters correlated more than this gives a warning.
const CORRELATION_WARNING: f64 = 0.99;
/// A focal length whose standard deviation exceeds this fraction of its value means the views
/// do not determine it.
const MAX_RELATIVE_FOCAL_SD: f64 = 0.1;
/// Boards all within this angle of each other (degrees) are reported as parallel.
const PARALLEL_BOARDS_DEG: f64 = 10.0;
/// Views whose homography fits their corners worse than [`VIEW_RMS_FACTOR`]× the median view
/// are kept out of the closed-form K, but never below this fraction of the image's mean side
/// ((w + h)/2): the floor stands for the misfit a homography leaves on a distorted board
/// (noise-free corners), which scales with the image, as does the misfit of mis-ordered
/// corners it must catch; 3 px for 1920×1080, 0.5 px for 320×180.
const MIN_FIT_LIMIT_FRACTION: f64 = 2e-3;
/// Corner residuals below this are never outliers, pixels: no detector is more precise, and
/// on noise-free data σ̂ is at rounding level, where a threshold·σ̂ test is meaningless.
const MIN_OUTLIER_PX: f64 = 0.01;
/// Residual, in pixels per axis, standing in for a corner that cannot be projected (behind
/// the camera or outside the lens model's valid region) during the iterations, so that steps
/// leading there are rejected.
const UNPROJECTABLE_PX: f64 = 1e4;
/// 1/Φ⁻¹(3/4): turns a median absolute deviation into a Gaussian standard deviation.
const MAD_TO_SIGMA: f64 = 1.4826;

/// What to estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntrinsicsOptions {
    /// Keep k3 at 0.
    pub fix_k3: bool,
    /// Keep p1 and p2 at 0.
    pub fix_tangential: bool,
    /// Keep fx/fy at its initial value, 1 (square pixels): the closed-form initialisation is
    /// then solved with fx = fy, as OpenCV's `CALIB_FIX_ASPECT_RATIO` without a guess.
    pub fix_aspect_ratio: bool,
    /// Keep the principal point at the image centre ((w − 1)/2, (h − 1)/2) (pixel centres at
    /// integer coordinates), as OpenCV's `CALIB_FIX_PRINCIPAL_POINT` without a guess.
    pub fix_principal_point: bool,
    /// Exclude outlying corners and views (default true).
    pub reject_outliers: bool,
    /// A corner whose residual norm exceeds this many robust σ is an outlier (default 5:
    /// for Gaussian noise a false rejection has probability e^(−12.5) ≈ 4e-6 per corner).
    pub outlier_threshold_sigma: f64,
    /// Known intrinsics ([`crate::projection::intrinsic_vector`] layout) to keep fixed: only
    /// the board poses are estimated (and outliers judged against them), as when a camera
    /// calibrated elsewhere is georeferenced. The other `fix_*` options are then moot.
    pub fixed_intrinsics: Option<[f64; INTRINSIC_DIM]>,
}

impl Default for IntrinsicsOptions {
    fn default() -> Self {
        IntrinsicsOptions {
            fix_k3: false,
            fix_tangential: false,
            fix_aspect_ratio: false,
            fix_principal_point: false,
            reject_outliers: true,
            outlier_threshold_sigma: 5.0,
            fixed_intrinsics: None,
        }
    }
}

/// How well one view fits.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewResidual {
    /// The view id.
    pub id: String,
    /// sqrt(mean squared point error) over its inlier corners, pixels (NaN for an excluded
    /// view).
    pub rms_px: f64,
    /// Largest inlier point error, pixels.
    pub max_px: f64,
    /// Corners used in the final solution.
    pub used_corners: usize,
    /// Why the whole view was excluded, if it was.
    pub rejected: Option<String>,
}

/// Standard deviations of the intrinsics (pixels for fx..cy, unitless for the distortion);
/// 0 for fixed parameters.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct IntrinsicStdDev {
    /// σ(fx), pixels.
    pub fx: f64,
    /// σ(fy), pixels.
    pub fy: f64,
    /// σ(cx), pixels.
    pub cx: f64,
    /// σ(cy), pixels.
    pub cy: f64,
    /// σ(k1).
    pub k1: f64,
    /// σ(k2).
    pub k2: f64,
    /// σ(p1).
    pub p1: f64,
    /// σ(p2).
    pub p2: f64,
    /// σ(k3).
    pub k3: f64,
}

impl IntrinsicStdDev {
    /// From the vector order [fx, fy, cx, cy, k1, k2, p1, p2, k3].
    pub fn from_array(s: [f64; INTRINSIC_DIM]) -> Self {
        let [fx, fy, cx, cy, k1, k2, p1, p2, k3] = s;
        IntrinsicStdDev {
            fx,
            fy,
            cx,
            cy,
            k1,
            k2,
            p1,
            p2,
            k3,
        }
    }

    /// In the vector order [fx, fy, cx, cy, k1, k2, p1, p2, k3].
    pub fn to_array(&self) -> [f64; INTRINSIC_DIM] {
        [
            self.fx, self.fy, self.cx, self.cy, self.k1, self.k2, self.p1, self.p2, self.k3,
        ]
    }
}

/// The calibrated camera and everything known about the fit.
#[derive(Debug, Clone)]
pub struct IntrinsicsResult {
    /// The camera (skew 0).
    pub model: CameraModel,
    /// sqrt(mean squared point error) over the inlier corners, pixels (as OpenCV's
    /// `calibrateCamera` reports it: ≈ √2·σ for per-axis noise σ).
    pub rms_px: f64,
    /// Per view, in the order of the views file.
    pub per_view: Vec<ViewResidual>,
    /// Standard deviations, scaled by the a-posteriori variance factor.
    pub std_dev: IntrinsicStdDev,
    /// Covariance of [fx, fy, cx, cy, k1, k2, p1, p2, k3] (same scaling; zero rows and
    /// columns for fixed parameters).
    pub covariance: [[f64; INTRINSIC_DIM]; INTRINSIC_DIM],
    /// Target-to-camera pose per view (p_cam = T p_board), `None` for excluded views.
    pub board_to_camera: Vec<Option<Isometry3<f64>>>,
    /// Excluded corners of used views: (view index, corner index, error in pixels).
    pub rejected_corners: Vec<(usize, usize, f64)>,
    /// Inlier residuals (view index, corner index, observed − projected in pixels).
    pub residuals: Vec<(usize, usize, [f64; 2])>,
    /// Conditions that make the result less reliable (also logged with `tracing::warn!`).
    pub warnings: Vec<String>,
    /// Levenberg–Marquardt iterations, over all rounds.
    pub iterations: usize,
}

/// The free intrinsics and how they map to the full vector: full = base + M·reduced.
struct Parametrisation {
    base: [f64; INTRINSIC_DIM],
    /// M: INTRINSIC_DIM × free, each column the effect of one free parameter.
    map: DMatrix<f64>,
}

impl Parametrisation {
    fn new(initial: [f64; INTRINSIC_DIM], options: &IntrinsicsOptions) -> Self {
        let mut columns: Vec<DVector<f64>> = vec![];
        let unit = |entries: &[(usize, f64)]| {
            let mut c = DVector::zeros(INTRINSIC_DIM);
            for &(i, v) in entries {
                c[i] = v;
            }
            c
        };
        if options.fix_aspect_ratio {
            // One focal parameter f = fy, fx = (fx/fy)·f with the ratio of the start.
            columns.push(unit(&[(0, initial[0] / initial[1]), (1, 1.0)]));
        } else {
            columns.push(unit(&[(0, 1.0)]));
            columns.push(unit(&[(1, 1.0)]));
        }
        if !options.fix_principal_point {
            columns.push(unit(&[(2, 1.0)]));
            columns.push(unit(&[(3, 1.0)]));
        }
        columns.push(unit(&[(4, 1.0)]));
        columns.push(unit(&[(5, 1.0)]));
        if !options.fix_tangential {
            columns.push(unit(&[(6, 1.0)]));
            columns.push(unit(&[(7, 1.0)]));
        }
        if !options.fix_k3 {
            columns.push(unit(&[(8, 1.0)]));
        }
        // The reduced vector is the offset from the start, so it starts at 0.
        Parametrisation {
            base: initial,
            map: DMatrix::from_columns(&columns),
        }
    }

    /// The camera of a reduced vector (the image size does not matter to projections).
    fn model(&self, reduced: &DVector<f64>) -> Option<CameraModel> {
        model_from_intrinsics([1, 1], &self.full(reduced)).ok()
    }

    fn dim(&self) -> usize {
        self.map.ncols()
    }

    /// The full vector; a fixed entry has a zero row in M, so it stays exactly at its base.
    fn full(&self, reduced: &DVector<f64>) -> [f64; INTRINSIC_DIM] {
        let delta = &self.map * reduced;
        std::array::from_fn(|i| self.base[i] + delta[i])
    }
}

/// The corners of one view that take part in the adjustment.
struct ActiveView {
    /// Index in the views file.
    index: usize,
    /// Corner indices used.
    corners: Vec<usize>,
}

struct Problem<'a> {
    param: &'a Parametrisation,
    object: &'a [Point3<f64>],
    observed: &'a [Vec<Point2<f64>>],
    views: &'a [ActiveView],
}

impl BlockProblem for Problem<'_> {
    fn global_dim(&self) -> usize {
        self.param.dim()
    }
    fn block_count(&self) -> usize {
        self.views.len()
    }
    fn block_dim(&self) -> usize {
        6
    }
    fn evaluate_block(&self, global: &DVector<f64>, i: usize, block: &DVector<f64>) -> Evaluation {
        let view = &self.views[i];
        let m = 2 * view.corners.len();
        let mut residuals = DVector::from_element(m, UNPROJECTABLE_PX);
        let mut jacobian_global = DMatrix::zeros(m, self.param.dim());
        let mut jacobian_block = DMatrix::zeros(m, 6);
        let Some(model) = self.param.model(global) else {
            return Evaluation {
                residuals,
                jacobian_global,
                jacobian_block,
            };
        };
        let (r, t) = pose_from_vector(block.as_slice());
        for (k, &c) in view.corners.iter().enumerate() {
            let Some(p) = project_with_model(&model, &r, &t, &self.object[c]) else {
                continue;
            };
            let obs = self.observed[view.index][c];
            // σ = 1 px: the whitened residual is the pixel error itself.
            residuals[2 * k] = p.pixel.x - obs.x;
            residuals[2 * k + 1] = p.pixel.y - obs.y;
            // ∂r/∂reduced = ∂r/∂full · M, written in place: a temporary matrix per corner
            // would be most of the cost of an evaluation.
            for (j, column) in self.param.map.column_iter().enumerate() {
                for row in 0..2 {
                    jacobian_global[(2 * k + row, j)] =
                        p.d_intrinsics.row(row).dot(&column.transpose());
                }
            }
            jacobian_block.rows_mut(2 * k, 2).copy_from(&p.d_pose);
        }
        Evaluation {
            residuals,
            jacobian_global,
            jacobian_block,
        }
    }
    fn update_block(&self, block: &DVector<f64>, delta: &DVector<f64>) -> DVector<f64> {
        DVector::from_row_slice(&update_pose_vector(block.as_slice(), delta.as_slice()))
    }
}

/// Per-view state while calibrating.
#[derive(Clone)]
struct ViewState {
    pose: Option<[f64; 6]>,
    rejected: Option<String>,
    /// Excluded corners.
    outliers: Vec<usize>,
}

/// Calibrates the intrinsics from the corner observations of `views`.
///
/// # Errors
/// [`CalibError::Views`] if `views` is invalid; [`CalibError::ParallelBoards`] or
/// [`CalibError::Unconstrained`] if the board orientations do not determine the camera;
/// [`CalibError::TooFewViews`] if fewer than three views remain usable.
pub fn calibrate_intrinsics(
    views: &ViewsFile,
    options: &IntrinsicsOptions,
) -> Result<IntrinsicsResult, CalibError> {
    views.validate("views")?;
    if !(options.outlier_threshold_sigma.is_finite() && options.outlier_threshold_sigma > 0.0) {
        return Err(CalibError::Failed(format!(
            "outlier threshold must be a positive number of σ, got {}",
            options.outlier_threshold_sigma
        )));
    }
    let image_size = views.image_size;
    let [w, h] = [f64::from(image_size[0]), f64::from(image_size[1])];
    let object = views.target.object_points();
    let observed: Vec<Vec<Point2<f64>>> = views.views.iter().map(|v| v.image_points()).collect();
    let mut state: Vec<ViewState> = views
        .views
        .iter()
        .map(|_| ViewState {
            pose: None,
            rejected: None,
            outliers: vec![],
        })
        .collect();

    // Initialisation (Zhang §3.1): homographies, K, poses, radial distortion. With known
    // intrinsics the homographies are fitted to the undistorted (ideal pinhole) corners, so the
    // initial poses are right even where the lens distorts most; otherwise a board near the
    // image border can start in the wrong basin of the planar pose ambiguity.
    let known_model = options
        .fixed_intrinsics
        .map(|known| model_from_intrinsics(image_size, &known))
        .transpose()
        .map_err(|e| {
            CalibError::Failed(format!("the given intrinsics are not a valid camera: {e}"))
        })?;
    let init_points: Vec<Vec<Point2<f64>>> = match &known_model {
        Some(model) => observed
            .iter()
            .map(|corners| ideal_pixels(model, corners))
            .collect(),
        None => observed.clone(),
    };
    // A gross corner error would corrupt its view's homography, and through it K, in
    // proportion to the error over the board's size in the image (so the more, the smaller
    // the camera's images): the homographies leave out the corners that fit them grossly
    // worse than the rest, and so does the linear distortion estimate below.
    let mut homographies = vec![None; views.views.len()];
    let mut init_outliers = vec![vec![]; views.views.len()];
    for (i, v) in views.views.iter().enumerate() {
        match zhang::robust_homography(
            &v.id,
            &object,
            &init_points[i],
            views.target.inner_corners,
            options.outlier_threshold_sigma,
            MIN_OUTLIER_PX,
        ) {
            Ok((hm, left_out)) => {
                homographies[i] = Some(hm);
                init_outliers[i] = left_out;
            }
            Err(e) => state[i].rejected = Some(format!("homography initialisation failed: {e}")),
        }
    }
    check_enough_views(views, &state)?;
    // Views whose corners fit no homography (e.g. mis-ordered corners) would corrupt the
    // closed-form K; they still enter the adjustment, where the view test decides.
    let fits: Vec<f64> = homographies.iter().flatten().map(|hm| hm.rms_px).collect();
    let fit_limit = (VIEW_RMS_FACTOR * median(&fits)).max(MIN_FIT_LIMIT_FRACTION * 0.5 * (w + h));
    let for_k: Vec<_> = homographies
        .iter()
        .flatten()
        .filter(|hm| hm.rms_px <= fit_limit)
        .map(|hm| hm.matrix)
        .collect();
    let k = match options.fixed_intrinsics {
        Some(known) => Matrix3::new(
            known[0], 0.0, known[2], 0.0, known[1], known[3], 0.0, 0.0, 1.0,
        ),
        None => {
            let constraints = KConstraints {
                principal_point: options
                    .fix_principal_point
                    .then_some([0.5 * (w - 1.0), 0.5 * (h - 1.0)]),
                unit_aspect: options.fix_aspect_ratio,
            };
            zhang::camera_matrix(image_size, &for_k, &constraints).map_err(|e| match e {
                CalibError::ParallelBoards { detail, .. } => CalibError::ParallelBoards {
                    views: for_k.len(),
                    detail,
                },
                other => other,
            })?
        }
    };
    for (i, hm) in homographies.iter().enumerate() {
        if let Some(hm) = hm {
            match zhang::extrinsics(&k, &hm.matrix) {
                Some((r, t)) => state[i].pose = Some(pose_vector(&r, &t)),
                None => {
                    state[i].rejected =
                        Some("no board pose from its homography (degenerate view)".into())
                }
            }
        }
    }
    check_enough_views(views, &state)?;
    let mut ideal = vec![];
    let mut seen = vec![];
    for (i, s) in state.iter().enumerate() {
        if let Some(v) = s.pose {
            let (r, t) = pose_from_vector(&v);
            for (c, p) in object.iter().enumerate() {
                if init_outliers[i].binary_search(&c).is_err() {
                    ideal.push(r * p.coords + t);
                    seen.push(observed[i][c]);
                }
            }
        }
    }
    let [k1, k2] = zhang::radial_distortion(&k, &ideal, &seen);
    let mut initial = [
        k[(0, 0)],
        k[(1, 1)],
        k[(0, 2)],
        k[(1, 2)],
        k1,
        k2,
        0.0,
        0.0,
        0.0,
    ];
    // A poor linear distortion estimate can put corners beyond the polynomial's fold, where
    // they cannot be projected; start without distortion then.
    let projectable = model_from_intrinsics(image_size, &initial)
        .map(|m| ideal.iter().all(|p| m.project(p).is_some()))
        .unwrap_or(false);
    if !projectable {
        initial[4] = 0.0;
        initial[5] = 0.0;
    }
    let param = match options.fixed_intrinsics {
        Some(known) => Parametrisation {
            base: known,
            map: DMatrix::zeros(INTRINSIC_DIM, 0),
        },
        None => Parametrisation::new(initial, options),
    };
    let settings = Settings::default();
    let mut iterations = 0;
    // The corners the homographies left out stay out of the first solve, so that they cannot
    // drag their views' poses and inflate every other error of those views; the corner test
    // after each solve judges them again, with the rest. A view whose homography fits badly
    // even so (e.g. mis-ordered corners) keeps them all: what was left out means nothing there.
    if options.reject_outliers {
        for ((s, left_out), hm) in state.iter_mut().zip(init_outliers).zip(&homographies) {
            if hm.is_some_and(|hm| hm.rms_px <= fit_limit) {
                s.outliers = left_out;
            }
        }
    }

    // Pre-screen: fit each pose alone with the initial intrinsics and drop views that are
    // gross outliers already (e.g. mis-ordered corners), which would otherwise drag the
    // joint adjustment to a meaningless minimum. Corners are only tested after the joint
    // adjustment, when the intrinsics are right.
    if options.reject_outliers {
        let fixed = Parametrisation {
            base: param.base,
            map: DMatrix::zeros(INTRINSIC_DIM, 0),
        };
        let (solution, _) = solve_round(
            &fixed,
            &object,
            &observed,
            &mut state,
            DVector::zeros(0),
            &settings,
        );
        iterations += solution.iterations;
        if let Some(model) = fixed.model(&solution.global) {
            let errors = corner_errors(&model, &object, &observed, &state);
            reject_gross_views(
                &mut state,
                &errors,
                options.outlier_threshold_sigma,
                PRESCREEN_VIEW_FACTOR,
            );
        }
    }

    // Adjustment with robust exclusion.
    let mut global = DVector::zeros(param.dim());
    let mut final_solution = None;
    let mut unconverged = false;
    let mut unsettled = false;
    for round in 0..MAX_ROUNDS {
        check_enough_views(views, &state)?;
        let (solution, active) =
            solve_round(&param, &object, &observed, &mut state, global, &settings);
        iterations += solution.iterations;
        unconverged = solution.termination == Termination::MaxIterations;
        global = solution.global.clone();
        let model = param
            .model(&global)
            .ok_or_else(|| CalibError::Failed("the focal length became non-positive".into()))?;
        let errors = corner_errors(&model, &object, &observed, &state);
        final_solution = Some((solution, active));
        if !options.reject_outliers {
            break;
        }
        // Corners until their exclusions settle, then whole views: until a view's pose is
        // fitted without its outlying corners, they inflate its other errors too.
        let mut next = state.clone();
        let changed = update_corner_exclusions(
            &mut next,
            &errors,
            options.outlier_threshold_sigma,
            object.len(),
        ) || reject_gross_views(
            &mut next,
            &errors,
            options.outlier_threshold_sigma,
            VIEW_RMS_FACTOR,
        );
        if !changed {
            break;
        }
        if round == MAX_ROUNDS - 1 {
            // Keep the exclusions the final solution was computed with.
            unsettled = true;
            break;
        }
        state = next;
    }
    let Some((solution, active)) = final_solution else {
        return Err(CalibError::Failed("no adjustment was run".into()));
    };
    let intrinsics = param.full(&global);
    let model = model_from_intrinsics(image_size, &intrinsics)
        .map_err(|e| CalibError::Failed(format!("the solution is not a valid camera: {e}")))?;

    // Covariance of the full vector: M C Mᵀ, scaled by the variance factor.
    let variance_factor = solution.variance_factor();
    let cov_reduced =
        solution
            .global_covariance
            .clone()
            .ok_or_else(|| CalibError::Unconstrained {
                parameter: "the set of intrinsics".into(),
                reason: "the normal equations are singular".into(),
            })?;
    let scale = if variance_factor.is_finite() {
        variance_factor
    } else {
        1.0
    };
    let cov = &param.map * cov_reduced * param.map.transpose() * scale;
    let covariance: [[f64; INTRINSIC_DIM]; INTRINSIC_DIM] =
        std::array::from_fn(|i| std::array::from_fn(|j| cov[(i, j)]));
    let sd: [f64; INTRINSIC_DIM] = std::array::from_fn(|i| cov[(i, i)].max(0.0).sqrt());

    let poses: Vec<(Rotation3<f64>, Vector3<f64>)> = active
        .iter()
        .filter_map(|a| state[a.index].pose.map(|v| pose_from_vector(&v)))
        .collect();
    for (i, name) in ["fx", "fy"].iter().enumerate() {
        let relative = sd[i] / intrinsics[i];
        // NaN (no usable covariance) counts as undetermined too.
        if relative.is_nan() || relative > MAX_RELATIVE_FOCAL_SD {
            let spread = max_pairwise_normal_angle_deg(&poses);
            if spread < PARALLEL_BOARDS_DEG {
                return Err(CalibError::ParallelBoards {
                    views: poses.len(),
                    detail: format!("; the largest angle between two boards is {spread:.1}°"),
                });
            }
            return Err(CalibError::Unconstrained {
                parameter: (*name).into(),
                reason: format!("σ = {:.0} % of its value", 100.0 * relative),
            });
        }
    }

    // Residuals, per-view statistics, poses.
    let errors = corner_errors(&model, &object, &observed, &state);
    let mut residuals = vec![];
    let mut rejected_corners = vec![];
    let mut per_view = vec![];
    let mut board_to_camera = vec![];
    let mut sum_sq = 0.0;
    let mut inliers = 0usize;
    for (i, (v, s)) in views.views.iter().zip(&state).enumerate() {
        let mut view_sq = 0.0;
        let mut view_max: f64 = 0.0;
        let mut used = 0;
        if s.rejected.is_none() {
            for (c, e) in errors[i].iter().enumerate() {
                if s.outliers.contains(&c) {
                    rejected_corners.push((i, c, e.map_or(f64::INFINITY, |e| e.norm())));
                    continue;
                }
                let Some(e) = e else { continue };
                residuals.push((i, c, [e.x, e.y]));
                view_sq += e.norm_squared();
                view_max = view_max.max(e.norm());
                used += 1;
            }
            sum_sq += view_sq;
            inliers += used;
        }
        let rms = if used > 0 {
            (view_sq / used as f64).sqrt()
        } else {
            f64::NAN
        };
        per_view.push(ViewResidual {
            id: v.id.clone(),
            rms_px: rms,
            max_px: view_max,
            used_corners: used,
            rejected: s.rejected.clone(),
        });
        board_to_camera.push(match (&s.rejected, s.pose) {
            (None, Some(p)) => {
                let (r, t) = pose_from_vector(&p);
                Some(Isometry3::from_parts(
                    Translation3::from(t),
                    UnitQuaternion::from_rotation_matrix(&r),
                ))
            }
            _ => None,
        });
    }
    let rms_px = (sum_sq / inliers.max(1) as f64).sqrt();

    let mut warnings = vec![];
    if unconverged {
        warnings.push(format!(
            "the adjustment stopped at its iteration limit ({}) before converging",
            settings.max_iterations
        ));
    }
    if unsettled {
        warnings.push(format!(
            "the outlier exclusions were still changing after {MAX_ROUNDS} rounds; check the \
             rejected corners"
        ));
    }
    coverage_warnings(
        &mut warnings,
        &poses,
        &residuals,
        &observed,
        [w, h],
        &cov,
        &param,
    );
    for wmsg in &warnings {
        tracing::warn!("{wmsg}");
    }
    Ok(IntrinsicsResult {
        model,
        rms_px,
        per_view,
        std_dev: IntrinsicStdDev::from_array(sd),
        covariance,
        board_to_camera,
        rejected_corners,
        residuals,
        warnings,
        iterations,
    })
}

/// The pinhole pixels K·(undistorted ray) of distorted observations; a corner the lens model
/// cannot invert keeps its observed position (the adjustment then judges it).
fn ideal_pixels(model: &CameraModel, corners: &[Point2<f64>]) -> Vec<Point2<f64>> {
    corners
        .iter()
        .map(|c| match model.unproject(c) {
            Ok(ray) => Point2::new(
                model.fx() * ray.x / ray.z + model.cx(),
                model.fy() * ray.y / ray.z + model.cy(),
            ),
            Err(_) => *c,
        })
        .collect()
}

/// Errors observed − projected of every corner of every view with a pose (`None` where a
/// corner cannot be projected).
fn corner_errors(
    model: &CameraModel,
    object: &[Point3<f64>],
    observed: &[Vec<Point2<f64>>],
    state: &[ViewState],
) -> Vec<Vec<Option<Vector2<f64>>>> {
    state
        .iter()
        .zip(observed)
        .map(|(s, obs)| match (s.rejected.as_ref(), s.pose) {
            (None, Some(v)) => {
                let (r, t) = pose_from_vector(&v);
                object
                    .iter()
                    .zip(obs)
                    .map(|(p, o)| model.project(&(r * p.coords + t)).map(|q| o - q))
                    .collect()
            }
            _ => vec![],
        })
        .collect()
}

/// Runs the adjustment over the usable views from their current poses and `global`, and
/// stores the refined poses.
fn solve_round(
    param: &Parametrisation,
    object: &[Point3<f64>],
    observed: &[Vec<Point2<f64>>],
    state: &mut [ViewState],
    global: DVector<f64>,
    settings: &Settings,
) -> (lm::Solution, Vec<ActiveView>) {
    let active: Vec<ActiveView> = state
        .iter()
        .enumerate()
        .filter(|(_, s)| s.rejected.is_none() && s.pose.is_some())
        .map(|(index, s)| ActiveView {
            index,
            corners: (0..object.len())
                .filter(|c| !s.outliers.contains(c))
                .collect(),
        })
        .collect();
    let blocks = active
        .iter()
        .map(|a| DVector::from_row_slice(&state[a.index].pose.unwrap_or_default()))
        .collect();
    let problem = Problem {
        param,
        object,
        observed,
        views: &active,
    };
    let solution = lm::minimise(&problem, global, blocks, settings);
    for (a, b) in active.iter().zip(&solution.blocks) {
        state[a.index].pose = Some(std::array::from_fn(|j| b[j]));
    }
    (solution, active)
}

/// Robust per-axis σ̂ (1.4826·MAD of the inliers' error components) and per-view median
/// error norm of the inliers (`None` for excluded views). Unprojectable corners count as gross
/// errors.
fn robust_statistics(
    state: &[ViewState],
    errors: &[Vec<Option<Vector2<f64>>>],
) -> (f64, Vec<Option<f64>>) {
    let mut components = vec![];
    let mut view_medians = vec![];
    for (s, errs) in state.iter().zip(errors) {
        if s.rejected.is_some() {
            view_medians.push(None);
            continue;
        }
        let mut norms = vec![];
        for (c, e) in errs.iter().enumerate() {
            if s.outliers.contains(&c) {
                continue;
            }
            let e = e.unwrap_or(Vector2::repeat(UNPROJECTABLE_PX));
            components.push(e.x.abs());
            components.push(e.y.abs());
            norms.push(e.norm());
        }
        view_medians.push((!norms.is_empty()).then(|| median(&norms)));
    }
    (MAD_TO_SIGMA * median(&components), view_medians)
}

/// Excludes the views whose typical corner error is more than `factor` times that of the
/// views; returns whether any was.
///
/// The test uses each view's *median* corner error rather than its RMS: one displaced corner
/// raises a view's RMS several-fold, and that is for the corner test to handle, whereas
/// mis-ordered or mis-detected corners raise the median of the whole view.
fn reject_gross_views(
    state: &mut [ViewState],
    errors: &[Vec<Option<Vector2<f64>>>],
    threshold: f64,
    factor: f64,
) -> bool {
    let (sigma, view_medians) = robust_statistics(state, errors);
    let limit = (threshold * sigma).max(MIN_OUTLIER_PX);
    let values: Vec<f64> = view_medians.iter().flatten().copied().collect();
    let typical = median(&values);
    let mut changed = false;
    for (s, m) in state.iter_mut().zip(&view_medians) {
        if let Some(m) = *m {
            if m > factor * typical && m > limit {
                s.rejected = Some(format!(
                    "its median corner error {m:.2} px is more than {factor}× that of \
                     the views ({typical:.2} px): corners mis-ordered, mis-detected or of \
                     another target"
                ));
                changed = true;
            }
        }
    }
    changed
}

/// Re-tests every corner of the usable views against the current solution, excluding those
/// beyond threshold·σ̂ (and views left with too few corners); returns whether anything changed.
fn update_corner_exclusions(
    state: &mut [ViewState],
    errors: &[Vec<Option<Vector2<f64>>>],
    threshold: f64,
    corner_count: usize,
) -> bool {
    let (sigma, _) = robust_statistics(state, errors);
    let limit = (threshold * sigma).max(MIN_OUTLIER_PX);
    // A pose needs a good part of its board: with fewer corners it is the outliers that fit.
    let min_corners = (corner_count / 2).max(6);
    let mut changed = false;
    for (s, errs) in state.iter_mut().zip(errors) {
        if s.rejected.is_some() {
            continue;
        }
        let outliers: Vec<usize> = errs
            .iter()
            .enumerate()
            .filter(|(_, e)| corner_error(e) > limit)
            .map(|(c, _)| c)
            .collect();
        if corner_count - outliers.len() < min_corners {
            // One gross outlier drags its view's pose and so inflates every other residual
            // of the view: drop the worst corner alone and judge the view again once its pose
            // is refitted, up to a quarter of its corners, before giving up on the view.
            let worst = errs
                .iter()
                .enumerate()
                .filter(|(c, _)| !s.outliers.contains(c))
                .max_by(|a, b| corner_error(a.1).total_cmp(&corner_error(b.1)))
                .map(|(c, _)| c);
            match worst {
                Some(c) if s.outliers.len() < corner_count / 4 => {
                    s.outliers.push(c);
                    s.outliers.sort_unstable();
                }
                _ => {
                    s.rejected = Some(format!(
                        "{} of its {corner_count} corners are outliers (> {limit:.2} px)",
                        outliers.len()
                    ));
                }
            }
            changed = true;
            continue;
        }
        changed |= outliers != s.outliers;
        s.outliers = outliers;
    }
    changed
}

/// A corner's error length, infinite where it cannot be projected.
fn corner_error(e: &Option<Vector2<f64>>) -> f64 {
    e.map_or(f64::INFINITY, |e| e.norm())
}

fn check_enough_views(views: &ViewsFile, state: &[ViewState]) -> Result<(), CalibError> {
    let usable = state.iter().filter(|s| s.rejected.is_none()).count();
    if usable >= MIN_VIEWS {
        return Ok(());
    }
    let excluded: Vec<String> = views
        .views
        .iter()
        .zip(state)
        .filter_map(|(v, s)| s.rejected.as_ref().map(|r| format!("\"{}\": {r}", v.id)))
        .collect();
    Err(CalibError::TooFewViews {
        usable,
        total: views.views.len(),
        minimum: MIN_VIEWS,
        excluded: excluded.join("; "),
    })
}

/// Median of a list (NaN for an empty one).
fn median(values: &[f64]) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    let mut v = values.to_vec();
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, f64::total_cmp);
    let m = *m;
    if v.len() % 2 == 1 {
        m
    } else {
        let below = v[..mid].iter().copied().fold(f64::NEG_INFINITY, f64::max);
        0.5 * (m + below)
    }
}

/// Largest angle between the normals of two boards, degrees.
fn max_pairwise_normal_angle_deg(poses: &[(Rotation3<f64>, Vector3<f64>)]) -> f64 {
    let normals: Vec<Vector3<f64>> = poses.iter().map(|(r, _)| r * Vector3::z()).collect();
    let mut max: f64 = 0.0;
    for (i, a) in normals.iter().enumerate() {
        for b in &normals[i + 1..] {
            max = max.max(a.dot(b).abs().min(1.0).acos());
        }
    }
    max.to_degrees()
}

/// Warnings about the geometry of the data: too few views, fronto-parallel boards, image
/// regions without corners, strongly correlated parameters.
fn coverage_warnings(
    warnings: &mut Vec<String>,
    poses: &[(Rotation3<f64>, Vector3<f64>)],
    residuals: &[(usize, usize, [f64; 2])],
    observed: &[Vec<Point2<f64>>],
    [w, h]: [f64; 2],
    cov: &DMatrix<f64>,
    param: &Parametrisation,
) {
    if poses.len() < RECOMMENDED_VIEWS {
        warnings.push(format!(
            "only {} usable views: take at least {RECOMMENDED_VIEWS} (30 or more is better) \
             for a reliable distortion and principal point",
            poses.len()
        ));
    }
    let max_tilt = poses
        .iter()
        .map(|(r, _)| (r * Vector3::z()).z.abs().min(1.0).acos())
        .fold(0.0, f64::max)
        .to_degrees();
    if max_tilt < FRONTO_PARALLEL_DEG {
        warnings.push(format!(
            "all boards are nearly fronto-parallel (largest tilt {max_tilt:.1}° < \
             {FRONTO_PARALLEL_DEG}°): the focal length is poorly constrained; tilt the target \
             by 30–45° in several views"
        ));
    }
    let used: Vec<&Point2<f64>> = residuals.iter().map(|&(v, c, _)| &observed[v][c]).collect();
    if !used.is_empty() {
        let (mut lo, mut hi) = (
            Point2::new(f64::MAX, f64::MAX),
            Point2::new(f64::MIN, f64::MIN),
        );
        for p in &used {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        let (fw, fh) = ((hi.x - lo.x) / w, (hi.y - lo.y) / h);
        if fw < COVERAGE_FRACTION || fh < COVERAGE_FRACTION {
            warnings.push(format!(
                "the corners cover only {:.0} % of the image width and {:.0} % of its height: \
                 the distortion is extrapolated beyond them; place the target across the whole \
                 image, corners and borders included",
                100.0 * fw,
                100.0 * fh
            ));
        }
        let regions = [
            ("top-left", 0, 0),
            ("top-right", 2, 0),
            ("bottom-left", 0, 2),
            ("bottom-right", 2, 2),
        ];
        let empty: Vec<&str> = regions
            .iter()
            .filter(|(_, cx, cy)| {
                !used.iter().any(|p| {
                    (3.0 * p.x / w).floor() as i64 == *cx as i64
                        && (3.0 * p.y / h).floor() as i64 == *cy as i64
                })
            })
            .map(|(name, _, _)| *name)
            .collect();
        if !empty.is_empty() {
            warnings.push(format!(
                "no corners in the {} ninth(s) of the image: the distortion is extrapolated \
                 there; place the target in the image corners too",
                empty.join(", ")
            ));
        }
    }
    let free: Vec<usize> = (0..INTRINSIC_DIM)
        .filter(|&i| param.map.row(i).iter().any(|&m| m != 0.0))
        .collect();
    // fx and fy are tied when the aspect ratio is fixed: their correlation is 1 by design.
    for (a, &i) in free.iter().enumerate() {
        for &j in &free[a + 1..] {
            if i < 2 && j < 2 {
                continue;
            }
            let corr = cov[(i, j)] / (cov[(i, i)] * cov[(j, j)]).sqrt();
            if corr.abs() > CORRELATION_WARNING {
                warnings.push(format!(
                    "{} and {} are strongly correlated ({corr:+.3}): the data hardly separate \
                     them; consider fixing one (e.g. k3)",
                    INTRINSIC_NAMES[i], INTRINSIC_NAMES[j]
                ));
            }
        }
    }
}
