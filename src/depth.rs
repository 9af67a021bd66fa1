//! `sitecast depth`: the scene ray cast through the calibrated camera — depth, z-depth,
//! object-id and normal maps, the sky mask, previews, the depth histogram and its fit.
//!
//! Inputs are read and checked first (camera with a pose, scene in the camera's CRS, not
//! empty, camera not inside a building nor below the terrain), and the rendering before
//! anything is written (at least 2 % of the pixels on a surface); the output folder's files
//! are written as one
//! [`OutputSet`], so a failed run leaves the previous set (or nothing) in place.

use std::collections::HashMap;
use std::path::PathBuf;

use clap::{Args, ValueEnum};
use serde_json::json;
use sitecast_camera::CameraFile;
use sitecast_depth::bvh::BuildQuality;
use sitecast_depth::distribution::Histogram;
use sitecast_depth::outputs::{
    names, peak_memory_bytes, write_depth_folder, DepthSummary, OutputOptions,
};
use sitecast_depth::raster::read_mask;
use sitecast_depth::render::{DepthError, RayGrid, RenderOptions, Renderer, MAX_SAMPLES};
use sitecast_geo::Crs;
use sitecast_output::OutputSet;
use sitecast_scene::io::load_scene;

use crate::failure::Failure;
use crate::progress::{summary, Ui};

/// Render the scene through the camera: depth, z-depth, object-id and normal maps, sky mask,
/// previews, the depth histogram and its exponential fit.
///
/// One ray per pixel centre (or N × N per pixel with --samples N) through the camera's lens
/// model. Writes depth.tif, zdepth.tif, ids.tif, normals.tif, sky.png, depth.png, ids.png,
/// histogram.csv, histogram.png and depth.json into --out.
#[derive(Args)]
pub struct DepthArgs {
    /// camera.json (or OpenCV YAML) with intrinsics, distortion and a georeferenced pose.
    #[arg(long)]
    camera: PathBuf,
    /// The scene: a folder written by `sitecast mesh`, a scene.glb or a scene.obj.
    #[arg(long)]
    scene: PathBuf,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Ignore surfaces farther than this, metres.
    #[arg(long, value_parser = crate::values::positive::<f64>(crate::values::METRES))]
    max_range: Option<f64>,
    /// N × N rays per pixel (1 to 8).
    #[arg(long, default_value_t = 1,
          value_parser = clap::value_parser!(u32).range(1..=i64::from(MAX_SAMPLES)))]
    samples: u32,
    /// Count only these pixels in the histogram and fit: a one-band image the size of the
    /// camera's (PNG or TIFF, e.g. a Lambertian map), pixels above --mask-threshold.
    #[arg(long)]
    mask: Option<PathBuf>,
    /// Threshold of --mask (a pixel counts where its value is above it).
    #[arg(long, default_value_t = 0.0, requires = "mask", allow_negative_numbers = true,
          value_parser = crate::values::within::<f64>(.., "a finite number"))]
    mask_threshold: f64,
    /// Histogram bin width, metres (default: a round width giving about 100 bins).
    #[arg(long, value_parser = crate::values::positive::<f64>(crate::values::METRES))]
    bin_width: Option<f64>,
    /// BVH build preset: faster builds or faster traversal.
    #[arg(long, value_enum, default_value_t = Quality::Medium)]
    bvh: Quality,
    /// Write the maps even when the camera cannot be seeing the scene it should: its centre
    /// inside a building or below the terrain, or under 2 % of its pixels on a surface.
    #[arg(long)]
    allow_implausible_camera: bool,
    /// Memory the rendering may use: 8G, 512M… (default: half the machine's memory). Sizes
    /// beyond it (image size × samples², range / bin width) are refused before allocating.
    #[arg(long, value_parser = crate::memory::parse_bytes)]
    max_memory: Option<u64>,
}

/// Below this fraction of pixels on a surface, a camera is taken to be misplaced or misposed
/// (a visibility meter looks at its scene; the bundled site's camera sees it in 80 % of its
/// pixels).
const MIN_HIT_FRACTION: f64 = 0.02;

#[derive(Clone, Copy, ValueEnum)]
enum Quality {
    Fast,
    Medium,
    Slow,
}

