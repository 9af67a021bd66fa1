//! Atomic output files, the one way every sitecast crate writes a result.
//!
//! A result is written under a temporary name in its destination folder, flushed, and renamed
//! onto the final name (an atomic replace on one filesystem). Readers see the old file or the
//! new one, never a partial one, and a failed or interrupted run leaves nothing under the final
//! name. Three forms:
//!
//! - [`write_bytes`] for content built in memory (JSON, CSV, text);
//! - [`write_via_path`] for writers that need a path of their own (GDAL, image encoders): they
//!   write to a path with the final file name inside a temporary folder next to the target;
//! - [`OutputSet`] for a command that writes several files into one folder (a scene, depth
//!   maps): every file is written into a staging folder first, and they are moved into place
//!   only when all are complete, so a failure leaves the previous set as it was.
//!
//! Staging names carry the process id (`.sitecast-tmp-<pid>-…`, [`staging`]): an interrupted
//! command removes its own, and a later run sweeps those of processes that no longer exist.
//!
//! ```
//! let dir = tempfile::tempdir().unwrap();
//! let path = dir.path().join("camera.json");
//! sitecast_output::write_bytes(&path, b"{}").unwrap();
//! assert_eq!(std::fs::read(&path).unwrap(), b"{}");
//!
//! // A writer that fails leaves nothing behind.
//! let failed = sitecast_output::write_via_path(&dir.path().join("dtm.tif"), |tmp| {
//!     std::fs::write(tmp, b"half a raster").unwrap();
//!     Err("disk full")
//! });
//! assert!(failed.is_err());
//! assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
//! ```

mod set;
pub mod staging;

use std::fs;
use std::io::{self, Write};
use std::path::Path;

pub use set::OutputSet;

/// Writes `contents` to `path` atomically. The new file keeps the permissions of the file it
/// replaces, or gets those of an ordinary new file (0644 before the umask), not the 0600 of a
/// temporary file.
pub fn write_bytes(path: &Path, contents: &[u8]) -> io::Result<()> {
    let dir = destination_dir(path)?;
    let (mut tmp, _registered) = staging::file_in(dir)?;
    tmp.write_all(contents)?;
    tmp.as_file().sync_all()?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let permissions = fs::metadata(path)
            .map(|m| m.permissions())
            .unwrap_or_else(|_| fs::Permissions::from_mode(0o644));
        tmp.as_file().set_permissions(permissions)?;
    }
    tmp.persist(path).map_err(|e| e.error)?;
    Ok(())
}

/// Why [`write_via_path`] failed: the file system, or the writer itself.
#[derive(Debug)]
pub enum ViaPathError<E> {
    /// Creating the temporary folder or renaming the result failed.
    Io(io::Error),
    /// The writer returned an error.
    Writer(E),
}

impl<E: std::fmt::Display> std::fmt::Display for ViaPathError<E> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ViaPathError::Io(e) => e.fmt(f),
            ViaPathError::Writer(e) => e.fmt(f),
        }
    }
}

impl<E: std::fmt::Debug + std::fmt::Display> std::error::Error for ViaPathError<E> {}

/// Runs `write` on a temporary path that has `path`'s file name (so extension-driven writers
/// pick the right format) inside a temporary folder next to `path`, then renames the result
/// onto `path`. The temporary folder is removed whatever happens.
pub fn write_via_path<E>(
    path: &Path,
    write: impl FnOnce(&Path) -> Result<(), E>,
) -> Result<(), ViaPathError<E>> {
    let file_name = path.file_name().ok_or_else(|| {
        ViaPathError::Io(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("'{}' does not name a file", path.display()),
        ))
    })?;
    let dir = destination_dir(path).map_err(ViaPathError::Io)?;
    let (tmp_dir, _registered) = staging::folder_in(dir).map_err(ViaPathError::Io)?;
    let tmp_path = tmp_dir.path().join(file_name);
    write(&tmp_path).map_err(ViaPathError::Writer)?;
    fs::rename(&tmp_path, path).map_err(ViaPathError::Io)?;
    Ok(())
}

/// The folder a file is written into; it must exist (creating folders is the caller's choice).
fn destination_dir(path: &Path) -> io::Result<&Path> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    if dir.is_dir() {
        Ok(dir)
    } else {
        Err(io::Error::new(
            io::ErrorKind::NotFound,
            format!("folder '{}' does not exist; create it first", dir.display()),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_an_existing_file_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.json");
        write_bytes(&path, b"old").unwrap();
        write_bytes(&path, b"new").unwrap();
        assert_eq!(fs::read(&path).unwrap(), b"new");
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[cfg(unix)]
    #[test]
    fn new_files_are_not_private() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.json");
        write_bytes(&path, b"x").unwrap();
        let mode = fs::metadata(&path).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o644);
    }

    #[test]
    fn missing_folder_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("missing").join("a.json");
        let err = write_bytes(&path, b"x").unwrap_err();
        assert!(err.to_string().contains("missing"), "{err}");
        assert!(!path.exists());
    }

    #[test]
    fn path_writer_result_lands_under_the_final_name() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("dtm.tif");
        write_via_path(&path, |tmp| {
            assert_eq!(tmp.file_name(), path.file_name());
            assert_ne!(tmp, path.as_path());
            fs::write(tmp, b"raster")
        })
        .unwrap();
        assert_eq!(fs::read(&path).unwrap(), b"raster");
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1);
    }
}
