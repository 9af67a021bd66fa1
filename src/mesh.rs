//! `sitecast mesh`: the 3D model of a camera's surroundings, from a DTM, building footprints
//! and added meshes, written as `scene.glb`, `scene.obj`, `objects.csv` and `scene.json`.
//!
//! Everything is read and built first; the output folder is created and written only when the
//! scene is complete, so bad input (exit 2) leaves nothing behind, and the four files are
//! written as one [`OutputSet`]: they replace a previous scene together or not at all. A DTM
//! in another horizontal CRS is warped onto a grid in the site CRS as it is read. Positions
//! are shifted to the scene origin (the camera centre, else the centre at the DTM's height) in
//! f64 before they become f32.

use std::path::{Path, PathBuf};

use clap::{Args, ValueEnum};
use nalgebra::Point3;
use serde_json::{json, Map, Value};
use sitecast_camera::CameraFile;
use sitecast_geo::dtm::RejectedCells;
use sitecast_geo::{
    read_footprints, Bounds2, Crs, Dtm, DtmReadOptions, GeoError, LocalFrame, Transformer,
};
use sitecast_output::OutputSet;
use sitecast_scene::buildings::{
    extrude_buildings, BaseHeight, BuildingOptions, BuildingReport, HeightSource,
};
use sitecast_scene::error::SceneError;
use sitecast_scene::io::{
    read_added_mesh, write_glb, write_obj, write_objects_csv, write_scene_json, FeatureNote,
    SceneSummary, OBJECTS_CSV, SCENE_GLB, SCENE_JSON, SCENE_OBJ,
};
use sitecast_scene::mesh::{Mesh, ObjectInfo, ObjectKind, Scene, FIRST_OBJECT_ID, TERRAIN_ID};
use sitecast_scene::terrain::{terrain_mesh, TerrainOptions, TerrainReport, ViewDependence};

use crate::failure::Failure;
use crate::progress::{summary, Ui};

/// Pixel error bound of the view-dependent simplification when a camera is given without
/// --max-pixel-error: half a pixel, below what a depth map at the camera's resolution shows.
const DEFAULT_MAX_PIXEL_ERROR: f64 = 0.5;

/// At most this many skipped or repaired features are printed; scene.json lists them all.
const MAX_LISTED: usize = 10;

