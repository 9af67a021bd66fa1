//! Rigid motion between two point sets that a minority of gross errors cannot move: the least
//! median of squares (Rousseeuw 1984) over minimal subsets of three pairs, then the inliers'
//! least-squares fit.
//!
//! Used for the georeferenced pose's start: the antennas in the camera frame against their
//! GPS positions. A least-squares fit of all pairs is pulled by a blunder in proportion to its
//! size (one antenna 500 m off turned the camera by 40°); the median of the residuals is not,
//! as long as fewer than half the pairs are wrong.
//!
//! ```
//! use nalgebra::{Rotation3, Vector3};
//! use sitecast_calib::consensus::rigid_consensus;
//!
//! let r = Rotation3::from_euler_angles(0.1, -0.2, 0.3);
//! let t = Vector3::new(5.0, -2.0, 1.0);
//! let src: Vec<Vector3<f64>> = (0..10)
//!     .map(|i| Vector3::new(i as f64, (i * i % 7) as f64, (i % 3) as f64))
//!     .collect();
//! let mut dst: Vec<Vector3<f64>> = src.iter().map(|p| r * p + t).collect();
//! dst[4].x += 500.0; // a blunder
//! let fit = rigid_consensus(&src, &dst, 0.01).unwrap();
//! assert!((fit.rotation.matrix() - r.matrix()).norm() < 1e-9);
//! assert_eq!(fit.inliers.iter().filter(|i| !**i).count(), 1);
//! assert!(!fit.inliers[4]);
//! ```

use nalgebra::{Rotation3, Vector3};

use crate::georef::rigid_fit;

/// Pairs whose residual exceeds this many robust standard deviations (per axis) are outliers.
pub const INLIER_SIGMAS: f64 = 4.0;

/// Minimal subsets tried at most; beyond, a fixed pseudo-random sample of them. With half the
/// pairs wrong a subset is clean with probability 1/8, so 5000 of them miss a clean one with
/// probability e^(−625).
const MAX_SUBSETS: usize = 5000;

/// Median of χ²₃: r² / σ² of a 3-D residual with σ per axis.
pub(crate) const CHI2_3_MEDIAN: f64 = 2.365_974;

/// A rigid motion `dst ≈ R src + t` with the pairs it explains.
#[derive(Debug, Clone, PartialEq)]
pub struct RigidConsensus {
    /// Rotation R.
    pub rotation: Rotation3<f64>,
    /// Translation t.
    pub translation: Vector3<f64>,
    /// Whether each pair is within [`INLIER_SIGMAS`] robust σ of the fit.
    pub inliers: Vec<bool>,
    /// The robust σ per axis of the residuals, metres: the larger of the least-median fit's
    /// scale and the `floor_sigma` given.
    pub sigma: f64,
}

