//! Levenberg–Marquardt for problems with a few global parameters and many small blocks.
//!
//! Camera calibration has this structure: a dozen global parameters (intrinsics, distortion,
//! and for the georeferenced adjustment the camera pose) shared by every observation, and one
//! 6-parameter pose per target view, each seen only by that view's residuals. The normal
//! equations are then an arrow matrix
//!
//! ```text
//! [ H_gg   H_g1  H_g2 ... ] [δg ]   [b_g ]
//! [ H_1g   H_11   0   ... ] [δ1 ] = [b_1 ]
//! [ H_2g    0    H_22 ... ] [δ2 ]   [b_2 ]
//! ```
//!
//! solved by the Schur complement on the global block,
//! `S = H_gg − Σ H_gi H_ii⁻¹ H_ig`, `S δg = b_g − Σ H_gi H_ii⁻¹ b_i`,
//! `δi = H_ii⁻¹ (b_i − H_ig δg)`: the cost of an iteration is linear in the number of views,
//! where a dense solver (as in the `levenberg-marquardt` crate) is cubic in the total parameter
//! count — 219 parameters for 35 views, about 100× the work at every iteration. That is why the
//! calibration uses this solver instead of a general-purpose crate.
//!
//! Damping is Marquardt's (λ times the diagonal of H, floored so that parameters with no
//! curvature still move) with Nielsen's update of λ. The problem supplies *whitened* residuals
//! (each divided by its standard deviation), so the cost is half the χ² and the inverse of the
//! undamped normal matrix at the optimum is the parameters' covariance.

use nalgebra::{DMatrix, DVector};

/// Residuals of one group and their Jacobians.
pub struct Evaluation {
    /// Whitened residuals.
    pub residuals: DVector<f64>,
    /// ∂r/∂global (rows = residuals, columns = global parameters).
    pub jacobian_global: DMatrix<f64>,
    /// ∂r/∂block (columns = the block's parameters); empty (0 columns) for global-only groups.
    pub jacobian_block: DMatrix<f64>,
}

/// A least-squares problem with global parameters and independent blocks.
pub trait BlockProblem {
    /// Number of global parameters.
    fn global_dim(&self) -> usize;
    /// Number of blocks.
    fn block_count(&self) -> usize;
    /// Parameters per block.
    fn block_dim(&self) -> usize;
    /// Residuals of block `i`, which depend on the global parameters and on block `i` only.
    fn evaluate_block(&self, global: &DVector<f64>, i: usize, block: &DVector<f64>) -> Evaluation;
    /// Residuals that depend on the global parameters only (priors); `None` if there are none.
    fn evaluate_global(&self, _global: &DVector<f64>) -> Option<Evaluation> {
        None
    }
    /// Applies a step to the global parameters (on a manifold where they include rotations).
    fn update_global(&self, global: &DVector<f64>, delta: &DVector<f64>) -> DVector<f64> {
        global + delta
    }
    /// Applies a step to a block's parameters.
    fn update_block(&self, block: &DVector<f64>, delta: &DVector<f64>) -> DVector<f64> {
        block + delta
    }
}

/// When to stop.
#[derive(Debug, Clone, Copy)]
pub struct Settings {
    /// Maximum number of accepted or rejected steps.
    pub max_iterations: usize,
    /// Stop when the cost decreases by less than this fraction.
    pub cost_tolerance: f64,
    /// Stop when the step is smaller than this, relative to the parameter norm.
    pub step_tolerance: f64,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            max_iterations: 100,
            cost_tolerance: 1e-12,
            step_tolerance: 1e-12,
        }
    }
}

/// Why the solver stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Termination {
    /// The cost stopped decreasing.
    CostConverged,
    /// The step became negligible.
    StepConverged,
    /// The iteration limit was reached first.
    MaxIterations,
    /// The normal equations could not be solved even with heavy damping.
    Singular,
}

