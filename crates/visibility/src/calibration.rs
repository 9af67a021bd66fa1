//! Calibrating a visibility model: the contrast scale Δρ̄ (and, for the exponential model
//! when asked, η) from images, with or without fog.
//!
//! - **Labelled** (ground truth V per image; the paper fits on V < 1000 m): least squares on
//!   the log residuals rᵢ = ln m_s,i − ln(Δρ̄ A(Vᵢ)) — the descriptor's noise is closer to
//!   multiplicative than additive, and the fit must hold over three decades of V. For a
//!   given ψ, ln Δρ̄ is the mean of ln m_s,i − ln A(Vᵢ) in closed form; η (when fitted) is
//!   found on the profile of the remaining sum of squares (variable projection): a scan of
//!   ηD over [−20, 200] then golden-section refinement. Uncertainties: ρ = √(Σ rᵢ² / (n − p));
//!   σ(ln Δρ̄) = ρ / √n; σ(η) from the profile's curvature, σ² = 2ρ² / (d²SSE/dη²).
//!   Images whose scene contrast is at the noise floor (m_s = 0) carry no information on
//!   the log scale and are left out (counted).
//! - **Labelled, fitted ψ** (beyond the paper): the contrast-weighted depth distribution
//!   itself fitted to the images, as point masses aⱼ ≥ 0 on a log-spaced grid of depths dⱼ:
//!   m_s²(V) = Σⱼ aⱼ e^(−6dⱼ/V) (eq. 10 in its energy form, ψ unknown), so Δρ̄² = Σⱼ aⱼ and
//!   ψ's masses pⱼ = aⱼ / Δρ̄². The energy is linear in the aⱼ: non-negative least squares
//!   ([`crate::nnls`]) on the relative residuals Σⱼ aⱼ e^(−6dⱼ/Vᵢ) / m_s,i² − 1 (to first
//!   order the log residuals, which weigh dense fog and light haze alike). No depth map or
//!   Lambertian map has to be right for it: whatever the weights, the light and the camera
//!   make of the scene's contrast at each depth, the images show. The grid spans what the
//!   images can tell and the scene holds: from min V / 20 (nearer, a mass is attenuated alike
//!   by every image) to the scene's farthest weighted depth (from the depth map; at least
//!   max V / 2, where the clearest image still sees a mass at e^(−3)),
//!   [`FITTED_DEPTHS_PER_DECADE`] a decade.
//!   A dozen images cannot determine a dozen masses (the inverse Laplace transform is
//!   ill-posed), and masses deeper than max V / 2 are seen by the clearest images alone (they
//!   would fit those images' scatter with masses without bound, and the contrast at V = ∞
//!   with them); so neighbouring masses are pulled together (a first-difference penalty
//!   along ln d: beyond the depths the images see, the contrast per step of ln d carries on
//!   as it was, to the end of the scene), its strength chosen among [`FITTED_SMOOTHING`] by
//!   leave-one-out prediction, and ρ is that leave-one-out RMS log error: the scatter of an
//!   image the fit has not seen.
//! - **Fog-free** (the paper's stated aim: no fog episode needed): ψ from the 3D model and
//!   Δρ̄ from clear-sky images alone, Δρ̄ = median m_s / A(V_clear), V_clear the clear-sky
//!   visibility (from the index when known, else an assumed value); ρ is the relative spread
//!   (median absolute deviation × 1.4826 / median) of the clear-sky contrasts.

use serde::{Deserialize, Serialize};

use crate::model::{rms_attenuation, DepthModel, VisibilityModel, KOSCHMIEDER};

/// An image with a known visibility and its measured scene contrast (noise floor removed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Labelled {
    /// Ground-truth V, metres.
    pub visibility_m: f64,
    /// m_s.
    pub scene_contrast: f64,
}

/// A calibrated model and how well it was determined.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// The model.
    pub model: VisibilityModel,
    /// Images used.
    pub images_used: usize,
    /// Images left out: at the noise floor, or above the fit range.
    pub images_left_out: usize,
    /// Standard deviation of ln Δρ̄.
    pub log_contrast_scale_std: f64,
    /// Standard error of η (per metre) when it was fitted.
    pub eta_std_error_per_m: Option<f64>,
    /// RMS of the log residuals (≈ relative error of m_s about the model).
    pub rms_log_residual: f64,
}

