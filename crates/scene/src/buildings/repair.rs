//! Ring clean-up and crossing detection for footprints, in footprint-relative f64 metres.
//!
//! Coordinates here are offsets from a point of the footprint (not Lambert-93 magnitudes), so
//! the f64 orientation tests below have ~1e-13 m of rounding, far below the tolerances.

/// Vertices closer than this are one vertex; a vertex closer than this to the line through its
/// neighbours is collinear. 1 mm: below survey precision, above f64 and GIS-export noise.
pub(super) const VERTEX_TOLERANCE_M: f64 = 1e-3;

/// A ring whose mean width `2·area/perimeter` is below this is a sliver (or has zero area) and
/// is dropped: no real building is 5 cm thick, and such rings only make needle triangles.
pub(super) const MIN_MEAN_WIDTH_M: f64 = 0.05;

/// What [`clean_ring`] removed.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub(super) struct RingFixes {
    /// The last vertex repeated the first one.
    pub closing_vertex: bool,
    /// Consecutive vertices within [`VERTEX_TOLERANCE_M`] of each other, merged.
    pub repeated: usize,
    /// Vertices on the line through their neighbours (including zero-width spikes).
    pub collinear: usize,
}

/// A cleaned ring: at least 3 vertices, no repeats, no collinear vertices, not a sliver.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct CleanRing {
    /// Vertices, relative to the footprint's reference point, not closed.
    pub points: Vec<[f64; 2]>,
    /// Signed area (shoelace), positive when counter-clockwise.
    pub signed_area: f64,
}

impl CleanRing {
    /// Reverses the orientation.
    pub fn reverse(&mut self) {
        self.points.reverse();
        self.signed_area = -self.signed_area;
    }
}

/// What became of a ring in [`clean_ring`].
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Cleaned {
    /// A usable ring.
    Ring(CleanRing),
    /// Fewer than three vertices left, zero area or a sliver (see [`MIN_MEAN_WIDTH_M`]).
    Degenerate,
    /// Two of its edges cross: it has no well-defined inside.
    SelfCrossing,
}

/// Removes a repeated closing vertex, repeated vertices and collinear vertices from `ring`
/// (points relative to the footprint's reference point), then checks it. The self-crossing test
/// comes before the area test because a bow-tie's lobes cancel in the signed area. The fixes are
/// counted whatever the outcome.
pub(super) fn clean_ring(ring: &[[f64; 2]], fixes: &mut RingFixes) -> Cleaned {
    let mut pts = ring.to_vec();
    if pts.len() >= 2 && pts[0] == pts[pts.len() - 1] {
        pts.pop();
        fixes.closing_vertex = true;
    }
    // Removing a vertex can make its neighbours repeated or collinear (a spike collapses onto
    // its base), so sweep until nothing changes.
    let mut changed = true;
    while changed && pts.len() >= 3 {
        changed = false;
        let mut i = 0;
        while i < pts.len() && pts.len() >= 3 {
            let n = pts.len();
            let (a, b, c) = (pts[(i + n - 1) % n], pts[i], pts[(i + 1) % n]);
            // A vertex repeating either neighbour is a repeat (not a collinear vertex).
            if distance(a, b) <= VERTEX_TOLERANCE_M || distance(b, c) <= VERTEX_TOLERANCE_M {
                pts.remove(i);
                fixes.repeated += 1;
                changed = true;
            } else if deviation_from_line(a, b, c) <= VERTEX_TOLERANCE_M {
                pts.remove(i);
                fixes.collinear += 1;
                changed = true;
            } else {
                i += 1;
            }
        }
    }
    if pts.len() < 3 {
        return Cleaned::Degenerate;
    }
    if find_crossings(&[&pts]).self_crossing {
        return Cleaned::SelfCrossing;
    }
    let signed_area = signed_area(&pts);
    let perimeter: f64 = (0..pts.len())
        .map(|i| distance(pts[i], pts[(i + 1) % pts.len()]))
        .sum();
    if 2.0 * signed_area.abs() < MIN_MEAN_WIDTH_M * perimeter {
        return Cleaned::Degenerate;
    }
    Cleaned::Ring(CleanRing {
        points: pts,
        signed_area,
    })
}

fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    (b[0] - a[0]).hypot(b[1] - a[1])
}

/// Distance from `b` to the line through `a` and `c`; 0 when `a` and `c` coincide (then `b` is
/// the tip of a zero-width spike).
fn deviation_from_line(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    let len = distance(a, c);
    if len <= VERTEX_TOLERANCE_M {
        return 0.0;
    }
    orient(a, c, b).abs() / len
}

/// Twice the signed area of triangle `a b c` (positive when counter-clockwise).
pub(super) fn orient(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
}

