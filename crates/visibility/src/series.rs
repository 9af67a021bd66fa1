//! Image series: a folder of images and its `index.csv`, read row by row and image by image.
//!
//! **The index** (docs/formats.md, "Image series"): a CSV file with a header naming its
//! columns, `file,time[,visibility_m][,luminance_cd_m2][,clear_sky]` in any order (matched by
//! name, case-insensitively; other columns are ignored). `file` is relative to the images
//! folder (or absolute), `time` an ISO 8601 time **with** its UTC offset
//! ([`crate::parse_time`]), `visibility_m` the meteorological visibility in metres (> 0),
//! `luminance_cd_m2` a measured sky luminance in cd/m² (≥ 0, the paper's luminance meter),
//! `clear_sky` a flag (`true`/`false`, `yes`/`no`, `1`/`0`). An empty optional field means
//! "not known". Fields may be quoted (RFC 4180); blank lines and lines starting with `#` are
//! skipped.
//!
//! **Bad rows are skipped, never fatal**: a row whose file is empty or missing, whose time is
//! invalid, whose number of fields is not the header's, that names the same file as an
//! earlier row, or (later, when it is decoded) whose image is unreadable or of the wrong size,
//! becomes a [`RowNote`] in [`SeriesIndex::skipped`] naming its line and the reason, and the
//! rest of the series is used. **A bad optional value is not a bad image**: a `visibility_m`,
//! `luminance_cd_m2` or `clear_sky` that cannot be read is taken as "not known" and noted in
//! [`SeriesIndex::notes`], and the image is still used (a bad ground truth must not stop an
//! image being estimated); so is a time already taken by an earlier row. Only an unreadable
//! index, a header without `file` and `time`, or an index without a single data row, is an
//! error.
//!
//! **Images** ([`read_luminance`]): PNG, JPEG or TIFF, 8- or 16-bit (or float), grey or
//! colour, decoded one at a time into a [`LuminanceImage`]: one `f32` per pixel, the code
//! value divided by the format's full scale (255 or 65535), so in [0, 1]. Colour images are
//! reduced to luminance with the Rec. 709 weights `Y = 0.2126 R + 0.7152 G + 0.0722 B`
//! applied to the stored code values as they are — "linear-ish": no sRGB or gamma curve is
//! undone, because a camera's real response is unknown and the paper's sensor model (eq. 17)
//! takes it as linear. Pearson's r is unchanged by the gain and offset of an affine
//! response, not by its curvature. Alpha channels are ignored. A colour (YCbCr) JPEG is
//! read as the luma it codes (BT.601 weights 0.299, 0.587, 0.114), which is half the
//! decoding.

use std::collections::HashMap;
use std::fmt;
use std::path::{Path, PathBuf};

use chrono::{DateTime, FixedOffset};

use crate::time::parse_time;

/// The fatal errors of reading an index (bad rows are not errors: see [`RowNote`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SeriesError {
    /// The index file cannot be read.
    #[error("cannot read index '{path}': {reason}")]
    Read {
        /// The index.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The header is missing or unusable.
    #[error("index '{path}' line {line}: {reason}")]
    Header {
        /// The index.
        path: PathBuf,
        /// The header's line number, from 1.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// The images folder is not a folder.
    #[error("images folder '{path}' {reason}")]
    ImagesDir {
        /// The folder.
        path: PathBuf,
        /// Why it cannot be used.
        reason: String,
    },
}

/// An image that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ImageError {
    /// The file cannot be opened or decoded.
    #[error("cannot read image '{path}': {reason}")]
    Unreadable {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The image is not the size of the series' camera.
    #[error("image '{path}' is {width} × {height} pixels, expected {expected_width} × {expected_height}")]
    WrongSize {
        /// The file.
        path: PathBuf,
        /// Its width.
        width: u32,
        /// Its height.
        height: u32,
        /// The expected width.
        expected_width: u32,
        /// The expected height.
        expected_height: u32,
    },
}

/// Which optional columns an index has.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct IndexColumns {
    /// `visibility_m` is present.
    pub visibility_m: bool,
    /// `luminance_cd_m2` is present.
    pub luminance_cd_m2: bool,
    /// `clear_sky` is present.
    pub clear_sky: bool,
}

/// One usable row of an index.
#[derive(Debug, Clone, PartialEq)]
pub struct SeriesRow {
    /// Line number in the index, from 1 (the header is line 1 unless comments precede it).
    pub line: usize,
    /// The `file` field as written.
    pub file: String,
    /// The image's path (the images folder joined with `file`).
    pub path: PathBuf,
    /// The instant the image was taken.
    pub time: DateTime<FixedOffset>,
    /// Meteorological visibility, metres, if given.
    pub visibility_m: Option<f64>,
    /// Measured sky luminance, cd/m², if given.
    pub luminance_cd_m2: Option<f64>,
    /// The clear-sky flag, if given.
    pub clear_sky: Option<bool>,
}

/// A problem with one row of an index: why it was left out, or what of it was not used.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RowNote {
    /// Line number in the index, from 1.
    pub line: usize,
    /// The `file` field, as far as it could be read (may be empty).
    pub file: String,
    /// What is wrong.
    pub reason: String,
}

impl fmt::Display for RowNote {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.file.is_empty() {
            write!(f, "line {}: {}", self.line, self.reason)
        } else {
            write!(f, "line {} ({}): {}", self.line, self.file, self.reason)
        }
    }
}

/// A parsed index: its usable rows, in file order, and the rows skipped while parsing.
#[derive(Debug, Clone, PartialEq)]
pub struct SeriesIndex {
    /// Where the index came from (for messages).
    pub source: PathBuf,
    /// The folder `file` fields are relative to.
    pub images_dir: PathBuf,
    /// The optional columns present in the header.
    pub columns: IndexColumns,
    /// Usable rows.
    pub rows: Vec<SeriesRow>,
    /// Rows skipped while parsing (bad fields, missing files), in line order.
    pub skipped: Vec<RowNote>,
    /// Rows used with a problem (an optional value taken as unknown, a repeated time), in
    /// line order.
    pub notes: Vec<RowNote>,
}

