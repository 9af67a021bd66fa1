//! A set of output files that appear together or not at all.

use std::fs;
use std::io;
use std::path::{Path, PathBuf};

/// Files written together into one folder: all of them are moved into place by
/// [`OutputSet::commit`] once every one is complete; until then, and if anything fails, the
/// folder keeps what it had (the previous complete set, or nothing).
///
/// Each file is written at the path [`OutputSet::path`] gives, inside a staging folder
/// `.sitecast-tmp-*` in the destination folder (same filesystem, so the final moves are
/// renames), under its final file name, so extension-driven writers pick the right format. Any
/// writer works: [`crate::write_bytes`], [`crate::write_via_path`], GDAL drivers.
///
/// [`OutputSet::commit`] checks that every file was written, keeps a hard link (else a copy) of
/// each file it is about to replace, then renames the new files into place one by one; if a
/// rename fails, the files already moved are put back as they were. Dropping the set without
/// committing (an error, a panic) removes the staging folder with everything in it, and the
/// destination folder too when this set created it and it is still empty. Files of an older
/// set that the new set does not write are left alone. Only a process killed during the
/// commit's renames can leave a mix of old and new files (and a `.sitecast-tmp-*` folder).
///
/// ```
/// use sitecast_output::{write_bytes, OutputSet};
///
/// let dir = tempfile::tempdir().unwrap();
/// let out = dir.path().join("scene");
/// let mut set = OutputSet::new(&out).unwrap();
/// write_bytes(&set.path("scene.json").unwrap(), b"{}").unwrap();
/// std::fs::write(set.path("objects.csv").unwrap(), "id\n1\n").unwrap();
/// assert!(!out.join("scene.json").exists()); // nothing is visible before the commit
/// set.commit().unwrap();
/// assert_eq!(std::fs::read(out.join("scene.json")).unwrap(), b"{}");
/// assert_eq!(std::fs::read_dir(&out).unwrap().count(), 2);
///
/// // A failure before the commit leaves the previous set untouched.
/// let mut set = OutputSet::new(&out).unwrap();
/// write_bytes(&set.path("scene.json").unwrap(), b"new").unwrap();
/// drop(set); // e.g. the next writer returned an error
/// assert_eq!(std::fs::read(out.join("scene.json")).unwrap(), b"{}");
/// assert_eq!(std::fs::read_dir(&out).unwrap().count(), 2);
/// ```
#[derive(Debug)]
pub struct OutputSet {
    dir: PathBuf,
    /// `None` once committed or abandoned.
    staging: Option<tempfile::TempDir>,
    /// The staging folder, registered for removal on Ctrl-C.
    registered: Option<crate::staging::Registered>,
    names: Vec<String>,
    /// Folders `new` created, innermost first.
    created: Vec<PathBuf>,
}

/// Subfolder of the staging folder holding the new files.
const NEW: &str = "new";
/// Subfolder holding links to the files being replaced, for putting them back.
const OLD: &str = "old";

impl OutputSet {
    /// Starts a set of files to be written into `dir`, creating it (and missing parents) if
    /// needed, with a fresh staging folder inside it.
    pub fn new(dir: &Path) -> io::Result<OutputSet> {
        let mut created = Vec::new();
        let mut p = Some(dir);
        while let Some(d) = p.filter(|d| !d.as_os_str().is_empty() && fs::metadata(d).is_err()) {
            created.push(d.to_path_buf());
            p = d.parent();
        }
        fs::create_dir_all(dir)
            .map_err(|e| with_context(e, format!("cannot create '{}'", dir.display())))?;
        let mut set = OutputSet {
            dir: dir.to_path_buf(),
            staging: None,
            registered: None,
            names: Vec::new(),
            created,
        };
        if !dir.is_dir() {
            return Err(io::Error::new(
                io::ErrorKind::AlreadyExists,
                format!("'{}' exists and is not a folder", dir.display()),
            ));
        }
        let (staging, registered) = crate::staging::folder_in(dir).map_err(|e| {
            with_context(
                e,
                format!("cannot create a staging folder in '{}'", dir.display()),
            )
        })?;
        for sub in [NEW, OLD] {
            let p = staging.path().join(sub);
            fs::create_dir(&p)
                .map_err(|e| with_context(e, format!("cannot create '{}'", p.display())))?;
        }
        set.registered = Some(registered);
        set.staging = Some(staging);
        Ok(set)
    }

