//! `sitecast calibrate` end to end, on synthetic views of the fixture's true camera.

use std::path::{Path, PathBuf};

use crate::util::*;

/// Synthetic views of the fixture camera written into `dir`; returns views.json and the true
/// camera (extracted from truth.json).
fn synthetic_views(dir: &Path, extra: &[&str]) -> (PathBuf, PathBuf) {
    let camera = fixtures().join("site-small").join("camera.json");
    let out = dir.join("views");
    let mut args: Vec<std::ffi::OsString> = vec![
        "synth".into(),
        "views".into(),
        "--camera".into(),
        camera.into(),
        "--out".into(),
        out.clone().into(),
        "-q".into(),
    ];
    args.extend(extra.iter().map(Into::into));
    let refs: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
    assert_success(&run(&refs));
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("truth.json")).unwrap()).unwrap();
    let truth_camera = dir.join("truth_camera.json");
    std::fs::write(&truth_camera, truth["camera"].to_string()).unwrap();
    (out.join("views.json"), truth_camera)
}

fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Registration RMS in pixels at each distance, from `sitecast camera compare`.
fn registration(truth: &Path, estimate: &Path) -> Vec<(f64, f64)> {
    let out = sitecast!("camera", "compare", truth, estimate);
    assert_success(&out);
    stdout(&out)
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            (f[0], f[1])
        })
        .collect()
}

