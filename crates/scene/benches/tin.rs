//! TIN simplification of a 2001×2001 grid (≈1 m cells) at 0.5 m and 0.1 m, smooth and rough
//! (lidar-like) terrain, against pydelatin on the same grid in the same run.
//!
//! Each grid is saved as `$TMPDIR/sitecast_tin_<terrain>.npy`; when `/tmp/peers/bin/python`
//! and `/work/shared/peers/tin_pydelatin.py` exist (override with `SITECAST_PEER_PYTHON`,
//! `SITECAST_PEER_SCRIPT`), the peer runs on that file and a comparison table is printed
//! before criterion's own measurements.

use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion};
use sitecast_scene::terrain::{max_vertical_error, tin_from_grid};

const N: usize = 2001;

/// Deterministic noise in [-1, 1].
fn noise(x: usize, y: usize) -> f64 {
    let mut h = (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    h ^= h >> 31;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 29;
    (h >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

/// Sum of Gaussian hills and low-frequency waves, metres over 1 m cells.
fn smooth(x: usize, y: usize) -> f64 {
    let (x, y) = (x as f64, y as f64);
    let hills = [
        (400.0, 500.0, 300.0, 40.0),
        (1500.0, 700.0, 250.0, 25.0),
        (900.0, 1500.0, 400.0, 60.0),
        (1700.0, 1700.0, 150.0, 15.0),
    ];
    let g: f64 = hills
        .iter()
        .map(|&(cx, cy, s, a)| a * (-((x - cx).powi(2) + (y - cy).powi(2)) / (2.0 * s * s)).exp())
        .sum();
    200.0 + g + 6.0 * (x / 170.0).sin() * (y / 230.0).cos() + 3.0 * ((x + y) / 90.0).sin()
}

/// Smooth terrain plus lidar-like roughness: ±0.6 m white noise and 1 m metre-scale bumps.
fn rough(x: usize, y: usize) -> f64 {
    smooth(x, y) + 0.6 * noise(x, y) + 0.5 * (x as f64 / 3.1).sin() * (y as f64 / 4.3).sin()
}

fn grid(f: fn(usize, usize) -> f64) -> Vec<f32> {
    (0..N * N).map(|i| f(i % N, i / N) as f32).collect()
}

/// Writes a NumPy v1.0 `.npy` file of `<f4`, shape (N, N), C order.
fn write_npy(path: &Path, z: &[f32]) -> std::io::Result<()> {
    let dict = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({N}, {N}), }}");
    // magic (6) + version (2) + header length (2) + dict + padding + '\n', a multiple of 64.
    let unpadded = 10 + dict.len() + 1;
    let header = format!(
        "{dict}{}\n",
        " ".repeat(unpadded.div_ceil(64) * 64 - unpadded)
    );
    let mut bytes = Vec::with_capacity(10 + header.len() + 4 * z.len());
    bytes.extend_from_slice(b"\x93NUMPY\x01\x00");
    bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    for v in z {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    std::fs::write(path, bytes)
}

/// pydelatin's `triangles vertices seconds` on `path`, if the peer is installed.
fn peer(path: &Path, max_error: f32) -> Option<(usize, f64)> {
    let python = std::env::var("SITECAST_PEER_PYTHON").unwrap_or("/tmp/peers/bin/python".into());
    let script = std::env::var("SITECAST_PEER_SCRIPT")
        .unwrap_or("/work/shared/peers/tin_pydelatin.py".into());
    let out = Command::new(python)
        .arg(script)
        .arg(path)
        .arg(max_error.to_string())
        .output()
        .ok()?;
    let text = String::from_utf8_lossy(&out.stdout);
    let f: Vec<&str> = text.split_whitespace().collect();
    Some((f.first()?.parse().ok()?, f.get(2)?.parse().ok()?))
}

fn tin(c: &mut Criterion) {
    let dir = PathBuf::from(std::env::var("TMPDIR").unwrap_or("/tmp".into()));
    let cases = [
        ("smooth", smooth as fn(usize, usize) -> f64),
        ("rough", rough),
    ];
    let mut group = c.benchmark_group("tin_2001");
    group.sample_size(10);
    for (name, f) in cases {
        let z = grid(f);
        let path = dir.join(format!("sitecast_tin_{name}.npy"));
        if let Err(e) = write_npy(&path, &z) {
            eprintln!("cannot write {}: {e}", path.display());
        }
        for max_error in [0.5f32, 0.1] {
            let t = Instant::now();
            let ours = tin_from_grid(&z, N, N, max_error);
            let seconds = t.elapsed().as_secs_f64();
            let measured = max_vertical_error(&z, N, &ours);
            let line = match peer(&path, max_error) {
                Some((tris, s)) => format!(
                    "pydelatin {s:.3} s {tris} triangles | speed-up {:.2}x, triangles {:.3}x",
                    s / seconds,
                    ours.triangles.len() as f64 / tris as f64
                ),
                None => "pydelatin not available".into(),
            };
            println!(
                "{name} {max_error} m: ours {seconds:.3} s {} triangles (max error {measured:.4} m) | {line}",
                ours.triangles.len()
            );
            group.bench_function(format!("{name}_{max_error}m"), |b| {
                b.iter(|| tin_from_grid(black_box(&z), N, N, max_error))
            });
        }
    }
    group.finish();
}

criterion_group!(benches, tin);
criterion_main!(benches);
