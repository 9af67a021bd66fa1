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

#[test]
fn issue3_synth_views_writes_valid_views_json() {
    use sitecast_calib::views::{GpsPosition, ViewsFile};

    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("views");
    let camera = fixtures().join("site-small").join("camera.json");
    let run = sitecast!("synth", "views", "--camera", &camera, "--out", &out, "--views", "12");
    assert_success(&run);
    assert!(stdout(&run).contains("views.json"), "{}", stdout(&run));
    assert_eq!(listing(&out), ["truth.json", "views.json"]);

    let views = ViewsFile::read(&out.join("views.json")).unwrap();
    assert_eq!(views.image_size, [1280, 720]);
    assert_eq!(views.views.len(), 12);
    assert_eq!(views.target.corner_count(), 48);
    assert_eq!(views.gps_crs.as_deref(), Some("EPSG:2154"));
    assert_eq!(views.gps_sigma_m, Some(0.02));
    assert!(views.all_views_have_antennas());
    assert!(views.views.iter().all(|v| v.image.is_none()));
    // The camera stands at the fixture's position, give or take the GPS noise.
    let Some(GpsPosition::Projected { x, y, z }) = views.camera_position else {
        panic!("{:?}", views.camera_position);
    };
    assert!((x - 628000.0).abs() < 0.1 && (y - 6848000.0).abs() < 0.1 && (z - 172.0).abs() < 0.1);

    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("truth.json")).unwrap()).unwrap();
    assert_eq!(truth["views"].as_array().unwrap().len(), 12);
    assert!(truth["generator"]
        .as_str()
        .unwrap()
        .starts_with("sitecast synth views"));

    // The same seed writes the same file; EPSG:4979 on request.
    let again = dir.path().join("again");
    assert_success(&sitecast!(
        "synth", "views", "--camera", &camera, "--out", &again, "--views", "12", "-q"
    ));
    assert!(
        std::fs::read(out.join("views.json")).unwrap()
            == std::fs::read(again.join("views.json")).unwrap()
    );
    let geodetic = dir.path().join("geodetic");
    assert_success(&sitecast!(
        "synth",
        "views",
        "--camera",
        &camera,
        "--out",
        &geodetic,
        "--views",
        "5",
        "--geodetic-gps",
        "--geoid-offset",
        "44.6"
    ));
    let views = ViewsFile::read(&geodetic.join("views.json")).unwrap();
    assert_eq!(views.gps_crs.as_deref(), Some("EPSG:4979"));
    assert!(matches!(views.views[0].antenna, Some(GpsPosition::Geodetic { h, .. }) if h > 200.0));
}

#[test]
fn issue3_synth_views_refuses_bad_input_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let unposed = dir.path().join("unposed.json");
    let text = std::fs::read_to_string(fixtures().join("site-small").join("camera.json")).unwrap();
    let mut camera: serde_json::Value = serde_json::from_str(&text).unwrap();
    camera.as_object_mut().unwrap().remove("pose");
    std::fs::write(&unposed, camera.to_string()).unwrap();
    let out = dir.path().join("out");

    let run = sitecast!("synth", "views", "--camera", &unposed, "--out", &out);
    assert_bad_input(&run);
    assert!(
        stderr(&run).contains("unposed.json") && stderr(&run).contains("pose"),
        "{}",
        stderr(&run)
    );
    assert!(!out.exists());

    let posed = fixtures().join("site-small").join("camera.json");
    for (option, value, message) in [
        ("--noise", "-0.5", "noise"),
        ("--views", "2", "at least 3"),
        ("--gps-sigma", "0", "GPS noise"),
        ("--outliers", "40", "outliers"),
    ] {
        let run = sitecast!("synth", "views", "--camera", &posed, "--out", &out, option, value);
        assert_bad_input(&run);
        assert!(stderr(&run).contains(message), "{option}: {}", stderr(&run));
        assert!(!out.exists(), "{option} wrote files");
    }
    let missing = sitecast!(
        "synth",
        "views",
        "--camera",
        dir.path().join("none.json"),
        "--out",
        &out
    );
    assert_bad_input(&missing);
    assert!(!out.exists());
}
