//! Section 2: the calibration record (RMS, parameters with their uncertainties, the pose) and
//! the calibration report's figures.

use std::collections::BTreeMap;

use super::{needs, Section};
use crate::error::ReportError;
use crate::html::{bullets, code, facts, h3, num, p, pm, qty, row, table, Html};
use crate::inputs::{layout, CalibrationRecord, Estimated};
use crate::run::Run;

/// The intrinsics in the record's order, with their unit.
const PARAMETERS: [(&str, &str); 9] = [
    ("fx", "px"),
    ("fy", "px"),
    ("cx", "px"),
    ("cy", "px"),
    ("k1", ""),
    ("k2", ""),
    ("p1", ""),
    ("p2", ""),
    ("k3", ""),
];

/// The RMS reprojection error that sums up a calibration, pixels, and which step it is of:
/// the joint adjustment's, else the resection's, else the intrinsic step's.
pub(crate) fn headline_rms(record: &CalibrationRecord) -> Option<(f64, &'static str)> {
    record
        .georef
        .as_ref()
        .map(|g| (g.rms_px, "joint georeferenced adjustment"))
        .or_else(|| record.pnp.as_ref().map(|p| (p.rms_px, "GCP resection")))
        .or_else(|| {
            record
                .intrinsics
                .as_ref()
                .map(|i| (i.rms_px, "intrinsic calibration"))
        })
}

pub(crate) fn section(run: &Run) -> Result<Section, ReportError> {
    let mut s = Section::new("calibration", "Calibration");
    let report_json = format!("{}/report.json", layout::CALIBRATION_REPORT);
    let Some(calibration) = &run.calibration else {
        s.missing(needs(
            "calibration record",
            &report_json,
            "the calibrate step with --report (sitecast calibrate all … --report DIR)",
        ));
        return Ok(s);
    };
    let record = &calibration.record;
    let mut rows = vec![("Record", code(&calibration.source.display().to_string()))];
    if let Some(command) = &record.command {
        rows.push(("Command", code(command)));
    }
    if let Some(i) = &record.intrinsics {
        if let Some(method) = &i.method {
            rows.push(("Intrinsics", Html::text(method)));
        }
        rows.push((
            "RMS, intrinsic step",
            Html::text(&format!("{:.4} px", i.rms_px)),
        ));
        if let (Some(used), Some(rejected)) = (i.views_used, i.views_rejected) {
            rows.push((
                "Views",
                Html::text(&format!("{used} used, {rejected} rejected")),
            ));
        }
        if let Some(corners) = i.corners_used {
            rows.push((
                "Corners",
                Html::text(&format!(
                    "{corners} used, {} rejected as outliers",
                    i.rejected_corners.len()
                )),
            ));
        }
    }
    if let Some(g) = &record.georef {
        rows.push((
            "RMS, joint adjustment",
            Html::text(&format!("{:.4} px", g.rms_px)),
        ));
        if let Some(f) = g.variance_factor {
            rows.push((
                "Variance factor",
                Html::text(&format!("{f:.3} (≈ 1 when the pixel and GPS σ are right)")),
            ));
        }
        rows.extend(pose_uncertainty(g.position_std_m, g.yaw_pitch_roll_std_deg));
        if g.gps_outliers.is_some() || g.camera_position_outlier {
            // Each blunder by name and size: the user must find it in the GPS log.
            let mut named: Vec<String> = g
                .antenna_residuals
                .iter()
                .filter(|a| a.outlier)
                .map(|a| format!("{} ({:.3} m)", a.view, a.norm_m))
                .collect();
            if let (true, Some(r)) = (g.camera_position_outlier, g.camera_gps_residual_enu_m) {
                let norm = r.iter().map(|c| c * c).sum::<f64>().sqrt();
                named.push(format!("camera_position ({norm:.3} m)"));
            }
            let text = if named.is_empty() {
                "none".to_string()
            } else {
                format!("{}: {}", named.len(), named.join(", "))
            };
            rows.push(("GPS outliers", Html::text(&text)));
        }
    }
    if let Some(pnp) = &record.pnp {
        rows.push((
            "RMS, GCP resection",
            Html::text(&format!("{:.4} px", pnp.rms_px)),
        ));
        rows.extend(pose_uncertainty(
            pnp.position_std_m,
            pnp.yaw_pitch_roll_std_deg,
        ));
        let outliers = pnp
            .gcps
            .iter()
            .filter(|g| g.get("inlier") == Some(&serde_json::Value::Bool(false)))
            .count();
        rows.push((
            "GCPs",
            Html::text(&format!("{} ({outliers} outliers)", pnp.gcps.len())),
        ));
    }
    s.add(facts(rows));

    let intrinsic = record.intrinsics.as_ref().map(|i| &i.parameters);
    let joint = record.georef.as_ref().map(|g| &g.parameters);
    if intrinsic.is_some_and(|p| !p.is_empty()) || joint.is_some_and(|p| !p.is_empty()) {
        s.add(h3("Parameters (value ± standard deviation)"));
        s.add(parameter_table(intrinsic, joint));
    }
    let warnings: Vec<&String> = record
        .intrinsics
        .iter()
        .flat_map(|i| &i.warnings)
        .chain(record.georef.iter().flat_map(|g| &g.warnings))
        .collect();
    if !warnings.is_empty() {
        s.add(h3("Warnings"));
        s.add(bullets(warnings));
    }

    let report_dir = run.path(layout::CALIBRATION_REPORT);
    if !report_dir.is_dir() {
        s.missing(needs(
            "calibration figures",
            layout::CALIBRATION_REPORT,
            "the calibrate step with --report",
        ));
        return Ok(s);
    }
    let step = "the calibrate step with --report";
    let mut figures = Vec::new();
    let figure = |s: &mut Section, name: &str, alt: &str, caption: &str| {
        s.figure(
            run,
            &format!("{}/{name}", layout::CALIBRATION_REPORT),
            "chart",
            alt,
            Html::text(caption),
            step,
        )
    };
    if record.intrinsics.is_some() {
        figures.push(figure(
            &mut s,
            "residuals.png",
            "Reprojection residual vectors over the image",
            "Reprojection residuals (observed − projected) over the image, magnified; \
             rejected corners in red.",
        )?);
        figures.push(figure(
            &mut s,
            "per_view.png",
            "RMS reprojection error per view",
            "RMS reprojection error per view, the overall RMS as a line; rejected views \
             flagged.",
        )?);
    }
    if record.georef.is_some() {
        figures.push(figure(
            &mut s,
            "antenna_residuals.png",
            "GPS antenna residuals per view",
            "GPS antenna residuals (adjusted − measured position) per view, outliers flagged.",
        )?);
    }
    if record.pnp.is_some() {
        figures.push(figure(
            &mut s,
            "gcp_residuals.png",
            "GCP reprojection residuals",
            "Reprojection residual of each ground control point, outliers flagged.",
        )?);
    }
    if figures.is_empty() {
        s.add(p("The record holds no step with figures."));
    } else {
        s.add(row(figures));
    }
    Ok(s)
}

