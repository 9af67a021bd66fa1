//! Visibility calibration, estimation and evaluation end to end, on a series made here from the
//! fixture site's depth map by Koschmieder's law (eq. 4) with known V, per-image gain, noise
//! and 8-bit quantisation.

use std::path::{Path, PathBuf};

use crate::util::*;

fn hash(i: usize) -> f64 {
    let mut h = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    h ^= h >> 29;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 32;
    (h >> 11) as f64 / (1u64 << 53) as f64
}

/// A fogged image of the depth map: intrinsic intensity R from a blocky texture (4 × 4
/// patches, so Sobel sees edges), sky A∞ = 0.8, gain, noise σ = 0.6 grey levels, 8 bits.
fn fogged(range: &[f32], width: usize, v: f64, gain: f64, seed: usize) -> Vec<u8> {
    range
        .iter()
        .enumerate()
        .map(|(i, &d)| {
            let (x, y) = (i % width, i / width);
            let r = 0.15 + 0.45 * hash(((y / 4) << 16) ^ (x / 4));
            let i_lin = if d.is_finite() {
                let t = (-3.0 * f64::from(d) / v).exp();
                r * t + 0.8 * (1.0 - t)
            } else {
                0.8
            };
            let noise = (hash(seed * 7_919_993 + i) + hash(seed * 3_141_592 + i + 17) - 1.0)
                * 0.6
                * 6f64.sqrt();
            (gain * i_lin * 255.0 * 0.9 + noise)
                .round()
                .clamp(0.0, 255.0) as u8
        })
        .collect()
}

/// Meshes and renders the fixture site, writes an all-Lambertian map and a series of
/// `count` images with V log-uniform from 60 m to 20 km plus clear-sky images.
fn series(dir: &Path, count: usize) -> (PathBuf, PathBuf, PathBuf, PathBuf) {
    let scene = mesh_site(dir, &site("camera.json"));
    let depth = dir.join("depth");
    assert_success(&sitecast!(
        "depth",
        "--camera",
        site("camera.json"),
        "--scene",
        &scene,
        "--out",
        &depth,
        "-q"
    ));
    let raster = sitecast_depth::raster::read_f32_tiff(&depth.join("depth.tif")).unwrap();
    let (w, h) = (raster.width as usize, raster.height as usize);
    let lambertian = dir.join("lambertian.tif");
    sitecast_depth::raster::write_f32_tiff(&lambertian, w as u32, h as u32, 1, &vec![1.0; w * h])
        .unwrap();
    let images = dir.join("images");
    std::fs::create_dir_all(&images).unwrap();
    let mut index = String::from("file,time,visibility_m,clear_sky\n");
    for k in 0..count {
        let clear = k % 5 == 0;
        let v = if clear {
            40_000.0
        } else {
            60.0 * (20_000.0f64 / 60.0).powf(hash(k + 99))
        };
        let gain = 0.75 + 0.5 * hash(k + 5);
        let pixels = fogged(&raster.values, w, v, gain, k);
        let name = format!("{k:04}.png");
        image::GrayImage::from_raw(w as u32, h as u32, pixels)
            .unwrap()
            .save(images.join(&name))
            .unwrap();
        index.push_str(&format!(
            "{name},2026-03-21T{:02}:{:02}:00+01:00,{v:.1},{}\n",
            8 + k / 60,
            k % 60,
            clear as u8
        ));
    }
    // A missing image: reported and scored as an error row, never fatal.
    index.push_str("missing.png,2026-03-21T18:00:00+01:00,500,0\n");
    let index_path = dir.join("index.csv");
    std::fs::write(&index_path, index).unwrap();
    (images, index_path, depth, lambertian)
}

/// `sitecast visibility estimate` of a series with a model, quietly.
fn estimate(model: &Path, images: &Path, index: &Path, out: &Path) -> std::process::Output {
    sitecast!(
        "visibility",
        "estimate",
        "--model",
        model,
        "--images",
        images,
        "--index",
        index,
        "--out",
        out,
        "-q"
    )
}

/// `sitecast visibility evaluate` of estimates against the index's truth.
fn evaluate(estimates: &Path, index: &Path, out: &Path) -> std::process::Output {
    sitecast!(
        "visibility",
        "evaluate",
        estimates,
        "--index",
        index,
        "--out",
        out
    )
}

