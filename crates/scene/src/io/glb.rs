//! `scene.glb`: the scene as glTF 2.0 binary, one node, one mesh, one triangle primitive.
//!
//! - `POSITION` (float VEC3, with the `min`/`max` glTF requires) holds the positions relative
//!   to the scene origin, converted to glTF's y-up axes: ours (x east, y north, z up) →
//!   glTF (x, z, −y).
//! - The node's `translation` is the origin in the same axes (x, z, −y), so a viewer that keeps
//!   node transforms places the model at its site coordinates. glTF readers usually hold
//!   translations in `f32` (0.5 m steps at Lambert-93 northings), so the exact `f64` origin and
//!   the CRS are also stored as `{"crs", "origin": [x, y, z]}` (site CRS, our axes) in the
//!   node's and the asset's `extras`; [`read_glb`] uses those.
//! - `_FEATURE_ID_0` holds the object id of every vertex (EXT_mesh_features, `featureIds:
//!   [{"attribute": 0, "featureCount", "nullFeatureId": 0}]`), as `FLOAT`: glTF forbids
//!   `UNSIGNED_INT` vertex attributes, and a float holds every integer up to 2²⁴ exactly.
//!   Vertices shared by triangles of different objects are duplicated so that each triangle's
//!   three vertices carry its id.
//! - No normals: glTF viewers then compute flat normals, which is what LOD1 blocks need.

use std::collections::HashMap;
use std::path::Path;

use gltf::mesh::Semantic;
use serde_json::{json, Value};

use super::{
    check_read, check_writable, gltf_input, objects_for, read_error, write_atomic, write_error,
};
use crate::error::SceneError;
use crate::mesh::{Mesh, Scene};

/// The vertex attribute holding object ids (EXT_mesh_features' `_FEATURE_ID_n`, n = 0).
pub const FEATURE_ID_ATTRIBUTE: &str = "_FEATURE_ID_0";

/// The largest id a `FLOAT` accessor holds exactly (every integer up to 2²⁴).
const MAX_FLOAT_ID: u32 = 1 << 24;

const GLB_MAGIC: &[u8; 4] = b"glTF";
const CHUNK_JSON: u32 = 0x4E4F_534A;
const CHUNK_BIN: u32 = 0x004E_4942;
const FLOAT: u32 = 5126;
const UNSIGNED_BYTE: u32 = 5121;
const UNSIGNED_SHORT: u32 = 5123;
const UNSIGNED_INT: u32 = 5125;
const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
const TRIANGLES: u32 = 4;

/// Our axes (x east, y north, z up) → glTF's (x, y up, z south).
fn to_gltf_axes([x, y, z]: [f32; 3]) -> [f32; 3] {
    [x, z, -y]
}

/// glTF's axes → ours; exact inverse of [`to_gltf_axes`] (a negation loses nothing).
fn from_gltf_axes([x, y, z]: [f32; 3]) -> [f32; 3] {
    [x, -z, y]
}

