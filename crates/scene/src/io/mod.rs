//! Scene files in and out: glTF 2.0 binary (`scene.glb`), Wavefront OBJ (`scene.obj`), the
//! object table (`objects.csv`), the run summary (`scene.json`), and meshes added from files.
//!
//! Axis conventions (docs/formats.md, "Scene"):
//! - our frame, in memory, in OBJ and in `objects.csv`: **x east, y north, z up**, metres;
//! - glTF is right-handed **y up**: a point (x, y, z) of ours is written (x, z, −y), so glTF
//!   +x = east, +y = up, −z = north. That is a rotation (winding and handedness are kept), and
//!   Blender's importer, which turns glTF y-up into its own z-up, shows the scene upright.
//!
//! Positions are `f32` relative to the scene origin ([`crate::mesh::Scene::origin`], `f64` in
//! the site CRS); every writer goes through [`sitecast_output::write_bytes`], so a failed write
//! leaves nothing under the final name.
//!
//! ```
//! use sitecast_scene::io::{load_scene, write_glb, write_objects_csv};
//! use sitecast_scene::mesh::{Mesh, ObjectInfo, ObjectKind, Scene};
//!
//! let dir = tempfile::tempdir().unwrap();
//! let scene = Scene {
//!     crs: "EPSG:2154".into(),
//!     origin: [628000.123, 6848000.456, 172.5],
//!     mesh: Mesh {
//!         positions: vec![[0.0, 0.0, 0.0], [10.0, 0.0, 0.5], [0.0, 10.0, 0.2]],
//!         triangles: vec![[0, 1, 2]],
//!         triangle_ids: vec![1],
//!     },
//!     objects: vec![ObjectInfo {
//!         id: 1,
//!         kind: ObjectKind::Terrain,
//!         source: "dtm.tif".into(),
//!         feature_id: None,
//!         base_z: None,
//!         top_z: None,
//!         footprint_area_m2: None,
//!     }],
//! };
//! write_glb(&scene, &dir.path().join("scene.glb")).unwrap();
//! write_objects_csv(&scene.objects, &dir.path().join("objects.csv")).unwrap();
//! let back = load_scene(dir.path()).unwrap();
//! assert_eq!(back.origin, scene.origin);
//! assert_eq!(back.mesh.triangle_ids, vec![1]);
//! ```

mod added;
mod glb;
mod gltf_input;
mod obj;
mod objects_csv;
mod scene_json;

use std::path::{Path, PathBuf};

pub use added::read_added_mesh;
pub use glb::{read_glb, write_glb, FEATURE_ID_ATTRIBUTE};
pub use obj::{read_obj, write_obj};
pub use objects_csv::{read_objects_csv, write_objects_csv};
pub use scene_json::{write_scene_json, FeatureNote, ObjectCounts, SceneSummary, Simplification};

use crate::error::SceneError;
use crate::mesh::{Mesh, ObjectInfo, ObjectKind, Scene, TERRAIN_ID};

/// File names inside a scene folder written by `sitecast mesh`.
pub const SCENE_GLB: &str = "scene.glb";
/// The OBJ copy of the scene.
pub const SCENE_OBJ: &str = "scene.obj";
/// The object table.
pub const OBJECTS_CSV: &str = "objects.csv";
/// The run summary.
pub const SCENE_JSON: &str = "scene.json";

/// Loads a scene for the depth step: a folder (its `scene.glb`, with `objects.csv` when
/// present), a `.glb` or an `.obj` file (each with the `objects.csv` beside it, if any).
pub fn load_scene(path: &Path) -> Result<Scene, SceneError> {
    if path.is_dir() {
        let glb = path.join(SCENE_GLB);
        if !glb.is_file() {
            return Err(read_error(
                path,
                format!("the folder has no {SCENE_GLB}; is it the output of `sitecast mesh`?"),
            ));
        }
        return read_glb(&glb);
    }
    match extension(path).as_deref() {
        Some("glb") => read_glb(path),
        Some("obj") => read_obj(path),
        _ => Err(read_error(
            path,
            "expected a scene folder, a .glb or an .obj file",
        )),
    }
}

/// The lower-case extension of `path`, if any.
fn extension(path: &Path) -> Option<String> {
    path.extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
}

fn read_error(path: &Path, reason: impl Into<String>) -> SceneError {
    SceneError::Read {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

fn write_error(path: &Path, reason: impl Into<String>) -> SceneError {
    SceneError::Write {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// Writes in-memory content atomically (temporary file, then rename).
fn write_atomic(path: &Path, contents: &[u8]) -> Result<(), SceneError> {
    sitecast_output::write_bytes(path, contents).map_err(|e| write_error(path, e.to_string()))
}

/// Refuses to write a scene that breaks the mesh invariants (ids 0, bad indices, NaN), or an
/// empty one, which no viewer can show and glTF cannot even describe (accessors need ≥ 1 item).
fn check_writable(scene: &Scene, path: &Path) -> Result<(), SceneError> {
    scene
        .mesh
        .sanity_check()
        .map_err(|e| write_error(path, format!("invalid scene mesh: {e}")))?;
    if scene.mesh.triangles.is_empty() {
        return Err(write_error(path, "the scene has no triangles"));
    }
    if !scene.origin.iter().all(|v| v.is_finite()) {
        return Err(write_error(
            path,
            format!("the scene origin {:?} is not finite", scene.origin),
        ));
    }
    Ok(())
}

/// The object table of a scene read from `path`: `objects.csv` beside it when present (every
/// id of the mesh must be in it), else one row per id, terrain for 1 and added for the others.
fn objects_for(path: &Path, mesh: &Mesh) -> Result<Vec<ObjectInfo>, SceneError> {
    let mut ids: Vec<u32> = mesh.triangle_ids.clone();
    ids.sort_unstable();
    ids.dedup();
    let sidecar: PathBuf = path
        .parent()
        .map(|d| d.join(OBJECTS_CSV))
        .unwrap_or_else(|| PathBuf::from(OBJECTS_CSV));
    if sidecar.is_file() {
        let objects = read_objects_csv(&sidecar)?;
        if let Some(missing) = ids.iter().find(|id| !objects.iter().any(|o| o.id == **id)) {
            return Err(read_error(
                &sidecar,
                format!(
                    "object id {missing} is used by '{}' but has no row here",
                    path.display()
                ),
            ));
        }
        return Ok(objects);
    }
    let source = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    Ok(ids
        .into_iter()
        .map(|id| ObjectInfo {
            id,
            kind: if id == TERRAIN_ID {
                ObjectKind::Terrain
            } else {
                ObjectKind::Added
            },
            source: source.clone(),
            feature_id: None,
            base_z: None,
            top_z: None,
            footprint_area_m2: None,
        })
        .collect())
}

/// Checks a mesh read from a file, naming the file in the error.
fn check_read(mesh: &Mesh, path: &Path) -> Result<(), SceneError> {
    mesh.sanity_check()
        .map_err(|e| read_error(path, format!("invalid mesh: {e}")))
}