fn table(out: &Path) -> Vec<(usize, f64)> {
    std::fs::read_to_string(out.join("table1.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[1].parse().unwrap(), f[2].parse().unwrap())
        })
        .collect()
}

/// `visibility calibrate` of a series with the bundled camera, writing `out`, with `extra`
/// options after the inputs.
fn calibrate_series(
    images: &Path,
    index: &Path,
    depth: &Path,
    lambertian: &Path,
    out: &Path,
    extra: &[&str],
) -> std::process::Output {
    calibrate_with_camera(
        &site("camera.json"),
        images,
        index,
        depth,
        lambertian,
        out,
        extra,
    )
}

/// [`calibrate_series`] with another camera file.
fn calibrate_with_camera(
    camera: &Path,
    images: &Path,
    index: &Path,
    depth: &Path,
    lambertian: &Path,
    out: &Path,
    extra: &[&str],
) -> std::process::Output {
    let mut args: Vec<std::ffi::OsString> = vec![
        "visibility".into(),
        "calibrate".into(),
        "--images".into(),
        images.into(),
        "--index".into(),
        index.into(),
        "--camera".into(),
        camera.into(),
        "--depth".into(),
        depth.into(),
        "--lambertian".into(),
        lambertian.into(),
        "--out".into(),
        out.into(),
    ];
    args.extend(extra.iter().map(Into::into));
    run(&args.iter().map(|a| a.as_os_str()).collect::<Vec<_>>())
}

#[test]
fn issue7_calibrate_estimate_evaluate_on_a_koschmieder_series() {
    let dir = tempfile::tempdir().unwrap();
    let (images, index, depth, lambertian) = series(dir.path(), 60);
    let calibrate_with = |extra: &[&str], out: &Path| {
        let extra: Vec<&str> = extra.iter().copied().chain(["-q"]).collect();
        calibrate_series(&images, &index, &depth, &lambertian, out, &extra)
    };
    let mut tables = Vec::new();
    for (mode, model, extra) in [
        (
            "labelled",
            "exponential",
            vec!["--fit-eta", "--fit-max-visibility", "1000"],
        ),
        ("labelled", "pixelwise", vec![]),
        ("fog-free", "pixelwise", vec![]),
        ("fog-free", "histogram", vec![]),
    ] {
        let model_path = dir.path().join(format!("{mode}-{model}.json"));
        let mut args = vec!["--mode", mode, "--model", model];
        args.extend(extra);
        let out = calibrate_with(&args, &model_path);
        assert_success(&out);
        let estimates = dir.path().join(format!("{mode}-{model}.csv"));
        let out = estimate(&model_path, &images, &index, &estimates);
        assert_success(&out);
        let csv = std::fs::read_to_string(&estimates).unwrap();
        assert_eq!(
            csv.lines().count(),
            1 + 60 + 1,
            "a row per image, the missing one flagged"
        );
        assert!(
            csv.lines().last().unwrap().contains("error: "),
            "{}",
            csv.lines().last().unwrap()
        );
        let eval = dir.path().join(format!("{mode}-{model}-eval"));
        let out = sitecast!(
            "visibility",
            "evaluate",
            &estimates,
            "--index",
            &index,
            "--model",
            &model_path,
            "--out",
            &eval
        );
        assert_success(&out);
        assert_eq!(
            listing(&eval),
            [
                "contrast_vs_visibility.png",
                "estimate_vs_truth.png",
                "table1.csv",
                "table1.md",
                "table1_ways.csv"
            ]
        );
        tables.push((mode, model, table(&eval)));
    }
    for (mode, model, t) in &tables {
        eprintln!("{mode} {model}: {t:?}");
    }
    // A∞ from a user's rectangle of sky (the image's top rows) instead of the sky mask: the
    // same uniform sky, the same model; a rectangle outside the image is bad input.
    let (with_region, without) = (dir.path().join("region.json"), dir.path().join("mask.json"));
    assert_success(&calibrate_with(
        &["--sky-region", "0,0,1280,30"],
        &with_region,
    ));
    assert_success(&calibrate_with(&[], &without));
    let scale = |p: &Path| {
        json(p)["calibration"]["model"]["contrast_scale"]
            .as_f64()
            .unwrap()
    };
    // Sky pixels are all 0.8 × gain, quantised: A∞ agrees to a grey level of ~184.
    assert!((scale(&with_region) / scale(&without) - 1.0).abs() < 0.01);
    assert_eq!(
        json(&with_region)["inputs"]["sky_region"],
        serde_json::json!([0, 0, 1280, 30])
    );
    assert_bad_input(&calibrate_with(
        &["--sky-region", "0,0,2000,30"],
        &dir.path().join("bad.json"),
    ));
    // With the exact physics of eq. 4 and a camera noise floor taken out, the models that
    // know each pixel's depth invert V to a few per cent below 1 km; the exponential law
    // (a fit of ψ) is looser, the more so as the gradient energy weighs pixels by their
    // squared contrast, which one exponential of depth describes less well (docs/
    // contrast-descriptor.md). Cells: 0–400, 0–1000 m.
    let cell = |i: usize, k: usize| tables[i].2[k].1;
    assert!(
        cell(0, 1) < 0.3,
        "labelled exponential 0–1000 m: {}",
        cell(0, 1)
    );
    assert!(
        cell(1, 1) < 0.08,
        "labelled pixel-wise 0–1000 m: {}",
        cell(1, 1)
    );
    assert!(
        cell(2, 1) < 0.10,
        "fog-free pixel-wise 0–1000 m: {}",
        cell(2, 1)
    );
    assert!(tables.iter().all(|(_, _, t)| t[0].0 > 5 && t[4].0 > t[1].0));
}

