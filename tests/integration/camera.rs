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
