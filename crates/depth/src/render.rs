//! Rendering the depth, z-depth, object-id and normal maps of a scene through a camera.
//!
//! One ray per pixel centre (or N × N per pixel), through [`CameraModel::unproject`], so lens
//! distortion is part of every ray. Rays are traced in 8 × 8 packets ([`crate::trace`]) in
//! parallel over bands of tiles; each closest hit found in f32 is then recomputed in f64
//! against the same triangle, so ranges carry no f32 rounding of the scene's positions.

use std::time::Instant;

use nalgebra::{Point2, Vector3};
use rayon::prelude::*;
use sitecast_camera::{CameraModel, Pose};
use sitecast_scene::mesh::{Scene, NO_OBJECT};

use crate::bvh::{BuildQuality, Bvh};
use crate::horizon::{Miss, ModelEdge};
use crate::local::LocalScene;
use crate::trace::{trace, Packet, PACKET};

/// Side of a packet's tile, in rays.
const TILE: usize = 8;
/// Most rays per pixel side.
pub const MAX_SAMPLES: u32 = 8;

/// How to render.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderOptions {
    /// N: N × N rays per pixel, on a regular sub-pixel grid (1 = the pixel centre).
    pub samples: u32,
    /// Hits farther than this (metres) are ignored; `None`: no limit.
    pub max_range: Option<f64>,
    /// BVH build preset.
    pub quality: BuildQuality,
    /// Refuse a camera centre inside a closed object or below the terrain
    /// ([`DepthError::CameraInsideObject`], [`DepthError::CameraBelowTerrain`]); default true.
    pub check_camera_placement: bool,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            samples: 1,
            max_range: None,
            quality: BuildQuality::default(),
            check_camera_placement: true,
        }
    }
}

/// What a pixel shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PixelClass {
    /// A surface of the model.
    Hit,
    /// The sky.
    Sky,
    /// Ground beyond the meshed area (not sky: no object, but below the horizon).
    BeyondModel,
    /// No ray: the lens model cannot be inverted there.
    NoRay,
}

/// The maps, row-major, one value per pixel.
#[derive(Debug, Clone)]
pub struct DepthMaps {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Range along the ray, metres; NaN where nothing is hit.
    pub range: Vec<f32>,
    /// Camera-frame z of the hit point (range × the ray's z component), metres; NaN if none.
    pub zdepth: Vec<f32>,
    /// Object id hit, [`NO_OBJECT`] if none.
    pub ids: Vec<u32>,
    /// World-space unit normal of the surface hit (east, north, up; outward, up for terrain),
    /// NaN if none.
    pub normals: Vec<[f32; 3]>,
    /// What each pixel shows.
    pub class: Vec<PixelClass>,
}

impl DepthMaps {
    /// Pixels of each class: (hit, sky, beyond the model, no ray).
    pub fn class_counts(&self) -> [usize; 4] {
        let mut c = [0; 4];
        for k in &self.class {
            c[*k as usize] += 1;
        }
        c
    }
}

/// Figures of a rendering.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RenderStats {
    /// Scene triangles.
    pub triangles: usize,
    /// BVH nodes.
    pub bvh_nodes: usize,
    /// Bytes held by the BVH (nodes and leaf-order triangles).
    pub bvh_bytes: usize,
    /// BVH build, seconds.
    pub bvh_build_s: f64,
    /// Ray generation (unprojection), seconds.
    pub ray_setup_s: f64,
    /// Traversal (closest f32 hit of every ray), seconds.
    pub trace_s: f64,
    /// f64 refinement of the hits, sky/beyond classes and reduction to pixels, seconds.
    pub shade_s: f64,
    /// Rays traced.
    pub rays: usize,
}

impl RenderStats {
    /// Rays per second of the trace.
    pub fn rays_per_second(&self) -> f64 {
        self.rays as f64 / self.trace_s
    }
}