pub fn run(args: DepthArgs, ui: &Ui) -> Result<(), Failure> {
    let camera = CameraFile::read(&args.camera).map_err(Failure::bad_input)?;
    let Some(geo_pose) = camera.pose.clone() else {
        return Err(Failure::usage(format!(
            "camera '{}' has no pose: a depth map needs the camera's position and orientation \
             in the scene's CRS (run `sitecast calibrate georef` or `calibrate pnp` first)",
            args.camera.display()
        )));
    };
    let step = ui.step("reading the scene");
    let scene = load_scene(&args.scene).map_err(Failure::bad_input)?;
    step.finish_and_clear();
    check_crs(&geo_pose.crs, &scene.crs, &args)?;
    let mask = match &args.mask {
        Some(path) => Some(
            read_mask(
                path,
                camera.model.width(),
                camera.model.height(),
                args.mask_threshold,
            )
            .map_err(Failure::bad_input)?,
        ),
        None => None,
    };

    let options = RenderOptions {
        samples: args.samples,
        max_range: args.max_range,
        quality: match args.bvh {
            Quality::Fast => BuildQuality::Fast,
            Quality::Medium => BuildQuality::Medium,
            Quality::Slow => BuildQuality::Slow,
        },
        check_camera_placement: !args.allow_implausible_camera,
    };
    let step = ui.step(&format!(
        "building the BVH of {} triangles",
        scene.mesh.triangles.len()
    ));
    let renderer = Renderer::new(&scene, &geo_pose.pose, options).map_err(|e| {
        Failure::usage(format!(
            "cannot render scene '{}' from camera '{}': {e}{}",
            args.scene.display(),
            args.camera.display(),
            match e {
                DepthError::EmptyScene => "",
                _ => "; --allow-implausible-camera renders it anyway",
            }
        ))
    })?;
    step.finish_and_clear();
    let budget = args
        .max_memory
        .unwrap_or_else(crate::memory::default_budget);
    crate::memory::check(
        &format!(
            "rendering {} × {} pixels at {} × {} rays each (camera '{}')",
            camera.model.width(),
            camera.model.height(),
            args.samples,
            args.samples,
            args.camera.display()
        ),
        RayGrid::memory_bytes(&camera.model, args.samples),
        budget,
    )?;
    let step = ui.step("tracing rays");
    let rays = RayGrid::new(&camera.model, &geo_pose.pose, args.samples);
    let (maps, stats) = renderer.render(&rays);
    step.finish_and_clear();
    let [hit, ..] = maps.class_counts();
    let hit_fraction = hit as f64 / maps.class.len().max(1) as f64;
    if hit_fraction < MIN_HIT_FRACTION && !args.allow_implausible_camera {
        return Err(Failure::usage(format!(
            "camera '{}' sees scene '{}' in {hit} of its {} pixels ({:.2} %, under {} %): its \
             pose or intrinsics (fx {}, fy {}) are wrong, or the scene does not reach where it \
             looks; --allow-implausible-camera writes the maps anyway",
            args.camera.display(),
            args.scene.display(),
            maps.class.len(),
            100.0 * hit_fraction,
            100.0 * MIN_HIT_FRACTION,
            camera.model.fx(),
            camera.model.fy()
        )));
    }

    if let Some(bin_width) = args.bin_width {
        let farthest = maps
            .range
            .iter()
            .copied()
            .filter(|r| r.is_finite())
            .fold(0.0f32, f32::max);
        crate::memory::check(
            &format!(
                "the depth histogram to {farthest:.0} m in bins of --bin-width {bin_width:e} m"
            ),
            Histogram::memory_bytes(f64::from(farthest), bin_width),
            budget,
        )?;
    }
    let step = ui.step("writing the maps");
    let mut set = OutputSet::new(&args.out).map_err(Failure::failed)?;
    let mut staged = HashMap::new();
    for name in names::ALL {
        staged.insert(name, set.path(name).map_err(Failure::failed)?);
    }
    let inputs = json!({
        "camera": args.camera.display().to_string(),
        "scene": args.scene.display().to_string(),
        "mask": args.mask.as_ref().map(|m| m.display().to_string()),
        "mask_threshold": args.mask.as_ref().map(|_| args.mask_threshold),
    });
    let output_options = OutputOptions {
        command: crate::invocation(),
        inputs,
        mask: mask
            .as_deref()
            .zip(args.mask.as_ref().map(|m| m.display().to_string())),
        bin_width_m: args.bin_width,
        samples: args.samples,
        max_range_m: args.max_range,
        peak_memory_bytes: peak_memory_bytes(),
    };
    let summary = write_depth_folder(&|name| staged[name].clone(), &maps, &stats, &output_options)
        .map_err(Failure::failed)?;
    set.commit().map_err(Failure::failed)?;
    step.finish_and_clear();
    print_summary(&summary, &args);
    Ok(())
}

/// The scene must be in the camera's CRS: positions are compared as numbers.
fn check_crs(camera_crs: &str, scene_crs: &str, args: &DepthArgs) -> Result<(), Failure> {
    let same = match (
        Crs::from_user_input(camera_crs),
        Crs::from_user_input(scene_crs),
    ) {
        (Ok(a), Ok(b)) => a.is_same(&b),
        _ => camera_crs.trim().eq_ignore_ascii_case(scene_crs.trim()),
    };
    if same {
        return Ok(());
    }
    Err(Failure::usage(format!(
        "scene '{}' is in {scene_crs} but camera '{}' is posed in {camera_crs}: mesh the scene \
         in the camera's CRS (`sitecast mesh --camera {}`)",
        args.scene.display(),
        args.camera.display(),
        args.camera.display()
    )))
}

fn print_summary(s: &DepthSummary, args: &DepthArgs) {
    let p = &s.pixels;
    summary!(
        "{} × {} pixels: {} hit ({:.1} %), {} sky, {} beyond the model, {} without a ray",
        s.image_size[0],
        s.image_size[1],
        p.hit,
        100.0 * s.hit_fraction,
        p.sky,
        p.beyond_model,
        p.no_ray
    );
    if let Some(r) = &s.range {
        summary!(
            "range: min {:.1} m, median {:.1} m, max {:.1} m",
            r.min_m,
            r.median_m,
            r.max_m
        );
    }
    if let Some(f) = &s.exponential_fit {
        summary!(
            "exponential fit over {} pixels: η = {:.4e} ± {:.1e} /m (KS distance {:.3}; uniform: {:.3})",
            f.count,
            f.eta_per_m,
            f.eta_std_error_per_m,
            f.ks_distance,
            s.uniform_fit.map_or(f64::NAN, |u| u.ks_distance)
        );
    }
    let f = &s.figures;
    summary!(
        "{} triangles, BVH {:.2} s, {} rays in {:.3} s ({:.1} M rays/s)",
        f.render.triangles,
        f.render.bvh_build_s,
        f.render.rays,
        f.render.trace_s,
        f.rays_per_s / 1e6
    );
    summary!("wrote {}", args.out.display());
}
