//! `sitecast survey site.toml --out DIR --yaw A..B`: which way should the camera look? For
//! each yaw of a sweep (the calibrated camera's position, pitch and roll kept), the scene is
//! rendered from the site's model and the measurable-range prediction
//! ([`sitecast_visibility::prediction`]) is made from the depths of what the camera would see.
//!
//! A candidate pose has no image series yet, so its Lambertian pixels are unknown: every
//! surface pixel counts (off the border and the skyline, as the contrast weights do), which
//! is what a pose offers at best. The descriptor scatter ρ, the contrast Δρ̄ and the noise
//! floor come from the run folder's visibility model and estimates when `sitecast run` made
//! them, else ρ is `--relative-sigma` and the floor is left out. The calibration and scene
//! steps run (cached) into DIR, so DIR may be the site's run folder.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use clap::Args;
use sitecast_camera::{CameraFile, Pose};
use sitecast_plot::{scatter, Series, SeriesStyle, Size};
use sitecast_visibility::contrast::Weights;
use sitecast_visibility::measure::DepthInputs;
use sitecast_visibility::model::{DepthModel, VisibilityModel};
use sitecast_visibility::model_file::ModelFile;
use sitecast_visibility::prediction::{predict_relative_error, ErrorPrediction, PredictionInputs};

use crate::failure::Failure;
use crate::progress::{summary, Ui};
use crate::run::steps::{Layout, StepName};
use crate::run::{run_steps, Selection};

/// Sweep the camera's yaw and predict, for each, the relative error of V per range.
///
/// Writes into DIR/survey/: yaw_<deg>/ (camera.json and the depth step's outputs for that
/// yaw), survey.csv (one row per yaw) and survey.png (the error per range against yaw); the
/// table is printed too.
#[derive(Args)]
pub struct SurveyArgs {
    /// The site configuration (site.toml).
    config: PathBuf,
    /// The run folder (its calibration and scene are made or reused; a visibility model there
    /// supplies ρ, Δρ̄ and the noise floor).
    #[arg(long)]
    out: PathBuf,
    /// Yaws to try, degrees clockwise from north: A..B (e.g. 0..90, or -30..30).
    #[arg(long, value_parser = parse_yaw_range, allow_hyphen_values = true)]
    yaw: (f64, f64),
    /// Step of the sweep, degrees.
    #[arg(long, default_value_t = 10.0)]
    step: f64,
    /// ρ, the relative scatter of one image's contrast about the model, when the run folder
    /// has no visibility model.
    #[arg(long, default_value_t = 0.1)]
    relative_sigma: f64,
}

fn parse_yaw_range(text: &str) -> Result<(f64, f64), String> {
    let (a, b) = text
        .split_once("..")
        .ok_or_else(|| format!("'{text}': expected A..B in degrees, e.g. -30..30"))?;
    let parse = |s: &str| {
        s.trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("'{s}' is not a number of degrees"))
    };
    let (a, b) = (parse(a)?, parse(b)?);
    if b < a || b - a > 360.0 {
        return Err(format!(
            "'{text}': B must be at least A and at most 360° above it"
        ));
    }
    Ok((a, b))
}

/// One yaw's result.
struct Candidate {
    yaw_deg: f64,
    surface_fraction: f64,
    median_depth_m: f64,
    prediction: ErrorPrediction,
}

/// Candidate yaws a survey renders at most.
const MAX_YAWS: usize = 3600;

/// The folder of each of `count` yaws from `first` every `step` degrees: `yaw_+020.0`, with as
/// many decimals as the step needs for every name to be exact (a 0.25° step gives
/// `yaw_+020.25`), so that no two candidates share a folder.
fn yaw_folder_names(first: f64, step: f64, count: usize) -> Vec<String> {
    let decimals = (1..=9)
        .find(|&d| {
            let scaled = step * 10f64.powi(d);
            (scaled - scaled.round()).abs() < 1e-6 * scaled.max(1.0)
        })
        .unwrap_or(9) as usize;
    (0..count)
        .map(|k| {
            let yaw = first + k as f64 * step;
            format!("yaw_{yaw:+0width$.decimals$}", width = decimals + 5)
        })
        .collect()
}