/// Issue 14: by default the labelled calibration fits the contrast by depth to the images
/// and chooses the descriptor's scale, both recorded in model.json and applied by
/// `estimate`; a scale it does not offer, or the fitted model without labels, is bad input.
#[test]
fn issue_14_the_default_calibration_fits_the_contrast_by_depth_at_a_chosen_scale() {
    let dir = tempfile::tempdir().unwrap();
    let (images, index, depth, lambertian) = series(dir.path(), 60);
    let calibrate = |extra: &[&str], out: &Path| {
        let extra: Vec<&str> = ["--fit-max-visibility", "1000"]
            .into_iter()
            .chain(extra.iter().copied())
            .collect();
        calibrate_series(&images, &index, &depth, &lambertian, out, &extra)
    };
    let model = dir.path().join("model.json");
    let out = calibrate(&[], &model);
    assert_success(&out);
    assert!(
        stdout(&out).contains("kept: its model spans"),
        "{}",
        stdout(&out)
    );
    let file = json(&model);
    assert_eq!(file["calibration"]["model"]["depth"]["kind"], "fitted");
    let scale = file["inputs"]["scale"].as_u64().unwrap();
    assert!([1, 2, 4].contains(&scale), "{scale}");
    let estimates = dir.path().join("estimates.csv");
    assert_success(&estimate(&model, &images, &index, &estimates));
    let eval = dir.path().join("eval");
    assert_success(&evaluate(&estimates, &index, &eval));
    // The simulator's exact physics: a few per cent below 1 km, as the pixel-wise model.
    let cells = table(&eval);
    assert!(cells[1].1 < 0.08, "fitted 0–1000 m: {cells:?}");
    let fixed = dir.path().join("fixed.json");
    assert_success(&calibrate(&["--scale", "2"], &fixed));
    assert_eq!(json(&fixed)["inputs"]["scale"], 2);
    assert_bad_input(&calibrate(&["--scale", "3"], &dir.path().join("bad.json")));
    assert_bad_input(&calibrate_series(
        &images,
        &index,
        &depth,
        &lambertian,
        &dir.path().join("bad.json"),
        &["--mode", "fog-free", "--model", "fitted"],
    ));
}

