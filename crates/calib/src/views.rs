//! `views.json`: planar-target observations, optionally GPS-tagged (docs/formats.md).
//!
//! Target frame: origin at inner corner (row 0, col 0), x along the columns, y along the rows,
//! z = x × y, metres. `corners` are listed row by row (row 0: col 0..cols−1, then row 1, ...).
//! `antenna_offset` is the GPS antenna's position in that frame.
//!
//! Everything is validated where it enters: a wrong corner count, a NaN, a non-positive square
//! size, duplicate view ids, fewer than three views or an unknown pattern is an error naming the
//! file, the item and the reason.

use std::collections::HashSet;
use std::path::Path;

use nalgebra::{Point2, Point3};
use serde::{Deserialize, Serialize};

/// Minimum number of views Zhang's method needs for a full K (two homographies give four
/// constraints on the five unknowns of ω; three give six).
pub const MIN_VIEWS: usize = 3;

/// A position measured by GPS (or surveyed): geodetic in a geographic `gps_crs`, or
/// projected coordinates in a projected one.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(
    untagged,
    expecting = "a position: {\"x\", \"y\", \"z\"} in metres (projected gps_crs) or \
                 {\"lat\", \"lon\", \"h\"} in degrees and metres (geographic gps_crs)"
)]
pub enum GpsPosition {
    /// Latitude and longitude in degrees, height in metres (ellipsoidal for EPSG:4979).
    Geodetic {
        /// Latitude, degrees north.
        lat: f64,
        /// Longitude, degrees east.
        lon: f64,
        /// Height, metres.
        h: f64,
    },
    /// Easting, northing, height in metres.
    Projected {
        /// Easting.
        x: f64,
        /// Northing.
        y: f64,
        /// Height.
        z: f64,
    },
}

impl GpsPosition {
    /// The coordinates in the traditional GIS axis order of `gps_crs`: (lon, lat, h) or
    /// (x, y, z).
    pub fn gis_order(&self) -> [f64; 3] {
        match *self {
            GpsPosition::Geodetic { lat, lon, h } => [lon, lat, h],
            GpsPosition::Projected { x, y, z } => [x, y, z],
        }
    }
}

/// The planar calibration target.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Target {
    /// Only `"chessboard"` for now.
    pub pattern: String,
    /// Inner corners `[cols, rows]` (OpenCV's pattern size).
    pub inner_corners: [usize; 2],
    /// Side of a square, metres.
    pub square_size: f64,
    /// GPS antenna position in the target frame, metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub antenna_offset: Option<[f64; 3]>,
}

impl Target {
    /// Number of inner corners.
    pub fn corner_count(&self) -> usize {
        self.inner_corners[0] * self.inner_corners[1]
    }

    /// The inner corners in the target frame (z = 0), in the order of `corners`.
    pub fn object_points(&self) -> Vec<Point3<f64>> {
        let [cols, rows] = self.inner_corners;
        (0..rows)
            .flat_map(|r| (0..cols).map(move |c| (r, c)))
            .map(|(r, c)| {
                Point3::new(
                    c as f64 * self.square_size,
                    r as f64 * self.square_size,
                    0.0,
                )
            })
            .collect()
    }
}

/// One photograph of the target.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct View {
    /// Identifier, unique in the file.
    pub id: String,
    /// Image file, relative to the views.json folder.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image: Option<String>,
    /// Antenna position measured when the photo was taken.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub antenna: Option<GpsPosition>,
    /// Detected inner corners `[u, v]` in pixels, row by row.
    pub corners: Vec<[f64; 2]>,
}

impl View {
    /// The corners as points.
    pub fn image_points(&self) -> Vec<Point2<f64>> {
        self.corners
            .iter()
            .map(|c| Point2::new(c[0], c[1]))
            .collect()
    }
}

/// A whole `views.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewsFile {
    /// `[width, height]` of the photos, pixels.
    pub image_size: [u32; 2],
    /// The target.
    pub target: Target,
    /// CRS of the GPS positions (default EPSG:4979, WGS 84 with ellipsoidal heights).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gps_crs: Option<String>,
    /// The camera's own GPS position.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_position: Option<GpsPosition>,
    /// Standard deviation of each GPS coordinate, metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gps_sigma_m: Option<f64>,
    /// The photographs.
    pub views: Vec<View>,
}

/// A `views.json` that cannot be used: the file, the item and the reason.
#[derive(Debug, thiserror::Error)]
pub enum ViewsError {
    /// The file could not be read.
    #[error("cannot read views file '{file}': {source}")]
    Read {
        /// The file.
        file: String,
        /// Why.
        source: std::io::Error,
    },
    /// Not valid JSON of the expected shape.
    #[error("views file '{file}': {message}")]
    Syntax {
        /// The file.
        file: String,
        /// serde's message with line and column.
        message: String,
    },
    /// Valid JSON, unusable content.
    #[error("views file '{file}': {item}: {reason}")]
    Invalid {
        /// The file.
        file: String,
        /// Which item, e.g. `views[3] "img_0004".corners`.
        item: String,
        /// What is wrong and what to do.
        reason: String,
    },
    /// The file could not be written.
    #[error("cannot write views file '{file}': {source}")]
    Write {
        /// The file.
        file: String,
        /// Why.
        source: std::io::Error,
    },
}

