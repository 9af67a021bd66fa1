//! What a camera pose can measure, before it is installed: the expected relative error of the
//! visibility estimate V̂ at each true visibility V and its mean over the ranges of Table 1.
//!
//! **Observation model.** If the model m_s(V) = Δρ̄ A(V) is right, an image at true
//! visibility V records the descriptor m = M (1 + ρ z), clamped at 0, with z ~ N(0, 1) and
//! M = √(m_s(V)² + f²): the scene's contrast with the camera's noise floor f added in
//! quadrature, as the descriptor carries it ([`crate::contrast`]). The pipeline removes the
//! floor, m̂_s = √(max(m² − f², 0)) (as [`crate::contrast::Descriptor::scene_contrast`]
//! does), and inverts with [`VisibilityModel::estimate`]`(m̂_s, f)` itself, so the prediction
//! flags exactly what estimation would: `below_range` where m̂_s = 0, `above_range` where the
//! 95 % interval reaches the asymptote. With f = 0 this is m̂_s = m_s(V) (1 + ρ z), the
//! relative scatter calibration measures; with f > 0 the scatter of m̂_s grows as m_s(V)
//! nears the floor, and in dense fog (m_s ≪ f) about half the images come out `below_range`.
//! The estimator is `model` with its `relative_sigma` set to ρ: what a calibration on such
//! images would produce, whose intervals and flags assume that scatter.
//!
//! **Expected error.** e(V) = E_z |V̂/V − 1|, a flagged estimate counting with its bound as
//! the value, as [`crate::evaluation::table1`] counts it; P(flagged) beside it. The expectation
//! is a deterministic quadrature over z, not Monte Carlo. V̂(z) is smooth except at points
//! known in closed form — the kink at z = 0 (V̂ = V), the jumps where a flag switches on, the
//! branch point at the floor — and Gauss–Hermite quadrature over the whole line converges
//! only algebraically across a kink or a jump (its nodes do not see where the jump falls: at
//! 100 nodes it was still 5–10 % off the converged value, and P(flagged) 5 % off). So the line
//! is cut at those points (each the z at which m̂_s reaches a contrast where `estimate`
//! changes branch, from z(s) = (√(s² + f²)/M − 1)/ρ), truncated to |z| ≤ 8 (mass outside
//! 1.2·10⁻¹⁵, and the error is bounded by V_MAX/V), and each piece is integrated against the
//! normal density by Gauss–Legendre quadrature of order 24 — in t = √(z − z_f) above the
//! floor's cut z_f, where m̂_s ∝ √(z − z_f) would otherwise be a branch point. Every piece is
//! then analytic and the quadrature converges geometrically: order 24 is within 2·10⁻⁶ relative
//! of order 48 (test `quadrature_is_converged`).
//!
//! Where flags set in, near the measurable limit, the curve may dip before it grows again: a
//! flagged estimate counts with the interval's low end, which is closer to V than the
//! overestimates it replaces.
//!
//! **Range means.** The mean of e(V) over V log-uniform on [50 m, X] for each range 0–X m of
//! Table 1 ([`TABLE1_RANGES_M`]). The paper's ranges are defined by application (road safety
//! to environmental monitoring), not by a distribution of V, and the true V of the images in a
//! range spans decades: a uniform law in V would weigh 0–15000 m almost only by its top
//! decade, a log-uniform one weighs each decade alike. 50 m stands for the densest fog worth
//! measuring (the range's 0 cannot be reached on a log scale). The integral over ln V is by
//! Simpson's rule on each range's own log-spaced grid (12 intervals per decade at least:
//! halving the step changes the means by under 10⁻³ relative).
//!
//! **Small-error limit** (a cross-check, [`ErrorCurvePoint::small_error_limit`]). For ρ ≪ 1,
//! m̂_s² = M²(1 + ρz)² − f² ≈ m_s² + 2M²ρz, so m̂_s ≈ m_s (1 + ρ′z) with ρ′ = ρ (1 + f²/m_s²);
//! then ln V̂ − ln V ≈ ρ′z / ε(V) with the model's elasticity ε = d ln m_s / d ln V
//! ([`elasticity`]), and since E|z| = √(2/π),
//!
//! E|V̂/V − 1| ≈ ρ′ √(2/π) / ε(V),
//!
//! with a relative correction of order (ρ′/ε)² (the second-order term is even in z, so it
//! adds nothing to E|·| at first order); it holds away from the floor and from the
//! measurable limit, where nothing is flagged. ε(V) = E_ψ[(3d/V) e^(−3d/V)] / E_ψ[e^(−3d/V)]:
//! the mean of 3d/V over the depths, weighted by what each still contributes to the contrast.
//! Far surfaces keep it up at large V, which is what a survey of camera poses looks for. For
//! the paper's exponential model m_s = η Δρ̄ / (η + 3/V), ε = (3/V)/(η + 3/V) and the error is
//! ≈ ρ √(2/π) (1 + ηV/3).

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::evaluation::TABLE1_RANGES_M;
use crate::model::{phi, DepthModel, Flag, VisibilityModel, V_MAX_M, V_MIN_M};

