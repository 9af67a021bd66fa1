//! LOD1 buildings: each footprint extruded into a closed prism with a flat roof.
//!
//! # Semantics
//! * **Units and frames.** Footprints and the DTM are in the same projected world CRS, metres
//!   (x east, y north, z up); the DTM's heights and the footprints' Z must share a vertical
//!   reference. Geometry is computed in f64 relative to a vertex of each footprint, placed in
//!   the [`LocalFrame`] in f64 and only then narrowed to the mesh's f32.
//! * **Base** (`base_z`): the DTM sampled bilinearly at every footprint vertex and taken at every
//!   DTM cell centre inside the footprint; the minimum ([`BaseHeight::Minimum`], so no wall floats
//!   above sloping ground) or a percentile of those samples. No valid sample → the feature is
//!   skipped ("no DTM under footprint").
//! * **Top** (`top_z`): one flat roof per building (LOD1), from the first [`HeightSource`] that
//!   gives a height of at least [`MIN_HEIGHT_M`] above the base. [`HeightSource::VertexZ`] takes
//!   the **median** of the footprint's vertex Z values (BD TOPO stores the gutter altitude there;
//!   the median ignores a stray vertex at a wrong altitude). Attribute heights are above the
//!   base. A missing value (null, absent, no Z) falls through to the next source silently; a
//!   present value that is not a number, or gives a height below [`MIN_HEIGHT_M`] or above
//!   [`BuildingOptions::max_height_m`] (default [`MAX_HEIGHT_M`]: `HAUTEUR` = 1e9 is a fill
//!   value, not a tower), falls through and is reported in [`BuildingReport::repaired`]. No
//!   source left → skipped.
//! * **Solid.** The roof is a constrained Delaunay triangulation (spade) of all rings, keeping the
//!   triangles whose centroid is inside an exterior and outside its holes; multipolygon parts are
//!   one object (their union). The floor is the roof reversed at `base_z`; walls stand on every
//!   outline edge (exterior and hole rings). Every edge of a building is shared by exactly two of
//!   its triangles, traversed in opposite directions, and normals point outwards (roof up, floor
//!   down, walls away from the inside, also around courtyards). Where the outline pinches at a
//!   point, the vertex is duplicated per side so the solid stays edge-manifold.
//! * **Ids.** One object id per built feature, consecutive from [`BuildingOptions::first_id`],
//!   in source order; one [`ObjectInfo`] each.
//!
//! # Repairs (each reported with the feature's name, [`Footprint::name`])
//! * those made while reading ([`Footprint::repairs`]: open rings closed, invalid geometries —
//!   bow-ties, holes outside their shell — made valid by GEOS, see [`sitecast_geo::footprints`])
//!   are reported first;
//! * a repeated closing vertex, repeated consecutive vertices (within 1 mm) and collinear
//!   vertices (within 1 mm of the line through their neighbours, which also removes zero-width
//!   spikes) are removed;
//! * rings are normalised to counter-clockwise exteriors and clockwise holes (reported when
//!   reversed; the mesh itself does not depend on the input orientation);
//! * rings with fewer than 3 vertices left, zero area or a mean width `2·area/perimeter` under
//!   5 cm (slivers) are dropped; a feature with no exterior left is skipped;
//! * a ring touching itself (a vertex on its own edge, a pinch) is kept; rings of one feature
//!   crossing each other are meshed as the union of the parts minus their holes;
//! * a ring crossing itself (bow-tie) has no well-defined inside: skipped ("self-intersecting
//!   ring"); [`sitecast_geo::read_footprints`] has made such rings valid already when GDAL has
//!   GEOS;
//! * a non-finite x or y anywhere: skipped; missing or unusable heights: next source (counted in
//!   [`BuildingReport::height_source_counts`]).
//!
//! No input makes this panic: spade runs under `catch_unwind` as a last line of defence.

mod repair;
mod triangulate;

use std::collections::HashMap;

use nalgebra::Point3;
use sitecast_geo::{AttrValue, Dtm, Footprint, FootprintSet, LocalFrame};

use crate::error::SceneError;
use crate::mesh::{Mesh, ObjectInfo, ObjectKind, FIRST_OBJECT_ID};
use repair::{clean_ring, find_crossings, Cleaned, RingFixes};
use triangulate::{triangulate, Outline, Region};

