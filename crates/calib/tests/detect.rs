//! Chessboard detection on synthetic photos rendered by `sitecast_synth::board_image`, and
//! `gps.csv` parsing.

use std::path::{Path, PathBuf};
use std::time::Instant;

use image::{DynamicImage, GrayImage, ImageBuffer, Luma, Rgb};
use nalgebra::{Isometry3, Point2, Rotation3, Translation3, UnitQuaternion, Vector3};
use sitecast_calib::detect::{
    detect_chessboard, detect_in_files, luminance, DetectError, DetectOptions, GpsTable,
};
use sitecast_calib::views::{GpsPosition, Target};
use sitecast_camera::{CameraModel, Distortion};
use sitecast_synth::board_image::{render_board, BoardImageOptions};

fn camera(size: [u32; 2], f: f64) -> CameraModel {
    let d = Distortion {
        k1: -0.12,
        k2: 0.05,
        ..Distortion::default()
    };
    let (cx, cy) = (
        f64::from(size[0]) / 2.0 - 0.5 + 3.2,
        f64::from(size[1]) / 2.0 - 0.5 - 2.1,
    );
    CameraModel::new(size, f, f, cx, cy, 0.0, d).unwrap()
}

fn hd_camera() -> CameraModel {
    camera([1920, 1080], 1660.0)
}

fn target() -> Target {
    Target {
        pattern: "chessboard".into(),
        inner_corners: [8, 6],
        square_size: 0.15,
        antenna_offset: None,
    }
}

/// A board pose: its centre `distance` m ahead, shifted by (`dx`, `dy`) m; rotated about the
/// in-plane axis at `axis_deg` (in the board plane) by `tilt_deg`, then about the optical axis
/// by `roll_deg` (positive turns image x towards image y, i.e. clockwise on screen).
struct Pose {
    distance: f64,
    dx: f64,
    dy: f64,
    tilt_deg: f64,
    axis_deg: f64,
    roll_deg: f64,
}

fn board_to_camera(pose: &Pose, target: &Target) -> Isometry3<f64> {
    let axis_angle = pose.axis_deg.to_radians();
    let axis = nalgebra::Unit::new_normalize(Vector3::new(axis_angle.cos(), axis_angle.sin(), 0.0));
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_axis_angle(
        &Vector3::z_axis(),
        pose.roll_deg.to_radians(),
    )) * UnitQuaternion::from_axis_angle(&axis, pose.tilt_deg.to_radians());
    let [cols, rows] = target.inner_corners;
    let centre_board = Vector3::new(
        (cols - 1) as f64 * target.square_size / 2.0,
        (rows - 1) as f64 * target.square_size / 2.0,
        0.0,
    );
    let centre_camera = Vector3::new(pose.dx, pose.dy, pose.distance);
    Isometry3::from_parts(
        Translation3::from(centre_camera - rotation * centre_board),
        rotation,
    )
}

fn truth(model: &CameraModel, t: &Isometry3<f64>, target: &Target) -> Vec<Point2<f64>> {
    target
        .object_points()
        .iter()
        .map(|p| model.project(&(t * p).coords).expect("corner projects"))
        .collect()
}

fn options(blur: f64, noise: f64, seed: u64) -> BoardImageOptions {
    BoardImageOptions {
        blur_sigma_px: blur,
        noise_sigma_dn: noise,
        seed,
        ..BoardImageOptions::default()
    }
}

/// Errors of `found` against `expected`, corner by corner in order.
fn errors(found: &[Point2<f64>], expected: &[Point2<f64>]) -> Vec<f64> {
    assert_eq!(found.len(), expected.len());
    found
        .iter()
        .zip(expected)
        .map(|(a, b)| (a - b).norm())
        .collect()
}

