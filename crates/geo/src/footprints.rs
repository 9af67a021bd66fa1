//! Building footprints read from any OGR vector source (GeoPackage,
//! Shapefile, GeoJSON, FlatGeobuf, ...), reprojected to the site CRS.
//!
//! Accepted geometries: Polygon, MultiPolygon, their Z/M/ZM variants, and
//! CurvePolygon/MultiSurface (linearised by GDAL). Any other geometry type
//! and empty or degenerate geometries are *skipped* with a reason, never
//! fatal. Rings are returned without their closing vertex; `z` is the stored
//! Z (reprojected when the CRSs have vertical components, see
//! [`crate::crs`]) or `f64::NAN` when the geometry has no Z.

use std::collections::BTreeSet;
use std::path::Path;

use gdal::vector::{
    geometry_type_flatten, geometry_type_has_z, geometry_type_to_name, FieldValue, Geometry,
    LayerAccess, OGRwkbGeometryType,
};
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

/// A feature with polygonal geometry (Polygon → 1 polygon, MultiPolygon → n).
#[derive(Debug, Clone, PartialEq)]
pub struct Footprint {
    /// OGR feature id, if the source assigns one.
    pub fid: Option<u64>,
    /// Attributes in the layer's field order.
    pub attributes: Vec<(String, AttrValue)>,
    /// The polygons.
    pub polygons: Vec<Polygon>,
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
    /// Why it was skipped, e.g. `"unsupported geometry type LineString"`.
    pub reason: String,
}

/// The result of [`read_footprints`].
#[derive(Debug, Clone, PartialEq)]
pub struct FootprintSet {
    /// Features read, in source order.
    pub features: Vec<Footprint>,
    /// Features skipped, with reasons.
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
///   the layer's CRS).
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

    let mut features = Vec::new();
    let mut skipped = Vec::new();
    for feature in lyr.features() {
        let fid = feature.fid();
        let mut skip = |reason: String| skipped.push(SkippedFeature { fid, reason });
        let Some(geom) = feature.geometry() else {
            skip("empty geometry".into());
            continue;
        };
        if geom.is_empty() {
            skip("empty geometry".into());
            continue;
        }
        let polygons = match convert_geometry(geom, to_site.as_ref()) {
            Ok(p) => p,
            Err(reason) => {
                skip(reason);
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
            attributes,
            polygons,
        });
    }
    Ok(FootprintSet {
        features,
        skipped,
        source_crs_name: layer_crs.name(),
        layer: layer_name,
    })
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

/// Converts a GDAL geometry to polygons in the site CRS, or says why not.
fn convert_geometry(
    geom: &Geometry,
    to_site: Option<&Transformer>,
) -> Result<Vec<Polygon>, String> {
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
    let mut polygons = Vec::new();
    match geometry_type_flatten(geom.geometry_type()) {
        G::wkbPolygon => polygons.push(convert_polygon(geom, has_z)?),
        G::wkbMultiPolygon => {
            for i in 0..geom.geometry_count() {
                let part = geom.get_geometry(i);
                if part.is_empty() {
                    continue;
                }
                polygons.push(convert_polygon(&part, has_z)?);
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
    Ok(polygons)
}

fn convert_polygon(poly: &Geometry, has_z: bool) -> Result<Polygon, String> {
    let n = poly.geometry_count();
    if n == 0 {
        return Err("empty geometry".into());
    }
    let exterior = ring_points(&poly.get_geometry(0), has_z)?;
    if distinct_count(&exterior) < 3 {
        return Err("degenerate polygon: exterior ring has fewer than 3 distinct vertices".into());
    }
    let mut holes = Vec::new();
    for i in 1..n {
        let hole = ring_points(&poly.get_geometry(i), has_z)?;
        if distinct_count(&hole) >= 3 {
            holes.push(hole);
        } else {
            tracing::debug!("dropping a degenerate hole with {} vertices", hole.len());
        }
    }
    Ok(Polygon { exterior, holes })
}

fn ring_points(ring: &Geometry, has_z: bool) -> Result<Vec<[f64; 3]>, String> {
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

    #[test]
    fn converts_polygon_and_skips_lines() {
        let g = Geometry::from_wkt(
            "POLYGON Z ((0 0 1, 10 0 1, 10 5 2, 0 5 2, 0 0 1), (1 1 1, 2 1 1, 2 2 1, 1 1 1))",
        )
        .unwrap();
        let p = convert_geometry(&g, None).unwrap();
        assert_eq!(p.len(), 1);
        assert_eq!(p[0].exterior.len(), 4);
        assert_eq!(p[0].exterior[2], [10.0, 5.0, 2.0]);
        assert_eq!(p[0].holes.len(), 1);
        assert!(p[0].has_z());

        let g = Geometry::from_wkt("POLYGON ((0 0, 1 0, 1 1, 0 0))").unwrap();
        let p = convert_geometry(&g, None).unwrap();
        assert!(p[0].exterior[0][2].is_nan());
        assert!(!p[0].has_z());

        let g = Geometry::from_wkt("LINESTRING (0 0, 1 1)").unwrap();
        assert_eq!(
            convert_geometry(&g, None).unwrap_err(),
            "unsupported geometry type LineString"
        );
        let g = Geometry::from_wkt("POLYGON ((0 0, 1 0, 0 0, 0 0))").unwrap();
        assert!(convert_geometry(&g, None)
            .unwrap_err()
            .contains("degenerate"));
    }

    #[test]
    fn linearises_curve_polygons() {
        let g = Geometry::from_wkt("CURVEPOLYGON (CIRCULARSTRING (0 0, 10 0, 0 0))").unwrap();
        let p = convert_geometry(&g, None).unwrap();
        assert_eq!(p.len(), 1);
        assert!(p[0].exterior.len() > 20);
        for v in &p[0].exterior {
            let r = ((v[0] - 5.0).powi(2) + v[1].powi(2)).sqrt();
            assert!((r - 5.0).abs() < 1e-6, "{v:?}");
        }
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