/// Issue 14, point 5: fog-free calibration with the clear-sky contrasts turned into fog light
/// by the sun-and-sky model. The series' clear images are taken in the morning sun, so the
/// model takes part of their contrast for direct sunlight, which fog removes: the contrast
/// scale comes out lower than with the contrasts as measured — and as the series' images carry
/// no sunlight at all, the check that sunny clear images show it warns. Without a camera pose
/// there is no sun to place: bad input.
#[test]
fn issue_14_fog_free_calibration_takes_the_sunlight_out_of_clear_contrasts() {
    let dir = tempfile::tempdir().unwrap();
    let (images, index, depth, lambertian) = series(dir.path(), 30);
    let scale_of = |light: &str| {
        let out = dir.path().join(format!("{light}.json"));
        let args = ["--mode", "fog-free", "--scale", "1", "--clear-light", light];
        let run = calibrate_series(&images, &index, &depth, &lambertian, &out, &args);
        assert_success(&run);
        // The series' images are fogged without any sunlight: the model says so.
        assert_eq!(
            stderr(&run).contains("they look overcast"),
            light == "model",
            "{}",
            stderr(&run)
        );
        json(&out)["calibration"]["model"]["contrast_scale"]
            .as_f64()
            .unwrap()
    };
    let (modelled, measured) = (scale_of("model"), scale_of("measured"));
    assert!(
        modelled < 0.9 * measured && modelled > 0.05 * measured,
        "Δρ̄ {modelled} with the light model, {measured} as measured"
    );
    let mut camera = json(&site("camera.json"));
    camera.as_object_mut().unwrap().remove("pose");
    let unposed = dir.path().join("unposed.json");
    std::fs::write(&unposed, camera.to_string()).unwrap();
    let out = calibrate_with_camera(
        &unposed,
        &images,
        &index,
        &depth,
        &lambertian,
        &dir.path().join("bad.json"),
        &["--mode", "fog-free", "--clear-light", "model"],
    );
    assert_bad_input(&out);
    assert!(stderr(&out).contains("pose"), "{}", stderr(&out));
}