/// The lowest building height accepted from a height source, metres: lower values (zero,
/// negative, a Z below the ground) are treated as unusable and the next source is tried.
pub const MIN_HEIGHT_M: f64 = 0.01;

/// Default of [`BuildingOptions::max_height_m`]: above any building (the tallest, 828 m).
pub const MAX_HEIGHT_M: f64 = 1000.0;

/// Where a building's roof altitude comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum HeightSource {
    /// A numeric attribute (or numeric text) holding the height above the base, metres
    /// (BD TOPO `HAUTEUR`).
    Attribute(String),
    /// The footprint's vertex Z values: the gutter altitude (BD TOPO), median over vertices.
    /// Missing unless every vertex has a finite Z.
    VertexZ,
    /// A number of storeys times a storey height: `top = base + levels · level_height_m`.
    Levels {
        /// The attribute with the number of storeys (BD TOPO `NB_ETAGES`).
        field: String,
        /// Height of one storey, metres (> 0).
        level_height_m: f64,
    },
    /// A fixed height above the base, metres (> 0).
    Default(f64),
}

impl HeightSource {
    /// The name used in [`BuildingReport::height_source_counts`] and in messages.
    pub fn label(&self) -> String {
        match self {
            HeightSource::Attribute(name) => name.clone(),
            HeightSource::VertexZ => "vertex Z".into(),
            HeightSource::Levels {
                field,
                level_height_m,
            } => format!("{field} × {level_height_m} m"),
            HeightSource::Default(h) => format!("default {h} m"),
        }
    }
}

/// How the base altitude is taken from the DTM samples under a footprint.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum BaseHeight {
    /// The lowest sample: walls reach the ground everywhere on slopes.
    #[default]
    Minimum,
    /// A percentile in [0, 100] of the samples (linear between order statistics); 50 is the
    /// median, less sensitive to a DTM spike or pit.
    Percentile(f64),
}

/// Options of [`extrude_buildings`].
#[derive(Debug, Clone, PartialEq)]
pub struct BuildingOptions {
    /// Height sources, tried in order for each feature. Default: vertex Z (BD TOPO gutter
    /// altitude, independent of how the DTM places the base), then `HAUTEUR`, then
    /// `NB_ETAGES` × 3 m, then 6 m (so a layer without heights still occludes; the counts say
    /// how many buildings got a guessed height).
    pub sources: Vec<HeightSource>,
    /// How the base is taken from the DTM (default: minimum).
    pub base: BaseHeight,
    /// The attribute holding the feature id (default `ID`); the OGR fid when absent or null.
    pub id_field: Option<String>,
    /// The first object id (default [`FIRST_OBJECT_ID`]; must be at least that).
    pub first_id: u32,
    /// A source giving a building taller than this (metres above its base) is not believed —
    /// a fill value such as `HAUTEUR` = 1e9 — and the next source is tried, as for a height
    /// below [`MIN_HEIGHT_M`] (default [`MAX_HEIGHT_M`]).
    pub max_height_m: f64,
}

impl Default for BuildingOptions {
    fn default() -> Self {
        BuildingOptions {
            sources: vec![
                HeightSource::VertexZ,
                HeightSource::Attribute("HAUTEUR".into()),
                HeightSource::Levels {
                    field: "NB_ETAGES".into(),
                    level_height_m: 3.0,
                },
                HeightSource::Default(6.0),
            ],
            base: BaseHeight::Minimum,
            id_field: Some("ID".into()),
            first_id: FIRST_OBJECT_ID,
            max_height_m: MAX_HEIGHT_M,
        }
    }
}

/// What [`extrude_buildings`] did, feature by feature: `read = built + skipped.len()`, and the
/// repaired features are among the built ones.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct BuildingReport {
    /// Features read: those of [`FootprintSet::features`] and [`FootprintSet::skipped`].
    pub read: usize,
    /// Buildings built (= objects returned).
    pub built: usize,
    /// Buildings built after at least one repair.
    pub repaired_features: usize,
    /// `(feature name, what was repaired)`, one entry per repair, built features only.
    pub repaired: Vec<(String, String)>,
    /// `(feature name, why it was skipped)`: those skipped while reading
    /// ([`FootprintSet::skipped`]) first, then those that could not be built.
    pub skipped: Vec<(String, String)>,
    /// `(source label, features whose height came from it)` for every source, in option order.
    pub height_source_counts: Vec<(String, usize)>,
}

