//! Writers for rasters and footprints (used by the synthetic-site generator).
//!
//! Every writer writes into a fresh temporary directory created *inside the
//! destination directory*, closes the file, then renames it onto the final
//! name (an atomic replace on the same filesystem). No partial output ever
//! appears under the final name, and an existing file is only replaced once
//! the new one is complete.

use std::collections::BTreeSet;
use std::path::Path;

use gdal::raster::{Buffer, RasterCreationOptions};
use gdal::vector::{
    FieldDefn, Geometry, LayerAccess, LayerOptions, OGRFieldType, OGRwkbGeometryType,
};
use gdal::DriverManager;

use crate::crs::Crs;
use crate::error::GeoError;
use crate::footprints::{AttrValue, Polygon};

/// Runs `write` on a temporary path via [`sitecast_output::write_via_path`], naming `path` in
/// every error.
fn write_atomically(
    path: &Path,
    write: impl FnOnce(&Path) -> Result<(), String>,
) -> Result<(), GeoError> {
    sitecast_output::write_via_path(path, write).map_err(|e| GeoError::write(path, e.to_string()))
}

/// Writes a single-band Float32 GeoTIFF (DEFLATE, floating-point predictor,
/// 256×256 tiles).
///
/// `data` is row-major, top row first (`width * height` values); NaN is
/// allowed (use `nodata = Some(f64::NAN)` to mark it as nodata), infinities
/// are rejected. `geotransform` is GDAL's (`[x0, dx, 0, y0, 0, -dy]` for
/// north-up).
pub fn write_geotiff_f32(
    path: &Path,
    width: usize,
    height: usize,
    geotransform: [f64; 6],
    crs: &Crs,
    data: &[f32],
    nodata: Option<f64>,
) -> Result<(), GeoError> {
    crate::gdal_messages::route_to_tracing();
    if width == 0 || height == 0 {
        return Err(GeoError::write(
            path,
            format!("raster size must be non-zero, got {width}x{height}"),
        ));
    }
    if width.checked_mul(height) != Some(data.len()) {
        return Err(GeoError::write(
            path,
            format!(
                "{width}x{height} raster needs {} values, got {}",
                width.saturating_mul(height),
                data.len()
            ),
        ));
    }
    if !geotransform.iter().all(|v| v.is_finite())
        || geotransform[1] == 0.0
        || geotransform[5] == 0.0
    {
        return Err(GeoError::write(
            path,
            format!("geotransform {geotransform:?} must be finite with non-zero pixel sizes"),
        ));
    }
    if data.iter().any(|v| v.is_infinite()) {
        return Err(GeoError::write(path, "raster data contains an infinity"));
    }
    if nodata.is_some_and(f64::is_infinite) {
        return Err(GeoError::write(path, "nodata must be finite or NaN"));
    }
    write_atomically(path, |tmp| {
        let driver = DriverManager::get_driver_by_name("GTiff")
            .map_err(|e| format!("GTiff driver unavailable: {e}"))?;
        let mut options = RasterCreationOptions::new();
        for (k, v) in [
            ("COMPRESS", "DEFLATE"),
            ("PREDICTOR", "3"),
            ("TILED", "YES"),
            ("BLOCKXSIZE", "256"),
            ("BLOCKYSIZE", "256"),
        ] {
            options.set_name_value(k, v).map_err(|e| e.to_string())?;
        }
        let mut ds = driver
            .create_with_band_type_with_options::<f32, _>(tmp, width, height, 1, &options)
            .map_err(|e| format!("cannot create the GeoTIFF: {e}"))?;
        ds.set_geo_transform(&geotransform)
            .map_err(|e| format!("cannot set the geotransform: {e}"))?;
        ds.set_spatial_ref(crs.gdal())
            .map_err(|e| format!("cannot set the CRS {crs}: {e}"))?;
        {
            let mut band = ds.rasterband(1).map_err(|e| e.to_string())?;
            band.set_no_data_value(nodata)
                .map_err(|e| format!("cannot set nodata: {e}"))?;
            let mut buf = Buffer::new((width, height), data.to_vec());
            band.write((0, 0), (width, height), &mut buf)
                .map_err(|e| format!("cannot write the pixels: {e}"))?;
        }
        ds.close()
            .map_err(|e| format!("cannot finish the file: {e}"))
    })
}

