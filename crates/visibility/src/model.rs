//! Visibility models m(V) and their inversion (paper eqs. 7, 10, 28).
//!
//! With Lambertian targets (eq. 7) a pixel's contrast is Δρ e^(−3d/V). The descriptor is the
//! RMS gradient ([`crate::contrast`]): its square, the gradient energy, weighs each pixel's
//! squared contrast, so the scene contrast is m_s(V) = Δρ̄ · √E_ψ[e^(−6d/V)] — eq. 10 in its
//! energy form, Δρ̄ the RMS albedo difference. E_ψ[e^(−6d/V)] is the *attenuation*
//! A(V′) = ∫ ψ(d) e^(−3d/V′) dd of the scene's depth distribution ψ at V′ = V/2, so
//! m_s(V) = Δρ̄ √A(V/2) ([`rms_attenuation`]; derivation in `docs/contrast-descriptor.md`).
//! A rises from 0 (V → 0) to 1 (V → ∞) and is inverted in ln V by regula falsi (Illinois).
//! The depth models:
//! - exponential ψ(d) = η e^(−ηd) truncated at the scene's largest range D (the fit of
//!   `sitecast depth`): A = φ((η + k) D) / φ(η D) with k = 3/V′ and φ(z) = (1 − e^(−z))/z — for
//!   D → ∞ this is the paper's η / (η + 3/V′) (eq. 28);
//! - uniform on [0, D]: A = φ(k D);
//! - the empirical depth histogram: A = Σ p_j e^(−k a_j) φ(k w_j) over bins [a_j, a_j + w_j];
//! - fitted (beyond the paper): point masses pⱼ on a log-spaced grid of depths dⱼ,
//!   A = Σ pⱼ e^(−k dⱼ), fitted to labelled images ([`crate::calibration`]);
//! - pixel-wise (beyond the paper): each Lambertian pixel's own depth dᵢ and contrast energy
//!   cᵢ at V = ∞, A = Σ qᵢ e^(−k dᵢ) with qᵢ = wᵢ cᵢ / Σ wᵢ cᵢ — the descriptor's own sum, pixel
//!   by pixel.
//!
//! Beyond the scene's depth range the contrast barely changes with V: with a relative
//! uncertainty ρ of the measured contrast, an image whose 95 % interval reaches the contrast
//! at V = ∞ can only say "V ≥ the measurable limit" ([`Flag::AboveRange`]); one at the noise
//! floor only "V ≤ the smallest V the scene can tell" ([`Flag::BelowRange`]). Either way the
//! estimate names that bound, and its value is the point estimate on the side the bound
//! allows ([`flagged_point_estimate`]), never a value the flag excludes.

use serde::{Deserialize, Serialize};

/// Smallest and largest visibility the inversion considers, metres.
pub const V_MIN_M: f64 = 1.0;
/// See [`V_MIN_M`].
pub const V_MAX_M: f64 = 1.0e6;

/// The range a flagged estimate's point value is taken in, metres: the range a visibility
/// meter reports (WMO's 10 m to 20 km, from 20 m: fog denser than that is not observed on
/// roads). Beyond its bound an image tells nothing more, so the value is the one that
/// minimises the expected relative error over what is left of this range
/// ([`flagged_point_estimate`]).
pub const REPORTED_RANGE_M: (f64, f64) = (20.0, 20_000.0);

/// The Koschmieder factor of V = 3/β (eq. 3): a 5 % contrast threshold, −ln 0.05 ≈ 3.
pub const KOSCHMIEDER: f64 = 3.0;

/// The two-sided 95 % quantile of the normal law.
pub const Z_95: f64 = 1.96;

/// The RMS contrast's attenuation √E_ψ[e^(−6d/V)] = √A(V/2) (eq. 10, energy form; module
/// documentation): the scene contrast at V over the contrast at V = ∞.
pub fn rms_attenuation(depth: &DepthModel, visibility_m: f64) -> f64 {
    depth.attenuation(visibility_m / 2.0).sqrt()
}