/// Extrudes every footprint of `footprints` into a closed LOD1 prism (see the module docs).
///
/// Returns the mesh (positions in `frame`, one object id per building), one [`ObjectInfo`] per
/// building (`source` = `source_name`) and the report. Bad footprints are skipped and
/// reported; the error is only for bad options or a mesh too large for u32 indices or ids.
pub fn extrude_buildings(
    footprints: &FootprintSet,
    source_name: &str,
    dtm: &Dtm,
    frame: &LocalFrame,
    options: &BuildingOptions,
) -> Result<(Mesh, Vec<ObjectInfo>, BuildingReport), SceneError> {
    let fail = |reason: String| SceneError::Buildings {
        source_name: source_name.to_string(),
        reason,
    };
    validate(options).map_err(fail)?;
    let mut mesh = Mesh::default();
    let mut objects = Vec::new();
    let mut report = BuildingReport {
        read: footprints.features.len() + footprints.skipped.len(),
        skipped: footprints
            .skipped
            .iter()
            .map(|s| (s.name.clone(), s.reason.clone()))
            .collect(),
        height_source_counts: options.sources.iter().map(|s| (s.label(), 0)).collect(),
        ..Default::default()
    };
    for footprint in &footprints.features {
        let feature_id = feature_id(footprint, options.id_field.as_deref());
        let name = footprint.name.clone();
        let mut repairs = footprint.repairs.clone();
        let built = match build(footprint, dtm, options, &mut repairs) {
            Ok(b) => b,
            Err(reason) => {
                tracing::debug!("building {name} skipped: {reason}");
                report.skipped.push((name, reason));
                continue;
            }
        };
        report.repaired_features += usize::from(!repairs.is_empty());
        report
            .repaired
            .extend(repairs.into_iter().map(|r| (name.clone(), r)));
        let id = options
            .first_id
            .checked_add(objects.len() as u32)
            .filter(|_| objects.len() < u32::MAX as usize)
            .ok_or_else(|| fail("more buildings than u32 object ids".into()))?;
        append_solid(&mut mesh, &built, id, frame).map_err(fail)?;
        report.height_source_counts[built.source].1 += 1;
        objects.push(ObjectInfo {
            id,
            kind: ObjectKind::Building,
            source: source_name.to_string(),
            feature_id,
            base_z: Some(built.base_z),
            top_z: Some(built.top_z),
            footprint_area_m2: Some(built.outline.area),
        });
    }
    report.built = objects.len();
    tracing::info!(
        "{source_name}: {} footprints read: {} built ({} after a repair), {} skipped",
        report.read,
        report.built,
        report.repaired_features,
        report.skipped.len()
    );
    Ok((mesh, objects, report))
}

fn validate(options: &BuildingOptions) -> Result<(), String> {
    if options.sources.is_empty() {
        return Err("no height source given".into());
    }
    for s in &options.sources {
        let h = match s {
            HeightSource::Levels { level_height_m, .. } => *level_height_m,
            HeightSource::Default(h) => *h,
            _ => continue,
        };
        if !(h.is_finite() && h > 0.0) {
            return Err(format!(
                "height source '{}' needs a finite height > 0 m",
                s.label()
            ));
        }
    }
    if let BaseHeight::Percentile(p) = options.base {
        if !(0.0..=100.0).contains(&p) {
            return Err(format!("base percentile {p} is not in [0, 100]"));
        }
    }
    if !(options.max_height_m.is_finite() && options.max_height_m > MIN_HEIGHT_M) {
        return Err(format!(
            "the maximum building height {} m must be finite and above {MIN_HEIGHT_M} m",
            options.max_height_m
        ));
    }
    if options.first_id < FIRST_OBJECT_ID {
        return Err(format!(
            "first object id {} is reserved (0 = no object, 1 = terrain); use {FIRST_OBJECT_ID} or more",
            options.first_id
        ));
    }
    Ok(())
}

/// The feature id: the id attribute as text, else the fid.
fn feature_id(footprint: &Footprint, id_field: Option<&str>) -> Option<String> {
    let attribute = id_field
        .and_then(|f| footprint.attribute(f))
        .and_then(|v| match v {
            AttrValue::Text(s) => Some(s.clone()),
            AttrValue::Integer(i) => Some(i.to_string()),
            AttrValue::Real(r) => Some(r.to_string()),
            AttrValue::Null => None,
        });
    attribute.or_else(|| footprint.fid.map(|f| f.to_string()))
}

