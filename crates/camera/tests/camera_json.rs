//! camera.json reading, writing and error reporting.

use std::fs;

use sitecast_camera::nalgebra::{Matrix3, Point3};
use sitecast_camera::{CameraFile, CameraFileError, CameraModel, Distortion, GeoPose, Pose};

fn sample() -> CameraFile {
    let model = CameraModel::new(
        [1920, 1080],
        1234.5678901234567,
        1234.9876543210987,
        0.1 + 0.2 + 959.0,
        539.5000000000001,
        1e-7,
        Distortion::from_array([-0.123456789012345, 0.01, 1.0 / 3.0, -2e-5, 1e-300]),
    )
    .unwrap();
    let pose = Pose::from_yaw_pitch_roll_deg(
        37.123456789,
        -3.3,
        0.7,
        Point3::new(650_123.456789, 6_860_987.654321, 151.25),
    );
    let extra = serde_json::json!({
        "calibration": { "rms_px": 0.31, "views": [1, 2, 3], "note": "ok" },
        "sitecast_version": "0.1.0"
    });
    CameraFile {
        model,
        pose: Some(GeoPose {
            crs: "EPSG:2154".into(),
            vertical_reference: Some("EPSG:5720 (NGF-IGN69)".into()),
            pose,
        }),
        extra: extra.as_object().unwrap().clone(),
    }
}

/// A valid camera.json whose keys can be replaced to build malformed variants.
fn base_json() -> serde_json::Value {
    serde_json::json!({
        "image_size": [1920, 1080],
        "camera_matrix": [[1000.0, 0.0, 959.5], [0.0, 1000.0, 539.5], [0.0, 0.0, 1.0]],
        "dist_coeffs": [-0.1, 0.01, 0.0, 0.0, 0.0],
        "pose": {
            "crs": "EPSG:2154",
            "position": [650000.0, 6860000.0, 150.0],
            "rotation_world_to_camera": [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]
        }
    })
}

fn with(path: &[&str], value: serde_json::Value) -> String {
    let mut doc = base_json();
    let (last, parents) = path.split_last().unwrap();
    let mut node = &mut doc;
    for p in parents {
        node = node.get_mut(*p).unwrap();
    }
    let obj = node.as_object_mut().unwrap();
    obj.insert((*last).to_owned(), value);
    doc.to_string()
}

fn without(path: &[&str]) -> String {
    let mut doc = base_json();
    let (last, parents) = path.split_last().unwrap();
    let mut node = &mut doc;
    for p in parents {
        node = node.get_mut(*p).unwrap();
    }
    node.as_object_mut().unwrap().remove(*last);
    doc.to_string()
}

#[test]
fn base_document_is_valid() {
    let file = CameraFile::from_json_str(&base_json().to_string(), "cam.json").unwrap();
    let geo = file.pose.unwrap();
    assert_eq!(geo.crs, "EPSG:2154");
    assert_eq!(geo.vertical_reference, None);
    assert_eq!(geo.pose.yaw_pitch_roll_deg(), [0.0, 0.0, 0.0]);
    assert_eq!(file.model.distortion().k1, -0.1);
    assert!(file.extra.is_empty());
}

#[test]
fn round_trip_through_disk_is_bit_exact() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("camera.json");
    let original = sample();
    original.write_json(&path).unwrap();
    let back = CameraFile::read_json(&path).unwrap();
    assert_eq!(back, original);
    let (a, b) = (original.model.distortion(), back.model.distortion());
    for (x, y) in a.to_array().iter().zip(b.to_array()) {
        assert_eq!(x.to_bits(), y.to_bits());
    }
    let (pa, pb) = (original.pose.as_ref().unwrap(), back.pose.as_ref().unwrap());
    for (x, y) in pa
        .pose
        .rotation_world_to_camera()
        .matrix()
        .iter()
        .zip(pb.pose.rotation_world_to_camera().matrix().iter())
    {
        assert_eq!(x.to_bits(), y.to_bits());
    }
    assert_eq!(pa.pose.centre(), pb.pose.centre());
    // Writing again gives the same text.
    assert_eq!(fs::read_to_string(&path).unwrap(), back.to_json_string());
    // `read` dispatches on the extension, case-insensitively.
    let upper = dir.path().join("CAMERA.JSON");
    original.write(&upper).unwrap();
    assert_eq!(CameraFile::read(&upper).unwrap(), original);
}

