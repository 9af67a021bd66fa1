//! CRS transformations checked against independent formulas.

use nalgebra::Vector3;
use sitecast_geo::geodesy::{ecef_to_geodetic, geodetic_to_ecef, Ellipsoid, Geodetic};
use sitecast_geo::{Bounds2, Crs, Transformer};

/// Lambert Conformal Conic 2SP on GRS80 (EPSG Guidance Note 7-2 §3.2.1.1,
/// IGN NTG_71), Lambert-93 parameters.
fn lambert93(lat_deg: f64, lon_deg: f64) -> (f64, f64) {
    let ell = Ellipsoid::GRS80;
    let a = ell.a;
    let e = ell.e2().sqrt();
    let (lat1, lat2, lat0, lon0) = (
        49f64.to_radians(),
        44f64.to_radians(),
        46.5f64.to_radians(),
        3f64.to_radians(),
    );
    let (fe, fn_) = (700_000.0, 6_600_000.0);
    let m = |p: f64| p.cos() / (1.0 - e * e * p.sin().powi(2)).sqrt();
    let t = |p: f64| {
        (std::f64::consts::FRAC_PI_4 - p / 2.0).tan()
            / ((1.0 - e * p.sin()) / (1.0 + e * p.sin())).powf(e / 2.0)
    };
    let n = (m(lat1).ln() - m(lat2).ln()) / (t(lat1).ln() - t(lat2).ln());
    let f = m(lat1) / (n * t(lat1).powf(n));
    let r = |p: f64| a * f * t(p).powf(n);
    let rf = r(lat0);
    let (lat, lon) = (lat_deg.to_radians(), lon_deg.to_radians());
    let theta = n * (lon - lon0);
    (fe + r(lat) * theta.sin(), fn_ + rf - r(lat) * theta.cos())
}

#[test]
fn wgs84_to_lambert93_matches_published_formulas() {
    let t = Transformer::new(
        &Crs::from_epsg(4326).unwrap(),
        &Crs::from_epsg(2154).unwrap(),
    )
    .unwrap();
    // Projection centre; note (lon, lat) order thanks to the traditional GIS order.
    let c = t.transform_point([3.0, 46.5, 0.0]).unwrap();
    assert!(
        (c[0] - 700_000.0).abs() < 1e-3 && (c[1] - 6_600_000.0).abs() < 1e-3,
        "{c:?}"
    );
    // Independent formula (RGF93 and WGS 84 coincide in PROJ's default operation).
    for &(lat, lon) in &[
        (48.8566, 2.3522),
        (48.7745, 2.0092),
        (43.6047, 1.4442),
        (50.95, 1.85),
    ] {
        let p = t.transform_point([lon, lat, 0.0]).unwrap();
        let (x, y) = lambert93(lat, lon);
        assert!(
            (p[0] - x).abs() < 1e-3 && (p[1] - y).abs() < 1e-3,
            "({lat},{lon}): gdal {p:?}, formula ({x}, {y})"
        );
    }
    // Paris lands where expected (sanity check of the formula itself).
    let (x, y) = lambert93(48.8566, 2.3522);
    assert!((x - 652_000.0).abs() < 2_000.0 && (y - 6_862_000.0).abs() < 2_000.0);
    // Swapped axes would be far off.
    let wrong = t.transform_point([48.8566, 2.3522, 0.0]);
    assert!(wrong.map(|p| (p[0] - x).abs() > 1e5).unwrap_or(true));
}

