//! Pinhole intrinsics with OpenCV's 5-coefficient (Brown–Conrady) lens distortion.
//!
//! Conventions are exactly OpenCV's:
//!
//! * camera frame: x right, y down, z forward (the optical axis);
//! * pixel centres at integer coordinates: the centre of pixel (0, 0) is u = 0, v = 0, so
//!   a `w`×`h` image spans u ∈ [−0.5, w − 0.5] and v ∈ [−0.5, h − 0.5];
//! * a camera-frame point (X, Y, Z), Z > 0, is projected through the *normalized*
//!   coordinates x = X/Z, y = Y/Z, r² = x² + y²,
//!   radial = 1 + k1 r² + k2 r⁴ + k3 r⁶,
//!   x' = x·radial + 2 p1 x y + p2 (r² + 2x²),
//!   y' = y·radial + p1 (r² + 2y²) + 2 p2 x y,
//!   u = fx x' + skew y' + cx, v = fy y' + cy.
//!
//! fx, fy, cx, cy and skew are in pixels; normalized coordinates are unitless (tangent
//! of the angle off the optical axis).
//!
//! # Valid region
//!
//! A distortion polynomial is only a faithful lens model up to the radius where it
//! folds over: beyond it, points far outside the field of view land back inside the
//! image (for barrel distortion) and pixels have two preimages. The model therefore
//! defines a *valid region* of normalized points: r < [`CameraModel::max_valid_radius`]
//! (the first radius where d(r·radial)/dr reaches 0) and a positive Jacobian
//! determinant of the distortion map (which also accounts for the tangential terms).
//! [`CameraModel::project`] refuses points outside it and [`CameraModel::unproject`]
//! only returns rays inside it.

use nalgebra::{Matrix2, Matrix2x3, Matrix3, Point2, Unit, Vector2, Vector3};

use crate::CameraError;

/// OpenCV distortion coefficients, in OpenCV's order k1, k2, p1, p2, k3.
///
/// k1, k2, k3 are radial, p1, p2 tangential; all are unitless and apply to normalized
/// coordinates. `Default` is no distortion.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Distortion {
    /// Radial coefficient of r².
    pub k1: f64,
    /// Radial coefficient of r⁴.
    pub k2: f64,
    /// First tangential coefficient.
    pub p1: f64,
    /// Second tangential coefficient.
    pub p2: f64,
    /// Radial coefficient of r⁶.
    pub k3: f64,
}

impl Distortion {
    /// Builds from `[k1, k2, p1, p2, k3]` (OpenCV's `distCoeffs` order).
    pub fn from_array(c: [f64; 5]) -> Self {
        Self {
            k1: c[0],
            k2: c[1],
            p1: c[2],
            p2: c[3],
            k3: c[4],
        }
    }

    /// Returns `[k1, k2, p1, p2, k3]` (OpenCV's `distCoeffs` order).
    pub fn to_array(&self) -> [f64; 5] {
        [self.k1, self.k2, self.p1, self.p2, self.k3]
    }

    /// Builds from an OpenCV `distCoeffs` vector of 4 (k3 = 0) or 5 coefficients.
    ///
    /// The 8-, 12- and 14-coefficient rational / thin-prism / tilted models are rejected
    /// rather than truncated, because dropping their terms silently changes the lens.
    pub fn from_slice(c: &[f64]) -> Result<Self, CameraError> {
        match *c {
            [k1, k2, p1, p2] => Ok(Self::from_array([k1, k2, p1, p2, 0.0])),
            [k1, k2, p1, p2, k3] => Ok(Self::from_array([k1, k2, p1, p2, k3])),
            _ => Err(CameraError::UnsupportedDistortion { count: c.len() }),
        }
    }
}

/// Intrinsics of a pinhole camera with OpenCV distortion, validated on construction.
///
/// See the [module documentation](self) for the projection equations and conventions.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraModel {
    image_size: [u32; 2],
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    skew: f64,
    distortion: Distortion,
    /// Squared normalized radius where the radial curve stops increasing; cached because
    /// every projection checks it.
    max_r2: f64,
}

/// Iterates stop once the residual is below this; far below the acceptance tolerance so
/// that callers get essentially exact inverses when they exist.
const CONVERGED_PX: f64 = 1e-12;
/// A pixel whose best preimage reprojects further than this is reported as not invertible.
const TOLERANCE_PX: f64 = 1e-6;
const MAX_NEWTON_ITERATIONS: usize = 100;
const MAX_STEP_HALVINGS: usize = 60;

