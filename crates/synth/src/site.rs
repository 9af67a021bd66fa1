//! A whole synthetic site: DTM raster, building layer, true camera and a ground-truth manifest.

use std::path::{Path, PathBuf};

use nalgebra::Point3;
use serde::Serialize;
use sitecast_camera::{CameraFile, CameraModel, Distortion, GeoPose, Pose};
use sitecast_geo::{
    write_footprints_gpkg, write_geotiff_f32, AttrValue, Crs, FieldKind, FootprintFeature, Polygon,
};

use crate::buildings::{plan_buildings, BuildingKind, BuildingPlan, Quirk};
use crate::terrain::TerrainModel;
use crate::SynthError;

/// The projected CRS of every synthetic site: RGF93 v1 / Lambert-93.
pub const SITE_CRS: &str = "EPSG:2154";
/// What the heights of the DTM, the footprints and the camera refer to.
pub const VERTICAL_REFERENCE: &str = "EPSG:5720 (NGF-IGN69 height)";
/// Lambert-93 coordinates of the site centre (the camera's ground position), near Trappes,
/// where the MATILDA database of the paper was recorded. The large northing is deliberate: it
/// exercises the local-origin handling of every later step.
pub const SITE_CENTRE: [f64; 2] = [628_000.0, 6_848_000.0];
/// Height of the camera above the ground, metres.
pub const MAST_HEIGHT_M: f64 = 12.0;
/// DTM nodata value.
pub const NODATA: f64 = -9999.0;
/// Name of the building layer, as in BD TOPO.
pub const BUILDING_LAYER: &str = "batiment";

/// How big a site to generate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SiteSize {
    /// 4 km square at 5 m, 1280×720 camera: the committed fixture, tests and the demo.
    Small,
    /// 10 km square at 2 m, 1920×1080 camera: benchmarks.
    Large,
}

impl SiteSize {
    /// Half the width of the DTM, metres.
    pub fn half_extent_m(self) -> f64 {
        match self {
            SiteSize::Small => 2000.0,
            SiteSize::Large => 5000.0,
        }
    }

    /// DTM cell size, metres.
    pub fn cell_size_m(self) -> f64 {
        match self {
            SiteSize::Small => 5.0,
            SiteSize::Large => 2.0,
        }
    }

    /// Number of scattered houses.
    pub fn houses(self) -> usize {
        match self {
            SiteSize::Small => 40,
            SiteSize::Large => 400,
        }
    }

    /// Camera image size `[width, height]`.
    pub fn image_size(self) -> [u32; 2] {
        match self {
            SiteSize::Small => [1280, 720],
            SiteSize::Large => [1920, 1080],
        }
    }
}

/// What to generate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SiteSpec {
    /// Seed of every random choice: the same seed gives byte-identical rasters and layers.
    pub seed: u64,
    /// Extent and resolution.
    pub size: SiteSize,
}

/// Viewing direction of the true camera: yaw (azimuth from north), pitch, roll in degrees.
pub const CAMERA_YAW_PITCH_ROLL_DEG: [f64; 3] = [20.0, -2.5, 0.4];

/// A generated site, in memory.
pub struct Site {
    /// What it was generated from.
    pub spec: SiteSpec,
    /// The analytic terrain behind the DTM.
    pub terrain: TerrainModel,
    /// The buildings, in local coordinates.
    pub buildings: Vec<BuildingPlan>,
    /// The true camera, posed in [`SITE_CRS`].
    pub camera: CameraFile,
}

/// Paths of the files [`Site::write`] wrote.
#[derive(Debug, Clone, Serialize)]
pub struct SiteFiles {
    /// The DTM GeoTIFF.
    pub dtm: PathBuf,
    /// The building GeoPackage.
    pub buildings: PathBuf,
    /// The true camera.
    pub camera: PathBuf,
    /// The ground-truth manifest.
    pub manifest: PathBuf,
}

impl Site {
    /// Generates the site of `spec`; pure computation, no files.
    pub fn generate(spec: SiteSpec) -> Result<Site, SynthError> {
        let half = spec.size.half_extent_m();
        let terrain = TerrainModel::new(spec.seed, half);
        let [yaw, pitch, roll] = CAMERA_YAW_PITCH_ROLL_DEG;
        let buildings = plan_buildings(spec.seed, yaw, half, spec.size.houses(), |e, n| {
            terrain.is_hole(e, n)
        });
        let camera = true_camera(spec.size, terrain.height(0.0, 0.0), [yaw, pitch, roll])?;
        Ok(Site {
            spec,
            terrain,
            buildings,
            camera,
        })
    }

    /// The DTM as a row-major grid, top row (north) first, with [`NODATA`] in the holes.
    /// Returns `(width, height, geotransform, heights)`.
    pub fn dtm_grid(&self) -> (usize, usize, [f64; 6], Vec<f32>) {
        let half = self.spec.size.half_extent_m();
        let cell = self.spec.size.cell_size_m();
        let n = (2.0 * half / cell).round() as usize;
        let geotransform = [
            SITE_CENTRE[0] - half,
            cell,
            0.0,
            SITE_CENTRE[1] + half,
            0.0,
            -cell,
        ];
        let mut heights = Vec::with_capacity(n * n);
        for row in 0..n {
            let north = half - (row as f64 + 0.5) * cell;
            for col in 0..n {
                let east = -half + (col as f64 + 0.5) * cell;
                heights.push(if self.terrain.is_hole(east, north) {
                    NODATA as f32
                } else {
                    self.terrain.height(east, north) as f32
                });
            }
        }
        (n, n, geotransform, heights)
    }

