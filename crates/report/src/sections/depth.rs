//! Section 4: the depth maps, the depth histogram and the fit of ψ(d) (depth.json and the
//! depth step's previews).

use sitecast_depth::outputs::names;

use super::{needs, Section};
use crate::error::ReportError;
use crate::html::{facts, int, num, percent, pm, qty, row, Html};
use crate::inputs::{layout, DepthSummary};
use crate::run::Run;

const STEP: &str = "the depth step (sitecast depth)";

pub(crate) fn section(run: &Run) -> Result<Section, ReportError> {
    let mut s = Section::new("depth", "Depth");
    let Some(depth) = &run.depth else {
        s.missing(needs(
            "depth map",
            &format!("{}/{}", layout::DEPTH, names::DEPTH_JSON),
            STEP,
        ));
        return Ok(s);
    };
    s.add(facts(depth_facts(depth)));
    let figure = |s: &mut Section, name: &str, class: &str, alt: &str, caption: Html| {
        s.figure(
            run,
            &format!("{}/{name}", layout::DEPTH),
            class,
            alt,
            caption,
            STEP,
        )
    };
    let depth_png = figure(
        &mut s,
        names::DEPTH_PNG,
        "chart",
        "Range of each pixel, log colour scale",
        Html::text(
            "Range along each pixel's ray (log scale: near yellow, far purple); sky white, \
             beyond the model grey, no ray black.",
        ),
    )?;
    let ids_png = figure(
        &mut s,
        names::IDS_PNG,
        "map",
        "Object hit by each pixel",
        Html::text("Object hit by each pixel (terrain brown, one colour per building); sky white."),
    )?;
    s.add(row(vec![depth_png, ids_png]));
    let mut caption = Html::text("Depth histogram of the counted pixels as a density");
    if let Some(fit) = &depth.exponential_fit {
        caption.push(Html::text(", with the fitted exponential density: η = "));
        caption.push(pm(fit.eta_per_m, fit.eta_std_error_per_m, "/m"));
        caption.push(Html::text(&format!(
            ", Kolmogorov–Smirnov distance {:.3}",
            fit.ks_distance
        )));
    }
    caption.push(Html::text("."));
    let histogram = figure(
        &mut s,
        names::HISTOGRAM_PNG,
        "chart",
        "Depth histogram with the fitted exponential density",
        caption,
    )?;
    let sky = figure(
        &mut s,
        names::SKY_PNG,
        "map",
        "Sky mask",
        Html::text("Sky mask: the pixels where the visibility step measures the sky (white)."),
    )?;
    s.add(row(vec![histogram, sky]));
    Ok(s)
}

fn depth_facts(d: &DepthSummary) -> Vec<(&'static str, Html)> {
    let [w, h] = d.image_size;
    let total = (u64::from(w) * u64::from(h)).max(1) as f64;
    let share = |n: u64| {
        let mut v = int(n);
        v.push(Html::text(" ("));
        v.push(percent(n as f64 / total));
        v.push(Html::text(")"));
        v
    };
    let p = &d.pixels;
    let mut rows = vec![
        (
            "Image",
            Html::text(&format!(
                "{w} × {h} px, {} × {} rays per pixel",
                d.samples, d.samples
            )),
        ),
        ("Surface pixels", share(p.hit)),
        ("Sky pixels", share(p.sky)),
        ("Beyond the model", share(p.beyond_model)),
        ("No ray", share(p.no_ray)),
    ];
    if let Some(r) = &d.range {
        let mut v = Html::text("min ");
        v.push(qty(r.min_m, 4, "m"));
        v.push(Html::text(", median "));
        v.push(qty(r.median_m, 4, "m"));
        v.push(Html::text(", max "));
        v.push(qty(r.max_m, 4, "m"));
        rows.push(("Range", v));
    }
    let mut histogram = int(d.histogram.pixels);
    histogram.push(Html::text(" pixels in bins of "));
    histogram.push(qty(d.histogram.bin_width_m, 3, "m"));
    if let Some(mask) = &d.histogram.mask {
        histogram.push(Html::text(&format!(", inside the mask {mask}")));
    }
    rows.push(("Histogram", histogram));
    match &d.exponential_fit {
        Some(fit) => {
            let mut v = Html::text("η = ");
            v.push(pm(fit.eta_per_m, fit.eta_std_error_per_m, "/m"));
            v.push(Html::text(" (mean depth 1/η = "));
            v.push(qty(1.0 / fit.eta_per_m, 4, "m"));
            v.push(Html::text(") truncated at D = "));
            v.push(qty(fit.truncation_m, 5, "m"));
            v.push(Html::text(", over "));
            v.push(int(fit.count));
            v.push(Html::text(" pixels; KS distance "));
            v.push(num(fit.ks_distance, 3));
            rows.push(("Exponential fit of ψ(d)", v));
        }
        None => rows.push((
            "Exponential fit of ψ(d)",
            Html::text("none (fewer than two distinct ranges)"),
        )),
    }
    if let Some(u) = &d.uniform_fit {
        let mut v = Html::text("on [0, ");
        v.push(qty(u.max_m, 5, "m"));
        v.push(Html::text("]: KS distance "));
        v.push(num(u.ks_distance, 3));
        rows.push(("Uniform law, for comparison", v));
    }
    let f = &d.figures;
    if let (Some(triangles), Some(rays), Some(trace), Some(speed)) =
        (f.triangles, f.rays, f.trace_s, f.rays_per_s)
    {
        let mut v = int(rays);
        v.push(Html::text(" rays against "));
        v.push(int(triangles));
        v.push(Html::text(" triangles in "));
        v.push(qty(trace, 3, "s"));
        v.push(Html::text(" ("));
        v.push(qty(speed / 1e6, 3, "M rays/s"));
        v.push(Html::text(")"));
        rows.push(("Ray casting", v));
    }
    rows
}
