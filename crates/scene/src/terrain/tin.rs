//! Error-bounded TIN of a height grid by greedy insertion into an incremental Delaunay
//! triangulation (Garland–Heckbert's greedy insertion, organised as in delatin/pydelatin).
//!
//! Grid coordinates are integers: column `x` to the right, row `y` down (row 0 is the top, i.e.
//! north). Internally every triangle is kept with a positive cross product
//! `(b − a) × (c − a) > 0` in these (x, y) coordinates; [`Tin`] triangles are emitted in the
//! reverse order, which is counter-clockwise seen from above in a north-up frame.
//!
//! One refinement step pops the triangle of largest priority, inserts its candidate sample
//! (strictly inside it, or on one of its edges), restores the Delaunay property with Lawson
//! flips, and re-rasterises only the triangles the insertion created or flipped. Priorities:
//! * `+∞` for a triangle that still has to be split regardless of heights: it contains a
//!   *forced* sample that is not yet a vertex (the full-resolution zone), or it is *mixed*
//!   (its closed footprint holds both valid and nodata samples) and holds a sample that is not
//!   one of its vertices; the candidate is the most central such sample (largest smallest
//!   barycentric weight), so splits stay balanced;
//! * otherwise `max |plane − h| / tolerance` over the valid samples of its footprint, pushed
//!   only when it exceeds 1; the candidate is the sample attaining it.
//!
//! When the queue is empty every valid sample covered by an all-valid triangle is within its
//! tolerance (checked against a tolerance shrunk by 1e-9 relative, which absorbs the rounding
//! difference between this plane evaluation and any other interpolation of the same
//! triangle), and every mixed triangle is a lattice triangle without any other sample (area
//! ½ cell², by Pick's theorem). Emitting only the triangles whose three vertices are valid
//! therefore leaves as holes exactly the half-cells that touch nodata: no kept triangle has a
//! nodata vertex or covers a nodata sample.

/// A triangulated irregular network over grid samples.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Tin {
    /// Vertex grid positions `[col, row]` (row 0 at the top).
    pub vertices: Vec<[u32; 2]>,
    /// Indices into `vertices`, counter-clockwise seen from above with north up (negative
    /// cross product in (col, row) coordinates, since rows grow southwards).
    pub triangles: Vec<[u32; 3]>,
}

/// What constrains the TIN beyond its heights.
pub(crate) struct Constraints<'a> {
    /// Allowed vertical error everywhere (metres, > 0), unless `tolerance` is given.
    pub max_error: f64,
    /// Allowed vertical error per sample (row-major, metres, > 0); overrides `max_error`.
    pub tolerance: Option<&'a [f32]>,
    /// Samples that must become vertices (row-major).
    pub forced: Option<&'a [bool]>,
}

/// Smallest tolerance used: below it the plane evaluation's rounding at the vertices (~1e-13 m)
/// could be mistaken for an error.
const MIN_TOLERANCE: f64 = 1e-6;
/// Relative shrink of tolerances that absorbs f64 rounding (see the module doc).
const TOLERANCE_SHRINK: f64 = 1.0 - 1e-9;

const NONE: u32 = u32::MAX;
const INVALID: u8 = 1;
const FORCED: u8 = 2;

/// Builds an error-bounded TIN of a row-major grid (`NaN` = nodata), every valid sample within
/// `max_error` (metres; raised to 1e-6 m when smaller or NaN) of the TIN. Grids narrower than 2
/// samples in either direction, or of 2³² samples or more, give an empty TIN.
pub fn tin_from_grid(heights: &[f32], width: usize, height: usize, max_error: f32) -> Tin {
    build(
        heights,
        width,
        height,
        &Constraints {
            max_error: max_error as f64,
            tolerance: None,
            forced: None,
        },
    )
}

