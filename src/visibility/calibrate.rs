//! `sitecast visibility calibrate`: fit a visibility model m(V) to an image series, with ground
//! truth (labelled) or from clear-sky images and the 3D model alone (fog-free), into model.json.

use std::path::{Path, PathBuf};

use clap::{Args, ValueEnum};
use rayon::prelude::*;
use sitecast_camera::CameraFile;
use sitecast_visibility::calibration::{calibrate_fog_free, calibrate_labelled_with, Labelled};
use sitecast_visibility::contrast::{Descriptor, Saturation, SeriesCheck, Weights};
use sitecast_visibility::measure::{
    detect_series_saturation, measure, measure_with_gradient, read_lambertian, DepthInputs,
};
use sitecast_visibility::model::{DepthModel, KOSCHMIEDER};
use sitecast_visibility::model_file::{CalibrationMode, ModelFile, ModelInputs};
use sitecast_visibility::series::{SeriesIndex, SeriesRow};

use crate::failure::Failure;
use crate::progress::Ui;

/// Clear-sky images are those with V at least this when the index has no clear_sky column.
pub const CLEAR_SKY_MIN_VISIBILITY_M: f64 = 10_000.0;

/// Fit a visibility model m(V) to an image series and write model.json.
///
/// Labelled mode fits the contrast scale (and with --fit-eta the exponential η) by least
/// squares on the images of the index with a visibility_m (those up to --fit-max-visibility).
/// Fog-free mode needs no fog at all: the depth distribution comes from the 3D model and the
/// contrast scale from the clear-sky images (the index's clear_sky column, else images with
/// visibility_m ≥ 10 km).
#[derive(Args)]
pub struct CalibrateArgs {
    /// Folder of the images.
    #[arg(long)]
    images: PathBuf,
    /// index.csv of the series (file,time[,visibility_m][,luminance_cd_m2][,clear_sky]).
    #[arg(long)]
    index: PathBuf,
    /// The camera (its image size is checked against the depth map).
    #[arg(long)]
    camera: PathBuf,
    /// The `sitecast depth` folder of this camera.
    #[arg(long)]
    depth: PathBuf,
    /// The Lambertian confidence map (`sitecast visibility lambertian`).
    #[arg(long)]
    lambertian: PathBuf,
    /// labelled: fit on ground truth; fog-free: clear-sky images and the 3D model only.
    #[arg(long, value_enum, default_value_t = Mode::Labelled)]
    mode: Mode,
    /// The depth distribution ψ: pixelwise (each weighted pixel's own depth and contrast; the
    /// default, as the gradient-energy descriptor weighs pixels by their squared contrast,
    /// which no depth histogram of all pixels describes), or the paper's exponential fit of
    /// the depth map, uniform, or histogram.
    #[arg(long, value_enum, default_value_t = Kind::Pixelwise)]
    model: Kind,
    /// Fit η of the exponential model too (labelled mode), instead of the depth map's fit.
    #[arg(long)]
    fit_eta: bool,
    /// With --fit-eta, fit the exponential model's truncation D too.
    #[arg(long, requires = "fit_eta")]
    fit_truncation: bool,
    /// Labelled mode: fit only images with V up to this, metres (the paper: 1000).
    #[arg(long)]
    fit_max_visibility: Option<f64>,
    /// Clear-sky images of the same camera (an index of the --images folder) for the
    /// pixel-wise labelled model's prior on surfaces the fitted images cannot see; default:
    /// the clear-sky images of --index.
    #[arg(long)]
    clear_index: Option<PathBuf>,
    /// Visibility on clear-sky images when the index does not give it, metres.
    #[arg(long, default_value_t = 30_000.0)]
    clear_visibility: f64,
    /// Lambertian confidence below which a pixel is not counted.
    #[arg(long, default_value_t = 0.0)]
    lambertian_threshold: f32,
    /// Measure the sky intensity A∞ on this rectangle X0,Y0,X1,Y1 (pixels, end exclusive)
    /// instead of the depth step's sky mask.
    #[arg(long, value_parser = parse_region)]
    sky_region: Option<[usize; 4]>,
    /// Grey level at or above which a pixel is saturated, on the 8-bit scale (e.g. 235 for a
    /// video-range camera); without it a saturation spike is detected on each image.
    /// Saturated pixels are kept out of A∞, the noise and the contrast.
    #[arg(long, value_parser = parse_saturation)]
    saturation: Option<f32>,
    /// The camera's gamma: grey levels are raised to it to be linear in luminance (1: a
    /// linear camera, as the paper assumes; about 2.2 for sRGB-like encoding).
    #[arg(long, default_value_t = 1.0)]
    gamma: f32,
    /// Output model file.
    #[arg(long)]
    out: PathBuf,
}

