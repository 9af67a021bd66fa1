//! `sitecast visibility sun|lambertian` (issue 6).
//!
//! The Lambertian tests run the CLI on a small series simulated here: a 64 × 48 camera at
//! 46.5° N, 3° E (Lambert-93's central meridian, so grid north is true north) looking north,
//! ten rows of sky over a ground made of patches of ten surface classes. Five classes are
//! Lambertian — north, south, east and west walls and a flat roof, albedo 0.12–0.4 per pixel,
//! lit by the Perez + Krochmann sky integrated over the hemisphere (`E_a`) and a direct beam
//! `E_dn = 100 klx · exp(−0.25 / sin e)` (`E_d n·l`): `L = ρ/π (E_a + E_d max(0, n·l))`. Five
//! are not: glints (a narrow specular spike at one hour of the day over a dark diffuse
//! base), random luminance, "flicker" (a roof whose albedo changes at random from image to
//! image, as a car park), and a constant light. Sky pixels have the model's luminance along
//! their viewing direction. Each image is auto-exposed on the ground's median luminance with
//! a random ±30 % gain error, Gaussian noise (0.6 grey levels) and 8-bit (or 16-bit)
//! quantisation. 40 clear images over four October days (visibility ≥ 20 km), 8 foggy ones
//! (Koschmieder, V 200–3000 m), and four bad rows.
//!
//! The geometry is per pixel, not a rendered scene (a north-looking camera does not see
//! north walls): what matters is each pixel's time series.

use std::f64::consts::{FRAC_PI_2, PI};
use std::path::{Path, PathBuf};

use sitecast_visibility::{
    parse_time, sky_illuminance_on_surface_lx, sky_luminance_cd_m2, sun_position, Direction,
    PerezParameters, Site, SunOptions, PAPER_SKY_ELEMENT,
};

use crate::util::*;

const W: u32 = 64;
const H: u32 = 48;
const SKY_ROWS: u32 = 10;
const F: f64 = 60.0;

#[derive(Clone, Copy, PartialEq, Debug)]
enum Class {
    North,
    South,
    East,
    West,
    Roof,
    Glint(f64),
    Random,
    Flicker,
    Constant,
    Glint2(f64),
}

impl Class {
    fn lambertian(self) -> bool {
        matches!(
            self,
            Class::North | Class::South | Class::East | Class::West | Class::Roof
        )
    }

    /// The Lambertian classes whose light peaks at solar noon (what the paper's profiles
    /// follow): north and south walls and roofs, not the east and west walls.
    fn peaks_at_noon(self) -> bool {
        matches!(self, Class::North | Class::South | Class::Roof)
    }

    fn normal(self) -> Direction {
        match self {
            Class::North => Direction::surface_normal(FRAC_PI_2, 0.0),
            Class::South | Class::Glint(_) => Direction::surface_normal(FRAC_PI_2, PI),
            Class::East => Direction::surface_normal(FRAC_PI_2, FRAC_PI_2),
            Class::West | Class::Glint2(_) => Direction::surface_normal(FRAC_PI_2, 1.5 * PI),
            Class::Roof | Class::Random | Class::Flicker | Class::Constant => Direction::ZENITH,
        }
    }
}

/// The class of a ground pixel: patches of 4 rows × 8 columns.
fn class_of(x: u32, y: u32) -> Option<Class> {
    if y < SKY_ROWS {
        return None;
    }
    let patch = ((y - SKY_ROWS) / 4) * 8 + x / 8;
    let hours = [9.5, 11.0, 12.3, 14.2];
    Some(match patch % 10 {
        0 => Class::North,
        1 => Class::Glint(hours[(patch / 10) as usize % 4]),
        2 => Class::South,
        3 => Class::Random,
        4 => Class::East,
        5 => Class::Flicker,
        6 => Class::West,
        7 => Class::Constant,
        8 => Class::Roof,
        _ => Class::Glint2(hours[(patch / 10 + 2) as usize % 4]),
    })
}

/// splitmix64 and Box–Muller: the test needs no random-number crate.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn uniform(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let u1 = self.uniform(1e-12, 1.0);
        let u2 = self.uniform(0.0, 1.0);
        (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
    }
}

/// The viewing direction of pixel (u, v): the camera looks north, horizontally.
fn view_direction(u: u32, v: u32) -> Direction {
    let xc = (f64::from(u) - 31.5) / F;
    let yc = (f64::from(v) - 23.5) / F;
    Direction::from_enu([xc, 1.0, -yc])
}

struct Series {
    dir: PathBuf,
    camera: PathBuf,
    sky: PathBuf,
    normals: PathBuf,
    index: PathBuf,
    classes: Vec<Option<Class>>,
}

const CAMERA_JSON: &str = r#"{
  "image_size": [64, 48],
  "camera_matrix": [[60.0, 0.0, 31.5], [0.0, 60.0, 23.5], [0.0, 0.0, 1.0]],
  "dist_coeffs": [0.0, 0.0, 0.0, 0.0, 0.0],
  "pose": {"crs": "EPSG:2154", "vertical_reference": "EPSG:5720 (NGF-IGN69 height)",
           "position": [700000.0, 6600000.0, 200.0], "yaw_pitch_roll_deg": [0.0, 0.0, 0.0]}
}
"#;

/// How the simulated camera sets its gain.
#[derive(Clone, Copy, PartialEq, Debug)]
enum Exposure {
    /// On the ground's highlights, with an error (issue 6; module documentation).
    Ground,
    /// On the sky: its 99.5th percentile at 0.92 of full scale, without error (issue 14:
    /// the validation series of site B is exposed on the frame's 99.5th percentile, its sky).
    Sky,
}

