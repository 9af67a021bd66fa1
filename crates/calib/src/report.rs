//! The calibration record and report: every figure of a calibration, as JSON, and its plots.
//!
//! [`record`] builds the `calibration` object that `camera.json` carries and `report.json`
//! holds: the command and inputs that made it, the intrinsic calibration (RMS reprojection
//! error as OpenCV reports it, each parameter with its standard deviation, the covariance,
//! per-view errors, what was excluded and why, warnings) and, when georeferenced, the pose with
//! its standard deviations, every antenna's residual in metres and the GPS outliers.
//! [`write_report`] writes `report.json` and the plots: residual vectors over the image and
//! per-view errors (and antenna residuals when georeferenced).

use std::path::{Path, PathBuf};

use serde_json::{json, Value};
use sitecast_plot::{bars, residual_vectors, Bar, ResidualArrow, Size};

use crate::error::CalibError;
use crate::georef::GeorefResult;
use crate::intrinsics::IntrinsicsResult;
use crate::projection::{intrinsic_vector, INTRINSIC_NAMES};
use crate::views::ViewsFile;

/// Where a calibration came from.
pub struct Provenance<'a> {
    /// The command line that ran it.
    pub command: &'a str,
    /// Its input files.
    pub inputs: &'a [String],
    /// Where the intrinsics of the pose step came from.
    pub intrinsics: IntrinsicsSource,
}

/// Whether the intrinsic step estimated the intrinsics or only the board poses.
pub enum IntrinsicsSource {
    /// Estimated from the views.
    Calibrated,
    /// Taken from this camera file and held fixed while the board poses were found.
    Given(String),
}

/// The calibration record: provenance, the intrinsic step and, if run, the georeferenced pose.
pub fn record(
    provenance: &Provenance,
    views: &ViewsFile,
    intrinsics: &IntrinsicsResult,
    georef: Option<&GeorefResult>,
) -> Value {
    let mut record = json!({
        "sitecast_version": env!("CARGO_PKG_VERSION"),
        "command": provenance.command,
        "inputs": provenance.inputs,
        "intrinsics": intrinsics_record(views, intrinsics, &provenance.intrinsics),
    });
    if let Some(g) = georef {
        record["georef"] = georef_record(g);
    }
    record
}

fn parameters(values: &[f64], std: &[f64]) -> Value {
    let mut map = serde_json::Map::new();
    for ((name, value), std) in INTRINSIC_NAMES.iter().zip(values).zip(std) {
        map.insert((*name).to_string(), json!({"value": value, "std": std}));
    }
    Value::Object(map)
}

fn intrinsics_record(views: &ViewsFile, r: &IntrinsicsResult, source: &IntrinsicsSource) -> Value {
    let method = match source {
        IntrinsicsSource::Calibrated => "Zhang closed form, then joint Levenberg-Marquardt of \
                                         intrinsics, distortion and view poses"
            .to_string(),
        IntrinsicsSource::Given(file) => {
            format!("board poses by Levenberg-Marquardt with the intrinsics of '{file}' held fixed")
        }
    };
    let per_view: Vec<Value> = r
        .per_view
        .iter()
        .map(|v| {
            json!({
                "id": v.id,
                "rms_px": finite_or_null(v.rms_px),
                "max_px": finite_or_null(v.max_px),
                "used_corners": v.used_corners,
                "rejected": v.rejected,
            })
        })
        .collect();
    let rejected_corners: Vec<Value> = r
        .rejected_corners
        .iter()
        .map(|&(view, corner, error)| {
            json!({"view": views.views[view].id, "corner": corner, "error_px": finite_or_null(error)})
        })
        .collect();
    json!({
        "method": method,
        "rms_px": r.rms_px,
        "iterations": r.iterations,
        "views_used": r.per_view.iter().filter(|v| v.rejected.is_none()).count(),
        "views_rejected": r.per_view.iter().filter(|v| v.rejected.is_some()).count(),
        "corners_used": r.residuals.len(),
        "parameters": parameters(&intrinsic_vector(&r.model), &r.std_dev.to_array()),
        "covariance": r.covariance,
        "per_view": per_view,
        "rejected_corners": rejected_corners,
        "warnings": r.warnings,
    })
}

fn georef_record(g: &GeorefResult) -> Value {
    let pose = g.camera.pose.as_ref();
    let antennas: Vec<Value> = g
        .antenna_residuals_m
        .iter()
        .map(|(id, r, norm, outlier)| {
            json!({"view": id, "residual_enu_m": r, "norm_m": norm, "outlier": outlier})
        })
        .collect();
    let per_view: Vec<Value> = g
        .per_view_rms_px
        .iter()
        .map(|(id, rms)| json!({"id": id, "rms_px": finite_or_null(*rms)}))
        .collect();
    let two_step = g.initial_camera.pose.as_ref().map(|p| {
        json!({
            "position": p.pose.centre().coords.as_slice(),
            "yaw_pitch_roll_deg": p.pose.yaw_pitch_roll_deg(),
        })
    });
    json!({
        "crs": pose.map(|p| p.crs.clone()),
        "vertical_reference": pose.and_then(|p| p.vertical_reference.clone()),
        "position": pose.map(|p| p.pose.centre().coords.as_slice().to_vec()),
        "position_std_m": g.position_std_m,
        "yaw_pitch_roll_deg": pose.map(|p| p.pose.yaw_pitch_roll_deg()),
        "yaw_pitch_roll_std_deg": g.ypr_std_deg,
        "parameters": parameters(&intrinsic_vector(&g.camera.model), &g.intrinsic_std),
        "rms_px": g.rms_px,
        "variance_factor": finite_or_null(g.variance_factor),
        "per_view": per_view,
        "antenna_residuals": antennas,
        "gps_outliers": g.antenna_residuals_m.iter().filter(|a| a.3).count(),
        "camera_gps_residual_enu_m": g.camera_gps_residual_m,
        "camera_position_outlier": g.camera_position_outlier,
        "two_step_start": two_step,
        "warnings": g.warnings,
    })
}

