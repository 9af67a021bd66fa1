//! The parametrised camera shared by every calibration in this crate: a 9-vector of
//! intrinsics, a 6-vector rigid pose on SO(3) × ℝ³, and the projection of a point with its
//! analytic Jacobians with respect to all three.
//!
//! Intrinsics are `[fx, fy, cx, cy, k1, k2, p1, p2, k3]` (pixels for the first four, unitless
//! distortion in OpenCV's order; skew is fixed at 0). The projection is exactly
//! [`CameraModel::project`] (docs/conventions.md): for `p_cam = R p + t`,
//! x = X/Z, y = Y/Z, r² = x² + y², radial = 1 + k1 r² + k2 r⁴ + k3 r⁶,
//! x' = x·radial + 2 p1 x y + p2 (r² + 2x²), y' = y·radial + p1 (r² + 2y²) + 2 p2 x y,
//! u = fx x' + cx, v = fy y' + cy.
//!
//! Poses are `[ω, t]` with ω the rotation vector (axis × angle, radians) of R and t in metres.
//! Steps are applied by *left perturbation*, R ← exp([δω]×)·R, t ← t + δt, so the Jacobian with
//! respect to δω at δ = 0 is the simple ∂p_cam/∂δω = −[R p]× (rotating the camera-frame point),
//! well conditioned for every R, unlike derivatives through the rotation-vector chart itself.

use nalgebra::{Matrix2x3, Matrix3, Point2, Point3, Rotation3, SMatrix, Vector2, Vector3};
use sitecast_camera::{CameraError, CameraModel, Distortion};

/// Intrinsic parameter vector layout: `[fx, fy, cx, cy, k1, k2, p1, p2, k3]` (skew is fixed
/// at 0).
pub const INTRINSIC_DIM: usize = 9;

/// Names of the intrinsic parameters, in vector order (for reports and error messages).
pub const INTRINSIC_NAMES: [&str; INTRINSIC_DIM] =
    ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"];

/// The intrinsic vector of a model; its skew is dropped (this crate calibrates with skew 0).
pub fn intrinsic_vector(model: &CameraModel) -> [f64; INTRINSIC_DIM] {
    let d = model.distortion();
    [
        model.fx(),
        model.fy(),
        model.cx(),
        model.cy(),
        d.k1,
        d.k2,
        d.p1,
        d.p2,
        d.k3,
    ]
}

/// A camera model (skew 0) from an intrinsic vector.
///
/// # Errors
/// As [`CameraModel::new`]: non-positive focal lengths, non-finite values, a zero image size.
pub fn model_from_intrinsics(
    image_size: [u32; 2],
    k: &[f64; INTRINSIC_DIM],
) -> Result<CameraModel, CameraError> {
    CameraModel::new(
        image_size,
        k[0],
        k[1],
        k[2],
        k[3],
        0.0,
        Distortion::from_array([k[4], k[5], k[6], k[7], k[8]]),
    )
}

/// A rigid pose `p_cam = R p + t` as 6 parameters `[ω (rotation vector, rad), t (m)]`.
pub fn pose_vector(rotation: &Rotation3<f64>, translation: &Vector3<f64>) -> [f64; 6] {
    let w = rotation.scaled_axis();
    [w.x, w.y, w.z, translation.x, translation.y, translation.z]
}

/// The rotation and translation of a 6-parameter pose (the first 6 entries of `v` are used).
///
/// # Panics
/// If `v` has fewer than 6 entries (a programming error, never user data).
pub fn pose_from_vector(v: &[f64]) -> (Rotation3<f64>, Vector3<f64>) {
    (
        Rotation3::new(Vector3::new(v[0], v[1], v[2])),
        Vector3::new(v[3], v[4], v[5]),
    )
}

/// Applies a step `[δω, δt]` by left perturbation: R ← exp([δω]×)·R, t ← t + δt.
///
/// # Panics
/// If `v` or `delta` has fewer than 6 entries (a programming error).
pub fn update_pose_vector(v: &[f64], delta: &[f64]) -> [f64; 6] {
    let (r, t) = pose_from_vector(v);
    let r = Rotation3::new(Vector3::new(delta[0], delta[1], delta[2])) * r;
    pose_vector(&r, &(t + Vector3::new(delta[3], delta[4], delta[5])))
}

