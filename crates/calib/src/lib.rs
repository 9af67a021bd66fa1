//! Camera calibration for sitecast: intrinsics with lens distortion from planar-target
//! observations (Zhang's method refined by Levenberg–Marquardt), the camera's absolute pose in
//! a geographic CRS from GPS-tagged target positions, resection from ground control points,
//! and chessboard detection in photos.
//!
//! ```
//! use sitecast_calib::views::ViewsFile;
//!
//! let text = r#"{"image_size": [640, 480],
//!   "target": {"pattern": "chessboard", "inner_corners": [3, 2], "square_size": 0.1},
//!   "views": [
//!     {"id": "a", "corners": [[10,10],[20,10],[30,10],[10,20],[20,20],[30,20]]},
//!     {"id": "b", "corners": [[11,10],[21,10],[31,10],[11,20],[21,20],[31,20]]},
//!     {"id": "c", "corners": [[12,10],[22,10],[32,10],[12,20],[22,20],[32,20]]}]}"#;
//! let views = ViewsFile::from_json_str(text, "views.json").unwrap();
//! assert_eq!(views.target.object_points().len(), 6);
//! ```

pub mod consensus;
pub mod detect;
pub mod error;
pub mod georef;
pub mod intrinsics;
pub mod lm;
pub mod pnp;
pub mod projection;
pub mod registration;
pub mod report;
pub mod views;
pub mod zhang;