/// Writes `scene` as glTF 2.0 binary at `path`, atomically. The object table is not in the
/// file: write `objects.csv` beside it ([`super::write_objects_csv`]).
pub fn write_glb(scene: &Scene, path: &Path) -> Result<(), SceneError> {
    check_writable(scene, path)?;
    let mesh = &scene.mesh;
    if let Some(&id) = mesh.triangle_ids.iter().find(|&&id| id > MAX_FLOAT_ID) {
        return Err(write_error(
            path,
            format!("object id {id} exceeds {MAX_FLOAT_ID}, the largest a glTF float feature id holds exactly"),
        ));
    }

    // One output vertex per (input vertex, object id): a vertex shared by two objects is
    // duplicated so each triangle's corners carry its own id.
    let mut remap: HashMap<(u32, u32), u32> = HashMap::new();
    let mut positions: Vec<[f32; 3]> = Vec::with_capacity(mesh.positions.len());
    let mut ids: Vec<f32> = Vec::with_capacity(mesh.positions.len());
    let mut indices: Vec<u32> = Vec::with_capacity(mesh.triangles.len() * 3);
    for (triangle, &id) in mesh.triangles.iter().zip(&mesh.triangle_ids) {
        for &v in triangle {
            let next = positions.len() as u32;
            let out = *remap.entry((v, id)).or_insert(next);
            if out == next {
                positions.push(to_gltf_axes(mesh.positions[v as usize]));
                ids.push(id as f32);
            }
            indices.push(out);
        }
    }
    let (min, max) = bounds(&positions);
    let mut distinct = mesh.triangle_ids.clone();
    distinct.sort_unstable();
    distinct.dedup();

    let mut bin: Vec<u8> = Vec::with_capacity(positions.len() * 16 + indices.len() * 4);
    bin.extend(positions.iter().flatten().flat_map(|c| c.to_le_bytes()));
    let ids_offset = bin.len();
    bin.extend(ids.iter().flat_map(|c| c.to_le_bytes()));
    let indices_offset = bin.len();
    bin.extend(indices.iter().flat_map(|c| c.to_le_bytes()));
    // Every section is a multiple of 4 bytes (f32 and u32 items), so each accessor starts
    // 4-byte aligned, as glTF requires; the chunk padding below is then a no-op for BIN.

    let [ox, oy, oz] = scene.origin;
    let georef = json!({"crs": scene.crs, "origin": scene.origin});
    let document = json!({
        "asset": {
            "version": "2.0",
            "generator": concat!("sitecast-scene ", env!("CARGO_PKG_VERSION")),
            "extras": georef,
        },
        "extensionsUsed": ["EXT_mesh_features"],
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{
            "name": "sitecast scene",
            "mesh": 0,
            "translation": [ox, oz, -oy],
            "extras": georef,
        }],
        "meshes": [{
            "name": "scene",
            "primitives": [{
                "attributes": {"POSITION": 0, FEATURE_ID_ATTRIBUTE: 1},
                "indices": 2,
                "mode": TRIANGLES,
                "extensions": {"EXT_mesh_features": {"featureIds": [{
                    "featureCount": distinct.len(),
                    "attribute": 0,
                    "nullFeatureId": 0,
                }]}},
            }],
        }],
        "accessors": [
            {"bufferView": 0, "componentType": FLOAT, "count": positions.len(),
             "type": "VEC3", "min": min, "max": max},
            {"bufferView": 1, "componentType": FLOAT, "count": ids.len(), "type": "SCALAR"},
            {"bufferView": 2, "componentType": UNSIGNED_INT, "count": indices.len(),
             "type": "SCALAR"},
        ],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": ids_offset, "target": ARRAY_BUFFER},
            {"buffer": 0, "byteOffset": ids_offset, "byteLength": indices_offset - ids_offset,
             "target": ARRAY_BUFFER},
            {"buffer": 0, "byteOffset": indices_offset,
             "byteLength": bin.len() - indices_offset, "target": ELEMENT_ARRAY_BUFFER},
        ],
        "buffers": [{"byteLength": bin.len()}],
    });
    let bytes = glb_container(&document, bin);
    write_atomic(path, &bytes)
}

/// Min and max of each coordinate, as the f64 values of the stored f32s (so they match the
/// data exactly, as the validator checks).
fn bounds(positions: &[[f32; 3]]) -> ([f64; 3], [f64; 3]) {
    let mut min = [f32::INFINITY; 3];
    let mut max = [f32::NEG_INFINITY; 3];
    for p in positions {
        for k in 0..3 {
            min[k] = min[k].min(p[k]);
            max[k] = max[k].max(p[k]);
        }
    }
    (min.map(f64::from), max.map(f64::from))
}

/// The GLB container: 12-byte header, JSON chunk padded with spaces, BIN chunk padded with
/// zeros, each chunk a multiple of 4 bytes long.
fn glb_container(document: &Value, mut bin: Vec<u8>) -> Vec<u8> {
    let mut json_bytes = document.to_string().into_bytes();
    while json_bytes.len() % 4 != 0 {
        json_bytes.push(b' ');
    }
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    let total = 12 + 8 + json_bytes.len() + 8 + bin.len();
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(GLB_MAGIC);
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(json_bytes.len() as u32).to_le_bytes());
    out.extend_from_slice(&CHUNK_JSON.to_le_bytes());
    out.extend_from_slice(&json_bytes);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(&CHUNK_BIN.to_le_bytes());
    out.extend_from_slice(&bin);
    out
}

