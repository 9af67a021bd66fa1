//! Ellipsoids and geodetic ↔ ECEF ↔ local ENU conversions (pure Rust, no GDAL).
//!
//! * Geodetic coordinates: latitude and longitude in **degrees** (`_deg`),
//!   ellipsoidal height `h` in metres above the ellipsoid.
//! * ECEF (Earth-centred, Earth-fixed): metres, x towards (lat 0, lon 0),
//!   y towards (lat 0, lon 90°E), z towards the north pole.
//! * ENU (east, north, up): metres in the plane tangent to the ellipsoid at
//!   an origin, `up` along the ellipsoid normal.
//!
//! [`ecef_to_geodetic`] uses Vermeille's closed form (J. Geodesy 2004/2011),
//! exact to well below 0.1 mm for every point farther than ~50 km from the
//! Earth's centre (all of −10 km … 100 km heights, poles included), with an
//! iterative fallback for the degenerate region near the centre.
//!
//! The functions are pure mathematics: NaN in gives NaN out; validate data
//! where it enters (see [`crate::crs::Bounds2::new`] and friends).

use nalgebra::{Matrix3, Vector3};

/// A reference ellipsoid given by its semi-major axis `a` (m) and flattening `f`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ellipsoid {
    /// Semi-major axis, metres.
    pub a: f64,
    /// Flattening `(a - b) / a`, dimensionless.
    pub f: f64,
}

impl Ellipsoid {
    /// WGS 84 (a = 6 378 137 m, 1/f = 298.257223563).
    pub const WGS84: Ellipsoid = Ellipsoid {
        a: 6_378_137.0,
        f: 1.0 / 298.257_223_563,
    };
    /// GRS 80 (a = 6 378 137 m, 1/f = 298.257222101), used by RGF93 / Lambert-93.
    pub const GRS80: Ellipsoid = Ellipsoid {
        a: 6_378_137.0,
        f: 1.0 / 298.257_222_101,
    };

    /// Semi-minor axis `b = a (1 - f)`, metres.
    pub fn b(&self) -> f64 {
        self.a * (1.0 - self.f)
    }

    /// First eccentricity squared `e² = f (2 - f)`.
    pub fn e2(&self) -> f64 {
        self.f * (2.0 - self.f)
    }

    /// Prime-vertical radius of curvature `N(φ) = a / sqrt(1 - e² sin²φ)`, metres (`lat` in radians).
    pub fn prime_vertical_radius(&self, lat: f64) -> f64 {
        let s = lat.sin();
        self.a / (1.0 - self.e2() * s * s).sqrt()
    }

    /// Meridional radius of curvature `M(φ) = a (1 - e²) / (1 - e² sin²φ)^(3/2)`, metres (`lat` in radians).
    pub fn meridian_radius(&self, lat: f64) -> f64 {
        let s = lat.sin();
        let w = 1.0 - self.e2() * s * s;
        self.a * (1.0 - self.e2()) / (w * w.sqrt())
    }
}

/// Geodetic coordinates: latitude/longitude in degrees, ellipsoidal height in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geodetic {
    /// Geodetic latitude, degrees, positive north.
    pub lat_deg: f64,
    /// Longitude, degrees, positive east.
    pub lon_deg: f64,
    /// Ellipsoidal height, metres (not orthometric).
    pub h: f64,
}

impl Geodetic {
    /// Convenience constructor.
    pub fn new(lat_deg: f64, lon_deg: f64, h: f64) -> Self {
        Geodetic {
            lat_deg,
            lon_deg,
            h,
        }
    }
}

/// Geodetic → ECEF (metres).
pub fn geodetic_to_ecef(g: &Geodetic, ell: &Ellipsoid) -> Vector3<f64> {
    let lat = g.lat_deg.to_radians();
    let lon = g.lon_deg.to_radians();
    let n = ell.prime_vertical_radius(lat);
    let (slat, clat) = lat.sin_cos();
    let (slon, clon) = lon.sin_cos();
    Vector3::new(
        (n + g.h) * clat * clon,
        (n + g.h) * clat * slon,
        (n * (1.0 - ell.e2()) + g.h) * slat,
    )
}

