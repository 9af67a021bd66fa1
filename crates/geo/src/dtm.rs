//! Digital terrain models: windowed raster reads and bilinear height sampling.
//!
//! A [`Dtm`] is a north-up grid of heights read through GDAL from any raster
//! format it supports (GeoTIFF, VRT, ASC, ...). Conventions:
//!
//! * Heights are returned **as stored** in the file, in metres (after
//!   applying the band's scale/offset when the file defines them). For French
//!   RGE ALTI® / LiDAR HD products that means orthometric heights (NGF-IGN69),
//!   not ellipsoidal heights; nothing here converts between the two.
//! * `heights` is row-major, row 0 at the top (north), `f32::NAN` where the
//!   band's nodata value, a NaN or an infinity is stored, or a height outside
//!   [`DtmReadOptions::plausible_heights_m`] (−500 to 9000 m by default); the
//!   last three are counted ([`Dtm::rejected_cells`]) and logged.
//! * The geotransform follows GDAL: pixel `(col, row)` covers
//!   `x ∈ [gt0 + col·gt1, gt0 + (col+1)·gt1]`,
//!   `y ∈ [gt3 + (row+1)·gt5, gt3 + row·gt5]` (`gt5 < 0`), and its height is
//!   attributed to the **cell centre** `(col + 0.5, row + 0.5)`.
//! * Only north-up rasters are supported (no rotation terms, `gt1 > 0`,
//!   `gt5 < 0`); warp others with `gdalwarp` first.
//! * [`Dtm::read_site_window`] gives the grid in the site CRS whatever the
//!   raster's: a raster in another horizontal CRS is warped (bilinear, at its
//!   native resolution, heights kept as given) and says so in
//!   [`Dtm::reprojection`].

use std::path::{Path, PathBuf};

use gdal::raster::{ColorInterpretation, GdalDataType, ResampleAlg};
use gdal::{Dataset, DatasetOptions, GdalOpenFlags};

use crate::crs::{Bounds2, Crs, Transformer};
use crate::error::GeoError;
use crate::geodesy::Ellipsoid;

/// How to read a DTM.
#[derive(Debug, Clone, PartialEq)]
pub struct DtmReadOptions {
    /// Read at a coarser resolution: when the raster's cells are smaller than
    /// this (metres, in the raster CRS's units), the window is read with
    /// cells of at most this size. GDAL then reads from overviews when the
    /// file has suitable ones, else decimates with *average* resampling
    /// (nodata-aware). `None` reads at full resolution.
    pub max_cell_size: Option<f64>,
    /// 1-based band index (default 1).
    pub band: usize,
    /// Heights outside `[min, max]` metres (after scale and offset) are not terrain — a fill
    /// value such as 1e30 or −1e6 that the band does not declare as nodata — and are read as
    /// nodata, counted in [`Dtm::rejected_cells`]. Default [`PLAUSIBLE_HEIGHTS_M`].
    pub plausible_heights_m: [f64; 2],
    /// The most cells a read may make (the window read, and the grid it is reprojected to),
    /// checked before they are allocated: a caller's memory budget over its bytes per cell.
    /// Default [`DEFAULT_MAX_CELLS`].
    pub max_cells: u64,
}

/// The default [`DtmReadOptions::max_cells`]: 1 GB of `f32` heights.
pub const DEFAULT_MAX_CELLS: u64 = 250_000_000;

/// Terrain heights on Earth, metres, with margin: the Dead Sea shore is at −430 m, Everest at
/// 8 849 m.
pub const PLAUSIBLE_HEIGHTS_M: [f64; 2] = [-500.0, 9000.0];

impl Default for DtmReadOptions {
    fn default() -> Self {
        DtmReadOptions {
            max_cell_size: None,
            band: 1,
            plausible_heights_m: PLAUSIBLE_HEIGHTS_M,
            max_cells: DEFAULT_MAX_CELLS,
        }
    }
}

/// Cells of the window read that held no usable height and were made nodata.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RejectedCells {
    /// NaN (where the band's nodata value is another) or infinite.
    pub non_finite: usize,
    /// Finite but outside [`DtmReadOptions::plausible_heights_m`].
    pub implausible: usize,
}

/// A north-up grid of heights with its georeferencing.
#[derive(Debug, Clone)]
pub struct Dtm {
    heights: Vec<f32>,
    width: usize,
    height: usize,
    geotransform: [f64; 6],
    crs: Crs,
    source: Option<PathBuf>,
    reprojection: Option<Reprojection>,
    rejected: RejectedCells,
}

/// Where a reprojected grid ([`Dtm::reprojected`], [`Dtm::read_site_window`]) came from.
#[derive(Debug, Clone)]
pub struct Reprojection {
    /// The CRS of the grid that was warped (the raster's own CRS).
    pub source_crs: Crs,
    /// Cell size `[x, y]` of that grid, in its CRS's units (degrees for a geographic CRS).
    pub source_cell_size: [f64; 2],
    /// Set when the source CRS has a vertical datum (compound or 3D) that the destination CRS
    /// does not share: the heights were kept as given, without a vertical transformation, and
    /// this says so (it is also logged as a warning).
    pub vertical_warning: Option<String>,
}

/// An opened raster with its validated georeferencing.
struct OpenedRaster {
    ds: Dataset,
    crs: Crs,
    gt: [f64; 6],
    size: (usize, usize),
}

