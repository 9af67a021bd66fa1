//! `sitecast synth`: synthetic data with a known answer.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use clap::{Subcommand, ValueEnum};
use sitecast_camera::{CameraFile, CameraFileError, FileFormat};
use sitecast_synth::series::{parse_date, parse_utc_offset, SensorModel};
use sitecast_synth::{
    generate_views, write_series, write_views, BoardImageOptions, GpsFrame, Material, Series,
    SeriesInput, SeriesSpec, ShotKind, Site, SiteSize, SiteSpec, SynthError, ViewsSpec,
};

use crate::failure::Failure;
use crate::progress::{summary, Ui};

#[derive(Subcommand)]
pub enum SynthCommand {
    /// Write a synthetic site: DTM GeoTIFF, building GeoPackage, true camera, ground truth.
    ///
    /// The site lies in Lambert-93 (EPSG:2154) around a camera on a 12 m mast; heights are
    /// NGF-IGN69. The same seed always writes the same site.
    Site {
        /// Output folder (created if missing; existing files of the same names are replaced).
        #[arg(long)]
        out: PathBuf,
        /// Seed of every random choice.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// small: 4 km at 5 m, 1280×720 camera (tests, demo); large: 10 km at 2 m, 1920×1080.
        #[arg(long, value_enum, default_value_t = Size::Small)]
        size: Size,
    },
    /// Write synthetic calibration observations of a posed camera: views.json and truth.json.
    ///
    /// Simulates the field protocol: a person carries an 8×6-corner chessboard (0.15 m squares)
    /// with a GPS antenna on top to N places 6–28 m from the camera, spread over the whole
    /// image, facing the camera and tilted by up to 45°. The corners are the camera's
    /// projections (distortion included) plus Gaussian noise and optional gross outliers; the
    /// antenna and camera positions carry GPS noise. truth.json holds the answer: the camera,
    /// each board pose, the noise-free antenna positions and the outliers. The same seed always
    /// writes the same files.
    Views {
        /// The true camera: a camera.json with a pose (e.g. from `sitecast synth site`).
        #[arg(long, value_name = "FILE")]
        camera: PathBuf,
        /// Output folder (created if missing; existing files of the same names are replaced).
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// Number of board positions (at least 3).
        #[arg(long, value_name = "N", default_value_t = 35)]
        views: usize,
        /// Standard deviation of the corner noise on each image axis, pixels (0 to 10).
        #[arg(
            long,
            value_name = "PX",
            default_value_t = 0.2,
            allow_negative_numbers = true
        )]
        noise: f64,
        /// Standard deviation of each GPS coordinate, metres (> 0).
        #[arg(
            long,
            value_name = "M",
            default_value_t = 0.02,
            allow_negative_numbers = true
        )]
        gps_sigma: f64,
        /// Number of corners displaced by 5–30 px, each in a different view.
        #[arg(long, value_name = "K", default_value_t = 0)]
        outliers: usize,
        /// Seed of every random choice.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Also render each view as a photo (img_0001.png, ...), named in views.json.
        #[arg(long)]
        images: bool,
        /// Write the GPS positions as EPSG:4979 latitude, longitude and ellipsoidal height
        /// instead of x, y, z in the camera pose's CRS.
        #[arg(long)]
        geodetic_gps: bool,
        /// With --geodetic-gps: geoid undulation N added to the pose's orthometric heights to
        /// make them ellipsoidal, metres (≈ 44.6 near Trappes).
        #[arg(
            long,
            value_name = "M",
            default_value_t = 44.6,
            allow_negative_numbers = true,
            requires = "geodetic_gps"
        )]
        geoid_offset: f64,
        /// Memory the views may use: 8G, 512M… (default: half the machine's memory). A number
        /// of views beyond it is refused before any is generated.
        #[arg(long, value_parser = crate::memory::parse_bytes)]
        max_memory: Option<u64>,
    },
    /// Render a MATILDA-like image series of a site's camera: clear days and fog episodes.
    ///
    /// The scene (the site's DTM and buildings, meshed as `sitecast mesh --camera` does, or
    /// --scene) is rendered once through the camera; then every image is shaded: textured
    /// Lambertian surfaces (windows, glass façades and metal roofs specular) lit by the sun
    /// (NREL SPA at the site's latitude and longitude; cast shadows of buildings and clouds)
    /// and the Perez/Krochmann clear sky, seen through Koschmieder's law L = L0 e^(−3d/V) +
    /// L∞ (1 − e^(−3d/V)), and exposed by a camera with auto-exposure, gain, gamma, shot and
    /// read noise and 8-bit quantisation. --days clear days are imaged every --interval-min
    /// minutes while the sun is up, then --fog-images images in fog episodes (dense fog at
    /// dawn lifting to haze, haze thickening into fog at dusk), V from 50 m to 20 km.
    /// Writes images/NNNNN.png, index.csv, camera.json and truth/ (Lambertian mask, albedo,
    /// depth, normals, materials, series.json). The same seed always writes the same files.
    Series {
        /// The site folder: camera.json (with a pose), dtm.tif and buildings.gpkg (e.g. from
        /// `sitecast synth site`).
        #[arg(long, value_name = "DIR")]
        site: PathBuf,
        /// Output folder (created if missing; files of the same names are replaced).
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// An already meshed scene (a `sitecast mesh` folder, .glb or .obj) instead of meshing
        /// the site's DTM and buildings.
        #[arg(long, value_name = "PATH")]
        scene: Option<PathBuf>,
        /// Seed of every random choice.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Clear days, imaged from sunrise to sunset.
        #[arg(long, value_name = "N", default_value_t = 4)]
        days: u32,
        /// Minutes between images.
        #[arg(long, value_name = "MIN", default_value_t = 15)]
        interval_min: u32,
        /// Images in fog and haze (V from 50 m to 20 km), on the days after the clear ones.
        #[arg(long, value_name = "N", default_value_t = 150)]
        fog_images: u32,
        /// Reduce the camera by this integer factor (4: 1280×720 → 320×180), intrinsics
        /// scaled to match.
        #[arg(long, value_name = "N", default_value_t = 1)]
        downscale: u32,
        /// Local date of the first day.
        #[arg(long, value_name = "YYYY-MM-DD", default_value = "2026-03-21")]
        start: String,
        /// UTC offset of the image times (+01:00: CET).
        #[arg(
            long,
            value_name = "±HH:MM",
            default_value = "+01:00",
            allow_hyphen_values = true
        )]
        utc_offset: String,
        /// Image only while the sun is at least this high, degrees.
        #[arg(
            long,
            value_name = "DEG",
            default_value_t = 3.0,
            allow_negative_numbers = true
        )]
        min_sun_elevation: f64,
        /// Write JPEG images of this quality (1–100) instead of PNG.
        #[arg(long, value_name = "Q")]
        jpeg: Option<u8>,
        /// No cast shadows of buildings (surfaces facing away from the sun stay dark).
        #[arg(long)]
        no_shadows: bool,
        /// No sensor noise (grey levels are the exposed, gamma-encoded, quantised luminance).
        #[arg(long)]
        no_noise: bool,
    },
}

