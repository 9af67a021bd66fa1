//! Georeferenced pose from GPS-tagged synthetic views of a known camera: the joint ML
//! adjustment against the two-step route, with few noisy views, GPS outliers and heights.
//!
//! Figures are printed (`cargo test -p sitecast-calib --test georef -- --nocapture`) so that
//! they can be quoted.

use std::path::PathBuf;

use sitecast_calib::georef::{georeference, GeorefOptions, GeorefResult, HeightReference};
use sitecast_calib::intrinsics::{calibrate_intrinsics, IntrinsicsOptions};
use sitecast_calib::projection::{intrinsic_vector, INTRINSIC_NAMES};
use sitecast_calib::registration::{registration_error, RegistrationStats};
use sitecast_calib::views::{GpsPosition, ViewsFile};
use sitecast_camera::{CameraFile, CameraModel};
use sitecast_synth::{field_camera, generate_views, GpsFrame, SyntheticViews, ViewsSpec};

const DISTANCES_M: [f64; 3] = [50.0, 500.0, 5000.0];

/// The reference camera of the protocol at the fixture site's pose.
fn true_camera() -> CameraFile {
    field_camera()
}

fn synth(spec: ViewsSpec) -> SyntheticViews {
    generate_views(&true_camera(), &spec).unwrap()
}

fn solve(views: &ViewsFile, options: &GeorefOptions) -> GeorefResult {
    let intrinsics = calibrate_intrinsics(views, &intrinsic_options()).unwrap();
    georeference(views, &intrinsics, options).unwrap()
}

fn registration(truth: &CameraFile, estimate: &CameraFile) -> Vec<RegistrationStats> {
    registration_error(truth, estimate, &DISTANCES_M, 16.0)
}

fn figures(label: &str, truth: &CameraFile, estimate: &CameraFile) -> Vec<RegistrationStats> {
    let stats = registration(truth, estimate);
    let (t, e) = (
        &truth.pose.as_ref().unwrap().pose,
        &estimate.pose.as_ref().unwrap().pose,
    );
    let m = &estimate.model;
    eprintln!(
        "{label}: centre off by {:.3} m, rotation by {:.4}°, cx {:+.2} cy {:+.2} px; \
         registration RMS/max px at 50 m {:.2}/{:.2}, 500 m {:.2}/{:.2}, 5 km {:.2}/{:.2}",
        (t.centre() - e.centre()).norm(),
        t.rotation_angle_to_deg(e),
        m.cx() - truth.model.cx(),
        m.cy() - truth.model.cy(),
        stats[0].rms_px,
        stats[0].max_px,
        stats[1].rms_px,
        stats[1].max_px,
        stats[2].rms_px,
        stats[2].max_px,
    );
    stats
}

fn worst_rms(stats: &[RegistrationStats]) -> f64 {
    stats.iter().map(|s| s.rms_px).fold(0.0, f64::max)
}

fn centre_error(truth: &CameraFile, estimate: &CameraFile) -> f64 {
    (truth.pose.as_ref().unwrap().pose.centre() - estimate.pose.as_ref().unwrap().pose.centre())
        .norm()
}

#[test]
fn joint_adjustment_beats_the_two_step_route_with_35_views() {
    // Four independent field campaigns (seeds): one draw can be unlucky, the goal is about
    // the typical result.
    let mut joint_worst = Vec::new();
    for seed in 1..=4 {
        let set = synth(ViewsSpec {
            seed,
            ..ViewsSpec::default()
        });
        let truth = &set.truth.camera;
        let options = GeorefOptions::new("EPSG:2154");
        let joint = solve(&set.views, &options);
        let j = figures(
            &format!("35 views, seed {seed}, joint ML"),
            truth,
            &joint.camera,
        );
        let two = figures(
            &format!("35 views, seed {seed}, two-step (rigid fit)"),
            truth,
            &joint.initial_camera,
        );
        eprintln!(
            "  σ centre {:.4?} m, σ ypr {:.3?}°, σ cx/cy {:.1}/{:.1} px, rms {:.3} px, \
             variance factor {:.2}",
            joint.position_std_m,
            joint.ypr_std_deg,
            joint.intrinsic_std[2],
            joint.intrinsic_std[3],
            joint.rms_px,
            joint.variance_factor
        );
        assert!(centre_error(truth, &joint.camera) < 0.05);
        assert!(worst_rms(&j) < worst_rms(&two), "{j:?} vs {two:?}");
        assert!(joint.antenna_residuals_m.iter().all(|a| !a.3));
        assert!(joint.warnings.is_empty(), "{:?}", joint.warnings);
        assert!(joint.position_std_m.iter().all(|s| *s > 0.0 && *s < 0.05));
        assert_eq!(joint.camera.pose.as_ref().unwrap().crs, "EPSG:2154");
        if seed == 1 {
            let fixed = solve(
                &set.views,
                &GeorefOptions {
                    joint: false,
                    ..options.clone()
                },
            );
            let f = figures(
                "35 views, seed 1, ML with intrinsics fixed",
                truth,
                &fixed.camera,
            );
            assert!(worst_rms(&j) < worst_rms(&f), "{j:?} vs {f:?}");
        }
        joint_worst.push(worst_rms(&j));
    }
    let mean = joint_worst.iter().sum::<f64>() / joint_worst.len() as f64;
    eprintln!("35 views, joint ML: mean over seeds of the worst-range RMS {mean:.2} px");
    assert!(mean <= 2.0, "{joint_worst:?}");
}