/// Build the 3D model around a camera: terrain TIN, LOD1 buildings, added meshes.
///
/// The terrain is meshed within --radius of the centre: every DTM sample within
/// --full-resolution-radius, an error-bounded TIN beyond (vertical error at most
/// --max-error metres, or, with a camera, growing with distance so it stays under
/// --max-pixel-error pixels in the image). Footprints are extruded to flat-roofed blocks
/// from the ground under them. Object ids: 1 terrain, 2.. buildings, then added meshes.
/// Writes scene.glb (glTF, y up), scene.obj (z up), objects.csv and scene.json into --out.
#[derive(Args)]
pub struct MeshArgs {
    /// The DTM raster (GeoTIFF, VRT…); only the window around the centre is read, and warped
    /// onto a grid in --crs (bilinear, at the DTM's resolution) when it is in another CRS.
    #[arg(long)]
    dtm: PathBuf,
    /// Building footprints (GeoPackage, Shapefile… any OGR polygon source).
    #[arg(long)]
    buildings: Option<PathBuf>,
    /// Layer of --buildings (needed when the source has several).
    #[arg(long, requires = "buildings")]
    layer: Option<String>,
    /// Projected CRS of the scene, e.g. EPSG:2154 (default: the camera pose's CRS).
    #[arg(long)]
    crs: Option<String>,
    /// Centre of the model X,Y in --crs, metres (default: the camera centre).
    #[arg(long, value_parser = parse_coords::<2>, allow_hyphen_values = true)]
    center: Option<[f64; 2]>,
    /// camera.json with a pose: gives the CRS, centre and origin, and drives the
    /// view-dependent simplification.
    #[arg(long)]
    camera: Option<PathBuf>,
    /// Radius of the model around the centre, metres.
    #[arg(long, value_parser = crate::values::positive::<f64>(crate::values::METRES))]
    radius: f64,
    /// Largest vertical error of the terrain TIN, metres.
    #[arg(long, default_value_t = 0.5, value_parser = crate::values::positive::<f64>(crate::values::METRES))]
    max_error: f64,
    /// Largest terrain error seen from the camera, pixels (default 0.5 with --camera).
    #[arg(long, requires = "camera", value_parser = crate::values::positive::<f64>(crate::values::PIXELS))]
    max_pixel_error: Option<f64>,
    /// Every DTM sample within this distance of the centre is kept, metres.
    #[arg(long, default_value_t = 200.0,
          value_parser = crate::values::within(0.0.., "a number of metres ≥ 0"))]
    full_resolution_radius: f64,
    /// Attribute with the building height above the ground, metres.
    #[arg(long, default_value = "HAUTEUR")]
    height_field: String,
    /// Attribute with the number of storeys.
    #[arg(long, default_value = "NB_ETAGES")]
    levels_field: String,
    /// Height sources tried in order, comma-separated or repeated (default:
    /// vertex-z,attribute,levels,default).
    #[arg(long, value_enum, value_delimiter = ',')]
    height_source: Vec<HeightSourceArg>,
    /// Height of one storey for the `levels` source, metres.
    #[arg(long, default_value_t = 3.0, value_parser = crate::values::positive::<f64>(crate::values::METRES))]
    level_height: f64,
    /// Height of buildings for the `default` source, metres.
    #[arg(long, default_value_t = 6.0, value_parser = crate::values::positive::<f64>(crate::values::METRES))]
    default_height: f64,
    /// DTM heights outside MIN,MAX metres are fill values, read as nodata and counted.
    #[arg(long, value_parser = parse_coords::<2>, allow_hyphen_values = true,
          default_value = "-500,9000")]
    plausible_heights: [f64; 2],
    /// A height source giving a building taller than this (metres) is not believed; the next
    /// source is tried and the repair reported.
    #[arg(long, default_value_t = sitecast_scene::buildings::MAX_HEIGHT_M, value_parser = crate::values::positive::<f64>(crate::values::METRES))]
    max_building_height: f64,
    /// Memory the meshing may use: 8G, 512M… (default: half the machine's memory). A DTM
    /// window of more cells than it allows is refused before it is read.
    #[arg(long, value_parser = crate::memory::parse_bytes)]
    max_memory: Option<u64>,
    /// Building base from the DTM under the footprint: `min`, or a percentile such as `p50`.
    #[arg(long, default_value = "min", value_parser = parse_base)]
    base: BaseHeight,
    /// A mesh to add (.obj z up, or .gltf/.glb y up; metres); repeat with one --at each.
    #[arg(long)]
    add_mesh: Vec<PathBuf>,
    /// Where the origin of the matching --add-mesh goes: X,Y,Z in --crs, metres.
    #[arg(long, value_parser = parse_coords::<3>, allow_hyphen_values = true)]
    at: Vec<[f64; 3]>,
    /// Output folder (created if needed).
    #[arg(long)]
    out: PathBuf,
}

/// Where a building's height comes from.
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum HeightSourceArg {
    /// The footprint vertices' Z (BD TOPO: gutter altitude).
    VertexZ,
    /// --height-field, metres above the ground.
    Attribute,
    /// --levels-field × --level-height.
    Levels,
    /// --default-height.
    Default,
}

/// The camera position and focal length, when a posed camera is given.
struct Viewpoint {
    /// Camera centre in the site CRS, metres.
    centre: [f64; 3],
    /// fx, pixels.
    focal_px: f64,
}

