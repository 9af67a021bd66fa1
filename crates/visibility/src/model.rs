//! Visibility models m(V) and their inversion (paper eqs. 7, 10, 28).
//!
//! With Lambertian targets (eq. 7) the scene contrast is m_s(V) = Δρ̄ · E_ψ[e^(−3d/V)]: the
//! mean albedo difference times the *attenuation* A(V) = ∫ ψ(d) e^(−3d/V) dd of the scene's
//! depth distribution ψ (eq. 10). A(V) rises from 0 (V → 0) to 1 (V → ∞), so it is inverted
//! by bisection in ln V. The depth models:
//! - exponential ψ(d) = η e^(−ηd) truncated at the scene's largest range D (the fit of
//!   `sitecast depth`): A = φ((η + k) D) / φ(η D) with k = 3/V and φ(z) = (1 − e^(−z))/z — for
//!   D → ∞ this is the paper's η / (η + 3/V) (eq. 28);
//! - uniform on [0, D]: A = φ(k D);
//! - the empirical depth histogram: A = Σ p_j e^(−k a_j) φ(k w_j) over bins [a_j, a_j + w_j];
//! - pixel-wise (beyond the paper): each Lambertian pixel's own depth dᵢ and clear-sky
//!   contrast cᵢ, A = Σ qᵢ e^(−k dᵢ) with qᵢ = wᵢ cᵢ / Σ wᵢ cᵢ — the descriptor's own sum, pixel
//!   by pixel.
//!
//! Beyond the scene's depth range the contrast barely changes with V: with a relative
//! uncertainty ρ of the measured contrast, an image whose 95 % interval reaches A = 1 can only
//! say "V > V_low" ([`Flag::AboveRange`]); one at the noise floor only "V < V_high"
//! ([`Flag::BelowRange`]).

use serde::{Deserialize, Serialize};

/// Smallest and largest visibility the inversion considers, metres.
pub const V_MIN_M: f64 = 1.0;
/// See [`V_MIN_M`].
pub const V_MAX_M: f64 = 1.0e6;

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
        let k = 3.0 / visibility_m;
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
            DepthModel::Pixelwise { depths_m, weights } => depths_m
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
        }
    }
}

/// What an estimate can say.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Flag {
    /// A value with a finite interval.
    Ok,
    /// V is above what the scene can measure: `visibility_m` is a lower bound.
    AboveRange,
    /// The contrast is at the camera's noise floor: `visibility_m` is an upper bound.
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
    /// The estimate (or the bound, see `flag`), metres.
    pub visibility_m: f64,
    /// Lower end of the interval, metres.
    pub low_m: f64,
    /// Upper end, metres (infinite above the range).
    pub high_m: f64,
    /// What the value means.
    pub flag: Flag,
}

/// A calibrated model: m_s(V) = `contrast_scale` · A(V), with the relative uncertainty of a
/// measured m_s.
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
        self.contrast_scale * self.depth.attenuation(visibility_m)
    }

    /// Inverts a measured scene contrast `m_s` (noise floor removed) with its `noise_floor`
    /// (descriptor units) into V and its 95 % interval (m_s ± 1.96 ρ m_s).
    pub fn estimate(&self, m_s: f64, noise_floor: f64) -> Estimate {
        let spread = 1.96 * self.relative_sigma;
        let a = m_s / self.contrast_scale;
        let (a_min, a_max) = (
            self.depth.attenuation(V_MIN_M),
            self.depth.attenuation(V_MAX_M),
        );
        let invert = |x: f64| {
            if x >= a_max {
                f64::INFINITY
            } else if x <= a_min {
                V_MIN_M
            } else {
                self.depth
                    .invert_between(x, a_min, a_max)
                    .unwrap_or(V_MIN_M)
            }
        };
        if m_s.is_nan() || m_s <= 0.0 {
            // At the floor: the scene's contrast is lost in the noise. The best the image
            // says is that V is below the V whose contrast equals the floor.
            let bound = invert(noise_floor / self.contrast_scale);
            return Estimate {
                visibility_m: bound,
                low_m: V_MIN_M,
                high_m: bound,
                flag: Flag::BelowRange,
            };
        }
        let (low, mid, high) = (
            invert(a * (1.0 - spread)),
            invert(a),
            invert(a * (1.0 + spread)),
        );
        if high.is_infinite() {
            // Even the low end may be above the asymptote: then all the image says is that V
            // is beyond the measurable limit.
            let bound = if low.is_finite() {
                low
            } else {
                self.measurable_limit_m()
            };
            return Estimate {
                visibility_m: bound,
                low_m: bound,
                high_m: f64::INFINITY,
                flag: Flag::AboveRange,
            };
        }
        Estimate {
            visibility_m: mid,
            low_m: low,
            high_m: high,
            flag: Flag::Ok,
        }
    }

    /// The largest V this model can tell from infinity: where m_s (1 + 1.96 ρ) reaches the
    /// contrast at infinite visibility.
    pub fn measurable_limit_m(&self) -> f64 {
        let a = 1.0 / (1.0 + 1.96 * self.relative_sigma);
        self.depth.invert(a).unwrap_or(V_MAX_M)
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
        assert!(e.visibility_m < 3.0 * limit && e.high_m.is_infinite());
        // A contrast above the model's asymptote: V beyond the measurable limit.
        let e = model.estimate(1.5 * model.contrast_scale, floor);
        assert_eq!(e.flag, Flag::AboveRange);
        assert_eq!(e.visibility_m, limit);
        let e = model.estimate(0.0, floor);
        assert_eq!(e.flag, Flag::BelowRange);
        assert!(e.visibility_m > 0.0 && e.visibility_m < 100.0);
    }
}