#[test]
fn inverse_and_batch() {
    let fwd = Transformer::new(
        &Crs::from_epsg(4326).unwrap(),
        &Crs::from_epsg(2154).unwrap(),
    )
    .unwrap();
    let inv = Transformer::new(
        &Crs::from_epsg(2154).unwrap(),
        &Crs::from_epsg(4326).unwrap(),
    )
    .unwrap();
    let mut pts = [[2.3522, 48.8566, 35.0], [2.0092, 48.7745, 168.0]];
    let orig = pts;
    fwd.transform_points(&mut pts).unwrap();
    assert_eq!(pts[0][2], 35.0);
    inv.transform_points(&mut pts).unwrap();
    for (a, b) in pts.iter().zip(&orig) {
        assert!((a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9);
    }
    // A failing point leaves the batch untouched and is reported.
    let mut bad = [[2.0, 48.0, 0.0], [f64::NAN, 0.0, 0.0]];
    assert!(fwd.transform_points(&mut bad).is_err());
    assert_eq!(bad[0], [2.0, 48.0, 0.0]);
}

#[test]
fn ecef_to_geodetic_agrees_with_gdal() {
    let t = Transformer::new(&Crs::from_epsg(4978).unwrap(), &Crs::wgs84_3d()).unwrap();
    let ell = Ellipsoid::WGS84;
    for &(lat, lon, h) in &[
        (48.7745, 2.0092, 168.0),
        (0.0, 0.0, 0.0),
        (-33.9, 151.2, 2500.0),
        (89.95, 45.0, -50.0),
        (10.0, -75.0, 90_000.0),
    ] {
        let p = geodetic_to_ecef(&Geodetic::new(lat, lon, h), &ell);
        let ours = ecef_to_geodetic(&p, &ell);
        let gdal = t.transform_point([p.x, p.y, p.z]).unwrap();
        let dn = (ours.lat_deg - gdal[1]).to_radians() * ell.a;
        let de = (ours.lon_deg - gdal[0]).to_radians() * ell.a * lat.to_radians().cos();
        assert!(
            dn.abs() < 1e-4 && de.abs() < 1e-4 && (ours.h - gdal[2]).abs() < 1e-4,
            "{ours:?} vs {gdal:?}"
        );
        // And GDAL's forward transform matches ours.
        let back = Transformer::new(&Crs::wgs84_3d(), &Crs::from_epsg(4978).unwrap())
            .unwrap()
            .transform_point([lon, lat, h])
            .unwrap();
        assert!((Vector3::from(back) - p).norm() < 1e-4);
    }
}

#[test]
fn transformed_bounds_contain_all_densified_points() {
    let t = Transformer::new(
        &Crs::from_epsg(2154).unwrap(),
        &Crs::from_epsg(4326).unwrap(),
    )
    .unwrap();
    let b = Bounds2::new(600_000.0, 6_800_000.0, 800_000.0, 6_950_000.0).unwrap();
    let out = t.transform_bounds(&b).unwrap();
    // A finer densification never escapes the result.
    for [x, y] in b.densified_outline(101) {
        let p = t.transform_point([x, y, 0.0]).unwrap();
        assert!(out.contains(p[0], p[1]), "{p:?} outside {out:?}");
    }
    // Curved edges: the north edge bulges, so its midpoint is not a corner extreme.
    let corners: Vec<[f64; 3]> = [[b.min_x, b.max_y], [b.max_x, b.max_y]]
        .iter()
        .map(|c| t.transform_point([c[0], c[1], 0.0]).unwrap())
        .collect();
    assert!(out.max_y > corners[0][1].max(corners[1][1]));
}

#[test]
fn compound_and_proj_strings() {
    let c = Crs::from_user_input("EPSG:2154+5720").unwrap();
    let t = Transformer::new(&Crs::from_epsg(2154).unwrap(), &c).unwrap();
    let p = t.transform_point([650_000.0, 6_860_000.0, 42.0]).unwrap();
    assert_eq!(p, [650_000.0, 6_860_000.0, 42.0]);
    let utm = Crs::from_user_input("+proj=utm +zone=31 +ellps=GRS80 +units=m +no_defs").unwrap();
    let t = Transformer::new(&Crs::from_epsg(4326).unwrap(), &utm).unwrap();
    let p = t.transform_point([3.0, 0.0, 0.0]).unwrap();
    assert!((p[0] - 500_000.0).abs() < 1e-6 && p[1].abs() < 1e-6);
}