/// Why a calibration cannot be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    /// Too few usable images.
    #[error("{used} usable images ({left_out} left out: at the noise floor or above the fit range); at least {needed} are needed")]
    TooFewImages {
        /// Usable images.
        used: usize,
        /// Images left out.
        left_out: usize,
        /// Images needed.
        needed: usize,
    },
    /// η can only be fitted for the exponential model.
    #[error("η can only be fitted with the exponential depth model, not {0}")]
    EtaNotFittable(&'static str),
}

/// Labelled calibration: Δρ̄ (and η when `fit_eta`) from images with ground truth, using
/// those with V ≤ `max_visibility_m` when given.
pub fn calibrate_labelled(
    depth: DepthModel,
    samples: &[Labelled],
    fit_eta: bool,
    max_visibility_m: Option<f64>,
) -> Result<Calibration, CalibrationError> {
    calibrate_labelled_with(depth, samples, fit_eta, false, max_visibility_m)
}

/// [`calibrate_labelled`], optionally fitting the exponential model's truncation D too
/// (`fit_truncation`, with `fit_eta`): the depth map's largest range bounds the scene, but the
/// Lambertian pixels that carry the contrast may stop short of it. D is scanned over 0.25 to
/// 4 times the depth map's on a log grid, η profiled at each, the best pair refined.
pub fn calibrate_labelled_with(
    depth: DepthModel,
    samples: &[Labelled],
    fit_eta: bool,
    fit_truncation: bool,
    max_visibility_m: Option<f64>,
) -> Result<Calibration, CalibrationError> {
    let used = usable(samples, max_visibility_m);
    let left_out = samples.len() - used.len();
    let params = 1 + fit_eta as usize + (fit_eta && fit_truncation) as usize;
    if used.len() < params + 2 {
        return Err(CalibrationError::TooFewImages {
            used: used.len(),
            left_out,
            needed: params + 2,
        });
    }
    let (depth, eta_std) = if fit_eta {
        let DepthModel::Exponential { truncation_m, .. } = depth else {
            return Err(CalibrationError::EtaNotFittable(depth.name()));
        };
        if fit_truncation {
            (0..=40)
                .map(|i| truncation_m * 0.25 * 16f64.powf(i as f64 / 40.0))
                .map(|d| fit_eta_by_profile(&used, d))
                .min_by(|a, b| profile(&a.0, &used).1.total_cmp(&profile(&b.0, &used).1))
                .unwrap_or_else(|| fit_eta_by_profile(&used, truncation_m))
        } else {
            fit_eta_by_profile(&used, truncation_m)
        }
    } else {
        (depth, None)
    };
    let (log_scale, sse) = profile(&depth, &used);
    let n = used.len() as f64;
    let rho = (sse / (n - params as f64)).sqrt();
    Ok(Calibration {
        model: VisibilityModel {
            depth,
            contrast_scale: log_scale.exp(),
            relative_sigma: rho,
        },
        images_used: used.len(),
        images_left_out: left_out,
        log_contrast_scale_std: rho / n.sqrt(),
        eta_std_error_per_m: eta_std.map(|curvature: f64| (2.0 * rho * rho / curvature).sqrt()),
        rms_log_residual: (sse / n).sqrt(),
    })
}

/// The samples a labelled fit uses: a finite, positive V (up to `max_visibility_m`) and a
/// scene contrast above the noise floor (at the floor, m_s = 0 carries no information on the
/// log scale).
fn usable(samples: &[Labelled], max_visibility_m: Option<f64>) -> Vec<Labelled> {
    samples
        .iter()
        .copied()
        .filter(|s| {
            s.visibility_m.is_finite()
                && s.visibility_m > 0.0
                && s.scene_contrast > 0.0
                && s.scene_contrast.is_finite()
                && max_visibility_m.is_none_or(|v| s.visibility_m <= v)
        })
        .collect()
}

/// ln Δρ̄ in closed form for `depth`, and the remaining sum of squared log residuals.
fn profile(depth: &DepthModel, used: &[Labelled]) -> (f64, f64) {
    let logs: Vec<f64> = used
        .iter()
        .map(|s| s.scene_contrast.ln() - rms_attenuation(depth, s.visibility_m).ln())
        .collect();
    let mean = logs.iter().sum::<f64>() / logs.len() as f64;
    (mean, logs.iter().map(|l| (l - mean).powi(2)).sum())
}

