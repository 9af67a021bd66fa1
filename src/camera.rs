//! `sitecast camera`: inspect and convert camera files.

use std::path::PathBuf;

use clap::Subcommand;
use sitecast_calib::registration::registration_error;
use sitecast_camera::{CameraFile, FileFormat};

use sitecast_camera::number::Compact;

use crate::failure::Failure;
use crate::progress::summary;

#[derive(Subcommand)]
pub enum CameraCommand {
    /// Print a camera file's intrinsics, fields of view and pose.
    Show {
        /// camera.json or OpenCV FileStorage YAML (.yml/.yaml).
        file: PathBuf,
    },
    /// Registration error between two posed cameras, in pixels: where the world points seen
    /// by the first camera's pixels land in the second.
    ///
    /// Points along the first camera's ray through every grid pixel, at each distance, are
    /// projected through the second camera; the RMS and largest pixel offsets are printed per
    /// distance. This is what matters for a camera site: whether the 3D model of the
    /// surroundings lands on the right pixels (an error in cy and one in pitch look alike).
    Compare {
        /// The reference camera (e.g. the previous calibration, or the truth).
        reference: PathBuf,
        /// The camera to judge.
        other: PathBuf,
        /// Distances from the reference camera, metres.
        #[arg(long, value_delimiter = ',', default_value = "50,500,5000")]
        distances: Vec<f64>,
        /// Grid step over the image, pixels.
        #[arg(long, default_value_t = 16.0)]
        step: f64,
    },
    /// Convert between camera.json and OpenCV FileStorage YAML, chosen by the extensions.
    ///
    /// YAML holds only the intrinsics (camera_matrix, distortion_coefficients, image size):
    /// converting a posed camera.json to YAML drops the pose, and the command says so.
    Convert {
        /// Input camera file.
        input: PathBuf,
        /// Output camera file (.json, .yml or .yaml).
        #[arg(long)]
        out: PathBuf,
    },
}

pub fn run(command: CameraCommand) -> Result<(), Failure> {
    match command {
        CameraCommand::Show { file } => {
            let camera = CameraFile::read(&file).map_err(Failure::bad_input)?;
            print!("{}", describe(&camera));
            Ok(())
        }
        CameraCommand::Compare {
            reference,
            other,
            distances,
            step,
        } => {
            if let Some(d) = distances.iter().find(|d| !(d.is_finite() && **d > 0.0)) {
                return Err(Failure::usage(format!(
                    "--distances: {d} is not a positive number of metres"
                )));
            }
            if !(step.is_finite() && step >= 1.0) {
                return Err(Failure::usage(format!(
                    "--step {step}: must be at least 1 pixel"
                )));
            }
            let a = CameraFile::read(&reference).map_err(Failure::bad_input)?;
            let b = CameraFile::read(&other).map_err(Failure::bad_input)?;
            for (file, camera) in [(&reference, &a), (&other, &b)] {
                if camera.pose.is_none() {
                    return Err(Failure::usage(format!(
                        "camera '{}' has no pose: registration needs two posed cameras",
                        file.display()
                    )));
                }
            }
            if let (Some(pa), Some(pb)) = (&a.pose, &b.pose) {
                if pa.crs != pb.crs {
                    return Err(Failure::usage(format!(
                        "the cameras are posed in different CRSs ({} and {})",
                        pa.crs, pb.crs
                    )));
                }
            }
            println!("distance_m,rms_px,max_px,points");
            for s in registration_error(&a, &b, &distances, step) {
                println!(
                    "{},{:.4},{:.4},{}",
                    s.distance_m, s.rms_px, s.max_px, s.points
                );
            }
            Ok(())
        }
        CameraCommand::Convert { input, out } => {
            let camera = CameraFile::read(&input).map_err(Failure::bad_input)?;
            let to_yaml = matches!(FileFormat::of_path(&out), Ok(FileFormat::OpenCvYaml));
            if to_yaml && camera.pose.is_some() {
                tracing::warn!(
                    "OpenCV YAML holds intrinsics only: the pose in '{}' is not written",
                    input.display()
                );
            }
            camera.write(&out).map_err(Failure::failed)?;
            summary!("wrote {}", out.display());
            Ok(())
        }
    }
}

/// A human-readable summary of a camera.
fn describe(camera: &CameraFile) -> String {
    let m = &camera.model;
    let [w, h] = m.image_size();
    let fov = |pixels: u32, f: f64| (2.0 * (0.5 * pixels as f64 / f).atan()).to_degrees();
    let d = m.distortion();
    let n = |v: f64| Compact(v, Some(3));
    // The skew and distortion as stored.
    let k = |v: f64| Compact(v, None);
    let mut s = format!(
        "image        {w} × {h} px\n\
         focal        fx {}  fy {} px (field of view {}° × {}°, undistorted)\n\
         principal    cx {}  cy {} px  skew {}\n\
         distortion   k1 {}  k2 {}  p1 {}  p2 {}  k3 {}\n",
        n(m.fx()),
        n(m.fy()),
        Compact(fov(w, m.fx()), Some(2)),
        Compact(fov(h, m.fy()), Some(2)),
        n(m.cx()),
        n(m.cy()),
        k(m.skew()),
        k(d.k1),
        k(d.k2),
        k(d.p1),
        k(d.p2),
        k(d.k3)
    );
    match &camera.pose {
        Some(geo) => {
            let c = geo.pose.centre();
            let [yaw, pitch, roll] = geo.pose.yaw_pitch_roll_deg();
            s += &format!(
                "pose         {} ({})\n\
                 position     x {:.3}  y {:.3}  z {:.3} m\n\
                 orientation  yaw {yaw:.4}°  pitch {pitch:.4}°  roll {roll:.4}°\n",
                geo.crs,
                geo.vertical_reference
                    .as_deref()
                    .unwrap_or("vertical reference not stated"),
                c.x,
                c.y,
                c.z
            );
        }
        None => s += "pose         none (not georeferenced yet)\n",
    }
    s
}
