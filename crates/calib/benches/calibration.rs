//! Calibration speed on the field protocol of the issue: 35 views of an 8×6 board of 0.15 m
//! squares at 6–28 m, 0.2 px corner noise, 2 cm GPS, a 1920×1080 camera.
//!
//! Benchmarks the intrinsic calibration (goal: faster than OpenCV's `calibrateCamera` on the
//! same corners) and the joint georeferenced adjustment (goal: under a second). The views are
//! written to `$TMPDIR/sitecast_bench_views35.json`; when `SITECAST_PEER_PYTHON` names a
//! Python with OpenCV (`make peers`), the bench also runs `shared/peers/calibrate_opencv.py`
//! on that file in the same run and prints the time ratio.

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion};
use sitecast_calib::georef::{georeference, GeorefOptions};
use sitecast_calib::intrinsics::{calibrate_intrinsics, IntrinsicsOptions};
use sitecast_synth::{field_camera, generate_views, ViewsSpec};

/// Median wall time of `runs` calls, seconds.
fn median_seconds(runs: usize, mut f: impl FnMut()) -> f64 {
    let mut times: Vec<f64> = (0..runs)
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64()
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[runs / 2]
}

/// OpenCV's figures on the same views: its printed line and its median time over `runs`.
fn opencv_peer(python: &str, views: &Path, runs: usize) -> Option<(String, f64)> {
    let script =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/peers/calibrate_opencv.py");
    let mut lines = vec![];
    for _ in 0..runs {
        let out = Command::new(python).arg(&script).arg(views).output().ok()?;
        if !out.status.success() {
            eprintln!("peer failed: {}", String::from_utf8_lossy(&out.stderr));
            return None;
        }
        lines.push(String::from_utf8_lossy(&out.stdout).trim().to_string());
    }
    let mut seconds: Vec<f64> = lines
        .iter()
        .filter_map(|l| l.split_whitespace().last()?.parse().ok())
        .collect();
    seconds.sort_by(f64::total_cmp);
    Some((lines[0].clone(), *seconds.get(runs / 2)?))
}

fn bench(c: &mut Criterion) {
    let data = generate_views(&field_camera(), &ViewsSpec::default()).expect("synthetic views");
    let path = std::env::temp_dir().join("sitecast_bench_views35.json");
    data.views.write(&path).expect("views written");
    let options = IntrinsicsOptions::default();
    let intrinsics = calibrate_intrinsics(&data.views, &options).expect("calibration");
    let georef_options = GeorefOptions::new("EPSG:2154");
    let georef = georeference(&data.views, &intrinsics, &georef_options).expect("georef");
    eprintln!(
        "sitecast: intrinsics RMS {:.5} px (fx {:.3} fy {:.3} cx {:.3} cy {:.3}); joint \
         adjustment RMS {:.5} px; views in {}",
        intrinsics.rms_px,
        intrinsics.model.fx(),
        intrinsics.model.fy(),
        intrinsics.model.cx(),
        intrinsics.model.cy(),
        georef.rms_px,
        path.display()
    );
    if let Ok(python) = std::env::var("SITECAST_PEER_PYTHON") {
        let ours = median_seconds(15, || {
            calibrate_intrinsics(&data.views, &options).expect("calibration");
        });
        match opencv_peer(&python, &path, 15) {
            Some((line, theirs)) => eprintln!(
                "OpenCV calibrateCamera: {line}\nsame run, median of 15: sitecast {:.1} ms, \
                 OpenCV {:.1} ms: sitecast takes {:.2}× OpenCV's time",
                ours * 1e3,
                theirs * 1e3,
                ours / theirs
            ),
            None => eprintln!("OpenCV peer unavailable: run `make peers`"),
        }
    }
    c.bench_function("calibrate_intrinsics 35 views", |b| {
        b.iter(|| calibrate_intrinsics(&data.views, &options).expect("calibration"))
    });
    c.bench_function("georeference joint adjustment 35 views", |b| {
        b.iter(|| georeference(&data.views, &intrinsics, &georef_options).expect("georef"))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