/// The point estimate of an image that only bounds V to `[low, high]` (metres, `high` may be
/// infinite): with no further information, V is taken log-uniform on what
/// [`REPORTED_RANGE_M`] leaves of that interval, and the value minimising the expected
/// relative error E|x − V|/V is the weighted median of the density ∝ 1/V², that is the
/// harmonic mean 2ab/(a + b) of the interval's ends a, b. When the bound lies outside the
/// reported range the bound itself is returned.
pub fn flagged_point_estimate(low_m: f64, high_m: f64) -> f64 {
    let (range_low, range_high) = REPORTED_RANGE_M;
    let (a, b) = (low_m.max(range_low), high_m.min(range_high));
    if a >= b {
        return if low_m >= range_high { low_m } else { high_m };
    }
    2.0 * a * b / (a + b)
}

/// The depth distribution ψ behind a model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum DepthModel {
    /// ψ(d) = η e^(−ηd) / (1 − e^(−ηD)) on [0, D].
    Exponential {
        /// η, per metre (any sign).
        eta_per_m: f64,
        /// D, metres.
        truncation_m: f64,
    },
    /// ψ uniform on [0, D].
    Uniform {
        /// D, metres.
        max_m: f64,
    },
    /// ψ piecewise uniform: probability `weights[j]` on `[edges[j], edges[j + 1])`.
    Histogram {
        /// Bin edges, metres, increasing.
        edges: Vec<f64>,
        /// Bin probabilities (summing to 1).
        weights: Vec<f64>,
    },
    /// Point masses: probability `weights[i]` at depth `depths_m[i]` (one per pixel).
    Pixelwise {
        /// Depths, metres.
        depths_m: Vec<f64>,
        /// Probabilities (summing to 1).
        weights: Vec<f64>,
    },
    /// Point masses on a log-spaced grid of depths, fitted to images of known visibility
    /// ([`crate::calibration::calibrate_labelled_distribution`]): the scene's contrast energy
    /// as a function of depth, as the images show it.
    Fitted {
        /// Depths, metres.
        depths_m: Vec<f64>,
        /// Probabilities (summing to 1).
        weights: Vec<f64>,
    },
}

/// Width of the pixel-wise model's depth bins, in ln d.
const POOLING_LOG_WIDTH: f64 = 0.01;

/// φ(z) = (1 − e^(−z)) / z, with φ(0) = 1.
pub(crate) fn phi(z: f64) -> f64 {
    if z.abs() < 1e-8 {
        1.0 - z / 2.0
    } else {
        -(-z).exp_m1() / z
    }
}

impl DepthModel {
    /// A(V) = E_ψ[e^(−3d/V)], in (0, 1], increasing in V.
    pub fn attenuation(&self, visibility_m: f64) -> f64 {
        let k = KOSCHMIEDER / visibility_m;
        match self {
            DepthModel::Exponential {
                eta_per_m,
                truncation_m,
            } => phi((eta_per_m + k) * truncation_m) / phi(eta_per_m * truncation_m),
            DepthModel::Uniform { max_m } => phi(k * max_m),
            DepthModel::Histogram { edges, weights } => weights
                .iter()
                .enumerate()
                .map(|(j, p)| p * (-k * edges[j]).exp() * phi(k * (edges[j + 1] - edges[j])))
                .sum(),
            DepthModel::Pixelwise { depths_m, weights }
            | DepthModel::Fitted { depths_m, weights } => depths_m
                .iter()
                .zip(weights)
                .map(|(d, p)| p * (-k * d).exp())
                .sum(),
        }
    }

    /// The V with A(V) = `a`, in ln V over [V_MIN_M, V_MAX_M]; `None` when `a` is at or
    /// beyond A's value at an end of that range.
    pub fn invert(&self, a: f64) -> Option<f64> {
        self.invert_between(a, self.attenuation(V_MIN_M), self.attenuation(V_MAX_M))
    }