/// A projected point and its Jacobians.
#[derive(Debug, Clone, PartialEq)]
pub struct Projection {
    /// The pixel (OpenCV convention: pixel centres at integer coordinates).
    pub pixel: Point2<f64>,
    /// ∂(u, v)/∂[fx, fy, cx, cy, k1, k2, p1, p2, k3], pixels per unit of each parameter.
    pub d_intrinsics: SMatrix<f64, 2, 9>,
    /// ∂(u, v)/∂(δω, δt) for the left perturbation of [`update_pose_vector`]: pixels per
    /// radian and per metre.
    pub d_pose: SMatrix<f64, 2, 6>,
    /// ∂(u, v)/∂p with p in the pose's source frame, pixels per metre.
    pub d_point: SMatrix<f64, 2, 3>,
}

/// Projects `p` (in the pose's source frame, metres) through `p_cam = R p + t` and the
/// intrinsics `k`, with analytic Jacobians.
///
/// `None` when the point is behind the camera or beyond the lens model's valid radius (see
/// [`CameraModel::in_valid_region`]), or when `k` is not a valid camera (fx or fy ≤ 0, non-finite).
pub fn project(
    k: &[f64; INTRINSIC_DIM],
    rotation: &Rotation3<f64>,
    translation: &Vector3<f64>,
    p: &Point3<f64>,
) -> Option<Projection> {
    // The image size does not enter the projection; any valid one will do.
    let model = model_from_intrinsics([1, 1], k).ok()?;
    project_with_model(&model, rotation, translation, p)
}

/// [`project`] with the intrinsics already built into a model (skew must be 0), which saves
/// recomputing the model's valid radius for every point: the calibrations project thousands of
/// points per evaluation with the same intrinsics.
pub fn project_with_model(
    model: &CameraModel,
    rotation: &Rotation3<f64>,
    translation: &Vector3<f64>,
    p: &Point3<f64>,
) -> Option<Projection> {
    let p_cam = rotation * p.coords + translation;
    // Also checks Z > 0 and the valid region, exactly as `CameraModel::project`.
    let (pixel, d_cam) = model.project_with_jacobian(&p_cam)?;
    let n = Vector2::new(p_cam.x / p_cam.z, p_cam.y / p_cam.z);
    let d = model.distortion();
    let (x, y) = (n.x, n.y);
    let r2 = x * x + y * y;
    let (r4, r6) = (r2 * r2, r2 * r2 * r2);
    let radial = 1.0 + d.k1 * r2 + d.k2 * r4 + d.k3 * r6;
    let xd = x * radial + 2.0 * d.p1 * x * y + d.p2 * (r2 + 2.0 * x * x);
    let yd = y * radial + d.p1 * (r2 + 2.0 * y * y) + 2.0 * d.p2 * x * y;
    let (fx, fy) = (model.fx(), model.fy());
    #[rustfmt::skip]
    let d_intrinsics = SMatrix::<f64, 2, 9>::from_row_slice(&[
        // fx  fy  cx   cy   k1           k2           p1                          p2                          k3
        xd,  0.0, 1.0, 0.0, fx * x * r2, fx * x * r4, fx * 2.0 * x * y,           fx * (r2 + 2.0 * x * x),   fx * x * r6,
        0.0, yd,  0.0, 1.0, fy * y * r2, fy * y * r4, fy * (r2 + 2.0 * y * y),   fy * 2.0 * x * y,           fy * y * r6,
    ]);
    let d_point: Matrix2x3<f64> = d_cam * rotation.matrix();
    // ∂p_cam/∂δω = −[p_cam − t]× = −[R p]×; ∂p_cam/∂δt = I.
    let d_rot: Matrix2x3<f64> = -d_cam * skew(&(p_cam - translation));
    let mut d_pose = SMatrix::<f64, 2, 6>::zeros();
    d_pose.fixed_view_mut::<2, 3>(0, 0).copy_from(&d_rot);
    d_pose.fixed_view_mut::<2, 3>(0, 3).copy_from(&d_cam);
    Some(Projection {
        pixel,
        d_intrinsics,
        d_pose,
        d_point,
    })
}

