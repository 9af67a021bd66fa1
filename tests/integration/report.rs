//! `sitecast report`: a run folder built with the pipeline's commands on the fixture site (at
//! small scale), its report checked as text and then opened in headless Chromium.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use crate::util::*;

/// Chromium as Debian installs it.
const CHROMIUM: &str = "/usr/bin/chromium";

/// The images the report of a full run embeds: 3 calibration figures, 4 depth figures, the
/// Lambertian map, the estimates chart, 2 evaluation figures and the prediction chart.
const FULL_RUN_IMAGES: usize = 12;

/// A run folder in the layout of `sitecast run`, made step by step: calibration from 12
/// synthetic views, the scene and depth map of the series' camera, a 160 × 90 simulated series
/// of two days with fog, its Lambertian map, an exponential model, estimates and their
/// evaluation, and a run.json recording the steps.
fn build_run(work: &Path) -> PathBuf {
    let run_dir = work.join("run");
    for sub in ["calibration", "lambertian", "visibility"] {
        std::fs::create_dir_all(run_dir.join(sub)).unwrap();
    }
    let views = work.join("views");
    let calibration = run_dir.join("calibration");
    let series = work.join("series");
    for out in [
        sitecast!(
            "synth",
            "views",
            "--camera",
            site("camera.json"),
            "--out",
            &views,
            "--views",
            "12",
            "-q"
        ),
        sitecast!(
            "calibrate",
            "all",
            views.join("views.json"),
            "--crs",
            "EPSG:2154",
            "--out",
            calibration.join("camera.json"),
            "--report",
            calibration.join("report"),
            "-q"
        ),
        sitecast!(
            "synth",
            "series",
            "--site",
            fixtures().join("site-small"),
            "--out",
            &series,
            "--downscale",
            "8",
            "--days",
            "2",
            "--interval-min",
            "30",
            "--fog-images",
            "40",
            "-q"
        ),
    ] {
        assert_success(&out);
    }
    let camera = series.join("camera.json");
    let scene = mesh_site(&run_dir, &camera);
    let depth = run_dir.join("depth");
    let (images, index) = (series.join("images"), series.join("index.csv"));
    let lambertian = run_dir.join("lambertian").join("lambertian.tif");
    let model = run_dir.join("visibility").join("model.json");
    let estimates = run_dir.join("visibility").join("estimates.csv");
    let evaluation = run_dir.join("visibility").join("evaluation");
    // In order: each step reads what the one before wrote.
    assert_success(&sitecast!(
        "depth", "--camera", &camera, "--scene", &scene, "--out", &depth, "-q"
    ));
    assert_success(&sitecast!(
        "visibility",
        "lambertian",
        "--images",
        &images,
        "--index",
        &index,
        "--camera",
        &camera,
        "--profile",
        "sinusoid",
        "--sky-mask",
        depth.join("sky.png"),
        "--out",
        &lambertian,
        "-q"
    ));
    assert_success(&sitecast!(
        "visibility",
        "calibrate",
        "--images",
        &images,
        "--index",
        &index,
        "--camera",
        &camera,
        "--depth",
        &depth,
        "--lambertian",
        &lambertian,
        "--fit-max-visibility",
        "1000",
        "--out",
        &model,
        "-q"
    ));
    assert_success(&sitecast!(
        "visibility",
        "estimate",
        "--model",
        &model,
        "--images",
        &images,
        "--index",
        &index,
        "--out",
        &estimates,
        "-q"
    ));
    assert_success(&sitecast!(
        "visibility",
        "evaluate",
        &estimates,
        "--index",
        &index,
        "--model",
        &model,
        "--out",
        &evaluation
    ));
    let steps: Vec<serde_json::Value> = ["calibrate", "mesh", "depth", "lambertian"]
        .iter()
        .map(|name| {
            serde_json::json!({"name": name, "status": "ran", "seconds": 1.25,
                               "command": format!("sitecast {name} …")})
        })
        .chain([
            serde_json::json!({"name": "evaluate", "status": "cached", "seconds": 0.0,
                                   "command": "sitecast visibility evaluate …"}),
        ])
        .collect();
    let record = serde_json::json!({
        "command": "sitecast run site.toml",
        "config": "/abs/site.toml",
        "site": {"name": "site-small <test>", "crs": "EPSG:2154"},
        "started": "2026-03-21T08:00:00+01:00",
        "finished": "2026-03-21T08:05:00+01:00",
        "steps": steps,
    });
    std::fs::write(run_dir.join("run.json"), record.to_string()).unwrap();
    run_dir
}

