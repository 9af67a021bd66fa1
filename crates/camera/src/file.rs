//! Camera files: sitecast's `camera.json` (intrinsics, optional georeferenced pose and
//! tool-specific extra keys) and OpenCV FileStorage YAML (intrinsics only).
//!
//! # camera.json
//!
//! ```json
//! {
//!   "image_size": [1920, 1080],
//!   "camera_matrix": [
//!     [1000.0, 0.0, 959.5],
//!     [0.0, 1000.0, 539.5],
//!     [0.0, 0.0, 1.0]
//!   ],
//!   "dist_coeffs": [-0.1, 0.01, 0.0, 0.0, 0.0],
//!   "pose": {
//!     "crs": "EPSG:2154",
//!     "vertical_reference": "EPSG:5720 (NGF-IGN69)",
//!     "position": [650000.0, 6860000.0, 150.0],
//!     "rotation_world_to_camera": [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]],
//!     "yaw_pitch_roll_deg": [0.0, 0.0, 0.0]
//!   },
//!   "calibration": { "rms_px": 0.31 }
//! }
//! ```
//!
//! * `image_size`: `[width, height]` in pixels; `camera_matrix`: K, 3 rows of 3 (pixels);
//!   `dist_coeffs`: OpenCV order `[k1, k2, p1, p2, k3]`, or 4 entries meaning k3 = 0.
//!   Conventions are OpenCV's (see [`crate::model`]).
//! * `pose` (optional): `crs` of the world frame, optional `vertical_reference` (e.g.
//!   `"EPSG:5720 (NGF-IGN69)"` or `"ellipsoidal"`), `position` = camera centre in that
//!   CRS (metres), and the orientation as `rotation_world_to_camera` (3 rows) and/or
//!   `yaw_pitch_roll_deg` (see [`crate::pose`]). When both are given the rotation matrix
//!   is authoritative and the angles must agree with it within 1e-4°.
//! * Every other top-level key is kept in [`CameraFile::extra`] and written back
//!   unchanged, so later tools can add their own data.
//!
//! Numbers are written in shortest round-trip form and parsed with correct rounding, so a
//! write/read cycle reproduces every value bit for bit. Writes are atomic: the file is
//! written to a temporary file in the target's directory and renamed over the target, so
//! no partial file ever appears under the target name.

use std::fmt;
use std::fs;
use std::io;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Point3};
use serde_json::{Map, Value};
use thiserror::Error;

use crate::{opencv_yaml, CameraModel, Distortion, Pose};

/// Which kind of camera file an error is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FileFormat {
    /// sitecast's `camera.json`.
    Json,
    /// OpenCV FileStorage YAML.
    OpenCvYaml,
}

impl fmt::Display for FileFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Json => "camera.json",
            Self::OpenCvYaml => "OpenCV YAML",
        })
    }
}

/// What went wrong reading or writing a camera file. Messages name the file and, for
/// content errors, the key.
#[derive(Debug, Error)]
pub enum CameraFileError {
    /// The file could not be read.
    #[error("cannot read camera file '{}': {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: io::Error,
    },
    /// The file could not be written; the previous file, if any, is untouched.
    #[error("cannot write camera file '{}': {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: io::Error,
    },
    /// The text is not valid JSON, or not the YAML subset OpenCV writes.
    #[error("{format} '{file}': {message}")]
    Syntax {
        /// Format being parsed.
        format: FileFormat,
        /// File name (or the `source` string given to the parser).
        file: String,
        /// 1-based line of the error.
        line: usize,
        /// What is wrong, with its location.
        message: String,
    },
    /// A key is missing or has an invalid value.
    #[error("{format} '{file}': key \"{key}\": {message}")]
    Invalid {
        /// Format being parsed.
        format: FileFormat,
        /// File name (or the `source` string given to the parser).
        file: String,
        /// The offending key; nested keys as `pose.position`.
        key: String,
        /// What is wrong and what is expected.
        message: String,
    },
    /// [`CameraFile::read`] / [`CameraFile::write`] cannot tell the format.
    #[error(
        "cannot tell the format of camera file '{}' from its extension: use .json for \
         camera.json or .yml / .yaml for OpenCV FileStorage YAML",
        path.display()
    )]
    UnknownExtension {
        /// The file.
        path: PathBuf,
    },
}

