//! Every chart kind writes a readable PNG of the requested size, edge cases give a chart and
//! not a panic, and a failed write names the file and leaves nothing.
//!
//! Set `SITECAST_PLOT_GALLERY=/some/folder` to keep the sample charts for a look.

use std::path::{Path, PathBuf};

use image::RgbImage;
use sitecast_plot::{
    bars, histogram, residual_vectors, scatter, Bar, PlotError, ResidualArrow, Series, SeriesStyle,
    Size,
};

const SIZE: Size = Size::new(800, 600);

/// The output folder: the gallery if asked for, else a temporary folder.
fn out_dir() -> (Option<tempfile::TempDir>, PathBuf) {
    match std::env::var_os("SITECAST_PLOT_GALLERY") {
        Some(dir) => {
            std::fs::create_dir_all(&dir).unwrap();
            (None, PathBuf::from(dir))
        }
        None => {
            let tmp = tempfile::tempdir().unwrap();
            let path = tmp.path().to_path_buf();
            (Some(tmp), path)
        }
    }
}

/// Decodes a written chart and checks its size and that something was drawn.
fn load(path: &Path, size: Size) -> RgbImage {
    let img = image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb8();
    assert_eq!(
        img.dimensions(),
        (size.width, size.height),
        "{}",
        path.display()
    );
    let drawn = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
    assert!(drawn > 500, "{}: only {drawn} pixels drawn", path.display());
    img
}

fn is_blue(p: &image::Rgb<u8>) -> bool {
    let [r, g, b] = p.0;
    b > 150 && r < 80 && g < 150
}

fn is_red(p: &image::Rgb<u8>) -> bool {
    let [r, g, b] = p.0;
    r > 180 && g < 80 && b < 80
}

/// Pixels matching `what` inside the box of fractions `x0..x1`, `y0..y1` of the image.
fn count(img: &RgbImage, x: (f64, f64), y: (f64, f64), what: fn(&image::Rgb<u8>) -> bool) -> usize {
    let (w, h) = img.dimensions();
    let (xa, xb) = ((x.0 * w as f64) as u32, (x.1 * w as f64) as u32);
    let (ya, yb) = ((y.0 * h as f64) as u32, (y.1 * h as f64) as u32);
    (ya..yb)
        .flat_map(|j| (xa..xb).map(move |i| (i, j)))
        .filter(|&(i, j)| what(img.get_pixel(i, j)))
        .count()
}

fn calibration_residuals() -> Vec<ResidualArrow> {
    let mut points = Vec::new();
    for j in 0..6 {
        for i in 0..8 {
            let (u, v) = (100.0 + 150.0 * i as f64, 90.0 + 160.0 * j as f64);
            // Radial-ish residual pattern, one outlier.
            let (du, dv) = ((u - 640.0) / 900.0, (v - 480.0) / 900.0);
            let rejected = i == 6 && j == 1;
            let k = if rejected { 6.0 } else { 1.0 };
            points.push(ResidualArrow {
                at: [u, v],
                residual: [k * du, k * dv],
                rejected,
            });
        }
    }
    points
}

#[test]
fn residual_vectors_chart() {
    let (_keep, dir) = out_dir();
    let path = dir.join("residuals.png");
    let size = Size::new(900, 760);
    residual_vectors(
        &path,
        "Reprojection residuals (camera 1)",
        [1280, 960],
        &calibration_residuals(),
        100.0,
        size,
    )
    .unwrap();
    let img = load(&path, size);
    assert!(count(&img, (0.0, 1.0), (0.0, 1.0), is_red) > 20);
    assert!(count(&img, (0.0, 1.0), (0.0, 1.0), is_blue) > 200);
}