/// A scene prepared for rendering from one camera centre: its BVH and its terrain edge.
pub struct Renderer<'a> {
    local: LocalScene<'a>,
    pose: Pose,
    bvh: Bvh,
    edge: ModelEdge,
    options: RenderOptions,
}

/// Ray directions of the sub-sample grid, camera-relative world frame, f32, in tile order;
/// `None` where the lens model cannot be inverted.
pub struct RayGrid {
    samples: u32,
    width: usize,
    height: usize,
    /// Sub-sample grid size.
    grid_w: usize,
    grid_h: usize,
    /// Tiles per row of the sub-sample grid.
    tiles_x: usize,
    /// `PACKET` directions per tile.
    dirs: Vec<Option<[f32; 3]>>,
    setup_s: f64,
}

impl RayGrid {
    /// The bytes that building a grid for `camera` at `samples` and rendering it allocate at
    /// their peak: the rays' directions and hits (one per sub-sample, in whole tiles) and the
    /// pixel maps (range, z-depth, id, normal, class). For checking a budget before
    /// allocating.
    pub fn memory_bytes(camera: &CameraModel, samples: u32) -> u64 {
        let n = u64::from(samples.clamp(1, MAX_SAMPLES));
        let (w, h) = (u64::from(camera.width()), u64::from(camera.height()));
        let tiles = (w * n).div_ceil(TILE as u64) * (h * n).div_ceil(TILE as u64);
        let rays = tiles * PACKET as u64;
        let per_ray = (std::mem::size_of::<Option<[f32; 3]>>()
            + std::mem::size_of::<Option<(u32, f32)>>()) as u64;
        let per_pixel = (4 + 4 + 4 + 12 + std::mem::size_of::<PixelClass>()) as u64;
        rays.saturating_mul(per_ray)
            .saturating_add((w * h).saturating_mul(per_pixel))
    }

    /// The rays of `camera` at `pose` with `samples` × `samples` rays per pixel.
    pub fn new(camera: &CameraModel, pose: &Pose, samples: u32) -> RayGrid {
        let start = Instant::now();
        let n = samples.clamp(1, MAX_SAMPLES) as usize;
        let (width, height) = (camera.width() as usize, camera.height() as usize);
        let (grid_w, grid_h) = (width * n, height * n);
        let tiles_x = grid_w.div_ceil(TILE);
        let tiles_y = grid_h.div_ceil(TILE);
        let to_world = pose.rotation_world_to_camera().inverse();
        let mut dirs = vec![None; tiles_x * tiles_y * PACKET];
        dirs.par_chunks_mut(PACKET)
            .enumerate()
            .for_each(|(tile, out)| {
                let (tx, ty) = (tile % tiles_x, tile / tiles_x);
                for (i, slot) in out.iter_mut().enumerate() {
                    let (sx, sy) = (tx * TILE + i % TILE, ty * TILE + i / TILE);
                    if sx >= grid_w || sy >= grid_h {
                        continue;
                    }
                    let pixel = sub_sample_position(sx, sy, n);
                    *slot = camera.unproject(&pixel).ok().map(|d| {
                        let w = to_world * d.into_inner();
                        [w.x as f32, w.y as f32, w.z as f32]
                    });
                }
            });
        RayGrid {
            samples: n as u32,
            width,
            height,
            grid_w,
            grid_h,
            tiles_x,
            dirs,
            setup_s: start.elapsed().as_secs_f64(),
        }
    }

    /// Rays in the grid (sub-samples inside the image).
    pub fn ray_count(&self) -> usize {
        self.grid_w * self.grid_h
    }

    /// Tile and lane of sub-sample `(sx, sy)`.
    fn slot(&self, sx: usize, sy: usize) -> usize {
        ((sy / TILE) * self.tiles_x + sx / TILE) * PACKET + (sy % TILE) * TILE + sx % TILE
    }
}