fn open_raster(path: &Path, options: &DtmReadOptions) -> Result<OpenedRaster, GeoError> {
    let [lowest, highest] = options.plausible_heights_m;
    if !(lowest.is_finite() && highest.is_finite() && lowest < highest) {
        return Err(GeoError::dtm(
            path,
            format!("the plausible heights [{lowest}, {highest}] m must be finite with min < max"),
        ));
    }
    if let Some(m) = options.max_cell_size {
        if !(m.is_finite() && m > 0.0) {
            return Err(GeoError::dtm(
                path,
                format!("max_cell_size must be finite and > 0, got {m}"),
            ));
        }
    }
    let ds = Dataset::open_ex(
        path,
        DatasetOptions {
            open_flags: GdalOpenFlags::GDAL_OF_RASTER | GdalOpenFlags::GDAL_OF_READONLY,
            ..Default::default()
        },
    )
    .map_err(|e| {
        GeoError::dtm(
            path,
            format!("cannot open as a raster ({e}); check the path and that it is a raster GDAL can read (gdalinfo)"),
        )
    })?;
    let size = ds.raster_size();
    if size.0 == 0 || size.1 == 0 {
        return Err(GeoError::dtm(path, "raster has zero size"));
    }
    check_height_band(&ds, options.band, path)?;
    let srs = ds
        .spatial_ref()
        .ok()
        .filter(|s| !Crs::is_undefined_placeholder(s))
        .ok_or_else(|| {
            GeoError::dtm(
            path,
            "raster has no CRS; assign one with gdal_edit.py -a_srs EPSG:2154 (or the right code)",
        )
        })?;
    let crs = Crs::from_gdal(&srs);
    let gt = ds.geo_transform().map_err(|_| {
        GeoError::dtm(
            path,
            "raster has no geotransform (it is not georeferenced); assign one with gdal_edit.py -a_ullr",
        )
    })?;
    if !gt.iter().all(|v| v.is_finite()) {
        return Err(GeoError::dtm(
            path,
            format!("geotransform {gt:?} is not finite"),
        ));
    }
    if gt[2] != 0.0 || gt[4] != 0.0 {
        return Err(GeoError::dtm(
            path,
            format!(
                "rotated geotransform (rotation terms {}, {}) is unsupported; make it north-up with gdalwarp",
                gt[2], gt[4]
            ),
        ));
    }
    if gt[1] <= 0.0 || gt[5] >= 0.0 {
        return Err(GeoError::dtm(
            path,
            format!(
                "only north-up rasters are supported (pixel width {} must be > 0 and pixel height {} < 0); make it north-up with gdalwarp",
                gt[1], gt[5]
            ),
        ));
    }
    Ok(OpenedRaster { ds, crs, gt, size })
}

fn check_height_band(ds: &Dataset, band: usize, path: &Path) -> Result<(), GeoError> {
    let count = ds.raster_count();
    if band == 0 || band > count {
        return Err(GeoError::dtm(
            path,
            format!("band {band} does not exist; the raster has {count} band(s) (bands are numbered from 1)"),
        ));
    }
    let b = ds
        .rasterband(band)
        .map_err(|e| GeoError::dtm(path, format!("cannot access band {band}: {e}")))?;
    let ty = b.band_type();
    let not_height = |why: String| {
        GeoError::dtm(
            path,
            format!("band {band} is not a height band: {why}; give a single-band DTM of elevations (e.g. a Float32 GeoTIFF)"),
        )
    };
    if ty == GdalDataType::Unknown {
        return Err(not_height(
            "its data type is complex or unknown, not real numbers".into(),
        ));
    }
    let ci = b.color_interpretation();
    let colour = !matches!(
        ci,
        ColorInterpretation::Undefined | ColorInterpretation::GrayIndex
    );
    if colour {
        return Err(not_height(format!(
            "its colour interpretation is {} (this is an image, not elevations)",
            ci.name()
        )));
    }
    if b.color_table().is_some() {
        return Err(not_height("it has a colour palette".into()));
    }
    if count >= 3 && ty == GdalDataType::UInt8 {
        return Err(not_height(format!(
            "it is Byte data in a {count}-band raster, which looks like an RGB image"
        )));
    }
    Ok(())
}

/// Rounds `v` down, treating values within 1e-6 of an integer as that integer.
fn snap_floor(v: f64) -> f64 {
    let r = v.round();
    if (v - r).abs() < 1e-6 {
        r
    } else {
        v.floor()
    }
}

fn snap_ceil(v: f64) -> f64 {
    let r = v.round();
    if (v - r).abs() < 1e-6 {
        r
    } else {
        v.ceil()
    }
}

/// Pixel window `(col0, row0, cols, rows)` of the cells intersecting `b`,
/// clipped to the raster; `None` when they do not overlap.
fn pixel_window(
    gt: &[f64; 6],
    size: (usize, usize),
    b: &Bounds2,
) -> Option<(usize, usize, usize, usize)> {
    let (w, h) = (size.0 as f64, size.1 as f64);
    let c0 = snap_floor((b.min_x - gt[0]) / gt[1]).clamp(0.0, w);
    let c1 = snap_ceil((b.max_x - gt[0]) / gt[1]).clamp(0.0, w);
    let r0 = snap_floor((b.max_y - gt[3]) / gt[5]).clamp(0.0, h);
    let r1 = snap_ceil((b.min_y - gt[3]) / gt[5]).clamp(0.0, h);
    if !(c1 > c0 && r1 > r0) {
        return None;
    }
    Some((
        c0 as usize,
        r0 as usize,
        (c1 - c0) as usize,
        (r1 - r0) as usize,
    ))
}