/// Lower end of the log-uniform law of V behind the range means, metres.
pub const RANGE_LOWER_M: f64 = 50.0;

/// The normal density is integrated over |z| ≤ this.
const Z_MAX: f64 = 8.0;

/// What the prediction assumes about one image's descriptor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PredictionInputs {
    /// ρ: the relative standard deviation of one image's scene contrast about the model, as
    /// [`VisibilityModel::relative_sigma`]; finite and > 0.
    pub relative_sigma: f64,
    /// f: the camera's noise floor, in descriptor units (as
    /// [`crate::contrast::Descriptor::noise_floor`]); 0 ignores it. Finite, ≥ 0 and below the
    /// scene's contrast at the largest visibility.
    pub noise_floor: f64,
}

/// The prediction at one true visibility.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ErrorCurvePoint {
    /// True V, metres.
    pub visibility_m: f64,
    /// E|V̂/V − 1|, flagged estimates counting with their bound.
    pub expected_relative_error: f64,
    /// Probability that the estimate is flagged `above_range` or `below_range`.
    pub probability_flagged: f64,
    /// The small-error limit ρ (1 + f²/m_s²) √(2/π) / ε(V) (see the module doc): close to
    /// `expected_relative_error` where the linearisation holds.
    pub small_error_limit: f64,
}

/// The prediction over one range of Table 1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PredictedRange {
    /// The range is 0 to this, metres (V log-uniform from [`RANGE_LOWER_M`]).
    pub upper_m: f64,
    /// Mean of the expected relative error over the range.
    pub mean_relative_error: f64,
    /// Mean probability that an estimate in the range is flagged.
    pub mean_probability_flagged: f64,
}

/// The expected accuracy of a visibility model: the error curve and Table 1's ranges.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorPrediction {
    /// The error at log-spaced V from [`RANGE_LOWER_M`] to the last range's upper end,
    /// increasing V (every range's ends included).
    pub curve: Vec<ErrorCurvePoint>,
    /// One per range of Table 1, 0–400 m to 0–15000 m.
    pub ranges: Vec<PredictedRange>,
    /// Lower end of the log-uniform law of V behind the range means, metres.
    pub lower_m: f64,
    /// The largest V the estimator tells from infinity with this ρ, metres
    /// ([`VisibilityModel::measurable_limit_m`]).
    pub measurable_limit_m: f64,
    /// The V whose scene contrast equals the noise floor, metres: the bound a `below_range`
    /// estimate gives ([`V_MIN_M`] for f = 0).
    pub floor_visibility_m: f64,
    /// What was assumed.
    pub inputs: PredictionInputs,
}

/// Why a prediction cannot be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PredictionError {
    /// ρ or f is non-finite or out of range.
    #[error("invalid {name} = {value}: expected {expected}")]
    InvalidInput {
        /// The input's name.
        name: &'static str,
        /// The value given.
        value: f64,
        /// The accepted range, in words.
        expected: &'static str,
    },
    /// The visibility model is malformed or cannot be inverted.
    #[error("invalid visibility model: {reason}")]
    InvalidModel {
        /// What is wrong.
        reason: String,
    },
}

/// Predicts the relative error of the visibility estimates `model` would give, under the
/// observation model of the module doc: E|V̂/V − 1| and P(flagged) at each V of the curve (V in
/// metres, 50 m to 15 km) and their means over the ranges of Table 1, V log-uniform from
/// 50 m. `model.relative_sigma` is replaced by `inputs.relative_sigma`.
///
/// # Errors
/// [`PredictionError::InvalidInput`] unless 0 < ρ < ∞ and 0 ≤ f < Δρ̄ A(V_MAX) (a floor above
/// the clearest scene contrast leaves nothing to measure); [`PredictionError::InvalidModel`]
/// when Δρ̄ is not finite and positive, a histogram's or pixel-wise model's arrays disagree in
/// length, or A(V) is not finite, positive and increasing.
///
/// ```
/// use sitecast_visibility::model::{DepthModel, VisibilityModel};
/// use sitecast_visibility::prediction::{predict_relative_error, PredictionInputs};
///
/// let model = VisibilityModel {
///     depth: DepthModel::Exponential { eta_per_m: 1.0 / 400.0, truncation_m: 2500.0 },
///     contrast_scale: 0.2,
///     relative_sigma: 0.05,
/// };
/// let inputs = PredictionInputs { relative_sigma: 0.05, noise_floor: 0.002 };
/// let p = predict_relative_error(&model, &inputs)?;
/// assert_eq!(p.ranges.len(), 5);
/// assert_eq!((p.ranges[0].upper_m, p.ranges[4].upper_m), (400.0, 15000.0));
/// // Road safety (0–400 m) is well within reach; environmental monitoring (0–15000 m) reaches
/// // past the measurable limit, where estimates are flagged with their bound.
/// assert!(p.ranges[0].mean_relative_error < 0.1);
/// assert!(p.measurable_limit_m < 15000.0 && p.ranges[4].mean_probability_flagged > 0.05);
/// assert!(p.ranges.windows(2).all(|w| w[0].mean_relative_error < w[1].mean_relative_error));
/// # Ok::<(), sitecast_visibility::prediction::PredictionError>(())
/// ```
pub fn predict_relative_error(
    model: &VisibilityModel,
    inputs: &PredictionInputs,
) -> Result<ErrorPrediction, PredictionError> {
    predict(model, inputs, Quadrature::DEFAULT)
}