/// Position of sub-sample `(sx, sy)` of an `n` × `n` grid per pixel: pixel centres at
/// integers, sub-samples at the centres of an n × n split of the pixel.
fn sub_sample_position(sx: usize, sy: usize, n: usize) -> Point2<f64> {
    let offset = |s: usize| (s / n) as f64 + ((s % n) as f64 + 0.5) / n as f64 - 0.5;
    Point2::new(offset(sx), offset(sy))
}

/// One traced sub-sample.
#[derive(Clone, Copy)]
enum Sample {
    Hit {
        range: f64,
        zdepth: f64,
        id: u32,
        normal: [f64; 3],
    },
    Miss(Miss),
    NoRay,
}

/// Where a camera centre is with respect to the scene's closed objects and terrain.
enum Placement {
    Free,
    InsideObject(u32),
    /// Below the terrain, by this many metres.
    BelowTerrain(f64),
}

/// Why a scene cannot be rendered from a camera.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DepthError {
    /// The scene has no triangles.
    #[error(
        "the scene has no triangles: nothing to render (is it the output of `sitecast mesh`?)"
    )]
    EmptyScene,
    /// The camera centre is inside a closed object.
    #[error(
        "the camera centre is inside object {id}{}: its pose or the scene is wrong (check the \
         camera height and the building heights)",
        feature.as_ref().map_or(String::new(), |f| format!(" (feature {f})"))
    )]
    CameraInsideObject {
        /// The object id.
        id: u32,
        /// Its feature id in the source layer, if known.
        feature: Option<String>,
    },
    /// The camera centre is under the terrain surface.
    #[error(
        "the camera centre is {depth_m:.2} m below the terrain surface: its height or the \
         DTM's vertical reference is wrong (a GPS ellipsoidal height in a DTM of orthometric \
         heights is 45–50 m off in France)"
    )]
    CameraBelowTerrain {
        /// How far below the surface, metres.
        depth_m: f64,
    },
}

