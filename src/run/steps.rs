//! The pipeline's steps for one `site.toml`: each step is one `sitecast` command line, with
//! the files it reads and the ones it writes, laid out in the run folder as
//! `docs/formats.md` ("Run folder") describes.

use std::ffi::OsString;
use std::fmt::Display;
use std::ops::Range;
use std::path::{Path, PathBuf};

use clap::ValueEnum;
use sitecast_report::layout;
use sitecast_visibility::series::SeriesIndex;
use toml::Spanned;

use super::config::{CalibrationSource, Config, ConfigError, Value};

/// The steps, in the order they run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum StepName {
    /// `calibrate detect`: target corners found in the calibration photos (`images` + `gps`).
    Detect,
    /// `calibrate all`, `calibrate pnp` or `camera convert`: the posed camera.
    Calibrate,
    /// `mesh`: terrain and buildings.
    Mesh,
    /// `depth`: depth, object-id and normal maps, the histogram and its fit.
    Depth,
    /// `visibility lambertian`: the Lambertian confidence map.
    Lambertian,
    /// `visibility calibrate`: the visibility model.
    Model,
    /// `visibility estimate`: V for every image.
    Estimate,
    /// `visibility evaluate`: Table 1 against the index's true V (when it has them).
    Evaluate,
    /// `report`: the HTML report (always redone: it summarises the run).
    Report,
}

impl StepName {
    pub fn as_str(self) -> &'static str {
        match self {
            StepName::Detect => "detect",
            StepName::Calibrate => "calibrate",
            StepName::Mesh => "mesh",
            StepName::Depth => "depth",
            StepName::Lambertian => "lambertian",
            StepName::Model => "model",
            StepName::Estimate => "estimate",
            StepName::Evaluate => "evaluate",
            StepName::Report => "report",
        }
    }
}

/// One step: its command line (without the program name), inputs and outputs.
pub struct Step {
    pub name: StepName,
    pub argv: Argv,
    /// Files and folders whose content the step's result depends on.
    pub inputs: Vec<PathBuf>,
    /// What it writes (files or folders), all inside the run folder.
    pub outputs: Vec<PathBuf>,
}

/// A command line being built from the configuration, remembering which key gave each
/// option so that a value the command rejects is reported at its line.
#[derive(Default)]
pub struct Argv {
    pub args: Vec<OsString>,
    origins: Vec<Origin>,
}

struct Origin {
    flag: String,
    key: String,
    span: Range<usize>,
}

impl Argv {
    fn new(words: &[&str]) -> Self {
        Argv {
            args: words.iter().map(OsString::from).collect(),
            origins: Vec::new(),
        }
    }

    fn arg(&mut self, value: impl Into<OsString>) -> &mut Self {
        self.args.push(value.into());
        self
    }

    fn path(&mut self, flag: &str, path: &Path) -> &mut Self {
        self.arg(flag).arg(path)
    }

    fn remember(&mut self, flag: &str, key: &str, span: Range<usize>) {
        self.origins.push(Origin {
            flag: flag.to_string(),
            key: key.to_string(),
            span,
        });
    }

    /// `--flag=value` (the `=` form, so that negative numbers pass).
    fn opt<T: Display>(&mut self, flag: &str, key: &str, value: &Value<T>) -> &mut Self {
        if let Some(v) = value {
            self.args.push(format!("{flag}={}", v.get_ref()).into());
            self.remember(flag, key, v.span());
        }
        self
    }

    /// `--flag` when the key is true.
    fn switch(&mut self, flag: &str, key: &str, value: &Value<bool>) -> &mut Self {
        if let Some(v) = value {
            if *v.get_ref() {
                self.args.push(flag.into());
                self.remember(flag, key, v.span());
            }
        }
        self
    }

    /// `--flag=a,b,c`.
    fn list<T: Display, const N: usize>(
        &mut self,
        flag: &str,
        key: &str,
        value: &Value<[T; N]>,
    ) -> &mut Self {
        if let Some(v) = value {
            let joined: Vec<String> = v.get_ref().iter().map(|x| x.to_string()).collect();
            self.args
                .push(format!("{flag}={}", joined.join(",")).into());
            self.remember(flag, key, v.span());
        }
        self
    }