fn raster_bounds(gt: &[f64; 6], size: (usize, usize)) -> Bounds2 {
    Bounds2 {
        min_x: gt[0],
        max_x: gt[0] + size.0 as f64 * gt[1],
        max_y: gt[3],
        min_y: gt[3] + size.1 as f64 * gt[5],
    }
}

impl Dtm {
    /// Reads only the part of the raster covering the square
    /// `centre ± radius`, plus one cell of margin on each side so that
    /// [`Dtm::sample_bilinear`] is defined over the whole square.
    ///
    /// * `centre` is `[x, y]` in `centre_crs` (traditional GIS order, so
    ///   `[lon_deg, lat_deg]` for EPSG:4326).
    /// * `radius` is in metres on the ground: when `centre_crs` is projected
    ///   the square is built in it and its densified outline is transformed
    ///   into the raster CRS; when `centre_crs` is geographic and the raster
    ///   projected, the centre is transformed and the square built in the
    ///   raster CRS; when both are geographic the radius is converted to
    ///   degrees with the WGS 84 radii of curvature at the centre.
    /// * The window is clipped to the raster; it is an error if it does not
    ///   overlap the raster at all, or if every cell in it is nodata.
    pub fn read_window(
        path: &Path,
        centre: [f64; 2],
        centre_crs: &Crs,
        radius: f64,
        options: &DtmReadOptions,
    ) -> Result<Dtm, GeoError> {
        crate::gdal_messages::route_to_tracing();
        if !(centre[0].is_finite() && centre[1].is_finite()) {
            return Err(GeoError::dtm(
                path,
                format!("window centre must be finite, got {centre:?}"),
            ));
        }
        if !(radius.is_finite() && radius >= 0.0) {
            return Err(GeoError::dtm(
                path,
                format!("window radius must be finite and >= 0 metres, got {radius}"),
            ));
        }
        let raster = open_raster(path, options)?;
        read_window_of(path, raster, centre, centre_crs, radius, options)
    }

    /// Reads the DTM around `centre ± radius` as a grid **in the site CRS**
    /// `site_crs` (projected, metres), whatever the raster's own CRS, so that
    /// the rest of the program works in site coordinates only.
    ///
    /// * When the raster's horizontal CRS is the site's (a vertical component
    ///   may differ: `EPSG:2154+5720` and `EPSG:2154` agree), this is
    ///   [`Dtm::read_window`]: the cells as stored.
    /// * Otherwise only the raster window covering the square (transformed
    ///   into the raster's CRS, plus margin) is read and warped by
    ///   [`Dtm::reprojected`] onto a north-up grid in `site_crs` whose cells
    ///   have the raster's native size expressed in site metres at the centre
    ///   (per axis, so a 1″ geographic raster gives cells narrower east-west
    ///   than north-south). The grid is centred on `centre` and reaches one
    ///   cell beyond the square, so [`Dtm::sample_bilinear`] is defined over
    ///   it where the raster has data. [`Dtm::reprojection`] then says from
    ///   which CRS.
    /// * `options.max_cell_size` applies to the raster read, in the raster
    ///   CRS's units.
    pub fn read_site_window(
        path: &Path,
        centre: [f64; 2],
        site_crs: &Crs,
        radius: f64,
        options: &DtmReadOptions,
    ) -> Result<Dtm, GeoError> {
        crate::gdal_messages::route_to_tracing();
        if !(centre[0].is_finite() && centre[1].is_finite()) {
            return Err(GeoError::dtm(
                path,
                format!("window centre must be finite, got {centre:?}"),
            ));
        }
        if !(radius.is_finite() && radius >= 0.0) {
            return Err(GeoError::dtm(
                path,
                format!("window radius must be finite and >= 0 metres, got {radius}"),
            ));
        }
        if !site_crs.is_projected() {
            return Err(GeoError::dtm(
                path,
                format!("the site CRS {site_crs} is not projected; the DTM grid needs metres (e.g. EPSG:2154)"),
            ));
        }
        let raster = open_raster(path, options)?;
        check_centre_inside(path, &raster, centre, site_crs)?;
        if same_horizontal(&raster.crs, site_crs, centre, radius) {
            return read_window_of(path, raster, centre, site_crs, radius, options);
        }
        read_reprojected(path, raster, centre, site_crs, radius, options)
    }
}

/// The model's centre must lie on the DTM: beyond it the model's origin height would be
/// invented, and the terrain under the camera missing. An error names the DTM's extent.
fn check_centre_inside(
    path: &Path,
    raster: &OpenedRaster,
    centre: [f64; 2],
    site_crs: &Crs,
) -> Result<(), GeoError> {
    let in_raster = if site_crs.horizontal().is_same(&raster.crs.horizontal()) {
        [centre[0], centre[1]]
    } else {
        let t = Transformer::new(&site_crs.horizontal(), &raster.crs.horizontal())
            .and_then(|t| t.transform_point([centre[0], centre[1], 0.0]))
            .map_err(|e| {
                GeoError::dtm(
                    path,
                    format!(
                        "cannot locate the centre in the raster's CRS {}: {e}",
                        raster.crs
                    ),
                )
            })?;
        [t[0], t[1]]
    };
    let b = raster_bounds(&raster.gt, raster.size);
    let inside =
        (b.min_x..=b.max_x).contains(&in_raster[0]) && (b.min_y..=b.max_y).contains(&in_raster[1]);
    if inside {
        return Ok(());
    }
    Err(GeoError::dtm(
        path,
        format!(
            "the centre {:.3}, {:.3} ({site_crs}) lies outside the DTM, whose extent is x [{:.3}, \
             {:.3}], y [{:.3}, {:.3}] (in its CRS {}): give a centre (or a camera) on the DTM, \
             or a DTM that covers the site",
            centre[0], centre[1], b.min_x, b.max_x, b.min_y, b.max_y, raster.crs
        ),
    ))
}

