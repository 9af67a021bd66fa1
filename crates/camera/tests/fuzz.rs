//! Fuzzing campaigns of camera.json and OpenCV YAML (issue 15; `make fuzz` runs them with
//! 10⁶ inputs each, `make test` with the default few thousand). Both parsers take text and
//! write nothing.

use sitecast_camera::CameraFile;
use sitecast_fuzzing::Campaign;

const FIXTURES: [&str; 3] = [
    "../../fixtures/site-small/camera.json",
    "../../fixtures/site-small/series/camera.json",
    "../../fixtures/highway/camera.json",
];

/// As `cv::FileStorage` writes it, and a minimal one of 4 distortion coefficients.
const OPENCV_SAMPLES: [&str; 2] = [
    "%YAML:1.0\n---\nimage_width: 1920\nimage_height: 1080\ncamera_matrix: !!opencv-matrix\n   \
     rows: 3\n   cols: 3\n   dt: d\n   data: [ 1.0000000000000000e+03, 0., 9.5950000000000000e+02, 0.,\n       \
     1.0000000000000000e+03, 5.3950000000000000e+02, 0., 0., 1. ]\ndistortion_coefficients: !!opencv-matrix\n   \
     rows: 1\n   cols: 5\n   dt: d\n   data: [ -1.0e-01, 1.0e-02, 0., 0., 0. ]\n",
    "%YAML:1.0\nimage_width: 64\nimage_height: 48\ncamera_matrix: !!opencv-matrix\n  rows: 3\n  \
     cols: 3\n  dt: f\n  data: [ 50, 0, 31.5, 0, 50, 23.5, 0, 0, 1 ]\ndistortion_coefficients: !!opencv-matrix\n  \
     rows: 4\n  cols: 1\n  dt: d\n  data: [ 0.1, -0.2, 0.001, 0.002 ]\n",
];

fn fixtures() -> Vec<Vec<u8>> {
    let dir = env!("CARGO_MANIFEST_DIR");
    FIXTURES
        .iter()
        .map(|f| std::fs::read(format!("{dir}/{f}")).unwrap())
        .collect()
}

#[test]
fn fuzz_camera_json() {
    Campaign::new("camera.json", fixtures())
        .dictionary(&[
            "\"image_size\"",
            "\"camera_matrix\"",
            "\"dist_coeffs\"",
            "\"pose\"",
            "\"crs\"",
            "\"vertical_reference\"",
            "\"position\"",
            "\"rotation_world_to_camera\"",
            "\"yaw_pitch_roll_deg\"",
            "\"calibration\"",
            "\"EPSG:2154\"",
            "null",
            "true",
            "[]",
            "{}",
            "[[1, 0, 0], [0, 1, 0], [0, 0, 1]]",
            "[0, 0]",
            ",",
            ":",
            "\"",
        ])
        .run(|input| CameraFile::from_json_str(&String::from_utf8_lossy(input), "camera.json"))
        .assert_clean();
}

#[test]
fn fuzz_opencv_yaml() {
    let mut seeds: Vec<Vec<u8>> = OPENCV_SAMPLES
        .iter()
        .map(|s| s.as_bytes().to_vec())
        .collect();
    for json in fixtures() {
        let camera =
            CameraFile::from_json_str(std::str::from_utf8(&json).unwrap(), "seed").unwrap();
        seeds.push(camera.to_opencv_yaml_string().into_bytes());
    }
    Campaign::new("opencv.yml", seeds)
        .dictionary(&[
            "%YAML:1.0",
            "---",
            "!!opencv-matrix",
            "rows:",
            "cols:",
            "dt:",
            " d",
            " f",
            " u",
            "data:",
            "image_width:",
            "image_height:",
            "camera_matrix:",
            "distortion_coefficients:",
            "[",
            "]",
            ",",
            "\n",
            "   ",
            "#",
        ])
        .run(|input| CameraFile::from_opencv_yaml_str(&String::from_utf8_lossy(input), "calib.yml"))
        .assert_clean();
}