pub fn run(args: MeshArgs, ui: &Ui) -> Result<(), Failure> {
    check_added_meshes(&args)?;
    check_out(&args.out)?;
    let sources = height_sources(&args);
    let (crs, viewpoint) = site_crs_and_camera(&args)?;
    let crs_text = crs
        .authority_code()
        .unwrap_or_else(|| crs.definition().to_string());
    if crs_text.contains(char::is_whitespace) {
        return Err(Failure::usage(format!(
            "--crs '{}': give an authority code such as EPSG:2154 (the scene files record the CRS in one word)",
            crs.definition()
        )));
    }
    let centre = match (args.center, &viewpoint) {
        (Some(c), _) => c,
        (None, Some(v)) => [v.centre[0], v.centre[1]],
        (None, None) => return Err(Failure::usage("give --center X,Y or --camera camera.json")),
    };

    let bar = ui.step("reading the DTM window");
    let budget = args
        .max_memory
        .unwrap_or_else(crate::memory::default_budget);
    let dtm = Dtm::read_site_window(
        &args.dtm,
        centre,
        &crs,
        args.radius,
        &DtmReadOptions {
            plausible_heights_m: args.plausible_heights,
            max_cells: budget / MESH_BYTES_PER_CELL,
            ..DtmReadOptions::default()
        },
    )
    .map_err(|e| match e {
        GeoError::TooManyCells {
            path,
            what,
            width,
            height,
            ..
        } => crate::memory::over_budget(
            &format!(
                "meshing DTM '{}' ({what}: {width} × {height} cells)",
                path.display()
            ),
            width
                .saturating_mul(height)
                .saturating_mul(MESH_BYTES_PER_CELL),
            budget,
        ),
        other => Failure::bad_input(other),
    })?;
    let origin = match &viewpoint {
        Some(v) => v.centre,
        None => {
            let z = dtm.sample_bilinear(centre[0], centre[1]).or_else(|| {
                // Nodata at the centre: the middle of the window's heights is as good an
                // origin, since any origin works and this one keeps offsets small.
                dtm.height_range()
                    .map(|(lo, hi)| 0.5 * (f64::from(lo) + f64::from(hi)))
            });
            let z = z.ok_or_else(|| {
                Failure::usage(format!(
                    "DTM '{}' has no valid height within {} m of the centre",
                    args.dtm.display(),
                    args.radius
                ))
            })?;
            [centre[0], centre[1], z]
        }
    };
    let frame = LocalFrame::at(Point3::from(origin));
    let centre_local = frame.to_local(&Point3::new(centre[0], centre[1], origin[2]));
    let max_pixel_error = viewpoint
        .as_ref()
        .map(|_| args.max_pixel_error.unwrap_or(DEFAULT_MAX_PIXEL_ERROR));

    bar.set_message("meshing the terrain");
    let terrain_options = TerrainOptions {
        max_error_m: args.max_error,
        full_resolution_radius_m: args.full_resolution_radius,
        centre_local: [centre_local.x, centre_local.y],
        radius_m: args.radius,
        view: viewpoint
            .as_ref()
            .zip(max_pixel_error)
            .map(|(v, px)| ViewDependence {
                camera_local: frame.to_local(&Point3::from(v.centre)).into(),
                focal_px: v.focal_px,
                max_pixel_error: px,
            }),
    };
    let (mut mesh, terrain) = terrain_mesh(&dtm, &frame, &terrain_options)
        .map_err(|e| Failure::usage(format!("DTM '{}': {e}", args.dtm.display())))?;
    let mut objects = vec![terrain_object(&mesh, &frame, &args.dtm)];

    let mut repaired: Vec<FeatureNote> = Vec::new();
    let mut skipped: Vec<FeatureNote> = Vec::new();
    let mut footprint_counts = None;
    let mut details = Map::new();
    details.insert("dtm".into(), dtm_json(&dtm, &args.dtm));
    details.insert("terrain".into(), terrain_json(&terrain, &dtm));
    if let Some(path) = &args.buildings {
        bar.set_message("extruding the buildings");
        let window =
            Bounds2::around(centre[0], centre[1], args.radius).map_err(Failure::bad_input)?;
        let footprints = read_footprints(path, args.layer.as_deref(), Some(&window), &crs)
            .map_err(Failure::bad_input)?;
        let options = BuildingOptions {
            sources,
            base: args.base,
            first_id: FIRST_OBJECT_ID,
            max_height_m: args.max_building_height,
            ..BuildingOptions::default()
        };
        let source_name = path.display().to_string();
        let (buildings, infos, report) =
            extrude_buildings(&footprints, &source_name, &dtm, &frame, &options)
                .map_err(Failure::bad_input)?;
        mesh.append(&buildings);
        objects.extend(infos);
        skipped.extend(report.skipped.iter().map(|(name, reason)| FeatureNote {
            feature_id: name.clone(),
            reason: reason.clone(),
        }));
        repaired = notes_per_feature(&report.repaired);
        let counts: Map<String, Value> = report
            .height_source_counts
            .iter()
            .map(|(label, n)| (label.clone(), json!(n)))
            .collect();
        details.insert(
            "buildings".into(),
            json!({
                "source": source_name,
                "layer": footprints.layer,
                "read": report.read,
                "built": report.built,
                "repaired": report.repaired_features,
                "skipped": report.skipped.len(),
                "height_source_counts": counts,
            }),
        );
        footprint_counts = Some(report);
    }

    bar.set_message("adding meshes");
    // Added meshes take the ids after the buildings'.
    let first_added = objects
        .iter()
        .map(|o| o.id + 1)
        .max()
        .unwrap_or(FIRST_OBJECT_ID)
        .max(FIRST_OBJECT_ID);
    for ((path, at), id) in args.add_mesh.iter().zip(&args.at).zip(first_added..) {
        let (added, info) = read_added_mesh(path, *at, &frame, id).map_err(Failure::bad_input)?;
        mesh.append(&added);
        objects.push(info);
    }
    bar.finish_and_clear();

    let scene = Scene {
        crs: crs_text,
        origin,
        mesh,
        objects,
    };
    let mut summary = SceneSummary::of_scene(&scene);
    summary.simplification.max_error_m = Some(args.max_error);
    summary.simplification.max_pixel_error = max_pixel_error;
    summary.simplification.measured_max_error_m = Some(terrain.max_error_m);
    summary.repaired = repaired;
    summary.skipped = skipped;
    summary.command = crate::invocation();
    summary.inputs = inputs(&args);
    summary.files = [SCENE_GLB, SCENE_OBJ, OBJECTS_CSV, SCENE_JSON]
        .map(String::from)
        .to_vec();
    summary.details = details;

    let bar = ui.step("writing the scene");
    let mut set = OutputSet::new(&args.out).map_err(Failure::failed)?;
    write_staged(&mut set, SCENE_GLB, |p| write_glb(&scene, p))?;
    write_staged(&mut set, SCENE_OBJ, |p| write_obj(&scene, p))?;
    write_staged(&mut set, OBJECTS_CSV, |p| {
        write_objects_csv(&scene.objects, p)
    })?;
    write_staged(&mut set, SCENE_JSON, |p| write_scene_json(p, &summary))?;
    set.commit().map_err(Failure::failed)?;
    bar.finish_and_clear();
    print_summary(
        &summary,
        (&terrain, &error_reference(&dtm)),
        (dtm.rejected_cells(), args.plausible_heights),
        footprint_counts.as_ref(),
        &args.out,
    );
    Ok(())
}

