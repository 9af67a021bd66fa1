//! `model.json`: a calibrated visibility model and everything estimation needs to apply it.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::calibration::Calibration;

/// How the model was calibrated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CalibrationMode {
    /// Least squares on images with ground-truth visibility.
    Labelled,
    /// Clear-sky images and the 3D model's depth distribution only.
    FogFree,
}

/// The inputs the model applies to: the same camera, depth map and Lambertian weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelInputs {
    /// The `sitecast depth` folder (absolute path).
    pub depth: PathBuf,
    /// The Lambertian confidence map (absolute path).
    pub lambertian: PathBuf,
    /// Lambertian confidence below which a pixel has no weight.
    pub lambertian_threshold: f32,
    /// A∞ measured on this rectangle `[x0, y0, x1, y1)` (pixels) instead of the sky mask.
    #[serde(default)]
    pub sky_region: Option<[usize; 4]>,
    /// The camera's gamma: grey levels (0 to 1) are raised to it before the descriptor.
    #[serde(default = "linear")]
    pub gamma: f32,
    /// Grey levels (0 to 1 of full scale, before gamma) at or above this are saturated; `None`:
    /// detected on each image ([`crate::contrast::detect_saturation`]).
    #[serde(default)]
    pub saturation: Option<f32>,
    /// The descriptor's scale: images are averaged over blocks of this many pixels squared
    /// ([`crate::contrast::scale`]).
    #[serde(default = "full_resolution")]
    pub scale: usize,
    /// The calibration images and index, for the record.
    pub images: PathBuf,
    /// See `images`.
    pub index: PathBuf,
}

fn linear() -> f32 {
    1.0
}

fn full_resolution() -> usize {
    1
}

/// The contents of `model.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelFile {
    /// The command line that made it.
    pub command: String,
    /// How it was calibrated.
    pub mode: CalibrationMode,
    /// The calibration: model, parameters' uncertainty, residuals.
    pub calibration: Calibration,
    /// Images with V ≤ this were fitted (labelled mode), metres.
    pub fit_max_visibility_m: Option<f64>,
    /// Clear-sky visibility assumed or measured (fog-free mode and the pixel-wise model), m.
    pub clear_visibility_m: Option<f64>,
    /// The largest V the model tells from infinity, metres.
    pub measurable_limit_m: f64,
    /// Image width and height, pixels.
    pub image_size: [usize; 2],
    /// Pixels with a positive weight.
    pub weighted_pixels: usize,
    /// What the model applies to.
    pub inputs: ModelInputs,
}

/// Why model.json cannot be read or written.
#[derive(Debug, thiserror::Error)]
pub enum ModelFileError {
    /// Reading or parsing failed.
    #[error("cannot read model '{path}': {reason}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// Writing failed.
    #[error("cannot write model '{path}': {reason}")]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
}

impl ModelFile {
    /// Reads a model.json.
    pub fn read(path: &Path) -> Result<ModelFile, ModelFileError> {
        let fail = |reason: String| ModelFileError::Read {
            path: path.to_path_buf(),
            reason,
        };
        let text = std::fs::read_to_string(path).map_err(|e| fail(e.to_string()))?;
        serde_json::from_str(&text).map_err(|e| fail(e.to_string()))
    }

    /// Writes it atomically.
    pub fn write(&self, path: &Path) -> Result<(), ModelFileError> {
        let json = serde_json::to_string_pretty(self).expect("the model serialises");
        sitecast_output::write_bytes(path, format!("{json}\n").as_bytes()).map_err(|e| {
            ModelFileError::Write {
                path: path.to_path_buf(),
                reason: e.to_string(),
            }
        })
    }
}
