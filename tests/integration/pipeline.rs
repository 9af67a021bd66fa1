//! Issue 8: `sitecast run site.toml` on the bundled site — every output there and sane, the
//! step cache (one option changed redoes exactly the steps downstream of it), `--steps`,
//! `--force`, resuming after a failed step, and configuration errors that name key and line.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use crate::util::{assert_bad_input, assert_success, json, site, sitecast, stderr, stdout};

/// A key set in a section: (section, key, TOML value).
type Edit<'a> = (&'a str, &'a str, &'a str);

/// The bundled site's configuration with its paths made absolute and the `edits` replacing
/// the keys they name (written to `dir/site.toml`).
fn config(dir: &Path, edits: &[Edit]) -> PathBuf {
    let text = std::fs::read_to_string(site("site.toml")).unwrap();
    let folder = site("").display().to_string();
    let folder = folder.trim_end_matches('/');
    let mut out = String::new();
    let mut section = String::new();
    for line in text.lines() {
        let trimmed = line.trim();
        if trimmed.starts_with('[') {
            section = trimmed.to_string();
        }
        let key = trimmed.split('=').next().unwrap_or_default().trim();
        if let Some((_, _, value)) = edits.iter().find(|(s, k, _)| *s == section && *k == key) {
            out.push_str(&format!("{key} = {value}\n"));
            continue;
        }
        match line.split_once(" = \"") {
            Some((k, v))
                if matches!(
                    k.trim(),
                    "views" | "dtm" | "buildings" | "images" | "index" | "truth"
                ) =>
            {
                out.push_str(&format!("{k} = \"{folder}/{v}\n"));
            }
            _ => out.push_str(&format!("{line}\n")),
        }
    }
    let path = dir.join("site.toml");
    std::fs::write(&path, out).unwrap();
    path
}

/// Statuses of the steps in `run.json`, as "name:status".
fn statuses(run: &Path) -> Vec<String> {
    json(&run.join("run.json"))["steps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            format!(
                "{}:{}",
                s["name"].as_str().unwrap(),
                s["status"].as_str().unwrap()
            )
        })
        .collect()
}

/// One full run of the bundled site, shared by the tests that only read it or copy it.
fn full_run() -> &'static Path {
    static RUN: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    let (_, run) = RUN.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let run = dir.path().join("run");
        let out = sitecast!("run", site("site.toml"), "--out", &run);
        assert_success(&out);
        assert!(stdout(&out).contains("report: "), "{}", stdout(&out));
        (dir, run)
    });
    run
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}

#[test]
fn issue8_pipeline_writes_every_output_with_sane_figures() {
    let run = full_run();
    assert_eq!(
        statuses(run),
        [
            "calibrate:ran",
            "mesh:ran",
            "depth:ran",
            "lambertian:ran",
            "model:ran",
            "estimate:ran",
            "evaluate:ran",
            "report:ran"
        ]
    );
    // The calibrated camera registers onto the true one (the series' camera) within a few
    // pixels at every distance: 35 views, 0.2 px corner noise, 2 cm GPS noise.
    let out = sitecast!(
        "camera",
        "compare",
        site("series/camera.json"),
        run.join("calibration/camera.json")
    );
    assert_success(&out);
    for row in stdout(&out).lines().skip(1) {
        let rms: f64 = row.split(',').nth(1).unwrap().parse().unwrap();
        assert!(rms < 3.0, "registration error {rms} px: {row}");
    }
    for file in ["residuals.png", "per_view.png", "report.json"] {
        assert!(
            run.join("calibration/report").join(file).is_file(),
            "{file}"
        );
    }
    assert!(run.join("scene/scene.glb").is_file());
    // The site's depth distribution: η of a few 1e-3 per metre (the paper's kind of scene).
    let depth = json(&run.join("depth/depth.json"));
    let eta = depth["exponential_fit"]["eta_per_m"].as_f64().unwrap();
    assert!((1e-3..2e-2).contains(&eta), "η = {eta}");
    // The Lambertian map against the simulator's truth.
    let lambertian = json(&run.join("lambertian/lambertian.json"));
    let precision = lambertian["truth"]["scores"]["precision"].as_f64().unwrap();
    assert!(precision > 0.9, "precision {precision}");
    // One estimate per image, and Table 1 in the paper's ballpark on V ≤ 1000 m.
    let estimates = std::fs::read_to_string(run.join("visibility/estimates.csv")).unwrap();
    assert_eq!(estimates.lines().count(), 1 + 86);
    let table = std::fs::read_to_string(run.join("visibility/evaluation/table1.csv")).unwrap();
    let row_1000 = table.lines().find(|l| l.starts_with("0-1000,")).unwrap();
    let error: f64 = row_1000.split(',').nth(2).unwrap().parse().unwrap();
    assert!(error < 0.3, "mean relative error on 0–1000 m: {error}");
    let report = std::fs::read_to_string(run.join("report.html")).unwrap();
    assert!(report.contains("<img"), "the report has figures");
    let log = std::fs::read_to_string(run.join("run.log")).unwrap();
    assert!(log.contains("--- depth: sitecast depth --camera"), "{log}");
}

