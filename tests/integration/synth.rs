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

/// Mean gradient magnitude of an 8-bit image over the pixels of `mask` (the paper's contrast
/// descriptor, before normalisation).
fn mean_gradient(grey: &[u8], mask: &[u8], width: usize) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for i in 0..grey.len() - width - 1 {
        if mask[i] == 255 && mask[i + 1] == 255 && mask[i + width] == 255 {
            let gx = f64::from(grey[i + 1]) - f64::from(grey[i]);
            let gy = f64::from(grey[i + width]) - f64::from(grey[i]);
            sum += gx.hypot(gy);
            n += 1;
        }
    }
    sum / n as f64
}

fn grey(path: &std::path::Path) -> (u32, u32, Vec<u8>) {
    let img = image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(img.color(), image::ColorType::L8, "{}", path.display());
    let (w, h) = (img.width(), img.height());
    (w, h, img.into_luma8().into_raw())
}

#[test]
fn issue6_synth_series_renders_clear_days_and_fog_with_truth() {
    let dir = tempfile::tempdir().unwrap();
    let site = fixtures().join("site-small");
    let out = dir.path().join("series");
    let run = sitecast!(
        "synth",
        "series",
        "--site",
        &site,
        "--out",
        &out,
        "--downscale",
        "4",
        "--days",
        "2",
        "--fog-images",
        "30"
    );
    assert_success(&run);
    assert!(
        stdout(&run).contains("30 fog and haze images"),
        "{}",
        stdout(&run)
    );
    assert_eq!(
        listing(&out),
        ["camera.json", "images", "index.csv", "truth"]
    );
    assert_eq!(
        listing(&out.join("truth")),
        [
            "albedo.tif",
            "depth.tif",
            "lambertian.png",
            "material.png",
            "normals.tif",
            "series.json"
        ]
    );

    // index.csv: the header, one row per image, ISO 8601 times with their offset.
    let index = std::fs::read_to_string(out.join("index.csv")).unwrap();
    let mut lines = index.lines();
    assert_eq!(
        lines.next(),
        Some("file,time,visibility_m,luminance_cd_m2,clear_sky")
    );
    let rows: Vec<Vec<String>> = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    let images = listing(&out.join("images"));
    assert_eq!(rows.len(), images.len());
    assert!(rows.len() > 110 && rows.len() < 140, "{}", rows.len());
    let mut previous = None;
    for row in &rows {
        assert_eq!(row.len(), 5, "{row:?}");
        assert!(out.join("images").join(&row[0]).is_file(), "{row:?}");
        assert!(row[1].ends_with("+01:00"), "{row:?}");
        let time = sitecast_visibility::parse_time(&row[1]).unwrap();
        assert!(previous.is_none_or(|p| p < time), "times in order");
        previous = Some(time);
        let v: f64 = row[2].parse().unwrap();
        let l: f64 = row[3].parse().unwrap();
        assert!(v >= 50.0 && l > 0.0, "{row:?}");
        assert!(row[4] == "0" || row[4] == "1");
    }
    let fog: Vec<&Vec<String>> = rows
        .iter()
        .filter(|r| r[2].parse::<f64>().unwrap() <= 20_000.0)
        .collect();
    assert_eq!(fog.len(), 30);
    assert!(fog.iter().all(|r| r[4] == "0"));
    let v = |r: &Vec<String>| r[2].parse::<f64>().unwrap();
    assert!(fog.iter().map(|r| v(r)).fold(f64::INFINITY, f64::min) < 100.0);
    assert!(fog.iter().map(|r| v(r)).fold(0.0, f64::max) > 10_000.0);
    assert!(rows.iter().filter(|r| r[4] == "1").count() > 60);

    // The reduced camera: 320×180, intrinsics scaled.
    let camera: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("camera.json")).unwrap()).unwrap();
    assert_eq!(camera["image_size"], serde_json::json!([320, 180]));
    let fx = camera["camera_matrix"][0][0].as_f64().unwrap();
    assert!((fx - 1108.5125168440816 / 4.0).abs() < 1e-9, "{fx}");
    assert_eq!(camera["pose"]["crs"], "EPSG:2154");

    // Truth: masks and rasters the size of the images; specular surfaces are not Lambertian.
    let (w, h, first) = grey(&out.join("images").join(&rows[0][0]));
    assert_eq!((w, h), (320, 180));
    let (_, _, lambertian) = grey(&out.join("truth/lambertian.png"));
    let (_, _, material) = grey(&out.join("truth/material.png"));
    assert!(lambertian.iter().all(|&v| v == 0 || v == 255));
    for (l, m) in lambertian.iter().zip(&material) {
        match m {
            2 | 3 | 4 | 8 => assert_eq!(*l, 255),
            0 | 1 | 5 | 6 | 7 => assert_eq!(*l, 0),
            other => panic!("material code {other}"),
        }
    }
    let windows = material.iter().filter(|&&m| m == 5).count();
    assert!(windows > 100, "{windows} window pixels");
    assert!(material.iter().filter(|&&m| m == 1).count() > 10_000);
    let info = tool("gdalinfo", &[out.join("truth/depth.tif").to_str().unwrap()]);
    assert!(
        info.contains("Size is 320, 180") && info.contains("Float32"),
        "{info}"
    );
    let info = tool(
        "gdalinfo",
        &[out.join("truth/normals.tif").to_str().unwrap()],
    );
    assert!(info.contains("Band 3"), "{info}");

    // series.json: one record per image; the sun moves and noon is brighter than dawn.
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("truth/series.json")).unwrap())
            .unwrap();
    let records = truth["images"].as_array().unwrap();
    assert_eq!(records.len(), rows.len());
    assert_eq!(truth["seed"], 1);
    assert!((truth["site"]["latitude_deg"].as_f64().unwrap() - 48.73).abs() < 0.05);
    let day0: Vec<&serde_json::Value> = records.iter().filter(|r| r["day"] == 0).collect();
    let elevation = |r: &serde_json::Value| r["sun_elevation_deg"].as_f64().unwrap();
    let noon = day0
        .iter()
        .max_by(|a, b| elevation(a).total_cmp(&elevation(b)))
        .unwrap();
    let dawn = day0[0];
    let number = |r: &serde_json::Value, k: &str| r[k].as_f64().unwrap();
    assert!(number(noon, "sun_azimuth_deg") > number(dawn, "sun_azimuth_deg") + 60.0);
    assert!(number(noon, "mean_luminance_cd_m2") > 5.0 * number(dawn, "mean_luminance_cd_m2"));
    assert!(number(noon, "signal_per_cd_m2") < 0.3 * number(dawn, "signal_per_cd_m2"));
    for (r, row) in records.iter().zip(&rows) {
        assert_eq!(r["file"], row[0].as_str());
        assert!((number(r, "visibility_m") - v(row)).abs() < 0.06);
        assert!(number(r, "l_inf_cd_m2") > 0.0 && number(r, "gain") >= 1.0);
    }

    // Contrast falls with visibility: the mean gradient over the Lambertian pixels of the
    // fog images grows with V (rank correlation).
    let mut pairs: Vec<(f64, f64)> = fog
        .iter()
        .map(|r| {
            let (_, _, g) = grey(&out.join("images").join(&r[0]));
            (v(r), mean_gradient(&g, &lambertian, w as usize))
        })
        .collect();
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let n = pairs.len();
    let mut by_gradient: Vec<usize> = (0..n).collect();
    by_gradient.sort_by(|&a, &b| pairs[a].1.total_cmp(&pairs[b].1));
    let mut rank = vec![0usize; n];
    for (r, &i) in by_gradient.iter().enumerate() {
        rank[i] = r;
    }
    let d2: f64 = (0..n).map(|i| (i as f64 - rank[i] as f64).powi(2)).sum();
    let spearman = 1.0 - 6.0 * d2 / (n as f64 * (n as f64 * n as f64 - 1.0));
    assert!(spearman > 0.9, "Spearman {spearman}: {pairs:?}");
    assert!(pairs[n - 1].1 > 3.0 * pairs[0].1, "{pairs:?}");
    let clear_gradient = mean_gradient(&first, &lambertian, w as usize);
    assert!(clear_gradient > pairs[0].1);

    // The same seed writes the same series.
    let again = dir.path().join("again");
    assert_success(&sitecast!(
        "synth",
        "series",
        "--site",
        &site,
        "--out",
        &again,
        "--downscale",
        "4",
        "--days",
        "2",
        "--fog-images",
        "30",
        "-q"
    ));
    assert!(
        std::fs::read(out.join("index.csv")).unwrap()
            == std::fs::read(again.join("index.csv")).unwrap()
    );
    for name in images.iter().step_by(17) {
        assert!(
            std::fs::read(out.join("images").join(name)).unwrap()
                == std::fs::read(again.join("images").join(name)).unwrap(),
            "{name} differs"
        );
    }
    for name in ["lambertian.png", "albedo.tif", "depth.tif", "material.png"] {
        assert!(
            std::fs::read(out.join("truth").join(name)).unwrap()
                == std::fs::read(again.join("truth").join(name)).unwrap(),
            "{name} differs"
        );
    }
}

