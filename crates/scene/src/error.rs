//! The crate's error type.
//!
//! Every variant that concerns a file carries its path; messages say what is wrong and, where
//! there is an obvious remedy, what to do about it.

use std::path::PathBuf;

/// Errors returned by `sitecast-scene`.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// A scene or mesh file could not be read, or its content is not what sitecast expects.
    #[error("cannot read '{}': {reason}", path.display())]
    Read {
        /// The file (or folder) read.
        path: PathBuf,
        /// What is wrong and what to do.
        reason: String,
    },

    /// An output file could not be written (nothing is left under its name).
    #[error("cannot write '{}': {reason}", path.display())]
    Write {
        /// The destination file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },

    /// Buildings could not be extruded at all (bad options, or more geometry than a mesh can
    /// index); single bad footprints are skipped and reported instead.
    #[error("cannot extrude the buildings of '{source_name}': {reason}")]
    Buildings {
        /// The footprint source (file or layer name).
        source_name: String,
        /// What is wrong and what to do.
        reason: String,
    },

    /// The terrain could not be meshed (bad options, or no valid DTM cell within the radius).
    #[error("cannot mesh the terrain: {reason}")]
    Terrain {
        /// What is wrong and what to do.
        reason: String,
    },
}
