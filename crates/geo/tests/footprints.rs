//! Footprints written with the GeoPackage writer (and with GDAL directly),
//! read back, filtered and reprojected.

use std::path::{Path, PathBuf};

use gdal::spatial_ref::SpatialRef;
use gdal::vector::{Geometry, LayerAccess, LayerOptions, OGRwkbGeometryType};
use gdal::DriverManager;
use sitecast_geo::{
    read_footprints, write_footprints_gpkg, AttrValue, Bounds2, Crs, FieldKind, FootprintFeature,
    Polygon, Transformer,
};

const X: f64 = 650_000.0;
const Y: f64 = 6_860_000.0;

fn l93() -> Crs {
    Crs::from_epsg(2154).unwrap()
}

fn rect(x0: f64, y0: f64, w: f64, h: f64, z: f64) -> Vec<[f64; 3]> {
    vec![
        [x0, y0, z],
        [x0 + w, y0, z],
        [x0 + w, y0 + h, z],
        [x0, y0 + h, z],
    ]
}

fn features() -> Vec<FootprintFeature> {
    vec![
        FootprintFeature {
            id: "rect".into(),
            attributes: vec![
                ("height".into(), AttrValue::Real(12.5)),
                ("levels".into(), AttrValue::Integer(4)),
                ("name".into(), AttrValue::Text("mairie".into())),
            ],
            polygons: vec![Polygon {
                exterior: rect(X, Y, 20.0, 10.0, 101.25),
                holes: vec![],
            }],
        },
        FootprintFeature {
            id: "courtyard".into(),
            attributes: vec![
                ("height".into(), AttrValue::Integer(9)),
                ("levels".into(), AttrValue::Null),
            ],
            polygons: vec![Polygon {
                exterior: rect(X + 100.0, Y, 30.0, 30.0, 102.0),
                holes: vec![rect(X + 110.0, Y + 10.0, 10.0, 10.0, 102.0)],
            }],
        },
        FootprintFeature {
            id: "twin".into(),
            attributes: vec![("name".into(), AttrValue::Text("hangars".into()))],
            polygons: vec![
                Polygon {
                    exterior: rect(X + 300.0, Y, 10.0, 10.0, 95.0),
                    holes: vec![],
                },
                Polygon {
                    exterior: rect(X + 320.0, Y, 10.0, 10.0, 96.5),
                    holes: vec![],
                },
            ],
        },
    ]
}

fn fields() -> Vec<(String, FieldKind)> {
    vec![
        ("height".into(), FieldKind::Real),
        ("levels".into(), FieldKind::Integer),
        ("name".into(), FieldKind::Text),
    ]
}

fn write_buildings(dir: &Path) -> PathBuf {
    let path = dir.join("buildings.gpkg");
    write_footprints_gpkg(&path, "buildings", &l93(), &fields(), &features()).unwrap();
    path
}

#[test]
fn round_trip_in_the_same_crs_is_exact() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_buildings(dir.path());
    let set = read_footprints(&path, Some("buildings"), None, &l93()).unwrap();
    assert_eq!(set.layer, "buildings");
    assert!(
        set.source_crs_name.contains("Lambert-93"),
        "{}",
        set.source_crs_name
    );
    assert!(set.skipped.is_empty());
    assert_eq!(set.features.len(), 3);
    // Only one layer: None picks it.
    assert_eq!(
        read_footprints(&path, None, None, &l93())
            .unwrap()
            .features
            .len(),
        3
    );

    let input = features();
    for (got, want) in set.features.iter().zip(&input) {
        assert_eq!(got.attribute("id"), Some(&AttrValue::Text(want.id.clone())));
        assert_eq!(got.polygons, want.polygons, "{}", want.id);
        assert!(got.has_z());
        assert!(got.fid.is_some());
    }
    let r = &set.features[0];
    assert_eq!(r.attribute("height"), Some(&AttrValue::Real(12.5)));
    assert_eq!(r.attribute("levels"), Some(&AttrValue::Integer(4)));
    assert_eq!(r.attribute("name"), Some(&AttrValue::Text("mairie".into())));
    assert_eq!(r.attribute("nope"), None);
    let c = &set.features[1];
    assert_eq!(c.attribute("height"), Some(&AttrValue::Real(9.0)));
    assert_eq!(c.attribute("levels"), Some(&AttrValue::Null));
    assert_eq!(c.attribute("name"), Some(&AttrValue::Null));
    assert_eq!(c.polygons[0].holes.len(), 1);
    assert_eq!(set.features[2].polygons.len(), 2);
    // No temporary leftovers next to the output.
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, vec![std::ffi::OsString::from("buildings.gpkg")]);
}