#[test]
fn issue6_synth_series_refuses_bad_input_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let site = fixtures().join("site-small");
    let missing = sitecast!(
        "synth",
        "series",
        "--site",
        dir.path().join("none"),
        "--out",
        &out
    );
    assert_bad_input(&missing);
    assert!(stderr(&missing).contains("none"), "{}", stderr(&missing));
    assert!(!out.exists());
    for (option, value, message) in [
        ("--interval-min", "0", "interval"),
        ("--utc-offset", "CET", "UTC offset"),
        ("--start", "21/03/2026", "start date"),
        ("--downscale", "0", "downscale"),
        ("--min-sun-elevation", "-5", "sun elevation"),
    ] {
        let run = sitecast!("synth", "series", "--site", &site, "--out", &out, option, value);
        assert_bad_input(&run);
        assert!(stderr(&run).contains(message), "{option}: {}", stderr(&run));
        assert!(!out.exists(), "{option} wrote files");
    }
    let none = sitecast!(
        "synth",
        "series",
        "--site",
        &site,
        "--out",
        &out,
        "--days",
        "0",
        "--fog-images",
        "0"
    );
    assert_bad_input(&none);
    assert!(!out.exists());
}

#[test]
fn issue6_synth_series_accepts_a_meshed_scene() {
    let dir = tempfile::tempdir().unwrap();
    let site = fixtures().join("site-small");
    let scene = dir.path().join("scene");
    assert_success(&sitecast!(
        "mesh",
        "--dtm",
        site.join("dtm.tif"),
        "--buildings",
        site.join("buildings.gpkg"),
        "--camera",
        site.join("camera.json"),
        "--radius",
        "1900",
        "--out",
        &scene,
        "-q"
    ));
    let out = dir.path().join("series");
    let run = sitecast!(
        "synth",
        "series",
        "--site",
        &site,
        "--scene",
        &scene,
        "--out",
        &out,
        "--downscale",
        "8",
        "--days",
        "1",
        "--interval-min",
        "120",
        "--fog-images",
        "3",
        "--jpeg",
        "90"
    );
    assert_success(&run);
    let images = listing(&out.join("images"));
    assert!(
        images.len() >= 8 && images.iter().all(|n| n.ends_with(".jpg")),
        "{images:?}"
    );
    let (w, h, _) = grey(&out.join("images").join(&images[0]));
    assert_eq!((w, h), (160, 90));
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("truth/series.json")).unwrap())
            .unwrap();
    assert_eq!(
        truth["scene"]["source"].as_str(),
        Some(scene.display().to_string().as_str())
    );
}

/// Issue 15, point 5: `synth views --views 100000000` went past 4 GB with no check; the views'
/// memory is now estimated and refused beyond the budget before any is generated.
#[test]
fn issue15_synthetic_views_beyond_the_memory_budget_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("views");
    let views = |count: &str, budget: &str| {
        sitecast!(
            "synth",
            "views",
            "--camera",
            site("series/camera.json"),
            "--out",
            &out,
            "--views",
            count,
            "--max-memory",
            budget
        )
    };
    let refused = views("100000000", "8G");
    assert_bad_input(&refused);
    // 10⁸ views × 48 corners × 128 bytes.
    assert!(
        stderr(&refused).contains("100000000 synthetic views would need about 572.205 GiB"),
        "{}",
        stderr(&refused)
    );
    assert!(!out.exists());
    // The budget is what decides: 35 views fit in 1 MiB (210 KiB), 100 do not in 512 KiB
    // (600 KiB).
    assert_success(&views("35", "1M"));
    assert_bad_input(&views("100", "512K"));
}