#[derive(Clone, Copy, ValueEnum)]
pub enum Size {
    Small,
    Large,
}

pub fn run(command: SynthCommand, ui: &Ui) -> Result<(), Failure> {
    match command {
        SynthCommand::Site { out, seed, size } => {
            let size = match size {
                Size::Small => SiteSize::Small,
                Size::Large => SiteSize::Large,
            };
            let spec = SiteSpec { seed, size };
            let bar = ui.step("generating the synthetic site");
            let site = Site::generate(spec).map_err(Failure::failed)?;
            let command = format!(
                "sitecast synth site --out {} --seed {seed} --size {}",
                out.display(),
                match size {
                    SiteSize::Small => "small",
                    SiteSize::Large => "large",
                }
            );
            bar.set_message(format!("writing {}", out.display()));
            let files = site.write(&out, &command).map_err(Failure::failed)?;
            bar.finish_and_clear();
            let (width, height, _, _) = site.dtm_grid();
            summary!("wrote synthetic site (seed {seed}) to {}", out.display());
            summary!(
                "  {}  DTM {width}×{height} cells at {} m, EPSG:2154, DEFLATE GeoTIFF",
                files.dtm.display(),
                size.cell_size_m()
            );
            summary!(
                "  {}  {} buildings, layer '{}'",
                files.buildings.display(),
                site.buildings.len(),
                sitecast_synth::BUILDING_LAYER
            );
            summary!("  {}  true camera with pose", files.camera.display());
            summary!("  {}  ground truth", files.manifest.display());
            Ok(())
        }
        SynthCommand::Views {
            camera,
            out,
            views,
            noise,
            gps_sigma,
            outliers,
            seed,
            images,
            geodetic_gps,
            geoid_offset,
            max_memory,
        } => {
            let gps_crs = if geodetic_gps {
                GpsFrame::Geodetic4979 {
                    geoid_offset_m: geoid_offset,
                }
            } else {
                GpsFrame::SiteCrs
            };
            let spec = ViewsSpec {
                views,
                noise_px: noise,
                gps_sigma_m: gps_sigma,
                outliers,
                seed,
                gps_crs,
                ..ViewsSpec::default()
            };
            let budget = max_memory.unwrap_or_else(crate::memory::default_budget);
            crate::memory::check(
                &format!("{views} synthetic views"),
                views_memory_bytes(&spec),
                budget,
            )?;
            synth_views(&camera, &out, &spec, images, ui)
        }
        SynthCommand::Series {
            site,
            out,
            scene,
            seed,
            days,
            interval_min,
            fog_images,
            downscale,
            start,
            utc_offset,
            min_sun_elevation,
            jpeg,
            no_shadows,
            no_noise,
        } => {
            let defaults = SeriesSpec::default();
            let spec = SeriesSpec {
                seed,
                start_date: parse_date(&start).map_err(Failure::bad_input)?,
                utc_offset: parse_utc_offset(&utc_offset).map_err(Failure::bad_input)?,
                clear_days: days,
                interval_min,
                fog_images,
                downscale,
                min_sun_elevation_deg: min_sun_elevation,
                jpeg_quality: jpeg,
                cast_shadows: !no_shadows,
                sensor: SensorModel {
                    noise: !no_noise,
                    ..defaults.sensor
                },
                ..defaults
            };
            synth_series(&site, scene.as_deref(), &out, &spec, ui)
        }
    }
}

