//! DTM reads from GeoTIFFs written in temporary directories.

use std::path::{Path, PathBuf};

use gdal::raster::RasterCreationOptions;
use gdal::DriverManager;
use sitecast_geo::{write_geotiff_f32, Crs, Dtm, DtmReadOptions, Transformer};

const W: usize = 200;
const H: usize = 150;
const X0: f64 = 650_000.0;
const Y0: f64 = 6_860_300.0;
const CELL: f64 = 2.0;
const NODATA: f64 = -9999.0;

fn plane(x: f64, y: f64) -> f64 {
    100.0 + 0.01 * (x - X0) + 0.02 * (y - Y0)
}

fn gt() -> [f64; 6] {
    [X0, CELL, 0.0, Y0, 0.0, -CELL]
}

/// 200×150 plane with a 4×4 nodata hole at columns 150..154, rows 40..44
/// (x 650300..650308, y 6860212..6860220) and a NaN cell at (10, 10).
fn write_plane(dir: &Path) -> PathBuf {
    let mut data = Vec::with_capacity(W * H);
    for r in 0..H {
        for c in 0..W {
            let x = X0 + (c as f64 + 0.5) * CELL;
            let y = Y0 - (r as f64 + 0.5) * CELL;
            let hole = (150..154).contains(&c) && (40..44).contains(&r);
            data.push(if hole {
                NODATA as f32
            } else {
                plane(x, y) as f32
            });
        }
    }
    data[10 * W + 10] = f32::NAN;
    let path = dir.join("plane.tif");
    write_geotiff_f32(
        &path,
        W,
        H,
        gt(),
        &Crs::from_epsg(2154).unwrap(),
        &data,
        Some(NODATA),
    )
    .unwrap();
    path
}

fn l93() -> Crs {
    Crs::from_epsg(2154).unwrap()
}

#[test]
fn window_reads_only_what_is_needed_and_samples_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_plane(dir.path());
    let d = Dtm::read_window(
        &path,
        [650_200.0, 6_860_150.0],
        &l93(),
        50.0,
        &DtmReadOptions::default(),
    )
    .unwrap();
    // Square 100 m = 50 cells, plus one cell of margin on each side.
    assert_eq!((d.width(), d.height()), (52, 52));
    assert_eq!(
        d.geotransform(),
        [650_148.0, 2.0, 0.0, 6_860_202.0, 0.0, -2.0]
    );
    assert_eq!(d.cell_size(), [2.0, 2.0]);
    assert_eq!(d.source_path(), Some(path.as_path()));
    assert!(d.crs().is_same(&l93()));
    assert_eq!(d.nodata_count(), 0);
    let b = d.bounds();
    assert_eq!(
        (b.min_x, b.max_x, b.min_y, b.max_y),
        (650_148.0, 650_252.0, 6_860_098.0, 6_860_202.0)
    );
    // Bilinear is exact on a plane, everywhere in the requested square.
    for i in 0..=20 {
        for j in 0..=20 {
            let x = 650_150.0 + 5.0 * i as f64;
            let y = 6_860_100.0 + 5.0 * j as f64;
            let v = d
                .sample_bilinear(x, y)
                .unwrap_or_else(|| panic!("no sample at {x},{y}"));
            assert!(
                (v - plane(x, y)).abs() < 1e-4,
                "({x},{y}): {v} vs {}",
                plane(x, y)
            );
        }
    }
    let c = d.cell_centre(0, 0);
    assert_eq!(c, [650_149.0, 6_860_201.0]);
    assert!((d.height_at_cell(0, 0).unwrap() as f64 - plane(c[0], c[1])).abs() < 1e-4);
}

#[test]
fn nodata_and_nan_become_none() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_plane(dir.path());
    let d = Dtm::read_window(
        &path,
        [650_304.0, 6_860_216.0],
        &l93(),
        20.0,
        &DtmReadOptions::default(),
    )
    .unwrap();
    assert_eq!(d.nodata_count(), 16);
    assert_eq!(d.sample_bilinear(650_304.0, 6_860_216.0), None);
    // Just next to the hole: the 4 samples around (650298.5, ...) include column 149 and 150.
    assert_eq!(d.sample_bilinear(650_299.5, 6_860_216.0), None);
    assert!(d.sample_bilinear(650_298.5, 6_860_216.0).is_some());
    assert!(d.sample_bilinear(650_290.0, 6_860_200.0).is_some());
    // NaN stored in the file is nodata too.
    let d = Dtm::read_window(
        &path,
        [650_021.0, 6_860_279.0],
        &l93(),
        4.0,
        &DtmReadOptions::default(),
    )
    .unwrap();
    assert_eq!(d.nodata_count(), 1);
    assert_eq!(d.sample_bilinear(650_021.0, 6_860_279.0), None);
}

