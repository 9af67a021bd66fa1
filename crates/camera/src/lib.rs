//! Camera model, pose and camera files for sitecast.
//!
//! * [`CameraModel`] ([`model`]): pinhole intrinsics with OpenCV's 5-coefficient lens
//!   distortion (k1, k2, p1, p2, k3), projection, and a Newton-based inverse that reports
//!   where the lens model cannot be inverted instead of returning a wrong ray.
//! * [`Pose`] ([`pose`]): the camera's orientation and centre in the site's projected CRS
//!   (x east, y north, z up, metres), with the yaw/pitch/roll convention.
//! * [`CameraFile`] ([`file`](mod@file)): sitecast's `camera.json` (intrinsics, georeferenced pose,
//!   extra keys preserved) and OpenCV FileStorage YAML ([`opencv_yaml`], intrinsics only),
//!   written atomically.
//!
//! All conventions are OpenCV's: camera x right, y down, z forward; the centre of pixel
//! (0, 0) is at u = v = 0, so a `w`×`h` image spans [−0.5, w − 0.5] × [−0.5, h − 0.5].
//!
//! ```
//! use sitecast_camera::nalgebra::{Point3, Vector3};
//! use sitecast_camera::{CameraFile, CameraModel, Distortion, Pose};
//!
//! let model = CameraModel::new(
//!     [1920, 1080],
//!     1000.0, 1000.0, // fx, fy (pixels)
//!     959.5, 539.5,   // cx, cy: the image centre
//!     0.0,            // skew
//!     Distortion { k1: -0.1, k2: 0.01, ..Distortion::default() },
//! )?;
//! // Camera at Lambert-93 coordinates, 150 m high, looking due east, level.
//! let pose = Pose::from_yaw_pitch_roll_deg(90.0, 0.0, 0.0, Point3::new(650_000.0, 6_860_000.0, 150.0));
//!
//! // A target 100 m east and 10 m lower appears straight below the image centre.
//! let target = Point3::new(650_100.0, 6_860_000.0, 140.0);
//! let pixel = model.project(&pose.world_to_camera(&target)).expect("in front of the camera");
//! assert!((pixel.x - 959.5).abs() < 1e-9 && pixel.y > 539.5);
//!
//! // Back to a world ray through that pixel.
//! let ray = pose.ray_to_world(&model.unproject(&pixel)?.into_inner());
//! assert!((ray - Vector3::new(100.0, 0.0, -10.0).normalize()).norm() < 1e-9);
//!
//! // camera.json round trip (no pose here).
//! let file = CameraFile { model, pose: None, extra: Default::default() };
//! let text = file.to_json_string();
//! assert_eq!(CameraFile::from_json_str(&text, "example.json")?, file);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod error;
pub mod file;
pub mod model;
pub mod number;
pub mod opencv_yaml;
pub mod pose;

pub use error::CameraError;
pub use file::{CameraFile, CameraFileError, FileFormat, GeoPose};
pub use model::{CameraModel, Distortion};
pub use pose::Pose;

/// The nalgebra version used in this API, so dependants need not pin it separately.
pub use nalgebra;