#[derive(Clone, Copy, ValueEnum)]
enum Mode {
    Labelled,
    FogFree,
}

#[derive(Clone, Copy, ValueEnum)]
enum Kind {
    Exponential,
    Uniform,
    Histogram,
    Pixelwise,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Exponential => "exponential",
            Kind::Uniform => "uniform",
            Kind::Histogram => "histogram",
            Kind::Pixelwise => "pixelwise",
        }
    }
}

fn parse_saturation(s: &str) -> Result<f32, String> {
    match s.trim().parse::<f32>() {
        Ok(v) if v > 0.0 && v <= 255.0 => Ok(v / 255.0),
        _ => Err(format!("'{s}': expected a grey level in (0, 255]")),
    }
}

fn parse_region(s: &str) -> Result<[usize; 4], String> {
    let v: Vec<usize> = s
        .split(',')
        .map(|p| p.trim().parse::<usize>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("'{s}': expected X0,Y0,X1,Y1 in pixels"))?;
    <[usize; 4]>::try_from(v).map_err(|_| format!("'{s}': expected four numbers X0,Y0,X1,Y1"))
}

/// The camera's weights: depth folder, Lambertian map, threshold, where A∞ is measured, and
/// the saturation level (an encoded grey level, fraction of full scale, whatever the gamma;
/// detected per image, at full scale only, without one).
pub fn load_weights(
    depth_dir: &Path,
    lambertian: &Path,
    threshold: f32,
    sky_region: Option<[usize; 4]>,
    saturation: Option<f32>,
) -> Result<(DepthInputs, Weights), Failure> {
    let depth = DepthInputs::read(depth_dir).map_err(Failure::bad_input)?;
    let r = read_lambertian(lambertian, depth.width, depth.height).map_err(Failure::bad_input)?;
    let weights = Weights::new(
        depth.width,
        depth.height,
        &r,
        &depth.range,
        &depth.sky,
        threshold,
    )
    .map_err(|e| {
        Failure::usage(format!(
            "cannot weight the contrast with '{}' and '{}': {e}",
            lambertian.display(),
            depth_dir.display()
        ))
    })?;
    let weights = match sky_region {
        Some(region) => weights.with_sky_region(region).map_err(|_| {
            Failure::usage(format!(
                "--sky-region {region:?}: must be a non-empty rectangle inside the {} × {} image",
                depth.width, depth.height
            ))
        })?,
        None => weights,
    };
    Ok((depth, with_saturation(weights, saturation)))
}

/// The weights with a saturation level (a fraction of full scale as the images store it),
/// or per-image detection without one.
fn with_saturation(weights: Weights, saturation: Option<f32>) -> Weights {
    match saturation {
        Some(level) => weights.with_saturation(Saturation::Level(level)),
        None => weights,
    }
}

/// How many images' worth of unattenuated view a pixel's contrast prior counts as (see
/// [`pixel_masses`]).
const PIXEL_PRIOR_IMAGES: f64 = 1.0;

/// Clear-sky images the pixel-wise prior is measured on, at most (spread over the series).
const PRIOR_CLEAR_IMAGES: usize = 64;