fn simulate(root: &Path, exposure: Exposure) -> Series {
    let dir = root.join("series");
    std::fs::create_dir_all(&dir).unwrap();
    let camera = root.join("camera.json");
    std::fs::write(&camera, CAMERA_JSON).unwrap();
    let site = Site::new(46.5, 3.0, 200.0).unwrap();
    let perez = PerezParameters::CLEAR_SKY;
    let mut rng = Rng(6);
    let pixels = (W * H) as usize;
    let classes: Vec<Option<Class>> = (0..pixels as u32).map(|p| class_of(p % W, p / W)).collect();
    let albedo: Vec<f64> = (0..pixels).map(|_| rng.uniform(0.12, 0.4)).collect();
    let distance: Vec<f64> = (0..pixels as u32)
        .map(|p| 150.0 + 60.0 * f64::from(H - p / W))
        .collect();

    // Sky mask and normals, as the depth step writes them.
    let sky = root.join("sky.png");
    let mask: Vec<u8> = classes
        .iter()
        .map(|c| if c.is_none() { 255 } else { 0 })
        .collect();
    image::GrayImage::from_raw(W, H, mask)
        .unwrap()
        .save(&sky)
        .unwrap();
    let normals = root.join("normals.tif");
    let n: Vec<f32> = classes
        .iter()
        .flat_map(|c| match c {
            None => [f32::NAN; 3],
            Some(c) => c.normal().to_enu().map(|v| v as f32),
        })
        .collect();
    sitecast_depth::raster::write_f32_tiff(&normals, W, H, 3, &n).unwrap();

    // 4 clear days × 10 images, and 2 foggy images a day.
    let mut shots = Vec::new();
    for day in 0..4 {
        for k in 0..10 {
            let minutes = 7 * 60 + 40 + k * 55;
            shots.push((day, minutes, None));
        }
        for (j, v) in [
            (0, 200.0 + 700.0 * f64::from(day)),
            (1, 3000.0 / f64::from(day + 1)),
        ] {
            shots.push((day, 9 * 60 + 20 + j * 200 + day * 17, Some(v)));
        }
    }
    let mut csv = String::from("file,time,visibility_m,luminance_cd_m2,camera\n");
    for (i, (day, minutes, fog)) in shots.iter().enumerate() {
        let time = format!(
            "2024-10-{:02}T{:02}:{:02}:00Z",
            10 + day,
            minutes / 60,
            minutes % 60
        );
        let sun = sun_position(&site, &parse_time(&time).unwrap(), &SunOptions::default()).unwrap();
        let sun_dir = sun.direction();
        let l = sun_dir.to_enu();
        let e = sun.elevation_rad();
        let e_dn = if e > 0.0 {
            100_000.0 * (-0.25 / e.sin()).exp()
        } else {
            0.0
        };
        let solar_hour = 12.0 + sun.hour_angle_rad.to_degrees() / 15.0;
        let ambient =
            |c: Class| sky_illuminance_on_surface_lx(&perez, &sun_dir, &c.normal()).unwrap();
        let lit = |c: Class| {
            let nv = c.normal().to_enu();
            let dot = nv[0] * l[0] + nv[1] * l[1] + nv[2] * l[2];
            ambient(c) + e_dn * dot.max(0.0)
        };
        let illum: Vec<(Class, f64)> = [
            Class::North,
            Class::South,
            Class::East,
            Class::West,
            Class::Roof,
        ]
        .iter()
        .map(|&c| (c, lit(c)))
        .collect();
        let e_of = |c: Class| illum.iter().find(|(k, _)| *k == c).unwrap().1;
        let mut lum: Vec<f64> = (0..pixels)
            .map(|p| match classes[p] {
                None => sky_luminance_cd_m2(
                    &perez,
                    &sun_dir,
                    &view_direction(p as u32 % W, p as u32 / W),
                )
                .unwrap(),
                Some(c) if c.lambertian() => albedo[p] / PI * e_of(c),
                Some(Class::Glint(hour)) | Some(Class::Glint2(hour)) => {
                    0.04 / PI * e_of(Class::South)
                        + 9000.0 * (-((solar_hour - hour) / 0.35).powi(2)).exp()
                }
                Some(Class::Random) => rng.uniform(200.0, 6000.0),
                Some(Class::Flicker) => rng.uniform(0.05, 0.45) / PI * e_of(Class::Roof),
                Some(Class::Constant) => 1500.0,
                Some(_) => unreachable!(),
            })
            .collect();
        if let Some(v) = fog {
            // Koschmieder (eq. 1): the ground fades into a uniform fog sky.
            let l_inf = 0.8 * e_of(Class::Roof) / PI;
            for p in 0..pixels {
                lum[p] = if classes[p].is_none() {
                    l_inf
                } else {
                    let t = (-3.0 * distance[p] / v).exp();
                    lum[p] * t + l_inf * (1.0 - t)
                };
            }
        }
        let mut ground: Vec<f64> = (0..pixels)
            .filter(|&p| classes[p].is_some())
            .map(|p| lum[p])
            .collect();
        ground.sort_by(f64::total_cmp);
        // Highlight-weighted metering: the 95th percentile of the ground at 0.7 of full
        // scale, with a ±25 % error.
        let p95 = ground[ground.len() * 95 / 100];
        let gain = match exposure {
            Exposure::Ground => 0.7 / p95 * rng.uniform(0.75, 1.25),
            Exposure::Sky => {
                let mut sky: Vec<f64> = (0..pixels)
                    .filter(|&p| classes[p].is_none())
                    .map(|p| lum[p])
                    .collect();
                sky.sort_by(f64::total_cmp);
                0.92 / sky[sky.len() * 995 / 1000]
            }
        };
        let grey: Vec<f64> = lum
            .iter()
            .map(|&x| (gain * x + rng.normal() * 0.6 / 255.0).clamp(0.0, 1.0))
            .collect();
        let name = format!("img_{i:03}.png");
        let path = dir.join(&name);
        if i % 5 == 4 {
            let rgb: Vec<u8> = grey
                .iter()
                .flat_map(|g| [(g * 255.0).round() as u8; 3])
                .collect();
            image::RgbImage::from_raw(W, H, rgb)
                .unwrap()
                .save(&path)
                .unwrap();
        } else if i % 2 == 1 {
            let g16: Vec<u16> = grey.iter().map(|g| (g * 65535.0).round() as u16).collect();
            image::ImageBuffer::<image::Luma<u16>, _>::from_raw(W, H, g16)
                .unwrap()
                .save(&path)
                .unwrap();
        } else {
            let g8: Vec<u8> = grey.iter().map(|g| (g * 255.0).round() as u8).collect();
            image::GrayImage::from_raw(W, H, g8)
                .unwrap()
                .save(&path)
                .unwrap();
        }
        let meter = sky_luminance_cd_m2(&perez, &sun_dir, &PAPER_SKY_ELEMENT).unwrap()
            * (1.0 + 0.02 * rng.normal());
        let visibility = fog.unwrap_or(rng.uniform(20_000.0, 40_000.0));
        csv.push_str(&format!("{name},{time},{visibility:.0},{meter:.1},north\n"));
    }
    // Bad rows: a missing file, a time without offset, a corrupt image, a wrong size.
    std::fs::write(dir.join("corrupt.png"), b"\x89PNG\r\n\x1a\n truncated").unwrap();
    image::GrayImage::new(32, 24)
        .save(dir.join("small.png"))
        .unwrap();
    // Their meter readings are the clear sky's, so that the luminance check keeps them.
    let meter = |time: &str| {
        let sun = sun_position(&site, &parse_time(time).unwrap(), &SunOptions::default()).unwrap();
        sky_luminance_cd_m2(&perez, &sun.direction(), &PAPER_SKY_ELEMENT).unwrap()
    };
    let at = |h: u32| format!("2024-10-12T{h}:00:00Z");
    csv.push_str(&format!("missing.png,{},30000,5000,north\n", at(10)));
    csv.push_str("img_000.png,2024-10-12T10:00:00,30000,5000,north\n");
    csv.push_str(&format!(
        "corrupt.png,{},30000,{:.1},north\n",
        at(11),
        meter(&at(11))
    ));
    csv.push_str(&format!(
        "small.png,{},30000,{:.1},north\n",
        at(12),
        meter(&at(12))
    ));
    let index = dir.join("index.csv");
    std::fs::write(&index, csv).unwrap();
    Series {
        dir,
        camera,
        sky,
        normals,
        index,
        classes,
    }
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn read_f32_tiff(path: &Path) -> Vec<f32> {
    let info = tool("gdalinfo", &[path.to_str().unwrap()]);
    assert!(info.contains("Size is 64, 48"), "{info}");
    assert!(info.contains("Type=Float32"), "{info}");
    // Read back through GDAL as text (XYZ: x y value per line).
    let xyz = tool(
        "gdal_translate",
        &["-q", "-of", "XYZ", path.to_str().unwrap(), "/vsistdout/"],
    );
    xyz.lines()
        .map(|l| {
            let v = l.split_whitespace().nth(2).unwrap();
            if v.eq_ignore_ascii_case("nan") || v == "-nan" {
                f32::NAN
            } else {
                v.parse().unwrap()
            }
        })
        .collect()
}

/// Precision (detected pixels that are Lambertian) and recall (applicable pixels detected).
fn precision_recall(
    r: &[f32],
    classes: &[Option<Class>],
    threshold: f32,
    applicable: &dyn Fn(Class) -> bool,
) -> (f64, f64, usize) {
    let (mut tp, mut detected, mut relevant, mut found) = (0, 0, 0, 0);
    for (v, c) in r.iter().zip(classes) {
        let Some(c) = c else { continue };
        let hit = *v >= threshold;
        if hit {
            detected += 1;
            if c.lambertian() {
                tp += 1;
            }
        }
        if applicable(*c) {
            relevant += 1;
            if hit {
                found += 1;
            }
        }
    }
    (
        if detected > 0 {
            tp as f64 / detected as f64
        } else {
            0.0
        },
        found as f64 / relevant as f64,
        detected,
    )
}

fn lambertian_run(s: &Series, out: &Path, profile: &str, extra: &[&str]) -> serde_json::Value {
    let (output, summary) = lambertian_cli(s, out, profile, true, extra);
    let err = stderr(&output);
    // The bad rows are reported on stderr with their lines, and skipped.
    for line in [
        "line 50 (missing.png)",
        "line 51 (img_000.png)",
        "line 52 (corrupt.png)",
        "line 53 (small.png)",
    ] {
        assert!(err.contains(line), "{profile}: {line} not reported:\n{err}");
    }
    assert!(
        stdout(&output).contains("skipped 4 row(s)"),
        "{}",
        stdout(&output)
    );
    summary
}

/// Fraction of the pixels of each class at or above the threshold.
fn per_class(r: &[f32], classes: &[Option<Class>], threshold: f32) -> String {
    let names = [
        "North", "South", "East", "West", "Roof", "Glint", "Random", "Flicker", "Constant",
    ];
    let mut out = String::new();
    for name in names {
        let (mut n, mut hit) = (0, 0);
        for (v, c) in r.iter().zip(classes) {
            if c.is_some_and(|c| format!("{c:?}").starts_with(name)) {
                n += 1;
                hit += usize::from(*v >= threshold);
            }
        }
        out.push_str(&format!(" {name} {:.2}", hit as f64 / n as f64));
    }
    out
}

/// Each profile's map separates the Lambertian classes from the others. Precision counts
/// every Lambertian pixel found as right; recall is over the classes the profile can
/// recognise: the paper's profiles (luminance, sky-model, sinusoid) peak at solar noon, so
/// they find north walls (lit by the north sky, whose luminance follows the sinusoid in
/// autumn — paper Figs. 4–5), south walls and roofs, not east or west walls; any-orientation
/// and normals find all five.
///
/// Bounds: precision ≥ 0.95 — the non-Lambertian classes have no reason to correlate (over
/// 40 images, a random pixel's r has a standard deviation ≈ 1/√39 = 0.16, so r ≥ 0.9 is
/// more than 5 σ away), measured 1.000 for every profile. Recall ≥ 0.85 for the paper's profiles and
/// ≥ 0.9 for the others: the misses are north-wall pixels, the darkest surface (10–20 grey
/// levels, swinging by about ±30 % over a day against 0.6 grey levels of noise and 8-bit
/// steps; measured 0.80–0.86 of them found), every other applicable class is found whole
/// (measured recall 0.931–0.950 for the paper's profiles, 0.963 for any-orientation, 0.97
/// for normals). The azimuth band of any-orientation: median error ≤ 10° on east and west
/// walls (measured 5°: the phase table assumes E_d ∝ the sky's diffuse illuminance, the
/// simulation's beam follows the air mass). Without normalisation the ±25 % gain errors
/// must lose pixels (fewer above the threshold, mean |Δr| > 0.05).
#[test]
fn issue6_lambertian_maps_of_a_simulated_series_separate_lambertian_surfaces() {
    let dir = tempfile::tempdir().unwrap();
    let s = simulate(dir.path(), Exposure::Ground);
    let maps = dir.path().join("maps");
    let threshold = 0.9f32;
    let noon = Class::peaks_at_noon;
    let all = Class::lambertian;
    let normals = s.normals.to_str().unwrap().to_string();
    type Applicable<'a> = &'a dyn Fn(Class) -> bool;
    let runs: Vec<(&str, Vec<&str>, Applicable, f64, f64)> = vec![
        // (profile, options, applicable classes, minimum precision, minimum recall)
        ("luminance", vec![], &noon, 0.95, 0.85),
        ("sky-model", vec![], &noon, 0.95, 0.85),
        ("sinusoid", vec![], &noon, 0.95, 0.85),
        ("any-orientation", vec![], &all, 0.95, 0.9),
        ("normals", vec!["--normals", &normals], &all, 0.95, 0.9),
    ];
    let mut checks: Vec<(&str, bool, String)> = Vec::new();
    let mut table =
        String::from("profile          precision  recall  detected  unnormalised  mean|Δr|\n");
    for (profile, extra, applicable, min_precision, min_recall) in runs {
        let out = maps.join(format!("{profile}.tif"));
        let summary = lambertian_run(&s, &out, profile, &extra);
        let r = read_f32_tiff(&out);
        assert_eq!(r.len(), (W * H) as usize);
        let (precision, recall, detected) = precision_recall(&r, &s.classes, threshold, applicable);
        let effect = &summary["normalisation"]["effect"];
        let raw_above = effect["above_threshold_unnormalised"].as_u64().unwrap();
        // 48 rows: the comparison covers every row, so the whole map.
        assert_eq!(effect["row_step"], 1);
        assert_eq!(effect["above_threshold_normalised"], detected);
        let delta = effect["mean_abs_delta_r"].as_f64().unwrap();
        table.push_str(&format!(
            "{profile:<16} {precision:>9.3} {recall:>7.3} {detected:>9} {raw_above:>13} {delta:>9.3}\n"
        ));
        table.push_str(&format!(
            "  fraction ≥ {threshold} by class:{}\n",
            per_class(&r, &s.classes, threshold)
        ));
        checks.push((
            profile,
            precision >= min_precision && recall >= min_recall,
            format!(
                "precision {precision:.3} ≥ {min_precision}, recall {recall:.3} ≥ {min_recall}"
            ),
        ));
        checks.push((
            profile,
            raw_above < detected as u64 && delta > 0.05,
            format!(
                "unnormalised {raw_above} < {detected} pixels ≥ threshold, mean |Δr| {delta:.3} > 0.05"
            ),
        ));
        // The summary says what was done: the sky normalisation, chosen from the data
        // (issue 14) among none, median and sky.
        assert_eq!(summary["profile"]["name"], profile);
        assert_eq!(summary["normalisation"]["method"], "sky");
        assert_eq!(summary["normalisation"]["chosen_by"], "data");
        assert_eq!(summary["normalisation"]["passes"], 1);
        let reference = summary["normalisation"]["reference"].as_str().unwrap();
        assert!(reference.contains("Perez"), "{reference}");
        assert_eq!(summary["clear_sky"]["method"], "visibility");
        assert_eq!(
            summary["rows"]["used"], 40,
            "{profile}: {}",
            summary["rows"]
        );
        assert_eq!(summary["rows"]["not_clear"], 8);
        // The simulated meter reads the clear-sky model with 2 % noise: nothing left out.
        if profile == "luminance" {
            let check = &summary["luminance_check"];
            assert_eq!(check["checked"], 42, "{check}");
            assert_eq!(check["left_out"].as_array().unwrap().len(), 0, "{check}");
        }
        assert_eq!(summary["images"].as_array().unwrap().len(), 40);
        assert_eq!(summary["skipped"].as_array().unwrap().len(), 4);
        assert_eq!(summary["site"]["source"], "camera pose");
        assert!((summary["site"]["lat_deg"].as_f64().unwrap() - 46.5).abs() < 0.01);
        assert!(
            summary["site"]["grid_convergence_deg"]
                .as_f64()
                .unwrap()
                .abs()
                < 0.01
        );
        assert_eq!(summary["pixels"]["above_threshold"], detected);
        assert!(summary["command"].as_str().unwrap().contains("lambertian"));
        let (w, h) = image::image_dimensions(out.with_extension("png")).unwrap();
        assert_eq!((w, h), (W, H));
        if profile == "any-orientation" {
            let az = read_f32_tiff(&maps.join("any-orientation_azimuth.tif"));
            let mut errors = Vec::new();
            for (name, target) in [("East", 90.0f32), ("West", 270.0)] {
                let mut sum = 0.0;
                let mut n = 0;
                for (p, c) in s.classes.iter().enumerate() {
                    if c.is_some_and(|c| format!("{c:?}") == name) && r[p] >= threshold {
                        errors.push(((az[p] - target + 540.0).rem_euclid(360.0) - 180.0).abs());
                        sum += az[p];
                        n += 1;
                    }
                }
                table.push_str(&format!(
                    "  {name} walls ({target}°): mean estimated azimuth {:.1}° over {n} pixels\n",
                    sum / n.max(1) as f32
                ));
            }
            errors.sort_by(f32::total_cmp);
            let median = errors[errors.len() / 2];
            table.push_str(&format!(
                "  azimuth error on east and west walls: median {median:.1}° over {} pixels\n",
                errors.len()
            ));
            checks.push((
                "any-orientation",
                median <= 10.0,
                format!("azimuth median error {median:.1}° ≤ 10°"),
            ));
        }
    }
    // The same sinusoid map normalised by the image median instead: an auto-exposed camera
    // has already divided out the day's light, which is what the paper's profiles follow.
    let out = maps.join("sinusoid-median.tif");
    let summary = lambertian_run(&s, &out, "sinusoid", &["--normalise", "median"]);
    assert_eq!(summary["normalisation"]["method"], "median");
    let r = read_f32_tiff(&out);
    let (precision, recall, detected) = precision_recall(&r, &s.classes, threshold, &noon);
    table.push_str(&format!(
        "sinusoid, --normalise median: precision {precision:.3} recall {recall:.3} detected {detected}\n"
    ));
    checks.push((
        "sinusoid median",
        recall < 0.5,
        format!("median normalisation loses the daily light change: recall {recall:.3} < 0.5"),
    ));
    eprintln!("{table}");
    for (profile, ok, what) in &checks {
        assert!(ok, "{profile}: {what}\n{table}");
    }
    assert_eq!(
        listing(&maps),
        [
            "any-orientation.json",
            "any-orientation.png",
            "any-orientation.tif",
            "any-orientation_azimuth.tif",
            "luminance.json",
            "luminance.png",
            "luminance.tif",
            "normals.json",
            "normals.png",
            "normals.tif",
            "sinusoid-median.json",
            "sinusoid-median.png",
            "sinusoid-median.tif",
            "sinusoid.json",
            "sinusoid.png",
            "sinusoid.tif",
            "sky-model.json",
            "sky-model.png",
            "sky-model.tif",
        ]
    );
}

/// Runs `visibility lambertian` on the series, with its sky mask or not: the output and
/// the summary.
fn lambertian_cli(
    s: &Series,
    out: &Path,
    profile: &str,
    sky_mask: bool,
    extra: &[&str],
) -> (std::process::Output, serde_json::Value) {
    let mut args: Vec<std::ffi::OsString> = vec![
        "visibility".into(),
        "lambertian".into(),
        "--images".into(),
        s.dir.clone().into(),
        "--index".into(),
        s.index.clone().into(),
        "--camera".into(),
        s.camera.clone().into(),
        "--profile".into(),
        profile.into(),
        "--out".into(),
        out.into(),
    ];
    if sky_mask {
        args.extend(["--sky-mask".into(), s.sky.clone().into()]);
    }
    args.extend(extra.iter().map(Into::into));
    let refs: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
    let output = run(&refs);
    assert_success(&output);
    let summary = json(&out.with_extension("json"));
    (output, summary)
}

/// Issue 14: a camera exposed on the sky keeps in its grey levels the day's change of light
/// on the ground, which the median normalisation (the default without a sky mask before)
/// divides out, leaving the map empty without a word. By default the normalisation is now
/// chosen from the data — none, median and, with the mask, sky compared on every few rows —
/// and the map finds the surfaces; the median given still gives the median map, with the
/// comparison and a warning that the map is nearly empty.
///
/// Measured (precision, recall over the noon classes; any-orientation over all five):
/// without the mask, none is chosen, 1.000 / 0.552 — the north walls, lit by the north sky
/// the camera exposes on, keep a constant grey level and are lost without a luminance
/// reference; with it, sky, 1.000 / 1.000; the median, 0 pixels ≥ 0.9. any-orientation with
/// the mask, scored by the sinusoid: sky, 1.000 / 0.85 (east walls 0.80, west 0.45 found);
/// scored by its own R, none would have won (46 % of the rows' pixels against 43 %) with
/// precision 0.79: R fits the gain the camera leaves in the pixels of constant luminance.
#[test]
fn issue14_the_default_normalisation_is_chosen_from_the_data() {
    let dir = tempfile::tempdir().unwrap();
    let s = simulate(dir.path(), Exposure::Sky);
    let maps = dir.path().join("maps");
    let threshold = 0.9f32;
    let noon = Class::peaks_at_noon;
    let all = Class::lambertian;
    let mut table = String::new();
    let mut map = |profile: &str,
                   mask: bool,
                   extra: &[&str],
                   applicable: &dyn Fn(Class) -> bool| {
        let out = maps.join(format!("{profile}-{mask}-{}.tif", extra.join("")));
        let (output, summary) = lambertian_cli(&s, &out, profile, mask, extra);
        let r = read_f32_tiff(&out);
        let (precision, recall, _) = precision_recall(&r, &s.classes, threshold, applicable);
        table.push_str(&format!(
            "{profile} mask {mask} {extra:?}: {} ({}), precision {precision:.3} recall {recall:.3}, candidates {}\n  {}\n",
            summary["normalisation"]["method"],
            summary["normalisation"]["chosen_by"],
            summary["normalisation"]["comparison"]["candidates"],
            per_class(&r, &s.classes, threshold),
        ));
        (output, summary, precision, recall)
    };
    let fraction = |summary: &serde_json::Value, method: &str| {
        summary["normalisation"]["comparison"]["candidates"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["method"] == method)
            .unwrap()["fraction_above_threshold"]
            .as_f64()
            .unwrap()
    };

    // No sky mask: none and median compared, none chosen (and computed first: one pass).
    let (output, auto, precision, recall) = map("sinusoid", false, &[], &noon);
    let n = &auto["normalisation"];
    assert_eq!(n["method"], "none", "{n}");
    assert_eq!(n["chosen_by"], "data");
    assert_eq!(n["passes"], 1);
    assert_eq!(n["comparison"]["criterion_profile"], "sinusoid");
    assert_eq!(n["comparison"]["candidates"].as_array().unwrap().len(), 2);
    assert!(
        fraction(&auto, "median") < 0.01 && fraction(&auto, "none") > 0.1,
        "{n}"
    );
    assert!(n["criterion"].as_str().unwrap().contains("most surface"));
    assert_eq!(auto["pixels"]["nearly_empty"], false);
    assert!(
        stdout(&output).contains("normalisation none chosen from the data"),
        "{}",
        stdout(&output)
    );
    let (p0, r0) = (precision, recall);

    // The median given: kept, compared, and the nearly empty map warns.
    let (output, median, precision, recall) =
        map("sinusoid", false, &["--normalise", "median"], &noon);
    let n = &median["normalisation"];
    assert_eq!(
        (&n["method"], &n["chosen_by"]),
        (&"median".into(), &"option".into())
    );
    let best: Vec<&serde_json::Value> = n["comparison"]["candidates"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["best"] == true)
        .collect();
    assert_eq!(best.len(), 1);
    assert_eq!(best[0]["method"], "none");
    assert_eq!(median["pixels"]["nearly_empty"], true);
    let warnings = median["warnings"].to_string();
    assert!(warnings.contains("fewer than 3 %"), "{warnings}");
    assert!(
        stderr(&output).contains("fewer than 3 %"),
        "{}",
        stderr(&output)
    );
    assert!(
        stdout(&output).contains("(auto would choose none)"),
        "{}",
        stdout(&output)
    );
    assert!(
        recall < 0.05,
        "median: precision {precision:.3}, recall {recall:.3}"
    );

    // With the mask: the sky, computed first.
    let (_, masked, p1, r1) = map("sinusoid", true, &[], &noon);
    assert_eq!(masked["normalisation"]["method"], "sky");
    assert_eq!(masked["normalisation"]["passes"], 1);
    assert_eq!(
        masked["normalisation"]["comparison"]["candidates"]
            .as_array()
            .unwrap()
            .len(),
        3
    );
    // any-orientation, scored by the sinusoid.
    let (_, any, p2, r2) = map("any-orientation", true, &[], &all);
    assert_eq!(any["normalisation"]["method"], "sky");
    assert_eq!(
        any["normalisation"]["comparison"]["criterion_profile"],
        "sinusoid"
    );
    eprintln!("{table}");
    for (what, precision, recall, min_recall) in [
        ("sinusoid, no mask", p0, r0, 0.5),
        ("sinusoid, mask", p1, r1, 0.95),
        ("any-orientation, mask", p2, r2, 0.8),
    ] {
        assert!(
            precision >= 0.95 && recall >= min_recall,
            "{what}: precision {precision:.3}, recall {recall:.3} < {min_recall}\n{table}"
        );
    }
}

/// Without clear_sky or visibility_m columns, clear-sky images are chosen by the contrast
/// between sky and ground: the foggy images are left out.
#[test]
fn issue6_clear_sky_images_by_contrast_leave_the_fog_out() {
    let dir = tempfile::tempdir().unwrap();
    let s = simulate(dir.path(), Exposure::Ground);
    let full = std::fs::read_to_string(&s.index).unwrap();
    let mut fog = Vec::new();
    let mut csv = String::from("file,time,luminance_cd_m2\n");
    for line in full.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        if f[2].parse::<f64>().unwrap() < 10_000.0 {
            fog.push(f[0].to_string());
        }
        csv.push_str(&format!("{},{},{}\n", f[0], f[1], f[3]));
    }
    assert_eq!(fog.len(), 8);
    let index = s.dir.join("no_visibility.csv");
    std::fs::write(&index, csv).unwrap();
    let out = dir.path().join("contrast").join("lambertian.tif");
    let result = sitecast!(
        "visibility",
        "lambertian",
        "--images",
        &s.dir,
        "--index",
        &index,
        "--camera",
        &s.camera,
        "--sky-mask",
        &s.sky,
        "--profile",
        "sinusoid",
        "--out",
        &out
    );
    assert_success(&result);
    let summary = json(&out.with_extension("json"));
    assert_eq!(
        summary["clear_sky"]["method"], "contrast",
        "{}",
        summary["clear_sky"]
    );
    let used: Vec<&str> = summary["images"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i["file"].as_str().unwrap())
        .collect();
    for f in &fog {
        assert!(
            !used.contains(&f.as_str()),
            "foggy {f} used: {}",
            summary["clear_sky"]
        );
    }
    assert!(used.len() >= 36, "{} of 40 clear images used", used.len());
    for i in summary["images"].as_array().unwrap() {
        assert!(i["contrast"].as_f64().unwrap() > 0.0);
    }
}

