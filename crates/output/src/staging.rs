//! Staging names, and their clean-up when a command is interrupted.
//!
//! Every temporary file or folder a result is staged in is named
//! `.sitecast-tmp-<pid>-<random>` beside its destination, and registered while it exists. A
//! command stopped by Ctrl-C or SIGTERM removes what is registered ([`remove_active`], called
//! by the program's signal handler); one killed outright leaves its staging behind, which
//! [`sweep_stale`] removes at the next run: a name whose process is gone is stale.

use std::fs;
use std::io;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{Duration, SystemTime};

/// The start of every staging name.
pub const PREFIX: &str = ".sitecast-tmp-";

/// A staging name without a process id (written before ids were recorded) is stale after this.
const UNOWNED_AGE: Duration = Duration::from_secs(3600);

/// The staging paths of this process that exist now.
static ACTIVE: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

/// The prefix of this process's staging names: `.sitecast-tmp-<pid>-`.
fn own_prefix() -> String {
    format!("{PREFIX}{}-", std::process::id())
}

/// A staging folder in `dir`, registered while the guard lives.
pub(crate) fn folder_in(dir: &Path) -> io::Result<(tempfile::TempDir, Registered)> {
    let folder = tempfile::Builder::new()
        .prefix(&own_prefix())
        .tempdir_in(dir)?;
    let registered = Registered::new(folder.path());
    Ok((folder, registered))
}

/// A staging file in `dir`, registered while the guard lives.
pub(crate) fn file_in(dir: &Path) -> io::Result<(tempfile::NamedTempFile, Registered)> {
    let file = tempfile::Builder::new()
        .prefix(&own_prefix())
        .tempfile_in(dir)?;
    let registered = Registered::new(file.path());
    Ok((file, registered))
}

/// A staging path registered for [`remove_active`] while this lives.
#[derive(Debug)]
pub(crate) struct Registered(PathBuf);

impl Registered {
    pub(crate) fn new(path: &Path) -> Registered {
        if let Ok(mut active) = ACTIVE.lock() {
            active.push(path.to_path_buf());
        }
        Registered(path.to_path_buf())
    }
}

impl Drop for Registered {
    fn drop(&mut self) {
        if let Ok(mut active) = ACTIVE.lock() {
            if let Some(i) = active.iter().position(|p| *p == self.0) {
                active.swap_remove(i);
            }
        }
    }
}

/// Removes every staging file and folder this process has open: for a signal handler, just
/// before the process exits. Returns how many were removed.
pub fn remove_active() -> usize {
    // A handler must not wait for a lock a writer holds forever: try, and give up.
    let Ok(active) = ACTIVE.try_lock() else {
        return 0;
    };
    remove_all(&active)
}

/// Removes each file or folder of `paths`; returns how many were removed.
fn remove_all(paths: &[PathBuf]) -> usize {
    paths
        .iter()
        .filter(|p| {
            if p.is_dir() {
                fs::remove_dir_all(p).is_ok()
            } else {
                fs::remove_file(p).is_ok()
            }
        })
        .count()
}

/// Removes the stale staging entries in `dir` and its subfolders down to `depth` levels: those
/// whose process has ended (Linux: no `/proc/<pid>`), and those without a process id older
/// than an hour. Returns what was removed. Another live sitecast's staging is left alone.
pub fn sweep_stale(dir: &Path, depth: usize) -> Vec<PathBuf> {
    let mut removed = Vec::new();
    let Ok(entries) = fs::read_dir(dir) else {
        return removed;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let name = entry.file_name().to_string_lossy().into_owned();
        if let Some(rest) = name.strip_prefix(PREFIX) {
            if is_stale(rest, &entry) {
                let gone = if path.is_dir() {
                    fs::remove_dir_all(&path)
                } else {
                    fs::remove_file(&path)
                };
                if gone.is_ok() {
                    removed.push(path);
                }
            }
        } else if depth > 0 && entry.file_type().is_ok_and(|t| t.is_dir()) {
            removed.extend(sweep_stale(&path, depth - 1));
        }
    }
    removed
}

/// `rest`: a staging name after [`PREFIX`].
fn is_stale(rest: &str, entry: &fs::DirEntry) -> bool {
    let pid = rest
        .split_once('-')
        .and_then(|(pid, _)| pid.parse::<u32>().ok());
    match pid {
        Some(pid) if pid == std::process::id() => false,
        Some(pid) if Path::new("/proc/self").exists() => {
            !Path::new(&format!("/proc/{pid}")).exists()
        }
        // No process table to ask: only an old entry is taken for stale.
        _ => entry
            .metadata()
            .and_then(|m| m.modified())
            .ok()
            .and_then(|t| SystemTime::now().duration_since(t).ok())
            .is_some_and(|age| age > UNOWNED_AGE),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn issue15_stale_staging_is_swept_and_live_staging_kept() {
        let root = tempfile::tempdir().unwrap();
        let step = root.path().join("depth");
        fs::create_dir(&step).unwrap();
        // A process id that cannot be alive (above the kernel's pid_max of 2^22).
        let dead = step.join(format!("{PREFIX}99999999-abc"));
        fs::create_dir(&dead).unwrap();
        fs::write(dead.join("depth.tif"), b"half a raster").unwrap();
        let own = step.join(format!("{}xyz", own_prefix()));
        fs::create_dir(&own).unwrap();
        let unowned_new = step.join(format!("{PREFIX}Qx7a"));
        fs::write(&unowned_new, b"").unwrap();
        let kept = step.join("depth.tif");
        fs::write(&kept, b"result").unwrap();
        let removed = sweep_stale(root.path(), 2);
        assert_eq!(removed, vec![dead.clone()]);
        assert!(!dead.exists() && own.exists() && unowned_new.exists() && kept.exists());
    }

    #[test]
    fn registered_paths_are_listed_removed_and_forgotten_when_dropped() {
        let root = tempfile::tempdir().unwrap();
        let a = root.path().join(format!("{}a", own_prefix()));
        fs::create_dir(&a).unwrap();
        let guard = Registered::new(&a);
        // Not remove_active(): other tests' staging folders are registered in this process.
        assert!(ACTIVE.lock().unwrap().contains(&a));
        assert_eq!(remove_all(std::slice::from_ref(&a)), 1);
        assert!(!a.exists());
        drop(guard);
        assert!(!ACTIVE.lock().unwrap().contains(&a));
    }
}
