//! Building footprints read from any OGR vector source (GeoPackage,
//! Shapefile, GeoJSON, FlatGeobuf, ...), reprojected to the site CRS.
//!
//! Accepted geometries: Polygon, MultiPolygon, their Z/M/ZM variants, and
//! CurvePolygon/MultiSurface (linearised by GDAL). Any other geometry type,
//! a null, empty or degenerate geometry is *skipped* with a reason, never
//! fatal. Rings are returned without their closing vertex; `z` is the stored
//! Z (reprojected when the CRSs have vertical components, see
//! [`crate::crs`]) or `f64::NAN` when the geometry has no Z.
//!
//! # Repairs (each reported in [`Footprint::repairs`])
//! * an open ring (first vertex ≠ last, as GeoJSON written by hand may have)
//!   is closed;
//! * an invalid polygon or multipolygon in the OGC sense (a ring crossing or
//!   touching itself — bow-tie, figure-eight, pinch —, a hole outside its
//!   shell, overlapping parts) is made valid by GEOS make-valid through GDAL
//!   (`OGR_G_MakeValid`, the default "linework" method, which QGIS's *Fix
//!   geometries* uses by default too): every area enclosed by the rings is
//!   kept, so a hole outside its shell becomes a polygon of its own. Only the
//!   areal parts of the result are kept (lines and points are dropped), and
//!   so are only parts of at least [`MIN_PART_AREA_M2`] (site CRS projected);
//!   the note gives GEOS's reason and the area before and after. New vertices
//!   (where rings cross) get a Z interpolated by GEOS. Without GEOS in GDAL,
//!   geometries are returned as stored (a warning says so once per read).
//!
//! Features are named in messages by their identifier attribute (the first of
//! [`ID_FIELDS`] the layer has, any case) and their fid: `ID 12 (fid 3)`,
//! else `fid 3`.

use std::collections::BTreeSet;
use std::ffi::CStr;
use std::path::Path;

use gdal::cpl::CslStringList;
use gdal::vector::{
    geometry_type_flatten, geometry_type_has_z, geometry_type_to_name, FieldValue, Geometry,
    LayerAccess, OGRwkbGeometryType,
};
use gdal::version::VersionInfo;
use gdal::{Dataset, DatasetOptions, GdalOpenFlags};

use crate::crs::{Bounds2, Crs, Transformer};
use crate::error::GeoError;

/// A typed attribute value.
#[derive(Debug, Clone, PartialEq)]
pub enum AttrValue {
    /// Integer (OGR Integer / Integer64).
    Integer(i64),
    /// Floating-point (OGR Real).
    Real(f64),
    /// Text; also dates/times (ISO-like text) and lists (comma-separated).
    Text(String),
    /// Unset or null field.
    Null,
}

impl AttrValue {
    /// The value as f64 for Integer and Real, else `None`.
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            AttrValue::Integer(i) => Some(*i as f64),
            AttrValue::Real(r) => Some(*r),
            _ => None,
        }
    }

    /// The text for Text, else `None`.
    pub fn as_str(&self) -> Option<&str> {
        match self {
            AttrValue::Text(s) => Some(s),
            _ => None,
        }
    }
}

/// One polygon: exterior ring and holes, vertices `[x, y, z]` in the site
/// CRS, closing vertex removed.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Polygon {
    /// Exterior ring.
    pub exterior: Vec<[f64; 3]>,
    /// Interior rings (holes).
    pub holes: Vec<Vec<[f64; 3]>>,
}

impl Polygon {
    /// True when every vertex has a finite z.
    pub fn has_z(&self) -> bool {
        self.exterior
            .iter()
            .chain(self.holes.iter().flatten())
            .all(|p| p[2].is_finite())
    }
}

/// Attribute names that identify a feature, in order of preference, compared
/// without regard to case: BD TOPO's `ID` (before 2019) and `cleabs`,
/// OpenStreetMap exports' `osm_id`.
pub const ID_FIELDS: [&str; 3] = ["id", "cleabs", "osm_id"];

/// A part of a made-valid geometry smaller than this (m², in a projected site
/// CRS) is dropped: no building part is smaller than a 10 cm square, and GEOS
/// leaves such slivers where two edges nearly touch.
pub const MIN_PART_AREA_M2: f64 = 0.01;