    /// Lowest terrain height under a footprint, from the analytic terrain sampled at its
    /// vertices and on a 1 m grid inside its bounding box.
    pub fn ground_min_z(&self, plan: &BuildingPlan) -> f64 {
        let vertices: Vec<[f64; 2]> = plan.vertices().collect();
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for v in &vertices {
            for k in 0..2 {
                lo[k] = lo[k].min(v[k]);
                hi[k] = hi[k].max(v[k]);
            }
        }
        let mut z = vertices
            .iter()
            .map(|v| self.terrain.height(v[0], v[1]))
            .fold(f64::INFINITY, f64::min);
        let mut e = lo[0];
        while e <= hi[0] {
            let mut n = lo[1];
            while n <= hi[1] {
                z = z.min(self.terrain.height(e, n));
                n += 1.0;
            }
            e += 1.0;
        }
        z
    }

    /// Writes `dtm.tif`, `buildings.gpkg`, `camera.json` and `site.json` into `dir` (created if
    /// missing). Each file is written to a temporary name and renamed, so an interrupted run
    /// never leaves a truncated file under a final name.
    pub fn write(&self, dir: &Path, command: &str) -> Result<SiteFiles, SynthError> {
        std::fs::create_dir_all(dir).map_err(|source| SynthError::CreateDir {
            path: dir.to_path_buf(),
            source,
        })?;
        let crs = Crs::from_user_input(SITE_CRS)?;
        let files = SiteFiles {
            dtm: dir.join("dtm.tif"),
            buildings: dir.join("buildings.gpkg"),
            camera: dir.join("camera.json"),
            manifest: dir.join("site.json"),
        };

        let (width, height, geotransform, heights) = self.dtm_grid();
        write_geotiff_f32(
            &files.dtm,
            width,
            height,
            geotransform,
            &crs,
            &heights,
            Some(NODATA),
        )?;
        let nodata_cells = heights.iter().filter(|&&h| h == NODATA as f32).count();

        let truths: Vec<BuildingTruth> = self.buildings.iter().map(|b| self.truth(b)).collect();
        let features: Vec<FootprintFeature> = self
            .buildings
            .iter()
            .zip(&truths)
            .map(|(plan, truth)| footprint_feature(plan, truth))
            .collect();
        write_footprints_gpkg(
            &files.buildings,
            BUILDING_LAYER,
            &crs,
            &building_fields(),
            &features,
        )?;

        self.camera.write_json(&files.camera)?;

        let manifest = Manifest {
            generator: command,
            seed: self.spec.seed,
            size: self.spec.size,
            crs: SITE_CRS,
            vertical_reference: VERTICAL_REFERENCE,
            centre: [
                SITE_CENTRE[0],
                SITE_CENTRE[1],
                self.terrain.height(0.0, 0.0),
            ],
            files: ManifestFiles {
                dtm: "dtm.tif",
                buildings: "buildings.gpkg",
                building_layer: BUILDING_LAYER,
                camera: "camera.json",
            },
            dtm: DtmSummary {
                width,
                height,
                cell_size_m: self.spec.size.cell_size_m(),
                geotransform,
                nodata_value: NODATA,
                nodata_cells,
                holes: self
                    .terrain
                    .holes()
                    .iter()
                    .map(|h| [h.east, h.north, h.radius])
                    .collect(),
            },
            buildings: truths,
        };
        write_json(&files.manifest, &manifest)?;
        Ok(files)
    }

    fn truth(&self, plan: &BuildingPlan) -> BuildingTruth {
        let ground_min_z = self.ground_min_z(plan);
        BuildingTruth {
            id: plan.id.clone(),
            kind: plan.kind,
            quirks: plan.quirks.clone(),
            distance_m: plan.distance_m(),
            footprint_area_m2: plan.area_m2(),
            height_m: plan.height_m,
            ground_min_z,
            gutter_z: ground_min_z + plan.height_m,
            levels: plan.levels,
        }
    }
}

/// Writes `value` as pretty-printed JSON, atomically.
pub(crate) fn write_json(path: &Path, value: &impl Serialize) -> Result<(), SynthError> {
    let text = serde_json::to_string_pretty(value).map_err(SynthError::Json)?;
    sitecast_output::write_bytes(path, text.as_bytes()).map_err(|source| SynthError::Write {
        path: path.to_path_buf(),
        source,
    })
}

