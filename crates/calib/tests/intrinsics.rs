//! Intrinsic calibration on synthetic views with known answers (sitecast_synth's field
//! protocol: 35 views of an 8×6 board of 0.15 m squares at 6–28 m), plus hand-built degenerate
//! configurations.

use std::time::Instant;

use nalgebra::{Rotation3, Vector3};
use sitecast_calib::error::CalibError;
use sitecast_calib::intrinsics::{calibrate_intrinsics, IntrinsicsOptions, IntrinsicsResult};
use sitecast_calib::projection::{intrinsic_vector, INTRINSIC_NAMES};
use sitecast_calib::views::{Target, View, ViewsFile};
use sitecast_camera::CameraModel;
use sitecast_synth::{field_camera, generate_views, SyntheticViews, ViewsSpec};

/// The reference camera: 1920×1080, fx ≈ 1660, moderate barrel distortion.
fn camera() -> CameraModel {
    field_camera().model
}

fn synthetic(noise_px: f64, outliers: usize, seed: u64) -> SyntheticViews {
    let spec = ViewsSpec {
        noise_px,
        outliers,
        seed,
        ..ViewsSpec::default()
    };
    generate_views(&field_camera(), &spec).unwrap()
}

fn summary(r: &IntrinsicsResult) -> String {
    let k = intrinsic_vector(&r.model);
    let sd = r.std_dev.to_array();
    let mut s = format!("rms {:.6} px, {} iterations\n", r.rms_px, r.iterations);
    for i in 0..9 {
        s += &format!("  {} = {:.8} ± {:.3e}\n", INTRINSIC_NAMES[i], k[i], sd[i]);
    }
    s += &format!("  warnings: {:?}\n", r.warnings);
    s
}

#[test]
fn noise_free_views_give_the_exact_camera() {
    let data = synthetic(0.0, 0, 1);
    let r = calibrate_intrinsics(&data.views, &IntrinsicsOptions::default()).unwrap();
    eprintln!("{}", summary(&r));
    let truth = intrinsic_vector(&camera());
    let est = intrinsic_vector(&r.model);
    for i in 0..9 {
        let scale = if i < 4 { truth[i] } else { 1.0 };
        assert!(
            (est[i] - truth[i]).abs() < 1e-6 * scale,
            "{}: {} vs {}",
            INTRINSIC_NAMES[i],
            est[i],
            truth[i]
        );
    }
    assert!(r.rms_px < 1e-6, "{}", r.rms_px);
}

/// Expected OpenCV-style RMS (sqrt of the mean squared 2-D error) for per-axis noise σ with
/// N corners and n parameters: E[χ²] = σ²(2N − n).
fn expected_rms(sigma: f64, corners: usize, parameters: usize) -> f64 {
    sigma * ((2 * corners - parameters) as f64 / corners as f64).sqrt()
}

#[test]
fn noisy_views_give_intrinsics_within_three_sigma_for_several_seeds() {
    let truth = intrinsic_vector(&camera());
    let mut worst: f64 = 0.0;
    for seed in 1..=5 {
        let data = synthetic(0.2, 0, seed);
        let t = Instant::now();
        let r = calibrate_intrinsics(&data.views, &IntrinsicsOptions::default()).unwrap();
        let elapsed = t.elapsed();
        if seed == 1 {
            eprintln!(
                "35 views calibrated in {:.1} ms",
                elapsed.as_secs_f64() * 1e3
            );
            let path = std::env::temp_dir().join("sitecast_views35_seed1.json");
            data.views.write(&path).unwrap();
            eprintln!("views written to {}", path.display());
        }
        eprintln!("seed {seed}: {}", summary(&r));
        let est = intrinsic_vector(&r.model);
        let sd = r.std_dev.to_array();
        for i in 0..9 {
            let z = (est[i] - truth[i]) / sd[i];
            worst = worst.max(z.abs());
            assert!(
                z.abs() < 3.0,
                "seed {seed}: {} off by {z:.2} σ",
                INTRINSIC_NAMES[i]
            );
        }
        let corners: usize = r.per_view.iter().map(|v| v.used_corners).sum();
        let expected = expected_rms(0.2, corners, 9 + 6 * 35);
        assert!(
            (r.rms_px / expected - 1.0).abs() < 0.05,
            "seed {seed}: rms {} vs expected {expected}",
            r.rms_px
        );
        // Robust rejection must not throw away good corners (5σ: ~0.01 false rejections expected).
        assert!(r.rejected_corners.len() <= 2, "{:?}", r.rejected_corners);
        assert!(r.per_view.iter().all(|v| v.rejected.is_none()));
        assert!(r.warnings.is_empty(), "{:?}", r.warnings);
    }
    eprintln!("largest deviation over 5 seeds × 9 parameters: {worst:.2} σ");
}

