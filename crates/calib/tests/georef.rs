//! Georeferenced pose from GPS-tagged synthetic views of a known camera: the joint ML
//! adjustment against the two-step route, with few noisy views, GPS outliers and heights.
//!
//! Figures are printed (`cargo test -p sitecast-calib --test georef -- --nocapture`) so that
//! they can be quoted.

use sitecast_calib::georef::{georeference, GeorefOptions, GeorefResult, HeightReference};
use sitecast_calib::intrinsics::{calibrate_intrinsics, IntrinsicsOptions};
use sitecast_calib::registration::{registration_error, RegistrationStats};
use sitecast_calib::views::{GpsPosition, ViewsFile};
use sitecast_camera::CameraFile;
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

fn intrinsic_options() -> IntrinsicsOptions {
    IntrinsicsOptions {
        fix_k3: true,
        ..IntrinsicsOptions::default()
    }
}
