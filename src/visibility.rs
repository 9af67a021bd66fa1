//! `sitecast visibility`: the radiometric side of the visibility meter — the sun's path over a
//! site, and the Lambertian confidence map of an image series (paper § 4).
//!
//! `sun` prints CSV on stdout. `lambertian` reads the series index, the camera (its size, and
//! its pose for the site's latitude and longitude and the sky pixels' viewing directions),
//! the depth step's sky mask and normals when given, streams the images once (once more when
//! clear-sky images are chosen by contrast, and when the normalisation chosen from the data
//! is not the first pass's), and writes the map, its preview and its JSON summary as one
//! [`OutputSet`]: all of them or none.

mod calibrate;
mod estimate;
mod evaluate;
mod figure;

use std::path::{Path, PathBuf};

use chrono::{DateTime, FixedOffset};
use clap::{Args, Subcommand, ValueEnum};
use nalgebra::Point2;
use serde_json::{json, Value};
use sitecast_camera::CameraFile;
use sitecast_depth::raster::{read_mask, write_f32_tiff};
use sitecast_geo::{Crs, Transformer};
use sitecast_output::OutputSet;
use sitecast_visibility::evaluation::classification_scores;
use sitecast_visibility::lambertian::{
    sample_pixels, LambertianResult, Pass, UsedImage, CONTRAST_FRACTION_RANGE,
    MIN_FRACTION_ABOVE_THRESHOLD, MIN_SUN_ELEVATION_RANGE_DEG, THRESHOLD_RANGE,
};
use sitecast_visibility::raster::{grid_to_true_north, preview_png, read_normals};
use sitecast_visibility::{
    format_sun_csv_row, format_time, lambertian_map, parse_time, parse_times_list,
    sky_element_profile, sun_position, Atmosphere, CameraAdaptation, ClearSkyMethod, ClearSkyRule,
    Direction, IlluminationModel, LambertianOptions, MeterCheck, Normalisation, PerezParameters,
    Profile, RowNote, SeriesIndex, Site, SkyLuminance, SkyReference, SunOptions, PAPER_SKY_ELEMENT,
    SUN_CSV_HEADER,
};

use crate::failure::Failure;
use crate::progress::{summary, Ui};

#[derive(Subcommand)]
pub enum VisibilityCommand {
    /// Print the sun's azimuth, elevation and zenith angle for a site and times (NREL SPA).
    ///
    /// CSV on stdout: time,azimuth_deg,elevation_deg,zenith_deg — azimuth clockwise from
    /// north, topocentric, elevation and zenith corrected for refraction (unless
    /// --no-refraction) with the given or the standard atmosphere at the site's elevation.
    Sun(SiteTimesArgs),
    /// Print the clear-sky luminance of a sky element for a site and times: Perez (eq. 11) ×
    /// Krochmann's zenith luminance (eq. 13), eq. 12 — the daily profile of the paper's
    /// Figs. 4–5 for the default element (north, 40° up), what a luminance meter aimed there
    /// should read under a clear sky.
    ///
    /// CSV on stdout: time,sun_azimuth_deg,sun_elevation_deg,luminance_cd_m2 — the sun as
    /// `visibility sun` gives it; the luminance empty while the sun is down.
    Sky(SkyArgs),
    /// Lambertian confidence map of an image series: per pixel, Pearson's r between its
    /// clear-sky grey levels and an expected profile (paper § 4.3, Fig. 3).
    ///
    /// Writes --out (float32 TIFF, r per pixel, NaN where undefined), beside it <stem>.png
    /// (preview: r < 0 black, grey ramp below --threshold, yellow to white above, dark blue
    /// where undefined) and <stem>.json (summary), and for any-orientation
    /// <stem>_azimuth.tif (normal azimuth of the fitted vertical surface, degrees).
    Lambertian(Box<LambertianArgs>),
    Calibrate(Box<calibrate::CalibrateArgs>),
    Estimate(estimate::EstimateArgs),
    Evaluate(evaluate::EvaluateArgs),
    Figure(figure::FigureArgs),
}

pub fn run(command: VisibilityCommand, ui: &Ui) -> Result<(), Failure> {
    match command {
        VisibilityCommand::Sun(args) => run_sun(args),
        VisibilityCommand::Sky(args) => run_sky(args),
        VisibilityCommand::Lambertian(args) => run_lambertian(*args, ui),
        VisibilityCommand::Calibrate(args) => calibrate::run(*args, ui),
        VisibilityCommand::Estimate(args) => estimate::run(args, ui),
        VisibilityCommand::Evaluate(args) => evaluate::run(args),
        VisibilityCommand::Figure(args) => figure::run(args),
    }
}

/// Sun-position options shared by both commands.
#[derive(Args)]
pub struct SunModelArgs {
    /// Annual mean air pressure at the site for the refraction correction, hPa (default: the
    /// standard atmosphere at the site's elevation).
    #[arg(long, value_name = "HPA")]
    pressure_hpa: Option<f64>,
    /// Annual mean air temperature at the site for the refraction correction, °C (default:
    /// the standard atmosphere at the site's elevation).
    #[arg(long, value_name = "C", allow_negative_numbers = true)]
    temperature_c: Option<f64>,
    /// ΔT = TT − UT1, seconds (default: estimated from the date; NREL's test case uses 67).
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    delta_t: Option<f64>,
    /// Geometric positions, without atmospheric refraction.
    #[arg(long, conflicts_with_all = ["pressure_hpa", "temperature_c"])]
    no_refraction: bool,
}