#[test]
fn twelve_noisy_views() {
    let set = synth(ViewsSpec {
        views: 12,
        noise_px: 0.5,
        seed: 4,
        ..ViewsSpec::default()
    });
    let truth = &set.truth.camera;
    let joint = solve(&set.views, &GeorefOptions::new("EPSG:2154"));
    let j = figures("12 views at 0.5 px, joint ML", truth, &joint.camera);
    let two = figures("12 views at 0.5 px, two-step", truth, &joint.initial_camera);
    assert!(centre_error(truth, &joint.camera) < 0.1);
    assert!(worst_rms(&j) < worst_rms(&two), "{j:?} vs {two:?}");
}

#[test]
fn a_gps_outlier_is_flagged_and_excluded() {
    let mut set = synth(ViewsSpec::default());
    let bad = 7;
    let Some(GpsPosition::Projected { x, .. }) = &mut set.views.views[bad].antenna else {
        panic!("site-CRS positions expected");
    };
    *x += 1.0;
    let truth = &set.truth.camera;
    let kept = solve(&set.views, &GeorefOptions::new("EPSG:2154"));
    let rejected = solve(
        &set.views,
        &GeorefOptions {
            reject_gps_outliers: true,
            ..GeorefOptions::new("EPSG:2154")
        },
    );
    let flagged: Vec<&str> = kept
        .antenna_residuals_m
        .iter()
        .filter(|a| a.3)
        .map(|a| a.0.as_str())
        .collect();
    assert_eq!(flagged, vec![set.views.views[bad].id.as_str()]);
    let worst = &kept.antenna_residuals_m[bad];
    eprintln!(
        "GPS outlier of 1 m: residual {:.3} m, flagged {}",
        worst.2, worst.3
    );
    assert!(kept.warnings.iter().any(|w| w.contains("outlier")));
    let k = figures("35 views, 1 m GPS outlier kept", truth, &kept.camera);
    let r = figures(
        "35 views, 1 m GPS outlier excluded",
        truth,
        &rejected.camera,
    );
    assert!(rejected.antenna_residuals_m[bad].3);
    assert!(centre_error(truth, &rejected.camera) < 0.05);
    assert!(worst_rms(&r) <= worst_rms(&k) + 0.05, "{r:?} vs {k:?}");
}

#[test]
fn ellipsoidal_heights_with_a_geoid_offset_recover_orthometric_z() {
    let set = synth(ViewsSpec {
        views: 15,
        gps_crs: GpsFrame::Geodetic4979 {
            geoid_offset_m: 44.6,
        },
        ..ViewsSpec::default()
    });
    let truth_z = set.truth.camera.pose.as_ref().unwrap().pose.centre().z;
    let intrinsics = calibrate_intrinsics(&set.views, &IntrinsicsOptions::default()).unwrap();
    let with = georeference(
        &set.views,
        &intrinsics,
        &GeorefOptions {
            height: HeightReference::GeoidOffset(44.6),
            ..GeorefOptions::new("EPSG:2154")
        },
    )
    .unwrap();
    let pose = with.camera.pose.as_ref().unwrap();
    eprintln!(
        "EPSG:4979 + geoid offset: z off by {:.3} m; vertical_reference {:?}",
        pose.pose.centre().z - truth_z,
        pose.vertical_reference
    );
    assert!((pose.pose.centre().z - truth_z).abs() < 0.05);
    assert!(centre_error(&set.truth.camera, &with.camera) < 0.1);
    assert!(pose.vertical_reference.as_deref().unwrap().contains("44.6"));
    assert!(!with.warnings.iter().any(|w| w.contains("ellipsoidal")));

    let without = georeference(&set.views, &intrinsics, &GeorefOptions::new("EPSG:2154")).unwrap();
    let pose = without.camera.pose.as_ref().unwrap();
    assert!((pose.pose.centre().z - truth_z - 44.6).abs() < 0.05);
    assert!(
        without
            .warnings
            .iter()
            .any(|w| w.contains("ellipsoidal") && w.contains("geoid offset")),
        "{:?}",
        without.warnings
    );
    assert!(pose
        .vertical_reference
        .as_deref()
        .unwrap()
        .contains("ellipsoidal"));
}

