//! Synthetic calibration observations: a `views.json` with the answer known.
//!
//! The paper's field protocol (section 5.2): a person carries a chessboard about a metre wide,
//! with a GPS antenna on top, to some 35 places across the camera's view. Each photo gives the
//! board's inner corners and each GPS fix the antenna's position. [`generate_views`] simulates
//! that for a posed camera:
//!
//! * **board poses** relative to the camera. The board is placed on a jittered grid of image
//!   positions whose outer nodes lie on the image border, so the corners cover the whole frame,
//!   borders included (that is what constrains the distortion). Its distance from the camera is
//!   uniform in `distance_m`. It faces the camera and is held upright: its y axis is close to
//!   image down, with an in-plane roll within ±10°. It is tilted about its vertical and
//!   horizontal axes by up to ±45°, and every third view by at least 30° about one of them,
//!   because Zhang's method is ill-conditioned when the views are close to fronto-parallel.
//!   A pose is drawn again if any corner would fall within 1 px of the image border, behind
//!   the camera, or be seen at a grazing angle;
//! * **corners**: the true camera's projection (distortion included) plus Gaussian noise, and
//!   optionally gross outliers, displaced by 5–30 px, in distinct views;
//! * **GPS**: the antenna's true world position plus Gaussian noise on each coordinate, in
//!   the pose's CRS or in EPSG:4979. The camera's own position gets the same noise.
//!
//! Board positions are chosen in the image, not on the terrain: a calibration needs corners all
//! over the frame, whatever the ground under them.
//!
//! The random draws come from four ChaCha8 streams of one seed (poses, corner noise, outliers,
//! GPS). So the same seed always gives the same views, and changing the noise or the number of
//! outliers does not move the boards.
//!
//! ```
//! use sitecast_synth::{generate_views, Site, SiteSize, SiteSpec, ViewsSpec};
//!
//! let site = Site::generate(SiteSpec { seed: 1, size: SiteSize::Small }).unwrap();
//! let spec = ViewsSpec { views: 5, ..ViewsSpec::default() };
//! let set = generate_views(&site.camera, &spec).unwrap();
//! assert_eq!(set.views.views.len(), 5);
//! assert_eq!(set.views.views[0].corners.len(), 48);
//! assert_eq!(set.views.gps_crs.as_deref(), Some("EPSG:2154"));
//! ```

use std::io;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix3, Point2, Point3, Rotation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::ser::Error as _;
use serde::{Serialize, Serializer};
use sitecast_calib::views::{GpsPosition, Target, View, ViewsError, ViewsFile};
use sitecast_camera::{CameraFile, CameraModel, Distortion, GeoPose, Pose};
use sitecast_geo::{Crs, Transformer};
use sitecast_output::ViaPathError;

use crate::board_image::{render_board, BoardImageOptions};
use crate::SynthError;

/// Noise-free corners stay at least this far inside the image border, pixels.
const MARGIN_PX: f64 = 1.0;
/// Placement aims this much further inside than [`MARGIN_PX`], so that what is left of the
/// iterative placement's error cannot push a board on the border over the margin, pixels.
const PLACEMENT_SLACK_PX: f64 = 0.25;
/// Placement steps; the corners' bounding box moves almost rigidly with the aimed pixel, so
/// three or four steps converge to well below a hundredth of a pixel.
const PLACEMENT_STEPS: usize = 8;
/// Largest in-plane roll of the board, degrees: it is held upright.
const MAX_ROLL_DEG: f64 = 10.0;
/// Largest tilt of the board about its vertical or horizontal axis, degrees.
const MAX_TILT_DEG: f64 = 45.0;
/// Smallest tilt of every [`STRONG_TILT_EVERY`]-th view about one of its axes, degrees.
const STRONG_TILT_DEG: f64 = 30.0;
/// One view in this many is strongly tilted.
const STRONG_TILT_EVERY: usize = 3;
/// Largest angle between the board's normal and the line of sight to any corner, degrees: a
/// detector does not find corners seen more obliquely.
const MAX_VIEW_ANGLE_DEG: f64 = 75.0;
/// Range of the outliers' displacement, pixels.
const OUTLIER_PX: (f64, f64) = (5.0, 30.0);
/// Largest corner noise accepted, pixels: beyond it the "corners" no longer locate anything.
const MAX_NOISE_PX: f64 = 10.0;
/// Draws tried before giving up on a board pose, a noisy corner or an outlier.
const MAX_ATTEMPTS: usize = 1000;

/// Random streams of the seed, one per concern.
const POSE_STREAM: u64 = 0;
const NOISE_STREAM: u64 = 1;
const OUTLIER_STREAM: u64 = 2;
const GPS_STREAM: u64 = 3;

/// How the GPS positions are written in `views.json`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GpsFrame {
    /// `{x, y, z}` in the camera pose's CRS (metres); `gps_crs` is that CRS.
    SiteCrs,
    /// `{lat, lon, h}` in EPSG:4979 (degrees, ellipsoidal height in metres), with
    /// h = site z + `geoid_offset_m`. The geoid undulation N turns the site's orthometric
    /// heights into ellipsoidal ones; N ≈ 44.6 m near Trappes. It is added here, not by PROJ,
    /// because no geoid grid is assumed to be installed.
    Geodetic4979 {
        /// Geoid undulation N (ellipsoidal minus orthometric height), metres.
        geoid_offset_m: f64,
    },
}

/// What to simulate.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewsSpec {
    /// Number of board positions (at least 3).
    pub views: usize,
    /// Range of the distance from the camera centre to the board centre, metres (min, max).
    pub distance_m: (f64, f64),
    /// Standard deviation of the corner noise on each image axis, pixels (at most 10).
    pub noise_px: f64,
    /// Standard deviation of each GPS coordinate, metres (> 0).
    pub gps_sigma_m: f64,
    /// Number of corners displaced by 5–30 px, each in a different view (at most `views`).
    pub outliers: usize,
    /// Seed of every random draw.
    pub seed: u64,
    /// The chessboard; its `antenna_offset` is required.
    pub target: Target,
    /// How the GPS positions are written.
    pub gps_crs: GpsFrame,
}

