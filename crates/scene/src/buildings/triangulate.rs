//! The flat roof of a footprint by constrained Delaunay triangulation, and the outline its walls
//! stand on.
//!
//! Every ring edge is a constraint (split where rings cross or touch), each triangle is kept
//! when its centroid lies inside the footprint, and the walls follow the edges between kept and
//! discarded triangles. Deriving the walls from the triangulation, rather than from the input
//! rings, is what makes each building closed whatever spade did to the constraints (split them
//! at touching vertices or crossings).

use spade::{ConstrainedDelaunayTriangulation, Point2, Triangulation};

use super::repair::CleanRing;

/// A footprint after repair: polygons with counter-clockwise exteriors and clockwise holes,
/// relative to the footprint's reference point.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Region {
    /// `(exterior, holes)` per polygon.
    pub polygons: Vec<(CleanRing, Vec<CleanRing>)>,
}

impl Region {
    /// True when `p` is inside an exterior and outside that polygon's holes (the union of the
    /// parts, so overlapping parts of an invalid multipolygon are one solid).
    pub fn contains(&self, p: [f64; 2]) -> bool {
        self.polygons.iter().any(|(exterior, holes)| {
            in_ring(p, &exterior.points) && !holes.iter().any(|h| in_ring(p, &h.points))
        })
    }

    /// Every ring, exteriors and holes.
    pub fn rings(&self) -> impl Iterator<Item = &CleanRing> {
        self.polygons
            .iter()
            .flat_map(|(e, holes)| std::iter::once(e).chain(holes))
    }
}

/// Even-odd point-in-ring test (crossing number).
fn in_ring(p: [f64; 2], ring: &[[f64; 2]]) -> bool {
    let mut inside = false;
    let n = ring.len();
    for i in 0..n {
        let (a, b) = (ring[i], ring[(i + 1) % n]);
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
            if p[0] < x {
                inside = !inside;
            }
        }
    }
    inside
}

/// The triangulated footprint: vertices, roof triangles (counter-clockwise from above) and the
/// directed outline edges (inside on their left), all indexing `points`.
#[derive(Debug, Clone, Default, PartialEq)]
pub(super) struct Outline {
    /// Vertex positions relative to the footprint's reference point. A triangulation vertex
    /// where the footprint pinches (two parts of the outline meet at one point) appears once
    /// per side, so that each wall corner is shared by exactly two walls.
    pub points: Vec<[f64; 2]>,
    /// Roof triangles.
    pub triangles: Vec<[u32; 3]>,
    /// Outline edges `[from, to]`, counter-clockwise around the inside.
    pub walls: Vec<[u32; 2]>,
    /// Area of the kept triangles, m².
    pub area: f64,
}

