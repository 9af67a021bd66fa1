//! LOD1 extrusion throughput: 10,000 generated footprints (rectangles, L-shapes, courtyards,
//! randomly rotated) over 4 km × 4 km of rolling synthetic terrain on a 5 m DTM.
//!
//! `cargo bench -p sitecast-scene --bench buildings`; criterion reports footprints per second
//! (one element = one footprint).

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use nalgebra::Point3;
use sitecast_geo::{AttrValue, Crs, Dtm, Footprint, FootprintSet, LocalFrame, Polygon};
use sitecast_scene::buildings::{extrude_buildings, BuildingOptions};

const FOOTPRINTS: usize = 10_000;
const CENTRE: [f64; 2] = [651_000.0, 6_862_000.0];
const HALF: f64 = 2_000.0;

/// Rolling terrain, 800 × 800 cells of 5 m.
fn dtm() -> Dtm {
    let (n, cell) = (800, 5.0);
    let heights = (0..n * n)
        .map(|i| {
            let (x, y) = ((i % n) as f64 * cell, (i / n) as f64 * cell);
            (150.0 + 20.0 * (x / 700.0).sin() * (y / 900.0).cos() + 0.01 * x) as f32
        })
        .collect();
    let gt = [CENTRE[0] - HALF, cell, 0.0, CENTRE[1] + HALF, 0.0, -cell];
    Dtm::from_parts(n, n, gt, Crs::from_epsg(2154).unwrap(), heights).unwrap()
}

/// A seeded generator (xorshift), so every run meshes the same footprints.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }

    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

fn footprints() -> FootprintSet {
    let mut rng = Rng(0x2545_f491_4f6c_dd1d);
    let features = (0..FOOTPRINTS)
        .map(|i| {
            let (w, d) = (rng.range(8.0, 30.0), rng.range(7.0, 20.0));
            let shape: Vec<Vec<[f64; 2]>> = match i % 3 {
                0 => vec![vec![[0.0, 0.0], [w, 0.0], [w, d], [0.0, d]]],
                1 => {
                    let (a, b) = (w * 0.4, d * 0.5);
                    vec![vec![
                        [0.0, 0.0],
                        [w, 0.0],
                        [w, b],
                        [a, b],
                        [a, d + 10.0],
                        [0.0, d + 10.0],
                    ]]
                }
                _ => {
                    let (w, d) = (w + 10.0, d + 10.0);
                    vec![
                        vec![[0.0, 0.0], [w, 0.0], [w, d], [0.0, d]],
                        vec![
                            [4.0, 4.0],
                            [4.0, d - 4.0],
                            [w - 4.0, d - 4.0],
                            [w - 4.0, 4.0],
                        ],
                    ]
                }
            };
            let (ox, oy) = (rng.range(-0.95, 0.95) * HALF, rng.range(-0.95, 0.95) * HALF);
            let (s, c) = rng.range(0.0, std::f64::consts::PI).sin_cos();
            let top = 200.0 + rng.range(0.0, 20.0);
            let mut rings = shape.into_iter().map(|ring| {
                ring.into_iter()
                    .map(|[x, y]| {
                        [
                            CENTRE[0] + ox + c * x - s * y,
                            CENTRE[1] + oy + s * x + c * y,
                            top,
                        ]
                    })
                    .collect::<Vec<_>>()
            });
            let exterior = rings.next().unwrap();
            Footprint {
                fid: Some(i as u64),
                name: format!("fid {i}"),
                attributes: vec![("HAUTEUR".into(), AttrValue::Real(9.0))],
                polygons: vec![Polygon {
                    exterior,
                    holes: rings.collect(),
                }],
                repairs: vec![],
            }
        })
        .collect();
    FootprintSet {
        features,
        skipped: vec![],
        source_crs_name: "RGF93 v1 / Lambert-93".into(),
        layer: "bench".into(),
    }
}

fn bench(c: &mut Criterion) {
    let (dtm, set) = (dtm(), footprints());
    let frame = LocalFrame::at(Point3::new(CENTRE[0], CENTRE[1], 150.0));
    let options = BuildingOptions::default();
    let (mesh, _, report) = extrude_buildings(&set, "bench", &dtm, &frame, &options).unwrap();
    assert_eq!(report.built, FOOTPRINTS, "{:?}", report.skipped);
    eprintln!(
        "{FOOTPRINTS} footprints → {} triangles, {} vertices",
        mesh.triangle_count(),
        mesh.vertex_count()
    );
    let mut group = c.benchmark_group("buildings");
    group.throughput(Throughput::Elements(FOOTPRINTS as u64));
    group.sample_size(10);
    group.bench_function("extrude_10k_footprints", |b| {
        b.iter(|| extrude_buildings(&set, "bench", &dtm, &frame, &options).unwrap())
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
