//! The light fog leaves, against the clear sky's (issue 14, point 5): how much a clear frame's
//! contrast of a surface must be scaled to be its contrast in fog, so that a fog-free
//! calibration on clear-sky images does not take direct sunlight — which fog removes — for the
//! scene's contrast.
//!
//! A Lambertian surface of albedo ρ under illuminance E has luminance ρE/π; the descriptor
//! divides by the sky at the horizon, A∞ (eq. 5), so a contrast Δρ reads Δρ · E/(π L_h), L_h
//! the horizon sky's luminance. Two lights:
//! - **clear sky**: E = E_dn max(0, n·s) + E_sky(n) + ρ_g E_h (1 − n_z)/2 — the sun's direct
//!   normal illuminance E_dn (IES clear-sky model, [`direct_normal_illuminance_lx`]), the
//!   Perez/Krochmann sky over the surface's half-space (eqs. 11–13,
//!   [`crate::sky::sky_illuminance_on_surface_lx`]), and the ground's reflection (albedo
//!   [`GROUND_ALBEDO`], lit by the horizontal illuminance E_h); L_h the mean Perez luminance
//!   of the camera's own sky pixels;
//! - **fog**: a uniform sky of the fog's luminance L, which is also the horizon's (A∞ in fog),
//!   so E/(π L) = (1 + n_z)/2 + ρ_g (1 − n_z)/2 whatever the fog's brightness.
//!
//! The ratio of the two, [`ClearLight::fog_over_clear`], multiplies a clear frame's contrast
//! of the surface (its square, the energy). Cast shadows are not modelled: a surface facing
//! the sun but shaded by another is taken as sunlit.

use crate::direction::Direction;
use crate::sky::{sky_illuminance_with_grid, sky_luminance_cd_m2, PerezParameters};

/// The ground's albedo for the light it reflects onto tilted surfaces (grass, asphalt, soil:
/// 0.1–0.3).
pub const GROUND_ALBEDO: f64 = 0.2;

/// The direct normal illuminance of the sun under a clear sky, lux: the IES model
/// 127.5 klx · e^(−0.21 / sin h) (IES Lighting Handbook; the extraterrestrial 127.5 klx
/// attenuated by the clear atmosphere along the air mass 1 / sin h); 0 with the sun down.
pub fn direct_normal_illuminance_lx(sun_elevation_rad: f64) -> f64 {
    if sun_elevation_rad <= 0.0 {
        return 0.0;
    }
    127_500.0 * (-0.21 / sun_elevation_rad.sin()).exp()
}

/// Steps of the normals table: elevation from −90° to 90°, azimuth from the sun's 0° to 180°.
const ELEVATION_STEPS: usize = 19;
const AZIMUTH_STEPS: usize = 13;

/// The clear sky's light at one instant, for any surface normal.
#[derive(Debug, Clone)]
pub struct ClearLight {
    sun: [f64; 3],
    sun_azimuth_rad: f64,
    /// E_dn, lux.
    direct_lx: f64,
    /// E_h, lux.
    horizontal_lx: f64,
    /// π L_h, lux.
    pi_horizon: f64,
    /// E_sky by normal elevation and azimuth from the sun (row-major), lux.
    sky: Vec<f64>,
}

impl ClearLight {
    /// The clear sky (Perez parameters `perez`) with the sun at `sun`, seen by a camera whose
    /// sky pixels look along `sky_directions` (the horizon sky A∞ is measured on); `None`
    /// with the sun down or no sky direction above the horizon.
    pub fn new(
        perez: &PerezParameters,
        sun: &Direction,
        sky_directions: &[Direction],
    ) -> Option<ClearLight> {
        if sun.elevation_rad <= 0.0 {
            return None;
        }
        let seen: Vec<f64> = sky_directions
            .iter()
            .filter_map(|d| sky_luminance_cd_m2(perez, sun, d))
            .collect();
        if seen.is_empty() {
            return None;
        }
        let horizon = seen.iter().sum::<f64>() / seen.len() as f64;
        // 1.5° × 5° integration: the table's cells are 10° × 15° apart, the sky smooth.
        let sky_on = |n: &Direction| sky_illuminance_with_grid(perez, sun, n, 60, 72);
        let mut sky = Vec::with_capacity(ELEVATION_STEPS * AZIMUTH_STEPS);
        for i in 0..ELEVATION_STEPS {
            let elevation = -90.0 + 180.0 * i as f64 / (ELEVATION_STEPS - 1) as f64;
            for j in 0..AZIMUTH_STEPS {
                let relative = 180.0 * j as f64 / (AZIMUTH_STEPS - 1) as f64;
                let n = Direction::from_deg(sun.azimuth_deg() + relative, elevation);
                sky.push(sky_on(&n).unwrap_or(0.0));
            }
        }
        let direct_lx = direct_normal_illuminance_lx(sun.elevation_rad);
        let up = (ELEVATION_STEPS - 1) * AZIMUTH_STEPS;
        Some(ClearLight {
            sun: sun.to_enu(),
            sun_azimuth_rad: sun.azimuth_rad,
            direct_lx,
            horizontal_lx: direct_lx * sun.elevation_rad.sin() + sky[up],
            pi_horizon: std::f64::consts::PI * horizon,
            sky,
        })
    }