/// A feature with polygonal geometry (Polygon → 1 polygon, MultiPolygon → n).
#[derive(Debug, Clone, PartialEq)]
pub struct Footprint {
    /// OGR feature id, if the source assigns one.
    pub fid: Option<u64>,
    /// How messages name the feature: `ID 12 (fid 3)`, `fid 3` (see the
    /// module docs).
    pub name: String,
    /// Attributes in the layer's field order.
    pub attributes: Vec<(String, AttrValue)>,
    /// The polygons.
    pub polygons: Vec<Polygon>,
    /// What was repaired while reading (an open ring closed, make-valid), one
    /// entry per repair; empty when the geometry was used as stored.
    pub repairs: Vec<String>,
}

impl Footprint {
    /// The attribute with this name (exact match), if the layer has it.
    pub fn attribute(&self, name: &str) -> Option<&AttrValue> {
        self.attributes
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v)
    }

    /// True when the geometry has Z values.
    pub fn has_z(&self) -> bool {
        !self.polygons.is_empty() && self.polygons.iter().all(Polygon::has_z)
    }
}

/// A feature that was not returned, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct SkippedFeature {
    /// OGR feature id, if any.
    pub fid: Option<u64>,
    /// How messages name the feature (as [`Footprint::name`]).
    pub name: String,
    /// Why it was skipped, e.g. `"unsupported geometry type LineString"`.
    pub reason: String,
}

/// The result of [`read_footprints`]: every feature of the layer (within the
/// window) is in exactly one of `features` and `skipped`.
#[derive(Debug, Clone, PartialEq)]
pub struct FootprintSet {
    /// Features read, in source order.
    pub features: Vec<Footprint>,
    /// Features skipped, with reasons, in source order (with a window, those
    /// without geometry last).
    pub skipped: Vec<SkippedFeature>,
    /// Name of the layer's CRS (before reprojection).
    pub source_crs_name: String,
    /// Name of the layer read.
    pub layer: String,
}

/// Reads polygon footprints from `path`, reprojected to `site_crs`.
///
/// * `layer`: layer name; `None` picks the only layer, and is an error when
///   the source has several (the message lists them).
/// * `window` (in `site_crs`): only features intersecting it are returned
///   (OGR spatial filter; the window's densified outline is transformed into
///   the layer's CRS). Features without geometry, which no spatial filter
///   returns, are found by a second pass over the layer and skipped ("no
///   geometry"), so that none is left out in silence.
/// * The layer must have a CRS.
pub fn read_footprints(
    path: &Path,
    layer: Option<&str>,
    window: Option<&Bounds2>,
    site_crs: &Crs,
) -> Result<FootprintSet, GeoError> {
    crate::gdal_messages::route_to_tracing();
    if let Some(w) = window {
        if ![w.min_x, w.min_y, w.max_x, w.max_y]
            .iter()
            .all(|v| v.is_finite())
            || w.min_x > w.max_x
            || w.min_y > w.max_y
        {
            return Err(GeoError::vector(
                path,
                format!("window {w:?} must be finite with min <= max"),
            ));
        }
    }
    let (ds, layer_index, layer_name) = open_layer(path, layer)?;
    let mut lyr = ds
        .layer(layer_index)
        .map_err(|e| GeoError::vector(path, format!("cannot open layer '{layer_name}': {e}")))?;
    let srs = lyr.spatial_ref().filter(|s| !Crs::is_undefined_placeholder(s)).ok_or_else(|| {
        GeoError::vector(
            path,
            format!(
                "layer '{layer_name}' has no CRS; assign one with ogr2ogr -a_srs EPSG:2154 fixed.gpkg '{}'",
                path.display()
            ),
        )
    })?;
    let layer_crs = Crs::from_gdal(&srs);
    let wrap = |e: GeoError| GeoError::vector(path, format!("layer '{layer_name}': {e}"));
    let to_site = if layer_crs.is_same(site_crs) {
        None
    } else {
        Some(Transformer::new(&layer_crs, site_crs).map_err(wrap)?)
    };
    if let Some(w) = window {
        let wl = if to_site.is_some() {
            Transformer::new(site_crs, &layer_crs)
                .and_then(|t| t.transform_bounds(w))
                .map_err(wrap)?
        } else {
            *w
        };
        lyr.set_spatial_filter_rect(wl.min_x, wl.min_y, wl.max_x, wl.max_y);
    }
    let field_names: Vec<String> = lyr.defn().fields().map(|f| f.name()).collect();
    let id_field = ID_FIELDS
        .iter()
        .find_map(|id| field_names.iter().position(|n| n.eq_ignore_ascii_case(id)));
    let validity = if VersionInfo::has_geos() {
        Validity::MakeValid {
            min_part_area: if site_crs.is_projected() {
                MIN_PART_AREA_M2
            } else {
                0.0
            },
        }
    } else {
        tracing::warn!(
            "GDAL was built without GEOS: invalid footprints in '{}' (self-intersecting rings, holes outside their shell) are not repaired",
            path.display()
        );
        Validity::AsStored
    };
    let name_of = |feature: &gdal::vector::Feature, count: usize| {
        let id = id_field.and_then(|i| {
            let text = match feature.field(i).map(attr_value) {
                Ok(AttrValue::Text(t)) => t,
                Ok(AttrValue::Integer(v)) => v.to_string(),
                Ok(AttrValue::Real(v)) => v.to_string(),
                Ok(AttrValue::Null) | Err(_) => return None,
            };
            Some(format!("{} {text}", field_names[i]))
        });
        feature_name(id, feature.fid(), count)
    };

    let mut features = Vec::new();
    let mut skipped = Vec::new();
    for feature in lyr.features() {
        let fid = feature.fid();
        let name = name_of(&feature, features.len() + skipped.len());
        let mut skip = |reason: &str| {
            skipped.push(SkippedFeature {
                fid,
                name: name.clone(),
                reason: reason.into(),
            })
        };
        let Some(geom) = geometry_of(&feature) else {
            skip("no geometry");
            continue;
        };
        if geom.is_empty() {
            skip("empty geometry");
            continue;
        }
        let (polygons, repairs) = match convert_geometry(geom, to_site.as_ref(), validity) {
            Ok(p) => p,
            Err(reason) => {
                skip(&reason);
                continue;
            }
        };
        let mut attributes = Vec::with_capacity(field_names.len());
        for (i, name) in field_names.iter().enumerate() {
            let v = match feature.field(i) {
                Ok(v) => attr_value(v),
                Err(e) => {
                    tracing::debug!("field '{name}' of feature {fid:?}: {e}; read as null");
                    AttrValue::Null
                }
            };
            attributes.push((name.clone(), v));
        }
        features.push(Footprint {
            fid,
            name,
            attributes,
            polygons,
            repairs,
        });
    }
    if window.is_some() {
        lyr.clear_spatial_filter();
        let mut count = features.len() + skipped.len();
        for feature in lyr.features() {
            let reason = match geometry_of(&feature) {
                None => "no geometry",
                Some(g) if g.is_empty() => "empty geometry",
                Some(_) => continue,
            };
            skipped.push(SkippedFeature {
                fid: feature.fid(),
                name: name_of(&feature, count),
                reason: reason.into(),
            });
            count += 1;
        }
    }
    Ok(FootprintSet {
        features,
        skipped,
        source_crs_name: layer_crs.name(),
        layer: layer_name,
    })
}