impl Default for ViewsSpec {
    /// The paper's protocol: 35 views at 6–28 m of an 8×6-corner board with 0.15 m squares
    /// and the antenna on a short mast above its top edge; 0.2 px corner noise, 2 cm GPS noise.
    fn default() -> Self {
        ViewsSpec {
            views: 35,
            distance_m: (6.0, 28.0),
            noise_px: 0.2,
            gps_sigma_m: 0.02,
            outliers: 0,
            seed: 1,
            target: Target {
                pattern: "chessboard".to_string(),
                inner_corners: [8, 6],
                square_size: 0.15,
                antenna_offset: Some([0.6, -0.25, -0.05]),
            },
            gps_crs: GpsFrame::SiteCrs,
        }
    }
}

/// Generated observations and the answer.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticViews {
    /// What a calibration reads; views have no `image` until [`write_views`] renders them.
    pub views: ViewsFile,
    /// What the calibration should find.
    pub truth: ViewsTruth,
}

/// The answer behind a [`SyntheticViews`]; serialises to `truth.json` (docs/formats.md).
#[derive(Debug, Clone, PartialEq)]
pub struct ViewsTruth {
    /// The true camera, with its pose.
    pub camera: CameraFile,
    /// `T_cam_board` of each view: maps target-frame points to camera-frame points, metres.
    pub board_to_camera: Vec<Isometry3<f64>>,
    /// Noise-free antenna position of each view in the pose's CRS, metres.
    pub antenna_world: Vec<[f64; 3]>,
    /// Gross outliers as (view index, corner index, displacement `[du, dv]` in pixels); the
    /// corner was moved by the displacement on top of its noise.
    pub outliers: Vec<(usize, usize, [f64; 2])>,
    /// Standard deviation of the corner noise per axis, pixels.
    pub noise_px: f64,
    /// Standard deviation of each GPS coordinate, metres.
    pub gps_sigma_m: f64,
    /// Geoid undulation added to the heights of EPSG:4979 positions, metres; `None` when the
    /// positions are in the site CRS.
    pub geoid_offset_m: Option<f64>,
}

/// Paths of the files [`write_views`] wrote.
#[derive(Debug, Clone, Serialize)]
pub struct ViewsFiles {
    /// The observations.
    pub views: PathBuf,
    /// The answer.
    pub truth: PathBuf,
    /// The rendered photos, in view order (empty without images).
    pub images: Vec<PathBuf>,
}

/// The reference camera of the calibration protocol, for tests and benchmarks: a 1920×1080
/// road-weather camera (≈ 60° horizontal field of view, mild barrel distortion, principal point
/// a few pixels off centre) at the synthetic site's camera pose (Lambert-93, on its mast).
pub fn field_camera() -> CameraFile {
    let model = CameraModel::new(
        [1920, 1080],
        1660.0,
        1662.5,
        968.4,
        536.9,
        0.0,
        Distortion {
            k1: -0.12,
            k2: 0.05,
            p1: 3e-4,
            p2: -2e-4,
            k3: 0.0,
        },
    )
    .expect("the reference camera is valid");
    let [yaw, pitch, roll] = crate::CAMERA_YAW_PITCH_ROLL_DEG;
    let centre = Point3::new(
        crate::SITE_CENTRE[0],
        crate::SITE_CENTRE[1],
        crate::BASE_ALTITUDE_M + crate::MAST_HEIGHT_M,
    );
    CameraFile {
        model,
        pose: Some(GeoPose {
            crs: crate::SITE_CRS.to_string(),
            vertical_reference: Some(crate::VERTICAL_REFERENCE.to_string()),
            pose: Pose::from_yaw_pitch_roll_deg(yaw, pitch, roll, centre),
        }),
        extra: Default::default(),
    }
}

/// Simulates the field protocol for `camera`, which must have a pose; pure computation, no
/// files. The same camera and spec always give the same result.
///
/// # Errors
/// An invalid spec, a camera without pose, a board that cannot be placed in the image at the
/// given distances, or (for [`GpsFrame::Geodetic4979`]) a pose CRS that cannot be transformed
/// to EPSG:4979 or whose transformation already converts heights.
pub fn generate_views(camera: &CameraFile, spec: &ViewsSpec) -> Result<SyntheticViews, SynthError> {
    spec.validate()?;
    let geo = camera.pose.as_ref().ok_or_else(|| {
        invalid(
            "camera.pose",
            "the camera has no pose; synthetic views place the board in the world through \
             the camera's pose: give a camera.json with \"pose\" (e.g. from `sitecast synth site`)"
                .into(),
        )
    })?;
    let antenna_offset = spec.target.antenna_offset.ok_or_else(|| {
        invalid(
            "target.antenna_offset",
            "needed to simulate the GPS positions of the antenna".into(),
        )
    })?;
    let model = &camera.model;
    let (board_to_camera, noise_free): (Vec<_>, Vec<_>) =
        draw_boards(model, spec)?.into_iter().unzip();

    let mut noise_rng = stream(spec.seed, NOISE_STREAM);
    let mut corners = Vec::with_capacity(spec.views);
    for pixels in &noise_free {
        let view: Result<Vec<[f64; 2]>, SynthError> = pixels
            .iter()
            .map(|p| add_corner_noise(p, spec.noise_px, model, &mut noise_rng))
            .collect();
        corners.push(view?);
    }
    let outliers = add_outliers(&mut corners, spec.outliers, model, spec.seed)?;

    let antenna_world: Vec<[f64; 3]> = board_to_camera
        .iter()
        .map(|pose| {
            let in_camera = pose * Point3::from(antenna_offset);
            geo.pose.camera_to_world(&in_camera.coords).coords.into()
        })
        .collect();
    // The camera's own fix goes last, through the same CRS conversion as the antennas'.
    let mut gps_rng = stream(spec.seed, GPS_STREAM);
    let mut measured: Vec<[f64; 3]> = antenna_world
        .iter()
        .map(|p| add_gps_noise(p, spec.gps_sigma_m, &mut gps_rng))
        .collect();
    let centre: [f64; 3] = geo.pose.centre().coords.into();
    measured.push(add_gps_noise(&centre, spec.gps_sigma_m, &mut gps_rng));

    let (gps_crs, mut positions, geoid_offset_m) = match spec.gps_crs {
        GpsFrame::SiteCrs => (
            geo.crs.clone(),
            measured
                .iter()
                .map(|&[x, y, z]| GpsPosition::Projected { x, y, z })
                .collect::<Vec<_>>(),
            None,
        ),
        GpsFrame::Geodetic4979 { geoid_offset_m } => (
            "EPSG:4979".to_string(),
            to_geodetic(&geo.crs, &measured, geoid_offset_m)?,
            Some(geoid_offset_m),
        ),
    };
    let camera_position = positions.pop();

    let views = corners
        .into_iter()
        .zip(positions)
        .enumerate()
        .map(|(i, (corners, antenna))| View {
            id: view_id(i),
            image: None,
            antenna: Some(antenna),
            corners,
        })
        .collect();
    Ok(SyntheticViews {
        views: ViewsFile {
            image_size: model.image_size(),
            target: spec.target.clone(),
            gps_crs: Some(gps_crs),
            camera_position,
            gps_sigma_m: Some(spec.gps_sigma_m),
            views,
        },
        truth: ViewsTruth {
            camera: camera.clone(),
            board_to_camera,
            antenna_world,
            outliers,
            noise_px: spec.noise_px,
            gps_sigma_m: spec.gps_sigma_m,
            geoid_offset_m,
        },
    })
}