/// The pose's standard deviations, as the record gives them.
fn pose_uncertainty(
    position_std_m: Option<[f64; 3]>,
    ypr_std_deg: Option<[f64; 3]>,
) -> Vec<(&'static str, Html)> {
    let mut rows = Vec::new();
    if let Some([e, n, u]) = position_std_m {
        let mut v = Html::text("east ± ");
        v.push(num(e, 2));
        v.push(Html::text(" m, north ± "));
        v.push(num(n, 2));
        v.push(Html::text(" m, up ± "));
        v.push(num(u, 2));
        v.push(Html::text(" m"));
        rows.push(("Position σ", v));
    }
    if let Some([y, p, r]) = ypr_std_deg {
        let mut v = Html::text("yaw ± ");
        v.push(num(y, 2));
        v.push(Html::text("°, pitch ± "));
        v.push(num(p, 2));
        v.push(Html::text("°, roll ± "));
        v.push(num(r, 2));
        v.push(Html::text("°"));
        rows.push(("Orientation σ", v));
    }
    rows
}

/// The intrinsics of the intrinsic step and of the joint adjustment side by side.
fn parameter_table(
    intrinsic: Option<&BTreeMap<String, Estimated>>,
    joint: Option<&BTreeMap<String, Estimated>>,
) -> Html {
    let cell = |params: Option<&BTreeMap<String, Estimated>>, name: &str, unit: &str| match params
        .and_then(|p| p.get(name))
    {
        Some(Estimated {
            value,
            std: Some(std),
        }) if *std > 0.0 => pm(*value, *std, unit),
        Some(Estimated { value, std }) => {
            let mut v = qty(*value, 5, unit);
            v.push(Html::text(if std.is_some() {
                " (held fixed)"
            } else {
                " (σ not computed)"
            }));
            v
        }
        None => Html::default(),
    };
    let mut headers = vec!["parameter", "intrinsic step"];
    if joint.is_some() {
        headers.push("joint adjustment");
    }
    let rows = PARAMETERS
        .iter()
        .map(|&(name, unit)| {
            let mut cells = vec![Html::text(name), cell(intrinsic, name, unit)];
            if joint.is_some() {
                cells.push(cell(joint, name, unit));
            }
            cells
        })
        .collect();
    table(&headers, &[1, 2], rows)
}