/// Refuses an --out that cannot hold the scene — a file, a path through a file, a folder where
/// one of the scene's files goes — before anything is read, naming the path (it was "File
/// exists" with exit 1 once the scene was built).
fn check_out(out: &Path) -> Result<(), Failure> {
    let file = out
        .ancestors()
        .find(|p| !p.as_os_str().is_empty() && std::fs::metadata(p).is_ok_and(|m| !m.is_dir()));
    if let Some(file) = file {
        let what = if file == out {
            String::new()
        } else {
            format!(": '{}' in its path", file.display())
        };
        return Err(Failure::usage(format!(
            "--out '{}'{what} is a file, not a folder; give a folder for the scene",
            out.display()
        )));
    }
    for name in [SCENE_GLB, SCENE_OBJ, OBJECTS_CSV, SCENE_JSON] {
        let path = out.join(name);
        if path.is_dir() {
            return Err(Failure::usage(format!(
                "--out '{}': '{}' is a folder where the scene's {name} goes; move it away",
                out.display(),
                path.display()
            )));
        }
    }
    Ok(())
}

/// One note per feature: its repairs, in order, joined by "; " (`repairs` holds a feature's
/// repairs one after another).
fn notes_per_feature(repairs: &[(String, String)]) -> Vec<FeatureNote> {
    let mut notes: Vec<FeatureNote> = Vec::new();
    for (name, what) in repairs {
        match notes.last_mut() {
            Some(note) if &note.feature_id == name => {
                note.reason.push_str("; ");
                note.reason.push_str(what);
            }
            _ => notes.push(FeatureNote {
                feature_id: name.clone(),
                reason: what.clone(),
            }),
        }
    }
    notes
}

