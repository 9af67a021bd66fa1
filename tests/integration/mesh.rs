use std::ffi::{OsStr, OsString};
use std::path::Path;

use sitecast_scene::io::load_scene;
use sitecast_scene::mesh::ObjectKind;

use crate::util::*;

#[test]
fn issue4_mesh_fixture_site() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("scene");
    let out = sitecast!(
        "mesh",
        "--dtm",
        site("dtm.tif"),
        "--buildings",
        site("buildings.gpkg"),
        "--camera",
        site("camera.json"),
        "--radius",
        "1900",
        "--max-error",
        "0.5",
        "--out",
        &out_dir
    );
    assert_success(&out);
    assert_eq!(
        listing(&out_dir),
        ["objects.csv", "scene.glb", "scene.json", "scene.obj"]
    );
    let text = stdout(&out);
    assert!(text.contains("52 buildings"), "{text}");
    assert!(text.contains("measured max error"), "{text}");

    let summary = json(&out_dir.join("scene.json"));
    assert_eq!(summary["crs"], "EPSG:2154");
    // The origin is the camera centre.
    assert_eq!(
        summary["origin"],
        serde_json::json!([628000.0, 6848000.0, 172.0])
    );
    assert_eq!(summary["objects"]["terrain"], 1);
    assert_eq!(summary["objects"]["buildings"], 52);
    assert_eq!(summary["objects"]["total"], 53);
    assert_eq!(summary["simplification"]["max_error_m"], 0.5);
    assert_eq!(summary["simplification"]["max_pixel_error"], 0.5);
    assert!(
        summary["simplification"]["measured_max_error_m"]
            .as_f64()
            .unwrap()
            > 0.0
    );
    // The fixture's deliberate quirks are repaired and reported with their feature ids.
    assert!(summary["repaired"]
        .as_array()
        .unwrap()
        .iter()
        .all(|r| r["feature_id"].as_str().unwrap().starts_with("ID BATIMENT")));
    assert!(summary["command"].as_str().unwrap().contains("mesh"));
    assert_eq!(summary["inputs"].as_array().unwrap().len(), 3);
    assert_eq!(summary["files"].as_array().unwrap().len(), 4);
    assert_eq!(summary["terrain"]["holes"], 2);

    let csv = std::fs::read_to_string(out_dir.join("objects.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(rows.iter().filter(|r| r.contains(",terrain,")).count(), 1);
    assert_eq!(rows.iter().filter(|r| r.contains(",building,")).count(), 52);

    let scene = load_scene(&out_dir).unwrap();
    assert_eq!(scene.origin, [628000.0, 6848000.0, 172.0]);
    assert_eq!(scene.objects.len(), 53);
    assert_eq!(scene.objects[0].kind, ObjectKind::Terrain);
    let mut ids = scene.mesh.triangle_ids.clone();
    ids.sort_unstable();
    ids.dedup();
    assert_eq!(ids, (1..=53).collect::<Vec<u32>>());
    assert_eq!(
        scene.mesh.triangle_count(),
        summary["triangles"].as_u64().unwrap() as usize
    );
    // The OBJ copy holds the same triangles.
    let obj = load_scene(&out_dir.join("scene.obj")).unwrap();
    assert_eq!(obj.mesh.triangle_count(), scene.mesh.triangle_count());
    assert_eq!(obj.objects, scene.objects);
}

#[test]
fn issue4_mesh_with_centre_and_an_added_mesh() {
    let dir = tempfile::tempdir().unwrap();
    let mast = dir.path().join("mast.obj");
    std::fs::write(&mast, "v 0 0 0\nv 2 0 0\nv 0 0 40\nf 1 2 3\n").unwrap();
    let out_dir = dir.path().join("scene");
    let out = sitecast!(
        "mesh",
        "--dtm",
        site("dtm.tif"),
        "--buildings",
        site("buildings.gpkg"),
        "--crs",
        "EPSG:2154",
        "--center",
        "628000,6848000",
        "--radius",
        "400",
        "--max-error",
        "1",
        "--height-source",
        "attribute,default",
        "--base",
        "p50",
        "--add-mesh",
        &mast,
        "--at",
        "628010,6848010,170",
        "--out",
        &out_dir
    );
    assert_success(&out);
    let scene = load_scene(&out_dir).unwrap();
    let last = scene.objects.last().unwrap();
    assert_eq!(last.kind, ObjectKind::Added);
    assert_eq!(last.id as usize, scene.objects.len());
    assert_eq!(last.top_z, Some(210.0));
    // Without a camera the origin is the centre at the DTM's height there.
    assert_eq!(scene.origin[..2], [628000.0, 6848000.0]);
    let summary = json(&out_dir.join("scene.json"));
    assert!(summary["simplification"]["max_pixel_error"].is_null());
    assert_eq!(summary["objects"]["added"], 1);
}

/// `--dtm DTM --radius 300` then `more`, as arguments.
fn args_with(dtm: &Path, more: &[&OsStr]) -> Vec<OsString> {
    let mut args: Vec<OsString> = vec!["--dtm".into(), dtm.into(), "--radius".into(), "300".into()];
    args.extend(more.iter().map(|a| a.to_os_string()));
    args
}

/// Runs `sitecast mesh ARGS --out DIR/scene` and checks it exits 2 naming `named`, writing
/// nothing.
fn assert_refused(args: &[OsString], named: &str) {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("scene");
    let mut all: Vec<&OsStr> = vec!["mesh".as_ref()];
    all.extend(args.iter().map(OsString::as_os_str));
    all.extend(["--out".as_ref(), out_dir.as_os_str()]);
    let out = run(&all);
    assert_bad_input(&out);
    let message = stderr(&out);
    assert!(message.contains(named), "{named} not in: {message}");
    assert!(!out_dir.exists(), "nothing is written on bad input");
}

#[test]
fn issue4_mesh_bad_inputs_exit_2_and_write_nothing() {
    let dtm = site("dtm.tif");
    let dir = tempfile::tempdir().unwrap();
    let at_centre: [&OsStr; 4] =
        ["--crs", "EPSG:2154", "--center", "628000,6848000"].map(OsStr::new);

    let missing = dir.path().join("missing.tif");
    assert_refused(&args_with(&missing, &at_centre), "missing.tif");

    let far = ["--crs", "EPSG:2154", "--center", "700000,6900000"].map(OsStr::new);
    assert_refused(&args_with(&dtm, &far), "dtm.tif");

    let unknown = ["--crs", "EPSG:999999", "--center", "628000,6848000"].map(OsStr::new);
    assert_refused(&args_with(&dtm, &unknown), "EPSG:999999");

    // An ASCII grid without a .prj has no CRS.
    let asc = dir.path().join("nocrs.asc");
    std::fs::write(
        &asc,
        "ncols 2\nnrows 2\nxllcorner 627990\nyllcorner 6847990\ncellsize 10\n1 2\n3 4\n",
    )
    .unwrap();
    assert_refused(&args_with(&asc, &at_centre), "nocrs.asc");

    let junk = dir.path().join("junk.gpkg");
    std::fs::write(&junk, "not a geopackage").unwrap();
    let mut more = at_centre.to_vec();
    more.extend([OsStr::new("--buildings"), junk.as_os_str()]);
    assert_refused(&args_with(&dtm, &more), "junk.gpkg");

    let unposed = dir.path().join("unposed.json");
    std::fs::write(
        &unposed,
        r#"{"image_size": [640, 480], "camera_matrix": [[500, 0, 320], [0, 500, 240], [0, 0, 1]],
            "dist_coeffs": [0, 0, 0, 0, 0]}"#,
    )
    .unwrap();
    let camera = [OsStr::new("--camera"), unposed.as_os_str()];
    assert_refused(&args_with(&dtm, &camera), "unposed.json");

    let mut more = at_centre.to_vec();
    more.extend(["--add-mesh", "mast.obj"].map(OsStr::new));
    assert_refused(&args_with(&dtm, &more), "--at");
}