/// The fixture camera (1280×720) as `sitecast synth series --downscale n` writes it: the
/// image size and fx, fy divided by n, `c' = (c + 0.5)/n − 0.5`, the distortion and the pose
/// unchanged.
fn downscaled_fixture_camera(n: u32) -> CameraFile {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/site-small/camera.json");
    let full = CameraFile::read(&path).unwrap();
    let m = &full.model;
    let [w, h] = m.image_size();
    let s = f64::from(n);
    let model = CameraModel::new(
        [w / n, h / n],
        m.fx() / s,
        m.fy() / s,
        (m.cx() + 0.5) / s - 0.5,
        (m.cy() + 0.5) / s - 0.5,
        m.skew() / s,
        *m.distortion(),
    )
    .unwrap();
    CameraFile { model, ..full }
}

/// `calibrate all` (intrinsics with outlier rejection, then the joint georeferenced
/// adjustment with GPS outliers rejected) on the protocol's 35 views of the fixture camera
/// downscaled to 640×360 and 320×180, with 3 gross corner outliers (5–30 px, as `synth views
/// --outliers 3` draws them: the same pixels on a board 2 or 4 times smaller in the image). A
/// gross corner used to corrupt its view's homography in proportion to its size over the
/// board's, and with it the closed-form start: the 640×360 calibration went to fx 712 and
/// k1 1.14, the 320×180 one failed ("B is not positive definite"). Seed 3 at 320×180 has a
/// 28 px error on a 14 px wide board, which even a greedy worst-corner pruning of the DLT
/// misses.
#[test]
fn small_camera_calibrates() {
    // (downscale, corner noise σ in px, seed); 0.05 px at 320×180 is 0.2 px at full size.
    for (n, noise_px, seed) in [
        (2, 0.2, 1),
        (2, 0.2, 2),
        (4, 0.2, 1),
        (4, 0.2, 2),
        (4, 0.2, 3),
        (4, 0.05, 1),
    ] {
        let camera = downscaled_fixture_camera(n);
        let [w, h] = camera.model.image_size();
        let label = format!("{w}×{h}, {noise_px} px noise, seed {seed}");
        let set = generate_views(
            &camera,
            &ViewsSpec {
                noise_px,
                outliers: 3,
                seed,
                ..ViewsSpec::default()
            },
        )
        .unwrap();
        let intrinsics = calibrate_intrinsics(&set.views, &IntrinsicsOptions::default())
            .unwrap_or_else(|e| panic!("{label}: {e}"));
        assert!(
            intrinsics.warnings.is_empty(),
            "{label}: {:?}",
            intrinsics.warnings
        );
        assert!(
            intrinsics.per_view.iter().all(|v| v.rejected.is_none()),
            "{label}"
        );
        let mut rejected: Vec<(usize, usize)> = intrinsics
            .rejected_corners
            .iter()
            .map(|&(v, c, _)| (v, c))
            .collect();
        rejected.sort_unstable();
        let outliers: Vec<(usize, usize)> =
            set.truth.outliers.iter().map(|&(v, c, _)| (v, c)).collect();
        assert_eq!(rejected, outliers, "{label}: rejected corners");
        // 2·1680 residuals, 9 + 6·35 parameters: E[RMS] = σ·√((3354 − 219)/1677) ≈ 1.367 σ.
        let corners: usize = intrinsics.per_view.iter().map(|v| v.used_corners).sum();
        let expected = noise_px * ((2 * corners - 219) as f64 / corners as f64).sqrt();
        assert!(
            (intrinsics.rms_px / expected - 1.0).abs() < 0.05,
            "{label}: RMS {} px, expected {expected} px",
            intrinsics.rms_px
        );

        let georef = georeference(
            &set.views,
            &intrinsics,
            &GeorefOptions {
                reject_gps_outliers: true,
                ..GeorefOptions::new("EPSG:2154")
            },
        )
        .unwrap_or_else(|e| panic!("{label}: {e}"));
        let flagged: Vec<&str> = georef
            .antenna_residuals_m
            .iter()
            .filter(|a| a.3)
            .map(|a| a.0.as_str())
            .collect();
        // The GPS is clean. At 320×180 with 0.2 px of noise (0.8 px at full size) a target at
        // 28 m is 14 px wide, and the issue-15 outlier test (a likelihood ratio, the whole
        // adjustment solved with and without the antenna) names one antenna of 35 in seeds 2
        // and 3: their intrinsics are 1.2–2 σ off (k1 −0.147 and −0.158, true −0.120), and
        // the far view's corners then put its antenna a metre from its GPS position. Nowhere
        // else, and the registration below holds either way.
        let allowed = if (n, noise_px) == (4, 0.2) { 1 } else { 0 };
        assert!(
            flagged.len() <= allowed,
            "{label}: GPS outliers {flagged:?}"
        );

        // Every intrinsic within 4 of its reported σ, in both steps (a 4σ miss has
        // probability 6e-5 per parameter for a correct σ).
        let truth = intrinsic_vector(&camera.model);
        for (step, model, sd) in [
            (
                "intrinsics",
                &intrinsics.model,
                intrinsics.std_dev.to_array(),
            ),
            ("joint", &georef.camera.model, georef.intrinsic_std),
        ] {
            let est = intrinsic_vector(model);
            for i in 0..INTRINSIC_NAMES.len() {
                let z = (est[i] - truth[i]) / sd[i];
                assert!(
                    z.abs() < 4.0,
                    "{label}, {step}: {} = {} ± {}, true {} ({z:+.1} σ)",
                    INTRINSIC_NAMES[i],
                    est[i],
                    sd[i],
                    truth[i]
                );
            }
        }
        let m = &georef.camera.model;
        eprintln!(
            "{label}: RMS {:.3} px, fx {:.2} ± {:.2} (true {:.2}), fy {:.2} ± {:.2} (true {:.2}), \
             k1 {:.4} ± {:.4} (true {:.4})",
            georef.rms_px,
            m.fx(),
            georef.intrinsic_std[0],
            camera.model.fx(),
            m.fy(),
            georef.intrinsic_std[1],
            camera.model.fy(),
            m.distortion().k1,
            georef.intrinsic_std[4],
            camera.model.distortion().k1,
        );
        assert!(centre_error(&camera, &georef.camera) < 0.05, "{label}");
        // The bound of the 1280×720 end-to-end test (3 px RMS), scaled with the image; the
        // largest error at most twice that.
        let limit = 3.0 * f64::from(w) / 1280.0;
        for s in figures(&label, &camera, &georef.camera) {
            assert!(
                s.rms_px < limit && s.max_px < 2.0 * limit,
                "{label}: registration {} / {} px at {} m",
                s.rms_px,
                s.max_px,
                s.distance_m
            );
        }
    }
}

