//! `sitecast visibility calibrate`: fit a visibility model m(V) to an image series, with ground
//! truth (labelled) or from clear-sky images and the 3D model alone (fog-free), into model.json.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use clap::{Args, ValueEnum};
use rayon::prelude::*;
use sitecast_camera::CameraFile;
use sitecast_visibility::calibration::{
    calibrate_fog_free, calibrate_labelled_distribution, calibrate_labelled_with, Calibration,
    Labelled,
};
use sitecast_visibility::contrast::scale::{scale_maps, scale_normals, scales_for, SCALES};
use sitecast_visibility::contrast::{Descriptor, Saturation, SeriesCheck, Weights};
use sitecast_visibility::fog_light::ClearLight;
use sitecast_visibility::lambertian::sample_pixels;
use sitecast_visibility::measure::{
    detect_series_saturation, measure, measure_with_gradient, read_lambertian, DepthInputs,
};
use sitecast_visibility::model::{DepthModel, KOSCHMIEDER, V_MIN_M};
use sitecast_visibility::model_file::{CalibrationMode, ModelFile, ModelInputs};
use sitecast_visibility::pearson_r;
use sitecast_visibility::raster::{grid_to_true_north, read_normals};
use sitecast_visibility::series::{RowNote, SeriesIndex, SeriesRow};
use sitecast_visibility::sky::PerezParameters;
use sitecast_visibility::sun::{sun_position, Site, SunOptions};

use crate::failure::Failure;
use crate::progress::{summary, Ui};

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
    /// The depth distribution ψ. fitted (labelled mode's default): the scene's contrast by
    /// depth fitted to the labelled images themselves (non-negative masses on log-spaced
    /// depths), whatever the depth and Lambertian maps say. pixelwise (fog-free mode's
    /// default): each weighted pixel's own depth and contrast, as the gradient-energy
    /// descriptor weighs pixels by their squared contrast, which no depth histogram of all
    /// pixels describes. Or the paper's exponential fit of the depth map, uniform, histogram.
    #[arg(long, value_enum)]
    model: Option<Kind>,
    /// The descriptor's scale: images averaged over blocks of N × N pixels first (1, 2 or
    /// 4), or auto: each is calibrated and the one whose model spans the widest range of V
    /// (from the noise floor's bound to the measurable limit) is kept. Recorded in model.json.
    #[arg(long, value_parser = parse_scale, default_value = "auto")]
    scale: ScaleChoice,
    /// Fit η of the exponential model too (labelled mode), instead of the depth map's fit.
    #[arg(long)]
    fit_eta: bool,
    /// With --fit-eta, fit the exponential model's truncation D too.
    #[arg(long, requires = "fit_eta")]
    fit_truncation: bool,
    /// Labelled mode: fit only images with V up to this, metres (the paper: 1000).
    #[arg(long, value_parser = crate::values::positive::<f64>(crate::values::METRES))]
    fit_max_visibility: Option<f64>,
    /// Clear-sky images of the same camera (an index of the --images folder) for the
    /// pixel-wise labelled model's prior on surfaces the fitted images cannot see; default:
    /// the clear-sky images of --index.
    #[arg(long)]
    clear_index: Option<PathBuf>,
    /// Fog-free mode, pixel-wise model: the light the clear-sky contrasts are taken in.
    /// measured (the default): as the images show them. model: each clear image's per-pixel
    /// energies are first turned into those of fog light — the sun's direct light and the
    /// clear sky's, from the surfaces' normals, the sun's position and the Perez sky, against
    /// fog's uniform light (docs/contrast-descriptor.md § 5c); for sunny clear-sky images
    /// (overcast ones are already lit diffusely); needs the camera's pose and the depth
    /// folder's normals.tif.
    #[arg(long, value_enum, default_value_t = ClearLightChoice::Measured)]
    clear_light: ClearLightChoice,
    /// Visibility on clear-sky images when the index does not give it, metres.
    #[arg(long, default_value_t = 30_000.0, value_parser = crate::values::positive::<f64>(crate::values::METRES))]
    clear_visibility: f64,
    /// Lambertian confidence below which a pixel is not counted.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true,
          value_parser = crate::values::within(-1.0f32..=1.0, "a confidence in [-1, 1]"))]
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
    #[arg(long, default_value_t = 1.0, value_parser = crate::values::positive::<f32>("a positive exponent"))]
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