/// [`tin_from_grid`] with per-sample tolerances and forced vertices.
pub(crate) fn build(heights: &[f32], width: usize, height: usize, c: &Constraints) -> Tin {
    if width < 2 || height < 2 || heights.len() != width * height || heights.len() > NONE as usize {
        return Tin::default();
    }
    let mut d = Delatin::new(heights, width, height, c);
    d.run();
    d.into_tin()
}

/// Bookkeeping of one triangle slot.
#[derive(Clone, Copy)]
struct Meta {
    /// Bumped whenever the slot is rewritten.
    version: u32,
    /// Version last rasterised, so a triangle pending twice is rasterised once.
    rasterised: u32,
    /// Current bucket when queued, `NONE` otherwise (stale queue entries are skipped).
    priority: u32,
    /// Sample (row-major index) the triangle would insert next.
    candidate: u32,
}

/// The state of the refinement.
struct Delatin<'a> {
    heights: &'a [f32],
    width: usize,
    max_error: f64,
    tolerance: Option<&'a [f32]>,
    /// Per-sample INVALID / FORCED bits, when any sample has one.
    class: Option<Vec<u8>>,
    /// `special_prefix[y]` = number of rows before `y` holding a classed sample.
    special_prefix: Vec<u32>,
    /// Grid width as the divisor that turns a vertex (its sample index) into `[x, y]`.
    width_u32: u32,
    /// Three vertices per triangle, each its row-major sample index `y·width + x` (no vertex
    /// table: the flips read coordinates without a dependent cache miss); half-edge `e` goes from `tris[e]` to `tris[next(e)]`.
    tris: Vec<u32>,
    /// Opposite half-edge of each half-edge, `NONE` on the grid's outer boundary.
    halfedges: Vec<u32>,
    /// Per-triangle bookkeeping, one 16-byte record (one cache line access per triangle).
    meta: Vec<Meta>,
    pending: Vec<u32>,
    /// Triangles by priority; see [`BucketQueue`].
    queue: BucketQueue,
    /// Coordinates fit `in_circle` in i64 (grids up to 16384 samples a side).
    small: bool,
    flip_stack: Vec<u32>,
}

fn next(e: u32) -> u32 {
    if e % 3 == 2 {
        e - 2
    } else {
        e + 1
    }
}

fn prev(e: u32) -> u32 {
    if e % 3 == 0 {
        e + 2
    } else {
        e - 1
    }
}

fn cross(a: [i32; 2], b: [i32; 2], c: [i32; 2]) -> i64 {
    (b[0] - a[0]) as i64 * (c[1] - a[1]) as i64 - (b[1] - a[1]) as i64 * (c[0] - a[0]) as i64
}

/// Whether `d` is strictly inside the circumcircle of the positive triangle `abc` (exact: in
/// i64 when every coordinate is below 2¹⁴ (`small`), where the terms stay below 2⁶¹, else in
/// i128).
fn in_circle(a: [i32; 2], b: [i32; 2], c: [i32; 2], d: [i32; 2], small: bool) -> bool {
    if small {
        let (ax, ay) = ((a[0] - d[0]) as i64, (a[1] - d[1]) as i64);
        let (bx, by) = ((b[0] - d[0]) as i64, (b[1] - d[1]) as i64);
        let (cx, cy) = ((c[0] - d[0]) as i64, (c[1] - d[1]) as i64);
        let (a2, b2, c2) = (ax * ax + ay * ay, bx * bx + by * by, cx * cx + cy * cy);
        return ax * (by * c2 - b2 * cy) - ay * (bx * c2 - b2 * cx) + a2 * (bx * cy - by * cx) > 0;
    }
    let (ax, ay) = ((a[0] - d[0]) as i128, (a[1] - d[1]) as i128);
    let (bx, by) = ((b[0] - d[0]) as i128, (b[1] - d[1]) as i128);
    let (cx, cy) = ((c[0] - d[0]) as i128, (c[1] - d[1]) as i128);
    let (a2, b2, c2) = (ax * ax + ay * ay, bx * bx + by * by, cx * cx + cy * cy);
    ax * (by * c2 - b2 * cy) - ay * (bx * c2 - b2 * cx) + a2 * (bx * cy - by * cx) > 0
}

