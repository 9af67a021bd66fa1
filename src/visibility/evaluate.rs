//! `sitecast visibility evaluate`: the paper's Table 1 for an estimates.csv against the ground
//! truth of its index, as CSV and Markdown, with the estimate-versus-truth scatter and, given
//! the model, the contrast-versus-visibility plot with the model curve (the paper's Fig. 10).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use clap::Args;
use sitecast_output::OutputSet;
use sitecast_plot::{scatter, Series, SeriesStyle, Size};
use sitecast_report::{parse_estimates, Estimates};
use sitecast_visibility::evaluation::{
    table1_as, table1_csv, table1_markdown, table1_ways_csv, Scored, Table1Way,
};
use sitecast_visibility::model::Flag;
use sitecast_visibility::model_file::ModelFile;

use sitecast_visibility::series::SeriesIndex;

use super::calibrate::warn_rows;
use crate::failure::Failure;
use crate::progress::summary;

/// Evaluate estimates against the index's ground truth: the paper's Table 1.
///
/// Writes table1.csv (every image at its point estimate, the paper's way), table1_ways.csv and
/// table1.md (also with flagged images at their bound, and left out, each with its counts),
/// estimate_vs_truth.png and, with --model, contrast_vs_visibility.png.
#[derive(Args)]
pub struct EvaluateArgs {
    /// estimates.csv from `sitecast visibility estimate`.
    estimates: PathBuf,
    /// index.csv with the visibility_m ground truth.
    #[arg(long)]
    index: PathBuf,
    /// The model, to draw its curve m(V).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Label of the row in table1.md.
    #[arg(long, default_value = "sitecast")]
    label: String,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
}

/// estimates.csv, read as the site report reads it (rows flagged `error: …` have nothing to
/// score).
fn read_estimates(path: &Path) -> Result<Estimates, Failure> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| Failure::usage(format!("cannot read estimates '{}': {e}", path.display())))?;
    parse_estimates(&text, path).map_err(Failure::bad_input)
}

