//! The synthetic LOD1 buildings: footprints in local coordinates with heights and the quirks of
//! real GIS layers.
//!
//! The layout covers what the scene step must handle: rectangles, an L-shape, a courtyard
//! (polygon with a hole), a multipolygon, a terraced row of touching neighbours, a tall tower, a
//! few features with the defects real BD TOPO layers have (clockwise rings, repeated vertices,
//! a missing height), and seeded scattered houses, at distances from 20 m to several km. Every
//! footprint is given as east/north offsets (metres) from the site centre, which is the camera's
//! ground position; [`crate::site`] turns them into Lambert-93 coordinates with altitudes.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// A ring of (east, north) vertices, not closed (the first vertex is not repeated).
pub type Ring = Vec<[f64; 2]>;

/// One polygon of a footprint: an exterior ring and its holes.
#[derive(Debug, Clone, PartialEq)]
pub struct LocalPolygon {
    /// Exterior ring, counter-clockwise unless the building carries [`Quirk::ClockwiseRing`].
    pub exterior: Ring,
    /// Interior rings (courtyards), clockwise.
    pub holes: Vec<Ring>,
}

/// The kind of shape, recorded in the site's ground truth.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BuildingKind {
    /// A plain rectangle.
    Rectangle,
    /// A concave L-shaped footprint.
    LShape,
    /// A polygon with an interior ring.
    Courtyard,
    /// Two disjoint polygons forming one feature.
    MultiPolygon,
    /// One house of a row whose walls touch its neighbours'.
    Terraced,
    /// A tall, narrow building.
    Tower,
    /// A seeded scattered house.
    House,
}

/// A defect deliberately present in the GIS layer, so the scene step's repairs are exercised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Quirk {
    /// The exterior ring is clockwise.
    ClockwiseRing,
    /// One vertex is repeated consecutively.
    RepeatedVertex,
    /// The `HAUTEUR` attribute is null; the height is only in the footprint's Z.
    MissingHeightAttribute,
}

/// A building before altitudes are attached.
#[derive(Debug, Clone)]
pub struct BuildingPlan {
    /// BD TOPO-like identifier, e.g. `BATIMENT0000000000000007`.
    pub id: String,
    /// Shape kind.
    pub kind: BuildingKind,
    /// Footprint polygons in local coordinates.
    pub polygons: Vec<LocalPolygon>,
    /// Gutter height above the lowest ground under the footprint, metres.
    pub height_m: f64,
    /// Number of storeys (`NB_ETAGES`).
    pub levels: u32,
    /// Deliberate defects.
    pub quirks: Vec<Quirk>,
}

impl BuildingPlan {
    /// Footprint area in square metres (exteriors minus holes), independent of ring orientation.
    pub fn area_m2(&self) -> f64 {
        self.polygons
            .iter()
            .map(|p| {
                ring_area(&p.exterior).abs()
                    - p.holes.iter().map(|h| ring_area(h).abs()).sum::<f64>()
            })
            .sum()
    }

    /// Every vertex of every ring.
    pub fn vertices(&self) -> impl Iterator<Item = [f64; 2]> + '_ {
        self.polygons
            .iter()
            .flat_map(|p| p.exterior.iter().chain(p.holes.iter().flatten()))
            .copied()
    }

    /// Distance in metres from the site centre to the footprint's centroid of vertices.
    pub fn distance_m(&self) -> f64 {
        let (n, e, s) = self.vertices().fold((0.0, 0.0, 0.0), |(n, e, s), v| {
            (n + 1.0, e + v[0], s + v[1])
        });
        (e / n).hypot(s / n)
    }
}

/// Signed area of a ring by the shoelace formula (positive when counter-clockwise).
pub fn ring_area(ring: &[[f64; 2]]) -> f64 {
    let n = ring.len();
    (0..n)
        .map(|i| {
            let a = ring[i];
            let b = ring[(i + 1) % n];
            a[0] * b[1] - b[0] * a[1]
        })
        .sum::<f64>()
        / 2.0
}