impl SunModelArgs {
    fn options(&self, elevation_m: f64) -> Result<SunOptions, Failure> {
        let refraction = if self.no_refraction {
            None
        } else {
            let standard = Atmosphere::standard_at_elevation(elevation_m)
                .map_err(|e| Failure::usage(format!("--elevation: {e}")))?;
            Some(
                Atmosphere::new(
                    self.pressure_hpa.unwrap_or(standard.pressure_hpa),
                    self.temperature_c.unwrap_or(standard.temperature_c),
                )
                .map_err(|e| Failure::usage(format!("--pressure-hpa / --temperature-c: {e}")))?,
            )
        };
        if let Some(dt) = self.delta_t {
            if !(dt.is_finite() && dt.abs() < 1e6) {
                return Err(Failure::usage(format!(
                    "--delta-t {dt}: must be a finite number of seconds"
                )));
            }
        }
        Ok(SunOptions {
            refraction,
            delta_t_s: self.delta_t,
        })
    }
}

#[derive(Args)]
pub struct SkyArgs {
    #[command(flatten)]
    at: SiteTimesArgs,
    #[command(flatten)]
    sky: SkyModelArgs,
}

/// A site and the times at it, for `visibility sun` and `visibility sky`.
#[derive(Args)]
pub struct SiteTimesArgs {
    /// Latitude, degrees north (WGS 84).
    #[arg(long, allow_negative_numbers = true)]
    lat: f64,
    /// Longitude, degrees east (WGS 84; west is negative).
    #[arg(long, allow_negative_numbers = true)]
    lon: f64,
    /// Elevation above sea level, metres.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    elevation: f64,
    /// One time, ISO 8601 with its UTC offset (e.g. 2024-06-21T12:00:00+02:00).
    #[arg(long, required_unless_present = "times", conflicts_with = "times")]
    time: Option<String>,
    /// A file of times, one per line ('#' starts a comment).
    #[arg(long, value_name = "FILE")]
    times: Option<PathBuf>,
    #[command(flatten)]
    sun: SunModelArgs,
}

impl SiteTimesArgs {
    /// The site, the sun's options and the times.
    fn read(&self) -> Result<(Site, SunOptions, Vec<DateTime<FixedOffset>>), Failure> {
        let site = Site::new(self.lat, self.lon, self.elevation)
            .map_err(|e| Failure::usage(format!("--lat/--lon/--elevation: {e}")))?;
        let options = self.sun.options(self.elevation)?;
        let times = match (&self.time, &self.times) {
            (Some(t), _) => {
                vec![parse_time(t).map_err(|e| Failure::usage(format!("--time: {e}")))?]
            }
            (None, Some(path)) => {
                let text = std::fs::read_to_string(path).map_err(|e| {
                    Failure::usage(format!("cannot read --times '{}': {e}", path.display()))
                })?;
                parse_times_list(&path.display().to_string(), &text).map_err(Failure::bad_input)?
            }
            (None, None) => unreachable!("clap requires --time or --times"),
        };
        Ok((site, options, times))
    }
}

/// The clear sky's model: a sky element and Perez's coefficients (`visibility sky` and
/// `visibility lambertian`).
#[derive(Args)]
struct SkyModelArgs {
    /// The sky element: azimuth,elevation in degrees (default: north, 40° up, the paper's
    /// luminance meter). For `lambertian`: the element of --profile sky-model, and the one
    /// the luminance meter of the index's luminance_cd_m2 looks at.
    #[arg(long, value_name = "AZ,EL", value_delimiter = ',')]
    sky_element: Option<Vec<f64>>,
    /// Perez coefficients a,b,c,d,e (default: the paper's clear sky; write
    /// --perez=-1,-0.32,10,-3,0.45 with the '=' when the first is negative).
    #[arg(
        long,
        value_name = "A,B,C,D,E",
        value_delimiter = ',',
        allow_negative_numbers = true
    )]
    perez: Option<Vec<f64>>,
}

impl SkyModelArgs {
    fn element(&self) -> Result<Direction, Failure> {
        let Some(v) = &self.sky_element else {
            return Ok(PAPER_SKY_ELEMENT);
        };
        let &[az, el] = &v[..] else {
            return Err(Failure::usage(format!(
                "--sky-element {v:?}: expected azimuth,elevation in degrees"
            )));
        };
        if !(az.is_finite() && el.is_finite() && (0.0..=90.0).contains(&el)) {
            return Err(Failure::usage(format!(
                "--sky-element {az},{el}: azimuth and an elevation in [0, 90] degrees"
            )));
        }
        Ok(Direction::from_deg(az.rem_euclid(360.0), el))
    }

    fn perez(&self) -> Result<PerezParameters, Failure> {
        let Some(v) = &self.perez else {
            return Ok(PerezParameters::CLEAR_SKY);
        };
        if v.len() != 5 || v.iter().any(|x| !x.is_finite()) {
            return Err(Failure::usage(format!(
                "--perez {v:?}: expected five finite coefficients a,b,c,d,e (write \
                 --perez=-1,-0.32,10,-3,0.45 when the first is negative)"
            )));
        }
        Ok(PerezParameters {
            a: v[0],
            b: v[1],
            c: v[2],
            d: v[3],
            e: v[4],
        })
    }
}

fn run_sun(args: SiteTimesArgs) -> Result<(), Failure> {
    let (site, options, times) = args.read()?;
    let mut out = String::from(SUN_CSV_HEADER);
    out.push('\n');
    for t in &times {
        let sun = sun_position(&site, t, &options).map_err(Failure::bad_input)?;
        out.push_str(&format_sun_csv_row(t, &sun));
        out.push('\n');
    }
    print!("{out}");
    Ok(())
}

/// The header of `visibility sky`.
const SKY_CSV_HEADER: &str = "time,sun_azimuth_deg,sun_elevation_deg,luminance_cd_m2";

