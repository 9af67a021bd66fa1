use crate::util::*;

#[test]
fn issue5_depth_maps_of_the_fixture_site() {
    let dir = tempfile::tempdir().unwrap();
    let scene = mesh_site(dir.path(), &site("camera.json"));
    let out_dir = dir.path().join("depth");
    let out = sitecast!(
        "depth",
        "--camera",
        site("camera.json"),
        "--scene",
        &scene,
        "--out",
        &out_dir
    );
    assert_success(&out);
    assert_eq!(
        listing(&out_dir),
        [
            "depth.json",
            "depth.png",
            "depth.tif",
            "histogram.csv",
            "histogram.png",
            "ids.png",
            "ids.tif",
            "normals.tif",
            "sky.png",
            "zdepth.tif"
        ]
    );
    // GDAL reads every raster at the camera's size, with NaN declared as no-data.
    for (file, bands, kind) in [
        ("depth.tif", 1, "Float32"),
        ("zdepth.tif", 1, "Float32"),
        ("ids.tif", 1, "UInt32"),
        ("normals.tif", 3, "Float32"),
    ] {
        let info = tool("gdalinfo", &[out_dir.join(file).to_str().unwrap()]);
        assert!(info.contains("Size is 1280, 720"), "{file}: {info}");
        assert_eq!(
            info.matches(&format!("Type={kind}")).count(),
            bands,
            "{file}: {info}"
        );
    }
    let info = tool("gdalinfo", &[out_dir.join("depth.tif").to_str().unwrap()]);
    assert!(info.contains("NoData Value=nan"), "{info}");
    assert_eq!(
        image::image_dimensions(out_dir.join("sky.png")).unwrap(),
        (1280, 720)
    );
    assert_eq!(
        image::image_dimensions(out_dir.join("ids.png")).unwrap(),
        (1280, 720)
    );

    let summary = json(&out_dir.join("depth.json"));
    let px = &summary["pixels"];
    let total: u64 = ["hit", "sky", "beyond_model", "no_ray"]
        .iter()
        .map(|k| px[k].as_u64().unwrap())
        .sum();
    assert_eq!(total, 1280 * 720);
    // The camera looks slightly down over hills and buildings: most of the image is ground,
    // the top is sky.
    let hit = summary["hit_fraction"].as_f64().unwrap();
    assert!((0.4..0.9).contains(&hit), "hit fraction {hit}");
    assert!(px["sky"].as_u64().unwrap() > 100_000);
    let range = &summary["range"];
    let (min, max) = (
        range["min_m"].as_f64().unwrap(),
        range["max_m"].as_f64().unwrap(),
    );
    // Nothing nearer than the mast height allows, nothing beyond the meshed radius (1900 m).
    assert!(min > 12.0 && max < 1900.0 * 1.01, "{range}");
    let fit = &summary["exponential_fit"];
    assert!(fit["eta_per_m"].as_f64().unwrap() > 0.0);
    assert_eq!(fit["count"].as_u64().unwrap(), px["hit"].as_u64().unwrap());
    assert!(
        summary["uniform_fit"]["ks_distance"].as_f64().unwrap()
            > fit["ks_distance"].as_f64().unwrap()
    );
    assert!(summary["command"].as_str().unwrap().contains("depth"));
    assert!(summary["figures"]["rays_per_s"].as_f64().unwrap() > 0.0);

    // The histogram counts every hit pixel once.
    let csv = std::fs::read_to_string(out_dir.join("histogram.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("bin_start_m,bin_end_m,count"));
    let counted: u64 = lines
        .map(|l| l.rsplit(',').next().unwrap().parse::<u64>().unwrap())
        .sum();
    assert_eq!(counted, px["hit"].as_u64().unwrap());

    // A mask restricts the histogram: the sky mask holds no hit pixel at all.
    let masked_dir = dir.path().join("masked");
    let out = sitecast!(
        "depth",
        "--camera",
        site("camera.json"),
        "--scene",
        scene.join("scene.glb"),
        "--out",
        &masked_dir,
        "--mask",
        out_dir.join("sky.png"),
        "-q"
    );
    assert_success(&out);
    let masked = json(&masked_dir.join("depth.json"));
    assert_eq!(masked["histogram"]["pixels"], 0);
    assert!(masked["exponential_fit"].is_null());

    // 2 × 2 rays per pixel: only pixels on silhouettes change.
    let super_dir = dir.path().join("supersampled");
    let out = sitecast!(
        "depth",
        "--camera",
        site("camera.json"),
        "--scene",
        &scene,
        "--out",
        &super_dir,
        "--samples",
        "2",
        "-q"
    );
    assert_success(&out);
    let supersampled = json(&super_dir.join("depth.json"));
    assert_eq!(supersampled["samples"], 2);
    let changed = supersampled["pixels"]["hit"].as_i64().unwrap() - px["hit"].as_i64().unwrap();
    assert!(changed.abs() < 2000, "{changed} pixels changed class");
}

#[test]
fn issue5_bad_inputs_are_named_and_leave_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let scene = mesh_site(dir.path(), &site("camera.json"));
    let out_dir = dir.path().join("depth");
    let camera: serde_json::Value = json(&site("camera.json"));

    // A camera without a pose.
    let mut no_pose = camera.clone();
    no_pose.as_object_mut().unwrap().remove("pose");
    let no_pose_path = dir.path().join("no_pose.json");
    std::fs::write(&no_pose_path, no_pose.to_string()).unwrap();
    let out = sitecast!(
        "depth",
        "--camera",
        &no_pose_path,
        "--scene",
        &scene,
        "--out",
        &out_dir
    );
    assert_bad_input(&out);
    assert!(stderr(&out).contains("no pose"), "{}", stderr(&out));

    // A camera posed in another CRS than the scene.
    let mut utm = camera.clone();
    utm["pose"]["crs"] = "EPSG:32631".into();
    let utm_path = dir.path().join("utm.json");
    std::fs::write(&utm_path, utm.to_string()).unwrap();
    let out = sitecast!("depth", "--camera", &utm_path, "--scene", &scene, "--out", &out_dir);
    assert_bad_input(&out);
    let err = stderr(&out);
    assert!(
        err.contains("EPSG:32631") && err.contains("EPSG:2154"),
        "{err}"
    );

    // An empty scene.
    let empty = dir.path().join("empty.obj");
    std::fs::write(
        &empty,
        "# sitecast scene: crs EPSG:2154 origin 628000 6848000 172 (z up)\n",
    )
    .unwrap();
    let out = sitecast!(
        "depth",
        "--camera",
        site("camera.json"),
        "--scene",
        &empty,
        "--out",
        &out_dir
    );
    assert_bad_input(&out);
    assert!(stderr(&out).contains("no triangles"), "{}", stderr(&out));

    // A camera inside a building: a closed box around the camera centre on flat ground.
    let boxed = dir.path().join("boxed.obj");
    std::fs::write(
        &boxed,
        "# sitecast scene: crs EPSG:2154 origin 628000 6848000 172 (z up)\n\
         v -5 -5 -20\nv 5 -5 -20\nv 5 5 -20\nv -5 5 -20\nv -5 -5 10\nv 5 -5 10\nv 5 5 10\nv -5 5 10\n\
         v -500 -500 -20\nv 500 -500 -20\nv 500 500 -20\nv -500 500 -20\n\
         o object_1\nf 9 10 11\nf 9 11 12\n\
         o object_2\nf 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\nf 2 3 7\nf 2 7 6\nf 3 4 8\nf 3 8 7\nf 4 1 5\nf 4 5 8\n",
    )
    .unwrap();
    let out = sitecast!(
        "depth",
        "--camera",
        site("camera.json"),
        "--scene",
        &boxed,
        "--out",
        &out_dir
    );
    assert_bad_input(&out);
    assert!(stderr(&out).contains("inside object 2"), "{}", stderr(&out));

    // Out-of-range options.
    for args in [
        ["--samples", "0"],
        ["--max-range", "-3"],
        ["--bin-width", "nan"],
    ] {
        let out = sitecast!(
            "depth",
            "--camera",
            site("camera.json"),
            "--scene",
            &scene,
            "--out",
            &out_dir,
            args[0],
            args[1]
        );
        assert_bad_input(&out);
    }
    // A mask of the wrong size names the file and both sizes.
    let mask = dir.path().join("mask.png");
    image::GrayImage::new(64, 48).save(&mask).unwrap();
    let out = sitecast!(
        "depth",
        "--camera",
        site("camera.json"),
        "--scene",
        &scene,
        "--out",
        &out_dir,
        "--mask",
        &mask
    );
    assert_bad_input(&out);
    let err = stderr(&out);
    assert!(
        err.contains("mask.png") && err.contains("64 × 48") && err.contains("1280 × 720"),
        "{err}"
    );
    assert!(!out_dir.exists(), "bad input leaves no output folder");
}

/// The centre of object `id`'s vertices in world coordinates (x, y, and mid-height), from the
/// scene.obj that `sitecast mesh` writes (local coordinates after an `origin X Y Z` header).
fn object_centre(obj: &std::path::Path, id: u32) -> [f64; 3] {
    let text = std::fs::read_to_string(obj).unwrap();
    let origin: Vec<f64> = text
        .lines()
        .find_map(|l| l.split("origin ").nth(1))
        .unwrap()
        .split_whitespace()
        .take(3)
        .map(|v| v.parse().unwrap())
        .collect();
    let vertices: Vec<[f64; 3]> = text
        .lines()
        .filter_map(|l| l.strip_prefix("v "))
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
            [v[0], v[1], v[2]]
        })
        .collect();
    // The vertices its faces use, after its `o` line.
    let group = format!("o object_{id}");
    let mut used = Vec::new();
    let mut inside = false;
    for line in text.lines() {
        if line.starts_with("o ") {
            inside = line.trim() == group;
        } else if inside && line.starts_with("f ") {
            for v in line[2..].split_whitespace() {
                let index: usize = v.split('/').next().unwrap().parse().unwrap();
                used.push(vertices[index - 1]);
            }
        }
    }
    assert!(!used.is_empty(), "no {group} in {}", obj.display());
    let n = used.len() as f64;
    let (lo, hi) = used
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v[2]), b.max(v[2]))
        });
    [
        origin[0] + used.iter().map(|v| v[0]).sum::<f64>() / n,
        origin[1] + used.iter().map(|v| v[1]).sum::<f64>() / n,
        origin[2] + 0.5 * (lo + hi),
    ]
}