/// `v` to 4 significant digits as the report writes it between 10⁻³ and 1.
fn four_digits(v: f64) -> String {
    assert!(
        (1e-3..1.0).contains(&v),
        "{v} is outside the plain-decimal range"
    );
    let decimals = (3 - v.log10().floor() as i32) as usize;
    format!("{v:.decimals$}")
}

#[test]
fn a_run_report_is_self_contained_and_renders_in_a_browser() {
    let work = tempfile::tempdir().unwrap();
    let run_dir = build_run(work.path());
    let out = sitecast!("report", &run_dir);
    assert_success(&out);
    let page = run_dir.join("report.html");
    let html = std::fs::read_to_string(&page).unwrap();
    // Every section has its inputs: nothing is reported missing.
    assert!(
        !stdout(&out).contains("not found") && !stdout(&out).contains(": run "),
        "{}",
        stdout(&out)
    );
    assert!(
        !html.contains("class=\"missing\""),
        "a section is missing an input"
    );

    // Self-contained: nothing to fetch, every image inline.
    for external in [
        "src=\"http",
        "href=\"http",
        "src='http",
        "url(http",
        "<link",
    ] {
        assert!(!html.contains(external), "{external}");
    }
    let images: Vec<&str> = html.split("<img ").skip(1).collect();
    assert_eq!(images.len(), FULL_RUN_IMAGES);
    assert!(images
        .iter()
        .all(|img| img.starts_with("src=\"data:image/png;base64,")));

    // The figures and numbers of the run's files.
    let depth = json(&run_dir.join("depth").join("depth.json"));
    let eta = depth["exponential_fit"]["eta_per_m"].as_f64().unwrap();
    assert!(
        html.contains(&format!("η = {}", four_digits(eta))),
        "η {eta}"
    );
    let model = json(&run_dir.join("visibility").join("model.json"));
    let sigma = model["calibration"]["model"]["relative_sigma"]
        .as_f64()
        .unwrap();
    assert!(html.contains(&format!("ρ = {sigma:.3}")), "ρ {sigma}");
    let rms = json(
        &run_dir
            .join("calibration")
            .join("report")
            .join("report.json"),
    )["georef"]["rms_px"]
        .as_f64()
        .unwrap();
    assert!(html.contains(&format!("{rms:.4} px")), "RMS {rms}");
    for text in [
        "Site report: site-small &lt;test&gt;",
        "EPSG:2154",
        "Field of view",
        "exponential",
        "0–400 m",
        "0–15000 m",
        "paper, &quot;Our method&quot;",
        "predicted mean relative error",
        "Measurable limit",
        "<span class=\"cached\">cached</span>",
        "Visibility estimates over time",
    ] {
        assert!(html.contains(text), "{text}");
    }

    // In a browser: it loads without console errors and every image decodes.
    let Some(chromium) = chromium() else {
        return;
    };
    let browser = Browser::new(&chromium);
    let dom = browser.dump_dom(&page);
    assert!(
        dom.contains(&format!("data-images-ok=\"{FULL_RUN_IMAGES}\"")),
        "images not all decoded: {}",
        dom.lines()
            .find(|l| l.contains("<body"))
            .unwrap_or("no body")
    );
    assert!(dom.contains("data-images-broken=\"0\""));
    let screenshot = work.path().join("report.png");
    browser.screenshot(&page, &screenshot);
    let shot = image::open(&screenshot).unwrap().to_rgb8();
    assert_eq!(shot.dimensions(), (1280, 2400));
    let inked = shot
        .pixels()
        .filter(|p| p.0.iter().any(|&c| c < 200))
        .count();
    let colours: std::collections::HashSet<[u8; 3]> = shot.pixels().map(|p| p.0).collect();
    let share = inked as f64 / f64::from(1280 * 2400);
    assert!(
        share > 0.03 && colours.len() > 200,
        "blank screenshot: {share}, {} colours",
        colours.len()
    );
}

