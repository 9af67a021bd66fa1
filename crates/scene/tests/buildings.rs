//! LOD1 extrusion: exact volumes of known shapes, the synthetic fixture site, messy and random
//! footprints, Lambert-93 magnitudes.

use std::path::Path;

use nalgebra::{Point3, Vector3};
use sitecast_geo::{
    read_footprints, AttrValue, Crs, Dtm, DtmReadOptions, Footprint, FootprintSet, LocalFrame,
    Polygon, SkippedFeature,
};
use sitecast_scene::buildings::{
    extrude_buildings, is_closed, volume, BaseHeight, BuildingOptions, BuildingReport, HeightSource,
};
use sitecast_scene::mesh::{Mesh, ObjectInfo, FIRST_OBJECT_ID};

/// A Lambert-93 point near Paris, where every test building stands.
const X0: f64 = 651_200.0;
const Y0: f64 = 6_861_900.0;

/// A tilted plane z = 100 + 0.01·dx + 0.02·dy on 2 m cells, 1.2 km wide around (X0, Y0):
/// bilinear sampling reproduces it exactly, so the base (its minimum over the footprint, at a
/// vertex) is known.
fn plane_dtm() -> Dtm {
    let (n, cell, half) = (600, 2.0, 600.0);
    let mut heights = Vec::with_capacity(n * n);
    for row in 0..n {
        for col in 0..n {
            let dx = -half + (col as f64 + 0.5) * cell;
            let dy = half - (row as f64 + 0.5) * cell;
            heights.push(plane(dx, dy) as f32);
        }
    }
    let gt = [X0 - half, cell, 0.0, Y0 + half, 0.0, -cell];
    Dtm::from_parts(n, n, gt, Crs::from_epsg(2154).unwrap(), heights).unwrap()
}

fn plane(dx: f64, dy: f64) -> f64 {
    100.0 + 0.01 * dx + 0.02 * dy
}

/// A ring of offsets from (X0, Y0), with Z = `z` (NaN for 2D).
fn ring(offsets: &[[f64; 2]], z: f64) -> Vec<[f64; 3]> {
    offsets.iter().map(|p| [X0 + p[0], Y0 + p[1], z]).collect()
}

fn rect(x: f64, y: f64, w: f64, h: f64) -> Vec<[f64; 2]> {
    vec![[x, y], [x + w, y], [x + w, y + h], [x, y + h]]
}

fn feature(id: &str, polygons: Vec<Polygon>, hauteur: Option<f64>) -> Footprint {
    Footprint {
        fid: None,
        name: id.into(),
        attributes: vec![
            ("ID".into(), AttrValue::Text(id.into())),
            (
                "HAUTEUR".into(),
                hauteur.map_or(AttrValue::Null, AttrValue::Real),
            ),
        ],
        polygons,
        repairs: vec![],
    }
}

fn simple(exterior: Vec<[f64; 3]>) -> Vec<Polygon> {
    vec![Polygon {
        exterior,
        holes: vec![],
    }]
}

fn set(features: Vec<Footprint>) -> FootprintSet {
    FootprintSet {
        features,
        skipped: vec![],
        source_crs_name: "RGF93 v1 / Lambert-93".into(),
        layer: "batiment".into(),
    }
}

fn extrude(
    features: Vec<Footprint>,
    frame: &LocalFrame,
    options: &BuildingOptions,
) -> (Mesh, Vec<ObjectInfo>, BuildingReport) {
    let (mesh, objects, report) =
        extrude_buildings(&set(features), "test.gpkg", &plane_dtm(), frame, options).unwrap();
    mesh.sanity_check().unwrap();
    (mesh, objects, report)
}