/// The pixel-wise model's mass of every pixel: its weight times its contrast energy at
/// V = ∞, cᵢ, fitted by least squares over images of known visibility Vₖ: eᵢₖ ≈ cᵢ aᵢₖ with
/// aᵢₖ = e^(−6dᵢ/Vₖ) (energy form of eq. 7) and eᵢₖ the pixel's gradient energy over A∞²
/// less the image's noise energy f² ([`fold_pixel_energies`]). A pixel the images never see
/// unattenuated (Σₖ aᵢₖ² → 0: far pixels in dense fog) has no information on cᵢ, and dividing
/// its noise residual by that vanishing attenuation would inflate its mass without bound; so
/// cᵢ is shrunk towards a prior pᵢ, counting as [`PIXEL_PRIOR_IMAGES`] unattenuated image:
/// cᵢ = (Σₖ eᵢₖ aᵢₖ + λ pᵢ) / (Σₖ aᵢₖ² + λ), clamped at 0. The prior is the pixel's own
/// clear-sky contrast energy scaled to the fitted images' light, pᵢ = κ cᵢ,clear with κ the
/// ratio of fitted to clear contrast over the pixels that are determined (Σₖ aᵢₖ² ≥ 1) — the
/// clear sky tells how contrasted each far surface is, the fog how bright the light that
/// fog leaves makes it — or, without clear-sky images, the weighted mean c̄ of the determined
/// pixels. For clear-sky images (aᵢₖ ≈ 1) cᵢ is nearly the mean clear contrast energy.
fn pixel_masses(
    sources: &[(&SeriesRow, f64)],
    clear: &[(&SeriesRow, f64)],
    depth: &DepthInputs,
    weights: &Weights,
    gamma: f32,
    ui: &Ui,
) -> Vec<f64> {
    let n = weights.weights().len();
    let (ea, aa) = fold_pixel_energies(sources, depth, weights, gamma, ui);
    let w = |i: usize| f64::from(weights.weight(i));
    let determined: Vec<usize> = (0..n).filter(|&i| w(i) > 0.0 && aa[i] >= 1.0).collect();
    let fitted = |i: usize| ea[i] / aa[i];
    let mean_prior = || {
        let total: f64 = determined.iter().map(|&i| w(i)).sum();
        let mean = determined.iter().map(|&i| w(i) * fitted(i)).sum::<f64>() / total;
        vec![if mean > 0.0 { mean } else { 0.0 }; n]
    };
    let prior = if clear.is_empty() || determined.is_empty() {
        mean_prior()
    } else {
        let step = clear.len().div_ceil(PRIOR_CLEAR_IMAGES).max(1);
        let sample: Vec<(&SeriesRow, f64)> = clear.iter().step_by(step).copied().collect();
        let (ec, ac) = fold_pixel_energies(&sample, depth, weights, gamma, ui);
        let clear_energy: Vec<f64> = (0..n)
            .map(|i| {
                if ac[i] > 0.0 {
                    (ec[i] / ac[i]).max(0.0)
                } else {
                    0.0
                }
            })
            .collect();
        let (num, den) = determined.iter().fold((0.0, 0.0), |(a, b), &i| {
            (a + w(i) * fitted(i), b + w(i) * clear_energy[i])
        });
        if num > 0.0 && den > 0.0 {
            clear_energy.iter().map(|c| num / den * c).collect()
        } else {
            mean_prior()
        }
    };
    (0..n)
        .map(|i| {
            let c = (ea[i] + PIXEL_PRIOR_IMAGES * prior[i]) / (aa[i] + PIXEL_PRIOR_IMAGES);
            w(i) * c.max(0.0)
        })
        .collect()
}

/// Per pixel, Σₖ eᵢₖ aᵢₖ and Σₖ aᵢₖ² over `sources` (images with their visibility), for the
/// least squares of [`pixel_masses`]. Images are decoded a few at a time and summed, so
/// memory does not grow with their number.
fn fold_pixel_energies(
    sources: &[(&SeriesRow, f64)],
    depth: &DepthInputs,
    weights: &Weights,
    gamma: f32,
    ui: &Ui,
) -> (Vec<f64>, Vec<f64>) {
    let n = weights.weights().len();
    let (mut ea, mut aa) = (vec![0.0f64; n], vec![0.0f64; n]);
    let bar = ui.bar(sources.len() as u64, "per-pixel contrasts");
    for chunk in sources.chunks(4 * rayon::current_num_threads()) {
        let measured: Vec<_> = chunk
            .par_iter()
            .map(|(r, v)| {
                let m = measure_with_gradient(&r.path, weights, gamma).map(|(d, g)| (d, g, *v));
                bar.inc(1);
                m
            })
            .collect();
        for m in measured {
            let (d, g, v) = match m {
                Ok(x) => x,
                Err(e) => {
                    tracing::warn!("image skipped: {e}");
                    continue;
                }
            };
            let floor2 = d.noise_floor * d.noise_floor;
            for i in 0..n {
                if weights.weight(i) > 0.0 {
                    let a = (-2.0 * KOSCHMIEDER * f64::from(depth.range[i]) / v).exp();
                    ea[i] += (f64::from(g[i]) - floor2) * a;
                    aa[i] += a * a;
                }
            }
        }
    }
    bar.finish_and_clear();
    (ea, aa)
}

/// Warns about a sky that is not the horizon sky the descriptor needs, and about images whose
/// noise could not be measured on it ([`SeriesCheck`]); says how many images were found
/// saturated.
fn warn_about_sky<'a>(descriptors: impl Iterator<Item = &'a Descriptor>) {
    let mut check = SeriesCheck::default();
    descriptors.for_each(|d| check.add(d));
    for warning in check.warnings() {
        tracing::warn!("{warning}");
    }
    if check.saturated_images > 0 {
        tracing::info!(
            "{} of {} images have saturated pixels: kept out of A∞, the noise and the contrast",
            check.saturated_images,
            check.images
        );
    }
}

