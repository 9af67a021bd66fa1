//! Non-negative least squares: min ‖A x − b‖₂ subject to x ≥ 0, by the active-set method of
//! Lawson and Hanson (*Solving Least Squares Problems*, 1974, ch. 23).
//!
//! Written here rather than taken from a crate: the `nnls` crate needs ndarray (not otherwise
//! in the workspace) for a few dozen lines on top of nalgebra's QR, and the calibration's
//! problems are small (a hundred images, a dozen depths).

use nalgebra::{DMatrix, DVector};

/// The x ≥ 0 minimising ‖A x − b‖₂, and the residual norm. Columns are scaled to unit norm
/// first (x ≥ 0 is unchanged by it), so that a column of small values — a distant depth that
/// only clear images see — is judged by the same tolerance as the others; the optimality
/// conditions (the gradient Aᵀ(b − A x) ≤ 0 where x = 0, 0 where x > 0, on the scaled
/// columns) then hold to `1e-10 · max |Aᵀ b|`.
pub fn nnls(a: &DMatrix<f64>, b: &DVector<f64>) -> (DVector<f64>, f64) {
    let norms: Vec<f64> = a.column_iter().map(|c| c.norm()).collect();
    let scaled = DMatrix::from_fn(a.nrows(), a.ncols(), |r, c| {
        if norms[c] > 0.0 {
            a[(r, c)] / norms[c]
        } else {
            0.0
        }
    });
    let mut x = nnls_unit_columns(&scaled, b);
    for (v, &n) in x.iter_mut().zip(&norms) {
        *v = if n > 0.0 { *v / n } else { 0.0 };
    }
    let residual = (b - a * &x).norm();
    (x, residual)
}

/// Lawson and Hanson's active-set iteration.
fn nnls_unit_columns(a: &DMatrix<f64>, b: &DVector<f64>) -> DVector<f64> {
    let n = a.ncols();
    let mut x = DVector::<f64>::zeros(n);
    let mut passive = vec![false; n];
    let scale = (a.transpose() * b).amax().max(f64::MIN_POSITIVE);
    let tol = 1e-10 * scale;
    for _ in 0..3 * n.max(1) {
        let w = a.transpose() * (b - a * &x);
        let Some(j) = (0..n)
            .filter(|&j| !passive[j] && w[j] > tol)
            .max_by(|&i, &j| w[i].total_cmp(&w[j]))
        else {
            break;
        };
        passive[j] = true;
        for _ in 0..3 * n.max(1) {
            let z = passive_solution(a, b, &passive);
            if (0..n).all(|i| !passive[i] || z[i] > 0.0) {
                x = z;
                break;
            }
            // Step from x towards z as far as x stays feasible; the variables that reach 0
            // leave the passive set.
            let alpha = (0..n)
                .filter(|&i| passive[i] && z[i] <= 0.0)
                .map(|i| x[i] / (x[i] - z[i]))
                .fold(1.0f64, f64::min);
            x += alpha * (&z - &x);
            let zero = 1e-12 * x.amax();
            for i in 0..n {
                if passive[i] && x[i] <= zero {
                    passive[i] = false;
                    x[i] = 0.0;
                }
            }
        }
    }
    x
}

/// The unconstrained least-squares solution on the `passive` columns, 0 elsewhere.
fn passive_solution(a: &DMatrix<f64>, b: &DVector<f64>, passive: &[bool]) -> DVector<f64> {
    let columns: Vec<usize> = (0..a.ncols()).filter(|&j| passive[j]).collect();
    let mut z = DVector::zeros(a.ncols());
    if columns.is_empty() {
        return z;
    }
    let sub = DMatrix::from_fn(a.nrows(), columns.len(), |r, c| a[(r, columns[c])]);
    // SVD: columns of nearly equal attenuation are close to collinear.
    let solved = sub
        .svd(true, true)
        .solve(b, 1e-13)
        .unwrap_or_else(|_| DVector::zeros(columns.len()));
    for (c, &j) in columns.iter().enumerate() {
        z[j] = solved[c];
    }
    z
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The best of every active set, solved unconstrained and kept when feasible: the exact
    /// optimum of a small problem.
    fn brute_force(a: &DMatrix<f64>, b: &DVector<f64>) -> f64 {
        let n = a.ncols();
        (0u32..1 << n)
            .filter_map(|set| {
                let passive: Vec<bool> = (0..n).map(|j| set & (1 << j) != 0).collect();
                let z = passive_solution(a, b, &passive);
                (z.iter().all(|&v| v >= -1e-12)).then(|| (b - a * z).norm())
            })
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn matches_the_exhaustive_optimum_and_its_kkt_conditions() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for case in 0..200 {
            let (m, n) = (rng.random_range(3..12), rng.random_range(1..7));
            let a = DMatrix::from_fn(m, n, |_, _| rng.random_range(-1.0..1.0));
            let b = DVector::from_fn(m, |_, _| rng.random_range(-1.0..1.0));
            let (x, r) = nnls(&a, &b);
            assert!(x.iter().all(|&v| v >= 0.0), "case {case}: {x}");
            let best = brute_force(&a, &b);
            assert!(r <= best + 1e-9, "case {case}: {r} vs {best}");
            let norms: Vec<f64> = a.column_iter().map(|c| c.norm()).collect();
            let w = a.transpose() * (&b - &a * &x);
            for j in 0..n {
                let w = w.clone() / norms[j];
                if x[j] > 0.0 {
                    assert!(w[j].abs() < 1e-8, "case {case}: gradient {w}");
                } else {
                    assert!(w[j] < 1e-8, "case {case}: gradient {w}");
                }
                let _ = &w;
            }
        }
    }

    #[test]
    fn an_exact_non_negative_solution_is_recovered() {
        // Attenuation-like columns e^(−d_j t_i), as the calibration builds them.
        let (t, d) = (
            (1..=40).map(|i| i as f64 / 40.0).collect::<Vec<_>>(),
            [0.1, 1.0, 3.0, 10.0],
        );
        let a = DMatrix::from_fn(t.len(), d.len(), |i, j| (-d[j] * t[i]).exp());
        let truth = DVector::from_vec(vec![0.5, 0.0, 2.0, 0.25]);
        let (x, r) = nnls(&a, &(&a * &truth));
        assert!(r < 1e-10);
        assert!((x - truth).amax() < 1e-8);
    }
}
