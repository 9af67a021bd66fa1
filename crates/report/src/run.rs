//! A run folder, read: every summary file the report shows, each `None` when missing.
//!
//! Everything is read and checked here, before any HTML is made, so a malformed file stops the
//! report before anything is written. Images are read later, as their figures are made.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use sitecast_camera::CameraFile;
use sitecast_visibility::model_file::ModelFile;
use sitecast_visibility::SeriesIndex;

use crate::error::ReportError;
use crate::inputs::{
    exists, layout, read_json, read_text, CalibrationRecord, DepthSummary, LambertianSummary,
    RunRecord, SceneSummary,
};
use crate::tables::{parse_estimates, parse_table1, Estimates, Table1Row};

/// The calibration record and where it was found.
pub(crate) struct Calibration {
    /// The record.
    pub record: CalibrationRecord,
    /// The file it was read from: report.json, or camera.json when there is no report.
    pub source: PathBuf,
}

/// The true visibility of the series' images, or why it is not known.
pub(crate) enum Truth {
    /// `visibility_m` of the index named by model.json, by image file.
    Known(HashMap<String, f64>),
    /// Why not (no model, no index, no `visibility_m` column).
    Unknown(String),
}

/// Everything the report shows from a run folder.
pub(crate) struct Run {
    /// The folder.
    pub root: PathBuf,
    /// run.json.
    pub record: Option<RunRecord>,
    /// calibration/camera.json.
    pub camera: Option<CameraFile>,
    /// The calibration record.
    pub calibration: Option<Calibration>,
    /// scene/scene.json.
    pub scene: Option<SceneSummary>,
    /// depth/depth.json.
    pub depth: Option<DepthSummary>,
    /// lambertian/lambertian.json.
    pub lambertian: Option<LambertianSummary>,
    /// visibility/model.json.
    pub model: Option<ModelFile>,
    /// visibility/estimates.csv.
    pub estimates: Option<Estimates>,
    /// The true V of the estimated images.
    pub truth: Truth,
    /// visibility/evaluation/table1.csv.
    pub table1: Option<Vec<Table1Row>>,
}

impl Run {
    /// Reads every summary file of the run folder `root`.
    pub fn load(root: &Path) -> Result<Run, ReportError> {
        if !root.is_dir() {
            return Err(ReportError::RunFolder {
                path: root.to_path_buf(),
                reason: if root.exists() {
                    "is not a folder".into()
                } else {
                    "does not exist".into()
                },
            });
        }
        let at = |relative: &str| root.join(relative);
        let camera_path = at(layout::CAMERA_JSON);
        let camera = if exists(&camera_path) {
            Some(CameraFile::read_json(&camera_path)?)
        } else {
            None
        };
        let report_path = at(layout::CALIBRATION_REPORT).join("report.json");
        let calibration = match read_json::<CalibrationRecord>(&report_path)? {
            Some(record) => Some(Calibration {
                record,
                source: report_path,
            }),
            None => camera
                .as_ref()
                .and_then(|c| c.extra.get("calibration"))
                .map(|value| {
                    serde_json::from_value(value.clone())
                        .map(|record| Calibration {
                            record,
                            source: camera_path.clone(),
                        })
                        .map_err(|e| ReportError::Malformed {
                            path: camera_path.clone(),
                            reason: format!("key \"calibration\": {e}"),
                        })
                })
                .transpose()?,
        };
        let model_path = at(layout::MODEL_JSON);
        let model = if exists(&model_path) {
            Some(ModelFile::read(&model_path)?)
        } else {
            None
        };
        let estimates_path = at(layout::ESTIMATES_CSV);
        let estimates = read_text(&estimates_path)?
            .map(|text| parse_estimates(&text, &estimates_path))
            .transpose()?;
        let table1_path = at(layout::EVALUATION).join("table1.csv");
        let table1 = read_text(&table1_path)?
            .map(|text| parse_table1(&text, &table1_path))
            .transpose()?;
        let depth_path = at(layout::DEPTH).join(sitecast_depth::outputs::names::DEPTH_JSON);
        Ok(Run {
            root: root.to_path_buf(),
            record: read_json(&at(layout::RUN_JSON))?,
            camera,
            calibration,
            scene: read_json(&at(layout::SCENE_JSON))?,
            depth: read_json(&depth_path)?,
            lambertian: read_json(&at(layout::LAMBERTIAN).join("lambertian.json"))?,
            truth: read_truth(model.as_ref())?,
            model,
            estimates,
            table1,
        })
    }

    /// The path of `relative` in the run folder.
    pub fn path(&self, relative: &str) -> PathBuf {
        self.root.join(relative)
    }
}

/// The `visibility_m` of the index the model was calibrated on (the series the estimates
/// come from in a run), by image file.
fn read_truth(model: Option<&ModelFile>) -> Result<Truth, ReportError> {
    let Some(model) = model else {
        return Ok(Truth::Unknown(
            "no visibility model names the series' index".into(),
        ));
    };
    let index = &model.inputs.index;
    let Some(text) = read_text(index)? else {
        return Ok(Truth::Unknown(format!(
            "the index '{}' named by model.json is not there",
            index.display()
        )));
    };
    // Only the index's own columns are wanted: whether the images are still there does not
    // matter here, so every file counts as present.
    let images = index.parent().unwrap_or(Path::new("."));
    let series = SeriesIndex::parse(&text, index, images, &|_| true)?;
    if !series.columns.visibility_m {
        return Ok(Truth::Unknown(format!(
            "the index '{}' has no visibility_m column",
            index.display()
        )));
    }
    Ok(Truth::Known(
        series
            .rows
            .into_iter()
            .filter_map(|r| r.visibility_m.map(|v| (r.file, v)))
            .collect(),
    ))
}