impl SeriesIndex {
    /// Reads `index` (an `index.csv`) for the images in `images_dir`, checking that each
    /// row's file exists.
    ///
    /// # Errors
    /// [`SeriesError`] when the index cannot be read, has no usable header, or
    /// `images_dir` is not a folder. Bad rows are returned in [`SeriesIndex::skipped`].
    pub fn read(index: &Path, images_dir: &Path) -> Result<Self, SeriesError> {
        if !images_dir.is_dir() {
            return Err(SeriesError::ImagesDir {
                path: images_dir.to_path_buf(),
                reason: if images_dir.exists() {
                    "is not a folder".into()
                } else {
                    "does not exist".into()
                },
            });
        }
        Self::parse(&read_text(index)?, index, images_dir, &|p| p.is_file())
    }

    /// Reads `index` for its times and values alone, without looking for its images (which
    /// need not be on this machine): what scoring estimates against the ground truth needs.
    /// `file` fields are taken relative to the index's folder.
    ///
    /// # Errors
    /// As [`SeriesIndex::read`], but never [`SeriesError::ImagesDir`].
    pub fn read_values(index: &Path) -> Result<Self, SeriesError> {
        let folder = index.parent().unwrap_or(Path::new(""));
        Self::parse(&read_text(index)?, index, folder, &|_| true)
    }

    /// Parses index text; `file_exists` decides whether a row's image is there (the file
    /// system for [`SeriesIndex::read`]).
    ///
    /// # Errors
    /// [`SeriesError::Header`] when no header line is found or it lacks `file` or `time`,
    /// or names a column twice.
    pub fn parse(
        text: &str,
        source: &Path,
        images_dir: &Path,
        file_exists: &dyn Fn(&Path) -> bool,
    ) -> Result<Self, SeriesError> {
        let header_error = |line: usize, reason: String| SeriesError::Header {
            path: source.to_path_buf(),
            line,
            reason,
        };
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l.trim_start_matches('\u{feff}')))
            .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'));
        let Some((header_line, header)) = lines.next() else {
            return Err(header_error(
                1,
                "empty index: expected a header 'file,time[,visibility_m][,luminance_cd_m2][,clear_sky]'"
                    .into(),
            ));
        };
        let names = split_csv_line(header).map_err(|e| header_error(header_line, e))?;
        let column = |name: &str| -> Result<Option<usize>, SeriesError> {
            let found: Vec<usize> = names
                .iter()
                .enumerate()
                .filter(|(_, n)| n.trim().eq_ignore_ascii_case(name))
                .map(|(i, _)| i)
                .collect();
            match found.len() {
                0 => Ok(None),
                1 => Ok(Some(found[0])),
                _ => Err(header_error(
                    header_line,
                    format!("column '{name}' appears {} times", found.len()),
                )),
            }
        };
        let file_col = column("file")?;
        let time_col = column("time")?;
        let visibility_col = column("visibility_m")?;
        let luminance_col = column("luminance_cd_m2")?;
        let clear_col = column("clear_sky")?;
        let (Some(file_col), Some(time_col)) = (file_col, time_col) else {
            let missing: Vec<&str> = [("file", file_col), ("time", time_col)]
                .iter()
                .filter(|(_, c)| c.is_none())
                .map(|(n, _)| *n)
                .collect();
            return Err(header_error(
                header_line,
                format!(
                    "the header '{}' has no {} column; expected \
                     'file,time[,visibility_m][,luminance_cd_m2][,clear_sky]'",
                    header.trim(),
                    missing.join(" or ")
                ),
            ));
        };
        let mut index = SeriesIndex {
            source: source.to_path_buf(),
            images_dir: images_dir.to_path_buf(),
            columns: IndexColumns {
                visibility_m: visibility_col.is_some(),
                luminance_cd_m2: luminance_col.is_some(),
                clear_sky: clear_col.is_some(),
            },
            rows: Vec::new(),
            skipped: Vec::new(),
            notes: Vec::new(),
        };
        // The first line of each file and of each time, to name repeats.
        let mut file_lines: HashMap<String, usize> = HashMap::new();
        let mut time_lines: HashMap<DateTime<FixedOffset>, usize> = HashMap::new();
        let mut data_lines = 0usize;
        for (line, raw) in lines {
            data_lines += 1;
            let fields = match split_csv_line(raw) {
                Ok(f) => f,
                Err(reason) => {
                    index.skipped.push(RowNote {
                        line,
                        file: String::new(),
                        reason,
                    });
                    continue;
                }
            };
            let file = fields
                .get(file_col)
                .map(|s| s.trim())
                .unwrap_or("")
                .to_string();
            if fields.len() != names.len() {
                index.skipped.push(RowNote {
                    line,
                    file,
                    reason: format!(
                        "has {} fields where the header has {}",
                        fields.len(),
                        names.len()
                    ),
                });
                continue;
            }
            let columns = RowColumns {
                time: time_col,
                visibility_m: visibility_col,
                luminance_cd_m2: luminance_col,
                clear_sky: clear_col,
            };
            match parse_row(&fields, line, &file, images_dir, columns, file_exists) {
                Ok(_) if file_lines.contains_key(&file) => {
                    let first = file_lines[&file];
                    index.skipped.push(RowNote {
                        line,
                        reason: format!("names the same file as line {first}"),
                        file,
                    });
                }
                Ok((row, bad_values)) => {
                    file_lines.insert(file.clone(), line);
                    if let Some(&first) = time_lines.get(&row.time) {
                        index.notes.push(RowNote {
                            line,
                            file: file.clone(),
                            reason: format!("has the same time as line {first}"),
                        });
                    } else {
                        time_lines.insert(row.time, line);
                    }
                    index
                        .notes
                        .extend(bad_values.into_iter().map(|reason| RowNote {
                            line,
                            file: file.clone(),
                            reason: format!("{reason}: taken as not known"),
                        }));
                    index.rows.push(row);
                }
                Err(reason) => index.skipped.push(RowNote { line, file, reason }),
            }
        }
        if data_lines == 0 {
            return Err(header_error(
                header_line,
                "the index has a header but no rows: there is no image to use".into(),
            ));
        }
        Ok(index)
    }
}