impl ViewsFile {
    /// Reads and validates a `views.json`.
    pub fn read(path: &Path) -> Result<ViewsFile, ViewsError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ViewsError::Read {
            file: file.clone(),
            source,
        })?;
        ViewsFile::from_json_str(&text, &file)
    }

    /// Parses and validates `views.json` text; `file` names the source in errors.
    pub fn from_json_str(text: &str, file: &str) -> Result<ViewsFile, ViewsError> {
        let views: ViewsFile = serde_json::from_str(text).map_err(|e| ViewsError::Syntax {
            file: file.to_string(),
            message: e.to_string(),
        })?;
        views.validate(file)?;
        Ok(views)
    }

    /// Writes the file atomically, pretty-printed.
    pub fn write(&self, path: &Path) -> Result<(), ViewsError> {
        let text = serde_json::to_string_pretty(self).expect("views serialise to JSON");
        sitecast_output::write_bytes(path, text.as_bytes()).map_err(|source| ViewsError::Write {
            file: path.display().to_string(),
            source,
        })
    }

    /// Checks the numeric contract and the shapes; `file` names the source in errors.
    pub fn validate(&self, file: &str) -> Result<(), ViewsError> {
        let invalid = |item: String, reason: String| ViewsError::Invalid {
            file: file.to_string(),
            item,
            reason,
        };
        let [w, h] = self.image_size;
        if w == 0 || h == 0 {
            return Err(invalid(
                "image_size".into(),
                format!("must be positive, got [{w}, {h}]"),
            ));
        }
        let t = &self.target;
        if t.pattern != "chessboard" {
            return Err(invalid(
                "target.pattern".into(),
                format!(
                    "unsupported pattern \"{}\"; only \"chessboard\" is supported",
                    t.pattern
                ),
            ));
        }
        let [cols, rows] = t.inner_corners;
        if cols < 2 || rows < 2 {
            return Err(invalid(
                "target.inner_corners".into(),
                format!("needs at least 2×2 inner corners, got [{cols}, {rows}]"),
            ));
        }
        if !(t.square_size.is_finite() && t.square_size > 0.0) {
            return Err(invalid(
                "target.square_size".into(),
                format!("must be a positive length in metres, got {}", t.square_size),
            ));
        }
        if let Some(o) = t.antenna_offset {
            if o.iter().any(|v| !v.is_finite()) {
                return Err(invalid(
                    "target.antenna_offset".into(),
                    "must be finite".into(),
                ));
            }
        }
        if let Some(s) = self.gps_sigma_m {
            if !(s.is_finite() && s > 0.0) {
                return Err(invalid(
                    "gps_sigma_m".into(),
                    format!("must be a positive length in metres, got {s}"),
                ));
            }
        }
        if let Some(p) = &self.camera_position {
            check_position(p).map_err(|r| invalid("camera_position".into(), r))?;
        }
        if self.views.len() < MIN_VIEWS {
            return Err(invalid(
                "views".into(),
                format!(
                    "{} view(s) given; calibration needs at least {MIN_VIEWS} views of the target \
                     in different orientations (30 or more across the whole image is better)",
                    self.views.len()
                ),
            ));
        }
        let mut ids = HashSet::new();
        let expected = t.corner_count();
        // Corners may lie a little outside the image (sub-pixel detections at the border).
        let margin = 0.5;
        for (i, v) in self.views.iter().enumerate() {
            let item = |what: &str| format!("views[{i}] \"{}\"{what}", v.id);
            if !ids.insert(v.id.as_str()) {
                return Err(invalid(item(".id"), "duplicate view id".into()));
            }
            if v.corners.len() != expected {
                return Err(invalid(
                    item(".corners"),
                    format!(
                        "{} corners given, the {cols}×{rows} target has {expected} \
                         (listed row by row)",
                        v.corners.len()
                    ),
                ));
            }
            for (k, c) in v.corners.iter().enumerate() {
                let inside = c[0] >= -margin
                    && c[0] <= w as f64 - 1.0 + margin
                    && c[1] >= -margin
                    && c[1] <= h as f64 - 1.0 + margin;
                if !(c[0].is_finite() && c[1].is_finite() && inside) {
                    return Err(invalid(
                        item(&format!(".corners[{k}]")),
                        format!("[{}, {}] is not a pixel of the {w}×{h} image", c[0], c[1]),
                    ));
                }
            }
            if let Some(p) = &v.antenna {
                check_position(p).map_err(|r| invalid(item(".antenna"), r))?;
            }
        }
        Ok(())
    }

    /// Whether every view carries an antenna position (needed by the georeferenced pose).
    pub fn all_views_have_antennas(&self) -> bool {
        self.views.iter().all(|v| v.antenna.is_some())
    }
}