fn relative_error(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

/// Every object closed, outward, and as big as its footprint times its height.
fn assert_solids(mesh: &Mesh, objects: &[ObjectInfo], tolerance: f64) {
    for o in objects {
        assert!(is_closed(mesh, o.id), "object {} is not closed", o.id);
        let expected = o.footprint_area_m2.unwrap() * (o.top_z.unwrap() - o.base_z.unwrap());
        let v = volume(mesh, o.id);
        assert!(v > 0.0, "object {} has inward normals ({v} m³)", o.id);
        assert!(
            relative_error(v, expected) < tolerance,
            "object {} ({:?}): volume {v} m³, expected {expected} m³",
            o.id,
            o.feature_id
        );
    }
}

#[test]
fn known_shapes_have_exact_volumes_and_are_closed() {
    let l_shape = [
        [0.0, 0.0],
        [20.0, 0.0],
        [20.0, 8.0],
        [8.0, 8.0],
        [8.0, 18.0],
        [0.0, 18.0],
    ];
    let l_shape: Vec<_> = l_shape.iter().map(|p| [p[0] + 40.0, p[1]]).collect();
    let mut court = rect(-32.0, 10.0, 16.0, 10.0);
    court.reverse();
    let shapes = vec![
        (
            feature(
                "rect",
                simple(ring(&rect(10.0, 10.0, 8.0, 6.0), 110.0)),
                None,
            ),
            48.0,
        ),
        (feature("l", simple(ring(&l_shape, 112.0)), None), 240.0),
        (
            feature(
                "court",
                vec![Polygon {
                    exterior: ring(&rect(-40.0, 0.0, 40.0, 30.0), 115.0),
                    holes: vec![ring(&court, 115.0)],
                }],
                None,
            ),
            1040.0,
        ),
        (
            feature(
                "multi",
                vec![
                    Polygon {
                        exterior: ring(&rect(-30.0, -40.0, 20.0, 12.0), 111.0),
                        holes: vec![],
                    },
                    Polygon {
                        exterior: ring(&rect(0.0, -40.0, 20.0, 12.0), 111.0),
                        holes: vec![],
                    },
                ],
                None,
            ),
            480.0,
        ),
    ];
    let expected_areas: Vec<f64> = shapes.iter().map(|s| s.1).collect();
    let features: Vec<Footprint> = shapes.into_iter().map(|s| s.0).collect();
    let frame = LocalFrame::at(Point3::new(X0 + 3.0, Y0 - 2.0, 100.0));
    let (mesh, objects, report) = extrude(features.clone(), &frame, &BuildingOptions::default());
    assert_eq!(report.built, 4, "{report:?}");
    assert!(
        report.skipped.is_empty() && report.repaired.is_empty(),
        "{report:?}"
    );
    assert_eq!(report.height_source_counts[0], ("vertex Z".into(), 4));
    for ((o, f), area) in objects.iter().zip(&features).zip(&expected_areas) {
        assert!((o.footprint_area_m2.unwrap() - area).abs() < 1e-9 * area);
        // The plane's lowest point under the footprint is at a vertex.
        let base = f
            .polygons
            .iter()
            .flat_map(|p| &p.exterior)
            .map(|v| plane(v[0] - X0, v[1] - Y0))
            .fold(f64::INFINITY, f64::min);
        assert!((o.base_z.unwrap() - base).abs() < 1e-4, "{o:?} vs {base}");
        assert_eq!(o.top_z, Some(f.polygons[0].exterior[0][2]));
    }
    assert_eq!(
        objects.iter().map(|o| o.id).collect::<Vec<_>>(),
        (FIRST_OBJECT_ID..FIRST_OBJECT_ID + 4).collect::<Vec<_>>()
    );
    assert!(objects.iter().all(|o| o.source == "test.gpkg"));
    assert_solids(&mesh, &objects, 1e-6);

    // A rotated frame changes nothing but the axes.
    let rotated = LocalFrame::with_axes(
        Point3::new(X0, Y0, 100.0),
        nalgebra::Rotation3::from_euler_angles(0.02, -0.01, 0.7),
    );
    let (mesh, objects, _) = extrude(features, &rotated, &BuildingOptions::default());
    assert_solids(&mesh, &objects, 1e-6);
}

#[test]
fn heights_fall_back_through_the_sources_and_percentile_bases() {
    let square = rect(0.0, 0.0, 10.0, 10.0);
    let flat = |z| simple(ring(&square, z));
    let mut levels = feature("levels", flat(f64::NAN), None);
    levels
        .attributes
        .push(("NB_ETAGES".into(), AttrValue::Integer(4)));
    let features = vec![
        feature("vertex", flat(109.0), Some(3.0)),
        // Z below the ground: vertex Z is unusable, HAUTEUR is used.
        feature("sunk", flat(50.0), Some(3.0)),
        feature("2d", flat(f64::NAN), Some(4.5)),
        levels,
        feature("nothing", flat(f64::NAN), None),
    ];
    let frame = LocalFrame::at(Point3::new(X0, Y0, 100.0));
    let (mesh, objects, report) = extrude(features, &frame, &BuildingOptions::default());
    assert_eq!(report.built, 5);
    let counts: Vec<usize> = report.height_source_counts.iter().map(|c| c.1).collect();
    assert_eq!(counts, [1, 2, 1, 1], "{:?}", report.height_source_counts);
    let height = |i: usize| objects[i].top_z.unwrap() - objects[i].base_z.unwrap();
    assert!((objects[0].top_z.unwrap() - 109.0).abs() < 1e-12);
    assert!((height(1) - 3.0).abs() < 1e-12);
    assert!((height(2) - 4.5).abs() < 1e-12);
    assert!((height(3) - 12.0).abs() < 1e-12);
    assert!((height(4) - 6.0).abs() < 1e-12);
    assert!(
        report.repaired.iter().any(|(id, what)| id == "sunk"
            && what.contains("vertex Z")
            && what.contains("HAUTEUR")),
        "{:?}",
        report.repaired
    );
    assert_solids(&mesh, &objects, 1e-6);

    // The median base of a tilted 10 m square lies above its minimum, near its centre.
    let options = BuildingOptions {
        base: BaseHeight::Percentile(50.0),
        ..Default::default()
    };
    let (_, objects, _) = extrude(vec![feature("m", flat(120.0), None)], &frame, &options);
    let base = objects[0].base_z.unwrap();
    assert!((base - plane(5.0, 5.0)).abs() < 0.05, "median base {base}");

    // Bad options are an error, not a skip.
    for bad in [
        BuildingOptions {
            sources: vec![],
            ..Default::default()
        },
        BuildingOptions {
            base: BaseHeight::Percentile(120.0),
            ..Default::default()
        },
        BuildingOptions {
            sources: vec![HeightSource::Default(-1.0)],
            ..Default::default()
        },
        BuildingOptions {
            first_id: 1,
            ..Default::default()
        },
    ] {
        let err = extrude_buildings(&set(vec![]), "x.gpkg", &plane_dtm(), &frame, &bad)
            .unwrap_err()
            .to_string();
        assert!(err.contains("x.gpkg"), "{err}");
    }
}

#[test]
fn messy_footprints_are_repaired_or_skipped_with_reasons() {
    let good =
        |id: &str, dx: f64| feature(id, simple(ring(&rect(dx, 0.0, 10.0, 8.0), 110.0)), None);
    let bow_tie = [[0.0, 0.0], [10.0, 10.0], [10.0, 0.0], [0.0, 10.0]];
    let zero_area = [[0.0, 0.0], [5.0, 0.0], [10.0, 0.0]];
    let nan = [[f64::NAN, f64::NAN]; 4];
    let mut closed_cw = rect(30.0, 30.0, 10.0, 10.0);
    closed_cw.reverse();
    closed_cw.insert(2, closed_cw[1]);
    closed_cw.push(closed_cw[0]);
    let pinched = [
        [50.0, 0.0],
        [55.0, 5.0],
        [60.0, 0.0],
        [60.0, 10.0],
        [55.0, 5.0],
        [50.0, 10.0],
    ];
    let features = vec![
        good("good-1", -40.0),
        feature("bow-tie", simple(ring(&bow_tie, 110.0)), None),
        feature("zero-area", simple(ring(&zero_area, 110.0)), None),
        feature("nan", simple(ring(&nan, 110.0)), None),
        feature(
            "negative",
            simple(ring(&rect(0.0, 20.0, 5.0, 5.0), f64::NAN)),
            Some(-4.0),
        ),
        feature(
            "outside",
            simple(ring(&rect(5000.0, 0.0, 10.0, 10.0), 110.0)),
            None,
        ),
        feature("empty", vec![], None),
        feature("closed-cw", simple(ring(&closed_cw, 110.0)), None),
        feature("pinched", simple(ring(&pinched, 110.0)), None),
        good("good-2", -80.0),
    ];
    let frame = LocalFrame::at(Point3::new(X0, Y0, 100.0));
    let options = BuildingOptions {
        sources: vec![
            HeightSource::VertexZ,
            HeightSource::Attribute("HAUTEUR".into()),
        ],
        ..Default::default()
    };
    let (mesh, objects, report) = extrude(features, &frame, &options);
    let reason = |id: &str| {
        report
            .skipped
            .iter()
            .find(|s| s.0 == id)
            .map(|s| s.1.clone())
            .unwrap_or_else(|| panic!("{id} not skipped: {report:?}"))
    };
    assert_eq!(reason("bow-tie"), "self-intersecting ring");
    assert_eq!(reason("zero-area"), "zero-area or sliver footprint");
    assert_eq!(reason("nan"), "non-finite coordinate");
    assert!(reason("negative").contains("HAUTEUR gives a height of -4.000 m"));
    assert_eq!(reason("outside"), "no DTM under footprint");
    assert_eq!(reason("empty"), "empty geometry");
    assert_eq!(report.skipped.len(), 6);
    assert_eq!((report.read, report.built), (10, 4));
    assert_eq!(report.repaired_features, 2, "{report:?}");
    let built: Vec<_> = objects
        .iter()
        .map(|o| o.feature_id.clone().unwrap())
        .collect();
    assert_eq!(built, ["good-1", "closed-cw", "pinched", "good-2"]);
    let repairs = |id: &str| -> Vec<&str> {
        report
            .repaired
            .iter()
            .filter(|r| r.0 == id)
            .map(|r| r.1.as_str())
            .collect()
    };
    let cw = repairs("closed-cw");
    for what in ["closing vertex", "repeated vertices: 1", "clockwise"] {
        assert!(cw.iter().any(|r| r.contains(what)), "{what}: {cw:?}");
    }
    assert!(repairs("pinched")
        .iter()
        .any(|r| r.contains("touches itself")));
    assert!((objects[2].footprint_area_m2.unwrap() - 50.0).abs() < 1e-9);
    assert_solids(&mesh, &objects, 1e-6);
}

/// Issue 15, point 12: the features skipped and repaired while reading are counted with those
/// of the extrusion, once each: read = built + skipped, the repaired among the built.
#[test]
fn issue15_reading_repairs_and_skips_are_counted_once() {
    let square = |dx: f64| simple(ring(&rect(dx, 0.0, 10.0, 8.0), 110.0));
    let mut reopened = feature("reopened", square(0.0), None);
    reopened.repairs = vec!["closed 1 open ring(s) (first vertex ≠ last)".into()];
    let mut footprints = set(vec![
        reopened,
        feature("plain", square(20.0), None),
        feature(
            "flat",
            simple(ring(&[[0.0, 0.0], [5.0, 0.0], [9.0, 0.0]], 110.0)),
            None,
        ),
    ]);
    footprints.skipped = vec![SkippedFeature {
        fid: Some(7),
        name: "ID null-one (fid 7)".into(),
        reason: "no geometry".into(),
    }];
    let (_, _, report) = extrude_buildings(
        &footprints,
        "test.gpkg",
        &plane_dtm(),
        &LocalFrame::at(Point3::new(X0, Y0, 100.0)),
        &BuildingOptions::default(),
    )
    .unwrap();
    assert_eq!((report.read, report.built), (4, 2));
    assert_eq!(
        report.skipped,
        [
            ("ID null-one (fid 7)".into(), "no geometry".into()),
            ("flat".into(), "zero-area or sliver footprint".into())
        ]
    );
    assert_eq!(report.repaired_features, 1);
    assert_eq!(
        report.repaired,
        [(
            "reopened".into(),
            "closed 1 open ring(s) (first vertex ≠ last)".into()
        )]
    );
}

#[test]
fn lambert93_vertices_come_back_within_a_millimetre() {
    // 1.5 km from the frame origin, as far buildings of a camera's view are.
    let origin = Point3::new(X0 - 900.0, Y0 - 1200.0, 95.0);
    let frame = LocalFrame::at(origin);
    let offsets = [[0.123, 0.456], [12.789, 0.011], [12.5, 9.87], [0.3, 10.1]];
    let f = feature("far", simple(ring(&offsets, 117.25)), None);
    let input: Vec<[f64; 3]> = f.polygons[0].exterior.clone();
    let (mesh, objects, _) = extrude(vec![f], &frame, &BuildingOptions::default());
    let base = objects[0].base_z.unwrap();
    for p in &mesh.positions {
        let w = frame.to_world_f32(*p);
        let nearest = input
            .iter()
            .map(|v| (w.x - v[0]).hypot(w.y - v[1]))
            .fold(f64::INFINITY, f64::min);
        assert!(
            nearest < 1e-3,
            "{w:?} is {nearest} m from every input vertex"
        );
        let dz = (w.z - 117.25).abs().min((w.z - base).abs());
        assert!(dz < 1e-3, "{w:?}");
    }
    // Without the frame, f32 would have rounded the northing by up to 0.25 m.
    let naive = Vector3::new(input[0][0] as f32 as f64, input[0][1] as f32 as f64, 0.0);
    assert!((naive.y - input[0][1]).abs() > 1e-3);
}

#[test]
fn fixture_site_is_fully_built() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/site-small");
    let site: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("site.json")).unwrap()).unwrap();
    let crs = Crs::from_user_input(site["crs"].as_str().unwrap()).unwrap();
    let footprints = read_footprints(&dir.join("buildings.gpkg"), None, None, &crs).unwrap();
    let dtm = Dtm::read_all(&dir.join("dtm.tif"), &DtmReadOptions::default()).unwrap();
    let c = site["centre"].as_array().unwrap();
    let centre = Point3::new(
        c[0].as_f64().unwrap(),
        c[1].as_f64().unwrap(),
        c[2].as_f64().unwrap(),
    );
    let frame = LocalFrame::at(centre);
    let truths = site["buildings"].as_array().unwrap();

    let (mesh, objects, report) = extrude_buildings(
        &footprints,
        "buildings.gpkg",
        &dtm,
        &frame,
        &BuildingOptions::default(),
    )
    .unwrap();
    mesh.sanity_check().unwrap();
    assert_eq!(report.built, 52, "{:?}", report.skipped);
    assert_eq!(objects.len(), truths.len());
    assert_eq!(report.height_source_counts[0], ("vertex Z".into(), 52));
    let repaired = |id: &str, what: &str| {
        report
            .repaired
            .iter()
            .any(|(i, w)| i.starts_with(&format!("ID {id} (fid ")) && w.contains(what))
    };
    let mut excess_sum = 0.0;
    for (o, t) in objects.iter().zip(truths) {
        let id = t["id"].as_str().unwrap();
        assert_eq!(o.feature_id.as_deref(), Some(id));
        let ground = t["ground_min_z"].as_f64().unwrap();
        let gutter = t["gutter_z"].as_f64().unwrap();
        // site.json's ground is the analytic minimum over the footprint's bounding box (1 m
        // grid), never above the minimum under the footprint: the base may be a little lower
        // (bilinear error of the 5 m DTM) or higher (a rotated 60 m warehouse's bounding box
        // reaches ~0.7 m further down the slope).
        let excess = o.base_z.unwrap() - ground;
        assert!(
            (-0.1..0.75).contains(&excess),
            "{id}: base {o:?} vs {ground}"
        );
        excess_sum += excess.abs();
        assert!(
            (o.top_z.unwrap() - gutter).abs() < 1e-6,
            "{id}: top {o:?} vs {gutter}"
        );
        let area = t["footprint_area_m2"].as_f64().unwrap();
        assert!(
            relative_error(o.footprint_area_m2.unwrap(), area) < 1e-9,
            "{id}"
        );
        for quirk in t["quirks"].as_array().unwrap() {
            match quirk.as_str().unwrap() {
                "clockwise_ring" => assert!(repaired(id, "clockwise"), "{id}"),
                "repeated_vertex" => assert!(repaired(id, "repeated vertices"), "{id}"),
                _ => {}
            }
        }
    }
    assert!(
        excess_sum / 52.0 < 0.1,
        "mean base error {} m",
        excess_sum / 52.0
    );
    // f32 positions up to ~1.8 km from the origin carry ~1e-4 m of rounding: exact volumes are
    // checked on the shapes above, here only to 1e-4.
    assert_solids(&mesh, &objects, 1e-4);
    assert_eq!(report.repaired.len(), 2, "{:?}", report.repaired);

    // HAUTEUR first: the feature without it falls back to its vertex Z.
    let options = BuildingOptions {
        sources: vec![
            HeightSource::Attribute("HAUTEUR".into()),
            HeightSource::VertexZ,
        ],
        ..Default::default()
    };
    let (_, objects, report) =
        extrude_buildings(&footprints, "buildings.gpkg", &dtm, &frame, &options).unwrap();
    assert_eq!(
        report.height_source_counts,
        [("HAUTEUR".to_string(), 51), ("vertex Z".to_string(), 1)]
    );
    let missing = truths
        .iter()
        .position(|t| t["quirks"].to_string().contains("missing_height_attribute"))
        .unwrap();
    let gutter = truths[missing]["gutter_z"].as_f64().unwrap();
    assert!((objects[missing].top_z.unwrap() - gutter).abs() < 1e-6);
}