/// Signed area of a ring (shoelace), positive when counter-clockwise.
pub(super) fn signed_area(ring: &[[f64; 2]]) -> f64 {
    let n = ring.len();
    (0..n)
        .map(|i| {
            let (a, b) = (ring[i], ring[(i + 1) % n]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum::<f64>()
        / 2.0
}

/// How the edges of a feature's rings meet, beyond sharing consecutive vertices.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub(super) struct Crossings {
    /// Two edges of the same ring cross (a bow-tie).
    pub self_crossing: bool,
    /// A ring touches itself (a vertex on another of its edges, or overlapping edges).
    pub self_touching: bool,
    /// Edges of different rings cross (overlapping parts, a hole crossing its exterior).
    pub rings_cross: bool,
}

struct Segment {
    a: [f64; 2],
    b: [f64; 2],
    ring: usize,
    index: usize,
    ring_len: usize,
    min: [f64; 2],
    max: [f64; 2],
}

/// Finds crossings and self-contacts among the edges of `rings` (a sweep over x, so close to
/// linear for footprints whose edges do not all overlap in x).
pub(super) fn find_crossings(rings: &[&[[f64; 2]]]) -> Crossings {
    let mut segments: Vec<Segment> = rings
        .iter()
        .enumerate()
        .flat_map(|(ring, pts)| {
            let n = pts.len();
            (0..n).map(move |index| {
                let (a, b) = (pts[index], pts[(index + 1) % n]);
                Segment {
                    a,
                    b,
                    ring,
                    index,
                    ring_len: n,
                    min: [a[0].min(b[0]), a[1].min(b[1])],
                    max: [a[0].max(b[0]), a[1].max(b[1])],
                }
            })
        })
        .collect();
    segments.sort_by(|s, t| s.min[0].total_cmp(&t.min[0]));
    let mut found = Crossings::default();
    for (i, s) in segments.iter().enumerate() {
        for t in segments[i + 1..]
            .iter()
            .take_while(|t| t.min[0] <= s.max[0])
        {
            if t.min[1] > s.max[1] || t.max[1] < s.min[1] {
                continue;
            }
            let same_ring = s.ring == t.ring;
            if same_ring && adjacent(s.index, t.index, s.ring_len) {
                // Consecutive edges share a vertex by construction; after clean-up they are
                // never collinear, so they meet only there.
                continue;
            }
            match contact(s.a, s.b, t.a, t.b) {
                Contact::None => {}
                Contact::Cross if same_ring => found.self_crossing = true,
                Contact::Cross => found.rings_cross = true,
                Contact::Touch if same_ring => found.self_touching = true,
                Contact::Touch => {}
            }
        }
    }
    found
}

fn adjacent(i: usize, j: usize, n: usize) -> bool {
    (i + 1) % n == j || (j + 1) % n == i
}

enum Contact {
    None,
    /// The interiors cross at a single point.
    Cross,
    /// They meet at an endpoint or overlap along a line.
    Touch,
}

fn contact(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> Contact {
    let (o1, o2) = (orient(a, b, c), orient(a, b, d));
    let (o3, o4) = (orient(c, d, a), orient(c, d, b));
    if o1 * o2 < 0.0 && o3 * o4 < 0.0 {
        return Contact::Cross;
    }
    let on = |o: f64, p: [f64; 2], s: [f64; 2], e: [f64; 2]| {
        o == 0.0
            && p[0] >= s[0].min(e[0])
            && p[0] <= s[0].max(e[0])
            && p[1] >= s[1].min(e[1])
            && p[1] <= s[1].max(e[1])
    };
    if on(o1, c, a, b) || on(o2, d, a, b) || on(o3, a, c, d) || on(o4, b, c, d) {
        Contact::Touch
    } else {
        Contact::None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cleans_closing_repeated_and_collinear_vertices() {
        let ring = [
            [0.0, 0.0],
            [5.0, 0.0], // collinear
            [10.0, 0.0],
            [10.0, 0.0], // repeated
            [10.0, 10.0],
            [0.0, 10.0],
            [0.0, 0.0], // closing
        ];
        let mut fixes = RingFixes::default();
        let Cleaned::Ring(clean) = clean_ring(&ring, &mut fixes) else {
            panic!("not cleaned");
        };
        assert_eq!(clean.points.len(), 4);
        assert_eq!(clean.signed_area, 100.0);
        assert_eq!(
            fixes,
            RingFixes {
                closing_vertex: true,
                repeated: 1,
                collinear: 1
            }
        );
    }

    #[test]
    fn spikes_collapse_and_slivers_are_dropped() {
        // A square with a zero-width spike out of its top edge.
        let ring = [
            [0.0, 0.0],
            [10.0, 0.0],
            [10.0, 10.0],
            [5.0, 10.0],
            [5.0, 20.0],
            [5.0, 10.0],
            [0.0, 10.0],
        ];
        let mut fixes = RingFixes::default();
        let Cleaned::Ring(clean) = clean_ring(&ring, &mut fixes) else {
            panic!("not cleaned");
        };
        assert_eq!(clean.points.len(), 4, "{:?}", clean.points);
        let sliver = [[0.0, 0.0], [10.0, 0.0], [10.0, 0.01], [0.0, 0.01]];
        assert_eq!(clean_ring(&sliver, &mut fixes), Cleaned::Degenerate);
        let flat = [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]];
        assert_eq!(clean_ring(&flat, &mut fixes), Cleaned::Degenerate);
        let bow_tie = [[0.0, 0.0], [10.0, 10.0], [10.0, 0.0], [0.0, 10.0]];
        assert_eq!(clean_ring(&bow_tie, &mut fixes), Cleaned::SelfCrossing);
    }

    #[test]
    fn classifies_crossings() {
        let bow_tie = [[0.0, 0.0], [10.0, 10.0], [10.0, 0.0], [0.0, 10.0]];
        assert!(find_crossings(&[&bow_tie]).self_crossing);
        let square = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]];
        assert_eq!(find_crossings(&[&square]), Crossings::default());
        let shifted = square.map(|p| [p[0] + 5.0, p[1] + 5.0]);
        let c = find_crossings(&[&square, &shifted]);
        assert!(c.rings_cross && !c.self_crossing);
        // Two lobes meeting at (5, 5): the ring passes that point twice.
        let pinched = [
            [0.0, 0.0],
            [5.0, 5.0],
            [10.0, 0.0],
            [10.0, 10.0],
            [5.0, 5.0],
            [0.0, 10.0],
        ];
        let c = find_crossings(&[&pinched]);
        assert!(c.self_touching && !c.self_crossing);
    }
}
