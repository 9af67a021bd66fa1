//! The Lambertian confidence map of a series of 1920 × 1080 8-bit PNGs: images per second
//! and CPU time per image against decoding alone (the baseline: `image::open` of the same
//! images with the same parallelism, timed just before each map; the map should be limited
//! by image decoding; CPU time is the steadier figure on a shared machine), and peak memory
//! (VmHWM of a fresh child process running the one map, and in this process after a reset
//! through `/proc/self/clear_refs`) for two series lengths (it should not grow with the
//! number of images).
//!
//! `SITECAST_LAMBERTIAN_IMAGES` (default 100) sets the longer series; the shorter one is a
//! fifth of it (`SITECAST_LAMBERTIAN_IMAGES=500` compares 100 with 500 images, as issue 6
//! asks). The images — a sky band of constant luminance over ground of procedural albedo
//! under a daily light curve, all × a per-image camera gain, plus noise so that PNG
//! compression is realistic (≈ 1 MB each) — are written once into
//! `$TMPDIR/sitecast_lambertian_bench_<N>/` and reused by later runs; every image is decoded
//! once before anything is timed. Two profiles are timed: `sinusoid` (one value per image)
//! and `any-orientation` (the largest per-pixel state), both with the sky normalisation
//! (sky band as the mask, no luminance reference) and none and the median compared with it
//! on every eighth row, as the command runs by default with a sky mask (the choice itself
//! left out, so that one pass is timed; `SITECAST_LAMBERTIAN_BATCH` overrides the images
//! folded in per pass over the sums, default ≈ 64 MB of images); the ground follows the
//! light curve once the gain is divided out, so most of it should reach r ≥ 0.9. Before
//! them, the folding alone (decoded images into the sums, no decoding) is timed, its CPU
//! time per image given as a share of decoding's: what the map adds to decoding, at most.
//! Each map is timed `SITECAST_LAMBERTIAN_REPEATS` times (default 3) after its own decoding
//! baseline, and the medians of the ratios are given. Criterion then times the map over 20
//! images.

use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion};
use rayon::prelude::*;
use sitecast_visibility::lambertian::{
    lambertian_map, sample_pixels, LambertianOptions, Normalisation, Profile, SkyLuminance,
    SkyReference,
};
use sitecast_visibility::series::{read_luminance_levels, SeriesIndex};
use sitecast_visibility::Site;

const W: u32 = 1920;
const H: u32 = 1080;
/// Rows of sky at the top of the images.
const SKY_ROWS: u32 = 300;

/// CPU time of this process so far (user + system, all threads), seconds.
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Fields after the command name (which may hold spaces) start after the last ')'.
    let fields: Vec<&str> = stat
        .rsplit_once(')')
        .map(|(_, rest)| rest.split_whitespace().collect())
        .unwrap_or_default();
    let ticks: f64 = fields
        .get(11..13)
        .map(|f| f.iter().filter_map(|v| v.parse::<f64>().ok()).sum())
        .unwrap_or(0.0);
    ticks / 100.0
}

/// Resets VmHWM to the current resident size (Linux ≥ 4.0); false if it cannot.
fn reset_peak_memory() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

fn hash(mut x: u64) -> u64 {
    x ^= x >> 33;
    x = x.wrapping_mul(0xff51_afd7_ed55_8ccd);
    x ^= x >> 33;
    x = x.wrapping_mul(0xc4ce_b9fe_1a85_ec53);
    x ^ (x >> 33)
}

/// Writes `n` images and their index (once; reused when present).
/// `SITECAST_LAMBERTIAN_FORMAT`: `png` (8-bit grey, the default: the cheapest decoding, so
/// the hardest case for the map) or `jpeg` (8-bit colour at quality 90, what cameras
/// deliver).
fn jpeg() -> bool {
    std::env::var("SITECAST_LAMBERTIAN_FORMAT").as_deref() == Ok("jpeg")
}