/// The simulator's series of the fixture site, its Lambertian map scored against the
/// simulator's truth (issue 6), then the labelled pixel-wise model evaluated (issue 7).
#[test]
fn issue6_lambertian_map_of_a_simulated_series_separates_specular_surfaces() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let series = d.join("series");
    assert_success(&sitecast!(
        "synth",
        "series",
        "--site",
        fixtures().join("site-small"),
        "--out",
        &series,
        "--downscale",
        "4",
        "-q"
    ));
    let camera = series.join("camera.json");
    let scene = mesh_site(d, &camera);
    let depth = d.join("depth");
    assert_success(&sitecast!(
        "depth", "--camera", &camera, "--scene", &scene, "--out", &depth, "-q"
    ));
    let (images, index) = (series.join("images"), series.join("index.csv"));
    for profile in [
        "luminance",
        "sky-model",
        "sinusoid",
        "any-orientation",
        "normals",
    ] {
        let map = d.join(format!("lambertian-{profile}.tif"));
        let out = sitecast!(
            "visibility",
            "lambertian",
            "--images",
            &images,
            "--index",
            &index,
            "--camera",
            &camera,
            "--profile",
            profile,
            "--sky-mask",
            depth.join("sky.png"),
            "--normals",
            depth.join("normals.tif"),
            "--truth",
            series.join("truth").join("lambertian.png"),
            "--out",
            &map
        );
        assert_success(&out);
        assert!(
            stdout(&out).contains("against the truth"),
            "{}",
            stdout(&out)
        );
        let summary = json(&d.join(format!("lambertian-{profile}.json")));
        let scores = &summary["truth"]["scores"];
        let (p, r) = (
            scores["precision"].as_f64().unwrap(),
            scores["recall"].as_f64().unwrap(),
        );
        // Measured at 640×360: precision 0.97–0.99, recall 0.91–0.99 by profile; windows and
        // metal roofs are what the map must reject.
        assert!(p > 0.93 && r > 0.8, "{profile}: precision {p}, recall {r}");
        // The luminance profile checks the meter's readings against the clear sky (issue 6:
        // clouds on its element had left it recall 0.18 on the bundled series).
        let check = &summary["luminance_check"];
        if profile == "luminance" {
            assert!(check["checked"].as_u64().unwrap() > 20, "{check}");
            assert!((check["median_ratio_reading_to_model"].as_f64().unwrap() - 1.0).abs() < 0.05);
        } else {
            assert!(check.is_null(), "{profile}: {check}");
        }
    }
    let model = d.join("model.json");
    assert_success(&sitecast!(
        "visibility",
        "calibrate",
        "--images",
        &images,
        "--index",
        &index,
        "--camera",
        &camera,
        "--depth",
        &depth,
        "--lambertian",
        d.join("lambertian-sinusoid.tif"),
        "--model",
        "pixelwise",
        "--fit-max-visibility",
        "1000",
        "--out",
        &model,
        "-q"
    ));
    let estimates = d.join("estimates.csv");
    assert_success(&estimate(&model, &images, &index, &estimates));
    let eval = d.join("eval");
    assert_success(&evaluate(&estimates, &index, &eval));
    let rows: Vec<f64> = std::fs::read_to_string(eval.join("table1.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(2).unwrap().parse().unwrap())
        .collect();
    // Below 400 m the fog's own light lights the scene and the labelled fit holds (8.7 % at
    // 320×180). Above ~500 m the simulator's fog layer lets the sun through, which no fit on
    // V ≤ 1 km can see: the contrast rises faster than attenuation alone explains, and the
    // pixel-wise model, no longer inflating the pixels it cannot see (issue 14), estimates
    // 0–1000 m to ~24 %.
    assert!(rows[0] < 0.15 && rows[1] < 0.3, "Table 1: {rows:?}");
}

/// Issue 14: `visibility_m` is always the point estimate and a flagged row names its bound,
/// never reporting a value the flag excludes; evaluate prints Table 1 three ways; a series
/// that clips below full scale (a video-range camera's 235) has its saturation found and kept
/// in model.json; a saturation level out of range is bad input.
#[test]
fn issue_14_flagged_estimates_name_their_bound_and_table1_is_made_three_ways() {
    let dir = tempfile::tempdir().unwrap();
    let (images, index, depth, lambertian) = series(dir.path(), 40);
    // Brighter, and clipped at 235 as a video-range camera does: the sky of most images.
    for entry in std::fs::read_dir(&images).unwrap() {
        let path = entry.unwrap().path();
        let mut grey = image::open(&path).unwrap().to_luma8();
        grey.pixels_mut()
            .for_each(|p| p.0[0] = (f32::from(p.0[0]) * 1.4).min(235.0) as u8);
        grey.save(&path).unwrap();
    }
    let model = dir.path().join("model.json");
    // The pixel-wise model, whose measurable limit is below the clear-sky images' V, so that
    // both flags occur (the fitted model of 20 fog images measures them).
    let calibrate = |extra: &[&str]| {
        let extra: Vec<&str> = ["--fit-max-visibility", "1000", "--model", "pixelwise"]
            .into_iter()
            .chain(extra.iter().copied())
            .collect();
        calibrate_series(&images, &index, &depth, &lambertian, &model, &extra)
    };
    assert_bad_input(&calibrate(&["--saturation", "300"]));
    let out = calibrate(&[]);
    assert_success(&out);
    assert!(
        stdout(&out).contains("clip at grey level 235"),
        "{}",
        stdout(&out)
    );
    let saturation = json(&model)["inputs"]["saturation"].as_f64().unwrap();
    assert!((saturation * 255.0 - 235.0).abs() < 0.01, "{saturation}");
    let estimates = dir.path().join("estimates.csv");
    assert_success(&estimate(&model, &images, &index, &estimates));
    let text = std::fs::read_to_string(&estimates).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|c| *c == name).unwrap();
    let (v, flag, bound) = (col("visibility_m"), col("flag"), col("bound_m"));
    let mut flagged = 0;
    for line in text.lines().skip(1).filter(|l| !l.contains("error: ")) {
        let f: Vec<&str> = line.split(',').collect();
        let value: f64 = f[v].parse().unwrap();
        match f[flag] {
            "ok" => assert_eq!(f[bound], "", "{line}"),
            "above_range" => {
                flagged += 1;
                assert!(value >= f[bound].parse::<f64>().unwrap(), "{line}");
            }
            "below_range" => {
                flagged += 1;
                assert!(value <= f[bound].parse::<f64>().unwrap(), "{line}");
            }
            other => panic!("flag {other}"),
        }
    }
    assert!(
        flagged > 0,
        "the clear-sky images are beyond the measurable range"
    );
    let eval = dir.path().join("eval");
    assert_success(&evaluate(&estimates, &index, &eval));
    let markdown = std::fs::read_to_string(eval.join("table1.md")).unwrap();
    assert!(
        markdown.contains("(flagged images at their bound)")
            && markdown.contains("(flagged images left out)"),
        "{markdown}"
    );
    let ways = std::fs::read_to_string(eval.join("table1_ways.csv")).unwrap();
    assert_eq!(ways.lines().count(), 1 + 3 * 5);
}

