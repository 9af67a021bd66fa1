//! Time to calibrate the intrinsics from sitecast_synth's default field protocol: 35 views of
//! an 8×6 board, 0.2 px corner noise. Writes the views to `$TMPDIR/sitecast_bench_views35.json`
//! so that OpenCV's `calibrateCamera` can be timed on the same corners
//! (`/work/shared/peers/calibrate_opencv.py`).

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::Point3;
use sitecast_calib::intrinsics::{calibrate_intrinsics, IntrinsicsOptions};
use sitecast_camera::{CameraFile, CameraModel, Distortion, GeoPose, Pose};
use sitecast_synth::{generate_views, ViewsSpec};

fn bench(c: &mut Criterion) {
    let model = CameraModel::new(
        [1920, 1080],
        1660.0,
        1662.5,
        968.4,
        536.9,
        0.0,
        Distortion {
            k1: -0.12,
            k2: 0.05,
            p1: 3e-4,
            p2: -2e-4,
            k3: 0.0,
        },
    )
    .expect("valid camera");
    let camera = CameraFile {
        model,
        pose: Some(GeoPose {
            crs: "EPSG:2154".into(),
            vertical_reference: None,
            pose: Pose::from_yaw_pitch_roll_deg(
                30.0,
                -5.0,
                0.0,
                Point3::new(628000.0, 6848000.0, 180.0),
            ),
        }),
        extra: Default::default(),
    };
    let data = generate_views(&camera, &ViewsSpec::default()).expect("synthetic views");
    let path = std::env::temp_dir().join("sitecast_bench_views35.json");
    data.views.write(&path).expect("views written");
    let options = IntrinsicsOptions::default();
    let r = calibrate_intrinsics(&data.views, &options).expect("calibration");
    let m = &r.model;
    let d = m.distortion();
    eprintln!(
        "sitecast: rms {:.5} px, fx {:.3} fy {:.3} cx {:.3} cy {:.3}, k {:.6} {:.6} {:.6} {:.6} \
         {:.6}, {} iterations; views in {}",
        r.rms_px,
        m.fx(),
        m.fy(),
        m.cx(),
        m.cy(),
        d.k1,
        d.k2,
        d.p1,
        d.p2,
        d.k3,
        r.iterations,
        path.display()
    );
    c.bench_function("calibrate_intrinsics 35 views", |b| {
        b.iter(|| calibrate_intrinsics(&data.views, &options).expect("calibration"))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
