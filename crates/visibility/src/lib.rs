//! Sun and clear-sky models for the camera-based visibility meter: where the sun is, how
//! bright the clear sky is in any direction, and which gray-level profiles a Lambertian
//! surface should follow over a day — the materials of § 4.2 and the method of § 4.3 of the
//! reference paper ("Computer Vision for the Remote Sensing of Atmospheric Visibility").
//!
//! - [`sun`]: the sun's azimuth, elevation, zenith angle and hour angle for a site and an
//!   instant, by NREL's Solar Position Algorithm (±0.0003°), with atmospheric refraction;
//!   the CSV rows of `sitecast visibility sun`.
//! - [`sky`]: Perez's sky luminance distribution (eq. 11) with the paper's clear-sky
//!   parameters, Krochmann's clear-sky zenith luminance (eq. 13), absolute luminance of any
//!   sky element (eq. 12), the daily profile of a sky element (Figs. 4–5), and the sky
//!   illuminance of a surface.
//! - [`lambertian_profiles`]: the Lambertian model lit by sun and sky (eqs. 17–20, 23), the
//!   sinusoidal profiles of eqs. 24–26, and Pearson's r (eq. 27).
//! - [`time`]: ISO 8601 times with a UTC offset, and lists of them (image-series indexes).
//! - [`direction`]: directions (azimuth clockwise from north, elevation) and surface normals.
//! - [`series`]: image series — `index.csv` (bad rows reported and skipped) and images
//!   decoded one at a time to luminance (`f32`, or `u16` at half the memory).
//! - [`lambertian`]: the Lambertian confidence map of a series (§ 4.3, Fig. 3) for the
//!   `luminance`, `sky-model`, `sinusoid`, `any-orientation` and `normals` profiles, with
//!   per-image normalisation and clear-sky selection, accumulated in streaming form.
//! - [`raster`]: the depth step's `normals.tif` read back, and the map's PNG preview.
//! - [`prediction`]: before a camera is installed, the expected relative error of the
//!   visibility estimate at each true V and over Table 1's ranges, for a model of its pose
//!   (the relative scatter ρ and noise floor assumed; quadrature, not simulation).
//!
//! The models are pure maths; only [`series`] and [`raster`] read files (results are written
//! by the CLI, atomically). Angles are radians in code and degrees (names ending in `_deg`)
//! where they come from or go to files, as docs/conventions.md says; luminance is in cd/m²,
//! illuminance in lux.
//!
//! ```
//! use sitecast_visibility::{
//!     north_sinusoid, parse_time, pearson_r, sky_luminance_cd_m2, sun_position, Atmosphere,
//!     PerezParameters, Site, SunOptions, PAPER_SKY_ELEMENT,
//! };
//!
//! // NREL's SPA test case: Golden, Colorado, 17 October 2003, 12:30:30 local time (UTC−7).
//! let site = Site::new(39.742476, -105.1786, 1830.14)?;
//! let time = parse_time("2003-10-17T12:30:30-07:00")?;
//! let options = SunOptions {
//!     refraction: Some(Atmosphere::new(820.0, 11.0)?),
//!     delta_t_s: Some(67.0),
//! };
//! let sun = sun_position(&site, &time, &options)?;
//! assert!((sun.zenith_deg() - 50.11162).abs() < 1e-4);
//! assert!((sun.azimuth_deg() - 194.34024).abs() < 1e-4);
//!
//! // The clear sky towards the north, 40° up (the paper's luminance meter), in cd/m².
//! let l = sky_luminance_cd_m2(&PerezParameters::CLEAR_SKY, &sun.direction(), &PAPER_SKY_ELEMENT)
//!     .expect("the sun is up");
//! assert!(l > 500.0 && l < 10_000.0);
//!
//! // A pixel series against the expected profile of eq. 26, over a morning.
//! let times: Vec<_> = (0..6)
//!     .map(|h| parse_time(&format!("2003-10-17T{:02}:00:00-07:00", 8 + h)))
//!     .collect::<Result<_, _>>()?;
//! let expected: Vec<f64> = times
//!     .iter()
//!     .map(|t| sun_position(&site, t, &SunOptions::default()).map(|s| north_sinusoid(&s)))
//!     .collect::<Result<_, _>>()?;
//! let pixels = [61.0, 80.0, 97.0, 106.0, 111.0, 109.0];
//! let r = pearson_r(&pixels, &expected).expect("two varying series");
//! assert!(r > 0.95);
//! # Ok::<(), sitecast_visibility::VisibilityError>(())
//! ```

#![warn(missing_docs)]

pub mod calibration;
pub mod contrast;
pub mod direction;
mod error;
pub mod evaluation;
pub mod fog_light;
pub mod lambertian;
pub mod lambertian_profiles;
pub mod measure;
pub mod model;
pub mod model_file;
mod nnls;
pub mod prediction;
pub mod raster;
pub mod series;
pub mod sky;
pub mod sun;
pub mod time;

pub use direction::{Direction, EquatorialDirection};
pub use error::{Result, TimesLineError, VisibilityError};
pub use lambertian::{
    lambertian_map, ClearSkyMethod, ClearSkyRule, LambertianError, LambertianMap,
    LambertianOptions, LambertianReport, LambertianResult, MeterCheck, MeterCheckReport,
    Normalisation, Profile, SkyLuminance, SkyReference,
};
pub use lambertian_profiles::{
    direct_light_factor, lambertian_gray_level, lambertian_profile, north_sinusoid, pearson_r,
    pearson_r_options, sinusoid_profile, sinusoid_value, CameraAdaptation, IlluminationModel,
    Sinusoid,
};
pub use series::{
    read_luminance, read_luminance_levels, ImageError, IndexColumns, LuminanceImage,
    LuminanceImage16, LuminanceLevels, RowNote, SeriesError, SeriesIndex, SeriesRow,
};
pub use sky::{
    krochmann_zenith_luminance_cd_m2, luminance_relative_to_zenith, perez_relative_luminance,
    sky_element_profile, sky_illuminance_on_surface_lx, sky_luminance_cd_m2, PerezParameters,
    SkyProfileSample, PAPER_SKY_ELEMENT,
};
pub use sun::{
    format_sun_csv_row, sun_position, sun_positions, Atmosphere, Site, SunOptions, SunPosition,
    SUN_CSV_HEADER,
};
pub use time::{format_time, parse_time, parse_times_list};
