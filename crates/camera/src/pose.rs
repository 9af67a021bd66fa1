//! Camera pose (extrinsics) in the site's world frame, and its yaw/pitch/roll form.
//!
//! # Frames
//!
//! * World: the site's projected CRS, x east, y north, z up, in metres (f64).
//! * Camera: OpenCV's, x right, y down, z forward along the optical axis.
//!
//! A [`Pose`] stores `T_cam_world` as the rotation world → camera `R` and the camera
//! centre `C` in world coordinates: `p_cam = R (p_world − C)`. Storing the centre rather
//! than the translation `t = −R C` keeps full precision at projected-CRS magnitudes
//! (x ≈ 650 000 m, y ≈ 6 860 000 m in Lambert-93): the large coordinates are subtracted
//! first, exactly, before anything is rotated.
//!
//! # Yaw, pitch, roll
//!
//! Angles in degrees.
//!
//! * At yaw = pitch = roll = 0 the camera looks due north and horizontally, image x
//!   (right) points east and image y (down) points to world −z.
//! * yaw: azimuth of the optical axis, clockwise from north (east = 90°).
//! * pitch: elevation of the optical axis above the horizontal plane, positive looking
//!   up, in [−90, 90].
//! * roll: rotation of the camera about its optical axis, positive turning the camera's x
//!   axis toward its y axis (clockwise as seen from behind the camera, so the horizon
//!   appears tilted counter-clockwise in the image).
//!
//! Composition: `R_camera_to_world = Rz(−yaw) · Rx(pitch) · B · Rz(roll)`, where `B` is
//! the zero-pose camera → world matrix with columns (1, 0, 0), (0, 0, −1), (0, 1, 0)
//! (camera x → east, camera y → down, camera z → north), `Rz`, `Rx` are the standard
//! right-handed rotations about world z (up) and world x (east), and the last `Rz(roll)`
//! is about the camera's own z axis. The world → camera rotation is its transpose.
//!
//! The inverse, [`Pose::yaw_pitch_roll_deg`], returns yaw in [0, 360), pitch in
//! [−90, 90] and roll in (−180, 180]. At pitch = ±90° (gimbal lock) only yaw − roll
//! (pitch +90°) or yaw + roll (pitch −90°) is defined; roll is then set to 0 and the
//! whole rotation about the vertical is put in yaw.

use nalgebra::{Matrix3, Point3, Rotation3, Vector3};

use crate::CameraError;

/// Pose of a camera, `T_cam_world`: the world → camera rotation and the camera centre in
/// world coordinates (metres). See the [module documentation](self).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    rotation_world_to_camera: Rotation3<f64>,
    centre: Point3<f64>,
}

/// Allowed deviation of RᵀR from I and of det R from +1 when accepting a matrix.
const ROTATION_TOLERANCE: f64 = 1e-6;
/// Below this deviation a matrix is already a rotation to rounding error; it is kept
/// bit-for-bit so that file round trips are exact.
const ROUNDING_LEVEL: f64 = 8.0 * f64::EPSILON;
/// cos(pitch) below which yaw and roll can no longer be told apart.
const GIMBAL_LOCK_COS: f64 = 1e-12;

impl Pose {
    /// Builds a pose from a world → camera rotation and the camera centre in world
    /// coordinates. The rotation is trusted as is; the centre should be finite.
    pub fn new(rotation_world_to_camera: Rotation3<f64>, centre: Point3<f64>) -> Self {
        Self {
            rotation_world_to_camera,
            centre,
        }
    }