#[test]
fn a_long_arrow_to_the_right_lands_right_of_the_centre() {
    let (_keep, dir) = out_dir();
    let path = dir.join("residuals_one_arrow.png");
    let size = Size::new(800, 800);
    let arrow = ResidualArrow {
        at: [500.0, 500.0],
        residual: [4.0, 0.0],
        rejected: false,
    };
    residual_vectors(&path, "one arrow", [1000, 1000], &[arrow], 100.0, size).unwrap();
    let img = load(&path, size);
    // The plot is a little right of the picture's centre (labels on the left); the arrow runs
    // from the image centre to 90 % of its width, in the middle band of rows.
    let band = (0.45, 0.6);
    assert!(count(&img, (0.7, 0.9), band, is_blue) > 50);
    assert_eq!(count(&img, (0.0, 0.45), band, is_blue), 0);
    // v increases down: an arrow pointing down (+v) lands below the centre.
    let path = dir.join("residuals_down.png");
    let arrow = ResidualArrow {
        residual: [0.0, 4.0],
        ..arrow
    };
    residual_vectors(&path, "down", [1000, 1000], &[arrow], 100.0, size).unwrap();
    let img = load(&path, size);
    assert!(count(&img, (0.45, 0.65), (0.7, 0.85), is_blue) > 30);
    assert_eq!(count(&img, (0.45, 0.65), (0.1, 0.4), is_blue), 0);
}

#[test]
fn bars_chart() {
    let (_keep, dir) = out_dir();
    let path = dir.join("bars.png");
    let views: Vec<Bar> = (0..12)
        .map(|i| Bar {
            label: format!("IMG_{:04}.jpg", 1000 + i),
            value: 0.3 + 0.05 * ((i * 7) % 5) as f64 + if i == 8 { 1.2 } else { 0.0 },
            flagged: i == 8,
        })
        .collect();
    bars(
        &path,
        "RMS reprojection error per view",
        "RMS (px)",
        &views,
        Some((0.47, "overall RMS")),
        SIZE,
    )
    .unwrap();
    let img = load(&path, SIZE);
    assert!(count(&img, (0.6, 0.8), (0.1, 0.9), is_red) > 200);
    assert!(count(&img, (0.1, 0.5), (0.5, 0.9), is_blue) > 1000);

    // Few short labels: side by side; the flagged bar is on the right.
    let path = dir.join("bars_two.png");
    let two = [
        Bar {
            label: "a".into(),
            value: 1.0,
            flagged: false,
        },
        Bar {
            label: "b".into(),
            value: 3.0,
            flagged: true,
        },
    ];
    bars(&path, "two", "value", &two, None, SIZE).unwrap();
    let img = load(&path, SIZE);
    assert!(count(&img, (0.55, 1.0), (0.3, 0.9), is_red) > 1000);
    assert_eq!(count(&img, (0.0, 0.5), (0.0, 1.0), is_red), 0);
    assert!(count(&img, (0.0, 0.55), (0.6, 0.9), is_blue) > 1000);
}

#[test]
fn histogram_chart() {
    let (_keep, dir) = out_dir();
    let path = dir.join("histogram.png");
    let lambda = 1.0 / 120.0;
    let edges: Vec<f64> = (0..=25).map(|i| 20.0 * i as f64).collect();
    let values: Vec<f64> = edges
        .windows(2)
        .map(|e| {
            let wobble = 1.0 + 0.15 * ((e[0] / 20.0) as i32 % 3 - 1) as f64;
            ((-lambda * e[0]).exp() - (-lambda * e[1]).exp()) / (e[1] - e[0]) * wobble
        })
        .collect();
    let curve: Vec<(f64, f64)> = (0..=100)
        .map(|i| {
            let x = 5.0 * i as f64;
            (x, lambda * (-lambda * x).exp())
        })
        .collect();
    histogram(
        &path,
        "Depth histogram",
        "depth (m)",
        "density (1/m)",
        &edges,
        &values,
        Some((&curve, "exponential fit, 1/λ = 120 m")),
        SIZE,
    )
    .unwrap();
    let img = load(&path, SIZE);
    assert!(count(&img, (0.0, 1.0), (0.0, 1.0), is_red) > 200);

    // One full bin on the left: bar pixels there, none on the right.
    let path = dir.join("histogram_left.png");
    histogram(
        &path,
        "",
        "x",
        "count",
        &[0.0, 1.0, 2.0, 3.0, 4.0],
        &[10.0, 0.0, 0.0, 0.0],
        None,
        SIZE,
    )
    .unwrap();
    let img = load(&path, SIZE);
    let bin = |p: &image::Rgb<u8>| p.0 == [120, 160, 215];
    assert!(count(&img, (0.1, 0.35), (0.2, 0.8), bin) > 5000);
    assert_eq!(count(&img, (0.5, 1.0), (0.0, 1.0), bin), 0);
}