/// The feature's geometry, `None` for a null geometry (for which the gdal
/// crate returns a wrapper of a null pointer).
fn geometry_of<'a>(feature: &'a gdal::vector::Feature<'_>) -> Option<&'a Geometry> {
    // SAFETY: only the pointer's value is read, not what it points to.
    feature
        .geometry()
        .filter(|g| !unsafe { g.c_geometry() }.is_null())
}

/// `"ID 12 (fid 3)"` from the identifier attribute (`"ID 12"`) and the fid,
/// `"fid 3"` without the attribute, `"feature 4"` (the 4th read, 1-based)
/// without either.
fn feature_name(id: Option<String>, fid: Option<u64>, read_before: usize) -> String {
    match (id, fid) {
        (Some(id), Some(fid)) => format!("{id} (fid {fid})"),
        (Some(id), None) => id,
        (None, Some(fid)) => format!("fid {fid}"),
        (None, None) => format!("feature {}", read_before + 1),
    }
}

/// The name of the layer [`read_footprints`] reads from `path` (`layer`, or the only one) and
/// its attribute fields, without reading a feature: what a caller checks its options against
/// (a height field the layer lacks) before any work.
///
/// # Errors
/// As [`read_footprints`]: the source cannot be opened, has no such layer, or several layers
/// and no `layer`.
pub fn footprint_fields(
    path: &Path,
    layer: Option<&str>,
) -> Result<(String, Vec<String>), GeoError> {
    crate::gdal_messages::route_to_tracing();
    let (ds, index, name) = open_layer(path, layer)?;
    let lyr = ds
        .layer(index)
        .map_err(|e| GeoError::vector(path, format!("cannot open layer '{name}': {e}")))?;
    let fields = lyr.defn().fields().map(|f| f.name()).collect();
    Ok((name, fields))
}