/// A camera pose tied to a coordinate reference system.
#[derive(Debug, Clone, PartialEq)]
pub struct GeoPose {
    /// CRS of the world frame, e.g. `"EPSG:2154"`; x east, y north, in metres.
    pub crs: String,
    /// Reference of the heights (z), e.g. `"EPSG:5720 (NGF-IGN69)"` or `"ellipsoidal"`.
    pub vertical_reference: Option<String>,
    /// The pose in that CRS.
    pub pose: Pose,
}

/// Contents of a camera file.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraFile {
    /// Intrinsics and distortion.
    pub model: CameraModel,
    /// Georeferenced pose, if known.
    pub pose: Option<GeoPose>,
    /// Every other top-level key of camera.json, preserved across read/write. Entries
    /// named like a reserved key (`image_size`, `camera_matrix`, `dist_coeffs`, `pose`)
    /// are not written: the typed fields take precedence.
    pub extra: Map<String, Value>,
}

const RESERVED_KEYS: [&str; 4] = ["image_size", "camera_matrix", "dist_coeffs", "pose"];
const POSE_KEYS: [&str; 5] = [
    "crs",
    "vertical_reference",
    "position",
    "rotation_world_to_camera",
    "yaw_pitch_roll_deg",
];
/// Allowed disagreement between `yaw_pitch_roll_deg` and `rotation_world_to_camera`.
const YPR_TOLERANCE_DEG: f64 = 1e-4;

impl CameraFile {
    /// Reads a camera file, choosing the format by extension: `.json` for camera.json,
    /// `.yml` / `.yaml` for OpenCV YAML (case-insensitive).
    pub fn read(path: &Path) -> Result<Self, CameraFileError> {
        match FileFormat::of_path(path)? {
            FileFormat::Json => Self::read_json(path),
            FileFormat::OpenCvYaml => Self::read_opencv_yaml(path),
        }
    }

    /// Writes a camera file, choosing the format by extension as [`CameraFile::read`]
    /// does. OpenCV YAML holds the intrinsics only.
    pub fn write(&self, path: &Path) -> Result<(), CameraFileError> {
        match FileFormat::of_path(path)? {
            FileFormat::Json => self.write_json(path),
            FileFormat::OpenCvYaml => self.write_opencv_yaml(path),
        }
    }

    /// Reads a camera.json file.
    pub fn read_json(path: &Path) -> Result<Self, CameraFileError> {
        Self::from_json_str(&read_text(path)?, &path.display().to_string())
    }

    /// Parses camera.json text; `source` names it in error messages (usually the path).
    pub fn from_json_str(s: &str, source: &str) -> Result<Self, CameraFileError> {
        let ctx = Json { file: source };
        let value: Value = serde_json::from_str(s).map_err(|e| CameraFileError::Syntax {
            format: FileFormat::Json,
            file: source.to_owned(),
            line: e.line(),
            message: format!("invalid JSON: {e}"),
        })?;
        let Value::Object(mut obj) = value else {
            return Err(ctx.invalid(
                "(document)",
                format!("expected a JSON object, got {}", describe(&value)),
            ));
        };
        let mut take = |key: &str| {
            obj.remove(key).ok_or_else(|| {
                ctx.invalid(
                    key,
                    "missing; camera.json needs image_size, camera_matrix and dist_coeffs",
                )
            })
        };
        let image_size = ctx.image_size(&take("image_size")?)?;
        let k = ctx.matrix3("camera_matrix", &take("camera_matrix")?)?;
        let distortion = ctx.distortion(&take("dist_coeffs")?)?;
        // Image size and coefficients are validated above, so what is left is about K.
        let model = CameraModel::from_matrix(image_size, &k, distortion)
            .map_err(|e| ctx.invalid("camera_matrix", e.to_string()))?;
        let pose = obj.remove("pose").map(|v| ctx.geo_pose(&v)).transpose()?;
        Ok(Self {
            model,
            pose,
            extra: obj,
        })
    }

    /// Writes camera.json atomically (temporary file + rename in the same directory).
    pub fn write_json(&self, path: &Path) -> Result<(), CameraFileError> {
        atomic_write(path, self.to_json_string().as_bytes())
    }

