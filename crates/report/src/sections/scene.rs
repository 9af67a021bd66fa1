//! Section 3: the scene meshed around the camera (scene.json).

use super::{needs, Section};
use crate::html::{code, facts, int, qty, Html};
use crate::inputs::layout;
use crate::run::Run;

pub(crate) fn section(run: &Run) -> Section {
    let mut s = Section::new("scene", "Scene");
    let Some(scene) = &run.scene else {
        s.missing(needs(
            "scene",
            layout::SCENE_JSON,
            "the mesh step (sitecast mesh)",
        ));
        return s;
    };
    let [x, y, z] = scene.origin;
    let o = &scene.objects;
    let mut objects = int(o.total);
    objects.push(Html::text(&format!(
        ": {} terrain, {} buildings, {} added meshes",
        o.terrain, o.buildings, o.added
    )));
    let simplification = &scene.simplification;
    let mut error = Html::text("measured ");
    error.push(qty(simplification.measured_max_error_m, 3, "m"));
    error.push(Html::text(" (bound "));
    error.push(qty(simplification.max_error_m, 3, "m"));
    if let Some(px) = simplification.max_pixel_error {
        error.push(Html::text(&format!(", and {px} px from the camera")));
    }
    error.push(Html::text(")"));
    let mut rows = vec![
        ("CRS", Html::text(&scene.crs)),
        (
            "Origin",
            Html::text(&format!("x {x:.3}, y {y:.3}, z {z:.3} m")),
        ),
        ("Triangles", int(scene.triangles)),
        ("Vertices", int(scene.vertices)),
        ("Objects", objects),
        ("Terrain error (largest TIN − DTM)", error),
    ];
    if let Some(dtm) = &scene.dtm {
        let mut v = code(&dtm.source);
        if let (Some(w), Some(h)) = (dtm.width, dtm.height) {
            v.push(Html::text(&format!(", {w} × {h} cells")));
        }
        if let Some([cx, cy]) = dtm.cell_size {
            v.push(Html::text(&format!(" of {cx} × {cy} m")));
        }
        if dtm.reprojected {
            v.push(Html::text(", reprojected onto the site CRS"));
        }
        rows.push(("DTM", v));
        if let Some(warning) = &dtm.vertical_warning {
            rows.push(("Heights", Html::text(warning)));
        }
    }
    if let Some(b) = &scene.buildings {
        let mut v = code(&b.source);
        v.push(Html::text(&format!(
            ": {} footprints read, {} built ({} after a repair, {} skipped)",
            b.read,
            b.built,
            scene.repaired.len(),
            scene.skipped.len()
        )));
        rows.push(("Buildings", v));
    }
    s.add(facts(rows));
    s
}
