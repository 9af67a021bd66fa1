//! `sitecast visibility estimate`: the visibility of every image of a series with a calibrated
//! model, streamed to estimates.csv in index order.

use std::io::Write;
use std::path::PathBuf;

use clap::Args;
use rayon::prelude::*;
use sitecast_visibility::measure::measure;
use sitecast_visibility::model::Flag;
use sitecast_visibility::model_file::ModelFile;
use sitecast_visibility::time::format_time;

use super::calibrate::{read_series, WeightInputs};
use crate::failure::Failure;
use crate::progress::{summary, Ui};

/// Images decoded at once: enough to keep every core busy, few enough that memory stays
/// constant whatever the series' length.
const CHUNK_PER_THREAD: usize = 4;

/// The header of estimates.csv.
const ESTIMATES_HEADER: &str =
    "file,time,m,visibility_m,visibility_low_m,visibility_high_m,flag,m_scene,noise_floor,bound_m";

/// Estimate the visibility of every image of a series with a calibrated model.
///
/// Writes estimates.csv: file,time,m,visibility_m,visibility_low_m,visibility_high_m,flag
/// (then m_scene, noise_floor and bound_m). visibility_m is always the point estimate. Where
/// V is beyond what the scene can measure, flag says above_range (V ≥ bound_m, the measurable
/// limit) or below_range (the contrast is at the camera's noise floor: V ≤ bound_m, the
/// smallest V the scene can tell), and visibility_m is then the value that minimises the
/// expected relative error on the side of the bound the flag allows; an unreadable image gets
/// a row flagged error: with the reason (rows the index itself could not use come last).
#[derive(Args)]
pub struct EstimateArgs {
    /// model.json from `sitecast visibility calibrate`.
    #[arg(long)]
    model: PathBuf,
    /// Folder of the images.
    #[arg(long)]
    images: PathBuf,
    /// index.csv of the series.
    #[arg(long)]
    index: PathBuf,
    /// Output CSV.
    #[arg(long)]
    out: PathBuf,
}

pub fn run(args: EstimateArgs, ui: &Ui) -> Result<(), Failure> {
    crate::clobber::refuse_output_over_input(
        "--out",
        &args.out,
        &[("--index", &args.index), ("--model", &args.model)],
    )?;
    let model_file = ModelFile::read(&args.model).map_err(Failure::bad_input)?;
    let inputs = &model_file.inputs;
    let weights = WeightInputs::read(&inputs.depth, &inputs.lambertian)?.weights(
        inputs.lambertian_threshold,
        inputs.sky_region,
        inputs.saturation,
        inputs.scale,
    )?;
    let series = read_series(&args.index, &args.images)?;
    let model = &model_file.calibration.model;
    let bar = ui.bar(series.rows.len() as u64, "estimating");
    let chunk = CHUNK_PER_THREAD * rayon::current_num_threads();
    let (mut flagged, mut errors) = (0usize, 0usize);
    sitecast_output::write_via_path(&args.out, |tmp| -> std::io::Result<()> {
        let mut out = std::io::BufWriter::new(std::fs::File::create(tmp)?);
        writeln!(out, "{ESTIMATES_HEADER}")?;
        for rows in series.rows.chunks(chunk) {
            let lines: Vec<(String, Option<Flag>)> = rows
                .par_iter()
                .map(|row| {
                    let time = format_time(&row.time);
                    let line = match measure(&row.path, &weights, inputs.gamma) {
                        Ok(d) => {
                            let m_s = d.scene_contrast();
                            let e = model.estimate(m_s, d.noise_floor);
                            let line = format!(
                                "{},{},{:.6e},{:.1},{:.1},{:.1},{},{:.6e},{:.6e},{}",
                                csv_field(&row.file),
                                time,
                                d.m,
                                e.visibility_m,
                                e.low_m,
                                e.high_m,
                                e.flag.as_str(),
                                m_s,
                                d.noise_floor,
                                e.bound_m.map_or(String::new(), |b| format!("{b:.1}"))
                            );
                            (line, Some(e.flag))
                        }
                        Err(err) => {
                            let line = format!(
                                "{},{},,,,,{},,,",
                                csv_field(&row.file),
                                time,
                                csv_field(&format!("error: {err}"))
                            );
                            (line, None)
                        }
                    };
                    bar.inc(1);
                    line
                })
                .collect();
            for (line, flag) in lines {
                match flag {
                    None => errors += 1,
                    Some(Flag::Ok) => {}
                    Some(_) => flagged += 1,
                }
                writeln!(out, "{line}")?;
            }
        }
        // Rows the index could not use (missing or unreadable file, bad time): error rows too,
        // so every image of the index has a row.
        for skipped in &series.skipped {
            errors += 1;
            writeln!(
                out,
                "{},,,,,,{},,,",
                csv_field(&skipped.file),
                csv_field(&format!("error: line {}: {}", skipped.line, skipped.reason))
            )?;
        }
        out.flush()
    })
    .map_err(Failure::failed)?;
    bar.finish_and_clear();
    let images = series.rows.len() + series.skipped.len();
    let noted = if series.notes.is_empty() {
        String::new()
    } else {
        format!(
            " ({} of them used despite a problem in their row, listed above)",
            series.notes.len()
        )
    };
    summary!(
        "{images} images: {} estimated{noted}, {flagged} at the ends of the measurable range, \
         {errors} unreadable or bad rows → {}",
        images - errors - flagged,
        args.out.display()
    );
    Ok(())
}

/// A CSV field, quoted when it holds a comma, a quote or a line break.
pub fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\"").replace(['\n', '\r'], " "))
    } else {
        s.to_string()
    }
}