    /// Builds a pose from a 3×3 world → camera rotation matrix, validated and
    /// re-orthonormalised.
    ///
    /// The matrix must be finite, orthonormal (max |RᵀR − I| ≤ 1e-6) and have
    /// determinant +1 (within 1e-6). If it is off by more than rounding error, the
    /// nearest rotation is used so that later products stay
    /// exact rotations.
    ///
    /// # Errors
    /// [`CameraError::InvalidRotation`] saying which check failed, or
    /// [`CameraError::NonFinite`] for a non-finite centre.
    pub fn from_matrix(r: &Matrix3<f64>, centre: Point3<f64>) -> Result<Self, CameraError> {
        if !r.iter().all(|c| c.is_finite()) {
            return Err(CameraError::InvalidRotation {
                reason: "it has a non-finite entry".into(),
            });
        }
        if !centre.iter().all(|c| c.is_finite()) {
            return Err(CameraError::NonFinite {
                what: "camera centre",
            });
        }
        let deviation = (r.transpose() * r - Matrix3::identity()).amax();
        if deviation > ROTATION_TOLERANCE {
            return Err(CameraError::InvalidRotation {
                reason: format!("it is not orthonormal (max |RᵀR − I| = {deviation:e})"),
            });
        }
        let det = r.determinant();
        if (det - 1.0).abs() > ROTATION_TOLERANCE {
            return Err(CameraError::InvalidRotation {
                reason: format!(
                    "its determinant is {det}, not +1 (−1 means a reflection: one axis is \
                     flipped, e.g. y up instead of down)"
                ),
            });
        }
        if deviation <= ROUNDING_LEVEL {
            return Ok(Self::new(Rotation3::from_matrix_unchecked(*r), centre));
        }
        Ok(Self::new(
            Rotation3::from_matrix_unchecked(nearest_rotation(r)),
            centre,
        ))
    }

    /// Builds a pose from yaw, pitch, roll in degrees (convention in the
    /// [module documentation](self)) and the camera centre in world coordinates.
    ///
    /// `R_camera_to_world = Rz(−yaw) · Rx(pitch) · B · Rz(roll)`. Angles outside the
    /// canonical ranges are accepted and simply compose; [`Pose::yaw_pitch_roll_deg`]
    /// returns the canonical equivalent.
    pub fn from_yaw_pitch_roll_deg(yaw: f64, pitch: f64, roll: f64, centre: Point3<f64>) -> Self {
        let rz = |deg: f64| Rotation3::from_axis_angle(&Vector3::z_axis(), deg.to_radians());
        let rx = Rotation3::from_axis_angle(&Vector3::x_axis(), pitch.to_radians());
        let camera_to_world = rz(-yaw) * rx * zero_pose_camera_to_world() * rz(roll);
        Self::new(camera_to_world.inverse(), centre)
    }

    /// Yaw, pitch, roll in degrees (convention in the [module documentation](self)):
    /// yaw in [0, 360), pitch in [−90, 90], roll in (−180, 180]; roll = 0 at gimbal lock
    /// (pitch = ±90°).
    pub fn yaw_pitch_roll_deg(&self) -> [f64; 3] {
        let m = self.rotation_world_to_camera.matrix().transpose();
        // With M = R_camera_to_world: column 2 (optical axis) is
        // (sin y cos p, cos y cos p, sin p); row 2 is (−cos p sin r, −cos p cos r, sin p).
        let cos_pitch = m[(2, 0)].hypot(m[(2, 1)]);
        let pitch = m[(2, 2)].atan2(cos_pitch);
        let (yaw, roll) = if cos_pitch > GIMBAL_LOCK_COS {
            (m[(0, 2)].atan2(m[(1, 2)]), (-m[(2, 0)]).atan2(-m[(2, 1)]))
        } else {
            // M = Rz(roll − yaw) (pitch +90°) or Rz(−yaw − roll)·diag(1, −1, −1)
            // (pitch −90°); both have first column (cos θ, sin θ, 0) with θ = −yaw at
            // roll = 0.
            (-m[(1, 0)].atan2(m[(0, 0)]), 0.0)
        };
        [
            canonical_yaw(yaw.to_degrees()),
            pitch.to_degrees(),
            canonical_roll(roll.to_degrees()),
        ]
    }

    /// The world → camera rotation.
    pub fn rotation_world_to_camera(&self) -> &Rotation3<f64> {
        &self.rotation_world_to_camera
    }

    /// The camera centre in world coordinates.
    pub fn centre(&self) -> &Point3<f64> {
        &self.centre
    }

    /// World point to camera frame: `R (p − C)`, in the world's units (metres).
    pub fn world_to_camera(&self, p_world: &Point3<f64>) -> Vector3<f64> {
        // Subtract first: exact for nearby points even at 10⁶ m magnitudes.
        self.rotation_world_to_camera * (p_world - self.centre)
    }

    /// Camera-frame point to world: `C + Rᵀ p`.
    pub fn camera_to_world(&self, p_cam: &Vector3<f64>) -> Point3<f64> {
        self.centre + self.ray_to_world(p_cam)
    }

