//! `sitecast calibrate`: intrinsics, georeferenced pose, GCP resection, target detection.
//!
//! Every subcommand computes everything first and writes only when it has succeeded, so bad
//! input (exit 2) leaves no output behind; each result file records the command and inputs.

use std::path::{Path, PathBuf};

use clap::{Args, Subcommand};
use serde_json::{json, Value};
use sitecast_calib::detect::{detect_in_files, GpsTable};
use sitecast_calib::error::CalibError;
use sitecast_calib::georef::{georeference, GeorefOptions, GeorefResult, HeightReference};
use sitecast_calib::intrinsics::{calibrate_intrinsics, IntrinsicsOptions, IntrinsicsResult};
use sitecast_calib::pnp::{read_gcp_csv, resect, PnpOptions};
use sitecast_calib::projection::{intrinsic_vector, INTRINSIC_DIM, INTRINSIC_NAMES};
use sitecast_calib::report::{record, write_report, IntrinsicsSource, Provenance};
use sitecast_calib::views::{Target, ViewsFile, MIN_VIEWS};
use sitecast_camera::{CameraFile, Pose};

use crate::failure::Failure;
use crate::progress::{summary, warning, Ui};

#[derive(Subcommand)]
pub enum CalibrateCommand {
    /// Intrinsics and lens distortion from planar-target observations (views.json).
    ///
    /// Zhang's closed form, then a joint Levenberg–Marquardt refinement of the intrinsics,
    /// the distortion k1, k2, p1, p2, k3 and every view's pose. Gross outlier corners and
    /// views are found, reported and excluded (--keep-outliers keeps them).
    Intrinsics {
        /// views.json with the detected target corners.
        views: PathBuf,
        /// Output camera.json.
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        model: ModelArgs,
        /// Also write a calibration report (report.json and PNG plots) into this folder.
        #[arg(long)]
        report: Option<PathBuf>,
    },
    /// The camera's absolute pose in a projected CRS from GPS-tagged target positions.
    ///
    /// The board poses are found with the intrinsics of --camera; then, by default,
    /// intrinsics, distortion, camera pose and every board pose are adjusted jointly under
    /// pixel and GPS noise (the GPS positions constrain the principal point and distortion
    /// too). --fixed-intrinsics keeps the camera's intrinsics as they are.
    Georef {
        /// views.json whose views carry antenna positions.
        views: PathBuf,
        /// camera.json (from `sitecast calibrate intrinsics`, or converted from OpenCV YAML).
        #[arg(long)]
        camera: PathBuf,
        #[command(flatten)]
        pose: PoseArgs,
        /// Keep every corner and view, even gross outliers.
        #[arg(long)]
        keep_outliers: bool,
        /// Output camera.json (may be the same file as --camera).
        #[arg(long)]
        out: PathBuf,
        /// Also write a calibration report into this folder.
        #[arg(long)]
        report: Option<PathBuf>,
    },
    /// Intrinsics, then the georeferenced pose, in one step.
    All {
        /// views.json with corners and antenna positions.
        views: PathBuf,
        #[command(flatten)]
        model: ModelArgs,
        #[command(flatten)]
        pose: PoseArgs,
        /// Output camera.json.
        #[arg(long)]
        out: PathBuf,
        /// Also write a calibration report into this folder.
        #[arg(long)]
        report: Option<PathBuf>,
    },
    /// The camera's pose from ground control points (pixel ↔ world), intrinsics fixed.
    ///
    /// CSV columns `u,v,x,y,z` in the site CRS, or `u,v,lat,lon,h` with --gps-crs. A
    /// minimal solver inside RANSAC finds the consensus, then Levenberg–Marquardt refines the
    /// pose; every point's residual is reported.
    Pnp {
        /// The GCP CSV file.
        gcps: PathBuf,
        /// camera.json with the intrinsics.
        #[arg(long)]
        camera: PathBuf,
        /// Projected CRS of the site (and of x, y, z columns).
        #[arg(long)]
        crs: String,
        /// CRS of lat, lon, h columns, e.g. EPSG:4979.
        #[arg(long)]
        gps_crs: Option<String>,
        /// Geoid undulation N in metres (orthometric = ellipsoidal − N) for lat/lon/h GCPs.
        #[arg(long, allow_hyphen_values = true)]
        geoid_offset: Option<f64>,
        /// A GCP farther than this from the consensus pose is an outlier, pixels.
        #[arg(long, default_value_t = 4.0, value_parser = crate::values::positive::<f64>(crate::values::PIXELS))]
        ransac_threshold: f64,
        /// Output camera.json.
        #[arg(long)]
        out: PathBuf,
        /// Also write a report (report.json and a residual plot) into this folder.
        #[arg(long)]
        report: Option<PathBuf>,
    },
    /// Find the target's corners in photos and write views.json.
    ///
    /// Images failing detection are listed with the reason and left out; the command fails
    /// only when fewer than three images remain.
    Detect {
        /// The photos (PNG, JPEG or TIFF; grey or colour; 8 or 16 bit).
        #[arg(required = true)]
        images: Vec<PathBuf>,
        /// Target pattern (only chessboard).
        #[arg(long, default_value = "chessboard")]
        pattern: String,
        /// Inner corners as COLSxROWS, e.g. 8x6.
        #[arg(long, value_parser = parse_inner_corners)]
        inner_corners: [usize; 2],
        /// Side of a square, metres.
        #[arg(long, value_parser = crate::values::positive::<f64>(crate::values::METRES))]
        square_size: f64,
        /// GPS antenna position in the target frame, metres: X,Y,Z.
        #[arg(long, value_parser = parse_triple, allow_hyphen_values = true)]
        antenna_offset: Option<[f64; 3]>,
        /// CSV mapping each image to its antenna position (image,lat,lon,h or image,x,y,z).
        #[arg(long)]
        gps: Option<PathBuf>,
        /// CRS of the GPS positions (default EPSG:4979).
        #[arg(long)]
        gps_crs: Option<String>,
        /// Standard deviation of each GPS coordinate, metres.
        #[arg(long, value_parser = crate::values::positive::<f64>(crate::values::METRES))]
        gps_sigma: Option<f64>,
        /// Output views.json.
        #[arg(long)]
        out: PathBuf,
    },
}