/// Writes `views.json`, `truth.json` and, with `images`, one rendered photo per view
/// (`img_0001.png`, ... named in `views.json`) into `dir` (created if missing). Every photo is
/// rendered with the same `images` options, so the background is the same in all of them, as
/// for a fixed camera. `command` is recorded in `truth.json`. Every file is written to a
/// temporary name and renamed; the photos come first so that `views.json` never names a missing
/// one.
pub fn write_views(
    set: &SyntheticViews,
    dir: &Path,
    images: Option<&BoardImageOptions>,
    command: &str,
) -> Result<ViewsFiles, SynthError> {
    std::fs::create_dir_all(dir).map_err(|source| SynthError::CreateDir {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut views = set.views.clone();
    let mut image_paths = Vec::new();
    if let Some(options) = images {
        for (view, pose) in views.views.iter_mut().zip(&set.truth.board_to_camera) {
            let name = format!("{}.png", view.id);
            let path = dir.join(&name);
            let photo = render_board(&set.truth.camera.model, pose, &views.target, options);
            sitecast_output::write_via_path(&path, |tmp| photo.save(tmp)).map_err(|e| {
                SynthError::Write {
                    path: path.clone(),
                    source: match e {
                        ViaPathError::Io(e) => e,
                        ViaPathError::Writer(e) => io::Error::other(e),
                    },
                }
            })?;
            view.image = Some(name);
            image_paths.push(path);
        }
    }

    let files = ViewsFiles {
        views: dir.join("views.json"),
        truth: dir.join("truth.json"),
        images: image_paths,
    };
    views.write(&files.views).map_err(|e| SynthError::Write {
        path: files.views.clone(),
        source: match e {
            ViewsError::Write { source, .. } => source,
            other => io::Error::other(other),
        },
    })?;
    let truth = TruthFile {
        generator: command,
        truth: &set.truth,
    };
    crate::site::write_json(&files.truth, &truth)?;
    Ok(files)
}

/// A board pose `T_cam_board` and the board's noise-free corners, pixels.
type PlacedBoard = (Isometry3<f64>, Vec<Point2<f64>>);

/// Each view's placed board, in view order.
fn draw_boards(model: &CameraModel, spec: &ViewsSpec) -> Result<Vec<PlacedBoard>, SynthError> {
    let [width, height] = model.image_size();
    let object = spec.target.object_points();
    let [cols, rows] = spec.target.inner_corners;
    let board_centre = Point3::new(
        0.5 * (cols - 1) as f64 * spec.target.square_size,
        0.5 * (rows - 1) as f64 * spec.target.square_size,
        0.0,
    );
    let outline = printed_outline(&spec.target);
    let mut rng = stream(spec.seed, POSE_STREAM);
    let (d_min, d_max) = spec.distance_m;
    let mut boards = Vec::with_capacity(spec.views);
    for (i, fraction) in grid_fractions(spec.views, [width, height], &mut rng)
        .into_iter()
        .enumerate()
    {
        let strong = i % STRONG_TILT_EVERY == 0;
        let board = (0..MAX_ATTEMPTS)
            .find_map(|_| {
                let tilt = draw_tilt(&mut rng, strong);
                let distance = rng.random_range(d_min..=d_max);
                place_board(
                    model,
                    &object,
                    &outline,
                    &board_centre,
                    fraction,
                    distance,
                    &tilt,
                )
            })
            .ok_or_else(|| {
                invalid(
                    "distance_m",
                    format!(
                        "cannot fit the {cols}×{rows}-corner board of {} m squares inside the \
                         {width}×{height} image at {d_min}–{d_max} m in {MAX_ATTEMPTS} tries; \
                         use larger distances or a smaller target",
                        spec.target.square_size
                    ),
                )
            })?;
        boards.push(board);
    }
    Ok(boards)
}

impl ViewsSpec {
    /// Checks the numbers where they enter, so that generation may assume them.
    fn validate(&self) -> Result<(), SynthError> {
        if self.views < sitecast_calib::views::MIN_VIEWS {
            return Err(invalid(
                "views",
                format!(
                    "{} view(s) asked for; a calibration needs at least {}",
                    self.views,
                    sitecast_calib::views::MIN_VIEWS
                ),
            ));
        }
        let (d_min, d_max) = self.distance_m;
        if !(d_min.is_finite() && d_max.is_finite() && 0.0 < d_min && d_min <= d_max) {
            return Err(invalid(
                "distance_m",
                format!("({d_min}, {d_max}) is not a range of distances 0 < min ≤ max in metres"),
            ));
        }
        if !(self.noise_px.is_finite() && (0.0..=MAX_NOISE_PX).contains(&self.noise_px)) {
            return Err(invalid(
                "noise_px",
                format!(
                    "the corner noise must be a standard deviation from 0 to {MAX_NOISE_PX} px, \
                     got {}",
                    self.noise_px
                ),
            ));
        }
        if !(self.gps_sigma_m.is_finite() && self.gps_sigma_m > 0.0) {
            return Err(invalid(
                "gps_sigma_m",
                format!(
                    "the GPS noise must be a positive standard deviation in metres (views.json \
                     requires it), got {}",
                    self.gps_sigma_m
                ),
            ));
        }
        if self.outliers > self.views {
            return Err(invalid(
                "outliers",
                format!(
                    "{} outliers asked for, but each goes to a different view and there are {}",
                    self.outliers, self.views
                ),
            ));
        }
        if let GpsFrame::Geodetic4979 { geoid_offset_m } = self.gps_crs {
            if !geoid_offset_m.is_finite() {
                return Err(invalid(
                    "geoid_offset_m",
                    format!("must be a finite height in metres, got {geoid_offset_m}"),
                ));
            }
        }
        let t = &self.target;
        let [cols, rows] = t.inner_corners;
        if t.pattern != "chessboard" || cols < 2 || rows < 2 {
            return Err(invalid(
                "target",
                format!(
                    "needs a \"chessboard\" with at least 2×2 inner corners, got \"{}\" with \
                     {cols}×{rows}",
                    t.pattern
                ),
            ));
        }
        if !(t.square_size.is_finite() && t.square_size > 0.0) {
            return Err(invalid(
                "target.square_size",
                format!("must be a positive length in metres, got {}", t.square_size),
            ));
        }
        if t.antenna_offset
            .is_some_and(|o| o.iter().any(|v| !v.is_finite()))
        {
            return Err(invalid("target.antenna_offset", "must be finite".into()));
        }
        Ok(())
    }
}

/// An unusable spec or camera.
fn invalid(item: &str, reason: String) -> SynthError {
    SynthError::InvalidSpec {
        item: item.to_string(),
        reason,
    }
}

/// Identifier of view `index` (0-based): `img_0001`, `img_0002`, ...
fn view_id(index: usize) -> String {
    format!("img_{:04}", index + 1)
}

fn stream(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

/// Where each view's board goes, as fractions of the room the image leaves around it
/// (0 = touching the left or top margin, 1 = the right or bottom one).
///
/// A grid with the image's aspect ratio and at most `views` nodes, plus random positions for
/// the views left over. Outer nodes stay on their border (jittered only along it) so that the
/// corners always reach every edge of the image; inner nodes move anywhere within their cell.
fn grid_fractions(views: usize, image_size: [u32; 2], rng: &mut ChaCha8Rng) -> Vec<[f64; 2]> {
    let aspect = image_size[1] as f64 / image_size[0] as f64;
    let rows = ((views as f64 * aspect).sqrt().round() as usize).clamp(1, views);
    let cols = views / rows;
    let mut along = |i: usize, n: usize| -> f64 {
        if n == 1 {
            return rng.random::<f64>();
        }
        let node = i as f64 / (n - 1) as f64;
        if i == 0 || i == n - 1 {
            node
        } else {
            node + (rng.random::<f64>() - 0.5) / (n - 1) as f64
        }
    };
    let mut fractions = Vec::with_capacity(views);
    for r in 0..rows {
        for c in 0..cols {
            let x = along(c, cols);
            let y = along(r, rows);
            fractions.push([x, y]);
        }
    }
    while fractions.len() < views {
        fractions.push([rng.random::<f64>(), rng.random::<f64>()]);
    }
    fractions
}

/// The board's orientation relative to a frame facing the camera (see [`facing`]): an
/// in-plane roll within ±[`MAX_ROLL_DEG`], then tilts about that frame's vertical (y) and
/// horizontal (x) axes within ±[`MAX_TILT_DEG`]; with `strong`, one of the tilts is at least
/// [`STRONG_TILT_DEG`].
fn draw_tilt(rng: &mut ChaCha8Rng, strong: bool) -> Rotation3<f64> {
    let max = MAX_TILT_DEG.to_radians();
    let mut about_vertical = rng.random_range(-max..=max);
    let mut about_horizontal = rng.random_range(-max..=max);
    if strong {
        let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
        let tilt = sign * rng.random_range(STRONG_TILT_DEG.to_radians()..=max);
        if rng.random::<bool>() {
            about_vertical = tilt;
        } else {
            about_horizontal = tilt;
        }
    }
    let roll = rng.random_range(-MAX_ROLL_DEG.to_radians()..=MAX_ROLL_DEG.to_radians());
    // The tilt about the horizontal axis comes last, in the facing frame: it keeps the board's
    // y axis (before the roll) in the plane of image down and the line of sight, so the board
    // still looks upright in the image whatever the tilt about the vertical.
    Rotation3::from_axis_angle(&Vector3::x_axis(), about_horizontal)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), about_vertical)
        * Rotation3::from_axis_angle(&Vector3::z_axis(), roll)
}

/// Board frame facing the camera along the unit ray `los`, in camera coordinates: z along the
/// ray (the target frame's z = x × y points away from the camera when the board is seen from
/// the front), x perpendicular to image down, y completing it (≈ image down).
fn facing(los: &Vector3<f64>) -> Rotation3<f64> {
    let x = Vector3::y().cross(los).normalize();
    let y = los.cross(&x);
    Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, *los]))
}