/// An index file's text.
fn read_text(index: &Path) -> Result<String, SeriesError> {
    let bytes = std::fs::read(index).map_err(|e| SeriesError::Read {
        path: index.to_path_buf(),
        reason: e.to_string(),
    })?;
    String::from_utf8(bytes).map_err(|e| SeriesError::Read {
        path: index.to_path_buf(),
        reason: format!("not UTF-8 text ({e})"),
    })
}

/// Where a row's fields are, after `file`.
#[derive(Clone, Copy)]
struct RowColumns {
    time: usize,
    visibility_m: Option<usize>,
    luminance_cd_m2: Option<usize>,
    clear_sky: Option<usize>,
}

/// A row's usable fields, and the reasons of the optional values it could not read (each then
/// `None`); an `Err` is why the whole row cannot be used.
fn parse_row(
    fields: &[String],
    line: usize,
    file: &str,
    images_dir: &Path,
    columns: RowColumns,
    file_exists: &dyn Fn(&Path) -> bool,
) -> Result<(SeriesRow, Vec<String>), String> {
    let field = |c: usize| fields.get(c).map(|s| s.trim()).unwrap_or("");
    if file.is_empty() {
        return Err("empty 'file' field".into());
    }
    let time_text = field(columns.time);
    if time_text.is_empty() {
        return Err("empty 'time' field".into());
    }
    let time = parse_time(time_text).map_err(|e| format!("column 'time': {e}"))?;
    let path = images_dir.join(file);
    if !file_exists(&path) {
        return Err(format!("image '{}' not found", path.display()));
    }
    let mut bad_values = Vec::new();
    let mut number = |col: Option<usize>, name: &str, min_exclusive: bool| -> Option<f64> {
        let text = field(col?);
        if text.is_empty() {
            return None;
        }
        let Ok(v) = text.parse::<f64>() else {
            bad_values.push(format!("column '{name}': '{text}' is not a number"));
            return None;
        };
        let ok = v.is_finite() && if min_exclusive { v > 0.0 } else { v >= 0.0 };
        if !ok {
            bad_values.push(format!(
                "column '{name}': {text} is out of range (expected a finite number {})",
                if min_exclusive { "> 0" } else { "≥ 0" }
            ));
            return None;
        }
        Some(v)
    };
    let visibility_m = number(columns.visibility_m, "visibility_m", true);
    let luminance_cd_m2 = number(columns.luminance_cd_m2, "luminance_cd_m2", false);
    let clear_sky = columns.clear_sky.and_then(|c| match parse_flag(field(c)) {
        Ok(flag) => flag,
        Err(t) => {
            bad_values.push(format!(
                "column 'clear_sky': '{t}' is not true/false, yes/no or 1/0"
            ));
            None
        }
    });
    let row = SeriesRow {
        line,
        file: file.to_string(),
        path,
        time,
        visibility_m,
        luminance_cd_m2,
        clear_sky,
    };
    Ok((row, bad_values))
}

fn parse_flag(text: &str) -> Result<Option<bool>, String> {
    match text.to_ascii_lowercase().as_str() {
        "" => Ok(None),
        "true" | "yes" | "y" | "1" | "t" => Ok(Some(true)),
        "false" | "no" | "n" | "0" | "f" => Ok(Some(false)),
        _ => Err(text.to_string()),
    }
}

/// Splits one CSV line into fields (RFC 4180 quoting: `"a,b"`, `"say ""hi"""`).
pub fn split_csv_line(line: &str) -> Result<Vec<String>, String> {
    let line = line.strip_suffix('\r').unwrap_or(line);
    let mut fields = Vec::new();
    let mut current = String::new();
    let mut chars = line.chars().peekable();
    let mut in_quotes = false;
    let mut quoted_field = false;
    while let Some(c) = chars.next() {
        if in_quotes {
            if c == '"' {
                if chars.peek() == Some(&'"') {
                    current.push('"');
                    chars.next();
                } else {
                    in_quotes = false;
                }
            } else {
                current.push(c);
            }
        } else if c == '"' && current.trim().is_empty() && !quoted_field {
            current.clear();
            in_quotes = true;
            quoted_field = true;
        } else if c == ',' {
            fields.push(std::mem::take(&mut current));
            quoted_field = false;
        } else if quoted_field && !c.is_whitespace() {
            return Err(format!("text after a closing quote: '{line}'"));
        } else {
            current.push(c);
        }
    }
    if in_quotes {
        return Err(
            "unterminated quoted field (line breaks inside fields are not supported)".into(),
        );
    }
    fields.push(current);
    Ok(fields)
}

/// One image reduced to luminance: row-major, `width × height` values in [0, 1] (see the
/// module documentation for the conversion).
#[derive(Debug, Clone, PartialEq)]
pub struct LuminanceImage {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// One value per pixel, row by row.
    pub values: Vec<f32>,
}

/// Rec. 709 luma weights (R, G, B).
pub const REC709_WEIGHTS: [f32; 3] = [0.2126, 0.7152, 0.0722];