#[derive(Clone, Copy, PartialEq, ValueEnum)]
enum Kind {
    Fitted,
    Exponential,
    Uniform,
    Histogram,
    Pixelwise,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Fitted => "fitted",
            Kind::Exponential => "exponential",
            Kind::Uniform => "uniform",
            Kind::Histogram => "histogram",
            Kind::Pixelwise => "pixelwise",
        }
    }
}

#[derive(Clone, Copy, PartialEq, ValueEnum)]
enum ClearLightChoice {
    Model,
    Measured,
}

/// `--scale`: one block size, or the best of [`SCALES`].
#[derive(Clone, Copy)]
enum ScaleChoice {
    Auto,
    Fixed(usize),
}

fn parse_scale(s: &str) -> Result<ScaleChoice, String> {
    match s.trim() {
        "auto" => Ok(ScaleChoice::Auto),
        n => match n.parse::<usize>() {
            Ok(v) if SCALES.contains(&v) => Ok(ScaleChoice::Fixed(v)),
            _ => Err(format!("'{s}': expected auto or one of {SCALES:?}")),
        },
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

/// What the descriptor's weights are made of: the depth folder and the Lambertian map.
pub struct WeightInputs {
    /// The depth folder's contents.
    pub depth: DepthInputs,
    /// The Lambertian confidence per pixel.
    lambertian: Vec<f32>,
    lambertian_path: PathBuf,
}

impl WeightInputs {
    /// Reads the depth folder and the Lambertian map (checked against its size).
    pub fn read(depth_dir: &Path, lambertian: &Path) -> Result<WeightInputs, Failure> {
        let depth = DepthInputs::read(depth_dir).map_err(Failure::bad_input)?;
        let r =
            read_lambertian(lambertian, depth.width, depth.height).map_err(Failure::bad_input)?;
        Ok(WeightInputs {
            depth,
            lambertian: r,
            lambertian_path: lambertian.to_path_buf(),
        })
    }

    /// The range per pixel of the descriptor's grid at `scale`, metres.
    fn range_at(&self, scale: usize) -> Vec<f32> {
        let d = &self.depth;
        if scale == 1 {
            return d.range.clone();
        }
        scale_maps(d.width, d.height, scale, &self.lambertian, &d.range, &d.sky).range
    }

    /// The camera's weights at the descriptor's `scale`: Lambertian threshold, where A∞ is
    /// measured, and the saturation level (an encoded grey level, fraction of full scale,
    /// whatever the gamma; detected per image, at full scale only, without one).
    pub fn weights(
        &self,
        threshold: f32,
        sky_region: Option<[usize; 4]>,
        saturation: Option<f32>,
        scale: usize,
    ) -> Result<Weights, Failure> {
        let depth = &self.depth;
        let weights = Weights::at_scale(
            depth.width,
            depth.height,
            &self.lambertian,
            &depth.range,
            &depth.sky,
            threshold,
            scale,
        )
        .map_err(|e| {
            Failure::usage(format!(
                "cannot weight the contrast with '{}' and '{}'{}: {e}",
                self.lambertian_path.display(),
                depth.dir.display(),
                if scale > 1 {
                    format!(" at scale {scale}")
                } else {
                    String::new()
                }
            ))
        })?;
        let weights = match sky_region {
            Some(region) => weights.with_sky_region(region).map_err(|_| {
                Failure::usage(format!(
                    "--sky-region {region:?}: must be a non-empty rectangle inside the {} × {} \
                     image{}",
                    depth.width,
                    depth.height,
                    if scale > 1 {
                        format!(", at least {scale} × {scale} pixels (the descriptor's scale)")
                    } else {
                        String::new()
                    }
                ))
            })?,
            None => weights,
        };
        Ok(with_saturation(weights, saturation))
    }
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
    range: &[f32],
    weights: &Weights,
    gamma: f32,
    light: Option<&FogLight>,
    ui: &Ui,
) -> (Vec<f64>, Vec<f64>) {
    let n = weights.weights().len();
    let folded = fold_pixel_energies(sources, range, weights, gamma, light, ui);
    let (ea, aa) = (folded.ea, folded.aa);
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
        let clear_fold = fold_pixel_energies(&sample, range, weights, gamma, None, ui);
        let (ec, ac) = (clear_fold.ea, clear_fold.aa);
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
    let masses = (0..n)
        .map(|i| {
            let c = (ea[i] + PIXEL_PRIOR_IMAGES * prior[i]) / (aa[i] + PIXEL_PRIOR_IMAGES);
            w(i) * c.max(0.0)
        })
        .collect();
    (masses, folded.contrasts)
}

/// What [`fold_pixel_energies`] sums.
struct Folded {
    /// Per pixel, Σₖ eᵢₖ aᵢₖ.
    ea: Vec<f64>,
    /// Per pixel, Σₖ aᵢₖ².
    aa: Vec<f64>,
    /// Per image folded, its scene contrast m_s from the same energies (in fog light when a
    /// [`FogLight`] was given).
    contrasts: Vec<f64>,
}

/// Per pixel, Σₖ eᵢₖ aᵢₖ and Σₖ aᵢₖ² over `sources` (images with their visibility), for the
/// least squares of [`pixel_masses`], each image's energies turned into fog light's first when
/// `light` is given (images taken with the sun down are then left out). Images are decoded a
/// few at a time and summed, so memory does not grow with their number.
fn fold_pixel_energies(
    sources: &[(&SeriesRow, f64)],
    range: &[f32],
    weights: &Weights,
    gamma: f32,
    light: Option<&FogLight>,
    ui: &Ui,
) -> Folded {
    let n = weights.weights().len();
    let mut folded = Folded {
        ea: vec![0.0; n],
        aa: vec![0.0; n],
        contrasts: Vec::new(),
    };
    let total_weight = weights.total();
    let bar = ui.bar(sources.len() as u64, "per-pixel contrasts");
    let mut dark = 0usize;
    // Per image: its surfaces' mean direct-sun factor, and its measured scene contrast.
    let mut sunlit: Vec<(f64, f64)> = Vec::new();
    for chunk in sources.chunks(4 * rayon::current_num_threads()) {
        let measured: Vec<_> = chunk
            .par_iter()
            .map(|(r, v)| {
                let factors = light.map(|l| l.energy_factors(r, weights));
                let m = measure_with_gradient(&r.path, weights, gamma)
                    .map(|(d, g)| (d, g, *v, factors));
                bar.inc(1);
                m
            })
            .collect();
        for m in measured {
            let (d, g, v, factors) = match m {
                Ok(x) => x,
                Err(e) => {
                    tracing::warn!("image skipped: {e}");
                    continue;
                }
            };
            let factors = match factors {
                Some(None) => {
                    dark += 1;
                    continue;
                }
                Some(Some((f, direct))) => {
                    sunlit.push((direct, d.scene_contrast()));
                    Some(f)
                }
                None => None,
            };
            let floor2 = d.noise_floor * d.noise_floor;
            let mut scene = 0.0;
            for i in 0..n {
                let wi = weights.weight(i);
                if wi > 0.0 {
                    let a = (-2.0 * KOSCHMIEDER * f64::from(range[i]) / v).exp();
                    let f = factors.as_ref().map_or(1.0, |f| f64::from(f[i]));
                    let e = (f64::from(g[i]) - floor2) * f;
                    folded.ea[i] += e * a;
                    folded.aa[i] += a * a;
                    scene += f64::from(wi) * e;
                }
            }
            folded
                .contrasts
                .push((scene / total_weight).max(0.0).sqrt());
        }
    }
    bar.finish_and_clear();
    if dark > 0 {
        tracing::warn!(
            "{dark} clear-sky images taken with the sun down left out of the fog-light model"
        );
    }
    if light.is_some() {
        warn_unless_sunny(&sunlit);
    }
    folded
}

/// Below this correlation between the surfaces' mean direct-sun factor and the contrast
/// measured, the clear images show no direct sunlight (site-b's sunny days: 0.42; the
/// highway's overcast ones: −0.01).
const SUNNY_MIN_CORRELATION: f64 = 0.2;

/// Warns when the clear images' contrast does not follow the direct sunlight the fog-light
/// model predicts for them: overcast images are lit diffusely already, and the model would
/// take out sunlight they never had.
fn warn_unless_sunny(sunlit: &[(f64, f64)]) {
    static ONCE: std::sync::Once = std::sync::Once::new();
    let (predicted, measured): (Vec<f64>, Vec<f64>) = sunlit.iter().copied().unzip();
    if let Some(r) = pearson_r(&predicted, &measured) {
        if r < SUNNY_MIN_CORRELATION {
            // Once, whatever the scales tried.
            ONCE.call_once(|| {
                tracing::warn!(
                    "the clear-sky images' contrast does not follow the direct sunlight on \
                     their surfaces (r = {r:.2} < {SUNNY_MIN_CORRELATION}): they look overcast, \
                     and --clear-light model assumes sunny ones; --clear-light measured may \
                     suit them better"
                )
            });
        }
    }
}

/// What turns a clear frame's per-pixel energies into those of fog light
/// ([`sitecast_visibility::fog_light`]): each clear image's sky and sun, computed once
/// whatever the scales tried, and the surfaces' normals at the descriptor's grid.
pub struct FogLight {
    /// Per clear image (its index line): its clear sky, `None` with the sun down.
    clear: Arc<HashMap<usize, Option<ClearLight>>>,
    normals: Vec<[f32; 3]>,
}

impl FogLight {
    /// The same light with the normals averaged to the descriptor's `scale` (a camera of
    /// `depth`'s size).
    fn at_scale(&self, depth: &DepthInputs, scale: usize) -> FogLight {
        FogLight {
            clear: Arc::clone(&self.clear),
            normals: if scale == 1 {
                self.normals.clone()
            } else {
                scale_normals(depth.width, depth.height, scale, &self.normals)
            },
        }
    }

    /// Per pixel of `weights`' grid, the square of fog light's over the clear sky's at the
    /// image's time (1 where a weighted pixel has no normal), and the weighted mean of the
    /// surfaces' direct-sun factor max(0, n·s) (how much sunlight the image's contrast should
    /// show if it was sunny); `None` with the sun down.
    fn energy_factors(&self, row: &SeriesRow, weights: &Weights) -> Option<(Vec<f32>, f64)> {
        let clear = self.clear.get(&row.line)?.as_ref()?;
        let (mut direct, mut total) = (0.0, 0.0);
        let factors = self
            .normals
            .iter()
            .enumerate()
            .map(|(i, n)| {
                let w = weights.weight(i);
                if w > 0.0 && n.iter().all(|v| v.is_finite()) {
                    let n = n.map(f64::from);
                    direct += f64::from(w) * clear.direct_factor(n);
                    total += f64::from(w);
                    clear.fog_over_clear(n).powi(2) as f32
                } else {
                    1.0
                }
            })
            .collect();
        Some((factors, if total > 0.0 { direct / total } else { 0.0 }))
    }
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

/// Reads an index for the images in `images`, logging the rows it skips and those it uses with
/// a problem.
pub fn read_series(index: &Path, images: &Path) -> Result<SeriesIndex, Failure> {
    let series = SeriesIndex::read(index, images).map_err(Failure::bad_input)?;
    warn_rows(index, &series.skipped, "skipped");
    warn_rows(index, &series.notes, "image used");
    Ok(series)
}

/// Logs the first few of `rows` of `index`, each a warning ending with what was done with the
/// row (`consequence`), and how many more there are.
pub fn warn_rows(index: &Path, rows: &[RowNote], consequence: &str) {
    const LISTED: usize = 10;
    for row in rows.iter().take(LISTED) {
        tracing::warn!("{}: {row}; {consequence}", index.display());
    }
    if rows.len() > LISTED {
        tracing::warn!(
            "{}: {} more rows like these ({consequence})",
            index.display(),
            rows.len() - LISTED
        );
    }
}

pub fn run(args: CalibrateArgs, ui: &Ui) -> Result<(), Failure> {
    let mut inputs = vec![
        ("--index", args.index.as_path()),
        ("--camera", args.camera.as_path()),
        ("--lambertian", args.lambertian.as_path()),
    ];
    inputs.extend(args.clear_index.as_deref().map(|p| ("--clear-index", p)));
    crate::clobber::refuse_output_over_input("--out", &args.out, &inputs)?;
    let kind = args.model.unwrap_or(match args.mode {
        Mode::Labelled => Kind::Fitted,
        Mode::FogFree => Kind::Pixelwise,
    });
    if kind == Kind::Fitted && matches!(args.mode, Mode::FogFree) {
        return Err(fitted_needs_labels());
    }
    let camera = CameraFile::read(&args.camera).map_err(Failure::bad_input)?;
    let inputs = WeightInputs::read(&args.depth, &args.lambertian)?;
    let depth = &inputs.depth;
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
            summary!(
                "saturation: the images clip at grey level {:.0} of 255 (a histogram spike in most \
                 of them); those pixels are kept out (set --saturation to override)",
                255.0 * level
            );
        }
        level
    });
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
    let labelled: Vec<&SeriesRow> = series
        .rows
        .iter()
        .filter(|r| r.visibility_m.is_some())
        .collect();
    if matches!(args.mode, Mode::Labelled) && labelled.is_empty() {
        return Err(Failure::usage(format!(
            "index '{}' has no visibility_m column or value: labelled calibration needs ground truth \
             (or use --mode fog-free)",
            args.index.display()
        )));
    }
    let light = match (args.mode, args.clear_light, kind) {
        (Mode::FogFree, ClearLightChoice::Model, Kind::Pixelwise) => {
            Some(fog_light_inputs(&args, &camera, depth, &clear)?)
        }
        _ => None,
    };
    let job = Job {
        light,
        args: &args,
        kind,
        inputs: &inputs,
        saturation,
        labelled: &labelled,
        clear: &clear,
        clear_rows: &clear_rows,
        clear_visibility,
    };

    let scales = match args.scale {
        ScaleChoice::Fixed(s) => vec![s],
        ScaleChoice::Auto => scales_for(depth.width),
    };
    let mut best: Option<(f64, usize, Calibration, usize)> = None;
    for &scale in &scales {
        let (calibration, weighted, floor) = match job.at_scale(scale, ui) {
            Ok(x) => x,
            Err(e) if scales.len() > 1 => {
                tracing::warn!("scale {scale} left out: {e}");
                continue;
            }
            Err(e) => return Err(e),
        };
        let model = &calibration.model;
        let (low, high) = (
            model.estimate(0.0, floor).bound_m.unwrap_or(V_MIN_M),
            model.measurable_limit_m(),
        );
        let span = high / low;
        if scales.len() > 1 {
            summary!(
                "scale {scale}: {} model on {} images, relative σ {:.3}, measurable from {low:.0} m \
                 (noise floor) to {high:.0} m",
                model.depth.name(),
                calibration.images_used,
                model.relative_sigma
            );
        }
        if best.as_ref().is_none_or(|b| span > b.0) {
            best = Some((span, scale, calibration, weighted));
        }
    }
    let Some((_, scale, calibration, weighted_pixels)) = best else {
        return Err(Failure::usage(format!(
            "cannot calibrate on '{}' at any scale of {scales:?} (see the warnings above)",
            args.index.display()
        )));
    };
    if scales.len() > 1 {
        summary!("scale {scale} kept: its model spans the widest range of visibility");
    }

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
        weighted_pixels,
        inputs: ModelInputs {
            depth: absolute(&args.depth),
            lambertian: absolute(&args.lambertian),
            lambertian_threshold: args.lambertian_threshold,
            gamma: args.gamma,
            saturation,
            sky_region: args.sky_region,
            scale,
            images: absolute(&args.images),
            index: absolute(&args.index),
        },
    };
    file.write(&args.out).map_err(Failure::failed)?;
    let c = &file.calibration;
    summary!(
        "{} model, {} calibration on {} images ({} left out), scale {scale}: Δρ̄ = {:.4} (±{:.1} %), relative σ {:.3}, measurable up to {:.0} m",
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
            Some(e) => summary!("η = {eta_per_m:.4e} ± {e:.1e} /m (fitted)"),
            None => summary!("η = {eta_per_m:.4e} /m (from the depth map)"),
        }
    }
    summary!("wrote {}", args.out.display());
    Ok(())
}