#[test]
fn detects_boards_in_order_with_subpixel_accuracy() {
    let model = hd_camera();
    let target = target();
    let cases = [
        // Near, fronto-parallel, sharp.
        (
            Pose {
                distance: 4.0,
                dx: 0.1,
                dy: -0.05,
                tilt_deg: 0.0,
                axis_deg: 0.0,
                roll_deg: 0.0,
            },
            0.5,
            2.0,
        ),
        // Turned 45° about the vertical, rotated 15°, off-centre.
        (
            Pose {
                distance: 6.0,
                dx: -0.9,
                dy: 0.3,
                tilt_deg: 45.0,
                axis_deg: 90.0,
                roll_deg: 15.0,
            },
            1.0,
            3.0,
        ),
        // Strong perspective: 60° about the horizontal, rotated −30°, heavily blurred.
        (
            Pose {
                distance: 9.0,
                dx: 0.6,
                dy: -0.4,
                tilt_deg: 60.0,
                axis_deg: 0.0,
                roll_deg: -30.0,
            },
            1.5,
            4.0,
        ),
        // Near an image corner, where the distortion is strongest.
        (
            Pose {
                distance: 12.0,
                dx: -5.0,
                dy: -2.6,
                tilt_deg: 30.0,
                axis_deg: 45.0,
                roll_deg: 25.0,
            },
            1.2,
            3.0,
        ),
        // Far: squares of ≈ 10 px.
        (
            Pose {
                distance: 25.0,
                dx: 2.0,
                dy: 1.0,
                tilt_deg: 20.0,
                axis_deg: 120.0,
                roll_deg: -10.0,
            },
            0.8,
            2.0,
        ),
        // 60° about the vertical the other way.
        (
            Pose {
                distance: 8.0,
                dx: 1.5,
                dy: 0.8,
                tilt_deg: -60.0,
                axis_deg: 90.0,
                roll_deg: 5.0,
            },
            1.0,
            2.0,
        ),
        // Close, tilted about a diagonal, blurred and noisy.
        (
            Pose {
                distance: 4.5,
                dx: -0.3,
                dy: 0.2,
                tilt_deg: 35.0,
                axis_deg: 30.0,
                roll_deg: -20.0,
            },
            1.5,
            4.0,
        ),
        // Far and steep.
        (
            Pose {
                distance: 18.0,
                dx: -1.5,
                dy: 1.2,
                tilt_deg: 50.0,
                axis_deg: 60.0,
                roll_deg: 30.0,
            },
            0.5,
            2.0,
        ),
    ];
    let mut all = Vec::new();
    for (k, (pose, blur, noise)) in cases.iter().enumerate() {
        let t = board_to_camera(pose, &target);
        let start = Instant::now();
        let image = render_board(&model, &t, &target, &options(*blur, *noise, k as u64));
        let rendered = start.elapsed();
        let start = Instant::now();
        let found = detect_chessboard(
            &DynamicImage::ImageLuma8(image),
            &DetectOptions::new(target.inner_corners),
        )
        .unwrap_or_else(|e| panic!("case {k}: {e}"));
        let detected = start.elapsed();
        let tr = truth(&model, &t, &target);
        let e = errors(&found, &tr);
        let rms = (e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64).sqrt();
        let max = e.iter().copied().fold(0.0, f64::max);
        println!(
            "case {k}: rms {rms:.4} px, max {max:.4} px, render {:.0} ms, detect {:.0} ms",
            rendered.as_secs_f64() * 1e3,
            detected.as_secs_f64() * 1e3
        );
        // A wrong order would put corners a square (≥ 10 px) away.
        assert!(max < 0.5, "case {k}: max error {max} px (wrong order?)");
        all.extend(e);
    }
    let rms = (all.iter().map(|v| v * v).sum::<f64>() / all.len() as f64).sqrt();
    let max = all.iter().copied().fold(0.0, f64::max);
    println!(
        "all: rms {rms:.4} px, max {max:.4} px over {} corners",
        all.len()
    );
    assert!(rms < 0.1, "rms {rms} px");
}

#[test]
fn a_board_in_portrait_keeps_eight_corners_per_row() {
    let model = hd_camera();
    let target = target();
    // Rotated 80° clockwise: the 8-corner rows run down the image.
    let pose = Pose {
        distance: 7.0,
        dx: 0.2,
        dy: 0.1,
        tilt_deg: 20.0,
        axis_deg: 0.0,
        roll_deg: 80.0,
    };
    let t = board_to_camera(&pose, &target);
    let image = render_board(&model, &t, &target, &options(1.0, 2.0, 11));
    let found = detect_chessboard(
        &DynamicImage::ImageLuma8(image),
        &DetectOptions::new([8, 6]),
    )
    .unwrap();
    let e = errors(&found, &truth(&model, &t, &target));
    assert!(e.iter().all(|&v| v < 0.5), "{e:?}");
}