#[test]
fn window_filter_keeps_only_intersecting_features() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_buildings(dir.path());
    let w = Bounds2::around(X + 10.0, Y + 5.0, 30.0).unwrap();
    let set = read_footprints(&path, Some("buildings"), Some(&w), &l93()).unwrap();
    let ids: Vec<_> = set
        .features
        .iter()
        .map(|f| f.attribute("id").cloned().unwrap())
        .collect();
    assert_eq!(ids, vec![AttrValue::Text("rect".into())]);
    let w = Bounds2::new(X + 105.0, Y - 50.0, X + 315.0, Y + 5.0).unwrap();
    let set = read_footprints(&path, None, Some(&w), &l93()).unwrap();
    assert_eq!(set.features.len(), 2);
    // A window given in another CRS is transformed into the layer's CRS.
    let merc = Crs::from_epsg(3857).unwrap();
    let to_merc = Transformer::new(&l93(), &merc).unwrap();
    let wm = to_merc
        .transform_bounds(&Bounds2::around(X + 325.0, Y + 5.0, 8.0).unwrap())
        .unwrap();
    let set = read_footprints(&path, None, Some(&wm), &merc).unwrap();
    assert_eq!(set.features.len(), 1);
    assert_eq!(
        set.features[0].attribute("id"),
        Some(&AttrValue::Text("twin".into()))
    );
}

#[test]
fn reprojection_matches_the_transformer() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_buildings(dir.path());
    let merc = Crs::from_epsg(3857).unwrap();
    let set = read_footprints(&path, None, None, &merc).unwrap();
    let t = Transformer::new(&l93(), &merc).unwrap();
    let want = t.transform_point([X + 20.0, Y + 10.0, 101.25]).unwrap();
    let got = set.features[0].polygons[0].exterior[2];
    for k in 0..3 {
        assert!((got[k] - want[k]).abs() < 1e-6, "{got:?} vs {want:?}");
    }
    assert_eq!(got[2], 101.25);
    let wgs = read_footprints(&path, None, None, &Crs::from_epsg(4326).unwrap()).unwrap();
    let p = wgs.features[0].polygons[0].exterior[0];
    assert!(
        (p[0] - 2.33).abs() < 0.1 && (p[1] - 48.85).abs() < 0.1,
        "{p:?} (lon, lat)"
    );
}

/// A layer written with GDAL directly, mixing geometry types.
fn write_mixed(dir: &Path) -> PathBuf {
    let path = dir.join("mixed.gpkg");
    let driver = DriverManager::get_driver_by_name("GPKG").unwrap();
    let mut ds = driver.create_vector_only(&path).unwrap();
    let srs = SpatialRef::from_epsg(2154).unwrap();
    let mut lyr = ds
        .create_layer(LayerOptions {
            name: "mixed",
            srs: Some(&srs),
            ty: OGRwkbGeometryType::wkbUnknown,
            options: None,
        })
        .unwrap();
    let wkts = [
        "POLYGON ((650000 6860000, 650010 6860000, 650010 6860010, 650000 6860000))",
        "LINESTRING (650000 6860000, 650050 6860050)",
        "CURVEPOLYGON (CIRCULARSTRING (650100 6860000, 650110 6860000, 650100 6860000))",
        "MULTIPOLYGON Z (((650200 6860000 5, 650210 6860000 5, 650210 6860010 6, 650200 6860000 5)))",
        "POINT (650300 6860000)",
        "POLYGON EMPTY",
    ];
    for wkt in wkts {
        lyr.create_feature(Geometry::from_wkt(wkt).unwrap())
            .unwrap();
    }
    // A second layer, without CRS.
    ds.create_layer(LayerOptions {
        name: "nocrs",
        srs: None,
        ty: OGRwkbGeometryType::wkbPolygon,
        options: None,
    })
    .unwrap();
    path
}

