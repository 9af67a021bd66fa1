//! Errors of the calibrations, with what went wrong and what to do about it.

use crate::views::ViewsError;

/// A calibration that could not be done.
#[derive(Debug, thiserror::Error)]
pub enum CalibError {
    /// The views file itself is unusable.
    #[error(transparent)]
    Views(#[from] ViewsError),
    /// The corners of one view do not define a homography.
    #[error("view \"{view}\": {reason}")]
    DegenerateView {
        /// The view id.
        view: String,
        /// Why, e.g. the corners are collinear.
        reason: String,
    },
    /// The board orientations do not determine the focal length and principal point.
    #[error(
        "calibration failed: the views do not constrain the focal length (all {views} boards \
         are nearly parallel to each other{detail}); photograph the target tilted by 30–45° in \
         several directions"
    )]
    ParallelBoards {
        /// Number of usable views.
        views: usize,
        /// More detail on what was found, starting with "; " (or empty).
        detail: String,
    },
    /// A parameter is not determined by the data (its standard deviation is a large fraction
    /// of its value, or the normal equations are singular).
    #[error(
        "calibration failed: {parameter} is not determined by the views ({reason}); photograph \
         the target tilted by 30–45° in several directions, at several distances and across \
         the whole image, or fix the parameter"
    )]
    Unconstrained {
        /// The parameter, e.g. "fx".
        parameter: String,
        /// Why, e.g. "σ = 40 % of its value".
        reason: String,
    },
    /// Outlier rejection (or failed initialisations) left too few views.
    #[error(
        "fewer than {minimum} usable views after excluding outliers ({usable} left of {total}: \
         {excluded}); take more photos of the target or check the corner detection"
    )]
    TooFewViews {
        /// Views still usable.
        usable: usize,
        /// Views given.
        total: usize,
        /// Minimum needed.
        minimum: usize,
        /// Which views were excluded and why.
        excluded: String,
    },
    /// The optimisation did not reach a usable solution.
    #[error("calibration failed: {0}")]
    Failed(String),
    /// Positions could not be brought into the site CRS.
    #[error(
        "{what}: cannot convert from {src_crs} to the site CRS {site_crs}: {source}; check both \
         CRS definitions and that the positions are in (lon, lat) or (east, north) order"
    )]
    GeoTransform {
        /// Which positions, e.g. "GPS positions" or "GCP file 'gcp.csv'".
        what: String,
        /// The CRS of the positions.
        src_crs: String,
        /// The site CRS.
        site_crs: String,
        /// What GDAL/PROJ said (boxed: GDAL errors are large and this enum is returned
        /// everywhere).
        source: Box<sitecast_geo::GeoError>,
    },
    /// The georeferenced pose cannot be computed from these inputs.
    #[error("cannot georeference the camera: {item}: {reason}")]
    Georef {
        /// The offending item, e.g. `views[3] "img_0004".antenna` or `target.antenna_offset`.
        item: String,
        /// What is wrong and what to do.
        reason: String,
    },
    /// A ground-control-point file could not be read.
    #[error("cannot read GCP file '{file}': {source}")]
    GcpRead {
        /// The file.
        file: String,
        /// Why.
        source: std::io::Error,
    },
    /// A ground-control-point file has unusable content.
    #[error("GCP file '{file}', line {line}, column '{column}': {reason}")]
    GcpFile {
        /// The file.
        file: String,
        /// 1-based line number.
        line: usize,
        /// The column's header name (or "(header)" / "(row)" for whole-line problems).
        column: String,
        /// What is wrong and what is expected.
        reason: String,
    },
    /// The camera cannot be resected from the ground control points.
    #[error("cannot resect the camera from the GCPs: {reason}")]
    Resection {
        /// Why, and what to do about it.
        reason: String,
    },
}