/// [`LuminanceImage`] in half the memory: `value = values[i] / 65535 × full_scale`. Integer
/// formats are held exactly (8-bit `v` as `257 v`, 16-bit as is) with `full_scale` 1; colour
/// luminance is rounded to 1/65535; float images are scaled by their largest value (at
/// least 1).
#[derive(Debug, Clone, PartialEq)]
pub struct LuminanceImage16 {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// One value per pixel, row by row.
    pub values: Vec<u16>,
    /// The value of 65535.
    pub full_scale: f32,
}

impl LuminanceImage16 {
    /// The value of one stored level, `full_scale / 65535`.
    pub fn unit(&self) -> f32 {
        self.full_scale / 65535.0
    }
}

/// An image's luminance as integer levels, in the least memory that holds them exactly:
/// 8-bit grey images (and the luma of JPEGs) as their bytes, every other format as a
/// [`LuminanceImage16`]. The Lambertian map holds its batches of images so: an 8-bit image
/// costs neither a conversion nor twice its memory.
#[derive(Debug, Clone, PartialEq)]
pub enum LuminanceLevels {
    /// 8-bit levels, row by row: the value of level `v` is `v / 255`.
    Eight {
        /// Width, pixels.
        width: u32,
        /// Height, pixels.
        height: u32,
        /// One level per pixel.
        values: Vec<u8>,
    },
    /// 16-bit levels.
    Sixteen(LuminanceImage16),
}

impl LuminanceLevels {
    /// The value of one level.
    pub fn unit(&self) -> f64 {
        match self {
            LuminanceLevels::Eight { .. } => 1.0 / 255.0,
            LuminanceLevels::Sixteen(image) => f64::from(image.unit()),
        }
    }

    /// The level of pixel `p` (row-major).
    ///
    /// # Panics
    /// When `p` is not a pixel of the image.
    pub fn level(&self, p: usize) -> u16 {
        match self {
            LuminanceLevels::Eight { values, .. } => u16::from(values[p]),
            LuminanceLevels::Sixteen(image) => image.values[p],
        }
    }

    /// Pixels.
    pub fn len(&self) -> usize {
        match self {
            LuminanceLevels::Eight { values, .. } => values.len(),
            LuminanceLevels::Sixteen(image) => image.values.len(),
        }
    }

    /// Whether the image has no pixel.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The memory of 8-bit levels, for [`read_luminance_levels`] to decode the next image
    /// into (empty for 16-bit ones).
    pub fn into_buffer(self) -> Vec<u8> {
        match self {
            LuminanceLevels::Eight { values, .. } => values,
            LuminanceLevels::Sixteen(_) => Vec::new(),
        }
    }
}

/// [`read_luminance`] into [`LuminanceLevels`], without an `f32` image in between for
/// integer formats; 8-bit levels are decoded into `buffer`'s memory (taken; `Vec::new()`
/// for fresh memory — a series reader hands back the buffers of images it is done with,
/// see [`LuminanceLevels::into_buffer`]).
///
/// # Errors
/// As [`read_luminance`].
pub fn read_luminance_levels(
    path: &Path,
    expected: Option<(u32, u32)>,
    buffer: Vec<u8>,
) -> Result<LuminanceLevels, ImageError> {
    decode_checked(path, expected, buffer).map(|decoded| match decoded {
        image::DynamicImage::ImageLuma8(grey) => LuminanceLevels::Eight {
            width: grey.width(),
            height: grey.height(),
            values: grey.into_raw(),
        },
        other => LuminanceLevels::Sixteen(luminance16_of(&other)),
    })
}

/// The luminance of a decoded image as [`LuminanceImage16`].
pub fn luminance16_of(image: &image::DynamicImage) -> LuminanceImage16 {
    use image::DynamicImage as D;
    let (width, height) = (image.width(), image.height());
    let [wr, wg, wb] = REC709_WEIGHTS;
    // 8-bit colour in fixed point, the weights × 257 (8-bit code values to 16-bit levels) ×
    // 2¹⁶, rounded, blue's making the sum exactly 257 · 2¹⁶ so that white is 65535: within
    // 0.006 of a level of the exact weighted sum (three weights off by ≤ 0.5 / 2¹⁶ × 255),
    // and 5–10 times faster than the same in f32 with saturating casts (the colour
    // conversion had cost the Lambertian map of colour JPEGs 70 % of the decoding time).
    const FULL: u32 = 257 << 16;
    let cr = (f64::from(wr) * f64::from(FULL)).round() as u32;
    let cg = (f64::from(wg) * f64::from(FULL)).round() as u32;
    let cb = FULL - cr - cg;
    // At most 255 · 257 · 2¹⁶ + 2¹⁵ < 2³².
    let y8 = |p: &[u8]| {
        ((cr * u32::from(p[0]) + cg * u32::from(p[1]) + cb * u32::from(p[2]) + (1 << 15)) >> 16)
            as u16
    };
    let y16 = |p: &[u16]| {
        (wr * f32::from(p[0]) + wg * f32::from(p[1]) + wb * f32::from(p[2]) + 0.5) as u16
    };
    let values: Vec<u16> = match image {
        D::ImageLuma8(img) => img.as_raw().iter().map(|&v| u16::from(v) * 257).collect(),
        D::ImageLumaA8(img) => img
            .as_raw()
            .chunks_exact(2)
            .map(|p| u16::from(p[0]) * 257)
            .collect(),
        D::ImageRgb8(img) => img.as_raw().chunks_exact(3).map(y8).collect(),
        D::ImageRgba8(img) => img.as_raw().chunks_exact(4).map(y8).collect(),
        D::ImageLuma16(img) => img.as_raw().clone(),
        D::ImageLumaA16(img) => img.as_raw().chunks_exact(2).map(|p| p[0]).collect(),
        D::ImageRgb16(img) => img.as_raw().chunks_exact(3).map(y16).collect(),
        D::ImageRgba16(img) => img.as_raw().chunks_exact(4).map(y16).collect(),
        other => {
            let f = luminance_of(other);
            let max = f
                .values
                .chunks(64)
                .map(|c| c.iter().copied().fold(1.0f32, f32::max))
                .fold(1.0f32, f32::max);
            let k = 65535.0 / max;
            return LuminanceImage16 {
                width,
                height,
                values: f.values.iter().map(|&v| (v * k + 0.5) as u16).collect(),
                full_scale: max,
            };
        }
    };
    LuminanceImage16 {
        width,
        height,
        values,
        full_scale: 1.0,
    }
}

