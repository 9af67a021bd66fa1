//! The contrast descriptor of 1920 × 1080 colour JPEGs (quality 90, what cameras deliver) as
//! `sitecast visibility estimate` measures it: images per second of decoding plus the
//! descriptor ([`measure`]), against decoding alone ([`read_luminance_levels`], the reader
//! `measure` uses, into 8-bit levels and nothing more) with the same parallelism, in the same
//! run. Estimation should be limited by decoding (issue 14:
//! at least 90 % of its rate). The inversion of the model per image costs microseconds and is
//! not timed.
//!
//! `SITECAST_ESTIMATE_IMAGES` (default 48) images — a sky band over procedural ground with a
//! building grid and noise — are written once into `$TMPDIR/sitecast_estimate_bench_<N>/`; each
//! pass over them is timed `SITECAST_ESTIMATE_REPEATS` times (default 5), alternating decoding
//! and estimation, and the median ratio is printed, at each descriptor scale (images averaged
//! over 1², 2² and 4² pixel blocks first: `--scale`). Criterion then times both over 8 images
//! at full scale. `SITECAST_ESTIMATE_SCALE=2` measures that scale only.

use std::path::{Path, PathBuf};
use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion};
use image::codecs::jpeg::JpegEncoder;
use rayon::prelude::*;
use sitecast_visibility::contrast::scale::SCALES;
use sitecast_visibility::contrast::{descriptor, detect_saturation, Image, Weights};
use sitecast_visibility::measure::measure;
use sitecast_visibility::series::{read_luminance_levels, LuminanceLevels};

const W: usize = 1920;
const H: usize = 1080;
const SKY_ROWS: usize = 300;

fn env(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// A value in [0, 1) from an integer, deterministic.
fn hash(mut x: u64) -> f64 {
    x = x.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    x ^= x >> 31;
    x = x.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    (x >> 11) as f64 / (1u64 << 53) as f64
}

fn images(count: usize) -> Vec<PathBuf> {
    let dir = std::env::temp_dir().join(format!("sitecast_estimate_bench_{count}"));
    std::fs::create_dir_all(&dir).unwrap();
    (0..count)
        .into_par_iter()
        .map(|k| {
            let path = dir.join(format!("{k:04}.jpg"));
            if !path.exists() {
                let mut rgb = vec![0u8; W * H * 3];
                for y in 0..H {
                    for x in 0..W {
                        let v = if y < SKY_ROWS {
                            200.0
                        } else {
                            let parcel = hash(((x / 40) * 977 + (y / 25)) as u64) * 60.0;
                            let window = if (x / 12 + y / 9) % 5 == 0 { 30.0 } else { 0.0 };
                            50.0 + parcel + window
                        };
                        let noise = 6.0 * (hash((k * W * H + y * W + x) as u64) - 0.5);
                        let level = (v * (0.8 + 0.01 * k as f64) + noise).clamp(0.0, 255.0) as u8;
                        rgb[(y * W + x) * 3..(y * W + x) * 3 + 3].copy_from_slice(&[level; 3]);
                    }
                }
                let mut bytes = Vec::new();
                JpegEncoder::new_with_quality(&mut bytes, 90)
                    .encode(&rgb, W as u32, H as u32, image::ExtendedColorType::Rgb8)
                    .unwrap();
                std::fs::write(&path, bytes).unwrap();
            }
            path
        })
        .collect()
}

fn weights(scale: usize) -> Weights {
    let n = W * H;
    let sky: Vec<bool> = (0..n).map(|i| i / W < SKY_ROWS).collect();
    let lambertian: Vec<f32> = (0..n)
        .map(|i| if (i % W) % 3 == 0 { 0.9 } else { 0.5 })
        .collect();
    let range: Vec<f32> = (0..n).map(|i| 30.0 + (i / W) as f32).collect();
    Weights::at_scale(W, H, &lambertian, &range, &sky, 0.0, scale).unwrap()
}

fn decode(path: &Path) -> LuminanceLevels {
    read_luminance_levels(path, Some((W as u32, H as u32)), Vec::new()).unwrap()
}

fn decode_all(paths: &[PathBuf]) -> f64 {
    paths.par_iter().map(|p| decode(p).unit()).sum()
}

fn estimate_all(paths: &[PathBuf], weights: &Weights) -> f64 {
    paths
        .par_iter()
        .map(|p| measure(p, weights, 1.0).unwrap().scene_contrast())
        .sum()
}

fn bench(c: &mut Criterion) {
    let paths = images(env("SITECAST_ESTIMATE_IMAGES", 48));
    decode_all(&paths);
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let levels = decode(&paths[0]);
    let image = Image::levels(&levels, 1.0);
    let time = |f: &dyn Fn() -> f64| {
        let t = Instant::now();
        for _ in 0..20 {
            std::hint::black_box(f());
        }
        t.elapsed().as_secs_f64() / 20.0 * 1e3
    };
    // `SITECAST_ESTIMATE_SCALE` measures one scale only (for a profile of it).
    let only = std::env::var("SITECAST_ESTIMATE_SCALE")
        .ok()
        .and_then(|v| v.parse::<usize>().ok());
    for scale in SCALES.into_iter().filter(|s| only.is_none_or(|o| o == *s)) {
        let weights = weights(scale);
        let mut ratios = Vec::new();
        let (mut decode_rate, mut estimate_rate) = (Vec::new(), Vec::new());
        for _ in 0..env("SITECAST_ESTIMATE_REPEATS", 5) {
            let t = Instant::now();
            std::hint::black_box(decode_all(&paths));
            let decode = t.elapsed().as_secs_f64();
            let t = Instant::now();
            std::hint::black_box(estimate_all(&paths, &weights));
            let estimate = t.elapsed().as_secs_f64();
            ratios.push(decode / estimate);
            decode_rate.push(paths.len() as f64 / decode);
            estimate_rate.push(paths.len() as f64 / estimate);
        }
        println!(
            "estimate, scale {scale}: {} colour JPEGs of {W}×{H} on {} threads: decoding {:.1} \
             images/s, decoding + descriptor {:.1} images/s — {:.1} % of decoding's rate \
             (median of {} runs)",
            paths.len(),
            rayon::current_num_threads(),
            median(&mut decode_rate),
            median(&mut estimate_rate),
            100.0 * median(&mut ratios),
            ratios.len()
        );
        // The descriptor alone on one decoded image, one thread: what it adds to decoding.
        let decode_ms = time(&|| decode(&paths[0]).unit());
        let descriptor_ms = time(&|| descriptor(&image, &weights).unwrap().m);
        let saturation_ms = time(&|| f64::from(detect_saturation(&image).unwrap_or(0.0)));
        println!(
            "  one thread, one image: decoding {decode_ms:.2} ms, descriptor {descriptor_ms:.2} \
             ms (of which the saturation check {saturation_ms:.2} ms)"
        );
    }
    let weights = weights(1);
    let few = &paths[..8.min(paths.len())];
    let mut group = c.benchmark_group("estimate");
    group.sample_size(10);
    group.bench_function("decode 8 images", |b| b.iter(|| decode_all(few)));
    group.bench_function("decode + descriptor 8 images", |b| {
        b.iter(|| estimate_all(few, &weights))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