#[test]
fn issue3_calibrate_all_georeferences_the_camera() {
    let dir = tempfile::tempdir().unwrap();
    let (views, truth) = synthetic_views(dir.path(), &["--outliers", "4"]);
    let camera = dir.path().join("camera.json");
    let report = dir.path().join("report");
    let out = sitecast!(
        "calibrate",
        "all",
        &views,
        "--crs",
        "EPSG:2154",
        "--out",
        &camera,
        "--report",
        &report
    );
    assert_success(&out);
    assert!(
        stdout(&out).contains("4 corners rejected"),
        "{}",
        stdout(&out)
    );

    let written = read_json(&camera);
    let calibration = &written["calibration"];
    assert!(calibration["command"]
        .as_str()
        .unwrap()
        .contains("calibrate all"));
    assert!(calibration["intrinsics"]["rms_px"].as_f64().unwrap() < 0.35);
    assert_eq!(
        calibration["intrinsics"]["rejected_corners"]
            .as_array()
            .unwrap()
            .len(),
        4
    );
    assert!(
        calibration["intrinsics"]["parameters"]["fx"]["std"]
            .as_f64()
            .unwrap()
            > 0.0
    );
    let truth_json = read_json(&truth);
    let (p, q) = (
        &written["pose"]["position"],
        &truth_json["pose"]["position"],
    );
    let centre_error = (0..3)
        .map(|k| (p[k].as_f64().unwrap() - q[k].as_f64().unwrap()).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(
        centre_error < 0.05,
        "camera centre {centre_error} m from truth"
    );
    for (distance, rms) in registration(&truth, &camera) {
        // The fixture camera (1280×720, 60° field of view) with 35 views at 6–28 m.
        assert!(rms < 3.0, "registration {rms} px at {distance} m");
    }
    for name in [
        "report.json",
        "residuals.png",
        "per_view.png",
        "antenna_residuals.png",
    ] {
        assert!(report.join(name).is_file(), "{name}");
    }
    assert_eq!(read_json(&report.join("report.json")), *calibration);
}

#[test]
fn issue3_intrinsics_then_georef_matches_the_one_step_route() {
    let dir = tempfile::tempdir().unwrap();
    let (views, truth) = synthetic_views(dir.path(), &["--views", "20", "--seed", "4"]);
    let intrinsics = dir.path().join("intrinsics.json");
    assert_success(&sitecast!(
        "calibrate",
        "intrinsics",
        &views,
        "--out",
        &intrinsics,
        "--fix-k3"
    ));
    let written = read_json(&intrinsics);
    assert!(written.get("pose").is_none());
    assert_eq!(written["dist_coeffs"][4], 0.0, "--fix-k3 keeps k3 at 0");
    let posed = dir.path().join("posed.json");
    let out = sitecast!(
        "calibrate",
        "georef",
        &views,
        "--camera",
        &intrinsics,
        "--crs",
        "EPSG:2154",
        "--out",
        &posed
    );
    assert_success(&out);
    let posed_json = read_json(&posed);
    assert_eq!(
        posed_json["dist_coeffs"][4], 0.0,
        "k3 stays fixed in the joint adjustment"
    );
    assert!(posed_json["calibration"]["intrinsics"]["method"]
        .as_str()
        .unwrap()
        .contains("held fixed"));
    for (distance, rms) in registration(&truth, &posed) {
        assert!(rms < 3.0, "registration {rms} px at {distance} m");
    }
}

#[test]
fn issue3_pnp_from_ground_control_points() {
    let dir = tempfile::tempdir().unwrap();
    // GCPs: world points along the true camera's rays at known distances.
    let truth_path = fixtures().join("site-small").join("camera.json");
    let truth = sitecast_camera::CameraFile::read_json(&truth_path).unwrap();
    let pose = &truth.pose.as_ref().unwrap().pose;
    let mut csv = String::from("u,v,x,y,z\n");
    for (k, (u, v, d)) in [
        (100.0, 600.0, 40.0),
        (640.0, 650.0, 30.0),
        (1180.0, 620.0, 45.0),
        (200.0, 400.0, 300.0),
        (1000.0, 380.0, 250.0),
        (640.0, 300.0, 800.0),
        (320.0, 200.0, 150.0),
        (960.0, 150.0, 120.0),
        (50.0, 50.0, 90.0),
        (1230.0, 680.0, 60.0),
    ]
    .into_iter()
    .enumerate()
    {
        let ray = truth.model.unproject(&nalgebra::Point2::new(u, v)).unwrap();
        let world = pose.camera_to_world(&(ray.into_inner() * d));
        // Three gross blunders among the ten.
        let (du, dv) = if k % 4 == 1 {
            (25.0, -18.0)
        } else {
            (0.0, 0.0)
        };
        csv += &format!(
            "{},{},{},{},{}\n",
            u + du,
            v + dv,
            world.x,
            world.y,
            world.z
        );
    }
    let gcps = dir.path().join("gcps.csv");
    std::fs::write(&gcps, csv).unwrap();
    let camera = dir.path().join("camera.json");
    let report = dir.path().join("report");
    let out = sitecast!(
        "calibrate",
        "pnp",
        &gcps,
        "--camera",
        &truth_path,
        "--crs",
        "EPSG:2154",
        "--out",
        &camera,
        "--report",
        &report
    );
    assert_success(&out);
    assert_eq!(
        stdout(&out).matches("outlier GCP").count(),
        3,
        "{}",
        stdout(&out)
    );
    for (distance, rms) in registration(&truth_path, &camera) {
        assert!(rms < 0.01, "noise-free inliers: {rms} px at {distance} m");
    }
    assert!(report.join("gcp_residuals.png").is_file());
}

#[test]
fn issue3_detect_finds_the_board_in_rendered_photos() {
    let dir = tempfile::tempdir().unwrap();
    let (views, _) = synthetic_views(dir.path(), &["--views", "4", "--images"]);
    let images: Vec<PathBuf> = (1..=4)
        .map(|i| dir.path().join("views").join(format!("img_{i:04}.png")))
        .collect();
    let blank = dir.path().join("blank.png");
    image::GrayImage::from_pixel(1280, 720, image::Luma([128u8]))
        .save(&blank)
        .unwrap();
    let detected = dir.path().join("detected").join("views.json");
    std::fs::create_dir_all(detected.parent().unwrap()).unwrap();
    let mut args: Vec<std::ffi::OsString> = vec!["calibrate".into(), "detect".into()];
    args.extend(images.iter().map(|p| p.clone().into_os_string()));
    args.push(blank.clone().into_os_string());
    for a in [
        "--inner-corners",
        "8x6",
        "--square-size",
        "0.15",
        "--antenna-offset",
        "0.6,-0.25,-0.05",
        "--out",
    ] {
        args.push(a.into());
    }
    args.push(detected.clone().into_os_string());
    let refs: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
    let out = run(&refs);
    assert_success(&out);
    assert!(
        stderr(&out).contains("blank.png"),
        "the failed image is named: {}",
        stderr(&out)
    );
    assert!(stdout(&out).contains("found in 4 of 5"), "{}", stdout(&out));

    let found = sitecast_calib::views::ViewsFile::read(&detected).unwrap();
    let truth = sitecast_calib::views::ViewsFile::read(&views).unwrap();
    let mut sq = 0.0;
    let mut n = 0;
    for (a, b) in found.views.iter().zip(&truth.views) {
        for (p, q) in a.corners.iter().zip(&b.corners) {
            sq += (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2);
            n += 1;
        }
    }
    // views.json holds the noisy synthetic corners (0.2 px per axis): the detections agree
    // with them to the noise plus the detector's own < 0.1 px.
    let rms = (sq / n as f64).sqrt();
    assert!(rms < 0.45, "detected vs synthetic corners: {rms} px RMS");
    assert!(Path::new(
        &detected
            .parent()
            .unwrap()
            .join(found.views[0].image.as_ref().unwrap())
    )
    .is_file());
}

#[test]
fn issue3_bad_calibration_inputs_exit_2_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let (views, _) = synthetic_views(dir.path(), &["--views", "12"]);
    let text = std::fs::read_to_string(&views).unwrap();
    let mut value: serde_json::Value = serde_json::from_str(&text).unwrap();
    let out = dir.path().join("out");
    std::fs::create_dir(&out).unwrap();
    let camera = out.join("camera.json");

    let wrong_count = dir.path().join("wrong_count.json");
    let mut v = value.clone();
    v["views"][2]["corners"].as_array_mut().unwrap().pop();
    std::fs::write(&wrong_count, v.to_string()).unwrap();
    let r = sitecast!("calibrate", "intrinsics", &wrong_count, "--out", &camera);
    assert_bad_input(&r);
    assert!(
        stderr(&r).contains("wrong_count.json") && stderr(&r).contains("47 corners"),
        "{}",
        stderr(&r)
    );

    let nan = dir.path().join("nan.json");
    std::fs::write(
        &nan,
        text.replacen("\"square_size\": 0.15", "\"square_size\": \"NaN\"", 1),
    )
    .unwrap();
    let r = sitecast!("calibrate", "intrinsics", &nan, "--out", &camera);
    assert_bad_input(&r);
    assert!(stderr(&r).contains("nan.json"), "{}", stderr(&r));

    let degenerate = dir.path().join("degenerate.json");
    let mut v = value.clone();
    let first = v["views"][0]["corners"].clone();
    for view in v["views"].as_array_mut().unwrap() {
        view["corners"] = first.clone();
    }
    std::fs::write(&degenerate, v.to_string()).unwrap();
    let r = sitecast!("calibrate", "intrinsics", &degenerate, "--out", &camera);
    assert_bad_input(&r);
    assert!(stderr(&r).contains("parallel"), "{}", stderr(&r));

    let two = dir.path().join("two.json");
    value["views"].as_array_mut().unwrap().truncate(2);
    std::fs::write(&two, value.to_string()).unwrap();
    let r = sitecast!("calibrate", "intrinsics", &two, "--out", &camera);
    assert_bad_input(&r);
    assert!(stderr(&r).contains("at least 3 views"), "{}", stderr(&r));

    let r = sitecast!(
        "calibrate",
        "all",
        &views,
        "--crs",
        "EPSG:999999",
        "--out",
        &camera
    );
    assert_bad_input(&r);
    assert!(stderr(&r).contains("EPSG:999999"), "{}", stderr(&r));

    let r = sitecast!(
        "calibrate",
        "all",
        &views,
        "--crs",
        "EPSG:2154",
        "--geoid-offset",
        "nan",
        "--out",
        &camera
    );
    assert_bad_input(&r);

    assert!(
        listing(&out).is_empty(),
        "nothing written: {:?}",
        listing(&out)
    );
}