/// The fog-light model of the clear images `clear`: their clear sky from the site (the
/// camera's pose), the image's time and the camera's sky directions, and the world normals
/// (true north).
fn fog_light_inputs(
    args: &CalibrateArgs,
    camera: &CameraFile,
    depth: &DepthInputs,
    clear: &[&SeriesRow],
) -> Result<FogLight, Failure> {
    let why = "--clear-light model";
    let Some(pose) = &camera.pose else {
        return Err(Failure::usage(format!(
            "{why} needs the camera's pose: '{}' has none",
            args.camera.display()
        )));
    };
    let (lat, lon, height, convergence) =
        super::pose_site(&pose.crs, pose.pose.centre(), &args.camera)?;
    let site = Site::new(lat, lon, height.clamp(-1000.0, 10000.0))
        .map_err(|e| Failure::usage(format!("camera '{}': {e}", args.camera.display())))?;
    let sample = sample_pixels(&depth.sky, FOG_LIGHT_SKY_SAMPLES);
    let (_, sky) = super::sky_directions(camera, &pose.pose, &sample, convergence);
    let path = depth.dir.join("normals.tif");
    let mut normals = read_normals(&path, depth.width as u32, depth.height as u32)
        .map_err(|e| Failure::usage(format!("{why} needs the surfaces' normals: {e}")))?;
    grid_to_true_north(&mut normals, convergence);
    let lights = clear
        .par_iter()
        .map(|r| {
            let sun = sun_position(&site, &r.time, &SunOptions::default()).ok();
            let light = sun.and_then(|sun| {
                ClearLight::new(&PerezParameters::CLEAR_SKY, &sun.direction(), &sky)
            });
            (r.line, light)
        })
        .collect();
    Ok(FogLight {
        clear: Arc::new(lights),
        normals,
    })
}