/// [`Dtm::read_window`] on an opened raster.
fn read_window_of(
    path: &Path,
    raster: OpenedRaster,
    centre: [f64; 2],
    centre_crs: &Crs,
    radius: f64,
    options: &DtmReadOptions,
) -> Result<Dtm, GeoError> {
    let wanted = window_in_raster_crs(centre, centre_crs, radius, &raster.crs).map_err(|e| {
        GeoError::dtm(
            path,
            format!("cannot locate the window in the raster's CRS: {e}"),
        )
    })?;
    let window = clipped_window(path, &raster, &wanted, 0.5)?;
    read_pixels(path, raster, window, options)
}

/// The pixel window of the cells within `margin_cells` cells of `wanted` (bounds in the
/// raster's CRS), clipped to the raster; an error naming both extents when they do not overlap.
fn clipped_window(
    path: &Path,
    raster: &OpenedRaster,
    wanted: &Bounds2,
    margin_cells: f64,
) -> Result<(usize, usize, usize, usize), GeoError> {
    let with_margin = Bounds2 {
        min_x: wanted.min_x - margin_cells * raster.gt[1],
        max_x: wanted.max_x + margin_cells * raster.gt[1],
        min_y: wanted.min_y + margin_cells * raster.gt[5],
        max_y: wanted.max_y - margin_cells * raster.gt[5],
    };
    pixel_window(&raster.gt, raster.size, &with_margin).ok_or_else(|| {
        let r = raster_bounds(&raster.gt, raster.size);
        GeoError::dtm(
            path,
            format!(
                "window x [{:.3}, {:.3}], y [{:.3}, {:.3}] (in the raster's CRS {}) lies outside the raster extent x [{:.3}, {:.3}], y [{:.3}, {:.3}]: check the CRS and centre",
                wanted.min_x, wanted.max_x, wanted.min_y, wanted.max_y, raster.crs,
                r.min_x, r.max_x, r.min_y, r.max_y
            ),
        )
    })
}

impl Dtm {
    /// Reads the whole raster (optionally decimated, see [`DtmReadOptions`]).
    pub fn read_all(path: &Path, options: &DtmReadOptions) -> Result<Dtm, GeoError> {
        crate::gdal_messages::route_to_tracing();
        let raster = open_raster(path, options)?;
        let (w, h) = raster.size;
        read_pixels(path, raster, (0, 0, w, h), options)
    }

    /// Builds a DTM from memory (tests, synthetic data). `heights` is
    /// row-major, top row first, `NaN` for nodata; infinities are rejected.
    /// The geotransform must be north-up (`gt1 > 0`, `gt5 < 0`, no rotation).
    pub fn from_parts(
        width: usize,
        height: usize,
        geotransform: [f64; 6],
        crs: Crs,
        heights: Vec<f32>,
    ) -> Result<Dtm, GeoError> {
        check_grid(width, height, &geotransform)?;
        if width.checked_mul(height) != Some(heights.len()) {
            return Err(GeoError::InvalidInput(format!(
                "DTM of {width}x{height} cells needs {} heights, got {}",
                width.saturating_mul(height),
                heights.len()
            )));
        }
        if heights.iter().any(|h| h.is_infinite()) {
            return Err(GeoError::InvalidInput(
                "DTM heights must be finite or NaN (nodata), found an infinity".into(),
            ));
        }
        Ok(Dtm {
            heights,
            width,
            height,
            geotransform,
            crs,
            source: None,
            reprojection: None,
            rejected: RejectedCells::default(),
        })
    }

    /// Number of columns.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Number of rows.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Cell size `[x, y]`, both positive, in CRS units (metres).
    pub fn cell_size(&self) -> [f64; 2] {
        [self.geotransform[1], -self.geotransform[5]]
    }

    /// GDAL geotransform of the grid actually held (after windowing/decimation).
    pub fn geotransform(&self) -> [f64; 6] {
        self.geotransform
    }

    /// The grid's CRS (the raster's own CRS).
    pub fn crs(&self) -> &Crs {
        &self.crs
    }

    /// The file the grid was read from, if any.
    pub fn source_path(&self) -> Option<&Path> {
        self.source.as_deref()
    }

    /// `Some` when the grid was warped from another CRS, and from which.
    pub fn reprojection(&self) -> Option<&Reprojection> {
        self.reprojection.as_ref()
    }