fn run_sky(args: SkyArgs) -> Result<(), Failure> {
    let (element, perez) = (args.sky.element()?, args.sky.perez()?);
    let (site, options, times) = args.at.read()?;
    let profile = sky_element_profile(&site, &times, &element, &perez, &options)
        .map_err(Failure::bad_input)?;
    let mut out = String::from(SKY_CSV_HEADER);
    out.push('\n');
    for sample in profile {
        let luminance = sample
            .luminance_cd_m2
            .map_or(String::new(), |l| format!("{l:.3}"));
        out.push_str(&format!(
            "{},{:.6},{:.6},{luminance}\n",
            format_time(&sample.time),
            sample.sun.azimuth_deg(),
            sample.sun.elevation_deg()
        ));
    }
    print!("{out}");
    Ok(())
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum ProfileName {
    /// The index's luminance_cd_m2 column (a luminance meter on the sky).
    Luminance,
    /// Perez + Krochmann clear-sky luminance of --sky-element.
    SkyModel,
    /// Eq. 26: cos of the sun's hour angle (north-facing surfaces).
    Sinusoid,
    /// Eq. 25 with free amplitude and phase per pixel (any orientation).
    AnyOrientation,
    /// Each pixel's profile from its surface normal (--normals) and the sun.
    Normals,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum NormaliseName {
    /// Choose from the data: of none, median and (with --sky-mask) sky, the one under which
    /// most surface pixels reach --threshold on every few image rows.
    Auto,
    /// Divide by the gain measured on the sky pixels of --sky-mask.
    Sky,
    /// Divide by the image's median grey level.
    Median,
    /// Raw grey levels.
    None,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum SkyReferenceName {
    /// Perez + Krochmann luminance along each sky pixel's viewing direction (needs a pose).
    Model,
    /// The index's luminance_cd_m2, taken as the luminance of the visible sky.
    Luminance,
    /// None: divide by the sky's median grey level.
    Uniform,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum ClearSkyName {
    /// The index's clear_sky flags, else visibility_m ≥ --clear-visibility, else the
    /// sky-to-ground contrast (with --sky-mask), else every image.
    Auto,
    /// Every image with the sun up.
    All,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum AdaptationName {
    /// Gain ∝ 1/E_sun: G ∝ c + n·l (eq. 19).
    Sunlight,
    /// Gain ∝ 1/E_sky: G ∝ 1 + n·l / c (eq. 20).
    Ambient,
}

#[derive(Args)]
pub struct LambertianArgs {
    /// Folder of the images (PNG, JPEG or TIFF; 8 or 16 bits; grey or colour).
    #[arg(long, value_name = "DIR")]
    images: PathBuf,
    /// The series index: file,time[,visibility_m][,luminance_cd_m2][,clear_sky].
    #[arg(long, value_name = "CSV")]
    index: PathBuf,
    /// camera.json: the image size, and with a pose the site and the sky's directions.
    #[arg(long, value_name = "FILE")]
    camera: PathBuf,
    /// The expected profile.
    #[arg(long, value_enum)]
    profile: ProfileName,
    /// Sky mask of the depth step (sky.png, 255 = sky): sky pixels get no value, the sky
    /// normalisation and the contrast choice of clear-sky images use it.
    #[arg(long, value_name = "PNG")]
    sky_mask: Option<PathBuf>,
    /// World normals of the depth step (normals.tif), for --profile normals.
    #[arg(long, value_name = "TIF")]
    normals: Option<PathBuf>,
    /// Per-image normalisation. auto: none, median and, with --sky-mask, sky are computed on
    /// every few image rows in the same pass, and the map takes the one under which most
    /// surface (non-sky) pixels there reach --threshold (ties: the highest mean r;
    /// any-orientation is scored with the sinusoid); the whole map is computed first with sky
    /// (with --sky-mask; else median for normals, none for the others) and again if another
    /// one wins. A method given is used as it is, the others still compared. The summary
    /// reports the comparison; a map with fewer than 3 % of its surface pixels at
    /// --threshold warns.
    #[arg(long, value_enum, default_value_t = NormaliseName::Auto)]
    normalise: NormaliseName,
    /// Luminance of the sky pixels for the sky normalisation (default: model with a posed
    /// camera, else luminance when the index has the column, else uniform).
    #[arg(long, value_enum)]
    sky_reference: Option<SkyReferenceName>,
    /// Confidence threshold counted in the summary and highlighted in the preview.
    #[arg(long, default_value_t = 0.9, allow_negative_numbers = true,
          value_parser = crate::values::within(THRESHOLD_RANGE, "a correlation in [-1, 1]"))]
    threshold: f64,
    /// A known Lambertian mask (255 = Lambertian surface, 0 = not; e.g. a simulated series'
    /// truth/lambertian.png): precision and recall of the map at --threshold over the non-sky
    /// pixels are reported and recorded.
    #[arg(long, value_name = "PNG")]
    truth: Option<PathBuf>,
    /// Output map, a .tif file; the preview and summary are written beside it.
    #[arg(long, value_name = "TIF")]
    out: PathBuf,
    /// Site latitude, degrees (default: from the camera's pose).
    #[arg(long, allow_negative_numbers = true, requires = "lon")]
    lat: Option<f64>,
    /// Site longitude, degrees east (default: from the camera's pose).
    #[arg(long, allow_negative_numbers = true, requires = "lat")]
    lon: Option<f64>,
    /// Site elevation above sea level, metres (default: the pose's height, else 0).
    #[arg(long, allow_negative_numbers = true)]
    elevation: Option<f64>,
    #[command(flatten)]
    sky: SkyModelArgs,
    /// Where luminance_cd_m2 is used (--profile luminance, --sky-reference luminance) and the
    /// site is known, clear-sky images whose reading disagrees with the clear-sky model of
    /// --sky-element by more than this (|ln(reading/model) − its median|: a cloud on the
    /// meter's element) are left out; 0 keeps them all.
    #[arg(long, default_value_t = MeterCheck::DEFAULT_TOLERANCE,
          value_parser = crate::values::within(0.0.., "a number ≥ 0 (0 turns the check off)"))]
    meter_tolerance: f64,
    /// c = E_sky / E_sun of eqs. 19–20, for --profile normals (and the walls from which
    /// any-orientation reads its azimuths).
    #[arg(long, default_value_t = 0.2, value_parser = crate::values::positive::<f64>("a positive ratio"))]
    ambient_ratio: f64,
    /// What the camera's exposure follows, for --profile normals (eqs. 19–20).
    #[arg(long, value_enum, default_value_t = AdaptationName::Sunlight)]
    adaptation: AdaptationName,
    /// Images with the sun lower than this are not used, degrees.
    #[arg(long, default_value_t = 5.0, allow_negative_numbers = true,
          value_parser = crate::values::within(MIN_SUN_ELEVATION_RANGE_DEG, "degrees in [-90, 90)"))]
    min_sun_elevation: f64,
    /// How clear-sky images are chosen.
    #[arg(long, value_enum, default_value_t = ClearSkyName::Auto)]
    clear_sky: ClearSkyName,
    /// Minimum visibility_m of a clear-sky image, metres.
    #[arg(long, default_value_t = 10_000.0, value_parser = crate::values::positive::<f64>(crate::values::METRES))]
    clear_visibility: f64,
    /// Clear-sky images by contrast: at least this fraction of the 90th percentile.
    #[arg(long, default_value_t = 0.5,
          value_parser = crate::values::within(CONTRAST_FRACTION_RANGE, "a fraction in (0, 1]"))]
    contrast_fraction: f64,
    #[command(flatten)]
    sun: SunModelArgs,
}

