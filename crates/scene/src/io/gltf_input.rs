//! glTF input, checked where the gltf crate (1.4) panics instead of returning an error
//! (found by fuzzing, issue 15): its validation indexes a primitive's `POSITION` accessor
//! before checking that the accessor exists, and its readers of positions and indices reach
//! `unreachable!()` on component types glTF does not allow there, and its glb reader subtracts
//! the header's size from the declared length before comparing them (an overflow, a panic in
//! a debug build). Both readers of glTF,
//! [`super::read_glb`] and [`super::read_added_mesh`], go through here.

use gltf::accessor::{DataType, Dimensions};
use gltf::mesh::Semantic;

/// Parses a glTF (JSON) or glb file and validates it, every attribute's accessor index first.
pub(super) fn parse(bytes: &[u8]) -> Result<gltf::Gltf, String> {
    check_glb_length(bytes)?;
    let unchecked = gltf::Gltf::from_slice_without_validation(bytes)
        .map_err(|e| format!("not a valid glTF file: {e}"))?;
    let json = unchecked.document.as_json();
    for (m, mesh) in json.meshes.iter().enumerate() {
        for (p, primitive) in mesh.primitives.iter().enumerate() {
            for index in primitive.attributes.values() {
                if index.value() >= json.accessors.len() {
                    return Err(format!(
                        "not a valid glTF file: mesh {m} primitive {p} names accessor {}, \
                         the file has {}",
                        index.value(),
                        json.accessors.len()
                    ));
                }
            }
        }
    }
    let document = gltf::Document::from_json(unchecked.document.into_json())
        .map_err(|e| format!("not a valid glTF file: {e}"))?;
    Ok(gltf::Gltf {
        document,
        blob: unchecked.blob,
    })
}

/// The size of a glb header: magic, version, length (u32 each).
const GLB_HEADER_BYTES: usize = 12;

/// A glb (starting with the `glTF` magic) must declare a length that holds its own header.
fn check_glb_length(bytes: &[u8]) -> Result<(), String> {
    if !bytes.starts_with(b"glTF") || bytes.len() < GLB_HEADER_BYTES {
        return Ok(());
    }
    let declared = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize;
    if declared < GLB_HEADER_BYTES {
        return Err(format!(
            "not a valid glTF file: the glb header declares {declared} bytes, less than the \
             header's own {GLB_HEADER_BYTES}"
        ));
    }
    Ok(())
}

/// Checks that a primitive's positions are float VEC3 and its indices unsigned scalars, the
/// only types the gltf reader handles (glTF requires them).
pub(super) fn check_types(primitive: &gltf::Primitive) -> Result<(), String> {
    if let Some(a) = primitive.get(&Semantic::Positions) {
        if (a.data_type(), a.dimensions()) != (DataType::F32, Dimensions::Vec3) {
            return Err(format!(
                "POSITION is {:?} {:?}, glTF requires float VEC3",
                a.data_type(),
                a.dimensions()
            ));
        }
    }
    if let Some(a) = primitive.indices() {
        if !matches!(a.data_type(), DataType::U8 | DataType::U16 | DataType::U32)
            || a.dimensions() != Dimensions::Scalar
        {
            return Err(format!(
                "the indices are {:?} {:?}, glTF requires unsigned scalars",
                a.data_type(),
                a.dimensions()
            ));
        }
    }
    Ok(())
}