/// Reads a `scene.glb` written by [`write_glb`]: positions back in our axes, triangle ids from
/// `_FEATURE_ID_0`, origin and CRS from the `extras`, objects from `objects.csv` beside it when
/// present (else ids only: 1 terrain, others added).
pub fn read_glb(path: &Path) -> Result<Scene, SceneError> {
    let bytes = std::fs::read(path).map_err(|e| read_error(path, e.to_string()))?;
    let gltf = gltf_input::parse(&bytes).map_err(|reason| read_error(path, reason))?;
    let blob = gltf.blob.as_deref();

    let mesh_nodes: Vec<_> = gltf.nodes().filter(|n| n.mesh().is_some()).collect();
    let [node] = mesh_nodes.as_slice() else {
        return Err(read_error(
            path,
            format!(
                "expected one node with a mesh (a sitecast scene), found {}",
                mesh_nodes.len()
            ),
        ));
    };
    let (crs, origin) = georeference(node.extras())
        .or_else(|| georeference(&gltf.document.as_json().asset.extras))
        .ok_or_else(|| {
            read_error(
                path,
                "no {\"crs\", \"origin\"} in the node's or the asset's extras: not a sitecast scene",
            )
        })?;

    let mut mesh = Mesh::default();
    let gltf_mesh = node.mesh().expect("filtered on having a mesh");
    for (p, primitive) in gltf_mesh.primitives().enumerate() {
        let part = read_primitive(&primitive, blob)
            .map_err(|reason| read_error(path, format!("primitive {p}: {reason}")))?;
        mesh.append(&part);
    }
    check_read(&mesh, path)?;
    let objects = objects_for(path, &mesh)?;
    Ok(Scene {
        crs,
        origin,
        mesh,
        objects,
    })
}

/// `{"crs": string, "origin": [x, y, z]}` from an extras value, if it is there and finite.
fn georeference(extras: &gltf::json::Extras) -> Option<(String, [f64; 3])> {
    let value: Value = serde_json::from_str(extras.as_ref()?.get()).ok()?;
    let crs = value.get("crs")?.as_str()?.to_string();
    let origin = value.get("origin")?.as_array()?;
    let mut out = [0.0; 3];
    if origin.len() != 3 {
        return None;
    }
    for (o, v) in out.iter_mut().zip(origin) {
        *o = v.as_f64().filter(|v| v.is_finite())?;
    }
    Some((crs, out))
}

/// One triangle primitive with positions, indices and `_FEATURE_ID_0`, its data in `blob`
/// (the GLB binary chunk; a scene file never refers to external buffers).
fn read_primitive(primitive: &gltf::Primitive, blob: Option<&[u8]>) -> Result<Mesh, String> {
    let buffer_data = |buffer: gltf::Buffer| match buffer.source() {
        gltf::buffer::Source::Bin => blob,
        gltf::buffer::Source::Uri(_) => None,
    };
    if primitive.mode() != gltf::mesh::Mode::Triangles {
        return Err(format!("mode {:?}, expected triangles", primitive.mode()));
    }
    gltf_input::check_types(primitive)?;
    let reader = primitive.reader(buffer_data);
    let positions: Vec<[f32; 3]> = reader
        .read_positions()
        .ok_or("no POSITION data in the file's binary chunk")?
        .map(from_gltf_axes)
        .collect();
    // Non-indexed primitives (valid glTF) list their triangles' vertices in order.
    let indices: Vec<u32> = match reader.read_indices() {
        Some(i) => i.into_u32().collect(),
        None => (0..positions.len() as u32).collect(),
    };
    if indices.len() % 3 != 0 {
        return Err(format!("{} indices is not a multiple of 3", indices.len()));
    }
    if let Some(&i) = indices.iter().find(|&&i| i as usize >= positions.len()) {
        return Err(format!(
            "index {i} out of range for {} vertices",
            positions.len()
        ));
    }
    let accessor = primitive
        .get(&Semantic::Extras(FEATURE_ID_ATTRIBUTE[1..].to_string()))
        .ok_or(format!(
            "no {FEATURE_ID_ATTRIBUTE} attribute: the object ids are missing"
        ))?;
    let vertex_ids = read_feature_ids(accessor, blob)?;
    if vertex_ids.len() != positions.len() {
        return Err(format!(
            "{FEATURE_ID_ATTRIBUTE} has {} values for {} vertices",
            vertex_ids.len(),
            positions.len()
        ));
    }
    let mut mesh = Mesh {
        positions,
        ..Mesh::default()
    };
    for (t, corners) in indices.chunks_exact(3).enumerate() {
        let triangle = [corners[0], corners[1], corners[2]];
        let id = vertex_ids[triangle[0] as usize];
        if triangle.iter().any(|&v| vertex_ids[v as usize] != id) {
            return Err(format!(
                "triangle {t}'s vertices carry different object ids in {FEATURE_ID_ATTRIBUTE}"
            ));
        }
        mesh.triangles.push(triangle);
        mesh.triangle_ids.push(id);
    }
    Ok(mesh)
}