    /// The destination folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Where the file `name` (a plain file name such as `scene.glb`) is to be written now; it
    /// goes to `dir/name` on [`OutputSet::commit`]. Each name may be asked for once.
    pub fn path(&mut self, name: &str) -> io::Result<PathBuf> {
        let plain = !name.is_empty()
            && name != "."
            && name != ".."
            && !name.contains(['/', '\\'])
            && Path::new(name).file_name() == Some(name.as_ref());
        if !plain {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!(
                    "'{name}' is not a plain file name for a file of '{}'",
                    self.dir.display()
                ),
            ));
        }
        if self.names.iter().any(|n| n == name) {
            return Err(io::Error::new(
                io::ErrorKind::AlreadyExists,
                format!(
                    "'{}' is already in this set of files",
                    self.final_path(name).display()
                ),
            ));
        }
        self.names.push(name.to_string());
        Ok(self.staged(name))
    }

    /// Where the file `name` ends up: `dir/name`.
    pub fn final_path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// The names asked for so far, in order.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// Moves every file of the set into place. Fails, leaving the destination folder as it
    /// was, when a file was not written or cannot be moved (a folder in the way, …); the error
    /// names the file.
    pub fn commit(self) -> io::Result<()> {
        self.commit_with(|from, to| fs::rename(from, to))
    }

    fn staging_dir(&self) -> &Path {
        self.staging
            .as_ref()
            .expect("the staging folder lives until commit or drop")
            .path()
    }

    fn staged(&self, name: &str) -> PathBuf {
        self.staging_dir().join(NEW).join(name)
    }

    fn backup(&self, name: &str) -> PathBuf {
        self.staging_dir().join(OLD).join(name)
    }

    /// [`OutputSet::commit`] with the final renames done by `rename` (tests make it fail).
    fn commit_with(
        mut self,
        mut rename: impl FnMut(&Path, &Path) -> io::Result<()>,
    ) -> io::Result<()> {
        // Every file is there, and nothing is in the way: nothing is touched otherwise.
        for name in &self.names {
            let (staged, target) = (self.staged(name), self.final_path(name));
            if !staged.is_file() {
                return Err(io::Error::new(
                    io::ErrorKind::NotFound,
                    format!(
                        "'{}' was not written (nothing at '{}')",
                        target.display(),
                        staged.display()
                    ),
                ));
            }
            if fs::symlink_metadata(&target).is_ok_and(|m| m.is_dir()) {
                return Err(io::Error::new(
                    io::ErrorKind::AlreadyExists,
                    format!("cannot replace '{}': it is a folder", target.display()),
                ));
            }
        }
        // Keep what is replaced, to put it back should a rename fail.
        let mut replaced = Vec::with_capacity(self.names.len());
        for name in &self.names {
            let target = self.final_path(name);
            let Ok(meta) = fs::symlink_metadata(&target) else {
                replaced.push(false);
                continue;
            };
            let backup = self.backup(name);
            fs::hard_link(&target, &backup)
                .or_else(|_| fs::copy(&target, &backup).map(|_| ()))
                .map_err(|e| {
                    with_context(
                        e,
                        format!(
                            "cannot keep a copy of '{}' before replacing it",
                            target.display()
                        ),
                    )
                })?;
            // The new file takes the permissions of the one it replaces, as with write_bytes.
            let _ = fs::set_permissions(self.staged(name), meta.permissions());
            replaced.push(true);
        }
        for (i, name) in self.names.iter().enumerate() {
            let (staged, target) = (self.staged(name), self.final_path(name));
            if let Err(e) = rename(&staged, &target) {
                let mut message = format!(
                    "cannot move '{}' into place (from '{}')",
                    target.display(),
                    staged.display()
                );
                for (done, had_old) in self.names[..i].iter().zip(&replaced).rev() {
                    let target = self.final_path(done);
                    let undo = if *had_old {
                        fs::rename(self.backup(done), &target)
                    } else {
                        fs::remove_file(&target)
                    };
                    if let Err(u) = undo {
                        message.push_str(&format!(
                            "; and cannot restore '{}' ({u})",
                            target.display()
                        ));
                    }
                }
                return Err(with_context(e, message));
            }
        }
        if let Some(staging) = self.staging.take() {
            // The new files are in place; what is left is the old files' links.
            let _ = staging.close();
        }
        self.created.clear();
        Ok(())
    }
}