pub fn run(args: SurveyArgs, ui: &Ui) -> Result<(), Failure> {
    if !(args.step.is_finite() && args.step > 0.0) {
        return Err(Failure::usage(format!(
            "--step {}: must be a positive number of degrees",
            args.step
        )));
    }
    let count = ((args.yaw.1 - args.yaw.0) / args.step + 1e-9).floor() as usize + 1;
    if count > MAX_YAWS {
        return Err(Failure::usage(format!(
            "--yaw {}..{} at --step {} is {count} candidate cameras, each rendered: at most \
             {MAX_YAWS} (e.g. 360° every 0.1°); take a coarser step or a narrower sweep",
            args.yaw.0, args.yaw.1, args.step
        )));
    }
    let names = yaw_folder_names(args.yaw.0, args.step, count);
    if !(args.relative_sigma.is_finite() && args.relative_sigma > 0.0) {
        return Err(Failure::usage(format!(
            "--relative-sigma {}: must be a positive number",
            args.relative_sigma
        )));
    }
    let (_, layout) = run_steps(
        &args.config,
        &args.out,
        &Selection::UpTo(StepName::Mesh),
        false,
        ui,
    )?;
    let camera = CameraFile::read(&layout.camera()).map_err(Failure::bad_input)?;
    let Some(geo_pose) = camera.pose.clone() else {
        return Err(Failure::usage(format!(
            "camera '{}' has no pose",
            layout.camera().display()
        )));
    };
    let [_, pitch, roll] = geo_pose.pose.yaw_pitch_roll_deg();
    let centre = *geo_pose.pose.centre();
    let assumptions = Assumptions::of_run(&layout, args.relative_sigma)?;

    let survey = layout.root.join("survey");
    std::fs::create_dir_all(&survey).map_err(Failure::failed)?;
    let bar = ui.bar(count as u64, "yaws");
    let mut candidates = Vec::with_capacity(count);
    for (k, name) in names.iter().enumerate() {
        let yaw = args.yaw.0 + k as f64 * args.step;
        let dir = survey.join(name);
        std::fs::create_dir_all(&dir).map_err(Failure::failed)?;
        let mut candidate = camera.clone();
        candidate.pose = Some(sitecast_camera::GeoPose {
            pose: Pose::from_yaw_pitch_roll_deg(yaw, pitch, roll, centre),
            ..geo_pose.clone()
        });
        let camera_path = dir.join("camera.json");
        candidate.write(&camera_path).map_err(Failure::failed)?;
        render(&camera_path, &layout.scene(), &dir.join("depth"))?;
        candidates.push(predict(yaw, &dir.join("depth"), &assumptions)?);
        bar.inc(1);
    }
    bar.finish_and_clear();
    write_outputs(&survey, &candidates)?;
    print_table(&candidates, &assumptions);
    summary!("survey: {}", survey.display());
    Ok(())
}

/// What the prediction takes from the run, and where from.
struct Assumptions {
    relative_sigma: f64,
    contrast_scale: f64,
    noise_floor: f64,
    source: String,
}

impl Assumptions {
    fn of_run(layout: &Layout, relative_sigma: f64) -> Result<Assumptions, Failure> {
        if !layout.model().is_file() {
            return Ok(Assumptions {
                relative_sigma,
                contrast_scale: 1.0,
                noise_floor: 0.0,
                source: format!("ρ = {relative_sigma} (--relative-sigma), no noise floor"),
            });
        }
        let model = ModelFile::read(&layout.model()).map_err(Failure::bad_input)?;
        let fitted = &model.calibration.model;
        let noise_floor = median_noise_floor(&layout.estimates())?;
        Ok(Assumptions {
            relative_sigma: fitted.relative_sigma,
            contrast_scale: fitted.contrast_scale,
            noise_floor,
            source: format!(
                "ρ = {:.3}, Δρ̄ = {:.4} from {}, noise floor {noise_floor:.2e}",
                fitted.relative_sigma,
                fitted.contrast_scale,
                layout.model().display()
            ),
        })
    }
}

/// The median `noise_floor` of the run's estimates (0 without them), read as the report
/// reads them, so the survey and the report's prediction assume the same floor.
fn median_noise_floor(estimates: &Path) -> Result<f64, Failure> {
    let Ok(text) = std::fs::read_to_string(estimates) else {
        return Ok(0.0);
    };
    let parsed = sitecast_report::parse_estimates(&text, estimates).map_err(Failure::bad_input)?;
    Ok(parsed.median_noise_floor())
}

/// The depth step for one candidate camera, as its own command.
fn render(camera: &Path, scene: &Path, out: &Path) -> Result<(), Failure> {
    let program = std::env::current_exe().map_err(Failure::failed)?;
    let output = Command::new(program)
        .arg("depth")
        .arg("--camera")
        .arg(camera)
        .arg("--scene")
        .arg(scene)
        .arg("--out")
        .arg(out)
        .arg("-q")
        .stdin(Stdio::null())
        .env("NO_COLOR", "1")
        .output()
        .map_err(Failure::failed)?;
    if output.status.success() {
        return Ok(());
    }
    let message = format!(
        "depth for '{}' failed: {}",
        camera.display(),
        String::from_utf8_lossy(&output.stderr).trim()
    );
    match output.status.code() {
        Some(2) => Err(Failure::usage(message)),
        _ => Err(Failure::failed(std::io::Error::other(message))),
    }
}

