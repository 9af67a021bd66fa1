//! `sitecast visibility figure`: images side by side with captions, e.g. the Lambertian maps of
//! every profile as the paper's Fig. 3.

use std::path::PathBuf;

use clap::Args;
use sitecast_plot::{image_grid, Tile};

use crate::failure::Failure;
use crate::progress::summary;

/// Put images side by side with their file names as captions (e.g. the previews of
/// `visibility lambertian` for several profiles, as the paper's Fig. 3).
#[derive(Args)]
pub struct FigureArgs {
    /// The images, in reading order.
    #[arg(required = true)]
    images: Vec<PathBuf>,
    /// Images per row.
    #[arg(long, default_value_t = 3)]
    columns: usize,
    /// Title above the images.
    #[arg(long, default_value = "Lambertian confidence maps")]
    title: String,
    /// Output PNG.
    #[arg(long)]
    out: PathBuf,
}

pub fn run(args: FigureArgs) -> Result<(), Failure> {
    let tiles = args
        .images
        .iter()
        .map(|p| {
            let caption = p
                .file_stem()
                .map_or_else(String::new, |s| s.to_string_lossy().into_owned());
            Tile::read(p, &caption).map_err(Failure::bad_input)
        })
        .collect::<Result<Vec<_>, _>>()?;
    image_grid(&args.out, &args.title, &tiles, args.columns).map_err(|e| match e {
        sitecast_plot::PlotError::InvalidSize { .. }
        | sitecast_plot::PlotError::InvalidInput { .. } => Failure::bad_input(e),
        other => Failure::failed(other),
    })?;
    summary!("wrote {}", args.out.display());
    Ok(())
}
