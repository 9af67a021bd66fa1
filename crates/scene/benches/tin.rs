//! TIN simplification of a 2001×2001 grid (≈1 m cells) at 0.5 m and 0.1 m, smooth and rough
//! (lidar-like) terrain, against pydelatin on the same grid in the same run (the issue's
//! reference regime: smooth ≈ 274 k triangles at 0.1 m, rough ≈ 1.09 M at 0.5 m and ≈ 5.6 M at
//! 0.1 m for pydelatin).
//!
//! Each grid is saved as `$TMPDIR/sitecast_tin_<terrain>.npy`; when `SITECAST_PEER_PYTHON`
//! names a Python with pydelatin (`make peers`; `make bench-scene` sets it), the peer
//! `shared/peers/tin_pydelatin.py` beside the repository runs on that file and a comparison table is printed
//! before criterion's own measurements: medians of `SITECAST_TIN_REPS` (default 3) alternating
//! runs of each side, the figures to quote. Criterion measures the rough cases only when
//! `SITECAST_TIN_CRITERION_ROUGH` is set; `SITECAST_TIN_ONLY=rough_0.5` keeps the cases whose
//! name contains it.

use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion};
use sitecast_scene::terrain::{max_vertical_error, tin_from_grid};

const N: usize = 2001;

/// Deterministic hash noise in [-1, 1) of a lattice point and a seed.
fn hash(x: i64, y: i64, seed: u64) -> f64 {
    let mut h = (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ seed.wrapping_mul(0x1656_67B1_9E37_79F9);
    h ^= h >> 31;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 29;
    (h >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

/// Value noise of wavelength `s` cells (smoothstep-interpolated lattice hash), in [-1, 1].
fn value(x: f64, y: f64, s: f64, seed: u64) -> f64 {
    let (fx, fy) = (x / s, y / s);
    let (ix, iy) = (fx.floor(), fy.floor());
    let (tx, ty) = (fx - ix, fy - iy);
    let (tx, ty) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
    let (ix, iy) = (ix as i64, iy as i64);
    let a = hash(ix, iy, seed);
    let b = hash(ix + 1, iy, seed);
    let c = hash(ix, iy + 1, seed);
    let d = hash(ix + 1, iy + 1, seed);
    a + (b - a) * tx + (c - a) * ty + (a - b - c + d) * tx * ty
}

/// Fractal sum of `octaves` value noises: amplitude `a` at wavelength `s`, then ×`gain` and ½.
fn fbm(x: f64, y: f64, mut a: f64, mut s: f64, octaves: u64, gain: f64, seed: u64) -> f64 {
    let mut z = 0.0;
    for o in 0..octaves {
        z += a * value(x, y, s, seed + o);
        a *= gain;
        s /= 2.0;
    }
    z
}

/// Hills of tens of metres: 7 octaves of relief from 800 m (±40 m) down to 12.5 m wavelength,
/// 1 m cells. Tuned so pydelatin gives ≈ 274 k triangles at 0.1 m (the smooth case).
fn smooth(x: usize, y: usize) -> f64 {
    200.0 + fbm(x as f64, y as f64, 40.0, 800.0, 7, 0.535, 0)
}

/// Smooth terrain plus lidar-like roughness: spatially correlated relief from 8 m down to 1 m
/// wavelength (±1.2 m at 8 m, ×0.6 per octave: vegetation, rocks, micro-relief) and ±5 cm
/// uncorrelated sensor noise. Tuned so pydelatin gives ≈ 1.09 M triangles at 0.5 m and
/// ≈ 5.6 M at 0.1 m (the rough case).
fn rough(x: usize, y: usize) -> f64 {
    let (xf, yf) = (x as f64, y as f64);
    smooth(x, y) + fbm(xf, yf, 1.2, 8.0, 4, 0.6, 100) + 0.05 * hash(x as i64, y as i64, 999)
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
    let python = std::env::var("SITECAST_PEER_PYTHON").ok()?;
    let script =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/peers/tin_pydelatin.py");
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

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn tin(c: &mut Criterion) {
    let dir = PathBuf::from(std::env::var("TMPDIR").unwrap_or("/tmp".into()));
    // Repetitions of the side-by-side timing (ours and the peer alternating).
    let reps: usize = std::env::var("SITECAST_TIN_REPS")
        .ok()
        .and_then(|r| r.parse().ok())
        .unwrap_or(3)
        .max(1);
    // Criterion's own repetitions of the rough cases take minutes; opt in.
    let criterion_rough = std::env::var_os("SITECAST_TIN_CRITERION_ROUGH").is_some();
    let cases = [
        ("smooth", smooth as fn(usize, usize) -> f64),
        ("rough", rough),
    ];
    // Only the cases whose `<terrain>_<max error>m` name contains this.
    let only = std::env::var("SITECAST_TIN_ONLY").unwrap_or_default();
    let mut group = c.benchmark_group("tin_2001");
    group.sample_size(10);
    for (name, f) in cases {
        let z = grid(f);
        let path = dir.join(format!("sitecast_tin_{name}.npy"));
        if let Err(e) = write_npy(&path, &z) {
            eprintln!("cannot write {}: {e}", path.display());
        }
        for max_error in [0.5f32, 0.1] {
            if !format!("{name}_{max_error}m").contains(&only) {
                continue;
            }
            let (mut ours_s, mut peer_s) = (Vec::new(), Vec::new());
            let (mut ours, mut peer_tris) = (None, None);
            for _ in 0..reps {
                let t = Instant::now();
                let tin = tin_from_grid(&z, N, N, max_error);
                ours_s.push(t.elapsed().as_secs_f64());
                ours = Some(tin);
                if let Some((tris, s)) = peer(&path, max_error) {
                    peer_s.push(s);
                    peer_tris = Some(tris);
                }
            }
            let Some(ours) = ours else { continue };
            let seconds = median(ours_s);
            let measured = max_vertical_error(&z, N, &ours);
            let line = match peer_tris {
                Some(tris) => {
                    let s = median(peer_s);
                    format!(
                        "pydelatin {s:.3} s {tris} triangles | speed-up {:.2}x, triangles {:.3}x",
                        s / seconds,
                        ours.triangles.len() as f64 / tris as f64
                    )
                }
                None => "pydelatin not available".into(),
            };
            println!(
                "{name} {max_error} m (median of {reps}): ours {seconds:.3} s {} triangles (max error {measured:.4} m) | {line}",
                ours.triangles.len()
            );
            if name == "smooth" || criterion_rough {
                group.bench_function(format!("{name}_{max_error}m"), |b| {
                    b.iter(|| tin_from_grid(black_box(&z), N, N, max_error))
                });
            }
        }
    }
    group.finish();
}

criterion_group!(benches, tin);
criterion_main!(benches);