/// Where the site came from.
struct SiteInfo {
    site: Site,
    source: &'static str,
    /// True azimuth of grid north at the camera, radians (0 without a projected pose).
    convergence_rad: f64,
}

fn run_lambertian(args: LambertianArgs, ui: &Ui) -> Result<(), Failure> {
    let outputs = output_names(&args.out)?;
    let camera = CameraFile::read(&args.camera).map_err(Failure::bad_input)?;
    let (width, height) = (camera.model.width(), camera.model.height());
    let pixels = width as usize * height as usize;
    let site = site_of(&args, &camera)?;
    let elevation_m = site.as_ref().map_or(0.0, |s| s.site.elevation_m);
    let sun_options = args.sun.options(elevation_m)?;
    let index = SeriesIndex::read(&args.index, &args.images).map_err(Failure::bad_input)?;
    // The map reports the index's skipped rows with its own (unusable images).
    calibrate::warn_rows(&args.index, &index.notes, "image used");

    let sky_mask = match &args.sky_mask {
        Some(path) => Some(read_mask(path, width, height, 127.0).map_err(Failure::bad_input)?),
        None => None,
    };
    let (element, perez) = (args.sky.element()?, args.sky.perez()?);
    let profile = match args.profile {
        ProfileName::Luminance => Profile::Luminance,
        ProfileName::SkyModel => Profile::SkyModel { element, perez },
        ProfileName::Sinusoid => Profile::Sinusoid,
        ProfileName::AnyOrientation => Profile::AnyOrientation,
        ProfileName::Normals => {
            let Some(path) = &args.normals else {
                return Err(Failure::usage(
                    "--profile normals needs --normals normals.tif (from `sitecast depth`)",
                ));
            };
            let mut normals = read_normals(path, width, height).map_err(Failure::bad_input)?;
            if let Some(s) = &site {
                grid_to_true_north(&mut normals, s.convergence_rad);
            }
            let adaptation = match args.adaptation {
                AdaptationName::Sunlight => CameraAdaptation::Sunlight,
                AdaptationName::Ambient => CameraAdaptation::AmbientLight,
            };
            let model = IlluminationModel::new(args.ambient_ratio, adaptation)
                .map_err(|e| Failure::usage(format!("--ambient-ratio: {e}")))?;
            Profile::Normals { normals, model }
        }
    };
    if args.normals.is_some() && args.profile != ProfileName::Normals {
        tracing::warn!("--normals is only used by --profile normals; ignored");
    }

    // The sky normalisation, when there is a sky mask to estimate the gain on.
    let sky = match &sky_mask {
        Some(mask) => sky_normalisation(&args, &camera, site.as_ref(), &index, mask, perez)?,
        None => None,
    };
    if args.normalise == NormaliseName::Sky && sky.is_none() {
        return Err(Failure::usage(match &args.sky_mask {
            None => "--normalise sky needs --sky-mask (sky.png from `sitecast depth`)".into(),
            Some(path) => format!(
                "--normalise sky: sky mask '{}' has no sky pixel",
                path.display()
            ),
        }));
    }
    if sky_mask.is_some() && sky.is_none() {
        tracing::warn!("the sky mask has no sky pixel: the sky normalisation is not compared");
    }
    if args.sky_reference.is_some() && sky.is_none() {
        tracing::warn!(
            "--sky-reference is only used by the sky normalisation, which needs --sky-mask \
             with sky pixels; ignored"
        );
    }
    // The candidates. The whole map is computed first with the one given or, for auto, the
    // likeliest winner, so that a second pass is the exception: sky where there is a sky
    // mask; else the median for normals (eqs. 19–20 describe a camera adapted to the scene's
    // light), none for the other profiles, which follow the daily change of light the
    // median divides out.
    let mut candidates = vec![Normalisation::None, Normalisation::Median];
    candidates.extend(sky);
    let first = match args.normalise {
        NormaliseName::None => 0,
        NormaliseName::Median => 1,
        NormaliseName::Sky => 2,
        NormaliseName::Auto if candidates.len() > 2 => 2,
        NormaliseName::Auto if args.profile == ProfileName::Normals => 1,
        NormaliseName::Auto => 0,
    };
    let normalisation = candidates.remove(first);

    let mut options = LambertianOptions::new(profile);
    options.normalisation = normalisation;
    options.compare_normalisations = candidates;
    options.choose_normalisation = args.normalise == NormaliseName::Auto;
    options.site = site.as_ref().map(|s| s.site);
    options.sun_options = sun_options;
    options.min_sun_elevation_deg = args.min_sun_elevation;
    options.threshold = args.threshold;
    options.clear_sky = match args.clear_sky {
        ClearSkyName::Auto => ClearSkyRule::Auto,
        ClearSkyName::All => ClearSkyRule::All,
    };
    options.sky_mask = sky_mask;
    options.clear_visibility_m = args.clear_visibility;
    options.contrast_fraction = args.contrast_fraction;
    options.ambient_ratio = args.ambient_ratio;
    options.meter_check = Some(MeterCheck {
        element,
        perez,
        tolerance: args.meter_tolerance,
    });

    let mut bar: Option<(Pass, indicatif::ProgressBar)> = None;
    let mut progress = |pass: Pass, done: usize, total: usize| {
        if bar.as_ref().map(|(p, _)| *p) != Some(pass) {
            if let Some((_, b)) = bar.take() {
                b.finish_and_clear();
            }
            let message = match pass {
                Pass::Contrast => "measuring contrast to choose clear-sky images",
                Pass::Correlation => "correlating clear-sky images",
                Pass::Renormalised => "correlating again with the normalisation chosen",
            };
            bar = Some((pass, ui.bar(total as u64, message)));
        }
        if let Some((_, b)) = &bar {
            b.set_position(done as u64);
        }
    };
    let result = lambertian_map(&index, width, height, &options, &mut progress);
    if let Some((_, b)) = bar.take() {
        b.finish_and_clear();
    }
    let result = result.map_err(Failure::bad_input)?;
    let report = &result.report;
    calibrate::warn_rows(&args.index, &report.skipped, "skipped");
    for w in &report.warnings {
        tracing::warn!("{w}");
    }
    if report.nearly_empty && options.sky_mask.is_none() {
        tracing::warn!(
            "without --sky-mask the sky normalisation, which turns grey levels into luminance \
             (what the luminance and sky-model profiles follow), was not compared: give the \
             depth step's sky.png"
        );
    }
    if matches!(args.profile, ProfileName::Luminance | ProfileName::SkyModel)
        && report.normalisation == "median"
    {
        tracing::warn!(
            "median normalisation divides out the daily change of the scene's light, which the \
             {} profile follows: pixels keep only their change relative to the whole scene \
             (give --sky-mask to normalise by the sky instead)",
            if args.profile == ProfileName::Luminance {
                "luminance"
            } else {
                "sky-model"
            }
        );
    }

    let scores = match &args.truth {
        Some(path) => {
            let truth = read_mask(path, width, height, 127.0).map_err(Failure::bad_input)?;
            let considered: Vec<bool> = match &options.sky_mask {
                Some(sky) => sky.iter().map(|s| !s).collect(),
                None => vec![true; pixels],
            };
            Some(classification_scores(
                &result.map.r,
                args.threshold as f32,
                &truth,
                &considered,
            ))
        }
        None => None,
    };
    let mut set = OutputSet::new(&outputs.dir).map_err(Failure::failed)?;
    let fail = |e: &dyn std::fmt::Display| Failure::usage(e.to_string());
    let tif = set.path(&outputs.map).map_err(Failure::failed)?;
    write_f32_tiff(&tif, width, height, 1, &result.map.r).map_err(Failure::failed)?;
    let png = set.path(&outputs.preview).map_err(Failure::failed)?;
    let threshold = args.threshold as f32;
    sitecast_output::write_bytes(&png, &preview_png(&result.map.r, width, height, threshold))
        .map_err(Failure::failed)?;
    let mut files = vec![outputs.map.clone(), outputs.preview.clone()];
    if let Some(az) = &result.map.azimuth_deg {
        let p = set.path(&outputs.azimuth).map_err(Failure::failed)?;
        write_f32_tiff(&p, width, height, 1, az).map_err(Failure::failed)?;
        files.push(outputs.azimuth.clone());
    }
    files.push(outputs.summary.clone());
    let summary = summary_json(
        &args,
        &result,
        &index,
        site.as_ref(),
        &options,
        &files,
        pixels,
    );
    let mut summary = summary;
    if let (Some(s), Some(path)) = (&scores, &args.truth) {
        summary["truth"] = json!({"file": path.display().to_string(), "scores": s});
    }
    let text = serde_json::to_string_pretty(&summary).map_err(|e| fail(&e))?;
    let json_path = set.path(&outputs.summary).map_err(Failure::failed)?;
    sitecast_output::write_bytes(&json_path, format!("{text}\n").as_bytes())
        .map_err(Failure::failed)?;
    set.commit().map_err(Failure::failed)?;
    print_summary(&result, &args, &outputs);
    if let Some(s) = scores {
        summary!(
            "against the truth: precision {:.3}, recall {:.3} at r ≥ {} ({} pixels: {} true, {} false positives, {} missed)",
            s.precision, s.recall, args.threshold, s.evaluated, s.true_positive, s.false_positive, s.false_negative
        );
    }
    Ok(())
}

