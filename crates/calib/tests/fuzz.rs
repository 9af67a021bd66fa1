//! Fuzzing campaigns of views.json, gps.csv and GCP CSV (issue 15; `make fuzz` runs them
//! with 10⁶ inputs each, `make test` with the default few thousand). views.json and gps.csv
//! are parsed from text; the GCP reader takes a path, so each input is written to a private
//! folder, which must hold nothing else afterwards (the readers write nothing).

use std::path::Path;

use serde_json::Value;
use sitecast_calib::detect::GpsTable;
use sitecast_calib::georef::HeightReference;
use sitecast_calib::pnp::read_gcp_csv;
use sitecast_calib::views::ViewsFile;
use sitecast_fuzzing::{Campaign, Scratch};

/// A views file of 2×2 inner corners, one view with an image name and no antenna.
const SMALL_VIEWS: &str = r#"{
  "image_size": [64, 48],
  "target": {"pattern": "chessboard", "inner_corners": [2, 2], "square_size": 0.1,
             "antenna_offset": [0.1, 0.0, -0.05]},
  "gps_crs": "EPSG:4979",
  "camera_position": {"lat": 48.85, "lon": 2.35, "h": 80.5},
  "gps_sigma_m": 0.03,
  "views": [
    {"id": "a", "antenna": {"lat": 48.8501, "lon": 2.3502, "h": 81.0},
     "corners": [[10.5, 12.0], [20.0, 12.5], [10.0, 22.0], [20.5, 22.5]]},
    {"id": "b", "image": "b.png", "corners": [[30, 12], [40, 12], [30, 22], [40, 22.25]]}
  ]
}"#;

/// The bundled site's views.json cut to its first `n` views.
fn fixture_views(n: usize, pretty: bool) -> Vec<u8> {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../fixtures/site-small/calibration/views.json"
    );
    let mut json: Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
    json["views"].as_array_mut().unwrap().truncate(n);
    if pretty {
        serde_json::to_vec_pretty(&json).unwrap()
    } else {
        serde_json::to_vec(&json).unwrap()
    }
}

#[test]
fn fuzz_views_json() {
    let seeds = vec![
        SMALL_VIEWS.as_bytes().to_vec(),
        fixture_views(2, true),
        fixture_views(6, false),
    ];
    Campaign::new("views.json", seeds)
        .dictionary(&[
            "\"image_size\"",
            "\"target\"",
            "\"pattern\"",
            "\"chessboard\"",
            "\"inner_corners\"",
            "\"square_size\"",
            "\"antenna_offset\"",
            "\"gps_crs\"",
            "\"camera_position\"",
            "\"gps_sigma_m\"",
            "\"views\"",
            "\"id\"",
            "\"image\"",
            "\"antenna\"",
            "\"corners\"",
            "\"x\"",
            "\"y\"",
            "\"z\"",
            "\"lat\"",
            "\"lon\"",
            "\"h\"",
            "\"EPSG:2154\"",
            "null",
            "[]",
            "{}",
            "[1.5, 2.5]",
            ",",
            ":",
        ])
        .run(|input| ViewsFile::from_json_str(&String::from_utf8_lossy(input), "views.json"))
        .assert_clean();
}

#[test]
fn fuzz_gps_csv() {
    let seeds = vec![
        b"image,lat,lon,h\nimg_0001.png,48.8501,2.3502,81.25\nimg_0002.png,48.85,2.35,80\n".to_vec(),
        b"image,x,y,z\r\nimg_0001.jpg,628000.5,6848000.25,172.0\r\n\r\n\"img 2.jpg\",627990,6848010,171.5\r\n"
            .to_vec(),
    ];
    Campaign::new("gps.csv", seeds)
        .dictionary(&[
            "image", "lat", "lon", "h", "x", "y", "z", ",", "\"", "\n", "\r\n", "#",
        ])
        .run(|input| GpsTable::parse(&String::from_utf8_lossy(input), Path::new("gps.csv")))
        .assert_clean();
}

#[test]
fn fuzz_gcp_csv() {
    let seeds = vec![
        b"# surveyed 2024\nid,u,v,x,y,z,note\np1,100.5,200.25,628010.5,6848020.25,171.5,ok\n\
          p2,300,40,628100,6848200,180,\"a, b\"\np3,50,60,627900.125,6847950,169,ok\n"
            .to_vec(),
        b"id,u,v,lat,lon,h\nA,10,20,48.85,2.35,100\nB,30.5,40.5,48.8502,2.3504,101.5\n".to_vec(),
    ];
    let scratch = Scratch::new();
    let site_crs = "EPSG:2154";
    Campaign::new("gcp.csv", seeds)
        .dictionary(&[
            "id", "u", "v", "x", "y", "z", "lat", "lon", "h", "note", ",", "\"", "\n", "#",
        ])
        .run(|input| {
            let path = scratch.write("gcp.csv", input);
            let result = read_gcp_csv(&path, None, site_crs, HeightReference::AsGiven);
            scratch.assert_only(&["gcp.csv"]);
            result
        })
        .assert_clean();
}