/// The elasticity d ln m_s / d ln V of the scene contrast m_s = Δρ̄ √A(V/2) (the gradient
/// energy's form of eq. 10, [`crate::model::rms_attenuation`]): half the attenuation's
/// elasticity at V/2.
pub fn contrast_elasticity(depth: &DepthModel, visibility_m: f64) -> f64 {
    0.5 * elasticity(depth, visibility_m / 2.0)
}

/// The elasticity ε(V) = d ln A / d ln V of the depth model at `visibility_m` (metres): the
/// relative change of the scene contrast per relative change of V (Δρ̄ cancels), in closed
/// form for every [`DepthModel`]. ε = E_ψ[(3d/V) e^(−3d/V)] / A(V), the mean of 3d/V over the
/// depths weighted by what each still contributes; it falls towards 0 (as 3d̄/V, d̄ the mean
/// depth) once V is well past the scene's depths, and the small-error limit of the relative
/// error is ρ √(2/π) / ε (module doc).
pub fn elasticity(depth: &DepthModel, visibility_m: f64) -> f64 {
    let k = 3.0 / visibility_m;
    match depth {
        DepthModel::Exponential {
            eta_per_m,
            truncation_m,
        } => {
            // A = φ((η + k)D) / φ(ηD): only the numerator depends on V.
            let u = (eta_per_m + k) * truncation_m;
            k * truncation_m * minus_phi_prime(u) / phi(u)
        }
        DepthModel::Uniform { max_m } => {
            let u = k * max_m;
            u * minus_phi_prime(u) / phi(u)
        }
        DepthModel::Histogram { edges, weights } => {
            // Bin [a, a + w) contributes p e^(−ka) φ(kw) to A, and −k d/dk of that is
            // p e^(−ka) (ka φ(kw) + kw · (−φ′(kw))); e^(−ka) is taken relative to the first
            // edge so that no term underflows before the ratio.
            let a0 = edges.first().copied().unwrap_or(0.0);
            let (num, den) = edges
                .windows(2)
                .zip(weights)
                .fold((0.0, 0.0), |(n, d), (bin, p)| {
                    let (a, w) = (k * bin[0], k * (bin[1] - bin[0]));
                    let term = p * (-(k * (bin[0] - a0))).exp();
                    (
                        n + term * (a * phi(w) + w * minus_phi_prime(w)),
                        d + term * phi(w),
                    )
                });
            num / den
        }
        DepthModel::Pixelwise { depths_m, weights } | DepthModel::Fitted { depths_m, weights } => {
            let d0 = depths_m.iter().copied().fold(f64::INFINITY, f64::min);
            let (num, den) =
                depths_m
                    .iter()
                    .zip(weights)
                    .fold((0.0, 0.0), |(n, d), (&depth, p)| {
                        let term = p * (-k * (depth - d0)).exp();
                        (n + term * k * depth, d + term)
                    });
            num / den
        }
    }
}

/// −φ′(x) = (1 − e^(−x)(1 + x)) / x², with its series near 0 where the difference cancels
/// (series truncation and rounding both below 10⁻¹² relative at the switch).
fn minus_phi_prime(x: f64) -> f64 {
    if x.abs() < 1e-3 {
        0.5 - x / 3.0 + x * x / 8.0 - x * x * x / 30.0
    } else {
        (-(-x).exp_m1() - x * (-x).exp()) / (x * x)
    }
}

/// Quadrature orders: Gauss–Legendre nodes per piece of the z line, and Simpson intervals per
/// decade of V (at least).
#[derive(Debug, Clone, Copy)]
struct Quadrature {
    z_nodes: usize,
    per_decade: usize,
}