    /// [`DepthModel::invert`] with A(V_MIN_M) and A(V_MAX_M) already known.
    ///
    /// A is increasing, so the root of g(u) = A(eᵘ) − a is bracketed by the ends; it is found
    /// by the Illinois variant of regula falsi (superlinear, and the bracket always holds the
    /// root), which needs some 10 to 20 evaluations of A where bisection needs ~50 for the
    /// same precision — it matters for the pixel-wise model, whose A sums thousands of
    /// exponentials. Iteration stops when the bracket is a few ulps of ln V wide, as bisection's
    /// would.
    fn invert_between(&self, a: f64, a_min: f64, a_max: f64) -> Option<f64> {
        if !(a > a_min && a < a_max) {
            return None;
        }
        let (mut lo, mut hi) = (V_MIN_M.ln(), V_MAX_M.ln());
        let (mut g_lo, mut g_hi) = (a_min - a, a_max - a);
        // Which end was kept on the previous step (−1 lo, +1 hi, 0 neither).
        let mut kept = 0;
        for _ in 0..200 {
            if hi - lo <= 4.0 * f64::EPSILON * hi.abs().max(1.0) {
                break;
            }
            let mut u = (lo * g_hi - hi * g_lo) / (g_hi - g_lo);
            if !(u > lo && u < hi) {
                u = 0.5 * (lo + hi);
            }
            let g = self.attenuation(u.exp()) - a;
            if g == 0.0 {
                return Some(u.exp());
            }
            if g < 0.0 {
                lo = u;
                g_lo = g;
                if kept == 1 {
                    g_hi *= 0.5;
                }
                kept = 1;
            } else {
                hi = u;
                g_hi = g;
                if kept == -1 {
                    g_lo *= 0.5;
                }
                kept = -1;
            }
        }
        Some((0.5 * (lo + hi)).exp())
    }

    /// The pixel-wise model of pixels at `depths_m` (metres, NaN or ≤ 0 skipped) carrying
    /// `mass` (their weight × clear-sky contrast, ≥ 0): pixels are pooled in log-spaced depth
    /// bins 1 % wide at their mass-weighted mean depth. Within a bin e^(−3d/V) is convex in
    /// d, so pooling at the mean changes A(V) by at most (0.01 · 3d/V)² / 8 relative, under
    /// 2·10⁻⁴ wherever e^(−3d/V) still matters (3d/V ≤ 4), far below any image's scatter
    /// about the model; and a scene spanning 20 m to 2 km needs some 460 bins, which keeps
    /// every evaluation of A(V) — thousands per estimate and per prediction — cheap.
    /// `None` without any mass.
    pub fn pixelwise(depths_m: &[f32], mass: &[f64]) -> Option<DepthModel> {
        let mut bins: std::collections::BTreeMap<i64, (f64, f64)> = Default::default();
        for (&d, &w) in depths_m.iter().zip(mass) {
            let d = f64::from(d);
            if !(d > 0.0 && d.is_finite() && w > 0.0) {
                continue;
            }
            let key = (d.ln() / POOLING_LOG_WIDTH).floor() as i64;
            let bin = bins.entry(key).or_default();
            bin.0 += w;
            bin.1 += w * d;
        }
        let total: f64 = bins.values().map(|b| b.0).sum();
        if total.is_nan() || total <= 0.0 {
            return None;
        }
        let (depths_m, weights) = bins.values().map(|&(w, wd)| (wd / w, w / total)).unzip();
        Some(DepthModel::Pixelwise { depths_m, weights })
    }

    /// The model's name in files.
    pub fn name(&self) -> &'static str {
        match self {
            DepthModel::Exponential { .. } => "exponential",
            DepthModel::Uniform { .. } => "uniform",
            DepthModel::Histogram { .. } => "histogram",
            DepthModel::Pixelwise { .. } => "pixelwise",
            DepthModel::Fitted { .. } => "fitted",
        }
    }
}

/// What an estimate can say.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Flag {
    /// A value with a finite interval.
    Ok,
    /// V is at least the measurable limit (`bound_m`).
    AboveRange,
    /// The contrast is at the camera's noise floor: V is at most `bound_m`, the smallest V
    /// the scene can tell.
    BelowRange,
}

impl Flag {
    /// The flag as written in estimates.csv.
    pub fn as_str(&self) -> &'static str {
        match self {
            Flag::Ok => "ok",
            Flag::AboveRange => "above_range",
            Flag::BelowRange => "below_range",
        }
    }
}