/// The η minimising the profile SSE, and the SSE's curvature in η there (for its error).
fn fit_eta_by_profile(used: &[Labelled], d_max: f64) -> (DepthModel, Option<f64>) {
    let model = |x: f64| DepthModel::Exponential {
        eta_per_m: x / d_max,
        truncation_m: d_max,
    };
    let sse = |x: f64| profile(&model(x), used).1;
    let (lo, hi, steps) = (-20.0, 200.0, 441);
    let grid: Vec<f64> = (0..steps)
        .map(|i| lo + (hi - lo) * i as f64 / (steps - 1) as f64)
        .collect();
    let best = grid
        .iter()
        .copied()
        .min_by(|a, b| sse(*a).total_cmp(&sse(*b)))
        .unwrap_or(0.0);
    let step = (hi - lo) / (steps - 1) as f64;
    let (mut a, mut b) = (best - step, best + step);
    let g = (5f64.sqrt() - 1.0) / 2.0;
    for _ in 0..100 {
        let (c, d) = (b - g * (b - a), a + g * (b - a));
        if sse(c) < sse(d) {
            b = d;
        } else {
            a = c;
        }
    }
    let x = 0.5 * (a + b);
    // Curvature in η = x / D by central differences.
    let h = 1e-3 * x.abs().max(1.0);
    let curvature_x = (sse(x + h) - 2.0 * sse(x) + sse(x - h)) / (h * h);
    let curvature = curvature_x * d_max * d_max;
    (model(x), (curvature > 0.0).then_some(curvature))
}

/// Depths per decade of the fitted model's grid (neighbours 21 % apart). Dense fog tells
/// depths apart sharply (at 6d/V = 8, e^(−6d/V) changes 80-fold over a quarter of a decade),
/// so a coarser grid cannot represent a mass between its depths by its neighbours: at 4 a
/// decade, a two-depth scene came out with 1.8 × the images' own scatter; at 8 and more, with
/// that scatter.
pub const FITTED_DEPTHS_PER_DECADE: f64 = 12.0;

/// Labelled images the fitted model needs at least.
pub const FITTED_MIN_IMAGES: usize = 8;

/// Labelled calibration of the fitted depth model (module documentation) on the images with
/// V ≤ `max_visibility_m` when given.
pub fn calibrate_labelled_distribution(
    samples: &[Labelled],
    max_visibility_m: Option<f64>,
    scene_depth_m: Option<f64>,
) -> Result<Calibration, CalibrationError> {
    use nalgebra::DMatrix;
    let used = usable(samples, max_visibility_m);
    let left_out = samples.len() - used.len();
    if used.len() < FITTED_MIN_IMAGES {
        return Err(CalibrationError::TooFewImages {
            used: used.len(),
            left_out,
            needed: FITTED_MIN_IMAGES,
        });
    }
    let (v_min, v_max) = used.iter().fold((f64::INFINITY, 0.0f64), |(a, b), s| {
        (a.min(s.visibility_m), b.max(s.visibility_m))
    });
    let d_lo = v_min / 20.0;
    let d_hi = scene_depth_m
        .filter(|d| d.is_finite())
        .map_or(v_max / 2.0, |d| d.max(v_max / 2.0));
    let count = ((d_hi / d_lo).log10() * FITTED_DEPTHS_PER_DECADE).ceil() as usize + 1;
    let depths: Vec<f64> = (0..count)
        .map(|j| d_lo * (d_hi / d_lo).powf(j as f64 / (count - 1) as f64))
        .collect();
    let energy = |d: f64, v: f64| (-2.0 * KOSCHMIEDER * d / v).exp();
    let a = DMatrix::from_fn(used.len(), count, |i, j| {
        energy(depths[j], used[i].visibility_m) / used[i].scene_contrast.powi(2)
    });
    // The smoothing's strength, chosen by leave-one-out prediction of ln m_s.
    let column_scale = a.column_iter().map(|c| c.norm()).sum::<f64>() / count as f64;
    let (smoothing, loo_rms) = FITTED_SMOOTHING
        .iter()
        .map(|&mu| (mu, leave_one_out_rms(&a, mu * column_scale)))
        .min_by(|x, y| x.1.total_cmp(&y.1))
        .unwrap_or((0.0, f64::INFINITY));
    let masses = smoothed_nnls(&a, smoothing * column_scale, None);
    let total: f64 = masses.iter().sum();
    if !(total > 0.0 && total.is_finite() && loo_rms.is_finite()) {
        return Err(CalibrationError::TooFewImages {
            used: 0,
            left_out: samples.len(),
            needed: FITTED_MIN_IMAGES,
        });
    }
    let (depths_m, weights): (Vec<f64>, Vec<f64>) = depths
        .iter()
        .zip(masses.iter())
        .filter(|(_, &m)| m > 0.0)
        .map(|(&d, &m)| (d, m / total))
        .unzip();
    let depth = DepthModel::Fitted { depths_m, weights };
    let sse: f64 = used
        .iter()
        .map(|s| {
            let model = total.sqrt() * rms_attenuation(&depth, s.visibility_m);
            (s.scene_contrast.ln() - model.ln()).powi(2)
        })
        .sum();
    let n = used.len() as f64;
    // ρ is the scatter of an image the fit has not seen: the leave-one-out RMS.
    let rho = loo_rms;
    Ok(Calibration {
        model: VisibilityModel {
            depth,
            contrast_scale: total.sqrt(),
            relative_sigma: rho,
        },
        images_used: used.len(),
        images_left_out: left_out,
        log_contrast_scale_std: rho / n.sqrt(),
        eta_std_error_per_m: None,
        rms_log_residual: (sse / n).sqrt(),
    })
}