impl Quadrature {
    const DEFAULT: Quadrature = Quadrature {
        z_nodes: 24,
        per_decade: 12,
    };
}

fn predict(
    model: &VisibilityModel,
    inputs: &PredictionInputs,
    quadrature: Quadrature,
) -> Result<ErrorPrediction, PredictionError> {
    let rho = inputs.relative_sigma;
    let floor = inputs.noise_floor;
    if !(rho.is_finite() && rho > 0.0) {
        return Err(PredictionError::InvalidInput {
            name: "relative_sigma",
            value: rho,
            expected: "a finite number > 0",
        });
    }
    let (grid, segment_ends) = visibility_grid(quadrature.per_decade);
    check_model(model, &grid)?;
    let clearest = model.contrast(V_MAX_M);
    if !(floor.is_finite() && floor >= 0.0 && floor < clearest) {
        return Err(PredictionError::InvalidInput {
            name: "noise_floor",
            value: floor,
            expected: "finite, ≥ 0 and below the scene contrast at the largest visibility",
        });
    }
    let estimator = VisibilityModel {
        relative_sigma: rho,
        ..model.clone()
    };
    let nodes = gauss_legendre(quadrature.z_nodes);
    let curve: Vec<ErrorCurvePoint> = grid
        .par_iter()
        .map(|&v| curve_point(&estimator, floor, v, &nodes))
        .collect();
    if let Some(p) = curve
        .iter()
        .find(|p| !(p.expected_relative_error.is_finite() && p.small_error_limit.is_finite()))
    {
        return Err(PredictionError::InvalidModel {
            reason: format!("non-finite error predicted at V = {} m", p.visibility_m),
        });
    }
    let ranges = range_means(&curve, &segment_ends);
    Ok(ErrorPrediction {
        curve,
        ranges,
        lower_m: RANGE_LOWER_M,
        measurable_limit_m: estimator.measurable_limit_m(),
        floor_visibility_m: estimator.estimate(0.0, floor).visibility_m,
        inputs: *inputs,
    })
}

/// Rejects what would make the attenuation panic, or not invertible, on the prediction's
/// visibilities.
fn check_model(model: &VisibilityModel, grid: &[f64]) -> Result<(), PredictionError> {
    let invalid = |reason: String| Err(PredictionError::InvalidModel { reason });
    if !(model.contrast_scale.is_finite() && model.contrast_scale > 0.0) {
        return invalid(format!(
            "contrast_scale = {}: expected a finite number > 0",
            model.contrast_scale
        ));
    }
    match &model.depth {
        DepthModel::Histogram { edges, weights } if edges.len() != weights.len() + 1 => {
            return invalid(format!(
                "histogram with {} weights needs {} edges, not {}",
                weights.len(),
                weights.len() + 1,
                edges.len()
            ));
        }
        DepthModel::Pixelwise { depths_m, weights } | DepthModel::Fitted { depths_m, weights }
            if depths_m.len() != weights.len() =>
        {
            return invalid(format!(
                "point-mass model with {} depths but {} weights",
                depths_m.len(),
                weights.len()
            ));
        }
        _ => {}
    }
    // A(V_MIN_M) may underflow to 0 for distant scenes; on the prediction's visibilities the
    // contrast must be positive for its relative scatter to mean anything.
    let lowest = model.depth.attenuation(V_MIN_M);
    if !(lowest.is_finite() && lowest >= 0.0) {
        return invalid(format!(
            "attenuation A({V_MIN_M} m) = {lowest}: expected finite and ≥ 0"
        ));
    }
    let mut previous = lowest;
    for &v in grid.iter().chain(&[V_MAX_M]) {
        let a = model.depth.attenuation(v);
        if !(a.is_finite() && a > 0.0 && a >= previous) {
            return invalid(format!(
                "attenuation A({v} m) = {a}: expected finite, > 0 and increasing with V"
            ));
        }
        previous = a;
    }
    if previous <= lowest {
        return invalid("attenuation does not change with V".into());
    }
    Ok(())
}

/// V from [`RANGE_LOWER_M`] to the last range's end, log-spaced within each range's segment
/// (an even number of intervals, for Simpson's rule), and the index of each segment's end.
fn visibility_grid(per_decade: usize) -> (Vec<f64>, Vec<usize>) {
    let mut grid = vec![RANGE_LOWER_M];
    let mut ends = Vec::with_capacity(TABLE1_RANGES_M.len());
    let mut low = RANGE_LOWER_M;
    for &high in &TABLE1_RANGES_M {
        let half = ((high / low).log10() * per_decade as f64 / 2.0)
            .ceil()
            .max(1.0) as usize;
        let n = 2 * half;
        grid.extend((1..n).map(|i| low * (high / low).powf(i as f64 / n as f64)));
        grid.push(high);
        ends.push(grid.len() - 1);
        low = high;
    }
    (grid, ends)
}

