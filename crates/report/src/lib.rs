//! The site-survey report of a sitecast run: one self-contained HTML page.
//!
//! [`write_report`] reads a run folder (the layout `sitecast run` writes, [`layout`]) and
//! writes one HTML file that shows the site and its camera (position, orientation, field of
//! view, distortion, the run's steps), the calibration (RMS, every parameter with its standard
//! deviation, residual figures), the scene, the depth maps with the fit of ψ(d), the Lambertian
//! map, the visibility model, the estimates over time and their evaluation against the
//! paper's Table 1, and the measurable range predicted from the model
//! ([`sitecast_visibility::prediction`]).
//!
//! The page needs nothing beside it: images are embedded as `data:` URIs, the style sheet is
//! inline, and a Content-Security-Policy forbids every other resource, so it opens offline in
//! any browser and prints on A4. Every text read from a file is HTML-escaped.
//!
//! Every part is optional: a section whose files are missing says which step writes them. A
//! file that exists but cannot be read or parsed is a [`ReportError`] naming it and the reason
//! ([`ReportError::is_bad_input`]); nothing is written then. The report's own charts (the
//! estimates over time, the predicted error curve) are drawn by [`sitecast_plot::scatter`]
//! into a temporary folder.
//!
//! ```
//! use std::path::Path;
//! use sitecast_camera::nalgebra::Point3;
//! use sitecast_camera::{CameraFile, CameraModel, Distortion, GeoPose, Pose};
//!
//! // A run folder with only a calibrated camera.
//! let run = tempfile::tempdir()?;
//! std::fs::create_dir(run.path().join("calibration"))?;
//! let model = CameraModel::new([1280, 720], 1100.0, 1100.0, 639.5, 359.5, 0.0, Distortion::default())?;
//! let pose = Pose::from_yaw_pitch_roll_deg(20.0, -2.5, 0.0, Point3::new(628_000.0, 6_848_000.0, 172.0));
//! let camera = CameraFile {
//!     model,
//!     pose: Some(GeoPose { crs: "EPSG:2154".into(), vertical_reference: None, pose }),
//!     extra: Default::default(),
//! };
//! camera.write_json(&run.path().join("calibration/camera.json"))?;
//!
//! let out = run.path().join("report.html");
//! let summary = sitecast_report::write_report(run.path(), &out, &Default::default())?;
//! let html = std::fs::read_to_string(&out)?;
//! assert!(html.contains("EPSG:2154") && html.contains("yaw 20.000°"));
//! // The other sections say which step writes what they would show.
//! assert!(html.contains("no depth map (depth/depth.json): run the depth step"));
//! assert!(summary.missing().any(|m| m.starts_with("no scene")));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod charts;
mod embed;
mod error;
#[cfg(test)]
mod fuzz;
mod html;
mod inputs;
mod page;
mod run;
mod sections;
mod tables;

use std::path::Path;
use std::time::Instant;

pub use error::ReportError;
pub use inputs::layout;
pub use tables::{parse_estimates, Estimates};

use run::Run;
use sections::Section;

/// How a report is made.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReportOptions {
    /// The command line that asked for it, shown in the footer.
    pub command: String,
}

impl Default for ReportOptions {
    /// The command `sitecast report`.
    fn default() -> Self {
        ReportOptions {
            command: "sitecast report".into(),
        }
    }
}

/// What went into a report.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportSummary {
    /// Size of the page, bytes.
    pub bytes: usize,
    /// Images embedded.
    pub images: usize,
    /// The sections in page order.
    pub sections: Vec<SectionSummary>,
    /// Time spent reading the run folder, drawing and assembling the page (and writing it,
    /// for [`write_report`]), seconds.
    pub seconds: f64,
}

impl ReportSummary {
    /// Every note of a missing input, in page order.
    pub fn missing(&self) -> impl Iterator<Item = &str> {
        self.sections
            .iter()
            .flat_map(|s| s.missing.iter().map(String::as_str))
    }
}

/// One section of a report.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SectionSummary {
    /// Its heading.
    pub title: String,
    /// What it could not show, each with the step that writes it.
    pub missing: Vec<String>,
}

/// A report made in memory.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    /// The page.
    pub html: String,
    /// What went into it.
    pub summary: ReportSummary,
}

/// Makes the report of the run folder `run_dir` in memory.
///
/// # Errors
/// Bad input ([`ReportError::is_bad_input`]): `run_dir` is not a folder, or one of its files
/// exists but cannot be read or is malformed. Otherwise: a chart could not be drawn.
pub fn render_report(run_dir: &Path, options: &ReportOptions) -> Result<Report, ReportError> {
    let start = Instant::now();
    let run = Run::load(run_dir)?;
    let charts = tempfile::tempdir().map_err(ReportError::TempDir)?;
    let sections: Vec<Section> = vec![
        sections::site::section(&run),
        sections::calibration::section(&run)?,
        sections::scene::section(&run),
        sections::depth::section(&run)?,
        sections::lambertian::section(&run)?,
        sections::visibility::section(&run, charts.path())?,
        sections::prediction::section(&run, charts.path())?,
    ];
    let site = sections::site::site_name(&run);
    let crs = sections::site::site_crs(&run);
    let generated = chrono::Local::now().to_rfc3339_opts(chrono::SecondsFormat::Secs, true);
    let html = page::page(
        &page::Frame {
            site: &site,
            crs: crs.as_deref(),
            run_dir: &run_dir.display().to_string(),
            version: env!("CARGO_PKG_VERSION"),
            generated: &generated,
            command: &options.command,
        },
        &sections,
    );
    let summary = ReportSummary {
        bytes: html.len(),
        images: sections.iter().map(|s| s.images).sum(),
        sections: sections
            .into_iter()
            .map(|s| SectionSummary {
                title: s.title.to_string(),
                missing: s.missing,
            })
            .collect(),
        seconds: start.elapsed().as_secs_f64(),
    };
    Ok(Report { html, summary })
}

