//! Section 5: the Lambertian confidence map (lambertian.json and its preview).

use super::{needs, Section};
use crate::error::ReportError;
use crate::html::{bullets, facts, h3, int, num, percent, Html};
use crate::inputs::layout;
use crate::run::Run;

const STEP: &str = "the Lambertian step (sitecast visibility lambertian)";

pub(crate) fn section(run: &Run) -> Result<Section, ReportError> {
    let mut s = Section::new("lambertian", "Lambertian map");
    let Some(l) = &run.lambertian else {
        s.missing(needs(
            "Lambertian map",
            &format!("{}/lambertian.json", layout::LAMBERTIAN),
            STEP,
        ));
        return Ok(s);
    };
    let px = &l.pixels;
    let mut above = percent(px.fraction_above_threshold_of_valid);
    above.push(Html::text(" of the valid pixels ("));
    above.push(int(px.above_threshold));
    above.push(Html::text(" of "));
    above.push(int(px.valid));
    above.push(Html::text("; "));
    above.push(int(px.total));
    above.push(Html::text(&format!(
        " pixels in all) have r ≥ {}",
        l.threshold
    )));
    let mut normalisation = Html::text(&l.normalisation.method);
    if let Some(reference) = &l.normalisation.reference {
        normalisation.push(Html::text(&format!(": {reference}")));
    }
    let mut rows = vec![
        ("Profile", Html::text(&l.profile.name)),
        (
            "Images",
            Html::text(&format!(
                "{} used of {} index rows ({} skipped)",
                l.rows.used, l.rows.in_index, l.rows.skipped
            )),
        ),
        ("Lambertian pixels", above),
        ("Normalisation", normalisation),
    ];
    if let Some(rule) = l.clear_sky.as_ref().and_then(|c| c.rule.as_ref()) {
        rows.push(("Clear-sky images", Html::text(rule)));
    }
    if let Some(truth) = &l.truth {
        let mut v = Html::text(&format!("against {}: precision ", truth.file));
        v.push(num(truth.scores.precision, 3));
        v.push(Html::text(", recall "));
        v.push(num(truth.scores.recall, 3));
        rows.push(("Truth", v));
    }
    s.add(facts(rows));
    if !l.warnings.is_empty() {
        s.add(h3("Warnings"));
        s.add(bullets(&l.warnings));
    }
    let caption = Html::text(&format!(
        "Pearson's r of each pixel's grey level with the {} profile: r < 0 black, \
         0 ≤ r < {} dark to mid grey, r ≥ {} yellow to white (Lambertian), undefined dark blue.",
        l.profile.name, l.threshold, l.threshold
    ));
    let figure = s.figure(
        run,
        &format!("{}/lambertian.png", layout::LAMBERTIAN),
        "map",
        "Lambertian confidence map",
        caption,
        STEP,
    )?;
    s.add(figure);
    Ok(s)
}