impl Drop for OutputSet {
    /// An uncommitted set: removes the staging folder and the folders `new` created, if empty.
    fn drop(&mut self) {
        if let Some(staging) = self.staging.take() {
            let _ = staging.close();
        }
        for d in &self.created {
            if fs::remove_dir(d).is_err() {
                break;
            }
        }
    }
}

fn with_context(e: io::Error, what: String) -> io::Error {
    io::Error::new(e.kind(), format!("{what}: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn listing(dir: &Path) -> Vec<String> {
        let mut names: Vec<String> = fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    }

    /// A complete old set in `dir`: a.txt, b.txt, c.txt holding "old a", ….
    fn old_set(dir: &Path) {
        let mut set = OutputSet::new(dir).unwrap();
        for n in ["a.txt", "b.txt", "c.txt"] {
            crate::write_bytes(&set.path(n).unwrap(), format!("old {n}").as_bytes()).unwrap();
        }
        set.commit().unwrap();
    }

    fn contents(dir: &Path) -> Vec<(String, String)> {
        listing(dir)
            .into_iter()
            .map(|n| {
                let text = fs::read_to_string(dir.join(&n)).unwrap();
                (n, text)
            })
            .collect()
    }

    #[test]
    fn commit_moves_every_file_into_place_and_leaves_no_staging() {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("out").join("scene");
        let mut set = OutputSet::new(&dir).unwrap();
        assert_eq!(set.dir(), dir);
        let a = set.path("a.json").unwrap();
        assert_eq!(a.file_name().unwrap(), "a.json");
        assert!(a.starts_with(&dir) && a != dir.join("a.json"));
        crate::write_bytes(&a, b"A").unwrap();
        crate::write_via_path(&set.path("b.tif").unwrap(), |tmp| fs::write(tmp, b"B")).unwrap();
        assert_eq!(set.names(), ["a.json", "b.tif"]);
        // Nothing under a final name before the commit.
        assert_eq!(listing(&dir).len(), 1);
        assert!(listing(&dir)[0].starts_with(".sitecast-tmp-"));
        set.commit().unwrap();
        assert_eq!(
            contents(&dir),
            [("a.json".into(), "A".into()), ("b.tif".into(), "B".into())]
        );
    }

    #[test]
    fn success_replaces_the_old_set_and_keeps_other_files() {
        let root = tempfile::tempdir().unwrap();
        old_set(root.path());
        fs::write(root.path().join("notes.md"), "mine").unwrap();
        let mut set = OutputSet::new(root.path()).unwrap();
        for n in ["a.txt", "b.txt"] {
            crate::write_bytes(&set.path(n).unwrap(), format!("new {n}").as_bytes()).unwrap();
        }
        set.commit().unwrap();
        assert_eq!(
            contents(root.path()),
            [
                ("a.txt".into(), "new a.txt".into()),
                ("b.txt".into(), "new b.txt".into()),
                ("c.txt".into(), "old c.txt".into()),
                ("notes.md".into(), "mine".into()),
            ]
        );
    }

    /// The writer of the second file fails: the caller returns its error and drops the set.
    fn failing_set(dir: &Path) -> Result<(), String> {
        let mut set = OutputSet::new(dir).map_err(|e| e.to_string())?;
        crate::write_bytes(&set.path("a.txt").unwrap(), b"new a").map_err(|e| e.to_string())?;
        crate::write_via_path(&set.path("b.txt").unwrap(), |tmp| {
            fs::write(tmp, b"half of b").unwrap();
            Err("disk full")
        })
        .map_err(|e| e.to_string())?;
        crate::write_bytes(&set.path("c.txt").unwrap(), b"new c").map_err(|e| e.to_string())?;
        set.commit().map_err(|e| e.to_string())
    }

    #[test]
    fn a_failing_writer_mid_set_leaves_no_files() {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("new-folder");
        assert_eq!(failing_set(&dir).unwrap_err(), "disk full");
        assert!(!dir.exists(), "the folder the set created is removed");
        assert!(listing(root.path()).is_empty());
    }

    #[test]
    fn a_failing_writer_mid_set_leaves_the_old_set_intact() {
        let root = tempfile::tempdir().unwrap();
        old_set(root.path());
        let before = contents(root.path());
        assert!(failing_set(root.path()).is_err());
        assert_eq!(contents(root.path()), before);
    }

    #[test]
    fn a_failed_rename_puts_the_moved_files_back() {
        let root = tempfile::tempdir().unwrap();
        old_set(root.path());
        let before = contents(root.path());
        let mut set = OutputSet::new(root.path()).unwrap();
        for n in ["a.txt", "new.txt", "b.txt", "c.txt"] {
            crate::write_bytes(&set.path(n).unwrap(), b"new").unwrap();
        }
        let mut calls = 0;
        let err = set
            .commit_with(|from, to| {
                calls += 1;
                if calls == 3 {
                    Err(io::Error::other("injected failure"))
                } else {
                    fs::rename(from, to)
                }
            })
            .unwrap_err();
        let text = err.to_string();
        assert!(
            text.contains("b.txt") && text.contains("injected failure"),
            "{text}"
        );
        // a.txt is the old one again and new.txt, which did not exist, is gone.
        assert_eq!(contents(root.path()), before);
    }

    #[test]
    fn an_unwritten_file_or_a_folder_in_the_way_fails_the_commit_naming_it() {
        let root = tempfile::tempdir().unwrap();
        old_set(root.path());
        let before = contents(root.path());
        let mut set = OutputSet::new(root.path()).unwrap();
        crate::write_bytes(&set.path("a.txt").unwrap(), b"new").unwrap();
        set.path("b.txt").unwrap();
        let err = set.commit().unwrap_err().to_string();
        assert!(
            err.contains("b.txt") && err.contains("not written"),
            "{err}"
        );
        assert_eq!(contents(root.path()), before);

        fs::create_dir(root.path().join("d.txt")).unwrap();
        let mut set = OutputSet::new(root.path()).unwrap();
        for n in ["a.txt", "d.txt"] {
            crate::write_bytes(&set.path(n).unwrap(), b"new").unwrap();
        }
        let err = set.commit().unwrap_err().to_string();
        assert!(err.contains("d.txt") && err.contains("folder"), "{err}");
        fs::remove_dir(root.path().join("d.txt")).unwrap();
        assert_eq!(contents(root.path()), before);
    }

    #[test]
    fn names_must_be_plain_and_unique() {
        let root = tempfile::tempdir().unwrap();
        let mut set = OutputSet::new(root.path()).unwrap();
        for bad in ["", ".", "..", "a/b.txt", "../x"] {
            assert!(set.path(bad).is_err(), "{bad:?}");
        }
        set.path("a.txt").unwrap();
        let err = set.path("a.txt").unwrap_err().to_string();
        assert!(err.contains("a.txt") && err.contains("already"), "{err}");
    }

    #[test]
    fn a_file_where_the_folder_should_be_is_an_error_naming_it() {
        let root = tempfile::tempdir().unwrap();
        let file = root.path().join("scene");
        fs::write(&file, "x").unwrap();
        let err = OutputSet::new(&file).unwrap_err().to_string();
        assert!(err.contains("scene"), "{err}");
        assert_eq!(fs::read(&file).unwrap(), b"x");
    }
}
