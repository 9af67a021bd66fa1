use crate::util::*;

#[test]
fn issue2_synth_site_writes_files_gdal_reads() {
    let dir = tempfile::tempdir().unwrap();
    let out = sitecast!("synth", "site", "--out", dir.path(), "--seed", "3");
    assert_success(&out);
    assert!(stdout(&out).contains("dtm.tif"), "{}", stdout(&out));

    let dtm = dir.path().join("dtm.tif");
    let info = tool("gdalinfo", &[dtm.to_str().unwrap()]);
    assert!(info.contains("Size is 800, 800"), "{info}");
    assert!(
        info.contains("RGF93 v1 / Lambert-93") || info.contains("Lambert-93"),
        "{info}"
    );
    assert!(info.contains("\"EPSG\",2154"), "{info}");
    assert!(info.contains("COMPRESSION=DEFLATE"), "{info}");
    assert!(info.contains("NoData Value=-9999"), "{info}");

    let gpkg = dir.path().join("buildings.gpkg");
    let layers = tool("ogrinfo", &["-ro", "-q", gpkg.to_str().unwrap()]);
    assert!(layers.contains("batiment"), "{layers}");
    let summary = tool(
        "ogrinfo",
        &["-ro", "-so", gpkg.to_str().unwrap(), "batiment"],
    );
    assert!(
        summary.contains("Multi Polygon") && summary.contains("3D"),
        "{summary}"
    );
    assert!(summary.contains("HAUTEUR: Real"), "{summary}");
    assert!(summary.contains("EPSG\",2154"), "{summary}");

    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("site.json")).unwrap())
            .unwrap();
    let count: usize = summary
        .lines()
        .find_map(|l| l.strip_prefix("Feature Count: "))
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    assert_eq!(count, manifest["buildings"].as_array().unwrap().len());

    let camera = sitecast!("camera", "show", dir.path().join("camera.json"));
    assert_success(&camera);
    assert!(stdout(&camera).contains("EPSG:2154"), "{}", stdout(&camera));
}

#[test]
fn issue2_synth_site_is_deterministic_and_matches_the_fixture() {
    let dir = tempfile::tempdir().unwrap();
    assert_success(&sitecast!(
        "synth",
        "site",
        "--out",
        dir.path(),
        "--seed",
        "1",
        "-q"
    ));
    let fixture = fixtures().join("site-small");
    for name in ["dtm.tif", "buildings.gpkg", "camera.json"] {
        let made = dir.path().join(name);
        let committed = fixture.join(name);
        if name == "buildings.gpkg" {
            // A GeoPackage records its creation time; compare its features instead.
            let dump = |p: &std::path::Path| tool("ogrinfo", &["-ro", "-al", p.to_str().unwrap()]);
            let strip = |s: String| {
                s.lines()
                    .filter(|l| !l.starts_with("INFO: Open of"))
                    .collect::<Vec<_>>()
                    .join("\n")
            };
            assert!(
                strip(dump(&made)) == strip(dump(&committed)),
                "buildings differ from fixtures/site-small: run `make fixtures` if the change is intended"
            );
        } else {
            assert!(
                std::fs::read(&made).unwrap() == std::fs::read(&committed).unwrap(),
                "{name} differs from fixtures/site-small: run `make fixtures` if the change is intended"
            );
        }
    }
}

#[test]
fn issue2_synth_site_into_a_file_path_fails_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("not-a-folder");
    std::fs::write(&file, "x").unwrap();
    let out = sitecast!("synth", "site", "--out", &file);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert!(stderr(&out).contains("not-a-folder"), "{}", stderr(&out));
}

#[test]
fn issue2_usage_errors_exit_2() {
    assert_bad_input(&sitecast!("synth", "site"));
    assert_bad_input(&sitecast!("synth", "site", "--out", "x", "--size", "huge"));
    let help = sitecast!("--help");
    assert_success(&help);
    assert!(stdout(&help).contains("synth"));
}
