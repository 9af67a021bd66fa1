//! Closed-form initialisation of a planar-target calibration (Zhang 2000, "A flexible new
//! technique for camera calibration", IEEE TPAMI 22(11)).
//!
//! 1. **Homography per view** (Zhang §3.1, Appendix A): the normalised DLT of Hartley &
//!    Zisserman, *Multiple View Geometry* 2nd ed., Algorithm 4.2: both point sets are
//!    translated to their centroid and scaled to a mean distance of √2 (§4.4.4, without which
//!    the DLT's 9×9 system is badly conditioned by pixel coordinates of ~10³), each
//!    correspondence gives two rows of A h = 0 (eq. 4.3), h is the right singular vector of
//!    the smallest singular value, and the normalisation is undone. [`robust_homography`]
//!    starts it from the least median of squares over sub-grids of the board and leaves out
//!    the corners with gross errors.
//! 2. **K from the image of the absolute conic** (Zhang §3.1, eqs. 3–9, Appendix B): with
//!    B = K⁻ᵀK⁻¹ each homography H = [h1 h2 h3] gives h1ᵀBh2 = 0 and h1ᵀBh1 = h2ᵀBh2, i.e.
//!    the rows v12ᵀ and (v11 − v22)ᵀ of V b = 0 (eq. 8–9), solved by SVD. Zero skew is
//!    enforced exactly by dropping B12 from the unknowns; a fixed principal point or a unit
//!    aspect ratio remove further unknowns the same way. The homographies are first expressed
//!    in image coordinates centred on the image and scaled by its size, so that the entries
//!    of b are commensurate and the conditioning test below is meaningful.
//! 3. **Extrinsics** (Zhang §3.1, eq. 10; orthonormalisation Appendix C): r1 = λK⁻¹h1,
//!    r2 = λK⁻¹h2, r3 = r1 × r2, t = λK⁻¹h3 with λ = 1/‖K⁻¹h1‖ and the sign that puts the board
//!    in front of the camera; R is replaced by the nearest rotation U Vᵀ of its SVD.
//! 4. **Radial distortion** (Zhang §3.3, eqs. 11–13): with the ideal (undistorted)
//!    projections (u, v), their normalised coordinates (x, y) and the observed corners (ŭ, v̆),
//!    ŭ − u = (u − u0)(k1 r² + k2 r⁴) and v̆ − v = (v − v0)(k1 r² + k2 r⁴), solved for k1, k2
//!    by linear least squares D k = d.
//!
//! The homographies come from distorted corners, so this initialisation is approximate;
//! [`crate::intrinsics`] refines everything jointly.

use nalgebra::{DMatrix, DVector, Matrix2, Matrix3, Point2, Point3, Rotation3, Vector2, Vector3};

use crate::error::CalibError;

/// Ratio of singular values below which a linear system is treated as rank deficient.
const RANK_TOLERANCE: f64 = 1e-9;
/// 1/Φ⁻¹(3/4): turns a median absolute deviation into a Gaussian standard deviation.
const MAD_TO_SIGMA: f64 = 1.4826;

/// A homography x_image ~ H (X, Y, 1) from the board plane (metres) to pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Homography {
    /// The 3×3 matrix, scaled to unit Frobenius norm.
    pub matrix: Matrix3<f64>,
    /// RMS transfer error of the corners through it, pixels (includes lens distortion,
    /// which a homography cannot model).
    pub rms_px: f64,
}

/// Hartley's normalising similarity: centroid to the origin, mean distance √2.
/// `None` if the points are all (numerically) the same or collinear.
fn normalising_transform(points: &[Point2<f64>]) -> Option<Matrix3<f64>> {
    let n = points.len() as f64;
    let c = points
        .iter()
        .fold(Point2::origin().coords, |a, p| a + p.coords)
        / n;
    let mut cov = Matrix2::zeros();
    let mut mean_dist = 0.0;
    for p in points {
        let d = p.coords - c;
        cov += d * d.transpose();
        mean_dist += d.norm();
    }
    mean_dist /= n;
    let eig = cov.symmetric_eigenvalues();
    let (lo, hi) = (eig.min(), eig.max());
    // Collinear points have a rank-1 scatter matrix.
    if !(hi > 0.0 && lo > RANK_TOLERANCE.sqrt() * hi) || mean_dist <= 0.0 {
        return None;
    }
    let s = std::f64::consts::SQRT_2 / mean_dist;
    Some(Matrix3::new(
        s,
        0.0,
        -s * c.x,
        0.0,
        s,
        -s * c.y,
        0.0,
        0.0,
        1.0,
    ))
}

