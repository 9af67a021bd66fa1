//! The crate's error type.
//!
//! Every variant that concerns a file carries its path, and the messages say
//! what is wrong and, where there is an obvious remedy, what to do about it.

use std::path::PathBuf;

/// Errors returned by `sitecast-geo`.
#[derive(Debug, thiserror::Error)]
pub enum GeoError {
    /// A CRS definition could not be parsed or a CRS query failed.
    #[error("invalid CRS '{definition}': {reason}")]
    Crs {
        /// The definition as given (EPSG code, WKT, PROJ string, ...).
        definition: String,
        /// What went wrong.
        reason: String,
    },

    /// A coordinate transformation could not be created or applied.
    #[error("cannot transform coordinates from '{src_crs}' to '{dst_crs}': {reason}")]
    Transform {
        /// Name of the source CRS.
        src_crs: String,
        /// Name of the destination CRS.
        dst_crs: String,
        /// What went wrong.
        reason: String,
    },

    /// An argument was not acceptable (non-finite number, negative radius, ...).
    #[error("invalid argument: {0}")]
    InvalidInput(String),

    /// A DTM raster could not be read.
    #[error("error reading DTM '{}': {reason}", path.display())]
    Dtm {
        /// The raster file.
        path: PathBuf,
        /// What is wrong and what to do.
        reason: String,
    },

    /// A DTM read would make more cells than the reader allows ([`crate::DtmReadOptions`]
    /// `max_cells`, the caller's memory budget), found before any is allocated.
    #[error(
        "error reading DTM '{}': {what} would make {width} × {height} cells, more than the \
         {limit} allowed; read it coarser or reduce the radius",
        path.display()
    )]
    TooManyCells {
        /// The raster file.
        path: PathBuf,
        /// What would make them: the window read, or the grid it is reprojected to.
        what: String,
        /// Columns.
        width: u64,
        /// Rows.
        height: u64,
        /// The most allowed.
        limit: u64,
    },

    /// A vector (footprint) source could not be read.
    #[error("error reading footprints '{}': {reason}", path.display())]
    Vector {
        /// The vector source.
        path: PathBuf,
        /// What is wrong and what to do.
        reason: String,
    },

    /// An output file could not be written.
    #[error("error writing '{}': {reason}", path.display())]
    Write {
        /// The destination file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
}

impl GeoError {
    pub(crate) fn dtm(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        GeoError::Dtm {
            path: path.into(),
            reason: reason.into(),
        }
    }

    pub(crate) fn vector(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        GeoError::Vector {
            path: path.into(),
            reason: reason.into(),
        }
    }

    pub(crate) fn write(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        GeoError::Write {
            path: path.into(),
            reason: reason.into(),
        }
    }
}

/// Rejects NaN and infinities at the point where numbers enter the crate.
pub(crate) fn ensure_finite(what: &str, values: &[f64]) -> Result<(), GeoError> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(GeoError::InvalidInput(format!(
            "{what} must be finite, got {values:?}"
        )))
    }
}