fn intrinsic_options() -> IntrinsicsOptions {
    IntrinsicsOptions {
        fix_k3: true,
        ..IntrinsicsOptions::default()
    }
}

/// Adds `offset` (metres, east/north/up) to a site-CRS GPS position.
fn displace(position: &mut Option<GpsPosition>, offset: [f64; 3]) {
    let Some(GpsPosition::Projected { x, y, z }) = position else {
        panic!("site-CRS positions expected");
    };
    *x += offset[0];
    *y += offset[1];
    *z += offset[2];
}

/// A blunder of `size` metres in one of a few fixed directions (mostly horizontal, as GPS
/// blunders are: a wrong fix, a transposed digit, a point of another campaign).
fn blunder(k: usize, size: f64) -> [f64; 3] {
    let directions = [
        [1.0, 0.0, 0.0],
        [-0.6, 0.8, 0.0],
        [0.0, -0.96, 0.28],
        [0.707, 0.707, 0.0],
        [-0.8, -0.36, 0.48],
    ];
    directions[k % directions.len()].map(|c| c * size)
}

/// Issue 15, point 1: with up to 20 % of the antennas wrong by 5 m – 5 km, or the camera's own
/// GPS position wrong by up to 300 m, `calibrate all`'s adjustment (GPS outliers rejected)
/// names every blunder and only them, gives the solution of the same views with the blunders
/// deleted by hand, and keeps the registration error within 1.2 × the clean case's (mean over
/// four field campaigns: leaving out 7 of 35 antennas changes one campaign's error by its
/// noise, up or down, by more than that). Both at once (the last case) lose more information
/// than either: there only the first two hold.
#[test]
fn issue15_gps_blunders_cannot_turn_the_camera() {
    let options = GeorefOptions {
        reject_gps_outliers: true,
        ..GeorefOptions::new("EPSG:2154")
    };
    type Case = (&'static str, Vec<(usize, f64)>, Option<f64>);
    let cases: Vec<Case> = vec![
        (
            "one antenna 500 m off (the issue's view 7)",
            vec![(7, 500.0)],
            None,
        ),
        ("one antenna 5 km off", vec![(3, 5000.0)], None),
        (
            "7 antennas (20 %) 5 m – 5 km off",
            vec![
                (2, 5.0),
                (7, 20.0),
                (11, 100.0),
                (16, 500.0),
                (21, 1000.0),
                (26, 3000.0),
                (31, 5000.0),
            ],
            None,
        ),
        (
            "7 neighbouring antennas 5 m off",
            (10..17).map(|k| (k, 5.0)).collect(),
            None,
        ),
        ("camera position 5 m off", vec![], Some(5.0)),
        ("camera position 300 m off", vec![], Some(300.0)),
        (
            "camera position 300 m and 7 antennas 20 m – 5 km off",
            vec![
                (0, 20.0),
                (5, 50.0),
                (9, 200.0),
                (14, 800.0),
                (19, 2000.0),
                (24, 4000.0),
                (29, 5000.0),
            ],
            Some(300.0),
        ),
    ];
    let seeds = 1..=4;
    let mut clean_sum = 0.0;
    let mut case_sums = vec![0.0; cases.len()];
    for seed in seeds.clone() {
        let clean_set = synth(ViewsSpec {
            seed,
            ..ViewsSpec::default()
        });
        let truth = &clean_set.truth.camera;
        let clean = solve(&clean_set.views, &options);
        clean_sum += worst_rms(&figures(
            &format!("seed {seed}, clean"),
            truth,
            &clean.camera,
        ));
        for ((label, antennas, camera_off), sum) in cases.iter().zip(&mut case_sums) {
            let mut set = clean_set.clone();
            let mut deleted = clean_set.clone();
            for &(k, size) in antennas {
                displace(&mut set.views.views[k].antenna, blunder(k, size));
                deleted.views.views[k].antenna = None;
            }
            if let &Some(size) = camera_off {
                displace(&mut set.views.camera_position, blunder(1, size));
                deleted.views.camera_position = None;
            }
            let label = format!("seed {seed}, {label}");
            let result = solve(&set.views, &options);
            *sum += worst_rms(&figures(&label, truth, &result.camera));
            let mut named: Vec<&str> = result
                .antenna_residuals_m
                .iter()
                .filter(|a| a.3)
                .map(|a| a.0.as_str())
                .collect();
            named.sort_unstable();
            let mut expected: Vec<&str> = antennas
                .iter()
                .map(|&(k, _)| set.views.views[k].id.as_str())
                .collect();
            expected.sort_unstable();
            assert_eq!(named, expected, "{label}: antennas named as blunders");
            assert_eq!(
                result.camera_position_outlier,
                camera_off.is_some(),
                "{label}: camera position named as a blunder"
            );
            assert!(
                result.warnings.iter().any(|w| w.contains("outlier")),
                "{label}: {:?}",
                result.warnings
            );
            // Exclusion really excludes: the answer is that of the views without the blunders
            // (to the adjustment's convergence: 1e-4° is 0.002 px at this focal length).
            let by_hand = solve(&deleted.views, &options);
            let (a, b) = (
                &result.camera.pose.as_ref().unwrap().pose,
                &by_hand.camera.pose.as_ref().unwrap().pose,
            );
            assert!(
                (a.centre() - b.centre()).norm() < 1e-4 && a.rotation_angle_to_deg(b) < 1e-4,
                "{label}: not the solution without the blunders: {} m, {}°, by hand flags {:?}",
                (a.centre() - b.centre()).norm(),
                a.rotation_angle_to_deg(b),
                by_hand
                    .antenna_residuals_m
                    .iter()
                    .filter(|a| a.3)
                    .map(|a| &a.0)
                    .collect::<Vec<_>>()
            );
        }
    }
    let clean_mean = clean_sum / 4.0;
    for ((label, antennas, camera_off), sum) in cases.iter().zip(&case_sums) {
        let mean = sum / 4.0;
        eprintln!("{label}: mean worst-range RMS {mean:.3} px, clean {clean_mean:.3} px");
        if antennas.is_empty() || camera_off.is_none() {
            assert!(
                mean <= 1.2 * clean_mean,
                "{label}: {mean:.3} px against {clean_mean:.3} px"
            );
        }
    }
}
