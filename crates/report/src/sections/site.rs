//! Section 1: the site, the camera (where it is, where it looks, what it sees), the run's
//! key figures and its steps.

use sitecast_camera::nalgebra::Point2;
use sitecast_camera::{CameraFile, CameraModel};

use super::{calibration, needs, Section};
use crate::html::{code, facts, h3, int, num, percent, qty, table, Html};
use crate::inputs::layout;
use crate::run::Run;

/// The site's name: run.json's, else the run folder's name.
pub(crate) fn site_name(run: &Run) -> String {
    run.record
        .as_ref()
        .and_then(|r| r.site.as_ref())
        .and_then(|s| s.name.clone())
        .or_else(|| {
            run.root
                .canonicalize()
                .ok()
                .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
        })
        .unwrap_or_else(|| "unnamed site".into())
}

/// The site's CRS: the camera pose's, else run.json's.
pub(crate) fn site_crs(run: &Run) -> Option<String> {
    run.camera
        .as_ref()
        .and_then(|c| c.pose.as_ref())
        .map(|p| p.crs.clone())
        .or_else(|| {
            run.record
                .as_ref()
                .and_then(|r| r.site.as_ref())
                .and_then(|s| s.crs.clone())
        })
}

pub(crate) fn section(run: &Run) -> Section {
    let mut s = Section::new("site", "Site and camera");
    let mut rows = vec![("Site", Html::text(&site_name(run)))];
    if let Some(crs) = site_crs(run) {
        rows.push(("CRS", Html::text(&crs)));
    }
    if let Some(record) = &run.record {
        if let Some(command) = &record.command {
            rows.push(("Run command", code(command)));
        }
        if let Some(config) = &record.config {
            rows.push(("Configuration", code(config)));
        }
        if let (Some(start), Some(end)) = (&record.started, &record.finished) {
            rows.push(("Run", Html::text(&format!("{start} to {end}"))));
        }
    }
    match &run.camera {
        Some(camera) => rows.extend(camera_facts(camera)),
        None => s.missing(needs(
            "camera",
            layout::CAMERA_JSON,
            "the calibrate step (sitecast calibrate)",
        )),
    }
    if run.camera.as_ref().is_some_and(|c| c.pose.is_none()) {
        s.missing(format!(
            "the camera in {} has no pose: run the georeferenced calibration \
             (sitecast calibrate all or calibrate pnp)",
            layout::CAMERA_JSON
        ));
    }
    s.add(facts(rows));
    let overview = key_figures(run);
    if !overview.is_empty() {
        s.add(h3("Key figures"));
        s.add(facts(overview));
    }
    s.add(h3("Steps of the run"));
    match &run.record {
        Some(record) if !record.steps.is_empty() => {
            let rows = record
                .steps
                .iter()
                .map(|step| {
                    vec![
                        Html::text(&step.name),
                        status(&step.status),
                        step.seconds
                            .map_or_else(Html::default, |t| Html::text(&format!("{t:.2} s"))),
                        step.command.as_deref().map_or_else(Html::default, code),
                    ]
                })
                .collect();
            s.add(table(&["step", "status", "time", "command"], &[2], rows));
        }
        Some(_) => s.add(crate::html::p("run.json lists no steps.")),
        None => s.missing(needs(
            "run record",
            layout::RUN_JSON,
            "sitecast run to record the steps",
        )),
    }
    s
}

/// A step's status, marked for the stylesheet when it is one `sitecast run` writes.
fn status(status: &str) -> Html {
    let class = match status {
        "ran" => "ran",
        "cached" => "cached",
        "not_run" => "not-run",
        "failed" => "failed",
        _ => "",
    };
    Html::text(status).wrap("span", class)
}