fn series(n: usize) -> (PathBuf, PathBuf) {
    let format = if jpeg() { "jpeg" } else { "png" };
    let dir = std::env::temp_dir().join(format!("sitecast_lambertian_bench_{format}_{n}"));
    let index = dir.join("index.csv");
    if index.is_file() {
        return (dir, index);
    }
    std::fs::create_dir_all(&dir).unwrap();
    let start = Instant::now();
    // A fixed texture: 8 × 8 blocks of albedo (NaN: the sky band on top).
    let albedo: Vec<f32> = (0..(W * H) as u64)
        .map(|p| {
            let (x, y) = (p % u64::from(W), p / u64::from(W));
            if y < u64::from(SKY_ROWS) {
                f32::NAN
            } else {
                0.1 + 0.5 * (hash((y / 8) << 20 | (x / 8)) % 1000) as f32 / 1000.0
            }
        })
        .collect();
    let mut csv = String::from("file,time,clear_sky\n");
    let names: Vec<(String, String)> = (0..n)
        .map(|i| {
            let day = i / 48;
            let minutes = 8 * 60 + (i % 48) * 10;
            (
                format!("img_{i:04}.{format}"),
                format!(
                    "2024-03-{:02}T{:02}:{:02}:00Z",
                    10 + day % 18,
                    minutes / 60,
                    minutes % 60
                ),
            )
        })
        .collect();
    names.par_iter().enumerate().for_each(|(i, (name, _))| {
        let t = (i % 48) as f32 / 47.0;
        let light = 0.4 + 0.5 * (std::f32::consts::PI * t).sin();
        let gain = 0.8 + 0.4 * (hash(i as u64 + 7) % 1000) as f32 / 1000.0;
        let pixels: Vec<u8> = albedo
            .iter()
            .enumerate()
            .map(|(p, a)| {
                let noise = (hash((i as u64) << 32 | p as u64) % 7) as f32 - 3.0;
                let luminance = if a.is_nan() { 0.8 } else { a * light };
                (luminance * gain * 230.0 + noise).clamp(0.0, 255.0) as u8
            })
            .collect();
        let grey = image::GrayImage::from_raw(W, H, pixels).unwrap();
        if jpeg() {
            // A colour cast per block so that the chroma is not empty.
            let colour = image::RgbImage::from_fn(W, H, |x, y| {
                let v = f32::from(grey.get_pixel(x, y)[0]);
                let tint = (hash(u64::from(y / 8) << 20 | u64::from(x / 8)) % 3) as usize;
                let mut rgb = [v; 3];
                rgb[tint] = (v * 1.15).min(255.0);
                image::Rgb(rgb.map(|c| c as u8))
            });
            let file = std::fs::File::create(dir.join(name)).unwrap();
            image::codecs::jpeg::JpegEncoder::new_with_quality(std::io::BufWriter::new(file), 90)
                .encode_image(&colour)
                .unwrap();
        } else {
            grey.save(dir.join(name)).unwrap();
        }
    });
    for (name, time) in &names {
        csv.push_str(&format!("{name},{time},true\n"));
    }
    std::fs::write(&index, csv).unwrap();
    // Written back to disk before anything is timed (`sync` is in coreutils).
    let _ = std::process::Command::new("sync").status();
    let bytes: u64 = names
        .iter()
        .map(|(f, _)| std::fs::metadata(dir.join(f)).unwrap().len())
        .sum();
    println!(
        "lambertian: wrote {n} images of {W}×{H} ({:.1} MB each) in {:.1} s into {}",
        bytes as f64 / n as f64 / 1e6,
        start.elapsed().as_secs_f64(),
        dir.display()
    );
    (dir, index)
}

/// Decode-only rate over the first `n` images (`image::open`, the decoder the map uses),
/// in batches of twice the thread count decoded in parallel: (images/s, CPU s per image).
fn decode_rate(index: &SeriesIndex, n: usize) -> (f64, f64) {
    read_rate(index, n, &|path| image::open(path).unwrap().as_bytes()[0])
}

/// [`decode_rate`] of `read`, which returns a byte of what it read.
fn read_rate(index: &SeriesIndex, n: usize, read: &(dyn Fn(&Path) -> u8 + Sync)) -> (f64, f64) {
    let batch = 2 * rayon::current_num_threads();
    let cpu = cpu_seconds();
    let start = Instant::now();
    for rows in index.rows[..n].chunks(batch) {
        let firsts: Vec<u8> = rows.par_iter().map(|r| read(&r.path)).collect();
        black_box(firsts);
    }
    (
        n as f64 / start.elapsed().as_secs_f64(),
        (cpu_seconds() - cpu) / n as f64,
    )
}

/// `SITECAST_LAMBERTIAN_BATCH`: images folded in per pass over the sums (0 or unset: the
/// map's default, 16 images of 1920 × 1080).
fn batch_override() -> usize {
    std::env::var("SITECAST_LAMBERTIAN_BATCH")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0)
}