    /// This grid warped onto the north-up grid `width × height` with `geotransform` in
    /// `crs`, through GDAL's warper: **bilinear** resampling between cell centres (nodata
    /// cells left out of the weights), cells with no valid source stay nodata (NaN, never 0).
    /// Only the horizontal position is transformed; heights are kept as given (a warning is
    /// logged and recorded in [`Reprojection::vertical_warning`] when the source CRS has a
    /// vertical datum the destination does not share). The result keeps the source path and
    /// records the source CRS in [`Dtm::reprojection`].
    pub fn reprojected(
        &self,
        crs: &Crs,
        width: usize,
        height: usize,
        geotransform: [f64; 6],
    ) -> Result<Dtm, GeoError> {
        check_grid(width, height, &geotransform)?;
        let name = self
            .source
            .as_ref()
            .map_or_else(|| "in memory".to_string(), |p| format!("'{}'", p.display()));
        let (src_h, dst_h) = (self.crs.horizontal(), crs.horizontal());
        let src = crate::warp::Grid {
            width: self.width,
            height: self.height,
            geotransform: self.geotransform,
            crs: &src_h,
        };
        let dst = crate::warp::Grid {
            width,
            height,
            geotransform,
            crs: &dst_h,
        };
        let heights = crate::warp::warp_bilinear(&src, &self.heights, &dst).map_err(|e| {
            let reason = format!("cannot reproject the DTM from {} to {crs}: {e}", self.crs);
            match &self.source {
                Some(p) => GeoError::dtm(p, reason),
                None => GeoError::InvalidInput(reason),
            }
        })?;
        let vertical_warning = vertical_warning(&self.crs, crs);
        if let Some(w) = &vertical_warning {
            tracing::warn!("DTM {name}: {w}");
        }
        tracing::info!(
            "DTM {name} is in {}; reprojected to {crs} by bilinear resampling, on {width}x{height} cells of {:.3} x {:.3} m",
            self.crs,
            geotransform[1],
            -geotransform[5]
        );
        Ok(Dtm {
            heights,
            width,
            height,
            geotransform,
            crs: crs.clone(),
            source: self.source.clone(),
            reprojection: Some(Reprojection {
                source_crs: self.crs.clone(),
                source_cell_size: self.cell_size(),
                vertical_warning,
            }),
            rejected: self.rejected,
        })
    }

    /// Cells of the window read made nodata because they held no usable height (NaN or an
    /// infinity that is not the declared nodata value, or a height outside
    /// [`DtmReadOptions::plausible_heights_m`]).
    pub fn rejected_cells(&self) -> RejectedCells {
        self.rejected
    }

    /// Heights, row-major, row 0 = north, `NaN` = nodata.
    pub fn heights(&self) -> &[f32] {
        &self.heights
    }

    /// Height of a cell, `None` outside the grid or for nodata.
    pub fn height_at_cell(&self, col: usize, row: usize) -> Option<f32> {
        if col >= self.width || row >= self.height {
            return None;
        }
        let v = self.heights[row * self.width + col];
        (!v.is_nan()).then_some(v)
    }

    /// World coordinates `[x, y]` of a cell centre.
    pub fn cell_centre(&self, col: usize, row: usize) -> [f64; 2] {
        let gt = &self.geotransform;
        [
            gt[0] + (col as f64 + 0.5) * gt[1],
            gt[3] + (row as f64 + 0.5) * gt[5],
        ]
    }

    /// Outer edges of the cells.
    pub fn bounds(&self) -> Bounds2 {
        raster_bounds(&self.geotransform, (self.width, self.height))
    }

    /// Number of nodata cells.
    pub fn nodata_count(&self) -> usize {
        self.heights.iter().filter(|h| h.is_nan()).count()
    }

    /// Minimum and maximum valid height, `None` if all cells are nodata.
    pub fn height_range(&self) -> Option<(f32, f32)> {
        self.heights
            .iter()
            .filter(|h| !h.is_nan())
            .fold(None, |acc, &h| match acc {
                None => Some((h, h)),
                Some((lo, hi)) => Some((lo.min(h), hi.max(h))),
            })
    }

    /// Bilinear interpolation between cell centres at `(x, y)` in the DTM's
    /// CRS. Returns `None` for non-finite input, outside the hull of the cell
    /// centres, or when a sample with non-zero weight is nodata (a query
    /// exactly on a centre or on a line between two centres needs only those).
    pub fn sample_bilinear(&self, x: f64, y: f64) -> Option<f64> {
        if !(x.is_finite() && y.is_finite()) {
            return None;
        }
        let gt = &self.geotransform;
        let fx = (x - gt[0]) / gt[1] - 0.5;
        let fy = (y - gt[3]) / gt[5] - 0.5;
        let (wm, hm) = ((self.width - 1) as f64, (self.height - 1) as f64);
        // Tolerate rounding right on the hull edge.
        let eps = 1e-9;
        if fx < -eps || fy < -eps || fx > wm + eps || fy > hm + eps {
            return None;
        }
        let fx = fx.clamp(0.0, wm);
        let fy = fy.clamp(0.0, hm);
        let c0 = (fx.floor() as usize).min(self.width - 1);
        let r0 = (fy.floor() as usize).min(self.height - 1);
        let tx = fx - c0 as f64;
        let ty = fy - r0 as f64;
        let c1 = (c0 + 1).min(self.width - 1);
        let r1 = (r0 + 1).min(self.height - 1);
        let mut sum = 0.0;
        for (c, r, w) in [
            (c0, r0, (1.0 - tx) * (1.0 - ty)),
            (c1, r0, tx * (1.0 - ty)),
            (c0, r1, (1.0 - tx) * ty),
            (c1, r1, tx * ty),
        ] {
            if w == 0.0 {
                continue;
            }
            let v = self.heights[r * self.width + c];
            if v.is_nan() {
                return None;
            }
            sum += w * v as f64;
        }
        Some(sum)
    }
}

