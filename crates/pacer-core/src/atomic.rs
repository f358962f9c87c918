//! Atomic file writes: write to a temp file in the same directory, fsync, rename.
//!
//! A crash or a kill mid-write then leaves either the old file or the new one, never a torn
//! one; checkpoints and outputs rely on this.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::error::{CoreError, Result};

fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".to_owned());
    path.with_file_name(format!(".{name}.{}.tmp", std::process::id()))
}

/// Writes `bytes` to `path` atomically, creating the parent directory if needed.
pub fn atomic_write(path: &Path, bytes: &[u8]) -> Result<()> {
    atomic_write_with(path, |w| w.write_all(bytes))
}

/// Writes to `path` atomically through a closure that fills a buffered writer.
pub fn atomic_write_with(
    path: &Path,
    fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<()> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        fs::create_dir_all(parent).map_err(|e| CoreError::io(parent, e))?;
    }
    let tmp = temp_path(path);
    let result = (|| -> std::io::Result<()> {
        let file = fs::File::create(&tmp)?;
        let mut w = std::io::BufWriter::new(file);
        fill(&mut w)?;
        let file = w.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = fs::remove_file(&tmp);
        return Err(CoreError::io(path, e));
    }
    Ok(())
}

/// Writes several files as one set: every file is first written to its temp file beside it
/// (so a full disk or an unwritable directory fails before any target is touched), then all
/// temp files are renamed into place. If any file cannot be staged, no target changes and no
/// temp file is left: a failed command leaves the earlier outputs intact rather than a mix of
/// new and old files. A target that is a directory is refused up front.
pub fn atomic_write_set(files: &[(PathBuf, Vec<u8>)]) -> Result<()> {
    for (path, _) in files {
        if path.is_dir() {
            return Err(CoreError::io(
                path,
                std::io::Error::other("is a directory, cannot write a file there"),
            ));
        }
    }
    let mut staged: Vec<(PathBuf, &Path)> = Vec::with_capacity(files.len());
    let clean = |staged: &[(PathBuf, &Path)]| {
        for (tmp, _) in staged {
            let _ = fs::remove_file(tmp);
        }
    };
    for (path, bytes) in files {
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            if let Err(e) = fs::create_dir_all(parent) {
                clean(&staged);
                return Err(CoreError::io(parent, e));
            }
        }
        let tmp = temp_path(path);
        let written = (|| -> std::io::Result<()> {
            let mut file = fs::File::create(&tmp)?;
            file.write_all(bytes)?;
            file.sync_all()
        })();
        if let Err(e) = written {
            let _ = fs::remove_file(&tmp);
            clean(&staged);
            return Err(CoreError::io(path, e));
        }
        staged.push((tmp, path));
    }
    for (i, (tmp, path)) in staged.iter().enumerate() {
        if let Err(e) = fs::rename(tmp, path) {
            clean(&staged[i..]);
            return Err(CoreError::io(*path, e));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_and_replaces_without_leaving_temp_files() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sub/a.txt");
        atomic_write(&p, b"one").unwrap();
        atomic_write(&p, b"two").unwrap();
        assert_eq!(fs::read(&p).unwrap(), b"two");
        let names: Vec<_> = fs::read_dir(p.parent().unwrap()).unwrap().collect();
        assert_eq!(names.len(), 1);
    }

    #[test]
    fn a_set_with_one_unwritable_target_changes_none() {
        let dir = tempfile::tempdir().unwrap();
        let a = dir.path().join("a.txt");
        let b = dir.path().join("b.txt");
        atomic_write(&a, b"old").unwrap();
        fs::create_dir(&b).unwrap();
        let set = vec![(a.clone(), b"new".to_vec()), (b.clone(), b"new".to_vec())];
        let e = atomic_write_set(&set).unwrap_err().to_string();
        assert!(e.contains("b.txt"), "{e}");
        assert_eq!(fs::read(&a).unwrap(), b"old");
        // Staging fails too when the directory cannot be created (a file is in its way).
        let blocked = dir.path().join("a.txt/sub/c.txt");
        let set = vec![
            (dir.path().join("d.txt"), b"x".to_vec()),
            (blocked, b"x".to_vec()),
        ];
        assert!(atomic_write_set(&set).is_err());
        let mut names: Vec<String> = fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(
            names,
            ["a.txt", "b.txt"],
            "no temp file or partial output left"
        );
        fs::remove_dir(&b).unwrap();
        atomic_write_set(&[(a.clone(), b"1".to_vec()), (b.clone(), b"2".to_vec())]).unwrap();
        assert_eq!(fs::read(&b).unwrap(), b"2");
    }

    #[test]
    fn failed_fill_keeps_old_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.txt");
        atomic_write(&p, b"old").unwrap();
        let err = atomic_write_with(&p, |_| Err(std::io::Error::other("boom")));
        assert!(err.is_err());
        assert_eq!(fs::read(&p).unwrap(), b"old");
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1);
    }
}