/// The edge of the printed board (its outer squares and the white margin, two squares beyond
/// the inner corners on every side, as `board_image` draws it), eight points per side so that
/// its curved image under distortion is bounded too. A photo whose board is cut by the image
/// border is one no detector can use, so the whole printed board must stay inside the image.
fn printed_outline(target: &Target) -> Vec<Point3<f64>> {
    let [cols, rows] = target.inner_corners;
    let s = target.square_size;
    let (x0, x1) = (-2.0 * s, (cols as f64 + 1.0) * s);
    let (y0, y1) = (-2.0 * s, (rows as f64 + 1.0) * s);
    (0..8)
        .flat_map(|i| {
            let t = i as f64 / 8.0;
            [
                Point3::new(x0 + t * (x1 - x0), y0, 0.0),
                Point3::new(x1, y0 + t * (y1 - y0), 0.0),
                Point3::new(x1 - t * (x1 - x0), y1, 0.0),
                Point3::new(x0, y1 - t * (y1 - y0), 0.0),
            ]
        })
        .collect()
}

/// Places the board, oriented by `tilt` relative to the line of sight to its centre, with its
/// centre `distance` metres from the camera, so that the bounding box of its projected printed
/// outline sits at `fraction` of the room the image leaves around it. Returns its pose `T_cam_board`
/// and its noise-free corners, or `None` if the board does not fit inside the margins, a
/// corner is behind the camera or outside the lens model, or a corner is seen too obliquely.
fn place_board(
    model: &CameraModel,
    object: &[Point3<f64>],
    outline: &[Point3<f64>],
    centre: &Point3<f64>,
    fraction: [f64; 2],
    distance: f64,
    tilt: &Rotation3<f64>,
) -> Option<PlacedBoard> {
    let size = [model.width() as f64, model.height() as f64];
    let pose_towards = |aim: &Point2<f64>| -> Option<(PlacedBoard, Vec<Point2<f64>>)> {
        let los = model.unproject(aim).ok()?.into_inner();
        let rotation = facing(&los) * tilt;
        let translation = los * distance - rotation * centre.coords;
        let pose = Isometry3::from_parts(
            translation.into(),
            UnitQuaternion::from_rotation_matrix(&rotation),
        );
        let pixels = object
            .iter()
            .map(|p| model.project(&(pose * p).coords))
            .collect::<Option<Vec<_>>>()?;
        let extent = outline
            .iter()
            .map(|p| model.project(&(pose * p).coords))
            .collect::<Option<Vec<_>>>()?;
        Some(((pose, pixels), extent))
    };
    // Aim the board centre at the fraction of the image, then move the aim until the box is
    // where the fraction wants it.
    let mut aim = Point2::new(fraction[0] * size[0] - 0.5, fraction[1] * size[1] - 0.5);
    let (mut placed, mut extent) = pose_towards(&aim)?;
    for _ in 0..PLACEMENT_STEPS {
        let (lo, hi) = bounding_box(&extent);
        let mut step = [0.0; 2];
        for k in 0..2 {
            let first = -0.5 + MARGIN_PX + PLACEMENT_SLACK_PX;
            let last = size[k] - 0.5 - MARGIN_PX - PLACEMENT_SLACK_PX - (hi[k] - lo[k]);
            if last < first {
                return None;
            }
            step[k] = first + fraction[k] * (last - first) - lo[k];
        }
        if step[0].abs().max(step[1].abs()) < 1e-3 {
            break;
        }
        aim += nalgebra::Vector2::from(step);
        (placed, extent) = pose_towards(&aim)?;
    }
    let (lo, hi) = bounding_box(&extent);
    let inside = (0..2).all(|k| lo[k] >= -0.5 + MARGIN_PX && hi[k] <= size[k] - 0.5 - MARGIN_PX);
    (inside && seen_from_the_front(&placed.0, object)).then_some(placed)
}