/// The smoothing strengths μ tried (times the mean column norm of the fit's matrix): none,
/// then a log grid. A dozen images cannot determine a dozen masses a decade apart (the
/// inverse Laplace transform is ill-posed): unsmoothed, the bundled series' 11 fitted images
/// were fitted to 1.3 % and their extrapolation beyond 1 km was off by a factor 2.
pub const FITTED_SMOOTHING: [f64; 8] = [0.0, 1e-4, 1e-3, 3e-3, 1e-2, 3e-2, 0.1, 1.0];

/// Non-negative masses minimising ‖A a − 1‖² + λ² ‖D a‖², D the first difference along the
/// depth grid (neighbouring masses alike: the contrast per step of ln d changes slowly, and
/// beyond the depths the images see it carries on as it was), over the rows of `a` except
/// `skip`.
fn smoothed_nnls(
    a: &nalgebra::DMatrix<f64>,
    lambda: f64,
    skip: Option<usize>,
) -> nalgebra::DVector<f64> {
    use nalgebra::{DMatrix, DVector};
    let (n, k) = (a.nrows(), a.ncols());
    let rows: Vec<usize> = (0..n).filter(|&i| Some(i) != skip).collect();
    let smooth = if lambda > 0.0 { k.saturating_sub(1) } else { 0 };
    let mut m = DMatrix::zeros(rows.len() + smooth, k);
    let mut b = DVector::zeros(rows.len() + smooth);
    for (r, &i) in rows.iter().enumerate() {
        m.row_mut(r).copy_from(&a.row(i));
        b[r] = 1.0;
    }
    for j in 0..smooth {
        let r = rows.len() + j;
        m[(r, j)] = lambda;
        m[(r, j + 1)] = -lambda;
    }
    crate::nnls::nnls(&m, &b).0
}

/// The RMS log error of predicting each image's m_s from a fit without it, at smoothing λ.
fn leave_one_out_rms(a: &nalgebra::DMatrix<f64>, lambda: f64) -> f64 {
    let n = a.nrows();
    let sse: f64 = (0..n)
        .map(|i| {
            let masses = smoothed_nnls(a, lambda, Some(i));
            // Row i is the model's energy over the measured one.
            let ratio = (a.row(i) * &masses)[0];
            if ratio > 0.0 {
                (0.5 * ratio.ln()).powi(2)
            } else {
                f64::INFINITY
            }
        })
        .sum();
    (sse / n as f64).sqrt()
}