#[test]
fn issue3_a_view_with_one_gross_outlier_keeps_its_other_corners() {
    // Seed 1 with three outliers puts a 29 px outlier in img_0033, whose biased pose once made
    // 26 of its corners look like outliers and the whole view was thrown away.
    let dir = tempfile::tempdir().unwrap();
    let (views, _) = synthetic_views(dir.path(), &["--outliers", "3"]);
    let camera = dir.path().join("camera.json");
    let out = sitecast!("calibrate", "intrinsics", &views, "--out", &camera);
    assert_success(&out);
    assert!(
        stdout(&out).contains("(0 views, 3 corners rejected)"),
        "{}",
        stdout(&out)
    );
}

/// The bundled site's views.json with `edit` applied, written into `dir`.
fn edited_site_views(dir: &Path, edit: impl FnOnce(&mut serde_json::Value)) -> PathBuf {
    let mut views = read_json(&site("calibration/views.json"));
    edit(&mut views);
    let path = dir.join("views.json");
    std::fs::write(&path, views.to_string()).unwrap();
    path
}

/// `calibrate all` of `views` into `dir`: the camera's yaw and the report.
fn calibrate_all_yaw(dir: &Path, views: &Path) -> (f64, serde_json::Value, String) {
    let camera = dir.join("camera.json");
    let report = dir.join("report");
    let out = sitecast!(
        "calibrate",
        "all",
        views,
        "--crs",
        "EPSG:2154",
        "--out",
        &camera,
        "--report",
        &report
    );
    assert_success(&out);
    let yaw = read_json(&camera)["pose"]["yaw_pitch_roll_deg"][0]
        .as_f64()
        .unwrap();
    (yaw, read_json(&report.join("report.json")), stdout(&out))
}

