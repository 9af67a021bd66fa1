//! Meshes added to a scene from files (a mast, a bridge, a building the GIS layer lacks).
//!
//! - OBJ: assumed to be metres with **z up** and x east, y north (the GIS convention, and what
//!   Blender writes with "Up: Z, Forward: Y").
//! - glTF (`.gltf` with its buffers, or `.glb`): metres, glTF's **y up**, converted with
//!   glTF (x, y, z) → ours (x, −z, y), after every node transform of the default scene (or
//!   the first) is applied, in f64.
//!
//! The file's origin is placed at `at` (site CRS, metres) before the shift to the scene's
//! local frame, so nothing large ever passes through f32.

use std::path::Path;

use nalgebra::{Matrix4, Point3, Vector3};
use sitecast_geo::LocalFrame;

use super::obj::{load_obj_text, model_mesh};
use super::{check_read, extension, gltf_input, read_error};
use crate::error::SceneError;
use crate::mesh::{Mesh, ObjectInfo, ObjectKind, NO_OBJECT};

/// How far an added mesh's vertices may lie from its placement, metres: a bridge or a
/// building, not a region.
pub const MAX_ADDED_REACH_M: f64 = 20_000.0;

/// Reads the mesh in `path` (`.obj`, `.gltf` or `.glb`), places its origin at `at` (world
/// position, site CRS, metres), expresses it in `frame` and tags every triangle with `id`
/// (≥ 2). The object row gives the source and the lowest and highest world z. A vertex
/// beyond a plausible object (world height outside the DTM's plausible heights plus
/// [`crate::buildings::MAX_HEIGHT_M`], or farther than [`MAX_ADDED_REACH_M`] from `at`) is an
/// error.
pub fn read_added_mesh(
    path: &Path,
    at: [f64; 3],
    frame: &LocalFrame,
    id: u32,
) -> Result<(Mesh, ObjectInfo), SceneError> {
    if id == NO_OBJECT || id == crate::mesh::TERRAIN_ID {
        return Err(read_error(
            path,
            format!("object id {id} is reserved; added meshes take ids from 2"),
        ));
    }
    if !at.iter().all(|v| v.is_finite()) {
        return Err(read_error(path, format!("placement {at:?} is not finite")));
    }
    // Vertices in the file's own frame converted to ours (x east, y north, z up), f64.
    let (points, triangles) = match extension(path).as_deref() {
        Some("obj") => read_obj_points(path)?,
        Some("gltf") | Some("glb") => read_gltf_points(path)?,
        _ => {
            return Err(read_error(
                path,
                "unsupported mesh format: expected .obj, .gltf or .glb",
            ))
        }
    };
    if triangles.is_empty() {
        return Err(read_error(path, "the file has no triangles"));
    }
    if let Some(p) = points.iter().find(|p| !p.iter().all(|c| c.is_finite())) {
        return Err(read_error(path, format!("non-finite vertex {p:?}")));
    }
    let origin = Vector3::from(at);
    // Heights on Earth, plus the tallest structure: a vertex beyond is a unit or export error
    // (1e12 m), which would otherwise stretch the scene's bounds and its BVH.
    let [lowest, highest] = sitecast_geo::dtm::PLAUSIBLE_HEIGHTS_M;
    let highest = highest + crate::buildings::MAX_HEIGHT_M;
    if let Some((k, p)) = points.iter().enumerate().find(|(_, p)| {
        let z = at[2] + p[2];
        !(lowest..=highest).contains(&z) || p[0].hypot(p[1]) > MAX_ADDED_REACH_M
    }) {
        return Err(read_error(
            path,
            format!(
                "vertex {} at {:?} m from its placement (world height {:.6e} m) is beyond a \
                 plausible object: heights [{lowest}, {highest}] m, within {MAX_ADDED_REACH_M} m \
                 of --at; check the file's units and --at",
                k + 1,
                p,
                at[2] + p[2]
            ),
        ));
    }
    let mut z_range = (f64::INFINITY, f64::NEG_INFINITY);
    let positions = points
        .iter()
        .map(|p| {
            let world = Point3::from(origin + Vector3::from(*p));
            z_range = (z_range.0.min(world.z), z_range.1.max(world.z));
            frame.to_local_f32(&world)
        })
        .collect();
    let mesh = Mesh {
        positions,
        triangle_ids: vec![id; triangles.len()],
        triangles,
    };
    check_read(&mesh, path)?;
    let info = ObjectInfo {
        id,
        kind: ObjectKind::Added,
        source: path.display().to_string(),
        feature_id: None,
        base_z: Some(z_range.0),
        top_z: Some(z_range.1),
        footprint_area_m2: None,
    };
    Ok((mesh, info))
}

type Points = (Vec<[f64; 3]>, Vec<[u32; 3]>);

