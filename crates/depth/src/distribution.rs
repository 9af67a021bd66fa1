//! The scene's depth distribution ψ(d): its histogram, and the exponential model of the
//! paper's section 5.2 fitted by maximum likelihood, with the uniform model for comparison.
//!
//! The exponential model ψ(d) = η e^(−ηd) is truncated at the scene's largest range D (no
//! object lies beyond the model), so the fitted density is
//! ψ(d) = η e^(−ηd) / (1 − e^(−ηD)) on [0, D]. Its maximum-likelihood η solves
//! E_η[d] = mean(d) with E_η[d] = 1/η − D/(e^(ηD) − 1), which decreases from D (η → −∞)
//! through D/2 (η = 0, the uniform law) to 0 (η → ∞), so the root is unique and found by
//! bisection; η may come out negative when far surfaces dominate, as they do for terrain
//! seen at grazing angles. Goodness of fit is the Kolmogorov–Smirnov distance
//! sup |F_n − F| (the largest gap between the empirical and model distribution functions,
//! 0 to 1); with hundreds of thousands of correlated pixels a p-value would always reject,
//! so the distance itself is reported.

use serde::Serialize;

/// Counts of values per bin of equal width from 0.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Histogram {
    /// Bin width, metres.
    pub bin_width_m: f64,
    /// `counts.len() + 1` bin edges from 0, metres.
    pub edges: Vec<f64>,
    /// Values per bin; bin `i` is `[edges[i], edges[i + 1])`, the last one closed.
    pub counts: Vec<u64>,
}

impl Histogram {
    /// The bytes of the histogram of values up to `max` metres in bins of `bin_width`: for
    /// checking a budget before [`Histogram::of`] allocates it.
    pub fn memory_bytes(max: f64, bin_width: f64) -> u64 {
        let bins = (max.max(0.0) / bin_width).floor() + 1.0;
        (bins * std::mem::size_of::<u64>() as f64).min(u64::MAX as f64) as u64
    }

    /// Histogram of finite non-negative `values` in bins of `bin_width` (> 0) metres from 0 to
    /// past the largest value. Other values are ignored.
    pub fn of(values: &[f64], bin_width: f64) -> Histogram {
        let max = values
            .iter()
            .copied()
            .filter(|v| v.is_finite() && *v >= 0.0)
            .fold(0.0f64, f64::max);
        let bins = ((max / bin_width).floor() as usize + 1).max(1);
        let mut counts = vec![0u64; bins];
        for &v in values {
            if v.is_finite() && v >= 0.0 {
                counts[((v / bin_width) as usize).min(bins - 1)] += 1;
            }
        }
        Histogram {
            bin_width_m: bin_width,
            edges: (0..=bins).map(|i| i as f64 * bin_width).collect(),
            counts,
        }
    }

    /// Counts as a density (per metre, integrating to 1).
    pub fn density(&self) -> Vec<f64> {
        let total: u64 = self.counts.iter().sum();
        self.counts
            .iter()
            .map(|&c| c as f64 / (total.max(1) as f64 * self.bin_width_m))
            .collect()
    }
}

/// A round bin width (1, 2 or 5 × 10^k metres) giving about `target_bins` bins up to `max`.
pub fn nice_bin_width(max: f64, target_bins: usize) -> f64 {
    let raw = (max / target_bins.max(1) as f64).max(1e-3);
    let p = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * p)
        .find(|w| *w >= raw)
        .unwrap_or(10.0 * p)
}

/// The truncated exponential model fitted by maximum likelihood.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ExponentialFit {
    /// η, per metre (negative when the density grows with distance).
    pub eta_per_m: f64,
    /// Standard error of η from the Fisher information, per metre, assuming independent
    /// pixels (neighbouring pixels are correlated, so this is a lower bound).
    pub eta_std_error_per_m: f64,
    /// Truncation D, metres: the largest range.
    pub truncation_m: f64,
    /// Kolmogorov–Smirnov distance to the data.
    pub ks_distance: f64,
    /// Mean log-likelihood per value (nats, density per metre).
    pub mean_log_likelihood: f64,
    /// Values fitted.
    pub count: usize,
}

impl ExponentialFit {
    /// The fitted density ψ(d), per metre (0 outside [0, D]).
    pub fn density(&self, d: f64) -> f64 {
        if !(0.0..=self.truncation_m).contains(&d) {
            return 0.0;
        }
        truncated_density(self.eta_per_m, self.truncation_m, d)
    }

    /// The fitted distribution function at `d`.
    pub fn cdf(&self, d: f64) -> f64 {
        truncated_cdf(self.eta_per_m, self.truncation_m, d)
    }
}