#[test]
fn colour_and_16_bit_versions_give_the_same_corners() {
    let model = hd_camera();
    let target = target();
    let pose = Pose {
        distance: 7.0,
        dx: 0.4,
        dy: -0.2,
        tilt_deg: 30.0,
        axis_deg: 70.0,
        roll_deg: 10.0,
    };
    let t = board_to_camera(&pose, &target);
    let grey = render_board(&model, &t, &target, &options(1.0, 2.0, 21));
    let rgb: ImageBuffer<Rgb<u8>, Vec<u8>> =
        ImageBuffer::from_fn(grey.width(), grey.height(), |x, y| {
            let v = grey.get_pixel(x, y)[0];
            Rgb([v, v, v])
        });
    let wide: ImageBuffer<Luma<u16>, Vec<u16>> =
        ImageBuffer::from_fn(grey.width(), grey.height(), |x, y| {
            Luma([u16::from(grey.get_pixel(x, y)[0]) * 257])
        });
    let opts = DetectOptions::new(target.inner_corners);
    let reference = detect_chessboard(&DynamicImage::ImageLuma8(grey.clone()), &opts).unwrap();
    for image in [
        DynamicImage::ImageRgb8(rgb),
        DynamicImage::ImageLuma16(wide.clone()),
    ] {
        let found = detect_chessboard(&image, &opts).unwrap();
        let e = errors(&found, &reference);
        assert!(e.iter().all(|&v| v < 1e-4), "{e:?}");
    }
    // Luminance agrees to rounding.
    let l8 = luminance(&DynamicImage::ImageLuma8(grey.clone()));
    let l16 = luminance(&DynamicImage::ImageLuma16(wide));
    assert!(l8.iter().zip(l16.iter()).all(|(a, b)| (a - b).abs() < 1e-6));
}

fn not_found_reason(image: &DynamicImage) -> String {
    match detect_chessboard(image, &DetectOptions::new([8, 6])) {
        Err(DetectError::NotFound { reason }) => reason,
        other => panic!("expected NotFound, got {other:?}"),
    }
}

#[test]
fn blank_noise_tiny_and_cut_boards_are_not_found() {
    let blank = DynamicImage::ImageLuma8(GrayImage::from_pixel(1920, 1080, Luma([128])));
    println!("blank: {}", not_found_reason(&blank));

    // Deterministic white noise (a linear congruential generator is enough here).
    let mut state = 12345u64;
    let noise = GrayImage::from_fn(1920, 1080, |_, _| {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        Luma([(state >> 56) as u8])
    });
    println!(
        "noise: {}",
        not_found_reason(&DynamicImage::ImageLuma8(noise))
    );

    for (w, h) in [(0, 0), (1, 1), (5, 40)] {
        let tiny = DynamicImage::ImageLuma8(GrayImage::new(w, h));
        println!("{w}×{h}: {}", not_found_reason(&tiny));
    }

    // Two columns of corners beyond the right border.
    let model = hd_camera();
    let target = target();
    let pose = Pose {
        distance: 5.0,
        dx: 2.65,
        dy: 0.0,
        tilt_deg: 0.0,
        axis_deg: 0.0,
        roll_deg: 0.0,
    };
    let t = board_to_camera(&pose, &target);
    let outside = truth(&model, &t, &target)
        .iter()
        .filter(|p| !model.contains_pixel(p))
        .count();
    assert!(outside >= 6, "{outside} corners outside");
    let image = render_board(&model, &t, &target, &options(0.8, 2.0, 31));
    let reason = not_found_reason(&DynamicImage::ImageLuma8(image));
    println!("cut: {reason}");
    assert!(reason.contains("of 48 corners"), "{reason}");
}