/// ECEF (metres) → geodetic. Longitude in (−180°, 180°]; on the polar axis
/// the longitude is 0.
pub fn ecef_to_geodetic(p: &Vector3<f64>, ell: &Ellipsoid) -> Geodetic {
    let (x, y, z) = (p.x, p.y, p.z);
    let a = ell.a;
    let e2 = ell.e2();
    let e4 = e2 * e2;
    let rho2 = x * x + y * y;
    let rho = rho2.sqrt();
    let lon = if rho == 0.0 { 0.0 } else { y.atan2(x) };

    // Vermeille (2004), valid outside the evolute (which lies within
    // ~a·e² ≈ 43 km of the centre).
    let pp = rho2 / (a * a);
    let q = (1.0 - e2) / (a * a) * z * z;
    let r = (pp + q - e4) / 6.0;
    if r > 0.0 {
        let s = e4 * pp * q / (4.0 * r * r * r);
        let t = (1.0 + s + (s * (2.0 + s)).sqrt()).cbrt();
        let u = r * (1.0 + t + 1.0 / t);
        let v = (u * u + e4 * q).sqrt();
        let w = e2 * (u + v - q) / (2.0 * v);
        let k = (u + v + w * w).sqrt() - w;
        let d = k * rho / (k + e2);
        let dz = (d * d + z * z).sqrt();
        let lat = 2.0 * z.atan2(d + dz);
        let h = (k + e2 - 1.0) / k * dz;
        if lat.is_finite() && h.is_finite() {
            return Geodetic {
                lat_deg: lat.to_degrees(),
                lon_deg: lon.to_degrees(),
                h,
            };
        }
    }
    ecef_to_geodetic_iterative(rho, z, lon, ell)
}

/// Fixed-point iteration on the latitude; used only near the Earth's centre
/// (and for non-finite input, which stays NaN).
fn ecef_to_geodetic_iterative(rho: f64, z: f64, lon: f64, ell: &Ellipsoid) -> Geodetic {
    let e2 = ell.e2();
    let mut lat = z.atan2(rho * (1.0 - e2));
    for _ in 0..50 {
        let n = ell.prime_vertical_radius(lat);
        let next = (z + e2 * n * lat.sin()).atan2(rho);
        if (next - lat).abs() < 1e-15 {
            lat = next;
            break;
        }
        lat = next;
    }
    let n = ell.prime_vertical_radius(lat);
    let (s, c) = lat.sin_cos();
    // Height along the normal, well conditioned at every latitude.
    let h = rho * c + z * s - ell.a * ell.a / n;
    Geodetic {
        lat_deg: lat.to_degrees(),
        lon_deg: lon.to_degrees(),
        h,
    }
}

/// Rotation from ECEF axes to ENU axes at latitude/longitude (radians).
pub fn ecef_to_enu_rotation(lat: f64, lon: f64) -> Matrix3<f64> {
    let (sp, cp) = lat.sin_cos();
    let (sl, cl) = lon.sin_cos();
    Matrix3::new(
        -sl,
        cl,
        0.0, //
        -sp * cl,
        -sp * sl,
        cp, //
        cp * cl,
        cp * sl,
        sp,
    )
}

/// A local east-north-up frame tangent to the ellipsoid at an origin.
#[derive(Debug, Clone, PartialEq)]
pub struct EnuFrame {
    origin: Geodetic,
    ellipsoid: Ellipsoid,
    ecef_origin: Vector3<f64>,
    rot_ecef_to_enu: Matrix3<f64>,
}

