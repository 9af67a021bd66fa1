//! What the report reads from a run folder: the layout, and the parts of each summary file it
//! shows.
//!
//! The structs below hold only the keys the page shows; other keys are ignored, so the
//! producers may add to their files. A file that does not exist is `None` (its section says
//! which step writes it); one that exists but cannot be read or parsed is a [`ReportError`]
//! naming it and the reason (serde's message gives the key, line and column).

use std::collections::BTreeMap;
use std::io::ErrorKind;
use std::path::Path;

use serde::de::DeserializeOwned;
use serde::Deserialize;

use crate::error::ReportError;

/// Where `sitecast run` puts each step's results, relative to the run folder.
pub mod layout {
    /// The run's record: command, configuration, site, steps.
    pub const RUN_JSON: &str = "run.json";
    /// The calibrated camera.
    pub const CAMERA_JSON: &str = "calibration/camera.json";
    /// The calibration report folder (`calibrate … --report`).
    pub const CALIBRATION_REPORT: &str = "calibration/report";
    /// The scene's summary (`sitecast mesh`).
    pub const SCENE_JSON: &str = "scene/scene.json";
    /// The depth maps' folder (`sitecast depth`).
    pub const DEPTH: &str = "depth";
    /// The Lambertian confidence map's folder (`sitecast visibility lambertian`).
    pub const LAMBERTIAN: &str = "lambertian";
    /// The visibility model (`sitecast visibility calibrate`).
    pub const MODEL_JSON: &str = "visibility/model.json";
    /// The estimates (`sitecast visibility estimate`).
    pub const ESTIMATES_CSV: &str = "visibility/estimates.csv";
    /// The evaluation folder (`sitecast visibility evaluate`).
    pub const EVALUATION: &str = "visibility/evaluation";
    /// The report's default name.
    pub const REPORT_HTML: &str = "report.html";
}

/// A file's bytes; `None` when it does not exist.
pub(crate) fn read_bytes(path: &Path) -> Result<Option<Vec<u8>>, ReportError> {
    match std::fs::read(path) {
        Ok(bytes) => Ok(Some(bytes)),
        Err(e) if e.kind() == ErrorKind::NotFound => Ok(None),
        Err(e) => Err(ReportError::Read {
            path: path.to_path_buf(),
            reason: e.to_string(),
        }),
    }
}

/// A text file; `None` when it does not exist.
pub(crate) fn read_text(path: &Path) -> Result<Option<String>, ReportError> {
    read_bytes(path)?
        .map(|bytes| {
            String::from_utf8(bytes).map_err(|e| ReportError::Read {
                path: path.to_path_buf(),
                reason: format!("not UTF-8 text ({e})"),
            })
        })
        .transpose()
}

/// A JSON file parsed as `T`; `None` when it does not exist.
pub(crate) fn read_json<T: DeserializeOwned>(path: &Path) -> Result<Option<T>, ReportError> {
    read_text(path)?
        .map(|text| parse_json(&text, path))
        .transpose()
}