#[test]
fn a_wrong_pattern_size_is_reported() {
    let model = camera([960, 540], 830.0);
    let target = target();
    let pose = Pose {
        distance: 4.0,
        dx: 0.0,
        dy: 0.0,
        tilt_deg: 10.0,
        axis_deg: 0.0,
        roll_deg: 0.0,
    };
    let image = DynamicImage::ImageLuma8(render_board(
        &model,
        &board_to_camera(&pose, &target),
        &target,
        &options(0.8, 2.0, 41),
    ));
    match detect_chessboard(&image, &DetectOptions::new([7, 6])) {
        Err(DetectError::Ambiguous { reason }) => assert!(reason.contains("8×6"), "{reason}"),
        other => panic!("expected Ambiguous, got {other:?}"),
    }
    // Too many corners asked for: the board is incomplete.
    match detect_chessboard(&image, &DetectOptions::new([9, 6])) {
        Err(DetectError::NotFound { reason }) => assert!(reason.contains("48 of 54"), "{reason}"),
        other => panic!("expected NotFound, got {other:?}"),
    }
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn gps_tables_parse_both_headers_and_name_bad_lines() {
    let dir = tempfile::tempdir().unwrap();
    let geodetic = write(
        dir.path(),
        "gps.csv",
        "image,lat,lon,h\nphotos/a.jpg, 48.77, 1.99, 210.5\n\n\"b.png\",48.78,2.0,211\n",
    );
    let table = GpsTable::read(&geodetic).unwrap();
    assert_eq!(table.len(), 2);
    assert_eq!(
        table.position_for(Path::new("photos/a.jpg")),
        Some(GpsPosition::Geodetic {
            lat: 48.77,
            lon: 1.99,
            h: 210.5
        })
    );
    // By base name, both ways round.
    assert!(table.position_for(Path::new("other/a.jpg")).is_some());
    assert!(table.position_for(Path::new("/data/b.png")).is_some());
    assert_eq!(table.position_for(Path::new("c.png")), None);

    let projected = write(
        dir.path(),
        "xyz.csv",
        "Image,X,Y,Z\nv1.tif,628000.5,6848000.25,95\n",
    );
    let table = GpsTable::read(&projected).unwrap();
    assert_eq!(
        table.position_for(Path::new("v1.tif")),
        Some(GpsPosition::Projected {
            x: 628000.5,
            y: 6848000.25,
            z: 95.0
        })
    );

    let cases = [
        (
            "image,lat,lon,h\na.jpg,48.7,2.0,100\nb.jpg,48.7,abc,100\n",
            "line 3, column 'lon'",
        ),
        (
            "image,lat,lon,h\na.jpg,NaN,2.0,100\n",
            "line 2, column 'lat'",
        ),
        (
            "image,lat,lon,h\na.jpg,95,2.0,100\n",
            "line 2, column 'lat'",
        ),
        ("image,x,y,z\na.jpg,1,2\n", "line 2: 3 fields"),
        (
            "image,x,y,z\na.jpg,1,2,3\na.jpg,1,2,3\n",
            "line 3, column 'image'",
        ),
        ("name,lat,lon\n", "line 1"),
        ("", "empty file"),
    ];
    for (text, expected) in cases {
        let path = write(dir.path(), "bad.csv", text);
        let message = GpsTable::read(&path).unwrap_err().to_string();
        assert!(
            message.contains("bad.csv") && message.contains(expected),
            "{message}"
        );
    }
    let missing = GpsTable::read(&dir.path().join("missing.csv"))
        .unwrap_err()
        .to_string();
    assert!(missing.contains("missing.csv"), "{missing}");
}

#[test]
fn detect_in_files_collects_views_and_failures() {
    let dir = tempfile::tempdir().unwrap();
    let model = camera([960, 540], 830.0);
    let target = target();
    let mut paths = Vec::new();
    for (k, roll) in [0.0, 12.0].into_iter().enumerate() {
        let pose = Pose {
            distance: 4.0,
            dx: 0.1,
            dy: 0.0,
            tilt_deg: 25.0,
            axis_deg: 90.0,
            roll_deg: roll,
        };
        let image = render_board(
            &model,
            &board_to_camera(&pose, &target),
            &target,
            &options(0.8, 2.0, k as u64),
        );
        let path = dir.path().join(format!("view{k}.png"));
        image.save(&path).unwrap();
        paths.push(path);
    }
    let small = dir.path().join("small.png");
    GrayImage::from_pixel(320, 240, Luma([90]))
        .save(&small)
        .unwrap();
    paths.push(small);
    let blank = dir.path().join("blank.png");
    GrayImage::from_pixel(960, 540, Luma([90]))
        .save(&blank)
        .unwrap();
    paths.push(blank);
    let broken = write(dir.path(), "broken.png", "not a png");
    paths.push(broken);

    let gps = write(
        dir.path(),
        "gps.csv",
        "image,lat,lon,h\nview0.png,48.7,2.0,100\nsmall.png,48.7,2.0,100\n",
    );
    let table = GpsTable::read(&gps).unwrap();
    let report = detect_in_files(&paths, &target, Some(&table), true);
    assert_eq!(report.image_size, Some([960, 540]));
    assert_eq!(report.views.len(), 1, "{:?}", report.failures);
    assert_eq!(report.views[0].id, "view0");
    assert!(report.views[0].antenna.is_some());
    assert_eq!(report.views[0].corners.len(), 48);
    let reasons: Vec<(String, &str)> = report
        .failures
        .iter()
        .map(|f| {
            (
                f.image.file_name().unwrap().to_string_lossy().into_owned(),
                f.reason.as_str(),
            )
        })
        .collect();
    assert_eq!(reasons.len(), 4, "{reasons:?}");
    assert_eq!(reasons[0].0, "view1.png");
    assert!(reasons[0].1.contains("no row"), "{reasons:?}");
    assert!(reasons[1].1.contains("320×240"), "{reasons:?}");
    assert!(reasons[2].1.contains("not found"), "{reasons:?}");
    assert!(reasons[3].1.contains("broken.png"), "{reasons:?}");

    // Without GPS every board gives a view.
    let report = detect_in_files(&paths[..2], &target, None, true);
    assert_eq!(report.views.len(), 2);
    assert!(report.failures.is_empty());
}