#[test]
fn scatter_chart_with_log_axes() {
    let (_keep, dir) = out_dir();
    let path = dir.join("scatter.png");
    let truth: Vec<f64> = (0..30).map(|i| 0.2 * 1.2f64.powi(i)).collect();
    let series = [
        Series {
            label: "estimate".into(),
            points: truth
                .iter()
                .enumerate()
                .map(|(i, &t)| (t, t * (1.0 + 0.2 * ((i % 5) as f64 - 2.0) / 2.0)))
                .collect(),
            style: SeriesStyle::Points,
        },
        Series {
            label: "y = x".into(),
            points: vec![(0.1, 0.1), (200.0, 200.0)],
            style: SeriesStyle::Line,
        },
        Series {
            label: "model".into(),
            points: (0..50)
                .map(|i| {
                    let x = 0.1 * 1.17f64.powi(i);
                    (x, x * (1.0 - (-x / 3.0).exp()) + 0.05)
                })
                .collect(),
            style: SeriesStyle::Line,
        },
    ];
    scatter(
        &path,
        "Visibility: estimate vs truth",
        "true visibility (km)",
        "estimated visibility (km)",
        &series,
        true,
        true,
        SIZE,
    )
    .unwrap();
    load(&path, SIZE);

    // On log-log axes 1, 10, 100 are evenly spaced: the middle point is in the middle.
    let path = dir.join("scatter_decades.png");
    let series = [Series {
        label: String::new(),
        points: vec![(1.0, 1.0), (10.0, 10.0), (100.0, 100.0)],
        style: SeriesStyle::Points,
    }];
    scatter(&path, "", "x", "y", &series, true, true, SIZE).unwrap();
    let img = load(&path, SIZE);
    assert!(count(&img, (0.45, 0.65), (0.35, 0.6), is_blue) > 10);
    assert_eq!(count(&img, (0.3, 0.45), (0.2, 0.75), is_blue), 0);
    assert_eq!(count(&img, (0.65, 0.8), (0.2, 0.75), is_blue), 0);
}