    /// E_sky on a surface of unit normal `n` (east, north, up), lux: the table interpolated
    /// bilinearly in the normal's elevation and its azimuth from the sun's.
    fn sky_lx(&self, n: [f64; 3]) -> f64 {
        let elevation = n[2].clamp(-1.0, 1.0).asin().to_degrees();
        let azimuth = n[0].atan2(n[1]);
        let mut relative = (azimuth - self.sun_azimuth_rad)
            .to_degrees()
            .rem_euclid(360.0);
        if relative > 180.0 {
            relative = 360.0 - relative;
        }
        let fi = ((elevation + 90.0) / 180.0 * (ELEVATION_STEPS - 1) as f64)
            .clamp(0.0, (ELEVATION_STEPS - 1) as f64);
        let fj =
            (relative / 180.0 * (AZIMUTH_STEPS - 1) as f64).clamp(0.0, (AZIMUTH_STEPS - 1) as f64);
        let (i, j) = (
            (fi as usize).min(ELEVATION_STEPS - 2),
            (fj as usize).min(AZIMUTH_STEPS - 2),
        );
        let (u, v) = (fi - i as f64, fj - j as f64);
        let at = |a: usize, b: usize| self.sky[a * AZIMUTH_STEPS + b];
        (1.0 - u) * ((1.0 - v) * at(i, j) + v * at(i, j + 1))
            + u * ((1.0 - v) * at(i + 1, j) + v * at(i + 1, j + 1))
    }

    /// The direct-light factor max(0, n·s) of a surface of unit normal `n` (east, north, up):
    /// the cosine of the sun's incidence on it, 0 facing away.
    pub fn direct_factor(&self, n: [f64; 3]) -> f64 {
        (n[0] * self.sun[0] + n[1] * self.sun[1] + n[2] * self.sun[2]).max(0.0)
    }

    /// E/(π L_h) of a surface of unit normal `n` (east, north, up) under this clear sky.
    pub fn clear_over_horizon(&self, n: [f64; 3]) -> f64 {
        let direct = self.direct_lx * self.direct_factor(n);
        let ground = GROUND_ALBEDO * self.horizontal_lx * (1.0 - n[2]) / 2.0;
        (direct + self.sky_lx(n) + ground) / self.pi_horizon
    }

    /// The factor that turns this clear sky's contrast of a surface of unit normal `n` into
    /// its contrast in fog light (module documentation).
    pub fn fog_over_clear(&self, n: [f64; 3]) -> f64 {
        fog_over_horizon(n) / self.clear_over_horizon(n)
    }
}

/// E/(π L) of a surface of unit normal `n` (east, north, up) in fog: a uniform sky of the
/// fog's luminance L over its half-space, and the ground lit by it.
pub fn fog_over_horizon(n: [f64; 3]) -> f64 {
    (1.0 + n[2]) / 2.0 + GROUND_ALBEDO * (1.0 - n[2]) / 2.0
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sky of uniform luminance (every Perez coefficient 0).
    const UNIFORM: PerezParameters = PerezParameters {
        a: 0.0,
        b: 0.0,
        c: 0.0,
        d: 0.0,
        e: 0.0,
    };

    #[test]
    fn under_a_uniform_sky_and_without_sun_the_light_is_fog_light() {
        let sun = Direction::from_deg(135.0, 40.0);
        let horizon = [
            Direction::from_deg(10.0, 2.0),
            Direction::from_deg(80.0, 5.0),
        ];
        let light = ClearLight::new(&UNIFORM, &sun, &horizon).unwrap();
        // A surface facing away from the sun sees only the uniform sky and the ground: the
        // same light as in fog, up to the ground's share (lit by the sun too).
        for (az, el) in [(315.0, 0.0), (315.0, 45.0), (300.0, -30.0)] {
            let n = Direction::from_deg(az, el).to_enu();
            let sky_only = light.sky_lx(n) / light.pi_horizon;
            let expected = (1.0 + n[2]) / 2.0;
            assert!(
                (sky_only - expected).abs() < 0.01,
                "{az} {el}: {sky_only} vs {expected}"
            );
        }
        // Facing the sun, the direct light adds E_dn cos i.
        let n = sun.to_enu();
        let direct = direct_normal_illuminance_lx(sun.elevation_rad) / light.pi_horizon;
        let with_sun = light.clear_over_horizon(n) - light.sky_lx(n) / light.pi_horizon;
        let ground = GROUND_ALBEDO * light.horizontal_lx * (1.0 - n[2]) / 2.0 / light.pi_horizon;
        assert!((with_sun - direct - ground).abs() < 1e-9 * direct);
        assert!(light.fog_over_clear(n) < light.fog_over_clear([-n[0], -n[1], n[2]]));
    }

    #[test]
    fn the_direct_light_follows_the_air_mass_and_vanishes_at_night() {
        assert_eq!(direct_normal_illuminance_lx(-0.01), 0.0);
        let zenith = direct_normal_illuminance_lx(std::f64::consts::FRAC_PI_2);
        assert!((zenith - 127_500.0 * (-0.21f64).exp()).abs() < 1e-6);
        assert!(direct_normal_illuminance_lx(0.1) < 0.2 * zenith);
        let night = Direction::from_deg(0.0, -5.0);
        assert!(ClearLight::new(&PerezParameters::CLEAR_SKY, &night, &[night]).is_none());
    }

    #[test]
    fn the_table_matches_the_sky_integral_between_its_nodes() {
        let sun = Direction::from_deg(200.0, 35.0);
        let p = PerezParameters::CLEAR_SKY;
        let light = ClearLight::new(&p, &sun, &[Direction::from_deg(180.0, 3.0)]).unwrap();
        for (az, el) in [(227.0, 13.0), (20.0, 0.0), (310.0, 61.0), (140.0, -17.0)] {
            let n = Direction::from_deg(az, el);
            let exact = sky_illuminance_with_grid(&p, &sun, &n, 90, 360).unwrap();
            let table = light.sky_lx(n.to_enu());
            assert!(
                (table / exact - 1.0).abs() < 0.03,
                "{az} {el}: {table} vs {exact}"
            );
        }
    }
}