/// Whether every corner is seen from the board's front side within [`MAX_VIEW_ANGLE_DEG`] of
/// its normal (which points away from the camera).
fn seen_from_the_front(pose: &Isometry3<f64>, object: &[Point3<f64>]) -> bool {
    let normal = pose.rotation * Vector3::z();
    let min_cos = MAX_VIEW_ANGLE_DEG.to_radians().cos();
    object.iter().all(|p| {
        let sight = (pose * p).coords;
        normal.dot(&sight) > min_cos * sight.norm()
    })
}

fn bounding_box(pixels: &[Point2<f64>]) -> ([f64; 2], [f64; 2]) {
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for p in pixels {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (lo, hi)
}

/// Whether a reported corner lies in the image area [−0.5, w − 0.5] × [−0.5, h − 0.5].
fn in_image(c: [f64; 2], model: &CameraModel) -> bool {
    let size = [model.width() as f64, model.height() as f64];
    (0..2).all(|k| (-0.5..=size[k] - 0.5).contains(&c[k]))
}

/// A noise-free corner plus Gaussian noise of `sigma` pixels per axis. A detector cannot
/// report a corner outside the image, so noise that would take it there is drawn again (this
/// only happens within a few sigma of the border).
fn add_corner_noise(
    p: &Point2<f64>,
    sigma: f64,
    model: &CameraModel,
    rng: &mut ChaCha8Rng,
) -> Result<[f64; 2], SynthError> {
    (0..MAX_ATTEMPTS)
        .map(|_| {
            let du: f64 = rng.sample(StandardNormal);
            let dv: f64 = rng.sample(StandardNormal);
            [p.x + sigma * du, p.y + sigma * dv]
        })
        .find(|&c| in_image(c, model))
        .ok_or_else(|| {
            invalid(
                "noise_px",
                format!("{sigma} px of noise keeps pushing corners out of the image"),
            )
        })
}

/// Displaces one random corner in each of `count` distinct random views by 5–30 px in a random
/// direction, keeping it in the image. Returns (view, corner, displacement), sorted by view.
fn add_outliers(
    corners: &mut [Vec<[f64; 2]>],
    count: usize,
    model: &CameraModel,
    seed: u64,
) -> Result<Vec<(usize, usize, [f64; 2])>, SynthError> {
    let mut rng = stream(seed, OUTLIER_STREAM);
    let mut chosen = rand::seq::index::sample(&mut rng, corners.len(), count).into_vec();
    chosen.sort_unstable();
    let mut outliers = Vec::with_capacity(count);
    for view in chosen {
        let corner = rng.random_range(0..corners[view].len());
        let c = corners[view][corner];
        let displacement = (0..MAX_ATTEMPTS)
            .map(|_| {
                let angle = rng.random_range(0.0..std::f64::consts::TAU);
                let length = rng.random_range(OUTLIER_PX.0..=OUTLIER_PX.1);
                [length * angle.cos(), length * angle.sin()]
            })
            .find(|d| in_image([c[0] + d[0], c[1] + d[1]], model))
            .ok_or_else(|| {
                invalid(
                    "outliers",
                    format!(
                        "the image is too small to displace a corner by {}–{} px inside it",
                        OUTLIER_PX.0, OUTLIER_PX.1
                    ),
                )
            })?;
        corners[view][corner] = [c[0] + displacement[0], c[1] + displacement[1]];
        outliers.push((view, corner, displacement));
    }
    Ok(outliers)
}

fn add_gps_noise(p: &[f64; 3], sigma: f64, rng: &mut ChaCha8Rng) -> [f64; 3] {
    p.map(|v| v + sigma * rng.sample::<f64, _>(StandardNormal))
}

/// Site-CRS positions as EPSG:4979 latitude, longitude and ellipsoidal height: PROJ converts
/// the horizontal coordinates and passes z through; `geoid_offset_m` turns it into an
/// ellipsoidal height.
fn to_geodetic(
    site_crs: &str,
    points: &[[f64; 3]],
    geoid_offset_m: f64,
) -> Result<Vec<GpsPosition>, SynthError> {
    let transformer = Transformer::new(&Crs::from_user_input(site_crs)?, &Crs::wgs84_3d())?;
    let mut geodetic = points.to_vec();
    transformer.transform_points(&mut geodetic)?;
    // With a vertical datum and its geoid grid, PROJ would already have converted the heights
    // and adding the offset would count the geoid twice.
    if (geodetic[0][2] - points[0][2]).abs() > 1e-6 {
        return Err(invalid(
            "gps_crs",
            format!(
                "PROJ converts the heights of {site_crs} to ellipsoidal ones itself; write the \
                 GPS positions in the site CRS instead"
            ),
        ));
    }
    Ok(geodetic
        .into_iter()
        .map(|[lon, lat, z]| GpsPosition::Geodetic {
            lat,
            lon,
            h: z + geoid_offset_m,
        })
        .collect())
}

/// `truth.json`: the command, then the truth.
#[derive(Serialize)]
struct TruthFile<'a> {
    generator: &'a str,
    #[serde(flatten)]
    truth: &'a ViewsTruth,
}