#[test]
fn edge_cases_give_a_chart_not_a_panic() {
    let (_keep, dir) = out_dir();
    let file = |name: &str| dir.join(format!("edge_{name}.png"));
    let nan = f64::NAN;
    let inf = f64::INFINITY;

    // Empty inputs.
    residual_vectors(
        &file("residuals_empty"),
        "none",
        [640, 480],
        &[],
        10.0,
        SIZE,
    )
    .unwrap();
    bars(
        &file("bars_empty"),
        "none",
        "RMS",
        &[],
        Some((1.0, "ref")),
        SIZE,
    )
    .unwrap();
    histogram(&file("hist_empty"), "none", "x", "n", &[], &[], None, SIZE).unwrap();
    histogram(
        &file("hist_one_edge"),
        "none",
        "x",
        "n",
        &[1.0],
        &[],
        None,
        SIZE,
    )
    .unwrap();
    scatter(
        &file("scatter_empty"),
        "none",
        "x",
        "y",
        &[],
        false,
        false,
        SIZE,
    )
    .unwrap();
    let empty_series = Series {
        label: "nothing".into(),
        points: vec![],
        style: SeriesStyle::Line,
    };
    scatter(
        &file("scatter_empty_series"),
        "",
        "x",
        "y",
        &[empty_series],
        true,
        true,
        SIZE,
    )
    .unwrap();

    // Non-finite values.
    let arrows = [
        ResidualArrow {
            at: [nan, 1.0],
            residual: [0.0, 0.0],
            rejected: false,
        },
        ResidualArrow {
            at: [10.0, 10.0],
            residual: [inf, 0.0],
            rejected: true,
        },
        ResidualArrow {
            at: [100.0, 100.0],
            residual: [1e300, 1.0],
            rejected: false,
        },
        ResidualArrow {
            at: [320.0, 240.0],
            residual: [1.0, 1.0],
            rejected: false,
        },
    ];
    residual_vectors(
        &file("residuals_nan"),
        "nan",
        [640, 480],
        &arrows,
        10.0,
        SIZE,
    )
    .unwrap();
    let nan_bars = [
        Bar {
            label: "ok".into(),
            value: 1.0,
            flagged: false,
        },
        Bar {
            label: "nan".into(),
            value: nan,
            flagged: false,
        },
        Bar {
            label: "inf".into(),
            value: -inf,
            flagged: true,
        },
    ];
    bars(
        &file("bars_nan"),
        "nan",
        "v",
        &nan_bars,
        Some((nan, "ref")),
        SIZE,
    )
    .unwrap();
    histogram(
        &file("hist_nan"),
        "nan",
        "x",
        "n",
        &[0.0, 1.0, nan, 3.0, 2.0],
        &[1.0, inf, 2.0, 4.0],
        Some((&[(0.0, 1.0), (nan, 2.0), (1.0, inf), (2.0, 1.0)], "curve")),
        SIZE,
    )
    .unwrap();
    let nan_series = Series {
        label: "nan".into(),
        points: vec![
            (nan, 1.0),
            (1.0, inf),
            (2.0, 3.0),
            (-1e308, 1e308),
            (3.0, 1.0),
        ],
        style: SeriesStyle::Line,
    };
    scatter(
        &file("scatter_nan"),
        "nan",
        "x",
        "y",
        std::slice::from_ref(&nan_series),
        false,
        false,
        SIZE,
    )
    .unwrap();
    let all_nan = Series {
        points: vec![(nan, nan); 3],
        ..nan_series.clone()
    };
    scatter(
        &file("scatter_all_nan"),
        "nan",
        "x",
        "y",
        &[all_nan],
        false,
        false,
        SIZE,
    )
    .unwrap();

    // A single bar, all-zero values, zero-range axes.
    let one = [Bar {
        label: "only view".into(),
        value: 0.8,
        flagged: false,
    }];
    bars(&file("bars_single"), "one", "RMS", &one, None, SIZE).unwrap();
    let zeros: Vec<Bar> = (0..5)
        .map(|i| Bar {
            label: format!("v{i}"),
            value: 0.0,
            flagged: i == 2,
        })
        .collect();
    bars(
        &file("bars_zero"),
        "zeros",
        "RMS",
        &zeros,
        Some((0.0, "ref")),
        SIZE,
    )
    .unwrap();
    let negative = [
        Bar {
            label: "down".into(),
            value: -2.0,
            flagged: false,
        },
        Bar {
            label: "up".into(),
            value: 1.0,
            flagged: false,
        },
    ];
    bars(&file("bars_negative"), "signed", "v", &negative, None, SIZE).unwrap();
    histogram(
        &file("hist_zero"),
        "zeros",
        "x",
        "n",
        &[0.0, 1.0, 2.0],
        &[0.0, 0.0],
        None,
        SIZE,
    )
    .unwrap();
    histogram(
        &file("hist_flat_edges"),
        "",
        "x",
        "n",
        &[5.0, 5.0],
        &[3.0],
        None,
        SIZE,
    )
    .unwrap();
    let same = Series {
        label: "same point".into(),
        points: vec![(2.0, 2.0); 4],
        style: SeriesStyle::Points,
    };
    scatter(
        &file("scatter_same"),
        "same",
        "x",
        "y",
        std::slice::from_ref(&same),
        false,
        false,
        SIZE,
    )
    .unwrap();
    scatter(
        &file("scatter_same_log"),
        "same",
        "x",
        "y",
        &[same],
        true,
        true,
        SIZE,
    )
    .unwrap();
    let zero = Series {
        label: "zero".into(),
        points: vec![(0.0, 0.0)],
        style: SeriesStyle::Points,
    };
    scatter(
        &file("scatter_zero"),
        "zero",
        "x",
        "y",
        &[zero],
        false,
        false,
        SIZE,
    )
    .unwrap();
    let tiny_range = Series {
        label: "tiny range".into(),
        points: vec![(1.0, 1.0), (1.0 + 1e-13, 1.0 + 1e-13)],
        style: SeriesStyle::Line,
    };
    scatter(
        &file("scatter_tiny"),
        "",
        "x",
        "y",
        &[tiny_range],
        false,
        false,
        SIZE,
    )
    .unwrap();
    let huge = Series {
        label: "huge".into(),
        points: vec![(-1e99, 1e-300), (1e99, 1e99)],
        style: SeriesStyle::Points,
    };
    scatter(
        &file("scatter_huge"),
        "",
        "x",
        "y",
        std::slice::from_ref(&huge),
        false,
        false,
        SIZE,
    )
    .unwrap();
    scatter(
        &file("scatter_huge_log"),
        "",
        "x",
        "y",
        &[huge],
        false,
        true,
        SIZE,
    )
    .unwrap();

    // Log axes with non-positive values.
    let mixed = Series {
        label: "mixed".into(),
        points: vec![(-1.0, 1.0), (0.0, 2.0), (1.0, 0.0), (2.0, 5.0), (4.0, 20.0)],
        style: SeriesStyle::Line,
    };
    scatter(
        &file("scatter_log_mixed"),
        "log",
        "x",
        "y",
        std::slice::from_ref(&mixed),
        true,
        true,
        SIZE,
    )
    .unwrap();
    let non_positive = Series {
        points: vec![(-1.0, -1.0), (0.0, 0.0)],
        ..mixed
    };
    scatter(
        &file("scatter_log_none"),
        "log",
        "x",
        "y",
        &[non_positive],
        true,
        false,
        SIZE,
    )
    .unwrap();

    // Zero-sized image and arrows outside it; the smallest chart; many long labels.
    let outside = [ResidualArrow {
        at: [-50.0, 2000.0],
        residual: [5.0, -5.0],
        rejected: true,
    }];
    residual_vectors(
        &file("residuals_zero_image"),
        "",
        [0, 0],
        &outside,
        1e6,
        SIZE,
    )
    .unwrap();
    let small = Size::new(Size::MIN_SIDE, Size::MIN_SIDE);
    residual_vectors(
        &file("residuals_small"),
        "small",
        [640, 480],
        &arrows,
        10.0,
        small,
    )
    .unwrap();
    let many: Vec<Bar> = (0..300)
        .map(|i| Bar {
            label: format!("a very long view name number {i}"),
            value: i as f64,
            flagged: i % 50 == 0,
        })
        .collect();
    bars(
        &file("bars_many"),
        "many",
        "RMS",
        &many,
        Some((150.0, "mean")),
        SIZE,
    )
    .unwrap();
    bars(&file("bars_many_small"), "many", "RMS", &many, None, small).unwrap();
    histogram(
        &file("hist_small"),
        "small",
        "x",
        "n",
        &[0.0, 1.0],
        &[1.0],
        None,
        small,
    )
    .unwrap();
    scatter(
        &file("scatter_small"),
        "small",
        "x",
        "y",
        &[nan_series],
        true,
        false,
        small,
    )
    .unwrap();

    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path
            .file_name()
            .unwrap()
            .to_string_lossy()
            .starts_with("edge_")
        {
            let img = image::open(&path).unwrap().to_rgb8();
            assert!(
                img.pixels().any(|p| p.0 != [255, 255, 255]),
                "{}",
                path.display()
            );
        }
    }
}