    /// Renders camera.json: pretty-printed, known keys first, numbers in shortest
    /// round-trip form. Non-finite numbers (only possible in a [`Pose`] built by hand)
    /// are written as `null`, which reading rejects.
    pub fn to_json_string(&self) -> String {
        let m = &self.model;
        let mut fields = vec![
            (
                "image_size".to_owned(),
                format!("[{}, {}]", m.width(), m.height()),
            ),
            (
                "camera_matrix".to_owned(),
                json_matrix(&m.camera_matrix(), "  "),
            ),
            (
                "dist_coeffs".to_owned(),
                json_array(&m.distortion().to_array()),
            ),
        ];
        if let Some(geo) = &self.pose {
            fields.push(("pose".to_owned(), json_pose(geo)));
        }
        for (key, value) in &self.extra {
            if !RESERVED_KEYS.contains(&key.as_str()) {
                // `{:#}` pretty-prints with two-space indentation; shift it one level.
                fields.push((key.clone(), format!("{value:#}").replace('\n', "\n  ")));
            }
        }
        json_object(&fields, "")
    }

    /// Reads an OpenCV FileStorage YAML file (intrinsics only: `pose` is `None`, `extra`
    /// empty). See [`crate::opencv_yaml`] for the accepted layout.
    pub fn read_opencv_yaml(path: &Path) -> Result<Self, CameraFileError> {
        Self::from_opencv_yaml_str(&read_text(path)?, &path.display().to_string())
    }

    /// Parses OpenCV FileStorage YAML text; `source` names it in error messages.
    pub fn from_opencv_yaml_str(s: &str, source: &str) -> Result<Self, CameraFileError> {
        Ok(Self {
            model: opencv_yaml::parse(s, source)?,
            pose: None,
            extra: Map::new(),
        })
    }

    /// Writes OpenCV FileStorage YAML atomically. Only the intrinsics are exported: the
    /// pose and the extra keys have no place in OpenCV's layout and are not written.
    pub fn write_opencv_yaml(&self, path: &Path) -> Result<(), CameraFileError> {
        atomic_write(path, self.to_opencv_yaml_string().as_bytes())
    }

    /// Renders the intrinsics as OpenCV FileStorage YAML (pose and extra keys omitted).
    pub fn to_opencv_yaml_string(&self) -> String {
        opencv_yaml::format(&self.model)
    }
}

impl FileFormat {
    /// The format a path's extension names (case-insensitive): `.json`, or `.yml`/`.yaml`.
    pub fn of_path(path: &Path) -> Result<FileFormat, CameraFileError> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("json") => Ok(FileFormat::Json),
            Some("yml" | "yaml") => Ok(FileFormat::OpenCvYaml),
            _ => Err(CameraFileError::UnknownExtension {
                path: path.to_path_buf(),
            }),
        }
    }
}

fn read_text(path: &Path) -> Result<String, CameraFileError> {
    fs::read_to_string(path).map_err(|source| CameraFileError::Read {
        path: path.to_path_buf(),
        source,
    })
}

/// Writes `contents` atomically ([`sitecast_output::write_bytes`]): readers see either the old
/// or the new file, never a partial one.
fn atomic_write(path: &Path, contents: &[u8]) -> Result<(), CameraFileError> {
    sitecast_output::write_bytes(path, contents).map_err(|source| CameraFileError::Write {
        path: path.to_path_buf(),
        source,
    })
}

/// camera.json parsing helpers; `file` names the source in errors.
struct Json<'a> {
    file: &'a str,
}