/// Issue 15, point 1: one GPS blunder turned the bundled camera (view 7's antenna 500 m east:
/// yaw 339.3° instead of 20.5°), an antenna 5 km off gave "RMS 0.0000 px" and null σ, and
/// the camera's own position 300 m off moved the solution 281 m. Each is now named, left out,
/// and the camera is the clean one.
#[test]
fn issue15_gps_blunders_are_named_and_cannot_turn_the_camera() {
    let dir = tempfile::tempdir().unwrap();
    let clean_dir = dir.path().join("clean");
    std::fs::create_dir_all(&clean_dir).unwrap();
    let clean_views = edited_site_views(&clean_dir, |_| {});
    let (clean_yaw, clean_report, _) = calibrate_all_yaw(&clean_dir, &clean_views);
    assert_eq!(clean_report["georef"]["gps_outliers"], 0);
    assert_eq!(clean_report["georef"]["camera_position_outlier"], false);
    // (label, the coordinate moved as a JSON pointer, by how much, what must be printed)
    let cases = [
        (
            "antenna 500 m",
            "/views/7/antenna/x",
            500.0,
            "GPS outlier img_0008",
        ),
        (
            "antenna 5 km",
            "/views/3/antenna/y",
            5000.0,
            "GPS outlier img_0004",
        ),
        (
            "camera 300 m",
            "/camera_position/x",
            300.0,
            "GPS outlier camera_position",
        ),
    ];
    for (label, pointer, delta, named) in cases {
        let case_dir = dir.path().join(label.replace(' ', "_"));
        std::fs::create_dir_all(&case_dir).unwrap();
        let views = edited_site_views(&case_dir, |v| {
            let value = v.pointer_mut(pointer).unwrap();
            *value = serde_json::json!(value.as_f64().unwrap() + delta);
        });
        let (yaw, report, printed) = calibrate_all_yaw(&case_dir, &views);
        // The clean camera's own σ(yaw) is ≈ 0.1°; the blunder's view or position left out
        // moves it by a fraction of that.
        assert!(
            (yaw - clean_yaw).abs() < 0.05,
            "{label}: yaw {yaw}° against {clean_yaw}° clean"
        );
        assert!(printed.contains(named), "{label}: {printed}");
        let georef = &report["georef"];
        let flagged = georef["gps_outliers"].as_u64().unwrap()
            + u64::from(georef["camera_position_outlier"].as_bool().unwrap());
        assert_eq!(flagged, 1, "{label}: {georef}");
        assert!(
            georef["position_std_m"][0].as_f64().unwrap() > 0.0,
            "{label}"
        );
    }
}

