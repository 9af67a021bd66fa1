//! The synthetic terrain: an analytic height field around the camera.
//!
//! Heights are a smooth, deterministic function of the local east/north offset from the site
//! centre (metres), so tests know the true height anywhere, not only at DTM samples. The field is
//! built from features a real site has and a mesher must handle:
//!
//! - a flat area around the camera (the camera's own platform, buildings on level ground);
//! - a few Gaussian hills in the field of view (occluders and distant ridges);
//! - a valley running roughly east–west north of the camera (terrain hidden behind a crest);
//! - a planar slope in the west (buildings on sloping ground);
//! - fractal roughness of a metre or so (so a TIN cannot be trivially small).
//!
//! Nodata holes (a pond, a strip of missing survey) are not part of the height function; the
//! rasteriser in [`crate::site`] punches them out with [`TerrainModel::is_hole`].

use noise::{Fbm, MultiFractal, NoiseFn, Perlin};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Mean altitude of the site in metres (orthometric, like a national DTM).
pub const BASE_ALTITUDE_M: f64 = 160.0;

/// Radius in metres of the flat platform around the camera.
pub const FLAT_RADIUS_M: f64 = 250.0;

#[derive(Debug, Clone)]
struct Hill {
    east: f64,
    north: f64,
    height: f64,
    sigma: f64,
}

/// A circular nodata hole in the DTM.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hole {
    /// Centre east offset from the site centre, metres.
    pub east: f64,
    /// Centre north offset from the site centre, metres.
    pub north: f64,
    /// Radius, metres.
    pub radius: f64,
}

/// The seeded analytic terrain of a synthetic site.
pub struct TerrainModel {
    hills: Vec<Hill>,
    holes: Vec<Hole>,
    valley_north: f64,
    valley_depth: f64,
    valley_width: f64,
    slope_per_m: f64,
    roughness: Fbm<Perlin>,
    roughness_amplitude: f64,
}

impl TerrainModel {
    /// Builds the terrain of a site whose DTM covers `half_extent` metres around the centre.
    ///
    /// Features are placed at fractions of the extent, so a larger site has the same shapes
    /// spread further; the seed jitters their positions and sizes and drives the roughness.
    pub fn new(seed: u64, half_extent: f64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut jitter = |scale: f64| scale * (rng.random::<f64>() * 2.0 - 1.0);
        let e = half_extent;
        // (east, north, height, sigma) as fractions of the extent, then jittered.
        let hill_layout = [
            (0.30, 0.70, 70.0, 0.18),
            (-0.35, 0.80, 45.0, 0.15),
            (0.65, 0.35, 35.0, 0.10),
            (-0.20, -0.60, 55.0, 0.20),
        ];
        let hills = hill_layout
            .iter()
            .map(|&(x, y, h, s)| Hill {
                east: (x + jitter(0.04)) * e,
                north: (y + jitter(0.04)) * e,
                height: h * (1.0 + jitter(0.15)),
                sigma: s * e * (1.0 + jitter(0.1)),
            })
            .collect();
        let holes = vec![
            // A pond north-west of the camera, in view.
            Hole {
                east: (-0.12 + jitter(0.02)) * e,
                north: (0.30 + jitter(0.02)) * e,
                radius: 0.03 * e,
            },
            // Missing survey south-east, behind the camera.
            Hole {
                east: (0.55 + jitter(0.02)) * e,
                north: (-0.55 + jitter(0.02)) * e,
                radius: 0.06 * e,
            },
        ];
        let roughness = Fbm::<Perlin>::new(seed as u32)
            .set_octaves(5)
            .set_frequency(1.0 / 180.0)
            .set_persistence(0.5);
        TerrainModel {
            hills,
            holes,
            valley_north: (0.45 + jitter(0.03)) * e,
            valley_depth: 22.0 * (1.0 + jitter(0.1)),
            valley_width: 0.08 * e,
            slope_per_m: 0.04 * (1.0 + jitter(0.2)),
            roughness,
            roughness_amplitude: 1.2,
        }
    }