/// The series' index, with its skipped rows reported.
pub fn read_series(index: &Path, images: &Path) -> Result<SeriesIndex, Failure> {
    let series = SeriesIndex::read(index, images).map_err(Failure::bad_input)?;
    for s in series.skipped.iter().take(10) {
        tracing::warn!(
            "{} line {}: {} skipped: {}",
            index.display(),
            s.line,
            s.file,
            s.reason
        );
    }
    if series.skipped.len() > 10 {
        tracing::warn!("{} more rows skipped", series.skipped.len() - 10);
    }
    Ok(series)
}

pub fn run(args: CalibrateArgs, ui: &Ui) -> Result<(), Failure> {
    for (name, v) in [
        ("--clear-visibility", Some(args.clear_visibility)),
        ("--fit-max-visibility", args.fit_max_visibility),
    ] {
        if let Some(v) = v {
            if !(v.is_finite() && v > 0.0) {
                return Err(Failure::usage(format!(
                    "{name} {v}: must be a positive number of metres"
                )));
            }
        }
    }
    let camera = CameraFile::read(&args.camera).map_err(Failure::bad_input)?;
    let (depth, weights) = load_weights(
        &args.depth,
        &args.lambertian,
        args.lambertian_threshold,
        args.sky_region,
        args.saturation,
    )?;
    if (
        camera.model.width() as usize,
        camera.model.height() as usize,
    ) != (depth.width, depth.height)
    {
        return Err(Failure::usage(format!(
            "camera '{}' is {} × {} pixels but depth folder '{}' is {} × {}",
            args.camera.display(),
            camera.model.width(),
            camera.model.height(),
            args.depth.display(),
            depth.width,
            depth.height
        )));
    }
    let series = read_series(&args.index, &args.images)?;
    // A clip below full scale (a video-range camera's 235) shows as the same histogram spike
    // across the series; it is then fixed for the camera, in model.json.
    let saturation = args.saturation.or_else(|| {
        let paths: Vec<&Path> = series.rows.iter().map(|r| r.path.as_path()).collect();
        let level = detect_series_saturation(&paths, (depth.width as u32, depth.height as u32));
        if let Some(level) = level {
            println!(
                "saturation: the images clip at grey level {:.0} of 255 (a histogram spike in most \
                 of them); those pixels are kept out (set --saturation to override)",
                255.0 * level
            );
        }
        level
    });
    let weights = with_saturation(weights, saturation);
    let is_clear = |r: &SeriesRow| match r.clear_sky {
        Some(c) => c,
        None => r
            .visibility_m
            .is_some_and(|v| v >= CLEAR_SKY_MIN_VISIBILITY_M),
    };
    let clear: Vec<&SeriesRow> = series.rows.iter().filter(|r| is_clear(r)).collect();
    let prior_series = match &args.clear_index {
        Some(index) => Some(read_series(index, &args.images)?),
        None => None,
    };
    let clear_rows: Vec<&SeriesRow> = match &prior_series {
        Some(s) => s.rows.iter().filter(|r| is_clear(r)).collect(),
        None => clear.clone(),
    };
    let clear_visibility = {
        let mut v: Vec<f64> = clear.iter().filter_map(|r| r.visibility_m).collect();
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(args.clear_visibility)
    };
    let needs_clear = matches!(args.mode, Mode::FogFree);
    if needs_clear && clear.is_empty() {
        return Err(Failure::usage(format!(
            "index '{}' has no clear-sky image (clear_sky = 1, or visibility_m ≥ {} m without that column): \
             the fog-free calibration needs some",
            args.index.display(),
            CLEAR_SKY_MIN_VISIBILITY_M,
        )));
    }

    // ψ; for the pixel-wise model, each pixel's own contrast at V = ∞: from the clear-sky
    // images (fog-free), or fitted on the labelled images (labelled).
    let depth_model = if matches!(args.model, Kind::Pixelwise) {
        let sources: Vec<(&SeriesRow, f64)> = match args.mode {
            Mode::FogFree => clear
                .iter()
                .map(|r| (*r, r.visibility_m.unwrap_or(clear_visibility)))
                .collect(),
            Mode::Labelled => series
                .rows
                .iter()
                .filter_map(|r| r.visibility_m.map(|v| (r, v)))
                .filter(|(_, v)| args.fit_max_visibility.is_none_or(|m| *v <= m))
                .collect(),
        };
        // Labelled: the clear-sky images of the index (or of --clear-index) give the prior of
        // the pixels the fitted images cannot see.
        let prior_rows: Vec<(&SeriesRow, f64)> = match args.mode {
            Mode::FogFree => Vec::new(),
            Mode::Labelled => clear_rows
                .iter()
                .map(|r| (*r, r.visibility_m.unwrap_or(clear_visibility)))
                .collect(),
        };
        let mass = pixel_masses(&sources, &prior_rows, &depth, &weights, args.gamma, ui);
        DepthModel::pixelwise(&depth.range, &mass).ok_or_else(|| {
            Failure::usage("no weighted pixel has any contrast: the pixel-wise model is empty")
        })?
    } else {
        depth
            .depth_model(args.model.name())
            .map_err(Failure::bad_input)?
    };

    let calibration = match args.mode {
        Mode::Labelled => {
            let labelled: Vec<&SeriesRow> = series.rows.iter().filter(|r| r.visibility_m.is_some()).collect();
            if labelled.is_empty() {
                return Err(Failure::usage(format!(
                    "index '{}' has no visibility_m column or value: labelled calibration needs ground truth \
                     (or use --mode fog-free)",
                    args.index.display()
                )));
            }
            let bar = ui.bar(labelled.len() as u64, "measuring");
            let measured: Vec<(Labelled, Descriptor)> = labelled
                .par_iter()
                .filter_map(|r| {
                    let m = measure(&r.path, &weights, args.gamma);
                    bar.inc(1);
                    match m {
                        Ok(d) => Some((
                            Labelled {
                                visibility_m: r.visibility_m.unwrap_or(f64::NAN),
                                scene_contrast: d.scene_contrast(),
                            },
                            d,
                        )),
                        Err(e) => {
                            tracing::warn!("image skipped: {e}");
                            None
                        }
                    }
                })
                .collect();
            bar.finish_and_clear();
            warn_about_sky(measured.iter().map(|(_, d)| d));
            let samples: Vec<Labelled> = measured.iter().map(|(s, _)| *s).collect();
            calibrate_labelled_with(depth_model, &samples, args.fit_eta, args.fit_truncation, args.fit_max_visibility)
        }
        Mode::FogFree => {
            let measured: Vec<Descriptor> = clear
                .par_iter()
                .filter_map(|r| match measure(&r.path, &weights, args.gamma) {
                    Ok(d) => Some(d),
                    Err(e) => {
                        tracing::warn!("clear-sky image skipped: {e}");
                        None
                    }
                })
                .collect();
            warn_about_sky(measured.iter());
            let contrasts: Vec<f64> = measured.iter().map(Descriptor::scene_contrast).collect();
            calibrate_fog_free(depth_model, &contrasts, clear_visibility)
        }
    }
    .map_err(|e| Failure::usage(format!("cannot calibrate on '{}': {e}", args.index.display())))?;

    let absolute = |p: &Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf());
    let file = ModelFile {
        command: crate::invocation(),
        mode: match args.mode {
            Mode::Labelled => CalibrationMode::Labelled,
            Mode::FogFree => CalibrationMode::FogFree,
        },
        measurable_limit_m: calibration.model.measurable_limit_m(),
        calibration,
        fit_max_visibility_m: args.fit_max_visibility,
        clear_visibility_m: needs_clear.then_some(clear_visibility),
        image_size: [depth.width, depth.height],
        weighted_pixels: weights.weights().filter(|&w| w > 0.0).count(),
        inputs: ModelInputs {
            depth: absolute(&args.depth),
            lambertian: absolute(&args.lambertian),
            lambertian_threshold: args.lambertian_threshold,
            gamma: args.gamma,
            saturation,
            sky_region: args.sky_region,
            images: absolute(&args.images),
            index: absolute(&args.index),
        },
    };
    file.write(&args.out).map_err(Failure::failed)?;
    let c = &file.calibration;
    println!(
        "{} model, {} calibration on {} images ({} left out): Δρ̄ = {:.4} (±{:.1} %), relative σ {:.3}, measurable up to {:.0} m",
        c.model.depth.name(),
        match file.mode {
            CalibrationMode::Labelled => "labelled",
            CalibrationMode::FogFree => "fog-free",
        },
        c.images_used,
        c.images_left_out,
        c.model.contrast_scale,
        100.0 * c.log_contrast_scale_std,
        c.model.relative_sigma,
        file.measurable_limit_m
    );
    if let DepthModel::Exponential { eta_per_m, .. } = c.model.depth {
        match c.eta_std_error_per_m {
            Some(e) => println!("η = {eta_per_m:.4e} ± {e:.1e} /m (fitted)"),
            None => println!("η = {eta_per_m:.4e} /m (from the depth map)"),
        }
    }
    println!("wrote {}", args.out.display());
    Ok(())
}
