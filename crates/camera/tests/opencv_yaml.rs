//! OpenCV FileStorage YAML reading and writing.

use std::fs;

use sitecast_camera::nalgebra::Point3;
use sitecast_camera::{CameraFile, CameraFileError, CameraModel, Distortion, GeoPose, Pose};

/// As `cv::FileStorage` writes it (multi-line data, OpenCV number formatting).
const OPENCV_SAMPLE: &str = "%YAML:1.0
---
image_width: 1920
image_height: 1080
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1.0000000000000000e+03, 0., 9.5950000000000000e+02, 0.,
       1.0000000000000000e+03, 5.3950000000000000e+02, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -1.0e-01, 1.0e-02, 0., 0., 0. ]
";

fn parse(text: &str) -> Result<CameraFile, CameraFileError> {
    CameraFile::from_opencv_yaml_str(text, "calib.yml")
}

fn error(text: &str) -> String {
    parse(text).unwrap_err().to_string()
}

#[test]
fn reads_the_opencv_sample() {
    let file = parse(OPENCV_SAMPLE).unwrap();
    let m = &file.model;
    assert_eq!(m.image_size(), [1920, 1080]);
    assert_eq!(
        (m.fx(), m.fy(), m.cx(), m.cy(), m.skew()),
        (1000.0, 1000.0, 959.5, 539.5, 0.0)
    );
    assert_eq!(m.distortion().to_array(), [-0.1, 0.01, 0.0, 0.0, 0.0]);
    assert_eq!(file.pose, None);
    assert!(file.extra.is_empty());
}

#[test]
fn reads_the_flow_form_comments_and_other_keys() {
    let text = "%YAML:1.0
# written by a calibration tool
---
calibration_time: \"Mon 01 Jan 2024 #1\"
nr_of_frames: 12
image_width: 640   # pixels
image_height: 480
flags: 0
camera_matrix: !!opencv-matrix {rows: 3, cols: 3, dt: d, data: [ 500., 0., 319.5,
    0., 505., 239.5, 0., 0., 1. ]}
distortion_coefficients: !!opencv-matrix { rows: 5, cols: 1, dt: f, data: [ 0.1, -0.2, 0.001, 0.002 ] }
extrinsic_parameters: !!opencv-matrix
   rows: 2
   cols: 6
   dt: d
   data: [ 1., 2., 3., 4., 5., 6.,
       7., 8., 9., 10., 11., 12. ]
avg_reprojection_error: 3.2e-01
...
";
    // rows 5 x cols 1 but 4 values: rejected.
    let msg = error(text);
    assert!(
        msg.starts_with("OpenCV YAML 'calib.yml': key \"distortion_coefficients\""),
        "{msg}"
    );
    assert!(
        msg.contains("needs 5 values, data has 4") && msg.contains("(line 11)"),
        "{msg}"
    );

    let text = text.replace("rows: 5, cols: 1", "rows: 4, cols: 1");
    let file = parse(&text).unwrap();
    let m = &file.model;
    assert_eq!(m.image_size(), [640, 480]);
    assert_eq!(
        (m.fx(), m.fy(), m.cx(), m.cy()),
        (500.0, 505.0, 319.5, 239.5)
    );
    assert_eq!(m.distortion().to_array(), [0.1, -0.2, 0.001, 0.002, 0.0]);
}

#[test]
fn image_size_alternatives() {
    let body = OPENCV_SAMPLE.replace("image_width: 1920\nimage_height: 1080\n", "");
    let file = parse(&format!("image_size: [ 1920, 1080 ]\n{body}")).unwrap();
    assert_eq!(file.model.image_size(), [1920, 1080]);
    let matrix = "image_size: !!opencv-matrix\n   rows: 1\n   cols: 2\n   dt: d\n   data: [ 1920., 1080. ]\n";
    assert_eq!(
        parse(&format!("{matrix}{body}"))
            .unwrap()
            .model
            .image_size(),
        [1920, 1080]
    );

    let msg = error(&body);
    assert!(
        msg.starts_with("OpenCV YAML 'calib.yml': key \"image_width\": missing"),
        "{msg}"
    );
    assert!(msg.contains("add image_width and image_height"), "{msg}");
    let msg = error(&format!("image_width: 1920\n{body}"));
    assert!(msg.contains("key \"image_height\": missing"), "{msg}");
    let msg = error(&OPENCV_SAMPLE.replace("image_width: 1920", "image_width: -3"));
    assert!(
        msg.contains("key \"image_width\": expected a positive integer"),
        "{msg}"
    );
    let msg = error(&format!("image_size: [1920]\n{}", OPENCV_SAMPLE));
    assert!(msg.contains("both given"), "{msg}");
}

#[test]
fn writes_the_opencv_layout() {
    let file = parse(OPENCV_SAMPLE).unwrap();
    let expected = "%YAML:1.0
---
image_width: 1920
image_height: 1080
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1000., 0., 9.5950000000000000e+02, 0., 1000.,
       5.3950000000000000e+02, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -1.0000000000000001e-01, 1.0000000000000000e-02, 0., 0., 0. ]
";
    assert_eq!(file.to_opencv_yaml_string(), expected);
}

