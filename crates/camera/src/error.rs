//! Errors of the camera model and of poses (file errors live in [`crate::file`]).

use thiserror::Error;

/// What is wrong with a camera model, a pose, or an input to them.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CameraError {
    /// The image has a zero dimension.
    #[error(
        "invalid image size {width}x{height} px: width and height must both be at least 1 pixel"
    )]
    InvalidImageSize {
        /// Image width in pixels.
        width: u32,
        /// Image height in pixels.
        height: u32,
    },

    /// An intrinsic or distortion parameter is out of range.
    #[error("invalid camera parameter {name} = {}: {reason}", crate::number::Compact(*value, None))]
    InvalidParameter {
        /// Parameter name: `fx`, `fy`, `cx`, `cy`, `skew`, `k1`, `k2`, `p1`, `p2` or `k3`.
        name: &'static str,
        /// The rejected value.
        value: f64,
        /// Why it was rejected and what is accepted.
        reason: &'static str,
    },

    /// A camera matrix entry that must be a fixed constant is not.
    #[error(
        "invalid camera matrix: K[{row}][{col}] = {value}, expected {expected}; \
         K must have the form [[fx, skew, cx], [0, fy, cy], [0, 0, 1]]"
    )]
    InvalidCameraMatrix {
        /// Row index (0-based).
        row: usize,
        /// Column index (0-based).
        col: usize,
        /// The value found.
        value: f64,
        /// The value required there.
        expected: f64,
    },

    /// A distortion vector with a coefficient count other than 4 or 5.
    #[error(
        "only the 5-coefficient model k1,k2,p1,p2,k3 is supported \
         (4 coefficients are read as k3 = 0); got {count}"
    )]
    UnsupportedDistortion {
        /// Number of coefficients given.
        count: usize,
    },

    /// A rotation matrix is not a proper rotation.
    #[error(
        "invalid rotation matrix: {reason}; give an orthonormal matrix with determinant +1 \
         (tolerance 1e-6)"
    )]
    InvalidRotation {
        /// What the check found.
        reason: String,
    },

    /// An input coordinate is NaN or infinite.
    #[error("{what} has a non-finite coordinate (NaN or infinity); pass finite numbers")]
    NonFinite {
        /// Which input it was.
        what: &'static str,
    },

    /// The distortion cannot be inverted at this pixel: no undistorted point inside the
    /// lens model's valid region maps onto it to within 1e-6 px.
    #[error(
        "lens model is not invertible at pixel ({u}, {v}): best reprojection residual \
         {residual_px} px exceeds 1e-6 px, because the distortion polynomial folds over \
         before reaching this pixel; restrict to the calibrated image area or check the \
         distortion coefficients"
    )]
    NotInvertible {
        /// Pixel column.
        u: f64,
        /// Pixel row.
        v: f64,
        /// Smallest residual reached, in pixels.
        residual_px: f64,
    },
}