/// Issue 15, point 1: GPS positions that agree on no camera (every antenna kilometres off in
/// its own direction) are an error with exit status 2, never a written camera.
#[test]
fn issue15_gps_positions_that_agree_on_nothing_write_no_camera() {
    let dir = tempfile::tempdir().unwrap();
    let views = edited_site_views(dir.path(), |v| {
        for (k, view) in v["views"].as_array_mut().unwrap().iter_mut().enumerate() {
            let angle = k as f64 * 2.399_963; // the golden angle: every direction different
            let size = 500.0 + 150.0 * k as f64;
            for (axis, offset) in [("x", angle.cos()), ("y", angle.sin())] {
                let value = &mut view["antenna"][axis];
                *value = serde_json::json!(value.as_f64().unwrap() + size * offset);
            }
        }
    });
    let camera = dir.path().join("camera.json");
    let out = sitecast!(
        "calibrate",
        "all",
        &views,
        "--crs",
        "EPSG:2154",
        "--out",
        &camera
    );
    assert_bad_input(&out);
    assert!(
        stderr(&out).contains("antenna positions"),
        "{}",
        stderr(&out)
    );
    assert!(!camera.exists());
}

/// Issue 15, point 13: messages that named an internal type, left out the file, or gave the
/// wrong reason; and `-q`, which still printed the summary.
#[test]
fn issue15_calibration_messages_name_the_file_and_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let calibrate = |views: &Path, quiet: bool| {
        let camera = views.with_extension("camera.json");
        let mut args: Vec<&std::ffi::OsStr> = Vec::new();
        if quiet {
            args.push("-q".as_ref());
        }
        args.extend(
            ["calibrate", "all"]
                .iter()
                .map(|s| std::ffi::OsStr::new(*s)),
        );
        args.push(views.as_os_str());
        args.extend(
            ["--crs", "EPSG:2154", "--out"]
                .iter()
                .map(|s| std::ffi::OsStr::new(*s)),
        );
        args.push(camera.as_os_str());
        run(&args)
    };
    let edited = |name: &str, edit: &dyn Fn(&mut serde_json::Value)| {
        let case = dir.path().join(name);
        std::fs::create_dir_all(&case).unwrap();
        edited_site_views(&case, edit)
    };
    // A position of the wrong shape: what is expected, not the Rust type's name.
    let views = edited("shape", &|v| v["views"][2]["antenna"] = "here".into());
    let out = calibrate(&views, false);
    assert_bad_input(&out);
    let message = stderr(&out);
    assert!(
        message.contains(&views.display().to_string())
            && message.contains(r#"{"x", "y", "z"} in metres"#)
            && !message.contains("GpsPosition"),
        "{message}"
    );
    // A bad gps_crs: the views file is named.
    let views = edited("crs", &|v| v["gps_crs"] = "EPSG:abc".into());
    let out = calibrate(&views, false);
    assert_bad_input(&out);
    let message = stderr(&out);
    assert!(
        message.contains(&format!("views '{}'", views.display())) && message.contains("EPSG:abc"),
        "{message}"
    );
    // Repeated corners are said to be repeated, not "no target pose" or collinear.
    let views = edited("repeated", &|v| {
        let corners = v["views"][3]["corners"].as_array_mut().unwrap();
        let first = corners[0].clone();
        for c in corners.iter_mut() {
            *c = first.clone();
        }
    });
    let out = calibrate(&views, false);
    assert_success(&out);
    assert!(
        stderr(&out).contains("47 of its 48 image corners repeat another corner's position"),
        "{}",
        stderr(&out)
    );
    // -q: no summary, no warning; the camera is still written.
    let out = calibrate(&views, true);
    assert_success(&out);
    assert_eq!(stdout(&out), "");
    assert_eq!(stderr(&out), "");
    assert!(views.with_extension("camera.json").exists());
}