    /// Camera-frame direction to world direction: `Rᵀ d` (no translation).
    pub fn ray_to_world(&self, dir_cam: &Vector3<f64>) -> Vector3<f64> {
        self.rotation_world_to_camera
            .inverse_transform_vector(dir_cam)
    }

    /// Unit direction of the optical axis (camera +z) in world coordinates.
    pub fn optical_axis_world(&self) -> Vector3<f64> {
        self.ray_to_world(&Vector3::z())
    }

    /// Angle in degrees between this pose's rotation and `other`'s (centres ignored).
    pub fn rotation_angle_to_deg(&self, other: &Pose) -> f64 {
        // For M = R₁ᵀR₂: ‖M − Mᵀ‖_F = 2√2 sin θ and tr M = 1 + 2 cos θ. atan2 of both is
        // accurate over the whole range, unlike acos of the trace near 0 or asin near π.
        let m = self.rotation_world_to_camera.matrix().transpose()
            * other.rotation_world_to_camera.matrix();
        let sin = (m - m.transpose()).norm() / (2.0 * std::f64::consts::SQRT_2);
        let cos = 0.5 * (m.trace() - 1.0);
        sin.atan2(cos).to_degrees()
    }
}

/// Nearest rotation (orthogonal polar factor) of a matrix within 1e-6 of one, by Newton's
/// iteration X ← (X + X⁻ᵀ) / 2, which converges quadratically: four steps take a 1e-6
/// deviation below rounding error.
fn nearest_rotation(r: &Matrix3<f64>) -> Matrix3<f64> {
    let mut x = *r;
    for _ in 0..4 {
        let (r0, r1, r2) = (
            x.row(0).transpose(),
            x.row(1).transpose(),
            x.row(2).transpose(),
        );
        // X⁻ᵀ = cofactor(X) / det X; the cofactor rows are cross products of the rows.
        let cofactor = Matrix3::from_rows(&[
            r1.cross(&r2).transpose(),
            r2.cross(&r0).transpose(),
            r0.cross(&r1).transpose(),
        ]);
        let det = r0.dot(&r1.cross(&r2));
        x = (x + cofactor / det) * 0.5;
    }
    x
}

/// `B`: camera x → east, camera y → down (world −z), camera z → north.
fn zero_pose_camera_to_world() -> Rotation3<f64> {
    Rotation3::from_matrix_unchecked(Matrix3::new(
        1.0, 0.0, 0.0, //
        0.0, 0.0, 1.0, //
        0.0, -1.0, 0.0,
    ))
}

fn canonical_yaw(deg: f64) -> f64 {
    let y = deg.rem_euclid(360.0);
    // rem_euclid of a tiny negative number rounds to exactly 360; `+ 0.0` turns −0 into 0.
    if y >= 360.0 {
        0.0
    } else {
        y + 0.0
    }
}

