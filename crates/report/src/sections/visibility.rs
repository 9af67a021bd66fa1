//! Section 6: the visibility model, the estimates over time and their evaluation against
//! the ground truth (the paper's Table 1).

use std::path::Path;

use sitecast_visibility::model::{DepthModel, Flag};
use sitecast_visibility::model_file::{CalibrationMode, ModelFile};

use super::{needs, Section};
use crate::charts;
use crate::error::ReportError;
use crate::html::{code, facts, h3, int, num, p, percent, pm, qty, row, table, Html};
use crate::inputs::layout;
use crate::run::{Run, Truth};
use crate::tables::{Estimates, Table1Row};

pub(crate) fn section(run: &Run, charts_dir: &Path) -> Result<Section, ReportError> {
    let mut s = Section::new("visibility", "Visibility");
    s.add(h3("Model"));
    match &run.model {
        Some(model) => s.add(facts(model_facts(model))),
        None => s.missing(needs(
            "visibility model",
            layout::MODEL_JSON,
            "the visibility calibration (sitecast visibility calibrate)",
        )),
    }
    s.add(h3("Estimates"));
    match &run.estimates {
        Some(estimates) => estimates_part(&mut s, run, estimates, charts_dir)?,
        None => s.missing(needs(
            "estimates",
            layout::ESTIMATES_CSV,
            "the estimate step (sitecast visibility estimate)",
        )),
    }
    s.add(h3("Evaluation against the ground truth (Table 1)"));
    match &run.table1 {
        Some(rows) => {
            s.add(table1_table(rows));
            let step = "the evaluate step (sitecast visibility evaluate, --model for the second)";
            let scatter = s.figure(
                run,
                &format!("{}/estimate_vs_truth.png", layout::EVALUATION),
                "chart",
                "Estimated versus true visibility",
                Html::text(
                    "Estimated versus true visibility (log–log); flagged estimates at their \
                     bound; the line is estimate = truth.",
                ),
                step,
            )?;
            let contrast = s.figure(
                run,
                &format!("{}/contrast_vs_visibility.png", layout::EVALUATION),
                "chart",
                "Scene contrast versus true visibility with the model curve",
                Html::text(
                    "Scene contrast (noise floor removed) versus true visibility, with the \
                     model's curve m(V) (the paper's Fig. 10).",
                ),
                step,
            )?;
            s.add(row(vec![scatter, contrast]));
        }
        None => s.missing(needs(
            "evaluation",
            &format!("{}/table1.csv", layout::EVALUATION),
            "the evaluate step (sitecast visibility evaluate; it needs ground-truth visibility)",
        )),
    }
    Ok(s)
}

fn model_facts(file: &ModelFile) -> Vec<(&'static str, Html)> {
    let c = &file.calibration;
    let m = &c.model;
    let mode = match file.mode {
        CalibrationMode::Labelled => "labelled: fitted on images of known visibility",
        CalibrationMode::FogFree => "fog-free: clear-sky images and the 3D model only",
    };
    let mut contrast = num(m.contrast_scale, 4);
    contrast.push(Html::text(" ± "));
    contrast.push(percent(c.log_contrast_scale_std));
    contrast.push(Html::text(
        " (descriptor units; the scene contrast at infinite visibility)",
    ));
    let mut sigma = num(m.relative_sigma, 3);
    sigma.push(Html::text(
        " (one image's relative scatter about the model; 95 % intervals are m(1 ± 1.96 ρ))",
    ));
    let mut rows = vec![
        ("Command", code(&file.command)),
        ("Calibration", Html::text(mode)),
        (
            "Depth distribution ψ(d)",
            depth_model(&m.depth, c.eta_std_error_per_m),
        ),
        ("Contrast scale Δρ̄", contrast),
        ("Relative σ ρ", sigma),
        ("RMS log residual", num(c.rms_log_residual, 3)),
        (
            "Images",
            Html::text(&format!(
                "{} used, {} left out",
                c.images_used, c.images_left_out
            )),
        ),
    ];
    if let Some(v) = file.fit_max_visibility_m {
        rows.push(("Fitted up to", qty(v, 4, "m")));
    }
    if let Some(v) = file.clear_visibility_m {
        rows.push(("Clear-sky visibility", qty(v, 4, "m")));
    }
    let mut limit = qty(file.measurable_limit_m, 4, "m");
    limit.push(Html::text(" (above it V cannot be told from infinity)"));
    rows.push(("Measurable limit", limit));
    let [w, h] = file.image_size;
    let scale = file.inputs.scale;
    let mut pixels = int(file.weighted_pixels as u64);
    pixels.push(Html::text(&if scale > 1 {
        format!(" blocks of {scale} × {scale} pixels, of {w} × {h} pixels")
    } else {
        format!(" of {w} × {h}")
    }));
    rows.push((
        "Descriptor scale",
        Html::text(&if scale > 1 {
            format!("images averaged over {scale} × {scale} pixel blocks")
        } else {
            "full resolution".to_string()
        }),
    ));
    rows.push(("Weighted pixels", pixels));
    rows
}