    /// Height in metres at `east`, `north` metres from the site centre.
    pub fn height(&self, east: f64, north: f64) -> f64 {
        let hills: f64 = self
            .hills
            .iter()
            .map(|h| {
                let d2 = (east - h.east).powi(2) + (north - h.north).powi(2);
                h.height * (-d2 / (2.0 * h.sigma * h.sigma)).exp()
            })
            .sum();
        // The valley meanders gently so it is not aligned with the raster grid.
        let axis = self.valley_north + 0.05 * self.valley_width * (east / self.valley_width).sin();
        let valley = -self.valley_depth * (-((north - axis) / self.valley_width).powi(2)).exp();
        // The slope rises towards the west of the camera; a softplus ramp starts it without a
        // crease (a crease would be a line of DTM cells no TIN could simplify).
        let ramp_width = 150.0;
        let x = (-east - FLAT_RADIUS_M) / ramp_width;
        let softplus = if x > 30.0 { x } else { x.exp().ln_1p() };
        let slope = self.slope_per_m * ramp_width * softplus;
        let rough = self.roughness_amplitude * self.roughness.get([east, north]);
        let relief = hills + valley + slope + rough;
        // Blend to a level platform around the camera with a smooth step, so the camera and the
        // nearest buildings stand on flat ground.
        let r = (east * east + north * north).sqrt();
        let t = ((r - FLAT_RADIUS_M) / FLAT_RADIUS_M).clamp(0.0, 1.0);
        let blend = t * t * (3.0 - 2.0 * t);
        BASE_ALTITUDE_M + blend * relief
    }

    /// Whether the point lies in one of the DTM's nodata holes.
    pub fn is_hole(&self, east: f64, north: f64) -> bool {
        self.holes
            .iter()
            .any(|h| (east - h.east).powi(2) + (north - h.north).powi(2) < h.radius * h.radius)
    }

    /// The nodata holes.
    pub fn holes(&self) -> &[Hole] {
        &self.holes
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_gives_same_terrain_and_other_seeds_differ() {
        let a = TerrainModel::new(7, 2000.0);
        let b = TerrainModel::new(7, 2000.0);
        let c = TerrainModel::new(8, 2000.0);
        let p = (612.5, 1333.0);
        assert_eq!(a.height(p.0, p.1).to_bits(), b.height(p.0, p.1).to_bits());
        assert_ne!(a.height(p.0, p.1), c.height(p.0, p.1));
    }

    #[test]
    fn platform_around_camera_is_flat() {
        let t = TerrainModel::new(1, 2000.0);
        for &(e, n) in &[(0.0, 0.0), (100.0, -200.0), (-240.0, 10.0)] {
            assert_eq!(t.height(e, n), BASE_ALTITUDE_M);
        }
    }

    #[test]
    fn relief_has_hills_and_a_valley() {
        let t = TerrainModel::new(1, 2000.0);
        let mut lo = f64::INFINITY;
        let mut hi = f64::NEG_INFINITY;
        for i in -40..=40 {
            for j in -40..=40 {
                let h = t.height(i as f64 * 50.0, j as f64 * 50.0);
                lo = lo.min(h);
                hi = hi.max(h);
            }
        }
        assert!(hi - BASE_ALTITUDE_M > 40.0, "highest hill only {hi}");
        assert!(BASE_ALTITUDE_M - lo > 10.0, "deepest valley only {lo}");
    }

    #[test]
    fn holes_are_away_from_the_camera() {
        let t = TerrainModel::new(3, 2000.0);
        assert!(!t.is_hole(0.0, 0.0));
        for h in t.holes() {
            assert!(h.east.hypot(h.north) > 2.0 * FLAT_RADIUS_M);
            assert!(t.is_hole(h.east, h.north));
        }
    }
}