impl CameraModel {
    /// Builds a camera model.
    ///
    /// `image_size` is `[width, height]` in pixels; `fx`, `fy` (focal lengths), `cx`, `cy`
    /// (principal point) and `skew` (K\[0\]\[1\]) are in pixels.
    ///
    /// # Errors
    /// [`CameraError::InvalidImageSize`] for a zero dimension,
    /// [`CameraError::InvalidParameter`] if a value is NaN/infinite or fx/fy ≤ 0.
    pub fn new(
        image_size: [u32; 2],
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        skew: f64,
        distortion: Distortion,
    ) -> Result<Self, CameraError> {
        if image_size[0] == 0 || image_size[1] == 0 {
            return Err(CameraError::InvalidImageSize {
                width: image_size[0],
                height: image_size[1],
            });
        }
        for (name, value) in [("fx", fx), ("fy", fy)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(CameraError::InvalidParameter {
                    name,
                    value,
                    reason: "focal lengths must be finite and > 0 pixels",
                });
            }
        }
        let d = distortion;
        for (name, value) in [
            ("cx", cx),
            ("cy", cy),
            ("skew", skew),
            ("k1", d.k1),
            ("k2", d.k2),
            ("p1", d.p1),
            ("p2", d.p2),
            ("k3", d.k3),
        ] {
            if !value.is_finite() {
                return Err(CameraError::InvalidParameter {
                    name,
                    value,
                    reason: "must be a finite number",
                });
            }
        }
        Ok(Self {
            image_size,
            fx,
            fy,
            cx,
            cy,
            skew,
            distortion,
            max_r2: monotonic_limit_r2(&distortion),
        })
    }

    /// Builds a camera model from a 3×3 camera matrix
    /// `K = [[fx, skew, cx], [0, fy, cy], [0, 0, 1]]`.
    ///
    /// # Errors
    /// [`CameraError::InvalidCameraMatrix`] unless K\[1\]\[0\], K\[2\]\[0\], K\[2\]\[1\] are
    /// exactly 0 and K\[2\]\[2\] exactly 1 (a scaled K is a different convention, so it is
    /// refused rather than guessed at); otherwise as [`CameraModel::new`].
    pub fn from_matrix(
        image_size: [u32; 2],
        k: &Matrix3<f64>,
        distortion: Distortion,
    ) -> Result<Self, CameraError> {
        for (row, col, expected) in [(1, 0, 0.0), (2, 0, 0.0), (2, 1, 0.0), (2, 2, 1.0)] {
            let value = k[(row, col)];
            // `!=` also catches NaN, which must be rejected too.
            if value != expected {
                return Err(CameraError::InvalidCameraMatrix {
                    row,
                    col,
                    value,
                    expected,
                });
            }
        }
        Self::new(
            image_size,
            k[(0, 0)],
            k[(1, 1)],
            k[(0, 2)],
            k[(1, 2)],
            k[(0, 1)],
            distortion,
        )
    }

    /// `[width, height]` in pixels.
    pub fn image_size(&self) -> [u32; 2] {
        self.image_size
    }
    /// Image width in pixels.
    pub fn width(&self) -> u32 {
        self.image_size[0]
    }
    /// Image height in pixels.
    pub fn height(&self) -> u32 {
        self.image_size[1]
    }
    /// Horizontal focal length in pixels.
    pub fn fx(&self) -> f64 {
        self.fx
    }
    /// Vertical focal length in pixels.
    pub fn fy(&self) -> f64 {
        self.fy
    }
    /// Principal point column in pixels.
    pub fn cx(&self) -> f64 {
        self.cx
    }
    /// Principal point row in pixels.
    pub fn cy(&self) -> f64 {
        self.cy
    }
    /// Skew, the K\[0\]\[1\] entry, in pixels (normally 0).
    pub fn skew(&self) -> f64 {
        self.skew
    }
    /// Distortion coefficients.
    pub fn distortion(&self) -> &Distortion {
        &self.distortion
    }

    /// The camera matrix `[[fx, skew, cx], [0, fy, cy], [0, 0, 1]]`.
    pub fn camera_matrix(&self) -> Matrix3<f64> {
        Matrix3::new(
            self.fx, self.skew, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0,
        )
    }

    /// Largest normalized radius (tangent of the off-axis angle) up to which the radial
    /// distortion curve r·radial(r) keeps increasing; `f64::INFINITY` if it never stops.
    /// Points at or beyond it are outside the valid region (see the module docs).
    pub fn max_valid_radius(&self) -> f64 {
        self.max_r2.sqrt()
    }

    /// Whether an ideal normalized point is inside the valid region: finite, r below
    /// [`CameraModel::max_valid_radius`] and a positive Jacobian determinant of
    /// [`CameraModel::distort`] (so the lens model does not fold over there).
    pub fn in_valid_region(&self, normalized: &Vector2<f64>) -> bool {
        // Within r_max the radial curve is increasing from 0, so radial > 0 there too.
        normalized.iter().all(|c| c.is_finite())
            && normalized.norm_squared() < self.max_r2
            && self.distort_jacobian(*normalized).determinant() > 0.0
    }

    /// Applies the distortion: ideal normalized coordinates (X/Z, Y/Z) to distorted
    /// normalized coordinates (x', y') of the module-level equations.
    pub fn distort(&self, normalized: Vector2<f64>) -> Vector2<f64> {
        let Distortion { k1, k2, p1, p2, k3 } = self.distortion;
        let (x, y) = (normalized.x, normalized.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        Vector2::new(
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// Analytic Jacobian ∂(x', y')/∂(x, y) of [`CameraModel::distort`].
    pub fn distort_jacobian(&self, normalized: Vector2<f64>) -> Matrix2<f64> {
        let Distortion { k1, k2, p1, p2, k3 } = self.distortion;
        let (x, y) = (normalized.x, normalized.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        // d(radial)/d(r²); d(r²)/dx = 2x, d(r²)/dy = 2y.
        let dradial = k1 + r2 * (2.0 * k2 + 3.0 * r2 * k3);
        let cross = 2.0 * x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y;
        Matrix2::new(
            radial + 2.0 * x * x * dradial + 2.0 * p1 * y + 6.0 * p2 * x,
            cross,
            cross,
            radial + 2.0 * y * y * dradial + 6.0 * p1 * y + 2.0 * p2 * x,
        )
    }

    /// Inverts [`CameraModel::distort`]: distorted normalized coordinates to the ideal
    /// normalized point inside the valid region that distorts onto them.
    ///
    /// Damped Newton iteration with the analytic Jacobian, started from the distorted
    /// point itself (or the optical centre if that is outside the valid region). Plain
    /// fixed-point iteration is not used because it diverges near the corners of
    /// strongly distorted images.
    ///
    /// # Errors
    /// [`CameraError::NonFinite`] for NaN/infinite input; [`CameraError::NotInvertible`]
    /// if the best preimage found reprojects more than 1e-6 px away (the pixel lies
    /// beyond where the lens model folds over).
    pub fn undistort(&self, distorted: Vector2<f64>) -> Result<Vector2<f64>, CameraError> {
        if !distorted.iter().all(|c| c.is_finite()) {
            return Err(CameraError::NonFinite {
                what: "distorted normalized point",
            });
        }
        let pixel = self.distorted_to_pixel(distorted);
        self.undistort_at(distorted, pixel)
    }

    /// Projects a camera-frame point (any unit) to a pixel.
    ///
    /// Returns `None` if Z ≤ 0 (at or behind the camera), a coordinate is not finite,
    /// or the point is outside the lens model's valid region (where the polynomial
    /// would produce a ghost position; see the module docs). The pixel may lie outside
    /// the image: check with [`CameraModel::contains_pixel`].
    pub fn project(&self, p_cam: &Vector3<f64>) -> Option<Point2<f64>> {
        let normalized = self.normalize(p_cam)?;
        Some(self.distorted_to_pixel(self.distort(normalized)))
    }

    /// [`CameraModel::project`] plus the analytic 2×3 Jacobian ∂(u, v)/∂(X, Y, Z), in
    /// pixels per unit of the camera-frame coordinates.
    pub fn project_with_jacobian(
        &self,
        p_cam: &Vector3<f64>,
    ) -> Option<(Point2<f64>, Matrix2x3<f64>)> {
        let normalized = self.normalize(p_cam)?;
        let pixel = self.distorted_to_pixel(self.distort(normalized));
        let inv_z = 1.0 / p_cam.z;
        let d_normalized = Matrix2x3::new(
            inv_z,
            0.0,
            -normalized.x * inv_z,
            0.0,
            inv_z,
            -normalized.y * inv_z,
        );
        let d_pixel = Matrix2::new(self.fx, self.skew, 0.0, self.fy);
        Some((
            pixel,
            d_pixel * self.distort_jacobian(normalized) * d_normalized,
        ))
    }

    /// Back-projects a pixel to the unit-length viewing ray in the camera frame (z > 0).
    ///
    /// Pixels outside the image are accepted as long as the lens model can be inverted
    /// there.
    ///
    /// # Errors
    /// [`CameraError::NonFinite`] for a NaN/infinite pixel; [`CameraError::NotInvertible`]
    /// as for [`CameraModel::undistort`].
    pub fn unproject(&self, pixel: &Point2<f64>) -> Result<Unit<Vector3<f64>>, CameraError> {
        if !pixel.iter().all(|c| c.is_finite()) {
            return Err(CameraError::NonFinite { what: "pixel" });
        }
        let yd = (pixel.y - self.cy) / self.fy;
        let xd = (pixel.x - self.cx - self.skew * yd) / self.fx;
        let n = self.undistort_at(Vector2::new(xd, yd), *pixel)?;
        Ok(Unit::new_normalize(Vector3::new(n.x, n.y, 1.0)))
    }

    /// Whether a pixel lies inside the image area [−0.5, w − 0.5] × [−0.5, h − 0.5]
    /// (borders included). NaN coordinates are outside.
    pub fn contains_pixel(&self, pixel: &Point2<f64>) -> bool {
        let (w, h) = (f64::from(self.width()), f64::from(self.height()));
        (-0.5..=w - 0.5).contains(&pixel.x) && (-0.5..=h - 0.5).contains(&pixel.y)
    }

    /// Normalized coordinates of a projectable point, `None` if it cannot be projected.
    fn normalize(&self, p_cam: &Vector3<f64>) -> Option<Vector2<f64>> {
        if !(p_cam.z > 0.0 && p_cam.iter().all(|c| c.is_finite())) {
            return None;
        }
        let normalized = Vector2::new(p_cam.x / p_cam.z, p_cam.y / p_cam.z);
        self.in_valid_region(&normalized).then_some(normalized)
    }

    fn distorted_to_pixel(&self, d: Vector2<f64>) -> Point2<f64> {
        Point2::new(
            self.fx * d.x + self.skew * d.y + self.cx,
            self.fy * d.y + self.cy,
        )
    }

    /// Length in pixels of a difference of distorted normalized coordinates.
    fn residual_px(&self, e: &Vector2<f64>) -> f64 {
        (self.fx * e.x + self.skew * e.y).hypot(self.fy * e.y)
    }

    /// Newton inversion of `distort`; `pixel` is only used to report failures.
    fn undistort_at(
        &self,
        target: Vector2<f64>,
        pixel: Point2<f64>,
    ) -> Result<Vector2<f64>, CameraError> {
        // The optical centre is always valid (Jacobian = identity there).
        let mut x = if self.in_valid_region(&target) {
            target
        } else {
            Vector2::zeros()
        };
        let mut residual = self.distort(x) - target;
        let mut residual_px = self.residual_px(&residual);
        for _ in 0..MAX_NEWTON_ITERATIONS {
            if residual_px <= CONVERGED_PX {
                break;
            }
            // Every iterate is in the valid region, so the determinant is > 0.
            let j = self.distort_jacobian(x);
            let det = j.determinant();
            let step = -Vector2::new(
                j[(1, 1)] * residual.x - j[(0, 1)] * residual.y,
                j[(0, 0)] * residual.y - j[(1, 0)] * residual.x,
            ) / det;
            // Damping: halve the step until it stays in the valid region and reduces the
            // residual, so the iteration cannot jump across the fold to a ghost preimage.
            let mut alpha = 1.0;
            let mut improved = false;
            for _ in 0..MAX_STEP_HALVINGS {
                let candidate = x + step * alpha;
                if self.in_valid_region(&candidate) {
                    let r = self.distort(candidate) - target;
                    let r_px = self.residual_px(&r);
                    if r_px < residual_px {
                        (x, residual, residual_px) = (candidate, r, r_px);
                        improved = true;
                        break;
                    }
                }
                alpha *= 0.5;
            }
            // No descent possible: converged to rounding level, or stuck at the fold.
            if !improved {
                break;
            }
        }
        if residual_px <= TOLERANCE_PX {
            Ok(x)
        } else {
            Err(CameraError::NotInvertible {
                u: pixel.x,
                v: pixel.y,
                residual_px,
            })
        }
    }
}

/// Smallest s = r² > 0 where d(r·radial)/dr = 1 + 3 k1 s + 5 k2 s² + 7 k3 s³ reaches 0,
/// or infinity if it stays positive.
///
/// The cubic is split at its critical points into monotonic pieces, and the first piece
/// whose end is ≤ 0 is bisected; this is robust for every coefficient combination,
/// unlike closed-form cubic roots.
fn monotonic_limit_r2(d: &Distortion) -> f64 {
    let c = [1.0, 3.0 * d.k1, 5.0 * d.k2, 7.0 * d.k3];
    let g = |s: f64| c[0] + s * (c[1] + s * (c[2] + s * c[3]));
    // Cauchy's bound: every real root has |s| < 1 + max|c_i / c_n|.
    let Some(n) = (1..4).rev().find(|&i| c[i] != 0.0) else {
        return f64::INFINITY;
    };
    let bound = 1.0
        + c[..n]
            .iter()
            .map(|ci| (ci / c[n]).abs())
            .fold(0.0, f64::max);
    let mut ends: Vec<f64> = quadratic_roots(3.0 * c[3], 2.0 * c[2], c[1])
        .into_iter()
        .filter(|&s| s > 0.0 && s < bound)
        .collect();
    ends.sort_by(f64::total_cmp);
    ends.push(bound);
    let mut lo = 0.0;
    for hi in ends {
        if g(hi) <= 0.0 {
            return bisect(g, lo, hi);
        }
        lo = hi;
    }
    f64::INFINITY
}

/// Real roots of a s² + b s + c (any of a, b may be zero).
fn quadratic_roots(a: f64, b: f64, c: f64) -> Vec<f64> {
    if a == 0.0 {
        return if b == 0.0 { vec![] } else { vec![-c / b] };
    }
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 {
        return vec![];
    }
    // Numerically stable form: avoids cancellation between -b and sqrt(disc).
    let q = -0.5 * (b + b.signum() * disc.sqrt());
    if q == 0.0 {
        vec![0.0]
    } else {
        vec![q / a, c / q]
    }
}

/// Root of `g` in [lo, hi] given g(lo) > 0 ≥ g(hi), to full precision.
fn bisect(g: impl Fn(f64) -> f64, mut lo: f64, mut hi: f64) -> f64 {
    // Enough halvings to shrink any finite f64 interval to adjacent floats.
    for _ in 0..2200 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if g(mid) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn strong() -> Distortion {
        Distortion {
            k1: -0.35,
            k2: 0.15,
            p1: 1e-3,
            p2: -5e-4,
            k3: -0.03,
        }
    }

    fn weak() -> Distortion {
        Distortion {
            k1: -0.05,
            k2: 0.01,
            p1: 1e-4,
            p2: 1e-4,
            k3: 0.0,
        }
    }

    fn hd(f: f64, distortion: Distortion) -> CameraModel {
        CameraModel::new([1920, 1080], f, f, 959.5, 539.5, 0.0, distortion).unwrap()
    }

    /// Every pixel of a grid with step 16 px, including all four borders and corners.
    fn grid(model: &CameraModel) -> Vec<Point2<f64>> {
        let axis = |n: u32| {
            let last = f64::from(n) - 0.5;
            let mut v: Vec<f64> = (0..)
                .map(|i| -0.5 + 16.0 * f64::from(i))
                .take_while(|&x| x < last)
                .collect();
            v.push(last);
            v
        };
        let (us, vs) = (axis(model.width()), axis(model.height()));
        vs.iter()
            .flat_map(|&v| us.iter().map(move |&u| Point2::new(u, v)))
            .collect()
    }

    fn assert_round_trips(model: &CameraModel) {
        for pixel in grid(model) {
            let ray = model
                .unproject(&pixel)
                .unwrap_or_else(|e| panic!("{pixel}: {e}"));
            assert!(ray.z > 0.0);
            let back = model.project(&ray).expect("ray projects");
            let residual = (back - pixel).norm();
            assert!(residual < 1e-6, "{pixel}: residual {residual} px");
        }
    }

    #[test]
    fn round_trip_whole_image_zero_weak_strong() {
        assert_round_trips(&hd(1000.0, Distortion::default()));
        assert_round_trips(&hd(1000.0, weak()));
        // With these coefficients the lens model folds over at a distorted radius of
        // about 0.947, so fx = 1000 (corner radius 1.10) is not invertible at the corners
        // (tested below); fx = 1200 puts the corners at 0.918, just inside.
        assert_round_trips(&hd(1200.0, strong()));
        let skewed =
            CameraModel::new([1920, 1080], 1300.0, 1250.0, 950.0, 530.0, 2.5, strong()).unwrap();
        assert_round_trips(&skewed);
    }

    #[test]
    fn strong_distortion_beyond_fold_is_not_invertible_at_corners() {
        let model = hd(1000.0, strong());
        let err = model.unproject(&Point2::new(-0.5, -0.5)).unwrap_err();
        match err {
            CameraError::NotInvertible { u, v, residual_px } => {
                assert_eq!((u, v), (-0.5, -0.5));
                assert!(residual_px > 1e-6);
            }
            other => panic!("unexpected {other}"),
        }
        assert!(err
            .to_string()
            .starts_with("lens model is not invertible at pixel (-0.5, -0.5)"));
        // The centre region still works.
        assert!(model.unproject(&Point2::new(959.5, 539.5)).is_ok());
    }

    #[test]
    fn fold_over_gives_not_invertible_and_no_ghost_projection() {
        // r·(1 − 0.5 r²) peaks at r = 0.816 with distorted radius 0.544.
        let model = hd(
            1000.0,
            Distortion {
                k1: -0.5,
                ..Distortion::default()
            },
        );
        assert_relative_eq!(
            model.max_valid_radius(),
            (2.0f64 / 3.0).sqrt(),
            epsilon = 1e-12
        );
        // Distorted radius 0.7 has no preimage at all.
        let err = model.unproject(&Point2::new(959.5 + 700.0, 539.5));
        assert!(
            matches!(err, Err(CameraError::NotInvertible { .. })),
            "{err:?}"
        );
        // A point at r = 1.2 would land (wrongly) at distorted radius 0.336.
        assert_eq!(model.project(&Vector3::new(1.2, 0.0, 1.0)), None);
        assert!(model.project(&Vector3::new(0.8, 0.0, 1.0)).is_some());
    }

    #[test]
    fn max_valid_radius_cases() {
        assert_eq!(
            hd(1000.0, Distortion::default()).max_valid_radius(),
            f64::INFINITY
        );
        let pincushion = Distortion {
            k1: 0.2,
            k2: 0.05,
            ..Distortion::default()
        };
        assert_eq!(hd(1000.0, pincushion).max_valid_radius(), f64::INFINITY);
        // 1 − 1.05 s + 0.75 s² − 0.21 s³ changes sign between s = 2.25 and 2.4.
        let r = hd(1000.0, strong()).max_valid_radius();
        assert!(r > 2.25f64.sqrt() && r < 2.4f64.sqrt(), "{r}");
        let s = r * r;
        assert!((1.0 - 1.05 * s + 0.75 * s * s - 0.21 * s * s * s).abs() < 1e-12);
    }

    #[test]
    fn projection_matches_opencv_equations_by_hand() {
        let model = CameraModel::new(
            [1280, 720],
            800.0,
            800.0,
            640.0,
            360.0,
            0.0,
            Distortion::from_array([0.1, -0.05, 0.001, -0.002, 0.01]),
        )
        .unwrap();
        // x = 0.3, y = -0.2, r² = 0.13, r⁴ = 0.0169, r⁶ = 0.002197
        // radial = 1 + 0.1·0.13 − 0.05·0.0169 + 0.01·0.002197 = 1.01217697
        // x' = 0.3·1.01217697 + 2·0.001·0.3·(−0.2) − 0.002·(0.13 + 2·0.09) = 0.302913091
        // y' = −0.2·1.01217697 + 0.001·(0.13 + 2·0.04) + 2·(−0.002)·0.3·(−0.2) = −0.201985394
        let p = model.project(&Vector3::new(0.3, -0.2, 1.0)).unwrap();
        assert_relative_eq!(p.x, 640.0 + 800.0 * 0.302913091, epsilon = 1e-9);
        assert_relative_eq!(p.x, 882.3304728, epsilon = 1e-9);
        assert_relative_eq!(p.y, 360.0 + 800.0 * -0.201985394, epsilon = 1e-9);
        assert_relative_eq!(p.y, 198.4116848, epsilon = 1e-9);
        // Depth must not matter: the same direction at Z = 4.
        let q = model.project(&Vector3::new(1.2, -0.8, 4.0)).unwrap();
        assert_relative_eq!((q - p).norm(), 0.0, epsilon = 1e-9);

        // Second case with skew and different fx, fy: K = [[900, 1.5, 600], [0, 950, 400]],
        // k1 = −0.2, k2 = 0.03, p1 = −0.0005, p2 = 0.0008, k3 = 0, point (−0.4, 0.5, 2).
        let model = CameraModel::new(
            [1200, 800],
            900.0,
            950.0,
            600.0,
            400.0,
            1.5,
            Distortion::from_array([-0.2, 0.03, -0.0005, 0.0008, 0.0]),
        )
        .unwrap();
        // x = −0.2, y = 0.25, r² = 0.04 + 0.0625 = 0.1025, r⁴ = 0.01050625
        // radial = 1 − 0.2·0.1025 + 0.03·0.01050625 = 0.9798151875
        // x' = −0.2·0.9798151875 + 2·(−0.0005)·(−0.2)·0.25 + 0.0008·(0.1025 + 0.08)
        //    = −0.1959630375 + 0.00005 + 0.000146 = −0.1957670375
        // y' = 0.25·0.9798151875 − 0.0005·(0.1025 + 0.125) + 2·0.0008·(−0.2)·0.25
        //    = 0.244953796875 − 0.00011375 − 0.00008 = 0.244760046875
        // u = 900·x' + 1.5·y' + 600 = 423.80966631..., v = 950·y' + 400 = 632.52204453...
        let p = model.project(&Vector3::new(-0.4, 0.5, 2.0)).unwrap();
        assert_relative_eq!(
            p.x,
            900.0 * -0.1957670375 + 1.5 * 0.244760046875 + 600.0,
            epsilon = 1e-9
        );
        assert_relative_eq!(p.y, 950.0 * 0.244760046875 + 400.0, epsilon = 1e-9);
    }

    #[test]
    fn projection_matches_opencv_project_points() {
        // Reference pixels computed independently with OpenCV 5.1.0's cv2.projectPoints
        // (rvec = tvec = 0) for these intrinsics and the strong distortion.
        let model = hd(1200.0, strong());
        let cases = [
            ([0.5, -0.35, 1.0], [1491.88920184375, 167.118108709375]),
            ([-1.1, 0.6, 1.0], [26.05956279999998, 1050.0195112000001]),
            ([2.0, 1.0, 3.0], [1636.5329218106995, 878.8497942386831]),
        ];
        for (p, expected) in cases {
            let pixel = model.project(&Vector3::from(p)).unwrap();
            assert_relative_eq!(pixel, Point2::from(expected), epsilon = 1e-9);
        }
        // The brief's hand-computed case, as cv2.projectPoints gives it.
        let model = CameraModel::new(
            [1280, 720],
            800.0,
            800.0,
            640.0,
            360.0,
            0.0,
            Distortion::from_array([0.1, -0.05, 0.001, -0.002, 0.01]),
        )
        .unwrap();
        let pixel = model.project(&Vector3::new(0.3, -0.2, 1.0)).unwrap();
        assert_relative_eq!(
            pixel,
            Point2::new(882.3304727999999, 198.4116848),
            epsilon = 1e-9
        );
    }

    #[test]
    fn jacobians_match_finite_differences() {
        let model =
            CameraModel::new([1920, 1080], 1200.0, 1150.0, 950.0, 530.0, 3.0, strong()).unwrap();
        let h = 1e-6;
        for n in [
            Vector2::new(0.0, 0.0),
            Vector2::new(0.3, -0.2),
            Vector2::new(-0.7, 0.45),
        ] {
            let j = model.distort_jacobian(n);
            for k in 0..2 {
                let mut dn = Vector2::zeros();
                dn[k] = h;
                let fd = (model.distort(n + dn) - model.distort(n - dn)) / (2.0 * h);
                assert_relative_eq!(j.column(k).into_owned(), fd, epsilon = 1e-8);
            }
        }
        for p in [Vector3::new(0.3, -0.2, 1.0), Vector3::new(-3.0, 2.0, 7.5)] {
            let (pixel, j) = model.project_with_jacobian(&p).unwrap();
            assert_eq!(Some(pixel), model.project(&p));
            for k in 0..3 {
                let mut dp = Vector3::zeros();
                dp[k] = h;
                let fd = (model.project(&(p + dp)).unwrap() - model.project(&(p - dp)).unwrap())
                    / (2.0 * h);
                assert_relative_eq!(j.column(k).into_owned(), fd, epsilon = 1e-5);
            }
        }
    }

    #[test]
    fn undistort_inverts_distort() {
        let model = hd(1200.0, strong());
        let n = Vector2::new(0.5, -0.35);
        let back = model.undistort(model.distort(n)).unwrap();
        assert_relative_eq!(back, n, epsilon = 1e-12);
        assert!(matches!(
            model.undistort(Vector2::new(f64::NAN, 0.0)),
            Err(CameraError::NonFinite { .. })
        ));
    }

    #[test]
    fn projection_rejects_points_behind_or_non_finite() {
        let model = hd(1000.0, weak());
        assert_eq!(model.project(&Vector3::new(0.0, 0.0, 0.0)), None);
        assert_eq!(model.project(&Vector3::new(0.1, 0.0, -1.0)), None);
        assert_eq!(model.project(&Vector3::new(f64::NAN, 0.0, 1.0)), None);
        assert_eq!(model.project(&Vector3::new(0.0, 0.0, f64::INFINITY)), None);
        assert!(matches!(
            model.unproject(&Point2::new(f64::NAN, 3.0)),
            Err(CameraError::NonFinite { what: "pixel" })
        ));
        assert_eq!(
            model.project(&Vector3::new(0.0, 0.0, 5.0)),
            Some(Point2::new(959.5, 539.5))
        );
    }

    #[test]
    fn contains_pixel_borders() {
        let model = hd(1000.0, Distortion::default());
        assert!(model.contains_pixel(&Point2::new(-0.5, -0.5)));
        assert!(model.contains_pixel(&Point2::new(1919.5, 1079.5)));
        assert!(!model.contains_pixel(&Point2::new(1919.6, 500.0)));
        assert!(!model.contains_pixel(&Point2::new(500.0, -0.51)));
        assert!(!model.contains_pixel(&Point2::new(f64::NAN, 500.0)));
    }

    #[test]
    fn construction_validates() {
        let d = Distortion::default();
        assert_eq!(
            CameraModel::new([0, 1080], 1.0, 1.0, 0.0, 0.0, 0.0, d),
            Err(CameraError::InvalidImageSize {
                width: 0,
                height: 1080
            })
        );
        let err = CameraModel::new([10, 10], -5.0, 1.0, 0.0, 0.0, 0.0, d).unwrap_err();
        assert_eq!(
            err.to_string(),
            "invalid camera parameter fx = -5: focal lengths must be finite and > 0 pixels"
        );
        assert!(CameraModel::new([10, 10], 1.0, f64::NAN, 0.0, 0.0, 0.0, d).is_err());
        assert!(CameraModel::new([10, 10], 1.0, 1.0, f64::INFINITY, 0.0, 0.0, d).is_err());
        let bad = Distortion { k2: f64::NAN, ..d };
        assert!(matches!(
            CameraModel::new([10, 10], 1.0, 1.0, 0.0, 0.0, 0.0, bad),
            Err(CameraError::InvalidParameter { name: "k2", .. })
        ));
    }

    #[test]
    fn camera_matrix_round_trip_and_checks() {
        let k = Matrix3::new(1000.0, 0.5, 959.5, 0.0, 990.0, 539.5, 0.0, 0.0, 1.0);
        let model = CameraModel::from_matrix([1920, 1080], &k, weak()).unwrap();
        assert_eq!(model.camera_matrix(), k);
        assert_eq!((model.fx(), model.fy(), model.skew()), (1000.0, 990.0, 0.5));
        assert_eq!((model.cx(), model.cy()), (959.5, 539.5));
        let mut scaled = k;
        scaled[(2, 2)] = 2.0;
        assert_eq!(
            CameraModel::from_matrix([1920, 1080], &scaled, weak()),
            Err(CameraError::InvalidCameraMatrix {
                row: 2,
                col: 2,
                value: 2.0,
                expected: 1.0
            })
        );
        let mut nan = k;
        nan[(1, 0)] = f64::NAN;
        assert!(CameraModel::from_matrix([1920, 1080], &nan, weak()).is_err());
    }

    #[test]
    fn distortion_arrays() {
        let d = Distortion::from_array([1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!((d.k1, d.k2, d.p1, d.p2, d.k3), (1.0, 2.0, 3.0, 4.0, 5.0));
        assert_eq!(d.to_array(), [1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(
            Distortion::from_slice(&[1.0, 2.0, 3.0, 4.0]).unwrap().k3,
            0.0
        );
        let err = Distortion::from_slice(&[0.0; 8]).unwrap_err();
        assert!(err
            .to_string()
            .starts_with("only the 5-coefficient model k1,k2,p1,p2,k3 is supported"));
        assert!(err.to_string().ends_with("got 8"));
    }
}