/// Makes the report of the run folder `run_dir` and writes it to `out` atomically (its folder
/// must exist); a failure leaves any previous report under that name as it was.
///
/// # Errors
/// Those of [`render_report`], and [`ReportError::Write`].
pub fn write_report(
    run_dir: &Path,
    out: &Path,
    options: &ReportOptions,
) -> Result<ReportSummary, ReportError> {
    let start = Instant::now();
    let Report { html, mut summary } = render_report(run_dir, options)?;
    sitecast_output::write_bytes(out, html.as_bytes()).map_err(|source| ReportError::Write {
        path: out.to_path_buf(),
        source,
    })?;
    summary.seconds = start.elapsed().as_secs_f64();
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(root: &Path, relative: &str, text: &str) {
        let path = root.join(relative);
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, text).unwrap();
    }

    #[test]
    fn an_empty_run_folder_gives_a_page_saying_what_to_run() {
        let dir = tempfile::tempdir().unwrap();
        let report = render_report(dir.path(), &ReportOptions::default()).unwrap();
        let missing: Vec<&str> = report.summary.missing().collect();
        for expected in [
            "no camera (calibration/camera.json): run the calibrate step",
            "no run record (run.json)",
            "no calibration record (calibration/report/report.json)",
            "no scene (scene/scene.json): run the mesh step",
            "no depth map (depth/depth.json): run the depth step",
            "no Lambertian map (lambertian/lambertian.json): run the Lambertian step",
            "no visibility model (visibility/model.json)",
            "no estimates (visibility/estimates.csv): run the estimate step",
            "no evaluation (visibility/evaluation/table1.csv)",
            "no visibility model to predict from",
        ] {
            assert!(
                missing.iter().any(|m| m.starts_with(expected)),
                "{expected} not in {missing:#?}"
            );
            assert!(report.html.contains(&html::escape(expected)), "{expected}");
        }
        assert_eq!(report.summary.images, 0);
        assert_eq!(report.summary.sections.len(), 7);
        assert!(report.html.starts_with("<!DOCTYPE html>"));
        assert!(report.html.contains("default-src 'none'"));
    }

    #[test]
    fn a_malformed_file_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        write(
            dir.path(),
            "depth/depth.json",
            "{\"image_size\": [4, 3], \"samples\": ",
        );
        let err = render_report(dir.path(), &ReportOptions::default()).unwrap_err();
        assert!(err.is_bad_input());
        let text = err.to_string();
        assert!(text.contains("depth.json' is malformed: EOF"), "{text}");

        let dir = tempfile::tempdir().unwrap();
        write(dir.path(), "visibility/model.json", "[]");
        let err = render_report(dir.path(), &ReportOptions::default()).unwrap_err();
        assert!(
            err.is_bad_input() && err.to_string().contains("model.json"),
            "{err}"
        );

        let dir = tempfile::tempdir().unwrap();
        write(dir.path(), "depth/depth.png", "not a png");
        write(
            dir.path(),
            "depth/depth.json",
            r#"{"image_size": [4, 3], "samples": 1,
                "pixels": {"hit": 12, "sky": 0, "beyond_model": 0, "no_ray": 0},
                "hit_fraction": 1.0, "range": null,
                "histogram": {"pixels": 12, "bin_width_m": 1.0, "mask": null},
                "exponential_fit": null, "uniform_fit": null, "figures": {}}"#,
        );
        let err = render_report(dir.path(), &ReportOptions::default()).unwrap_err();
        assert!(
            err.to_string()
                .ends_with("depth.png' is malformed: not a PNG image (no PNG signature)"),
            "{err}"
        );
    }

    #[test]
    fn a_missing_run_folder_is_bad_input() {
        let dir = tempfile::tempdir().unwrap();
        let err = render_report(&dir.path().join("nope"), &ReportOptions::default()).unwrap_err();
        assert!(err.is_bad_input());
        assert!(err.to_string().ends_with("nope': does not exist"), "{err}");
    }

    #[test]
    fn text_from_the_run_record_is_escaped() {
        let dir = tempfile::tempdir().unwrap();
        write(
            dir.path(),
            "run.json",
            r#"{"site": {"name": "<script>alert(1)</script>", "crs": "EPSG:2154"},
                "steps": [{"name": "depth", "status": "ran", "seconds": 1.5,
                           "command": "sitecast depth --out \"<b>\""}]}"#,
        );
        let html = render_report(dir.path(), &ReportOptions::default())
            .unwrap()
            .html;
        assert!(!html.contains("<script>alert"));
        assert!(html.contains("Site report: &lt;script&gt;alert(1)&lt;/script&gt;"));
        assert!(html.contains("sitecast depth --out &quot;&lt;b&gt;&quot;"));
        assert_eq!(
            html.matches("<script>").count(),
            1,
            "only the page's own script"
        );
    }

    #[test]
    fn the_report_is_written_atomically_and_replaces_the_old_one() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("report.html");
        std::fs::write(&out, "old").unwrap();
        let summary = write_report(dir.path(), &out, &ReportOptions::default()).unwrap();
        assert_eq!(
            std::fs::metadata(&out).unwrap().len() as usize,
            summary.bytes
        );
        let err = write_report(
            dir.path(),
            &dir.path().join("no/such/report.html"),
            &ReportOptions::default(),
        )
        .unwrap_err();
        assert!(
            !err.is_bad_input() && err.to_string().contains("no/such/report.html"),
            "{err}"
        );
    }
}