fn apply(h: &Matrix3<f64>, p: &Point2<f64>) -> Point2<f64> {
    let q = h * Vector3::new(p.x, p.y, 1.0);
    Point2::new(q.x / q.z, q.y / q.z)
}

/// Right singular vector of the smallest singular value of `a` (rows ≥ columns) and the
/// ratio of the second smallest singular value to the largest, which is ~0 when the null
/// space has more than one dimension (the solution is not unique).
fn null_vector(a: &DMatrix<f64>) -> (DVector<f64>, f64) {
    if a.nrows() < a.ncols() {
        return (DVector::zeros(a.ncols()), 0.0);
    }
    let svd = a.clone().svd(false, true);
    let Some(v_t) = svd.v_t else {
        return (DVector::zeros(a.ncols()), 0.0);
    };
    let sv = &svd.singular_values;
    let mut order: Vec<usize> = (0..sv.len()).collect();
    order.sort_by(|&i, &j| sv[i].total_cmp(&sv[j]));
    let max = sv.max();
    let ratio = if max > 0.0 && sv.len() > 1 {
        sv[order[1]] / max
    } else {
        0.0
    };
    (v_t.row(order[0]).transpose(), ratio)
}

/// The homography from board points (z = 0, metres) to their pixels by the normalised DLT.
///
/// # Errors
/// [`CalibError::DegenerateView`] if fewer than 4 corners are given, the board or image
/// corners are collinear, or the DLT system has no unique solution.
pub fn homography(
    view: &str,
    board: &[Point3<f64>],
    image: &[Point2<f64>],
) -> Result<Homography, CalibError> {
    let degenerate = |reason: &str| CalibError::DegenerateView {
        view: view.to_string(),
        reason: reason.to_string(),
    };
    if board.len() < 4 || board.len() != image.len() {
        return Err(degenerate(
            "fewer than 4 corners: a homography needs at least 4",
        ));
    }
    let plane: Vec<Point2<f64>> = board.iter().map(|p| Point2::new(p.x, p.y)).collect();
    let t_board = normalising_transform(&plane)
        .ok_or_else(|| degenerate("the board corners are collinear"))?;
    // Repeated positions would otherwise be reported as collinear, which misleads.
    let mut positions: Vec<[f64; 2]> = image.iter().map(|p| [p.x, p.y]).collect();
    positions.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    let repeats = positions.windows(2).filter(|w| w[0] == w[1]).count();
    if repeats > 0 {
        return Err(degenerate(&format!(
            "{repeats} of its {} image corners repeat another corner's position (a detection \
             error); remove this view",
            image.len()
        )));
    }
    let t_image = normalising_transform(image).ok_or_else(|| {
        degenerate(
            "the image corners are collinear (board seen edge-on, or a detection error); \
             remove this view",
        )
    })?;
    let mut a = DMatrix::zeros(2 * plane.len(), 9);
    for (k, (p, q)) in plane.iter().zip(image).enumerate() {
        let p = apply(&t_board, p);
        let q = apply(&t_image, q);
        let row = [-p.x, -p.y, -1.0, 0.0, 0.0, 0.0, q.x * p.x, q.x * p.y, q.x];
        a.row_mut(2 * k).copy_from_slice(&row);
        let row = [0.0, 0.0, 0.0, -p.x, -p.y, -1.0, q.y * p.x, q.y * p.y, q.y];
        a.row_mut(2 * k + 1).copy_from_slice(&row);
    }
    let (h, conditioning) = null_vector(&a);
    if conditioning < RANK_TOLERANCE {
        return Err(degenerate(
            "the corners do not determine a homography (too few distinct positions)",
        ));
    }
    let h_norm = Matrix3::from_row_slice(h.as_slice());
    let inv = t_image
        .try_inverse()
        .ok_or_else(|| degenerate("singular normalisation"))?;
    let mut matrix = inv * h_norm * t_board;
    matrix /= matrix.norm();
    if !matrix.iter().all(|v| v.is_finite()) {
        return Err(degenerate("the homography is not finite"));
    }
    let sq: f64 = plane
        .iter()
        .zip(image)
        .map(|(p, q)| (apply(&matrix, p) - q).norm_squared())
        .sum();
    Ok(Homography {
        matrix,
        rms_px: (sq / plane.len() as f64).sqrt(),
    })
}