/// The files written, beside --out.
struct OutputNames {
    dir: PathBuf,
    map: String,
    preview: String,
    summary: String,
    azimuth: String,
}

fn output_names(out: &Path) -> Result<OutputNames, Failure> {
    let is_tif = matches!(
        out.extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref(),
        Some("tif" | "tiff")
    );
    let (Some(stem), Some(name), true) = (
        out.file_stem().and_then(|s| s.to_str()),
        out.file_name().and_then(|s| s.to_str()),
        is_tif,
    ) else {
        return Err(Failure::usage(format!(
            "--out '{}': expected a .tif file name (e.g. lambertian.tif)",
            out.display()
        )));
    };
    let dir = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    Ok(OutputNames {
        dir,
        map: name.to_string(),
        preview: format!("{stem}.png"),
        summary: format!("{stem}.json"),
        azimuth: format!("{stem}_azimuth.tif"),
    })
}

/// The sky normalisation on ≤ 4096 pixels of the sky mask, with the --sky-reference
/// luminance (default: the model with a posed camera, else the index's luminance_cd_m2 when
/// it has the column, else uniform); `None` when the mask has no sky pixel.
fn sky_normalisation(
    args: &LambertianArgs,
    camera: &CameraFile,
    site: Option<&SiteInfo>,
    index: &SeriesIndex,
    mask: &[bool],
    perez: PerezParameters,
) -> Result<Option<Normalisation>, Failure> {
    let reference = args
        .sky_reference
        .unwrap_or(if camera.pose.is_some() && site.is_some() {
            SkyReferenceName::Model
        } else if index.columns.luminance_cd_m2 {
            SkyReferenceName::Luminance
        } else {
            SkyReferenceName::Uniform
        });
    let mut sample = sample_pixels(mask, 4096);
    if sample.is_empty() {
        return Ok(None);
    }
    let luminance = match reference {
        SkyReferenceName::Model => {
            let (Some(pose), Some(site)) = (&camera.pose, site) else {
                return Err(Failure::usage(format!(
                    "--sky-reference model needs the sky pixels' viewing directions: camera \
                     '{}' has no pose",
                    args.camera.display()
                )));
            };
            let (kept, directions) =
                sky_directions(camera, &pose.pose, &sample, site.convergence_rad);
            if kept.is_empty() {
                return Ok(None);
            }
            sample = kept;
            SkyLuminance::Model { directions, perez }
        }
        SkyReferenceName::Luminance => SkyLuminance::IndexColumn,
        SkyReferenceName::Uniform => SkyLuminance::Uniform,
    };
    Ok(Some(Normalisation::Sky(SkyReference {
        pixels: sample,
        luminance,
    })))
}