fn check_position(p: &GpsPosition) -> Result<(), String> {
    let c = p.gis_order();
    if c.iter().any(|v| !v.is_finite()) {
        return Err(format!("coordinates must be finite, got {c:?}"));
    }
    if let GpsPosition::Geodetic { lat, lon, .. } = *p {
        if !(-90.0..=90.0).contains(&lat) || !(-180.0..=360.0).contains(&lon) {
            return Err(format!("lat {lat}, lon {lon} is not a geographic position"));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(views: usize, corners: usize) -> String {
        let corner_list: Vec<String> = (0..corners)
            .map(|k| format!("[{}, 10.5]", 10 + k))
            .collect();
        let view_list: Vec<String> = (0..views)
            .map(|i| {
                format!(
                    r#"{{"id": "img_{i}", "image": "img_{i}.png",
                        "antenna": {{"lat": 48.77, "lon": 2.01, "h": 170.2}},
                        "corners": [{}]}}"#,
                    corner_list.join(", ")
                )
            })
            .collect();
        format!(
            r#"{{"image_size": [1920, 1080],
                "target": {{"pattern": "chessboard", "inner_corners": [8, 6], "square_size": 0.15,
                           "antenna_offset": [0.6, -0.25, -0.05]}},
                "gps_crs": "EPSG:4979",
                "camera_position": {{"lat": 48.77, "lon": 2.01, "h": 178.4}},
                "gps_sigma_m": 0.02,
                "extra_key": true,
                "views": [{}]}}"#,
            view_list.join(", ")
        )
    }

    #[test]
    fn the_documented_shape_is_accepted() {
        let v = ViewsFile::from_json_str(&sample(3, 48), "v.json").unwrap();
        assert_eq!(v.target.corner_count(), 48);
        assert_eq!(
            v.views[0].antenna.unwrap().gis_order(),
            [2.01, 48.77, 170.2]
        );
        let pts = v.target.object_points();
        assert_eq!(pts[1], Point3::new(0.15, 0.0, 0.0));
        assert_eq!(pts[8], Point3::new(0.0, 0.15, 0.0));
        assert!(v.all_views_have_antennas());
    }

    #[test]
    fn projected_positions_are_accepted() {
        let text = sample(3, 48).replace(
            r#""camera_position": {"lat": 48.77, "lon": 2.01, "h": 178.4}"#,
            r#""camera_position": {"x": 628000.0, "y": 6848000.0, "z": 172.0}"#,
        );
        let v = ViewsFile::from_json_str(&text, "v.json").unwrap();
        assert_eq!(
            v.camera_position.unwrap().gis_order(),
            [628000.0, 6848000.0, 172.0]
        );
    }

    #[test]
    fn bad_inputs_name_the_file_item_and_reason() {
        let cases = [
            (sample(3, 47), "views[0] \"img_0\".corners", "47 corners"),
            (sample(2, 48), "views", "at least 3 views"),
            (
                sample(3, 48).replace("0.15,", "-0.15,"),
                "target.square_size",
                "positive",
            ),
            (
                sample(3, 48).replace("chessboard", "charuco"),
                "target.pattern",
                "charuco",
            ),
            (
                sample(3, 48).replace("[10, 10.5]", "[10, 1e999]"),
                "",
                "views file 'v.json'",
            ),
            (
                sample(3, 48).replace("[10, 10.5]", "[-40, 10.5]"),
                "corners[0]",
                "not a pixel",
            ),
            (
                sample(3, 48).replace("\"id\": \"img_1\"", "\"id\": \"img_0\""),
                "img_0\".id",
                "duplicate",
            ),
            (
                sample(3, 48).replace("0.02", "0"),
                "gps_sigma_m",
                "positive",
            ),
            (
                sample(3, 48).replace(
                    "\"lat\": 48.77, \"lon\": 2.01, \"h\": 178.4",
                    "\"lat\": 148.77, \"lon\": 2.01, \"h\": 178.4",
                ),
                "camera_position",
                "not a geographic",
            ),
        ];
        for (text, item, reason) in cases {
            let err = ViewsFile::from_json_str(&text, "v.json")
                .unwrap_err()
                .to_string();
            assert!(
                err.contains("v.json") && err.contains(item) && err.contains(reason),
                "{err}"
            );
        }
    }

    #[test]
    fn write_read_round_trip() {
        let v = ViewsFile::from_json_str(&sample(3, 48), "v.json").unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("views.json");
        v.write(&path).unwrap();
        assert_eq!(ViewsFile::read(&path).unwrap(), v);
    }
}