#[test]
fn centre_in_wgs84_gives_the_same_window() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_plane(dir.path());
    let wgs = Crs::from_epsg(4326).unwrap();
    let ll = Transformer::new(&l93(), &wgs)
        .unwrap()
        .transform_point([650_200.0, 6_860_150.0, 0.0])
        .unwrap();
    let a = Dtm::read_window(
        &path,
        [650_200.0, 6_860_150.0],
        &l93(),
        50.0,
        &DtmReadOptions::default(),
    )
    .unwrap();
    let b = Dtm::read_window(
        &path,
        [ll[0], ll[1]],
        &wgs,
        50.0,
        &DtmReadOptions::default(),
    )
    .unwrap();
    assert!(a.width().abs_diff(b.width()) <= 1 && a.height().abs_diff(b.height()) <= 1);
    let (ga, gb) = (a.geotransform(), b.geotransform());
    assert!(
        (ga[0] - gb[0]).abs() <= CELL && (ga[3] - gb[3]).abs() <= CELL,
        "{ga:?} vs {gb:?}"
    );
    // A projected centre in another CRS (Web Mercator) goes through densified bounds.
    let merc = Crs::from_epsg(3857).unwrap();
    let m = Transformer::new(&l93(), &merc)
        .unwrap()
        .transform_point([650_200.0, 6_860_150.0, 0.0])
        .unwrap();
    let c = Dtm::read_window(&path, [m[0], m[1]], &merc, 50.0, &DtmReadOptions::default()).unwrap();
    let bc = c.bounds();
    // 50 "Mercator metres" are ~33 m on the ground at 48.8°N: a smaller window, still centred.
    assert!(bc.contains(650_200.0, 6_860_150.0));
    assert!(c.width() < a.width());
}

#[test]
fn decimation_with_max_cell_size() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_plane(dir.path());
    let opts = DtmReadOptions {
        max_cell_size: Some(4.0),
        band: 1,
        ..DtmReadOptions::default()
    };
    let d = Dtm::read_window(&path, [650_200.0, 6_860_150.0], &l93(), 50.0, &opts).unwrap();
    assert_eq!((d.width(), d.height()), (26, 26));
    assert_eq!(d.cell_size(), [4.0, 4.0]);
    // The average of a 2×2 block of a plane is the plane at the block centre.
    for r in 0..d.height() {
        for c in 0..d.width() {
            let [x, y] = d.cell_centre(c, r);
            assert!((d.height_at_cell(c, r).unwrap() as f64 - plane(x, y)).abs() < 1e-3);
        }
    }
    let all = Dtm::read_all(
        &path,
        &DtmReadOptions {
            max_cell_size: Some(10.0),
            band: 1,
            ..DtmReadOptions::default()
        },
    )
    .unwrap();
    assert_eq!((all.width(), all.height()), (40, 30));
    assert_eq!(all.cell_size(), [10.0, 10.0]);
    // Nodata is not averaged in as -9999.
    let (lo, _) = all.height_range().unwrap();
    assert!(lo > 90.0, "{lo}");
    // A max cell size finer than the data reads at full resolution.
    let full = Dtm::read_all(
        &path,
        &DtmReadOptions {
            max_cell_size: Some(1.0),
            band: 1,
            ..DtmReadOptions::default()
        },
    )
    .unwrap();
    assert_eq!((full.width(), full.height()), (W, H));
}

#[test]
fn decimation_uses_overviews_when_present() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_plane(dir.path());
    {
        let mut ds = gdal::Dataset::open_ex(
            &path,
            gdal::DatasetOptions {
                open_flags: gdal::GdalOpenFlags::GDAL_OF_UPDATE,
                ..Default::default()
            },
        )
        .unwrap();
        ds.build_overviews("AVERAGE", &[2, 4], &[]).unwrap();
        // Mark the 1:4 overview so we can tell it was used.
        let band = ds.rasterband(1).unwrap();
        let mut ov = band.overview(1).unwrap();
        assert_eq!(ov.size(), (50, 38));
        ov.fill(500.0, None).unwrap();
    }
    let d = Dtm::read_all(
        &path,
        &DtmReadOptions {
            max_cell_size: Some(8.0),
            band: 1,
            ..DtmReadOptions::default()
        },
    )
    .unwrap();
    assert_eq!((d.width(), d.height()), (50, 38));
    assert_eq!(d.height_at_cell(5, 5), Some(500.0));
    // Without max_cell_size the full-resolution data is read.
    let full = Dtm::read_all(&path, &DtmReadOptions::default()).unwrap();
    let [x, y] = full.cell_centre(5, 5);
    assert!((full.height_at_cell(5, 5).unwrap() as f64 - plane(x, y)).abs() < 1e-4);
}

