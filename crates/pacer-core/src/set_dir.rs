//! Output sets: files that belong together (a world's `world.png`, `labels.png` and
//! `legend.json`; a costmap's four files) written into a folder so that a reader sees the old
//! set or the new set, never a mix, whenever the writer is killed.
//!
//! [`write_set_dir`] builds the new folder beside the target (`.NAME.set-PID.tmp`), the set's
//! files written by the caller and every other entry of the old folder carried over as hard
//! links, then swaps it with the target in one `renameat2(RENAME_EXCHANGE)` (a plain rename
//! when the target does not exist yet) and deletes what was swapped out. Before the swap the
//! target is untouched; after it the target is the new set. A staging folder left by a killed
//! run holds nothing the target lacks (new files not yet shown, or old ones already replaced,
//! or links to files the target still has), so the next run deletes it; it also deletes the
//! `.NAME.PID.tmp` files the per-file writes of older versions left inside the target.
//!
//! Tests pause a run at a swap point to kill it there: with `PACER_TEST_PAUSE_AT=staged` (or
//! `swapped`) in the environment the writer prints `paused at staged` to stderr and sleeps.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::error::{CoreError, Result};

/// Most entries carried over from the old folder: a set's folder holds the set and a few other
/// files; one holding more is not a set's folder (`--out .` in a home folder) and is refused
/// rather than mirrored.
pub const MAX_CARRIED: usize = 10_000;

/// The environment variable naming the point at which a test pauses a set's writer.
pub const PAUSE_ENV: &str = "PACER_TEST_PAUSE_AT";

/// Writes a set into the folder `dir`: `fill` writes the set's files (named `members`, files or
/// folders) into the folder it is given; then the folder replaces `dir` in one rename, keeping
/// `dir`'s other entries. If `fill` fails, nothing visible changes and nothing is left behind.
pub fn write_set_dir<E: From<CoreError>>(
    dir: &Path,
    members: &[&str],
    fill: impl FnOnce(&Path) -> std::result::Result<(), E>,
) -> std::result::Result<(), E> {
    let (parent, name) = split(dir)?;
    if dir.exists() && !dir.is_dir() {
        return Err(CoreError::format(
            dir,
            "is a file; the output is a folder (give the folder to write the files into)",
        )
        .into());
    }
    if let Ok(cwd) = std::env::current_dir() {
        if dir.exists() && fs::canonicalize(dir).is_ok_and(|d| cwd.starts_with(d)) {
            return Err(CoreError::format(
                dir,
                "is the working folder (or holds it); the set is swapped in by renaming its \
                 folder, so give a subfolder",
            )
            .into());
        }
    }
    fs::create_dir_all(&parent).map_err(|e| CoreError::io(&parent, e))?;
    clean_stale(&parent, &name, dir, members);
    let staging = parent.join(format!(".{name}.set-{}.tmp", std::process::id()));
    let _ = fs::remove_dir_all(&staging);
    fs::create_dir(&staging).map_err(|e| CoreError::io(&staging, e))?;
    let staged = fill(&staging).and_then(|()| {
        refuse_kind_changes(dir, &staging, members)?;
        if dir.is_dir() {
            let mut budget = MAX_CARRIED;
            carry_over(dir, &staging, members, &mut budget)?;
        }
        sync_dir(&staging)?;
        Ok(())
    });
    if let Err(e) = staged {
        let _ = fs::remove_dir_all(&staging);
        return Err(e);
    }
    pause_at("staged");
    let swapped = if dir.exists() {
        exchange(&staging, dir)
    } else {
        fs::rename(&staging, dir)
    };
    if let Err(e) = swapped {
        let _ = fs::remove_dir_all(&staging);
        return Err(CoreError::io(dir, e).into());
    }
    let _ = sync_dir(&parent);
    pause_at("swapped");
    // What was swapped out: the old set and the old names of the carried entries.
    let _ = fs::remove_dir_all(&staging);
    Ok(())
}

/// Writes `files` (name, bytes) into `dir`, each synced: the fill of a set of plain files.
pub fn write_files(dir: &Path, files: &[(String, Vec<u8>)]) -> Result<()> {
    for (name, bytes) in files {
        let p = dir.join(name);
        let mut f = fs::File::create(&p).map_err(|e| CoreError::io(&p, e))?;
        f.write_all(bytes)
            .and_then(|()| f.sync_all())
            .map_err(|e| CoreError::io(&p, e))?;
    }
    Ok(())
}

fn split(dir: &Path) -> Result<(PathBuf, String)> {
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .ok_or_else(|| {
            CoreError::format(dir, "names no folder of its own (give a folder's name)")
        })?;
    let parent = match dir.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    Ok((parent, name))
}