/// Integer floor division (`d > 0`).
fn floor_div(n: i64, d: i64) -> i64 {
    n.div_euclid(d)
}

/// Integer ceiling division (`d > 0`).
fn ceil_div(n: i64, d: i64) -> i64 {
    -(-n).div_euclid(d)
}

/// One edge function `E(x, y) = a·x + b·y + c`, ≥ 0 inside the triangle.
#[derive(Clone, Copy)]
struct Edge {
    a: i64,
    b: i64,
    c: i64,
}

impl Edge {
    /// Edge `p → q` of a positive triangle: `cross(p, q, s)`.
    fn new(p: [i32; 2], q: [i32; 2]) -> Edge {
        let (px, py, qx, qy) = (p[0] as i64, p[1] as i64, q[0] as i64, q[1] as i64);
        Edge {
            a: -(qy - py),
            b: qx - px,
            c: -(qx - px) * py + (qy - py) * px,
        }
    }

    fn at(&self, x: i64, y: i64) -> i64 {
        self.a * x + self.b * y + self.c
    }

    /// Narrows `[lo, hi]` to the x where `E(x, y) ≥ 0`.
    fn clip(&self, y: i64, lo: &mut i64, hi: &mut i64) {
        let r = self.b * y + self.c;
        if self.a > 0 {
            *lo = (*lo).max(ceil_div(-r, self.a));
        } else if self.a < 0 {
            *hi = (*hi).min(floor_div(r, -self.a));
        } else if r < 0 {
            *hi = *lo - 1;
        }
    }
}

/// What rasterising a triangle found.
struct Scan {
    priority: f64,
    candidate: [i32; 2],
}

impl<'a> Delatin<'a> {
    fn new(heights: &'a [f32], width: usize, height: usize, c: &Constraints<'a>) -> Self {
        let mut class = None;
        let mut special_prefix = vec![0u32; height + 1];
        let forced = c.forced.filter(|f| f.len() == heights.len());
        if forced.is_some_and(|f| f.iter().any(|&b| b)) || heights.iter().any(|h| h.is_nan()) {
            let cl: Vec<u8> = (0..heights.len())
                .map(|i| {
                    let mut k = 0;
                    if heights[i].is_nan() {
                        k |= INVALID;
                    } else if forced.is_some_and(|f| f[i]) {
                        k |= FORCED;
                    }
                    k
                })
                .collect();
            for y in 0..height {
                let special = cl[y * width..(y + 1) * width].iter().any(|&k| k != 0);
                special_prefix[y + 1] = special_prefix[y] + special as u32;
            }
            class = Some(cl);
        }
        let mut d = Delatin {
            heights,
            width,
            max_error: (c.max_error.max(MIN_TOLERANCE)) * TOLERANCE_SHRINK,
            tolerance: c.tolerance.filter(|t| t.len() == heights.len()),
            class,
            special_prefix,
            width_u32: width as u32,
            tris: Vec::new(),
            halfedges: Vec::new(),
            meta: Vec::new(),
            pending: Vec::new(),
            queue: BucketQueue::new(),
            small: width.max(height) <= 1 << 14,
            flip_stack: Vec::new(),
        };
        let (x1, y1) = (width as i32 - 1, height as i32 - 1);
        let p0 = d.add_point([0, 0]);
        let p1 = d.add_point([x1, 0]);
        let p2 = d.add_point([0, y1]);
        let p3 = d.add_point([x1, y1]);
        let t0 = d.add_triangle(p0, p1, p3, NONE, NONE, NONE, None);
        d.add_triangle(p0, p3, p2, t0 + 2, NONE, NONE, None);
        d.flush();
        d
    }

    fn run(&mut self) {
        while let Some((t, bucket)) = self.queue.pop() {
            let t = t as usize;
            if self.meta[t].priority != bucket {
                continue;
            }
            self.step(t);
            self.flush();
        }
    }