pub fn run(args: EvaluateArgs) -> Result<(), Failure> {
    let estimates = read_estimates(&args.estimates)?;
    // Only the ground truth is needed, not the images, which need not be on this machine.
    let series = SeriesIndex::read_values(&args.index).map_err(Failure::bad_input)?;
    warn_rows(&args.index, &series.skipped, "skipped");
    warn_rows(&args.index, &series.notes, "row used");
    let truth: HashMap<&str, f64> = series
        .rows
        .iter()
        .filter_map(|r| r.visibility_m.map(|v| (r.file.as_str(), v)))
        .collect();
    if truth.is_empty() {
        let why = if series.columns.visibility_m {
            format!(
                "no row has a usable visibility_m ({} rows without one, {} skipped, listed above)",
                series.rows.len(),
                series.skipped.len()
            )
        } else {
            "the header has no visibility_m column".to_string()
        };
        return Err(Failure::usage(format!(
            "index '{}': {why}: nothing to evaluate against",
            args.index.display()
        )));
    }
    let (scored, without_truth): (Vec<_>, Vec<_>) = estimates
        .rows
        .iter()
        .partition(|r| truth.contains_key(r.file.as_str()));
    let scored: Vec<(Scored, f64)> = scored
        .into_iter()
        .map(|r| {
            (
                Scored {
                    truth_m: truth[r.file.as_str()],
                    estimate_m: r.visibility_m,
                    flag: r.flag,
                    bound_m: r.bound_m,
                },
                r.m_scene,
            )
        })
        .collect();
    if scored.is_empty() {
        return Err(Failure::usage(format!(
            "no estimate of '{}' is of an image with ground truth in index '{}' ({} estimates, \
             {} ground-truth rows): are they of the same series?",
            args.estimates.display(),
            args.index.display(),
            estimates.rows.len(),
            truth.len()
        )));
    }
    let plain: Vec<Scored> = scored.iter().map(|(s, _)| *s).collect();
    let tables: Vec<(Table1Way, _)> = Table1Way::ALL
        .iter()
        .map(|&way| (way, table1_as(&plain, way)))
        .collect();
    let rows = tables[0].1.clone();
    let model = args
        .model
        .as_ref()
        .map(|p| ModelFile::read(p).map_err(Failure::bad_input))
        .transpose()?;

    let mut set = OutputSet::new(&args.out).map_err(Failure::failed)?;
    let write = |path: PathBuf, text: &str| {
        sitecast_output::write_bytes(&path, text.as_bytes()).map_err(Failure::failed)
    };
    write(
        set.path("table1.csv").map_err(Failure::failed)?,
        &table1_csv(&rows),
    )?;
    write(
        set.path("table1_ways.csv").map_err(Failure::failed)?,
        &table1_ways_csv(&tables),
    )?;
    let labelled: Vec<(String, _)> = tables
        .iter()
        .map(|(way, rows)| match way {
            Table1Way::PointEstimates => (args.label.clone(), rows.clone()),
            _ => (format!("{} ({})", args.label, way.describe()), rows.clone()),
        })
        .collect();
    let markdown = table1_markdown(&labelled);
    write(set.path("table1.md").map_err(Failure::failed)?, &markdown)?;
    let points = |flag: Flag| -> Vec<(f64, f64)> {
        scored
            .iter()
            .filter(|(s, _)| s.flag == flag)
            .map(|(s, _)| (s.truth_m, s.estimate_m))
            .collect()
    };
    let (lo, hi) = scored
        .iter()
        .map(|(s, _)| s.truth_m)
        .fold((f64::INFINITY, 0.0f64), |(a, b), t| (a.min(t), b.max(t)));
    let series_plot = [
        Series {
            label: "estimate".into(),
            points: points(Flag::Ok),
            style: SeriesStyle::Points,
        },
        Series {
            label: "above range".into(),
            points: points(Flag::AboveRange),
            style: SeriesStyle::Points,
        },
        Series {
            label: "below range".into(),
            points: points(Flag::BelowRange),
            style: SeriesStyle::Points,
        },
        Series {
            label: "estimate = truth".into(),
            points: vec![(lo, lo), (hi, hi)],
            style: SeriesStyle::Line,
        },
    ];
    let plot_error = |e: sitecast_plot::PlotError| Failure::failed(e);
    scatter(
        &set.path("estimate_vs_truth.png").map_err(Failure::failed)?,
        "Estimated versus true visibility",
        "true visibility (m)",
        "estimated visibility (m)",
        &series_plot,
        true,
        true,
        Size::default(),
    )
    .map_err(plot_error)?;
    if let Some(model) = &model {
        let m = &model.calibration.model;
        let curve: Vec<(f64, f64)> = (0..=200)
            .map(|i| {
                let v = lo.max(1.0) * (hi / lo.max(1.0)).powf(i as f64 / 200.0);
                (v, m.contrast(v))
            })
            .collect();
        let measured: Vec<(f64, f64)> = scored.iter().map(|(s, m_s)| (s.truth_m, *m_s)).collect();
        scatter(
            &set.path("contrast_vs_visibility.png")
                .map_err(Failure::failed)?,
            "Scene contrast versus visibility",
            "true visibility (m)",
            "scene contrast m (noise floor removed)",
            &[
                Series {
                    label: "images".into(),
                    points: measured,
                    style: SeriesStyle::Points,
                },
                Series {
                    label: format!("{} model", m.depth.name()),
                    points: curve,
                    style: SeriesStyle::Line,
                },
            ],
            true,
            false,
            Size::default(),
        )
        .map_err(plot_error)?;
    }
    set.commit().map_err(Failure::failed)?;
    summary!("{}", markdown.trim_end());
    let mut left_out = Vec::new();
    if !without_truth.is_empty() {
        left_out.push(format!(
            "{} without ground truth in the index",
            without_truth.len()
        ));
    }
    if estimates.errors > 0 {
        left_out.push(format!("{} error rows", estimates.errors));
    }
    let left_out = if left_out.is_empty() {
        String::new()
    } else {
        format!("; not scored: {}", left_out.join(", "))
    };
    summary!(
        "{} estimates scored against {} ground-truth rows{left_out} → {}",
        scored.len(),
        truth.len(),
        args.out.display()
    );
    Ok(())
}