/// One visibility estimate with its 95 % interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// The point estimate, metres: always inside what the flag allows.
    pub visibility_m: f64,
    /// Lower end of the interval, metres.
    pub low_m: f64,
    /// Upper end, metres (infinite above the range).
    pub high_m: f64,
    /// What the value means.
    pub flag: Flag,
    /// The bound a flagged estimate names: V ≥ it (`above_range`) or V ≤ it (`below_range`).
    pub bound_m: Option<f64>,
}

/// A calibrated model: m_s(V) = `contrast_scale` · √A(V/2), with the relative uncertainty
/// of a measured m_s.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VisibilityModel {
    /// ψ.
    pub depth: DepthModel,
    /// Δρ̄ in descriptor units: the scene contrast at infinite visibility.
    pub contrast_scale: f64,
    /// Relative standard deviation of one image's scene contrast about the model.
    pub relative_sigma: f64,
}

impl VisibilityModel {
    /// m_s(V).
    pub fn contrast(&self, visibility_m: f64) -> f64 {
        self.contrast_scale * rms_attenuation(&self.depth, visibility_m)
    }

    /// Inverts a measured scene contrast `m_s` (noise floor removed) with its `noise_floor`
    /// (descriptor units) into V and its 95 % interval (m_s ± 1.96 ρ m_s).
    pub fn estimate(&self, m_s: f64, noise_floor: f64) -> Estimate {
        let spread = Z_95 * self.relative_sigma;
        let (a_min, a_max) = (
            self.depth.attenuation(V_MIN_M / 2.0),
            self.depth.attenuation(V_MAX_M / 2.0),
        );
        // The V whose contrast is `c`: A(V/2) = (c / Δρ̄)².
        let invert = |c: f64| {
            let a = (c.max(0.0) / self.contrast_scale).powi(2);
            if a >= a_max {
                f64::INFINITY
            } else if a <= a_min {
                V_MIN_M
            } else {
                2.0 * self
                    .depth
                    .invert_between(a, a_min, a_max)
                    .unwrap_or(V_MIN_M / 2.0)
            }
        };
        if m_s.is_nan() || m_s <= 0.0 {
            // At the floor: the scene's contrast is lost in the noise. The image says that V
            // is at most the V whose contrast equals the floor.
            let bound = invert(noise_floor);
            return Estimate {
                visibility_m: flagged_point_estimate(V_MIN_M, bound),
                low_m: V_MIN_M,
                high_m: bound,
                flag: Flag::BelowRange,
                bound_m: Some(bound),
            };
        }
        let (low, mid, high) = (
            invert(m_s * (1.0 - spread)),
            invert(m_s),
            invert(m_s * (1.0 + spread)),
        );
        if high.is_infinite() {
            // The interval reaches V = ∞, that is m_s (1 + 1.96 ρ) ≥ Δρ̄, that is V̂ ≥ the
            // measurable limit: all the image says is that V is at least that limit.
            let bound = self.measurable_limit_m();
            return Estimate {
                visibility_m: flagged_point_estimate(bound, f64::INFINITY),
                low_m: low.min(bound),
                high_m: f64::INFINITY,
                flag: Flag::AboveRange,
                bound_m: Some(bound),
            };
        }
        Estimate {
            visibility_m: mid,
            low_m: low,
            high_m: high,
            flag: Flag::Ok,
            bound_m: None,
        }
    }