/// Reads an image as luminance, checking its size when `expected` is given.
///
/// # Errors
/// [`ImageError::Unreadable`] when the file cannot be opened or decoded;
/// [`ImageError::WrongSize`] when it is not `expected` = (width, height).
pub fn read_luminance(
    path: &Path,
    expected: Option<(u32, u32)>,
) -> Result<LuminanceImage, ImageError> {
    decode_checked(path, expected, Vec::new()).map(|decoded| luminance_of(&decoded))
}

/// A YCbCr or grey JPEG's luma Y′ alone, as it is coded (`None` for other colour spaces,
/// left to the generic decoder): the chroma is neither transformed nor upsampled, nor the
/// colour recombined, which halves the decoding of a colour image. Y′ is BT.601's weighted
/// sum of the gamma-encoded R′G′B′ (0.299, 0.587, 0.114), where other colour formats get
/// Rec. 709's ([`REC709_WEIGHTS`]); both are luma, and a series is one format.
fn decode_jpeg_luma(
    bytes: &[u8],
    path: &Path,
    expected: Option<(u32, u32)>,
    buffer: &mut Vec<u8>,
) -> Result<Option<image::DynamicImage>, ImageError> {
    use zune_core::colorspace::ColorSpace;
    let unreadable = |reason: String| unreadable(path, reason);
    let options = zune_core::options::DecoderOptions::default()
        .set_strict_mode(false)
        .set_max_width(usize::MAX)
        .set_max_height(usize::MAX)
        .jpeg_set_out_colorspace(ColorSpace::Luma);
    let mut decoder = zune_jpeg::JpegDecoder::new_with_options(
        zune_core::bytestream::ZCursor::new(bytes),
        options,
    );
    decoder
        .decode_headers()
        .map_err(|e| unreadable(format!("{e:?}")))?;
    if !matches!(
        decoder.input_colorspace(),
        Some(ColorSpace::YCbCr | ColorSpace::Luma)
    ) {
        return Ok(None);
    }
    let (w, h) = decoder.dimensions().expect("headers decoded");
    let dims = (w as u32, h as u32);
    if let Some(want) = expected.filter(|want| *want != dims) {
        return Err(wrong_size(path, dims, want));
    }
    let mut luma = std::mem::take(buffer);
    luma.resize(dims.0 as usize * dims.1 as usize, 0);
    decoder
        .decode_into(&mut luma)
        .map_err(|e| unreadable(format!("{e:?}")))?;
    image::GrayImage::from_raw(dims.0, dims.1, luma)
        .map(|g| Some(image::DynamicImage::ImageLuma8(g)))
        .ok_or_else(|| unreadable("the JPEG decoder returned a short image".into()))
}

/// Decodes an image, refusing a wrong size from its header before decoding it; an 8-bit
/// grey result (8-bit grey images, the luma of JPEGs) is decoded into `buffer`'s memory
/// (taken; pass `Vec::new()` for fresh memory). The Lambertian map hands back the buffers
/// of images it is done with: freed blocks of this size go back to the operating system,
/// and decoding into fresh ones page-faulted and cleared every page of every image again
/// (a tenth of the map's time on 8-bit PNGs).
fn decode_checked(
    path: &Path,
    expected: Option<(u32, u32)>,
    mut buffer: Vec<u8>,
) -> Result<image::DynamicImage, ImageError> {
    use std::io::Read;
    let unreadable = |reason: String| unreadable(path, reason);
    let reader = image::ImageReader::open(path)
        .map_err(|e| unreadable(e.to_string()))?
        .with_guessed_format()
        .map_err(|e| unreadable(e.to_string()))?;
    if reader.format() != Some(image::ImageFormat::Jpeg) {
        return decode_with(reader, path, expected, buffer);
    }
    // A JPEG is read once, for its luma or else for the generic decoder.
    let mut bytes = Vec::new();
    reader
        .into_inner()
        .read_to_end(&mut bytes)
        .map_err(|e| unreadable(e.to_string()))?;
    if let Some(luma) = decode_jpeg_luma(&bytes, path, expected, &mut buffer)? {
        return Ok(luma);
    }
    let reader =
        image::ImageReader::with_format(std::io::Cursor::new(bytes), image::ImageFormat::Jpeg);
    decode_with(reader, path, expected, buffer)
}

/// [`decode_checked`] with the image crate's decoder for `reader`'s format.
fn decode_with<R: std::io::BufRead + std::io::Seek>(
    reader: image::ImageReader<R>,
    path: &Path,
    expected: Option<(u32, u32)>,
    mut buffer: Vec<u8>,
) -> Result<image::DynamicImage, ImageError> {
    use image::ImageDecoder;
    let unreadable = |reason: String| unreadable(path, reason);
    let decoder = reader
        .into_decoder()
        .map_err(|e| unreadable(e.to_string()))?;
    let dims = decoder.dimensions();
    if let Some(want) = expected.filter(|want| *want != dims) {
        return Err(wrong_size(path, dims, want));
    }
    if decoder.color_type() == image::ColorType::L8 {
        let bytes = usize::try_from(decoder.total_bytes())
            .map_err(|_| unreadable("too large for this machine".into()))?;
        buffer.resize(bytes, 0);
        decoder
            .read_image(&mut buffer)
            .map_err(|e| unreadable(e.to_string()))?;
        return image::GrayImage::from_raw(dims.0, dims.1, buffer)
            .map(image::DynamicImage::ImageLuma8)
            .ok_or_else(|| unreadable("the decoder returned a short image".into()));
    }
    image::DynamicImage::from_decoder(decoder).map_err(|e| unreadable(e.to_string()))
}