/// The homography of a view whose corners may include gross errors (a mis-detected corner),
/// and the corners left out of it, in increasing order. `board` is a grid of
/// `inner_corners = [cols, rows]` corners, row by row (as [`crate::views::Target`] lists them).
///
/// A plain DLT is pulled by every corner alike, and what a gross error does to it depends on
/// its size *relative to the board's image*: the same 20 px error that tilts the homography of
/// a 70 px board a little makes that of a 15 px board meaningless (its algebraic fit can then
/// be worse for many good corners than for the bad one), and the view's RMS says nothing about
/// which. So the fit starts from the least median of squares over the whole board and its
/// half-size sub-grids (every position; with up to three gross errors one of the four
/// disjoint quadrants is clean), the corners within `threshold_sigma` robust σ of it (σ̂ =
/// 1.4826·median of the error components, zero-centred, never below `floor_px`) are refitted,
/// and that is repeated until they no longer change; at most a quarter of the corners are left
/// out, the worst ones. The test is relative to the view's own residuals (noise and the
/// distortion a homography cannot model), so it does not depend on the image's pixel scale. A
/// corner left out here is only kept out of the initialisation; the adjustment judges it
/// again.
///
/// # Errors
/// As [`homography`] for the whole board.
pub fn robust_homography(
    view: &str,
    board: &[Point3<f64>],
    image: &[Point2<f64>],
    inner_corners: [usize; 2],
    threshold_sigma: f64,
    floor_px: f64,
) -> Result<(Homography, Vec<usize>), CalibError> {
    let fit = |used: &[usize]| {
        let b: Vec<Point3<f64>> = used.iter().map(|&i| board[i]).collect();
        let m: Vec<Point2<f64>> = used.iter().map(|&i| image[i]).collect();
        homography(view, &b, &m)
    };
    let errors = |hm: &Matrix3<f64>| -> Vec<Vector2<f64>> {
        board
            .iter()
            .zip(image)
            .map(|(p, q)| q - apply(hm, &Point2::new(p.x, p.y)))
            .collect()
    };
    let median_of = |mut v: Vec<f64>| {
        let mid = v.len() / 2;
        *v.select_nth_unstable_by(mid, f64::total_cmp).1
    };
    let all: Vec<usize> = (0..board.len()).collect();
    let mut hm = fit(&all)?;
    // Least median of squared transfer errors over the candidate subsets.
    let [cols, rows] = inner_corners;
    if cols * rows == board.len() {
        let half = |n: usize| n.div_ceil(2).max(2).min(n);
        let (lc, lr) = (half(cols), half(rows));
        let score =
            |m: &Matrix3<f64>| median_of(errors(m).iter().map(|e| e.norm_squared()).collect());
        let mut best = score(&hm.matrix);
        for r0 in 0..=rows - lr {
            for c0 in 0..=cols - lc {
                let subset: Vec<usize> = (r0..r0 + lr)
                    .flat_map(|r| (c0..c0 + lc).map(move |c| r * cols + c))
                    .collect();
                if let Ok(candidate) = fit(&subset) {
                    let s = score(&candidate.matrix);
                    if s < best {
                        best = s;
                        hm = candidate;
                    }
                }
            }
        }
    }
    // Refit to the corners that agree with it until they no longer change (the start may be
    // a sub-grid's fit: it is refitted at least once).
    let max_left_out = board.len() / 4;
    let mut used: Option<Vec<usize>> = None;
    for _ in 0..board.len() {
        let e = errors(&hm.matrix);
        let sigma =
            MAD_TO_SIGMA * median_of(e.iter().flat_map(|e| [e.x.abs(), e.y.abs()]).collect());
        let limit = (threshold_sigma * sigma).max(floor_px);
        let mut order = all.clone();
        order.sort_by(|&a, &b| e[b].norm_squared().total_cmp(&e[a].norm_squared()));
        let left_out: Vec<usize> = order
            .into_iter()
            .take(max_left_out)
            .take_while(|&i| e[i].norm() > limit)
            .collect();
        let next: Vec<usize> = all
            .iter()
            .copied()
            .filter(|i| !left_out.contains(i))
            .collect();
        if used.as_ref() == Some(&next) {
            break;
        }
        // A subset the DLT cannot use (too few or collinear corners) ends the refinement.
        let Ok(refit) = fit(&next) else { break };
        used = Some(next);
        hm = refit;
    }
    let used = match used {
        Some(used) => used,
        // Not even one refit: the whole board's plain fit.
        None => {
            hm = fit(&all)?;
            all.clone()
        }
    };
    let left_out: Vec<usize> = all.into_iter().filter(|i| !used.contains(i)).collect();
    Ok((hm, left_out))
}

