//! Registration error: how far, in pixels, an estimated camera puts the world from where the
//! true camera sees it.
//!
//! This is the figure that matters for a camera-based visibility meter: the 3D model of the
//! surroundings is rendered through the *estimated* camera and must land on the pixels where
//! the *true* camera images it. Parameter errors do not translate one-to-one: a 15 px error
//! in cy looks like a 0.5° pitch error and is harmless if the pose absorbed it, while a
//! centre error matters near the camera and fades with distance.
//!
//! Method: for a grid of pixels over the whole image, the true camera's viewing ray is
//! followed to a world point at range d (metres from the true centre, along the ray); the
//! point is projected through the estimated camera and the pixel distance to the grid pixel
//! is measured. RMS and maximum are reported per range.

use nalgebra::{Point2, Vector3};
use sitecast_camera::{CameraFile, Pose};

/// Pixel errors at one range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RegistrationStats {
    /// Range from the true camera centre along each ray, metres.
    pub distance_m: f64,
    /// Root mean square of the pixel errors, pixels (NaN when `points` is 0).
    pub rms_px: f64,
    /// Largest pixel error, pixels (NaN when `points` is 0).
    pub max_px: f64,
    /// Number of grid pixels compared: those the true camera can unproject and whose world
    /// point the estimated camera can project (in front of it, inside its lens model).
    pub points: usize,
}

/// Registration error of `estimate` against `truth` at each range in `distances_m` (metres),
/// over a pixel grid of step `grid_step_px` (pixels; values below 1 px, NaN included, are
/// raised to 1 px) covering the whole image of the true camera, edges included.
///
/// Both cameras must carry a pose in the same world frame (the CRS is not checked here: the
/// caller compares like with like). If either has no pose, nothing can be compared and every
/// entry has `points = 0` and NaN errors.
pub fn registration_error(
    truth: &CameraFile,
    estimate: &CameraFile,
    distances_m: &[f64],
    grid_step_px: f64,
) -> Vec<RegistrationStats> {
    let empty = |d: f64| RegistrationStats {
        distance_m: d,
        rms_px: f64::NAN,
        max_px: f64::NAN,
        points: 0,
    };
    let (Some(true_pose), Some(est_pose)) = (&truth.pose, &estimate.pose) else {
        return distances_m.iter().map(|&d| empty(d)).collect();
    };
    let rays = grid_rays(truth, &true_pose.pose, grid_step_px);
    // Centre difference first: both centres may be Lambert-93 coordinates (≈ 6.8e6 m), so the
    // world points are formed relative to the estimated centre without ever holding them
    // at full magnitude.
    let centre_offset = true_pose.pose.centre() - est_pose.pose.centre();
    let r_est = est_pose.pose.rotation_world_to_camera();
    distances_m
        .iter()
        .map(|&d| {
            let mut sum_sq = 0.0;
            let mut max: f64 = 0.0;
            let mut n = 0usize;
            for (pixel, ray_world) in &rays {
                let p_cam = r_est * (centre_offset + ray_world * d);
                if let Some(q) = estimate.model.project(&p_cam) {
                    let e = (q - pixel).norm();
                    sum_sq += e * e;
                    max = max.max(e);
                    n += 1;
                }
            }
            if n == 0 || !d.is_finite() {
                empty(d)
            } else {
                RegistrationStats {
                    distance_m: d,
                    rms_px: (sum_sq / n as f64).sqrt(),
                    max_px: max,
                    points: n,
                }
            }
        })
        .collect()
}