/// JSON text parsed as `T`; `path` names it in the error.
pub(crate) fn parse_json<T: DeserializeOwned>(text: &str, path: &Path) -> Result<T, ReportError> {
    serde_json::from_str(text).map_err(|e| ReportError::Malformed {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}

/// True when `path` exists (a file the report reads through another crate's reader, which
/// would call a missing file an error).
pub(crate) fn exists(path: &Path) -> bool {
    path.try_exists().unwrap_or(true)
}

/// `run.json`, the record of `sitecast run`.
#[derive(Debug, Clone, Deserialize)]
pub struct RunRecord {
    /// The command line.
    pub command: Option<String>,
    /// The site configuration file.
    pub config: Option<String>,
    /// The site.
    pub site: Option<RunSite>,
    /// ISO 8601 start and end.
    pub started: Option<String>,
    /// See `started`.
    pub finished: Option<String>,
    /// The steps in order.
    #[serde(default)]
    pub steps: Vec<RunStep>,
}

/// The site of a run.
#[derive(Debug, Clone, Deserialize)]
pub struct RunSite {
    /// Its name.
    pub name: Option<String>,
    /// Its CRS.
    pub crs: Option<String>,
}

/// One step of a run.
#[derive(Debug, Clone, Deserialize)]
pub struct RunStep {
    /// The step's name (`calibrate`, `depth`…).
    pub name: String,
    /// `ran`, `cached`, `not_run`, `failed` or `running` (the report step itself).
    pub status: String,
    /// Wall time, seconds.
    pub seconds: Option<f64>,
    /// The command it ran.
    pub command: Option<String>,
}

/// A parameter with its standard deviation (the calibration record's `{"value", "std"}`).
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct Estimated {
    /// The value.
    pub value: f64,
    /// Its standard deviation (0 for a fixed parameter; null when it could not be computed).
    pub std: Option<f64>,
}

/// The calibration record (docs/formats.md): `report.json`, or the `calibration` key of
/// `camera.json`.
#[derive(Debug, Clone, Deserialize)]
pub struct CalibrationRecord {
    /// The command that calibrated.
    pub command: Option<String>,
    /// The intrinsic step.
    pub intrinsics: Option<IntrinsicsRecord>,
    /// The georeferenced adjustment.
    pub georef: Option<GeorefRecord>,
    /// The resection from ground control points.
    pub pnp: Option<PnpRecord>,
}

/// `intrinsics` of the calibration record.
#[derive(Debug, Clone, Deserialize)]
pub struct IntrinsicsRecord {
    /// How the intrinsics were found.
    pub method: Option<String>,
    /// RMS reprojection error, pixels.
    pub rms_px: f64,
    /// Views kept and rejected.
    pub views_used: Option<u64>,
    /// See `views_used`.
    pub views_rejected: Option<u64>,
    /// Corners in the adjustment.
    pub corners_used: Option<u64>,
    /// fx, fy, cx, cy, k1, k2, p1, p2, k3 with standard deviations.
    #[serde(default)]
    pub parameters: BTreeMap<String, Estimated>,
    /// Corners rejected as outliers.
    #[serde(default)]
    pub rejected_corners: Vec<serde_json::Value>,
    /// What the data cannot constrain.
    #[serde(default)]
    pub warnings: Vec<String>,
}

/// `georef` of the calibration record.
#[derive(Debug, Clone, Deserialize)]
pub struct GeorefRecord {
    /// RMS reprojection error of the joint adjustment, pixels.
    pub rms_px: f64,
    /// χ²/(m − n).
    pub variance_factor: Option<f64>,
    /// Its standard deviation along east, north, up, metres.
    pub position_std_m: Option<[f64; 3]>,
    /// Its standard deviation, degrees.
    pub yaw_pitch_roll_std_deg: Option<[f64; 3]>,
    /// Intrinsics after the adjustment.
    #[serde(default)]
    pub parameters: BTreeMap<String, Estimated>,
    /// Antennas flagged as outliers.
    pub gps_outliers: Option<u64>,
    /// Per view with an antenna: its residual and whether it is a GPS outlier.
    #[serde(default)]
    pub antenna_residuals: Vec<AntennaResidual>,
    /// Adjusted − measured camera position (east, north, up), metres, if measured.
    pub camera_gps_residual_enu_m: Option<[f64; 3]>,
    /// The camera's own GPS position is a GPS outlier.
    #[serde(default)]
    pub camera_position_outlier: bool,
    /// See [`IntrinsicsRecord::warnings`].
    #[serde(default)]
    pub warnings: Vec<String>,
}

/// One entry of `georef.antenna_residuals`.
#[derive(Debug, Clone, Deserialize)]
pub struct AntennaResidual {
    /// The view's id.
    pub view: String,
    /// Length of adjusted − measured antenna position, metres.
    pub norm_m: f64,
    /// Flagged as a GPS outlier (and excluded unless asked to keep it).
    pub outlier: bool,
}

/// `pnp` of the calibration record.
#[derive(Debug, Clone, Deserialize)]
pub struct PnpRecord {
    /// RMS reprojection error of the inliers, pixels.
    pub rms_px: f64,
    /// See [`GeorefRecord::position_std_m`].
    pub position_std_m: Option<[f64; 3]>,
    /// See [`GeorefRecord::yaw_pitch_roll_std_deg`].
    pub yaw_pitch_roll_std_deg: Option<[f64; 3]>,
    /// Per GCP: `id`, `residual_px`, `inlier`.
    #[serde(default)]
    pub gcps: Vec<serde_json::Value>,
}

/// `scene.json` (`sitecast mesh`).
#[derive(Debug, Clone, Deserialize)]
pub struct SceneSummary {
    /// The site CRS.
    pub crs: String,
    /// The scene origin, site CRS, metres.
    pub origin: [f64; 3],
    /// Triangle count.
    pub triangles: u64,
    /// Vertex count.
    pub vertices: u64,
    /// Object counts.
    pub objects: ObjectCounts,
    /// Terrain simplification.
    pub simplification: Simplification,
    /// Footprints built after a repair.
    #[serde(default)]
    pub repaired: Vec<serde_json::Value>,
    /// Footprints left out.
    #[serde(default)]
    pub skipped: Vec<serde_json::Value>,
    /// The DTM meshed.
    pub dtm: Option<SceneDtm>,
    /// The buildings layer.
    pub buildings: Option<SceneBuildings>,
}

/// `objects` of scene.json.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct ObjectCounts {
    /// All objects.
    pub total: u64,
    /// Terrain objects (1).
    pub terrain: u64,
    /// Buildings.
    pub buildings: u64,
    /// Added meshes.
    pub added: u64,
}

/// `simplification` of scene.json.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct Simplification {
    /// The requested bound, metres.
    pub max_error_m: f64,
    /// The bound in pixels, with a camera.
    pub max_pixel_error: Option<f64>,
    /// The largest vertical distance between TIN and DTM, metres.
    pub measured_max_error_m: f64,
}