/// Which intrinsic parameters to estimate.
#[derive(Args)]
pub struct ModelArgs {
    /// Keep k3 at 0 (advisable for lenses with mild distortion).
    #[arg(long)]
    fix_k3: bool,
    /// Keep the tangential terms p1, p2 at 0.
    #[arg(long)]
    fix_tangential: bool,
    /// Square pixels: fx = fy.
    #[arg(long)]
    fix_aspect: bool,
    /// Keep the principal point at the image centre.
    #[arg(long)]
    fix_principal_point: bool,
    /// Keep every corner and view, even gross outliers.
    #[arg(long)]
    keep_outliers: bool,
}

impl ModelArgs {
    fn options(&self) -> IntrinsicsOptions {
        IntrinsicsOptions {
            fix_k3: self.fix_k3,
            fix_tangential: self.fix_tangential,
            fix_aspect_ratio: self.fix_aspect,
            fix_principal_point: self.fix_principal_point,
            reject_outliers: !self.keep_outliers,
            ..IntrinsicsOptions::default()
        }
    }
}

/// Where the pose goes and how heights are referenced.
#[derive(Args)]
pub struct PoseArgs {
    /// Projected CRS of the site, e.g. EPSG:2154 or the compound EPSG:2154+5720.
    #[arg(long)]
    crs: String,
    /// Geoid undulation N in metres: orthometric height = ellipsoidal GPS height − N
    /// (about 44–50 m in mainland France). Use it when PROJ has no geoid grid.
    #[arg(long, allow_hyphen_values = true)]
    geoid_offset: Option<f64>,
    /// Standard deviation of each GPS coordinate, metres (overrides views.json).
    #[arg(long, value_parser = crate::values::positive::<f64>(crate::values::METRES))]
    gps_sigma: Option<f64>,
    /// Keep the intrinsics fixed instead of adjusting them jointly with the poses.
    #[arg(long)]
    fixed_intrinsics: bool,
    /// Keep GPS outliers in the solution (they are always flagged).
    #[arg(long)]
    keep_gps_outliers: bool,
}

/// A calibration error of the observations in the views file `path`, naming the file (the
/// calibration itself only knows the views' ids).
fn in_views(path: &Path) -> impl Fn(CalibError) -> Failure + '_ {
    move |e| Failure::usage(format!("views '{}': {e}", path.display()))
}