/// NaN and infinities are not JSON; they are written as null.
fn finite_or_null(v: f64) -> Value {
    if v.is_finite() {
        json!(v)
    } else {
        Value::Null
    }
}

/// Writes `report.json` (the record) and the plots into `dir` (created if missing); returns
/// the files written.
pub fn write_report(
    dir: &Path,
    record: &Value,
    views: &ViewsFile,
    intrinsics: &IntrinsicsResult,
    georef: Option<&GeorefResult>,
) -> Result<Vec<PathBuf>, CalibError> {
    let failed = |what: &Path, e: &dyn std::fmt::Display| {
        CalibError::Failed(format!("cannot write the report '{}': {e}", what.display()))
    };
    std::fs::create_dir_all(dir).map_err(|e| failed(dir, &e))?;
    let mut written = vec![];

    let json_path = dir.join("report.json");
    let text = serde_json::to_string_pretty(record).map_err(|e| failed(&json_path, &e))?;
    sitecast_output::write_bytes(&json_path, text.as_bytes())
        .map_err(|e| failed(&json_path, &e))?;
    written.push(json_path);

    let path = dir.join("residuals.png");
    let arrows = residual_arrows(views, intrinsics);
    let scale = arrow_scale(views.image_size, &arrows);
    residual_vectors(
        &path,
        &format!("Reprojection residuals (RMS {:.3} px)", intrinsics.rms_px),
        views.image_size,
        &arrows,
        scale,
        Size::new(1000, 640),
    )
    .map_err(|e| failed(&path, &e))?;
    written.push(path);

    let path = dir.join("per_view.png");
    let view_bars: Vec<Bar> = match georef {
        Some(g) => g
            .per_view_rms_px
            .iter()
            .map(|(id, rms)| Bar {
                label: id.clone(),
                value: *rms,
                flagged: false,
            })
            .collect(),
        None => intrinsics
            .per_view
            .iter()
            .map(|v| Bar {
                label: v.id.clone(),
                value: v.rms_px,
                flagged: v.rejected.is_some(),
            })
            .collect(),
    };
    let overall = georef.map_or(intrinsics.rms_px, |g| g.rms_px);
    bars(
        &path,
        "RMS reprojection error per view (rejected views flagged)",
        "RMS error (px)",
        &view_bars,
        Some((overall, "overall RMS")),
        Size::new(1000, 500),
    )
    .map_err(|e| failed(&path, &e))?;
    written.push(path);

    if let Some(g) = georef {
        let path = dir.join("antenna_residuals.png");
        let antenna_bars: Vec<Bar> = g
            .antenna_residuals_m
            .iter()
            .map(|(id, _, norm, outlier)| Bar {
                label: id.clone(),
                value: *norm,
                flagged: *outlier,
            })
            .collect();
        bars(
            &path,
            "GPS antenna residuals (outliers flagged)",
            "adjusted − measured (m)",
            &antenna_bars,
            None,
            Size::new(1000, 500),
        )
        .map_err(|e| failed(&path, &e))?;
        written.push(path);
    }
    Ok(written)
}

/// Residual arrows (observed − projected) at the observed corners: the inliers', and those of
/// the rejected corners of views that kept a pose, recomputed through that pose.
fn residual_arrows(views: &ViewsFile, r: &IntrinsicsResult) -> Vec<ResidualArrow> {
    let object = views.target.object_points();
    let mut arrows: Vec<ResidualArrow> = r
        .residuals
        .iter()
        .map(|&(view, corner, residual)| ResidualArrow {
            at: views.views[view].corners[corner],
            residual,
            rejected: false,
        })
        .collect();
    for &(view, corner, _) in &r.rejected_corners {
        let observed = views.views[view].corners[corner];
        let projected = r.board_to_camera[view]
            .and_then(|pose| r.model.project(&(pose * object[corner]).coords));
        if let Some(p) = projected {
            arrows.push(ResidualArrow {
                at: observed,
                residual: [observed[0] - p.x, observed[1] - p.y],
                rejected: true,
            });
        }
    }
    arrows
}

/// Scale so that the 95th-percentile inlier residual is drawn 2 % of the image width long.
fn arrow_scale(image_size: [u32; 2], arrows: &[ResidualArrow]) -> f64 {
    let mut lengths: Vec<f64> = arrows
        .iter()
        .filter(|a| !a.rejected)
        .map(|a| a.residual[0].hypot(a.residual[1]))
        .filter(|l| l.is_finite() && *l > 0.0)
        .collect();
    if lengths.is_empty() {
        return 1.0;
    }
    lengths.sort_by(f64::total_cmp);
    let p95 = lengths[(0.95 * (lengths.len() - 1) as f64) as usize];
    (0.02 * f64::from(image_size[0]) / p95).max(1.0).round()
}