/// Triangulates `region`; `Err` carries spade's reason when a vertex cannot be inserted.
pub(super) fn triangulate(region: &Region) -> Result<Outline, String> {
    let mut cdt = ConstrainedDelaunayTriangulation::<Point2<f64>>::new();
    for ring in region.rings() {
        let handles = ring
            .points
            .iter()
            .map(|p| cdt.insert(Point2::new(p[0], p[1])))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| format!("triangulation failed: {e:?}"))?;
        for (i, &from) in handles.iter().enumerate() {
            let to = handles[(i + 1) % handles.len()];
            // Splitting (rather than refusing) crossing constraints keeps overlapping parts
            // meshable; crossings within one ring were rejected before.
            cdt.add_constraint_and_split(from, to, |p| p);
        }
    }

    let faces = cdt.num_all_faces();
    let mut inside = vec![false; faces];
    // For each directed edge: the inner face on its left and its position (0..3) in that face.
    let mut edge_slot = vec![None; cdt.num_directed_edges()];
    for face in cdt.inner_faces() {
        let [a, b, c] = face.positions();
        let centroid = [(a.x + b.x + c.x) / 3.0, (a.y + b.y + c.y) / 3.0];
        let f = face.fix().index();
        inside[f] = region.contains(centroid);
        for (k, e) in face.adjacent_edges().iter().enumerate() {
            edge_slot[e.fix().index()] = Some((f, k));
        }
    }

    // Corners (face, k) of kept triangles around the same vertex, joined across shared
    // non-outline edges, form one side of that vertex: one output vertex each.
    let mut sides = UnionFind::new(faces * 3);
    let mut outline = Outline::default();
    for face in cdt.inner_faces() {
        let f = face.fix().index();
        if !inside[f] {
            continue;
        }
        let [a, b, c] = face.positions();
        outline.area += 0.5 * ((b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x));
        for (k, e) in face.adjacent_edges().iter().enumerate() {
            if let Some((g, j)) = edge_slot[e.rev().fix().index()] {
                if inside[g] {
                    // e runs from corner k to k+1 of f; its reverse from corner j to j+1 of g.
                    sides.union(3 * f + k, 3 * g + (j + 1) % 3);
                    sides.union(3 * f + (k + 1) % 3, 3 * g + j);
                }
            }
        }
    }

    let mut vertex_of_side = vec![u32::MAX; faces * 3];
    let mut corner_vertex = |corner: usize, p: Point2<f64>, outline: &mut Outline| {
        let side = sides.find(corner);
        if vertex_of_side[side] == u32::MAX {
            vertex_of_side[side] = outline.points.len() as u32;
            outline.points.push([p.x, p.y]);
        }
        vertex_of_side[side]
    };
    for face in cdt.inner_faces() {
        let f = face.fix().index();
        if !inside[f] {
            continue;
        }
        let edges = face.adjacent_edges();
        let mut tri = [0u32; 3];
        for (k, e) in edges.iter().enumerate() {
            tri[k] = corner_vertex(3 * f + k, e.from().position(), &mut outline);
        }
        outline.triangles.push(tri);
        for (k, e) in edges.iter().enumerate() {
            let other_inside = edge_slot[e.rev().fix().index()].is_some_and(|(g, _)| inside[g]);
            if !other_inside {
                outline.walls.push([tri[k], tri[(k + 1) % 3]]);
            }
        }
    }
    Ok(outline)
}

/// Disjoint sets with path halving.
struct UnionFind {
    parent: Vec<usize>,
}

impl UnionFind {
    fn new(n: usize) -> Self {
        UnionFind {
            parent: (0..n).collect(),
        }
    }

    fn find(&mut self, mut i: usize) -> usize {
        while self.parent[i] != i {
            self.parent[i] = self.parent[self.parent[i]];
            i = self.parent[i];
        }
        i
    }

    fn union(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            self.parent[ra] = rb;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::buildings::repair::signed_area;

    fn ring(points: &[[f64; 2]]) -> CleanRing {
        CleanRing {
            points: points.to_vec(),
            signed_area: signed_area(points),
        }
    }

    #[test]
    fn courtyard_keeps_only_the_ring_between_exterior_and_hole() {
        let exterior = ring(&[[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]]);
        let hole = ring(&[[3.0, 3.0], [3.0, 7.0], [7.0, 7.0], [7.0, 3.0]]);
        let o = triangulate(&Region {
            polygons: vec![(exterior, vec![hole])],
        })
        .unwrap();
        assert!((o.area - 84.0).abs() < 1e-12);
        assert_eq!(o.walls.len(), 8);
        assert_eq!(o.points.len(), 8);
    }

    #[test]
    fn a_pinch_vertex_gets_one_copy_per_side() {
        // Two triangles meeting at (5, 5).
        let pinched = ring(&[
            [0.0, 0.0],
            [5.0, 5.0],
            [10.0, 0.0],
            [10.0, 10.0],
            [5.0, 5.0],
            [0.0, 10.0],
        ]);
        let o = triangulate(&Region {
            polygons: vec![(pinched, vec![])],
        })
        .unwrap();
        assert!((o.area - 50.0).abs() < 1e-12);
        assert_eq!(o.walls.len(), 6);
        assert_eq!(o.points.len(), 6, "{:?}", o.points);
    }
}