fn canonical_roll(deg: f64) -> f64 {
    if deg <= -180.0 {
        deg + 360.0
    } else {
        deg + 0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn origin() -> Point3<f64> {
        Point3::origin()
    }

    fn angle_diff(a: f64, b: f64) -> f64 {
        (a - b + 540.0).rem_euclid(360.0) - 180.0
    }

    #[test]
    fn zero_pose_axes() {
        let pose = Pose::from_yaw_pitch_roll_deg(0.0, 0.0, 0.0, origin());
        assert_relative_eq!(pose.optical_axis_world(), Vector3::new(0.0, 1.0, 0.0));
        assert_relative_eq!(
            pose.ray_to_world(&Vector3::x()),
            Vector3::new(1.0, 0.0, 0.0)
        );
        assert_relative_eq!(
            pose.ray_to_world(&Vector3::y()),
            Vector3::new(0.0, 0.0, -1.0)
        );
    }

    #[test]
    fn known_cases() {
        let east = Pose::from_yaw_pitch_roll_deg(90.0, 0.0, 0.0, origin());
        assert_relative_eq!(
            east.optical_axis_world(),
            Vector3::new(1.0, 0.0, 0.0),
            epsilon = 1e-15
        );
        // Image x of an east-looking camera points south.
        assert_relative_eq!(
            east.ray_to_world(&Vector3::x()),
            Vector3::new(0.0, -1.0, 0.0),
            epsilon = 1e-15
        );

        let up = Pose::from_yaw_pitch_roll_deg(0.0, 30.0, 0.0, origin());
        let axis = up.optical_axis_world();
        assert_relative_eq!(axis.z, 0.5, epsilon = 1e-15);
        assert_relative_eq!(axis.y, 30f64.to_radians().cos(), epsilon = 1e-15);

        let rolled = Pose::from_yaw_pitch_roll_deg(0.0, 0.0, 90.0, origin());
        assert_relative_eq!(
            rolled.ray_to_world(&Vector3::x()),
            Vector3::new(0.0, 0.0, -1.0),
            epsilon = 1e-15
        );
        assert_relative_eq!(
            rolled.optical_axis_world(),
            Vector3::new(0.0, 1.0, 0.0),
            epsilon = 1e-15
        );

        // A north-west azimuth.
        let nw = Pose::from_yaw_pitch_roll_deg(315.0, 0.0, 0.0, origin());
        let h = std::f64::consts::FRAC_1_SQRT_2;
        assert_relative_eq!(
            nw.optical_axis_world(),
            Vector3::new(-h, h, 0.0),
            epsilon = 1e-15
        );
    }

    #[test]
    fn positive_roll_tilts_horizon_counter_clockwise_in_image() {
        // A point on the horizon to the right of the optical axis: with positive roll
        // its image y decreases (moves up), i.e. the horizon turns counter-clockwise.
        let pose = Pose::from_yaw_pitch_roll_deg(0.0, 0.0, 10.0, origin());
        let right = pose.world_to_camera(&Point3::new(1.0, 10.0, 0.0));
        let left = pose.world_to_camera(&Point3::new(-1.0, 10.0, 0.0));
        assert!(right.y < 0.0 && left.y > 0.0);
    }

    #[test]
    fn yaw_pitch_roll_round_trip_grid() {
        for yaw in (0..360).step_by(15) {
            for pitch in (-85..=85).step_by(17) {
                for roll in (-175..=180).step_by(25) {
                    let (y, p, r) = (f64::from(yaw) + 0.3, f64::from(pitch), f64::from(roll));
                    let pose = Pose::from_yaw_pitch_roll_deg(y, p, r, origin());
                    let [y2, p2, r2] = pose.yaw_pitch_roll_deg();
                    assert!((0.0..360.0).contains(&y2));
                    assert!(r2 > -180.0 && r2 <= 180.0);
                    assert!(angle_diff(y, y2).abs() < 1e-9, "{y} {p} {r}: yaw {y2}");
                    assert!((p - p2).abs() < 1e-9, "{y} {p} {r}: pitch {p2}");
                    assert!(angle_diff(r, r2).abs() < 1e-9, "{y} {p} {r}: roll {r2}");
                }
            }
        }
    }

    #[test]
    fn canonical_ranges() {
        let [y, _, r] =
            Pose::from_yaw_pitch_roll_deg(-30.0, 0.0, 180.0, origin()).yaw_pitch_roll_deg();
        assert_relative_eq!(y, 330.0, epsilon = 1e-9);
        assert_relative_eq!(r, 180.0, epsilon = 1e-9);
        let [y, _, r] =
            Pose::from_yaw_pitch_roll_deg(360.0, 0.0, -180.0, origin()).yaw_pitch_roll_deg();
        assert!(y.abs() < 1e-9 || (y - 360.0).abs() < 1e-9);
        assert!((0.0..360.0).contains(&y));
        assert_relative_eq!(r.abs(), 180.0, epsilon = 1e-9);
        // Pitch beyond 90 is the same as looking the other way, upside down.
        let [y, p, r] =
            Pose::from_yaw_pitch_roll_deg(0.0, 100.0, 0.0, origin()).yaw_pitch_roll_deg();
        assert_relative_eq!(
            [y, p, r.abs()].as_slice(),
            [180.0, 80.0, 180.0].as_slice(),
            epsilon = 1e-9
        );
    }

    #[test]
    fn gimbal_lock_puts_everything_in_yaw() {
        for pitch in [90.0, -90.0] {
            for (yaw, roll) in [(40.0, 0.0), (10.0, 25.0), (300.0, -70.0)] {
                let pose = Pose::from_yaw_pitch_roll_deg(yaw, pitch, roll, origin());
                let [y2, p2, r2] = pose.yaw_pitch_roll_deg();
                assert_eq!(r2, 0.0);
                assert_relative_eq!(p2, pitch, epsilon = 1e-9);
                let back = Pose::from_yaw_pitch_roll_deg(y2, p2, r2, origin());
                assert!(
                    pose.rotation_angle_to_deg(&back) < 1e-9,
                    "{yaw} {pitch} {roll}"
                );
            }
        }
    }

    #[test]
    fn transforms_are_inverse() {
        let pose = Pose::from_yaw_pitch_roll_deg(123.0, -12.0, 4.0, Point3::new(10.0, 20.0, 30.0));
        let p = Point3::new(15.0, 18.0, 29.0);
        let c = pose.world_to_camera(&p);
        assert_relative_eq!(pose.camera_to_world(&c), p, epsilon = 1e-12);
        assert_relative_eq!(pose.world_to_camera(pose.centre()), Vector3::zeros());
        let target = pose.camera_to_world(&Vector3::new(0.0, 0.0, 5.0));
        assert_relative_eq!(
            (target - pose.centre()) / 5.0,
            pose.optical_axis_world(),
            epsilon = 1e-12
        );
    }

    #[test]
    fn lambert93_magnitudes_keep_sub_micrometre_accuracy() {
        let offset = Vector3::new(0.6, -0.8, 0.3).normalize() * 1.234;
        let big = Point3::new(650_000.0, 6_860_000.0, 150.0);
        let at_origin = Pose::from_yaw_pitch_roll_deg(37.0, 5.0, -2.0, origin());
        let at_site = Pose::new(*at_origin.rotation_world_to_camera(), big);
        let reference = at_origin.world_to_camera(&(Point3::origin() + offset));
        let site = at_site.world_to_camera(&(big + offset));
        assert!(
            (site - reference).norm() < 1e-7,
            "{}",
            (site - reference).norm()
        );
        let back = at_site.camera_to_world(&site);
        assert!((back - (big + offset)).norm() < 1e-6);
    }

    #[test]
    fn from_matrix_validates_and_reorthonormalises() {
        let pose = Pose::from_yaw_pitch_roll_deg(20.0, 10.0, 5.0, origin());
        let r = *pose.rotation_world_to_camera().matrix();
        // Exact rotations are kept bit for bit.
        assert_eq!(Pose::from_matrix(&r, origin()).unwrap(), pose);

        let mut noisy = r;
        noisy[(0, 1)] += 5e-7;
        let fixed = Pose::from_matrix(&noisy, origin()).unwrap();
        let m = fixed.rotation_world_to_camera().matrix();
        assert!((m.transpose() * m - Matrix3::identity()).amax() < 1e-14);
        assert!(fixed.rotation_angle_to_deg(&pose) < 1e-4);

        let mut skewed = r;
        skewed[(0, 1)] += 1e-3;
        let err = Pose::from_matrix(&skewed, origin()).unwrap_err();
        assert!(err.to_string().contains("not orthonormal"), "{err}");

        let reflection = r * Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, 1.0));
        let err = Pose::from_matrix(&reflection, origin()).unwrap_err();
        assert!(err.to_string().contains("reflection"), "{err}");

        let mut nan = r;
        nan[(2, 2)] = f64::NAN;
        assert!(Pose::from_matrix(&nan, origin()).is_err());
        assert!(Pose::from_matrix(&r, Point3::new(f64::INFINITY, 0.0, 0.0)).is_err());
    }

    #[test]
    fn rotation_angle() {
        let a = Pose::from_yaw_pitch_roll_deg(10.0, 0.0, 0.0, origin());
        let b = Pose::from_yaw_pitch_roll_deg(10.00001, 0.0, 0.0, origin());
        assert_relative_eq!(a.rotation_angle_to_deg(&b), 1e-5, max_relative = 1e-6);
        let c = Pose::from_yaw_pitch_roll_deg(190.0, 0.0, 0.0, origin());
        assert_relative_eq!(a.rotation_angle_to_deg(&c), 180.0, epsilon = 1e-9);
    }
}
