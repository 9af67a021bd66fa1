//! Fuzzing campaign of site.toml (issue 15; `make fuzz` runs it with 10⁶ inputs, `make test`
//! with the default few thousand): [`Config::read`] on mutants of the bundled site's file and
//! of small ones, in a folder holding the inputs they name. It parses and checks only (no step
//! runs) and writes nothing: the folder must hold nothing else afterwards.

use sitecast_fuzzing::{Campaign, Scratch};

use super::Config;

/// The files and folders the seeds name, made empty in the campaign's folder.
const NAMED: [&str; 5] = [
    "site.toml",
    "calibration",
    "dtm.tif",
    "buildings.gpkg",
    "series",
];

#[test]
fn fuzz_site_toml() {
    let fixture = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/fixtures/site-small/site.toml"
    ))
    .unwrap();
    let seeds = vec![
        fixture,
        b"[site]\nname = \"s\"\ncrs = \"EPSG:2154\"\n\n[calibration]\ncamera = \"dtm.tif\"\n\
          gcps = \"dtm.tif\"\n\n[scene]\ndtm = \"dtm.tif\"\nplausible_heights = [-10.5, 900]\n\
          [[scene.meshes]]\npath = \"buildings.gpkg\"\nat = [628000.0, 6848000.0, 170.0]\n\n\
          [depth]\nsamples = 4\nmax_range = 2e4\n"
            .to_vec(),
    ];
    let scratch = Scratch::new();
    let dir = scratch.path();
    for folder in ["calibration", "series/images", "series/truth"] {
        std::fs::create_dir_all(dir.join(folder)).unwrap();
    }
    for file in [
        "calibration/views.json",
        "dtm.tif",
        "buildings.gpkg",
        "series/index.csv",
        "series/truth/lambertian.png",
    ] {
        std::fs::write(dir.join(file), b"").unwrap();
    }
    Campaign::new("site.toml", seeds)
        .dictionary(&[
            "[site]",
            "[calibration]",
            "[scene]",
            "[depth]",
            "[series]",
            "[lambertian]",
            "[visibility]",
            "[[scene.meshes]]",
            "name",
            "crs",
            "views",
            "images",
            "gps",
            "camera",
            "gcps",
            "dtm",
            "radius",
            "samples",
            "plausible_heights",
            "\"EPSG:4326\"",
            "\"EPSG:abc\"",
            "\"dtm.tif\"",
            "\"/\"",
            "\"..\"",
            " = ",
            "\"\"\"",
            "'''",
            "true",
            "[]",
            "{}",
            "\n",
            "#",
        ])
        .run(|input| {
            let path = scratch.write("site.toml", input);
            let result = Config::read(&path);
            scratch.assert_only(&NAMED);
            result
        })
        .assert_clean();
}