/// A frame placing shapes drawn in their own (x along the facade, y across) coordinates.
#[derive(Clone, Copy)]
struct Placement {
    east: f64,
    north: f64,
    /// Rotation of the shape's x axis from east, counter-clockwise, radians.
    angle: f64,
}

impl Placement {
    /// At `distance` metres on the bearing `azimuth_deg` (clockwise from north) from the centre.
    fn polar(distance: f64, azimuth_deg: f64, facade_deg: f64) -> Self {
        let az = azimuth_deg.to_radians();
        Placement {
            east: distance * az.sin(),
            north: distance * az.cos(),
            angle: facade_deg.to_radians(),
        }
    }

    fn apply(&self, shape: &[[f64; 2]]) -> Ring {
        let (s, c) = self.angle.sin_cos();
        shape
            .iter()
            .map(|&[x, y]| [self.east + c * x - s * y, self.north + s * x + c * y])
            .collect()
    }
}

/// A counter-clockwise rectangle centred on the shape origin.
fn rectangle(width: f64, depth: f64) -> Ring {
    let (w, d) = (width / 2.0, depth / 2.0);
    vec![[-w, -d], [w, -d], [w, d], [-w, d]]
}

fn shifted(ring: Ring, dx: f64, dy: f64) -> Ring {
    ring.into_iter().map(|[x, y]| [x + dx, y + dy]).collect()
}

fn simple(exterior: Ring) -> Vec<LocalPolygon> {
    vec![LocalPolygon {
        exterior,
        holes: vec![],
    }]
}