/// Heights of the analytic test terrain at Lambert-93 `(x, y)`: a tilted plane and a smooth
/// bump pattern (amplitude `BUMP_M`, wavelength 500 m) around `SITE`.
const SITE: [f64; 2] = [628_000.0, 6_848_000.0];
const BUMP_M: f64 = 5.0;
const BUMP_K: f64 = std::f64::consts::TAU / 500.0;

fn analytic_height(x: f64, y: f64) -> f64 {
    let (dx, dy) = (x - SITE[0], y - SITE[1]);
    100.0 + 0.02 * dx + 0.01 * dy + BUMP_M * (BUMP_K * dx).sin() * (BUMP_K * dy).cos()
}

/// A DTM in UTM 31N (EPSG:32631) with 5 m cells around `SITE`, holding the analytic height
/// at each cell centre's Lambert-93 position.
fn write_utm_dtm(path: &Path) {
    use sitecast_geo::{write_geotiff_f32, Bounds2, Crs, Transformer};
    let (l93, utm) = (
        Crs::from_epsg(2154).unwrap(),
        Crs::from_epsg(32631).unwrap(),
    );
    let cell = 5.0;
    let b = Transformer::new(&l93, &utm)
        .unwrap()
        .transform_bounds(&Bounds2::around(SITE[0], SITE[1], 450.0).unwrap())
        .unwrap();
    let (w, h) = (
        (b.width() / cell).ceil() as usize,
        (b.height() / cell).ceil() as usize,
    );
    let gt = [b.min_x, cell, 0.0, b.max_y, 0.0, -cell];
    let mut centres: Vec<[f64; 3]> = (0..h)
        .flat_map(|r| {
            (0..w).map(move |c| {
                [
                    gt[0] + (c as f64 + 0.5) * cell,
                    gt[3] - (r as f64 + 0.5) * cell,
                    0.0,
                ]
            })
        })
        .collect();
    Transformer::new(&utm, &l93)
        .unwrap()
        .transform_points(&mut centres)
        .unwrap();
    let heights: Vec<f32> = centres
        .iter()
        .map(|p| analytic_height(p[0], p[1]) as f32)
        .collect();
    write_geotiff_f32(path, w, h, gt, &utm, &heights, Some(-9999.0)).unwrap();
}