    /// The largest V this model can tell from infinity: where m_s (1 + 1.96 ρ) reaches the
    /// contrast at infinite visibility.
    pub fn measurable_limit_m(&self) -> f64 {
        let a = (1.0 / (1.0 + Z_95 * self.relative_sigma)).powi(2);
        self.depth.invert(a).map_or(V_MAX_M, |v| 2.0 * v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn numeric_attenuation(psi: impl Fn(f64) -> f64, d_max: f64, v: f64) -> f64 {
        let n = 200_000;
        let h = d_max / n as f64;
        (0..n)
            .map(|i| {
                let d = (i as f64 + 0.5) * h;
                psi(d) * (-3.0 * d / v).exp() * h
            })
            .sum()
    }

    #[test]
    fn closed_forms_match_numerical_integrals() {
        for (eta, d_max) in [
            (1.0 / 300.0, 2000.0),
            (-1.0 / 900.0, 3000.0),
            (1e-12, 1000.0),
        ] {
            let m = DepthModel::Exponential {
                eta_per_m: eta,
                truncation_m: d_max,
            };
            let norm = if eta.abs() < 1e-9 {
                1.0 / d_max
            } else {
                eta / -(-eta * d_max).exp_m1()
            };
            for v in [50.0, 400.0, 3000.0, 20000.0] {
                let a = m.attenuation(v);
                let n = numeric_attenuation(|d| norm * (-eta * d).exp(), d_max, v);
                assert!((a - n).abs() < 1e-8, "η {eta}, V {v}: {a} vs {n}");
            }
        }
        let u = DepthModel::Uniform { max_m: 1500.0 };
        let h = DepthModel::Histogram {
            edges: vec![0.0, 500.0, 1000.0, 1500.0],
            weights: vec![1.0 / 3.0; 3],
        };
        for v in [30.0, 700.0, 9000.0] {
            let n = numeric_attenuation(|_| 1.0 / 1500.0, 1500.0, v);
            assert!((u.attenuation(v) - n).abs() < 1e-8);
            assert!(
                (h.attenuation(v) - n).abs() < 1e-8,
                "a uniform histogram is the uniform law"
            );
        }
    }

    #[test]
    fn the_paper_form_is_the_untruncated_limit() {
        let eta = 1.0 / 250.0;
        let m = DepthModel::Exponential {
            eta_per_m: eta,
            truncation_m: 1e6,
        };
        for v in [100.0, 1000.0, 10000.0] {
            assert!((m.attenuation(v) - eta / (eta + 3.0 / v)).abs() < 1e-9);
        }
    }

    #[test]
    fn inversion_round_trips_for_every_model() {
        let models = [
            DepthModel::Exponential {
                eta_per_m: 1.0 / 400.0,
                truncation_m: 2500.0,
            },
            DepthModel::Uniform { max_m: 2500.0 },
            DepthModel::Histogram {
                edges: vec![0.0, 100.0, 400.0, 2500.0],
                weights: vec![0.5, 0.3, 0.2],
            },
            DepthModel::Pixelwise {
                depths_m: vec![30.0, 80.0, 600.0, 2400.0],
                weights: vec![0.4, 0.3, 0.2, 0.1],
            },
        ];
        for m in &models {
            for v in [20.0, 150.0, 1200.0, 8000.0, 40000.0] {
                let back = m.invert(m.attenuation(v)).unwrap();
                assert!((back / v - 1.0).abs() < 1e-11, "{}: {v} → {back}", m.name());
            }
            assert!(m.invert(1.0).is_none());
        }
    }

    #[test]
    fn pooled_pixels_keep_the_exact_attenuation() {
        let depths: Vec<f32> = (0..5000).map(|i| 20.0 + (i as f32).powf(1.3)).collect();
        let mass: Vec<f64> = (0..5000).map(|i| 1.0 + (i % 7) as f64).collect();
        let total: f64 = mass.iter().sum();
        let pooled = DepthModel::pixelwise(&depths, &mass).unwrap();
        let DepthModel::Pixelwise { depths_m, .. } = &pooled else {
            panic!()
        };
        assert!(depths_m.len() < 5000);
        for v in [30.0, 300.0, 3000.0, 30000.0] {
            let exact: f64 = depths
                .iter()
                .zip(&mass)
                .map(|(&d, w)| w / total * (-3.0 * f64::from(d) / v).exp())
                .sum();
            // The bound of `DepthModel::pixelwise`, (0.01 · 3d/V)² / 8, at most 5.2·10⁻⁴ here
            // (the deepest pixel, 64 km, at the largest V: 3d/V = 6.4).
            let error = (pooled.attenuation(v) / exact - 1.0).abs();
            assert!(error < 5.2e-4, "V {v}: {error}");
        }
        assert!(DepthModel::pixelwise(&[f32::NAN], &[1.0]).is_none());
    }

    #[test]
    fn estimates_flag_the_ends_of_the_range() {
        let model = VisibilityModel {
            depth: DepthModel::Exponential {
                eta_per_m: 1.0 / 400.0,
                truncation_m: 2500.0,
            },
            contrast_scale: 0.2,
            relative_sigma: 0.05,
        };
        let floor = 0.002;
        let e = model.estimate(model.contrast(500.0), floor);
        assert_eq!(e.flag, Flag::Ok);
        assert!((e.visibility_m / 500.0 - 1.0).abs() < 1e-9);
        assert!(e.low_m < 500.0 && e.high_m > 500.0);
        let limit = model.measurable_limit_m();
        let e = model.estimate(model.contrast(3.0 * limit), floor);
        assert_eq!(e.flag, Flag::AboveRange);
        let bound = e.bound_m.unwrap();
        assert!(bound == limit && e.high_m.is_infinite());
        // Issue 14: the value is never inside the range the flag excludes.
        assert!(e.visibility_m >= bound);
        assert_eq!(e.visibility_m, flagged_point_estimate(bound, f64::INFINITY));
        // A contrast above the model's asymptote: V beyond the measurable limit.
        let e = model.estimate(1.5 * model.contrast_scale, floor);
        assert_eq!(e.flag, Flag::AboveRange);
        assert_eq!(e.bound_m, Some(limit));
        assert!(e.visibility_m >= limit);
        let e = model.estimate(0.0, floor);
        assert_eq!(e.flag, Flag::BelowRange);
        let bound = e.bound_m.unwrap();
        assert!(bound > 0.0 && bound < 100.0, "{bound}");
        assert!(e.visibility_m <= bound && e.visibility_m > 0.0);
        // The bound is where the model's contrast meets the floor.
        let floor = 0.01;
        let bound = model.estimate(0.0, floor).bound_m.unwrap();
        assert!((model.contrast(bound) / floor - 1.0).abs() < 1e-9);
    }

    #[test]
    fn issue_14_flagged_values_minimise_the_expected_relative_error() {
        // Log-uniform V on [a, b]: E|x − V|/V by quadrature is smallest at 2ab / (a + b).
        let (a, b) = (2000.0f64, 20000.0f64);
        let expected = |x: f64| {
            let n = 20_000;
            (0..n)
                .map(|i| {
                    let v = a * (b / a).powf((i as f64 + 0.5) / n as f64);
                    (x - v).abs() / v
                })
                .sum::<f64>()
                / n as f64
        };
        let best = flagged_point_estimate(a, f64::INFINITY);
        assert!((best - 2.0 * a * b / (a + b)).abs() < 1e-9);
        for x in [0.9 * best, 1.1 * best] {
            assert!(expected(x) > expected(best));
        }
        assert_eq!(flagged_point_estimate(30_000.0, f64::INFINITY), 30_000.0);
        assert_eq!(flagged_point_estimate(1.0, 10.0), 10.0);
        let low = flagged_point_estimate(1.0, 60.0);
        assert!((low - 2.0 * 20.0 * 60.0 / 80.0).abs() < 1e-9);
    }

    #[test]
    fn the_energy_form_inverts_exactly() {
        let model = VisibilityModel {
            depth: DepthModel::Pixelwise {
                depths_m: vec![40.0, 300.0, 2000.0],
                weights: vec![0.5, 0.3, 0.2],
            },
            contrast_scale: 0.1,
            relative_sigma: 0.05,
        };
        for v in [60.0, 700.0, 3000.0] {
            let direct: f64 = [(40.0f64, 0.5), (300.0, 0.3), (2000.0, 0.2)]
                .iter()
                .map(|(d, p)| p * (-6.0 * d / v).exp())
                .sum::<f64>()
                .sqrt();
            assert!((model.contrast(v) / 0.1 - direct).abs() < 1e-12);
            let e = model.estimate(model.contrast(v), 1e-4);
            assert!((e.visibility_m / v - 1.0).abs() < 1e-9, "{v}: {e:?}");
        }
    }
}