/// Opens `path` as a vector source and chooses its layer: `layer`, or the only one.
fn open_layer(path: &Path, layer: Option<&str>) -> Result<(Dataset, usize, String), GeoError> {
    let ds = Dataset::open_ex(
        path,
        DatasetOptions {
            open_flags: GdalOpenFlags::GDAL_OF_VECTOR | GdalOpenFlags::GDAL_OF_READONLY,
            ..Default::default()
        },
    )
    .map_err(|e| {
        GeoError::vector(
            path,
            format!(
                "cannot open as a vector source ({e}); check the path and that ogrinfo can read it"
            ),
        )
    })?;
    let names: Vec<String> = ds.layers().map(|l| l.name()).collect();
    let list = || {
        if names.is_empty() {
            "none".to_string()
        } else {
            names
                .iter()
                .map(|n| format!("'{n}'"))
                .collect::<Vec<_>>()
                .join(", ")
        }
    };
    let layer_index = match layer {
        Some(name) => names.iter().position(|n| n == name).ok_or_else(|| {
            GeoError::vector(
                path,
                format!("no layer named '{name}'; available layers: {}", list()),
            )
        })?,
        None => match names.len() {
            1 => 0,
            0 => return Err(GeoError::vector(path, "the source has no layers")),
            _ => {
                return Err(GeoError::vector(
                    path,
                    format!(
                        "the source has several layers ({}); say which one to read",
                        list()
                    ),
                ))
            }
        },
    };
    let layer_name = names[layer_index].clone();
    Ok((ds, layer_index, layer_name))
}

fn attr_value(v: Option<FieldValue>) -> AttrValue {
    fn join<T: ToString>(v: &[T]) -> String {
        v.iter().map(T::to_string).collect::<Vec<_>>().join(",")
    }
    match v {
        None => AttrValue::Null,
        Some(FieldValue::IntegerValue(i)) => AttrValue::Integer(i as i64),
        Some(FieldValue::Integer64Value(i)) => AttrValue::Integer(i),
        Some(FieldValue::RealValue(r)) => AttrValue::Real(r),
        Some(FieldValue::StringValue(s)) => AttrValue::Text(s),
        Some(FieldValue::DateValue(d)) => AttrValue::Text(d.to_string()),
        Some(FieldValue::DateTimeValue(d)) => AttrValue::Text(d.to_string()),
        Some(FieldValue::IntegerListValue(v)) => AttrValue::Text(join(&v)),
        Some(FieldValue::Integer64ListValue(v)) => AttrValue::Text(join(&v)),
        Some(FieldValue::RealListValue(v)) => AttrValue::Text(join(&v)),
        Some(FieldValue::StringListValue(v)) => AttrValue::Text(v.join(",")),
    }
}

/// Human-readable OGR type name in the usual CamelCase ("LineString").
fn type_name(ty: OGRwkbGeometryType::Type) -> String {
    use OGRwkbGeometryType as G;
    match ty {
        G::wkbPoint => "Point".into(),
        G::wkbLineString => "LineString".into(),
        G::wkbMultiPoint => "MultiPoint".into(),
        G::wkbMultiLineString => "MultiLineString".into(),
        G::wkbGeometryCollection => "GeometryCollection".into(),
        G::wkbCircularString => "CircularString".into(),
        G::wkbCompoundCurve => "CompoundCurve".into(),
        G::wkbMultiCurve => "MultiCurve".into(),
        G::wkbPolyhedralSurface => "PolyhedralSurface".into(),
        G::wkbTIN => "TIN".into(),
        G::wkbTriangle => "Triangle".into(),
        other => geometry_type_to_name(other),
    }
}

/// Whether [`convert_geometry`] checks validity and repairs it.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Validity {
    /// GEOS make-valid on invalid geometries, dropping parts below `min_part_area`.
    MakeValid { min_part_area: f64 },
    /// As stored (GDAL without GEOS).
    AsStored,
}