/// A small xorshift generator: the fuzz cases are the same on every run.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() * n as f64) as usize % n.max(1)
    }
}

#[test]
fn random_rings_never_panic_and_whatever_is_built_is_closed() {
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let mut features = Vec::new();
    for i in 0..600 {
        let n = rng.below(9);
        let mut pts: Vec<[f64; 2]> = Vec::with_capacity(n);
        for _ in 0..n {
            let p = match rng.below(10) {
                // Repeats, NaNs and snapping to a coarse grid (collinear and touching
                // vertices) are the defects real layers have.
                0 if !pts.is_empty() => pts[rng.below(pts.len())],
                1 if i % 7 == 0 => [f64::NAN, 1.0],
                2 => [
                    (rng.next() * 4.0).round() * 5.0,
                    (rng.next() * 4.0).round() * 5.0,
                ],
                _ => [rng.next() * 20.0, rng.next() * 20.0],
            };
            pts.push(p);
        }
        let hole = (rng.below(3) == 0).then(|| {
            (0..rng.below(6))
                .map(|_| [rng.next() * 20.0, rng.next() * 20.0])
                .collect::<Vec<_>>()
        });
        // All near the frame origin (features may overlap): f32 rounding then stays at the
        // µm level even for needle triangles.
        features.push(feature(
            &format!("f{i}"),
            vec![Polygon {
                exterior: ring(&pts, 120.0 + rng.next() * 10.0),
                holes: hole.iter().map(|h| ring(h, 125.0)).collect(),
            }],
            Some(rng.next() * 10.0 - 2.0),
        ));
    }
    // Star-shaped rings are simple by construction: every one of them must be built.
    for i in 0..200 {
        let n = 3 + rng.below(20);
        let pts: Vec<[f64; 2]> = (0..n)
            .map(|k| {
                let a = std::f64::consts::TAU * (k as f64 + 0.8 * rng.next()) / n as f64;
                let r = 3.0 + 12.0 * rng.next();
                [r * a.cos(), r * a.sin()]
            })
            .collect();
        features.push(feature(
            &format!("star{i}"),
            simple(ring(&pts, 130.0)),
            None,
        ));
    }
    let frame = LocalFrame::at(Point3::new(X0, Y0, 100.0));
    let (mesh, objects, report) = extrude(features, &frame, &BuildingOptions::default());
    assert_eq!(report.built + report.skipped.len(), 800);
    let stars = objects
        .iter()
        .filter(|o| o.feature_id.as_deref().unwrap().starts_with("star"))
        .count();
    assert_eq!(stars, 200, "{:?}", report.skipped);
    assert!(report.built > 250, "only {} built", report.built);
    // Random rings make needle triangles and small areas, where µm rounding weighs more.
    assert_solids(&mesh, &objects, 1e-5);
}