/// The depth model's kind and parameters.
fn depth_model(depth: &DepthModel, eta_std: Option<f64>) -> Html {
    let mut v = Html::text(depth.name());
    match depth {
        DepthModel::Exponential {
            eta_per_m,
            truncation_m,
        } => {
            v.push(Html::text(": η = "));
            v.push(match eta_std {
                Some(std) => pm(*eta_per_m, std, "/m"),
                None => qty(*eta_per_m, 4, "/m"),
            });
            v.push(Html::text(", truncated at D = "));
            v.push(qty(*truncation_m, 5, "m"));
        }
        DepthModel::Uniform { max_m } => {
            v.push(Html::text(": on [0, "));
            v.push(qty(*max_m, 5, "m"));
            v.push(Html::text("]"));
        }
        DepthModel::Histogram { edges, weights } => {
            v.push(Html::text(&format!(": {} bins", weights.len())));
            if let (Some(first), Some(last)) = (edges.first(), edges.last()) {
                v.push(Html::text(" from "));
                v.push(qty(*first, 4, "m"));
                v.push(Html::text(" to "));
                v.push(qty(*last, 4, "m"));
            }
        }
        DepthModel::Pixelwise { depths_m, weights } => {
            let mean: f64 = depths_m.iter().zip(weights).map(|(d, w)| d * w).sum();
            v.push(Html::text(&format!(
                ": each weighted pixel's own depth ({} depth bins), mean depth ",
                depths_m.len()
            )));
            v.push(qty(mean, 4, "m"));
        }
        DepthModel::Fitted { depths_m, weights } => {
            let mean: f64 = depths_m.iter().zip(weights).map(|(d, w)| d * w).sum();
            v.push(Html::text(&format!(
                ": contrast by depth fitted to the labelled images ({} depths), mean depth ",
                depths_m
                    .iter()
                    .zip(weights)
                    .filter(|(_, &w)| w > 0.0)
                    .count()
            )));
            v.push(qty(mean, 4, "m"));
        }
    }
    v
}

fn estimates_part(
    s: &mut Section,
    run: &Run,
    estimates: &Estimates,
    charts_dir: &Path,
) -> Result<(), ReportError> {
    let count = |n: usize| int(n as u64);
    let total = estimates.rows.len() + estimates.errors;
    s.add(table(
        &["flag", "images", "meaning"],
        &[1],
        vec![
            vec![
                Html::text("ok"),
                count(estimates.count(Flag::Ok)),
                Html::text("an estimate with its 95 % interval"),
            ],
            vec![
                Html::text("above_range"),
                count(estimates.count(Flag::AboveRange)),
                Html::text("V beyond what the scene can measure: a lower bound"),
            ],
            vec![
                Html::text("below_range"),
                count(estimates.count(Flag::BelowRange)),
                Html::text("contrast at the camera's noise floor: an upper bound"),
            ],
            vec![
                Html::text("error"),
                count(estimates.errors),
                Html::text("the image could not be read or measured"),
            ],
            vec![Html::text("all"), count(total), Html::default()],
        ],
    ));
    let truth = match &run.truth {
        Truth::Known(truth) => Some(truth),
        Truth::Unknown(why) => {
            s.add(p(format!("The true visibility is not shown: {why}.")));
            None
        }
    };
    if let Some(chart) = charts::estimates_over_time(charts_dir, estimates, truth)? {
        let mut caption = Html::text(
            "Estimated visibility (log scale) over time, with the ends of each 95 % interval; \
             flagged estimates at their bound",
        );
        if truth.is_some() {
            caption.push(Html::text(", and the true V of each image from the index"));
        }
        caption.push(Html::text("."));
        let figure = s.embedded(&chart, "chart", "Visibility estimates over time", caption);
        s.add(figure);
    }
    Ok(())
}

/// The measured mean relative error of a range of Table 1, with its image count.
pub(crate) fn measured(row: &Table1Row) -> Html {
    let mut v = percent(row.mean_relative_error);
    v.push(Html::text(&format!(" ({} images)", row.count)));
    v
}

/// A range of Table 1, "0–400 m".
pub(crate) fn range_label(upper_m: f64) -> Html {
    Html::text(&format!("0–{upper_m} m"))
}

fn table1_table(rows: &[Table1Row]) -> Html {
    let body = rows
        .iter()
        .map(|r| {
            vec![
                range_label(r.upper_m),
                measured(r),
                Html::text(&format!("{} / {}", r.above_range, r.below_range)),
                percent(r.paper),
            ]
        })
        .collect();
    table(
        &[
            "true visibility",
            "mean relative error (this run)",
            "flagged above / below range",
            "paper, \"Our method\"",
        ],
        &[1, 2, 3],
        body,
    )
}