/// `synth series`: the spec is checked and the site read before anything is written.
fn synth_series(
    site: &Path,
    scene: Option<&Path>,
    out: &Path,
    spec: &SeriesSpec,
    ui: &Ui,
) -> Result<(), Failure> {
    spec.validate().map_err(Failure::bad_input)?;
    let started = Instant::now();
    let bar = ui.step(if scene.is_some() {
        "reading the site and the scene"
    } else {
        "reading and meshing the site"
    });
    let input = SeriesInput::from_site(site, scene).map_err(Failure::bad_input)?;
    bar.set_message("rendering the scene through the camera");
    let series = Series::new(&input, spec).map_err(|e| match e {
        SynthError::Write { .. } | SynthError::CreateDir { .. } => Failure::failed(e),
        _ => Failure::bad_input(e),
    })?;
    let prepared_s = started.elapsed().as_secs_f64();
    let total = series.len();
    let done = AtomicUsize::new(0);
    bar.set_message(format!("rendering {total} images into {}", out.display()));
    let progress = || {
        let k = done.fetch_add(1, Ordering::Relaxed) + 1;
        bar.set_message(format!("rendered {k}/{total} images"));
    };
    let files =
        write_series(&series, out, &crate::invocation(), &progress).map_err(Failure::failed)?;
    bar.finish_and_clear();
    let elapsed = started.elapsed().as_secs_f64();

    let records = &files.records;
    let clear = records.iter().filter(|r| r.kind == ShotKind::Clear).count();
    let flagged = records.iter().filter(|r| r.clear_sky).count();
    let fog: Vec<f64> = records
        .iter()
        .filter(|r| r.kind != ShotKind::Clear)
        .map(|r| r.visibility_m)
        .collect();
    let [w, h] = series.camera().model.image_size();
    let px = series.pixels();
    let counts = px.material_counts();
    let lambertian = px.material.iter().filter(|m| m.is_lambertian()).count();
    let specular = px
        .material
        .iter()
        .filter(|m| m.specular().is_some())
        .count();
    summary!(
        "wrote {total} images ({w}×{h}, seed {}) to {} in {elapsed:.1} s ({prepared_s:.1} s to prepare)",
        spec.seed,
        out.display()
    );
    summary!(
        "  {clear} clear-day images on {} days every {} min ({flagged} flagged clear sky)",
        spec.clear_days,
        spec.interval_min
    );
    if !fog.is_empty() {
        let lo = fog.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = fog.iter().copied().fold(0.0, f64::max);
        summary!(
            "  {} fog and haze images, V {lo:.0} m … {hi:.0} m",
            fog.len()
        );
    }
    summary!(
        "  pixels: {lambertian} Lambertian, {specular} specular ({} windows, {} glass façade, {} metal roof), {} sky",
        counts[Material::Window as usize],
        counts[Material::GlassFacade as usize],
        counts[Material::MetalRoof as usize],
        counts[Material::Sky as usize]
    );
    let location = series.location();
    summary!(
        "  sun for {:.4}° N, {:.4}° E; scene {}",
        location.latitude_deg,
        location.longitude_deg,
        input.scene_source
    );
    summary!(
        "  {}  {}  {}/",
        files.index.display(),
        files.camera.display(),
        out.join("truth").display()
    );
    Ok(())
}