/// Folding decoded images into the sums alone, without decoding: batches of 8-bit images
/// (as `lambertian_map` holds 8-bit grey images and JPEG luma), after one batch of warm-up
/// (first touch of the sums); CPU time per image against decoding's
/// (`decode_cpu_s` per image).
fn fold_only(decode_cpu_s: f64) {
    use sitecast_visibility::lambertian::{ImageSample, ScalarPearson, SinusoidFit};
    let batch = match batch_override() {
        0 => 16,
        b => b,
    };
    let pixels = (W * H) as usize;
    let images: Vec<Vec<u8>> = (0..batch)
        .map(|i| {
            (0..pixels)
                .map(|p| ((p * 7 + i * 13) % 251) as u8)
                .collect()
        })
        .collect();
    let items: Vec<(ImageSample<u8>, f64)> = images
        .iter()
        .enumerate()
        .map(|(i, v)| {
            (
                ImageSample {
                    values: v,
                    scale: 1.3,
                },
                i as f64,
            )
        })
        .collect();
    // Enough rounds for the CPU clock's 10 ms ticks to be a few per cent.
    let rounds = 20;
    // (images/s, CPU seconds per image)
    let time = |fold: &mut dyn FnMut()| {
        fold();
        let cpu = cpu_seconds();
        let start = Instant::now();
        for _ in 0..rounds {
            fold();
        }
        let images = (rounds * batch) as f64;
        (
            images / start.elapsed().as_secs_f64(),
            (cpu_seconds() - cpu) / images,
        )
    };
    let mut scalar = ScalarPearson::new(pixels);
    let (scalar_rate, scalar_cpu) = time(&mut || scalar.push_batch(&items));
    let mut fit = SinusoidFit::new(pixels);
    let (fit_rate, fit_cpu) = time(&mut || fit.push_batch(&items));
    black_box((scalar.r(), fit.count()));
    println!(
        "lambertian fold-only (no decoding, no comparison; batches of {batch}): \
         sinusoid {scalar_rate:.1} images/s, {:.2} ms CPU per image ({:.0} % of decoding's); \
         any-orientation {fit_rate:.1} images/s, {:.2} ms CPU per image ({:.0} % of decoding's)",
        1e3 * scalar_cpu,
        100.0 * scalar_cpu / decode_cpu_s,
        1e3 * fit_cpu,
        100.0 * fit_cpu / decode_cpu_s,
    );
}

fn options(profile: Profile) -> LambertianOptions {
    let mut o = LambertianOptions::new(profile);
    o.site = Some(Site::new(48.77, 2.01, 168.0).unwrap());
    let sky: Vec<bool> = (0..W * H).map(|p| p < SKY_ROWS * W).collect();
    o.normalisation = Normalisation::Sky(SkyReference {
        pixels: sample_pixels(&sky, 4096),
        luminance: SkyLuminance::Uniform,
    });
    o.compare_normalisations = vec![Normalisation::None, Normalisation::Median];
    o.sky_mask = Some(sky);
    o.min_sun_elevation_deg = -90.0;
    o.batch_size = batch_override();
    o
}

fn first(index: &SeriesIndex, n: usize) -> SeriesIndex {
    let mut part = index.clone();
    part.rows.truncate(n);
    part
}

fn profile_named(name: &str) -> Profile {
    match name {
        "any-orientation" => Profile::AnyOrientation,
        _ => Profile::Sinusoid,
    }
}

/// In a child process (`SITECAST_LAMBERTIAN_CHILD=profile:count`): one map, then its peak
/// memory (VmHWM of a fresh process) on stdout.
fn child(job: &str, index: &SeriesIndex) -> ! {
    let (name, count) = job.split_once(':').expect("profile:count");
    let count: usize = count.parse().expect("a count");
    let part = first(index, count);
    let result = lambertian_map(
        &part,
        W,
        H,
        &options(profile_named(name)),
        &mut |_, _, _| {},
    )
    .expect("the map");
    black_box(result);
    println!(
        "peak_memory_bytes {}",
        sitecast_depth::outputs::peak_memory_bytes().unwrap_or(0)
    );
    std::process::exit(0);
}

/// Peak memory of one map computed in a fresh process, bytes.
fn peak_in_child(name: &str, count: usize) -> Option<u64> {
    let out = std::process::Command::new(std::env::current_exe().ok()?)
        .arg("--bench")
        .env("SITECAST_LAMBERTIAN_CHILD", format!("{name}:{count}"))
        .output()
        .ok()?;
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .find_map(|l| l.strip_prefix("peak_memory_bytes ")?.parse().ok())
}

