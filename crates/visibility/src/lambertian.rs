//! The Lambertian confidence map (paper § 4.3, Fig. 3): per pixel, Pearson's r (eq. 27)
//! between the pixel's grey levels over the clear-sky images of a series and an expected
//! profile, computed in one streaming pass over the images (two when the normalisation
//! chosen from the data is not the one the first pass used).
//!
//! # Streaming
//! Images are decoded a batch at a time (in parallel with rayon, overlapping the folding of
//! the previous batch) and folded into per-pixel running sums in `f64` — Σd, Σd², Σd·e
//! (and Σe, Σe² or Σd·cos φt, Σd·sin φt where the profile needs them) with `d = x − K`
//! shifted by the pixel's first value K and `e = y − y₀` by the profile's first value, so
//! 8-bit grey levels around 200 lose no precision to cancellation. The sums are laid out in
//! tiles of a few pixels, and a batch is folded in tile by tile with the tile's sums held in
//! registers while the batch's images go by (AVX2 with fused multiply-adds when the CPU has
//! them), so they are read and written once per batch rather than once per image. Images
//! are held as their integer levels (bytes for 8-bit images and JPEG luma,
//! [`LuminanceLevels`]) and decoded into the memory of those already folded in. Memory is
//! a few tens of bytes per pixel plus about two batches of images, whatever the number of
//! images ([`ScalarPearson`], [`NormalsPearson`], [`SinusoidFit`]).
//!
//! # Profiles ([`Profile`])
//! - `luminance`: the index's `luminance_cd_m2` column — the luminance-meter method the
//!   paper takes from Babari et al. (Fig. 3b);
//! - `sky-model`: the Perez + Krochmann clear-sky luminance of one sky element (eqs. 11–13;
//!   default [`crate::PAPER_SKY_ELEMENT`], north, 40° up — the meter's element, Fig. 5);
//! - `sinusoid`: eq. 26, `cos φt` with φt the sun's hour angle (Fig. 3c);
//! - `any-orientation` (beyond the paper): eq. 25 with a free amplitude and phase per pixel,
//!   `x ≈ a + b cos φt + c sin φt` fitted by linear least squares (normal equations on the
//!   basis [1, cos φt, sin φt], accumulated per pixel), r being the multiple correlation
//!   coefficient `R = √(1 − SSE/SST)` of the fit, and the phase `φi = atan2(c, b)` — the
//!   hour angle at which the surface is brightest — turned into the azimuth of the vertical
//!   surface whose fitted phase is that one ([`vertical_phase_table`], which accounts for
//!   the clipping of `max(0, n·l)` and the daytime window). `R` is never negative and,
//!   having two free parameters, is biased upwards on noise: E[R²] ≈ 2/(n − 1) for a pixel
//!   of pure noise over n images;
//! - `normals` (beyond the paper): each pixel's own profile from its rendered surface normal
//!   (the depth step's `normals.tif`) through the sun position and the illumination model of
//!   eqs. 19–20 ([`crate::lambertian_gray_level`]). Pixels without a normal get no value; a
//!   surface that never sees the sun over the series has a constant expected profile (eq. 19
//!   has a constant ambient term) and gets no value either.
//!
//! Eqs. 19–20 describe a camera whose gain follows the light (`k ∝ 1/E_d`). When the images
//! are normalised to luminance instead (`sky` with a luminance reference, below), the
//! `normals` and `any-orientation` expected profiles are multiplied by each image's
//! daylight level — the clear-sky diffuse horizontal illuminance of the sky model, which
//! stands for `E_d` through the paper's `E_a = c E_d`.
//!
//! # Normalisation ([`Normalisation`])
//! Cameras change exposure and gain from image to image, so each image is divided by a gain
//! estimate k̂t before correlating:
//! - `none`: k̂t = 1, raw grey levels;
//! - `median`: k̂t = the median of the image (sampled on ≤ 65 536 pixels) — the image as a
//!   camera perfectly adapted to the scene's light would record it, the assumption behind
//!   eqs. 19–20 (and so behind the sinusoids and the `normals` profile);
//! - `sky`: k̂t from the sky-mask pixels (saturated and black ones left out):
//!   the median of `G/L` with L each pixel's Perez + Krochmann luminance along its viewing
//!   direction ([`SkyLuminance::Model`]), or the sky median over the index's measured
//!   luminance ([`SkyLuminance::IndexColumn`]), or the sky median alone
//!   ([`SkyLuminance::Uniform`]). With a luminance reference, x/k̂t is the pixel's luminance
//!   up to one constant for the whole series — what the luminance profiles need.
//!
//! ## Choosing it from the data ([`NormalisationComparison`])
//! Which gain estimate is right depends on the camera: one that exposes on the sky keeps most
//! of the day's change of light on the ground in its grey levels (the sunlit ground changes
//! more than the sky), and `median` divides that change out (on the validation series of site
//! B, `sinusoid` with `median` leaves 4 pixels of 150 000 at r ≥ 0.9, none 70 000); one whose
//! gain follows the scene's light needs `sky`. So the candidates
//! ([`LambertianOptions::compare_normalisations`]) are computed, in the same pass as the map,
//! on every few image rows (every `row_step`-th: an eighth of the pixels of an image 256 rows
//! high or more, every row of a smaller one), on the same images, and with
//! [`LambertianOptions::choose_normalisation`] the map takes the best by this criterion: **the
//! most surface pixels (not in the sky mask) of those rows with r ≥ the threshold**; on a tie,
//! the highest mean r over them; on a tie again, the first listed (the one the first pass
//! used). The count is what the map is for — the pixels called Lambertian — and depends on the
//! surfaces alone, whereas a mean r over every pixel is dominated by the pixels that are not
//! Lambertian, whose r is noise: on the issue-14 test's sky-exposed series the mean r ranks the
//! median first (0.146 against 0.140 for none) although it leaves no pixel at 0.9 and none
//! leaves 406. Only candidates whose gain could be estimated on at least 3 images count.
//!
//! With `any-orientation` the candidates are scored with the `sinusoid` profile instead: R has
//! a free phase and sign, so a gain that a wrong normalisation leaves in the images, the same
//! in every pixel, fits every pixel of constant luminance (a camera exposed on the sky, dimmer
//! at noon, makes them brightest at the ends of the day), and those would count; a fixed-phase
//! profile that peaks at noon anti-correlates with such a gain. On that test series, scored by
//! R, none would beat the sky with precision 0.79 against 1.0.
//!
//! The whole map is computed with [`LambertianOptions::normalisation`] in the first pass; when
//! another candidate wins it is computed again with that one (a second decoding pass, the same
//! map as with that normalisation given). Computing every candidate's whole map in the one pass
//! instead would multiply the sums' memory by the number of candidates and cost, on site B (640×360
//! JPEG), 0.2–0.4 s of CPU more on every run (+30–40 %), against 0.3 s (+60 %) for a
//! second pass only when the first normalisation loses — which the command makes the exception
//! by starting with the likeliest winner (`sky` with a sky mask): on site B and the bundled
//! series, one pass for every profile but `normals` without a mask. The candidates on the rows
//! cost 5–20 % (timings on a busy 2-core machine).
//!
//! The report gives every candidate's figures and, when none is a candidate, how much the
//! normalisation changed the map on those rows ([`NormalisationEffect`]). A map with fewer than
//! [`MIN_FRACTION_ABOVE_THRESHOLD`] (3 %) of its surface pixels at the threshold gets a warning
//! ([`LambertianReport::nearly_empty`]): a default that collapses to nothing must not do so
//! silently.
//!
//! # Clear-sky images ([`ClearSkyMethod`])
//! Only images with the sun at least [`LambertianOptions::min_sun_elevation_deg`] up are
//! used (the models do not apply at night). Among them, the clear-sky images are: those the
//! index flags `clear_sky` when it has that column; else, when it has `visibility_m`, those
//! with a visibility of at least [`LambertianOptions::clear_visibility_m`] (10 km); else,
//! with a sky mask, those whose sky-to-ground contrast `(sky median − ground median) / sky
//! median` is at least [`LambertianOptions::contrast_fraction`] (0.5) of the series' 90th
//! percentile (fog and haze brighten the ground towards the sky; this costs one more
//! decoding pass); else all of them, with a warning. No clear-sky image is an error. Where
//! the index's `luminance_cd_m2` is used, images whose reading disagrees with the clear sky
//! (a cloud on the meter's element) are then left out ([`MeterCheck`]).

use std::f64::consts::TAU;
use std::ops::{Bound, Range, RangeBounds, RangeInclusive};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use chrono::{DateTime, FixedOffset};
use rayon::prelude::*;

use crate::direction::Direction;
use crate::lambertian_profiles::{north_sinusoid, CameraAdaptation, IlluminationModel};
use crate::series::{
    read_luminance_levels, LuminanceImage16, LuminanceLevels, RowNote, SeriesIndex, SeriesRow,
};
use crate::sky::{sky_illuminance_on_surface_lx, sky_luminance_cd_m2, PerezParameters};
use crate::sun::{sun_position, Site, SunOptions, SunPosition};

/// The expected profile a pixel series is correlated with.
#[derive(Debug, Clone, PartialEq)]
pub enum Profile {
    /// The index's measured sky luminance (`luminance_cd_m2`).
    Luminance,
    /// The Perez + Krochmann clear-sky luminance of one sky element.
    SkyModel {
        /// The sky element (true azimuth, elevation).
        element: Direction,
        /// Perez's coefficients.
        perez: PerezParameters,
    },
    /// Eq. 26: `cos φt`, φt the sun's hour angle.
    Sinusoid,
    /// Eq. 25 with free amplitude and phase per pixel.
    AnyOrientation,
    /// Each pixel's profile from its surface normal.
    Normals {
        /// World unit normals per pixel, row-major, in the site's local frame (x east, y
        /// **true** north, z up); NaN where there is no surface.
        normals: Vec<[f32; 3]>,
        /// Eq. 19 or 20.
        model: IlluminationModel,
    },
}

impl Profile {
    /// The profile's name on the command line and in files.
    pub fn name(&self) -> &'static str {
        match self {
            Profile::Luminance => "luminance",
            Profile::SkyModel { .. } => "sky-model",
            Profile::Sinusoid => "sinusoid",
            Profile::AnyOrientation => "any-orientation",
            Profile::Normals { .. } => "normals",
        }
    }

    fn needs_sun(&self) -> bool {
        !matches!(self, Profile::Luminance)
    }
}

/// How each image is normalised before correlating (module documentation).
#[derive(Debug, Clone, PartialEq)]
pub enum Normalisation {
    /// Raw grey levels.
    None,
    /// Divided by the image's median.
    Median,
    /// Divided by a gain estimated on the sky.
    Sky(SkyReference),
}

impl Normalisation {
    /// `none`, `median` or `sky`.
    pub fn name(&self) -> &'static str {
        match self {
            Normalisation::None => "none",
            Normalisation::Median => "median",
            Normalisation::Sky(_) => "sky",
        }
    }

    /// What the gain is estimated from, in words (for reports).
    pub fn describe(&self) -> String {
        match self {
            Normalisation::None => "raw grey levels, no normalisation".into(),
            Normalisation::Median => format!(
                "each image divided by its median grey level (sampled on at most {MEDIAN_SAMPLES} pixels)"
            ),
            Normalisation::Sky(r) => match &r.luminance {
                SkyLuminance::Model { .. } => format!(
                    "each image divided by its gain on the sky: the median over {} sky-mask \
                     pixels of grey level / Perez + Krochmann clear-sky luminance along the \
                     pixel's viewing direction (saturated and black pixels left out)",
                    r.pixels.len()
                ),
                SkyLuminance::IndexColumn => format!(
                    "each image divided by its gain on the sky: the median grey level of {} \
                     sky-mask pixels over the index's luminance_cd_m2 (saturated and black \
                     pixels left out)",
                    r.pixels.len()
                ),
                SkyLuminance::Uniform => format!(
                    "each image divided by the median grey level of {} sky-mask pixels \
                     (saturated and black pixels left out); no sky luminance reference, so \
                     the sky's own daily change is divided out too",
                    r.pixels.len()
                ),
            },
        }
    }
}

/// The sky pixels a gain is estimated on, and what their luminance is taken to be.
#[derive(Debug, Clone, PartialEq)]
pub struct SkyReference {
    /// Pixel indices (row-major) of sky pixels, e.g. [`sample_pixels`] of the sky mask.
    pub pixels: Vec<u32>,
    /// Their luminance.
    pub luminance: SkyLuminance,
}

/// The luminance of the reference sky pixels.
#[derive(Debug, Clone, PartialEq)]
pub enum SkyLuminance {
    /// The clear-sky model along each pixel's viewing direction (one per
    /// [`SkyReference::pixels`], true azimuth).
    Model {
        /// Viewing directions of the reference pixels.
        directions: Vec<Direction>,
        /// Perez's coefficients.
        perez: PerezParameters,
    },
    /// The index's `luminance_cd_m2`, taken as the luminance of the visible sky.
    IndexColumn,
    /// Unknown: the sky median itself is the reference.
    Uniform,
}

/// Which images may be used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClearSkyRule {
    /// The index's flags, else the visibility, else the contrast, else all (module docs).
    Auto,
    /// Every image with the sun up.
    All,
}

/// How the clear-sky images were chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ClearSkyMethod {
    /// The index's `clear_sky` column.
    IndexFlag,
    /// `visibility_m` at least this many metres.
    Visibility {
        /// The minimum visibility, metres.
        min_m: f64,
    },
    /// Sky-to-ground contrast at least `fraction` × the series' 90th percentile.
    Contrast {
        /// The fraction.
        fraction: f64,
        /// The 90th percentile of the contrast over the daytime images.
        p90: f64,
        /// The contrast threshold applied.
        threshold: f64,
    },
    /// Every daytime image (nothing to choose with, or asked for).
    All {
        /// True when chosen for want of a clear-sky column, visibility or sky mask.
        by_default: bool,
    },
}

impl ClearSkyMethod {
    /// Short name: `index`, `visibility`, `contrast`, `all`.
    pub fn name(&self) -> &'static str {
        match self {
            ClearSkyMethod::IndexFlag => "index",
            ClearSkyMethod::Visibility { .. } => "visibility",
            ClearSkyMethod::Contrast { .. } => "contrast",
            ClearSkyMethod::All { .. } => "all",
        }
    }

    /// The rule, in words.
    pub fn describe(&self) -> String {
        match self {
            ClearSkyMethod::IndexFlag => "images the index flags clear_sky = true".into(),
            ClearSkyMethod::Visibility { min_m } => {
                format!("images whose visibility_m is at least {min_m} m")
            }
            ClearSkyMethod::Contrast {
                fraction,
                p90,
                threshold,
            } => format!(
                "images whose sky-to-ground contrast (sky median − ground median) / sky median \
                 is at least {fraction} × its 90th percentile over the series ({p90:.4}), \
                 i.e. ≥ {threshold:.4}"
            ),
            ClearSkyMethod::All { by_default: true } => {
                "every daytime image: the index has no clear_sky or visibility_m column and \
                 there is no sky mask to measure the contrast with"
                    .into()
            }
            ClearSkyMethod::All { by_default: false } => "every daytime image (as asked)".into(),
        }
    }
}

/// Options of [`lambertian_map`].
#[derive(Debug, Clone, PartialEq)]
pub struct LambertianOptions {
    /// The expected profile.
    pub profile: Profile,
    /// The per-image normalisation.
    pub normalisation: Normalisation,
    /// The camera's site, for the sun (required by every profile but `luminance`).
    pub site: Option<Site>,
    /// Sun-position options.
    pub sun_options: SunOptions,
    /// Images with the sun lower than this are not used, degrees (default 5).
    pub min_sun_elevation_deg: f64,
    /// The confidence threshold counted in the report (default 0.9).
    pub threshold: f64,
    /// How clear-sky images are chosen.
    pub clear_sky: ClearSkyRule,
    /// The sky mask (row-major, true = sky): sky pixels get no value in the map, and the
    /// contrast selection of clear-sky images uses it.
    pub sky_mask: Option<Vec<bool>>,
    /// Minimum visibility of a clear-sky image when the index gives visibilities, metres
    /// (default 10 000).
    pub clear_visibility_m: f64,
    /// Fraction of the 90th-percentile contrast a clear-sky image must reach (default 0.5:
    /// fog of visibility V multiplies the contrast of ground at distance d by e^(−3d/V), so
    /// 0.5 keeps images with V ≳ 4 d).
    pub contrast_fraction: f64,
    /// Other normalisations computed, in the same pass, on every few image rows and compared
    /// there with [`LambertianOptions::normalisation`] ([`NormalisationComparison`]; default
    /// [`Normalisation::None`], which also gives the [`NormalisationEffect`]; empty: no
    /// comparison).
    pub compare_normalisations: Vec<Normalisation>,
    /// Choose the normalisation from the data (module documentation): of
    /// [`LambertianOptions::normalisation`] and [`LambertianOptions::compare_normalisations`],
    /// the one under which most surface pixels of the compared rows reach the threshold; the
    /// whole map is computed with `normalisation` first and again with the chosen one if it
    /// is another (default false: `normalisation` is the map's).
    pub choose_normalisation: bool,
    /// Images decoded and folded in at a time (0: about 64 MB of images, at least twice the
    /// number of rayon threads); while one batch is folded in, the next is decoded.
    pub batch_size: usize,
    /// `c = E_a / E_d` of the walls in the `any-orientation` phase table
    /// ([`vertical_phase_table`]; default 0.2; `normals` takes its own from its model).
    pub ambient_ratio: f64,
    /// The check of the index's `luminance_cd_m2` against the clear sky, for the profile
    /// and the sky reference that use it (`None`: not checked).
    pub meter_check: Option<MeterCheck>,
}

/// The luminance meter's readings checked against the clear-sky model: a meter sees one sky
/// element, and a cloud crossing it raises the reading (by 15–35 % in the bundled series)
/// while the scene's light hardly changes, which the `luminance` profile, correlating with
/// the readings, cannot tell from the light of the day.
///
/// Over the clear-sky images with the sun known, `q = ln(L_index / L_model)` with `L_model`
/// the Perez + Krochmann luminance of `element`; an image whose `|q − median q| >
/// tolerance` is left out of the map (the median divides out the meter's calibration and
/// the model's absolute level, so only the disagreement from image to image counts).
#[derive(Debug, Clone, PartialEq)]
pub struct MeterCheck {
    /// The sky element the meter looks at.
    pub element: Direction,
    /// Perez's coefficients of the clear sky.
    pub perez: PerezParameters,
    /// Largest |q − median q| kept (default [`MeterCheck::DEFAULT_TOLERANCE`]).
    pub tolerance: f64,
}

