use crate::util::*;

fn site_camera() -> std::path::PathBuf {
    fixtures().join("site-small").join("camera.json")
}

#[test]
fn issue2_camera_show_prints_intrinsics_and_pose() {
    let out = sitecast!("camera", "show", site_camera());
    assert_success(&out);
    let text = stdout(&out);
    assert!(text.contains("1280 × 720"), "{text}");
    assert!(text.contains("yaw 20.0000°"), "{text}");
    assert!(text.contains("NGF-IGN69"), "{text}");
}

#[test]
fn issue2_camera_convert_json_yaml_json_keeps_intrinsics() {
    let dir = tempfile::tempdir().unwrap();
    let yaml = dir.path().join("camera.yml");
    let json = dir.path().join("camera.json");
    let out = sitecast!("camera", "convert", site_camera(), "--out", &yaml);
    assert_success(&out);
    assert!(
        stderr(&out).contains("pose"),
        "the dropped pose is reported"
    );
    let text = std::fs::read_to_string(&yaml).unwrap();
    assert!(text.starts_with("%YAML:1.0"), "{text}");
    assert_success(&sitecast!("camera", "convert", &yaml, "--out", &json));

    let original: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(site_camera()).unwrap()).unwrap();
    let back: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for key in ["image_size", "camera_matrix", "dist_coeffs"] {
        assert_eq!(original[key], back[key], "{key}");
    }
    assert!(back.get("pose").is_none());
}

#[test]
fn issue2_bad_camera_file_exits_2_names_the_key_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.json");
    std::fs::write(
        &bad,
        r#"{"image_size": [640, 480], "camera_matrix": [[500, 0, 320], [0, 500, 240]],
            "dist_coeffs": [0, 0, 0, 0, 0]}"#,
    )
    .unwrap();
    let target = dir.path().join("out.yml");
    let out = sitecast!("camera", "convert", &bad, "--out", &target);
    assert_bad_input(&out);
    let message = stderr(&out);
    assert!(
        message.contains("bad.json") && message.contains("camera_matrix"),
        "{message}"
    );
    assert!(!target.exists());
    assert_eq!(listing(dir.path()), vec!["bad.json".to_string()]);

    let missing = sitecast!("camera", "show", dir.path().join("missing.json"));
    assert_bad_input(&missing);
    assert!(stderr(&missing).contains("missing.json"));
}

/// Issue 14: the highway benchmark's camera, derived once from its lane markings
/// (`scripts/highway_camera.py`), must keep putting the pixels of the three road lines seen in
/// its clear frame 2020-02-02 11:42 on ground lines 3.75 m apart (a two-lane carriageway).
/// Rays through two pixels of each line meet the road (height 0) at lateral offsets, across
/// the road's direction, that must differ by one lane: the fit's 1.3 px RMS at 30–100 m is
/// 2–8 cm, so 0.15 m is a regression, not noise.
#[test]
fn issue14_the_highway_camera_puts_the_lane_lines_a_lane_apart() {
    use sitecast_camera::file::CameraFile;
    let path = fixtures().join("highway").join("camera.json");
    let camera = CameraFile::read(&path).unwrap();
    let pose = &camera.pose.as_ref().expect("a posed camera").pose;
    let psi = camera.extra["calibration"]["road_direction_from_heading_deg"]
        .as_f64()
        .unwrap()
        .to_radians();
    let across = nalgebra::Vector3::new(-psi.cos(), psi.sin(), 0.0);
    let centre = pose.centre().coords;
    let lateral = |u: f64, v: f64| {
        let ray = camera
            .model
            .unproject(&nalgebra::Point2::new(u, v))
            .unwrap();
        let d = pose.ray_to_world(&ray.into_inner());
        assert!(d.z < 0.0, "pixel ({u}, {v}) looks above the horizon");
        let ground = centre + d * (-centre.z / d.z);
        (ground - centre).dot(&across)
    };
    // Two pixels of each line, found as its brightest pixels in that frame.
    let shoulder = [lateral(974.0, 953.0), lateral(1134.0, 826.0)];
    let lane = [lateral(810.0, 697.0), lateral(1330.0, 522.0)];
    let barrier = [lateral(200.0, 713.0), lateral(1000.0, 551.0)];
    for pair in [shoulder, lane, barrier] {
        assert!((pair[0] - pair[1]).abs() < 0.15, "{pair:?}: not one line");
    }
    let mean = |p: [f64; 2]| (p[0] + p[1]) / 2.0;
    for (inner, outer) in [(mean(shoulder), mean(lane)), (mean(lane), mean(barrier))] {
        assert!(
            (outer - inner - 3.75).abs() < 0.15,
            "lines {inner:.2} m and {outer:.2} m: not a lane apart"
        );
    }
}

/// Issue 15, point 13: a focal length of 1e308 was shown as a 309-digit number, in `camera
/// show` and in the error of a negative one.
#[test]
fn issue15_huge_numbers_are_shown_as_they_are_written() {
    let dir = tempfile::tempdir().unwrap();
    let mut camera = json(&site_camera());
    camera["camera_matrix"][0][0] = serde_json::json!(1e308);
    let huge = dir.path().join("huge.json");
    std::fs::write(&huge, camera.to_string()).unwrap();
    let out = sitecast!("camera", "show", &huge);
    assert_success(&out);
    assert!(stdout(&out).contains("fx 1.000e308 "), "{}", stdout(&out));
    camera["camera_matrix"][0][0] = serde_json::json!(-1e308);
    let negative = dir.path().join("negative.json");
    std::fs::write(&negative, camera.to_string()).unwrap();
    let out = sitecast!("camera", "show", &negative);
    assert_bad_input(&out);
    assert!(
        stderr(&out).contains("fx = -1.000e308: focal lengths must be finite and > 0"),
        "{}",
        stderr(&out)
    );
}
