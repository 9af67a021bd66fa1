//! An output must never overwrite one of the command's inputs (`visibility estimate --out
//! index.csv --index index.csv` destroyed the index): checked before anything is read.

use std::path::{Path, PathBuf};

use crate::failure::Failure;

/// The file a path names, resolved through symbolic links and `..`, whether it exists yet or
/// not (then its folder is resolved); `None` when its folder does not exist either.
fn resolved(path: &Path) -> Option<PathBuf> {
    if let Ok(p) = path.canonicalize() {
        return Some(p);
    }
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.canonicalize().ok()?,
        _ => std::env::current_dir().ok()?,
    };
    Some(parent.join(path.file_name()?))
}

/// An error (exit 2) naming both options when `output` (given as `output_flag`) is the same
/// file as one of `inputs` (each with its flag).
pub fn refuse_output_over_input(
    output_flag: &str,
    output: &Path,
    inputs: &[(&str, &Path)],
) -> Result<(), Failure> {
    let Some(out) = resolved(output) else {
        return Ok(());
    };
    for (flag, input) in inputs {
        if resolved(input).is_some_and(|i| i == out) {
            return Err(Failure::usage(format!(
                "{output_flag} '{}' is the {flag} file: writing it would destroy an input; \
                 choose another output",
                output.display()
            )));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_same_file_by_another_name_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let index = dir.path().join("index.csv");
        std::fs::write(&index, "file,time\n").unwrap();
        let other = dir.path().join("sub/../index.csv");
        std::fs::create_dir(dir.path().join("sub")).unwrap();
        let e = refuse_output_over_input("--out", &other, &[("--index", &index)]);
        assert!(e.is_err());
        let fresh = dir.path().join("estimates.csv");
        assert!(refuse_output_over_input("--out", &fresh, &[("--index", &index)]).is_ok());
    }
}