/// Every model of an OBJ file, merged; z up already.
fn read_obj_points(path: &Path) -> Result<Points, SceneError> {
    let text = std::fs::read_to_string(path).map_err(|e| read_error(path, e.to_string()))?;
    let mut merged = Mesh::default();
    for model in load_obj_text(&text).map_err(|e| read_error(path, e))? {
        // The id is a placeholder here: the caller tags the merged mesh.
        merged.append(&model_mesh(&model.mesh, 1));
    }
    let points = merged.positions.iter().map(|p| p.map(f64::from)).collect();
    // Degenerate faces (a repeated vertex) have no surface; drop them rather than the file.
    let triangles = merged
        .triangles
        .into_iter()
        .filter(|t| t[0] != t[1] && t[1] != t[2] && t[0] != t[2])
        .collect();
    Ok((points, triangles))
}

/// Every triangle primitive of the default scene (or the first), node transforms applied.
fn read_gltf_points(path: &Path) -> Result<Points, SceneError> {
    let bytes = std::fs::read(path).map_err(|e| read_error(path, e.to_string()))?;
    let gltf = gltf_input::parse(&bytes).map_err(|reason| read_error(path, reason))?;
    let buffers = gltf::import_buffers(&gltf.document, path.parent(), gltf.blob)
        .map_err(|e| read_error(path, format!("cannot load the glTF file's buffers: {e}")))?;
    let document = gltf.document;
    let scene = document
        .default_scene()
        .or_else(|| document.scenes().next())
        .ok_or_else(|| read_error(path, "the file has no scene"))?;
    let mut out: Points = (Vec::new(), Vec::new());
    let mut stack: Vec<(gltf::Node, Matrix4<f64>)> =
        scene.nodes().map(|n| (n, Matrix4::identity())).collect();
    while let Some((node, parent)) = stack.pop() {
        let local = Matrix4::from(node.transform().matrix()).cast::<f64>();
        let world = parent * local;
        if let Some(mesh) = node.mesh() {
            for primitive in mesh.primitives() {
                add_primitive(&primitive, &buffers, &world, &mut out).map_err(|reason| {
                    read_error(
                        path,
                        format!(
                            "mesh {} primitive {}: {reason}",
                            mesh.index(),
                            primitive.index()
                        ),
                    )
                })?;
            }
        }
        stack.extend(node.children().map(|c| (c, world)));
    }
    Ok(out)
}

fn add_primitive(
    primitive: &gltf::Primitive,
    buffers: &[gltf::buffer::Data],
    world: &Matrix4<f64>,
    out: &mut Points,
) -> Result<(), String> {
    use gltf::mesh::Mode;
    gltf_input::check_types(primitive)?;
    let reader = primitive.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
    let positions: Vec<[f32; 3]> = reader
        .read_positions()
        .ok_or("no POSITION attribute")?
        .collect();
    let n = positions.len() as u32;
    let indices: Vec<u32> = match reader.read_indices() {
        Some(i) => i.into_u32().collect(),
        None => (0..n).collect(),
    };
    if let Some(&i) = indices.iter().find(|&&i| i >= n) {
        return Err(format!("index {i} out of range for {n} vertices"));
    }
    let triangles: Vec<[u32; 3]> = match primitive.mode() {
        Mode::Triangles => indices
            .chunks_exact(3)
            .map(|t| [t[0], t[1], t[2]])
            .collect(),
        Mode::TriangleStrip => indices
            .windows(3)
            .enumerate()
            // Every other strip triangle is flipped to keep one winding.
            .map(|(k, t)| {
                if k % 2 == 0 {
                    [t[0], t[1], t[2]]
                } else {
                    [t[1], t[0], t[2]]
                }
            })
            .collect(),
        Mode::TriangleFan => indices
            .windows(2)
            .skip(1)
            .map(|t| [indices[0], t[0], t[1]])
            .collect(),
        // Points and lines have no surface to hit.
        _ => return Ok(()),
    };
    // A mirroring transform (negative determinant) reverses the winding; flip it back so
    // triangles stay counter-clockwise seen from outside.
    let mirrored = world.fixed_view::<3, 3>(0, 0).determinant() < 0.0;
    let base = out.0.len() as u32;
    out.0.extend(positions.iter().map(|p| {
        let q = world.transform_point(&Point3::new(p[0], p[1], p[2]).cast::<f64>());
        // glTF y up → ours z up.
        [q.x, -q.z, q.y]
    }));
    out.1.extend(
        triangles
            .into_iter()
            // Degenerate strip/fan triangles (restarts) repeat a vertex: drop them.
            .filter(|t| t[0] != t[1] && t[1] != t[2] && t[0] != t[2])
            .map(|[a, b, c]| {
                if mirrored {
                    [base + a, base + c, base + b]
                } else {
                    [base + a, base + b, base + c]
                }
            }),
    );
    Ok(())
}
