//! [`ContextDir`]: the one folder whose files a context received over DDS may name.
//!
//! Any participant on the domain can publish a context, so its patch paths are untrusted: a
//! path resolves only to a regular file inside the folder given at start (`--context-dir`,
//! default the start context's folder). Absolute paths and `..` are refused before the file
//! system is asked anything (so a message cannot probe which files exist elsewhere), symlinks
//! are resolved and must stay inside, and the file must be a regular file; the image reader
//! then opens it without blocking ([`pacer_core::limits::open_regular_file`]), so a FIFO
//! swapped in afterwards cannot freeze the node either.

use std::path::{Component, Path, PathBuf};

/// The folder patches named over DDS must lie in, canonical.
#[derive(Debug, Clone)]
pub struct ContextDir {
    root: PathBuf,
}

impl ContextDir {
    /// The folder `dir`, which must exist.
    pub fn new(dir: &Path) -> Result<Self, String> {
        let root = std::fs::canonicalize(dir)
            .map_err(|e| format!("context folder {}: {e}", dir.display()))?;
        if !root.is_dir() {
            return Err(format!("context folder {} is not a folder", dir.display()));
        }
        Ok(ContextDir { root })
    }

    /// The folder, canonical.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The file that `named` (a patch path as a context message writes it) may be read from,
    /// or why not.
    pub fn resolve(&self, named: &Path) -> Result<PathBuf, String> {
        let outside = || {
            format!(
                "`{}` is outside the context folder {} (--context-dir); contexts received \
                 over DDS name files inside it only",
                named.display(),
                self.root.display()
            )
        };
        if named.as_os_str().is_empty() {
            return Err("an empty file name".into());
        }
        let lexically_inside = named
            .components()
            .all(|c| matches!(c, Component::Normal(_) | Component::CurDir));
        if !lexically_inside {
            return Err(outside());
        }
        let real = std::fs::canonicalize(self.root.join(named))
            .map_err(|e| format!("`{}`: {e}", named.display()))?;
        if !real.starts_with(&self.root) {
            return Err(outside());
        }
        let meta = std::fs::metadata(&real).map_err(|e| format!("`{}`: {e}", named.display()))?;
        if !meta.is_file() {
            return Err(format!(
                "`{}` is not a regular file; patches are read from regular files only",
                named.display()
            ));
        }
        Ok(real)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_regular_files_inside_the_folder_resolve() {
        let top = tempfile::tempdir().unwrap();
        let inside = top.path().join("ctx");
        std::fs::create_dir_all(inside.join("sub")).unwrap();
        std::fs::write(inside.join("sub/a.png"), b"x").unwrap();
        std::fs::write(top.path().join("secret.png"), b"x").unwrap();
        std::os::unix::fs::symlink(top.path().join("secret.png"), inside.join("link.png")).unwrap();
        std::os::unix::fs::symlink("sub/a.png", inside.join("ok_link.png")).unwrap();
        let dir = ContextDir::new(&inside).unwrap();
        let real = std::fs::canonicalize(inside.join("sub/a.png")).unwrap();
        assert_eq!(dir.resolve(Path::new("sub/a.png")).unwrap(), real);
        assert_eq!(dir.resolve(Path::new("./sub/a.png")).unwrap(), real);
        assert_eq!(dir.resolve(Path::new("ok_link.png")).unwrap(), real);
        let secret = top.path().join("secret.png");
        for bad in [
            Path::new("../secret.png"),
            Path::new("sub/../../secret.png"),
            secret.as_path(),
            Path::new("/etc/passwd"),
            Path::new("link.png"),
        ] {
            let e = dir.resolve(bad).unwrap_err();
            assert!(e.contains("outside the context folder"), "{bad:?}: {e}");
        }
        let e = dir.resolve(Path::new("sub")).unwrap_err();
        assert!(e.contains("not a regular file"), "{e}");
        assert!(dir.resolve(Path::new("")).is_err());
        assert!(dir.resolve(Path::new("missing.png")).is_err());
        assert!(ContextDir::new(&inside.join("sub/a.png")).is_err());
    }
}