#[test]
fn written_layout_is_pretty_and_ordered() {
    let text = sample().to_json_string();
    let pos = |k: &str| text.find(&format!("\"{k}\"")).unwrap();
    assert!(pos("image_size") < pos("camera_matrix"));
    assert!(pos("camera_matrix") < pos("dist_coeffs"));
    assert!(pos("dist_coeffs") < pos("pose"));
    assert!(pos("pose") < pos("calibration"));
    assert!(text.contains("  \"image_size\": [1920, 1080],\n"));
    assert!(text.contains("\"yaw_pitch_roll_deg\": ["));
    // Valid JSON with the documented shape.
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["camera_matrix"].as_array().unwrap().len(), 3);
    assert_eq!(v["pose"]["crs"], "EPSG:2154");
}

#[test]
fn extra_keys_are_preserved() {
    let mut doc = base_json();
    doc["calibration"] = serde_json::json!({"rms_px": 0.25, "per_view": [0.2, 0.3]});
    doc["sitecast_version"] = "9.9".into();
    doc["z_tool"] = serde_json::json!([1, {"a": null}]);
    let file = CameraFile::from_json_str(&doc.to_string(), "cam.json").unwrap();
    assert_eq!(file.extra.len(), 3);
    assert_eq!(file.extra["calibration"]["rms_px"], 0.25);
    let text = file.to_json_string();
    let reread: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(reread["calibration"], doc["calibration"]);
    assert_eq!(reread["sitecast_version"], "9.9");
    assert_eq!(reread["z_tool"], doc["z_tool"]);
    // Extra entries can never shadow the typed fields.
    let mut shadow = file.clone();
    shadow
        .extra
        .insert("image_size".into(), serde_json::json!([1, 1]));
    let back = CameraFile::from_json_str(&shadow.to_json_string(), "cam.json").unwrap();
    assert_eq!(back.model.image_size(), [1920, 1080]);
}