/// Issue 15, point 2: a camera that cannot see the scene — inside one of the bundled site's
/// buildings, 5 km underground, or with fx = 1e-300 (0 % of pixels on a surface) — is an
/// error naming the reason, with nothing written; `--allow-implausible-camera` renders it.
#[test]
fn issue15_a_camera_that_cannot_see_the_scene_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let scene = mesh_site(dir.path(), &site("camera.json"));
    let camera = json(&site("camera.json"));
    let building = object_centre(&scene.join("scene.obj"), 2);
    let mut inside = camera.clone();
    inside["pose"]["position"] = serde_json::json!(building);
    let mut underground = camera.clone();
    let z = underground["pose"]["position"][2].as_f64().unwrap();
    underground["pose"]["position"][2] = serde_json::json!(z - 5000.0);
    let mut blind = camera.clone();
    blind["camera_matrix"][0][0] = serde_json::json!(1e-300);
    blind["camera_matrix"][1][1] = serde_json::json!(1e-300);
    for (label, cam, reason) in [
        ("inside", inside, "inside object 2"),
        ("underground", underground, "below the terrain surface"),
        ("blind", blind, "(0.00 %, under 2 %)"),
    ] {
        let path = dir.path().join(format!("{label}.json"));
        std::fs::write(&path, cam.to_string()).unwrap();
        let out_dir = dir.path().join(format!("depth-{label}"));
        let out = sitecast!("depth", "--camera", &path, "--scene", &scene, "--out", &out_dir);
        assert_bad_input(&out);
        let err = stderr(&out);
        assert!(
            err.contains(reason) && err.contains("--allow-implausible-camera"),
            "{label}: {err}"
        );
        assert!(!out_dir.exists(), "{label}: output written");
        let out = sitecast!(
            "depth",
            "--camera",
            &path,
            "--scene",
            &scene,
            "--out",
            &out_dir,
            "--allow-implausible-camera"
        );
        assert_success(&out);
        assert!(out_dir.join("depth.tif").is_file(), "{label}");
    }
}