impl Serialize for ViewsTruth {
    /// The camera as camera.json's object, each view's pose as rotation rows and translation.
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        #[derive(Serialize)]
        struct Truth<'a> {
            camera: serde_json::Value,
            noise_px: f64,
            gps_sigma_m: f64,
            #[serde(skip_serializing_if = "Option::is_none")]
            geoid_offset_m: Option<f64>,
            views: Vec<ViewTruth>,
            outliers: Vec<Outlier<'a>>,
        }
        #[derive(Serialize)]
        struct ViewTruth {
            id: String,
            board_to_camera: BoardPose,
            antenna_world: [f64; 3],
        }
        #[derive(Serialize)]
        struct BoardPose {
            rotation: [[f64; 3]; 3],
            translation: [f64; 3],
        }
        #[derive(Serialize)]
        struct Outlier<'a> {
            view: String,
            corner: usize,
            displacement_px: &'a [f64; 2],
        }
        let camera =
            serde_json::from_str(&self.camera.to_json_string()).map_err(S::Error::custom)?;
        let views = self
            .board_to_camera
            .iter()
            .zip(&self.antenna_world)
            .enumerate()
            .map(|(i, (pose, antenna))| {
                let r = pose.rotation.to_rotation_matrix();
                ViewTruth {
                    id: view_id(i),
                    board_to_camera: BoardPose {
                        rotation: std::array::from_fn(|row| {
                            std::array::from_fn(|col| r[(row, col)])
                        }),
                        translation: pose.translation.vector.into(),
                    },
                    antenna_world: *antenna,
                }
            })
            .collect();
        let outliers = self
            .outliers
            .iter()
            .map(|(view, corner, displacement)| Outlier {
                view: view_id(*view),
                corner: *corner,
                displacement_px: displacement,
            })
            .collect();
        Truth {
            camera,
            noise_px: self.noise_px,
            gps_sigma_m: self.gps_sigma_m,
            geoid_offset_m: self.geoid_offset_m,
            views,
            outliers,
        }
        .serialize(serializer)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Site, SiteSize, SiteSpec};

    fn camera() -> CameraFile {
        Site::generate(SiteSpec {
            seed: 1,
            size: SiteSize::Small,
        })
        .unwrap()
        .camera
    }

    fn spec(seed: u64) -> ViewsSpec {
        ViewsSpec {
            seed,
            ..ViewsSpec::default()
        }
    }

    fn noise_free(set: &SyntheticViews, view: usize) -> Vec<Point2<f64>> {
        let pose = &set.truth.board_to_camera[view];
        set.views
            .target
            .object_points()
            .iter()
            .map(|p| set.truth.camera.model.project(&(pose * p).coords).unwrap())
            .collect()
    }

    /// The board centre in the camera frame, metres.
    fn centre_in_camera(set: &SyntheticViews, view: usize) -> Vector3<f64> {
        let [cols, rows] = set.views.target.inner_corners;
        let s = set.views.target.square_size;
        let centre = Point3::new(
            0.5 * (cols - 1) as f64 * s,
            0.5 * (rows - 1) as f64 * s,
            0.0,
        );
        (set.truth.board_to_camera[view] * centre).coords
    }

    /// Angle between the board normal and the line of sight to the board centre, degrees.
    fn tilt_deg(set: &SyntheticViews, view: usize) -> f64 {
        let normal = set.truth.board_to_camera[view].rotation * Vector3::z();
        normal.angle(&centre_in_camera(set, view)).to_degrees()
    }

    fn rms(values: impl Iterator<Item = f64>) -> f64 {
        let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v * v, n + 1));
        (sum / n as f64).sqrt()
    }

    #[test]
    fn the_same_seed_gives_the_same_views() {
        let camera = camera();
        let a = generate_views(&camera, &spec(7)).unwrap();
        assert_eq!(a, generate_views(&camera, &spec(7)).unwrap());
        assert_ne!(a.views, generate_views(&camera, &spec(8)).unwrap().views);
        // Noise and outliers have streams of their own: the boards stay where they were.
        let noisier = ViewsSpec {
            noise_px: 1.0,
            outliers: 4,
            ..spec(7)
        };
        let b = generate_views(&camera, &noisier).unwrap();
        assert_eq!(a.truth.board_to_camera, b.truth.board_to_camera);
        assert_eq!(a.truth.antenna_world, b.truth.antenna_world);
    }

    #[test]
    fn the_views_are_valid_and_the_corners_inside_the_image() {
        let camera = camera();
        for seed in 1..4 {
            let set = generate_views(
                &camera,
                &ViewsSpec {
                    outliers: 6,
                    ..spec(seed)
                },
            )
            .unwrap();
            set.views.validate("synthetic").unwrap();
            assert!(set.views.all_views_have_antennas());
            let [w, h] = set.views.image_size;
            for view in 0..set.views.views.len() {
                for p in noise_free(&set, view) {
                    assert!(p.x >= 0.5 && p.x <= w as f64 - 1.5, "{p}");
                    assert!(p.y >= 0.5 && p.y <= h as f64 - 1.5, "{p}");
                }
                let pose = &set.truth.board_to_camera[view];
                let distance = centre_in_camera(&set, view).norm();
                assert!((6.0..=28.0).contains(&distance), "{distance}");
                // Upright: the board's y axis, as seen in the image at the board centre, points
                // down the image within the roll plus what perspective adds.
                let centre = centre_in_camera(&set, view);
                let below = centre + 0.1 * (pose.rotation * Vector3::y());
                let model = &set.truth.camera.model;
                let down = model.project(&below).unwrap() - model.project(&centre).unwrap();
                let lean_deg = down.x.atan2(down.y).to_degrees();
                assert!(lean_deg.abs() < 20.0, "{lean_deg}");
            }
        }
    }

    #[test]
    fn the_corners_cover_the_image_and_the_boards_are_tilted() {
        let camera = camera();
        for seed in 1..4 {
            let set = generate_views(&camera, &spec(seed)).unwrap();
            let [w, h] = set.views.image_size;
            let all: Vec<[f64; 2]> = set
                .views
                .views
                .iter()
                .flat_map(|v| v.corners.iter().copied())
                .collect();
            let (lo, hi) = bounding_box(
                &all.iter()
                    .map(|c| Point2::new(c[0], c[1]))
                    .collect::<Vec<_>>(),
            );
            assert!(hi[0] - lo[0] >= 0.9 * w as f64, "{lo:?} {hi:?}");
            assert!(hi[1] - lo[1] >= 0.9 * h as f64, "{lo:?} {hi:?}");
            let tilted = (0..set.views.views.len())
                .filter(|&v| tilt_deg(&set, v) >= 30.0)
                .count();
            assert!(tilted >= 5, "{tilted} views tilted by 30° or more");
            let max_tilt = (0..set.views.views.len())
                .map(|v| tilt_deg(&set, v))
                .fold(0.0, f64::max);
            assert!(max_tilt <= 61.0, "{max_tilt}");
        }
    }

    #[test]
    fn corner_noise_has_the_asked_standard_deviation() {
        let camera = camera();
        for noise_px in [0.2, 1.0] {
            let set = generate_views(
                &camera,
                &ViewsSpec {
                    noise_px,
                    outliers: 5,
                    ..spec(2)
                },
            )
            .unwrap();
            assert_eq!(set.views.views.len(), 35);
            let residuals = (0..35).flat_map(|v| {
                let clean = noise_free(&set, v);
                let set = &set;
                (0..clean.len())
                    .filter(move |&k| !set.truth.outliers.iter().any(|o| o.0 == v && o.1 == k))
                    .flat_map(move |k| {
                        let c = set.views.views[v].corners[k];
                        [c[0] - clean[k].x, c[1] - clean[k].y]
                    })
            });
            let rms = rms(residuals);
            assert!((rms / noise_px - 1.0).abs() < 0.1, "{rms} for {noise_px}");
        }
        let exact = generate_views(
            &camera,
            &ViewsSpec {
                noise_px: 0.0,
                ..spec(2)
            },
        )
        .unwrap();
        let clean = noise_free(&exact, 3);
        assert_eq!(exact.views.views[3].corners[10], [clean[10].x, clean[10].y]);
    }

    #[test]
    fn outliers_are_recorded_in_distinct_views() {
        let camera = camera();
        let set = generate_views(
            &camera,
            &ViewsSpec {
                outliers: 8,
                ..spec(4)
            },
        )
        .unwrap();
        let outliers = &set.truth.outliers;
        assert_eq!(outliers.len(), 8);
        assert!(outliers.windows(2).all(|w| w[0].0 < w[1].0), "{outliers:?}");
        for &(view, corner, d) in outliers {
            let length = (d[0] * d[0] + d[1] * d[1]).sqrt();
            assert!((5.0..=30.0).contains(&length), "{length}");
            let clean = noise_free(&set, view)[corner];
            let c = set.views.views[view].corners[corner];
            // What is left after the displacement is the ordinary noise.
            let rest = ((c[0] - d[0] - clean.x).powi(2) + (c[1] - d[1] - clean.y).powi(2)).sqrt();
            assert!(rest < 2.0, "{rest}");
        }
    }

    #[test]
    fn gps_noise_has_the_asked_standard_deviation() {
        let camera = camera();
        let set = generate_views(
            &camera,
            &ViewsSpec {
                views: 300,
                ..spec(5)
            },
        )
        .unwrap();
        let errors = set
            .views
            .views
            .iter()
            .zip(&set.truth.antenna_world)
            .flat_map(|(v, truth)| {
                let measured = v.antenna.unwrap().gis_order();
                (0..3).map(move |k| measured[k] - truth[k])
            });
        let rms = rms(errors);
        assert!((rms / 0.02 - 1.0).abs() < 0.1, "{rms}");
        assert_eq!(set.views.gps_sigma_m, Some(0.02));

        // The antenna is where the board pose and the camera pose put it.
        let geo = camera.pose.as_ref().unwrap();
        let offset = Point3::from(set.views.target.antenna_offset.unwrap());
        let world = geo
            .pose
            .camera_to_world(&(set.truth.board_to_camera[0] * offset).coords);
        assert!((Vector3::from(set.truth.antenna_world[0]) - world.coords).norm() < 1e-9);
        let camera_error = Vector3::from(set.views.camera_position.unwrap().gis_order())
            - geo.pose.centre().coords;
        assert!(camera_error.norm() < 0.02 * 5.0, "{camera_error}");
    }

    #[test]
    fn geodetic_positions_transform_back_to_the_site_crs() {
        let camera = camera();
        let site = generate_views(&camera, &spec(6)).unwrap();
        let geodetic_spec = ViewsSpec {
            gps_crs: GpsFrame::Geodetic4979 {
                geoid_offset_m: 44.6,
            },
            ..spec(6)
        };
        let geodetic = generate_views(&camera, &geodetic_spec).unwrap();
        assert_eq!(geodetic.views.gps_crs.as_deref(), Some("EPSG:4979"));
        assert_eq!(geodetic.truth.geoid_offset_m, Some(44.6));
        let back = Transformer::new(
            &Crs::wgs84_3d(),
            &Crs::from_user_input(crate::SITE_CRS).unwrap(),
        )
        .unwrap();
        let pairs = site
            .views
            .views
            .iter()
            .map(|v| (v.antenna.unwrap(), geodetic_position(&geodetic, &v.id)))
            .chain([(
                site.views.camera_position.unwrap(),
                geodetic.views.camera_position.unwrap(),
            )]);
        for (projected, geodetic) in pairs {
            let GpsPosition::Geodetic { lat, lon, h } = geodetic else {
                panic!("{geodetic:?} is not geodetic");
            };
            assert!(
                (48.0..49.5).contains(&lat) && (1.5..2.5).contains(&lon),
                "{lat} {lon}"
            );
            let [x, y, z] = back.transform_point([lon, lat, h]).unwrap();
            let [px, py, pz] = projected.gis_order();
            assert!(
                (x - px).abs() < 1e-3 && (y - py).abs() < 1e-3,
                "{x} {y} vs {px} {py}"
            );
            assert!((z - 44.6 - pz).abs() < 1e-3, "{z} vs {pz}");
        }
    }

    fn geodetic_position(set: &SyntheticViews, id: &str) -> GpsPosition {
        set.views
            .views
            .iter()
            .find(|v| v.id == id)
            .unwrap()
            .antenna
            .unwrap()
    }

    #[test]
    fn bad_specs_and_cameras_without_pose_are_refused() {
        let camera = camera();
        let cases = [
            (
                ViewsSpec {
                    views: 2,
                    ..spec(1)
                },
                "views",
            ),
            (
                ViewsSpec {
                    noise_px: -0.1,
                    ..spec(1)
                },
                "noise_px",
            ),
            (
                ViewsSpec {
                    noise_px: f64::NAN,
                    ..spec(1)
                },
                "noise_px",
            ),
            (
                ViewsSpec {
                    gps_sigma_m: 0.0,
                    ..spec(1)
                },
                "gps_sigma_m",
            ),
            (
                ViewsSpec {
                    distance_m: (10.0, 5.0),
                    ..spec(1)
                },
                "distance_m",
            ),
            (
                ViewsSpec {
                    distance_m: (0.0, 5.0),
                    ..spec(1)
                },
                "distance_m",
            ),
            // A 1 m board cannot fit a 1280×720 image at 20 cm.
            (
                ViewsSpec {
                    distance_m: (0.2, 0.2),
                    ..spec(1)
                },
                "distance_m",
            ),
            (
                ViewsSpec {
                    outliers: 36,
                    ..spec(1)
                },
                "outliers",
            ),
        ];
        for (spec, item) in cases {
            let err = generate_views(&camera, &spec).unwrap_err().to_string();
            assert!(err.contains(item), "{err}");
        }
        let mut no_pose = camera.clone();
        no_pose.pose = None;
        let err = generate_views(&no_pose, &spec(1)).unwrap_err().to_string();
        assert!(err.contains("camera.pose"), "{err}");
    }

    #[test]
    fn written_files_read_back() {
        let set = generate_views(
            &camera(),
            &ViewsSpec {
                views: 4,
                outliers: 1,
                ..spec(3)
            },
        )
        .unwrap();
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("views");
        let options = BoardImageOptions::default();
        let files = write_views(&set, &out, Some(&options), "test").unwrap();
        let read = ViewsFile::read(&files.views).unwrap();
        assert_eq!(read.views.len(), 4);
        assert_eq!(read.views[0].image.as_deref(), Some("img_0001.png"));
        assert_eq!(read.views[0].corners, set.views.views[0].corners);
        assert_eq!(files.images.len(), 4);
        let photo = image::open(&files.images[3]).unwrap();
        assert_eq!((photo.width(), photo.height()), (1280, 720));

        let truth: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&files.truth).unwrap()).unwrap();
        assert_eq!(truth["generator"], "test");
        assert_eq!(truth["views"].as_array().unwrap().len(), 4);
        assert_eq!(
            truth["outliers"][0]["view"],
            view_id(set.truth.outliers[0].0)
        );
        let camera = CameraFile::from_json_str(&truth["camera"].to_string(), "truth").unwrap();
        assert_eq!(camera, set.truth.camera);
        let t = &truth["views"][2]["board_to_camera"]["translation"];
        let expected = set.truth.board_to_camera[2].translation.vector;
        assert_eq!(t[2].as_f64().unwrap(), expected.z);

        // Without images, no photo and no image names.
        let bare = dir.path().join("bare");
        let files = write_views(&set, &bare, None, "test").unwrap();
        assert!(files.images.is_empty());
        assert!(ViewsFile::read(&files.views).unwrap().views[0]
            .image
            .is_none());
        assert_eq!(std::fs::read_dir(&bare).unwrap().count(), 2);
    }
}