/// One footprint ready to emit.
struct Built {
    /// Reference point of `outline` (world x, y).
    reference: [f64; 2],
    outline: Outline,
    base_z: f64,
    top_z: f64,
    /// Index of the height source used.
    source: usize,
}

/// Repairs, triangulates and measures one footprint; `Err` is the reason to skip it.
fn build(
    footprint: &Footprint,
    dtm: &Dtm,
    options: &BuildingOptions,
    repairs: &mut Vec<String>,
) -> Result<Built, String> {
    let all = || {
        footprint
            .polygons
            .iter()
            .flat_map(|p| p.exterior.iter().chain(p.holes.iter().flatten()))
    };
    let reference = match all().next() {
        Some(v) => [v[0], v[1]],
        None => return Err("empty geometry".into()),
    };
    if all().any(|v| !(v[0].is_finite() && v[1].is_finite())) {
        return Err("non-finite coordinate".into());
    }
    let region = repair_footprint(footprint, reference, repairs)?;
    let rings: Vec<&[[f64; 2]]> = region.rings().map(|r| r.points.as_slice()).collect();
    // Rings crossing themselves were rejected by `repair_footprint`.
    let crossings = find_crossings(&rings);
    if crossings.self_touching {
        repairs.push("a ring touches itself; walls are split where it does".into());
    }
    if crossings.rings_cross {
        repairs.push(
            "rings cross each other; meshed as the union of the parts minus their holes".into(),
        );
    }
    // spade has not panicked on anything the clean-up lets through, but a footprint must never
    // bring down a whole run.
    let outline = std::panic::catch_unwind(|| triangulate(&region))
        .unwrap_or_else(|_| Err("triangulation failed (internal error)".into()))?;
    if outline.triangles.is_empty() {
        return Err("nothing left to mesh after repair".into());
    }

    let base_z = base_height(&region, &outline, reference, dtm, options.base)
        .ok_or_else(|| "no DTM under footprint".to_string())?;
    let mut rejected = Vec::new();
    for (source_index, source) in options.sources.iter().enumerate() {
        match top_from(source, footprint, base_z) {
            Ok(Some(top_z))
                if (MIN_HEIGHT_M..=options.max_height_m).contains(&(top_z - base_z)) =>
            {
                repairs.extend(
                    rejected
                        .iter()
                        .map(|r| format!("{r}; used {}", source.label())),
                );
                return Ok(Built {
                    reference,
                    outline,
                    base_z,
                    top_z,
                    source: source_index,
                });
            }
            Ok(Some(top_z)) if top_z - base_z < MIN_HEIGHT_M => rejected.push(format!(
                "{} gives a height of {:.3} m above the ground (below {MIN_HEIGHT_M} m)",
                source.label(),
                top_z - base_z
            )),
            Ok(Some(top_z)) => rejected.push(format!(
                "{} gives a height of {:.6e} m above the ground (above the plausible {} m)",
                source.label(),
                top_z - base_z,
                options.max_height_m
            )),
            Ok(None) => {}
            Err(why) => rejected.push(why),
        }
    }
    Err(if rejected.is_empty() {
        "no height: every height source is missing".into()
    } else {
        format!("no usable height: {}", rejected.join("; "))
    })
}

const SELF_INTERSECTING: &str = "self-intersecting ring";