/// Issue 15, point 5: sizes that drive an allocation aborted the program (exit 134:
/// "memory allocation of 13117762695312504 bytes failed" for `--bin-width 1e-12`, and an image
/// of 200000 × 200000 pixels); they are refused before allocating, with the estimate and the
/// budget, and leave nothing behind — not even a staging folder.
#[test]
fn issue15_sizes_beyond_the_memory_budget_are_refused_before_allocating() {
    let dir = tempfile::tempdir().unwrap();
    let scene = mesh_site(dir.path(), &site("camera.json"));
    let out_dir = dir.path().join("depth");
    let out = sitecast!(
        "depth",
        "--camera",
        site("camera.json"),
        "--scene",
        &scene,
        "--out",
        &out_dir,
        "--bin-width=1e-12"
    );
    assert_bad_input(&out);
    let err = stderr(&out);
    assert!(
        err.contains("--bin-width 1e-12") && err.contains("--max-memory"),
        "{err}"
    );
    let mut huge = json(&site("camera.json"));
    huge["image_size"] = serde_json::json!([200000, 200000]);
    let huge_path = dir.path().join("huge.json");
    std::fs::write(&huge_path, huge.to_string()).unwrap();
    let out = sitecast!("depth", "--camera", &huge_path, "--scene", &scene, "--out", &out_dir);
    assert_bad_input(&out);
    assert!(
        stderr(&out).contains("200000 × 200000 pixels"),
        "{}",
        stderr(&out)
    );
    // A budget that the bundled camera's maps exceed, and one they fit in.
    let out = sitecast!(
        "depth",
        "--camera",
        site("camera.json"),
        "--scene",
        &scene,
        "--out",
        &out_dir,
        "--max-memory",
        "10M"
    );
    assert_bad_input(&out);
    assert!(!out_dir.exists());
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        2,
        "only the scene and huge.json: no staging folder"
    );
    let out = sitecast!(
        "depth",
        "--camera",
        site("camera.json"),
        "--scene",
        &scene,
        "--out",
        &out_dir,
        "--max-memory",
        "1G"
    );
    assert_success(&out);
}