/// The site: --lat/--lon when given, else the camera pose's centre transformed to WGS 84.
fn site_of(args: &LambertianArgs, camera: &CameraFile) -> Result<Option<SiteInfo>, Failure> {
    let from_pose = match &camera.pose {
        Some(pose) => Some(pose_site(&pose.crs, pose.pose.centre(), &args.camera)?),
        None => None,
    };
    let elevation = args
        .elevation
        .or(from_pose.map(|p| p.2))
        .unwrap_or(0.0)
        .clamp(-1000.0, 10000.0);
    let convergence = from_pose.map_or(0.0, |p| p.3);
    let site = match (args.lat, args.lon, from_pose) {
        (Some(lat), Some(lon), _) => Some((lat, lon, "--lat/--lon")),
        (_, _, Some((lat, lon, _, _))) => Some((lat, lon, "camera pose")),
        _ => None,
    };
    match site {
        None => Ok(None),
        Some((lat, lon, source)) => {
            let site = Site::new(lat, lon, elevation)
                .map_err(|e| Failure::usage(format!("site ({source}): {e}")))?;
            Ok(Some(SiteInfo {
                site,
                source,
                convergence_rad: convergence,
            }))
        }
    }
}

/// (lat, lon, height, grid convergence) of a pose centre.
fn pose_site(
    crs: &str,
    centre: &nalgebra::Point3<f64>,
    camera: &Path,
) -> Result<(f64, f64, f64, f64), Failure> {
    let bad = |e: &dyn std::fmt::Display| {
        Failure::usage(format!(
            "camera '{}': cannot find the latitude and longitude of its pose ({e}); give --lat \
             and --lon",
            camera.display()
        ))
    };
    let src = Crs::from_user_input(crs).map_err(|e| bad(&e))?;
    let wgs84 = Crs::from_epsg(4326).map_err(|e| bad(&e))?;
    let to_geo = Transformer::new(&src.horizontal(), &wgs84).map_err(|e| bad(&e))?;
    let p = to_geo
        .transform_point([centre.x, centre.y, 0.0])
        .map_err(|e| bad(&e))?;
    let (lon, lat) = (p[0], p[1]);
    let convergence = if src.is_projected() {
        let q = to_geo
            .transform_point([centre.x, centre.y + 1000.0, 0.0])
            .map_err(|e| bad(&e))?;
        let (phi1, phi2) = (lat.to_radians(), q[1].to_radians());
        let dl = (q[0] - lon).to_radians();
        (dl.sin() * phi2.cos()).atan2(phi1.cos() * phi2.sin() - phi1.sin() * phi2.cos() * dl.cos())
    } else {
        0.0
    };
    Ok((lat, lon, centre.z, convergence))
}

/// Viewing directions (true azimuth) of sky pixels; pixels the lens model cannot unproject
/// are dropped.
fn sky_directions(
    camera: &CameraFile,
    pose: &sitecast_camera::Pose,
    pixels: &[u32],
    convergence_rad: f64,
) -> (Vec<u32>, Vec<Direction>) {
    let w = camera.model.width();
    let mut kept = Vec::with_capacity(pixels.len());
    let mut directions = Vec::with_capacity(pixels.len());
    for &p in pixels {
        let (u, v) = (f64::from(p % w), f64::from(p / w));
        let Ok(ray) = camera.model.unproject(&Point2::new(u, v)) else {
            continue;
        };
        let world = pose.ray_to_world(&ray);
        let grid = Direction::from_enu([world.x, world.y, world.z]);
        kept.push(p);
        directions.push(Direction::new(
            (grid.azimuth_rad + convergence_rad).rem_euclid(std::f64::consts::TAU),
            grid.elevation_rad,
        ));
    }
    (kept, directions)
}

fn image_json(i: &UsedImage) -> Value {
    json!({
        "line": i.line,
        "file": i.file,
        "time": format_time(&i.time),
        "sun_azimuth_deg": i.sun.map(|s| s.azimuth_deg()),
        "sun_elevation_deg": i.sun.map(|s| s.elevation_deg()),
        "expected": i.expected,
        "gain": i.gain,
        "contrast": i.contrast,
    })
}

