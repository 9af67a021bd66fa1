//! `sitecast synth`: synthetic data with a known answer.

use std::path::{Path, PathBuf};

use clap::{Subcommand, ValueEnum};
use sitecast_camera::{CameraFile, CameraFileError, FileFormat};
use sitecast_synth::{
    generate_views, write_views, BoardImageOptions, GpsFrame, Site, SiteSize, SiteSpec, ViewsSpec,
};

use crate::failure::Failure;
use crate::progress::Ui;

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
            println!("wrote synthetic site (seed {seed}) to {}", out.display());
            println!(
                "  {}  DTM {width}×{height} cells at {} m, EPSG:2154, DEFLATE GeoTIFF",
                files.dtm.display(),
                size.cell_size_m()
            );
            println!(
                "  {}  {} buildings, layer '{}'",
                files.buildings.display(),
                site.buildings.len(),
                sitecast_synth::BUILDING_LAYER
            );
            println!("  {}  true camera with pose", files.camera.display());
            println!("  {}  ground truth", files.manifest.display());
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
            synth_views(&camera, &out, &spec, images, ui)
        }
    }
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
    println!(
        "wrote {} synthetic views (seed {}) to {}",
        written.views.len(),
        spec.seed,
        out.display()
    );
    println!(
        "  {}  {} corners each ({} px noise, {} outliers), GPS in {} (σ {} m)",
        files.views.display(),
        written.target.corner_count(),
        spec.noise_px,
        spec.outliers,
        written.gps_crs.as_deref().unwrap_or_default(),
        spec.gps_sigma_m
    );
    println!(
        "  {}  true camera, board poses, antenna positions, outliers",
        files.truth.display()
    );
    if let (Some(first), Some(last)) = (files.images.first(), files.images.last()) {
        println!(
            "  {} … {}  rendered photos",
            first.display(),
            last.display()
        );
    }
    Ok(())
}