/// Converts a GDAL geometry to polygons in the site CRS, with the repairs made, or says why
/// not.
fn convert_geometry(
    geom: &Geometry,
    to_site: Option<&Transformer>,
    validity: Validity,
) -> Result<(Vec<Polygon>, Vec<String>), String> {
    use OGRwkbGeometryType as G;
    let full_ty = geom.geometry_type();
    let has_z = geometry_type_has_z(full_ty);
    let flat = geometry_type_flatten(full_ty);
    let linear;
    let geom = match flat {
        G::wkbPolygon | G::wkbMultiPolygon => geom,
        G::wkbCurvePolygon | G::wkbMultiSurface => {
            linear = linearize(geom)?;
            &linear
        }
        other => return Err(format!("unsupported geometry type {}", type_name(other))),
    };
    let transformed;
    let geom = match to_site {
        Some(t) => {
            transformed = geom
                .transform(t.gdal())
                .map_err(|e| format!("reprojection to the site CRS failed: {e}"))?;
            &transformed
        }
        None => geom,
    };
    let mut open_rings = 0;
    let mut polygons = Vec::new();
    match geometry_type_flatten(geom.geometry_type()) {
        G::wkbPolygon => polygons.push(convert_polygon(geom, has_z, &mut open_rings)?),
        G::wkbMultiPolygon => {
            for i in 0..geom.geometry_count() {
                let part = geom.get_geometry(i);
                if part.is_empty() {
                    continue;
                }
                polygons.push(convert_polygon(&part, has_z, &mut open_rings)?);
            }
        }
        other => {
            return Err(format!(
                "unsupported geometry type {} after linearisation",
                type_name(other)
            ))
        }
    }
    if polygons.is_empty() {
        return Err("empty geometry".into());
    }
    let mut repairs = Vec::new();
    if open_rings > 0 {
        repairs.push(format!(
            "closed {open_rings} open ring(s) (first vertex ≠ last)"
        ));
    }
    if let Validity::MakeValid { min_part_area } = validity {
        if let Some((valid, note)) = make_valid(&polygons, has_z, min_part_area)? {
            polygons = valid;
            repairs.push(note);
        }
    }
    Ok((polygons, repairs))
}

/// `None` when `polygons` are valid (OGC, as GEOS checks); else the polygons GEOS make-valid
/// turns them into, and the repair note. `Err` when nothing with an area is left.
fn make_valid(
    polygons: &[Polygon],
    has_z: bool,
    min_part_area: f64,
) -> Result<Option<(Vec<Polygon>, String)>, String> {
    let geom = to_gdal(polygons, has_z)?;
    let (valid, why) = quietly(|| geom.is_valid());
    if valid {
        return Ok(None);
    }
    let why = why.unwrap_or_else(|| "invalid geometry".into());
    let (fixed, error) = quietly(|| geom.make_valid(&CslStringList::new()));
    let fixed = fixed.map_err(|e| {
        format!(
            "{why}; GEOS make-valid failed: {}",
            error.unwrap_or_else(|| e.to_string())
        )
    })?;
    let mut parts = Vec::new();
    let mut not_areas = 0;
    areal_parts(&fixed, &mut parts, &mut not_areas);
    let (mut kept, mut tiny, mut tiny_area, mut area) = (Vec::new(), 0, 0.0, 0.0);
    for part in &parts {
        let a = part.area();
        if a < min_part_area || a <= 0.0 {
            tiny += 1;
            tiny_area += a;
            continue;
        }
        let mut open = 0;
        let mut polygon = convert_polygon(part, has_z, &mut open)?;
        orient(&mut polygon);
        kept.push(polygon);
        area += a;
    }
    if kept.is_empty() {
        return Err(format!("{why}; GEOS make-valid leaves no area"));
    }
    let mut note = format!(
        "made valid by GEOS make-valid ({why}): area {:.2} m² as stored → {area:.2} m² in {} part(s)",
        geom.area(),
        kept.len()
    );
    if not_areas > 0 {
        note.push_str(&format!(
            "; dropped {not_areas} part(s) without area (lines, points)"
        ));
    }
    if tiny > 0 {
        note.push_str(&format!(
            "; dropped {tiny} part(s) under {min_part_area} m² ({tiny_area:.2e} m² in all)"
        ));
    }
    Ok(Some((kept, note)))
}

/// The polygons of a make-valid result (a Polygon, MultiPolygon or GeometryCollection), with
/// the count of parts that are not polygons.
fn areal_parts(geom: &Geometry, out: &mut Vec<Geometry>, not_areas: &mut usize) {
    use OGRwkbGeometryType as G;
    match geometry_type_flatten(geom.geometry_type()) {
        G::wkbPolygon => out.push(geom.clone()),
        G::wkbMultiPolygon | G::wkbGeometryCollection => {
            for i in 0..geom.geometry_count() {
                areal_parts(&geom.get_geometry(i), out, not_areas);
            }
        }
        _ => *not_areas += 1,
    }
}

/// Counter-clockwise exterior, clockwise holes (what GEOS writes is either).
fn orient(polygon: &mut Polygon) {
    let signed = |ring: &[[f64; 3]]| {
        let n = ring.len();
        let [x0, y0, _] = ring[0];
        (0..n)
            .map(|i| {
                let (a, b) = (ring[i], ring[(i + 1) % n]);
                (a[0] - x0) * (b[1] - y0) - (b[0] - x0) * (a[1] - y0)
            })
            .sum::<f64>()
    };
    if signed(&polygon.exterior) < 0.0 {
        polygon.exterior.reverse();
    }
    for hole in &mut polygon.holes {
        if signed(hole) > 0.0 {
            hole.reverse();
        }
    }
}