#[test]
fn issue8_cache_redoes_only_the_steps_downstream_of_a_changed_option() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    copy_dir(full_run(), &run);
    // Unchanged: everything cached (a copied run folder keeps its cache), the report redone.
    let same = config(dir.path(), &[]);
    assert_success(&sitecast!("run", &same, "--out", &run, "-q"));
    assert_eq!(
        statuses(&run),
        [
            "calibrate:cached",
            "mesh:cached",
            "depth:cached",
            "lambertian:cached",
            "model:cached",
            "estimate:cached",
            "evaluate:cached",
            "report:ran"
        ]
    );
    // Another visibility model: the model and everything after it.
    let other_model = config(dir.path(), &[("[visibility]", "model", "\"exponential\"")]);
    assert_success(&sitecast!("run", &other_model, "--out", &run, "-q"));
    assert_eq!(
        statuses(&run),
        [
            "calibrate:cached",
            "mesh:cached",
            "depth:cached",
            "lambertian:cached",
            "model:ran",
            "estimate:ran",
            "evaluate:ran",
            "report:ran"
        ]
    );
    assert_eq!(
        json(&run.join("visibility/model.json"))["calibration"]["model"]["depth"]["kind"],
        "exponential"
    );
    // A scene option: the mesh and everything after it.
    let coarser = config(
        dir.path(),
        &[
            ("[visibility]", "model", "\"exponential\""),
            ("[scene]", "max_error", "1.0"),
        ],
    );
    assert_success(&sitecast!("run", &coarser, "--out", &run, "-q"));
    // The mesh and depth are redone; the Lambertian step reads only the depth step's sky
    // mask, which a 1 m terrain error leaves bit-identical, so it stays cached (content, not
    // time stamps, decides); the model reads the depth maps, which changed.
    assert_eq!(
        statuses(&run),
        [
            "calibrate:cached",
            "mesh:ran",
            "depth:ran",
            "lambertian:cached",
            "model:ran",
            "estimate:ran",
            "evaluate:ran",
            "report:ran"
        ]
    );
    // --steps: just those, the others untouched; --force: redone even if cached.
    assert_success(&sitecast!(
        "run",
        &coarser,
        "--out",
        &run,
        "--steps",
        "depth,report",
        "--force",
        "-q"
    ));
    assert_eq!(
        statuses(&run),
        [
            "calibrate:not_run",
            "mesh:not_run",
            "depth:ran",
            "lambertian:not_run",
            "model:not_run",
            "estimate:not_run",
            "evaluate:not_run",
            "report:ran"
        ]
    );
}