/// Rejects an empty grid, one whose cell count overflows, and a geotransform that is not
/// finite and north-up.
fn check_grid(width: usize, height: usize, gt: &[f64; 6]) -> Result<(), GeoError> {
    if width == 0 || height == 0 {
        return Err(GeoError::InvalidInput(format!(
            "DTM size must be non-zero, got {width}x{height}"
        )));
    }
    if width.checked_mul(height).is_none() {
        return Err(GeoError::InvalidInput(format!(
            "DTM of {width}x{height} cells is too large"
        )));
    }
    if !gt.iter().all(|v| v.is_finite())
        || gt[2] != 0.0
        || gt[4] != 0.0
        || gt[1] <= 0.0
        || gt[5] >= 0.0
    {
        return Err(GeoError::InvalidInput(format!(
            "DTM geotransform {gt:?} must be finite and north-up (gt1 > 0, gt5 < 0, gt2 = gt4 = 0)"
        )));
    }
    Ok(())
}

/// True when `a` and `b` give the same horizontal coordinates: the same horizontal CRS, or
/// a transformation that moves the centre and two corners of the square `centre ± radius`
/// (in `b`) by less than 1 µm (an equivalent definition without the same name or code).
fn same_horizontal(a: &Crs, b: &Crs, centre: [f64; 2], radius: f64) -> bool {
    if a.is_same(b) || a.horizontal().is_same(&b.horizontal()) {
        return true;
    }
    let [x, y] = centre;
    let mut pts = [
        [x, y, 0.0],
        [x - radius, y - radius, 0.0],
        [x + radius, y + radius, 0.0],
    ];
    let moved = pts;
    Transformer::new(&b.horizontal(), &a.horizontal())
        .and_then(|t| t.transform_points(&mut pts))
        .is_ok_and(|()| {
            pts.iter()
                .zip(&moved)
                .all(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1]) < 1e-6)
        })
}

/// The warning for heights kept as given while the horizontal position is reprojected from
/// `src` to `dst`: when `src` has a vertical datum (compound, or 3D ellipsoidal) that `dst`
/// does not share.
fn vertical_warning(src: &Crs, dst: &Crs) -> Option<String> {
    let from = src.vertical_datum()?;
    let to = dst.vertical_datum();
    if to.as_deref() == Some(from.as_str()) {
        return None;
    }
    let to = match to {
        Some(v) => format!("the site CRS {dst} has '{v}'"),
        None => format!("the site CRS {dst} has no vertical datum"),
    };
    let ellipsoidal = if src.has_ellipsoidal_height() {
        " (ellipsoidal heights are ~45-50 m above orthometric heights in France)"
    } else {
        ""
    };
    Some(format!(
        "heights are kept as given: the DTM's CRS {src} has the vertical datum '{from}'{ellipsoidal} and {to}; only the horizontal position is reprojected, no vertical transformation is applied"
    ))
}

/// [`Dtm::read_site_window`] when the raster's horizontal CRS is not the site's: reads the
/// raster window covering the site square (plus margin) and warps it onto a grid in the site
/// CRS with the raster's native cell size.
fn read_reprojected(
    path: &Path,
    raster: OpenedRaster,
    centre: [f64; 2],
    site_crs: &Crs,
    radius: f64,
    options: &DtmReadOptions,
) -> Result<Dtm, GeoError> {
    let raster_name = raster.crs.to_string();
    let locate = |e: GeoError| {
        GeoError::dtm(
            path,
            format!("cannot locate the site window in the raster's CRS {raster_name}: {e}"),
        )
    };
    let (raster_h, site_h) = (raster.crs.horizontal(), site_crs.horizontal());
    let to_raster = Transformer::new(&site_h, &raster_h).map_err(locate)?;
    let to_site = Transformer::new(&raster_h, &site_h).map_err(locate)?;
    let c = to_raster
        .transform_point([centre[0], centre[1], 0.0])
        .map_err(locate)?;
    // The size in site metres of a raster cell of size `cell` (raster units) at the centre.
    let cell_in_site = |cell: [f64; 2]| -> Result<[f64; 2], GeoError> {
        let mut pts = [
            [c[0], c[1], 0.0],
            [c[0] + cell[0], c[1], 0.0],
            [c[0], c[1] + cell[1], 0.0],
        ];
        to_site.transform_points(&mut pts).map_err(locate)?;
        let len = |p: [f64; 3]| (p[0] - pts[0][0]).hypot(p[1] - pts[0][1]);
        Ok([len(pts[1]), len(pts[2])])
    };
    // Decimation makes cells of at most max(native, max_cell_size): the largest the site
    // grid's cells can be, which sizes the margins of the window read.
    let native = [raster.gt[1], -raster.gt[5]];
    let largest = match options.max_cell_size {
        Some(m) => [native[0].max(m), native[1].max(m)],
        None => native,
    };
    let largest_site = cell_in_site(largest)?;
    // The site grid reaches at most two of its cells beyond the square (see below); the
    // raster window covers that, plus two raster cells for the bilinear neighbours.
    let reach = radius + 2.0 * largest_site[0].max(largest_site[1]);
    let wanted = to_raster
        .transform_bounds(&Bounds2::around(centre[0], centre[1], reach)?)
        .map_err(locate)?;
    let window = clipped_window(path, &raster, &wanted, 2.0)?;
    let source = read_pixels(path, raster, window, options)?;

    // Cells of the native size in site metres, rounded to the millimetre, centred on the
    // centre and reaching at least one cell beyond the square.
    let [sx, sy] =
        cell_in_site(source.cell_size())?.map(|v| ((v * 1000.0).round() / 1000.0).max(1e-3));
    let half_x = (radius / sx).ceil() + 1.0;
    let half_y = (radius / sy).ceil() + 1.0;
    let (width, height) = (2.0 * half_x, 2.0 * half_y);
    check_cells(
        path,
        &format!(
            "reprojecting {radius} m around the centre to {site_crs} at the raster's {sx} × \
             {sy} m cells"
        ),
        width.min(u64::MAX as f64) as usize,
        height.min(u64::MAX as f64) as usize,
        options,
    )?;
    let gt = [
        centre[0] - half_x * sx,
        sx,
        0.0,
        centre[1] + half_y * sy,
        0.0,
        -sy,
    ];
    let dtm = source.reprojected(site_crs, width as usize, height as usize, gt)?;
    if dtm.nodata_count() == dtm.heights.len() {
        let b = dtm.bounds();
        return Err(GeoError::dtm(
            path,
            format!(
                "DTM window reprojected to {site_crs} is all nodata (x [{:.3}, {:.3}], y [{:.3}, {:.3}]): check the centre and the CRS",
                b.min_x, b.max_x, b.min_y, b.max_y
            ),
        ));
    }
    Ok(dtm)
}