impl EnuFrame {
    /// Frame at `origin` on ellipsoid `ell`.
    pub fn new(origin: Geodetic, ell: Ellipsoid) -> Self {
        let ecef_origin = geodetic_to_ecef(&origin, &ell);
        let rot = ecef_to_enu_rotation(origin.lat_deg.to_radians(), origin.lon_deg.to_radians());
        EnuFrame {
            origin,
            ellipsoid: ell,
            ecef_origin,
            rot_ecef_to_enu: rot,
        }
    }

    /// The origin.
    pub fn origin(&self) -> &Geodetic {
        &self.origin
    }

    /// The ellipsoid.
    pub fn ellipsoid(&self) -> &Ellipsoid {
        &self.ellipsoid
    }

    /// The origin in ECEF, metres.
    pub fn ecef_origin(&self) -> &Vector3<f64> {
        &self.ecef_origin
    }

    /// Rotation matrix taking ECEF vectors to ENU vectors.
    pub fn rotation_ecef_to_enu(&self) -> &Matrix3<f64> {
        &self.rot_ecef_to_enu
    }

    /// ECEF point (m) → ENU (m).
    pub fn ecef_to_enu(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rot_ecef_to_enu * (p - self.ecef_origin)
    }

    /// ENU (m) → ECEF point (m).
    pub fn enu_to_ecef(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rot_ecef_to_enu.transpose() * p + self.ecef_origin
    }

    /// Geodetic → ENU (m).
    pub fn geodetic_to_enu(&self, g: &Geodetic) -> Vector3<f64> {
        self.ecef_to_enu(&geodetic_to_ecef(g, &self.ellipsoid))
    }

    /// ENU (m) → geodetic.
    pub fn enu_to_geodetic(&self, p: &Vector3<f64>) -> Geodetic {
        ecef_to_geodetic(&self.enu_to_ecef(p), &self.ellipsoid)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;

    #[test]
    fn ecef_known_values() {
        let ell = Ellipsoid::WGS84;
        let p = geodetic_to_ecef(&Geodetic::new(0.0, 0.0, 0.0), &ell);
        assert_abs_diff_eq!(p, Vector3::new(6_378_137.0, 0.0, 0.0), epsilon = 1e-9);
        let p = geodetic_to_ecef(&Geodetic::new(0.0, 90.0, 10.0), &ell);
        assert_abs_diff_eq!(p, Vector3::new(0.0, 6_378_147.0, 0.0), epsilon = 1e-8);
        let p = geodetic_to_ecef(&Geodetic::new(90.0, 0.0, 0.0), &ell);
        assert_abs_diff_eq!(p, Vector3::new(0.0, 0.0, ell.b()), epsilon = 1e-8);
        let p = geodetic_to_ecef(&Geodetic::new(-90.0, 0.0, 100.0), &ell);
        assert_abs_diff_eq!(p.z, -(ell.b() + 100.0), epsilon = 1e-8);
        assert_abs_diff_eq!(ell.b(), 6_356_752.314_245, epsilon = 1e-6);
        assert_abs_diff_eq!(Ellipsoid::GRS80.b(), 6_356_752.314_140, epsilon = 1e-6);
    }

    /// Geodetic → ECEF → geodetic over the whole domain, measured in metres
    /// along the surface.
    #[test]
    fn ecef_round_trip_everywhere() {
        let ell = Ellipsoid::GRS80;
        let lats = [
            -90.0, -89.999, -60.0, -1e-9, 0.0, 12.3, 45.0, 46.5, 89.9, 89.9999, 90.0,
        ];
        let lons = [-180.0, -75.5, 0.0, 3.0, 179.9];
        let hs = [-10_000.0, -100.0, 0.0, 1.5, 3000.0, 100_000.0];
        for &lat in &lats {
            for &lon in &lons {
                for &h in &hs {
                    let g = Geodetic::new(lat, lon, h);
                    let back = ecef_to_geodetic(&geodetic_to_ecef(&g, &ell), &ell);
                    let dn = (back.lat_deg - lat).to_radians() * ell.a;
                    let de = if lat.abs() == 90.0 {
                        0.0
                    } else {
                        let dl = (back.lon_deg - lon + 540.0).rem_euclid(360.0) - 180.0;
                        dl.to_radians() * ell.a * lat.to_radians().cos()
                    };
                    assert!(dn.abs() < 1e-5 && de.abs() < 1e-5, "{g:?} -> {back:?}");
                    assert!((back.h - h).abs() < 1e-5, "{g:?} -> {back:?}");
                }
            }
        }
    }

    #[test]
    fn near_centre_does_not_produce_nan() {
        let ell = Ellipsoid::WGS84;
        for p in [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1000.0, 0.0, 10.0),
            Vector3::new(0.0, 0.0, 5000.0),
        ] {
            let g = ecef_to_geodetic(&p, &ell);
            assert!(
                g.lat_deg.is_finite() && g.lon_deg.is_finite() && g.h.is_finite(),
                "{p:?} {g:?}"
            );
        }
        let g = ecef_to_geodetic(&Vector3::new(f64::NAN, 0.0, 0.0), &ell);
        assert!(g.lat_deg.is_nan() || g.h.is_nan());
    }