/// The true camera: a pinhole with mild barrel distortion, on a mast above the site centre.
fn true_camera(size: SiteSize, ground_z: f64, ypr: [f64; 3]) -> Result<CameraFile, SynthError> {
    let [w, h] = size.image_size();
    // A 60° horizontal field of view, typical of a road-weather camera.
    let fx = 0.5 * w as f64 / 30f64.to_radians().tan();
    let model = CameraModel::new(
        [w, h],
        fx,
        fx * 1.0005,
        0.5 * (w as f64 - 1.0) + 3.2,
        0.5 * (h as f64 - 1.0) - 2.1,
        0.0,
        Distortion {
            k1: -0.12,
            k2: 0.05,
            p1: 3e-4,
            p2: -2e-4,
            k3: 0.0,
        },
    )?;
    let centre = Point3::new(SITE_CENTRE[0], SITE_CENTRE[1], ground_z + MAST_HEIGHT_M);
    let pose = Pose::from_yaw_pitch_roll_deg(ypr[0], ypr[1], ypr[2], centre);
    Ok(CameraFile {
        model,
        pose: Some(GeoPose {
            crs: SITE_CRS.to_string(),
            vertical_reference: Some(VERTICAL_REFERENCE.to_string()),
            pose,
        }),
        extra: Default::default(),
    })
}

fn building_fields() -> Vec<(String, FieldKind)> {
    [
        ("ID", FieldKind::Text),
        ("NATURE", FieldKind::Text),
        ("USAGE1", FieldKind::Text),
        ("NB_ETAGES", FieldKind::Integer),
        ("HAUTEUR", FieldKind::Real),
        ("Z_MIN_SOL", FieldKind::Real),
        ("Z_MIN_TOIT", FieldKind::Real),
        ("Z_MAX_TOIT", FieldKind::Real),
    ]
    .into_iter()
    .map(|(name, kind)| (name.to_string(), kind))
    .collect()
}

/// The GIS feature of a building, BD TOPO style: footprint vertices carry the gutter altitude
/// as Z, `HAUTEUR` the height above the lowest ground.
fn footprint_feature(plan: &BuildingPlan, truth: &BuildingTruth) -> FootprintFeature {
    let to_world = |ring: &Vec<[f64; 2]>| -> Vec<[f64; 3]> {
        ring.iter()
            .map(|v| [SITE_CENTRE[0] + v[0], SITE_CENTRE[1] + v[1], truth.gutter_z])
            .collect()
    };
    let nature = match plan.kind {
        BuildingKind::Tower => "Tour, donjon",
        _ => "Indifférenciée",
    };
    let height = if plan.quirks.contains(&Quirk::MissingHeightAttribute) {
        AttrValue::Null
    } else {
        AttrValue::Real(plan.height_m)
    };
    FootprintFeature {
        id: plan.id.clone(),
        attributes: vec![
            ("ID".into(), AttrValue::Text(plan.id.clone())),
            ("NATURE".into(), AttrValue::Text(nature.into())),
            ("USAGE1".into(), AttrValue::Text("Résidentiel".into())),
            ("NB_ETAGES".into(), AttrValue::Integer(plan.levels as i64)),
            ("HAUTEUR".into(), height),
            ("Z_MIN_SOL".into(), AttrValue::Real(truth.ground_min_z)),
            ("Z_MIN_TOIT".into(), AttrValue::Real(truth.gutter_z)),
            ("Z_MAX_TOIT".into(), AttrValue::Real(truth.gutter_z)),
        ],
        polygons: plan
            .polygons
            .iter()
            .map(|p| Polygon {
                exterior: to_world(&p.exterior),
                holes: p.holes.iter().map(to_world).collect(),
            })
            .collect(),
    }
}

/// Ground truth of one building, as recorded in `site.json`.
#[derive(Debug, Clone, Serialize)]
pub struct BuildingTruth {
    /// Feature id (`ID` attribute).
    pub id: String,
    /// Shape kind.
    pub kind: BuildingKind,
    /// Deliberate defects of the GIS feature.
    pub quirks: Vec<Quirk>,
    /// Distance from the site centre to the footprint, metres.
    pub distance_m: f64,
    /// Footprint area, square metres.
    pub footprint_area_m2: f64,
    /// Gutter height above the lowest ground, metres.
    pub height_m: f64,
    /// Lowest analytic terrain height under the footprint, metres.
    pub ground_min_z: f64,
    /// Gutter (flat roof) altitude, metres.
    pub gutter_z: f64,
    /// Storeys.
    pub levels: u32,
}

#[derive(Serialize)]
struct Manifest<'a> {
    generator: &'a str,
    seed: u64,
    size: SiteSize,
    crs: &'a str,
    vertical_reference: &'a str,
    centre: [f64; 3],
    files: ManifestFiles<'a>,
    dtm: DtmSummary,
    buildings: Vec<BuildingTruth>,
}

#[derive(Serialize)]
struct ManifestFiles<'a> {
    dtm: &'a str,
    buildings: &'a str,
    building_layer: &'a str,
    camera: &'a str,
}

#[derive(Serialize)]
struct DtmSummary {
    width: usize,
    height: usize,
    cell_size_m: f64,
    geotransform: [f64; 6],
    nodata_value: f64,
    nodata_cells: usize,
    /// (east, north, radius) of each hole relative to the centre, metres.
    holes: Vec<[f64; 3]>,
}