fn predict(yaw_deg: f64, depth_dir: &Path, a: &Assumptions) -> Result<Candidate, Failure> {
    let depth = DepthInputs::read(depth_dir).map_err(Failure::bad_input)?;
    let every_surface = vec![1.0f32; depth.range.len()];
    let weights = Weights::new(
        depth.width,
        depth.height,
        &every_surface,
        &depth.range,
        &depth.sky,
        0.0,
    )
    .map_err(|e| Failure::failed(std::io::Error::other(e.to_string())))?;
    let mut depths: Vec<f32> = Vec::new();
    let mut mass: Vec<f64> = Vec::new();
    for (d, w) in depth.range.iter().zip(weights.weights()) {
        if w > 0.0 {
            depths.push(*d);
            mass.push(f64::from(w));
        }
    }
    let surface_fraction = depths.len() as f64 / depth.range.len() as f64;
    let Some(depth_model) = DepthModel::pixelwise(&depths, &mass) else {
        return Err(Failure::usage(format!(
            "at yaw {yaw_deg}° the camera sees no surface to measure contrast on (only sky \
             or the image border)"
        )));
    };
    let mut sorted = depths.clone();
    sorted.sort_by(f32::total_cmp);
    let model = VisibilityModel {
        depth: depth_model,
        contrast_scale: a.contrast_scale,
        relative_sigma: a.relative_sigma,
    };
    let inputs = PredictionInputs {
        relative_sigma: a.relative_sigma,
        noise_floor: a.noise_floor,
    };
    let prediction = predict_relative_error(&model, &inputs)
        .map_err(|e| Failure::failed(std::io::Error::other(format!("yaw {yaw_deg}°: {e}"))))?;
    Ok(Candidate {
        yaw_deg,
        surface_fraction,
        median_depth_m: f64::from(sorted[sorted.len() / 2]),
        prediction,
    })
}

const CSV_HEADER: &str = "yaw_deg,surface_fraction,median_depth_m,measurable_limit_m";

fn write_outputs(survey: &Path, candidates: &[Candidate]) -> Result<(), Failure> {
    let Some(first) = candidates.first() else {
        return Ok(());
    };
    let mut csv = CSV_HEADER.to_string();
    for range in &first.prediction.ranges {
        csv.push_str(&format!(",error_0_{}", range.upper_m));
    }
    csv.push('\n');
    for c in candidates {
        csv.push_str(&format!(
            "{},{:.4},{:.1},{:.0}",
            c.yaw_deg, c.surface_fraction, c.median_depth_m, c.prediction.measurable_limit_m
        ));
        for range in &c.prediction.ranges {
            csv.push_str(&format!(",{:.4}", range.mean_relative_error));
        }
        csv.push('\n');
    }
    sitecast_output::write_bytes(&survey.join("survey.csv"), csv.as_bytes())
        .map_err(Failure::failed)?;
    let series: Vec<Series> = first
        .prediction
        .ranges
        .iter()
        .enumerate()
        .map(|(i, range)| Series {
            label: format!("0–{} m", range.upper_m),
            points: candidates
                .iter()
                .map(|c| {
                    (
                        c.yaw_deg,
                        100.0 * c.prediction.ranges[i].mean_relative_error,
                    )
                })
                .collect(),
            style: SeriesStyle::Line,
        })
        .collect();
    scatter(
        &survey.join("survey.png"),
        "Predicted mean relative error of V per range",
        "yaw (degrees from north, clockwise)",
        "mean relative error (%)",
        &series,
        false,
        true,
        Size::default(),
    )
    .map_err(Failure::failed)
}

fn print_table(candidates: &[Candidate], a: &Assumptions) {
    summary!(
        "predicted mean relative error of V per range ({}; every surface pixel counted)",
        a.source
    );
    let Some(first) = candidates.first() else {
        return;
    };
    let mut header = format!(
        "{:>8} {:>8} {:>9} {:>9}",
        "yaw_deg", "surface", "median_m", "limit_m"
    );
    for range in &first.prediction.ranges {
        header.push_str(&format!(" {:>8}", format!("0–{}", range.upper_m)));
    }
    summary!("{header}");
    for c in candidates {
        let mut row = format!(
            "{:>8.1} {:>7.1}% {:>9.0} {:>9.0}",
            c.yaw_deg,
            100.0 * c.surface_fraction,
            c.median_depth_m,
            c.prediction.measurable_limit_m
        );
        for range in &c.prediction.ranges {
            row.push_str(&format!(" {:>7.1}%", 100.0 * range.mean_relative_error));
        }
        summary!("{row}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn issue15_yaw_folders_are_exact_and_distinct() {
        assert_eq!(
            yaw_folder_names(-10.0, 10.0, 3),
            ["yaw_-010.0", "yaw_+000.0", "yaw_+010.0"]
        );
        assert_eq!(
            yaw_folder_names(20.0, 0.25, 2),
            ["yaw_+020.00", "yaw_+020.25"]
        );
        // --step 0.0001 named every folder to 0.1°: 1000 candidates overwrote each other.
        let fine = yaw_folder_names(0.0, 0.0001, 3600);
        let distinct: std::collections::HashSet<&String> = fine.iter().collect();
        assert_eq!(distinct.len(), fine.len());
        assert_eq!(fine[1], "yaw_+000.0001");
    }
}