#[test]
fn issue4_mesh_reprojects_a_dtm_in_another_crs() {
    let dir = tempfile::tempdir().unwrap();
    let dtm = dir.path().join("dtm_utm31n.tif");
    write_utm_dtm(&dtm);
    let out_dir = dir.path().join("scene");
    let out = sitecast!(
        "mesh",
        "--dtm",
        &dtm,
        "--crs",
        "EPSG:2154",
        "--center",
        "628000,6848000",
        "--radius",
        "300",
        "--max-error",
        "0.05",
        "--out",
        &out_dir
    );
    assert_success(&out);
    let log = stderr(&out);
    assert!(
        log.contains("reprojected") && log.contains("EPSG:32631"),
        "{log}"
    );

    let summary = json(&out_dir.join("scene.json"));
    assert_eq!(summary["crs"], "EPSG:2154");
    let d = &summary["dtm"];
    assert_eq!(d["reprojected"], true, "{d}");
    assert_eq!(d["crs"], "EPSG:32631");
    assert_eq!(d["resampling"], "bilinear");
    assert!(d["vertical_warning"].is_null());
    // Issue 15, point 14: the terrain error is said to hold against the warped grid, not the
    // source samples, in scene.json and on the console.
    let against = "the DTM warped from EPSG:32631 to EPSG:2154 (bilinear), not its source samples";
    assert_eq!(summary["terrain"]["max_error_against"], against);
    assert!(
        stdout(&out).contains(&format!("m against {against} (bound")),
        "{}",
        stdout(&out)
    );
    // The DTM's native 5 m, in Lambert-93 metres.
    for s in d["cell_size"].as_array().unwrap() {
        assert!((s.as_f64().unwrap() - 5.0).abs() < 0.01, "{d}");
    }

    // Every terrain vertex is a cell centre of the warped grid: its height is the analytic
    // height at its Lambert-93 position, within the resampling bound (as in sitecast-geo's
    // tests): bilinear error (h²+h²)/8 · 2·A·k² ≈ 9.9 mm for h = 5 m, plus GDAL's transform
    // approximation 0.01 px · 5 m · max slope 0.111 ≈ 5.6 mm, plus f32 positions (< 0.1 mm).
    let tol = 0.016;
    let scene = load_scene(&out_dir).unwrap();
    let [ox, oy, oz] = scene.origin;
    assert!((oz - analytic_height(SITE[0], SITE[1])).abs() < tol);
    let mut worst: f64 = 0.0;
    for p in &scene.mesh.positions {
        let (x, y, z) = (
            ox + f64::from(p[0]),
            oy + f64::from(p[1]),
            oz + f64::from(p[2]),
        );
        assert!((x - SITE[0]).hypot(y - SITE[1]) <= 300.0 + 5.0);
        let e = (z - analytic_height(x, y)).abs();
        assert!(
            e < tol,
            "({x:.2}, {y:.2}): {z:.4} vs {:.4}",
            analytic_height(x, y)
        );
        worst = worst.max(e);
    }
    assert!(scene.mesh.positions.len() > 1000);
    assert!(worst > 0.0);
}