/// The browser check itself catches what it is meant to: a console error and a broken image.
#[test]
fn the_browser_check_sees_console_errors_and_broken_images() {
    let Some(chromium) = chromium() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let page = dir.path().join("broken.html");
    let report = sitecast!("report", dir.path(), "--out", &page);
    assert_success(&report);
    let html = std::fs::read_to_string(&page).unwrap().replace(
        "</main>",
        "<img src=\"data:image/png;base64,AAAA\" alt=\"broken\">\
         <script>console.error(\"deliberate\");</script></main>",
    );
    std::fs::write(&page, html).unwrap();
    let browser = Browser::new(&chromium);
    let out = browser.run(&["--dump-dom".into(), file_url(&page)]);
    let dom = String::from_utf8_lossy(&out.stdout);
    assert!(dom.contains("data-images-broken=\"1\""), "{dom}");
    let errors = console_errors(&String::from_utf8_lossy(&out.stderr));
    assert!(
        errors.iter().any(|e| e.contains("deliberate")),
        "{errors:?}"
    );
}

#[test]
fn a_malformed_depth_json_exits_2_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("depth")).unwrap();
    std::fs::write(
        dir.path().join("depth").join("depth.json"),
        "{\"image_size\": ",
    )
    .unwrap();
    let out = sitecast!("report", dir.path());
    assert_bad_input(&out);
    assert!(
        stderr(&out).contains("depth.json' is malformed"),
        "{}",
        stderr(&out)
    );
    assert!(!dir.path().join("report.html").exists());
}

/// Chromium, or `None` (with a note) when SITECAST_SKIP_BROWSER=1; without it and without
/// the variable, the test fails.
fn chromium() -> Option<PathBuf> {
    if std::env::var("SITECAST_SKIP_BROWSER").as_deref() == Ok("1") {
        eprintln!("SITECAST_SKIP_BROWSER=1: skipped the browser check");
        return None;
    }
    let path = PathBuf::from(CHROMIUM);
    assert!(
        path.is_file(),
        "{CHROMIUM} not found: install Debian's chromium (make test does), or set \
         SITECAST_SKIP_BROWSER=1 to skip the browser check"
    );
    Some(path)
}

fn file_url(path: &Path) -> String {
    format!("file://{}", path.canonicalize().unwrap().display())
}

/// The console messages Chromium logged (`--enable-logging=stderr`): uncaught exceptions,
/// blocked resources and the page's own messages. Chromium logs them all as `INFO:CONSOLE`
/// without their level, and the report logs nothing, so every one counts as an error.
fn console_errors(stderr: &str) -> Vec<String> {
    stderr
        .lines()
        .filter(|l| l.contains(":CONSOLE"))
        .map(String::from)
        .collect()
}

/// Headless Chromium with a fresh profile, isolated from the network's background services.
struct Browser {
    chromium: PathBuf,
    profile: tempfile::TempDir,
}

impl Browser {
    fn new(chromium: &Path) -> Browser {
        Browser {
            chromium: chromium.to_path_buf(),
            profile: tempfile::tempdir().unwrap(),
        }
    }

    /// Runs Chromium on `extra` (after the common flags), within 120 s.
    fn run(&self, extra: &[String]) -> Output {
        let mut args: Vec<String> = [
            "--kill-after=10",
            "120",
            self.chromium.to_str().unwrap(),
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--enable-logging=stderr",
            "--v=0",
            "--virtual-time-budget=5000",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        args.push(format!("--user-data-dir={}", self.profile.path().display()));
        args.extend_from_slice(extra);
        let out = Command::new("timeout")
            .args(&args)
            .output()
            .expect("timeout (coreutils) runs chromium");
        assert!(
            out.status.success(),
            "chromium {extra:?} failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
        out
    }

    /// The page's DOM after load, asserting no console error.
    fn dump_dom(&self, page: &Path) -> String {
        let out = self.run(&["--dump-dom".into(), file_url(page)]);
        let errors = console_errors(&String::from_utf8_lossy(&out.stderr));
        assert!(errors.is_empty(), "console errors: {errors:#?}");
        String::from_utf8(out.stdout).unwrap()
    }

    /// A 1280 × 2400 screenshot of the page.
    fn screenshot(&self, page: &Path, png: &Path) {
        self.run(&[
            format!("--screenshot={}", png.display()),
            "--window-size=1280,2400".into(),
            "--hide-scrollbars".into(),
            file_url(page),
        ]);
        assert!(png.is_file(), "no screenshot at {}", png.display());
    }
}