impl MeterCheck {
    /// 0.12 (a factor e^0.12 = 1.13): on the bundled series, clear images without cloud on
    /// the element disagree with the model by at most 6 % (the meter's 2 % noise and the
    /// day's drift of the model), the two with a cloud on it by 15 % and 35 %.
    pub const DEFAULT_TOLERANCE: f64 = 0.12;
}

/// What the meter check found.
#[derive(Debug, Clone, PartialEq)]
pub struct MeterCheckReport {
    /// The check.
    pub check: MeterCheck,
    /// Clear-sky images checked.
    pub checked: usize,
    /// `exp(median q)`: the meter's readings over the model's, typically.
    pub median_ratio: f64,
    /// The images left out: line, file and `q − median q`.
    pub rejected: Vec<(usize, String, f64)>,
}

impl LambertianOptions {
    /// Defaults for `profile`: median normalisation (compared with none, not chosen), no
    /// site, sun above 5°, threshold 0.9.
    pub fn new(profile: Profile) -> Self {
        Self {
            profile,
            normalisation: Normalisation::Median,
            site: None,
            sun_options: SunOptions::default(),
            min_sun_elevation_deg: 5.0,
            threshold: 0.9,
            clear_sky: ClearSkyRule::Auto,
            sky_mask: None,
            clear_visibility_m: 10_000.0,
            contrast_fraction: 0.5,
            compare_normalisations: vec![Normalisation::None],
            choose_normalisation: false,
            batch_size: 0,
            ambient_ratio: 0.2,
            meter_check: None,
        }
    }
}

/// Why a map cannot be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LambertianError {
    /// An option is inconsistent with the others or out of range.
    #[error("{0}")]
    Options(String),
    /// The index lacks a column the options need.
    #[error("index '{index}' has no '{column}' column, which {needed_by} needs")]
    MissingColumn {
        /// The index.
        index: String,
        /// The column.
        column: &'static str,
        /// What needs it.
        needed_by: String,
    },
    /// No clear-sky image.
    #[error("no clear-sky image in the series of '{index}': {detail}")]
    NoClearSky {
        /// The index.
        index: String,
        /// What was looked at, and how many images were left at each step.
        detail: String,
    },
    /// Fewer than 3 usable images.
    #[error("only {count} usable clear-sky image(s) in the series of '{index}' ({detail}); Pearson's r needs at least 3")]
    TooFewImages {
        /// The index.
        index: String,
        /// Images used.
        count: usize,
        /// What happened to the others.
        detail: String,
    },
    /// The expected profile does not vary over the images used.
    #[error("the '{profile}' profile does not vary over the {count} images used ({reason}): r is undefined")]
    ConstantProfile {
        /// The profile's name.
        profile: &'static str,
        /// Images used.
        count: usize,
        /// Why.
        reason: String,
    },
}

/// What became of the series.
#[derive(Debug, Clone, PartialEq)]
pub struct LambertianReport {
    /// The profile's name.
    pub profile: &'static str,
    /// The normalisation's name.
    pub normalisation: &'static str,
    /// The normalisation, in words.
    pub normalisation_reference: String,
    /// How the clear-sky images were chosen.
    pub clear_sky: ClearSkyMethod,
    /// Rows of the index (usable ones, after parsing).
    pub rows: usize,
    /// Rows with the sun below the minimum elevation.
    pub low_sun: usize,
    /// Daytime rows not chosen as clear-sky.
    pub not_clear: usize,
    /// The check of the index's luminance, when made.
    pub meter_check: Option<MeterCheckReport>,
    /// The images used, in index order.
    pub images: Vec<UsedImage>,
    /// Rows skipped: the index's own bad rows, then images that could not be used.
    pub skipped: Vec<RowNote>,
    /// The threshold counted.
    pub threshold: f64,
    /// Pixels in the map.
    pub pixels: usize,
    /// Pixels with a value (not sky, with a normal, with a varying series).
    pub valid: usize,
    /// Pixels with r ≥ threshold.
    pub above_threshold: usize,
    /// Surface pixels: not in the sky mask (and, for `normals`, with a normal) — what
    /// [`LambertianReport::fraction_above_threshold`] is a fraction of.
    pub surface_pixels: usize,
    /// Fewer than [`MIN_FRACTION_ABOVE_THRESHOLD`] of the surface pixels reach the
    /// threshold (a warning says so).
    pub nearly_empty: bool,
    /// Pixels whose expected profile was constant (`normals` only).
    pub constant_profile: usize,
    /// The normalisation's effect against none, when compared.
    pub normalisation_effect: Option<NormalisationEffect>,
    /// The normalisations compared on the sampled rows and how the map's was chosen (`None`
    /// without [`LambertianOptions::compare_normalisations`]).
    pub normalisation_comparison: Option<NormalisationComparison>,
    /// Whether the `normals` and `any-orientation` expected profiles were multiplied by each
    /// image's clear-sky diffuse horizontal illuminance (images normalised to luminance).
    pub daylight_scaled: bool,
    /// Decoding and throughput.
    pub timing: Timing,
    /// Things the user should know.
    pub warnings: Vec<String>,
}

impl LambertianReport {
    /// `above_threshold / surface_pixels` (0 without surface pixels).
    pub fn fraction_above_threshold(&self) -> f64 {
        if self.surface_pixels > 0 {
            self.above_threshold as f64 / self.surface_pixels as f64
        } else {
            0.0
        }
    }
}

/// One image of the map.
#[derive(Debug, Clone, PartialEq)]
pub struct UsedImage {
    /// Its line in the index.
    pub line: usize,
    /// Its `file` field.
    pub file: String,
    /// Its time.
    pub time: DateTime<FixedOffset>,
    /// The sun (when the site is known).
    pub sun: Option<SunPosition>,
    /// The expected profile's value (profiles shared by all pixels).
    pub expected: Option<f64>,
    /// The gain k̂t it was divided by (1 without normalisation).
    pub gain: f64,
    /// Its sky-to-ground contrast, when clear-sky images were chosen by contrast.
    pub contrast: Option<f64>,
}

/// How much the normalisation changed the map, measured on every `row_step`-th image row
/// (the map without normalisation is computed there only; module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalisationEffect {
    /// Every how many image rows the maps are compared on (1: all of them).
    pub row_step: u32,
    /// Pixels of those rows with a value in both maps.
    pub pixels_compared: usize,
    /// Mean |r − r_unnormalised| over them.
    pub mean_abs_delta_r: f64,
    /// Largest |r − r_unnormalised| over them.
    pub max_abs_delta_r: f64,
    /// Pixels of those rows ≥ threshold with the normalisation.
    pub above_threshold_normalised: usize,
    /// Pixels of those rows ≥ threshold without it (sky pixels left out).
    pub above_threshold_unnormalised: usize,
}

/// One normalisation's map on the compared rows ([`NormalisationComparison`]).
#[derive(Debug, Clone, PartialEq)]
pub struct NormalisationScore {
    /// `none`, `median` or `sky` ([`Normalisation::name`]).
    pub normalisation: &'static str,
    /// What the gain is estimated from ([`Normalisation::describe`]).
    pub reference: String,
    /// Images folded in: those whose gain this normalisation could estimate.
    pub images: usize,
    /// Surface pixels of the rows with a value.
    pub valid: usize,
    /// Surface pixels of the rows with r ≥ the threshold: the criterion.
    pub above_threshold: usize,
    /// Mean r over the valid ones: the tie-break (NaN without any).
    pub mean_r: f64,
}

impl NormalisationScore {
    /// `above_threshold` over the rows' surface pixels.
    pub fn fraction_above_threshold(&self, surface_pixels: usize) -> f64 {
        if surface_pixels > 0 {
            self.above_threshold as f64 / surface_pixels as f64
        } else {
            0.0
        }
    }
}

/// The normalisations computed on the same rows (every `row_step`-th, module documentation) of
/// the same images, scored by the criterion of the module documentation, and the map's.
#[derive(Debug, Clone, PartialEq)]
pub struct NormalisationComparison {
    /// Every how many image rows the candidates are computed on (1: all of them).
    pub row_step: u32,
    /// The profile the candidates are scored with: the map's, but `sinusoid` for
    /// `any-orientation` (module documentation).
    pub criterion_profile: &'static str,
    /// Surface pixels (not sky) on those rows.
    pub surface_pixels: usize,
    /// The candidates: first the one the whole map was computed with in the first pass
    /// ([`LambertianOptions::normalisation`]), then the others.
    pub candidates: Vec<NormalisationScore>,
    /// Index in `candidates` of the best by the criterion: most surface pixels ≥ threshold,
    /// then the highest mean r, then the first listed; only candidates with at least 3
    /// images count (`None`: none has).
    pub best: Option<usize>,
    /// Index in `candidates` of the map's normalisation.
    pub chosen: usize,
    /// Whether `chosen` is `best` by choice ([`LambertianOptions::choose_normalisation`])
    /// rather than the given normalisation.
    pub chosen_from_data: bool,
}

/// Throughput figures.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Timing {
    /// Images decoded (all passes).
    pub images_decoded: usize,
    /// Passes over the clear-sky images computing the whole map: 1, or 2 when the
    /// normalisation chosen from the data is not the first pass's.
    pub correlation_passes: usize,
    /// Decoding time summed over threads, seconds.
    pub decode_thread_s: f64,
    /// Wall-clock time folding decoded images into the sums (overlapping the decoding of
    /// the next batch), seconds.
    pub accumulate_s: f64,
    /// Wall-clock time of the whole computation, seconds.
    pub wall_s: f64,
    /// Images used per wall-clock second.
    pub images_per_s: f64,
}

/// The map.
#[derive(Debug, Clone, PartialEq)]
pub struct LambertianMap {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// r per pixel, row-major, NaN where undefined.
    pub r: Vec<f32>,
    /// `any-orientation`: the normal azimuth of the vertical surface with the fitted phase,
    /// degrees clockwise from north in [0, 360), NaN where r is.
    pub azimuth_deg: Option<Vec<f32>>,
}

/// Which pass [`lambertian_map`] is in, for progress displays.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pass {
    /// Measuring each image's contrast to choose the clear-sky ones.
    Contrast,
    /// Accumulating the correlation.
    Correlation,
    /// Accumulating it again with the normalisation chosen from the data.
    Renormalised,
}

/// Pixels sampled for the `median` normalisation.
pub const MEDIAN_SAMPLES: usize = 65_536;
/// A map with fewer than this fraction of its surface pixels at or above the threshold
/// (3 %) is reported as nearly empty, with a warning: the maps of the bundled and validation
/// series that work have 15–75 % of them there, the collapsed ones (a normalisation that
/// divides out the light the profile follows) 0–0.2 %.
pub const MIN_FRACTION_ABOVE_THRESHOLD: f64 = 0.03;
/// Grey levels at or above this fraction of full scale are saturated.
const SATURATED: f32 = 254.5 / 255.0;
/// Sky and ground pixels sampled for the contrast.
const CONTRAST_SAMPLES: usize = 16_384;

/// At most `max` indices of the `true` pixels of `mask`, evenly spread in scan order (every
/// k-th, k = ⌈count / max⌉).
pub fn sample_pixels(mask: &[bool], max: usize) -> Vec<u32> {
    let count = mask.iter().filter(|&&m| m).count();
    let step = count.div_ceil(max.max(1)).max(1);
    mask.iter()
        .enumerate()
        .filter(|(_, &m)| m)
        .map(|(i, _)| i as u32)
        .step_by(step)
        .collect()
}

/// The azimuth (clockwise from north, radians in [0, 2π)) of the outward normal of a
/// **vertical** surface whose normal has hour angle `hour_angle_rad` in the equatorial frame
/// of a site at latitude `latitude_rad` — the inverse of [`Direction::to_equatorial`] for
/// horizontal directions: `a = atan2(−sin H, −cos H / sin φ)`. A south wall (northern
/// hemisphere) has H = 0, an east wall −π/2, a west wall π/2. At the equator (|sin φ| <
/// 10⁻⁶) the north–south component is undetermined; the sign of cos H then picks south (or
/// north).
pub fn vertical_azimuth_from_hour_angle(hour_angle_rad: f64, latitude_rad: f64) -> f64 {
    let mut s = latitude_rad.sin();
    if s.abs() < 1e-6 {
        s = 1e-6f64.copysign(if s == 0.0 { 1.0 } else { s });
    }
    (-hour_angle_rad.sin())
        .atan2(-hour_angle_rad.cos() / s)
        .rem_euclid(TAU)
}

/// A pixel value type the accumulators take: `f32` grey levels, or `u8` and `u16` levels
/// (how [`lambertian_map`] holds decoded images, [`LuminanceLevels`]: a quarter and half
/// the memory traffic of `f32`).
pub trait Sample: Copy + Send + Sync + Into<f64> {}
impl Sample for f32 {}
impl Sample for u16 {}
impl Sample for u8 {}

/// One image's values and the scale they are accumulated with (`value × scale`: 1/k̂t, the
/// normalisation's, or 1 for raw grey levels).
#[derive(Debug, Clone, Copy)]
pub struct ImageSample<'a, T: Sample = f32> {
    /// Grey levels, row-major.
    pub values: &'a [T],
    /// The multiplier.
    pub scale: f64,
}

/// Pixels per tile of the sums: one AVX2 register of `f64` per sum (two SSE2 ones).
const LANES: usize = 4;
/// Tiles per parallel work item (4096 pixels).
const TASK_TILES: usize = 1024;
/// The most sums a pixel has ([`PixelSums`]): x₀, Σd, Σd², 2 channel sums, Σc, Σc².
const MAX_FIELDS: usize = 1 + 4 + 2;

/// r from shifted sums; NaN when either series is constant.
fn pearson_from_sums(n: f64, sx: f64, sxx: f64, sxy: f64, sy: f64, syy: f64) -> f64 {
    let vx = sxx - sx * sx / n;
    let vy = syy - sy * sy / n;
    if !(vx > 0.0 && vy > 0.0) || n < 3.0 {
        return f64::NAN;
    }
    let r = (sxy - sx * sy / n) / (vx.sqrt() * vy.sqrt());
    if r.is_finite() {
        r.clamp(-1.0, 1.0)
    } else {
        f64::NAN
    }
}

/// `a × b + c`, fused (rounded once) when `FUSED` — for instruction sets with FMA, where it
/// is one instruction; without, `mul_add` would be a slow library call.
#[inline(always)]
fn mul_add<const FUSED: bool>(a: f64, b: f64, c: f64) -> f64 {
    if FUSED {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

/// What a profile multiplies a pixel's shifted value `d` by in the pixel's sums, image by
/// image — `J` channels: the expected value `e` of a profile shared by all pixels, `cos φt`
/// and `sin φt` for the sinusoid fit, each pixel's own expected value for `normals` —
/// computed for a tile of [`LANES`] pixels at a time.
trait Channels<const J: usize>: Sync {
    /// What the channels depend on in one image.
    type Image: Sync;
    /// What they depend on in one tile of pixels (loaded once per batch of images).
    type Tile;
    /// Whether the channels differ from pixel to pixel: the sums then hold each pixel's Σc
    /// and Σc² of channel 0 too (a shared profile keeps its own, once).
    const PER_PIXEL: bool;
    /// The tile of pixels `p0 .. p0 + LANES`; lanes past the last pixel are padding.
    fn tile(&self, p0: usize) -> Self::Tile;
    /// The channels of a tile in one image.
    fn channels(&self, tile: &Self::Tile, image: &Self::Image) -> [[f64; LANES]; J];
}

/// A profile shared by all pixels: its value `e` (shifted, `y − y₀`) in each image.
struct SharedProfile;

impl Channels<1> for SharedProfile {
    type Image = f64;
    type Tile = ();
    const PER_PIXEL: bool = false;
    #[inline(always)]
    fn tile(&self, _: usize) {}
    #[inline(always)]
    fn channels(&self, (): &(), e: &f64) -> [[f64; LANES]; 1] {
        [[*e; LANES]]
    }
}

/// The sinusoid basis of eq. 25: `(cos φt, sin φt)` in each image.
struct SinusoidBasis;

impl Channels<2> for SinusoidBasis {
    type Image = (f64, f64);
    type Tile = ();
    const PER_PIXEL: bool = false;
    #[inline(always)]
    fn tile(&self, _: usize) {}
    #[inline(always)]
    fn channels(&self, (): &(), &(cos, sin): &(f64, f64)) -> [[f64; LANES]; 2] {
        [[cos; LANES], [sin; LANES]]
    }
}

/// Each pixel's eq. 19/20 profile from its normal: the sun's direction and the daylight
/// level in each image ([`NormalsPearson::push_batch`]).
struct NormalProfiles<'a> {
    normals: &'a [[f32; 3]],
    model: IlluminationModel,
}

impl Channels<1> for NormalProfiles<'_> {
    type Image = ([f64; 3], f64);
    /// The tile's normals, component by component (NaN for padding).
    type Tile = [[f64; LANES]; 3];
    const PER_PIXEL: bool = true;
    #[inline(always)]
    fn tile(&self, p0: usize) -> Self::Tile {
        let normal = |i: usize| self.normals.get(p0 + i).copied().unwrap_or([f32::NAN; 3]);
        std::array::from_fn(|c| std::array::from_fn(|i| f64::from(normal(i)[c])))
    }
    #[inline(always)]
    fn channels(&self, n: &Self::Tile, (sun, level): &([f64; 3], f64)) -> [[f64; LANES]; 1] {
        [std::array::from_fn(|i| {
            let dot = n[0][i] * sun[0] + n[1][i] * sun[1] + n[2][i] * sun[2];
            level * NormalsPearson::expected(&self.model, dot)
        })]
    }
}

/// The per-pixel `f64` sums of an accumulator, and the one path folding images into them.
///
/// Per pixel, for images accumulated as `value × scale` and `J` channels c per image
/// ([`Channels`]): the pixel's first value x₀ (unscaled); then Σd, Σd² and Σd·c for each
/// channel, with `d = value × scale − x₀ × scale₀` shifted by the first scaled value, so
/// 8-bit grey levels around 200 lose no precision to cancellation; then, for a profile that
/// differs per pixel, Σc and Σc².
///
/// Layout: tiles of [`LANES`] pixels, each tile's sums one field after the other (field f
/// of lane i of tile t at `(t · fields + f) · LANES + i`). A batch of images is folded in
/// tile by tile, the tile's sums held in registers while the batch's images go by: the sums
/// (32–56 bytes per pixel) are read and written once per batch instead of once per image,
/// and what is left per pixel and image is the arithmetic — one multiply-add for d and one
/// per sum.
#[derive(Debug, Clone)]
struct PixelSums {
    pixels: usize,
    /// J, the channels per image.
    channels: usize,
    fields: usize,
    data: Vec<f64>,
    /// The scale of the first image: the shifts are x₀ times it.
    first_scale: f64,
    /// Images folded in.
    n: usize,
}