/// The contents of the files in a folder, by name.
fn contents(dir: &Path) -> Vec<(String, Vec<u8>)> {
    listing(dir)
        .into_iter()
        .filter(|n| dir.join(n).is_file())
        .map(|n| {
            let bytes = std::fs::read(dir.join(&n)).unwrap();
            (n, bytes)
        })
        .collect()
}

#[test]
fn issue4_mesh_writes_its_files_together_or_not_at_all() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("scene");
    let mesh = |radius: &str, out: &Path| {
        sitecast!(
            "mesh",
            "--dtm",
            site("dtm.tif"),
            "--buildings",
            site("buildings.gpkg"),
            "--crs",
            "EPSG:2154",
            "--center",
            "628000,6848000",
            "--radius",
            radius,
            "--out",
            out
        )
    };
    assert_success(&mesh("300", &out_dir));
    let before = contents(&out_dir);
    assert_eq!(before.len(), 4);

    // A folder where scene.obj goes: the new scene (a smaller one) is refused before anything is
    // built (issue 15, point 13: it was exit 1 once built), and the previous scene stays whole,
    // scene.glb included (it used to be replaced alone).
    std::fs::remove_file(out_dir.join("scene.obj")).unwrap();
    std::fs::create_dir(out_dir.join("scene.obj")).unwrap();
    std::fs::write(out_dir.join("scene.obj").join("keep.txt"), "x").unwrap();
    let old = before
        .iter()
        .filter(|(n, _)| n != "scene.obj")
        .cloned()
        .collect::<Vec<_>>();
    let out = mesh("250", &out_dir);
    assert_bad_input(&out);
    let message = stderr(&out);
    assert!(
        message.contains("scene.obj") && message.contains("is a folder where"),
        "{message}"
    );
    assert_eq!(contents(&out_dir), old);
    assert_eq!(
        listing(&out_dir),
        ["objects.csv", "scene.glb", "scene.json", "scene.obj"],
        "no staging folder is left"
    );
    // The scene refused really differs from the one kept.
    let other = dir.path().join("other");
    assert_success(&mesh("250", &other));
    assert!(
        std::fs::read(other.join("scene.glb")).unwrap()
            != std::fs::read(out_dir.join("scene.glb")).unwrap()
    );
}

/// Issue 15, point 13: an --out that is a file (or a path through one) gave "File exists" (or
/// "Not a directory") with exit 1, after the whole scene was built; it is bad input, exit 2,
/// naming the path, with nothing written and the file untouched.
#[test]
fn issue15_an_output_path_through_a_file_is_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("file");
    std::fs::write(&file, "mine").unwrap();
    for (out_dir, named) in [
        (file.clone(), "file' is a file, not a folder"),
        (file.join("scene"), "scene': 'FILE' in its path is a file"),
    ] {
        let out = sitecast!(
            "mesh",
            "--dtm",
            site("dtm.tif"),
            "--crs",
            "EPSG:2154",
            "--center",
            "628000,6848000",
            "--radius",
            "300",
            "--out",
            &out_dir
        );
        assert_bad_input(&out);
        let message = stderr(&out);
        let named = named.replace("FILE", &file.display().to_string());
        assert!(
            message.contains(&named) && !message.contains("os error"),
            "{named} not in: {message}"
        );
        assert_eq!(std::fs::read(&file).unwrap(), b"mine");
        assert_eq!(listing(dir.path()), ["file"]);
    }
}