fn summary_json(
    args: &LambertianArgs,
    result: &LambertianResult,
    index: &SeriesIndex,
    site: Option<&SiteInfo>,
    options: &LambertianOptions,
    files: &[String],
    pixels: usize,
) -> Value {
    let r = &result.report;
    let profile = match &options.profile {
        Profile::SkyModel { element, perez } => json!({
            "name": r.profile,
            "sky_element": {"azimuth_deg": element.azimuth_deg(), "elevation_deg": element.elevation_deg()},
            "perez": [perez.a, perez.b, perez.c, perez.d, perez.e],
        }),
        Profile::Normals { model, .. } => json!({
            "name": r.profile,
            "ambient_ratio": model.ambient_ratio,
            "adaptation": match model.adaptation {
                CameraAdaptation::Sunlight => "sunlight (eq. 19)",
                CameraAdaptation::AmbientLight => "ambient (eq. 20)",
            },
            "pixels_with_constant_expected_profile": r.constant_profile,
            "scaled_by_daylight": r.daylight_scaled,
        }),
        Profile::AnyOrientation => json!({
            "name": r.profile,
            "r": "multiple correlation R of the fit x = a + b cos H + c sin H (H the sun's hour angle)",
            "azimuth_file": files.iter().find(|f| f.ends_with("_azimuth.tif")),
            "azimuth": "normal azimuth of the vertical Lambertian wall (eq. 19, c = ambient_ratio) whose fitted phase over these images is the pixel's",
            "ambient_ratio": options.ambient_ratio,
            "scaled_by_daylight": r.daylight_scaled,
        }),
        _ => json!({"name": r.profile}),
    };
    let clear = match r.clear_sky {
        ClearSkyMethod::Contrast {
            fraction,
            p90,
            threshold,
        } => json!({"method": r.clear_sky.name(), "rule": r.clear_sky.describe(),
                    "fraction": fraction, "p90": p90, "threshold": threshold}),
        ClearSkyMethod::Visibility { min_m } => {
            json!({"method": r.clear_sky.name(), "rule": r.clear_sky.describe(), "min_visibility_m": min_m})
        }
        _ => json!({"method": r.clear_sky.name(), "rule": r.clear_sky.describe()}),
    };
    let effect = r.normalisation_effect.map(|e| {
        json!({
            "row_step": e.row_step,
            "pixels_compared": e.pixels_compared,
            "mean_abs_delta_r": e.mean_abs_delta_r,
            "max_abs_delta_r": e.max_abs_delta_r,
            "above_threshold_normalised": e.above_threshold_normalised,
            "above_threshold_unnormalised": e.above_threshold_unnormalised,
            "above_threshold_change": e.above_threshold_normalised as i64
                - e.above_threshold_unnormalised as i64,
        })
    });
    let comparison = r.normalisation_comparison.as_ref().map(|c| {
        json!({
            "row_step": c.row_step,
            "criterion_profile": c.criterion_profile,
            "surface_pixels": c.surface_pixels,
            "candidates": c.candidates.iter().enumerate().map(|(k, s)| json!({
                "method": s.normalisation,
                "reference": s.reference,
                "images": s.images,
                "valid": s.valid,
                "above_threshold": s.above_threshold,
                "fraction_above_threshold": s.fraction_above_threshold(c.surface_pixels),
                "mean_r": finite(s.mean_r),
                "best": c.best == Some(k),
                "chosen": c.chosen == k,
            })).collect::<Vec<_>>(),
        })
    });
    let chosen_by = match &r.normalisation_comparison {
        Some(c) if c.chosen_from_data => "data",
        _ => "option",
    };
    json!({
        "sitecast_version": env!("CARGO_PKG_VERSION"),
        "command": crate::invocation(),
        "inputs": {
            "images": args.images.display().to_string(),
            "index": args.index.display().to_string(),
            "camera": args.camera.display().to_string(),
            "sky_mask": args.sky_mask.as_ref().map(|p| p.display().to_string()),
            "normals": args.normals.as_ref().map(|p| p.display().to_string()),
        },
        "image_size": [result.map.width, result.map.height],
        "site": site.map(|s| json!({
            "lat_deg": s.site.latitude_deg,
            "lon_deg": s.site.longitude_deg,
            "elevation_m": s.site.elevation_m,
            "source": s.source,
            "grid_convergence_deg": s.convergence_rad.to_degrees(),
        })),
        "sun": {
            "refraction": options.sun_options.refraction.map(|a| json!({"pressure_hpa": a.pressure_hpa, "temperature_c": a.temperature_c})),
            "delta_t_s": options.sun_options.delta_t_s,
            "min_elevation_deg": options.min_sun_elevation_deg,
        },
        "profile": profile,
        "normalisation": {
            "method": r.normalisation,
            "reference": r.normalisation_reference,
            "chosen_by": chosen_by,
            "criterion": NORMALISATION_CRITERION,
            "comparison": comparison,
            "passes": r.timing.correlation_passes,
            "effect": effect,
        },
        "clear_sky": clear,
        "luminance_check": r.meter_check.as_ref().map(|m| json!({
            "sky_element": {"azimuth_deg": m.check.element.azimuth_deg(), "elevation_deg": m.check.element.elevation_deg()},
            "tolerance": m.check.tolerance,
            "checked": m.checked,
            "median_ratio_reading_to_model": m.median_ratio,
            "left_out": m.rejected.iter().map(|(line, file, dq)| json!({"line": line, "file": file, "log_ratio_from_median": dq})).collect::<Vec<_>>(),
        })),
        "rows": {
            "in_index": index.rows.len() + index.skipped.len(),
            "usable": r.rows,
            "low_sun": r.low_sun,
            "not_clear": r.not_clear,
            "meter_disagrees": r.meter_check.as_ref().map_or(0, |m| m.rejected.len()),
            "skipped": r.skipped.len(),
            "used_with_a_problem": index.notes.len(),
            "used": r.images.len(),
        },
        "skipped": r.skipped.iter().map(row_note_json).collect::<Vec<_>>(),
        "used_with_a_problem": index.notes.iter().map(row_note_json).collect::<Vec<_>>(),
        "threshold": r.threshold,
        "pixels": {
            "total": pixels,
            "valid": r.valid,
            "above_threshold": r.above_threshold,
            "fraction_above_threshold_of_valid": if r.valid > 0 { r.above_threshold as f64 / r.valid as f64 } else { 0.0 },
            "surface": r.surface_pixels,
            "fraction_above_threshold_of_surface": r.fraction_above_threshold(),
            "min_fraction_above_threshold": MIN_FRACTION_ABOVE_THRESHOLD,
            "nearly_empty": r.nearly_empty,
        },
        "images": r.images.iter().map(image_json).collect::<Vec<_>>(),
        "warnings": r.warnings,
        "timing": {
            "images_decoded": r.timing.images_decoded,
            "correlation_passes": r.timing.correlation_passes,
            "decode_thread_s": r.timing.decode_thread_s,
            "accumulate_s": r.timing.accumulate_s,
            "wall_s": r.timing.wall_s,
            "images_per_s": r.timing.images_per_s,
        },
        "files": files,
    })
}