#[test]
fn unsupported_and_empty_geometries_are_skipped_with_reasons() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_mixed(dir.path());
    let set = read_footprints(&path, Some("mixed"), None, &l93()).unwrap();
    assert_eq!(set.features.len(), 3);
    let reasons: Vec<&str> = set.skipped.iter().map(|s| s.reason.as_str()).collect();
    assert_eq!(
        reasons,
        vec![
            "unsupported geometry type LineString",
            "unsupported geometry type Point",
            "empty geometry"
        ]
    );
    assert!(set.skipped.iter().all(|s| s.fid.is_some()));
    // 2D polygon: z is NaN.
    assert!(!set.features[0].has_z());
    assert!(set.features[0].polygons[0].exterior[0][2].is_nan());
    assert_eq!(set.features[0].polygons[0].exterior.len(), 3);
    // Curve polygon linearised: all vertices on the circle.
    for v in &set.features[1].polygons[0].exterior {
        let r = ((v[0] - 650_105.0).powi(2) + (v[1] - 6_860_000.0).powi(2)).sqrt();
        assert!((r - 5.0).abs() < 1e-6);
    }
    assert!(set.features[2].has_z());
    assert_eq!(
        set.features[2].polygons[0].exterior[2],
        [650_210.0, 6_860_010.0, 6.0]
    );
}

#[test]
fn errors_name_the_file_and_say_what_to_do() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_mixed(dir.path());
    let e = read_footprints(&path, Some("roofs"), None, &l93())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("mixed.gpkg") && e.contains("'roofs'") && e.contains("'mixed', 'nocrs'"),
        "{e}"
    );
    let e = read_footprints(&path, None, None, &l93())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("mixed.gpkg") && e.contains("several layers") && e.contains("'nocrs'"),
        "{e}"
    );
    let e = read_footprints(&path, Some("nocrs"), None, &l93())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("mixed.gpkg") && e.contains("no CRS") && e.contains("ogr2ogr -a_srs"),
        "{e}"
    );
    let missing = dir.path().join("absent.gpkg");
    let e = read_footprints(&missing, None, None, &l93())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("absent.gpkg") && e.contains("cannot open"),
        "{e}"
    );
    let bad = Bounds2 {
        min_x: f64::NAN,
        min_y: 0.0,
        max_x: 1.0,
        max_y: 1.0,
    };
    let e = read_footprints(&path, Some("mixed"), Some(&bad), &l93())
        .unwrap_err()
        .to_string();
    assert!(e.contains("mixed.gpkg") && e.contains("finite"), "{e}");
}

#[test]
fn declared_id_field_receives_the_feature_id() {
    // BD TOPO style: an upper-case `ID` text field declared by the caller.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("batiment.gpkg");
    let poly = Polygon {
        exterior: rect(X, Y, 5.0, 5.0, 50.0),
        holes: vec![],
    };
    let feats = vec![
        FootprintFeature {
            id: "BATIMENT01".into(),
            attributes: vec![
                ("ID".into(), AttrValue::Text("BATIMENT01".into())),
                ("HAUTEUR".into(), AttrValue::Null),
            ],
            polygons: vec![poly.clone()],
        },
        FootprintFeature {
            id: "BATIMENT02".into(),
            attributes: vec![],
            polygons: vec![poly],
        },
    ];
    let fields = vec![
        ("ID".to_string(), FieldKind::Text),
        ("HAUTEUR".to_string(), FieldKind::Real),
    ];
    write_footprints_gpkg(&path, "batiment", &l93(), &fields, &feats).unwrap();
    let set = read_footprints(&path, None, None, &l93()).unwrap();
    let names: Vec<&str> = set.features[0]
        .attributes
        .iter()
        .map(|(n, _)| n.as_str())
        .collect();
    assert_eq!(names, vec!["ID", "HAUTEUR"]);
    assert_eq!(
        set.features[1].attribute("ID"),
        Some(&AttrValue::Text("BATIMENT02".into()))
    );
    assert_eq!(set.features[0].attribute("HAUTEUR"), Some(&AttrValue::Null));
}