    #[test]
    fn enu_axes() {
        let ell = Ellipsoid::WGS84;
        let f = EnuFrame::new(Geodetic::new(0.0, 0.0, 0.0), ell);
        // At (0, 0): east = +y ECEF, north = +z, up = +x.
        let e = f.ecef_to_enu(&Vector3::new(6_378_137.0, 10.0, 20.0));
        assert_abs_diff_eq!(e, Vector3::new(10.0, 20.0, 0.0), epsilon = 1e-9);
        let g = Geodetic::new(46.5, 3.0, 200.0);
        let f = EnuFrame::new(g, ell);
        let up = f.geodetic_to_enu(&Geodetic::new(46.5, 3.0, 1200.0));
        assert_abs_diff_eq!(up, Vector3::new(0.0, 0.0, 1000.0), epsilon = 1e-7);
        let north = f.geodetic_to_enu(&Geodetic::new(46.501, 3.0, 200.0));
        assert!(north.y > 100.0 && north.x.abs() < 1e-6, "{north:?}");
        let east = f.geodetic_to_enu(&Geodetic::new(46.5, 3.001, 200.0));
        assert!(east.x > 70.0 && east.y.abs() < 0.01, "{east:?}");
    }

    #[test]
    fn enu_round_trip_sub_millimetre() {
        let ell = Ellipsoid::WGS84;
        for &(lat0, lon0, h0) in &[
            (0.0, 0.0, 0.0),
            (46.5, 3.0, 150.0),
            (48.8566, 2.3522, 35.0),
            (-33.9, 151.2, 20.0),
            (89.9, -45.0, 2800.0),
        ] {
            let frame = EnuFrame::new(Geodetic::new(lat0, lon0, h0), ell);
            for &(e, n, u) in &[
                (0.0, 0.0, 0.0),
                (20_000.0, 0.0, -100.0),
                (-14_000.0, 14_000.0, 3000.0),
                (0.0, -20_000.0, 1500.0),
                (123.456, 789.012, -50.0),
            ] {
                let p = Vector3::new(e, n, u);
                let g = frame.enu_to_geodetic(&p);
                let back = frame.geodetic_to_enu(&g);
                assert!(
                    (back - p).norm() < 1e-4,
                    "origin {lat0},{lon0}: {p:?} -> {back:?}"
                );
                // And geodetic -> ENU -> geodetic with heights -100..3000.
                let g2 = Geodetic::new(g.lat_deg, g.lon_deg, -100.0 + (u + 100.0).abs());
                let g3 = frame.enu_to_geodetic(&frame.geodetic_to_enu(&g2));
                let d = geodetic_to_ecef(&g3, &ell) - geodetic_to_ecef(&g2, &ell);
                assert!(d.norm() < 1e-4, "{g2:?} -> {g3:?}");
            }
        }
    }
}