#[test]
fn issue6_bad_lambertian_input_exits_2_and_says_why() {
    let dir = tempfile::tempdir().unwrap();
    let s = simulate(dir.path(), Exposure::Ground);
    let out = dir.path().join("bad").join("lambertian.tif");
    let lambertian = |index: &Path, extra: &[&str]| {
        let mut args: Vec<std::ffi::OsString> = vec![
            "visibility".into(),
            "lambertian".into(),
            "--images".into(),
            s.dir.clone().into(),
            "--index".into(),
            index.into(),
            "--camera".into(),
            s.camera.clone().into(),
            "--out".into(),
            out.clone().into(),
        ];
        args.extend(extra.iter().map(Into::into));
        let refs: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
        run(&refs)
    };
    // Every image foggy: no clear-sky image.
    let foggy = s.dir.join("foggy.csv");
    std::fs::write(
        &foggy,
        "file,time,visibility_m\nimg_010.png,2024-10-10T09:20:00Z,200\n\
         img_011.png,2024-10-10T12:40:00Z,3000\n",
    )
    .unwrap();
    let result = lambertian(&foggy, &["--profile", "sinusoid"]);
    assert_bad_input(&result);
    let err = stderr(&result);
    assert!(
        err.contains("no clear-sky image") && err.contains("foggy.csv") && err.contains("10000 m"),
        "{err}"
    );
    // The luminance profile needs the column.
    let result = lambertian(&foggy, &["--profile", "luminance"]);
    assert_bad_input(&result);
    assert!(
        stderr(&result).contains("no 'luminance_cd_m2' column"),
        "{}",
        stderr(&result)
    );
    // normals without --normals; sky normalisation without a mask; a bad --out.
    let result = lambertian(&s.index, &["--profile", "normals"]);
    assert_bad_input(&result);
    assert!(stderr(&result).contains("--normals"), "{}", stderr(&result));
    let result = lambertian(&s.index, &["--profile", "sinusoid", "--normalise", "sky"]);
    assert_bad_input(&result);
    assert!(
        stderr(&result).contains("--sky-mask"),
        "{}",
        stderr(&result)
    );
    let result = lambertian(&s.index, &["--profile", "sky-model", "--sky-element", "10"]);
    assert_bad_input(&result);
    assert!(
        stderr(&result).contains("--sky-element"),
        "{}",
        stderr(&result)
    );
    let result = lambertian(&s.index, &["--profile", "sky-model", "--perez=-1,-0.32,10"]);
    assert_bad_input(&result);
    assert!(
        stderr(&result).contains("five finite coefficients"),
        "{}",
        stderr(&result)
    );
    // An index without a time column is refused whole.
    let no_time = s.dir.join("no_time.csv");
    std::fs::write(&no_time, "file,when\nimg_000.png,2024-10-10T09:20:00Z\n").unwrap();
    let result = lambertian(&no_time, &["--profile", "sinusoid"]);
    assert_bad_input(&result);
    let err = stderr(&result);
    assert!(
        err.contains("no_time.csv") && err.contains("no time column"),
        "{err}"
    );
    assert!(!out.exists() && !out.parent().unwrap().exists());
}