    /// Grid position of vertex `p`.
    fn xy(&self, p: u32) -> [i32; 2] {
        [(p % self.width_u32) as i32, (p / self.width_u32) as i32]
    }

    fn add_point(&mut self, p: [i32; 2]) -> u32 {
        p[1] as u32 * self.width_u32 + p[0] as u32
    }

    /// Writes triangle `abc` with the given opposite half-edges into slot `e / 3` (a new slot
    /// when `e` is `None`), links the opposites back, and queues it for rasterisation.
    #[allow(clippy::too_many_arguments)]
    fn add_triangle(
        &mut self,
        a: u32,
        b: u32,
        c: u32,
        ab: u32,
        bc: u32,
        ca: u32,
        e: Option<u32>,
    ) -> u32 {
        let e = match e {
            Some(e) => e,
            None => {
                let e = self.tris.len() as u32;
                self.tris.extend([0, 0, 0]);
                self.halfedges.extend([NONE; 3]);
                self.meta.push(Meta {
                    version: 0,
                    rasterised: NONE,
                    priority: NONE,
                    candidate: 0,
                });
                e
            }
        };
        let t = (e / 3) as usize;
        self.tris[e as usize..e as usize + 3].copy_from_slice(&[a, b, c]);
        for (i, h) in [ab, bc, ca].into_iter().enumerate() {
            self.halfedges[e as usize + i] = h;
            if h != NONE {
                self.halfedges[h as usize] = e + i as u32;
            }
        }
        let m = &mut self.meta[t];
        m.version = m.version.wrapping_add(1);
        m.priority = NONE;
        self.pending.push(t as u32);
        e
    }

    fn flush(&mut self) {
        let pending = std::mem::take(&mut self.pending);
        for &t in &pending {
            let t = t as usize;
            if self.meta[t].rasterised == self.meta[t].version {
                continue;
            }
            self.meta[t].rasterised = self.meta[t].version;
            let scan = self.scan(t);
            let [x, y] = scan.candidate;
            self.meta[t].candidate = y as u32 * self.width_u32 + x as u32;
            if scan.priority > 1.0 {
                let bucket = BucketQueue::bucket(scan.priority);
                self.meta[t].priority = bucket;
                self.queue.push(t as u32, bucket);
            }
        }
        self.pending = pending;
        self.pending.clear();
    }

    fn vertex(&self, t: usize, i: usize) -> [i32; 2] {
        self.xy(self.tris[3 * t + i])
    }

    /// Rasterises triangle `t` over the grid and returns its priority and candidate.
    fn scan(&self, t: usize) -> Scan {
        let v = [self.vertex(t, 0), self.vertex(t, 1), self.vertex(t, 2)];
        let y_min = v.iter().map(|p| p[1]).min().unwrap_or(0) as usize;
        let y_max = v.iter().map(|p| p[1]).max().unwrap_or(0) as usize;
        let slow =
            self.class.is_some() && self.special_prefix[y_max + 1] > self.special_prefix[y_min];
        if slow || self.tolerance.is_some() {
            self.scan_classified(v, y_min, y_max)
        } else {
            self.scan_plain(v, y_min, y_max)
        }
    }

    /// Height plane of a triangle: `z(x, y) = z0 + gx·(x − x0) + gy·(y − y0)`.
    fn plane(&self, v: &[[i32; 2]; 3]) -> (f64, f64, f64) {
        let h = |p: [i32; 2]| self.heights[p[1] as usize * self.width + p[0] as usize] as f64;
        let (z0, z1, z2) = (h(v[0]), h(v[1]), h(v[2]));
        let (dx1, dy1) = ((v[1][0] - v[0][0]) as f64, (v[1][1] - v[0][1]) as f64);
        let (dx2, dy2) = ((v[2][0] - v[0][0]) as f64, (v[2][1] - v[0][1]) as f64);
        let det = dx1 * dy2 - dy1 * dx2;
        let gx = ((z1 - z0) * dy2 - (z2 - z0) * dy1) / det;
        let gy = ((z2 - z0) * dx1 - (z1 - z0) * dx2) / det;
        (z0, gx, gy)
    }