#[test]
fn errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_plane(dir.path());
    let o = DtmReadOptions::default();
    let msg = |r: Result<Dtm, sitecast_geo::GeoError>| r.unwrap_err().to_string();

    let e = msg(Dtm::read_window(
        &path,
        [600_000.0, 6_000_000.0],
        &l93(),
        50.0,
        &o,
    ));
    assert!(
        e.contains("plane.tif")
            && e.contains("outside the raster extent")
            && e.contains("check the CRS and centre"),
        "{e}"
    );
    let e = msg(Dtm::read_window(
        &path,
        [f64::NAN, 6_860_150.0],
        &l93(),
        50.0,
        &o,
    ));
    assert!(e.contains("plane.tif") && e.contains("finite"), "{e}");
    let e = msg(Dtm::read_window(
        &path,
        [650_200.0, 6_860_150.0],
        &l93(),
        f64::NAN,
        &o,
    ));
    assert!(e.contains("plane.tif") && e.contains("radius"), "{e}");
    let e = msg(Dtm::read_window(
        &path,
        [650_200.0, 6_860_150.0],
        &l93(),
        -1.0,
        &o,
    ));
    assert!(e.contains("plane.tif"), "{e}");
    let e = msg(Dtm::read_all(
        &path,
        &DtmReadOptions {
            max_cell_size: Some(f64::INFINITY),
            band: 1,
            ..DtmReadOptions::default()
        },
    ));
    assert!(
        e.contains("plane.tif") && e.contains("max_cell_size"),
        "{e}"
    );
    let e = msg(Dtm::read_all(
        &path,
        &DtmReadOptions {
            max_cell_size: None,
            band: 2,
            ..DtmReadOptions::default()
        },
    ));
    assert!(
        e.contains("plane.tif") && e.contains("band 2 does not exist"),
        "{e}"
    );
    let missing = dir.path().join("missing.tif");
    let e = msg(Dtm::read_all(&missing, &o));
    assert!(
        e.contains("missing.tif") && e.contains("cannot open"),
        "{e}"
    );

    let driver = DriverManager::get_driver_by_name("GTiff").unwrap();
    // No CRS.
    let no_crs = dir.path().join("nocrs.tif");
    {
        let mut ds = driver
            .create_with_band_type::<f32, _>(&no_crs, 10, 10, 1)
            .unwrap();
        ds.set_geo_transform(&gt()).unwrap();
    }
    let e = msg(Dtm::read_all(&no_crs, &o));
    assert!(
        e.contains("nocrs.tif") && e.contains("no CRS") && e.contains("gdal_edit.py -a_srs"),
        "{e}"
    );
    // RGB image.
    let rgb = dir.path().join("photo.tif");
    {
        let mut opts = RasterCreationOptions::new();
        opts.set_name_value("PHOTOMETRIC", "RGB").unwrap();
        let mut ds = driver
            .create_with_band_type_with_options::<u8, _>(&rgb, 10, 10, 3, &opts)
            .unwrap();
        ds.set_geo_transform(&gt()).unwrap();
        ds.set_spatial_ref(&gdal::spatial_ref::SpatialRef::from_epsg(2154).unwrap())
            .unwrap();
    }
    let e = msg(Dtm::read_all(&rgb, &o));
    assert!(
        e.contains("photo.tif") && e.contains("band 1 is not a height band"),
        "{e}"
    );
    // Rotated geotransform.
    let rot = dir.path().join("rotated.tif");
    {
        let mut ds = driver
            .create_with_band_type::<f32, _>(&rot, 10, 10, 1)
            .unwrap();
        ds.set_geo_transform(&[X0, 2.0, 0.5, Y0, 0.5, -2.0])
            .unwrap();
        ds.set_spatial_ref(&gdal::spatial_ref::SpatialRef::from_epsg(2154).unwrap())
            .unwrap();
    }
    let e = msg(Dtm::read_all(&rot, &o));
    assert!(
        e.contains("rotated.tif") && e.contains("rotated geotransform"),
        "{e}"
    );
    // All nodata.
    let empty = dir.path().join("empty.tif");
    write_geotiff_f32(
        &empty,
        10,
        10,
        gt(),
        &l93(),
        &[NODATA as f32; 100],
        Some(NODATA),
    )
    .unwrap();
    let e = msg(Dtm::read_window(
        &empty,
        [X0 + 10.0, Y0 - 10.0],
        &l93(),
        5.0,
        &o,
    ));
    assert!(e.contains("empty.tif") && e.contains("all nodata"), "{e}");
}

