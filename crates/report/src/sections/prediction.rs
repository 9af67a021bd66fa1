//! Section 7: the measurable range predicted from the model alone
//! ([`sitecast_visibility::prediction`]), beside the measured Table 1.

use std::path::Path;

use sitecast_visibility::evaluation::{PAPER_TABLE1, TABLE1_RANGES_M};
use sitecast_visibility::prediction::{predict_relative_error, ErrorPrediction, PredictionInputs};

use super::visibility::{measured, range_label};
use super::{needs, Section};
use crate::charts;
use crate::error::ReportError;
use crate::html::{num, p, percent, qty, table, Html};
use crate::inputs::layout;
use crate::run::Run;

pub(crate) fn section(run: &Run, charts_dir: &Path) -> Result<Section, ReportError> {
    let mut s = Section::new("prediction", "Measurable-range prediction");
    let Some(model) = &run.model else {
        s.missing(needs(
            "visibility model to predict from",
            layout::MODEL_JSON,
            "the visibility calibration (sitecast visibility calibrate)",
        ));
        return Ok(s);
    };
    let inputs = PredictionInputs {
        relative_sigma: model.calibration.model.relative_sigma,
        noise_floor: run
            .estimates
            .as_ref()
            .map_or(0.0, |e| e.median_noise_floor()),
    };
    let prediction = match predict_relative_error(&model.calibration.model, &inputs) {
        Ok(prediction) => prediction,
        Err(e) => {
            // The prediction is derived from files that are themselves valid; saying why it
            // cannot be made is more use than failing the whole report.
            s.missing(format!("no prediction from {}: {e}", layout::MODEL_JSON));
            return Ok(s);
        }
    };
    s.add(assumptions(run, &prediction));
    s.add(ranges_table(run, &prediction));
    let chart = charts::predicted_error(charts_dir, &prediction)?;
    let figure = s.embedded(
        &chart,
        "chart",
        "Predicted relative error against true visibility",
        Html::text(
            "Expected relative error |V̂/V − 1| and probability of a flagged estimate against \
             the true visibility (log scale), with the measurable limit.",
        ),
    );
    s.add(figure);
    Ok(s)
}

/// The sentence saying what the prediction assumes.
fn assumptions(run: &Run, prediction: &ErrorPrediction) -> Html {
    let i = &prediction.inputs;
    let floor_source = if run.estimates.as_ref().is_some_and(|e| !e.rows.is_empty()) {
        "the median noise_floor of estimates.csv"
    } else {
        "no estimates, so none"
    };
    let mut text = Html::text(
        "Predicted from the visibility model alone, assuming it is right: each image's scene \
         contrast scatters about the model's m(V) with the relative standard deviation ρ = ",
    );
    text.push(num(i.relative_sigma, 3));
    text.push(Html::text(
        " of the calibration, plus the camera's noise floor f = ",
    ));
    text.push(num(i.noise_floor, 3));
    text.push(Html::text(&format!(
        " ({floor_source}); each estimate is flagged and bounded as the estimate step would. \
         A range's mean takes V log-uniform from {} m to its upper end, flagged estimates \
         counting with their bound, as in Table 1. Measurable limit ",
        prediction.lower_m
    )));
    text.push(qty(prediction.measurable_limit_m, 4, "m"));
    text.push(Html::text("; below "));
    text.push(qty(prediction.floor_visibility_m, 3, "m"));
    text.push(Html::text(" the contrast is at the noise floor."));
    p(text)
}

/// Predicted error per range of Table 1, beside the measured one and the paper's.
fn ranges_table(run: &Run, prediction: &ErrorPrediction) -> Html {
    let rows = prediction
        .ranges
        .iter()
        .map(|r| {
            let measured_cell = run
                .table1
                .as_ref()
                .and_then(|t| t.iter().find(|m| m.upper_m == r.upper_m))
                .map_or_else(|| Html::text("—"), measured);
            let paper = TABLE1_RANGES_M
                .iter()
                .position(|&u| u == r.upper_m)
                .map_or_else(|| Html::text("—"), |k| percent(PAPER_TABLE1[k]));
            vec![
                range_label(r.upper_m),
                percent(r.mean_relative_error),
                percent(r.mean_probability_flagged),
                measured_cell,
                paper,
            ]
        })
        .collect();
    table(
        &[
            "true visibility",
            "predicted mean relative error",
            "predicted share flagged",
            "measured (Table 1 of this run)",
            "paper, \"Our method\"",
        ],
        &[1, 2, 3, 4],
        rows,
    )
}