/// The optimum and what is known about it.
#[derive(Debug, Clone)]
pub struct Solution {
    /// Global parameters.
    pub global: DVector<f64>,
    /// Block parameters.
    pub blocks: Vec<DVector<f64>>,
    /// Half the sum of squared whitened residuals at the optimum.
    pub cost: f64,
    /// Number of residuals.
    pub residual_count: usize,
    /// Iterations used.
    pub iterations: usize,
    /// Why it stopped.
    pub termination: Termination,
    /// Covariance of the global parameters, `S⁻¹` of the undamped Schur complement (the
    /// marginal covariance, blocks integrated out), in the parameters' own units since the
    /// residuals are whitened; `None` if singular.
    pub global_covariance: Option<DMatrix<f64>>,
}

impl Solution {
    /// Number of parameters.
    pub fn parameter_count(&self) -> usize {
        self.global.len() + self.blocks.iter().map(|b| b.len()).sum::<usize>()
    }

    /// χ²/(m − n): the a-posteriori variance factor; 1 when the stated noise is right.
    pub fn variance_factor(&self) -> f64 {
        let dof = self.residual_count.saturating_sub(self.parameter_count());
        if dof == 0 {
            f64::NAN
        } else {
            2.0 * self.cost / dof as f64
        }
    }
}

/// The normal equations at one linearisation point.
struct Normal {
    cost: f64,
    residual_count: usize,
    h_gg: DMatrix<f64>,
    b_g: DVector<f64>,
    h_gi: Vec<DMatrix<f64>>,
    h_ii: Vec<DMatrix<f64>>,
    b_i: Vec<DVector<f64>>,
}

fn accumulate(
    problem: &dyn BlockProblem,
    global: &DVector<f64>,
    blocks: &[DVector<f64>],
) -> Normal {
    let g = problem.global_dim();
    let d = problem.block_dim();
    let mut normal = Normal {
        cost: 0.0,
        residual_count: 0,
        h_gg: DMatrix::zeros(g, g),
        b_g: DVector::zeros(g),
        h_gi: Vec::with_capacity(blocks.len()),
        h_ii: Vec::with_capacity(blocks.len()),
        b_i: Vec::with_capacity(blocks.len()),
    };
    for (i, block) in blocks.iter().enumerate() {
        let e = problem.evaluate_block(global, i, block);
        normal.cost += 0.5 * e.residuals.norm_squared();
        normal.residual_count += e.residuals.len();
        normal.h_gg += e.jacobian_global.tr_mul(&e.jacobian_global);
        normal.b_g -= e.jacobian_global.tr_mul(&e.residuals);
        if e.jacobian_block.ncols() == d {
            normal
                .h_gi
                .push(e.jacobian_global.tr_mul(&e.jacobian_block));
            normal.h_ii.push(e.jacobian_block.tr_mul(&e.jacobian_block));
            normal.b_i.push(-e.jacobian_block.tr_mul(&e.residuals));
        } else {
            normal.h_gi.push(DMatrix::zeros(g, d));
            normal.h_ii.push(DMatrix::zeros(d, d));
            normal.b_i.push(DVector::zeros(d));
        }
    }
    if let Some(e) = problem.evaluate_global(global) {
        normal.cost += 0.5 * e.residuals.norm_squared();
        normal.residual_count += e.residuals.len();
        normal.h_gg += e.jacobian_global.tr_mul(&e.jacobian_global);
        normal.b_g -= e.jacobian_global.tr_mul(&e.residuals);
    }
    normal
}

fn cost_at(problem: &dyn BlockProblem, global: &DVector<f64>, blocks: &[DVector<f64>]) -> f64 {
    let mut cost: f64 = blocks
        .iter()
        .enumerate()
        .map(|(i, b)| {
            0.5 * problem
                .evaluate_block(global, i, b)
                .residuals
                .norm_squared()
        })
        .sum();
    if let Some(e) = problem.evaluate_global(global) {
        cost += 0.5 * e.residuals.norm_squared();
    }
    cost
}