/// [`ImageError::Unreadable`] for `path`.
fn unreadable(path: &Path, reason: String) -> ImageError {
    ImageError::Unreadable {
        path: path.to_path_buf(),
        reason,
    }
}

fn wrong_size(path: &Path, got: (u32, u32), expected: (u32, u32)) -> ImageError {
    ImageError::WrongSize {
        path: path.to_path_buf(),
        width: got.0,
        height: got.1,
        expected_width: expected.0,
        expected_height: expected.1,
    }
}

/// The luminance of a decoded image (see the module documentation).
pub fn luminance_of(image: &image::DynamicImage) -> LuminanceImage {
    use image::DynamicImage as D;
    let (width, height) = (image.width(), image.height());
    let [wr, wg, wb] = REC709_WEIGHTS;
    let values: Vec<f32> = match image {
        D::ImageLuma8(img) => {
            let lut: Vec<f32> = (0..=255u8).map(|v| f32::from(v) / 255.0).collect();
            img.as_raw().iter().map(|&v| lut[v as usize]).collect()
        }
        D::ImageLumaA8(img) => img
            .as_raw()
            .chunks_exact(2)
            .map(|p| f32::from(p[0]) / 255.0)
            .collect(),
        D::ImageRgb8(img) => {
            let s = 1.0 / 255.0;
            img.as_raw()
                .chunks_exact(3)
                .map(|p| (wr * f32::from(p[0]) + wg * f32::from(p[1]) + wb * f32::from(p[2])) * s)
                .collect()
        }
        D::ImageRgba8(img) => {
            let s = 1.0 / 255.0;
            img.as_raw()
                .chunks_exact(4)
                .map(|p| (wr * f32::from(p[0]) + wg * f32::from(p[1]) + wb * f32::from(p[2])) * s)
                .collect()
        }
        D::ImageLuma16(img) => img
            .as_raw()
            .iter()
            .map(|&v| f32::from(v) / 65535.0)
            .collect(),
        D::ImageLumaA16(img) => img
            .as_raw()
            .chunks_exact(2)
            .map(|p| f32::from(p[0]) / 65535.0)
            .collect(),
        D::ImageRgb16(img) => {
            let s = 1.0 / 65535.0;
            img.as_raw()
                .chunks_exact(3)
                .map(|p| (wr * f32::from(p[0]) + wg * f32::from(p[1]) + wb * f32::from(p[2])) * s)
                .collect()
        }
        D::ImageRgba16(img) => {
            let s = 1.0 / 65535.0;
            img.as_raw()
                .chunks_exact(4)
                .map(|p| (wr * f32::from(p[0]) + wg * f32::from(p[1]) + wb * f32::from(p[2])) * s)
                .collect()
        }
        D::ImageRgb32F(img) => img
            .as_raw()
            .chunks_exact(3)
            .map(|p| wr * p[0] + wg * p[1] + wb * p[2])
            .collect(),
        D::ImageRgba32F(img) => img
            .as_raw()
            .chunks_exact(4)
            .map(|p| wr * p[0] + wg * p[1] + wb * p[2])
            .collect(),
        other => {
            // Formats added to `image` later: through its own conversion.
            let rgb = other.to_rgb32f();
            rgb.as_raw()
                .chunks_exact(3)
                .map(|p| wr * p[0] + wg * p[1] + wb * p[2])
                .collect()
        }
    };
    LuminanceImage {
        width,
        height,
        values,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str, existing: &[&str]) -> SeriesIndex {
        let existing: Vec<PathBuf> = existing.iter().map(|f| Path::new("imgs").join(f)).collect();
        SeriesIndex::parse(text, Path::new("index.csv"), Path::new("imgs"), &|p| {
            existing.iter().any(|e| e == p)
        })
        .unwrap()
    }

    #[test]
    fn columns_by_name_extra_ignored_and_bad_rows_skipped() {
        let text = "\
# a comment before the header
Time,camera,File,clear_sky,visibility_m
2024-03-01T10:00:00Z,cam1,a.png,yes,25000
2024-03-01T10:15:00+01:00,cam1,\"b, 2.png\",0,
2024-03-01T10:30:00,cam1,c.png,1,20000

2024-03-01T10:45:00Z,cam1,missing.png,1,20000
2024-03-01T11:00:00Z,cam1,d.png,maybe,20000
2024-03-01T11:15:00Z,cam1,e.png,1,-3
2024-03-01T11:30:00Z,cam1,f.png,1,lots
garbage-time,cam1,g.png,1,1
2024-03-01T11:45:00Z,cam1,,1,1
\"unterminated,cam1
";
        let index = parse(
            text,
            &[
                "a.png", "b, 2.png", "c.png", "d.png", "e.png", "f.png", "g.png",
            ],
        );
        assert_eq!(
            index.columns,
            IndexColumns {
                visibility_m: true,
                luminance_cd_m2: false,
                clear_sky: true
            }
        );
        // Lines 8–10 have bad optional values: used, with the value unknown and a note.
        assert_eq!(index.rows.len(), 5);
        assert_eq!(index.rows[0].line, 3);
        assert_eq!(index.rows[0].clear_sky, Some(true));
        assert_eq!(index.rows[0].visibility_m, Some(25000.0));
        assert_eq!(index.rows[1].file, "b, 2.png");
        assert_eq!(index.rows[1].path, Path::new("imgs").join("b, 2.png"));
        assert_eq!(index.rows[1].clear_sky, Some(false));
        assert_eq!(index.rows[1].visibility_m, None);
        assert_eq!(index.rows[1].time.offset().local_minus_utc(), 3600);
        let used: Vec<(usize, Option<bool>, Option<f64>)> = index.rows[2..]
            .iter()
            .map(|r| (r.line, r.clear_sky, r.visibility_m))
            .collect();
        assert_eq!(
            used,
            [
                (8, None, Some(20000.0)),
                (9, Some(true), None),
                (10, Some(true), None)
            ]
        );
        let lines: Vec<usize> = index.skipped.iter().map(|s| s.line).collect();
        assert_eq!(lines, [5, 7, 11, 12, 13]);
        let reason = |notes: &[RowNote], line: usize| {
            notes.iter().find(|s| s.line == line).unwrap().to_string()
        };
        let skipped = |line| reason(&index.skipped, line);
        let noted = |line| reason(&index.notes, line);
        assert!(skipped(5).contains("no UTC offset"), "{}", skipped(5));
        assert!(skipped(7).contains("not found"), "{}", skipped(7));
        assert!(noted(8).contains("clear_sky") && noted(8).contains("maybe"));
        assert!(noted(9).contains("visibility_m") && noted(9).contains("-3"));
        assert!(noted(10).contains("'lots' is not a number: taken as not known"));
        assert!(skipped(11).contains("garbage-time"), "{}", skipped(11));
        assert!(skipped(12).contains("empty 'file'"));
        assert!(skipped(13).contains("unterminated"));
        assert!(skipped(7).starts_with("line 7 (missing.png): "));
        assert_eq!(index.notes.len(), 3);
    }

    #[test]
    fn issue15_repeated_and_short_rows_are_named() {
        let text = "\
file,time,visibility_m
a.png,2024-03-01T10:00:00Z,100
b.png,2024-03-01T10:00:00Z,200
a.png,2024-03-01T10:30:00Z,300
c.png,2024-03-01T10:45:00Z
d.png,2024-03-01T11:00:00Z,400,extra
e.png,2024-03-01T11:15:00Z,
";
        let index = parse(text, &["a.png", "b.png", "c.png", "d.png", "e.png"]);
        let files: Vec<&str> = index.rows.iter().map(|r| r.file.as_str()).collect();
        assert_eq!(files, ["a.png", "b.png", "e.png"]);
        let skipped: Vec<String> = index.skipped.iter().map(|s| s.to_string()).collect();
        assert_eq!(
            skipped,
            [
                "line 4 (a.png): names the same file as line 2",
                "line 5 (c.png): has 2 fields where the header has 3",
                "line 6 (d.png): has 4 fields where the header has 3",
            ]
        );
        let notes: Vec<String> = index.notes.iter().map(|s| s.to_string()).collect();
        assert_eq!(notes, ["line 3 (b.png): has the same time as line 2"]);
        let header_only = SeriesIndex::parse(
            "# made by hand\nfile,time\n\n",
            Path::new("i.csv"),
            Path::new("."),
            &|_| true,
        )
        .unwrap_err()
        .to_string();
        assert_eq!(
            header_only,
            "index 'i.csv' line 2: the index has a header but no rows: there is no image to use"
        );
    }

    #[test]
    fn header_errors_are_fatal() {
        let err = |text: &str| {
            SeriesIndex::parse(text, Path::new("i.csv"), Path::new("."), &|_| true)
                .unwrap_err()
                .to_string()
        };
        assert!(err("").contains("empty index"));
        let e = err("file,when\na.png,2024-01-01T00:00Z\n");
        assert!(e.contains("i.csv") && e.contains("no time column"), "{e}");
        let e = err("name,time\n");
        assert!(e.contains("no file column"), "{e}");
        let e = err("file,time,file\n");
        assert!(e.contains("'file' appears 2 times"), "{e}");
    }

    #[test]
    fn csv_quoting() {
        assert_eq!(
            split_csv_line("a,\"b,c\",\"d\"\"e\"").unwrap(),
            ["a", "b,c", "d\"e"]
        );
        assert_eq!(split_csv_line("a,,c\r").unwrap(), ["a", "", "c"]);
        assert!(split_csv_line("\"a\"x,b").is_err());
    }

    #[test]
    fn luminance_of_every_pixel_format() {
        use image::{DynamicImage, ImageBuffer, Luma, Rgb};
        let grey = DynamicImage::ImageLuma8(ImageBuffer::from_raw(2, 1, vec![0u8, 255]).unwrap());
        assert_eq!(luminance_of(&grey).values, [0.0, 1.0]);
        let grey16: ImageBuffer<Luma<u16>, Vec<u16>> =
            ImageBuffer::from_raw(2, 1, vec![0u16, 65535]).unwrap();
        assert_eq!(
            luminance_of(&DynamicImage::ImageLuma16(grey16)).values,
            [0.0, 1.0]
        );
        let rgb: ImageBuffer<Rgb<u8>, Vec<u8>> =
            ImageBuffer::from_raw(3, 1, vec![255, 0, 0, 0, 255, 0, 0, 0, 255]).unwrap();
        let y = luminance_of(&DynamicImage::ImageRgb8(rgb)).values;
        for (v, w) in y.iter().zip(REC709_WEIGHTS) {
            assert!((v - w).abs() < 1e-6);
        }
        let rgb16: ImageBuffer<Rgb<u16>, Vec<u16>> =
            ImageBuffer::from_raw(1, 1, vec![65535, 65535, 65535]).unwrap();
        let y = luminance_of(&DynamicImage::ImageRgb16(rgb16)).values;
        assert!((y[0] - 1.0).abs() < 1e-6);
    }

    #[test]
    fn sixteen_bit_luminance_matches_the_float_one() {
        use image::{DynamicImage, ImageBuffer, Rgb, Rgb32FImage};
        let rgb: ImageBuffer<Rgb<u8>, Vec<u8>> =
            ImageBuffer::from_raw(3, 1, vec![255, 0, 0, 10, 200, 30, 255, 255, 255]).unwrap();
        let rgb16: ImageBuffer<Rgb<u16>, Vec<u16>> =
            ImageBuffer::from_raw(2, 1, vec![65535, 0, 0, 1000, 20000, 300]).unwrap();
        let float = Rgb32FImage::from_raw(2, 1, vec![0.5, 0.5, 0.5, 3.0, 3.0, 3.0]).unwrap();
        for img in [
            DynamicImage::ImageRgb8(rgb),
            DynamicImage::ImageRgb16(rgb16),
            DynamicImage::ImageRgb32F(float),
            DynamicImage::ImageLuma8(image::GrayImage::from_raw(2, 1, vec![0, 255]).unwrap()),
        ] {
            let f = luminance_of(&img);
            let q = luminance16_of(&img);
            for (a, &b) in f.values.iter().zip(&q.values) {
                let back = f32::from(b) * q.unit();
                assert!((a - back).abs() <= 1e-5 * q.full_scale, "{a} {back}");
            }
        }
        assert_eq!(
            luminance16_of(&DynamicImage::ImageLuma8(
                image::GrayImage::from_raw(2, 1, vec![1, 255]).unwrap()
            ))
            .values,
            [257, 65535]
        );
        // 8-bit colour in fixed point: grey v is 257 v exactly, and every colour of a
        // 16³ grid the weighted sum correctly rounded unless within 0.01 of a half level.
        let levels: Vec<u8> = (0..16).map(|k| (k * 17) as u8).collect();
        let mut pixels = Vec::new();
        for &r in &levels {
            for &g in &levels {
                for &b in &levels {
                    pixels.extend_from_slice(&[r, g, b]);
                }
            }
        }
        let n = (pixels.len() / 3) as u32;
        let q = luminance16_of(&DynamicImage::ImageRgb8(
            ImageBuffer::from_raw(n, 1, pixels.clone()).unwrap(),
        ));
        let w = REC709_WEIGHTS.map(f64::from);
        for (p, &y) in pixels.chunks_exact(3).zip(&q.values) {
            let exact =
                257.0 * (w[0] * f64::from(p[0]) + w[1] * f64::from(p[1]) + w[2] * f64::from(p[2]));
            if p[0] == p[1] && p[1] == p[2] {
                assert_eq!(y, 257 * u16::from(p[0]), "{p:?}");
            } else if (exact.fract() - 0.5).abs() > 0.01 {
                assert_eq!(f64::from(y), exact.round(), "{p:?}: {exact}");
            }
        }
    }

    #[test]
    fn images_are_read_checked_and_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.png");
        image::GrayImage::from_raw(3, 2, vec![0, 51, 102, 153, 204, 255])
            .unwrap()
            .save(&p)
            .unwrap();
        let img = read_luminance(&p, Some((3, 2))).unwrap();
        assert_eq!(img.values.len(), 6);
        assert!((img.values[1] - 0.2).abs() < 1e-6);
        let e = read_luminance(&p, Some((4, 2))).unwrap_err().to_string();
        assert!(
            e.contains("3 × 2") && e.contains("4 × 2") && e.contains("a.png"),
            "{e}"
        );
        let bad = dir.path().join("bad.png");
        std::fs::write(&bad, b"not a png").unwrap();
        let e = read_luminance(&bad, None).unwrap_err().to_string();
        assert!(
            e.contains("cannot read image") && e.contains("bad.png"),
            "{e}"
        );
        // A JPEG under a .png name is still decoded (the format is guessed from content).
        let jpeg = dir.path().join("j.png");
        let mut bytes = std::io::Cursor::new(Vec::new());
        image::GrayImage::from_pixel(8, 8, image::Luma([128]))
            .write_to(&mut bytes, image::ImageFormat::Jpeg)
            .unwrap();
        std::fs::write(&jpeg, bytes.into_inner()).unwrap();
        let img = read_luminance(&jpeg, Some((8, 8))).unwrap();
        assert!((img.values[0] - 128.0 / 255.0).abs() < 0.02);
    }

    /// A colour JPEG is read as its coded luma: BT.601's weights on R′G′B′, to the JPEG's
    /// own rounding (a flat colour at quality 100); a wrong size is refused from the header.
    #[test]
    fn colour_jpegs_are_read_as_their_luma() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.jpg");
        let file = std::fs::File::create(&path).unwrap();
        image::codecs::jpeg::JpegEncoder::new_with_quality(std::io::BufWriter::new(file), 100)
            .encode_image(&image::RgbImage::from_pixel(
                16,
                8,
                image::Rgb([200, 100, 50]),
            ))
            .unwrap();
        let luma = 0.299 * 200.0 + 0.587 * 100.0 + 0.114 * 50.0;
        let LuminanceLevels::Eight {
            width,
            height,
            values,
        } = read_luminance_levels(&path, Some((16, 8)), Vec::new()).unwrap()
        else {
            panic!("a JPEG's luma is 8-bit");
        };
        assert_eq!((width, height), (16, 8));
        for &v in &values {
            assert!((f64::from(v) - luma).abs() <= 1.0, "{v} vs {luma}");
        }
        let f = read_luminance(&path, None).unwrap();
        assert!((f64::from(f.values[0]) * 255.0 - luma).abs() <= 1.0);
        let e = read_luminance_levels(&path, Some((8, 8)), Vec::new())
            .unwrap_err()
            .to_string();
        assert!(e.contains("16 × 8") && e.contains("c.jpg"), "{e}");
    }
}
