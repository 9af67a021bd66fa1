//! GIS building blocks for sitecast: coordinate reference systems and
//! transformations (GDAL/PROJ), pure-Rust geodesy (ellipsoids, geodetic ↔
//! ECEF ↔ local ENU), local f64 origins for large projected coordinates,
//! windowed DTM reads with bilinear sampling (warped onto the site CRS when the
//! raster is in another one), building footprints from any
//! OGR vector source, and atomic GeoTIFF/GeoPackage writers.
//!
//! Conventions: metres and SI units; angles in radians except where a name
//! ends in `_deg`; world coordinates are f64 in the site's projected CRS with
//! x east, y north, z up. GDAL types never appear in the public API.
//!
//! # Example
//!
//! ```
//! use sitecast_geo::geodesy::{Ellipsoid, EnuFrame, Geodetic};
//! use sitecast_geo::local_frame::LocalFrame;
//! use nalgebra::Point3;
//!
//! // A local east-north-up frame at a visibility meter near Trappes.
//! let frame = EnuFrame::new(Geodetic::new(48.7745, 2.0092, 168.0), Ellipsoid::WGS84);
//! let target = Geodetic::new(48.7800, 2.0150, 200.0);
//! let enu = frame.geodetic_to_enu(&target);
//! assert!(enu.x > 400.0 && enu.y > 600.0); // north-east of the meter
//! let back = frame.enu_to_geodetic(&enu);
//! assert!((back.lat_deg - target.lat_deg).abs() < 1e-10);
//! assert!((back.h - target.h).abs() < 1e-6);
//!
//! // Shift Lambert-93 coordinates in f64 before narrowing to f32.
//! let local = LocalFrame::at(Point3::new(650_000.0, 6_860_000.0, 100.0));
//! let p = Point3::new(651_234.5678, 6_861_234.5678, 123.0);
//! let q = local.to_world_f32(local.to_local_f32(&p));
//! assert!((q - p).norm() < 1e-3);
//! ```

pub mod crs;
pub mod dtm;
pub mod error;
pub mod footprints;
mod gdal_messages;
pub mod geodesy;
pub mod local_frame;
mod warp;
pub mod write;

pub use crs::{Bounds2, Crs, Transformer};
pub use dtm::{Dtm, DtmReadOptions, Reprojection};
pub use error::GeoError;
pub use footprints::{
    footprint_fields, read_footprints, AttrValue, Footprint, FootprintSet, Polygon, SkippedFeature,
};
pub use geodesy::{ecef_to_geodetic, geodetic_to_ecef, Ellipsoid, EnuFrame, Geodetic};
pub use local_frame::LocalFrame;
pub use write::{write_footprints_gpkg, write_geotiff_f32, FieldKind, FootprintFeature};