/// Removes what killed runs left: staging folders beside `dir`, and the per-file temp files of
/// older versions (`.costmap.png.1234.tmp`) inside it.
fn clean_stale(parent: &Path, name: &str, dir: &Path, members: &[&str]) {
    let prefix = format!(".{name}.set-");
    if let Ok(entries) = fs::read_dir(parent) {
        for e in entries.flatten() {
            let n = e.file_name().to_string_lossy().into_owned();
            if n.starts_with(&prefix) && n.ends_with(".tmp") {
                tracing::info!("removing {} left by an interrupted run", e.path().display());
                let _ = fs::remove_dir_all(e.path());
            }
        }
    }
    if let Ok(entries) = fs::read_dir(dir) {
        for e in entries.flatten() {
            let n = e.file_name().to_string_lossy().into_owned();
            if is_member_temp(&n, members) {
                tracing::info!("removing {} left by an interrupted run", e.path().display());
                let _ = fs::remove_file(e.path());
            }
        }
    }
}

/// Fails if a member is a folder in `dir` but a file in the new set, or the other way round:
/// what the user keeps under a member's name is not replaced by something of another kind.
fn refuse_kind_changes(dir: &Path, staging: &Path, members: &[&str]) -> Result<()> {
    for m in members {
        let (old, new) = (dir.join(m), staging.join(m));
        let kind = |p: &Path| p.symlink_metadata().ok().map(|md| md.is_dir());
        if let (Some(was_dir), Some(is_dir)) = (kind(&old), kind(&new)) {
            if was_dir != is_dir {
                return Err(CoreError::format(
                    &old,
                    if was_dir {
                        "is a folder where the output writes a file; move it away"
                    } else {
                        "is a file where the output writes a folder; move it away"
                    },
                ));
            }
        }
    }
    Ok(())
}

/// Whether `n` is `.MEMBER.PID.tmp`, the temp file of a per-file atomic write of a member.
fn is_member_temp(n: &str, members: &[&str]) -> bool {
    members.iter().any(|m| {
        n.strip_prefix(&format!(".{m}."))
            .and_then(|rest| rest.strip_suffix(".tmp"))
            .is_some_and(|pid| !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()))
    })
}

/// Mirrors the entries of `from` that are not members (and not already in `to`) into `to`:
/// files as hard links (copies where links cannot be made), folders recursively, links as links.
fn carry_over(from: &Path, to: &Path, members: &[&str], budget: &mut usize) -> Result<()> {
    let entries = fs::read_dir(from).map_err(|e| CoreError::io(from, e))?;
    for e in entries {
        let e = e.map_err(|e| CoreError::io(from, e))?;
        let n = e.file_name();
        let ns = n.to_string_lossy();
        if members.iter().any(|m| *m == ns) || is_member_temp(&ns, members) {
            continue;
        }
        let (src, dst) = (e.path(), to.join(&n));
        if dst.symlink_metadata().is_ok() {
            continue;
        }
        if *budget == 0 {
            return Err(CoreError::format(
                from,
                format!(
                    "holds more than {MAX_CARRIED} other entries; write the set into a folder \
                     of its own"
                ),
            ));
        }
        *budget -= 1;
        let kind = e.file_type().map_err(|e| CoreError::io(&src, e))?;
        if kind.is_symlink() {
            let target = fs::read_link(&src).map_err(|e| CoreError::io(&src, e))?;
            symlink(&target, &dst).map_err(|e| CoreError::io(&dst, e))?;
        } else if kind.is_dir() {
            fs::create_dir(&dst).map_err(|e| CoreError::io(&dst, e))?;
            carry_over(&src, &dst, &[], budget)?;
        } else if kind.is_file() {
            if fs::hard_link(&src, &dst).is_err() {
                fs::copy(&src, &dst).map_err(|e| CoreError::io(&src, e))?;
            }
        } else {
            return Err(CoreError::format(
                &src,
                "is not a file, folder or link, and cannot be kept beside the new set; move it \
                 out of the output folder",
            ));
        }
    }
    Ok(())
}

#[cfg(unix)]
fn symlink(target: &Path, link: &Path) -> std::io::Result<()> {
    std::os::unix::fs::symlink(target, link)
}

#[cfg(not(unix))]
fn symlink(target: &Path, link: &Path) -> std::io::Result<()> {
    fs::copy(target, link).map(|_| ())
}

fn sync_dir(dir: &Path) -> Result<()> {
    // A folder's entries are durable once the folder itself is synced (Linux needs this).
    #[cfg(unix)]
    fs::File::open(dir)
        .and_then(|f| f.sync_all())
        .map_err(|e| CoreError::io(dir, e))?;
    #[cfg(not(unix))]
    let _ = dir;
    Ok(())
}