/// Cleans and orients every ring, reporting what changed.
fn repair_footprint(
    footprint: &Footprint,
    reference: [f64; 2],
    repairs: &mut Vec<String>,
) -> Result<Region, String> {
    let relative = |ring: &[[f64; 3]]| -> Vec<[f64; 2]> {
        ring.iter()
            .map(|v| [v[0] - reference[0], v[1] - reference[1]])
            .collect()
    };
    let mut fixes = RingFixes::default();
    let (mut dropped_parts, mut dropped_holes, mut reversed_exteriors, mut reversed_holes) =
        (0, 0, 0, 0);
    let mut polygons = Vec::new();
    for polygon in &footprint.polygons {
        let mut exterior = match clean_ring(&relative(&polygon.exterior), &mut fixes) {
            Cleaned::Ring(r) => r,
            Cleaned::Degenerate => {
                dropped_parts += 1;
                continue;
            }
            Cleaned::SelfCrossing => return Err(SELF_INTERSECTING.into()),
        };
        if exterior.signed_area < 0.0 {
            exterior.reverse();
            reversed_exteriors += 1;
        }
        let mut holes = Vec::new();
        for hole in &polygon.holes {
            let mut hole = match clean_ring(&relative(hole), &mut fixes) {
                Cleaned::Ring(r) => r,
                Cleaned::Degenerate => {
                    dropped_holes += 1;
                    continue;
                }
                Cleaned::SelfCrossing => return Err(SELF_INTERSECTING.into()),
            };
            if hole.signed_area > 0.0 {
                hole.reverse();
                reversed_holes += 1;
            }
            holes.push(hole);
        }
        polygons.push((exterior, holes));
    }
    if polygons.is_empty() {
        return Err("zero-area or sliver footprint".into());
    }
    if fixes.closing_vertex {
        repairs.push("removed the repeated closing vertex".into());
    }
    for (count, what) in [
        (fixes.repeated, "removed repeated vertices"),
        (fixes.collinear, "removed collinear vertices"),
        (reversed_exteriors, "clockwise exterior rings reversed"),
        (reversed_holes, "counter-clockwise holes reversed"),
        (
            dropped_holes,
            "dropped degenerate holes (zero area or sliver)",
        ),
        (
            dropped_parts,
            "dropped degenerate parts (zero area or sliver)",
        ),
    ] {
        if count > 0 {
            repairs.push(format!("{what}: {count}"));
        }
    }
    Ok(Region { polygons })
}

/// The base altitude from the DTM under the footprint, `None` without any valid sample.
fn base_height(
    region: &Region,
    outline: &Outline,
    reference: [f64; 2],
    dtm: &Dtm,
    base: BaseHeight,
) -> Option<f64> {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    let mut samples: Vec<f64> = Vec::new();
    for p in &outline.points {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
        samples.extend(dtm.sample_bilinear(reference[0] + p[0], reference[1] + p[1]));
    }
    // Cell centres inside the footprint catch a dip between vertices (a ditch under a large
    // building) that vertex samples alone would miss.
    let gt = dtm.geotransform();
    let col = |x: f64| (x - gt[0]) / gt[1] - 0.5;
    let row = |y: f64| (y - gt[3]) / gt[5] - 0.5;
    let clamp = |v: f64, n: usize| v.clamp(0.0, n as f64 - 1.0) as usize;
    let (c0, c1) = (
        clamp(col(reference[0] + lo[0]).ceil(), dtm.width()),
        clamp(col(reference[0] + hi[0]).floor(), dtm.width()),
    );
    let (r0, r1) = (
        clamp(row(reference[1] + hi[1]).ceil(), dtm.height()),
        clamp(row(reference[1] + lo[1]).floor(), dtm.height()),
    );
    for r in r0..=r1 {
        for c in c0..=c1 {
            let centre = dtm.cell_centre(c, r);
            if region.contains([centre[0] - reference[0], centre[1] - reference[1]]) {
                samples.extend(dtm.height_at_cell(c, r).map(f64::from));
            }
        }
    }
    if samples.is_empty() {
        return None;
    }
    let p = match base {
        BaseHeight::Minimum => return samples.into_iter().reduce(f64::min),
        BaseHeight::Percentile(p) => p,
    };
    samples.sort_by(f64::total_cmp);
    let rank = p / 100.0 * (samples.len() - 1) as f64;
    let (i, t) = (rank.floor() as usize, rank.fract());
    let next = samples[(i + 1).min(samples.len() - 1)];
    Some(samples[i] + t * (next - samples[i]))
}