#[test]
fn bad_requests_are_errors_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.png");
    let err = residual_vectors(&path, "", [10, 10], &[], 0.0, SIZE).unwrap_err();
    assert!(matches!(err, PlotError::InvalidInput { .. }), "{err}");
    assert!(err.to_string().contains("bad.png"), "{err}");
    let err = residual_vectors(&path, "", [10, 10], &[], f64::NAN, SIZE).unwrap_err();
    assert!(matches!(err, PlotError::InvalidInput { .. }), "{err}");
    let err = histogram(&path, "", "x", "n", &[0.0, 1.0], &[1.0, 2.0], None, SIZE).unwrap_err();
    assert!(err.to_string().contains("needs 3 edges, not 2"), "{err}");
    for size in [
        Size::new(0, 100),
        Size::new(100, 100),
        Size::new(800, 100_000),
    ] {
        let err = bars(&path, "", "", &[], None, size).unwrap_err();
        assert!(matches!(err, PlotError::InvalidSize { .. }), "{err}");
        assert_eq!(err.path(), path);
    }
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}

#[test]
fn a_failed_write_names_the_file_and_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("missing").join("chart.png");
    let err = scatter(&path, "t", "x", "y", &[], false, false, SIZE).unwrap_err();
    assert!(matches!(err, PlotError::Write { .. }), "{err}");
    assert!(err.to_string().contains("missing/chart.png"), "{err}");
    assert_eq!(err.path(), path);
    assert!(!path.exists());
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);

    // A successful write leaves just the chart, and replaces an older one.
    let path = dir.path().join("chart.png");
    std::fs::write(&path, b"old").unwrap();
    bars(&path, "t", "y", &[], None, SIZE).unwrap();
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    load(&path, SIZE);
}
