//! `scene.json`: what a `sitecast mesh` run built, from what, and which files it wrote.

use std::path::Path;

use serde::Serialize;
use serde_json::{Map, Value};

use super::{write_atomic, write_error};
use crate::error::SceneError;
use crate::mesh::{ObjectKind, Scene};

/// The run summary written as `scene.json`. Build it with [`SceneSummary::of_scene`], then
/// fill in what only the caller knows (simplification, problems, provenance).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SceneSummary {
    /// CRS of the origin and bounds.
    pub crs: String,
    /// Scene origin, site CRS, metres.
    pub origin: [f64; 3],
    /// `[[min x, min y, min z], [max x, max y, max z]]` of the vertex positions in the site CRS
    /// (origin + f32 offset), metres; `None` for an empty mesh.
    pub bounds: Option<[[f64; 3]; 2]>,
    /// Triangle count.
    pub triangles: usize,
    /// Vertex count (as in memory, before glTF duplicates vertices shared by two objects).
    pub vertices: usize,
    /// Object counts by kind.
    pub objects: ObjectCounts,
    /// Terrain simplification: the requested bounds and the measured error.
    pub simplification: Simplification,
    /// Features built after a repair (unclosed ring, repeated vertex, wrong orientation…).
    pub repaired: Vec<FeatureNote>,
    /// Features left out, and why.
    pub skipped: Vec<FeatureNote>,
    /// The command line that made the scene.
    pub command: String,
    /// The input files.
    pub inputs: Vec<String>,
    /// The files written with this summary (names within the output folder).
    pub files: Vec<String>,
    /// Further sections (`terrain`, `buildings`, …) reported by the producer as they are.
    #[serde(flatten)]
    pub details: Map<String, Value>,
}

/// How many objects of each kind a scene holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct ObjectCounts {
    /// All objects.
    pub total: usize,
    /// Terrain objects (0 or 1).
    pub terrain: usize,
    /// Buildings.
    pub buildings: usize,
    /// Meshes added from files.
    pub added: usize,
}

/// Terrain simplification bounds and result.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Simplification {
    /// Requested bound on the vertical TIN error, metres.
    pub max_error_m: Option<f64>,
    /// Requested bound on the error seen from the camera, pixels (view-dependent runs).
    pub max_pixel_error: Option<f64>,
    /// Largest vertical error measured between the TIN and the DTM, metres.
    pub measured_max_error_m: Option<f64>,
}

/// A feature and what happened to it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct FeatureNote {
    /// Feature id in the source layer.
    pub feature_id: String,
    /// What was done or wrong.
    pub reason: String,
}

impl SceneSummary {
    /// The part of the summary the scene itself gives: CRS, origin, world bounds, counts.
    pub fn of_scene(scene: &Scene) -> Self {
        let [ox, oy, oz] = scene.origin;
        let bounds = scene.mesh.positions.iter().fold(None, |acc, p| {
            let w = [
                ox + f64::from(p[0]),
                oy + f64::from(p[1]),
                oz + f64::from(p[2]),
            ];
            let [min, max] = acc.unwrap_or([w, w]);
            Some([
                [min[0].min(w[0]), min[1].min(w[1]), min[2].min(w[2])],
                [max[0].max(w[0]), max[1].max(w[1]), max[2].max(w[2])],
            ])
        });
        let count = |kind| scene.objects.iter().filter(|o| o.kind == kind).count();
        SceneSummary {
            crs: scene.crs.clone(),
            origin: scene.origin,
            bounds,
            triangles: scene.mesh.triangle_count(),
            vertices: scene.mesh.vertex_count(),
            objects: ObjectCounts {
                total: scene.objects.len(),
                terrain: count(ObjectKind::Terrain),
                buildings: count(ObjectKind::Building),
                added: count(ObjectKind::Added),
            },
            simplification: Simplification::default(),
            repaired: Vec::new(),
            skipped: Vec::new(),
            command: String::new(),
            inputs: Vec::new(),
            files: Vec::new(),
            details: Map::new(),
        }
    }
}

/// Writes the summary as pretty JSON, atomically.
pub fn write_scene_json(path: &Path, summary: &SceneSummary) -> Result<(), SceneError> {
    let mut text = serde_json::to_string_pretty(summary)
        .map_err(|e| write_error(path, format!("cannot encode the summary: {e}")))?;
    text.push('\n');
    write_atomic(path, text.as_bytes())
}