/// The roof altitude from one source: `Ok(None)` when the value is missing, `Err` when it is
/// present but not a number.
fn top_from(
    source: &HeightSource,
    footprint: &Footprint,
    base_z: f64,
) -> Result<Option<f64>, String> {
    let number = |field: &str| -> Result<Option<f64>, String> {
        match footprint.attribute(field) {
            None | Some(AttrValue::Null) => Ok(None),
            Some(AttrValue::Text(t)) if t.trim().is_empty() => Ok(None),
            Some(AttrValue::Text(t)) => t
                .trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .map(Some)
                .ok_or_else(|| format!("{field} = '{t}' is not a number")),
            Some(v) => v
                .as_f64()
                .filter(|v| v.is_finite())
                .map(Some)
                .ok_or_else(|| format!("{field} is not finite")),
        }
    };
    Ok(match source {
        HeightSource::Attribute(field) => number(field)?.map(|h| base_z + h),
        HeightSource::Levels {
            field,
            level_height_m,
        } => number(field)?.map(|n| base_z + n * level_height_m),
        HeightSource::Default(h) => Some(base_z + h),
        HeightSource::VertexZ => {
            let mut z: Vec<f64> = footprint
                .polygons
                .iter()
                .flat_map(|p| p.exterior.iter().chain(p.holes.iter().flatten()))
                .map(|v| v[2])
                .collect();
            if !footprint.has_z() || z.is_empty() {
                return Ok(None);
            }
            z.sort_by(f64::total_cmp);
            let m = z.len() / 2;
            Some(if z.len() % 2 == 1 {
                z[m]
            } else {
                0.5 * (z[m - 1] + z[m])
            })
        }
    })
}

/// Appends one building: roof and floor vertices, then roof, floor and wall triangles.
fn append_solid(mesh: &mut Mesh, b: &Built, id: u32, frame: &LocalFrame) -> Result<(), String> {
    let n = b.outline.points.len();
    let first = mesh.positions.len();
    if first + 2 * n > u32::MAX as usize {
        return Err("more vertices than a mesh can index with u32".into());
    }
    for z in [b.top_z, b.base_z] {
        mesh.positions.extend(b.outline.points.iter().map(|p| {
            frame.to_local_f32(&Point3::new(
                b.reference[0] + p[0],
                b.reference[1] + p[1],
                z,
            ))
        }));
    }
    let top = |v: u32| first as u32 + v;
    let bottom = |v: u32| (first + n) as u32 + v;
    for t in &b.outline.triangles {
        mesh.triangles.push(t.map(top));
        mesh.triangles
            .push([bottom(t[0]), bottom(t[2]), bottom(t[1])]);
    }
    for &[a, c] in &b.outline.walls {
        // The inside is on the left of a → c, so (a, c, c') turns outwards.
        mesh.triangles.push([bottom(a), bottom(c), top(c)]);
        mesh.triangles.push([bottom(a), top(c), top(a)]);
    }
    let added = 2 * b.outline.triangles.len() + 2 * b.outline.walls.len();
    mesh.triangle_ids.extend(std::iter::repeat_n(id, added));
    Ok(())
}

/// True when object `id`'s triangles form a closed, consistently oriented surface: every
/// undirected edge is used by exactly two of them, once in each direction. False when the
/// object has no triangles.
pub fn is_closed(mesh: &Mesh, id: u32) -> bool {
    let mut edges: HashMap<(u32, u32), (u32, i32)> = HashMap::new();
    for (t, _) in mesh
        .triangles
        .iter()
        .zip(&mesh.triangle_ids)
        .filter(|(_, &i)| i == id)
    {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            let e = edges.entry((a.min(b), a.max(b))).or_default();
            e.0 += 1;
            e.1 += if a < b { 1 } else { -1 };
        }
    }
    !edges.is_empty()
        && edges
            .values()
            .all(|&(count, balance)| count == 2 && balance == 0)
}

/// Signed volume of object `id`, m³ (divergence theorem over its triangles, in f64 relative to
/// one of its vertices): positive when the normals point outwards. Meaningful for closed
/// objects ([`is_closed`]).
pub fn volume(mesh: &Mesh, id: u32) -> f64 {
    let p = |v: u32| mesh.positions[v as usize].map(f64::from);
    let mut tris = mesh
        .triangles
        .iter()
        .zip(&mesh.triangle_ids)
        .filter(|(_, &i)| i == id)
        .map(|(t, _)| t)
        .peekable();
    let Some(origin) = tris.peek().map(|t| p(t[0])) else {
        return 0.0;
    };
    let rel = |v: u32| {
        let q = p(v);
        [q[0] - origin[0], q[1] - origin[1], q[2] - origin[2]]
    };
    tris.map(|t| {
        let (a, b, c) = (rel(t[0]), rel(t[1]), rel(t[2]));
        a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
            + a[2] * (b[0] * c[1] - b[1] * c[0])
    })
    .sum::<f64>()
        / 6.0
}
