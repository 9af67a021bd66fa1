//! Fuzzing campaign of a series' index.csv (issue 15; `make fuzz` runs it with 10⁶ inputs,
//! `make test` with the default few thousand). [`SeriesIndex::parse`] takes text and asks
//! the caller whether an image exists, so no file is read or written.

use std::path::Path;

use sitecast_fuzzing::Campaign;
use sitecast_visibility::SeriesIndex;

#[test]
fn fuzz_index_csv() {
    let fixture = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../fixtures/site-small/series/index.csv"
    ))
    .unwrap();
    // The first rows of the bundled series, and small indexes of the other layouts.
    let head: Vec<u8> = fixture
        .split_inclusive(|&b| b == b'\n')
        .take(12)
        .flatten()
        .copied()
        .collect();
    let seeds = vec![
        head,
        b"\xef\xbb\xbf# a comment\nfile,time\r\na.png,2024-01-01T00:00:00Z\r\nb.png,2024-01-01T00:15:00+01:00\r\n"
            .to_vec(),
        b"time,file,clear_sky,visibility_m\n2024-06-01 12:00:00+02:00,\"x, y.jpg\",0,350.5\n\
          2024-06-01T12:10:00+02:00,z.jpg,1,\n"
            .to_vec(),
    ];
    let images = Path::new("images");
    // An image named "missing…" is not there, every other one is.
    let exists = |p: &Path| {
        !p.file_name()
            .is_some_and(|n| n.to_string_lossy().starts_with("missing"))
    };
    Campaign::new("index.csv", seeds)
        .dictionary(&[
            "file",
            "time",
            "visibility_m",
            "luminance_cd_m2",
            "clear_sky",
            "missing.png",
            "../a.png",
            "/abs.png",
            "2024-02-30T25:61:61Z",
            "+14:00",
            "-12:00",
            "Z",
            "T",
            ",",
            "\"",
            "\n",
            "#",
        ])
        .run(|input| {
            SeriesIndex::parse(
                &String::from_utf8_lossy(input),
                Path::new("index.csv"),
                images,
                &exists,
            )
        })
        .assert_clean();
}