#[test]
fn yaw_pitch_roll_and_rotation() {
    let rotation_of = |ypr: [f64; 3]| {
        let p = Pose::from_yaw_pitch_roll_deg(ypr[0], ypr[1], ypr[2], Point3::origin());
        let m = p.rotation_world_to_camera().matrix();
        serde_json::json!([
            [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
            [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
            [m[(2, 0)], m[(2, 1)], m[(2, 2)]]
        ])
    };
    // Agreement within 1e-4°: the matrix wins.
    let text = with(
        &["pose", "yaw_pitch_roll_deg"],
        serde_json::json!([10.00005, 5.0, 1.0]),
    );
    let text = text.replace(
        &base_json()["pose"]["rotation_world_to_camera"].to_string(),
        &rotation_of([10.0, 5.0, 1.0]).to_string(),
    );
    let file = CameraFile::from_json_str(&text, "cam.json").unwrap();
    let [y, p, r] = file.pose.unwrap().pose.yaw_pitch_roll_deg();
    assert!((y - 10.0).abs() < 1e-9 && (p - 5.0).abs() < 1e-9 && (r - 1.0).abs() < 1e-9);

    // Disagreement: rejected, naming the key and what to fix.
    let text = with(
        &["pose", "yaw_pitch_roll_deg"],
        serde_json::json!([10.0, 5.0, 1.0]),
    );
    let err = CameraFile::from_json_str(&text, "cam.json")
        .unwrap_err()
        .to_string();
    assert!(
        err.starts_with("camera.json 'cam.json': key \"pose.yaw_pitch_roll_deg\": disagrees"),
        "{err}"
    );
    assert!(err.contains("fix or remove yaw_pitch_roll_deg"), "{err}");

    // Angles alone build the rotation.
    let mut doc = base_json();
    let pose = doc["pose"].as_object_mut().unwrap();
    pose.remove("rotation_world_to_camera");
    pose.insert(
        "yaw_pitch_roll_deg".into(),
        serde_json::json!([90.0, 0.0, 0.0]),
    );
    let file = CameraFile::from_json_str(&doc.to_string(), "cam.json").unwrap();
    let axis = file.pose.unwrap().pose.optical_axis_world();
    assert!((axis - sitecast_camera::nalgebra::Vector3::x()).norm() < 1e-15);
}

#[test]
fn malformed_inputs_name_file_and_key() {
    use serde_json::json;
    let non_orthonormal = json!([[1.0, 0.1, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]);
    let reflection = json!([[-1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]);
    let cases: Vec<(String, &str, &str)> = vec![
        (without(&["camera_matrix"]), "camera_matrix", "missing"),
        (without(&["image_size"]), "image_size", "missing"),
        (without(&["dist_coeffs"]), "dist_coeffs", "missing"),
        (
            with(&["camera_matrix"], json!([[1000.0, 0.0, 959.5], [0.0, 1000.0, 539.5]])),
            "camera_matrix",
            "expected 3 rows of 3 numbers, got 2 rows",
        ),
        (
            with(&["camera_matrix"], json!([[1000.0, 0.0], [0.0, 1000.0, 539.5], [0.0, 0.0, 1.0]])),
            "camera_matrix",
            "row 0 is an array of 2 entries",
        ),
        (
            with(&["camera_matrix"], json!([["NaN", 0.0, 959.5], [0.0, 1000.0, 539.5], [0.0, 0.0, 1.0]])),
            "camera_matrix",
            "row 0, column 0: expected a number, got the string \"NaN\"",
        ),
        (
            with(&["camera_matrix"], json!([[-1000.0, 0.0, 959.5], [0.0, 1000.0, 539.5], [0.0, 0.0, 1.0]])),
            "camera_matrix",
            "fx = -1000",
        ),
        (
            with(&["camera_matrix"], json!([[1000.0, 0.0, 959.5], [0.0, 1000.0, 539.5], [0.0, 0.0, 2.0]])),
            "camera_matrix",
            "K[2][2] = 2, expected 1",
        ),
        (with(&["dist_coeffs"], json!([-0.1, null, 0.0, 0.0, 0.0])), "dist_coeffs", "entry 1: expected a number, got null"),
        (
            with(&["dist_coeffs"], json!([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])),
            "dist_coeffs",
            "only the 5-coefficient model k1,k2,p1,p2,k3 is supported (4 coefficients are read as k3 = 0); got 8",
        ),
        (with(&["dist_coeffs"], json!("none")), "dist_coeffs", "expected an array"),
        (with(&["image_size"], json!([0, 1080])), "image_size", "positive integers"),
        (with(&["image_size"], json!([1920.5, 1080])), "image_size", "positive integers"),
        (with(&["image_size"], json!([1920])), "image_size", "got [1920]"),
        (with(&["pose"], json!("north")), "pose", "expected an object"),
        (without(&["pose", "crs"]), "pose.crs", "non-empty string"),
        (with(&["pose", "crs"], json!(2154)), "pose.crs", "got the number 2154"),
        (with(&["pose", "vertical_reference"], json!(5720)), "pose.vertical_reference", "expected a string"),
        (with(&["pose", "position"], json!([1.0, 2.0])), "pose.position", "[x, y, z]"),
        (without(&["pose", "position"]), "pose.position", "missing"),
        (with(&["pose", "position"], json!([1.0, "2", 3.0])), "pose.position", "entry 1"),
        (with(&["pose", "heading"], json!(3.0)), "pose.heading", "unknown key in pose"),
        (
            with(&["pose", "rotation_world_to_camera"], non_orthonormal),
            "pose.rotation_world_to_camera",
            "not orthonormal",
        ),
        (
            with(&["pose", "rotation_world_to_camera"], reflection),
            "pose.rotation_world_to_camera",
            "reflection",
        ),
        (
            with(&["pose", "rotation_world_to_camera"], json!([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, null]])),
            "pose.rotation_world_to_camera",
            "row 2, column 2: expected a number, got null",
        ),
        (without(&["pose", "rotation_world_to_camera"]), "pose.rotation_world_to_camera", "missing"),
        (
            {
                let t = without(&["pose", "rotation_world_to_camera"]);
                let mut v: serde_json::Value = serde_json::from_str(&t).unwrap();
                v["pose"]["yaw_pitch_roll_deg"] = json!([0.0, 95.0, 0.0]);
                v.to_string()
            },
            "pose.yaw_pitch_roll_deg",
            "pitch 95 is outside [-90, 90]",
        ),
        ("[1, 2]".to_owned(), "(document)", "expected a JSON object"),
    ];
    for (text, key, detail) in cases {
        let err = CameraFile::from_json_str(&text, "cam.json").unwrap_err();
        assert!(matches!(err, CameraFileError::Invalid { .. }), "{err:?}");
        let msg = err.to_string();
        let prefix = format!("camera.json 'cam.json': key \"{key}\": ");
        assert!(
            msg.starts_with(&prefix),
            "expected prefix {prefix:?} in {msg:?}"
        );
        assert!(msg.contains(detail), "expected {detail:?} in {msg:?}");
    }
}

#[test]
fn syntax_errors_name_file_and_location() {
    let err = CameraFile::from_json_str("{\n  \"image_size\": [1920,\n", "cam.json").unwrap_err();
    match &err {
        CameraFileError::Syntax { line, .. } => assert_eq!(*line, 3),
        other => panic!("{other:?}"),
    }
    let msg = err.to_string();
    assert!(
        msg.starts_with("camera.json 'cam.json': invalid JSON:"),
        "{msg}"
    );
    assert!(msg.contains("line 3"), "{msg}");
    // JSON has no NaN literal.
    assert!(CameraFile::from_json_str("{\"image_size\": NaN}", "cam.json").is_err());
}

#[test]
fn read_errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.json");
    let msg = CameraFile::read(&missing).unwrap_err().to_string();
    assert!(
        msg.starts_with("cannot read camera file '") && msg.contains("nope.json"),
        "{msg}"
    );
    let txt = dir.path().join("camera.txt");
    let err = CameraFile::read(&txt).unwrap_err();
    assert!(matches!(err, CameraFileError::UnknownExtension { .. }));
    let msg = err.to_string();
    assert!(
        msg.contains("camera.txt") && msg.contains(".json") && msg.contains(".yaml"),
        "{msg}"
    );
    assert!(sample().write(&txt).is_err());
    assert!(!txt.exists());
    // The file name appears in content errors from disk too.
    let bad = dir.path().join("bad.json");
    fs::write(&bad, without(&["camera_matrix"])).unwrap();
    let msg = CameraFile::read(&bad).unwrap_err().to_string();
    assert!(
        msg.contains("bad.json") && msg.contains("\"camera_matrix\""),
        "{msg}"
    );
}

#[test]
fn atomic_write_into_missing_directory_fails_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let target = dir.path().join("no_such_dir").join("camera.json");
    let err = sample().write_json(&target).unwrap_err();
    assert!(matches!(err, CameraFileError::Write { .. }), "{err:?}");
    assert!(err.to_string().contains("no_such_dir"));
    assert!(!target.exists());
    assert!(!dir.path().join("no_such_dir").exists());
    assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 0);
}