/// `visibility sky`: the daily clear-sky profile of the paper's meter element (Figs. 4–5),
/// as the library computes it, empty at night, peaking near solar noon; another element;
/// bad model parameters refused.
#[test]
fn issue6_sky_prints_the_clear_sky_luminance_of_an_element() {
    let dir = tempfile::tempdir().unwrap();
    let times = dir.path().join("times.txt");
    let lines: Vec<String> = (0..24)
        .map(|h| format!("2024-10-10T{h:02}:00:00Z"))
        .collect();
    std::fs::write(&times, lines.join("\n")).unwrap();
    let sky = |extra: &[&str]| {
        let mut args: Vec<std::ffi::OsString> = [
            "visibility",
            "sky",
            "--lat",
            "48.77",
            "--lon",
            "2.01",
            "--times",
        ]
        .iter()
        .map(Into::into)
        .collect();
        args.push(times.clone().into());
        args.extend(extra.iter().map(Into::into));
        let refs: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
        run(&refs)
    };
    let out = sky(&[]);
    assert_success(&out);
    let text = stdout(&out);
    let mut rows = text.lines();
    assert_eq!(
        rows.next(),
        Some("time,sun_azimuth_deg,sun_elevation_deg,luminance_cd_m2")
    );
    let site = Site::new(48.77, 2.01, 0.0).unwrap();
    let mut profile = Vec::new();
    for (row, line) in rows.zip(&lines) {
        let f: Vec<&str> = row.split(',').collect();
        assert_eq!(f[0], line);
        let sun = sun_position(&site, &parse_time(line).unwrap(), &SunOptions::default()).unwrap();
        assert!((f[2].parse::<f64>().unwrap() - sun.elevation_deg()).abs() < 1e-5);
        match sky_luminance_cd_m2(
            &PerezParameters::CLEAR_SKY,
            &sun.direction(),
            &PAPER_SKY_ELEMENT,
        ) {
            Some(l) => {
                let printed: f64 = f[3].parse().unwrap();
                assert!((printed - l).abs() <= 5e-4, "{line}: {printed} vs {l}");
                profile.push(printed);
            }
            None => {
                assert!(sun.elevation_deg() < 0.0 && f[3].is_empty(), "{row}");
                profile.push(0.0);
            }
        }
    }
    assert_eq!(profile.len(), 24);
    let peak = (0..24)
        .max_by(|&a, &b| profile[a].total_cmp(&profile[b]))
        .unwrap();
    assert!(
        (11..=12).contains(&peak),
        "peak at {peak} h UTC: {profile:?}"
    );
    // Towards the sun's side of the sky, brighter at noon.
    let south = sky(&["--sky-element", "180,40"]);
    assert_success(&south);
    let noon = |text: String| -> f64 {
        text.lines()
            .nth(13)
            .unwrap()
            .split(',')
            .nth(3)
            .unwrap()
            .parse()
            .unwrap()
    };
    assert!(noon(stdout(&south)) > 2.0 * noon(text.clone()));
    let bad = sky(&["--perez", "1,2,3,4"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(stderr(&bad).contains("--perez"), "{}", stderr(&bad));
}

/// NREL's SPA test case (Reda & Andreas 2004, Table A5.1).
#[test]
fn issue6_sun_position_matches_nrel_test_case() {
    let out = sitecast!(
        "visibility",
        "sun",
        "--lat",
        "39.742476",
        "--lon",
        "-105.1786",
        "--elevation",
        "1830.14",
        "--pressure-hpa",
        "820",
        "--temperature-c",
        "11",
        "--time",
        "2003-10-17T12:30:30-07:00"
    );
    assert_success(&out);
    let text = stdout(&out);
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("time,azimuth_deg,elevation_deg,zenith_deg")
    );
    let row: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(row[0], "2003-10-17T12:30:30-07:00");
    let azimuth: f64 = row[1].parse().unwrap();
    let elevation: f64 = row[2].parse().unwrap();
    let zenith: f64 = row[3].parse().unwrap();
    assert!((azimuth - 194.34024).abs() < 1e-3, "azimuth {azimuth}");
    assert!((zenith - 50.11162).abs() < 1e-3, "zenith {zenith}");
    assert!((elevation + zenith - 90.0).abs() < 1e-9);
    // With NREL's ΔT = 67 s the agreement is to 1e-5°.
    let out = sitecast!(
        "visibility",
        "sun",
        "--lat",
        "39.742476",
        "--lon",
        "-105.1786",
        "--elevation",
        "1830.14",
        "--pressure-hpa",
        "820",
        "--temperature-c",
        "11",
        "--delta-t",
        "67",
        "--time",
        "2003-10-17T12:30:30-07:00"
    );
    assert_success(&out);
    let row: Vec<f64> = stdout(&out)
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .skip(1)
        .map(|v| v.parse().unwrap())
        .collect();
    assert!(
        (row[0] - 194.34024).abs() < 1e-5 && (row[2] - 50.11162).abs() < 1e-5,
        "{row:?}"
    );

    // A list of times, and the errors of bad ones.
    let dir = tempfile::tempdir().unwrap();
    let times = dir.path().join("times.txt");
    std::fs::write(
        &times,
        "# a day at Trappes\n2024-06-21T04:00:00Z\n2024-06-21T12:00:00+02:00\n",
    )
    .unwrap();
    let out = sitecast!(
        "visibility",
        "sun",
        "--lat",
        "48.77",
        "--lon",
        "2.01",
        "--times",
        &times
    );
    assert_success(&out);
    assert_eq!(stdout(&out).lines().count(), 3);
    std::fs::write(&times, "2024-06-21T04:00:00Z\n2024-06-21 12:00\n").unwrap();
    let out = sitecast!(
        "visibility",
        "sun",
        "--lat",
        "48.77",
        "--lon",
        "2.01",
        "--times",
        &times
    );
    assert_bad_input(&out);
    let err = stderr(&out);
    assert!(
        err.contains("times.txt") && err.contains("line 2") && err.contains("UTC offset"),
        "{err}"
    );
    let out = sitecast!(
        "visibility",
        "sun",
        "--lat",
        "95",
        "--lon",
        "2",
        "--time",
        "2024-06-21T12:00Z"
    );
    assert_bad_input(&out);
    assert!(stderr(&out).contains("latitude"), "{}", stderr(&out));
}