/// Feature ids as integers, from a `FLOAT`, `UNSIGNED_BYTE` or `UNSIGNED_SHORT` scalar
/// accessor (the types EXT_mesh_features producers use).
fn read_feature_ids(accessor: gltf::Accessor, blob: Option<&[u8]>) -> Result<Vec<u32>, String> {
    let buffer_data = |buffer: gltf::Buffer| match buffer.source() {
        gltf::buffer::Source::Bin => blob,
        gltf::buffer::Source::Uri(_) => None,
    };
    use gltf::accessor::{DataType, Dimensions, Iter};
    if accessor.dimensions() != Dimensions::Scalar || accessor.normalized() {
        return Err(format!(
            "{FEATURE_ID_ATTRIBUTE} must be a non-normalized scalar accessor"
        ));
    }
    let missing = || format!("{FEATURE_ID_ATTRIBUTE} data is not in the file's binary chunk");
    let expected = (accessor.data_type(), accessor.count());
    let ids: Vec<u32> = match expected.0 {
        DataType::F32 => {
            let values: Vec<f32> = Iter::<f32>::new(accessor, buffer_data)
                .ok_or_else(missing)?
                .collect();
            values
                .into_iter()
                .map(|v| {
                    if v.fract() == 0.0 && (0.0..=MAX_FLOAT_ID as f32).contains(&v) {
                        Ok(v as u32)
                    } else {
                        Err(format!("{FEATURE_ID_ATTRIBUTE} value {v} is not an object id"))
                    }
                })
                .collect::<Result<_, _>>()?
        }
        DataType::U8 => Iter::<u8>::new(accessor, buffer_data)
            .ok_or_else(missing)?
            .map(u32::from)
            .collect(),
        DataType::U16 => Iter::<u16>::new(accessor, buffer_data)
            .ok_or_else(missing)?
            .map(u32::from)
            .collect(),
        other => {
            return Err(format!(
                "{FEATURE_ID_ATTRIBUTE} has component type {other:?}; expected FLOAT ({FLOAT}), UNSIGNED_BYTE ({UNSIGNED_BYTE}) or UNSIGNED_SHORT ({UNSIGNED_SHORT})"
            ))
        }
    };
    if ids.len() != expected.1 {
        return Err(format!(
            "{FEATURE_ID_ATTRIBUTE} holds {} of its {} values",
            ids.len(),
            expected.1
        ));
    }
    Ok(ids)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_conversion_is_a_rotation_and_its_own_exact_inverse() {
        let p = [1.5f32, -2.25, 3.0];
        assert_eq!(to_gltf_axes(p), [1.5, 3.0, 2.25]);
        assert_eq!(from_gltf_axes(to_gltf_axes(p)), p);
        // Up (z) becomes glTF +y; north (y) becomes glTF −z.
        assert_eq!(to_gltf_axes([0.0, 0.0, 1.0]), [0.0, 1.0, 0.0]);
        assert_eq!(to_gltf_axes([0.0, 1.0, 0.0]), [0.0, 0.0, -1.0]);
    }

    #[test]
    fn container_chunks_are_4_byte_aligned() {
        let bytes = glb_container(&json!({"a": 1}), vec![1, 2, 3, 4, 5]);
        assert_eq!(bytes.len() % 4, 0);
        let json_len = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
        assert_eq!(json_len % 4, 0);
        assert_eq!(
            u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize,
            bytes.len()
        );
    }
}