/// Lays out the buildings of a site.
///
/// `yaw_deg` is the camera's viewing azimuth, so the named buildings fall in its field of view;
/// `half_extent` bounds where buildings may go (the DTM's half width); `houses` is the number of
/// scattered houses; `keep_out` says where a scattered house may not stand (nodata holes).
pub fn plan_buildings(
    seed: u64,
    yaw_deg: f64,
    half_extent: f64,
    houses: usize,
    keep_out: impl Fn(f64, f64) -> bool,
) -> Vec<BuildingPlan> {
    let mut plans = Vec::new();
    let push = |plans: &mut Vec<BuildingPlan>, kind, polygons, height_m, levels, quirks| {
        let id = format!("BATIMENT{:016}", plans.len() + 1);
        plans.push(BuildingPlan {
            id,
            kind,
            polygons,
            height_m,
            levels,
            quirks,
        });
    };

    // A shed 20 m away at the edge of the view.
    let p = Placement::polar(20.0, yaw_deg + 24.0, 90.0 - yaw_deg);
    push(
        &mut plans,
        BuildingKind::Rectangle,
        simple(p.apply(&rectangle(8.0, 6.0))),
        3.5,
        1,
        vec![],
    );

    // An L-shaped house at 60 m.
    let l_shape = [
        [0.0, 0.0],
        [20.0, 0.0],
        [20.0, 8.0],
        [8.0, 8.0],
        [8.0, 18.0],
        [0.0, 18.0],
    ];
    let p = Placement::polar(60.0, yaw_deg - 14.0, 20.0);
    push(
        &mut plans,
        BuildingKind::LShape,
        simple(p.apply(&l_shape)),
        7.0,
        2,
        vec![],
    );

    // A block around a courtyard at 150 m.
    let p = Placement::polar(150.0, yaw_deg + 9.0, 35.0);
    let mut court = rectangle(16.0, 10.0);
    court.reverse();
    push(
        &mut plans,
        BuildingKind::Courtyard,
        vec![LocalPolygon {
            exterior: p.apply(&rectangle(40.0, 30.0)),
            holes: vec![p.apply(&court)],
        }],
        12.0,
        4,
        vec![],
    );

    // A terraced row of five touching houses at 300 m: neighbours share their party walls.
    let p = Placement::polar(300.0, yaw_deg + 4.0, 80.0);
    for i in 0..5 {
        let x = (i as f64 - 2.0) * 8.0;
        let quirks = match i {
            1 => vec![Quirk::ClockwiseRing],
            3 => vec![Quirk::RepeatedVertex],
            _ => vec![],
        };
        let mut ring = p.apply(&shifted(rectangle(8.0, 10.0), x, 0.0));
        if quirks.contains(&Quirk::ClockwiseRing) {
            ring.reverse();
        }
        if quirks.contains(&Quirk::RepeatedVertex) {
            ring.insert(2, ring[1]);
        }
        push(
            &mut plans,
            BuildingKind::Terraced,
            simple(ring),
            6.5,
            2,
            quirks,
        );
    }

    // One feature made of two separate blocks at 600 m.
    let p = Placement::polar(600.0, yaw_deg - 8.0, 10.0);
    push(
        &mut plans,
        BuildingKind::MultiPolygon,
        vec![
            LocalPolygon {
                exterior: p.apply(&shifted(rectangle(20.0, 12.0), -14.0, 0.0)),
                holes: vec![],
            },
            LocalPolygon {
                exterior: p.apply(&shifted(rectangle(20.0, 12.0), 14.0, 0.0)),
                holes: vec![],
            },
        ],
        9.0,
        3,
        vec![Quirk::MissingHeightAttribute],
    );

    // A 60 m tower at 1.2 km and a warehouse far away (scaled to the site's extent).
    let p = Placement::polar(1200.0_f64.min(0.6 * half_extent), yaw_deg + 3.0, 0.0);
    push(
        &mut plans,
        BuildingKind::Tower,
        simple(p.apply(&rectangle(20.0, 20.0))),
        60.0,
        20,
        vec![],
    );
    for &(fraction, bearing) in &[(0.9, -20.0), (0.7, 25.0), (0.85, 12.0)] {
        let distance = fraction * half_extent;
        if distance < 1500.0 && bearing != -20.0 {
            continue; // the small site keeps one far warehouse; the large one gets three
        }
        let p = Placement::polar(distance, yaw_deg + bearing, bearing);
        push(
            &mut plans,
            BuildingKind::Rectangle,
            simple(p.apply(&rectangle(60.0, 30.0))),
            10.0,
            2,
            vec![],
        );
    }

    // Scattered houses: seeded positions in and around the view, kept apart from each other and
    // from every named building.
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_b01d);
    let mut occupied: Vec<([f64; 2], f64)> = plans.iter().map(bounding_circle).collect();
    let mut attempts = 0;
    let mut placed = 0;
    while placed < houses && attempts < houses * 200 {
        attempts += 1;
        let distance = rng.random_range(120.0..0.9 * half_extent);
        let bearing = yaw_deg + rng.random_range(-45.0..45.0);
        let facade = rng.random_range(0.0..180.0);
        let (w, d) = (rng.random_range(8.0..16.0), rng.random_range(7.0..12.0));
        let p = Placement::polar(distance, bearing, facade);
        let ring = p.apply(&rectangle(w, d));
        let centre = [p.east, p.north];
        let radius = 0.5 * w.hypot(d);
        let clear = occupied
            .iter()
            .all(|(c, r)| (c[0] - centre[0]).hypot(c[1] - centre[1]) > r + radius + 5.0);
        if !clear || ring.iter().any(|v| keep_out(v[0], v[1])) {
            continue;
        }
        occupied.push((centre, radius));
        let levels = rng.random_range(1..=3);
        let height = 2.8 * levels as f64 + rng.random_range(0.3..1.5);
        push(
            &mut plans,
            BuildingKind::House,
            simple(ring),
            height,
            levels,
            vec![],
        );
        placed += 1;
    }
    plans
}