/// Adds Marquardt damping: λ·max(diag, floor) on the diagonal.
fn damped(h: &DMatrix<f64>, lambda: f64) -> DMatrix<f64> {
    let mut m = h.clone();
    for k in 0..m.nrows() {
        m[(k, k)] += lambda * h[(k, k)].max(1e-9);
    }
    m
}

/// A solved step: the global step, each block's step, and the reduced (Schur) matrix.
struct Step {
    global: DVector<f64>,
    blocks: Vec<DVector<f64>>,
    schur: DMatrix<f64>,
}

/// Solves the arrow system by the Schur complement; returns the steps, or `None` if a block or
/// the reduced system is not positive definite.
fn solve(normal: &Normal, lambda: f64) -> Option<Step> {
    let mut s = damped(&normal.h_gg, lambda);
    let mut rhs = normal.b_g.clone();
    let mut inverses = Vec::with_capacity(normal.h_ii.len());
    for ((h_ii, h_gi), b_i) in normal.h_ii.iter().zip(&normal.h_gi).zip(&normal.b_i) {
        let inv = damped(h_ii, lambda).cholesky()?.inverse();
        let w = h_gi * &inv; // H_gi H_ii⁻¹
        s -= &w * h_gi.transpose();
        rhs -= &w * b_i;
        inverses.push(inv);
    }
    let chol = s.clone().cholesky()?;
    let dg = chol.solve(&rhs);
    let steps = inverses
        .iter()
        .zip(&normal.h_gi)
        .zip(&normal.b_i)
        .map(|((inv, h_gi), b_i)| inv * (b_i - h_gi.tr_mul(&dg)))
        .collect();
    Some(Step {
        global: dg,
        blocks: steps,
        schur: s,
    })
}

/// Minimises the problem's cost from the given start.
pub fn minimise(
    problem: &dyn BlockProblem,
    mut global: DVector<f64>,
    mut blocks: Vec<DVector<f64>>,
    settings: &Settings,
) -> Solution {
    let mut normal = accumulate(problem, &global, &blocks);
    let mut lambda = 1e-3;
    let mut nu = 2.0;
    let mut termination = Termination::MaxIterations;
    let mut iterations = 0;
    while iterations < settings.max_iterations {
        iterations += 1;
        let Some(Step {
            global: dg,
            blocks: db,
            ..
        }) = solve(&normal, lambda)
        else {
            lambda *= nu;
            nu *= 2.0;
            if lambda > 1e16 {
                termination = Termination::Singular;
                break;
            }
            continue;
        };
        let new_global = problem.update_global(&global, &dg);
        let new_blocks: Vec<DVector<f64>> = blocks
            .iter()
            .zip(&db)
            .map(|(b, d)| problem.update_block(b, d))
            .collect();
        let new_cost = cost_at(problem, &new_global, &new_blocks);
        // Predicted decrease of the linear model: ½ δᵀ(λ D δ + b).
        let mut predicted = 0.5 * dg.dot(&(lambda * diag_times(&normal.h_gg, &dg) + &normal.b_g));
        for ((d, h), b) in db.iter().zip(&normal.h_ii).zip(&normal.b_i) {
            predicted += 0.5 * d.dot(&(lambda * diag_times(h, d) + b));
        }
        let actual = normal.cost - new_cost;
        if new_cost.is_finite() && actual > 0.0 && predicted > 0.0 {
            let rho = actual / predicted;
            lambda *= (1.0 / 3.0f64).max(1.0 - (2.0 * rho - 1.0).powi(3));
            nu = 2.0;
            let step_norm =
                (dg.norm_squared() + db.iter().map(|d| d.norm_squared()).sum::<f64>()).sqrt();
            let param_norm = (global.norm_squared()
                + blocks.iter().map(|b| b.norm_squared()).sum::<f64>())
            .sqrt();
            let old_cost = normal.cost;
            global = new_global;
            blocks = new_blocks;
            normal = accumulate(problem, &global, &blocks);
            if actual <= settings.cost_tolerance * old_cost.max(f64::MIN_POSITIVE) {
                termination = Termination::CostConverged;
                break;
            }
            if step_norm <= settings.step_tolerance * (param_norm + settings.step_tolerance) {
                termination = Termination::StepConverged;
                break;
            }
        } else {
            // The quadratic model was wrong here: damp more and retry.
            lambda *= nu;
            nu *= 2.0;
            if lambda > 1e16 {
                termination = Termination::CostConverged;
                break;
            }
        }
    }
    let global_covariance = solve(&normal, 0.0).and_then(|step| step.schur.try_inverse());
    Solution {
        global,
        blocks,
        cost: normal.cost,
        residual_count: normal.residual_count,
        iterations,
        termination,
        global_covariance,
    }
}