/// Sky pixels whose Perez luminance gives the clear sky at the horizon (A∞'s).
const FOG_LIGHT_SKY_SAMPLES: usize = 256;

/// One calibration's inputs, shared by the scales it is tried at.
struct Job<'a> {
    args: &'a CalibrateArgs,
    kind: Kind,
    inputs: &'a WeightInputs,
    saturation: Option<f32>,
    labelled: &'a [&'a SeriesRow],
    clear: &'a [&'a SeriesRow],
    clear_rows: &'a [&'a SeriesRow],
    clear_visibility: f64,
    /// The fog-light model at full resolution, when asked for.
    light: Option<FogLight>,
}

impl Job<'_> {
    /// The calibration at one descriptor scale, the weighted pixels there, and the median
    /// noise floor of the images it measured.
    fn at_scale(&self, scale: usize, ui: &Ui) -> Result<(Calibration, usize, f64), Failure> {
        let args = self.args;
        let weights = self.inputs.weights(
            args.lambertian_threshold,
            args.sky_region,
            self.saturation,
            scale,
        )?;
        // ψ; for the pixel-wise model, each pixel's own contrast at V = ∞: from the clear-sky
        // images (fog-free), or fitted on the labelled images (labelled).
        let mut fog_light_contrasts = None;
        let depth_model = match self.kind {
            Kind::Fitted => None,
            Kind::Pixelwise => {
                let cv = self.clear_visibility;
                let sources: Vec<(&SeriesRow, f64)> = match args.mode {
                    Mode::FogFree => with_visibility(self.clear, cv),
                    Mode::Labelled => with_visibility(self.labelled, cv)
                        .into_iter()
                        .filter(|(_, v)| args.fit_max_visibility.is_none_or(|m| *v <= m))
                        .collect(),
                };
                // Labelled: the clear-sky images of the index (or of --clear-index) give the
                // prior of the pixels the fitted images cannot see.
                let prior_rows: Vec<(&SeriesRow, f64)> = match args.mode {
                    Mode::FogFree => Vec::new(),
                    Mode::Labelled => with_visibility(self.clear_rows, cv),
                };
                let range = self.inputs.range_at(scale);
                // Built for fog-free mode only.
                let light = self
                    .light
                    .as_ref()
                    .map(|l| l.at_scale(&self.inputs.depth, scale));
                let (mass, contrasts) = pixel_masses(
                    &sources,
                    &prior_rows,
                    &range,
                    &weights,
                    args.gamma,
                    light.as_ref(),
                    ui,
                );
                if light.is_some() {
                    fog_light_contrasts = Some(contrasts);
                }
                Some(DepthModel::pixelwise(&range, &mass).ok_or_else(|| {
                    Failure::usage(format!(
                        "no pixel weighted by '{}' (Lambertian confidence above {}, on a \
                         surface of '{}') has any contrast in the {} images of '{}': the \
                         pixel-wise model is empty; check that the images show the scene (not \
                         sky, black or saturated) and the Lambertian map, or lower \
                         --lambertian-threshold",
                        args.lambertian.display(),
                        args.lambertian_threshold,
                        args.depth.display(),
                        sources.len(),
                        args.index.display()
                    ))
                })?)
            }
            kind => Some(
                self.inputs
                    .depth
                    .depth_model(kind.name())
                    .map_err(Failure::bad_input)?,
            ),
        };
        let rows = match args.mode {
            Mode::Labelled => self.labelled,
            Mode::FogFree => self.clear,
        };
        let bar = ui.bar(rows.len() as u64, "measuring");
        let measured: Vec<(Labelled, Descriptor)> = rows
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
        let calibration = match (args.mode, depth_model) {
            (Mode::Labelled, None) => {
                // The scene ends at its farthest weighted pixel.
                let range = self.inputs.range_at(scale);
                let farthest = (0..range.len())
                    .filter(|&i| weights.weight(i) > 0.0 && range[i].is_finite())
                    .map(|i| f64::from(range[i]))
                    .fold(None, |a: Option<f64>, d| Some(a.map_or(d, |a| a.max(d))));
                calibrate_labelled_distribution(&samples, args.fit_max_visibility, farthest)
            }
            (Mode::Labelled, Some(depth_model)) => calibrate_labelled_with(
                depth_model,
                &samples,
                args.fit_eta,
                args.fit_truncation,
                args.fit_max_visibility,
            ),
            (Mode::FogFree, None) => return Err(fitted_needs_labels()),
            (Mode::FogFree, Some(depth_model)) => {
                let contrasts: Vec<f64> = fog_light_contrasts
                    .unwrap_or_else(|| samples.iter().map(|s| s.scene_contrast).collect());
                calibrate_fog_free(depth_model, &contrasts, self.clear_visibility)
            }
        }
        .map_err(|e| {
            Failure::usage(format!(
                "cannot calibrate on '{}': {e}",
                args.index.display()
            ))
        })?;
        let mut floors: Vec<f64> = measured.iter().map(|(_, d)| d.noise_floor).collect();
        floors.sort_by(f64::total_cmp);
        let floor = floors.get(floors.len() / 2).copied().unwrap_or(0.0);
        let weighted = weights.weights().filter(|&w| w > 0.0).count();
        Ok((calibration, weighted, floor))
    }
}

/// Rows with their visibility, `default` where the index gives none.
fn with_visibility<'r>(rows: &[&'r SeriesRow], default: f64) -> Vec<(&'r SeriesRow, f64)> {
    rows.iter()
        .map(|r| (*r, r.visibility_m.unwrap_or(default)))
        .collect()
}

fn fitted_needs_labels() -> Failure {
    Failure::usage(
        "--model fitted is fitted to labelled images: use it with --mode labelled, or choose \
         pixelwise (the default), exponential, uniform or histogram for fog-free",
    )
}