/// Issue 15, point 7: `visibility estimate --out I.csv --index I.csv` destroyed the index; an
/// output that is one of the inputs (under any name) is refused before anything is written.
#[test]
fn issue15_an_output_over_an_input_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let index = dir.path().join("index.csv");
    std::fs::copy(site("series/index.csv"), &index).unwrap();
    let before = std::fs::read(&index).unwrap();
    let same = dir.path().join(".").join("index.csv");
    let out = sitecast!(
        "visibility",
        "estimate",
        "--model",
        "model.json",
        "--images",
        site("series"),
        "--index",
        &index,
        "--out",
        &same
    );
    assert_bad_input(&out);
    assert!(
        stderr(&out).contains("is the --index file"),
        "{}",
        stderr(&out)
    );
    assert_eq!(std::fs::read(&index).unwrap(), before);
}

/// Issue 15 (point 7): a bad ground truth does not stop an image being estimated; `evaluate`
/// needs no images, says what it did not score and why, and refuses an impossible estimate.
#[test]
fn issue15_evaluate_scores_what_it_says_and_a_bad_truth_is_only_a_note() {
    let dir = tempfile::tempdir().unwrap();
    let (images, index, depth, lambertian) = series(dir.path(), 30);
    let model = dir.path().join("model.json");
    assert_success(&calibrate_series(
        &images,
        &index,
        &depth,
        &lambertian,
        &model,
        &["--fit-max-visibility", "1000"],
    ));
    // Line 3 is image 0001: its truth made impossible.
    let text = std::fs::read_to_string(&index).unwrap();
    let line_3 = text.lines().nth(2).unwrap().to_string();
    let bad_truth = line_3.replace(line_3.split(',').nth(2).unwrap(), "-3");
    let elsewhere = dir.path().join("elsewhere");
    std::fs::create_dir_all(&elsewhere).unwrap();
    let bad_index = elsewhere.join("index.csv");
    std::fs::write(&bad_index, text.replace(&line_3, &bad_truth)).unwrap();
    let estimates = dir.path().join("estimates.csv");
    let out = sitecast!(
        "visibility",
        "estimate",
        "--model",
        &model,
        "--images",
        &images,
        "--index",
        &bad_index,
        "--out",
        &estimates
    );
    assert_success(&out);
    assert!(stderr(&out).contains("line 3 (0001.png): column 'visibility_m': -3 is out of range"));
    let rows = std::fs::read_to_string(&estimates).unwrap();
    let row = rows.lines().find(|l| l.starts_with("0001.png,")).unwrap();
    assert!(!row.contains("error"), "{row}");
    // The index's folder has no images: evaluate does not look for them. Its truths: the 30
    // rows but 0001's, missing.png's included (an error row in the estimates).
    let eval = dir.path().join("eval");
    let out = evaluate(&estimates, &bad_index, &eval);
    assert_success(&out);
    assert!(
        stdout(&out).contains(
            "29 estimates scored against 30 ground-truth rows; not scored: 1 without ground \
             truth in the index, 1 error rows"
        ),
        "{}",
        stdout(&out)
    );
    // An impossible estimate is refused, naming the line, not dropped while counted.
    let impossible = dir.path().join("impossible.csv");
    let mut lines: Vec<String> = rows.lines().map(String::from).collect();
    let mut fields: Vec<String> = lines[1].split(',').map(String::from).collect();
    fields[3] = "-5".into();
    lines[1] = fields.join(",");
    std::fs::write(&impossible, lines.join("\n")).unwrap();
    let out = evaluate(&impossible, &index, &dir.path().join("eval-bad"));
    assert_bad_input(&out);
    assert!(
        stderr(&out).contains("line 2: visibility_m -5 is out of range"),
        "{}",
        stderr(&out)
    );
    assert!(!dir.path().join("eval-bad").exists());
    // An index with no truth at all says so, and one whose truths are all unusable too.
    let no_column = elsewhere.join("no-column.csv");
    std::fs::write(
        &no_column,
        "file,time\n0001.png,2026-03-21T08:01:00+01:00\n",
    )
    .unwrap();
    let out = evaluate(&estimates, &no_column, &dir.path().join("eval-none"));
    assert_bad_input(&out);
    assert!(stderr(&out).contains("the header has no visibility_m column"));
    let unusable = elsewhere.join("unusable.csv");
    std::fs::write(
        &unusable,
        "file,time,visibility_m\n0001.png,2026-03-21T08:01:00+01:00,-1\n",
    )
    .unwrap();
    let out = evaluate(&estimates, &unusable, &dir.path().join("eval-none"));
    assert_bad_input(&out);
    assert!(
        stderr(&out).contains("no row has a usable visibility_m"),
        "{}",
        stderr(&out)
    );
}