/// What the closed-form K may assume.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct KConstraints {
    /// A known principal point `[cx, cy]` in pixels.
    pub principal_point: Option<[f64; 2]>,
    /// fx = fy.
    pub unit_aspect: bool,
}

/// The camera matrix (zero skew) from at least two homographies (Zhang §3.1, Appendix B).
///
/// # Errors
/// [`CalibError::ParallelBoards`] if V b = 0 has no unique solution or B = K⁻ᵀK⁻¹ is not
/// positive definite: the board orientations (all parallel, e.g. all fronto-parallel, or
/// repeated views) do not determine K.
pub fn camera_matrix(
    image_size: [u32; 2],
    homographies: &[Matrix3<f64>],
    constraints: &KConstraints,
) -> Result<Matrix3<f64>, CalibError> {
    let parallel = |detail: String| CalibError::ParallelBoards {
        views: homographies.len(),
        detail,
    };
    // Conditioning: image coordinates centred on the principal point (or the image centre)
    // and scaled by the image size, so focal lengths are ~1 and B's entries commensurate.
    let [w, h] = [f64::from(image_size[0]), f64::from(image_size[1])];
    let s = 0.5 * (w + h);
    let [c0x, c0y] = constraints
        .principal_point
        .unwrap_or([0.5 * (w - 1.0), 0.5 * (h - 1.0)]);
    let n = Matrix3::new(
        1.0 / s,
        0.0,
        -c0x / s,
        0.0,
        1.0 / s,
        -c0y / s,
        0.0,
        0.0,
        1.0,
    );
    // Unknowns of b = [B11, B12, B22, B13, B23, B33] kept, as (column of v, weight) lists:
    // a unit aspect merges B11 and B22, a known principal point (at the conditioned origin)
    // zeroes B13 and B23, zero skew always zeroes B12.
    let unknowns: Vec<Vec<usize>> = match (constraints.unit_aspect, constraints.principal_point) {
        (false, None) => vec![vec![0], vec![2], vec![3], vec![4], vec![5]],
        (true, None) => vec![vec![0, 2], vec![3], vec![4], vec![5]],
        (false, Some(_)) => vec![vec![0], vec![2], vec![5]],
        (true, Some(_)) => vec![vec![0, 2], vec![5]],
    };
    let v_row = |hm: &Matrix3<f64>, i: usize, j: usize| {
        let (a, b) = (hm.column(i), hm.column(j));
        [
            a[0] * b[0],
            a[0] * b[1] + a[1] * b[0],
            a[1] * b[1],
            a[2] * b[0] + a[0] * b[2],
            a[2] * b[1] + a[1] * b[2],
            a[2] * b[2],
        ]
    };
    let mut v = DMatrix::zeros(2 * homographies.len(), unknowns.len());
    for (k, hm) in homographies.iter().enumerate() {
        let hc = n * hm;
        let hc = hc / hc.norm();
        let v12 = v_row(&hc, 0, 1);
        let v11 = v_row(&hc, 0, 0);
        let v22 = v_row(&hc, 1, 1);
        for (c, cols) in unknowns.iter().enumerate() {
            v[(2 * k, c)] = cols.iter().map(|&i| v12[i]).sum();
            v[(2 * k + 1, c)] = cols.iter().map(|&i| v11[i] - v22[i]).sum();
        }
    }
    if v.nrows() < v.ncols() {
        return Err(parallel(
            "; too few views for the closed-form solution".into(),
        ));
    }
    let (b, conditioning) = null_vector(&v);
    if conditioning < RANK_TOLERANCE {
        return Err(parallel(format!(
            "; the image of the absolute conic is undetermined, singular-value ratio \
             {conditioning:.1e}"
        )));
    }
    let mut full = [0.0; 6];
    for (c, cols) in unknowns.iter().enumerate() {
        for &i in cols {
            full[i] = b[c];
        }
    }
    // b is known up to sign; B is positive definite for the right one.
    if full[0] < 0.0 {
        full.iter_mut().for_each(|x| *x = -*x);
    }
    let [b11, b12, b22, b13, b23, b33] = full;
    // Zhang Appendix B (with B12 = 0 here, so γ = 0).
    let den = b11 * b22 - b12 * b12;
    let not_pd = || parallel("; B = K⁻ᵀK⁻¹ is not positive definite".into());
    if !(b11 > 0.0 && den > 0.0) {
        return Err(not_pd());
    }
    let v0 = (b12 * b13 - b11 * b23) / den;
    let lambda = b33 - (b13 * b13 + v0 * (b12 * b13 - b11 * b23)) / b11;
    if lambda.is_nan() || lambda <= 0.0 {
        return Err(not_pd());
    }
    let alpha = (lambda / b11).sqrt();
    let beta = if constraints.unit_aspect {
        alpha
    } else {
        (lambda * b11 / den).sqrt()
    };
    let u0 = -b13 * alpha * alpha / lambda;
    // Undo the conditioning, K = N⁻¹ K_c, keeping a given principal point bit-exact.
    let (cx, cy) = match constraints.principal_point {
        Some([x, y]) => (x, y),
        None => (s * u0 + c0x, s * v0 + c0y),
    };
    let k = Matrix3::new(s * alpha, 0.0, cx, 0.0, s * beta, cy, 0.0, 0.0, 1.0);
    if !k.iter().all(|x| x.is_finite()) {
        return Err(not_pd());
    }
    Ok(k)
}