    /// Span `[lo, hi]` of row `y` inside the triangle (empty when `lo > hi`).
    fn span(edges: &[Edge; 3], y: i64, x_min: i64, x_max: i64) -> (i64, i64) {
        let (mut lo, mut hi) = (x_min, x_max);
        for e in edges {
            e.clip(y, &mut lo, &mut hi);
        }
        (lo, hi)
    }

    /// The hot path: all samples valid, one tolerance.
    fn scan_plain(&self, v: [[i32; 2]; 3], y_min: usize, y_max: usize) -> Scan {
        let edges = [
            Edge::new(v[0], v[1]),
            Edge::new(v[1], v[2]),
            Edge::new(v[2], v[0]),
        ];
        let x_min = v.iter().map(|p| p[0]).min().unwrap_or(0) as i64;
        let x_max = v.iter().map(|p| p[0]).max().unwrap_or(0) as i64;
        let (z0, gx, gy) = self.plane(&v);
        let (x0, y0) = (v[0][0] as f64, v[0][1] as f64);
        let mut best = 0.0f64;
        let mut at = v[0];
        for y in y_min..=y_max {
            let (lo, hi) = Self::span(&edges, y as i64, x_min, x_max);
            if lo > hi {
                continue;
            }
            let row = &self.heights[y * self.width + lo as usize..=y * self.width + hi as usize];
            // z at x = lo, then one gx per sample.
            let z_lo = z0 + gx * (lo as f64 - x0) + gy * (y as f64 - y0);
            let m = row_max_error(row, z_lo, gx);
            if m > best {
                best = m;
                let i = row_argmax_error(row, z_lo, gx, m);
                at = [lo as i32 + i as i32, y as i32];
            }
        }
        if v.contains(&at) {
            best = 0.0;
        }
        Scan {
            priority: best / self.max_error,
            candidate: at,
        }
    }

    /// The general path: nodata, forced samples and per-sample tolerances.
    fn scan_classified(&self, v: [[i32; 2]; 3], y_min: usize, y_max: usize) -> Scan {
        let edges = [
            Edge::new(v[0], v[1]),
            Edge::new(v[1], v[2]),
            Edge::new(v[2], v[0]),
        ];
        let x_min = v.iter().map(|p| p[0]).min().unwrap_or(0) as i64;
        let x_max = v.iter().map(|p| p[0]).max().unwrap_or(0) as i64;
        let (z0, gx, gy) = self.plane(&v);
        let (x0, y0) = (v[0][0] as f64, v[0][1] as f64);
        let (mut saw_valid, mut saw_invalid) = (false, false);
        // (centrality, position) of the best non-vertex sample, forced or any.
        let mut forced: Option<(i64, [i32; 2])> = None;
        let mut any: Option<(i64, [i32; 2])> = None;
        let mut best = 0.0f64;
        let mut at = v[0];
        for y in y_min..=y_max {
            let yi = y as i64;
            let (lo, hi) = Self::span(&edges, yi, x_min, x_max);
            for x in lo..=hi {
                let i = y * self.width + x as usize;
                let k = self.class.as_ref().map_or(0, |c| c[i]);
                let w = edges.map(|e| e.at(x, yi));
                let is_vertex = w.iter().filter(|&&w| w == 0).count() >= 2;
                let p = [x as i32, y as i32];
                let centrality = w[0].min(w[1]).min(w[2]);
                if !is_vertex && any.is_none_or(|(c, _)| centrality > c) {
                    any = Some((centrality, p));
                }
                if k & INVALID != 0 {
                    saw_invalid = true;
                    continue;
                }
                saw_valid = true;
                if k & FORCED != 0 && !is_vertex && forced.is_none_or(|(c, _)| centrality > c) {
                    forced = Some((centrality, p));
                }
                if is_vertex {
                    continue;
                }
                let z = z0 + gx * (x as f64 - x0) + gy * (y as f64 - y0);
                let dz = (z - self.heights[i] as f64).abs();
                let tol = self.tolerance.map_or(self.max_error, |t| {
                    (t[i] as f64).max(MIN_TOLERANCE) * TOLERANCE_SHRINK
                });
                let e = dz / tol;
                if e > best {
                    best = e;
                    at = p;
                }
            }
        }
        let urgent = if saw_invalid {
            if saw_valid {
                any
            } else {
                None
            }
        } else {
            forced
        };
        match (urgent, saw_invalid) {
            (Some((_, p)), _) => Scan {
                priority: f64::INFINITY,
                candidate: p,
            },
            (None, true) => Scan {
                priority: 0.0,
                candidate: at,
            },
            (None, false) => Scan {
                priority: best,
                candidate: at,
            },
        }
    }

