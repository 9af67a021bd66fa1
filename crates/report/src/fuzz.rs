//! Fuzzing campaigns of the run files only the report reads: estimates.csv, table1.csv and
//! scene.json (issue 15; `make fuzz` runs them with 10⁶ inputs each, `make test` with the
//! default few thousand). Unit tests, since the table1.csv and scene.json parsers are the
//! crate's own; all three take text and write nothing.

use std::path::Path;

use sitecast_fuzzing::Campaign;

use crate::inputs::{parse_json, SceneSummary};
use crate::tables::{parse_estimates, parse_table1};

const CSV_TOKENS: &[&str] = &[
    ",", "\"", "\n", "\r\n", "#", "\u{feff}", "inf", "-inf", "NaN",
];

#[test]
fn fuzz_estimates_csv() {
    let seeds = vec![
        b"file,time,m,visibility_m,visibility_low_m,visibility_high_m,flag,m_scene,noise_floor,bound_m\n\
0001.png,2026-03-21T08:01:00+01:00,3.21e-2,412.3,371.0,458.9,ok,3.05e-2,9.6e-3,\n\
0002.png,2026-03-21T08:02:00+01:00,7.02e-2,9400.0,9400.0,inf,above_range,6.95e-2,9.8e-3,9400\n\
0003.png,2026-03-21T08:03:00+01:00,1.0e-2,80.0,1.0,80.0,below_range,0,1.2e-2,80\n\
missing.png,,,,,,\"error: line 62: missing file\",,,\n"
            .to_vec(),
        b"noise_floor,flag,file,time,visibility_m,visibility_low_m,visibility_high_m,m_scene\n\
0.01,ok,\"a, b.jpg\",2026-03-21 08:01:00Z,1000,900,1100,0.5\n"
            .to_vec(),
    ];
    let mut tokens = CSV_TOKENS.to_vec();
    tokens.extend([
        "ok",
        "above_range",
        "below_range",
        "error: x",
        "file",
        "time",
        "visibility_m",
        "flag",
        "bound_m",
        "2026-02-30T25:00:00+01:00",
    ]);
    Campaign::new("estimates.csv", seeds)
        .dictionary(&tokens)
        .run(|input| parse_estimates(&String::from_utf8_lossy(input), Path::new("estimates.csv")))
        .assert_clean();
}

#[test]
fn fuzz_table1_csv() {
    let seeds = vec![
        b"range_m,count,mean_relative_error,above_range,below_range,paper\n\
0-400,10,0.091,0,1,0.09\n0-1000,21,0.12,0,1,0.105\n0-5000,30,0.3,2,1,0.285\n\
0-10000,35,0.5,3,1,0.558\n0-15000,40,0.52,4,1,0.553\n"
            .to_vec(),
    ];
    let mut tokens = CSV_TOKENS.to_vec();
    tokens.extend([
        "0-",
        "range_m",
        "count",
        "paper",
        "-1",
        "18446744073709551616",
    ]);
    Campaign::new("table1.csv", seeds)
        .dictionary(&tokens)
        .run(|input| parse_table1(&String::from_utf8_lossy(input), Path::new("table1.csv")))
        .assert_clean();
}

#[test]
fn fuzz_scene_json() {
    let seeds = vec![
        br#"{"crs": "EPSG:2154", "origin": [628000.123, 6848000.456, 172.5], "triangles": 5,
"vertices": 9, "objects": {"total": 3, "terrain": 1, "buildings": 1, "added": 1},
"simplification": {"max_error_m": 0.5, "max_pixel_error": 0.75, "measured_max_error_m": 0.49},
"repaired": [{"feature_id": "BATIMENT0001", "note": "closed ring"}],
"skipped": [{"feature_id": "BATIMENT0007", "reason": "no area"}],
"dtm": {"source": "dtm.tif", "width": 400, "height": 400, "cell_size": [5, 5],
        "reprojected": false, "vertical_warning": null},
"buildings": {"source": "buildings.gpkg", "read": 120, "built": 118}, "extra": {"ignored": true}}"#
            .to_vec(),
        br#"{"crs": "EPSG:2154", "origin": [0, 0, 0], "triangles": 0, "vertices": 0,
"objects": {"total": 1, "terrain": 1, "buildings": 0, "added": 0},
"simplification": {"max_error_m": 1, "max_pixel_error": null, "measured_max_error_m": 0}}"#
            .to_vec(),
    ];
    Campaign::new("scene.json", seeds)
        .dictionary(&[
            "\"crs\"",
            "\"origin\"",
            "\"triangles\"",
            "\"vertices\"",
            "\"objects\"",
            "\"simplification\"",
            "\"dtm\"",
            "\"buildings\"",
            "\"source\"",
            "\"cell_size\"",
            "null",
            "[]",
            "{}",
            ",",
            ":",
        ])
        .run(|input| {
            parse_json::<SceneSummary>(&String::from_utf8_lossy(input), Path::new("scene.json"))
        })
        .assert_clean();
}