impl PoseArgs {
    fn options(&self) -> Result<GeorefOptions, Failure> {
        let height = geoid_height(self.geoid_offset)?;
        Ok(GeorefOptions {
            height,
            gps_sigma_m: self.gps_sigma,
            joint: !self.fixed_intrinsics,
            reject_gps_outliers: !self.keep_gps_outliers,
            ..GeorefOptions::new(&self.crs)
        })
    }
}

fn geoid_height(offset: Option<f64>) -> Result<HeightReference, Failure> {
    match offset {
        None => Ok(HeightReference::AsGiven),
        Some(n) if n.is_finite() && n.abs() <= 150.0 => Ok(HeightReference::GeoidOffset(n)),
        Some(n) => Err(Failure::usage(format!(
            "--geoid-offset {n}: a geoid undulation is a finite number of metres within ±150"
        ))),
    }
}

pub fn run(command: CalibrateCommand, ui: &Ui) -> Result<(), Failure> {
    let command_line = crate::invocation();
    match command {
        CalibrateCommand::Intrinsics {
            views,
            out,
            model,
            report,
        } => {
            let observations = ViewsFile::read(&views).map_err(Failure::bad_input)?;
            let bar = ui.step("calibrating intrinsics");
            let intrinsics =
                calibrate_intrinsics(&observations, &model.options()).map_err(in_views(&views))?;
            bar.finish_and_clear();
            print_intrinsics(&intrinsics);
            let inputs = [views.display().to_string()];
            let provenance = Provenance {
                command: &command_line,
                inputs: &inputs,
                intrinsics: IntrinsicsSource::Calibrated,
            };
            let record = record(&provenance, &observations, &intrinsics, None);
            let camera = CameraFile {
                model: intrinsics.model.clone(),
                pose: None,
                extra: calibration_extra(&record),
            };
            write_outputs(
                &camera,
                &out,
                report.as_deref(),
                &record,
                &observations,
                &intrinsics,
                None,
            )
        }
        CalibrateCommand::Georef {
            views,
            camera,
            pose,
            keep_outliers,
            out,
            report,
        } => {
            let observations = ViewsFile::read(&views).map_err(Failure::bad_input)?;
            let mut options = pose.options()?;
            let start = CameraFile::read(&camera).map_err(Failure::bad_input)?;
            if start.model.skew() != 0.0 {
                return Err(Failure::usage(format!(
                    "camera '{}' has a skew of {}; the calibration model has none (skew 0)",
                    camera.display(),
                    start.model.skew()
                )));
            }
            if start.model.image_size() != observations.image_size {
                return Err(Failure::usage(format!(
                    "camera '{}' is for {:?} images but '{}' has {:?} images",
                    camera.display(),
                    start.model.image_size(),
                    views.display(),
                    observations.image_size
                )));
            }
            options.free_intrinsics = Some(free_intrinsics(&start));
            let bar = ui.step("finding the board poses");
            let fixed = IntrinsicsOptions {
                fixed_intrinsics: Some(intrinsic_vector(&start.model)),
                reject_outliers: !keep_outliers,
                ..IntrinsicsOptions::default()
            };
            let intrinsics =
                calibrate_intrinsics(&observations, &fixed).map_err(in_views(&views))?;
            bar.set_message("adjusting the georeferenced pose");
            let georef =
                georeference(&observations, &intrinsics, &options).map_err(in_views(&views))?;
            bar.finish_and_clear();
            print_georef(&georef);
            let inputs = [views.display().to_string(), camera.display().to_string()];
            let provenance = Provenance {
                command: &command_line,
                inputs: &inputs,
                intrinsics: IntrinsicsSource::Given(camera.display().to_string()),
            };
            let record = record(&provenance, &observations, &intrinsics, Some(&georef));
            let mut camera_out = georef.camera.clone();
            // Keep what other tools stored in the input camera, replacing its calibration.
            camera_out.extra = start.extra.clone();
            camera_out.extra.extend(calibration_extra(&record));
            write_outputs(
                &camera_out,
                &out,
                report.as_deref(),
                &record,
                &observations,
                &intrinsics,
                Some(&georef),
            )
        }
        CalibrateCommand::All {
            views,
            model,
            pose,
            out,
            report,
        } => {
            let observations = ViewsFile::read(&views).map_err(Failure::bad_input)?;
            let options = pose.options()?;
            let bar = ui.step("calibrating intrinsics");
            let intrinsics =
                calibrate_intrinsics(&observations, &model.options()).map_err(in_views(&views))?;
            bar.set_message("adjusting the georeferenced pose");
            let georef =
                georeference(&observations, &intrinsics, &options).map_err(in_views(&views))?;
            bar.finish_and_clear();
            print_intrinsics(&intrinsics);
            print_georef(&georef);
            let inputs = [views.display().to_string()];
            let provenance = Provenance {
                command: &command_line,
                inputs: &inputs,
                intrinsics: IntrinsicsSource::Calibrated,
            };
            let record = record(&provenance, &observations, &intrinsics, Some(&georef));
            let mut camera_out = georef.camera.clone();
            camera_out.extra = calibration_extra(&record);
            write_outputs(
                &camera_out,
                &out,
                report.as_deref(),
                &record,
                &observations,
                &intrinsics,
                Some(&georef),
            )
        }
        CalibrateCommand::Pnp {
            gcps,
            camera,
            crs,
            gps_crs,
            geoid_offset,
            ransac_threshold,
            out,
            report,
        } => {
            let height = geoid_height(geoid_offset)?;
            let start = CameraFile::read(&camera).map_err(Failure::bad_input)?;
            let points = read_gcp_csv(&gcps, gps_crs.as_deref(), &crs, height)
                .map_err(Failure::bad_input)?;
            let options = PnpOptions {
                ransac_threshold_px: ransac_threshold,
                ..PnpOptions::default()
            };
            let result =
                resect(&start.model, &points, &crs, &options).map_err(Failure::bad_input)?;
            let pose = result
                .camera
                .pose
                .as_ref()
                .expect("resection yields a pose");
            let c = pose.pose.centre();
            let [yaw, pitch, roll] = pose.pose.yaw_pitch_roll_deg();
            summary!(
                "resection from {} GCPs ({} inliers): RMS {:.3} px ({crs})",
                points.len(),
                result.inliers.iter().filter(|&&i| i).count(),
                result.rms_px
            );
            print_pose(&pose.pose, result.position_std_m, result.ypr_std_deg);
            for ((gcp, inlier), residual) in
                points.iter().zip(&result.inliers).zip(&result.residuals_px)
            {
                if !inlier {
                    summary!("  outlier GCP {}: {residual:.2} px", gcp.id);
                }
            }
            let residuals: Vec<Value> = points
                .iter()
                .zip(&result.inliers)
                .zip(&result.residuals_px)
                .map(|((g, inlier), r)| json!({"id": g.id, "residual_px": r, "inlier": inlier}))
                .collect();
            let record = json!({
                "sitecast_version": env!("CARGO_PKG_VERSION"),
                "command": command_line,
                "inputs": [gcps.display().to_string(), camera.display().to_string()],
                "pnp": {
                    "method": "P3P inside RANSAC, then Levenberg-Marquardt, intrinsics fixed",
                    "rms_px": result.rms_px,
                    "position": [c.x, c.y, c.z],
                    "position_std_m": result.position_std_m,
                    "yaw_pitch_roll_deg": [yaw, pitch, roll],
                    "yaw_pitch_roll_std_deg": result.ypr_std_deg,
                    "gcps": residuals,
                },
            });
            let mut camera_out = result.camera.clone();
            camera_out.extra = start.extra.clone();
            camera_out.extra.extend(calibration_extra(&record));
            if let Some(dir) = &report {
                let bars: Vec<sitecast_plot::Bar> = points
                    .iter()
                    .zip(&result.inliers)
                    .zip(&result.residuals_px)
                    .map(|((g, inlier), r)| sitecast_plot::Bar {
                        label: g.id.clone(),
                        value: *r,
                        flagged: !inlier,
                    })
                    .collect();
                write_pnp_report(dir, &record, &bars)?;
            }
            camera_out.write_json(&out).map_err(Failure::failed)?;
            summary!("wrote {}", out.display());
            Ok(())
        }
        CalibrateCommand::Detect {
            images,
            pattern,
            inner_corners,
            square_size,
            antenna_offset,
            gps,
            gps_crs,
            gps_sigma,
            out,
        } => {
            let target = Target {
                pattern,
                inner_corners,
                square_size,
                antenna_offset,
            };
            let gps_table = gps
                .as_deref()
                .map(GpsTable::read)
                .transpose()
                .map_err(Failure::bad_input)?;
            let bar = ui.step(&format!("detecting the target in {} images", images.len()));
            let detected = detect_in_files(&images, &target, gps_table.as_ref(), true);
            bar.finish_and_clear();
            for failure in &detected.failures {
                warning!("{}: {}", failure.image.display(), failure.reason);
            }
            let found = detected.views.len();
            summary!(
                "target found in {found} of {} images ({} failed)",
                images.len(),
                detected.failures.len()
            );
            if found < MIN_VIEWS {
                return Err(Failure::usage(format!(
                    "the target was found in {found} image(s); calibration needs at least \
                     {MIN_VIEWS} (see the reasons above); nothing written"
                )));
            }
            let folder = out
                .parent()
                .filter(|p| !p.as_os_str().is_empty())
                .unwrap_or(Path::new("."));
            let mut views = detected.views;
            for view in &mut views {
                if let Some(image) = &view.image {
                    view.image = Some(relative_to(Path::new(image), folder));
                }
            }
            let file = ViewsFile {
                image_size: detected.image_size.expect("images were read"),
                target,
                gps_crs: gps_table
                    .as_ref()
                    .map(|_| gps_crs.unwrap_or_else(|| "EPSG:4979".into())),
                camera_position: None,
                gps_sigma_m: gps_sigma,
                views,
            };
            file.validate(&out.display().to_string())
                .map_err(Failure::bad_input)?;
            file.write(&out).map_err(Failure::failed)?;
            summary!("wrote {}", out.display());
            Ok(())
        }
    }
}