#[test]
fn round_trip_is_bit_exact_and_drops_the_pose() {
    let model = CameraModel::new(
        [4000, 3000],
        2345.678901234567,
        2345.1234567890123,
        1999.4999999999998,
        1500.25,
        -0.0,
        Distortion::from_array([-0.2912345678901234, 0.1, 1e-5 / 3.0, -7.5e-300, 1e21]),
    )
    .unwrap();
    let file = CameraFile {
        model,
        pose: Some(GeoPose {
            crs: "EPSG:2154".into(),
            vertical_reference: None,
            pose: Pose::from_yaw_pitch_roll_deg(1.0, 2.0, 3.0, Point3::origin()),
        }),
        extra: serde_json::Map::new(),
    };
    let dir = tempfile::tempdir().unwrap();
    for name in ["calib.yml", "calib.YAML"] {
        let path = dir.path().join(name);
        file.write(&path).unwrap();
        let back = CameraFile::read(&path).unwrap();
        assert_eq!(back.pose, None, "YAML holds intrinsics only");
        assert_eq!(back.model, file.model);
        for (a, b) in back
            .model
            .distortion()
            .to_array()
            .iter()
            .zip(file.model.distortion().to_array())
        {
            assert_eq!(a.to_bits(), b.to_bits());
        }
        assert_eq!(back.model.skew().to_bits(), (-0.0f64).to_bits());
        assert_eq!(
            fs::read_to_string(&path).unwrap(),
            back.to_opencv_yaml_string()
        );
    }
}

#[test]
fn rejects_unsupported_and_malformed_matrices() {
    let with_dist = |data: &str, rows: usize, cols: usize| {
        OPENCV_SAMPLE.replace(
            "   rows: 1\n   cols: 5\n   dt: d\n   data: [ -1.0e-01, 1.0e-02, 0., 0., 0. ]",
            &format!("   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: [ {data} ]"),
        )
    };
    let msg = error(&with_dist("0., 0., 0., 0., 0., 0., 0., 0.", 1, 8));
    assert!(msg.contains("key \"distortion_coefficients\": only the 5-coefficient model k1,k2,p1,p2,k3 is supported"), "{msg}");
    assert!(msg.contains("got 8"), "{msg}");
    let msg = error(&with_dist("0., 0., 0., 0., 0., 0.", 2, 3));
    assert!(
        msg.contains("expected a 1xN or Nx1 matrix, got 2x3"),
        "{msg}"
    );
    let msg = error(&with_dist("0., .nan, 0., 0., 0.", 1, 5));
    assert!(msg.contains("\".nan\" in data is not a number"), "{msg}");
    let msg = error(&with_dist("0., inf, 0., 0., 0.", 1, 5));
    assert!(msg.contains("non-finite value \"inf\""), "{msg}");
    let msg = error(&OPENCV_SAMPLE.replace("dt: d\n   data: [ 1.0", "dt: i\n   data: [ 1.0"));
    assert!(
        msg.contains("key \"camera_matrix\": dt \"i\" is not supported"),
        "{msg}"
    );
    let msg = error(&OPENCV_SAMPLE.replace("rows: 3\n   cols: 3", "rows: 1\n   cols: 9"));
    assert!(
        msg.contains("key \"camera_matrix\": expected a 3x3 matrix, got 1x9"),
        "{msg}"
    );
    let msg = error(&OPENCV_SAMPLE.replace(
        "1.0000000000000000e+03, 0., 9.5",
        "-1.0000000000000000e+03, 0., 9.5",
    ));
    assert!(
        msg.contains("key \"camera_matrix\": invalid camera parameter fx = -1000"),
        "{msg}"
    );
    let msg = error(&OPENCV_SAMPLE.replace("0., 0., 1. ]", "0., 0., 1., ]"));
    assert!(
        msg.contains("key \"camera_matrix\": expected a value, got ']'"),
        "{msg}"
    );
    let msg = error(&OPENCV_SAMPLE.replace("0., 0., 1. ]", "0., 0., 1."));
    assert!(msg.contains("unclosed '['"), "{msg}");
    let msg = error(&OPENCV_SAMPLE.replace(
        "   dt: d\n   data: [ 1.0",
        "   dt: d\n   size: 9\n   data: [ 1.0",
    ));
    assert!(msg.contains("unknown field \"size\""), "{msg}");
    let msg = error(&OPENCV_SAMPLE.replace("camera_matrix: !!opencv-matrix", "camera_matrix:"));
    assert!(
        msg.contains("key \"camera_matrix\": expected an !!opencv-matrix"),
        "{msg}"
    );
    let msg = error(&OPENCV_SAMPLE.replace("distortion_coefficients", "distortion"));
    assert!(
        msg.contains("key \"distortion_coefficients\": missing"),
        "{msg}"
    );
}

#[test]
fn syntax_errors_give_the_line() {
    let err = parse(&OPENCV_SAMPLE.replace("image_height: 1080", "image_height 1080")).unwrap_err();
    match &err {
        CameraFileError::Syntax { line, .. } => assert_eq!(*line, 4),
        other => panic!("{other:?}"),
    }
    assert!(
        err.to_string()
            .starts_with("OpenCV YAML 'calib.yml': line 4:"),
        "{err}"
    );
    let msg = error(&format!("{OPENCV_SAMPLE}image_width: 5\n"));
    assert!(msg.contains("key \"image_width\" appears twice"), "{msg}");
    let msg = error("   rows: 3\n");
    assert!(
        msg.contains("line 1: indented line before any top-level key"),
        "{msg}"
    );
}
