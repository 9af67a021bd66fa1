//! Images embedded in the page as `data:` URIs, so the report needs no file beside it.

use std::path::Path;

use base64::Engine;

use crate::error::ReportError;
use crate::html::{escape, Html};
use crate::inputs::read_bytes;

/// The eight bytes every PNG file starts with.
const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'];

/// A PNG image, checked and encoded for the page.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Embedded {
    /// Width, pixels (from the PNG header).
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// `data:image/png;base64,…`.
    pub data_uri: String,
}

impl Embedded {
    /// Checks that `bytes` are a PNG (signature and header) and encodes them; `path` names
    /// the file in the error.
    pub fn png(bytes: &[u8], path: &Path) -> Result<Embedded, ReportError> {
        let malformed = |reason: &str| ReportError::Malformed {
            path: path.to_path_buf(),
            reason: reason.to_string(),
        };
        if bytes.len() < 24 || bytes[..8] != PNG_SIGNATURE {
            return Err(malformed("not a PNG image (no PNG signature)"));
        }
        if &bytes[12..16] != b"IHDR" {
            return Err(malformed("not a PNG image (no IHDR header chunk)"));
        }
        let be = |at: usize| u32::from_be_bytes(bytes[at..at + 4].try_into().expect("4 bytes"));
        let (width, height) = (be(16), be(20));
        if width == 0 || height == 0 {
            return Err(malformed(&format!(
                "PNG header gives a {width} × {height} image"
            )));
        }
        let data = base64::engine::general_purpose::STANDARD.encode(bytes);
        Ok(Embedded {
            width,
            height,
            data_uri: format!("data:image/png;base64,{data}"),
        })
    }

    /// Reads and embeds a PNG file; `None` when it does not exist.
    pub fn read_png(path: &Path) -> Result<Option<Embedded>, ReportError> {
        read_bytes(path)?
            .map(|bytes| Embedded::png(&bytes, path))
            .transpose()
    }

    /// `<figure>` with the image, its alternative text and a caption; `class` sizes it
    /// (`map` for image-space maps, `chart` for charts).
    pub fn figure(&self, class: &str, alt: &str, caption: Html) -> Html {
        Html::markup(format!(
            "<figure class=\"{class}\"><img src=\"{}\" width=\"{}\" height=\"{}\" alt=\"{}\">\
             <figcaption>{}</figcaption></figure>\n",
            self.data_uri,
            self.width,
            self.height,
            escape(alt),
            caption.as_str()
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A valid 1 × 1 grey PNG.
    fn tiny_png() -> Vec<u8> {
        let mut png = PNG_SIGNATURE.to_vec();
        let chunk = |png: &mut Vec<u8>, kind: &[u8], data: &[u8]| {
            png.extend((data.len() as u32).to_be_bytes());
            let start = png.len();
            png.extend(kind);
            png.extend(data);
            let crc = crc32(&png[start..]);
            png.extend(crc.to_be_bytes());
        };
        chunk(&mut png, b"IHDR", &[0, 0, 0, 1, 0, 0, 0, 1, 8, 0, 0, 0, 0]);
        // zlib stream of the one row: filter 0, value 128 (stored block).
        chunk(
            &mut png,
            b"IDAT",
            &[
                0x78, 0x01, 0x01, 0x02, 0x00, 0xfd, 0xff, 0x00, 0x80, 0x00, 0x82, 0x00, 0x81,
            ],
        );
        chunk(&mut png, b"IEND", &[]);
        png
    }

    fn crc32(bytes: &[u8]) -> u32 {
        let mut crc = !0u32;
        for &b in bytes {
            crc ^= u32::from(b);
            for _ in 0..8 {
                crc = if crc & 1 == 1 {
                    (crc >> 1) ^ 0xEDB8_8320
                } else {
                    crc >> 1
                };
            }
        }
        !crc
    }

    #[test]
    fn a_png_becomes_a_data_uri_with_its_size() {
        let png = tiny_png();
        let e = Embedded::png(&png, Path::new("depth.png")).unwrap();
        assert_eq!((e.width, e.height), (1, 1));
        let encoded = e.data_uri.strip_prefix("data:image/png;base64,").unwrap();
        assert_eq!(
            base64::engine::general_purpose::STANDARD
                .decode(encoded)
                .unwrap(),
            png
        );
        let figure = e.figure("map", "a \"map\"", Html::text("caption <b>"));
        assert!(figure.as_str().contains("alt=\"a &quot;map&quot;\""));
        assert!(figure.as_str().contains("caption &lt;b&gt;"));
        assert!(figure.as_str().contains("width=\"1\" height=\"1\""));
    }

    #[test]
    fn a_file_that_is_not_a_png_is_malformed_and_named() {
        let err =
            Embedded::png(b"GIF89a, not what the name says", Path::new("ids.png")).unwrap_err();
        assert!(err.is_bad_input());
        assert_eq!(
            err.to_string(),
            "'ids.png' is malformed: not a PNG image (no PNG signature)"
        );
    }

    #[test]
    fn a_missing_image_is_none() {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(
            Embedded::read_png(&dir.path().join("sky.png")).unwrap(),
            None
        );
    }
}