impl PixelSums {
    /// Zero sums for `pixels` pixels.
    fn new(pixels: usize, channels: usize, per_pixel: bool) -> Self {
        let fields = 3 + channels + if per_pixel { 2 } else { 0 };
        assert!(fields <= MAX_FIELDS);
        Self {
            pixels,
            channels,
            fields,
            data: vec![0.0; pixels.div_ceil(LANES) * fields * LANES],
            first_scale: 0.0,
            n: 0,
        }
    }

    /// Folds in a batch of images (in parallel over pixels), `images[k]` being what the
    /// profile's channels depend on in `samples[k]`.
    ///
    /// # Panics
    /// When an image has the wrong number of pixels.
    fn fold<T: Sample, const J: usize, P: Channels<J>>(
        &mut self,
        profile: &P,
        samples: &[ImageSample<'_, T>],
        images: &[P::Image],
    ) {
        assert_eq!(samples.len(), images.len());
        assert_eq!(
            self.fields,
            Batch::<T, P, J>::FIELDS,
            "the sums' layout is the profile's"
        );
        for s in samples {
            assert_eq!(s.values.len(), self.pixels, "image size");
        }
        let Some(first) = samples.first() else {
            return;
        };
        let init = self.n == 0;
        if init {
            self.first_scale = first.scale;
        }
        let values: Vec<&[T]> = samples.iter().map(|s| s.values).collect();
        let scales: Vec<f64> = samples.iter().map(|s| s.scale).collect();
        let batch = Batch {
            profile,
            values: &values,
            scales: &scales,
            images,
            pixels: self.pixels,
            first_scale: self.first_scale,
            init,
        };
        self.data
            .par_chunks_mut(self.fields * LANES * TASK_TILES)
            .enumerate()
            .for_each(|(k, sums)| batch.fold_task(k * TASK_TILES, sums));
        self.n += samples.len();
    }

    /// `f(the pixel's Σd, Σd², Σd·c…, its Σc and Σc²)` for every pixel, in parallel (the
    /// second slice is empty for a profile shared by all pixels).
    fn map_pixels<R: Send>(&self, f: impl Fn(&[f64], &[f64]) -> R + Sync) -> Vec<R> {
        let (shifted, per_pixel) = (1..3 + self.channels, 3 + self.channels..self.fields);
        let tile_len = self.fields * LANES;
        (0..self.pixels)
            .into_par_iter()
            .map(|p| {
                let tile = &self.data[p / LANES * tile_len..][..tile_len];
                let mut s = [0.0; MAX_FIELDS];
                for (v, field) in s.iter_mut().zip(tile[p % LANES..].iter().step_by(LANES)) {
                    *v = *field;
                }
                f(&s[shifted.clone()], &s[per_pixel.clone()])
            })
            .collect()
    }
}

/// One batch of images being folded into [`PixelSums`].
struct Batch<'a, T, P: Channels<J>, const J: usize> {
    profile: &'a P,
    values: &'a [&'a [T]],
    scales: &'a [f64],
    images: &'a [P::Image],
    pixels: usize,
    first_scale: f64,
    /// Whether this is the first batch (its first image sets x₀).
    init: bool,
}

impl<T: Sample, P: Channels<J>, const J: usize> Batch<'_, T, P, J> {
    /// Sums per pixel ([`PixelSums`]).
    const FIELDS: usize = 3 + J + if P::PER_PIXEL { 2 } else { 0 };

    /// Folds the batch into `sums`, whole tiles from tile `first_tile` on, with AVX2 and FMA
    /// when the CPU has them.
    fn fold_task(&self, first_tile: usize, sums: &mut [f64]) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports AVX2 and FMA, checked just above.
            return unsafe { self.fold_task_avx2(first_tile, sums) };
        }
        self.fold_task_portable::<false>(first_tile, sums)
    }

    /// [`Self::fold_task_portable`] compiled for AVX2 with fused multiply-adds: the lane
    /// loops run 4 wide instead of SSE2's 2, and each product-and-sum is one instruction
    /// (rounded once, so the sums differ from the portable version's in the last bits).
    ///
    /// # Safety
    /// The CPU must support AVX2 and FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn fold_task_avx2(&self, first_tile: usize, sums: &mut [f64]) {
        self.fold_task_portable::<true>(first_tile, sums)
    }

    /// The tiles of one work item, inlined into each instruction-set version; `FUSED`: with
    /// fused multiply-adds.
    #[inline(always)]
    fn fold_task_portable<const FUSED: bool>(&self, first_tile: usize, sums: &mut [f64]) {
        for (t, tile) in sums.chunks_exact_mut(Self::FIELDS * LANES).enumerate() {
            let p0 = (first_tile + t) * LANES;
            if p0 + LANES <= self.pixels {
                self.fold_tile::<FUSED>(p0, tile, |values| {
                    let lanes: &[T; LANES] = values[p0..p0 + LANES].try_into().expect("a tile");
                    lanes.map(Into::into)
                });
            } else {
                // The last tile, partial: padded with zeros.
                self.fold_tile::<FUSED>(p0, tile, |values| {
                    std::array::from_fn(|i| values.get(p0 + i).map_or(0.0, |&v| v.into()))
                });
            }
        }
    }

    /// Folds the batch into one tile's sums (pixels `p0 .. p0 + LANES`, their values in an
    /// image read by `load`), the sums held in locals — registers — over the images.
    #[inline(always)]
    fn fold_tile<const FUSED: bool>(
        &self,
        p0: usize,
        tile: &mut [f64],
        load: impl Fn(&[T]) -> [f64; LANES],
    ) {
        let (x0, sums) = tile.split_at_mut(LANES);
        if self.init {
            x0.copy_from_slice(&load(self.values[0]));
        }
        let shift: [f64; LANES] = std::array::from_fn(|i| x0[i] * self.first_scale);
        let field = |f: usize| -> [f64; LANES] {
            sums[f * LANES..(f + 1) * LANES].try_into().expect("a tile")
        };
        let mut sx = field(0);
        let mut sxx = field(1);
        let mut sxc: [[f64; LANES]; J] = std::array::from_fn(|j| field(2 + j));
        let profile_at = 2 + J;
        let (mut sc, mut scc) = if P::PER_PIXEL {
            (field(profile_at), field(profile_at + 1))
        } else {
            ([0.0; LANES], [0.0; LANES])
        };
        let context = self.profile.tile(p0);
        for ((values, &scale), image) in self.values.iter().zip(self.scales).zip(self.images) {
            let x = load(values);
            let c = self.profile.channels(&context, image);
            for i in 0..LANES {
                let d = mul_add::<FUSED>(x[i], scale, -shift[i]);
                sx[i] += d;
                sxx[i] = mul_add::<FUSED>(d, d, sxx[i]);
                for j in 0..J {
                    sxc[j][i] = mul_add::<FUSED>(d, c[j][i], sxc[j][i]);
                }
            }
            if P::PER_PIXEL {
                for i in 0..LANES {
                    sc[i] += c[0][i];
                    scc[i] += c[0][i] * c[0][i];
                }
            }
        }
        let mut store = |f: usize, v: &[f64; LANES]| {
            sums[f * LANES..(f + 1) * LANES].copy_from_slice(v);
        };
        store(0, &sx);
        store(1, &sxx);
        for (j, sum) in sxc.iter().enumerate() {
            store(2 + j, sum);
        }
        if P::PER_PIXEL {
            store(profile_at, &sc);
            store(profile_at + 1, &scc);
        }
    }
}

/// Streaming Pearson's r (eq. 27) of every pixel against a profile shared by all pixels (one
/// value per image).
///
/// ```
/// use sitecast_visibility::lambertian::{ImageSample, ScalarPearson};
/// let mut acc = ScalarPearson::new(2);
/// for (t, y) in [1.0, 2.0, 3.0, 5.0].into_iter().enumerate() {
///     // Pixel 0 follows the profile, pixel 1 does not.
///     let x = [2.0 * y as f32 + 1.0, [0.0, 1.0, 1.0, 0.0][t]];
///     acc.push_batch(&[(ImageSample { values: &x, scale: 1.0 }, y)]);
/// }
/// let r = acc.r();
/// assert!((r[0] - 1.0).abs() < 1e-6);
/// assert!(r[1].abs() < 0.5);
/// ```
#[derive(Debug, Clone)]
pub struct ScalarPearson {
    /// Per pixel: Σd, Σd², Σd·e, with e = y − y₀.
    sums: PixelSums,
    y0: f64,
    sy: f64,
    syy: f64,
}

impl ScalarPearson {
    /// Zero sums for `pixels` pixels.
    pub fn new(pixels: usize) -> Self {
        Self {
            sums: PixelSums::new(pixels, 1, false),
            y0: 0.0,
            sy: 0.0,
            syy: 0.0,
        }
    }

    /// Images folded in so far.
    pub fn count(&self) -> usize {
        self.sums.n
    }