/// The uniform model on [0, D].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct UniformFit {
    /// D, metres: the largest range.
    pub max_m: f64,
    /// Kolmogorov–Smirnov distance to the data.
    pub ks_distance: f64,
    /// Mean log-likelihood per value (nats): −ln D.
    pub mean_log_likelihood: f64,
}

/// Fits the truncated exponential to finite positive `ranges`, truncated at their maximum.
/// `None` for fewer than 2 distinct values.
pub fn fit_exponential(ranges: &[f64]) -> Option<ExponentialFit> {
    let sorted = sorted_valid(ranges)?;
    let n = sorted.len() as f64;
    let d_max = *sorted.last()?;
    let mean = sorted.iter().sum::<f64>() / n;
    let target = mean / d_max; // in (0, 1]
                               // g(x) = E[d]/D at x = ηD, decreasing; bisection on x.
    let (mut lo, mut hi) = (-700.0, 700.0);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mean_fraction(mid) > target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let eta = 0.5 * (lo + hi) / d_max;
    let variance = truncated_variance(eta, d_max);
    let log_likelihood = sorted
        .iter()
        .map(|&d| truncated_density(eta, d_max, d).ln())
        .sum::<f64>()
        / n;
    Some(ExponentialFit {
        eta_per_m: eta,
        eta_std_error_per_m: 1.0 / (n * variance).sqrt(),
        truncation_m: d_max,
        ks_distance: ks_distance(&sorted, |d| truncated_cdf(eta, d_max, d)),
        mean_log_likelihood: log_likelihood,
        count: sorted.len(),
    })
}

/// Fits the uniform law on [0, max] to finite positive `ranges`. `None` for fewer than 2
/// distinct values.
pub fn fit_uniform(ranges: &[f64]) -> Option<UniformFit> {
    let sorted = sorted_valid(ranges)?;
    let d_max = *sorted.last()?;
    Some(UniformFit {
        max_m: d_max,
        ks_distance: ks_distance(&sorted, |d| (d / d_max).clamp(0.0, 1.0)),
        mean_log_likelihood: -d_max.ln(),
    })
}

fn sorted_valid(ranges: &[f64]) -> Option<Vec<f64>> {
    let mut v: Vec<f64> = ranges
        .iter()
        .copied()
        .filter(|d| d.is_finite() && *d > 0.0)
        .collect();
    v.sort_by(f64::total_cmp);
    (v.len() >= 2 && v[0] < v[v.len() - 1]).then_some(v)
}

/// `sup |F_n − F|` over sorted samples.
fn ks_distance(sorted: &[f64], cdf: impl Fn(f64) -> f64) -> f64 {
    let n = sorted.len() as f64;
    let mut worst = 0.0f64;
    let mut i = 0;
    while i < sorted.len() {
        // Ties: the empirical function jumps once over all equal values.
        let mut j = i;
        while j + 1 < sorted.len() && sorted[j + 1] == sorted[i] {
            j += 1;
        }
        let f = cdf(sorted[i]);
        worst = worst
            .max((f - i as f64 / n).abs())
            .max(((j + 1) as f64 / n - f).abs());
        i = j + 1;
    }
    worst
}

/// E[d]/D of the truncated exponential at x = ηD: 1/x − 1/(eˣ − 1).
fn mean_fraction(x: f64) -> f64 {
    if x.abs() < 1e-4 {
        0.5 - x / 12.0
    } else {
        1.0 / x - 1.0 / x.exp_m1()
    }
}

/// ψ(d) on [0, D], including the η → 0 limit 1/D.
fn truncated_density(eta: f64, d_max: f64, d: f64) -> f64 {
    let x = eta * d_max;
    if x.abs() < 1e-9 {
        return 1.0 / d_max;
    }
    // η e^(−ηd) / (1 − e^(−ηD)), written to stay finite for large |x| of either sign.
    if eta > 0.0 {
        eta * (-eta * d).exp() / -(-x).exp_m1()
    } else {
        // Multiply through by e^(ηD): (−η) e^(η(D − d)) / (1 − e^(ηD)).
        -eta * (eta * (d_max - d)).exp() / -x.exp_m1()
    }
}

fn truncated_cdf(eta: f64, d_max: f64, d: f64) -> f64 {
    let d = d.clamp(0.0, d_max);
    let x = eta * d_max;
    if x.abs() < 1e-9 {
        return d / d_max;
    }
    ((-eta * d).exp_m1() / (-x).exp_m1()).clamp(0.0, 1.0)
}

