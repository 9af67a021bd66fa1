//! Ground-control-point resection of the fixture camera: outliers, planar sets, files.

use std::path::PathBuf;

use sitecast_calib::georef::HeightReference;
use sitecast_calib::pnp::{read_gcp_csv, resect, Gcp, PnpOptions};
use sitecast_calib::registration::registration_error;
use sitecast_camera::nalgebra::{Point2, Vector3};
use sitecast_camera::CameraFile;

fn fixture_camera() -> CameraFile {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/site-small/camera.json");
    CameraFile::read(&path).unwrap()
}

/// Deterministic standard normal draws (SplitMix64 + Box–Muller).
struct Normal(u64);

impl Normal {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn draw(&mut self) -> f64 {
        let (a, b) = (self.uniform().max(1e-300), self.uniform());
        (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
    }
}

/// GCPs seen by the true camera: on the flat ground 12 m below it (lower part of the image)
/// and on building walls and roofs at 40–400 m (upper part), with pixel noise.
fn gcps(camera: &CameraFile, ground_only: bool, noise_px: f64, seed: u64) -> Vec<Gcp> {
    let pose = &camera.pose.as_ref().unwrap().pose;
    let ground_z = pose.centre().z - 12.0;
    let (w, h) = (camera.model.width() as f64, camera.model.height() as f64);
    let mut rng = Normal(seed);
    let mut out = Vec::new();
    let rows: &[f64] = if ground_only {
        &[0.62, 0.75, 0.88, 0.97]
    } else {
        &[0.08, 0.3, 0.7, 0.95]
    };
    let mut k = 0;
    for (ri, &fv) in rows.iter().enumerate() {
        for &fu in &[0.05, 0.37, 0.66, 0.95] {
            k += 1;
            let pixel = Point2::new(fu * (w - 1.0), fv * (h - 1.0));
            let ray = pose.ray_to_world(&camera.model.unproject(&pixel).unwrap().into_inner());
            let range = if !ground_only && ri < 2 {
                // A building point: a façade or roof corner at 40–400 m, which constrains
                // the rotation where the ground points nearby constrain the centre.
                40.0 + 120.0 * ((k * 7) % 4) as f64
            } else {
                (ground_z - pose.centre().z) / ray.z
            };
            let world = pose.centre() + ray * range;
            let noisy = pixel + Vector3::new(rng.draw(), rng.draw(), 0.0).xy() * noise_px;
            out.push(Gcp {
                id: format!("g{k}"),
                pixel: noisy,
                world: [world.x, world.y, world.z],
            });
        }
    }
    out
}

fn angle_and_offset(truth: &CameraFile, est: &CameraFile) -> (f64, f64) {
    let (t, e) = (
        &truth.pose.as_ref().unwrap().pose,
        &est.pose.as_ref().unwrap().pose,
    );
    (t.rotation_angle_to_deg(e), (t.centre() - e.centre()).norm())
}

#[test]
fn gcps_with_gross_outliers_give_the_pose() {
    let truth = fixture_camera();
    let mut g = gcps(&truth, false, 1.0, 7);
    g.truncate(12);
    for (k, shift) in [(1, [40.0, -25.0]), (6, [-60.0, 10.0]), (10, [15.0, 35.0])] {
        g[k].pixel += sitecast_camera::nalgebra::Vector2::from(shift);
    }
    let r = resect(&truth.model, &g, "EPSG:2154", &PnpOptions::default()).unwrap();
    let (angle, offset) = angle_and_offset(&truth, &r.camera);
    eprintln!(
        "PnP, 12 GCPs (1 px noise, 3 outliers): centre off by {offset:.3} m, rotation by \
         {angle:.4}°, rms {:.2} px, σ centre {:?} m, σ ypr {:?}°",
        r.rms_px, r.position_std_m, r.ypr_std_deg
    );
    let flagged: Vec<usize> = (0..12).filter(|&k| !r.inliers[k]).collect();
    assert_eq!(flagged, vec![1, 6, 10]);
    // 1 px is 0.05° at this focal length (1108 px), so with 9 inliers the pose is good to a
    // few hundredths of a degree: check against the propagated σ and absolute bounds.
    let sigma_c = r.position_std_m.iter().map(|s| s * s).sum::<f64>().sqrt();
    let sigma_a = r.ypr_std_deg.iter().fold(0.0f64, |m, s| m.max(*s));
    assert!(
        offset < 0.15 && offset < 3.0 * sigma_c,
        "{offset} vs σ {sigma_c}"
    );
    assert!(
        angle < 0.1 && angle < 3.0 * sigma_a,
        "{angle} vs σ {sigma_a}"
    );
    assert!(r.rms_px < 1.6 && r.residuals_px[6] > 30.0);
    let reg = registration_error(&truth, &r.camera, &[50.0, 500.0, 5000.0], 20.0);
    eprintln!(
        "PnP registration RMS px at 50 m {:.2}, 500 m {:.2}, 5 km {:.2}",
        reg[0].rms_px, reg[1].rms_px, reg[2].rms_px
    );
    // About the GCP pixel noise, as it should be for 9 inliers at 1 px.
    assert!(reg.iter().all(|s| s.rms_px < 1.5), "{reg:?}");
}

#[test]
fn planar_gcps_on_flat_ground_work() {
    let truth = fixture_camera();
    let g = gcps(&truth, true, 0.5, 3);
    assert!(g.iter().all(|p| (p.world[2] - g[0].world[2]).abs() < 1e-6));
    let r = resect(&truth.model, &g, "EPSG:2154", &PnpOptions::default()).unwrap();
    let (angle, offset) = angle_and_offset(&truth, &r.camera);
    eprintln!(
        "PnP, 16 planar GCPs (0.5 px noise): centre off by {offset:.3} m, rotation by {angle:.4}°"
    );
    assert!(r.inliers.iter().all(|&b| b));
    assert!(offset < 0.15 && angle < 0.05, "{offset} {angle}");
}

#[test]
fn too_few_and_collinear_gcps_are_errors() {
    let truth = fixture_camera();
    let g = gcps(&truth, false, 0.0, 1);
    let e = resect(&truth.model, &g[..3], "EPSG:2154", &PnpOptions::default()).unwrap_err();
    assert!(e.to_string().contains("at least 4"), "{e}");
    // Points along one line on the ground.
    let pose = &truth.pose.as_ref().unwrap().pose;
    let line: Vec<Gcp> = (0..6)
        .map(|k| {
            let w = pose.centre() + pose.optical_axis_world() * (20.0 + 10.0 * k as f64)
                - Vector3::z() * 3.0;
            let px = truth.model.project(&pose.world_to_camera(&w)).unwrap();
            Gcp {
                id: k.to_string(),
                pixel: px,
                world: [w.x, w.y, w.z],
            }
        })
        .collect();
    let e = resect(&truth.model, &line, "EPSG:2154", &PnpOptions::default()).unwrap_err();
    assert!(e.to_string().contains("collinear"), "{e}");
}

#[test]
fn gcp_csv_round_trip_into_the_resection() {
    let truth = fixture_camera();
    let g = gcps(&truth, false, 0.3, 5);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("gcp.csv");
    let mut text = String::from("# surveyed 2024\nid,u,v,x,y,z,note\n");
    for p in &g {
        text += &format!(
            "{},{},{},{},{},{},ok\n",
            p.id, p.pixel.x, p.pixel.y, p.world[0], p.world[1], p.world[2]
        );
    }
    std::fs::write(&path, text).unwrap();
    let read = read_gcp_csv(&path, None, "EPSG:2154", HeightReference::AsGiven).unwrap();
    assert_eq!(read, g);
    let r = resect(&truth.model, &read, "EPSG:2154", &PnpOptions::default()).unwrap();
    let (angle, offset) = angle_and_offset(&truth, &r.camera);
    assert!(offset < 0.05 && angle < 0.05, "{offset} {angle}");
}