/// Issue 15, point 8: Ctrl-C left `depth/.sitecast-tmp-*` with full TIFFs. Interrupted while it
/// writes its maps, `depth` removes its staging folder and exits with 130; a staging folder left
/// by a process that was killed outright is swept by the next `sitecast run`.
#[test]
fn issue15_an_interrupted_depth_leaves_no_staging_folder() {
    use std::process::{Command, Stdio};
    let dir = tempfile::tempdir().unwrap();
    let scene = mesh_site(dir.path(), &site("camera.json"));
    let staging = |out: &std::path::Path| -> Vec<String> {
        std::fs::read_dir(out)
            .map(|entries| {
                entries
                    .flatten()
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .filter(|n| n.starts_with(".sitecast-tmp-"))
                    .collect()
            })
            .unwrap_or_default()
    };
    // The maps are written for a few hundred milliseconds: interrupt as soon as the staging
    // folder appears. A run that ends before it is seen is tried again.
    let mut interrupted = false;
    for attempt in 0..10 {
        let out_dir = dir.path().join(format!("depth-{attempt}"));
        let mut child = Command::new(env!("CARGO_BIN_EXE_sitecast"))
            .args(["depth", "--camera"])
            .arg(site("camera.json"))
            .arg("--scene")
            .arg(&scene)
            .arg("--out")
            .arg(&out_dir)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let status = loop {
            if let Some(status) = child.try_wait().unwrap() {
                break status;
            }
            if !staging(&out_dir).is_empty() {
                let pid = child.id().to_string();
                Command::new("kill").args(["-INT", &pid]).status().unwrap();
                break child.wait().unwrap();
            }
            std::thread::sleep(std::time::Duration::from_micros(200));
        };
        if status.code() == Some(130) {
            assert!(staging(&out_dir).is_empty(), "{:?}", staging(&out_dir));
            interrupted = true;
            break;
        }
        assert!(status.success(), "{status}");
    }
    assert!(interrupted, "never caught depth while it wrote its maps");

    // A staging folder of a process that no longer exists, in a run folder's depth step.
    let run = dir.path().join("run");
    let stale = run.join("depth").join(".sitecast-tmp-99999999-x1y2");
    std::fs::create_dir_all(&stale).unwrap();
    std::fs::write(stale.join("depth.tif"), b"half a raster").unwrap();
    let out = sitecast!(
        "run",
        site("site.toml"),
        "--out",
        &run,
        "--steps",
        "calibrate"
    );
    assert_success(&out);
    assert!(!stale.exists());
    let log = std::fs::read_to_string(run.join("run.log")).unwrap();
    assert!(log.contains("removed a stale staging entry"), "{log}");
}