/// Variance of the truncated exponential: 1/η² − D² eˣ/(eˣ − 1)² at x = ηD.
fn truncated_variance(eta: f64, d_max: f64) -> f64 {
    let x = eta * d_max;
    if x.abs() < 1e-3 {
        return d_max * d_max * (1.0 / 12.0 - x * x / 720.0);
    }
    let e = x.abs();
    // eˣ/(eˣ − 1)² is even in x: e^(−|x|)/(1 − e^(−|x|))².
    let q = (-e).exp() / (-e).exp_m1().powi(2);
    1.0 / (eta * eta) - d_max * d_max * q
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Uniform};

    /// Draws from the truncated exponential by inverting its distribution function.
    fn draws(eta: f64, d_max: f64, n: usize, seed: u64) -> Vec<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let u = Uniform::new(0.0, 1.0).unwrap();
        (0..n)
            .map(|_| {
                let p: f64 = u.sample(&mut rng);
                if eta == 0.0 {
                    p * d_max
                } else {
                    -(p * (-eta * d_max).exp_m1()).ln_1p() / eta
                }
            })
            .collect()
    }

    #[test]
    fn recovers_a_known_eta_within_its_standard_error() {
        for (eta, d_max) in [
            (1.0 / 800.0, 5000.0),
            (1.0 / 3000.0, 15000.0),
            (-1.0 / 4000.0, 8000.0),
        ] {
            let data = draws(eta, d_max, 200_000, 7);
            let fit = fit_exponential(&data).unwrap();
            let z = (fit.eta_per_m - eta) / fit.eta_std_error_per_m;
            // 4 standard errors: the seed is fixed, this fails only if the estimator is off.
            assert!(
                z.abs() < 4.0,
                "η = {eta}: got {} ± {}",
                fit.eta_per_m,
                fit.eta_std_error_per_m
            );
            assert!(fit.ks_distance < 0.005, "KS {}", fit.ks_distance);
            assert!(fit.truncation_m <= d_max && fit.truncation_m > 0.999 * d_max);
        }
    }

    #[test]
    fn exponential_beats_uniform_on_exponential_data_and_not_on_uniform_data() {
        let exp = draws(1.0 / 500.0, 4000.0, 50_000, 1);
        let (e, u) = (fit_exponential(&exp).unwrap(), fit_uniform(&exp).unwrap());
        assert!(e.ks_distance < 0.01 && u.ks_distance > 0.3);
        assert!(e.mean_log_likelihood > u.mean_log_likelihood + 0.5);
        let flat = draws(0.0, 4000.0, 50_000, 2);
        let (e, u) = (fit_exponential(&flat).unwrap(), fit_uniform(&flat).unwrap());
        assert!(
            e.eta_per_m.abs() * 4000.0 < 0.1,
            "η·D = {}",
            e.eta_per_m * 4000.0
        );
        assert!(u.ks_distance < 0.01);
        assert!((e.mean_log_likelihood - u.mean_log_likelihood).abs() < 1e-3);
    }

    #[test]
    fn density_integrates_to_one_and_matches_the_cdf() {
        for eta in [-0.01, -1e-4, 0.0, 1e-12, 2e-3, 0.5] {
            let fit = ExponentialFit {
                eta_per_m: eta,
                eta_std_error_per_m: 0.0,
                truncation_m: 1000.0,
                ks_distance: 0.0,
                mean_log_likelihood: 0.0,
                count: 0,
            };
            let steps = 200_000;
            let h = 1000.0 / steps as f64;
            let integral: f64 = (0..steps)
                .map(|i| fit.density((i as f64 + 0.5) * h) * h)
                .sum();
            assert!((integral - 1.0).abs() < 1e-6, "η = {eta}: ∫ψ = {integral}");
            let half: f64 = (0..steps / 2)
                .map(|i| fit.density((i as f64 + 0.5) * h) * h)
                .sum();
            assert!((half - fit.cdf(500.0)).abs() < 1e-6);
        }
    }

    #[test]
    fn histogram_counts_every_value_once() {
        let h = Histogram::of(&[0.0, 0.5, 1.0, 9.99, 10.0, f64::NAN, -1.0], 1.0);
        assert_eq!(h.counts.len(), 11);
        assert_eq!(h.counts.iter().sum::<u64>(), 5);
        assert_eq!(h.counts[0], 2);
        assert_eq!(h.counts[10], 1);
        assert!((h.density().iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert_eq!(nice_bin_width(14_800.0, 100), 200.0);
        assert_eq!(nice_bin_width(950.0, 100), 10.0);
    }

    #[test]
    fn too_few_values_give_no_fit() {
        assert!(fit_exponential(&[]).is_none());
        assert!(fit_exponential(&[5.0, 5.0]).is_none());
        assert!(fit_uniform(&[f64::NAN, 3.0]).is_none());
    }
}
