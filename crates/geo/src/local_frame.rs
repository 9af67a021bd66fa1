//! Local f64 origins for geometry in large projected coordinates.
//!
//! Projected coordinates are big: Lambert-93 northings are ≈ 6.8·10⁶ m, where
//! an `f32` (24-bit mantissa) has a spacing of 0.5 m. A [`LocalFrame`]
//! subtracts an `f64` origin (and optionally rotates the axes) **in f64**
//! before anything is narrowed to `f32`, so GPU/mesh code works with small
//! numbers.
//!
//! Error bound: a local coordinate of magnitude `r` metres rounds to `f32`
//! with an error of at most `r · 2⁻²⁴` per axis (half an ulp, relative
//! `2⁻²⁴ ≈ 6·10⁻⁸`). 1 mm therefore holds up to `r ≈ 16.7 km` from the
//! origin; at 2.3 km it is ≈ 0.14 mm.

use nalgebra::{Point3, Rotation3, Vector3};

/// An f64 origin plus a world → local rotation (identity by default).
///
/// `local = R · (world − origin)`, `world = origin + Rᵀ · local`.
#[derive(Debug, Clone, PartialEq)]
pub struct LocalFrame {
    origin: Point3<f64>,
    world_to_local: Rotation3<f64>,
}

impl LocalFrame {
    /// Frame with axes parallel to the world axes, at `origin` (world coordinates, m).
    pub fn at(origin: Point3<f64>) -> Self {
        LocalFrame {
            origin,
            world_to_local: Rotation3::identity(),
        }
    }

    /// Frame at `origin` whose axes are given by the world → local rotation.
    pub fn with_axes(origin: Point3<f64>, rotation_world_to_local: Rotation3<f64>) -> Self {
        LocalFrame {
            origin,
            world_to_local: rotation_world_to_local,
        }
    }

    /// The origin in world coordinates.
    pub fn origin(&self) -> &Point3<f64> {
        &self.origin
    }

    /// The world → local rotation.
    pub fn rotation_world_to_local(&self) -> &Rotation3<f64> {
        &self.world_to_local
    }

    /// World point → local vector (f64, metres).
    pub fn to_local(&self, p_world: &Point3<f64>) -> Vector3<f64> {
        self.world_to_local * (p_world - self.origin)
    }

    /// World point → local coordinates narrowed to `f32` (after the f64 shift).
    pub fn to_local_f32(&self, p_world: &Point3<f64>) -> [f32; 3] {
        let v = self.to_local(p_world);
        [v.x as f32, v.y as f32, v.z as f32]
    }

    /// Local vector (f64) → world point.
    pub fn to_world(&self, p_local: &Vector3<f64>) -> Point3<f64> {
        self.origin + self.world_to_local.inverse() * p_local
    }

    /// Local `f32` coordinates → world point (widened to f64 before the shift).
    pub fn to_world_f32(&self, p: [f32; 3]) -> Point3<f64> {
        self.to_world(&Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64))
    }

    /// World vector (direction) → local vector (rotation only).
    pub fn vector_to_local(&self, v_world: &Vector3<f64>) -> Vector3<f64> {
        self.world_to_local * v_world
    }

    /// Local vector (direction) → world vector (rotation only).
    pub fn vector_to_world(&self, v_local: &Vector3<f64>) -> Vector3<f64> {
        self.world_to_local.inverse() * v_local
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;

    #[test]
    fn lambert93_magnitudes_survive_f32() {
        let origin = Point3::new(651_234.567, 6_861_987.654, 123.4);
        let frame = LocalFrame::at(origin);
        // 2.345 km away.
        let d = Vector3::new(1_500.123, -1_802.456, 12.789);
        let d = d * (2_345.0 / d.norm());
        let p = origin + d;
        let back = frame.to_world_f32(frame.to_local_f32(&p));
        let err = (back - p).norm();
        assert!(err < 1e-3, "error {err} m");
        // Bound from the module docs: r·2⁻²⁴ per axis.
        let bound = 2_345.0 * 2f64.powi(-24) * 3f64.sqrt();
        assert!(err <= bound, "error {err} > bound {bound}");

        // Without the frame, f32 of the raw coordinate loses ~0.5 m.
        let naive = Point3::new(p.x as f32 as f64, p.y as f32 as f64, p.z as f32 as f64);
        let naive_err = (naive - p).norm();
        assert!(naive_err > 0.05, "naive error {naive_err}");
        assert!((p.y as f32 as f64 - p.y).abs() <= 0.25 + 1e-9);
        // The f32 spacing at a Lambert-93 northing is 0.5 m.
        let y32 = p.y as f32;
        assert_eq!(f32::from_bits(y32.to_bits() + 1) - y32, 0.5);
    }

    #[test]
    fn rotated_frame_round_trip() {
        let origin = Point3::new(700_000.0, 6_600_000.0, 50.0);
        let rot = Rotation3::from_euler_angles(0.1, -0.2, 0.7);
        let frame = LocalFrame::with_axes(origin, rot);
        let p = Point3::new(700_100.0, 6_600_250.0, 80.0);
        let l = frame.to_local(&p);
        assert_abs_diff_eq!(l.norm(), (p - origin).norm(), epsilon = 1e-9);
        assert_abs_diff_eq!(frame.to_world(&l), p, epsilon = 1e-9);
        let v = Vector3::new(1.0, 2.0, 3.0);
        assert_abs_diff_eq!(
            frame.vector_to_world(&frame.vector_to_local(&v)),
            v,
            epsilon = 1e-12
        );
        assert_eq!(frame.origin(), &origin);
    }
}