/// Swaps the folders `a` and `b` in one step.
#[cfg(target_os = "linux")]
fn exchange(a: &Path, b: &Path) -> std::io::Result<()> {
    use std::ffi::CString;
    use std::os::unix::ffi::OsStrExt;
    let c = |p: &Path| {
        CString::new(p.as_os_str().as_bytes())
            .map_err(|_| std::io::Error::other("a path with a NUL byte"))
    };
    let (ca, cb) = (c(a)?, c(b)?);
    // SAFETY: both are valid NUL-terminated paths; AT_FDCWD resolves them as `open` would.
    let r = unsafe {
        libc::renameat2(
            libc::AT_FDCWD,
            ca.as_ptr(),
            libc::AT_FDCWD,
            cb.as_ptr(),
            libc::RENAME_EXCHANGE,
        )
    };
    if r == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// Without an exchange call the old folder is moved aside first: a kill between the two
/// renames leaves the target missing (the old set is then in the staging-named folder).
#[cfg(not(target_os = "linux"))]
fn exchange(a: &Path, b: &Path) -> std::io::Result<()> {
    let aside = a.with_extension("old");
    fs::rename(b, &aside)?;
    fs::rename(a, b)?;
    fs::rename(&aside, a)
}

fn pause_at(point: &str) {
    if std::env::var(PAUSE_ENV).is_ok_and(|p| p == point) {
        eprintln!("paused at {point}");
        std::thread::sleep(std::time::Duration::from_secs(60));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    fn set(tag: &str) -> Vec<(String, Vec<u8>)> {
        ["a.txt", "b.txt"]
            .iter()
            .map(|n| (n.to_string(), format!("{tag} {n}").into_bytes()))
            .collect()
    }

    const MEMBERS: &[&str] = &["a.txt", "b.txt", "sub"];

    #[test]
    fn a_set_replaces_the_old_one_keeping_other_files_and_cleaning_leftovers() {
        let top = tempfile::tempdir().unwrap();
        let out = top.path().join("out");
        write_set_dir::<CoreError>(&out, MEMBERS, |d| {
            write_files(d, &set("old"))?;
            fs::create_dir(d.join("sub")).unwrap();
            Ok(())
        })
        .unwrap();
        fs::write(out.join("notes.txt"), b"mine").unwrap();
        fs::create_dir(out.join("keep")).unwrap();
        fs::write(out.join("keep/x"), b"x").unwrap();
        // Leftovers of killed runs: a staging folder beside, a per-file temp file inside.
        fs::create_dir(top.path().join(".out.set-1.tmp")).unwrap();
        fs::write(out.join(".a.txt.77.tmp"), b"torn").unwrap();
        write_set_dir::<CoreError>(&out, MEMBERS, |d| write_files(d, &set("new"))).unwrap();
        assert_eq!(fs::read(out.join("a.txt")).unwrap(), b"new a.txt");
        assert_eq!(fs::read(out.join("notes.txt")).unwrap(), b"mine");
        assert_eq!(fs::read(out.join("keep/x")).unwrap(), b"x");
        assert_eq!(
            names(&out),
            ["a.txt", "b.txt", "keep", "notes.txt"],
            "the old member folder went with the old set; the temp file is gone"
        );
        assert_eq!(names(top.path()), ["out"], "no staging folder left");
    }

    #[test]
    fn a_failed_fill_changes_nothing_and_a_file_is_not_a_folder() {
        let top = tempfile::tempdir().unwrap();
        let out = top.path().join("out");
        let e = write_set_dir::<CoreError>(&out, MEMBERS, |d| {
            write_files(d, &set("new"))?;
            Err(CoreError::Invalid("boom".into()))
        });
        assert!(e.is_err());
        assert_eq!(names(top.path()), Vec::<String>::new(), "nothing left");
        let file = top.path().join("f");
        fs::write(&file, b"x").unwrap();
        let e = write_set_dir::<CoreError>(&file, MEMBERS, |d| write_files(d, &set("n")))
            .unwrap_err()
            .to_string();
        assert!(e.contains("is a file") && e.contains('f'), "{e}");
    }

    #[test]
    fn member_temp_names() {
        assert!(is_member_temp(".a.txt.123.tmp", MEMBERS));
        assert!(!is_member_temp(".a.txt..tmp", MEMBERS));
        assert!(!is_member_temp(".c.txt.1.tmp", MEMBERS));
        assert!(!is_member_temp("a.txt", MEMBERS));
    }
}