/// The requested square expressed as bounds in the raster's CRS.
fn window_in_raster_crs(
    centre: [f64; 2],
    centre_crs: &Crs,
    radius: f64,
    raster_crs: &Crs,
) -> Result<Bounds2, GeoError> {
    if centre_crs.is_same(raster_crs) {
        return Bounds2::around(centre[0], centre[1], radius);
    }
    let t = Transformer::new(centre_crs, raster_crs)?;
    if centre_crs.is_geographic() && raster_crs.is_projected() {
        let c = t.transform_point([centre[0], centre[1], 0.0])?;
        return Bounds2::around(c[0], c[1], radius);
    }
    let square = if centre_crs.is_geographic() {
        let lat = centre[1].to_radians();
        let ell = Ellipsoid::WGS84;
        let dlat = (radius / ell.meridian_radius(lat)).to_degrees();
        let dlon = (radius / (ell.prime_vertical_radius(lat) * lat.cos().max(1e-6))).to_degrees();
        Bounds2::new(
            centre[0] - dlon,
            centre[1] - dlat,
            centre[0] + dlon,
            centre[1] + dlat,
        )?
    } else {
        Bounds2::around(centre[0], centre[1], radius)?
    };
    t.transform_bounds(&square)
}

/// [`GeoError::TooManyCells`] when `width` × `height` cells exceed `options.max_cells`.
fn check_cells(
    path: &Path,
    what: &str,
    width: usize,
    height: usize,
    options: &DtmReadOptions,
) -> Result<(), GeoError> {
    let (width, height) = (width as u64, height as u64);
    if width.saturating_mul(height) <= options.max_cells {
        return Ok(());
    }
    Err(GeoError::TooManyCells {
        path: path.to_path_buf(),
        what: what.to_string(),
        width,
        height,
        limit: options.max_cells,
    })
}