impl Json<'_> {
    fn invalid(&self, key: &str, message: impl Into<String>) -> CameraFileError {
        CameraFileError::Invalid {
            format: FileFormat::Json,
            file: self.file.to_owned(),
            key: key.to_owned(),
            message: message.into(),
        }
    }

    fn number(&self, key: &str, what: &str, v: &Value) -> Result<f64, CameraFileError> {
        v.as_f64().ok_or_else(|| {
            self.invalid(
                key,
                format!("{what}: expected a number, got {}", describe(v)),
            )
        })
    }

    /// An array of numbers of one of the lengths allowed by `expect` (which also words
    /// the error).
    fn numbers(
        &self,
        key: &str,
        v: &Value,
        expect: &str,
        allowed: impl Fn(usize) -> bool,
    ) -> Result<Vec<f64>, CameraFileError> {
        let items = v
            .as_array()
            .filter(|a| allowed(a.len()))
            .ok_or_else(|| self.invalid(key, format!("expected {expect}, got {}", describe(v))))?;
        items
            .iter()
            .enumerate()
            .map(|(i, item)| self.number(key, &format!("entry {i}"), item))
            .collect()
    }

    fn image_size(&self, v: &Value) -> Result<[u32; 2], CameraFileError> {
        let expect = "[width, height] as two positive integers (pixels)";
        let dims: Option<Vec<u32>> = v.as_array().filter(|a| a.len() == 2).and_then(|a| {
            a.iter()
                .map(|d| {
                    d.as_u64()
                        .and_then(|d| u32::try_from(d).ok())
                        .filter(|&d| d > 0)
                })
                .collect()
        });
        match dims.as_deref() {
            Some(&[w, h]) => Ok([w, h]),
            _ => Err(self.invalid(
                "image_size",
                format!("expected {expect}, got {}", compact(v)),
            )),
        }
    }

    fn matrix3(&self, key: &str, v: &Value) -> Result<Matrix3<f64>, CameraFileError> {
        let expect = "expected 3 rows of 3 numbers";
        let rows = v
            .as_array()
            .ok_or_else(|| self.invalid(key, format!("{expect}, got {}", describe(v))))?;
        if rows.len() != 3 {
            return Err(self.invalid(key, format!("{expect}, got {} rows", rows.len())));
        }
        let mut m = Matrix3::zeros();
        for (i, row) in rows.iter().enumerate() {
            let entries = row.as_array().filter(|r| r.len() == 3).ok_or_else(|| {
                self.invalid(key, format!("{expect}, row {i} is {}", describe(row)))
            })?;
            for (j, entry) in entries.iter().enumerate() {
                m[(i, j)] = self.number(key, &format!("row {i}, column {j}"), entry)?;
            }
        }
        Ok(m)
    }

    fn distortion(&self, v: &Value) -> Result<Distortion, CameraFileError> {
        let key = "dist_coeffs";
        let coeffs = self.numbers(key, v, "an array [k1, k2, p1, p2, k3]", |_| true)?;
        Distortion::from_slice(&coeffs).map_err(|e| self.invalid(key, e.to_string()))
    }

    fn geo_pose(&self, v: &Value) -> Result<GeoPose, CameraFileError> {
        let obj = v.as_object().ok_or_else(|| {
            self.invalid(
                "pose",
                format!(
                    "expected an object with crs, position and rotation_world_to_camera \
                     and/or yaw_pitch_roll_deg, got {}",
                    describe(v)
                ),
            )
        })?;
        if let Some(unknown) = obj.keys().find(|k| !POSE_KEYS.contains(&k.as_str())) {
            return Err(self.invalid(
                &format!("pose.{unknown}"),
                format!(
                    "unknown key in pose (allowed: {}); put tool-specific data at the top \
                     level, where it is preserved",
                    POSE_KEYS.join(", ")
                ),
            ));
        }
        let crs = match obj.get("crs") {
            Some(Value::String(s)) if !s.trim().is_empty() => s.clone(),
            other => {
                return Err(self.invalid(
                    "pose.crs",
                    format!(
                        "expected the CRS of the position as a non-empty string such as \
                         \"EPSG:2154\", got {}",
                        other.map_or("nothing".to_owned(), describe)
                    ),
                ))
            }
        };
        let vertical_reference = match obj.get("vertical_reference") {
            None | Some(Value::Null) => None,
            Some(Value::String(s)) => Some(s.clone()),
            Some(other) => {
                return Err(self.invalid(
                    "pose.vertical_reference",
                    format!(
                        "expected a string such as \"EPSG:5720 (NGF-IGN69)\" or \
                         \"ellipsoidal\", got {}",
                        describe(other)
                    ),
                ))
            }
        };
        let key = "pose.position";
        let position = obj
            .get("position")
            .ok_or_else(|| self.invalid(key, "missing; give the camera centre as [x, y, z]"))?;
        let p = self.numbers(key, position, "[x, y, z] (3 numbers)", |n| n == 3)?;
        let centre = Point3::new(p[0], p[1], p[2]);

        let key = "pose.rotation_world_to_camera";
        let from_matrix = obj
            .get("rotation_world_to_camera")
            .map(|r| {
                let r = self.matrix3(key, r)?;
                Pose::from_matrix(&r, centre).map_err(|e| self.invalid(key, e.to_string()))
            })
            .transpose()?;
        let key = "pose.yaw_pitch_roll_deg";
        let from_angles = obj
            .get("yaw_pitch_roll_deg")
            .map(|a| {
                let a = self.numbers(key, a, "[yaw, pitch, roll] (3 numbers, degrees)", |n| {
                    n == 3
                })?;
                if !(-90.0..=90.0).contains(&a[1]) {
                    return Err(
                        self.invalid(key, format!("pitch {} is outside [-90, 90] degrees", a[1]))
                    );
                }
                Ok(Pose::from_yaw_pitch_roll_deg(a[0], a[1], a[2], centre))
            })
            .transpose()?;
        let pose = match (from_matrix, from_angles) {
            (Some(m), Some(a)) => {
                let angle = m.rotation_angle_to_deg(&a);
                if angle > YPR_TOLERANCE_DEG {
                    return Err(self.invalid(
                        key,
                        format!(
                            "disagrees with pose.rotation_world_to_camera by {angle:.6}° \
                             (tolerance 1e-4°); the rotation matrix is authoritative, so \
                             fix or remove yaw_pitch_roll_deg"
                        ),
                    ));
                }
                m
            }
            (Some(pose), None) | (None, Some(pose)) => pose,
            (None, None) => {
                return Err(self.invalid(
                    "pose.rotation_world_to_camera",
                    "missing; give rotation_world_to_camera (3 rows) or yaw_pitch_roll_deg",
                ))
            }
        };
        Ok(GeoPose {
            crs,
            vertical_reference,
            pose,
        })
    }
}