/// Memory bytes per corner of a synthetic view: measured 95 for 48-corner views (peak RSS of
/// 2000 views less that of 200, over 1800 × 48 corners: the corners, their truth, and
/// views.json and truth.json built as text before they are written), rounded up.
const VIEW_BYTES_PER_CORNER: u64 = 128;

/// The memory `synth views` needs for `spec`, bytes, before generating anything.
fn views_memory_bytes(spec: &ViewsSpec) -> u64 {
    (spec.views as u64).saturating_mul(spec.target.corner_count() as u64 * VIEW_BYTES_PER_CORNER)
}

/// `synth views`: everything is checked and generated before anything is written, so bad input
/// leaves no files.
fn synth_views(
    camera_path: &Path,
    out: &Path,
    spec: &ViewsSpec,
    images: bool,
    ui: &Ui,
) -> Result<(), Failure> {
    let camera = CameraFile::read(camera_path).map_err(Failure::bad_input)?;
    if camera.pose.is_none() {
        return Err(Failure::bad_input(CameraFileError::Invalid {
            format: FileFormat::Json,
            file: camera_path.display().to_string(),
            key: "pose".into(),
            message: "missing; synthetic views place the board in the world through the \
                      camera's pose: give a posed camera.json (e.g. from `sitecast synth site`)"
                .into(),
        }));
    }
    let bar = ui.step("generating the synthetic views");
    let set = generate_views(&camera, spec).map_err(Failure::bad_input)?;
    let mut command = format!(
        "sitecast synth views --camera {} --out {} --views {} --noise {} --gps-sigma {} \
         --outliers {} --seed {}",
        camera_path.display(),
        out.display(),
        spec.views,
        spec.noise_px,
        spec.gps_sigma_m,
        spec.outliers,
        spec.seed
    );
    if images {
        command.push_str(" --images");
    }
    if let GpsFrame::Geodetic4979 { geoid_offset_m } = spec.gps_crs {
        command.push_str(&format!(" --geodetic-gps --geoid-offset {geoid_offset_m}"));
    }
    bar.set_message(format!("writing {}", out.display()));
    let options = BoardImageOptions {
        seed: spec.seed,
        ..BoardImageOptions::default()
    };
    let files =
        write_views(&set, out, images.then_some(&options), &command).map_err(Failure::failed)?;
    bar.finish_and_clear();

    let written = &set.views;
    summary!(
        "wrote {} synthetic views (seed {}) to {}",
        written.views.len(),
        spec.seed,
        out.display()
    );
    summary!(
        "  {}  {} corners each ({} px noise, {} outliers), GPS in {} (σ {} m)",
        files.views.display(),
        written.target.corner_count(),
        spec.noise_px,
        spec.outliers,
        written.gps_crs.as_deref().unwrap_or_default(),
        spec.gps_sigma_m
    );
    summary!(
        "  {}  true camera, board poses, antenna positions, outliers",
        files.truth.display()
    );
    if let (Some(first), Some(last)) = (files.images.first(), files.images.last()) {
        summary!(
            "  {} … {}  rendered photos",
            first.display(),
            last.display()
        );
    }
    Ok(())
}