fn diag_times(h: &DMatrix<f64>, d: &DVector<f64>) -> DVector<f64> {
    DVector::from_iterator(d.len(), (0..d.len()).map(|k| h[(k, k)].max(1e-9) * d[k]))
}

/// Central-difference Jacobian of `f` at `x`, for testing analytic Jacobians.
pub fn numeric_jacobian(
    f: impl Fn(&DVector<f64>) -> DVector<f64>,
    x: &DVector<f64>,
) -> DMatrix<f64> {
    let f0 = f(x);
    let mut j = DMatrix::zeros(f0.len(), x.len());
    for k in 0..x.len() {
        let h = 1e-6 * x[k].abs().max(1e-3);
        let mut xp = x.clone();
        let mut xm = x.clone();
        xp[k] += h;
        xm[k] -= h;
        j.set_column(k, &((f(&xp) - f(&xm)) / (2.0 * h)));
    }
    j
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Circles sharing one unknown radius (global), each with its own centre (block): points
    /// on circle i are observed; residual = distance to centre − radius, whitened by σ.
    struct Circles {
        points: Vec<Vec<[f64; 2]>>,
        sigma: f64,
        radius_prior: Option<(f64, f64)>,
    }

    impl BlockProblem for Circles {
        fn global_dim(&self) -> usize {
            1
        }
        fn block_count(&self) -> usize {
            self.points.len()
        }
        fn block_dim(&self) -> usize {
            2
        }
        fn evaluate_block(
            &self,
            global: &DVector<f64>,
            i: usize,
            block: &DVector<f64>,
        ) -> Evaluation {
            let pts = &self.points[i];
            let mut r = DVector::zeros(pts.len());
            let mut jg = DMatrix::zeros(pts.len(), 1);
            let mut jb = DMatrix::zeros(pts.len(), 2);
            for (k, p) in pts.iter().enumerate() {
                let (dx, dy) = (p[0] - block[0], p[1] - block[1]);
                let d = dx.hypot(dy);
                r[k] = (d - global[0]) / self.sigma;
                jg[(k, 0)] = -1.0 / self.sigma;
                jb[(k, 0)] = -dx / d / self.sigma;
                jb[(k, 1)] = -dy / d / self.sigma;
            }
            Evaluation {
                residuals: r,
                jacobian_global: jg,
                jacobian_block: jb,
            }
        }
        fn evaluate_global(&self, global: &DVector<f64>) -> Option<Evaluation> {
            self.radius_prior.map(|(mean, sd)| Evaluation {
                residuals: DVector::from_element(1, (global[0] - mean) / sd),
                jacobian_global: DMatrix::from_element(1, 1, 1.0 / sd),
                jacobian_block: DMatrix::zeros(1, 0),
            })
        }
    }

    fn circles(noise: &[f64]) -> Circles {
        let centres = [[0.0, 0.0], [10.0, 3.0], [-4.0, 7.0], [5.0, -6.0]];
        let mut k = 0;
        let points = centres
            .iter()
            .map(|c| {
                (0..12)
                    .map(|j| {
                        let a = j as f64 * std::f64::consts::TAU / 12.0;
                        let r = 2.5 + noise[k % noise.len()];
                        k += 1;
                        [c[0] + r * a.cos(), c[1] + r * a.sin()]
                    })
                    .collect()
            })
            .collect();
        Circles {
            points,
            sigma: 0.01,
            radius_prior: None,
        }
    }

    #[test]
    fn exact_data_recovers_the_shared_radius_and_centres() {
        let problem = circles(&[0.0]);
        let start_blocks = vec![
            DVector::from_vec(vec![0.3, -0.2]),
            DVector::from_vec(vec![9.5, 3.4]),
            DVector::from_vec(vec![-3.6, 6.5]),
            DVector::from_vec(vec![5.4, -5.5]),
        ];
        let s = minimise(
            &problem,
            DVector::from_element(1, 1.0),
            start_blocks,
            &Settings::default(),
        );
        assert!((s.global[0] - 2.5).abs() < 1e-10, "{}", s.global[0]);
        assert!((s.blocks[1][0] - 10.0).abs() < 1e-10 && (s.blocks[1][1] - 3.0).abs() < 1e-10);
        assert!(s.cost < 1e-16);
        assert_ne!(s.termination, Termination::Singular);
    }

    #[test]
    fn covariance_matches_the_dense_inverse_and_priors_pull() {
        let problem = circles(&[0.004, -0.007, 0.002, 0.009, -0.003, -0.006, 0.001]);
        let blocks: Vec<_> = [[0.0, 0.0], [10.0, 3.0], [-4.0, 7.0], [5.0, -6.0]]
            .iter()
            .map(|c| DVector::from_vec(c.to_vec()))
            .collect();
        let s = minimise(
            &problem,
            DVector::from_element(1, 2.0),
            blocks,
            &Settings::default(),
        );
        // Dense check: stack the full Jacobian and invert JᵀJ.
        let n = 1 + 2 * 4;
        let mut rows: Vec<DVector<f64>> = vec![];
        for i in 0..4 {
            let e = problem.evaluate_block(&s.global, i, &s.blocks[i]);
            for k in 0..e.residuals.len() {
                let mut row = DVector::zeros(n);
                row[0] = e.jacobian_global[(k, 0)];
                row[1 + 2 * i] = e.jacobian_block[(k, 0)];
                row[2 + 2 * i] = e.jacobian_block[(k, 1)];
                rows.push(row);
            }
        }
        let j = DMatrix::from_fn(rows.len(), n, |r, c| rows[r][c]);
        let dense = (j.transpose() * &j).try_inverse().unwrap();
        let schur = s.global_covariance.unwrap();
        assert!((schur[(0, 0)] - dense[(0, 0)]).abs() < 1e-12 * dense[(0, 0)].abs().max(1.0));
        // With evenly spaced points the radius decouples from the centres, so its standard
        // deviation from 48 points of σ = 0.01 is exactly σ/√48.
        let expected = problem.sigma / 48f64.sqrt();
        assert!((schur[(0, 0)].sqrt() - expected).abs() < 1e-3 * expected);

        let mut with_prior = problem;
        with_prior.radius_prior = Some((3.0, 1e-4));
        let p = minimise(
            &with_prior,
            s.global.clone(),
            s.blocks.clone(),
            &Settings::default(),
        );
        // Radius and centres decouple, so the posterior is the precision-weighted mean of the
        // prior and the data's own estimate.
        let (w_prior, w_data) = (1e8, 1.0 / schur[(0, 0)]);
        let expected = (w_prior * 3.0 + w_data * s.global[0]) / (w_prior + w_data);
        assert!(
            (p.global[0] - expected).abs() < 1e-9,
            "{} vs {expected}",
            p.global[0]
        );
    }

    #[test]
    fn numeric_jacobian_matches_an_analytic_one() {
        let f = |x: &DVector<f64>| DVector::from_vec(vec![x[0] * x[1], x[1].sin()]);
        let j = numeric_jacobian(f, &DVector::from_vec(vec![2.0, 0.5]));
        assert!((j[(0, 0)] - 0.5).abs() < 1e-8 && (j[(0, 1)] - 2.0).abs() < 1e-8);
        assert!((j[(1, 1)] - 0.5f64.cos()).abs() < 1e-8 && j[(1, 0)].abs() < 1e-12);
    }
}