/// Short description of a JSON value for error messages.
fn describe(v: &Value) -> String {
    match v {
        Value::Null => "null".to_owned(),
        Value::Bool(b) => format!("{b}"),
        Value::Number(n) => format!("the number {n}"),
        Value::String(s) => format!("the string {v}", v = Value::String(s.clone())),
        Value::Array(a) => format!("an array of {} entries", a.len()),
        Value::Object(_) => "an object".to_owned(),
    }
}

/// The value itself if short, else its description.
fn compact(v: &Value) -> String {
    let s = v.to_string();
    if s.len() <= 40 {
        s
    } else {
        describe(v)
    }
}

fn json_number(x: f64) -> String {
    // serde_json writes the shortest representation that parses back to the same f64.
    Value::from(x).to_string()
}

fn json_array(xs: &[f64]) -> String {
    let items: Vec<String> = xs.iter().map(|&x| json_number(x)).collect();
    format!("[{}]", items.join(", "))
}

/// A 3×3 matrix as one row per line; `indent` is the indentation of the key's line.
fn json_matrix(m: &Matrix3<f64>, indent: &str) -> String {
    let rows: Vec<String> = m
        .row_iter()
        .map(|r| format!("{indent}  {}", json_array(&[r[0], r[1], r[2]])))
        .collect();
    format!("[\n{}\n{indent}]", rows.join(",\n"))
}

/// An object from already-rendered values; `indent` is that of the opening brace's line.
fn json_object(fields: &[(String, String)], indent: &str) -> String {
    let lines: Vec<String> = fields
        .iter()
        .map(|(k, v)| format!("{indent}  {}: {v}", Value::String(k.clone())))
        .collect();
    format!("{{\n{}\n{indent}}}", lines.join(",\n"))
}

fn json_pose(geo: &GeoPose) -> String {
    let pose = &geo.pose;
    let c = pose.centre();
    let mut fields = vec![("crs".to_owned(), Value::String(geo.crs.clone()).to_string())];
    if let Some(v) = &geo.vertical_reference {
        fields.push((
            "vertical_reference".to_owned(),
            Value::String(v.clone()).to_string(),
        ));
    }
    fields.push(("position".to_owned(), json_array(&[c.x, c.y, c.z])));
    fields.push((
        "rotation_world_to_camera".to_owned(),
        json_matrix(pose.rotation_world_to_camera().matrix(), "    "),
    ));
    fields.push((
        "yaw_pitch_roll_deg".to_owned(),
        json_array(&pose.yaw_pitch_roll_deg()),
    ));
    json_object(&fields, "  ")
}