/// Which intrinsics the joint adjustment may refine for a given camera: those its own
/// calibration record estimated (σ > 0), or, for a camera calibrated elsewhere, all but the
/// distortion terms it left at exactly 0 (a fixed k3 or tangential term in OpenCV).
fn free_intrinsics(camera: &CameraFile) -> [bool; INTRINSIC_DIM] {
    let recorded = camera
        .extra
        .get("calibration")
        .and_then(|c| c.pointer("/intrinsics/parameters"));
    let values = intrinsic_vector(&camera.model);
    std::array::from_fn(|k| {
        match recorded.and_then(|p| p.pointer(&format!("/{}/std", INTRINSIC_NAMES[k]))) {
            Some(std) => std.as_f64().is_some_and(|s| s > 0.0),
            None => k < 4 || values[k] != 0.0,
        }
    })
}

fn calibration_extra(record: &Value) -> serde_json::Map<String, Value> {
    let mut extra = serde_json::Map::new();
    extra.insert("calibration".into(), record.clone());
    extra
}

fn write_outputs(
    camera: &CameraFile,
    out: &Path,
    report: Option<&Path>,
    record: &Value,
    views: &ViewsFile,
    intrinsics: &IntrinsicsResult,
    georef: Option<&GeorefResult>,
) -> Result<(), Failure> {
    if let Some(dir) = report {
        let files =
            write_report(dir, record, views, intrinsics, georef).map_err(Failure::failed)?;
        for f in files {
            summary!("wrote {}", f.display());
        }
    }
    camera.write_json(out).map_err(Failure::failed)?;
    summary!("wrote {}", out.display());
    Ok(())
}