impl<'a> Renderer<'a> {
    /// Prepares `scene` for rendering from `pose`'s centre: shifts it to the centre in f64,
    /// builds the BVH and finds the terrain edge.
    ///
    /// # Errors
    /// [`DepthError::EmptyScene`] without triangles; unless
    /// [`RenderOptions::check_camera_placement`] is off, [`DepthError::CameraInsideObject`]
    /// when the camera centre is inside a closed object (a building, seen from inside) and
    /// [`DepthError::CameraBelowTerrain`] when it is under the terrain.
    pub fn new(
        scene: &'a Scene,
        pose: &Pose,
        options: RenderOptions,
    ) -> Result<Renderer<'a>, DepthError> {
        if scene.mesh.triangles.is_empty() {
            return Err(DepthError::EmptyScene);
        }
        let renderer = Self::prepare(scene, pose, options);
        if options.check_camera_placement {
            match renderer.placement() {
                Placement::Free => {}
                Placement::InsideObject(id) => {
                    let feature = scene
                        .objects
                        .iter()
                        .find(|o| o.id == id)
                        .and_then(|o| o.feature_id.clone());
                    return Err(DepthError::CameraInsideObject { id, feature });
                }
                Placement::BelowTerrain(depth_m) => {
                    return Err(DepthError::CameraBelowTerrain { depth_m })
                }
            }
        }
        Ok(renderer)
    }

    fn prepare(scene: &'a Scene, pose: &Pose, options: RenderOptions) -> Renderer<'a> {
        let local = LocalScene::new(scene, pose.centre());
        let bvh = Bvh::build_with(
            local.triangle_count(),
            |t| local.triangle_f32(t),
            options.quality,
        );
        let edge = ModelEdge::of(&local);
        Renderer {
            local,
            pose: *pose,
            bvh,
            edge,
            options,
        }
    }

    /// The BVH.
    pub fn bvh(&self) -> &Bvh {
        &self.bvh
    }

    /// Where the camera centre is, from five rays: straight up and four horizontal ones. It is
    /// inside an object when all five first meet that object's faces from behind (its roof
    /// from below, its walls from inside; LOD1 extrusions have no floor, so straight down
    /// says nothing), and below the terrain when the ray straight up first meets the terrain
    /// from below (a height field has no overhang).
    fn placement(&self) -> Placement {
        const DIRECTIONS: [[f32; 3]; 5] = [
            [0.0, 0.0, 1.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [-1.0, 0.0, 0.0],
            [0.0, -1.0, 0.0],
        ];
        let mut p = Packet::default();
        for (lane, d) in DIRECTIONS.iter().enumerate() {
            p.set(lane, *d, f32::INFINITY);
        }
        trace(&self.bvh, &mut p, &mut Vec::new());
        // (object, distance) of a lane's first hit when it meets the face from behind.
        let from_behind = |lane: usize| {
            let (tri, t) = p.hit(lane)?;
            let source = self.bvh.source[tri as usize] as usize;
            let n = normal(&self.local.triangle(source));
            let d = DIRECTIONS[lane].map(f64::from);
            let facing = n.x * d[0] + n.y * d[1] + n.z * d[2];
            (facing > 0.0).then(|| (self.local.object_id(source), f64::from(t)))
        };
        match from_behind(0) {
            Some((id, t)) if id == sitecast_scene::mesh::TERRAIN_ID => Placement::BelowTerrain(t),
            Some((id, _))
                if (1..DIRECTIONS.len()).all(|l| from_behind(l).is_some_and(|h| h.0 == id)) =>
            {
                Placement::InsideObject(id)
            }
            _ => Placement::Free,
        }
    }

    /// Traces every ray of `rays` and reduces the sub-samples to pixels.
    pub fn render(&self, rays: &RayGrid) -> (DepthMaps, RenderStats) {
        let start = Instant::now();
        let t_max = self.options.max_range.map_or(f32::INFINITY, |m| m as f32);
        // Pass 1, the traversal: the closest triangle and its f32 distance per ray.
        let mut hits = vec![None; rays.dirs.len()];
        hits.par_chunks_mut(PACKET)
            .zip(rays.dirs.par_chunks(PACKET))
            .for_each_init(
                || (Packet::default(), Vec::new()),
                |(packet, stack), (out, dirs)| {
                    packet.clear();
                    for (i, d) in dirs.iter().enumerate() {
                        if let Some(d) = d {
                            packet.set(i, *d, t_max);
                        }
                    }
                    trace(&self.bvh, packet, stack);
                    for (i, slot) in out.iter_mut().enumerate() {
                        *slot = packet.hit(i);
                    }
                },
            );
        let trace_s = start.elapsed().as_secs_f64();
        // Pass 2: f64 hits, miss classes, pixels.
        let start = Instant::now();
        let maps = self.reduce(rays, &hits);
        let stats = RenderStats {
            triangles: self.local.triangle_count(),
            bvh_nodes: self.bvh.node_count(),
            bvh_bytes: self.bvh.memory_bytes(),
            bvh_build_s: self.bvh.build_seconds(),
            ray_setup_s: rays.setup_s,
            trace_s,
            shade_s: start.elapsed().as_secs_f64(),
            rays: rays.ray_count(),
        };
        (maps, stats)
    }

    /// The f64 hit of unit direction `d` with the triangle found in f32 at distance `t32`.
    fn refine(&self, tri: u32, t32: f32, d: &Vector3<f64>, cam_z: &Vector3<f64>) -> Sample {
        let t = self.bvh.source[tri as usize] as usize;
        let v = self.local.triangle(t);
        let n = (v[1] - v[0]).cross(&(v[2] - v[0]));
        let den = n.dot(d);
        let range = if den != 0.0 {
            n.dot(&v[0]) / den
        } else {
            f64::from(t32)
        };
        let unit = n.normalize();
        Sample::Hit {
            range,
            zdepth: range * d.dot(cam_z),
            id: self.local.object_id(t),
            normal: [unit.x, unit.y, unit.z],
        }
    }

    /// Pixels from sub-samples: a pixel is hit when at least half its rays hit (range,
    /// z-depth and normal averaged over them, the most frequent id); otherwise it shows what
    /// most of its missing rays saw.
    fn reduce(&self, rays: &RayGrid, hits: &[Option<(u32, f32)>]) -> DepthMaps {
        let r = self.pose.rotation_world_to_camera();
        let cam_z = Vector3::new(r[(2, 0)], r[(2, 1)], r[(2, 2)]);
        let sample = |slot: usize| {
            let Some(d) = rays.dirs[slot] else {
                return Sample::NoRay;
            };
            let d = Vector3::new(d[0] as f64, d[1] as f64, d[2] as f64).normalize();
            match hits[slot] {
                Some((tri, t)) => self.refine(tri, t, &d, &cam_z),
                None => Sample::Miss(self.edge.classify([d.x, d.y, d.z])),
            }
        };
        let (w, h, n) = (rays.width, rays.height, rays.samples as usize);
        let pixels = w * h;
        let mut maps = DepthMaps {
            width: w as u32,
            height: h as u32,
            range: vec![f32::NAN; pixels],
            zdepth: vec![f32::NAN; pixels],
            ids: vec![NO_OBJECT; pixels],
            normals: vec![[f32::NAN; 3]; pixels],
            class: vec![PixelClass::NoRay; pixels],
        };
        let rows = maps
            .range
            .par_chunks_mut(w)
            .zip(maps.zdepth.par_chunks_mut(w))
            .zip(maps.ids.par_chunks_mut(w))
            .zip(maps.normals.par_chunks_mut(w))
            .zip(maps.class.par_chunks_mut(w))
            .enumerate();
        rows.for_each(|(y, ((((range, zdepth), ids), normals), class))| {
            let mut ids_seen: Vec<(u32, usize)> = Vec::new();
            for x in 0..w {
                let (mut hits, mut sky, mut beyond) = (0usize, 0usize, 0usize);
                let (mut r_sum, mut z_sum, mut n_sum) = (0.0, 0.0, [0.0f64; 3]);
                ids_seen.clear();
                for sy in y * n..(y + 1) * n {
                    for sx in x * n..(x + 1) * n {
                        match sample(rays.slot(sx, sy)) {
                            Sample::Hit {
                                range,
                                zdepth,
                                id,
                                normal,
                            } => {
                                hits += 1;
                                r_sum += range;
                                z_sum += zdepth;
                                for k in 0..3 {
                                    n_sum[k] += normal[k];
                                }
                                match ids_seen.iter_mut().find(|(i, _)| *i == id) {
                                    Some((_, c)) => *c += 1,
                                    None => ids_seen.push((id, 1)),
                                }
                            }
                            Sample::Miss(Miss::Sky) => sky += 1,
                            Sample::Miss(Miss::BeyondModel) => beyond += 1,
                            Sample::NoRay => {}
                        }
                    }
                }
                if hits > 0 && 2 * hits >= n * n {
                    range[x] = (r_sum / hits as f64) as f32;
                    zdepth[x] = (z_sum / hits as f64) as f32;
                    let len = (n_sum[0].powi(2) + n_sum[1].powi(2) + n_sum[2].powi(2)).sqrt();
                    normals[x] = n_sum.map(|c| (c / len) as f32);
                    ids[x] = ids_seen
                        .iter()
                        .max_by_key(|(id, c)| (*c, std::cmp::Reverse(*id)))
                        .map_or(NO_OBJECT, |(id, _)| *id);
                    class[x] = PixelClass::Hit;
                } else if sky + beyond > 0 {
                    class[x] = if sky >= beyond {
                        PixelClass::Sky
                    } else {
                        PixelClass::BeyondModel
                    };
                }
            }
        });
        maps
    }
}

fn normal(v: &[Vector3<f64>; 3]) -> Vector3<f64> {
    (v[1] - v[0]).cross(&(v[2] - v[0]))
}