fn read_pixels(
    path: &Path,
    raster: OpenedRaster,
    window: (usize, usize, usize, usize),
    options: &DtmReadOptions,
) -> Result<Dtm, GeoError> {
    let (c0, r0, cols, rows) = window;
    let gt = raster.gt;
    let (out_w, out_h) = match options.max_cell_size {
        // Never finer than the source: clamp to the window's own size.
        Some(m) => (
            ((cols as f64 * gt[1] / m).ceil() as usize).clamp(1, cols),
            ((rows as f64 * -gt[5] / m).ceil() as usize).clamp(1, rows),
        ),
        _ => (cols, rows),
    };
    check_cells(path, "the window read", out_w, out_h, options)?;
    let band = raster
        .ds
        .rasterband(options.band)
        .map_err(|e| GeoError::dtm(path, format!("cannot access band {}: {e}", options.band)))?;
    let alg = if (out_w, out_h) == (cols, rows) {
        ResampleAlg::NearestNeighbour
    } else {
        ResampleAlg::Average
    };
    let buf = band
        .read_as::<f32>(
            (c0 as isize, r0 as isize),
            (cols, rows),
            (out_w, out_h),
            Some(alg),
        )
        .map_err(|e| {
            GeoError::dtm(
                path,
                format!("cannot read cells {cols}x{rows} at column {c0}, row {r0}: {e}"),
            )
        })?;
    let (_, mut heights) = buf.into_shape_and_vec();
    let nodata = band.no_data_value();
    let scale = band.scale().unwrap_or(1.0);
    let offset = band.offset().unwrap_or(0.0);
    let rescale = scale != 1.0 || offset != 0.0;
    let [lowest, highest] = options.plausible_heights_m;
    let declared_nan = nodata.is_some_and(f64::is_nan);
    let mut rejected = RejectedCells::default();
    for v in heights.iter_mut() {
        if nodata.is_some_and(|nd| *v == nd as f32) || (v.is_nan() && declared_nan) {
            *v = f32::NAN;
            continue;
        }
        if !v.is_finite() {
            rejected.non_finite += 1;
            *v = f32::NAN;
            continue;
        }
        let h = if rescale {
            *v as f64 * scale + offset
        } else {
            f64::from(*v)
        };
        if (lowest..=highest).contains(&h) {
            *v = h as f32;
        } else {
            rejected.implausible += 1;
            *v = f32::NAN;
        }
    }
    if rejected.non_finite > 0 {
        tracing::warn!(
            "DTM '{}': {} cell(s) hold NaN or an infinite height without being the band's \
             nodata value; treated as nodata",
            path.display(),
            rejected.non_finite
        );
    }
    if rejected.implausible > 0 {
        tracing::warn!(
            "DTM '{}': {} cell(s) hold heights outside the plausible [{lowest}, {highest}] m; \
             treated as nodata",
            path.display(),
            rejected.implausible
        );
    }
    let new_gt = [
        gt[0] + c0 as f64 * gt[1],
        gt[1] * cols as f64 / out_w as f64,
        0.0,
        gt[3] + r0 as f64 * gt[5],
        0.0,
        gt[5] * rows as f64 / out_h as f64,
    ];
    let dtm = Dtm {
        heights,
        width: out_w,
        height: out_h,
        geotransform: new_gt,
        crs: raster.crs,
        source: Some(path.to_path_buf()),
        reprojection: None,
        rejected,
    };
    if dtm.nodata_count() == dtm.heights.len() {
        let b = dtm.bounds();
        let declared = nodata.map_or("the band declares no nodata value".to_string(), |v| {
            format!("nodata value {v}")
        });
        return Err(GeoError::dtm(
            path,
            format!(
                "DTM window is all nodata (x [{:.3}, {:.3}], y [{:.3}, {:.3}], {declared}): the site may be in a hole of the DTM; check the centre and the nodata value",
                b.min_x, b.max_x, b.min_y, b.max_y
            ),
        ));
    }
    Ok(dtm)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plane_dtm() -> Dtm {
        let (w, h) = (4, 3);
        let gt = [1000.0, 2.0, 0.0, 5000.0, 0.0, -2.0];
        let mut z = Vec::new();
        for r in 0..h {
            for c in 0..w {
                let x = gt[0] + (c as f64 + 0.5) * gt[1];
                let y = gt[3] + (r as f64 + 0.5) * gt[5];
                z.push((10.0 + 0.5 * (x - 1000.0) - 0.25 * (y - 5000.0)) as f32);
            }
        }
        z[2 * w + 3] = f32::NAN; // bottom-right cell
        Dtm::from_parts(w, h, gt, Crs::from_epsg(2154).unwrap(), z).unwrap()
    }

    #[test]
    fn bilinear_on_plane() {
        let d = plane_dtm();
        let f = |x: f64, y: f64| 10.0 + 0.5 * (x - 1000.0) - 0.25 * (y - 5000.0);
        for &(x, y) in &[
            (1001.0, 4999.0),
            (1002.3, 4997.1),
            (1004.0, 4996.0),
            (1006.0, 4999.0),
        ] {
            let v = d.sample_bilinear(x, y).unwrap();
            assert!((v - f(x, y)).abs() < 1e-5, "({x},{y}) {v} vs {}", f(x, y));
        }
        // Outside the hull of centres.
        assert_eq!(d.sample_bilinear(1000.9, 4999.0), None);
        assert_eq!(d.sample_bilinear(1001.0, 4999.1), None);
        assert_eq!(d.sample_bilinear(f64::NAN, 4999.0), None);
        // Needs the nodata cell (centre 1007, 4995).
        assert_eq!(d.sample_bilinear(1006.5, 4995.5), None);
        // On the line between two valid centres next to nodata: fine.
        assert!(d.sample_bilinear(1005.0, 4997.0).is_some());
        assert_eq!(d.nodata_count(), 1);
        assert_eq!(d.height_at_cell(3, 2), None);
        assert_eq!(d.height_at_cell(4, 0), None);
        assert_eq!(d.cell_centre(0, 0), [1001.0, 4999.0]);
        assert_eq!(d.cell_size(), [2.0, 2.0]);
        assert_eq!(
            d.bounds(),
            Bounds2::new(1000.0, 4994.0, 1008.0, 5000.0).unwrap()
        );
        assert!(d.height_range().is_some());
    }

    #[test]
    fn from_parts_validates() {
        let crs = Crs::from_epsg(2154).unwrap();
        let gt = [0.0, 1.0, 0.0, 0.0, 0.0, -1.0];
        assert!(Dtm::from_parts(2, 2, gt, crs.clone(), vec![0.0; 3]).is_err());
        assert!(Dtm::from_parts(0, 2, gt, crs.clone(), vec![]).is_err());
        assert!(Dtm::from_parts(
            1,
            1,
            [0.0, 1.0, 0.1, 0.0, 0.0, -1.0],
            crs.clone(),
            vec![0.0]
        )
        .is_err());
        assert!(Dtm::from_parts(1, 1, gt, crs.clone(), vec![f32::INFINITY]).is_err());
        let one = Dtm::from_parts(1, 1, gt, crs, vec![7.0]).unwrap();
        assert_eq!(one.sample_bilinear(0.5, -0.5), Some(7.0));
        assert_eq!(one.sample_bilinear(0.6, -0.5), None);
    }

    #[test]
    fn window_snapping() {
        let gt = [100.0, 2.0, 0.0, 1000.0, 0.0, -2.0];
        let b = Bounds2::new(110.0, 980.0, 120.0, 990.0).unwrap();
        assert_eq!(pixel_window(&gt, (50, 50), &b), Some((5, 5, 5, 5)));
        let b = Bounds2::new(90.0, 900.0, 101.0, 1100.0).unwrap();
        assert_eq!(pixel_window(&gt, (50, 50), &b), Some((0, 0, 1, 50)));
        let b = Bounds2::new(300.0, 900.0, 301.0, 1100.0).unwrap();
        assert_eq!(pixel_window(&gt, (50, 50), &b), None);
    }
}