/// The rigid motion taking `src` onto `dst` that the majority of the pairs agree on.
///
/// Every subset of three pairs (or [`MAX_SUBSETS`] of them, drawn with a fixed seed) gives a
/// candidate by [`rigid_fit`]; the candidate whose h-th smallest squared residual is least, h
/// = ⌊(n + 4)/2⌋, wins (the least median of squares: it tolerates up to (n − 3)/2 gross errors).
/// Its residuals give a robust σ per axis, √(r²₍ₕ₎ / 2.366) × (1 + 5/(n − 3)) (the median of
/// χ²₃ and Rousseeuw's small-sample factor), floored at `floor_sigma` (the known measurement
/// σ); the pairs within [`INLIER_SIGMAS`] σ of it are refitted by least squares, and the final
/// inliers are those within [`INLIER_SIGMAS`] σ of that fit.
///
/// `None` with fewer than 4 pairs (three always fit exactly: nothing to vote with), or when
/// every subset is degenerate (collinear points).
pub fn rigid_consensus(
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    floor_sigma: f64,
) -> Option<RigidConsensus> {
    let n = src.len();
    if n < 4 || dst.len() != n {
        return None;
    }
    let h = (n + 4) / 2;
    let squared_residuals = |r: &Rotation3<f64>, t: &Vector3<f64>| -> Vec<f64> {
        src.iter()
            .zip(dst)
            .map(|(s, d)| (r * s + t - d).norm_squared())
            .collect()
    };
    let order_statistic = |mut r2: Vec<f64>| {
        let (_, value, _) = r2.select_nth_unstable_by(h - 1, f64::total_cmp);
        *value
    };
    let mut best: Option<(f64, Rotation3<f64>, Vector3<f64>)> = None;
    for [a, b, c] in minimal_subsets(n) {
        let s = [src[a], src[b], src[c]];
        let d = [dst[a], dst[b], dst[c]];
        // Collinear subsets (or NaN from the SVD) determine no rotation.
        let Some((r, t, _)) = rigid_fit(&s, &d).filter(|(_, _, sv)| sv[1] > 1e-6 * sv[0]) else {
            continue;
        };
        let score = order_statistic(squared_residuals(&r, &t));
        if best.as_ref().is_none_or(|(b, _, _)| score < *b) {
            best = Some((score, r, t));
        }
    }
    let (score, r, t) = best?;
    let correction = 1.0 + 5.0 / (n - 3) as f64;
    let sigma = ((score / CHI2_3_MEDIAN).sqrt() * correction).max(floor_sigma);
    let within = |r2: &[f64]| -> Vec<bool> {
        r2.iter()
            .map(|&e| e.sqrt() <= INLIER_SIGMAS * sigma)
            .collect()
    };
    let first = within(&squared_residuals(&r, &t));
    let (s_in, d_in) = kept_pairs(src, dst, &first);
    let (rotation, translation) = rigid_fit(&s_in, &d_in)
        .filter(|(_, _, sv)| sv[1] > 1e-6 * sv[0])
        .map_or((r, t), |(r, t, _)| (r, t));
    let inliers = within(&squared_residuals(&rotation, &translation));
    Some(RigidConsensus {
        rotation,
        translation,
        inliers,
        sigma,
    })
}

/// The pairs of `a` and `b` whose `keep` is true.
pub(crate) fn kept_pairs(
    a: &[Vector3<f64>],
    b: &[Vector3<f64>],
    keep: &[bool],
) -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>) {
    a.iter()
        .zip(b)
        .zip(keep)
        .filter(|(_, &k)| k)
        .map(|((a, b), _)| (*a, *b))
        .unzip()
}