/// Memory bytes per DTM cell of the window meshed: measured 155 at full refinement (the
/// fixture DTM meshed with --max-error 0.00001 at radius 1900 m less at 400 m: 85.7 MB over
/// 552 000 cells, peak RSS: the heights, the TIN's candidates and triangles, the scene),
/// rounded up.
const MESH_BYTES_PER_CELL: u64 = 256;

/// Each added mesh needs its position (numbers are checked as they are parsed).
fn check_added_meshes(args: &MeshArgs) -> Result<(), Failure> {
    if args.add_mesh.len() != args.at.len() {
        return Err(Failure::usage(format!(
            "{} --add-mesh but {} --at: give one --at X,Y,Z per added mesh",
            args.add_mesh.len(),
            args.at.len()
        )));
    }
    Ok(())
}

/// The height sources in order, with the field names and heights of the command line.
fn height_sources(args: &MeshArgs) -> Vec<HeightSource> {
    let order: &[HeightSourceArg] = if args.height_source.is_empty() {
        &[
            HeightSourceArg::VertexZ,
            HeightSourceArg::Attribute,
            HeightSourceArg::Levels,
            HeightSourceArg::Default,
        ]
    } else {
        &args.height_source
    };
    order
        .iter()
        .map(|s| match s {
            HeightSourceArg::VertexZ => HeightSource::VertexZ,
            HeightSourceArg::Attribute => HeightSource::Attribute(args.height_field.clone()),
            HeightSourceArg::Levels => HeightSource::Levels {
                field: args.levels_field.clone(),
                level_height_m: args.level_height,
            },
            HeightSourceArg::Default => HeightSource::Default(args.default_height),
        })
        .collect()
}

/// The site CRS (--crs, else the camera pose's) and the camera centre in it.
fn site_crs_and_camera(args: &MeshArgs) -> Result<(Crs, Option<Viewpoint>), Failure> {
    let camera = args
        .camera
        .as_ref()
        .map(|path| {
            let file = CameraFile::read(path).map_err(Failure::bad_input)?;
            let pose = file.pose.ok_or_else(|| {
                Failure::usage(format!(
                    "camera '{}' has no pose; georeference it first (sitecast calibrate georef or pnp)",
                    path.display()
                ))
            })?;
            Ok::<_, Failure>((path, file.model.fx(), pose))
        })
        .transpose()?;
    let definition = match (&args.crs, &camera) {
        (Some(c), _) => c.clone(),
        (None, Some((_, _, pose))) => pose.crs.clone(),
        (None, None) => return Err(Failure::usage("give --crs (e.g. EPSG:2154) or --camera")),
    };
    let crs = Crs::from_user_input(&definition).map_err(Failure::bad_input)?;
    if !crs.is_projected() {
        return Err(Failure::usage(format!(
            "CRS '{definition}' is not projected; the scene needs metres (e.g. EPSG:2154)"
        )));
    }
    let viewpoint = match camera {
        None => None,
        Some((path, focal_px, pose)) => {
            let c = pose.pose.centre();
            let mut centre = [c.x, c.y, c.z];
            if pose.crs != definition {
                let pose_crs = Crs::from_user_input(&pose.crs).map_err(|e| {
                    Failure::usage(format!("camera '{}': pose CRS: {e}", path.display()))
                })?;
                centre = Transformer::new(&pose_crs, &crs)
                    .and_then(|t| t.transform_point(centre))
                    .map_err(|e| Failure::usage(format!("camera '{}': {e}", path.display())))?;
            }
            Some(Viewpoint { centre, focal_px })
        }
    };
    Ok((crs, viewpoint))
}