fn write_pnp_report(
    dir: &Path,
    record: &Value,
    bars: &[sitecast_plot::Bar],
) -> Result<(), Failure> {
    std::fs::create_dir_all(dir).map_err(Failure::failed)?;
    let json_path = dir.join("report.json");
    let text = serde_json::to_string_pretty(record).expect("the record is JSON");
    sitecast_output::write_bytes(&json_path, text.as_bytes()).map_err(Failure::failed)?;
    let png = dir.join("gcp_residuals.png");
    sitecast_plot::bars(
        &png,
        "GCP reprojection residuals (outliers flagged)",
        "residual (px)",
        bars,
        None,
        sitecast_plot::Size::new(1000, 500),
    )
    .map_err(Failure::failed)?;
    summary!("wrote {}\nwrote {}", json_path.display(), png.display());
    Ok(())
}

fn print_intrinsics(r: &IntrinsicsResult) {
    let m = &r.model;
    let s = &r.std_dev;
    let d = m.distortion();
    summary!(
        "intrinsics: RMS {:.4} px over {} corners of {} views ({} views, {} corners rejected)",
        r.rms_px,
        r.residuals.len(),
        r.per_view.iter().filter(|v| v.rejected.is_none()).count(),
        r.per_view.iter().filter(|v| v.rejected.is_some()).count(),
        r.rejected_corners.len()
    );
    summary!(
        "  fx {:.3} ± {:.3}  fy {:.3} ± {:.3}  cx {:.3} ± {:.3}  cy {:.3} ± {:.3} px",
        m.fx(),
        s.fx,
        m.fy(),
        s.fy,
        m.cx(),
        s.cx,
        m.cy(),
        s.cy
    );
    summary!(
        "  k1 {:.6} ± {:.6}  k2 {:.6} ± {:.6}  p1 {:.6} ± {:.6}  p2 {:.6} ± {:.6}  k3 {:.6} ± {:.6}",
        d.k1, s.k1, d.k2, s.k2, d.p1, s.p1, d.p2, s.p2, d.k3, s.k3
    );
    for v in r.per_view.iter().filter(|v| v.rejected.is_some()) {
        summary!(
            "  rejected view {}: {}",
            v.id,
            v.rejected.as_deref().unwrap_or_default()
        );
    }
    for w in &r.warnings {
        warning!("{w}");
    }
}