/// Every 3-subset of `0..n` in lexicographic order when there are at most [`MAX_SUBSETS`] of
/// them, else [`MAX_SUBSETS`] distinct-index triples from a fixed-seed generator (the same
/// triples on every run: the result is reproducible).
fn minimal_subsets(n: usize) -> Vec<[usize; 3]> {
    let total = n * (n - 1) * (n - 2) / 6;
    if total <= MAX_SUBSETS {
        let mut out = Vec::with_capacity(total);
        for a in 0..n {
            for b in a + 1..n {
                for c in b + 1..n {
                    out.push([a, b, c]);
                }
            }
        }
        return out;
    }
    // SplitMix64: a full-period generator whose outputs are well mixed from the first.
    let mut state: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut next = |bound: usize| {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) % bound as u64) as usize
    };
    let mut out = Vec::with_capacity(MAX_SUBSETS);
    while out.len() < MAX_SUBSETS {
        let (a, b, c) = (next(n), next(n), next(n));
        if a != b && b != c && a != c {
            out.push([a, b, c]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene(n: usize) -> (Rotation3<f64>, Vector3<f64>, Vec<Vector3<f64>>) {
        let r = Rotation3::from_euler_angles(0.3, 1.1, -2.0);
        let t = Vector3::new(12.0, -40.0, 3.0);
        let src = (0..n)
            .map(|i| {
                let f = i as f64;
                Vector3::new(
                    20.0 * (0.7 * f).sin(),
                    15.0 * (1.3 * f).cos(),
                    5.0 + 20.0 * (f / n as f64),
                )
            })
            .collect();
        (r, t, src)
    }

    #[test]
    fn just_under_half_the_pairs_wrong_cannot_move_the_fit() {
        for n in [4usize, 9, 35, 120] {
            let (r, t, src) = scene(n);
            let mut dst: Vec<Vector3<f64>> = src.iter().map(|p| r * p + t).collect();
            // A little noise on every pair, ±1 cm.
            for (i, d) in dst.iter_mut().enumerate() {
                d.x += 0.01 * ((i * 7 % 5) as f64 / 2.0 - 1.0);
            }
            let wrong = (n - 3) / 2;
            for (k, d) in dst.iter_mut().take(wrong).enumerate() {
                *d += Vector3::new(5.0 * (k + 1) as f64, -300.0, 40.0);
            }
            let fit = rigid_consensus(&src, &dst, 0.01).unwrap();
            let angle = (fit.rotation.inverse() * r).angle().to_degrees();
            assert!(angle < 0.05, "n {n}: rotation off by {angle}°");
            let named: Vec<usize> = (0..n).filter(|&i| !fit.inliers[i]).collect();
            assert_eq!(named, (0..wrong).collect::<Vec<_>>(), "n {n}");
        }
    }

    #[test]
    fn lambert_93_magnitudes_change_nothing() {
        // The same case with the destination at Lambert-93 coordinates (≈ 7e5, 6.8e6 m).
        let (r, t, src) = scene(35);
        let shift = Vector3::new(652_000.0, 6_862_000.0, 140.0);
        let mut dst: Vec<Vector3<f64>> = src.iter().map(|p| r * p + t + shift).collect();
        dst[9].y += 20.0;
        let fit = rigid_consensus(&src, &dst, 0.01).unwrap();
        assert!((fit.translation - t - shift).norm() < 1e-6);
        assert_eq!(fit.inliers.iter().filter(|i| !**i).count(), 1);
        assert!(!fit.inliers[9]);
    }

    #[test]
    fn the_scale_is_measured_and_floored() {
        let (r, t, src) = scene(40);
        let dst: Vec<Vector3<f64>> = src
            .iter()
            .enumerate()
            .map(|(i, p)| {
                // Deterministic ±0.1 m residuals on each axis.
                let e = |k: usize| 0.1 * (((i * 31 + k * 17) % 11) as f64 / 5.0 - 1.0);
                r * p + t + Vector3::new(e(0), e(1), e(2))
            })
            .collect();
        let measured = rigid_consensus(&src, &dst, 0.001).unwrap();
        assert!(
            measured.sigma > 0.03 && measured.sigma < 0.12,
            "{}",
            measured.sigma
        );
        assert!(measured.inliers.iter().all(|i| *i));
        let floored = rigid_consensus(&src, &dst, 1.0).unwrap();
        assert_eq!(floored.sigma, 1.0);
    }

    #[test]
    fn too_few_or_collinear_pairs_give_none() {
        let (r, t, src) = scene(3);
        let dst: Vec<Vector3<f64>> = src.iter().map(|p| r * p + t).collect();
        assert!(rigid_consensus(&src, &dst, 0.01).is_none());
        let line: Vec<Vector3<f64>> = (0..6).map(|i| Vector3::x() * i as f64).collect();
        assert!(rigid_consensus(&line, &line, 0.01).is_none());
    }

    #[test]
    fn sampled_subsets_are_distinct_triples_and_reproducible() {
        let a = minimal_subsets(200);
        assert_eq!(a.len(), MAX_SUBSETS);
        assert!(a
            .iter()
            .all(|s| s[0] != s[1] && s[1] != s[2] && s[0] != s[2] && s.iter().all(|&i| i < 200)));
        assert_eq!(a, minimal_subsets(200));
        assert_eq!(minimal_subsets(10).len(), 120);
    }
}