/// `dtm` of scene.json.
#[derive(Debug, Clone, Deserialize)]
pub struct SceneDtm {
    /// The file.
    pub source: String,
    /// Grid width and height, cells.
    pub width: Option<u64>,
    /// See `width`.
    pub height: Option<u64>,
    /// Cell size, metres.
    pub cell_size: Option<[f64; 2]>,
    /// Warped onto the site CRS.
    #[serde(default)]
    pub reprojected: bool,
    /// A vertical datum the site CRS does not share.
    pub vertical_warning: Option<String>,
}

/// `buildings` of scene.json.
#[derive(Debug, Clone, Deserialize)]
pub struct SceneBuildings {
    /// The footprints file.
    pub source: String,
    /// Footprints read and built.
    pub read: u64,
    /// See `read`.
    pub built: u64,
}

/// `depth.json` (`sitecast depth`).
#[derive(Debug, Clone, Deserialize)]
pub struct DepthSummary {
    /// Width and height, pixels.
    pub image_size: [u32; 2],
    /// Rays per pixel side.
    pub samples: u32,
    /// Pixel classes.
    pub pixels: DepthPixels,
    /// Share of hit pixels.
    pub hit_fraction: f64,
    /// Ranges of the hit pixels (null without any).
    pub range: Option<DepthRange>,
    /// The counted pixels.
    pub histogram: DepthHistogram,
    /// ψ(d) fitted by an exponential law (null with fewer than two distinct ranges).
    pub exponential_fit: Option<ExponentialFit>,
    /// The uniform law on [0, D], for comparison.
    pub uniform_fit: Option<UniformFit>,
    /// Timings and sizes.
    pub figures: DepthFigures,
}

/// `pixels` of depth.json.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct DepthPixels {
    /// Pixels seeing a surface.
    pub hit: u64,
    /// Pixels seeing the sky.
    pub sky: u64,
    /// Pixels seeing ground beyond the model.
    pub beyond_model: u64,
    /// Pixels where the lens model cannot be inverted.
    pub no_ray: u64,
}

/// `range` of depth.json, metres.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct DepthRange {
    /// Nearest.
    pub min_m: f64,
    /// Median.
    pub median_m: f64,
    /// Farthest.
    pub max_m: f64,
}

/// `histogram` of depth.json.
#[derive(Debug, Clone, Deserialize)]
pub struct DepthHistogram {
    /// Pixels counted.
    pub pixels: u64,
    /// Bin width, metres.
    pub bin_width_m: f64,
    /// The mask, if any.
    pub mask: Option<String>,
}