    /// Inserts the candidate of triangle `t` (inside it or on one of its edges).
    fn step(&mut self, t: usize) {
        let e0 = 3 * t as u32;
        let (p0, p1, p2) = (self.tris[3 * t], self.tris[3 * t + 1], self.tris[3 * t + 2]);
        let (a, b, c) = (self.xy(p0), self.xy(p1), self.xy(p2));
        let pn = self.meta[t].candidate;
        let p = self.xy(pn);
        if cross(a, b, p) == 0 {
            self.split_edge(pn, e0);
        } else if cross(b, c, p) == 0 {
            self.split_edge(pn, e0 + 1);
        } else if cross(c, a, p) == 0 {
            self.split_edge(pn, e0 + 2);
        } else {
            let (h0, h1, h2) = (
                self.halfedges[e0 as usize],
                self.halfedges[e0 as usize + 1],
                self.halfedges[e0 as usize + 2],
            );
            let t0 = self.add_triangle(p0, p1, pn, h0, NONE, NONE, Some(e0));
            let t1 = self.add_triangle(p1, p2, pn, h1, NONE, t0 + 1, None);
            let t2 = self.add_triangle(p2, p0, pn, h2, t0 + 2, t1 + 1, None);
            self.legalize(t0);
            self.legalize(t1);
            self.legalize(t2);
        }
    }

    /// Inserts vertex `pn` lying on half-edge `a`, splitting the one or two triangles sharing it.
    fn split_edge(&mut self, pn: u32, a: u32) {
        let a0 = a - a % 3;
        let (al, ar) = (next(a), prev(a));
        let (p0, pr, pl) = (
            self.tris[ar as usize],
            self.tris[a as usize],
            self.tris[al as usize],
        );
        let (hal, har) = (self.halfedges[al as usize], self.halfedges[ar as usize]);
        let b = self.halfedges[a as usize];
        if b == NONE {
            let t0 = self.add_triangle(pn, p0, pr, NONE, har, NONE, Some(a0));
            let t1 = self.add_triangle(p0, pn, pl, t0, NONE, hal, None);
            self.legalize(t0 + 1);
            self.legalize(t1 + 2);
            return;
        }
        let b0 = b - b % 3;
        let (bl, br) = (prev(b), next(b));
        let p1 = self.tris[bl as usize];
        let (hbl, hbr) = (self.halfedges[bl as usize], self.halfedges[br as usize]);
        let t0 = self.add_triangle(p0, pr, pn, har, NONE, NONE, Some(a0));
        let t1 = self.add_triangle(pr, p1, pn, hbr, NONE, t0 + 1, Some(b0));
        let t2 = self.add_triangle(p1, pl, pn, hbl, NONE, t1 + 1, None);
        let t3 = self.add_triangle(pl, p0, pn, hal, t0 + 2, t2 + 1, None);
        self.legalize(t0);
        self.legalize(t1);
        self.legalize(t2);
        self.legalize(t3);
    }