#[test]
fn gross_corner_outliers_and_a_shuffled_view_are_excluded() {
    let clean = synthetic(0.2, 0, 3);
    let reference = calibrate_intrinsics(&clean.views, &IntrinsicsOptions::default()).unwrap();
    let mut data = synthetic(0.2, 6, 3);
    assert_eq!(data.truth.outliers.len(), 6);
    // One view with its corners mis-ordered (a permutation that is no homography).
    let bad = 17;
    let corners = data.views.views[bad].corners.clone();
    for (c, dst) in data.views.views[bad].corners.iter_mut().enumerate() {
        *dst = corners[(7 * c + 5) % corners.len()];
    }
    let r = calibrate_intrinsics(&data.views, &IntrinsicsOptions::default()).unwrap();
    eprintln!("with outliers: {}", summary(&r));
    eprintln!("rejected corners: {:?}", r.rejected_corners);
    assert!(r.per_view[bad].rejected.is_some(), "{:?}", r.per_view[bad]);
    assert!(r.board_to_camera[bad].is_none());
    assert_eq!(
        r.per_view.iter().filter(|v| v.rejected.is_some()).count(),
        1,
        "{:?}",
        r.per_view
    );
    for &(v, c, _) in &data.truth.outliers {
        if v == bad {
            continue;
        }
        assert!(
            r.rejected_corners
                .iter()
                .any(|&(rv, rc, _)| (rv, rc) == (v, c)),
            "outlier ({v}, {c}) not found in {:?}",
            r.rejected_corners
        );
    }
    assert!(
        r.rejected_corners.len() <= 6 + 2,
        "{:?}",
        r.rejected_corners
    );
    // As good as without them: the same camera within a fraction of its uncertainty.
    let (a, b) = (
        intrinsic_vector(&r.model),
        intrinsic_vector(&reference.model),
    );
    let sd = reference.std_dev.to_array();
    for i in 0..9 {
        assert!(
            (a[i] - b[i]).abs() < sd[i],
            "{}: {} vs {} (σ {})",
            INTRINSIC_NAMES[i],
            a[i],
            b[i],
            sd[i]
        );
    }
    assert!(
        r.rms_px < 1.05 * reference.rms_px,
        "{} vs {}",
        r.rms_px,
        reference.rms_px
    );

    // Without rejection every corner is kept (the shuffled view would make the solution
    // meaningless, so it is left out here).
    let corner_outliers = synthetic(0.2, 6, 3);
    let kept = calibrate_intrinsics(
        &corner_outliers.views,
        &IntrinsicsOptions {
            reject_outliers: false,
            ..IntrinsicsOptions::default()
        },
    )
    .unwrap();
    assert!(kept.rejected_corners.is_empty() && kept.per_view.iter().all(|v| v.rejected.is_none()));
    assert!(
        kept.rms_px > 3.0 * r.rms_px,
        "{} vs {}",
        kept.rms_px,
        r.rms_px
    );
}

#[test]
fn fixed_parameters_stay_exactly_fixed() {
    let data = synthetic(0.2, 0, 2);
    let r = calibrate_intrinsics(
        &data.views,
        &IntrinsicsOptions {
            fix_k3: true,
            fix_principal_point: true,
            ..IntrinsicsOptions::default()
        },
    )
    .unwrap();
    assert_eq!(r.model.distortion().k3, 0.0);
    assert_eq!((r.model.cx(), r.model.cy()), (959.5, 539.5));
    let sd = r.std_dev;
    assert_eq!((sd.k3, sd.cx, sd.cy), (0.0, 0.0, 0.0));
    assert!(sd.fx > 0.0 && sd.k2 > 0.0 && sd.p1 > 0.0);
    assert!(r.covariance[8].iter().all(|&c| c == 0.0));

    let r = calibrate_intrinsics(
        &data.views,
        &IntrinsicsOptions {
            fix_tangential: true,
            fix_aspect_ratio: true,
            ..IntrinsicsOptions::default()
        },
    )
    .unwrap();
    assert_eq!(
        (r.model.distortion().p1, r.model.distortion().p2),
        (0.0, 0.0)
    );
    assert_eq!(r.model.fx(), r.model.fy());
    assert_eq!((r.std_dev.p1, r.std_dev.p2), (0.0, 0.0));
    assert!((r.std_dev.fx - r.std_dev.fy).abs() < 1e-12 * r.std_dev.fx);
}

/// Views of an 8×6 board of 0.15 m squares through the reference camera at the given
/// (rotation vector, translation) poses, noise-free.
fn views_at(poses: &[([f64; 3], [f64; 3])]) -> ViewsFile {
    let target = Target {
        pattern: "chessboard".into(),
        inner_corners: [8, 6],
        square_size: 0.15,
        antenna_offset: None,
    };
    let object = target.object_points();
    let cam = camera();
    let views = poses
        .iter()
        .enumerate()
        .map(|(i, (w, t))| {
            let r = Rotation3::new(Vector3::from(*w));
            let t = Vector3::from(*t);
            View {
                id: format!("v{i}"),
                image: None,
                antenna: None,
                corners: object
                    .iter()
                    .map(|p| {
                        let q = cam.project(&(r * p.coords + t)).unwrap();
                        [q.x, q.y]
                    })
                    .collect(),
            }
        })
        .collect();
    ViewsFile {
        image_size: cam.image_size(),
        target,
        gps_crs: None,
        camera_position: None,
        gps_sigma_m: None,
        views,
    }
}