/// The board-to-camera pose (p_cam = R p + t) from a homography and K (Zhang eq. 10,
/// Appendix C), with the board in front of the camera.
pub fn extrinsics(k: &Matrix3<f64>, h: &Matrix3<f64>) -> Option<(Rotation3<f64>, Vector3<f64>)> {
    let k_inv = k.try_inverse()?;
    let a = k_inv * h;
    let (c1, c2, c3) = (a.column(0), a.column(1), a.column(2));
    let mut lambda = 1.0 / c1.norm();
    if !lambda.is_finite() {
        return None;
    }
    // The board origin must be in front of the camera (t_z > 0).
    if c3[2] * lambda < 0.0 {
        lambda = -lambda;
    }
    let r1 = c1 * lambda;
    let r2 = c2 * lambda;
    let r3 = r1.cross(&r2);
    let q = Matrix3::from_columns(&[r1, r2, r3]);
    let svd = q.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let mut r = u * v_t;
    if r.determinant() < 0.0 {
        // Cannot happen for r3 = r1 × r2 unless the matrix is degenerate; flip the weakest
        // axis rather than return a reflection.
        let mut u = u;
        let idx = svd.singular_values.imin();
        u.column_mut(idx).neg_mut();
        r = u * v_t;
    }
    let t = c3 * lambda;
    r.iter()
        .chain(t.iter())
        .all(|x| x.is_finite())
        .then(|| (Rotation3::from_matrix_unchecked(r), t))
}