/// Attribute field types for [`write_footprints_gpkg`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FieldKind {
    /// 64-bit integer.
    Integer,
    /// Double.
    Real,
    /// String.
    Text,
}

/// A footprint to write: an id, attributes (names must be declared in
/// `fields`; missing ones are written as null) and polygons with finite `z`
/// (rings may or may not repeat the first vertex at the end).
///
/// The id is stored in the text field named `id` (case-insensitive): when
/// `fields` declares one (e.g. BD TOPO's `ID`, which must then be `Text`) the
/// id fills it unless the attribute is given, in which case both must agree;
/// otherwise a text field `id` is added in front of the declared fields.
#[derive(Debug, Clone, PartialEq)]
pub struct FootprintFeature {
    /// Identifier, written to the id field.
    pub id: String,
    /// Attribute values by field name.
    pub attributes: Vec<(String, AttrValue)>,
    /// Polygons (with z).
    pub polygons: Vec<Polygon>,
}

/// Writes footprints as a GeoPackage with one `MultiPolygon Z` layer in `crs`.
///
/// Fields: `fields` in order, preceded by a text field `id` unless `fields`
/// declares one (see [`FootprintFeature`]). Integer values are accepted for
/// `Real` fields; any other kind mismatch is an error. `fid` and `geom` are
/// reserved (feature id and geometry columns).
pub fn write_footprints_gpkg(
    path: &Path,
    layer: &str,
    crs: &Crs,
    fields: &[(String, FieldKind)],
    features: &[FootprintFeature],
) -> Result<(), GeoError> {
    crate::gdal_messages::route_to_tracing();
    if layer.trim().is_empty() {
        return Err(GeoError::write(path, "layer name must not be empty"));
    }
    let mut seen = BTreeSet::new();
    for (name, _) in fields {
        let lower = name.to_ascii_lowercase();
        if name.is_empty() || ["fid", "geom"].contains(&lower.as_str()) || !seen.insert(lower) {
            return Err(GeoError::write(
                path,
                format!(
                    "field name '{name}' is empty, duplicated (names are case-insensitive) or reserved (fid, geom)"
                ),
            ));
        }
    }
    // The full field layout and the index of the id field in it.
    let mut layout: Vec<(String, FieldKind)> = Vec::with_capacity(fields.len() + 1);
    let id_index = match fields
        .iter()
        .position(|(n, _)| n.eq_ignore_ascii_case("id"))
    {
        Some(i) if fields[i].1 != FieldKind::Text => {
            return Err(GeoError::write(
                path,
                format!(
                    "field '{}' holds the feature id and must be of kind Text",
                    fields[i].0
                ),
            ))
        }
        Some(i) => i,
        None => {
            layout.push(("id".to_string(), FieldKind::Text));
            0
        }
    };
    layout.extend_from_slice(fields);
    for f in features {
        validate_feature(f, &layout, id_index)
            .map_err(|r| GeoError::write(path, format!("feature '{}': {r}", f.id)))?;
    }
    write_atomically(path, |tmp| {
        let driver = DriverManager::get_driver_by_name("GPKG")
            .map_err(|e| format!("GPKG driver unavailable: {e}"))?;
        let mut ds = driver
            .create_vector_only(tmp)
            .map_err(|e| format!("cannot create the GeoPackage: {e}"))?;
        {
            let mut txn = ds
                .start_transaction()
                .map_err(|e| format!("cannot start a transaction: {e}"))?;
            {
                let lyr = txn
                    .create_layer(LayerOptions {
                        name: layer,
                        srs: Some(crs.gdal()),
                        ty: OGRwkbGeometryType::wkbMultiPolygon25D,
                        options: Some(&["FID=fid", "GEOMETRY_NAME=geom"]),
                    })
                    .map_err(|e| format!("cannot create layer '{layer}': {e}"))?;
                for (name, kind) in &layout {
                    let ty = match kind {
                        FieldKind::Integer => OGRFieldType::OFTInteger64,
                        FieldKind::Real => OGRFieldType::OFTReal,
                        FieldKind::Text => OGRFieldType::OFTString,
                    };
                    FieldDefn::new(name, ty)
                        .and_then(|d| d.add_to_layer(&lyr))
                        .map_err(|e| format!("cannot create field '{name}': {e}"))?;
                }
                for f in features {
                    write_feature(&lyr, f, &layout, id_index)
                        .map_err(|e| format!("feature '{}': {e}", f.id))?;
                }
            }
            txn.commit().map_err(|e| format!("cannot commit: {e}"))?;
        }
        ds.close()
            .map_err(|e| format!("cannot finish the file: {e}"))
    })
}