#[test]
fn degenerate_configurations_are_errors() {
    // All boards fronto-parallel (only turned about the optical axis) and moved about.
    let parallel: Vec<_> = (0..12)
        .map(|i| {
            let f = i as f64;
            (
                [0.0, 0.0, 0.1 * f],
                [-1.5 + 0.25 * f, -0.8 + 0.1 * f, 5.0 + 0.5 * f],
            )
        })
        .collect();
    let err =
        calibrate_intrinsics(&views_at(&parallel), &IntrinsicsOptions::default()).unwrap_err();
    eprintln!("{err}");
    assert!(
        matches!(err, CalibError::ParallelBoards { views: 12, .. }),
        "{err}"
    );
    assert!(
        err.to_string()
            .contains("all 12 boards are nearly parallel"),
        "{err}"
    );

    let pose = ([0.4, -0.3, 0.1], [-0.5, -0.4, 6.0]);
    let err =
        calibrate_intrinsics(&views_at(&[pose; 3]), &IntrinsicsOptions::default()).unwrap_err();
    eprintln!("{err}");
    assert!(matches!(err, CalibError::ParallelBoards { .. }), "{err}");

    let mut collinear = views_at(&[pose; 3]);
    for v in &mut collinear.views {
        for (k, c) in v.corners.iter_mut().enumerate() {
            *c = [100.0 + 10.0 * k as f64, 200.0 + 5.0 * k as f64];
        }
    }
    let err = calibrate_intrinsics(&collinear, &IntrinsicsOptions::default()).unwrap_err();
    eprintln!("{err}");
    assert!(
        matches!(err, CalibError::TooFewViews { usable: 0, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("collinear"), "{err}");
}

#[test]
fn few_views_and_partial_coverage_give_warnings() {
    // Five tilted boards near the image centre.
    let poses = [
        ([0.5, 0.0, 0.0], [-0.5, -0.4, 6.0]),
        ([-0.5, 0.1, 0.0], [-0.6, -0.3, 6.5]),
        ([0.0, 0.5, 0.1], [-0.4, -0.4, 5.5]),
        ([0.1, -0.5, -0.1], [-0.5, -0.5, 6.0]),
        ([0.35, 0.35, 0.0], [-0.5, -0.35, 7.0]),
    ];
    let r = calibrate_intrinsics(&views_at(&poses), &IntrinsicsOptions::default()).unwrap();
    eprintln!("{:?}", r.warnings);
    assert!(
        r.warnings.iter().any(|w| w.contains("only 5 usable views")),
        "{:?}",
        r.warnings
    );
    assert!(
        r.warnings.iter().any(|w| w.contains("cover only")),
        "{:?}",
        r.warnings
    );
    assert!(
        r.warnings
            .iter()
            .any(|w| w.contains("no corners in the top-left")),
        "{:?}",
        r.warnings
    );
}

#[test]
fn known_intrinsics_give_the_board_poses_alone() {
    // Seed 2 has a board at the left border at 12 m that starts in the wrong basin of the
    // planar pose ambiguity unless the initial homography sees undistorted corners.
    let set = synthetic(0.2, 3, 2);
    let known = intrinsic_vector(&camera());
    let options = IntrinsicsOptions {
        fixed_intrinsics: Some(known),
        ..IntrinsicsOptions::default()
    };
    let result = calibrate_intrinsics(&set.views, &options).unwrap();
    assert_eq!(
        intrinsic_vector(&result.model),
        known,
        "intrinsics stay bit-exact"
    );
    assert!(result.std_dev.to_array().iter().all(|&s| s == 0.0));
    let rejected: Vec<(usize, usize)> = result
        .rejected_corners
        .iter()
        .map(|&(v, c, _)| (v, c))
        .collect();
    let injected: Vec<(usize, usize)> =
        set.truth.outliers.iter().map(|&(v, c, _)| (v, c)).collect();
    assert_eq!(
        rejected, injected,
        "outliers are still judged, and only they"
    );
    for (estimate, truth) in result
        .board_to_camera
        .iter()
        .zip(&set.truth.board_to_camera)
    {
        let estimate = estimate.expect("every view has a pose");
        let distance = truth.translation.vector.norm();
        // Range is a small distant board's weakest coordinate: 0.2 px on a 70 px board at
        // 24 m moves it by a few centimetres.
        let error = (estimate.translation.vector - truth.translation.vector).norm();
        assert!(error < 5e-3 * distance, "{error} m at {distance} m");
        assert!(estimate.rotation.angle_to(&truth.rotation).to_degrees() < 0.5);
    }
}