    fn opt_path(
        &mut self,
        flag: &str,
        key: &str,
        value: &Value<PathBuf>,
        config: &Config,
    ) -> &mut Self {
        if let Some(v) = value {
            self.args.push(flag.into());
            self.args.push(config.resolve(v.get_ref()).into());
            self.remember(flag, key, v.span());
        }
        self
    }

    /// Where in the configuration the option a step's error message names was set: the
    /// message with that key and line prepended (commands check some values only when they
    /// run).
    pub fn locate(&self, config: &Config, message: &str) -> Option<String> {
        let named = |flag: &str| {
            message.match_indices(flag).any(|(at, _)| {
                let next = message[at + flag.len()..].chars().next();
                !next.is_some_and(|c| c.is_alphanumeric() || c == '-')
            })
        };
        let origin = self.origins.iter().find(|o| named(&o.flag))?;
        Some(format!(
            "site configuration '{}', line {}: {}: {message}",
            config.path.display(),
            config.line_of(&origin.span),
            origin.key
        ))
    }

    /// The command as a user would type it.
    pub fn display(&self) -> String {
        let words = self.args.iter().map(|a| shell_quote(&a.to_string_lossy()));
        std::iter::once("sitecast".to_string())
            .chain(words)
            .collect::<Vec<_>>()
            .join(" ")
    }

    /// Checks the command line with the program's own parser; a rejected value is reported at
    /// the key that gave it.
    pub fn check(&self, config: &Config, step: StepName) -> Result<(), ConfigError> {
        let argv = std::iter::once(OsString::from("sitecast")).chain(self.args.iter().cloned());
        let Err(error) = crate::parse_command_line(argv) else {
            return Ok(());
        };
        let rendered = error.render().to_string();
        let reason = rendered
            .lines()
            .next()
            .unwrap_or_default()
            .trim_start_matches("error: ")
            .to_string();
        let invalid_arg = error
            .get(clap::error::ContextKind::InvalidArg)
            .map(|v| v.to_string())
            .unwrap_or_default();
        let flag = invalid_arg.split([' ', '=']).next().unwrap_or_default();
        match self.origins.iter().find(|o| o.flag == flag) {
            Some(origin) => Err(config.key_error(&origin.span, &origin.key, reason)),
            None => Err(ConfigError::Invalid {
                path: config.path.clone(),
                reason: format!(
                    "the {} step's command is not valid: {reason}",
                    step.as_str()
                ),
            }),
        }
    }
}

fn shell_quote(word: &str) -> String {
    let plain = |c: char| c.is_ascii_alphanumeric() || "-_./=,:+@%".contains(c);
    if !word.is_empty() && word.chars().all(plain) {
        word.to_string()
    } else {
        format!("'{}'", word.replace('\'', r"'\''"))
    }
}

/// The run folder's layout: the paths the report reads ([`sitecast_report::layout`]), and the
/// few only the pipeline writes.
pub struct Layout {
    pub root: PathBuf,
}

impl Layout {
    fn at(&self, relative: &str) -> PathBuf {
        self.root.join(relative)
    }
    pub fn views(&self) -> PathBuf {
        self.at("calibration/views.json")
    }
    pub fn camera(&self) -> PathBuf {
        self.at(layout::CAMERA_JSON)
    }
    pub fn calibration_report(&self) -> PathBuf {
        self.at(layout::CALIBRATION_REPORT)
    }
    pub fn scene(&self) -> PathBuf {
        self.at("scene")
    }
    pub fn depth(&self) -> PathBuf {
        self.at(layout::DEPTH)
    }
    pub fn lambertian_dir(&self) -> PathBuf {
        self.at(layout::LAMBERTIAN)
    }
    pub fn lambertian(&self) -> PathBuf {
        self.lambertian_dir().join("lambertian.tif")
    }
    pub fn model(&self) -> PathBuf {
        self.at(layout::MODEL_JSON)
    }
    pub fn estimates(&self) -> PathBuf {
        self.at(layout::ESTIMATES_CSV)
    }
    pub fn evaluation(&self) -> PathBuf {
        self.at(layout::EVALUATION)
    }
    pub fn report(&self) -> PathBuf {
        self.at(layout::REPORT_HTML)
    }
}