/// Simpson's rule over ln V on each segment, accumulated into the range means.
fn range_means(curve: &[ErrorCurvePoint], segment_ends: &[usize]) -> Vec<PredictedRange> {
    let (mut error_integral, mut flagged_integral, mut start) = (0.0, 0.0, 0);
    segment_ends
        .iter()
        .map(|&end| {
            let segment = &curve[start..=end];
            let h = (segment[segment.len() - 1].visibility_m / segment[0].visibility_m).ln()
                / (segment.len() - 1) as f64;
            for (i, point) in segment.iter().enumerate() {
                let w = if i == 0 || i == segment.len() - 1 {
                    1.0
                } else if i % 2 == 1 {
                    4.0
                } else {
                    2.0
                };
                error_integral += w * h / 3.0 * point.expected_relative_error;
                flagged_integral += w * h / 3.0 * point.probability_flagged;
            }
            start = end;
            let upper_m = curve[end].visibility_m;
            let span = (upper_m / RANGE_LOWER_M).ln();
            PredictedRange {
                upper_m,
                mean_relative_error: error_integral / span,
                mean_probability_flagged: flagged_integral / span,
            }
        })
        .collect()
}

/// The scene contrast the pipeline recovers from an image at `z`: the descriptor
/// M (1 + ρz) ≥ 0 with M = √(m_s² + f²), floor removed in quadrature.
fn observed_scene_contrast(m_s: f64, floor: f64, rho: f64, z: f64) -> f64 {
    let m = (m_s.hypot(floor) * (1.0 + rho * z)).max(0.0);
    (m * m - floor * floor).max(0.0).sqrt()
}

/// E|V̂/V − 1| and P(flagged) at `v` by piecewise Gauss–Legendre quadrature over z.
fn curve_point(
    estimator: &VisibilityModel,
    floor: f64,
    v: f64,
    nodes: &[(f64, f64)],
) -> ErrorCurvePoint {
    let rho = estimator.relative_sigma;
    let m_s = estimator.contrast(v);
    let big_m = m_s.hypot(floor);
    let z_of = |s: f64| (s.hypot(floor) / big_m - 1.0) / rho;
    // The contrasts where `estimate` changes branch or |V̂/V − 1| has a kink: the floor
    // (below_range), V̂ = V (at z = 0), the asymptote's reach by the interval's high end
    // (above_range), the clamp of V̂ to V_MIN_M, and — when the interval's low end is
    // positive — the above_range bound = V and the low end's reach of the asymptote (the
    // bound becomes the measurable limit).
    let spread = 1.96 * rho;
    let clearest = estimator.contrast(V_MAX_M);
    let z_floor = z_of(0.0);
    let mut cuts = vec![
        z_floor,
        0.0,
        z_of(clearest / (1.0 + spread)),
        z_of(estimator.contrast(V_MIN_M)),
    ];
    if spread < 1.0 {
        cuts.extend([z_of(m_s / (1.0 - spread)), z_of(clearest / (1.0 - spread))]);
    }
    cuts.retain(|z| z.abs() < Z_MAX);
    cuts.extend([-Z_MAX, Z_MAX]);
    cuts.sort_by(f64::total_cmp);
    // Just above the floor cut z_f, m̂_s = √((f + Mρ(z − z_f))² − f²) grows as √(z − z_f): a
    // branch point that would slow Gauss–Legendre down to algebraic convergence. In
    // t = √(z − z_f), m̂_s = t √(2fMρ + M²ρ²t²) is analytic, so the pieces above the floor are
    // integrated in t whenever the branch point is near enough to matter.
    let in_root = z_floor > -2.0 * Z_MAX;
    let density = |z: f64| (-0.5 * z * z).exp() / (2.0 * std::f64::consts::PI).sqrt();
    let (mut error, mut flagged) = (0.0, 0.0);
    for piece in cuts.windows(2) {
        let root = in_root && piece[0] >= z_floor;
        let (lo, hi) = if root {
            ((piece[0] - z_floor).sqrt(), (piece[1] - z_floor).sqrt())
        } else {
            (piece[0], piece[1])
        };
        let (mid, half) = (0.5 * (lo + hi), 0.5 * (hi - lo));
        for &(x, w) in nodes {
            let u = mid + half * x;
            let (z, jacobian) = if root {
                (z_floor + u * u, 2.0 * u)
            } else {
                (u, 1.0)
            };
            let weight = w * half * jacobian * density(z);
            let e = estimator.estimate(observed_scene_contrast(m_s, floor, rho, z), floor);
            error += weight * (e.visibility_m / v - 1.0).abs();
            if e.flag != Flag::Ok {
                flagged += weight;
            }
        }
    }
    let effective_rho = rho * (1.0 + (floor / m_s).powi(2));
    ErrorCurvePoint {
        visibility_m: v,
        expected_relative_error: error,
        probability_flagged: flagged,
        small_error_limit: effective_rho * (2.0 / std::f64::consts::PI).sqrt()
            / contrast_elasticity(&estimator.depth, v),
    }
}