#[test]
fn issue8_a_failed_step_keeps_what_finished_and_the_run_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    // A series whose index flags no clear-sky image and gives no visibility: the Lambertian
    // step has nothing to learn from and fails.
    let series = dir.path().join("series");
    std::fs::create_dir_all(&series).unwrap();
    let index: String = std::fs::read_to_string(site("series/index.csv"))
        .unwrap()
        .lines()
        .map(|l| l.split(',').take(2).collect::<Vec<_>>().join(",") + ",0\n")
        .collect::<String>()
        .replacen("file,time,0", "file,time,clear_sky", 1);
    std::fs::write(series.join("index.csv"), index).unwrap();
    let broken = config(
        dir.path(),
        &[(
            "[series]",
            "index",
            &format!("\"{}\"", series.join("index.csv").display()),
        )],
    );
    let out = sitecast!("run", &broken, "--out", &run, "-q");
    assert_bad_input(&out);
    assert!(
        stderr(&out).contains("step 'lambertian' failed"),
        "{}",
        stderr(&out)
    );
    assert!(stderr(&out).contains("clear-sky"), "{}", stderr(&out));
    let done = statuses(&run);
    assert_eq!(
        &done[..4],
        [
            "calibrate:ran",
            "mesh:ran",
            "depth:ran",
            // Issue 15, point 9: recorded as failed, not as a step that never ran.
            "lambertian:failed"
        ]
    );
    assert!(!run.join("lambertian").exists(), "no partial output");
    // Fixed: the finished steps are not redone.
    let fixed = config(dir.path(), &[]);
    assert_success(&sitecast!("run", &fixed, "--out", &run, "-q"));
    let resumed = statuses(&run);
    assert_eq!(
        &resumed[..4],
        [
            "calibrate:cached",
            "mesh:cached",
            "depth:cached",
            "lambertian:ran"
        ]
    );
    // --steps needing an output that is not there names the step that makes it.
    let empty = dir.path().join("empty");
    let out = sitecast!("run", &fixed, "--out", &empty, "--steps", "depth", "-q");
    assert_bad_input(&out);
    assert!(
        stderr(&out).contains("which the 'calibrate' step makes"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn issue8_configuration_errors_name_the_key_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let cases: [(&[Edit], &str, &str); 3] = [
        (&[("[scene]", "radius", "\"far\"")], "line 16", "radius"),
        (
            &[("[lambertian]", "profile", "\"sinus\"")],
            "line 28",
            "profile",
        ),
        (&[("[depth]", "samples", "0")], "line 20", "samples"),
    ];
    for (edits, line, key) in cases {
        let path = config(dir.path(), edits);
        let out = sitecast!("run", &path, "--out", &run, "-q");
        assert_bad_input(&out);
        let message = stderr(&out);
        assert!(
            message.contains(line) && message.contains(key),
            "{edits:?}: {message}"
        );
        assert!(
            !run.join("calibration").exists(),
            "nothing runs before the file is valid"
        );
    }
    let path = dir.path().join("typo.toml");
    std::fs::write(
        &path,
        "[site]\nname = \"x\"\ncrs = \"EPSG:2154\"\nradius = 3\n",
    )
    .unwrap();
    let out = sitecast!("run", &path, "--out", &run, "-q");
    assert_bad_input(&out);
    assert!(
        stderr(&out).contains("line 4") && stderr(&out).contains("unknown field `radius`"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn issue8_survey_predicts_the_error_per_range_for_each_yaw() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    copy_dir(full_run(), &run);
    let out = sitecast!(
        "survey",
        site("site.toml"),
        "--out",
        &run,
        "--yaw",
        "-20..20",
        "--step",
        "20"
    );
    assert_success(&out);
    // The run's model supplies ρ and Δρ̄; the calibration and scene are reused from the cache.
    assert!(stdout(&out).contains("from "), "{}", stdout(&out));
    let csv = std::fs::read_to_string(run.join("survey/survey.csv")).unwrap();
    let rows: Vec<Vec<f64>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    assert_eq!(
        rows.iter().map(|r| r[0]).collect::<Vec<_>>(),
        [-20.0, 0.0, 20.0]
    );
    for row in &rows {
        let errors = &row[4..];
        assert_eq!(errors.len(), 5, "{row:?}");
        // Larger ranges are harder: the mean error grows from 0–400 m to 0–15000 m.
        assert!(errors.windows(2).all(|w| w[0] <= w[1] + 1e-9), "{row:?}");
        assert!((0.0..1.0).contains(&row[1]) && row[2] > 10.0, "{row:?}");
    }
    assert!(run.join("survey/survey.png").is_file());
    assert!(run.join("survey/yaw_+000.0/depth/depth.png").is_file());
    let out = sitecast!(
        "survey",
        site("site.toml"),
        "--out",
        &run,
        "--yaw",
        "20..-20",
        "-q"
    );
    assert_bad_input(&out);
}

/// Issue 15, point 6: `survey --step 0.0001` ran without end; a sweep beyond 3600 candidate
/// cameras is refused before any step runs.
#[test]
fn issue15_a_survey_sweep_without_end_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let out = sitecast!(
        "survey",
        site("site.toml"),
        "--out",
        &run,
        "--yaw",
        "0..360",
        "--step",
        "0.0001"
    );
    assert_bad_input(&out);
    assert!(
        stderr(&out).contains("3600001 candidate cameras"),
        "{}",
        stderr(&out)
    );
    assert!(!run.exists());
}

/// The bundled site.toml in `dir/site`, its inputs read where they are but its views.json
/// from there, with `edit` applied.
fn site_with_views(
    dir: &std::path::Path,
    edit: impl FnOnce(&mut serde_json::Value),
) -> std::path::PathBuf {
    let site_dir = dir.join("site");
    std::fs::create_dir_all(site_dir.join("calibration")).unwrap();
    let mut toml = std::fs::read_to_string(site("site.toml")).unwrap();
    for file in [
        "dtm.tif",
        "buildings.gpkg",
        "series/images",
        "series/index.csv",
        "series/truth/lambertian.png",
    ] {
        let absolute = site(file).display().to_string();
        toml = toml.replace(&format!("\"{file}\""), &format!("{absolute:?}"));
    }
    std::fs::write(site_dir.join("site.toml"), toml).unwrap();
    let mut views = json(&site("calibration/views.json"));
    edit(&mut views);
    std::fs::write(site_dir.join("calibration/views.json"), views.to_string()).unwrap();
    site_dir.join("site.toml")
}

/// Issue 15, point 10: `sitecast run` showed only "calibrate ran" while a GPS blunder was
/// flagged in run.log; the console now lists each step's warnings under its line.
#[test]
fn issue15_run_lists_each_steps_warnings_on_the_console() {
    let dir = tempfile::tempdir().unwrap();
    let toml = site_with_views(dir.path(), |views| {
        let x = views["views"][7]["antenna"]["x"].as_f64().unwrap();
        views["views"][7]["antenna"]["x"] = serde_json::json!(x + 500.0);
    });
    let run = dir.path().join("run");
    let out = sitecast!("run", &toml, "--out", &run, "--steps", "calibrate");
    assert_success(&out);
    let console = stderr(&out);
    let line = console
        .lines()
        .find(|l| l.starts_with("calibrate"))
        .unwrap_or_else(|| panic!("{console}"));
    assert!(line.contains("warning"), "{console}");
    assert!(
        console.contains("warning: GPS outlier(s)") && console.contains("img_0008"),
        "{console}"
    );
}

/// Issue 15, point 9: run.json recorded a failed step as `not_run`; it is `failed`, with the
/// error the run stopped on.
#[test]
fn issue15_a_failed_step_is_recorded_as_failed() {
    let dir = tempfile::tempdir().unwrap();
    let toml = site_with_views(dir.path(), |views| {
        for (k, view) in views["views"]
            .as_array_mut()
            .unwrap()
            .iter_mut()
            .enumerate()
        {
            let x = view["antenna"]["x"].as_f64().unwrap();
            view["antenna"]["x"] = serde_json::json!(x + 700.0 * (k as f64 - 17.0));
        }
    });
    let run = dir.path().join("run");
    let out = sitecast!("run", &toml, "--out", &run);
    assert_bad_input(&out);
    let record = json(&run.join("run.json"));
    let calibrate = &record["steps"][0];
    assert_eq!(calibrate["name"], "calibrate");
    assert_eq!(calibrate["status"], "failed", "{record}");
    assert!(
        calibrate["error"]
            .as_str()
            .unwrap()
            .contains("antenna positions"),
        "{record}"
    );
    assert_eq!(record["steps"][1]["status"], "not_run");
}

/// Issue 15, point 9: a footprint layer or height field that does not exist was found by
/// mesh, after calibrate ran; it is now refused before any step, with its key and line.
#[test]
fn issue15_a_missing_footprint_layer_or_field_is_refused_before_any_step() {
    let dir = tempfile::tempdir().unwrap();
    let toml = site_with_views(dir.path(), |_| {});
    let text = std::fs::read_to_string(&toml).unwrap();
    for (key_line, key, reason) in [
        (
            "layer = \"batiments\"",
            "[scene] layer",
            "no layer named 'batiments'; available layers: 'batiment'",
        ),
        (
            "height_field = \"HAUTEUR_M\"",
            "[scene] height_field",
            "layer 'batiment' of",
        ),
    ] {
        // Right after `[scene]` (line 13 of the bundled site.toml): line 14.
        std::fs::write(
            &toml,
            text.replace("[scene]\n", &format!("[scene]\n{key_line}\n")),
        )
        .unwrap();
        let run = dir.path().join("run");
        let out = sitecast!("run", &toml, "--out", &run);
        assert_bad_input(&out);
        let message = stderr(&out);
        assert!(
            message.contains(&format!("line 14: {key}")) && message.contains(reason),
            "{message}"
        );
        assert!(!run.exists(), "{key}: no step ran");
    }
}