    /// Lawson flips from half-edge `a`, whose triangle's third vertex is the new point.
    fn legalize(&mut self, a: u32) {
        self.flip_stack.push(a);
        while let Some(a) = self.flip_stack.pop() {
            let b = self.halfedges[a as usize];
            if b == NONE {
                continue;
            }
            let (a0, b0) = (a - a % 3, b - b % 3);
            let (al, ar) = (next(a), prev(a));
            let (bl, br) = (prev(b), next(b));
            let (p0, pr, pl, p1) = (
                self.tris[ar as usize],
                self.tris[a as usize],
                self.tris[al as usize],
                self.tris[bl as usize],
            );
            let c = |p: u32| self.xy(p);
            if !in_circle(c(pr), c(pl), c(p0), c(p1), self.small) {
                continue;
            }
            let (hal, har) = (self.halfedges[al as usize], self.halfedges[ar as usize]);
            let (hbl, hbr) = (self.halfedges[bl as usize], self.halfedges[br as usize]);
            let t0 = self.add_triangle(p0, p1, pl, NONE, hbl, hal, Some(a0));
            let t1 = self.add_triangle(p1, p0, pr, t0, har, hbr, Some(b0));
            self.flip_stack.push(t1 + 2);
            self.flip_stack.push(t0 + 1);
        }
    }

    /// The triangles whose three vertices are valid, with their vertices re-indexed.
    fn into_tin(self) -> Tin {
        let valid = |p: u32| !self.heights[p as usize].is_nan();
        let mut index = vec![NONE; self.heights.len()];
        let mut tin = Tin::default();
        for t in self.tris.chunks_exact(3) {
            if !t.iter().all(|&p| valid(p)) {
                continue;
            }
            // Reversed: positive in (col, row) with rows down is clockwise seen from above.
            let tri = [t[0], t[2], t[1]].map(|p| {
                if index[p as usize] == NONE {
                    index[p as usize] = tin.vertices.len() as u32;
                    let [x, y] = self.xy(p);
                    tin.vertices.push([x as u32, y as u32]);
                }
                index[p as usize]
            });
            tin.triangles.push(tri);
        }
        tin
    }
}

/// A max-priority queue of triangles over logarithmic buckets: priorities > 1 are bucketed by
/// their f32 exponent and top 13 mantissa bits (ties within 0.012 % relative, popped last-in
/// first-out), which turns the binary heap's cache misses into appends and pops at the end of
/// a few hot vectors. The greedy order is exact up to that resolution; the error bound does
/// not depend on the order at all. Entries are never removed: a popped entry is stale unless
/// its bucket is still its triangle's (a live triangle popped twice is merely refined again,
/// which is valid).
struct BucketQueue {
    buckets: Vec<Vec<u32>>,
    /// No bucket above this one holds entries.
    top: usize,
}

impl BucketQueue {
    const SHIFT: u32 = 10;
    const ONE: u32 = 0x3F80_0000; // 1.0f32

    fn new() -> Self {
        let count = ((f32::INFINITY.to_bits() - Self::ONE) >> Self::SHIFT) as usize + 1;
        BucketQueue {
            buckets: (0..count).map(|_| Vec::new()).collect(),
            top: 0,
        }
    }

    /// Bucket of a priority > 1 (+∞ gets the highest).
    fn bucket(priority: f64) -> u32 {
        ((priority as f32).to_bits().saturating_sub(Self::ONE)) >> Self::SHIFT
    }

    fn push(&mut self, t: u32, bucket: u32) {
        self.buckets[bucket as usize].push(t);
        self.top = self.top.max(bucket as usize);
    }

    /// Pops a triangle of the highest non-empty bucket, with that bucket.
    fn pop(&mut self) -> Option<(u32, u32)> {
        loop {
            if let Some(t) = self.buckets[self.top].pop() {
                return Some((t, self.top as u32));
            }
            if self.top == 0 {
                return None;
            }
            self.top -= 1;
        }
    }
}