/// Issue 15, points 11–13: a footprints layer (a GeoPackage written by ogr2ogr from GeoJSON)
/// holding a valid square, a bow-tie, an open clockwise ring, a hole outside its shell, a null
/// geometry and a building outside the window, with an `ID` attribute. The three invalid ones
/// are repaired and built, each named `ID n (fid n)` with one note (the open ring's two
/// repairs joined in it); the null geometry, which the
/// GeoPackage's spatial index never returns, is skipped; read = built + skipped, the same in
/// the log, on the console and in scene.json; `-q` prints no summary.
#[test]
fn issue15_footprints_are_repaired_skipped_and_counted_once() {
    let dir = tempfile::tempdir().unwrap();
    let (x, y) = (628_000.0, 6_848_000.0);
    let ring = |pts: &[[f64; 2]]| {
        let pts: Vec<String> = pts
            .iter()
            .map(|p| format!("[{},{}]", x + p[0], y + p[1]))
            .collect();
        format!("[{}]", pts.join(","))
    };
    let square = |x0: f64, y0: f64, w: f64| {
        ring(&[
            [x0, y0],
            [x0 + w, y0],
            [x0 + w, y0 + w],
            [x0, y0 + w],
            [x0, y0],
        ])
    };
    let polygon = |rings: &[String]| {
        format!(
            r#"{{"type":"Polygon","coordinates":[{}]}}"#,
            rings.join(",")
        )
    };
    // Areas: 100 m²; two lobes of 25 m²; 100 m²; a 100 m² shell and its 4 m² "hole" outside.
    let geometries = [
        polygon(&[square(0.0, 0.0, 10.0)]),
        polygon(&[ring(&[
            [20.0, 0.0],
            [30.0, 10.0],
            [30.0, 0.0],
            [20.0, 10.0],
            [20.0, 0.0],
        ])]),
        polygon(&[ring(&[
            [40.0, 0.0],
            [40.0, 10.0],
            [50.0, 10.0],
            [50.0, 0.0],
        ])]),
        polygon(&[square(60.0, 0.0, 10.0), square(80.0, 0.0, 2.0)]),
        "null".to_string(),
        polygon(&[square(1000.0, 0.0, 10.0)]),
    ];
    let features: Vec<String> = geometries
        .iter()
        .zip(101..)
        .map(|(g, id)| format!(r#"{{"type":"Feature","properties":{{"ID":{id}}},"geometry":{g}}}"#))
        .collect();
    let geojson = dir.path().join("buildings.geojson");
    std::fs::write(
        &geojson,
        format!(
            r#"{{"type":"FeatureCollection","crs":{{"type":"name","properties":{{"name":"urn:ogc:def:crs:EPSG::2154"}}}},"features":[{}]}}"#,
            features.join(",")
        ),
    )
    .unwrap();
    let gpkg = dir.path().join("buildings.gpkg");
    tool(
        "ogr2ogr",
        &[
            "-f",
            "GPKG",
            gpkg.to_str().unwrap(),
            geojson.to_str().unwrap(),
        ],
    );
    let mesh = |out_dir: &Path, quiet: bool| {
        let mut args: Vec<OsString> = [
            "mesh",
            "--dtm",
            site("dtm.tif").to_str().unwrap(),
            "--buildings",
            gpkg.to_str().unwrap(),
            "--crs",
            "EPSG:2154",
            "--center",
            "628000,6848000",
            "--radius",
            "300",
            "--out",
            out_dir.to_str().unwrap(),
        ]
        .map(OsString::from)
        .to_vec();
        if quiet {
            args.push("-q".into());
        }
        run(&args.iter().map(OsString::as_os_str).collect::<Vec<_>>())
    };
    let scene = dir.path().join("scene");
    let out = mesh(&scene, false);
    assert_success(&out);
    let counts = "5 footprints read: 4 built (3 after a repair), 1 skipped";
    let (printed, log) = (stdout(&out), stderr(&out));
    assert!(printed.contains(counts), "{printed}");
    assert!(log.contains(counts), "{log}");
    assert!(
        printed.contains("skipped ID 105 (fid 5): no geometry"),
        "{printed}"
    );
    for (name, what) in [
        (
            "ID 102 (fid 2)",
            "Self-intersection at or near point 628025 6848005): area 0.00 m² as stored → 50.00 m² in 2 part(s)",
        ),
        (
            "ID 103 (fid 3)",
            "closed 1 open ring(s) (first vertex ≠ last); clockwise exterior rings reversed: 1",
        ),
        (
            "ID 104 (fid 4)",
            "Hole lies outside shell at or near point 628080 6848000): area 96.00 m² as stored → 104.00 m² in 2 part(s)",
        ),
    ] {
        assert!(
            printed.contains(&format!("repaired {name}: ")) && printed.contains(what),
            "{name}: {what} not in {printed}"
        );
    }

    let summary = json(&scene.join("scene.json"));
    let b = &summary["buildings"];
    assert_eq!(
        serde_json::json!([b["read"], b["built"], b["repaired"], b["skipped"]]),
        serde_json::json!([5, 4, 3, 1]),
        "{b}"
    );
    assert_eq!(summary["objects"]["buildings"], 4);
    // One entry per repaired feature, not per repair.
    assert_eq!(summary["repaired"].as_array().unwrap().len(), 3);
    assert_eq!(
        summary["skipped"],
        serde_json::json!([{"feature_id": "ID 105 (fid 5)", "reason": "no geometry"}])
    );
    // Footprint areas as built: the analytic ones, to f64 rounding of offsets of tens of metres
    // (spade's triangles summed in footprint-relative f64: ~1e-12 m²).
    let csv = std::fs::read_to_string(scene.join("objects.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let column = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (id, area) = (column("feature_id"), column("footprint_area_m2"));
    let built: Vec<(String, f64)> = csv
        .lines()
        .skip(1)
        .map(|row| row.split(',').collect::<Vec<_>>())
        .filter(|row| row[id].starts_with("10"))
        .map(|row| (row[id].to_string(), row[area].parse().unwrap()))
        .collect();
    let expected = [
        ("101", 100.0),
        ("102", 50.0),
        ("103", 100.0),
        ("104", 104.0),
    ];
    assert_eq!(built.len(), expected.len(), "{built:?}");
    for ((got_id, got), (want_id, want)) in built.iter().zip(expected) {
        assert_eq!(got_id, want_id);
        assert!((got - want).abs() < 1e-9, "{got_id}: {got} m² vs {want} m²");
    }

    let quiet = mesh(&dir.path().join("quiet"), true);
    assert_success(&quiet);
    assert_eq!(stdout(&quiet), "", "-q prints no summary");
}

/// Issue 15, point 3: a centre outside the DTM (here 1.5 km east of its edge, the model's
/// radius still reaching it) was meshed with an invented origin height; it is an error naming
/// the DTM's extent, with nothing written.
#[test]
fn issue15_a_centre_outside_the_dtm_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("scene");
    let out = sitecast!(
        "mesh",
        "--dtm",
        site("dtm.tif"),
        "--center",
        "631500,6848000",
        "--crs",
        "EPSG:2154",
        "--radius",
        "1900",
        "--out",
        &out_dir
    );
    assert_bad_input(&out);
    let err = stderr(&out);
    assert!(
        err.contains("lies outside the DTM") && err.contains("x [626000.000, 630000.000]"),
        "{err}"
    );
    assert!(!out_dir.exists());
}

/// Issue 15, point 5: `mesh` on an 80000² VRT with `--radius 1900` went past 4 GB with no
/// check. The window's cells are counted before they are read and refused beyond the memory
/// budget, with the estimate.
#[test]
fn issue15_a_dtm_window_beyond_the_memory_budget_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    // The fixture's 4 km square at 0.05 m cells: 80000 × 80000, a VRT of a few hundred bytes.
    let vrt = dir.path().join("fine.vrt");
    tool(
        "gdal_translate",
        &[
            "-q",
            "-of",
            "VRT",
            "-outsize",
            "80000",
            "80000",
            site("dtm.tif").to_str().unwrap(),
            vrt.to_str().unwrap(),
        ],
    );
    let out_dir = dir.path().join("scene");
    let mesh = |budget: &str| {
        sitecast!(
            "mesh",
            "--dtm",
            &vrt,
            "--center",
            "628000,6848000",
            "--crs",
            "EPSG:2154",
            "--radius",
            "1900",
            "--max-memory",
            budget,
            "--out",
            &out_dir
        )
    };
    let out = mesh("8G");
    assert_bad_input(&out);
    // 1900 m each way at 0.05 m, plus the half-cell margin: 76002 × 76002 cells × 256 bytes.
    let err = stderr(&out);
    assert!(
        err.contains("(the window read: 76002 × 76002 cells) would need about 1.345 TiB")
            && err.contains("over the budget of 8.000 GiB"),
        "{err}"
    );
    assert!(!out_dir.exists());
}

/// Issue 15, point 4: absurd heights reached the scene — DTM cells of 1e30 and −1e6,
/// `HAUTEUR` = 1e9, an added mesh's vertex at z = 1e12. The cells are nodata and counted (in
/// the console and scene.json), the building height falls to the next source with a repair
/// note, and the mesh is refused naming the vertex.
#[test]
fn issue15_absurd_heights_do_not_reach_the_scene() {
    use sitecast_geo::{write_geotiff_f32, Crs};
    let dir = tempfile::tempdir().unwrap();
    // The bundled DTM with two fill values near the camera.
    let dtm = dir.path().join("dtm.tif");
    let (w, h, cell) = (400usize, 400usize, 10.0);
    let gt = [626_000.0, cell, 0.0, 6_850_000.0, 0.0, -cell];
    let mut heights = vec![150.0f32; w * h];
    let cell_at = |x: f64, y: f64| {
        ((6_850_000.0 - y) / cell) as usize * w + ((x - 626_000.0) / cell) as usize
    };
    heights[cell_at(628_100.0, 6_848_100.0)] = 1e30;
    heights[cell_at(628_150.0, 6_848_100.0)] = -1e6;
    write_geotiff_f32(
        &dtm,
        w,
        h,
        gt,
        &Crs::from_epsg(2154).unwrap(),
        &heights,
        None,
    )
    .unwrap();
    // The bundled footprints, one of them 1e9 m tall.
    let gpkg = dir.path().join("buildings.gpkg");
    std::fs::copy(site("buildings.gpkg"), &gpkg).unwrap();
    let sql = "UPDATE batiment SET HAUTEUR = 1e9 WHERE ID = 'BATIMENT0000000000000003'";
    tool(
        "ogrinfo",
        &[gpkg.to_str().unwrap(), "-dialect", "SQLite", "-sql", sql],
    );
    let scene = dir.path().join("scene");
    let out = sitecast!(
        "mesh",
        "--dtm",
        &dtm,
        "--buildings",
        &gpkg,
        "--center",
        "628000,6848000",
        "--crs",
        "EPSG:2154",
        "--radius",
        "600",
        "--height-source",
        "attribute,default",
        "--out",
        &scene
    );
    assert_success(&out);
    let printed = stdout(&out);
    assert!(
        printed.contains("2 DTM cells hold heights outside [-500, 9000] m"),
        "{printed}"
    );
    assert!(
        printed.contains("BATIMENT0000000000000003")
            && printed.contains("above the plausible 1000 m"),
        "{printed}"
    );
    let summary = json(&scene.join("scene.json"));
    assert_eq!(summary["dtm"]["rejected_cells"]["implausible"], 2);
    let objects = std::fs::read_to_string(scene.join("objects.csv")).unwrap();
    for row in objects.lines().skip(1) {
        let top: f64 = row.split(',').nth(5).unwrap().parse().unwrap();
        assert!(top < 1000.0, "{row}");
    }

    // An added mesh with a vertex at z = 1e12.
    let obj = dir.path().join("mast.obj");
    std::fs::write(&obj, "v 0 0 0\nv 1 0 0\nv 0 0 1e12\nf 1 2 3\n").unwrap();
    let refused = dir.path().join("refused");
    let out = sitecast!(
        "mesh",
        "--dtm",
        &dtm,
        "--center",
        "628000,6848000",
        "--crs",
        "EPSG:2154",
        "--radius",
        "300",
        "--add-mesh",
        &obj,
        "--at",
        "628000,6848000,150",
        "--out",
        &refused
    );
    assert_bad_input(&out);
    let err = stderr(&out);
    assert!(
        err.contains("mast.obj") && err.contains("vertex 3"),
        "{err}"
    );
    assert!(!refused.exists());
}
