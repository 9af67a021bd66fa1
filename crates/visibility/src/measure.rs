//! What the contrast descriptor needs from the depth step and the Lambertian map, and the
//! measurement of one image.

use std::path::{Path, PathBuf};

use sitecast_depth::raster::{read_f32_tiff, read_mask};

use crate::contrast::{
    descriptor, pixel_energies, series_saturation, top_spike, ContrastError, Descriptor, Image,
    Weights,
};
use crate::model::DepthModel;
use crate::series::{read_luminance, read_luminance_levels, LuminanceLevels};

/// Why the inputs or an image cannot be measured.
#[derive(Debug, thiserror::Error)]
pub enum MeasureError {
    /// A file is missing or unreadable, or its content unusable.
    #[error("'{path}': {reason}")]
    File {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The descriptor cannot be computed.
    #[error("'{path}': {source}")]
    Contrast {
        /// The image or input.
        path: PathBuf,
        /// Why.
        #[source]
        source: ContrastError,
    },
}

fn file_error(path: &Path, reason: impl Into<String>) -> MeasureError {
    MeasureError::File {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// The depth step's outputs the visibility models use (a `sitecast depth` folder).
#[derive(Debug, Clone)]
pub struct DepthInputs {
    /// The folder.
    pub dir: PathBuf,
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// Range per pixel, metres (NaN = no surface).
    pub range: Vec<f32>,
    /// The sky mask.
    pub sky: Vec<bool>,
    /// The exponential fit of depth.json (η per metre, truncation D metres), if any.
    pub exponential: Option<(f64, f64)>,
    /// The uniform law's D from depth.json, metres, if any.
    pub uniform_max_m: Option<f64>,
    /// Histogram bin edges and counts (histogram.csv).
    pub histogram: (Vec<f64>, Vec<f64>),
}

impl DepthInputs {
    /// Reads `depth.tif`, `sky.png`, `depth.json` and `histogram.csv` of a depth folder.
    pub fn read(dir: &Path) -> Result<DepthInputs, MeasureError> {
        let depth_path = dir.join("depth.tif");
        let depth =
            read_f32_tiff(&depth_path).map_err(|e| file_error(&depth_path, e.to_string()))?;
        if depth.bands != 1 {
            return Err(file_error(
                &depth_path,
                format!("{} bands, a depth map has one", depth.bands),
            ));
        }
        let sky_path = dir.join("sky.png");
        let sky = read_mask(&sky_path, depth.width, depth.height, 127.0)
            .map_err(|e| file_error(&sky_path, e.to_string()))?;
        let json_path = dir.join("depth.json");
        let text = std::fs::read_to_string(&json_path)
            .map_err(|e| file_error(&json_path, e.to_string()))?;
        let summary: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| file_error(&json_path, format!("not JSON: {e}")))?;
        let fit = &summary["exponential_fit"];
        let exponential = fit["eta_per_m"].as_f64().zip(fit["truncation_m"].as_f64());
        let uniform_max_m = summary["uniform_fit"]["max_m"].as_f64();
        let csv_path = dir.join("histogram.csv");
        let histogram = read_histogram_csv(&csv_path)?;
        Ok(DepthInputs {
            dir: dir.to_path_buf(),
            width: depth.width as usize,
            height: depth.height as usize,
            range: depth.values,
            sky,
            exponential,
            uniform_max_m,
            histogram,
        })
    }

    /// The depth model of a kind from these inputs (`pixelwise` needs per-pixel contrasts:
    /// see [`DepthModel::pixelwise`]).
    pub fn depth_model(&self, kind: &str) -> Result<DepthModel, MeasureError> {
        let missing = |what: &str| {
            file_error(
                &self.dir.join("depth.json"),
                format!("has no {what}: the depth map counted too few pixels"),
            )
        };
        match kind {
            "exponential" => {
                let (eta_per_m, truncation_m) =
                    self.exponential.ok_or_else(|| missing("exponential fit"))?;
                Ok(DepthModel::Exponential {
                    eta_per_m,
                    truncation_m,
                })
            }
            "uniform" => Ok(DepthModel::Uniform {
                max_m: self.uniform_max_m.ok_or_else(|| missing("uniform fit"))?,
            }),
            "histogram" => {
                let (edges, counts) = &self.histogram;
                let total: f64 = counts.iter().sum();
                if total <= 0.0 {
                    return Err(missing("histogram counts"));
                }
                Ok(DepthModel::Histogram {
                    edges: edges.clone(),
                    weights: counts.iter().map(|c| c / total).collect(),
                })
            }
            other => Err(file_error(
                &self.dir,
                format!("no depth model called '{other}'"),
            )),
        }
    }
}

fn read_histogram_csv(path: &Path) -> Result<(Vec<f64>, Vec<f64>), MeasureError> {
    let text = std::fs::read_to_string(path).map_err(|e| file_error(path, e.to_string()))?;
    let (mut edges, mut counts) = (Vec::new(), Vec::new());
    for (n, line) in text.lines().enumerate().skip(1) {
        let f: Vec<f64> = line
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| {
                file_error(
                    path,
                    format!("line {}: expected bin_start_m,bin_end_m,count", n + 1),
                )
            })?;
        let [start, end, count] = f[..] else {
            return Err(file_error(
                path,
                format!("line {}: expected 3 fields", n + 1),
            ));
        };
        if edges.is_empty() {
            edges.push(start);
        }
        edges.push(end);
        counts.push(count);
    }
    Ok((edges, counts))
}

/// Band 1 of a Lambertian confidence map (`sitecast visibility lambertian`), checked against
/// the image size.
pub fn read_lambertian(path: &Path, width: usize, height: usize) -> Result<Vec<f32>, MeasureError> {
    let raster = read_f32_tiff(path).map_err(|e| file_error(path, e.to_string()))?;
    if (raster.width as usize, raster.height as usize) != (width, height) {
        return Err(file_error(
            path,
            format!(
                "it is {} × {} pixels, the depth map is {width} × {height}",
                raster.width, raster.height
            ),
        ));
    }
    Ok(raster
        .values
        .iter()
        .step_by(raster.bands)
        .copied()
        .collect())
}

/// The grey levels of the image at `path`, checked against the weights' image size.
fn read_levels(path: &Path, weights: &Weights) -> Result<LuminanceLevels, MeasureError> {
    let (width, height) = weights.image_size();
    read_luminance_levels(path, Some((width as u32, height as u32)), Vec::new())
        .map_err(|e| file_error(path, e.to_string()))
}

/// The descriptor of the image at `path`, linearised with the camera's `gamma` (1 for a
/// linear camera, as eq. 4 assumes; about 2.2 for sRGB-like encoding).
pub fn measure(path: &Path, weights: &Weights, gamma: f32) -> Result<Descriptor, MeasureError> {
    let levels = read_levels(path, weights)?;
    descriptor(&Image::levels(&levels, gamma), weights).map_err(|source| MeasureError::Contrast {
        path: path.to_path_buf(),
        source,
    })
}

/// The descriptor of the image at `path` and its per-pixel gradient energy over A∞² at the
/// weights' grid ([`pixel_energies`], for the pixel-wise model's contrasts), linearised with
/// `gamma`.
pub fn measure_with_gradient(
    path: &Path,
    weights: &Weights,
    gamma: f32,
) -> Result<(Descriptor, Vec<f32>), MeasureError> {
    let levels = read_levels(path, weights)?;
    let image = Image::levels(&levels, gamma);
    let d = descriptor(&image, weights).map_err(|source| MeasureError::Contrast {
        path: path.to_path_buf(),
        source,
    })?;
    let g = pixel_energies(&image, weights, &d);
    Ok((d, g))
}

/// Images of a series whose histograms are looked at for its saturation level.
pub const SATURATION_SAMPLE: usize = 24;

/// The saturation level of a series (grey level as a fraction of full scale, as the images
/// store it), from the histogram spikes of up to [`SATURATION_SAMPLE`] images spread evenly
/// over `paths` ([`series_saturation`]); unreadable images are passed over (they are reported
/// when they are measured).
pub fn detect_series_saturation(paths: &[&Path], size: (u32, u32)) -> Option<f32> {
    use rayon::prelude::*;
    let step = paths.len().div_ceil(SATURATION_SAMPLE).max(1);
    let spikes: Vec<Option<f32>> = paths
        .par_iter()
        .step_by(step)
        .filter_map(|p| read_luminance(p, Some(size)).ok())
        .map(|image| top_spike(&image.values))
        .collect();
    series_saturation(&spikes)
}
