//! Fuzzing campaigns of the GDAL readers: GeoTIFF DTMs ([`Dtm::read_all`]) and building
//! footprints as GeoJSON ([`read_footprints`]) (issue 15; `make fuzz` runs them with 10⁶
//! inputs each, `make test` with the default few thousand). Both take a path: each input is
//! written to a private folder, which must hold nothing else afterwards (GDAL may not leave an
//! `.aux.xml` beside a file it only read).

use sitecast_fuzzing::{Campaign, Scratch};
use sitecast_geo::{read_footprints, write_geotiff_f32, Crs, Dtm, DtmReadOptions};

/// Small GeoTIFFs: 5×4 cells with a nodata value, and 3×2 without.
fn geotiffs() -> Vec<Vec<u8>> {
    let dir = tempfile::tempdir().unwrap();
    let crs = Crs::from_user_input("EPSG:2154").unwrap();
    let path = dir.path().join("dtm.tif");
    let mut heights: Vec<f32> = (0..20).map(|i| 150.0 + i as f32 * 0.5).collect();
    heights[7] = -9999.0;
    let gt = [628000.0, 5.0, 0.0, 6848020.0, 0.0, -5.0];
    write_geotiff_f32(&path, 5, 4, gt, &crs, &heights, Some(-9999.0)).unwrap();
    let first = std::fs::read(&path).unwrap();
    let gt = [0.5, 1.0, 0.0, 2.0, 0.0, -1.0];
    write_geotiff_f32(&path, 3, 2, gt, &crs, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], None).unwrap();
    vec![first, std::fs::read(&path).unwrap()]
}

#[test]
fn fuzz_dtm_geotiff() {
    let scratch = Scratch::new();
    let options = DtmReadOptions::default();
    Campaign::new("dtm.tif", geotiffs())
        .run(|input| {
            let path = scratch.write("dtm.tif", input);
            let result = Dtm::read_all(&path, &options);
            scratch.assert_only(&["dtm.tif"]);
            result
        })
        .assert_clean();
}

const FOOTPRINTS: [&str; 2] = [
    r#"{"type": "FeatureCollection", "name": "batiments",
"crs": {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::2154"}},
"features": [
{"type": "Feature", "id": 1, "properties": {"ID": "BATIMENT0001", "HAUTEUR": 12.5, "NB_ETAGES": 4},
 "geometry": {"type": "Polygon", "coordinates": [[[628000, 6848000], [628010, 6848000], [628010, 6848010], [628000, 6848010], [628000, 6848000]]]}},
{"type": "Feature", "id": 2, "properties": {"ID": "BATIMENT0002", "HAUTEUR": null},
 "geometry": {"type": "MultiPolygon", "coordinates": [[[[628020, 6848000, 170], [628030, 6848000, 170], [628030, 6848010, 171], [628020, 6848000, 170]],
   [[628022, 6848001], [628024, 6848001], [628024, 6848003], [628022, 6848001]]]]}},
{"type": "Feature", "properties": {}, "geometry": {"type": "LineString", "coordinates": [[0, 0], [1, 1]]}}
]}"#,
    r#"{"type": "FeatureCollection",
"features": [{"type": "Feature", "properties": {"h": 3}, "geometry": {"type": "Polygon", "coordinates": [[[2.35, 48.85], [2.3501, 48.85], [2.3501, 48.8501], [2.35, 48.85]]]}}]}"#,
];

#[test]
fn fuzz_footprints_geojson() {
    let scratch = Scratch::new();
    let site = Crs::from_user_input("EPSG:2154").unwrap();
    Campaign::new(
        "footprints.geojson",
        FOOTPRINTS.iter().map(|s| s.as_bytes().to_vec()).collect(),
    )
    .dictionary(&[
        "\"type\"",
        "\"Feature\"",
        "\"FeatureCollection\"",
        "\"features\"",
        "\"geometry\"",
        "\"coordinates\"",
        "\"properties\"",
        "\"Polygon\"",
        "\"MultiPolygon\"",
        "\"Point\"",
        "\"GeometryCollection\"",
        "\"crs\"",
        "\"urn:ogc:def:crs:EPSG::4326\"",
        "\"urn:ogc:def:crs:EPSG::99999\"",
        "[]",
        "[[]]",
        "[0, 0]",
        "null",
        ",",
    ])
    .run(|input| {
        let path = scratch.write("buildings.geojson", input);
        let result = read_footprints(&path, None, None, &site);
        scratch.assert_only(&["buildings.geojson"]);
        result
    })
    .assert_clean();
}