/// Every step the configuration calls for, in order, each command line checked.
pub fn plan(config: &Config, layout: &Layout) -> Result<Vec<Step>, ConfigError> {
    let s = &config.site;
    let crs = s.site.crs.get_ref().as_str();
    let mut steps = Vec::new();
    let c = &s.calibration;

    // The camera.
    let calibrate_all = |views: PathBuf| {
        let mut argv = Argv::new(&["calibrate", "all"]);
        argv.arg(&views)
            .arg("--crs")
            .arg(crs)
            .switch("--fix-k3", "fix_k3", &c.fix_k3)
            .switch("--fix-tangential", "fix_tangential", &c.fix_tangential)
            .switch("--fix-aspect", "fix_aspect", &c.fix_aspect)
            .switch(
                "--fix-principal-point",
                "fix_principal_point",
                &c.fix_principal_point,
            )
            .switch("--keep-outliers", "keep_outliers", &c.keep_outliers)
            .switch(
                "--fixed-intrinsics",
                "fixed_intrinsics",
                &c.fixed_intrinsics,
            )
            .switch(
                "--keep-gps-outliers",
                "keep_gps_outliers",
                &c.keep_gps_outliers,
            )
            .opt("--gps-sigma", "gps_sigma", &c.gps_sigma)
            .opt("--geoid-offset", "geoid_offset", &c.geoid_offset)
            .path("--out", &layout.camera())
            .path("--report", &layout.calibration_report());
        Step {
            name: StepName::Calibrate,
            argv,
            inputs: vec![views],
            outputs: vec![layout.camera(), layout.calibration_report()],
        }
    };
    match config.calibration_source()? {
        CalibrationSource::Views(views) => steps.push(calibrate_all(views)),
        CalibrationSource::Photos { images, gps } => {
            let mut argv = Argv::new(&["calibrate", "detect"]);
            argv.arg(&images)
                .path("--gps", &gps)
                .opt("--pattern", "pattern", &c.pattern)
                .opt("--inner-corners", "inner_corners", &c.inner_corners)
                .opt("--square-size", "square_size", &c.square_size)
                .opt("--antenna-offset", "antenna_offset", &c.antenna_offset)
                .opt("--gps-crs", "gps_crs", &c.gps_crs)
                .opt("--gps-sigma", "gps_sigma", &c.gps_sigma)
                .path("--out", &layout.views());
            steps.push(Step {
                name: StepName::Detect,
                argv,
                inputs: vec![images, gps],
                outputs: vec![layout.views()],
            });
            steps.push(calibrate_all(layout.views()));
        }
        CalibrationSource::Camera(camera) => {
            let mut argv = Argv::new(&["camera", "convert"]);
            argv.arg(&camera).path("--out", &layout.camera());
            steps.push(Step {
                name: StepName::Calibrate,
                argv,
                inputs: vec![camera],
                outputs: vec![layout.camera()],
            });
        }
        CalibrationSource::Gcps { camera, gcps } => {
            let mut argv = Argv::new(&["calibrate", "pnp"]);
            argv.arg(&gcps)
                .path("--camera", &camera)
                .arg("--crs")
                .arg(crs)
                .opt("--gps-crs", "gps_crs", &c.gps_crs)
                .opt("--geoid-offset", "geoid_offset", &c.geoid_offset)
                .opt(
                    "--ransac-threshold",
                    "ransac_threshold",
                    &c.ransac_threshold,
                )
                .path("--out", &layout.camera())
                .path("--report", &layout.calibration_report());
            steps.push(Step {
                name: StepName::Calibrate,
                argv,
                inputs: vec![camera, gcps],
                outputs: vec![layout.camera(), layout.calibration_report()],
            });
        }
    }

    // The scene.
    let sc = &s.scene;
    let dtm = config.resolve(sc.dtm.get_ref());
    let mut argv = Argv::new(&["mesh"]);
    argv.path("--dtm", &dtm)
        .opt_path("--buildings", "buildings", &sc.buildings, config)
        .opt("--layer", "layer", &sc.layer)
        .arg("--crs")
        .arg(crs)
        .path("--camera", &layout.camera())
        .opt("--radius", "radius", &sc.radius)
        .opt("--max-error", "max_error", &sc.max_error)
        .opt("--max-pixel-error", "max_pixel_error", &sc.max_pixel_error)
        .opt(
            "--full-resolution-radius",
            "full_resolution_radius",
            &sc.full_resolution_radius,
        )
        .opt("--height-source", "height_source", &sc.height_source)
        .opt("--height-field", "height_field", &sc.height_field)
        .opt("--levels-field", "levels_field", &sc.levels_field)
        .opt("--level-height", "level_height", &sc.level_height)
        .opt("--default-height", "default_height", &sc.default_height)
        .opt("--base", "base", &sc.base)
        .list(
            "--plausible-heights",
            "plausible_heights",
            &sc.plausible_heights,
        )
        .opt(
            "--max-building-height",
            "max_building_height",
            &sc.max_building_height,
        );
    let mut inputs = vec![dtm, layout.camera()];
    inputs.extend(sc.buildings.as_ref().map(|b| config.resolve(b.get_ref())));
    for mesh in &sc.meshes {
        let path = config.resolve(mesh.path.get_ref());
        let at = Spanned::new(mesh.at.span(), *mesh.at.get_ref());
        argv.path("--add-mesh", &path).list("--at", "at", &Some(at));
        inputs.push(path);
    }
    argv.path("--out", &layout.scene());
    steps.push(Step {
        name: StepName::Mesh,
        argv,
        inputs,
        outputs: vec![layout.scene()],
    });

    // Depth.
    let d = &s.depth;
    let mut argv = Argv::new(&["depth"]);
    argv.path("--camera", &layout.camera())
        .path("--scene", &layout.scene())
        .opt("--max-range", "max_range", &d.max_range)
        .opt("--samples", "samples", &d.samples)
        .opt("--bin-width", "bin_width", &d.bin_width)
        .opt("--bvh", "bvh", &d.bvh)
        .switch(
            "--allow-implausible-camera",
            "allow_implausible_camera",
            &d.allow_implausible_camera,
        )
        .path("--out", &layout.depth());
    steps.push(Step {
        name: StepName::Depth,
        argv,
        inputs: vec![layout.camera(), layout.scene()],
        outputs: vec![layout.depth()],
    });

    if let Some(series) = &s.series {
        plan_visibility(config, layout, series, &mut steps)?;
    }

    steps.push(Step {
        name: StepName::Report,
        argv: {
            let mut argv = Argv::new(&["report"]);
            argv.arg(&layout.root).path("--out", &layout.report());
            argv
        },
        inputs: Vec::new(),
        outputs: vec![layout.report()],
    });
    for step in &steps {
        step.argv.check(config, step.name)?;
    }
    Ok(steps)
}