/// Runs a scene writer on the staged path of `name` in `set`; its error names the file's
/// final path, the one the user knows (a failed set leaves nothing there).
fn write_staged(
    set: &mut OutputSet,
    name: &str,
    write: impl FnOnce(&Path) -> Result<(), SceneError>,
) -> Result<(), Failure> {
    let staged = set.path(name).map_err(Failure::failed)?;
    write(&staged).map_err(|e| match e {
        SceneError::Write { reason, .. } => Failure::failed(SceneError::Write {
            path: set.final_path(name),
            reason,
        }),
        other => Failure::failed(other),
    })
}

/// The `dtm` section of scene.json: the raster, its CRS, and the grid meshed (warped onto the
/// site CRS when the raster is in another one).
fn dtm_json(dtm: &Dtm, path: &Path) -> Value {
    let code = |c: &Crs| c.authority_code().unwrap_or_else(|| c.name());
    let r = dtm.reprojection();
    json!({
        "source": path.display().to_string(),
        "crs": code(r.map_or(dtm.crs(), |r| &r.source_crs)),
        "reprojected": r.is_some(),
        "resampling": r.map(|_| "bilinear"),
        "width": dtm.width(),
        "height": dtm.height(),
        "cell_size": dtm.cell_size(),
        "vertical_warning": r.and_then(|r| r.vertical_warning.clone()),
        "rejected_cells": {
            "non_finite": dtm.rejected_cells().non_finite,
            "implausible": dtm.rejected_cells().implausible,
        },
    })
}

/// The terrain's row of objects.csv: its altitude range.
fn terrain_object(mesh: &Mesh, frame: &LocalFrame, dtm: &Path) -> ObjectInfo {
    let z = frame.origin().z;
    let (lo, hi) = mesh
        .positions
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(f64::from(p[2])), hi.max(f64::from(p[2])))
        });
    let range = (lo <= hi).then_some((z + lo, z + hi));
    ObjectInfo {
        id: TERRAIN_ID,
        kind: ObjectKind::Terrain,
        source: dtm.display().to_string(),
        feature_id: None,
        base_z: range.map(|r| r.0),
        top_z: range.map(|r| r.1),
        footprint_area_m2: None,
    }
}

/// What the terrain's error is measured against: the DTM's own cells, or, for a DTM in another
/// CRS, the grid it was warped to — whose bilinear resampling of the source samples is not
/// counted in the error (issue 15 measured 5.96 m against a real 3″ DEM's samples with
/// --max-error 1.0).
fn error_reference(dtm: &Dtm) -> String {
    let code = |c: &Crs| c.authority_code().unwrap_or_else(|| c.name());
    match dtm.reprojection() {
        None => "the DTM's cells".to_string(),
        Some(r) => format!(
            "the DTM warped from {} to {} (bilinear), not its source samples",
            code(&r.source_crs),
            code(dtm.crs())
        ),
    }
}

fn terrain_json(t: &TerrainReport, dtm: &Dtm) -> Value {
    json!({
        "triangles": t.triangles,
        "vertices": t.vertices,
        "max_error_m": t.max_error_m,
        "max_error_against": error_reference(dtm),
        "nodata_cells": t.nodata_cells,
        "holes": t.holes,
        "seconds": t.seconds,
    })
}

fn inputs(args: &MeshArgs) -> Vec<String> {
    std::iter::once(&args.dtm)
        .chain(&args.buildings)
        .chain(&args.camera)
        .chain(&args.add_mesh)
        .map(|p| p.display().to_string())
        .collect()
}

