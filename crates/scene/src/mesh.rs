//! The scene mesh: triangles tagged with object ids, in f32 relative to an f64 origin.
//!
//! Object ids follow docs/conventions.md: 0 = no object (reserved for depth maps, never on a
//! triangle), 1 = terrain, 2.. = buildings and added meshes. Positions are metres east, north,
//! up relative to [`Scene::origin`] (a [`sitecast_geo::LocalFrame`] origin): geometry is shifted
//! in f64 before it is narrowed to f32, so Lambert-93 magnitudes lose no millimetres.

use serde::{Deserialize, Serialize};

/// Reserved: no object (sky or beyond the model, in depth maps).
pub const NO_OBJECT: u32 = 0;
/// The terrain's object id.
pub const TERRAIN_ID: u32 = 1;
/// The first id of buildings and added meshes.
pub const FIRST_OBJECT_ID: u32 = 2;

/// Indexed triangles with one object id each.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    /// Vertex positions, metres, relative to the scene origin (east, north, up).
    pub positions: Vec<[f32; 3]>,
    /// Counter-clockwise seen from outside (right-hand rule: the normal points outwards, or
    /// up for terrain).
    pub triangles: Vec<[u32; 3]>,
    /// Object id of each triangle.
    pub triangle_ids: Vec<u32>,
}

/// A broken mesh invariant, found by [`Mesh::sanity_check`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MeshError {
    /// `triangle_ids` and `triangles` differ in length.
    #[error("mesh has {triangles} triangles but {ids} triangle ids")]
    IdCount {
        /// Triangles.
        triangles: usize,
        /// Ids.
        ids: usize,
    },
    /// A triangle refers to a vertex that does not exist.
    #[error("triangle {triangle} refers to vertex {vertex}, but the mesh has {vertices} vertices")]
    IndexOutOfRange {
        /// Triangle index.
        triangle: usize,
        /// Bad vertex index.
        vertex: u32,
        /// Vertex count.
        vertices: usize,
    },
    /// A vertex position is NaN or infinite.
    #[error("vertex {vertex} has a non-finite position {position:?}")]
    NonFinite {
        /// Vertex index.
        vertex: usize,
        /// Its position.
        position: [f32; 3],
    },
    /// A triangle repeats a vertex.
    #[error("triangle {triangle} repeats a vertex: {indices:?}")]
    RepeatedVertex {
        /// Triangle index.
        triangle: usize,
        /// Its indices.
        indices: [u32; 3],
    },
    /// A triangle carries the reserved id 0.
    #[error("triangle {triangle} has object id 0, which is reserved for 'no object'")]
    ReservedId {
        /// Triangle index.
        triangle: usize,
    },
}

impl Mesh {
    /// Number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }

    /// Number of vertices.
    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }

    /// Appends `other`, re-indexing its triangles.
    pub fn append(&mut self, other: &Mesh) {
        let offset = self.positions.len() as u32;
        self.positions.extend_from_slice(&other.positions);
        self.triangles.extend(
            other
                .triangles
                .iter()
                .map(|t| [t[0] + offset, t[1] + offset, t[2] + offset]),
        );
        self.triangle_ids.extend_from_slice(&other.triangle_ids);
    }

    /// Checks the invariants every producer and reader must keep: one id per triangle, no id
    /// 0, indices in range, no repeated vertex in a triangle, finite positions.
    pub fn sanity_check(&self) -> Result<(), MeshError> {
        if self.triangle_ids.len() != self.triangles.len() {
            return Err(MeshError::IdCount {
                triangles: self.triangles.len(),
                ids: self.triangle_ids.len(),
            });
        }
        if let Some((vertex, p)) = self
            .positions
            .iter()
            .enumerate()
            .find(|(_, p)| p.iter().any(|c| !c.is_finite()))
        {
            return Err(MeshError::NonFinite {
                vertex,
                position: *p,
            });
        }
        let n = self.positions.len();
        for (i, (t, &id)) in self.triangles.iter().zip(&self.triangle_ids).enumerate() {
            if let Some(&v) = t.iter().find(|&&v| v as usize >= n) {
                return Err(MeshError::IndexOutOfRange {
                    triangle: i,
                    vertex: v,
                    vertices: n,
                });
            }
            if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
                return Err(MeshError::RepeatedVertex {
                    triangle: i,
                    indices: *t,
                });
            }
            if id == NO_OBJECT {
                return Err(MeshError::ReservedId { triangle: i });
            }
        }
        Ok(())
    }
}

/// What an object is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectKind {
    /// The DTM surface.
    Terrain,
    /// An LOD1 building extruded from a footprint.
    Building,
    /// A mesh added from a file (a mast, a bridge).
    Added,
}

/// One row of `objects.csv`: what an object id stands for, to join it back to the GIS layer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectInfo {
    /// Object id (1 terrain, 2.. others).
    pub id: u32,
    /// Kind.
    pub kind: ObjectKind,
    /// Source file.
    pub source: String,
    /// Feature id in the source layer (the `ID` attribute, else the OGR fid), if any.
    pub feature_id: Option<String>,
    /// Base altitude, metres (buildings: the ground under the footprint).
    pub base_z: Option<f64>,
    /// Top altitude, metres (buildings: the flat roof).
    pub top_z: Option<f64>,
    /// Footprint area, square metres (buildings).
    pub footprint_area_m2: Option<f64>,
}

/// A scene: the mesh, its origin and CRS, and what each object id is.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// Projected CRS of the origin, e.g. `"EPSG:2154"`.
    pub crs: String,
    /// The origin of every position, in the CRS, metres.
    pub origin: [f64; 3],
    /// The triangles.
    pub mesh: Mesh,
    /// One entry per object id used in the mesh.
    pub objects: Vec<ObjectInfo>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(id: u32) -> Mesh {
        Mesh {
            positions: vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [1.0, 1.0, 0.0],
                [0.0, 1.0, 0.0],
            ],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
            triangle_ids: vec![id, id],
        }
    }

    #[test]
    fn append_reindexes_and_keeps_ids() {
        let mut m = square(TERRAIN_ID);
        m.append(&square(FIRST_OBJECT_ID));
        assert_eq!(m.triangles[2], [4, 5, 6]);
        assert_eq!(m.triangle_ids, vec![1, 1, 2, 2]);
        m.sanity_check().unwrap();
    }

    #[test]
    fn sanity_check_finds_each_broken_invariant() {
        let mut m = square(1);
        m.triangle_ids.pop();
        assert!(matches!(m.sanity_check(), Err(MeshError::IdCount { .. })));
        let mut m = square(1);
        m.triangles[1][2] = 9;
        assert!(matches!(
            m.sanity_check(),
            Err(MeshError::IndexOutOfRange { vertex: 9, .. })
        ));
        let mut m = square(1);
        m.positions[2][1] = f32::NAN;
        assert!(matches!(
            m.sanity_check(),
            Err(MeshError::NonFinite { vertex: 2, .. })
        ));
        let mut m = square(1);
        m.triangles[0] = [0, 0, 2];
        assert!(matches!(
            m.sanity_check(),
            Err(MeshError::RepeatedVertex { .. })
        ));
        assert!(matches!(
            square(0).sanity_check(),
            Err(MeshError::ReservedId { triangle: 0 })
        ));
    }
}