/// Grid pixels of the true camera with their unit viewing rays in world coordinates.
fn grid_rays(
    truth: &CameraFile,
    pose: &Pose,
    grid_step_px: f64,
) -> Vec<(Point2<f64>, Vector3<f64>)> {
    // `max` maps NaN to 1 as well.
    let step = grid_step_px.max(1.0);
    let axis = |size: u32| {
        let last = f64::from(size) - 1.0;
        let count = (last / step).floor() as usize;
        let mut values: Vec<f64> = (0..=count).map(|k| k as f64 * step).collect();
        // Always include the last pixel so the image corners, where distortion and rotation
        // errors are largest, are measured.
        if values.last().is_some_and(|&v| v < last) {
            values.push(last);
        }
        values
    };
    let (us, vs) = (axis(truth.model.width()), axis(truth.model.height()));
    let mut rays = Vec::with_capacity(us.len() * vs.len());
    for &v in &vs {
        for &u in &us {
            let pixel = Point2::new(u, v);
            // Pixels beyond the fold-over radius of the lens model have no ray: skip them.
            if let Ok(ray) = truth.model.unproject(&pixel) {
                rays.push((pixel, pose.ray_to_world(&ray.into_inner())));
            }
        }
    }
    rays
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;
    use sitecast_camera::{CameraModel, Distortion, GeoPose};

    fn camera(yaw: f64, pitch: f64, roll: f64, centre: Point3<f64>, k1: f64) -> CameraFile {
        let model = CameraModel::new(
            [1920, 1080],
            1660.0,
            1661.0,
            963.0,
            537.0,
            0.0,
            Distortion {
                k1,
                ..Distortion::default()
            },
        )
        .unwrap();
        CameraFile {
            model,
            pose: Some(GeoPose {
                crs: "EPSG:2154".into(),
                vertical_reference: None,
                pose: Pose::from_yaw_pitch_roll_deg(yaw, pitch, roll, centre),
            }),
            extra: Default::default(),
        }
    }

    const DISTANCES: [f64; 3] = [50.0, 500.0, 5000.0];

    fn centre() -> Point3<f64> {
        Point3::new(628_000.0, 6_848_000.0, 172.0)
    }

    #[test]
    fn identical_cameras_register_exactly() {
        let c = camera(20.0, -2.5, 0.4, centre(), -0.12);
        let stats = registration_error(&c, &c, &DISTANCES, 40.0);
        for s in &stats {
            assert!(s.points > 1000, "{s:?}");
            assert!(s.rms_px < 1e-6 && s.max_px < 1e-6, "{s:?}");
        }
    }

    #[test]
    fn a_pitch_offset_costs_fy_tan_theta_at_every_range() {
        // Pinhole, so the shift at the image centre is exactly fy·tan(0.5°) and grows only
        // by the sec² of the off-axis angle towards the edges.
        let truth = camera(20.0, -2.5, 0.0, centre(), 0.0);
        let est = camera(20.0, -2.0, 0.0, centre(), 0.0);
        let expected = 1661.0 * 0.5f64.to_radians().tan();
        let stats = registration_error(&truth, &est, &DISTANCES, 40.0);
        for s in &stats {
            assert!(
                s.rms_px > expected && s.rms_px < 1.15 * expected,
                "{s:?} vs {expected}"
            );
            assert!((s.rms_px - stats[0].rms_px).abs() < 1e-6, "{stats:?}");
        }
    }

    #[test]
    fn a_centre_offset_fades_with_range() {
        let truth = camera(20.0, -2.5, 0.4, centre(), -0.12);
        let est = camera(
            20.0,
            -2.5,
            0.4,
            centre() + Vector3::new(1.0, 0.0, 0.0),
            -0.12,
        );
        let stats = registration_error(&truth, &est, &DISTANCES, 40.0);
        assert!(stats[0].rms_px > stats[1].rms_px && stats[1].rms_px > stats[2].rms_px);
        // 1 m seen from 50 m subtends about 1660/50 px at most.
        assert!(stats[0].max_px < 1.2 * 1660.0 / 50.0 && stats[0].rms_px > 10.0);
        assert!(stats[2].rms_px < 0.4, "{stats:?}");
    }

    #[test]
    fn cameras_without_pose_compare_nothing() {
        let c = camera(0.0, 0.0, 0.0, centre(), 0.0);
        let mut no_pose = c.clone();
        no_pose.pose = None;
        let stats = registration_error(&no_pose, &c, &[50.0], f64::NAN);
        assert_eq!(stats[0].points, 0);
        assert!(stats[0].rms_px.is_nan());
    }
}