/// `error_against`: what the terrain error is measured against; `rejected`: the DTM cells read
/// as nodata for want of a usable height, and the plausible
/// range used; `footprints`: what became of the footprints, with --buildings.
fn print_summary(
    summary: &SceneSummary,
    (terrain, error_against): (&TerrainReport, &str),
    rejected: (RejectedCells, [f64; 2]),
    footprints: Option<&BuildingReport>,
    out: &Path,
) {
    let s = &summary.simplification;
    let bound = match s.max_pixel_error {
        Some(px) => format!(
            "{} m, {px} px from the camera",
            s.max_error_m.unwrap_or_default()
        ),
        None => format!("{} m", s.max_error_m.unwrap_or_default()),
    };
    summary!(
        "terrain    {} triangles, {} vertices; measured max error {:.3} m against {} (bound {bound}); {} nodata cells in {} holes",
        terrain.triangles, terrain.vertices, terrain.max_error_m, error_against, terrain.nodata_cells, terrain.holes
    );
    let (cells, [lowest, highest]) = rejected;
    if cells.non_finite > 0 {
        summary!(
            "  {} DTM cells hold NaN or an infinity that is not the band's nodata value: read as nodata",
            cells.non_finite
        );
    }
    if cells.implausible > 0 {
        summary!(
            "  {} DTM cells hold heights outside [{lowest}, {highest}] m (--plausible-heights): read as nodata",
            cells.implausible
        );
    }
    let o = &summary.objects;
    let footprints = footprints.map_or_else(String::new, |r| {
        format!(
            "; {} footprints read: {} built ({} after a repair), {} skipped",
            r.read,
            r.built,
            r.repaired_features,
            r.skipped.len()
        )
    });
    summary!(
        "objects    {} buildings, {} added{footprints}",
        o.buildings,
        o.added
    );
    for (what, notes) in [
        ("skipped", &summary.skipped),
        ("repaired", &summary.repaired),
    ] {
        for n in notes.iter().take(MAX_LISTED) {
            summary!("  {what} {}: {}", n.feature_id, n.reason);
        }
        if notes.len() > MAX_LISTED {
            summary!(
                "  … and {} more {what} (all in {SCENE_JSON})",
                notes.len() - MAX_LISTED
            );
        }
    }
    let [x, y, z] = summary.origin;
    summary!(
        "scene      {} triangles, {} vertices, {} objects; origin {x:.3}, {y:.3}, {z:.3} ({}) → {}",
        summary.triangles,
        summary.vertices,
        o.total,
        summary.crs,
        out.display()
    );
}

/// `N` comma-separated finite numbers.
fn parse_coords<const N: usize>(text: &str) -> Result<[f64; N], String> {
    let values: Vec<f64> = text
        .split(',')
        .map(|s| s.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("'{text}': {e}"))?;
    let names = ["X", "Y", "Z"][..N].join(",");
    values
        .try_into()
        .ok()
        .filter(|v: &[f64; N]| v.iter().all(|c| c.is_finite()))
        .ok_or_else(|| format!("'{text}': expected {N} finite numbers {names}"))
}

/// `min` or `pNN` (a percentile in [0, 100]).
fn parse_base(text: &str) -> Result<BaseHeight, String> {
    if text == "min" {
        return Ok(BaseHeight::Minimum);
    }
    text.strip_prefix('p')
        .and_then(|p| p.parse::<f64>().ok())
        .filter(|p| (0.0..=100.0).contains(p))
        .map(BaseHeight::Percentile)
        .ok_or_else(|| format!("'{text}': expected min or a percentile p0 … p100 (e.g. p50)"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coordinates_and_bases_parse_or_explain() {
        assert_eq!(parse_coords::<2>("628000.5, -3").unwrap(), [628000.5, -3.0]);
        assert!(parse_coords::<3>("1,2").unwrap_err().contains("X,Y,Z"));
        assert!(parse_coords::<2>("1,nan").is_err());
        assert_eq!(parse_base("min").unwrap(), BaseHeight::Minimum);
        assert_eq!(parse_base("p50").unwrap(), BaseHeight::Percentile(50.0));
        assert!(parse_base("p101").is_err());
        assert!(parse_base("median").is_err());
    }
}