fn plan_visibility(
    config: &Config,
    layout: &Layout,
    series: &super::config::SeriesSection,
    steps: &mut Vec<Step>,
) -> Result<(), ConfigError> {
    let s = &config.site;
    let images = config.resolve(series.images.get_ref());
    let index = match &series.index {
        Some(index) => config.resolve(index.get_ref()),
        None => images.join("index.csv"),
    };
    let series_inputs = vec![images.clone(), index.clone(), layout.camera()];
    let series_args = |argv: &mut Argv| {
        argv.path("--images", &images).path("--index", &index);
    };

    let l = &s.lambertian;
    let mut argv = Argv::new(&["visibility", "lambertian"]);
    series_args(&mut argv);
    argv.path("--camera", &layout.camera())
        .path("--sky-mask", &layout.depth().join("sky.png"));
    let mut inputs = series_inputs.clone();
    inputs.push(layout.depth().join("sky.png"));
    if l.profile.as_ref().is_some_and(|p| p.get_ref() == "normals") {
        argv.path("--normals", &layout.depth().join("normals.tif"));
        inputs.push(layout.depth().join("normals.tif"));
    }
    if let Some(truth) = &l.truth {
        inputs.push(config.resolve(truth.get_ref()));
    }
    argv.opt("--profile", "profile", &l.profile)
        .opt("--normalise", "normalise", &l.normalise)
        .opt("--sky-reference", "sky_reference", &l.sky_reference)
        .opt("--threshold", "threshold", &l.threshold)
        .opt_path("--truth", "truth", &l.truth, config)
        .list("--sky-element", "sky_element", &l.sky_element)
        .list("--perez", "perez", &l.perez)
        .opt("--ambient-ratio", "ambient_ratio", &l.ambient_ratio)
        .opt("--adaptation", "adaptation", &l.adaptation)
        .opt(
            "--min-sun-elevation",
            "min_sun_elevation",
            &l.min_sun_elevation,
        )
        .opt("--clear-sky", "clear_sky", &l.clear_sky)
        .opt(
            "--clear-visibility",
            "clear_visibility",
            &l.clear_visibility,
        )
        .opt(
            "--contrast-fraction",
            "contrast_fraction",
            &l.contrast_fraction,
        )
        .opt("--meter-tolerance", "meter_tolerance", &l.meter_tolerance)
        .path("--out", &layout.lambertian());
    steps.push(Step {
        name: StepName::Lambertian,
        argv,
        inputs,
        outputs: vec![layout.lambertian_dir()],
    });

    let v = &s.visibility;
    let mut argv = Argv::new(&["visibility", "calibrate"]);
    series_args(&mut argv);
    argv.path("--camera", &layout.camera())
        .path("--depth", &layout.depth())
        .path("--lambertian", &layout.lambertian())
        .opt("--mode", "mode", &v.mode)
        .opt("--model", "model", &v.model)
        .switch("--fit-eta", "fit_eta", &v.fit_eta)
        .switch("--fit-truncation", "fit_truncation", &v.fit_truncation)
        .opt("--scale", "scale", &v.scale)
        .opt("--clear-light", "clear_light", &v.clear_light)
        .opt(
            "--fit-max-visibility",
            "fit_max_visibility",
            &v.fit_max_visibility,
        )
        .opt(
            "--clear-visibility",
            "clear_visibility",
            &v.clear_visibility,
        )
        .opt(
            "--lambertian-threshold",
            "lambertian_threshold",
            &v.lambertian_threshold,
        )
        .list("--sky-region", "sky_region", &v.sky_region)
        .opt("--gamma", "gamma", &v.gamma)
        .path("--out", &layout.model());
    let mut inputs = series_inputs.clone();
    inputs.extend([layout.depth(), layout.lambertian()]);
    steps.push(Step {
        name: StepName::Model,
        argv,
        inputs,
        outputs: vec![layout.model()],
    });

    let mut argv = Argv::new(&["visibility", "estimate"]);
    argv.path("--model", &layout.model());
    series_args(&mut argv);
    argv.path("--out", &layout.estimates());
    steps.push(Step {
        name: StepName::Estimate,
        argv,
        inputs: vec![layout.model(), images.clone(), index.clone()],
        outputs: vec![layout.estimates()],
    });

    if index_has_visibility(&index).map_err(|reason| ConfigError::Invalid {
        path: config.path.clone(),
        reason,
    })? {
        let mut argv = Argv::new(&["visibility", "evaluate"]);
        argv.arg(layout.estimates())
            .path("--index", &index)
            .path("--model", &layout.model())
            .arg("--label")
            .arg(&s.site.name)
            .path("--out", &layout.evaluation());
        steps.push(Step {
            name: StepName::Evaluate,
            argv,
            inputs: vec![layout.estimates(), layout.model(), index],
            outputs: vec![layout.evaluation()],
        });
    }
    Ok(())
}

/// Whether the series index gives a true visibility for at least one image (the evaluate
/// step's ground truth), read as the visibility commands read it.
fn index_has_visibility(index: &Path) -> Result<bool, String> {
    let series = SeriesIndex::read_values(index).map_err(|e| e.to_string())?;
    Ok(series.rows.iter().any(|r| r.visibility_m.is_some()))
}