/// Issue 15, points 11–13, as GDAL's GeoJSON driver reads them: the open ring is kept open by
/// GDAL (with a warning) and closed here, the bow-tie and the hole outside its shell are made
/// valid, the null geometry is skipped ("no geometry") even with a window, whose spatial filter
/// drops it, and every feature is named by its `ID` attribute and fid.
#[test]
fn issue15_repairs_and_skips_of_a_geojson_layer_are_named_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("buildings.geojson");
    let square = |x: f64| {
        format!(
            "[[{x},{Y}],[{},{Y}],[{},{}],[{x},{}],[{x},{Y}]]",
            x + 10.0,
            x + 10.0,
            Y + 10.0,
            Y + 10.0
        )
    };
    let features = [
        (
            10,
            format!(r#"{{"type":"Polygon","coordinates":[{}]}}"#, square(X)),
        ),
        (
            11,
            format!(
                r#"{{"type":"Polygon","coordinates":[[[{x},{Y}],[{x1},{y1}],[{x1},{Y}],[{x},{y1}],[{x},{Y}]]]}}"#,
                x = X + 20.0,
                x1 = X + 30.0,
                y1 = Y + 10.0
            ),
        ),
        (
            12,
            format!(
                r#"{{"type":"Polygon","coordinates":[[[{x},{Y}],[{x1},{Y}],[{x1},{y1}],[{x},{y1}]]]}}"#,
                x = X + 40.0,
                x1 = X + 50.0,
                y1 = Y + 10.0
            ),
        ),
        (
            13,
            format!(
                r#"{{"type":"Polygon","coordinates":[{},[[{x},{Y}],[{x1},{Y}],[{x1},{y1}],[{x},{y1}],[{x},{Y}]]]}}"#,
                square(X + 60.0),
                x = X + 80.0,
                x1 = X + 82.0,
                y1 = Y + 2.0
            ),
        ),
        (14, "null".to_string()),
    ];
    let body: Vec<String> = features
        .iter()
        .map(|(id, g)| format!(r#"{{"type":"Feature","properties":{{"ID":{id}}},"geometry":{g}}}"#))
        .collect();
    std::fs::write(
        &path,
        format!(
            r#"{{"type":"FeatureCollection","crs":{{"type":"name","properties":{{"name":"urn:ogc:def:crs:EPSG::2154"}}}},"features":[{}]}}"#,
            body.join(",")
        ),
    )
    .unwrap();
    let window = Bounds2::around(X + 50.0, Y, 200.0).unwrap();
    for window in [None, Some(&window)] {
        let set = read_footprints(&path, None, window, &l93()).unwrap();
        assert_eq!(set.features.len() + set.skipped.len(), 5, "{window:?}");
        let names: Vec<&str> = set.features.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "ID 10 (fid 0)",
                "ID 11 (fid 1)",
                "ID 12 (fid 2)",
                "ID 13 (fid 3)"
            ]
        );
        assert_eq!(set.skipped.len(), 1);
        assert_eq!(set.skipped[0].name, "ID 14 (fid 4)");
        assert_eq!(set.skipped[0].reason, "no geometry");
        let repairs: Vec<&[String]> = set.features.iter().map(|f| &f.repairs[..]).collect();
        assert!(repairs[0].is_empty());
        assert!(
            repairs[1].len() == 1 && repairs[1][0].contains("0.00 m² as stored → 50.00 m²"),
            "{repairs:?}"
        );
        assert_eq!(repairs[2], ["closed 1 open ring(s) (first vertex ≠ last)"]);
        assert!(
            repairs[3].len() == 1 && repairs[3][0].contains("96.00 m² as stored → 104.00 m²"),
            "{repairs:?}"
        );
        assert_eq!(set.features[1].polygons.len(), 2);
        assert_eq!(set.features[3].polygons.len(), 2);
    }
}
