//! Why a report could not be made. Every variant names the file it is about.

use std::path::PathBuf;

/// What went wrong making a report: bad input (a run-folder file that exists but cannot be
/// read or is malformed; see [`ReportError::is_bad_input`]) or a failure to draw or write.
/// A missing file is never an error: its section says which step writes it.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The run folder is not a folder.
    #[error("run folder '{}': {reason}", .path.display())]
    RunFolder {
        /// The folder given.
        path: PathBuf,
        /// Why it cannot be used.
        reason: String,
    },
    /// A file exists but cannot be read (permissions, not UTF-8, a folder in its place).
    #[error("cannot read '{}': {reason}", .path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A file exists but its content is not what its format says.
    #[error("'{}' is malformed: {reason}", .path.display())]
    Malformed {
        /// The file.
        path: PathBuf,
        /// What is wrong, with the key or line where known.
        reason: String,
    },
    /// The camera file is unreadable or malformed (its message names the file and key).
    #[error(transparent)]
    Camera(#[from] sitecast_camera::CameraFileError),
    /// model.json is unreadable or malformed (its message names the file).
    #[error(transparent)]
    Model(#[from] sitecast_visibility::model_file::ModelFileError),
    /// The series index named by model.json is unreadable or has no usable header.
    #[error(transparent)]
    Index(#[from] sitecast_visibility::SeriesError),
    /// A chart could not be drawn (its message names the chart file).
    #[error("cannot draw a chart of the report: {0}")]
    Chart(#[from] sitecast_plot::PlotError),
    /// The temporary folder for the charts could not be made.
    #[error("cannot create a temporary folder for the report's charts: {0}")]
    TempDir(std::io::Error),
    /// The report could not be written; a previous report under that name is untouched.
    #[error("cannot write report '{}': {source}", .path.display())]
    Write {
        /// The report file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}

impl ReportError {
    /// True when the run folder's content is at fault (the CLI exits with status 2), false
    /// when making the report failed (exit 1).
    pub fn is_bad_input(&self) -> bool {
        match self {
            ReportError::RunFolder { .. }
            | ReportError::Read { .. }
            | ReportError::Malformed { .. }
            | ReportError::Camera(_)
            | ReportError::Model(_)
            | ReportError::Index(_) => true,
            ReportError::Chart(_) | ReportError::TempDir(_) | ReportError::Write { .. } => false,
        }
    }
}