fn validate_feature(
    f: &FootprintFeature,
    fields: &[(String, FieldKind)],
    id_index: usize,
) -> Result<(), String> {
    if f.polygons.is_empty() {
        return Err("has no polygons".into());
    }
    let id_name = &fields[id_index].0;
    for (name, value) in &f.attributes {
        let kind = fields
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, k)| *k)
            .ok_or_else(|| format!("attribute '{name}' is not a declared field"))?;
        let ok = matches!(
            (kind, value),
            (_, AttrValue::Null)
                | (FieldKind::Integer, AttrValue::Integer(_))
                | (FieldKind::Real, AttrValue::Real(_) | AttrValue::Integer(_))
                | (FieldKind::Text, AttrValue::Text(_))
        );
        if !ok {
            return Err(format!(
                "attribute '{name}' = {value:?} does not fit field kind {kind:?}"
            ));
        }
        if let AttrValue::Real(r) = value {
            if !r.is_finite() {
                return Err(format!("attribute '{name}' must be finite, got {r}"));
            }
        }
        if let (true, AttrValue::Text(v)) = (name == id_name, value) {
            if v != &f.id {
                return Err(format!(
                    "attribute '{name}' = '{v}' disagrees with the feature id"
                ));
            }
        }
    }
    for (i, p) in f.polygons.iter().enumerate() {
        for ring in std::iter::once(&p.exterior).chain(&p.holes) {
            if ring.iter().any(|v| !v.iter().all(|c| c.is_finite())) {
                return Err(format!(
                    "polygon {i} has a non-finite vertex (z must be set: footprints are written as MultiPolygon Z)"
                ));
            }
            let open_len = if ring.len() >= 2 && ring[0] == ring[ring.len() - 1] {
                ring.len() - 1
            } else {
                ring.len()
            };
            if open_len < 3 {
                return Err(format!("polygon {i} has a ring with fewer than 3 vertices"));
            }
        }
    }
    Ok(())
}