/// Radial coefficients k1, k2 by linear least squares on the residuals of the ideal
/// projections (Zhang §3.3, eq. 13).
///
/// `ideal` holds, per corner, the camera-frame point; `observed` the detected pixels.
/// Returns `[0, 0]` when the system is singular (e.g. all corners at the image centre).
pub fn radial_distortion(
    k: &Matrix3<f64>,
    ideal: &[Vector3<f64>],
    observed: &[Point2<f64>],
) -> [f64; 2] {
    let (fx, fy, u0, v0) = (k[(0, 0)], k[(1, 1)], k[(0, 2)], k[(1, 2)]);
    let mut d = DMatrix::zeros(2 * ideal.len(), 2);
    let mut rhs = DVector::zeros(2 * ideal.len());
    for (i, (p, o)) in ideal.iter().zip(observed).enumerate() {
        if p.z <= 0.0 {
            continue;
        }
        let (x, y) = (p.x / p.z, p.y / p.z);
        let r2 = x * x + y * y;
        let (u, v) = (fx * x + u0, fy * y + v0);
        d[(2 * i, 0)] = (u - u0) * r2;
        d[(2 * i, 1)] = (u - u0) * r2 * r2;
        d[(2 * i + 1, 0)] = (v - v0) * r2;
        d[(2 * i + 1, 1)] = (v - v0) * r2 * r2;
        rhs[2 * i] = o.x - u;
        rhs[2 * i + 1] = o.y - v;
    }
    d.svd(true, true)
        .solve(&rhs, 1e-12)
        .ok()
        .filter(|s| s.iter().all(|x| x.is_finite()))
        .map_or([0.0, 0.0], |s| [s[0], s[1]])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn k_true() -> Matrix3<f64> {
        Matrix3::new(1660.0, 0.0, 965.0, 0.0, 1650.0, 541.0, 0.0, 0.0, 1.0)
    }

    fn board() -> Vec<Point3<f64>> {
        (0..6)
            .flat_map(|r| (0..8).map(move |c| Point3::new(c as f64 * 0.15, r as f64 * 0.15, 0.0)))
            .collect()
    }

    fn poses() -> Vec<(Rotation3<f64>, Vector3<f64>)> {
        [
            (0.5, 0.1, 0.0),
            (-0.4, 0.3, 0.2),
            (0.1, -0.6, -0.1),
            (0.3, 0.4, 0.5),
        ]
        .iter()
        .map(|&(a, b, c)| {
            (
                Rotation3::from_euler_angles(a, b, c),
                Vector3::new(-0.5, -0.4, 6.0),
            )
        })
        .collect()
    }

    fn pixels(k: &Matrix3<f64>, r: &Rotation3<f64>, t: &Vector3<f64>) -> Vec<Point2<f64>> {
        board()
            .iter()
            .map(|p| {
                let q = k * (r * p.coords + t);
                Point2::new(q.x / q.z, q.y / q.z)
            })
            .collect()
    }

    #[test]
    fn exact_homographies_give_back_k_and_the_poses() {
        let k = k_true();
        let mut hs = vec![];
        for (r, t) in poses() {
            let h = homography("v", &board(), &pixels(&k, &r, &t)).unwrap();
            assert!(h.rms_px < 1e-8, "{}", h.rms_px);
            let (r2, t2) = extrinsics(&k, &h.matrix).unwrap();
            assert!((r2.matrix() - r.matrix()).amax() < 1e-9);
            assert!((t2 - t).amax() < 1e-8);
            hs.push(h.matrix);
        }
        let est = camera_matrix([1920, 1080], &hs, &KConstraints::default()).unwrap();
        assert!((est - k).amax() < 1e-6, "{est}");
        let fixed_pp = KConstraints {
            principal_point: Some([965.0, 541.0]),
            unit_aspect: false,
        };
        let est = camera_matrix([1920, 1080], &hs, &fixed_pp).unwrap();
        assert!((est - k).amax() < 1e-6, "{est}");
    }

    #[test]
    fn parallel_boards_and_collinear_corners_are_refused() {
        let k = k_true();
        // Every board fronto-parallel, only rotated about the optical axis and moved.
        let hs: Vec<_> = (0..5)
            .map(|i| {
                let r = Rotation3::from_euler_angles(0.0, 0.0, 0.3 * i as f64);
                let t = Vector3::new(-0.3 + 0.1 * i as f64, -0.2, 5.0 + i as f64);
                homography("v", &board(), &pixels(&k, &r, &t))
                    .unwrap()
                    .matrix
            })
            .collect();
        let err = camera_matrix([1920, 1080], &hs, &KConstraints::default()).unwrap_err();
        assert!(matches!(err, CalibError::ParallelBoards { .. }), "{err}");

        let line: Vec<Point2<f64>> = (0..48)
            .map(|i| Point2::new(i as f64, 2.0 * i as f64))
            .collect();
        let err = homography("v7", &board(), &line).unwrap_err();
        assert!(
            err.to_string().contains("v7") && err.to_string().contains("collinear"),
            "{err}"
        );
    }

    /// Issue 15 (point 13): repeated corners were reported as collinear.
    #[test]
    fn issue15_repeated_corners_are_named_as_such() {
        let k = k_true();
        let (r, t) = poses()[0];
        let mut image = pixels(&k, &r, &t);
        image[5] = image[4];
        image[9] = image[4];
        let err = homography("v3", &board(), &image).unwrap_err().to_string();
        assert!(
            err.contains("v3") && err.contains("2 of its 48 image corners repeat"),
            "{err}"
        );
    }

    #[test]
    fn a_gross_corner_on_a_small_board_is_left_out_of_its_homography() {
        // A 320×180 camera and a board 20 m away: the board is ≈ 15 px wide, and one corner
        // is 28 px off, about twice the board (a plain DLT is then meaningless).
        let k = Matrix3::new(277.0, 0.0, 160.0, 0.0, 277.0, 89.0, 0.0, 0.0, 1.0);
        for (r, t) in poses() {
            let t = Vector3::new(t.x, t.y, 20.0);
            let exact = pixels(&k, &r, &t);
            let (clean, left_out) =
                robust_homography("v", &board(), &exact, [8, 6], 5.0, 0.01).unwrap();
            assert!(left_out.is_empty() && clean.rms_px < 1e-9, "{left_out:?}");
            for bad in [0, 27, 47] {
                let mut image = exact.clone();
                image[bad] += Vector2::new(-0.3, 27.9);
                let plain = homography("v", &board(), &image).unwrap();
                let (hm, left_out) =
                    robust_homography("v", &board(), &image, [8, 6], 5.0, 0.01).unwrap();
                let angle = extrinsics(&k, &plain.matrix)
                    .map_or(180.0, |(r2, _)| r2.angle_to(&r).to_degrees());
                // The plain DLT's board pose is not even roughly right.
                assert!(
                    angle > 30.0,
                    "plain DLT: RMS {} px, pose off by {angle}°",
                    plain.rms_px
                );
                assert_eq!(left_out, vec![bad]);
                assert!(hm.rms_px < 1e-9, "{}", hm.rms_px);
                let (r2, t2) = extrinsics(&k, &hm.matrix).unwrap();
                assert!((r2.matrix() - r.matrix()).amax() < 1e-8);
                assert!((t2 - t).amax() < 1e-6);
            }
        }
    }

    #[test]
    fn radial_distortion_is_recovered_from_ideal_projections() {
        let k = k_true();
        let (k1, k2) = (-0.12, 0.05);
        let mut ideal = vec![];
        let mut observed = vec![];
        for (r, t) in poses() {
            for p in board() {
                let c = r * p.coords + t;
                let (x, y) = (c.x / c.z, c.y / c.z);
                let r2 = x * x + y * y;
                let f = 1.0 + k1 * r2 + k2 * r2 * r2;
                ideal.push(c);
                observed.push(Point2::new(
                    k[(0, 0)] * x * f + k[(0, 2)],
                    k[(1, 1)] * y * f + k[(1, 2)],
                ));
            }
        }
        let [e1, e2] = radial_distortion(&k, &ideal, &observed);
        assert!(
            (e1 - k1).abs() < 1e-9 && (e2 - k2).abs() < 1e-9,
            "{e1} {e2}"
        );
    }
}