/// A GDAL MultiPolygon of `polygons`, rings closed.
fn to_gdal(polygons: &[Polygon], has_z: bool) -> Result<Geometry, String> {
    let fail = |e: gdal::errors::GdalError| format!("cannot rebuild the geometry: {e}");
    let mut multi = Geometry::empty(OGRwkbGeometryType::wkbMultiPolygon).map_err(fail)?;
    for p in polygons {
        let mut polygon = Geometry::empty(OGRwkbGeometryType::wkbPolygon).map_err(fail)?;
        for ring in std::iter::once(&p.exterior).chain(&p.holes) {
            let mut r = Geometry::empty(OGRwkbGeometryType::wkbLinearRing).map_err(fail)?;
            for v in ring.iter().chain(ring.first()) {
                if has_z {
                    r.add_point((v[0], v[1], v[2]));
                } else {
                    r.add_point_2d((v[0], v[1]));
                }
            }
            polygon.add_geometry(r).map_err(fail)?;
        }
        multi.add_geometry(polygon).map_err(fail)?;
    }
    Ok(multi)
}

/// Runs `f` with GDAL's messages held back (GEOS reports why a geometry is invalid as a
/// warning, which the repair note quotes instead), and returns the last message.
fn quietly<T>(f: impl FnOnce() -> T) -> (T, Option<String>) {
    // SAFETY: GDAL's error handler stack and last-error state are per thread; the quiet handler
    // is pushed and popped around `f` on this thread, and CPLGetLastErrorMsg returns a
    // NUL-terminated string owned by GDAL, copied before the next GDAL call.
    unsafe {
        gdal_sys::CPLPushErrorHandler(Some(gdal_sys::CPLQuietErrorHandler));
        gdal_sys::CPLErrorReset();
    }
    let value = f();
    let message = unsafe {
        let m = CStr::from_ptr(gdal_sys::CPLGetLastErrorMsg())
            .to_string_lossy()
            .into_owned();
        gdal_sys::CPLErrorReset();
        gdal_sys::CPLPopErrorHandler();
        m
    };
    (value, (!message.is_empty()).then_some(message))
}

/// One polygon's rings; `open_rings` counts those whose first vertex is not their last.
fn convert_polygon(
    poly: &Geometry,
    has_z: bool,
    open_rings: &mut usize,
) -> Result<Polygon, String> {
    let n = poly.geometry_count();
    if n == 0 {
        return Err("empty geometry".into());
    }
    let exterior = ring_points(&poly.get_geometry(0), has_z, open_rings)?;
    if distinct_count(&exterior) < 3 {
        return Err("degenerate polygon: exterior ring has fewer than 3 distinct vertices".into());
    }
    let mut holes = Vec::new();
    for i in 1..n {
        let hole = ring_points(&poly.get_geometry(i), has_z, open_rings)?;
        if distinct_count(&hole) >= 3 {
            holes.push(hole);
        } else {
            tracing::debug!("dropping a degenerate hole with {} vertices", hole.len());
        }
    }
    Ok(Polygon { exterior, holes })
}

/// The vertices of a ring without its closing vertex; an open ring counts in `open_rings`.
fn ring_points(
    ring: &Geometry,
    has_z: bool,
    open_rings: &mut usize,
) -> Result<Vec<[f64; 3]>, String> {
    let mut raw = Vec::new();
    ring.get_points(&mut raw);
    let mut pts: Vec<[f64; 3]> = raw
        .into_iter()
        .map(|(x, y, z)| [x, y, if has_z { z } else { f64::NAN }])
        .collect();
    if pts
        .iter()
        .any(|p| !(p[0].is_finite() && p[1].is_finite()) || (has_z && !p[2].is_finite()))
    {
        return Err("geometry has a non-finite coordinate".into());
    }
    if pts.len() >= 2 {
        let (first, last) = (pts[0], pts[pts.len() - 1]);
        if first[0] == last[0] && first[1] == last[1] {
            pts.pop();
        } else {
            *open_rings += 1;
        }
    }
    Ok(pts)
}

fn distinct_count(pts: &[[f64; 3]]) -> usize {
    pts.iter()
        .map(|p| (p[0].to_bits(), p[1].to_bits()))
        .collect::<BTreeSet<_>>()
        .len()
}