/// Fog-free calibration: Δρ̄ from the scene contrasts of clear-sky images, at a clear-sky
/// visibility of `clear_visibility_m`.
pub fn calibrate_fog_free(
    depth: DepthModel,
    clear_contrasts: &[f64],
    clear_visibility_m: f64,
) -> Result<Calibration, CalibrationError> {
    let mut c: Vec<f64> = clear_contrasts
        .iter()
        .copied()
        .filter(|m| m.is_finite() && *m > 0.0)
        .collect();
    let left_out = clear_contrasts.len() - c.len();
    if c.len() < 3 {
        return Err(CalibrationError::TooFewImages {
            used: c.len(),
            left_out,
            needed: 3,
        });
    }
    c.sort_by(f64::total_cmp);
    let median = c[c.len() / 2];
    let mut deviations: Vec<f64> = c.iter().map(|m| (m - median).abs()).collect();
    deviations.sort_by(f64::total_cmp);
    let rho = (1.4826 * deviations[deviations.len() / 2] / median).max(1e-3);
    let a = rms_attenuation(&depth, clear_visibility_m);
    let n = c.len() as f64;
    Ok(Calibration {
        model: VisibilityModel {
            depth,
            contrast_scale: median / a,
            relative_sigma: rho,
        },
        images_used: c.len(),
        images_left_out: left_out,
        // The median's standard error for a normal sample: 1.2533 σ / √n.
        log_contrast_scale_std: 1.2533 * rho / n.sqrt(),
        eta_std_error_per_m: None,
        rms_log_residual: rho,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    fn truth() -> VisibilityModel {
        VisibilityModel {
            depth: DepthModel::Exponential {
                eta_per_m: 1.0 / 350.0,
                truncation_m: 3000.0,
            },
            contrast_scale: 0.12,
            relative_sigma: 0.0,
        }
    }

    /// Images at log-uniform V from 50 m to 20 km with multiplicative noise `rel`.
    fn samples(n: usize, rel: f64, seed: u64) -> Vec<Labelled> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let noise = Normal::new(0.0f64, rel).unwrap();
        let model = truth();
        (0..n)
            .map(|i| {
                let v = 50.0 * (400.0f64).powf(i as f64 / (n - 1) as f64);
                Labelled {
                    visibility_m: v,
                    scene_contrast: model.contrast(v) * noise.sample(&mut rng).exp(),
                }
            })
            .collect()
    }

    #[test]
    fn labelled_fit_recovers_scale_and_eta_within_their_errors() {
        let data = samples(300, 0.05, 4);
        let start = DepthModel::Exponential {
            eta_per_m: 1.0 / 1000.0,
            truncation_m: 3000.0,
        };
        let cal = calibrate_labelled(start, &data, true, None).unwrap();
        let DepthModel::Exponential { eta_per_m, .. } = cal.model.depth else {
            panic!()
        };
        let eta_err = cal.eta_std_error_per_m.unwrap();
        assert!(
            ((eta_per_m - 1.0 / 350.0) / eta_err).abs() < 4.0,
            "η {eta_per_m} ± {eta_err}"
        );
        let z = (cal.model.contrast_scale.ln() - 0.12f64.ln()) / cal.log_contrast_scale_std;
        // η and Δρ̄ are correlated; 6σ of the marginal error of ln Δρ̄ is a loose bound.
        assert!(z.abs() < 6.0, "scale {} (z {z})", cal.model.contrast_scale);
        assert!((cal.model.relative_sigma - 0.05).abs() < 0.01);
    }

    #[test]
    fn the_truncation_is_found_when_asked_for() {
        // Truth: a nearly flat ψ cut at 1500 m (where the cut matters); start from a depth
        // map that says 600 m.
        let cut = VisibilityModel {
            depth: DepthModel::Exponential {
                eta_per_m: 1.0 / 2000.0,
                truncation_m: 1500.0,
            },
            contrast_scale: 0.1,
            relative_sigma: 0.0,
        };
        // The same noisy images, their contrast moved from the default truth to this one.
        let reference = truth();
        let data: Vec<Labelled> = samples(300, 0.01, 8)
            .into_iter()
            .map(|s| Labelled {
                scene_contrast: s.scene_contrast / reference.contrast(s.visibility_m)
                    * cut.contrast(s.visibility_m),
                ..s
            })
            .collect();
        let start = DepthModel::Exponential {
            eta_per_m: 1.0 / 1000.0,
            truncation_m: 600.0,
        };
        let fixed = calibrate_labelled(start.clone(), &data, true, None).unwrap();
        let free = calibrate_labelled_with(start, &data, true, true, None).unwrap();
        let DepthModel::Exponential { truncation_m, .. } = free.model.depth else {
            panic!()
        };
        // The log grid steps by 16^(1/40) = 7 %; refinement is in η only.
        assert!(
            (truncation_m / 1500.0 - 1.0).abs() < 0.08,
            "D {truncation_m}"
        );
        assert!(free.rms_log_residual < 0.5 * fixed.rms_log_residual);
    }

    #[test]
    fn fit_range_and_floor_images_are_left_out() {
        let mut data = samples(100, 0.02, 5);
        data.push(Labelled {
            visibility_m: 60.0,
            scene_contrast: 0.0,
        });
        let cal = calibrate_labelled(truth().depth, &data, false, Some(1000.0)).unwrap();
        assert!(cal.images_left_out > 50);
        assert!((cal.model.contrast_scale / 0.12 - 1.0).abs() < 0.02);
        let e = calibrate_labelled(truth().depth, &data[..2], false, None).unwrap_err();
        assert!(matches!(e, CalibrationError::TooFewImages { .. }));
        let u = DepthModel::Uniform { max_m: 10.0 };
        assert!(matches!(
            calibrate_labelled(u, &data, true, None),
            Err(CalibrationError::EtaNotFittable(_))
        ));
    }

    /// The fitted model recovers a scene whose contrast lies at two depths (no depth map
    /// given), to the images' own scatter, and inverts their visibilities.
    #[test]
    fn issue_14_the_fitted_distribution_recovers_a_two_depth_scene() {
        let truth = VisibilityModel {
            depth: DepthModel::Pixelwise {
                depths_m: vec![40.0, 400.0],
                weights: vec![0.5, 0.5],
            },
            contrast_scale: 0.05,
            relative_sigma: 0.0,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let noise = Normal::new(0.0f64, 0.03).unwrap();
        let data: Vec<Labelled> = (0..120)
            .map(|i| {
                let v = 30.0 * (1000.0f64 / 30.0).powf(i as f64 / 119.0);
                Labelled {
                    visibility_m: v,
                    scene_contrast: truth.contrast(v) * noise.sample(&mut rng).exp(),
                }
            })
            .collect();
        let cal = calibrate_labelled_distribution(&data, Some(1000.0), None).unwrap();
        assert!(
            (cal.model.relative_sigma - 0.03).abs() < 0.006,
            "ρ {}",
            cal.model.relative_sigma
        );
        for v in [40.0, 70.0, 100.0, 200.0, 300.0, 500.0, 800.0] {
            let c = cal.model.contrast(v) / truth.contrast(v) - 1.0;
            assert!(c.abs() < 0.02, "V {v}: contrast off by {c:+.4}");
            let e = cal.model.estimate(truth.contrast(v), 0.0);
            assert!((e.visibility_m / v - 1.0).abs() < 0.04, "V {v}: {e:?}");
        }
        // Too few images is an error, not a model.
        assert!(matches!(
            calibrate_labelled_distribution(&data[..5], None, None),
            Err(CalibrationError::TooFewImages { .. })
        ));
    }

    #[test]
    fn fog_free_calibration_needs_only_clear_images() {
        let model = truth();
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let noise = Normal::new(0.0f64, 0.04).unwrap();
        let clear: Vec<f64> = (0..50)
            .map(|_| model.contrast(30_000.0) * noise.sample(&mut rng).exp())
            .collect();
        let cal = calibrate_fog_free(model.depth.clone(), &clear, 30_000.0).unwrap();
        assert!((cal.model.contrast_scale / 0.12 - 1.0).abs() < 0.03);
        assert!((cal.model.relative_sigma - 0.04).abs() < 0.015);
        // Then a fogged image at 300 m inverts to about 300 m.
        let e = cal.model.estimate(model.contrast(300.0), 0.0);
        assert!((e.visibility_m / 300.0 - 1.0).abs() < 0.05, "{e:?}");
    }
}