/// `exponential_fit` of depth.json.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct ExponentialFit {
    /// η, per metre.
    pub eta_per_m: f64,
    /// Its standard error, per metre.
    pub eta_std_error_per_m: f64,
    /// D, metres.
    pub truncation_m: f64,
    /// Kolmogorov–Smirnov distance.
    pub ks_distance: f64,
    /// Pixels fitted.
    pub count: u64,
}

/// `uniform_fit` of depth.json.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct UniformFit {
    /// D, metres.
    pub max_m: f64,
    /// Kolmogorov–Smirnov distance.
    pub ks_distance: f64,
}

/// `figures` of depth.json.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct DepthFigures {
    /// Triangles rendered.
    pub triangles: Option<u64>,
    /// Rays traced.
    pub rays: Option<u64>,
    /// Traversal time, seconds.
    pub trace_s: Option<f64>,
    /// Rays per second of traversal.
    pub rays_per_s: Option<f64>,
}

/// `lambertian.json` (`sitecast visibility lambertian`).
#[derive(Debug, Clone, Deserialize)]
pub struct LambertianSummary {
    /// The profile.
    pub profile: LambertianProfile,
    /// How images were normalised.
    pub normalisation: LambertianNormalisation,
    /// How clear-sky images were chosen.
    pub clear_sky: Option<LambertianClearSky>,
    /// Index rows and images used.
    pub rows: LambertianRows,
    /// r above which a pixel is called Lambertian.
    pub threshold: f64,
    /// Pixel counts.
    pub pixels: LambertianPixels,
    /// Scores against a known truth.
    pub truth: Option<LambertianTruth>,
    /// Warnings of the run.
    #[serde(default)]
    pub warnings: Vec<String>,
}

/// `profile` of lambertian.json.
#[derive(Debug, Clone, Deserialize)]
pub struct LambertianProfile {
    /// `luminance`, `sky-model`, `sinusoid`, `any-orientation` or `normals`.
    pub name: String,
}

/// `normalisation` of lambertian.json.
#[derive(Debug, Clone, Deserialize)]
pub struct LambertianNormalisation {
    /// `sky`, `median` or `none`.
    pub method: String,
    /// What each image was divided by.
    pub reference: Option<String>,
}

/// `clear_sky` of lambertian.json.
#[derive(Debug, Clone, Deserialize)]
pub struct LambertianClearSky {
    /// The rule applied.
    pub rule: Option<String>,
}

/// `rows` of lambertian.json.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct LambertianRows {
    /// Data rows of the index.
    pub in_index: u64,
    /// Images in the map.
    pub used: u64,
    /// Rows skipped.
    pub skipped: u64,
}

/// `pixels` of lambertian.json.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct LambertianPixels {
    /// All pixels.
    pub total: u64,
    /// Pixels with a value.
    pub valid: u64,
    /// Pixels at or above the threshold.
    pub above_threshold: u64,
    /// `above_threshold` / `valid`.
    pub fraction_above_threshold_of_valid: f64,
}

/// `truth` of lambertian.json.
#[derive(Debug, Clone, Deserialize)]
pub struct LambertianTruth {
    /// The truth mask.
    pub file: String,
    /// Its scores.
    pub scores: TruthScores,
}

/// `truth.scores` of lambertian.json.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct TruthScores {
    /// Share of pixels called Lambertian that are.
    pub precision: f64,
    /// Share of Lambertian pixels called so.
    pub recall: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_file_is_none_and_a_malformed_one_names_file_and_key() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("depth.json");
        assert!(read_json::<DepthSummary>(&path).unwrap().is_none());
        std::fs::write(&path, r#"{"image_size": [4, 3]}"#).unwrap();
        let err = read_json::<DepthSummary>(&path).unwrap_err();
        assert!(err.is_bad_input());
        let text = err.to_string();
        assert!(
            text.contains("depth.json") && text.contains("missing field `samples`"),
            "{text}"
        );
        std::fs::write(&path, [0xff, 0xfe]).unwrap();
        let text = read_json::<DepthSummary>(&path).unwrap_err().to_string();
        assert!(text.contains("not UTF-8"), "{text}");
    }
}
