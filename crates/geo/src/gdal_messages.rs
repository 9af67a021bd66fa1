//! GDAL's own diagnostics, routed into `tracing` instead of GDAL printing them to stderr.
//!
//! GDAL reports failures twice: through the return value (which the gdal crate turns into an
//! error carrying the message, and which this crate turns into a [`crate::GeoError`] naming the
//! file) and through its error handler, which by default prints `ERROR 1: ...` to stderr. The
//! second copy would clutter the one message a user should act on, so failures go to
//! `tracing::debug!`; GDAL warnings (a non-fatal problem worth knowing) go to `tracing::warn!`.

use std::sync::Once;

use gdal::errors::CplErrType;

/// Installs the handler once per process; every entry point of this crate that calls GDAL
/// calls this first.
pub(crate) fn route_to_tracing() {
    static INSTALL: Once = Once::new();
    INSTALL.call_once(|| {
        gdal::config::set_error_handler(|class, number, message| match class {
            CplErrType::Warning => tracing::warn!(target: "gdal", "GDAL: {message}"),
            CplErrType::Debug | CplErrType::None => {
                tracing::trace!(target: "gdal", "GDAL: {message}")
            }
            _ => tracing::debug!(target: "gdal", "GDAL error {number}: {message}"),
        });
    });
}

#[cfg(test)]
mod tests {
    use std::io::Write;
    use std::sync::{Arc, Mutex};

    use super::*;

    #[derive(Clone, Default)]
    struct Captured(Arc<Mutex<Vec<u8>>>);

    impl Write for Captured {
        fn write(&mut self, bytes: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(bytes);
            Ok(bytes.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn gdal_warnings_and_errors_reach_tracing() {
        let captured = Captured::default();
        let sink = captured.clone();
        let subscriber = tracing_subscriber::fmt()
            .with_max_level(tracing::Level::DEBUG)
            .with_ansi(false)
            .with_writer(move || sink.clone())
            .finish();
        tracing::subscriber::with_default(subscriber, || {
            route_to_tracing();
            // SAFETY: CPLError is GDAL's printf-style reporter; the format consumes exactly
            // the one C string passed.
            unsafe {
                gdal_sys::CPLError(
                    gdal_sys::CPLErr::CE_Warning,
                    1,
                    c"test %s".as_ptr(),
                    c"warning".as_ptr(),
                );
            }
            // SAFETY: as above.
            unsafe {
                gdal_sys::CPLError(
                    gdal_sys::CPLErr::CE_Failure,
                    4,
                    c"cannot open %s".as_ptr(),
                    c"sitecast.tif".as_ptr(),
                );
            }
        });
        let text = String::from_utf8(captured.0.lock().unwrap().clone()).unwrap();
        assert!(
            text.contains("WARN") && text.contains("GDAL: test warning"),
            "{text}"
        );
        assert!(
            text.contains("DEBUG") && text.contains("sitecast.tif"),
            "{text}"
        );
    }
}
