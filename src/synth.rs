//! `sitecast synth`: synthetic data with a known answer.

use std::path::PathBuf;

use clap::{Subcommand, ValueEnum};
use sitecast_synth::{Site, SiteSize, SiteSpec};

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
    }
}