/// Gauss–Legendre nodes and weights on [−1, 1]: Newton's method on the Legendre recurrence
/// from Chebyshev-like starting points.
fn gauss_legendre(n: usize) -> Vec<(f64, f64)> {
    (0..n)
        .map(|i| {
            let mut x = (std::f64::consts::PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
            // P_n(x) and P_n′(x) by the three-term recurrence.
            let legendre = |x: f64| {
                let (mut p0, mut p1) = (1.0, x);
                for k in 2..=n {
                    let p2 = ((2 * k - 1) as f64 * x * p1 - (k - 1) as f64 * p0) / k as f64;
                    p0 = p1;
                    p1 = p2;
                }
                (p1, n as f64 * (x * p1 - p0) / (x * x - 1.0))
            };
            for _ in 0..100 {
                let (p, dp) = legendre(x);
                let dx = p / dp;
                x -= dx;
                if dx.abs() < 1e-15 {
                    break;
                }
            }
            let dp = legendre(x).1;
            (x, 2.0 / ((1.0 - x * x) * dp * dp))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    const SQRT_2_OVER_PI: f64 = 0.797_884_560_802_865_4;

    fn exponential(eta_per_m: f64, truncation_m: f64, rho: f64) -> VisibilityModel {
        VisibilityModel {
            depth: DepthModel::Exponential {
                eta_per_m,
                truncation_m,
            },
            contrast_scale: 0.2,
            relative_sigma: rho,
        }
    }

    fn pixelwise(depths_m: &[f64]) -> VisibilityModel {
        VisibilityModel {
            depth: DepthModel::Pixelwise {
                depths_m: depths_m.to_vec(),
                weights: vec![1.0 / depths_m.len() as f64; depths_m.len()],
            },
            contrast_scale: 0.2,
            relative_sigma: 0.05,
        }
    }

    fn inputs(relative_sigma: f64, noise_floor: f64) -> PredictionInputs {
        PredictionInputs {
            relative_sigma,
            noise_floor,
        }
    }

    fn at(p: &ErrorPrediction, v: f64) -> ErrorCurvePoint {
        *p.curve
            .iter()
            .min_by(|a, b| {
                (a.visibility_m / v)
                    .ln()
                    .abs()
                    .total_cmp(&(b.visibility_m / v).ln().abs())
            })
            .unwrap()
    }

    #[test]
    fn gauss_legendre_integrates_polynomials_exactly() {
        let nodes = gauss_legendre(24);
        for degree in 0..48 {
            let sum: f64 = nodes.iter().map(|&(x, w)| w * x.powi(degree)).sum();
            let exact = if degree % 2 == 1 {
                0.0
            } else {
                2.0 / (degree + 1) as f64
            };
            assert!((sum - exact).abs() < 1e-14, "x^{degree}: {sum} vs {exact}");
        }
    }

    #[test]
    fn elasticity_matches_finite_differences() {
        let models = [
            DepthModel::Exponential {
                eta_per_m: 1.0 / 400.0,
                truncation_m: 2500.0,
            },
            DepthModel::Exponential {
                eta_per_m: -1.0 / 900.0,
                truncation_m: 3000.0,
            },
            DepthModel::Uniform { max_m: 1500.0 },
            DepthModel::Histogram {
                edges: vec![20.0, 100.0, 400.0, 2500.0],
                weights: vec![0.5, 0.3, 0.2],
            },
            DepthModel::Pixelwise {
                depths_m: vec![30.0, 80.0, 600.0, 2400.0],
                weights: vec![0.4, 0.3, 0.2, 0.1],
            },
        ];
        let h = 1e-4_f64;
        for m in &models {
            // V up to 10⁷ m takes kD below 10⁻³, the series branch of −φ′.
            for v in [20.0, 150.0, 1200.0, 8000.0, 40000.0, 1.0e7] {
                let numeric = (m.attenuation(v * h.exp()).ln()
                    - m.attenuation(v * (-h).exp()).ln())
                    / (2.0 * h);
                let e = elasticity(m, v);
                assert!(
                    (e / numeric - 1.0).abs() < 1e-6,
                    "{} at {v} m: {e} vs {numeric}",
                    m.name()
                );
            }
        }
        // The paper's form: ε = (3/V) / (η + 3/V).
        let eta = 1.0 / 250.0;
        let paper = DepthModel::Exponential {
            eta_per_m: eta,
            truncation_m: 1e6,
        };
        for v in [100.0, 1000.0, 10000.0] {
            let k = 3.0 / v;
            assert!((elasticity(&paper, v) / (k / (eta + k)) - 1.0).abs() < 1e-9);
        }
    }

    #[test]
    fn small_scatter_matches_the_analytic_limit() {
        let rho = 0.005;
        // The paper's (untruncated) exponential model in energy form, m_s ∝ √(η / (η + 6/V)):
        // ε = (3/V) / (η + 6/V), error ≈ ρ √(2/π) (2 + ηV/3).
        let eta = 1.0 / 300.0;
        let p = predict_relative_error(&exponential(eta, 1e6, 0.05), &inputs(rho, 0.0)).unwrap();
        for v in [50.0, 400.0, 1000.0, 5000.0] {
            let point = at(&p, v);
            let v = point.visibility_m;
            let analytic = rho * SQRT_2_OVER_PI * (2.0 + eta * v / 3.0);
            let ratio = point.expected_relative_error / analytic;
            assert!((ratio - 1.0).abs() < 0.01, "{v} m: ratio {ratio}");
            assert!((point.small_error_limit / analytic - 1.0).abs() < 1e-3);
            assert_eq!(point.probability_flagged, 0.0);
        }
        // One depth d: m_s ∝ √e^(−6d/V) = e^(−3d/V), ε = 3d/V, error ≈ ρ √(2/π) V / (3d).
        let p = predict_relative_error(&pixelwise(&[200.0]), &inputs(rho, 0.0)).unwrap();
        for v in [100.0, 600.0, 3000.0] {
            let point = at(&p, v);
            let analytic = rho * SQRT_2_OVER_PI * point.visibility_m / 600.0;
            let ratio = point.expected_relative_error / analytic;
            assert!((ratio - 1.0).abs() < 0.01, "{v} m: ratio {ratio}");
        }
    }

    #[test]
    fn quadrature_is_converged() {
        let model = exponential(1.0 / 400.0, 2500.0, 0.05);
        for i in [inputs(0.05, 0.002), inputs(0.3, 0.02)] {
            let base = predict(&model, &i, Quadrature::DEFAULT).unwrap();
            let fine = predict(
                &model,
                &i,
                Quadrature {
                    z_nodes: 48,
                    ..Quadrature::DEFAULT
                },
            )
            .unwrap();
            for (a, b) in base.curve.iter().zip(&fine.curve) {
                assert!(
                    (a.expected_relative_error - b.expected_relative_error).abs()
                        < 2e-6 * b.expected_relative_error.max(1e-3),
                    "{} m: {} vs {}",
                    a.visibility_m,
                    a.expected_relative_error,
                    b.expected_relative_error
                );
                assert!((a.probability_flagged - b.probability_flagged).abs() < 1e-9);
            }
            // Halving the V step changes the range means by under 10⁻³ relative (the steepest
            // case: a floor at a tenth of the clear-sky contrast, felt up to 400 m).
            let dense = predict(
                &model,
                &i,
                Quadrature {
                    per_decade: 24,
                    ..Quadrature::DEFAULT
                },
            )
            .unwrap();
            for (a, b) in base.ranges.iter().zip(&dense.ranges) {
                assert_eq!(a.upper_m, b.upper_m);
                assert!(
                    (a.mean_relative_error / b.mean_relative_error - 1.0).abs() < 1e-3,
                    "0–{} m: {} vs {}",
                    a.upper_m,
                    a.mean_relative_error,
                    b.mean_relative_error
                );
            }
        }
    }

    #[test]
    fn error_grows_beyond_the_knee_and_with_the_range() {
        let model = exponential(1.0 / 400.0, 2500.0, 0.05);
        let p = predict_relative_error(&model, &inputs(0.05, 0.002)).unwrap();
        // From the knee until flags set in, the error grows with V; where they set in, a
        // flagged estimate counts with the interval's low end, closer to V than the scatter
        // of the unflagged ones, and the curve may dip before it grows again.
        let onset = p
            .curve
            .iter()
            .find(|c| c.probability_flagged > 0.01)
            .expect("flags beyond the measurable limit");
        let beyond: Vec<f64> = p
            .curve
            .iter()
            .filter(|c| c.visibility_m >= 400.0 && c.visibility_m <= onset.visibility_m)
            .map(|c| c.expected_relative_error)
            .collect();
        assert!(
            beyond.len() > 10 && beyond.windows(2).all(|w| w[0] < w[1]),
            "{beyond:?}"
        );
        assert!(p
            .ranges
            .windows(2)
            .all(|w| w[0].mean_relative_error < w[1].mean_relative_error));
        assert_eq!(
            p.ranges.iter().map(|r| r.upper_m).collect::<Vec<_>>(),
            TABLE1_RANGES_M
        );
        // Beyond the measurable limit the estimates are flagged with its bound.
        assert!(p.measurable_limit_m < 15000.0);
        let last = p.curve.last().unwrap();
        assert!(last.probability_flagged > 0.5, "{last:?}");
    }

    #[test]
    fn far_surfaces_measure_large_visibilities_better() {
        let near = pixelwise(&[40.0, 80.0, 150.0, 250.0]);
        let far = pixelwise(&[40.0, 80.0, 150.0, 250.0, 1500.0, 3000.0]);
        let i = inputs(0.05, 0.001);
        let (near, far) = (
            predict_relative_error(&near, &i).unwrap(),
            predict_relative_error(&far, &i).unwrap(),
        );
        // (At 2 km the near scene's flagged value, the harmonic mean of its limit and 20 km,
        // happens to lie close to the truth; beyond, only far surfaces tell V.)
        let (n, f) = (at(&near, 5000.0), at(&far, 5000.0));
        assert!(
            f.expected_relative_error < n.expected_relative_error,
            "5000 m: far {} vs near {}",
            f.expected_relative_error,
            n.expected_relative_error
        );
        assert!(far.measurable_limit_m > 3.0 * near.measurable_limit_m);
        assert!(far.ranges[4].mean_relative_error < near.ranges[4].mean_relative_error);
    }

    #[test]
    fn invalid_inputs_and_models_are_rejected() {
        let model = exponential(1.0 / 400.0, 2500.0, 0.05);
        for (rho, floor) in [
            (f64::NAN, 0.0),
            (-0.05, 0.0),
            (0.0, 0.0),
            (f64::INFINITY, 0.0),
            (0.05, f64::NAN),
            (0.05, -0.001),
            (0.05, 0.2),
        ] {
            let e = predict_relative_error(&model, &inputs(rho, floor)).unwrap_err();
            assert!(
                matches!(e, PredictionError::InvalidInput { .. }),
                "{rho}, {floor}: {e}"
            );
        }
        let bad_models = [
            VisibilityModel {
                contrast_scale: f64::NAN,
                ..model.clone()
            },
            VisibilityModel {
                depth: DepthModel::Histogram {
                    edges: vec![0.0, 100.0],
                    weights: vec![0.5, 0.5],
                },
                ..model.clone()
            },
            VisibilityModel {
                depth: DepthModel::Pixelwise {
                    depths_m: vec![100.0, f64::NAN],
                    weights: vec![0.5, 0.5],
                },
                ..model.clone()
            },
            VisibilityModel {
                depth: DepthModel::Pixelwise {
                    depths_m: vec![0.0],
                    weights: vec![1.0],
                },
                ..model.clone()
            },
        ];
        for m in &bad_models {
            let e = predict_relative_error(m, &inputs(0.05, 0.0)).unwrap_err();
            assert!(matches!(e, PredictionError::InvalidModel { .. }), "{e}");
        }
    }

    #[test]
    fn prediction_matches_monte_carlo_estimation() {
        let model = exponential(1.0 / 400.0, 2500.0, 0.05);
        let floor = 0.002;
        let draws = 20_000;
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for (rho, v) in [
            (0.05, 300.0),
            (0.05, 5000.0),
            (0.05, 12000.0),
            (0.3, 50.0),
            (0.3, 2000.0),
        ] {
            let p = predict_relative_error(&model, &inputs(rho, floor)).unwrap();
            let point = at(&p, v);
            let v = point.visibility_m;
            let estimator = VisibilityModel {
                relative_sigma: rho,
                ..model.clone()
            };
            let m_s = estimator.contrast(v);
            let (mut sum, mut sum2, mut flagged) = (0.0, 0.0, 0usize);
            for _ in 0..draws {
                let z: f64 = StandardNormal.sample(&mut rng);
                let e = estimator.estimate(observed_scene_contrast(m_s, floor, rho, z), floor);
                let err = (e.visibility_m / v - 1.0).abs();
                sum += err;
                sum2 += err * err;
                flagged += usize::from(e.flag != Flag::Ok);
            }
            let n = draws as f64;
            let mean = sum / n;
            let se = ((sum2 / n - mean * mean) / n).sqrt();
            let pf = flagged as f64 / n;
            let pf_se = (point.probability_flagged * (1.0 - point.probability_flagged) / n).sqrt();
            assert!(
                (point.expected_relative_error - mean).abs() < 4.0 * se,
                "ρ {rho}, {v} m: predicted {} vs simulated {mean} ± {se}",
                point.expected_relative_error
            );
            assert!(
                (point.probability_flagged - pf).abs() <= 4.0 * pf_se + 1.0 / n,
                "ρ {rho}, {v} m: P(flagged) {} vs {pf}",
                point.probability_flagged
            );
        }
    }
}