fn lambertian(c: &mut Criterion) {
    let n: usize = std::env::var("SITECAST_LAMBERTIAN_IMAGES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(100)
        .max(20);
    let (dir, index_path) = series(n);
    let index = SeriesIndex::read(&index_path, &dir).unwrap();
    assert_eq!(index.rows.len(), n, "{}", index_path.display());
    if let Ok(job) = std::env::var("SITECAST_LAMBERTIAN_CHILD") {
        child(&job, &index);
    }
    let threads = rayon::current_num_threads();
    // Every image decoded once untimed (page cache, CPU clocks), then the baseline.
    decode_rate(&index, n);
    let (decode, decode_cpu) = decode_rate(&index, n);
    println!(
        "lambertian decode-only (baseline): {decode:.1} images/s, {:.1} ms CPU per image ({W}×{H} {}, {threads} threads)",
        1e3 * decode_cpu,
        if jpeg() { "8-bit colour JPEG q90" } else { "8-bit grey PNG" }
    );
    // As the map reads images: into the memory of the previous one (a buffer per thread).
    thread_local! {
        static BUFFER: std::cell::RefCell<Vec<u8>> = const { std::cell::RefCell::new(Vec::new()) };
    }
    let (read, read_cpu) = read_rate(&index, n, &|path| {
        BUFFER.with_borrow_mut(|buffer| {
            let levels = read_luminance_levels(path, Some((W, H)), std::mem::take(buffer)).unwrap();
            let first = levels.level(0) as u8;
            *buffer = levels.into_buffer();
            first
        })
    });
    println!(
        "lambertian decode + luminance as the map reads it (into reused memory): {read:.1} images/s, {:.1} ms CPU per image",
        1e3 * read_cpu
    );
    fold_only(decode_cpu);
    let ground_pixels = ((H - SKY_ROWS) * W) as f64;
    let repeats: usize = std::env::var("SITECAST_LAMBERTIAN_REPEATS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3)
        .max(1);
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    for name in ["sinusoid", "any-orientation"] {
        let profile = profile_named(name);
        for count in [n / 5, n] {
            let part = first(&index, count);
            let fresh = peak_in_child(name, count);
            // Each repeat: decoding the same images alone, then the map, so that the two
            // see the same machine (a shared one changes speed from minute to minute).
            let (mut rate_ratios, mut cpu_ratios) = (Vec::new(), Vec::new());
            for repeat in 0..repeats {
                let (decode, decode_cpu) = decode_rate(&index, count);
                let reset = reset_peak_memory();
                let before = sitecast_depth::outputs::peak_memory_bytes().unwrap_or(0);
                let cpu = cpu_seconds();
                let start = Instant::now();
                let result =
                    lambertian_map(&part, W, H, &options(profile.clone()), &mut |_, _, _| {})
                        .unwrap();
                let wall = start.elapsed().as_secs_f64();
                let cpu_per_image = (cpu_seconds() - cpu) / count as f64;
                let peak = sitecast_depth::outputs::peak_memory_bytes().unwrap_or(0);
                let rate = count as f64 / wall;
                let t = result.report.timing;
                rate_ratios.push(rate / decode);
                cpu_ratios.push(decode_cpu / cpu_per_image);
                println!(
                    "lambertian {name} ({}/{repeats}): {count} images in {wall:.2} s = {rate:.1} images/s against {decode:.1} \
                     decoding alone ({:.0} %); {:.2} ms CPU per image against {:.2} ({:.0} % decoding); \
                     decoding {:.2} ms per image per thread, folding into the sums {:.2} ms wall per image; \
                     peak memory {:.0} MB in a fresh process ({:.0} MB here{}, resident before {:.0} MB); \
                     {:.1} % of the ground ≥ 0.9",
                    repeat + 1,
                    100.0 * rate / decode,
                    1e3 * cpu_per_image,
                    1e3 * decode_cpu,
                    100.0 * decode_cpu / cpu_per_image,
                    1e3 * t.decode_thread_s / count as f64,
                    1e3 * t.accumulate_s / count as f64,
                    fresh.unwrap_or(0) as f64 / 1e6,
                    peak as f64 / 1e6,
                    if reset { "" } else { " (VmHWM not reset: since start)" },
                    before as f64 / 1e6,
                    100.0 * result.report.above_threshold as f64 / ground_pixels,
                );
                black_box(result);
            }
            println!(
                "lambertian {name}, {count} images: median of {repeats}: {:.0} % of decoding's rate, \
                 decoding {:.0} % of the map's CPU",
                100.0 * median(rate_ratios),
                100.0 * median(cpu_ratios)
            );
        }
    }
    let small = first(&index, 20);
    let mut group = c.benchmark_group("lambertian");
    group.sample_size(10);
    group.bench_function("sinusoid_20_images_1920x1080", |b| {
        b.iter(|| {
            black_box(
                lambertian_map(&small, W, H, &options(Profile::Sinusoid), &mut |_, _, _| {})
                    .unwrap(),
            )
        })
    });
    group.finish();
}

criterion_group!(benches, lambertian);
criterion_main!(benches);