fn write_feature<L: LayerAccess>(
    lyr: &L,
    f: &FootprintFeature,
    fields: &[(String, FieldKind)],
    id_index: usize,
) -> Result<(), gdal::errors::GdalError> {
    let mut mp = Geometry::empty(OGRwkbGeometryType::wkbMultiPolygon25D)?;
    for p in &f.polygons {
        let mut poly = Geometry::empty(OGRwkbGeometryType::wkbPolygon25D)?;
        for ring in std::iter::once(&p.exterior).chain(&p.holes) {
            let mut r = Geometry::empty(OGRwkbGeometryType::wkbLinearRing)?;
            for v in ring {
                r.add_point((v[0], v[1], v[2]));
            }
            if ring.first() != ring.last() {
                let v = ring[0];
                r.add_point((v[0], v[1], v[2]));
            }
            poly.add_geometry(r)?;
        }
        mp.add_geometry(poly)?;
    }
    let mut feature = gdal::vector::Feature::new(lyr.defn())?;
    for (idx, (name, kind)) in fields.iter().enumerate() {
        if idx == id_index {
            feature.set_field_string(idx, &f.id)?;
            continue;
        }
        let value = f.attributes.iter().find(|(n, _)| n == name).map(|(_, v)| v);
        match (kind, value) {
            (_, None | Some(AttrValue::Null)) => feature.set_field_null(idx)?,
            (FieldKind::Integer, Some(AttrValue::Integer(v))) => {
                feature.set_field_integer64(idx, *v)?
            }
            (FieldKind::Real, Some(AttrValue::Integer(v))) => {
                feature.set_field_double(idx, *v as f64)?
            }
            (FieldKind::Real, Some(AttrValue::Real(v))) => feature.set_field_double(idx, *v)?,
            (FieldKind::Text, Some(AttrValue::Text(v))) => feature.set_field_string(idx, v)?,
            // Excluded by validate_feature.
            _ => feature.set_field_null(idx)?,
        }
    }
    feature.set_geometry(mp)?;
    feature.create(lyr)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation_errors_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.tif");
        let crs = Crs::from_epsg(2154).unwrap();
        let gt = [0.0, 1.0, 0.0, 0.0, 0.0, -1.0];
        let e = write_geotiff_f32(&p, 2, 2, gt, &crs, &[0.0; 3], None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.tif") && e.contains("needs 4 values"), "{e}");
        let e = write_geotiff_f32(&p, 1, 1, gt, &crs, &[f32::INFINITY], None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.tif"), "{e}");
        let e = write_geotiff_f32(
            &dir.path().join("missing/x.tif"),
            1,
            1,
            gt,
            &crs,
            &[0.0],
            None,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("x.tif") && e.contains("does not exist"), "{e}");
        assert!(!p.exists());

        let g = dir.path().join("bad.gpkg");
        let poly = Polygon {
            exterior: vec![[0.0, 0.0, f64::NAN], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0]],
            holes: vec![],
        };
        let f = FootprintFeature {
            id: "a".into(),
            attributes: vec![],
            polygons: vec![poly],
        };
        let e = write_footprints_gpkg(&g, "b", &crs, &[], &[f])
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.gpkg") && e.contains("non-finite"), "{e}");
        let f = FootprintFeature {
            id: "a".into(),
            attributes: vec![("h".into(), AttrValue::Text("x".into()))],
            polygons: vec![Polygon {
                exterior: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0]],
                holes: vec![],
            }],
        };
        let e = write_footprints_gpkg(&g, "b", &crs, &[("h".into(), FieldKind::Real)], &[f])
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.gpkg") && e.contains("does not fit"), "{e}");
        let e = write_footprints_gpkg(&g, "b", &crs, &[("fid".into(), FieldKind::Real)], &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.gpkg") && e.contains("reserved"), "{e}");
        let e = write_footprints_gpkg(&g, "b", &crs, &[("ID".into(), FieldKind::Real)], &[])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("bad.gpkg") && e.contains("must be of kind Text"),
            "{e}"
        );
        let dup = [
            ("a".to_string(), FieldKind::Real),
            ("A".to_string(), FieldKind::Real),
        ];
        let e = write_footprints_gpkg(&g, "b", &crs, &dup, &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.gpkg") && e.contains("duplicated"), "{e}");
        let square = Polygon {
            exterior: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0]],
            holes: vec![],
        };
        let f = FootprintFeature {
            id: "a".into(),
            attributes: vec![("ID".into(), AttrValue::Text("b".into()))],
            polygons: vec![square],
        };
        let e = write_footprints_gpkg(&g, "b", &crs, &[("ID".into(), FieldKind::Text)], &[f])
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.gpkg") && e.contains("disagrees"), "{e}");
        assert!(!g.exists());
    }

    #[test]
    fn geotiff_round_trip_and_no_leftovers() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("z.tif");
        let crs = Crs::from_epsg(2154).unwrap();
        let gt = [650_000.0, 2.0, 0.0, 6_860_000.0, 0.0, -2.0];
        let data: Vec<f32> = (0..12).map(|i| i as f32).collect();
        write_geotiff_f32(&p, 4, 3, gt, &crs, &data, Some(-9999.0)).unwrap();
        // Overwrite in place.
        write_geotiff_f32(&p, 4, 3, gt, &crs, &data, Some(-9999.0)).unwrap();
        let entries: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(entries, vec![std::ffi::OsString::from("z.tif")]);
        let ds = gdal::Dataset::open(&p).unwrap();
        assert_eq!(ds.raster_size(), (4, 3));
        assert_eq!(ds.geo_transform().unwrap(), gt);
        let band = ds.rasterband(1).unwrap();
        assert_eq!(band.no_data_value(), Some(-9999.0));
        assert_eq!(band.read_band_as::<f32>().unwrap().data(), &data[..]);
        assert!(Crs::from_gdal(&ds.spatial_ref().unwrap()).is_same(&crs));
        let md = gdal::Metadata::metadata_item(&ds, "COMPRESSION", "IMAGE_STRUCTURE");
        assert_eq!(md.as_deref(), Some("DEFLATE"));
    }
}
