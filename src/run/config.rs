//! `site.toml`: one camera site's inputs and options, read and checked before any step runs.
//!
//! Every section maps onto the options of one `sitecast` command (the keys are the command's
//! long options with `_` for `-`), so the file documents itself through `sitecast <command>
//! --help`. Relative paths resolve against the file's folder. Unknown keys and wrong types are
//! errors that name the key and its line (serde with `deny_unknown_fields`, toml's spans);
//! values a command rejects (an unknown profile name, a negative radius) are caught when the
//! pipeline checks each step's command line, and are reported at their key's line too.

use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use toml::Spanned;

/// A value with where it was written in the file (for error messages).
pub type Value<T> = Option<Spanned<T>>;

/// The whole `site.toml`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SiteConfig {
    pub site: SiteSection,
    pub calibration: CalibrationSection,
    pub scene: SceneSection,
    #[serde(default)]
    pub depth: DepthSection,
    /// The image series; without it the run stops after the depth step.
    pub series: Option<SeriesSection>,
    #[serde(default)]
    pub lambertian: LambertianSection,
    #[serde(default)]
    pub visibility: VisibilitySection,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SiteSection {
    /// The site's name, shown in the report.
    pub name: String,
    /// The site's projected CRS (e.g. `EPSG:2154`), passed to every command that takes `--crs`.
    pub crs: Spanned<String>,
}