/// The cross-product matrix: `skew(a) b = a × b`.
fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lm::numeric_jacobian;
    use nalgebra::{DMatrix, DVector};

    const K: [f64; INTRINSIC_DIM] = [
        1660.0, 1655.0, 962.3, 538.1, -0.12, 0.05, 3e-4, -2e-4, -0.01,
    ];

    fn pose() -> (Rotation3<f64>, Vector3<f64>) {
        (
            Rotation3::from_euler_angles(0.3, -0.5, 0.2),
            Vector3::new(-0.4, 0.3, 9.0),
        )
    }

    fn points() -> Vec<Point3<f64>> {
        vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.05, 0.0, 0.0),
            Point3::new(0.3, 0.75, 0.0),
            Point3::new(-2.5, 1.7, 0.4),
            Point3::new(2.8, -1.6, -0.3),
        ]
    }

    fn assert_close(a: &DMatrix<f64>, b: &DMatrix<f64>, what: &str) {
        let scale = b.amax().max(1.0);
        assert!(
            (a - b).amax() < 1e-6 * scale,
            "{what}: analytic {a} numeric {b}"
        );
    }

    #[test]
    fn vectors_round_trip_through_models_and_poses() {
        let model = model_from_intrinsics([1920, 1080], &K).unwrap();
        assert_eq!(intrinsic_vector(&model), K);
        assert_eq!(model.image_size(), [1920, 1080]);
        let mut bad = K;
        bad[0] = -1.0;
        assert!(model_from_intrinsics([1920, 1080], &bad).is_err());

        let (r, t) = pose();
        let (r2, t2) = pose_from_vector(&pose_vector(&r, &t));
        assert!((r2.matrix() - r.matrix()).amax() < 1e-14 && t2 == t);
        let v = update_pose_vector(&pose_vector(&r, &t), &[0.01, -0.02, 0.03, 0.1, 0.2, 0.3]);
        let (r3, t3) = pose_from_vector(&v);
        let expected = Rotation3::new(Vector3::new(0.01, -0.02, 0.03)) * r;
        assert!((r3.matrix() - expected.matrix()).amax() < 1e-14);
        assert!((t3 - (t + Vector3::new(0.1, 0.2, 0.3))).amax() < 1e-15);
    }

    #[test]
    fn pixels_equal_the_camera_models_projection() {
        let model = model_from_intrinsics([1920, 1080], &K).unwrap();
        let (r, t) = pose();
        for p in points() {
            let expected = model.project(&(r * p.coords + t)).unwrap();
            let got = project(&K, &r, &t, &p).unwrap().pixel;
            assert!((got - expected).norm() < 1e-12, "{got} vs {expected}");
        }
    }

    #[test]
    fn jacobians_match_central_differences() {
        let (r, t) = pose();
        let pv = pose_vector(&r, &t);
        for p in points() {
            let a = project(&K, &r, &t, &p).unwrap();
            let pixel = |pr: Option<Projection>| {
                let px = pr.expect("projectable").pixel;
                DVector::from_vec(vec![px.x, px.y])
            };
            // Differentiate in the offset x = (k − K)/S around 0: `numeric_jacobian`'s relative
            // step would be ~1e-10 for p1 = 3e-4, where rounding of ~1e-13 px swamps it.
            const S: f64 = 1e4;
            let nk = numeric_jacobian(
                |x| {
                    let k: [f64; 9] = std::array::from_fn(|i| K[i] + S * x[i]);
                    pixel(project(&k, &r, &t, &p))
                },
                &DVector::zeros(9),
            ) / S;
            // The step is taken at δ = 0 on the manifold, as the solver does.
            let np = numeric_jacobian(
                |d| {
                    let (r2, t2) = pose_from_vector(&update_pose_vector(&pv, d.as_slice()));
                    pixel(project(&K, &r2, &t2, &p))
                },
                &DVector::zeros(6),
            );
            let nx = numeric_jacobian(
                |q| pixel(project(&K, &r, &t, &Point3::new(q[0], q[1], q[2]))),
                &DVector::from_row_slice(p.coords.as_slice()),
            );
            let to_dyn = |m: &[f64], cols: usize| DMatrix::from_row_slice(2, cols, m);
            assert_close(
                &to_dyn(a.d_intrinsics.transpose().as_slice(), 9),
                &nk,
                "d_intrinsics",
            );
            assert_close(&to_dyn(a.d_pose.transpose().as_slice(), 6), &np, "d_pose");
            assert_close(&to_dyn(a.d_point.transpose().as_slice(), 3), &nx, "d_point");
        }
    }

    #[test]
    fn points_behind_the_camera_or_beyond_the_valid_radius_are_refused() {
        let (r, t) = (Rotation3::identity(), Vector3::zeros());
        assert!(project(&K, &r, &t, &Point3::new(0.0, 0.0, -1.0)).is_none());
        assert!(project(&K, &r, &t, &Point3::new(0.0, 0.0, 0.0)).is_none());
        // With k1 = −0.12 alone the radial curve folds over at r = 1/√0.36 ≈ 1.67.
        let mut barrel = K;
        barrel[5] = 0.0;
        barrel[8] = 0.0;
        assert!(project(&barrel, &r, &t, &Point3::new(0.5, 0.0, 1.0)).is_some());
        assert!(project(&barrel, &r, &t, &Point3::new(3.0, 0.0, 1.0)).is_none());
    }
}