/// `max |z_lo + gx·i − row[i]|` over a row span; several accumulators so the loop pipelines.
fn row_max_error(row: &[f32], z_lo: f64, gx: f64) -> f64 {
    let mut m = [0.0f64; 4];
    let chunks = row.chunks_exact(4);
    let rest = chunks.remainder();
    let mut base = 0usize;
    for c in chunks {
        for j in 0..4 {
            let z = z_lo + gx * (base + j) as f64;
            let d = (z - c[j] as f64).abs();
            m[j] = if d > m[j] { d } else { m[j] };
        }
        base += 4;
    }
    for (j, &h) in rest.iter().enumerate() {
        let z = z_lo + gx * (base + j) as f64;
        let d = (z - h as f64).abs();
        m[0] = if d > m[0] { d } else { m[0] };
    }
    m[0].max(m[1]).max(m[2].max(m[3]))
}

/// First index where [`row_max_error`]'s maximum `m` is reached (same arithmetic).
fn row_argmax_error(row: &[f32], z_lo: f64, gx: f64, m: f64) -> usize {
    row.iter()
        .enumerate()
        .position(|(j, &h)| (z_lo + gx * j as f64 - h as f64).abs() == m)
        .unwrap_or(0)
}

/// Calls `f(col, row, |interpolated − sample|)` for every valid sample covered by a triangle
/// of `tin` (samples on shared edges once per triangle). Interpolation is barycentric in f64,
/// independent of the plane form used while building.
pub fn for_each_vertical_error(
    heights: &[f32],
    width: usize,
    tin: &Tin,
    mut f: impl FnMut(usize, usize, f64),
) {
    let h = |x: i64, y: i64| heights[y as usize * width + x as usize];
    for t in &tin.triangles {
        let p = t.map(|i| {
            let [x, y] = tin.vertices[i as usize];
            [x as i64, y as i64]
        });
        let area =
            (p[1][0] - p[0][0]) * (p[2][1] - p[0][1]) - (p[1][1] - p[0][1]) * (p[2][0] - p[0][0]);
        if area == 0 {
            continue;
        }
        let z = p.map(|q| h(q[0], q[1]) as f64);
        let w = |a: [i64; 2], b: [i64; 2], x: i64, y: i64| {
            (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0])
        };
        let (x_lo, x_hi) = (p.iter().map(|q| q[0]).min(), p.iter().map(|q| q[0]).max());
        let (y_lo, y_hi) = (p.iter().map(|q| q[1]).min(), p.iter().map(|q| q[1]).max());
        let (Some(x_lo), Some(x_hi), Some(y_lo), Some(y_hi)) = (x_lo, x_hi, y_lo, y_hi) else {
            continue;
        };
        for y in y_lo..=y_hi {
            for x in x_lo..=x_hi {
                let w0 = w(p[1], p[2], x, y);
                let w1 = w(p[2], p[0], x, y);
                let w2 = w(p[0], p[1], x, y);
                let inside = if area > 0 {
                    w0 >= 0 && w1 >= 0 && w2 >= 0
                } else {
                    w0 <= 0 && w1 <= 0 && w2 <= 0
                };
                let sample = h(x, y);
                if !inside || sample.is_nan() {
                    continue;
                }
                let zi = (w0 as f64 * z[0] + w1 as f64 * z[1] + w2 as f64 * z[2]) / area as f64;
                f(x as usize, y as usize, (zi - sample as f64).abs());
            }
        }
    }
}

/// Largest `|interpolated − sample|` over all valid samples covered by `tin` (metres).
pub fn max_vertical_error(heights: &[f32], width: usize, tin: &Tin) -> f64 {
    let mut m = 0.0f64;
    for_each_vertical_error(heights, width, tin, |_, _, e| m = m.max(e));
    m
}