    /// Folds in a batch of images with their profile values (in parallel over pixels).
    ///
    /// # Panics
    /// When an image has the wrong number of pixels.
    pub fn push_batch<T: Sample>(&mut self, batch: &[(ImageSample<'_, T>, f64)]) {
        if let (0, Some((_, y))) = (self.sums.n, batch.first()) {
            self.y0 = *y;
        }
        let samples: Vec<ImageSample<T>> = batch.iter().map(|(s, _)| *s).collect();
        let es: Vec<f64> = batch.iter().map(|(_, y)| y - self.y0).collect();
        self.sums.fold(&SharedProfile, &samples, &es);
        for e in es {
            self.sy += e;
            self.syy += e * e;
        }
    }

    /// Whether the profile varied over the images so far.
    pub fn profile_varies(&self) -> bool {
        let n = self.sums.n as f64;
        self.sums.n >= 3
            && self.syy - self.sy * self.sy / n > 1e-12 * self.syy.max(f64::MIN_POSITIVE)
    }

    /// r per pixel (NaN where undefined).
    pub fn r(&self) -> Vec<f32> {
        let n = self.sums.n as f64;
        self.sums
            .map_pixels(|s, _| pearson_from_sums(n, s[0], s[1], s[2], self.sy, self.syy) as f32)
    }
}

/// Streaming Pearson's r of every pixel against its own profile from its surface normal
/// (eq. 19 or 20 with the sun's direction).
#[derive(Debug, Clone)]
pub struct NormalsPearson {
    normals: Vec<[f32; 3]>,
    model: IlluminationModel,
    /// Per pixel: Σd, Σd², Σd·y, Σy, Σy².
    sums: PixelSums,
}

impl NormalsPearson {
    /// Zero sums for the pixels of `normals` (NaN: no surface).
    pub fn new(normals: Vec<[f32; 3]>, model: IlluminationModel) -> Self {
        Self {
            sums: PixelSums::new(normals.len(), 1, true),
            normals,
            model,
        }
    }

    /// The expected grey level of eq. 19/20 (without the constant ρ/π) for a direct-light
    /// factor `n·l` (unclamped; NaN counts as no direct light).
    #[inline(always)]
    fn expected(model: &IlluminationModel, dot: f64) -> f64 {
        let direct = dot.max(0.0);
        match model.adaptation {
            CameraAdaptation::Sunlight => model.ambient_ratio + direct,
            CameraAdaptation::AmbientLight => 1.0 + direct / model.ambient_ratio,
        }
    }

    /// Folds in a batch of images with the sun's direction (unit vector, x east, y true
    /// north, z up) at each, and a factor multiplying every pixel's expected value in that
    /// image (1 for eqs. 19–20 as they stand; the daylight level when the images are
    /// normalised to luminance — see [`lambertian_map`]).
    ///
    /// # Panics
    /// When an image has the wrong number of pixels.
    pub fn push_batch<T: Sample>(&mut self, batch: &[(ImageSample<'_, T>, [f64; 3], f64)]) {
        let samples: Vec<ImageSample<T>> = batch.iter().map(|(s, _, _)| *s).collect();
        let images: Vec<([f64; 3], f64)> = batch.iter().map(|&(_, sun, l)| (sun, l)).collect();
        let profile = NormalProfiles {
            normals: &self.normals,
            model: self.model,
        };
        self.sums.fold(&profile, &samples, &images);
    }

    /// r per pixel, NaN where undefined (no normal, constant series).
    pub fn r(&self) -> Vec<f32> {
        let n = self.sums.n as f64;
        let r = self
            .sums
            .map_pixels(|s, y| pearson_from_sums(n, s[0], s[1], s[2], y[0], y[1]) as f32);
        r.into_iter()
            .zip(&self.normals)
            .map(|(r, nrm)| if nrm[0].is_finite() { r } else { f32::NAN })
            .collect()
    }

    /// Pixels with a normal whose expected profile was constant over the images.
    pub fn constant_profiles(&self) -> usize {
        let n = self.sums.n as f64;
        let constant = self.sums.map_pixels(|_, y| {
            let (sy, syy) = (y[0], y[1]);
            syy - sy * sy / n <= 1e-12 * syy.max(f64::MIN_POSITIVE)
        });
        constant
            .into_iter()
            .zip(&self.normals)
            .filter(|(c, nrm)| *c && nrm[0].is_finite())
            .count()
    }
}

/// Streaming least-squares fit of every pixel to eq. 25 with free amplitude and phase,
/// `x ≈ a + b cos φt + c sin φt`.
#[derive(Debug, Clone)]
pub struct SinusoidFit {
    /// Per pixel: Σd, Σd², Σd·cos, Σd·sin.
    sums: PixelSums,
    /// Σ u uᵀ for u = [1, cos φt, sin φt], row-major.
    gram: [f64; 9],
}

/// One pixel's fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelFit {
    /// Multiple correlation coefficient R in [0, 1].
    pub r: f32,
    /// Hour angle of the fitted maximum, radians in (−π, π].
    pub phase_rad: f32,
    /// Amplitude √(b² + c²), in the images' (scaled) units.
    pub amplitude: f32,
}

impl SinusoidFit {
    /// Zero sums for `pixels` pixels.
    pub fn new(pixels: usize) -> Self {
        Self {
            sums: PixelSums::new(pixels, 2, false),
            gram: [0.0; 9],
        }
    }

    /// Folds in a batch of images with the sun's hour angle φt (radians) at each.
    ///
    /// # Panics
    /// When an image has the wrong number of pixels.
    pub fn push_batch<T: Sample>(&mut self, batch: &[(ImageSample<'_, T>, f64)]) {
        let samples: Vec<ImageSample<T>> = batch.iter().map(|(s, _)| *s).collect();
        let cs: Vec<(f64, f64)> = batch.iter().map(|(_, h)| (h.cos(), h.sin())).collect();
        self.sums.fold(&SinusoidBasis, &samples, &cs);
        for (cos, sin) in cs {
            let u = [1.0, cos, sin];
            for i in 0..3 {
                for j in 0..3 {
                    self.gram[3 * i + j] += u[i] * u[j];
                }
            }
        }
    }

    /// Images folded in so far.
    pub fn count(&self) -> usize {
        self.sums.n
    }

    /// The inverse of the normal-equation matrix, `None` when the hour angles do not
    /// determine a sinusoid (fewer than 3 distinct hour angles modulo 2π, or nearly so).
    fn gram_inverse(&self) -> Option<[f64; 9]> {
        let g = &self.gram;
        let n = self.sums.n as f64;
        let cof = |a: usize, b: usize, c: usize, d: usize| g[a] * g[d] - g[b] * g[c];
        let inv_t = [
            cof(4, 5, 7, 8),
            -cof(3, 5, 6, 8),
            cof(3, 4, 6, 7),
            -cof(1, 2, 7, 8),
            cof(0, 2, 6, 8),
            -cof(0, 1, 6, 7),
            cof(1, 2, 4, 5),
            -cof(0, 2, 3, 5),
            cof(0, 1, 3, 4),
        ];
        let det = g[0] * inv_t[0] + g[1] * inv_t[1] + g[2] * inv_t[2];
        // (det.is_nan() fails the test too.)
        if self.sums.n < 4 || det.abs().is_nan() || det.abs() <= 1e-9 * n * n * n {
            return None;
        }
        // The cofactor matrix is symmetric for a symmetric g.
        Some(inv_t.map(|c| c / det))
    }

    /// Whether the hour angles determine the fit.
    pub fn determined(&self) -> bool {
        self.gram_inverse().is_some()
    }

    /// The fit of every pixel (NaN where undefined).
    pub fn fits(&self) -> Vec<PixelFit> {
        let nan = PixelFit {
            r: f32::NAN,
            phase_rad: f32::NAN,
            amplitude: f32::NAN,
        };
        self.map_fits(nan, |r, beta| PixelFit {
            r: r as f32,
            phase_rad: beta[2].atan2(beta[1]) as f32,
            amplitude: beta[1].hypot(beta[2]) as f32,
        })
    }

    /// R alone of every pixel (NaN where undefined): [`SinusoidFit::fits`] without the
    /// phase and amplitude, which cost more than the fit.
    pub fn r(&self) -> Vec<f32> {
        self.map_fits(f32::NAN, |r, _| r as f32)
    }

    /// `f(R, [a, b, c])` of every pixel's fit for `mode`, `undefined` where there is none
    /// (hour angles that do not determine a sinusoid, a constant pixel).
    fn map_fits<R: Send + Sync + Clone>(
        &self,
        undefined: R,
        f: impl Fn(f64, [f64; 3]) -> R + Sync,
    ) -> Vec<R> {
        let Some(inv) = self.gram_inverse() else {
            return vec![undefined; self.sums.pixels];
        };
        let n = self.sums.n as f64;
        self.sums.map_pixels(|s, _| {
            let b = [s[0], s[2], s[3]];
            let beta = [
                inv[0] * b[0] + inv[1] * b[1] + inv[2] * b[2],
                inv[3] * b[0] + inv[4] * b[1] + inv[5] * b[2],
                inv[6] * b[0] + inv[7] * b[1] + inv[8] * b[2],
            ];
            let mean_term = s[0] * s[0] / n;
            let sst = s[1] - mean_term;
            if sst.is_nan() || sst <= 0.0 {
                return undefined.clone();
            }
            let explained = beta[0] * b[0] + beta[1] * b[1] + beta[2] * b[2] - mean_term;
            f((explained / sst).clamp(0.0, 1.0).sqrt(), beta)
        })
    }
}

/// The map and what became of the series.
#[derive(Debug, Clone, PartialEq)]
pub struct LambertianResult {
    /// The map.
    pub map: LambertianMap,
    /// The report.
    pub report: LambertianReport,
}

/// A row still in the running, with what it needs.
#[derive(Debug, Clone)]
struct Candidate<'a> {
    row: &'a SeriesRow,
    sun: Option<SunPosition>,
    expected: Option<f64>,
    contrast: Option<f64>,
}

/// Computes the Lambertian confidence map of the clear-sky images of `index`, for a camera
/// of `width` × `height` pixels. `progress` is called after each batch with the pass, the
/// images done and the images of the pass.
///
/// # Errors
/// [`LambertianError`] when the options cannot work with this index (a column or the site
/// missing, sizes that differ), when no clear-sky image is found, or fewer than 3 images
/// remain usable. Bad rows and images are skipped and listed in the report.
pub fn lambertian_map(
    index: &SeriesIndex,
    width: u32,
    height: u32,
    options: &LambertianOptions,
    progress: &mut dyn FnMut(Pass, usize, usize),
) -> Result<LambertianResult, LambertianError> {
    let started = Instant::now();
    // The memory of decoded 8-bit images, handed back for the next ones.
    let buffers = Mutex::new(Vec::<Vec<u8>>::new());
    let pixels = width as usize * height as usize;
    let index_name = index.source.display().to_string();
    check_options(index, pixels, options)?;
    let mut warnings = Vec::new();
    let mut skipped = index.skipped.clone();
    let mut timing = Timing::default();
    let min_elevation = options.min_sun_elevation_deg.to_radians();

    // 1. The sun, the profile's value, and the rows each option rules out.
    let mut low_sun = 0;
    let mut contrast_failures = 0;
    let mut day: Vec<Candidate> = Vec::new();
    for row in &index.rows {
        let sun = match &options.site {
            Some(site) => match sun_position(site, &row.time, &options.sun_options) {
                Ok(s) => Some(s),
                Err(e) => {
                    skipped.push(skip(row, e.to_string()));
                    continue;
                }
            },
            None => None,
        };
        if let Some(s) = &sun {
            if s.elevation_rad() < min_elevation {
                low_sun += 1;
                continue;
            }
        }
        let expected = match &options.profile {
            Profile::Luminance => match row.luminance_cd_m2 {
                Some(l) => Some(l),
                None => {
                    skipped.push(skip(
                        row,
                        "no luminance_cd_m2 value (the luminance profile needs one)".into(),
                    ));
                    continue;
                }
            },
            Profile::SkyModel { element, perez } => {
                let sun = sun.expect("checked: the profile needs the site");
                match sky_luminance_cd_m2(perez, &sun.direction(), element) {
                    Some(l) => Some(l),
                    None => {
                        skipped.push(skip(
                            row,
                            "the sky model is undefined (sun or sky element below the horizon)"
                                .into(),
                        ));
                        continue;
                    }
                }
            }
            Profile::Sinusoid => Some(north_sinusoid(&sun.expect("checked"))),
            Profile::AnyOrientation | Profile::Normals { .. } => None,
        };
        if let Normalisation::Sky(SkyReference {
            luminance: SkyLuminance::IndexColumn,
            ..
        }) = &options.normalisation
        {
            if !row.luminance_cd_m2.is_some_and(|l| l > 0.0) {
                skipped.push(skip(
                    row,
                    "no positive luminance_cd_m2 value (the sky normalisation divides by it)"
                        .into(),
                ));
                continue;
            }
        }
        day.push(Candidate {
            row,
            sun,
            expected,
            contrast: None,
        });
    }

    // 2. Clear-sky images.
    let day_count = day.len();
    let batch_size = if options.batch_size == 0 {
        default_batch_size(pixels)
    } else {
        options.batch_size
    };
    let (method, clear): (ClearSkyMethod, Vec<Candidate>) =
        if options.clear_sky == ClearSkyRule::All {
            (ClearSkyMethod::All { by_default: false }, day)
        } else if index.columns.clear_sky {
            let clear = day
                .into_iter()
                .filter(|c| c.row.clear_sky == Some(true))
                .collect();
            (ClearSkyMethod::IndexFlag, clear)
        } else if index.columns.visibility_m {
            let min_m = options.clear_visibility_m;
            let clear = day
                .into_iter()
                .filter(|c| c.row.visibility_m.is_some_and(|v| v >= min_m))
                .collect();
            (ClearSkyMethod::Visibility { min_m }, clear)
        } else if let Some(mask) = &options.sky_mask {
            let sky = sample_pixels(mask, CONTRAST_SAMPLES);
            let ground_mask: Vec<bool> = mask.iter().map(|m| !m).collect();
            let ground = sample_pixels(&ground_mask, CONTRAST_SAMPLES);
            if sky.is_empty() || ground.is_empty() {
                return Err(LambertianError::Options(format!(
                    "the sky mask has {} sky and {} ground pixels: choosing clear-sky images by \
                 contrast needs both (or give the index a clear_sky or visibility_m column)",
                    sky.len(),
                    ground.len()
                )));
            }
            let total = day.len();
            let mut measured = Vec::with_capacity(total);
            for (b, batch) in day.chunks(batch_size).enumerate() {
                let results: Vec<(Result<f64, String>, Duration)> = batch
                    .par_iter()
                    .map(|c| {
                        let t0 = Instant::now();
                        let r = read_luminance_levels(
                            &c.row.path,
                            Some((width, height)),
                            take_buffer(&buffers),
                        )
                        .map_err(|e| e.to_string())
                        .and_then(|img| {
                            let value = contrast(&img, &sky, &ground);
                            give_back(&buffers, img);
                            value
                        });
                        (r, t0.elapsed())
                    })
                    .collect();
                for (c, (result, elapsed)) in batch.iter().zip(results) {
                    timing.images_decoded += 1;
                    timing.decode_thread_s += elapsed.as_secs_f64();
                    match result {
                        Ok(value) => measured.push(Candidate {
                            contrast: Some(value),
                            ..c.clone()
                        }),
                        Err(reason) => {
                            contrast_failures += 1;
                            skipped.push(skip(c.row, reason));
                        }
                    }
                }
                progress(
                    Pass::Contrast,
                    (b * batch_size + batch.len()).min(total),
                    total,
                );
            }
            let mut values: Vec<f64> = measured.iter().filter_map(|c| c.contrast).collect();
            values.sort_by(f64::total_cmp);
            let p90 = percentile(&values, 0.9);
            let threshold = options.contrast_fraction * p90;
            let clear = measured
                .into_iter()
                .filter(|c| p90 > 0.0 && c.contrast.is_some_and(|v| v >= threshold))
                .collect();
            (
                ClearSkyMethod::Contrast {
                    fraction: options.contrast_fraction,
                    p90,
                    threshold,
                },
                clear,
            )
        } else {
            warnings.push(
                "no clear_sky or visibility_m column in the index and no sky mask: every daytime \
             image is used as a clear-sky image; fog, haze or cloud in them will lower the map"
                    .to_string(),
            );
            (ClearSkyMethod::All { by_default: true }, day)
        };
    // Images that failed to decode during the contrast pass are counted as skipped.
    let not_clear = day_count - clear.len() - contrast_failures;
    // With the normalisation chosen from the data, the candidates are compared on the same
    // images, so the check applies when any of them uses the readings.
    let by_meter = |n: &Normalisation| {
        matches!(
            n,
            Normalisation::Sky(SkyReference {
                luminance: SkyLuminance::IndexColumn,
                ..
            })
        )
    };
    let uses_meter = options.profile == Profile::Luminance
        || by_meter(&options.normalisation)
        || (options.choose_normalisation && options.compare_normalisations.iter().any(by_meter));
    let (clear, meter_check) = match &options.meter_check {
        Some(check) if uses_meter && options.site.is_some() => {
            let (kept, report) = check_meter(check, clear);
            if report.rejected.len() * 4 > report.checked {
                warnings.push(format!(
                    "the luminance check left out {} of {} clear-sky images: the clear-sky \
                     model may not fit this sky or this meter (a tolerance of 0 turns the \
                     check off)",
                    report.rejected.len(),
                    report.checked
                ));
            }
            (kept, Some(report))
        }
        Some(_) if uses_meter => {
            warnings.push(
                "luminance_cd_m2 not checked against the clear sky: the site is not known"
                    .to_string(),
            );
            (clear, None)
        }
        _ => (clear, None),
    };
    let describe_counts = || {
        format!(
            "{} usable row(s) in the index ({} skipped), {} with the sun ≥ {}° up{}, {} \
             chosen by the rule: {}",
            index.rows.len(),
            index.skipped.len(),
            day_count,
            options.min_sun_elevation_deg,
            if options.site.is_none() {
                " (no site: sun not checked)"
            } else {
                ""
            },
            clear.len(),
            method.describe()
        )
    };
    if clear.is_empty() {
        return Err(LambertianError::NoClearSky {
            index: index_name,
            detail: describe_counts(),
        });
    }

    // 3. The correlation pass: the whole map with the first normalisation, the others on the
    // comparison rows.
    let mut normalisations: Vec<&Normalisation> = vec![&options.normalisation];
    for n in &options.compare_normalisations {
        if !normalisations.contains(&n) {
            normalisations.push(n);
        }
    }
    let rows = (normalisations.len() > 1).then(|| ComparisonRows::new(width, height));
    let context = PassContext {
        options,
        width,
        height,
        batch_size,
        buffers: &buffers,
    };
    let first = correlation_pass(
        &context,
        &clear,
        normalisations[0],
        &normalisations[1..],
        rows.as_ref(),
        &mut timing,
        &mut |done, total| progress(Pass::Correlation, done, total),
    );
    let surface = surface_mask(options, pixels);
    let first_map = finish_map(
        &first,
        options,
        normalisations[0],
        &index_name,
        &describe_counts,
    );

    // 4. The candidates on the rows, and the map's normalisation.
    let threshold = options.threshold as f32;
    let mut comparison = None;
    let mut row_maps: Vec<Vec<f32>> = Vec::new();
    let mut chosen = 0;
    if let Some(rows) = &rows {
        let surface_rows = rows.gather(&surface);
        let mut scores = Vec::with_capacity(normalisations.len());
        for (k, normalisation) in normalisations.iter().enumerate() {
            // The map's own profile on the rows (for the effect), and what is scored.
            let (images, own) = if k == 0 {
                let r = match &first_map {
                    Ok(m) => rows.gather(&m.r),
                    Err(_) => vec![f32::NAN; rows.pixels()],
                };
                (first.used.len(), r)
            } else {
                let (acc, images) = &first.row_accumulators[k - 1];
                (*images, acc.r())
            };
            let (images, mut r) = match first.criterion_accumulators.get(k) {
                Some((acc, images)) => (*images, acc.r()),
                None => (images, own.clone()),
            };
            for (v, &s) in r.iter_mut().zip(&surface_rows) {
                if !s {
                    *v = f32::NAN;
                }
            }
            scores.push(score_rows(normalisation, images, &r, threshold));
            row_maps.push(own);
        }
        let usable =
            |k: usize| scores[k].images >= 3 && (k > 0 || first_map.is_ok()) && scores[k].valid > 0;
        let criterion_profile = if first.criterion_accumulators.is_empty() {
            options.profile.name()
        } else {
            Profile::Sinusoid.name()
        };
        let mut best: Option<usize> = None;
        for k in (0..scores.len()).filter(|&k| usable(k)) {
            let better = match best {
                None => true,
                Some(b) => {
                    let key = |s: &NormalisationScore| {
                        (
                            s.above_threshold,
                            if s.mean_r.is_finite() {
                                s.mean_r
                            } else {
                                f64::NEG_INFINITY
                            },
                        )
                    };
                    let (a, b) = (key(&scores[k]), key(&scores[b]));
                    a.0 > b.0 || (a.0 == b.0 && a.1 > b.1)
                }
            };
            if better {
                best = Some(k);
            }
        }
        if options.choose_normalisation {
            chosen = best.unwrap_or(0);
        }
        comparison = Some(NormalisationComparison {
            row_step: rows.step,
            criterion_profile,
            surface_pixels: surface_rows.iter().filter(|&&s| s).count(),
            candidates: scores,
            best,
            chosen,
            chosen_from_data: options.choose_normalisation,
        });
    }
    let normalisation = normalisations[chosen];
    let (pass, map) = if chosen == 0 {
        (first, first_map?)
    } else {
        // One map's sums in memory at a time.
        drop(first_map);
        drop(first);
        let pass = correlation_pass(
            &context,
            &clear,
            normalisation,
            &[],
            None,
            &mut timing,
            &mut |done, total| progress(Pass::Renormalised, done, total),
        );
        // The first pass's skipped images were those of its normalisation: this pass's
        // replace them.
        let map = finish_map(&pass, options, normalisation, &index_name, &describe_counts)?;
        (pass, map)
    };
    skipped.extend(pass.skipped);
    let used = pass.used;
    let FinishedMap {
        r,
        azimuth,
        constant_profile,
    } = map;

    // 5. Figures.
    let valid = r.iter().filter(|v| v.is_finite()).count();
    let above = r.iter().filter(|&&v| v >= threshold).count();
    let surface_pixels = surface.iter().filter(|&&s| s).count();
    let normalisation_effect = match (&rows, &comparison) {
        (Some(rows), Some(_)) if *normalisation != Normalisation::None => normalisations
            .iter()
            .position(|n| **n == Normalisation::None)
            .map(|k| rows.effect(&r, &row_maps[k], threshold)),
        _ => None,
    };
    let fraction = if surface_pixels > 0 {
        above as f64 / surface_pixels as f64
    } else {
        0.0
    };
    let nearly_empty = fraction < MIN_FRACTION_ABOVE_THRESHOLD;
    if nearly_empty {
        let others = match &comparison {
            Some(c) => format!(
                "; on the compared rows (1 in {}{}): {}",
                c.row_step,
                if c.criterion_profile == options.profile.name() {
                    String::new()
                } else {
                    format!(", scored with the {} profile", c.criterion_profile)
                },
                c.candidates
                    .iter()
                    .map(|s| format!(
                        "{} {:.1} %",
                        s.normalisation,
                        100.0 * s.fraction_above_threshold(c.surface_pixels)
                    ))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            None => String::new(),
        };
        warnings.push(format!(
            "only {above} of {surface_pixels} surface pixels ({:.2} %) have r ≥ {} with the \
             {} profile and {} normalisation{others}: fewer than {} %, the map finds almost no \
             Lambertian surface (is the profile right for this scene, are the clear-sky images \
             clear, does the camera's gain follow what the normalisation assumes?)",
            100.0 * fraction,
            options.threshold,
            options.profile.name(),
            normalisation.name(),
            100.0 * MIN_FRACTION_ABOVE_THRESHOLD,
        ));
    }
    let level_perez = daylight_model(normalisation);
    timing.wall_s = started.elapsed().as_secs_f64();
    timing.images_per_s = used.len() as f64 / timing.wall_s.max(1e-9);
    Ok(LambertianResult {
        map: LambertianMap {
            width,
            height,
            r,
            azimuth_deg: azimuth,
        },
        report: LambertianReport {
            profile: options.profile.name(),
            normalisation: normalisation.name(),
            normalisation_reference: normalisation.describe(),
            clear_sky: method,
            rows: index.rows.len(),
            low_sun,
            not_clear,
            meter_check,
            images: used,
            skipped,
            threshold: options.threshold,
            pixels,
            valid,
            above_threshold: above,
            surface_pixels,
            nearly_empty,
            constant_profile,
            normalisation_effect,
            normalisation_comparison: comparison,
            daylight_scaled: level_perez.is_some()
                && matches!(
                    options.profile,
                    Profile::Normals { .. } | Profile::AnyOrientation
                ),
            timing,
            warnings,
        },
    })
}

/// What a correlation pass needs besides its normalisations.
struct PassContext<'a> {
    options: &'a LambertianOptions,
    width: u32,
    height: u32,
    batch_size: usize,
    /// The memory of decoded 8-bit images, handed back for the next ones
    /// (`read_luminance_levels`: decoding into fresh memory costs a tenth of the map).
    buffers: &'a Mutex<Vec<Vec<u8>>>,
}

fn take_buffer(buffers: &Mutex<Vec<Vec<u8>>>) -> Vec<u8> {
    buffers
        .lock()
        .ok()
        .and_then(|mut b| b.pop())
        .unwrap_or_default()
}

fn give_back(buffers: &Mutex<Vec<Vec<u8>>>, image: LuminanceLevels) {
    if let Ok(mut b) = buffers.lock() {
        b.push(image.into_buffer());
    }
}

/// What a correlation pass folded in.
struct PassOutput {
    /// The whole map's sums, with the pass's normalisation.
    accumulator: Accumulator,
    /// Each row candidate's sums on the comparison rows, and the images folded into them.
    row_accumulators: Vec<(Accumulator, usize)>,
    /// `any-orientation`: the sums of the sinusoid criterion on the rows, for the pass's
    /// normalisation then each row candidate (empty for the other profiles).
    criterion_accumulators: Vec<(Accumulator, usize)>,
    /// The images in the whole map.
    used: Vec<UsedImage>,
    /// Images that could not be decoded or normalised for the whole map.
    skipped: Vec<RowNote>,
    /// Images of the pass.
    tried: usize,
}

/// One decoded image and its gains: the whole map's normalisation's, then each row
/// candidate's.
struct Decoded {
    image: LuminanceLevels,
    gains: Vec<Result<f64, String>>,
}

/// The daylight level multiplying the normals' and any-orientation's expected profiles: with
/// images normalised to luminance, the clear-sky diffuse horizontal illuminance of the sky
/// model (the paper's E_a = c E_d, so it stands for the sun's level too); with images
/// normalised by the scene, 1 (eqs. 19–20 as they stand).
fn daylight_level(perez: &Option<PerezParameters>, sun: &SunPosition) -> f64 {
    match perez {
        Some(p) => {
            sky_illuminance_on_surface_lx(p, &sun.direction(), &Direction::ZENITH).unwrap_or(0.0)
        }
        None => 1.0,
    }
}

/// Decodes the clear-sky images batch by batch and folds them into the whole map's sums
/// with `map_normalisation`, and into each of `row_candidates`' sums on `rows`. An image
/// whose gain a normalisation cannot estimate is left out of that normalisation's sums
/// only (and skipped when it is the map's).
fn correlation_pass(
    context: &PassContext<'_>,
    clear: &[Candidate<'_>],
    map_normalisation: &Normalisation,
    row_candidates: &[&Normalisation],
    rows: Option<&ComparisonRows>,
    timing: &mut Timing,
    progress: &mut dyn FnMut(usize, usize),
) -> PassOutput {
    let PassContext {
        options,
        width,
        height,
        batch_size,
        buffers,
    } = *context;
    let pixels = width as usize * height as usize;
    timing.correlation_passes += 1;
    let mut accumulator = Accumulator::new(&options.profile, pixels, None);
    let rows = rows.filter(|_| !row_candidates.is_empty());
    let mut row_accumulators: Vec<(Accumulator, usize)> = match rows {
        Some(rows) => row_candidates
            .iter()
            .map(|_| {
                (
                    Accumulator::new(&options.profile, rows.pixels(), Some(rows)),
                    0,
                )
            })
            .collect(),
        None => Vec::new(),
    };
    let normalisations: Vec<&Normalisation> = std::iter::once(map_normalisation)
        .chain(row_candidates.iter().copied().filter(|_| rows.is_some()))
        .collect();
    // any-orientation's R has a free phase and sign, so its candidates are scored with the
    // sinusoid (module documentation): its sums for every normalisation.
    let mut criterion_accumulators: Vec<(Accumulator, usize)> = match (rows, &options.profile) {
        (Some(rows), Profile::AnyOrientation) => normalisations
            .iter()
            .map(|_| (Accumulator::new(&Profile::Sinusoid, rows.pixels(), None), 0))
            .collect(),
        _ => Vec::new(),
    };
    let levels: Vec<Option<PerezParameters>> =
        normalisations.iter().map(|n| daylight_model(n)).collect();
    let total = clear.len();
    let mut used = Vec::with_capacity(total);
    let mut skipped = Vec::new();
    // Decoding batch b + 1 overlaps folding batch b into the sums (rayon::join), so two
    // batches of decoded images are in memory at most.
    let decode_batch = |batch: &[Candidate<'_>]| -> Vec<(Result<Decoded, String>, Duration)> {
        batch
            .par_iter()
            .map(|c| {
                let t0 = Instant::now();
                let r =
                    read_luminance_levels(&c.row.path, Some((width, height)), take_buffer(buffers))
                        .map_err(|e| e.to_string())
                        .map(|image| {
                            let gains = normalisations
                                .iter()
                                .map(|n| image_gain(&image, c, n))
                                .collect();
                            Decoded { image, gains }
                        });
                (r, t0.elapsed())
            })
            .collect()
    };
    let batches: Vec<&[Candidate]> = clear.chunks(batch_size).collect();
    let mut pending = batches.first().map(|b| decode_batch(b));
    for (b, batch) in batches.iter().enumerate() {
        let decoded = pending.take().expect("each batch is decoded ahead");
        let next_batch = batches.get(b + 1);
        let fold = || {
            let t0 = Instant::now();
            let mut good: Vec<(&Candidate, Decoded)> = Vec::new();
            for (c, (result, elapsed)) in batch.iter().zip(decoded) {
                timing.images_decoded += 1;
                timing.decode_thread_s += elapsed.as_secs_f64();
                match result {
                    Ok(d) => good.push((c, d)),
                    Err(reason) => skipped.push(skip(c.row, reason)),
                }
            }
            let normalised: Vec<_> = good
                .iter()
                .filter_map(|(c, d)| match &d.gains[0] {
                    Ok(gain) => Some((&d.image, d.image.unit() / gain, *c)),
                    Err(_) => None,
                })
                .collect();
            accumulator.push_levels(&normalised, &|sun| daylight_level(&levels[0], sun));
            if let Some(rows) = rows {
                let gathered: Vec<LuminanceLevels> = good
                    .iter()
                    .map(|(_, d)| rows.gather_levels(&d.image))
                    .collect();
                for (k, (acc, images)) in row_accumulators.iter_mut().enumerate() {
                    let items: Vec<_> = good
                        .iter()
                        .zip(&gathered)
                        .filter_map(|((c, d), levels)| match &d.gains[k + 1] {
                            Ok(gain) => Some((levels, levels.unit() / gain, *c)),
                            Err(_) => None,
                        })
                        .collect();
                    *images += items.len();
                    acc.push_levels(&items, &|sun| daylight_level(&levels[k + 1], sun));
                }
                for (k, (acc, images)) in criterion_accumulators.iter_mut().enumerate() {
                    let items: Vec<_> = good
                        .iter()
                        .zip(&gathered)
                        .filter_map(|((c, d), levels)| match &d.gains[k] {
                            Ok(gain) => Some((levels, levels.unit() / gain, *c)),
                            Err(_) => None,
                        })
                        .collect();
                    *images += items.len();
                    acc.push_levels(&items, &|_| 1.0);
                }
            }
            for (c, d) in good {
                match &d.gains[0] {
                    Ok(gain) => used.push(UsedImage {
                        line: c.row.line,
                        file: c.row.file.clone(),
                        time: c.row.time,
                        sun: c.sun,
                        expected: c.expected,
                        gain: *gain,
                        contrast: c.contrast,
                    }),
                    Err(reason) => skipped.push(skip(c.row, reason.clone())),
                }
                give_back(buffers, d.image);
            }
            timing.accumulate_s += t0.elapsed().as_secs_f64();
        };
        let (next, ()) = rayon::join(|| next_batch.map(|nb| decode_batch(nb)), fold);
        pending = next;
        progress((b * batch_size + batch.len()).min(total), total);
    }
    PassOutput {
        accumulator,
        row_accumulators,
        criterion_accumulators,
        used,
        skipped,
        tried: total,
    }
}

/// The whole map of a pass.
struct FinishedMap {
    r: Vec<f32>,
    azimuth: Option<Vec<f32>>,
    constant_profile: usize,
}

/// The map of a pass's sums: r per pixel (NaN on the sky mask), and the azimuths of
/// `any-orientation`.
///
/// # Errors
/// Fewer than 3 images, or a profile that does not vary over them.
fn finish_map(
    pass: &PassOutput,
    options: &LambertianOptions,
    normalisation: &Normalisation,
    index_name: &str,
    describe_counts: &dyn Fn() -> String,
) -> Result<FinishedMap, LambertianError> {
    let used = &pass.used;
    if used.len() < 3 {
        return Err(LambertianError::TooFewImages {
            index: index_name.to_string(),
            count: used.len(),
            detail: format!(
                "{}; {} of them could not be used",
                describe_counts(),
                pass.tried - used.len()
            ),
        });
    }
    let mut constant_profile = 0;
    let (mut r, mut azimuth) = match &pass.accumulator {
        Accumulator::Scalar(a) => {
            if !a.profile_varies() {
                return Err(LambertianError::ConstantProfile {
                    profile: options.profile.name(),
                    count: used.len(),
                    reason: "the same expected value for every image".into(),
                });
            }
            (a.r(), None)
        }
        Accumulator::Fit(a) => {
            if !a.determined() {
                return Err(LambertianError::ConstantProfile {
                    profile: options.profile.name(),
                    count: used.len(),
                    reason: "the sun's hour angles do not determine a sinusoid: use images \
                             spread over the day"
                        .into(),
                });
            }
            let fits = a.fits();
            let level = daylight_model(normalisation);
            let phase_suns: Vec<(SunPosition, f64)> = used
                .iter()
                .filter_map(|u| u.sun)
                .map(|sun| (sun, daylight_level(&level, &sun)))
                .collect();
            let lookup =
                AzimuthLookup::new(&vertical_phase_table(&phase_suns, options.ambient_ratio));
            let azimuth: Vec<f32> = fits
                .par_iter()
                .map(|f| {
                    if f.r.is_finite() {
                        lookup.azimuth_rad(f64::from(f.phase_rad)).to_degrees() as f32
                    } else {
                        f32::NAN
                    }
                })
                .collect();
            (fits.iter().map(|f| f.r).collect(), Some(azimuth))
        }
        Accumulator::Normals(a) => {
            constant_profile = a.constant_profiles();
            (a.r(), None)
        }
    };
    if let Some(mask) = &options.sky_mask {
        for (i, _) in mask.iter().enumerate().filter(|(_, &m)| m) {
            r[i] = f32::NAN;
            if let Some(az) = &mut azimuth {
                az[i] = f32::NAN;
            }
        }
    }
    Ok(FinishedMap {
        r,
        azimuth,
        constant_profile,
    })
}

/// The surface pixels: not in the sky mask, and with a normal for `normals`.
fn surface_mask(options: &LambertianOptions, pixels: usize) -> Vec<bool> {
    (0..pixels)
        .map(|p| {
            !options.sky_mask.as_ref().is_some_and(|m| m[p])
                && match &options.profile {
                    Profile::Normals { normals, .. } => normals[p][0].is_finite(),
                    _ => true,
                }
        })
        .collect()
}

/// A candidate's figures on the rows (`r` NaN off the surface).
fn score_rows(
    normalisation: &Normalisation,
    images: usize,
    r: &[f32],
    threshold: f32,
) -> NormalisationScore {
    let (mut valid, mut above, mut sum) = (0usize, 0usize, 0.0f64);
    for &v in r.iter().filter(|v| v.is_finite()) {
        valid += 1;
        above += usize::from(v >= threshold);
        sum += f64::from(v);
    }
    NormalisationScore {
        normalisation: normalisation.name(),
        reference: normalisation.describe(),
        images,
        valid,
        above_threshold: above,
        mean_r: if valid > 0 {
            sum / valid as f64
        } else {
            f64::NAN
        },
    }
}

/// Leaves out of `clear` the images whose luminance reading disagrees with the clear sky
/// ([`MeterCheck`]); images without a reading or a model value are kept.
fn check_meter<'a>(
    check: &MeterCheck,
    clear: Vec<Candidate<'a>>,
) -> (Vec<Candidate<'a>>, MeterCheckReport) {
    let q = |c: &Candidate| -> Option<f64> {
        let reading = c.row.luminance_cd_m2.filter(|l| *l > 0.0)?;
        let model = sky_luminance_cd_m2(&check.perez, &c.sun?.direction(), &check.element)
            .filter(|l| *l > 0.0)?;
        Some((reading / model).ln())
    };
    let qs: Vec<Option<f64>> = clear.iter().map(q).collect();
    let mut values: Vec<f64> = qs.iter().flatten().copied().collect();
    values.sort_by(f64::total_cmp);
    let median = percentile(&values, 0.5);
    let mut rejected = Vec::new();
    let mut kept = Vec::with_capacity(clear.len());
    for (c, q) in clear.into_iter().zip(qs) {
        match q {
            Some(q) if check.tolerance > 0.0 && (q - median).abs() > check.tolerance => {
                rejected.push((c.row.line, c.row.file.clone(), q - median));
            }
            _ => kept.push(c),
        }
    }
    let report = MeterCheckReport {
        check: check.clone(),
        checked: values.len(),
        median_ratio: median.exp(),
        rejected,
    };
    (kept, report)
}

/// The sky model whose diffuse horizontal illuminance scales the expected profiles, when
/// the normalisation turns grey levels into luminance (a sky reference with a luminance).
fn daylight_model(normalisation: &Normalisation) -> Option<PerezParameters> {
    match normalisation {
        Normalisation::Sky(SkyReference {
            luminance: SkyLuminance::Model { perez, .. },
            ..
        }) => Some(*perez),
        Normalisation::Sky(SkyReference {
            luminance: SkyLuminance::IndexColumn,
            ..
        }) => Some(PerezParameters::CLEAR_SKY),
        _ => None,
    }
}

/// One vertical orientation of [`vertical_phase_table`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhaseEntry {
    /// The wall's outward normal azimuth, clockwise from north, radians.
    pub azimuth_rad: f64,
    /// Phase of the sinusoid fitted to its expected profile, radians.
    pub phase_rad: f64,
    /// Amplitude of that sinusoid.
    pub amplitude: f64,
}

/// The phase that [`SinusoidFit`] finds, over these images, for a Lambertian vertical wall of
/// each azimuth (1° steps): its expected profile `level · (c + max(0, n·l))` (eq. 19 with
/// `c = ambient_ratio`, times each image's daylight level) projected on [1, cos φt, sin φt].
/// Clipping at `n·l = 0` and the daytime window move a wall's fitted phase away from its
/// normal's hour angle (an east wall lit only until late morning fits a sinusoid peaking
/// earlier than its hour angle says), so the map's azimuth band is read from this table
/// rather than from the analytic [`vertical_azimuth_from_hour_angle`]. Empty when the hour
/// angles do not determine a sinusoid; walls the sun never lights (constant profiles) are
/// left out. `suns` holds each image's sun and daylight level.
pub fn vertical_phase_table(suns: &[(SunPosition, f64)], ambient_ratio: f64) -> Vec<PhaseEntry> {
    let mut fit = SinusoidFit::new(360);
    let entries: Vec<(f64, Direction)> = (0..360)
        .map(|a| {
            let az = f64::from(a).to_radians();
            (
                az,
                Direction::surface_normal(std::f64::consts::FRAC_PI_2, az),
            )
        })
        .collect();
    for (sun, level) in suns {
        let l = sun.direction();
        let values: Vec<f32> = entries
            .iter()
            .map(|(_, n)| (level * (ambient_ratio + n.dot(&l).max(0.0))) as f32)
            .collect();
        fit.push_batch(&[(
            ImageSample {
                values: &values,
                scale: 1.0,
            },
            sun.hour_angle_rad,
        )]);
    }
    if !fit.determined() {
        return Vec::new();
    }
    fit.fits()
        .into_iter()
        .zip(entries)
        .filter(|(f, _)| f.amplitude.is_finite())
        .map(|(f, (azimuth_rad, _))| PhaseEntry {
            azimuth_rad,
            phase_rad: f64::from(f.phase_rad),
            amplitude: f64::from(f.amplitude),
        })
        .collect()
}

/// The azimuth (radians, clockwise from north) of the vertical wall of `table` whose fitted
/// phase is nearest `phase_rad`, among the walls with at least a quarter of the largest
/// amplitude (walls the sun barely lights have ill-defined phases). Surfaces lit by the sky
/// alone (north walls) peak at noon like south walls and read as south-facing. NaN for an
/// empty table.
pub fn azimuth_from_phase(table: &[PhaseEntry], phase_rad: f64) -> f64 {
    let max = table.iter().map(|e| e.amplitude).fold(0.0, f64::max);
    table
        .iter()
        .filter(|e| e.amplitude >= 0.25 * max)
        .min_by(|a, b| {
            let da = crate::direction::wrap_pi(phase_rad - a.phase_rad).abs();
            let db = crate::direction::wrap_pi(phase_rad - b.phase_rad).abs();
            da.total_cmp(&db)
        })
        .map_or(f64::NAN, |e| e.azimuth_rad)
}

/// [`azimuth_from_phase`] tabulated on 0.1° steps of phase, for the millions of pixels of a
/// map.
#[derive(Debug, Clone)]
pub struct AzimuthLookup {
    bins: Vec<f64>,
}

impl AzimuthLookup {
    const BINS: usize = 3600;

    /// The lookup of `table`.
    pub fn new(table: &[PhaseEntry]) -> Self {
        let bins = (0..Self::BINS)
            .map(|b| {
                let phase = -std::f64::consts::PI + TAU * (b as f64 + 0.5) / Self::BINS as f64;
                azimuth_from_phase(table, phase)
            })
            .collect();
        Self { bins }
    }

    /// The azimuth for a fitted phase, radians (NaN for an empty table).
    pub fn azimuth_rad(&self, phase_rad: f64) -> f64 {
        let wrapped = crate::direction::wrap_pi(phase_rad) + std::f64::consts::PI;
        let b = (wrapped / TAU * Self::BINS as f64) as usize;
        self.bins[b.min(Self::BINS - 1)]
    }
}

/// The accumulator of a profile.
enum Accumulator {
    Scalar(ScalarPearson),
    Fit(SinusoidFit),
    Normals(NormalsPearson),
}

impl Accumulator {
    /// Zero sums for `pixels` pixels: the whole image, or the comparison's `rows`.
    fn new(profile: &Profile, pixels: usize, rows: Option<&ComparisonRows>) -> Self {
        match profile {
            Profile::Luminance | Profile::SkyModel { .. } | Profile::Sinusoid => {
                Accumulator::Scalar(ScalarPearson::new(pixels))
            }
            Profile::AnyOrientation => Accumulator::Fit(SinusoidFit::new(pixels)),
            Profile::Normals { normals, model } => {
                let normals = match rows {
                    Some(rows) => rows.gather(normals),
                    None => normals.clone(),
                };
                Accumulator::Normals(NormalsPearson::new(normals, *model))
            }
        }
    }

    /// Folds in images with the scale of each and its candidate, the 8-bit ones and the
    /// 16-bit ones apart (a batch of samples has one type).
    fn push_levels(
        &mut self,
        images: &[(&LuminanceLevels, f64, &Candidate<'_>)],
        daylight: &dyn Fn(&SunPosition) -> f64,
    ) {
        let (mut eight, mut eight_of) = (Vec::new(), Vec::new());
        let (mut sixteen, mut sixteen_of) = (Vec::new(), Vec::new());
        for &(levels, scale, candidate) in images {
            match levels {
                LuminanceLevels::Eight { values, .. } => {
                    eight.push(ImageSample { values, scale });
                    eight_of.push(candidate);
                }
                LuminanceLevels::Sixteen(image) => {
                    sixteen.push(ImageSample {
                        values: &image.values,
                        scale,
                    });
                    sixteen_of.push(candidate);
                }
            }
        }
        if !eight.is_empty() {
            self.push_batch(&eight, &eight_of, daylight);
        }
        if !sixteen.is_empty() {
            self.push_batch(&sixteen, &sixteen_of, daylight);
        }
    }

    /// Folds in `samples`, the images of `candidates`; `daylight` is the level of the
    /// expected profiles at a sun position ([`NormalsPearson::push_batch`]).
    fn push_batch<T: Sample>(
        &mut self,
        samples: &[ImageSample<'_, T>],
        candidates: &[&Candidate<'_>],
        daylight: &dyn Fn(&SunPosition) -> f64,
    ) {
        let sun = |c: &Candidate| c.sun.expect("checked: the profile needs the site");
        match self {
            Accumulator::Scalar(a) => {
                // Without a shared value (any-orientation), the sinusoid its candidate
                // normalisations are scored with.
                let items: Vec<_> = samples
                    .iter()
                    .zip(candidates)
                    .map(|(s, c)| (*s, c.expected.unwrap_or_else(|| north_sinusoid(&sun(c)))))
                    .collect();
                a.push_batch(&items);
            }
            Accumulator::Fit(a) => {
                let items: Vec<_> = samples
                    .iter()
                    .zip(candidates)
                    .map(|(s, c)| (*s, sun(c).hour_angle_rad))
                    .collect();
                a.push_batch(&items);
            }
            Accumulator::Normals(a) => {
                let items: Vec<_> = samples
                    .iter()
                    .zip(candidates)
                    .map(|(s, c)| {
                        let sun = sun(c);
                        (*s, sun.direction().to_enu(), daylight(&sun))
                    })
                    .collect();
                a.push_batch(&items);
            }
        }
    }

    /// r per pixel.
    fn r(&self) -> Vec<f32> {
        match self {
            Accumulator::Scalar(a) => a.r(),
            Accumulator::Fit(a) => a.r(),
            Accumulator::Normals(a) => a.r(),
        }
    }
}

/// The image rows the map without normalisation is computed on, to measure the
/// normalisation's effect ([`NormalisationEffect`]): every `step`-th row, `step` =
/// ⌊height / 32⌋ clamped to 1–8, from row ⌊step / 2⌋ — an eighth of the pixels of any image
/// at least 256 rows high (135 rows of a 1080-row image, 259 200 pixels: the mean |Δr| to
/// well within 0.001), every row of a small one.
struct ComparisonRows {
    width: usize,
    rows: Vec<usize>,
    step: u32,
}

impl ComparisonRows {
    fn new(width: u32, height: u32) -> Self {
        let step = (height / 32).clamp(1, 8);
        Self {
            width: width as usize,
            rows: (step / 2..height)
                .step_by(step as usize)
                .map(|y| y as usize)
                .collect(),
            step,
        }
    }

    /// Pixels on the rows.
    fn pixels(&self) -> usize {
        self.rows.len() * self.width
    }

    /// The rows' values of a row-major image.
    fn gather<T: Copy>(&self, image: &[T]) -> Vec<T> {
        let mut out = Vec::with_capacity(self.pixels());
        for &y in &self.rows {
            out.extend_from_slice(&image[y * self.width..(y + 1) * self.width]);
        }
        out
    }

    /// The rows of an image's levels, as an image of their own.
    fn gather_levels(&self, image: &LuminanceLevels) -> LuminanceLevels {
        let height = self.rows.len() as u32;
        match image {
            LuminanceLevels::Eight { width, values, .. } => LuminanceLevels::Eight {
                width: *width,
                height,
                values: self.gather(values),
            },
            LuminanceLevels::Sixteen(image) => LuminanceLevels::Sixteen(LuminanceImage16 {
                width: image.width,
                height,
                values: self.gather(&image.values),
                full_scale: image.full_scale,
            }),
        }
    }

    /// The effect of the normalisation: the map `r` against `raw`, the rows' map without it.
    fn effect(&self, r: &[f32], raw: &[f32], threshold: f32) -> NormalisationEffect {
        let normalised = self.gather(r);
        let (mut compared, mut sum, mut max) = (0usize, 0.0f64, 0.0f64);
        let (mut above, mut above_raw) = (0, 0);
        for (a, b) in normalised.iter().zip(raw) {
            // Sky pixels are NaN in `r`: left out here.
            if a.is_finite() && b.is_finite() {
                let d = f64::from((a - b).abs());
                compared += 1;
                sum += d;
                max = max.max(d);
            }
            above += usize::from(*a >= threshold);
            above_raw += usize::from(a.is_finite() && *b >= threshold);
        }
        NormalisationEffect {
            row_step: self.step,
            pixels_compared: compared,
            mean_abs_delta_r: if compared > 0 {
                sum / compared as f64
            } else {
                f64::NAN
            },
            max_abs_delta_r: max,
            above_threshold_normalised: above,
            above_threshold_unnormalised: above_raw,
        }
    }
}

/// Images folded into the sums per pass over them: each tile of sums is loaded into
/// registers once per batch, so larger batches cost less per image (little beyond 16);
/// ≈ 64 MB of 16-bit images (16 of 1920 × 1080; 32 MB of 8-bit ones), at least twice the
/// threads, at most 64.
fn default_batch_size(pixels: usize) -> usize {
    let by_memory = (64 << 20) / (2 * pixels.max(1));
    by_memory.clamp(2 * rayon::current_num_threads(), 64)
}

fn skip(row: &SeriesRow, reason: String) -> RowNote {
    RowNote {
        line: row.line,
        file: row.file.clone(),
        reason,
    }
}

/// The accepted [`LambertianOptions::threshold`]s: a correlation.
pub const THRESHOLD_RANGE: RangeInclusive<f64> = -1.0..=1.0;
/// The accepted [`LambertianOptions::min_sun_elevation_deg`]s, degrees.
pub const MIN_SUN_ELEVATION_RANGE_DEG: Range<f64> = -90.0..90.0;
/// The accepted [`LambertianOptions::contrast_fraction`]s: (0, 1].
pub const CONTRAST_FRACTION_RANGE: (Bound<f64>, Bound<f64>) =
    (Bound::Excluded(0.0), Bound::Included(1.0));

fn check_options(
    index: &SeriesIndex,
    pixels: usize,
    options: &LambertianOptions,
) -> Result<(), LambertianError> {
    let bad = |m: String| Err(LambertianError::Options(m));
    if pixels == 0 {
        return bad("the camera's image has no pixels".into());
    }
    if !(options.threshold.is_finite() && THRESHOLD_RANGE.contains(&options.threshold)) {
        return bad(format!(
            "threshold {}: must be in [-1, 1]",
            options.threshold
        ));
    }
    if !(options.min_sun_elevation_deg.is_finite()
        && MIN_SUN_ELEVATION_RANGE_DEG.contains(&options.min_sun_elevation_deg))
    {
        return bad(format!(
            "minimum sun elevation {}°: must be in [-90, 90)",
            options.min_sun_elevation_deg
        ));
    }
    if !(options.clear_visibility_m.is_finite() && options.clear_visibility_m > 0.0) {
        return bad(format!(
            "clear-sky visibility {} m: must be > 0",
            options.clear_visibility_m
        ));
    }
    if !(options.contrast_fraction.is_finite()
        && CONTRAST_FRACTION_RANGE.contains(&options.contrast_fraction))
    {
        return bad(format!(
            "contrast fraction {}: must be in (0, 1]",
            options.contrast_fraction
        ));
    }
    if let Some(check) = &options.meter_check {
        if !(check.tolerance.is_finite() && check.tolerance >= 0.0) {
            return bad(format!(
                "luminance check tolerance {}: must be ≥ 0 (0 turns the check off)",
                check.tolerance
            ));
        }
    }
    let index_name = index.source.display().to_string();
    if options.profile == Profile::Luminance && !index.columns.luminance_cd_m2 {
        return Err(LambertianError::MissingColumn {
            index: index_name,
            column: "luminance_cd_m2",
            needed_by: "the luminance profile".into(),
        });
    }
    if options.profile.needs_sun() && options.site.is_none() {
        return bad(format!(
            "the {} profile follows the sun: it needs the camera's latitude and longitude",
            options.profile.name()
        ));
    }
    if let Some(mask) = &options.sky_mask {
        if mask.len() != pixels {
            return bad(format!(
                "the sky mask has {} pixels, the camera's image {pixels}",
                mask.len()
            ));
        }
    }
    if let Profile::Normals { normals, .. } = &options.profile {
        if normals.len() != pixels {
            return bad(format!(
                "the normals map has {} pixels, the camera's image {pixels}",
                normals.len()
            ));
        }
    }
    let normalisations = std::iter::once(&options.normalisation)
        .chain(&options.compare_normalisations)
        .filter_map(|n| match n {
            Normalisation::Sky(reference) => Some(reference),
            _ => None,
        });
    for reference in normalisations {
        if reference.pixels.is_empty() {
            return bad("the sky normalisation needs sky pixels: the sky mask is empty".into());
        }
        if let Some(&p) = reference.pixels.iter().find(|&&p| p as usize >= pixels) {
            return bad(format!(
                "sky reference pixel {p} is outside the {pixels}-pixel image"
            ));
        }
        match &reference.luminance {
            SkyLuminance::Model { directions, .. } => {
                if directions.len() != reference.pixels.len() {
                    return bad(format!(
                        "{} sky directions for {} sky reference pixels",
                        directions.len(),
                        reference.pixels.len()
                    ));
                }
                if options.site.is_none() {
                    return bad(
                        "the sky normalisation with the sky model needs the camera's \
                                latitude and longitude"
                            .into(),
                    );
                }
            }
            SkyLuminance::IndexColumn => {
                if !index.columns.luminance_cd_m2 {
                    return Err(LambertianError::MissingColumn {
                        index: index_name,
                        column: "luminance_cd_m2",
                        needed_by: "the sky normalisation by measured luminance".into(),
                    });
                }
            }
            SkyLuminance::Uniform => {}
        }
    }
    Ok(())
}

/// The gain k̂t an image is divided by.
fn image_gain(
    image: &LuminanceLevels,
    candidate: &Candidate,
    normalisation: &Normalisation,
) -> Result<f64, String> {
    let unit = image.unit();
    match normalisation {
        Normalisation::None => Ok(1.0),
        Normalisation::Median => {
            let step = image.len().div_ceil(MEDIAN_SAMPLES).max(1);
            let mut sample: Vec<u16> = (0..image.len())
                .step_by(step)
                .map(|p| image.level(p))
                .collect();
            let m = median_u16(&mut sample).map_or(0.0, |m| f64::from(m) * unit);
            if m > 1e-6 {
                Ok(m)
            } else {
                Err(format!(
                    "the image's median grey level is {m:.3e}: too dark to normalise"
                ))
            }
        }
        Normalisation::Sky(reference) => {
            let value = |p: u32| f64::from(image.level(p as usize)) * unit;
            let usable = |v: f64| v > 1e-6 && v < f64::from(SATURATED);
            let gain = match &reference.luminance {
                SkyLuminance::Model { directions, perez } => {
                    let sun = candidate
                        .sun
                        .expect("checked: the sky model needs the site")
                        .direction();
                    let mut ratios: Vec<f32> = reference
                        .pixels
                        .iter()
                        .zip(directions)
                        .filter_map(|(&p, dir)| {
                            let v = value(p);
                            let l = sky_luminance_cd_m2(perez, &sun, dir)?;
                            (usable(v) && l > 0.0).then(|| (v / l) as f32)
                        })
                        .collect();
                    if ratios.is_empty() {
                        None
                    } else {
                        Some(f64::from(median(&mut ratios)))
                    }
                }
                SkyLuminance::IndexColumn | SkyLuminance::Uniform => {
                    let mut sky: Vec<f32> = reference
                        .pixels
                        .iter()
                        .map(|&p| value(p))
                        .filter(|&v| usable(v))
                        .map(|v| v as f32)
                        .collect();
                    if sky.is_empty() {
                        None
                    } else {
                        let m = f64::from(median(&mut sky));
                        match reference.luminance {
                            SkyLuminance::IndexColumn => {
                                match candidate.row.luminance_cd_m2.filter(|&l| l > 0.0) {
                                    Some(l) => Some(m / l),
                                    None => {
                                        return Err("no positive luminance_cd_m2 value (the sky \
                                                    normalisation divides by it)"
                                            .into())
                                    }
                                }
                            }
                            _ => Some(m),
                        }
                    }
                }
            };
            match gain {
                Some(g) if g > 0.0 && g.is_finite() => Ok(g),
                _ => Err(format!(
                    "no usable sky pixel: all {} sky reference pixels are saturated or black",
                    reference.pixels.len()
                )),
            }
        }
    }
}

/// Sky-to-ground contrast of an image.
fn contrast(image: &LuminanceLevels, sky: &[u32], ground: &[u32]) -> Result<f64, String> {
    let mut s: Vec<u16> = sky.iter().map(|&p| image.level(p as usize)).collect();
    let mut g: Vec<u16> = ground.iter().map(|&p| image.level(p as usize)).collect();
    let unit = image.unit();
    let sky_median = median_u16(&mut s).map_or(0.0, |m| f64::from(m) * unit);
    let ground_median = median_u16(&mut g).map_or(0.0, |m| f64::from(m) * unit);
    if sky_median > 1e-6 {
        Ok((sky_median - ground_median) / sky_median)
    } else {
        Err("black sky: the sky-to-ground contrast is undefined".into())
    }
}

/// The (upper) median of integer levels; `None` for an empty slice.
fn median_u16(values: &mut [u16]) -> Option<u16> {
    if values.is_empty() {
        return None;
    }
    let mid = values.len() / 2;
    Some(*values.select_nth_unstable(mid).1)
}

/// The median (upper median for an even count); NaN for an empty slice.
fn median(values: &mut [f32]) -> f32 {
    if values.is_empty() {
        return f32::NAN;
    }
    let mid = values.len() / 2;
    *values.select_nth_unstable_by(mid, f32::total_cmp).1
}

/// Linear-interpolated percentile of sorted values; NaN when empty.
fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = q * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lambertian_profiles::pearson_r;
    use crate::series::SeriesIndex;
    use crate::time::parse_time;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::{FRAC_PI_2, PI};
    use std::path::Path;

    #[test]
    fn streaming_pearson_equals_the_direct_formula() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let (pixels, images) = (9000, 57);
        let ys: Vec<f64> = (0..images)
            .map(|_| rng.random_range(100.0..9000.0))
            .collect();
        let series: Vec<Vec<f32>> = (0..images)
            .map(|t| {
                (0..pixels)
                    .map(|p| {
                        // 8-bit-like values around 200 with a weak link to y for some pixels.
                        let link = (p % 7) as f64 * 1e-3;
                        (200.0 + link * ys[t] + rng.random_range(-2.0..2.0)).round() as f32
                    })
                    .collect()
            })
            .collect();
        // Uneven batches, raw and × 0.5.
        let [mut acc, mut halved] = [ScalarPearson::new(pixels), ScalarPearson::new(pixels)];
        let mut t = 0;
        for size in [1, 5, 13, 38] {
            for (acc, scale) in [(&mut acc, 1.0), (&mut halved, 0.5)] {
                let batch: Vec<_> = (t..t + size)
                    .map(|i| {
                        let sample = ImageSample {
                            values: &series[i][..],
                            scale,
                        };
                        (sample, ys[i])
                    })
                    .collect();
                acc.push_batch(&batch);
            }
            t += size;
        }
        assert_eq!(acc.count(), images);
        let (r0, r1) = (acc.r(), halved.r());
        let mut worst = 0.0f64;
        for p in 0..pixels {
            let x: Vec<f64> = series.iter().map(|s| f64::from(s[p])).collect();
            let direct = pearson_r(&x, &ys).unwrap();
            worst = worst.max((f64::from(r0[p]) - direct).abs());
            assert!((r0[p] - r1[p]).abs() < 1e-6);
        }
        // f32 output: 1e-6 covers its rounding.
        assert!(worst < 1e-6, "largest difference {worst:e}");
        // A constant pixel and a constant profile give NaN.
        let flat = vec![7.0f32; 3];
        let mut acc = ScalarPearson::new(3);
        for y in [1.0, 2.0, 4.0] {
            acc.push_batch(&[(
                ImageSample {
                    values: &flat,
                    scale: 1.0,
                },
                y,
            )]);
        }
        assert!(acc.r().iter().all(|r| r.is_nan()));
        assert!(acc.profile_varies());
    }

    #[test]
    fn tile_sums_match_the_two_pass_formula_in_f64() {
        // 16-bit levels around 50 000 varying by a few hundred, a first image 5000 levels
        // brighter than the rest (the shift K is then far from the mean), a partial last
        // tile and uneven batches: r from the streamed sums, before rounding to f32, is the
        // two-pass r to 1e-12, with scales varying from image to image and with one scale.
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let (pixels, images) = (4099, 200);
        let values: Vec<Vec<u16>> = (0..images)
            .map(|t| {
                let first = if t == 0 { 5000 } else { 0 };
                (0..pixels)
                    .map(|p| {
                        (50_000 + (p * 37 + t * 11) % 400 + first) as u16 + rng.random_range(0..300)
                    })
                    .collect()
            })
            .collect();
        let ys: Vec<f64> = (0..images)
            .map(|t| 1000.0 + (t as f64 * 0.05).sin() * 3.0 + rng.random_range(-0.5..0.5))
            .collect();
        let scales: Vec<[f64; 2]> = (0..images)
            .map(|_| [rng.random_range(0.3..2.0) / 65535.0, 1.0 / 65535.0])
            .collect();
        let mut accs = [ScalarPearson::new(pixels), ScalarPearson::new(pixels)];
        let mut t = 0;
        for size in [1, 7, 16, 64, 112] {
            for (mode, acc) in accs.iter_mut().enumerate() {
                let batch: Vec<_> = (t..t + size)
                    .map(|i| {
                        let sample = ImageSample {
                            values: &values[i][..],
                            scale: scales[i][mode],
                        };
                        (sample, ys[i])
                    })
                    .collect();
                acc.push_batch(&batch);
            }
            t += size;
        }
        let n = images as f64;
        for (mode, acc) in accs.iter().enumerate() {
            assert_eq!(acc.count(), images);
            let r = acc
                .sums
                .map_pixels(|s, _| pearson_from_sums(n, s[0], s[1], s[2], acc.sy, acc.syy));
            for (p, r) in r.iter().enumerate() {
                let x: Vec<f64> = (0..images)
                    .map(|t| f64::from(values[t][p]) * scales[t][mode])
                    .collect();
                let direct = pearson_r(&x, &ys).unwrap();
                assert!(
                    (r - direct).abs() < 1e-12,
                    "mode {mode} pixel {p}: {r} vs {direct}"
                );
            }
        }
    }

    #[test]
    fn vertical_azimuths_invert_the_equatorial_rotation() {
        for lat_deg in [48.77f64, 12.0, -33.9, 65.0] {
            let lat = lat_deg.to_radians();
            for az_deg in (0..360).step_by(15) {
                let normal = Direction::surface_normal(FRAC_PI_2, f64::from(az_deg).to_radians());
                let h = normal.to_equatorial(lat).hour_angle_rad;
                let back = vertical_azimuth_from_hour_angle(h, lat).to_degrees();
                let err = (back - f64::from(az_deg) + 540.0).rem_euclid(360.0) - 180.0;
                assert!(err.abs() < 1e-9, "lat {lat_deg} az {az_deg}: {back}");
            }
        }
        // South wall at noon, east wall in the morning (northern hemisphere).
        let lat = 48f64.to_radians();
        assert!((vertical_azimuth_from_hour_angle(0.0, lat) - PI).abs() < 1e-12);
        assert!((vertical_azimuth_from_hour_angle(-FRAC_PI_2, lat) - FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn any_orientation_recovers_phase_and_azimuth() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let lat = 46.5f64.to_radians();
        // Three vertical walls: east-south-east (110°), south (180°), west-south-west (250°);
        // and a noise pixel.
        let walls = [110.0f64, 180.0, 250.0];
        let hs: Vec<f64> = (0..60).map(|i| -1.3 + 2.6 * f64::from(i) / 59.0).collect();
        let mut fit = SinusoidFit::new(4);
        for &h in &hs {
            let gain = rng.random_range(0.5..2.0);
            let mut x: Vec<f32> = walls
                .iter()
                .map(|&az| {
                    let n = Direction::surface_normal(FRAC_PI_2, az.to_radians());
                    let hn = n.to_equatorial(lat).hour_angle_rad;
                    (0.3 + 0.2 * (h - hn).cos() + rng.random_range(-0.002..0.002)) as f32
                })
                .collect();
            x.push(rng.random_range(0.2..0.8));
            // The gain is divided out exactly by the scale.
            let scaled: Vec<f32> = x.iter().map(|v| v * gain as f32).collect();
            fit.push_batch(&[(
                ImageSample {
                    values: &scaled,
                    scale: 1.0 / gain,
                },
                h,
            )]);
        }
        let fits = fit.fits();
        for (k, &az) in walls.iter().enumerate() {
            let f = fits[k];
            assert!(f.r > 0.99, "{az}: R = {}", f.r);
            assert!((f.amplitude - 0.2).abs() < 0.01, "{}", f.amplitude);
            let back = vertical_azimuth_from_hour_angle(f64::from(f.phase_rad), lat).to_degrees();
            assert!((back - az).abs() < 1.0, "{az}: {back}");
        }
        assert!(fits[3].r < 0.6, "noise R = {}", fits[3].r);
    }

    #[test]
    fn the_phase_table_reads_clipped_wall_profiles_back_to_their_azimuth() {
        // Walls of every lit orientation under eq. 19 (clipped at n·l = 0) over two October
        // days at 46.5° N, 8:00–16:00 UTC: the analytic inverse of the fitted phase is off by
        // tens of degrees for east and west walls; the table is not.
        let site = Site::new(46.5, 3.0, 100.0).unwrap();
        let mut suns = Vec::new();
        for day in [10, 11] {
            for k in 0..17 {
                let t = parse_time(&format!(
                    "2024-10-{day}T{:02}:{:02}:00Z",
                    8 + k / 2,
                    30 * (k % 2)
                ))
                .unwrap();
                suns.push(sun_position(&site, &t, &SunOptions::default()).unwrap());
            }
        }
        let with_level: Vec<(SunPosition, f64)> = suns.iter().map(|s| (*s, 1.0)).collect();
        let table = vertical_phase_table(&with_level, 0.2);
        assert!(table.len() > 200 && table.len() < 360, "{}", table.len()); // walls the sun never lights are left out
        let walls: Vec<f64> = (0..9).map(|k| 100.0 + 20.0 * f64::from(k)).collect();
        let mut fit = SinusoidFit::new(walls.len());
        for sun in &suns {
            let x: Vec<f32> = walls
                .iter()
                .map(|az| {
                    let n = Direction::surface_normal(FRAC_PI_2, az.to_radians());
                    (0.3 * (0.2 + n.dot(&sun.direction()).max(0.0))) as f32
                })
                .collect();
            fit.push_batch(&[(
                ImageSample {
                    values: &x,
                    scale: 1.0,
                },
                sun.hour_angle_rad,
            )]);
        }
        let lookup = AzimuthLookup::new(&table);
        let mut analytic_worst = 0.0f64;
        for (f, az) in fit.fits().iter().zip(&walls) {
            let phase = f64::from(f.phase_rad);
            let back = azimuth_from_phase(&table, phase).to_degrees();
            assert!((back - az).abs() <= 1.5, "{az}: table gives {back}");
            let tabulated = lookup.azimuth_rad(phase).to_degrees();
            assert!(
                (tabulated - az).abs() <= 2.0,
                "{az}: lookup gives {tabulated}"
            );
            let analytic =
                vertical_azimuth_from_hour_angle(phase, site.latitude_rad()).to_degrees();
            analytic_worst = analytic_worst.max((analytic - az).abs());
        }
        assert!(analytic_worst > 10.0, "{analytic_worst}");
        assert!(azimuth_from_phase(&[], 0.0).is_nan());
    }

    /// Writes a small series: pixel 0 is Lambertian-like (∝ the luminance column), pixel 1
    /// noise, pixels 2–3 sky; every image has a random gain.
    fn gain_series(dir: &Path, n: usize) -> (SeriesIndex, Vec<f64>) {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut csv = String::from("file,time,luminance_cd_m2\n");
        let mut luminances = Vec::new();
        for t in 0..n {
            let l = 2000.0 + 3000.0 * (t as f64 / n as f64 * PI).sin();
            let gain = rng.random_range(0.3..1.0) / 5000.0;
            let noise: f64 = rng.random_range(0.0..1.0);
            let px = [0.7 * l * gain, noise * 0.8, l * gain, l * gain * 1.0001];
            let img: Vec<u16> = px.iter().map(|v| (v * 65535.0).round() as u16).collect();
            let name = format!("i{t:02}.png");
            image::ImageBuffer::<image::Luma<u16>, _>::from_raw(2, 2, img)
                .unwrap()
                .save(dir.join(&name))
                .unwrap();
            csv.push_str(&format!("{name},2024-03-20T{:02}:00:00Z,{l}\n", 8 + t % 8));
            luminances.push(l);
        }
        std::fs::write(dir.join("index.csv"), csv).unwrap();
        (
            SeriesIndex::read(&dir.join("index.csv"), dir).unwrap(),
            luminances,
        )
    }

    #[test]
    fn comparison_rows_are_every_few_rows_from_the_middle_of_the_first_step() {
        for ((w, h), step, count, first) in [
            ((1920, 1080), 8, 135, 4),
            ((640, 360), 8, 45, 4),
            ((426, 240), 7, 34, 3),
            ((64, 70), 2, 35, 1),
            ((2, 2), 1, 2, 0),
        ] {
            let rows = ComparisonRows::new(w, h);
            assert_eq!(
                (rows.step, rows.rows.len(), rows.rows[0]),
                (step, count, first),
                "{w}×{h}"
            );
            assert_eq!(rows.pixels(), count * w as usize);
            assert!(rows.rows.windows(2).all(|p| p[1] - p[0] == step as usize));
            assert!(*rows.rows.last().unwrap() < h as usize);
        }
    }

    /// The map without normalisation computed on every other row of a 70-row series is the
    /// `--normalise none` map on those rows, and the effect compares it with the normalised
    /// map there.
    #[test]
    fn the_normalisation_effect_is_the_unnormalised_map_on_the_compared_rows() {
        let dir = tempfile::tempdir().unwrap();
        let (w, h) = (6u32, 70u32);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut csv = String::from("file,time\n");
        for t in 0..30 {
            let light = 0.5 + 0.4 * (t as f64 / 29.0 * PI).sin();
            let gain = rng.random_range(0.5..1.0);
            let img: Vec<u8> = (0..w * h)
                .map(|p| {
                    // Row 0 is sky; column 0 follows the light, the others are noisy.
                    let v = if p < w {
                        0.9
                    } else if p % w == 0 {
                        0.3 * light
                    } else {
                        0.1 + 0.6 * rng.random_range(0.0..1.0) * light
                    };
                    (v * gain * 255.0).round() as u8
                })
                .collect();
            let name = format!("i{t:02}.png");
            image::GrayImage::from_raw(w, h, img)
                .unwrap()
                .save(dir.path().join(&name))
                .unwrap();
            csv.push_str(&format!(
                "{name},2024-03-20T{:02}:{:02}:00Z\n",
                7 + t / 3,
                t % 3 * 20
            ));
        }
        std::fs::write(dir.path().join("index.csv"), &csv).unwrap();
        let index = SeriesIndex::read(&dir.path().join("index.csv"), dir.path()).unwrap();
        let mut options = LambertianOptions::new(Profile::Sinusoid);
        options.site = Some(Site::new(48.77, 2.01, 100.0).unwrap());
        options.clear_sky = ClearSkyRule::All;
        let sky: Vec<bool> = (0..w * h).map(|p| p < w).collect();
        options.sky_mask = Some(sky.clone());
        options.normalisation = Normalisation::Sky(SkyReference {
            pixels: sample_pixels(&sky, 100),
            luminance: SkyLuminance::Uniform,
        });
        let normalised = lambertian_map(&index, w, h, &options, &mut |_, _, _| {}).unwrap();
        options.normalisation = Normalisation::None;
        let raw = lambertian_map(&index, w, h, &options, &mut |_, _, _| {}).unwrap();
        assert!(raw.report.normalisation_effect.is_none());
        let effect = normalised.report.normalisation_effect.unwrap();
        let rows = ComparisonRows::new(w, h);
        assert_eq!(effect.row_step, 2);
        let (a, b) = (rows.gather(&normalised.map.r), rows.gather(&raw.map.r));
        let pairs: Vec<(f32, f32)> = a
            .into_iter()
            .zip(b)
            .filter(|(a, b)| a.is_finite() && b.is_finite())
            .collect();
        assert_eq!(effect.pixels_compared, pairs.len());
        assert_eq!(
            pairs.len(),
            35 * w as usize,
            "row 0, the sky, is not sampled"
        );
        let mean = pairs
            .iter()
            .map(|(a, b)| f64::from((a - b).abs()))
            .sum::<f64>()
            / pairs.len() as f64;
        assert!(
            (effect.mean_abs_delta_r - mean).abs() < 1e-6,
            "{effect:?} vs {mean}"
        );
        let above = |v: &[(f32, f32)], raw: bool| {
            v.iter()
                .filter(|(a, b)| if raw { *b } else { *a } >= 0.9)
                .count()
        };
        assert_eq!(effect.above_threshold_normalised, above(&pairs, false));
        assert_eq!(effect.above_threshold_unnormalised, above(&pairs, true));
        // The sky divides the gain out: column 0 correlates once normalised.
        assert!(effect.above_threshold_normalised >= 30, "{effect:?}");
        assert!(effect.above_threshold_unnormalised < effect.above_threshold_normalised);
    }

    /// A camera exposed on a bright sky (issue 14, as the validation series of site B): 16 ×
    /// 64 pixels, the top 8 rows sky of luminance S = 1.5 (1 + 0.2 cos H), H the sun's hour
    /// angle, and below them, on three columns in four (on none without `lambertian`),
    /// Lambertian surfaces of albedo 0.2–0.5 lit by E = 0.3 + cos H, the other pixels lit by
    /// E too but with an albedo drawn anew in each image (0.1–0.5, a car park). Each image
    /// is exposed so that the sky reaches 235 of 255 — the gain
    /// follows the sky, not the scene, so the grey levels keep most of the day's change of
    /// light, which dividing by the image's median (a surface pixel) takes out — with 0.5
    /// grey levels of noise, in 8 bits. Returns the index, the surface pixels and the sky.
    fn sky_exposed_series(dir: &Path, lambertian: bool) -> (SeriesIndex, Vec<bool>, Vec<bool>) {
        let (w, h) = (16u32, 64u32);
        let site = Site::new(48.77, 2.01, 100.0).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(14);
        let sky: Vec<bool> = (0..w * h).map(|p| p < 8 * w).collect();
        let surface: Vec<bool> = (0..w * h)
            .map(|p| lambertian && !sky[p as usize] && p % 4 != 3)
            .collect();
        let albedo: Vec<f64> = (0..w * h).map(|_| rng.random_range(0.2..0.5)).collect();
        let mut csv = String::from("file,time\n");
        for day in 0..3 {
            for k in 0..14 {
                let minutes = 7 * 60 + k * 40;
                let time = format!(
                    "2024-03-{:02}T{:02}:{:02}:00Z",
                    18 + day,
                    minutes / 60,
                    minutes % 60
                );
                let sun = sun_position(&site, &parse_time(&time).unwrap(), &SunOptions::default())
                    .unwrap();
                let c = sun.hour_angle_rad.cos();
                let (s_sky, e) = (1.5 * (1.0 + 0.2 * c), 0.3 + c);
                let img: Vec<u8> = (0..(w * h) as usize)
                    .map(|p| {
                        let l = if sky[p] {
                            s_sky
                        } else if surface[p] {
                            albedo[p] * e
                        } else {
                            rng.random_range(0.1..0.5) * e
                        };
                        let grey = 235.0 * l / s_sky + 0.5 * (rng.random_range(0.0..1.0) - 0.5);
                        grey.round().clamp(0.0, 255.0) as u8
                    })
                    .collect();
                let name = format!("d{day}_{k:02}.png");
                image::GrayImage::from_raw(w, h, img)
                    .unwrap()
                    .save(dir.join(&name))
                    .unwrap();
                csv.push_str(&format!("{name},{time}\n"));
            }
        }
        std::fs::write(dir.join("index.csv"), csv).unwrap();
        let index = SeriesIndex::read(&dir.join("index.csv"), dir).unwrap();
        (index, surface, sky)
    }

    fn sky_exposed_options() -> LambertianOptions {
        let mut options = LambertianOptions::new(Profile::Sinusoid);
        options.site = Some(Site::new(48.77, 2.01, 100.0).unwrap());
        options.clear_sky = ClearSkyRule::All;
        options.min_sun_elevation_deg = -90.0;
        options
    }

    /// Precision and recall of `r ≥ 0.9` against the surface pixels.
    fn scores(r: &[f32], surface: &[bool]) -> (f64, f64) {
        let found = r.iter().zip(surface).filter(|(v, _)| **v >= 0.9);
        let (hits, right) = found.fold((0, 0), |(n, t), (_, &s)| (n + 1, t + usize::from(s)));
        let relevant = surface.iter().filter(|&&s| s).count();
        (
            right as f64 / hits.max(1) as f64,
            right as f64 / relevant.max(1) as f64,
        )
    }

    /// Issue 14: on a camera exposed on the sky, the median normalisation leaves the map all
    /// but empty; chosen from the data, the normalisation is none, the map computed again
    /// with it (the first pass had the median) is the `none` map bit for bit, and it finds
    /// the surfaces. Given, the median is kept, the comparison says none would win, and the
    /// nearly empty map warns.
    #[test]
    fn issue_14_auto_normalisation_keeps_the_light_a_sky_exposed_camera_records() {
        let dir = tempfile::tempdir().unwrap();
        let (index, surface, sky) = sky_exposed_series(dir.path(), true);
        let (w, h) = (16, 64);
        let mut options = sky_exposed_options();
        options.normalisation = Normalisation::Median;
        options.compare_normalisations = vec![Normalisation::None];
        options.choose_normalisation = true;
        let auto = lambertian_map(&index, w, h, &options, &mut |_, _, _| {}).unwrap();
        let report = &auto.report;
        let c = report.normalisation_comparison.as_ref().unwrap();
        assert_eq!(report.normalisation, "none", "{c:?}");
        assert_eq!((c.best, c.chosen, c.chosen_from_data), (Some(1), 1, true));
        assert_eq!(c.row_step, 2);
        assert_eq!(
            c.surface_pixels,
            32 * w as usize,
            "every other row, no sky mask"
        );
        let (median, none) = (&c.candidates[0], &c.candidates[1]);
        assert_eq!(
            (median.normalisation, none.normalisation),
            ("median", "none")
        );
        assert_eq!((median.images, none.images), (42, 42));
        assert!(
            median.fraction_above_threshold(c.surface_pixels) < 0.1
                && none.fraction_above_threshold(c.surface_pixels) > 0.6,
            "{c:?}"
        );
        assert_eq!(report.timing.correlation_passes, 2);
        assert_eq!(report.timing.images_decoded, 84);
        assert!(report.images.iter().all(|i| i.gain == 1.0));
        assert!(
            !report.nearly_empty && report.warnings.is_empty(),
            "{report:?}"
        );
        let (precision, recall) = scores(&auto.map.r, &surface);
        assert!(precision > 0.99 && recall > 0.95, "{precision} {recall}");
        // The map without normalisation computed directly.
        let mut none_options = sky_exposed_options();
        none_options.normalisation = Normalisation::None;
        none_options.compare_normalisations.clear();
        let direct = lambertian_map(&index, w, h, &none_options, &mut |_, _, _| {}).unwrap();
        assert!(direct.report.normalisation_comparison.is_none());
        assert_eq!(direct.report.timing.correlation_passes, 1);
        assert!(auto
            .map
            .r
            .iter()
            .zip(&direct.map.r)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
        // Its rows are the candidate's figures.
        let rows = ComparisonRows::new(w, h);
        let on_rows = score_rows(&Normalisation::None, 42, &rows.gather(&direct.map.r), 0.9);
        assert_eq!(on_rows, *none);

        // The median given: kept, with the comparison and the warning.
        options.choose_normalisation = false;
        let given = lambertian_map(&index, w, h, &options, &mut |_, _, _| {}).unwrap();
        let c = given.report.normalisation_comparison.as_ref().unwrap();
        assert_eq!(given.report.normalisation, "median");
        assert_eq!((c.best, c.chosen, c.chosen_from_data), (Some(1), 0, false));
        assert_eq!(given.report.timing.correlation_passes, 1);
        assert!(given.report.nearly_empty, "{:?}", given.report);
        let warning = given.report.warnings.join("\n");
        assert!(
            warning.contains("fewer than 3 %") && warning.contains("none "),
            "{warning}"
        );
        let effect = given.report.normalisation_effect.unwrap();
        assert!(effect.above_threshold_unnormalised > 10 * effect.above_threshold_normalised);

        // With the sky mask, the sky is a candidate too: the gain it estimates is the
        // camera's, constant here (the sky is at 235 in every image), so the sky and none
        // give the same map; on the tie the first pass's, the sky, is kept, in one pass.
        let mut options = sky_exposed_options();
        options.sky_mask = Some(sky.clone());
        options.normalisation = Normalisation::Sky(SkyReference {
            pixels: sample_pixels(&sky, 64),
            luminance: SkyLuminance::Uniform,
        });
        options.compare_normalisations = vec![Normalisation::None, Normalisation::Median];
        options.choose_normalisation = true;
        let masked = lambertian_map(&index, w, h, &options, &mut |_, _, _| {}).unwrap();
        let c = masked.report.normalisation_comparison.as_ref().unwrap();
        assert_eq!(masked.report.normalisation, "sky", "{c:?}");
        assert_eq!(
            c.candidates[0].above_threshold,
            c.candidates[1].above_threshold
        );
        assert_eq!((c.best, c.chosen), (Some(0), 0));
        assert_eq!(
            c.surface_pixels,
            28 * w as usize,
            "every other row below the sky"
        );
        assert_eq!(masked.report.timing.correlation_passes, 1);
        let (precision, recall) = scores(&masked.map.r, &surface);
        assert!(precision > 0.99 && recall > 0.95, "{precision} {recall}");
        assert_eq!(masked.report.surface_pixels, 56 * w as usize);
    }

    /// Issue 14: a series with no Lambertian pixel cannot give a map silently — whatever the
    /// normalisation chosen, the report warns that fewer than 3 % of the surface pixels
    /// reach the threshold.
    #[test]
    fn issue_14_a_map_without_lambertian_pixels_warns() {
        let dir = tempfile::tempdir().unwrap();
        let (index, _, sky) = sky_exposed_series(dir.path(), false);
        let mut options = sky_exposed_options();
        options.sky_mask = Some(sky);
        options.normalisation = Normalisation::None;
        options.compare_normalisations = vec![Normalisation::Median];
        options.choose_normalisation = true;
        let result = lambertian_map(&index, 16, 64, &options, &mut |_, _, _| {}).unwrap();
        let report = &result.report;
        assert!(report.nearly_empty, "{report:?}");
        assert!(report.fraction_above_threshold() < MIN_FRACTION_ABOVE_THRESHOLD);
        assert_eq!(report.surface_pixels, 56 * 16);
        assert_eq!(report.warnings.len(), 1, "{:?}", report.warnings);
        let w = &report.warnings[0];
        assert!(
            w.contains("of 896 surface pixels") && w.contains("fewer than 3 %"),
            "{w}"
        );
        let c = report.normalisation_comparison.as_ref().unwrap();
        for s in &c.candidates {
            assert!(
                s.fraction_above_threshold(c.surface_pixels) < MIN_FRACTION_ABOVE_THRESHOLD,
                "{c:?}"
            );
        }
    }

    /// A meter reading 5 × the clear-sky model (its calibration, divided out by the median)
    /// with one image 30 % brighter (a cloud on its element): the check leaves that image
    /// out and the pixel lit by the clear sky correlates perfectly; without the check the
    /// cloud costs the pixel its correlation.
    #[test]
    fn the_luminance_check_leaves_out_a_cloud_on_the_meter() {
        let dir = tempfile::tempdir().unwrap();
        let site = Site::new(48.77, 2.01, 100.0).unwrap();
        let element = crate::PAPER_SKY_ELEMENT;
        let perez = PerezParameters::CLEAR_SKY;
        let mut csv = String::from("file,time,luminance_cd_m2\n");
        for t in 0..16 {
            let time = format!("2024-03-20T{:02}:{:02}:00Z", 7 + t / 2, t % 2 * 30);
            let sun =
                sun_position(&site, &parse_time(&time).unwrap(), &SunOptions::default()).unwrap();
            let model = sky_luminance_cd_m2(&perez, &sun.direction(), &element).unwrap();
            let cloud = if t == 7 { 1.3 } else { 1.0 };
            let lit = (model / 4000.0 * 65535.0).round() as u16;
            let img = vec![lit, 30_000 + 500 * (t % 3) as u16];
            let name = format!("i{t:02}.png");
            image::ImageBuffer::<image::Luma<u16>, _>::from_raw(2, 1, img)
                .unwrap()
                .save(dir.path().join(&name))
                .unwrap();
            csv.push_str(&format!("{name},{time},{}\n", 5.0 * model * cloud));
        }
        std::fs::write(dir.path().join("index.csv"), csv).unwrap();
        let index = SeriesIndex::read(&dir.path().join("index.csv"), dir.path()).unwrap();
        let mut options = LambertianOptions::new(Profile::Luminance);
        options.site = Some(site);
        options.normalisation = Normalisation::None;
        options.clear_sky = ClearSkyRule::All;
        options.meter_check = Some(MeterCheck {
            element,
            perez,
            tolerance: MeterCheck::DEFAULT_TOLERANCE,
        });
        let checked = lambertian_map(&index, 2, 1, &options, &mut |_, _, _| {}).unwrap();
        let report = checked.report.meter_check.as_ref().unwrap();
        assert_eq!(report.checked, 16);
        assert!((report.median_ratio - 5.0).abs() < 1e-9, "{report:?}");
        assert_eq!(report.rejected.len(), 1, "{report:?}");
        let (line, file, dq) = &report.rejected[0];
        assert_eq!((*line, file.as_str()), (9, "i07.png"));
        assert!((dq - 1.3f64.ln()).abs() < 1e-9);
        assert_eq!(checked.report.images.len(), 15);
        assert!(checked.map.r[0] > 0.9999, "r = {}", checked.map.r[0]);

        options.meter_check.as_mut().unwrap().tolerance = 0.0;
        let unchecked = lambertian_map(&index, 2, 1, &options, &mut |_, _, _| {}).unwrap();
        assert!(unchecked
            .report
            .meter_check
            .as_ref()
            .unwrap()
            .rejected
            .is_empty());
        assert_eq!(unchecked.report.images.len(), 16);
        assert!(unchecked.map.r[0] < 0.99, "r = {}", unchecked.map.r[0]);

        options.meter_check.as_mut().unwrap().tolerance = f64::NAN;
        let e = lambertian_map(&index, 2, 1, &options, &mut |_, _, _| {}).unwrap_err();
        assert!(e.to_string().contains("tolerance NaN"), "{e}");
    }

    /// A series mixing 8-bit and 16-bit images (8-bit level v written as 257 v) gives the
    /// map of the same series in 8 bits: the two kinds are folded apart into the same sums.
    #[test]
    fn eight_and_sixteen_bit_images_mix_in_one_series() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let frames: Vec<(String, Vec<u8>)> = (0..24)
            .map(|t| {
                let time = format!("2024-03-20T{:02}:{:02}:00Z", 7 + t / 2, t % 2 * 30);
                let light = (f64::from(t) / 23.0 * PI).sin();
                let px = (0..16)
                    .map(|p| {
                        let follows = f64::from(p % 3) * 0.3;
                        (40.0 + 150.0 * follows * light + rng.random_range(0.0..20.0)) as u8
                    })
                    .collect();
                (time, px)
            })
            .collect();
        let mut maps = Vec::new();
        for mixed in [false, true] {
            let dir = tempfile::tempdir().unwrap();
            let mut csv = String::from("file,time\n");
            for (t, (time, px)) in frames.iter().enumerate() {
                let name = format!("i{t:02}.png");
                let path = dir.path().join(&name);
                if mixed && t % 2 == 1 {
                    let wide: Vec<u16> = px.iter().map(|&v| 257 * u16::from(v)).collect();
                    image::ImageBuffer::<image::Luma<u16>, _>::from_raw(4, 4, wide)
                        .unwrap()
                        .save(&path)
                        .unwrap();
                } else {
                    image::GrayImage::from_raw(4, 4, px.clone())
                        .unwrap()
                        .save(&path)
                        .unwrap();
                }
                csv.push_str(&format!("{name},{time}\n"));
            }
            std::fs::write(dir.path().join("index.csv"), csv).unwrap();
            let index = SeriesIndex::read(&dir.path().join("index.csv"), dir.path()).unwrap();
            let mut options = LambertianOptions::new(Profile::Sinusoid);
            options.site = Some(Site::new(48.77, 2.01, 100.0).unwrap());
            options.clear_sky = ClearSkyRule::All;
            options.min_sun_elevation_deg = -90.0;
            // Batches of 5: the kinds alternate within each.
            options.batch_size = 5;
            let result = lambertian_map(&index, 4, 4, &options, &mut |_, _, _| {}).unwrap();
            assert_eq!(result.report.images.len(), 24);
            maps.push(result.map.r);
        }
        for (a, b) in maps[0].iter().zip(&maps[1]) {
            assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        }
        // The pixels that follow the light correlate (not a trivially equal pair of maps).
        assert!(
            maps[0].iter().skip(2).step_by(3).all(|r| *r > 0.5),
            "{:?}",
            maps[0]
        );
    }

    #[test]
    fn sky_normalisation_removes_a_per_image_gain_for_the_luminance_profile() {
        let dir = tempfile::tempdir().unwrap();
        let (index, _) = gain_series(dir.path(), 24);
        let mut options = LambertianOptions::new(Profile::Luminance);
        options.normalisation = Normalisation::Sky(SkyReference {
            pixels: vec![2, 3],
            luminance: SkyLuminance::IndexColumn,
        });
        options.sky_mask = Some(vec![false, false, true, true]);
        options.clear_sky = ClearSkyRule::All;
        let result = lambertian_map(&index, 2, 2, &options, &mut |_, _, _| {}).unwrap();
        let r = &result.map.r;
        // 16-bit quantisation only: r = 1 to 1e-4.
        assert!(r[0] > 0.9999, "normalised r = {}", r[0]);
        assert!(r[1].abs() < 0.6);
        assert!(r[2].is_nan() && r[3].is_nan(), "sky pixels get no value");
        // Two rows: both compared, and the gain hides the correlation without the
        // normalisation.
        let effect = result.report.normalisation_effect.unwrap();
        assert_eq!(effect.row_step, 1);
        assert_eq!(effect.pixels_compared, 2);
        assert_eq!(effect.above_threshold_normalised, 1);
        assert_eq!(effect.above_threshold_unnormalised, 0);
        assert!(effect.mean_abs_delta_r > 0.05);
        // Every image's gain: (median sky grey) / luminance, the simulated gain to 1e-4.
        assert_eq!(result.report.images.len(), 24);
        assert_eq!(
            result.report.clear_sky,
            ClearSkyMethod::All { by_default: false }
        );
    }

    #[test]
    fn bad_rows_are_reported_and_skipped() {
        let dir = tempfile::tempdir().unwrap();
        let (_, _) = gain_series(dir.path(), 12);
        let mut csv = std::fs::read_to_string(dir.path().join("index.csv")).unwrap();
        std::fs::write(dir.path().join("corrupt.png"), b"\x89PNG broken").unwrap();
        image::GrayImage::new(3, 3)
            .save(dir.path().join("big.png"))
            .unwrap();
        csv.push_str("corrupt.png,2024-03-20T10:30:00Z,3000\n"); // line 14
        csv.push_str("big.png,2024-03-20T10:40:00Z,3000\n"); // line 15
        csv.push_str("gone.png,2024-03-20T10:50:00Z,3000\n"); // line 16
        csv.push_str("i00.png,2024-03-20T10:50:00,3000\n"); // line 17
                                                            // Copies: an index naming a file twice skips the second row.
        for (from, to) in [("i01.png", "again1.png"), ("i02.png", "again2.png")] {
            std::fs::copy(dir.path().join(from), dir.path().join(to)).unwrap();
        }
        csv.push_str("again1.png,2024-03-20T10:55:00Z,bright\n"); // line 18: unreadable value
        csv.push_str("again2.png,2024-03-20T10:58:00Z,\n"); // line 19: no value
        std::fs::write(dir.path().join("index.csv"), csv).unwrap();
        let index = SeriesIndex::read(&dir.path().join("index.csv"), dir.path()).unwrap();
        // The unreadable luminance is "not known" to the index (a note), which the
        // luminance profile then cannot use.
        assert!(index.notes.iter().any(|n| n.to_string().starts_with(
            "line 18 (again1.png): column 'luminance_cd_m2': 'bright' is not a number"
        )));
        let mut options = LambertianOptions::new(Profile::Luminance);
        options.normalisation = Normalisation::None;
        let result = lambertian_map(&index, 2, 2, &options, &mut |_, _, _| {}).unwrap();
        let mut lines: Vec<usize> = result.report.skipped.iter().map(|s| s.line).collect();
        lines.sort();
        assert_eq!(lines, [14, 15, 16, 17, 18, 19]);
        let text: Vec<String> = result
            .report
            .skipped
            .iter()
            .map(|s| s.to_string())
            .collect();
        let find = |l: usize| {
            text.iter()
                .find(|t| t.starts_with(&format!("line {l} ")))
                .unwrap()
        };
        assert!(find(14).contains("cannot read image"), "{}", find(14));
        assert!(
            find(15).contains("3 × 3") && find(15).contains("2 × 2"),
            "{}",
            find(15)
        );
        assert!(find(16).contains("not found"));
        assert!(find(17).contains("UTC offset"));
        assert!(find(18).contains("no luminance_cd_m2"), "{}", find(18));
        assert!(find(19).contains("no luminance_cd_m2"));
        assert_eq!(result.report.images.len(), 12);
        // Without a sky mask or any clear-sky column: all images, with a warning.
        assert_eq!(
            result.report.clear_sky,
            ClearSkyMethod::All { by_default: true }
        );
        // Raw grey levels with a random gain per image: no pixel reaches the threshold, and a
        // second warning says so.
        let warnings = &result.report.warnings;
        assert_eq!(warnings.len(), 2, "{warnings:?}");
        assert!(warnings[0].contains("every daytime image"), "{warnings:?}");
        assert!(result.report.nearly_empty);
        assert!(warnings[1].contains("fewer than 3 %"), "{warnings:?}");
    }

    #[test]
    fn no_clear_sky_image_is_an_error_that_says_so() {
        let dir = tempfile::tempdir().unwrap();
        for name in ["a.png", "b.png", "c.png"] {
            image::GrayImage::new(2, 2)
                .save(dir.path().join(name))
                .unwrap();
        }
        let csv = "file,time,clear_sky,luminance_cd_m2\n\
                   a.png,2024-03-20T10:00:00Z,false,100\n\
                   b.png,2024-03-20T11:00:00Z,no,200\n\
                   c.png,2024-03-20T12:00:00Z,,300\n";
        let index =
            SeriesIndex::parse(csv, Path::new("idx.csv"), dir.path(), &|p| p.is_file()).unwrap();
        let options = LambertianOptions::new(Profile::Luminance);
        let e = lambertian_map(&index, 2, 2, &options, &mut |_, _, _| {})
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("no clear-sky image") && e.contains("idx.csv"),
            "{e}"
        );
        assert!(
            e.contains("clear_sky = true") && e.contains("3 usable row(s)"),
            "{e}"
        );
        // By visibility: none at 10 km or more.
        let csv = "file,time,visibility_m,luminance_cd_m2\n\
                   a.png,2024-03-20T10:00:00Z,800,100\n\
                   b.png,2024-03-20T11:00:00Z,9999,200\n";
        let index =
            SeriesIndex::parse(csv, Path::new("v.csv"), dir.path(), &|p| p.is_file()).unwrap();
        let e = lambertian_map(&index, 2, 2, &options, &mut |_, _, _| {})
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("no clear-sky image") && e.contains("10000 m"),
            "{e}"
        );
        // Night only: the sun is below 5° for every image.
        let csv = "file,time,luminance_cd_m2\na.png,2024-03-20T01:00:00Z,1\n";
        let index =
            SeriesIndex::parse(csv, Path::new("n.csv"), dir.path(), &|p| p.is_file()).unwrap();
        let mut options = LambertianOptions::new(Profile::Sinusoid);
        options.site = Some(Site::new(48.0, 2.0, 100.0).unwrap());
        let e = lambertian_map(&index, 2, 2, &options, &mut |_, _, _| {})
            .unwrap_err()
            .to_string();
        assert!(e.contains("0 with the sun ≥ 5° up"), "{e}");
        // Options the index cannot serve.
        let options = LambertianOptions::new(Profile::Sinusoid);
        let e = lambertian_map(&index, 2, 2, &options, &mut |_, _, _| {})
            .unwrap_err()
            .to_string();
        assert!(e.contains("latitude and longitude"), "{e}");
        let csv = "file,time\na.png,2024-03-20T10:00:00Z\n";
        let index =
            SeriesIndex::parse(csv, Path::new("m.csv"), dir.path(), &|p| p.is_file()).unwrap();
        let e = lambertian_map(
            &index,
            2,
            2,
            &LambertianOptions::new(Profile::Luminance),
            &mut |_, _, _| {},
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("no 'luminance_cd_m2' column"), "{e}");
    }

    #[test]
    fn normals_profile_and_contrast_selection() {
        // Four pixels: a south wall following eq. 19, a west wall following it, a noise
        // pixel (all three with normals), and sky. Foggy images (low contrast) must be left
        // out by the contrast rule.
        let dir = tempfile::tempdir().unwrap();
        let site = Site::new(46.5, 3.0, 100.0).unwrap();
        let model = IlluminationModel::new(0.25, CameraAdaptation::Sunlight).unwrap();
        let south = Direction::surface_normal(FRAC_PI_2, PI).to_enu();
        let west = Direction::surface_normal(FRAC_PI_2, 1.5 * PI).to_enu();
        let up = Direction::ZENITH.to_enu();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut csv = String::from("file,time\n");
        let mut line = 1;
        let mut foggy_lines = Vec::new();
        for day in 0..3 {
            for hour in 8..17 {
                let time = format!("2024-03-{:02}T{hour:02}:10:00Z", 18 + day);
                let sun = sun_position(&site, &parse_time(&time).unwrap(), &SunOptions::default())
                    .unwrap();
                let l = sun.direction().to_enu();
                let g = |n: [f64; 3]| {
                    let dot = n[0] * l[0] + n[1] * l[1] + n[2] * l[2];
                    NormalsPearson::expected(&model, dot)
                };
                let fog = hour % 4 == 1;
                let sky = 0.95;
                let mut px = [
                    0.4 * g(south),
                    0.4 * g(west),
                    rng.random_range(0.1..0.5),
                    sky,
                ];
                if fog {
                    for v in &mut px[..3] {
                        *v = 0.85 + 0.02 * *v;
                    }
                }
                let gain = rng.random_range(0.6..1.0);
                let img: Vec<u16> = px
                    .iter()
                    .map(|v| ((v * gain).min(1.0) * 65535.0) as u16)
                    .collect();
                let name = format!("d{day}h{hour}.png");
                image::ImageBuffer::<image::Luma<u16>, _>::from_raw(2, 2, img)
                    .unwrap()
                    .save(dir.path().join(&name))
                    .unwrap();
                csv.push_str(&format!("{name},{time}\n"));
                line += 1;
                if fog {
                    foggy_lines.push(line);
                }
            }
        }
        std::fs::write(dir.path().join("index.csv"), csv).unwrap();
        let index = SeriesIndex::read(&dir.path().join("index.csv"), dir.path()).unwrap();
        let normals = vec![
            south.map(|v| v as f32),
            west.map(|v| v as f32),
            up.map(|v| v as f32),
            [f32::NAN; 3],
        ];
        let mut options = LambertianOptions::new(Profile::Normals { normals, model });
        options.site = Some(site);
        options.sky_mask = Some(vec![false, false, false, true]);
        options.normalisation = Normalisation::Sky(SkyReference {
            pixels: vec![3],
            luminance: SkyLuminance::Uniform,
        });
        let result = lambertian_map(&index, 2, 2, &options, &mut |_, _, _| {}).unwrap();
        let ClearSkyMethod::Contrast { threshold, .. } = result.report.clear_sky else {
            panic!("{:?}", result.report.clear_sky)
        };
        assert!(threshold > 0.2, "{threshold}");
        let used: Vec<usize> = result.report.images.iter().map(|i| i.line).collect();
        assert!(foggy_lines.iter().all(|l| !used.contains(l)), "{used:?}");
        assert!(used.len() >= 15, "{used:?}");
        let r = &result.map.r;
        assert!(r[0] > 0.999 && r[1] > 0.999, "{r:?}");
        assert!(r[2] < 0.7, "{r:?}");
        assert!(r[3].is_nan());
        assert_eq!(result.report.constant_profile, 0);
    }
}