#[test]
fn compound_crs_survives_the_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("compound.tif");
    let crs = Crs::from_user_input("EPSG:2154+5720").unwrap();
    write_geotiff_f32(&path, 2, 2, gt(), &crs, &[1.0, 2.0, 3.0, 4.0], None).unwrap();
    let d = Dtm::read_all(&path, &DtmReadOptions::default()).unwrap();
    assert!(
        d.crs().vertical_datum().unwrap().contains("IGN69"),
        "{:?}",
        d.crs()
    );
    assert_eq!(d.heights(), &[1.0, 2.0, 3.0, 4.0]);
    // The centre may be given in the horizontal CRS only.
    let w = Dtm::read_window(
        &path,
        [X0 + 1.0, Y0 - 1.0],
        &l93(),
        0.0,
        &DtmReadOptions::default(),
    )
    .unwrap();
    assert_eq!(w.width(), 1); // a cell centre needs that cell only
    let w = Dtm::read_window(
        &path,
        [X0 + 1.0, Y0 - 1.0],
        &l93(),
        1.0,
        &DtmReadOptions::default(),
    )
    .unwrap();
    assert_eq!(w.width(), 2);
}

/// Issue 15, point 4: fill values the band does not declare (1e30, −1e6), infinities and NaN
/// were used as terrain, or made nodata without a word; they are nodata and counted, and the
/// plausible range can be widened.
#[test]
fn issue15_implausible_and_non_finite_heights_are_counted_as_nodata() {
    let dir = tempfile::tempdir().unwrap();
    let mut data: Vec<f32> = (0..W * H).map(|i| 100.0 + (i % 7) as f32).collect();
    data[3 * W + 5] = 1e30;
    data[4 * W + 5] = -1e6;
    data[6 * W + 5] = f32::NAN;
    data[7 * W + 5] = NODATA as f32;
    data[8 * W + 5] = 9500.0;
    let path = dir.path().join("fills.tif");
    write_geotiff_f32(&path, W, H, gt(), &l93(), &data, Some(NODATA)).unwrap();
    {
        // sitecast's writer refuses infinities: GDAL writes one, as another tool would.
        let ds = gdal::Dataset::open_ex(
            &path,
            gdal::DatasetOptions {
                open_flags: gdal::GdalOpenFlags::GDAL_OF_UPDATE,
                ..Default::default()
            },
        )
        .unwrap();
        let mut band = ds.rasterband(1).unwrap();
        let mut cell = gdal::raster::Buffer::new((1, 1), vec![f32::INFINITY]);
        band.write((5, 5), (1, 1), &mut cell).unwrap();
    }
    let d = Dtm::read_all(&path, &DtmReadOptions::default()).unwrap();
    let rejected = d.rejected_cells();
    assert_eq!((rejected.non_finite, rejected.implausible), (2, 3));
    // The declared nodata cell is nodata too, but not counted as rejected.
    assert_eq!(d.nodata_count(), 6);
    assert!(d.height_at_cell(5, 3).is_none() && d.height_at_cell(5, 8).is_none());
    // A Himalayan user widens the range: 9500 m is kept, the fills are not.
    let wide = Dtm::read_all(
        &path,
        &DtmReadOptions {
            plausible_heights_m: [-500.0, 10_000.0],
            ..DtmReadOptions::default()
        },
    )
    .unwrap();
    assert_eq!(wide.rejected_cells().implausible, 2);
    assert_eq!(wide.height_at_cell(5, 8), Some(9500.0));
    let backwards = DtmReadOptions {
        plausible_heights_m: [100.0, -100.0],
        ..DtmReadOptions::default()
    };
    let e = Dtm::read_all(&path, &backwards).unwrap_err().to_string();
    assert!(e.contains("fills.tif") && e.contains("min < max"), "{e}");
}
