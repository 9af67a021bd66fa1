//! The 3D model of a camera's surroundings: a terrain surface from a DTM (a regular grid near
//! the camera, an error-bounded TIN beyond), LOD1 buildings extruded from GIS footprints, each
//! triangle tagged with its object id, written to and read from glTF and OBJ.
//!
//! ```
//! use sitecast_scene::mesh::{Mesh, TERRAIN_ID};
//!
//! let mut terrain = Mesh::default();
//! terrain.positions = vec![[0.0, 0.0, 0.0], [10.0, 0.0, 0.5], [0.0, 10.0, 0.2]];
//! terrain.triangles = vec![[0, 1, 2]];
//! terrain.triangle_ids = vec![TERRAIN_ID];
//! terrain.sanity_check().unwrap();
//! ```

pub mod buildings;
pub mod error;
pub mod io;
pub mod mesh;
pub mod terrain;