/// The camera centre and orientation with their standard deviations.
fn print_pose(pose: &Pose, position_std_m: [f64; 3], ypr_std_deg: [f64; 3]) {
    let c = pose.centre();
    let [yaw, pitch, roll] = pose.yaw_pitch_roll_deg();
    let [sx, sy, sz] = position_std_m;
    let [syaw, spitch, sroll] = ypr_std_deg;
    summary!(
        "  position     x {:.3} ± {sx:.3}  y {:.3} ± {sy:.3}  z {:.3} ± {sz:.3} m",
        c.x,
        c.y,
        c.z
    );
    summary!(
        "  orientation  yaw {yaw:.4} ± {syaw:.4}°  pitch {pitch:.4} ± {spitch:.4}°  roll {roll:.4} ± {sroll:.4}°"
    );
}

fn print_georef(g: &GeorefResult) {
    let Some(pose) = &g.camera.pose else { return };
    summary!(
        "georeferenced pose ({}, {}): RMS {:.4} px, variance factor {:.2}",
        pose.crs,
        pose.vertical_reference
            .as_deref()
            .unwrap_or("vertical reference not stated"),
        g.rms_px,
        g.variance_factor
    );
    print_pose(&pose.pose, g.position_std_m, g.ypr_std_deg);
    let max = g
        .antenna_residuals_m
        .iter()
        .map(|a| a.2)
        .fold(0.0, f64::max);
    summary!(
        "  antennas: {} residuals, largest {:.3} m, {} GPS outliers",
        g.antenna_residuals_m.len(),
        max,
        g.antenna_residuals_m.iter().filter(|a| a.3).count()
    );
    for (id, _, norm, outlier) in &g.antenna_residuals_m {
        if *outlier {
            summary!("  GPS outlier {id}: {norm:.3} m");
        }
    }
    if let (Some(r), true) = (g.camera_gps_residual_m, g.camera_position_outlier) {
        let norm = r.iter().map(|c| c * c).sum::<f64>().sqrt();
        summary!("  GPS outlier camera_position: {norm:.3} m");
    }
    for w in &g.warnings {
        warning!("{w}");
    }
}

/// `image` relative to `folder` when it lies inside it, else as an absolute path, so the
/// views.json still finds its images from wherever it is read.
fn relative_to(image: &Path, folder: &Path) -> String {
    let absolute = |p: &Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf());
    let (image_abs, folder_abs) = (absolute(image), absolute(folder));
    image_abs
        .strip_prefix(&folder_abs)
        .map(Path::to_path_buf)
        .unwrap_or(image_abs)
        .display()
        .to_string()
}

fn parse_inner_corners(text: &str) -> Result<[usize; 2], String> {
    let (cols, rows) = text
        .split_once(['x', 'X', '×'])
        .ok_or_else(|| format!("'{text}': expected COLSxROWS, e.g. 8x6"))?;
    let parse = |s: &str| {
        s.trim()
            .parse::<usize>()
            .ok()
            .filter(|&n| n >= 2)
            .ok_or_else(|| format!("'{text}': each count must be an integer ≥ 2"))
    };
    Ok([parse(cols)?, parse(rows)?])
}

fn parse_triple(text: &str) -> Result<[f64; 3], String> {
    let values: Vec<f64> = text
        .split(',')
        .map(|s| s.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("'{text}': {e}"))?;
    match values.as_slice() {
        [x, y, z] if values.iter().all(|v| v.is_finite()) => Ok([*x, *y, *z]),
        _ => Err(format!("'{text}': expected three finite numbers X,Y,Z")),
    }
}