/// Where the camera is, where it looks, and what it sees.
fn camera_facts(camera: &CameraFile) -> Vec<(&'static str, Html)> {
    let m = &camera.model;
    let mut rows = Vec::new();
    if let Some(pose) = &camera.pose {
        let c = pose.pose.centre();
        let mut position = Html::text(&format!("x {:.3}, y {:.3}, z {:.3} m", c.x, c.y, c.z));
        if let Some(v) = &pose.vertical_reference {
            position.push(Html::text(&format!(" (vertical reference: {v})")));
        }
        rows.push(("Camera position", position));
        let [yaw, pitch, roll] = pose.pose.yaw_pitch_roll_deg();
        rows.push((
            "Orientation",
            Html::text(&format!(
                "yaw {yaw:.3}° (from north, clockwise), pitch {pitch:.3}° (up positive), \
                 roll {roll:.3}°"
            )),
        ));
    }
    rows.push((
        "Image size",
        Html::text(&format!("{} × {} px", m.width(), m.height())),
    ));
    let mut focal = Html::text(&format!("fx {:.2} px, fy {:.2} px", m.fx(), m.fy()));
    if m.skew() != 0.0 {
        focal.push(Html::text(&format!(", skew {:.3}", m.skew())));
    }
    rows.push(("Focal length", focal));
    rows.push((
        "Principal point",
        Html::text(&format!("cx {:.2} px, cy {:.2} px", m.cx(), m.cy())),
    ));
    let fov = match field_of_view_deg(m) {
        Some([h, v]) => Html::text(&format!(
            "{h:.2}° horizontal × {v:.2}° vertical (through the lens model)"
        )),
        None => Html::text("n/a: the lens model cannot be inverted at the image edges"),
    };
    rows.push(("Field of view", fov));
    let d = m.distortion();
    let mut distortion = Html::default();
    for (i, (name, k)) in [
        ("k1", d.k1),
        ("k2", d.k2),
        ("p1", d.p1),
        ("p2", d.p2),
        ("k3", d.k3),
    ]
    .into_iter()
    .enumerate()
    {
        if i > 0 {
            distortion.push(Html::text(", "));
        }
        distortion.push(Html::text(&format!("{name} ")));
        distortion.push(num(k, 4));
    }
    rows.push(("Distortion", distortion));
    rows
}

/// Horizontal and vertical field of view, degrees: the angle between the rays through the
/// middles of the left and right (top and bottom) image edges, distortion included. `None`
/// when the lens model cannot be inverted there.
pub(crate) fn field_of_view_deg(m: &CameraModel) -> Option<[f64; 2]> {
    let (w, h) = (f64::from(m.width()), f64::from(m.height()));
    let angle = |a: Point2<f64>, b: Point2<f64>| -> Option<f64> {
        let (a, b) = (m.unproject(&a).ok()?, m.unproject(&b).ok()?);
        Some(a.angle(&b).to_degrees())
    };
    Some([
        angle(Point2::new(-0.5, m.cy()), Point2::new(w - 0.5, m.cy()))?,
        angle(Point2::new(m.cx(), -0.5), Point2::new(m.cx(), h - 0.5))?,
    ])
}

/// One line per step that has run: the figure that says most about it.
fn key_figures(run: &Run) -> Vec<(&'static str, Html)> {
    let mut rows = Vec::new();
    if let Some((rms, what)) = run
        .calibration
        .as_ref()
        .and_then(|c| calibration::headline_rms(&c.record))
    {
        rows.push((
            "Calibration",
            Html::text(&format!("RMS reprojection error {rms:.3} px ({what})")),
        ));
    }
    if let Some(scene) = &run.scene {
        let mut v = int(scene.triangles);
        v.push(Html::text(" triangles, "));
        v.push(int(scene.objects.buildings));
        v.push(Html::text(" buildings"));
        rows.push(("Scene", v));
    }
    if let Some(depth) = &run.depth {
        let mut v = percent(depth.hit_fraction);
        v.push(Html::text(" of the pixels see a surface"));
        if let Some(fit) = &depth.exponential_fit {
            v.push(Html::text("; ψ(d) exponential, η = "));
            v.push(qty(fit.eta_per_m, 4, "/m"));
        }
        rows.push(("Depth", v));
    }
    if let Some(l) = &run.lambertian {
        let mut v = percent(l.pixels.fraction_above_threshold_of_valid);
        v.push(Html::text(&format!(
            " of the valid pixels at r ≥ {} ({} profile)",
            l.threshold, l.profile.name
        )));
        rows.push(("Lambertian surfaces", v));
    }
    if let Some(model) = &run.model {
        let mut v = Html::text(&format!(
            "{} model, ρ = {:.3}, measurable up to ",
            model.calibration.model.depth.name(),
            model.calibration.model.relative_sigma
        ));
        v.push(qty(model.measurable_limit_m, 3, "m"));
        rows.push(("Visibility", v));
    }
    if let Some(e) = &run.estimates {
        let flagged = e.rows.len() - e.count(sitecast_visibility::model::Flag::Ok);
        rows.push((
            "Estimates",
            Html::text(&format!(
                "{} images estimated ({flagged} flagged), {} errors",
                e.rows.len(),
                e.errors
            )),
        ));
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;
    use sitecast_camera::Distortion;

    #[test]
    fn field_of_view_of_a_pinhole_is_twice_the_half_angle() {
        let m = CameraModel::new(
            [1280, 720],
            1000.0,
            1000.0,
            639.5,
            359.5,
            0.0,
            Distortion::default(),
        )
        .unwrap();
        let [h, v] = field_of_view_deg(&m).unwrap();
        assert!((h - 2.0 * (640.0f64 / 1000.0).atan().to_degrees()).abs() < 1e-9);
        assert!((v - 2.0 * (360.0f64 / 1000.0).atan().to_degrees()).abs() < 1e-9);
    }
}
