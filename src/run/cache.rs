//! The step cache: a step is skipped when its key — a BLAKE3 hash of the program version, its
//! command line and the content of every input — matches the record of its last successful
//! run, and its outputs still hold what that run wrote.
//!
//! Records live in `DIR/.sitecast/steps/<step>.json`. A record is removed before its step
//! runs and written, atomically, only after the step has succeeded, so an interrupted or
//! failed step is redone on the next run while the steps finished before it stay cached.
//! Because a step's inputs include the upstream steps' outputs by content, changing one
//! option redoes its step and then exactly the steps whose inputs actually changed.

use std::collections::BTreeMap;
use std::io;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::steps::Step;

/// What a successful run of a step left behind.
#[derive(Debug, Serialize, Deserialize)]
pub struct CacheRecord {
    pub key: String,
    pub command: String,
    pub seconds: f64,
    pub finished: String,
    /// Content hash of each output, by its path in the run folder.
    pub outputs: BTreeMap<PathBuf, String>,
}

fn record_path(root: &Path, step: &Step) -> PathBuf {
    root.join(".sitecast/steps")
        .join(format!("{}.json", step.name.as_str()))
}

/// The step's cache key. Paths inside the run folder count relative to it, so a run folder
/// moved or copied elsewhere keeps its cache. Errors: an input that cannot be read.
pub fn step_key(root: &Path, step: &Step) -> io::Result<String> {
    let mut hasher = blake3::Hasher::new();
    hasher.update(concat!("sitecast ", env!("CARGO_PKG_VERSION"), "\n").as_bytes());
    for arg in &step.argv.args {
        hasher.update(
            relative(root, Path::new(arg))
                .as_os_str()
                .as_encoded_bytes(),
        );
        hasher.update(b"\0");
    }
    for input in &step.inputs {
        hasher.update(relative(root, input).as_os_str().as_encoded_bytes());
        hasher.update(b"\0");
        hasher.update(content_hash(input)?.as_bytes());
    }
    Ok(hasher.finalize().to_hex().to_string())
}

/// `path` relative to the run folder when inside it, as `<run>/…`.
fn relative(root: &Path, path: &Path) -> PathBuf {
    match path.strip_prefix(root) {
        Ok(inside) => Path::new("<run>").join(inside),
        Err(_) => path.to_path_buf(),
    }
}

/// The content hash of a file, or of a folder's files (names and contents, in name order;
/// staging folders of unfinished writes are left out).
pub fn content_hash(path: &Path) -> io::Result<String> {
    let mut hasher = blake3::Hasher::new();
    hash_into(&mut hasher, path, Path::new(""))
        .map_err(|e| io::Error::new(e.kind(), format!("cannot read '{}': {e}", path.display())))?;
    Ok(hasher.finalize().to_hex().to_string())
}

fn hash_into(hasher: &mut blake3::Hasher, path: &Path, relative: &Path) -> io::Result<()> {
    if path.is_dir() {
        let mut entries: Vec<_> = std::fs::read_dir(path)?
            .collect::<Result<Vec<_>, _>>()?
            .into_iter()
            .map(|e| e.file_name())
            .filter(|name| !name.to_string_lossy().starts_with(".sitecast-tmp"))
            .collect();
        entries.sort();
        for name in entries {
            hash_into(hasher, &path.join(&name), &relative.join(&name))?;
        }
    } else {
        hasher.update(relative.as_os_str().as_encoded_bytes());
        hasher.update(b"\0");
        hasher.update_reader(std::fs::File::open(path)?)?;
        hasher.update(b"\0");
    }
    Ok(())
}

/// Whether the step's last successful run had this key and its outputs are unchanged.
pub fn is_fresh(root: &Path, step: &Step, key: &str) -> bool {
    let Ok(text) = std::fs::read_to_string(record_path(root, step)) else {
        return false;
    };
    let Ok(record) = serde_json::from_str::<CacheRecord>(&text) else {
        return false;
    };
    record.key == key
        && step.outputs.iter().all(|output| {
            record
                .outputs
                .get(&relative(root, output))
                .is_some_and(|recorded| {
                    output.exists() && content_hash(output).is_ok_and(|now| &now == recorded)
                })
        })
}

/// Forgets the step's last run (before it runs again).
pub fn forget(root: &Path, step: &Step) -> io::Result<()> {
    match std::fs::remove_file(record_path(root, step)) {
        Err(e) if e.kind() != io::ErrorKind::NotFound => Err(e),
        _ => Ok(()),
    }
}

/// Records a successful run of the step.
pub fn store(root: &Path, step: &Step, key: String, seconds: f64) -> io::Result<()> {
    let mut outputs = BTreeMap::new();
    for output in &step.outputs {
        outputs.insert(relative(root, output), content_hash(output)?);
    }
    let record = CacheRecord {
        key,
        command: step.argv.display(),
        seconds,
        finished: chrono::Utc::now().to_rfc3339_opts(chrono::SecondsFormat::Secs, true),
        outputs,
    };
    let path = record_path(root, step);
    std::fs::create_dir_all(path.parent().unwrap_or(root))?;
    let text = serde_json::to_string_pretty(&record).map_err(io::Error::other)?;
    sitecast_output::write_bytes(&path, text.as_bytes())
}