/// Linearises curve geometries (CurvePolygon, MultiSurface) with GDAL's
/// default step.
fn linearize(geom: &Geometry) -> Result<Geometry, String> {
    // SAFETY: `geom` is a valid geometry; OGR_G_GetLinearGeometry returns a
    // new geometry that we own, export to a buffer of exactly OGR_G_WkbSize
    // bytes, and destroy before returning.
    let wkb = unsafe {
        let lin = gdal_sys::OGR_G_GetLinearGeometry(geom.c_geometry(), 0.0, std::ptr::null_mut());
        if lin.is_null() {
            return Err("cannot linearise the curve geometry".into());
        }
        let size = gdal_sys::OGR_G_WkbSize(lin).max(0) as usize;
        let mut buf = vec![0u8; size];
        let rv = gdal_sys::OGR_G_ExportToIsoWkb(
            lin,
            gdal_sys::OGRwkbByteOrder::wkbNDR,
            buf.as_mut_ptr(),
        );
        gdal_sys::OGR_G_DestroyGeometry(lin);
        if rv != gdal_sys::OGRErr::OGRERR_NONE {
            return Err("cannot export the linearised geometry".into());
        }
        buf
    };
    Geometry::from_wkb(&wkb).map_err(|e| format!("cannot rebuild the linearised geometry: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    const REPAIR: Validity = Validity::MakeValid {
        min_part_area: MIN_PART_AREA_M2,
    };

    fn convert(wkt: &str) -> Result<(Vec<Polygon>, Vec<String>), String> {
        convert_geometry(&Geometry::from_wkt(wkt).unwrap(), None, REPAIR)
    }

    fn area(p: &Polygon) -> f64 {
        let ring_area = |r: &[[f64; 3]]| {
            (0..r.len())
                .map(|i| {
                    let (a, b) = (r[i], r[(i + 1) % r.len()]);
                    a[0] * b[1] - b[0] * a[1]
                })
                .sum::<f64>()
                / 2.0
        };
        ring_area(&p.exterior) + p.holes.iter().map(|h| ring_area(h)).sum::<f64>()
    }

    #[test]
    fn converts_polygon_and_skips_lines() {
        let g = Geometry::from_wkt(
            "POLYGON Z ((0 0 1, 10 0 1, 10 5 2, 0 5 2, 0 0 1), (1 1 1, 2 1 1, 2 2 1, 1 1 1))",
        )
        .unwrap();
        let (p, repairs) = convert_geometry(&g, None, REPAIR).unwrap();
        assert!(repairs.is_empty(), "{repairs:?}");
        assert_eq!(p.len(), 1);
        assert_eq!(p[0].exterior.len(), 4);
        assert_eq!(p[0].exterior[2], [10.0, 5.0, 2.0]);
        assert_eq!(p[0].holes.len(), 1);
        assert!(p[0].has_z());

        let g = Geometry::from_wkt("POLYGON ((0 0, 1 0, 1 1, 0 0))").unwrap();
        let (p, _) = convert_geometry(&g, None, REPAIR).unwrap();
        assert!(p[0].exterior[0][2].is_nan());
        assert!(!p[0].has_z());

        let g = Geometry::from_wkt("LINESTRING (0 0, 1 1)").unwrap();
        assert_eq!(
            convert_geometry(&g, None, REPAIR).unwrap_err(),
            "unsupported geometry type LineString"
        );
        let g = Geometry::from_wkt("POLYGON ((0 0, 1 0, 0 0, 0 0))").unwrap();
        assert!(convert_geometry(&g, None, REPAIR)
            .unwrap_err()
            .contains("degenerate"));
    }

    #[test]
    fn linearises_curve_polygons() {
        let g = Geometry::from_wkt("CURVEPOLYGON (CIRCULARSTRING (0 0, 10 0, 0 0))").unwrap();
        let (p, _) = convert_geometry(&g, None, REPAIR).unwrap();
        assert_eq!(p.len(), 1);
        assert!(p[0].exterior.len() > 20);
        for v in &p[0].exterior {
            let r = ((v[0] - 5.0).powi(2) + v[1].powi(2)).sqrt();
            assert!((r - 5.0).abs() < 1e-6, "{v:?}");
        }
    }

    /// A bow-tie (two lobes of 25 m² crossing at (5, 5)) is made valid into both lobes, the
    /// crossing's Z interpolated (halfway along both edges: 6.5 from 5 to 8 and 6 to 7).
    #[test]
    fn issue15_a_self_intersecting_polygon_is_made_valid() {
        let (p, repairs) = convert("POLYGON Z ((0 0 5, 10 10 6, 10 0 7, 0 10 8, 0 0 5))").unwrap();
        assert_eq!(p.len(), 2);
        for part in &p {
            // Exact: the crossing (5, 5) is a dyadic rational GEOS computes without rounding.
            assert_eq!(area(part), 25.0, "{part:?}");
            assert!(part.exterior.contains(&[5.0, 5.0, 6.5]), "{part:?}");
        }
        assert_eq!(repairs.len(), 1, "{repairs:?}");
        let note = &repairs[0];
        assert!(
            note.contains("Self-intersection at or near point 5 5")
                && note.contains("area 0.00 m² as stored → 50.00 m² in 2 part(s)"),
            "{note}"
        );

        // A figure-eight whose second lobe is the triangle (0, 0), (0.098…, 0), (−0.1, −0.2):
        // the edge from (10, 10) to (−0.1, −0.2) crosses y = 0 at x = 10 − 10.1·10/10.2, so the
        // lobe's area is ½ · 0.098039 · 0.2 = 0.0098 m², under the 0.01 m² kept, and the other
        // lobe's is ½ · (10 − 0.098039) · 10 = 49.5098 m².
        let (p, repairs) = convert("POLYGON ((0 0, 10 0, 10 10, -0.1 -0.2, 0 0))").unwrap();
        let x = 10.0 - 10.1 * 10.0 / 10.2;
        assert_eq!(p.len(), 1);
        assert!((area(&p[0]) - 0.5 * (10.0 - x) * 10.0).abs() < 1e-9);
        assert!(
            repairs[0]
                .contains("in 1 part(s); dropped 1 part(s) under 0.01 m² (9.80e-3 m² in all)"),
            "{repairs:?}"
        );

        // A zero-width spike: GEOS returns the square and the spike as a line, which is dropped.
        let (p, repairs) =
            convert("POLYGON ((0 0, 10 0, 10 10, 5 10, 5 20, 5 10, 0 10, 0 0))").unwrap();
        assert_eq!(p.len(), 1);
        assert_eq!(area(&p[0]), 100.0);
        assert!(
            repairs[0].contains("dropped 1 part(s) without area (lines, points)"),
            "{repairs:?}"
        );

        // Nothing with an area left: skipped.
        let err = convert("POLYGON ((0 0, 5 0, 10 0, 0 0))").unwrap_err();
        assert!(err.contains("make-valid leaves no area"), "{err}");
    }

    /// Issue 15, point 11: a hole outside its shell becomes a polygon of its own (GEOS's
    /// linework make-valid, QGIS's default), the area going from 100 − 4 to 100 + 4 m²; an
    /// open ring is closed; both are noted.
    #[test]
    fn issue15_a_hole_outside_its_shell_and_an_open_ring_are_repaired() {
        let (p, repairs) =
            convert("POLYGON ((40 0, 50 0, 50 10, 40 10, 40 0), (60 0, 62 0, 62 2, 60 2, 60 0))")
                .unwrap();
        let mut areas: Vec<f64> = p.iter().map(area).collect();
        areas.sort_by(f64::total_cmp);
        assert_eq!(areas, [4.0, 100.0]);
        assert!(p.iter().all(|part| part.holes.is_empty()));
        assert!(
            repairs[0].contains("Hole lies outside shell")
                && repairs[0].contains("area 96.00 m² as stored → 104.00 m² in 2 part(s)"),
            "{repairs:?}"
        );

        let (p, repairs) = convert("POLYGON ((20 0, 30 0, 30 10, 20 10))").unwrap();
        assert_eq!(p[0].exterior.len(), 4);
        assert_eq!(area(&p[0]), 100.0);
        assert_eq!(repairs, ["closed 1 open ring(s) (first vertex ≠ last)"]);
    }

    #[test]
    fn features_are_named_by_their_id_and_fid() {
        assert_eq!(
            feature_name(Some("ID 12".into()), Some(3), 0),
            "ID 12 (fid 3)"
        );
        assert_eq!(feature_name(None, Some(3), 0), "fid 3");
        assert_eq!(feature_name(Some("osm_id 7".into()), None, 0), "osm_id 7");
        assert_eq!(feature_name(None, None, 4), "feature 5");
    }

    #[test]
    fn attr_values() {
        assert_eq!(attr_value(None), AttrValue::Null);
        assert_eq!(
            attr_value(Some(FieldValue::IntegerValue(3))),
            AttrValue::Integer(3)
        );
        assert_eq!(
            attr_value(Some(FieldValue::RealListValue(vec![1.5, 2.0]))),
            AttrValue::Text("1.5,2".into())
        );
        assert_eq!(AttrValue::Integer(2).as_f64(), Some(2.0));
        assert_eq!(AttrValue::Text("a".into()).as_str(), Some("a"));
    }
}