/// How `auto` chooses the normalisation, in the summary.
const NORMALISATION_CRITERION: &str = "of the candidates computed on the compared rows, the \
    one with the most surface (non-sky) pixels at r ≥ threshold, then the highest mean r; the \
    first listed (the first pass's) on a tie";

/// An index row's problem, in the summary.
fn row_note_json(note: &RowNote) -> Value {
    json!({"line": note.line, "file": note.file, "reason": note.reason})
}

/// A JSON number, or null when not finite.
fn finite(v: f64) -> Value {
    if v.is_finite() {
        json!(v)
    } else {
        Value::Null
    }
}

fn print_summary(result: &LambertianResult, args: &LambertianArgs, outputs: &OutputNames) {
    let r = &result.report;
    if !r.skipped.is_empty() {
        summary!(
            "skipped {} row(s) of '{}' (listed above and in {})",
            r.skipped.len(),
            args.index.display(),
            outputs.summary
        );
    }
    summary!(
        "{} clear-sky image(s) used ({}: {}); {} with the sun too low, {} not clear",
        r.images.len(),
        r.clear_sky.name(),
        r.clear_sky.describe(),
        r.low_sun,
        r.not_clear
    );
    if let Some(m) = &r.meter_check {
        let left_out: Vec<String> = m
            .rejected
            .iter()
            .map(|(line, file, dq)| format!("{file} (line {line}, {:+.0} %)", 100.0 * dq.exp_m1()))
            .collect();
        summary!(
            "luminance_cd_m2 against the clear-sky model of the sky element: median ratio {:.3} \
             over {} image(s); {} left out (off by more than {:.0} %, a cloud on the meter's \
             element?){}{}",
            m.median_ratio,
            m.checked,
            m.rejected.len(),
            100.0 * m.check.tolerance.exp_m1(),
            if left_out.is_empty() { "" } else { ": " },
            left_out.join(", ")
        );
    }
    summary!(
        "profile {}, normalisation {}: {} of {} valid pixels have r ≥ {} ({:.1} %)",
        r.profile,
        r.normalisation,
        r.above_threshold,
        r.valid,
        r.threshold,
        if r.valid > 0 {
            100.0 * r.above_threshold as f64 / r.valid as f64
        } else {
            0.0
        }
    );
    if let Some(c) = &r.normalisation_comparison {
        let figures: Vec<String> = c
            .candidates
            .iter()
            .map(|s| {
                format!(
                    "{} {} ({:.1} %, mean r {:.3}{})",
                    s.normalisation,
                    s.above_threshold,
                    100.0 * s.fraction_above_threshold(c.surface_pixels),
                    s.mean_r,
                    if s.images == r.images.len() {
                        String::new()
                    } else {
                        format!(", {} images", s.images)
                    }
                )
            })
            .collect();
        let best = c.best.map(|b| c.candidates[b].normalisation);
        summary!(
            "normalisation {} {}: surface pixels ≥ {}{} on {}, {} of them: {}{}{}",
            r.normalisation,
            if c.chosen_from_data {
                "chosen from the data"
            } else {
                "as given"
            },
            r.threshold,
            if c.criterion_profile == r.profile {
                String::new()
            } else {
                format!(" with the {} profile", c.criterion_profile)
            },
            if c.row_step > 1 {
                format!("1 row in {}", c.row_step)
            } else {
                "every row".into()
            },
            c.surface_pixels,
            figures.join(", "),
            match best {
                Some(b) if !c.chosen_from_data && b != r.normalisation => {
                    format!(" (auto would choose {b})")
                }
                _ => String::new(),
            },
            if r.timing.correlation_passes > 1 {
                format!("; the map computed again with {}", r.normalisation)
            } else {
                String::new()
            }
        );
    }
    if let Some(e) = r.normalisation_effect {
        summary!(
            "without normalisation{}: {} pixels ≥ {} against {} with it (mean |Δr| {:.4}, max {:.4})",
            if e.row_step > 1 {
                format!(" (on 1 row in {}, {} pixels)", e.row_step, e.pixels_compared)
            } else {
                String::new()
            },
            e.above_threshold_unnormalised,
            r.threshold,
            e.above_threshold_normalised,
            e.mean_abs_delta_r,
            e.max_abs_delta_r
        );
    }
    summary!(
        "{} images decoded in {:.2} s ({:.1} images/s)",
        r.timing.images_decoded,
        r.timing.wall_s,
        r.timing.images_per_s
    );
    summary!("wrote {}", outputs.dir.join(&outputs.map).display());
}