#[test]
fn atomic_write_replaces_existing_file() {
    let dir = tempfile::tempdir().unwrap();
    let target = dir.path().join("camera.json");
    fs::write(&target, "old contents").unwrap();
    let file = sample();
    file.write_json(&target).unwrap();
    assert_eq!(CameraFile::read_json(&target).unwrap(), file);
    // Only the target remains: the temporary file was renamed, not left behind.
    let names: Vec<_> = fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, vec![std::ffi::OsString::from("camera.json")]);
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = fs::metadata(&target).unwrap().permissions().mode();
        assert_ne!(
            mode & 0o044,
            0,
            "readable by others like the file it replaced"
        );
    }
}

#[test]
fn pose_matrix_from_file_is_reorthonormalised() {
    // Six decimals, as a hand-edited file would have: within 1e-6 but not exact.
    let r = Pose::from_yaw_pitch_roll_deg(33.0, 2.0, 0.0, Point3::origin());
    let m = r
        .rotation_world_to_camera()
        .matrix()
        .map(|x| (x * 1e6).round() / 1e6);
    let rows: Vec<Vec<f64>> = (0..3)
        .map(|i| (0..3).map(|j| m[(i, j)]).collect())
        .collect();
    let text = with(
        &["pose", "rotation_world_to_camera"],
        serde_json::json!(rows),
    );
    let file = CameraFile::from_json_str(&text, "cam.json").unwrap();
    let got = *file.pose.unwrap().pose.rotation_world_to_camera().matrix();
    assert!((got.transpose() * got - Matrix3::identity()).amax() < 1e-14);
}