/// Where the camera comes from: target views (`views`), photos of the target with a GPS log
/// (`images` + `gps`), a camera file with a pose (`camera`), or a camera file without one and
/// ground control points (`camera` + `gcps`).
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationSection {
    pub views: Value<PathBuf>,
    pub images: Value<PathBuf>,
    pub gps: Value<PathBuf>,
    pub camera: Value<PathBuf>,
    pub gcps: Value<PathBuf>,
    // `calibrate all`
    pub fix_k3: Value<bool>,
    pub fix_tangential: Value<bool>,
    pub fix_aspect: Value<bool>,
    pub fix_principal_point: Value<bool>,
    pub keep_outliers: Value<bool>,
    pub fixed_intrinsics: Value<bool>,
    pub keep_gps_outliers: Value<bool>,
    pub gps_sigma: Value<f64>,
    pub geoid_offset: Value<f64>,
    // `calibrate detect`
    pub pattern: Value<String>,
    pub inner_corners: Value<String>,
    pub square_size: Value<f64>,
    pub antenna_offset: Value<String>,
    pub gps_crs: Value<String>,
    // `calibrate pnp`
    pub ransac_threshold: Value<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneSection {
    pub dtm: Spanned<PathBuf>,
    pub buildings: Value<PathBuf>,
    pub layer: Value<String>,
    pub radius: Value<f64>,
    pub max_error: Value<f64>,
    pub max_pixel_error: Value<f64>,
    pub full_resolution_radius: Value<f64>,
    pub height_source: Value<String>,
    pub height_field: Value<String>,
    pub levels_field: Value<String>,
    pub level_height: Value<f64>,
    pub default_height: Value<f64>,
    pub base: Value<String>,
    pub plausible_heights: Value<[f64; 2]>,
    pub max_building_height: Value<f64>,
    /// Extra meshes (`--add-mesh` with its `--at`).
    #[serde(default)]
    pub meshes: Vec<ExtraMesh>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExtraMesh {
    pub path: Spanned<PathBuf>,
    /// Where the mesh's origin goes: x, y, z in the site's CRS, metres.
    pub at: Spanned<[f64; 3]>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DepthSection {
    pub max_range: Value<f64>,
    pub samples: Value<u32>,
    pub bin_width: Value<f64>,
    pub bvh: Value<String>,
    pub allow_implausible_camera: Value<bool>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SeriesSection {
    /// The images' folder.
    pub images: Spanned<PathBuf>,
    /// `index.csv` (default: `index.csv` in the images' folder).
    pub index: Value<PathBuf>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LambertianSection {
    pub profile: Value<String>,
    pub normalise: Value<String>,
    pub sky_reference: Value<String>,
    pub threshold: Value<f64>,
    /// A known Lambertian mask: precision and recall are recorded.
    pub truth: Value<PathBuf>,
    pub sky_element: Value<[f64; 2]>,
    pub perez: Value<[f64; 5]>,
    pub ambient_ratio: Value<f64>,
    pub adaptation: Value<String>,
    pub min_sun_elevation: Value<f64>,
    pub clear_sky: Value<String>,
    pub clear_visibility: Value<f64>,
    pub contrast_fraction: Value<f64>,
    pub meter_tolerance: Value<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VisibilitySection {
    pub model: Value<String>,
    pub mode: Value<String>,
    pub fit_eta: Value<bool>,
    pub fit_truncation: Value<bool>,
    pub fit_max_visibility: Value<f64>,
    pub clear_visibility: Value<f64>,
    pub lambertian_threshold: Value<f64>,
    pub sky_region: Value<[u32; 4]>,
    pub gamma: Value<f64>,
    pub scale: Value<ScaleKey>,
    pub clear_light: Value<String>,
}

/// `scale = "auto"` or a block size, `scale = 4`.
#[derive(Debug, Deserialize)]
#[serde(untagged)]
pub enum ScaleKey {
    Size(u32),
    Word(String),
}

impl std::fmt::Display for ScaleKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ScaleKey::Size(n) => write!(f, "{n}"),
            ScaleKey::Word(w) => f.write_str(w),
        }
    }
}

/// Why `site.toml` cannot be used; always names the file, and the key and line where there is
/// one.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read site configuration '{}': {source}", .path.display())]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("site configuration '{}': {message}", .path.display())]
    Parse { path: PathBuf, message: String },
    #[error("site configuration '{}', line {line}: {key}: {reason}", .path.display())]
    Key {
        path: PathBuf,
        line: usize,
        key: String,
        reason: String,
    },
    #[error("site configuration '{}': {reason}", .path.display())]
    Invalid { path: PathBuf, reason: String },
}

/// A parsed `site.toml` with its paths resolved, and what is needed to point back into it.
pub struct Config {
    pub path: PathBuf,
    pub text: String,
    pub site: SiteConfig,
}

impl Config {
    /// Reads and checks `path`: syntax, keys, types, that the calibration inputs name one way
    /// to get the camera, and that every input file exists.
    pub fn read(path: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let site: SiteConfig = toml::from_str(&text).map_err(|e| ConfigError::Parse {
            path: path.to_path_buf(),
            message: e.to_string().trim_end().to_string(),
        })?;
        let path = std::path::absolute(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let config = Config { path, text, site };
        config.check()?;
        Ok(config)
    }

    /// The folder relative paths resolve against.
    pub fn folder(&self) -> &Path {
        self.path.parent().unwrap_or(Path::new("/"))
    }

    /// `value` resolved against the file's folder.
    pub fn resolve(&self, value: &Path) -> PathBuf {
        self.folder().join(value)
    }

    /// The 1-based line of a span.
    pub fn line_of(&self, span: &Range<usize>) -> usize {
        let end = span.start.min(self.text.len());
        self.text[..end].matches('\n').count() + 1
    }

    /// An error at `key`, on the line of `span`.
    pub fn key_error(
        &self,
        span: &Range<usize>,
        key: &str,
        reason: impl fmt::Display,
    ) -> ConfigError {
        ConfigError::Key {
            path: self.path.clone(),
            line: self.line_of(span),
            key: key.to_string(),
            reason: reason.to_string(),
        }
    }

    /// The calibration route the `[calibration]` section asks for.
    pub fn calibration_source(&self) -> Result<CalibrationSource, ConfigError> {
        let c = &self.site.calibration;
        let invalid = |reason: &str| ConfigError::Invalid {
            path: self.path.clone(),
            reason: format!("[calibration]: {reason}"),
        };
        let p = |v: &Value<PathBuf>| v.as_ref().map(|s| self.resolve(s.get_ref()));
        match (
            p(&c.views),
            p(&c.images),
            p(&c.gps),
            p(&c.camera),
            p(&c.gcps),
        ) {
            (Some(views), None, None, None, None) => Ok(CalibrationSource::Views(views)),
            (None, Some(images), Some(gps), None, None) => {
                Ok(CalibrationSource::Photos { images, gps })
            }
            (None, None, None, Some(camera), None) => Ok(CalibrationSource::Camera(camera)),
            (None, None, None, Some(camera), Some(gcps)) => {
                Ok(CalibrationSource::Gcps { camera, gcps })
            }
            (None, Some(_), None, None, None) => Err(invalid(
                "'images' needs 'gps' (the GPS log of the target's antenna)",
            )),
            (None, None, None, None, Some(_)) => Err(invalid(
                "'gcps' needs 'camera' (the intrinsics the resection keeps fixed)",
            )),
            (None, None, None, None, None) => Err(invalid(
                "no camera source: give 'views' (views.json), 'images' and 'gps', 'camera' \
                 (a posed camera.json), or 'camera' and 'gcps'",
            )),
            _ => Err(invalid(
                "give one camera source: 'views', or 'images' with 'gps', or 'camera' \
                 (with 'gcps' if it has no pose)",
            )),
        }
    }

    /// Values every step would refuse that no command-line parser checks, found before any
    /// step runs: the CRSs and the plausible-height range (a step would otherwise fail after
    /// the ones before it ran, without the key or the line).
    fn check_values(&self) -> Result<(), ConfigError> {
        let s = &self.site;
        let crs = s.site.crs.get_ref();
        match sitecast_geo::Crs::from_user_input(crs) {
            Ok(c) if c.is_projected() => {}
            Ok(_) => {
                return Err(self.key_error(
                    &s.site.crs.span(),
                    "[site] crs",
                    format!(
                        "'{crs}' is not a projected CRS: the site needs metres (e.g. EPSG:2154)"
                    ),
                ))
            }
            Err(e) => return Err(self.key_error(&s.site.crs.span(), "[site] crs", e)),
        }
        // Numbers are checked by each step's command-line parser when the run is planned
        // (steps::plan); the CRSs here, because the commands check them only when they run.
        if let Some(gps_crs) = &s.calibration.gps_crs {
            if let Err(e) = sitecast_geo::Crs::from_user_input(gps_crs.get_ref()) {
                return Err(self.key_error(&gps_crs.span(), "[calibration] gps_crs", e));
            }
        }
        if let Some(v) = &s.scene.plausible_heights {
            let [lo, hi] = *v.get_ref();
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(self.key_error(
                    &v.span(),
                    "[scene] plausible_heights",
                    format!("[{lo}, {hi}] must be finite with min < max"),
                ));
            }
        }
        Ok(())
    }

    fn check(&self) -> Result<(), ConfigError> {
        self.calibration_source()?;
        self.check_values()?;
        let s = &self.site;
        let mut inputs: Vec<(&str, &Spanned<PathBuf>)> = vec![("[scene] dtm", &s.scene.dtm)];
        let c = &s.calibration;
        for (key, value) in [
            ("[calibration] views", &c.views),
            ("[calibration] images", &c.images),
            ("[calibration] gps", &c.gps),
            ("[calibration] camera", &c.camera),
            ("[calibration] gcps", &c.gcps),
            ("[scene] buildings", &s.scene.buildings),
            ("[lambertian] truth", &s.lambertian.truth),
        ] {
            if let Some(v) = value {
                inputs.push((key, v));
            }
        }
        for mesh in &s.scene.meshes {
            inputs.push(("[[scene.meshes]] path", &mesh.path));
        }
        if let Some(series) = &s.series {
            inputs.push(("[series] images", &series.images));
            if let Some(index) = &series.index {
                inputs.push(("[series] index", index));
            }
        }
        for (key, value) in inputs {
            let path = self.resolve(value.get_ref());
            if !path.exists() {
                return Err(self.key_error(
                    &value.span(),
                    key,
                    format!("'{}' does not exist", path.display()),
                ));
            }
        }
        self.check_footprint_keys()
    }

    /// The footprints' layer and the fields named for their heights exist, so that a typing
    /// error is found before any step (mesh, which reads them, runs after calibrate).
    fn check_footprint_keys(&self) -> Result<(), ConfigError> {
        let sc = &self.site.scene;
        let Some(buildings) = &sc.buildings else {
            return Ok(());
        };
        let layer = sc.layer.as_ref();
        let (name, fields) = sitecast_geo::footprint_fields(
            &self.resolve(buildings.get_ref()),
            layer.map(|l| l.get_ref().as_str()),
        )
        .map_err(|e| match layer {
            Some(l) => self.key_error(&l.span(), "[scene] layer", e),
            None => self.key_error(&buildings.span(), "[scene] buildings", e),
        })?;
        for (key, value) in [
            ("[scene] height_field", &sc.height_field),
            ("[scene] levels_field", &sc.levels_field),
        ] {
            if let Some(field) = value {
                if !fields.iter().any(|f| f == field.get_ref()) {
                    return Err(self.key_error(
                        &field.span(),
                        key,
                        format!(
                            "layer '{name}' of '{}' has no field '{}'; its fields: {}",
                            self.resolve(buildings.get_ref()).display(),
                            field.get_ref(),
                            fields.join(", ")
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// How the camera is obtained (see [`CalibrationSection`]).
pub enum CalibrationSource {
    Views(PathBuf),
    Photos { images: PathBuf, gps: PathBuf },
    Camera(PathBuf),
    Gcps { camera: PathBuf, gcps: PathBuf },
}

#[cfg(test)]
mod fuzz;

#[cfg(test)]
mod tests {
    use super::super::steps::{plan, Layout};
    use super::*;

    fn write(dir: &Path, text: &str) -> PathBuf {
        std::fs::write(dir.join("dtm.tif"), b"").unwrap();
        std::fs::write(dir.join("views.json"), b"").unwrap();
        let path = dir.join("site.toml");
        std::fs::write(&path, text).unwrap();
        path
    }

    const MINIMAL: &str = "[site]\nname = \"s\"\ncrs = \"EPSG:2154\"\n\n[calibration]\nviews = \"views.json\"\n\n[scene]\ndtm = \"dtm.tif\"\n";

    #[test]
    fn relative_paths_resolve_against_the_file_folder() {
        let dir = tempfile::tempdir().unwrap();
        let config = Config::read(&write(dir.path(), MINIMAL)).unwrap();
        let Ok(CalibrationSource::Views(views)) = config.calibration_source() else {
            panic!("views expected");
        };
        assert_eq!(
            views,
            std::path::absolute(dir.path()).unwrap().join("views.json")
        );
    }

    /// Issue 15, point 9: these were caught only after calibrate ran (or after three steps),
    /// without key or line; each is now refused when the run is planned, before any step.
    #[test]
    fn issue15_bad_values_are_found_before_any_step_with_their_line() {
        let dir = tempfile::tempdir().unwrap();
        let images = dir.path().join("images");
        std::fs::create_dir_all(&images).unwrap();
        std::fs::write(
            dir.path().join("index.csv"),
            "file,time,visibility_m\na.png,2026-03-21T08:00:00Z,100\n",
        )
        .unwrap();
        // The mesh step needs its radius: a site without one fails there first.
        let base = format!("{MINIMAL}radius = 1900\n");
        let with_series = format!(
            "{base}\n[series]\nimages = \"images\"\nindex = \"index.csv\"\n\n[lambertian]\nprofile = \"sinusoid\"\n"
        );
        let planned = |text: &str| -> String {
            let layout = Layout {
                root: dir.path().join("run"),
            };
            match Config::read(&write(dir.path(), text)) {
                Err(e) => e.to_string(),
                Ok(config) => plan(&config, &layout).err().unwrap().to_string(),
            }
        };
        for (text, key, line) in [
            (MINIMAL.replace("EPSG:2154", "EPSG:abc"), "[site] crs", 3),
            (MINIMAL.replace("EPSG:2154", "EPSG:4326"), "[site] crs", 3),
            (
                MINIMAL.replace("[calibration]\n", "[calibration]\ngps_crs = \"EPSG:abc\"\n"),
                "[calibration] gps_crs",
                6,
            ),
            (format!("{MINIMAL}radius = -5\n"), "radius", 10),
            (
                format!("{base}max_pixel_error = -3\n"),
                "max_pixel_error",
                11,
            ),
            (format!("{base}\n[depth]\nsamples = 0\n"), "samples", 13),
            (format!("{with_series}threshold = 7\n"), "threshold", 18),
            (
                format!("{with_series}min_sun_elevation = 200\n"),
                "min_sun_elevation",
                18,
            ),
            (
                format!("{with_series}contrast_fraction = -1\n"),
                "contrast_fraction",
                18,
            ),
            (
                format!("{with_series}ambient_ratio = -2\n"),
                "ambient_ratio",
                18,
            ),
            (
                format!("{with_series}meter_tolerance = -1\n"),
                "meter_tolerance",
                18,
            ),
            (
                format!("{with_series}\n[visibility]\nlambertian_threshold = 5\n"),
                "lambertian_threshold",
                20,
            ),
            (
                format!("{with_series}\n[visibility]\ngamma = 0\n"),
                "gamma",
                20,
            ),
        ] {
            let message = planned(&text);
            assert!(
                message.contains(key) && message.contains(&format!("line {line}")),
                "{key}: {message}"
            );
        }
    }

    #[test]
    fn unknown_keys_name_the_key_and_line() {
        let dir = tempfile::tempdir().unwrap();
        let text = format!("{MINIMAL}radius = 1900\nmax_eror = 0.5\n");
        let message = Config::read(&write(dir.path(), &text))
            .err()
            .unwrap()
            .to_string();
        assert!(message.contains("line 11"), "{message}");
        assert!(message.contains("max_eror"), "{message}");
    }

    #[test]
    fn wrong_types_name_the_key_and_line() {
        let dir = tempfile::tempdir().unwrap();
        let text = format!("{MINIMAL}radius = \"far\"\n");
        let message = Config::read(&write(dir.path(), &text))
            .err()
            .unwrap()
            .to_string();
        assert!(message.contains("line 10"), "{message}");
        assert!(
            message.contains("radius") || message.contains("float"),
            "{message}"
        );
    }

    #[test]
    fn missing_inputs_name_the_key_and_line() {
        let dir = tempfile::tempdir().unwrap();
        let text = MINIMAL.replace("dtm.tif\"", "absent.tif\"");
        let message = Config::read(&write(dir.path(), &text))
            .err()
            .unwrap()
            .to_string();
        assert!(message.contains("line 9: [scene] dtm"), "{message}");
        assert!(message.contains("absent.tif' does not exist"), "{message}");
    }

    /// Issue 14: the descriptor's scale is a number or a word, passed on as written.
    #[test]
    fn the_scale_is_a_block_size_or_auto() {
        let dir = tempfile::tempdir().unwrap();
        for (value, passed) in [("4", "4"), ("\"auto\"", "auto")] {
            let text = format!("{MINIMAL}\n[visibility]\nscale = {value}\n");
            let config = Config::read(&write(dir.path(), &text)).unwrap();
            let scale = config.site.visibility.scale.unwrap();
            assert_eq!(scale.get_ref().to_string(), passed);
        }
    }

    #[test]
    fn two_camera_sources_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let text = MINIMAL.replace(
            "views = \"views.json\"",
            "views = \"views.json\"\ncamera = \"views.json\"",
        );
        let message = Config::read(&write(dir.path(), &text))
            .err()
            .unwrap()
            .to_string();
        assert!(message.contains("give one camera source"), "{message}");
    }
}