fn bounding_circle(plan: &BuildingPlan) -> ([f64; 2], f64) {
    let vertices: Vec<_> = plan.vertices().collect();
    let n = vertices.len() as f64;
    let c = [
        vertices.iter().map(|v| v[0]).sum::<f64>() / n,
        vertices.iter().map(|v| v[1]).sum::<f64>() / n,
    ];
    let r = vertices
        .iter()
        .map(|v| (v[0] - c[0]).hypot(v[1] - c[1]))
        .fold(0.0, f64::max);
    (c, r)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plans() -> Vec<BuildingPlan> {
        plan_buildings(1, 20.0, 2000.0, 40, |_, _| false)
    }

    #[test]
    fn every_required_shape_is_present() {
        let p = plans();
        for kind in [
            BuildingKind::Rectangle,
            BuildingKind::LShape,
            BuildingKind::Courtyard,
            BuildingKind::MultiPolygon,
            BuildingKind::Terraced,
            BuildingKind::Tower,
            BuildingKind::House,
        ] {
            assert!(p.iter().any(|b| b.kind == kind), "no {kind:?}");
        }
        assert_eq!(
            p.iter().filter(|b| b.kind == BuildingKind::House).count(),
            40
        );
        let nearest = p
            .iter()
            .map(|b| b.distance_m())
            .fold(f64::INFINITY, f64::min);
        let farthest = p.iter().map(|b| b.distance_m()).fold(0.0, f64::max);
        assert!(
            (nearest - 20.0).abs() < 1.0,
            "nearest building at {nearest} m"
        );
        assert!(farthest > 1500.0, "farthest building at {farthest} m");
    }

    #[test]
    fn areas_match_the_drawn_shapes() {
        let p = plans();
        let area = |kind| p.iter().find(|b| b.kind == kind).unwrap().area_m2();
        assert!((area(BuildingKind::LShape) - (20.0 * 8.0 + 8.0 * 10.0)).abs() < 1e-9);
        assert!((area(BuildingKind::Courtyard) - (40.0 * 30.0 - 16.0 * 10.0)).abs() < 1e-9);
        assert!((area(BuildingKind::MultiPolygon) - 2.0 * 240.0).abs() < 1e-9);
    }

    #[test]
    fn terraced_houses_share_walls_and_carry_their_quirks() {
        let row: Vec<_> = plans()
            .into_iter()
            .filter(|b| b.kind == BuildingKind::Terraced)
            .collect();
        assert_eq!(row.len(), 5);
        let shared = |a: &BuildingPlan, b: &BuildingPlan| {
            a.vertices()
                .filter(|v| {
                    b.vertices()
                        .any(|w| (v[0] - w[0]).hypot(v[1] - w[1]) < 1e-9)
                })
                .count()
        };
        assert!(shared(&row[0], &row[1]) >= 2);
        assert!(
            ring_area(&row[1].polygons[0].exterior) < 0.0,
            "quirk: clockwise ring"
        );
        let ring = &row[3].polygons[0].exterior;
        assert!(
            ring.windows(2).any(|w| w[0] == w[1]),
            "quirk: repeated vertex"
        );
    }

    #[test]
    fn scattered_houses_keep_clear_of_every_other_building() {
        let p = plans();
        for (i, house) in p
            .iter()
            .enumerate()
            .filter(|(_, b)| b.kind == BuildingKind::House)
        {
            let (c, r) = bounding_circle(house);
            for (j, other) in p.iter().enumerate() {
                if i == j {
                    continue;
                }
                let (d, s) = bounding_circle(other);
                let gap = (c[0] - d[0]).hypot(c[1] - d[1]) - r - s;
                assert!(gap > 5.0, "{} is {gap} m from {}", house.id, other.id);
            }
        }
    }

    #[test]
    fn keep_out_zones_are_respected() {
        let p = plan_buildings(1, 20.0, 2000.0, 40, |e, _| e > 0.0);
        for house in p.iter().filter(|b| b.kind == BuildingKind::House) {
            assert!(
                house.vertices().all(|v| v[0] <= 0.0),
                "{} is in the keep-out zone",
                house.id
            );
        }
    }
}
