//! An output folder written as one transaction. A job writes every file into a fresh staging
//! folder beside `--out` (`.NAME.staging-PID-N`) and then swaps it in: the previous folder is
//! renamed to `.NAME.previous-PID-N`, the staging folder to NAME, and the previous one deleted.
//! So the previous result stays whole until the new one is complete and in place; a failure at
//! any step leaves it where it was (or, if even restoring it fails, in the named backup — it is
//! never deleted on failure); and no file of an earlier run survives beside the new ones (a run
//! without ground truth leaves no old `error.png`).
//!
//! Because the whole folder is replaced, an existing `--out` must be a folder that holds only
//! files the job itself writes (or be empty): anything else is refused before work starts.

use crate::error::{Error, Result};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

static COUNTER: AtomicUsize = AtomicUsize::new(0);

/// Checks that `out` may be replaced by a job whose outputs are `known`: it is missing, or a
/// folder holding only those names (and `*.tmp` leftovers of interrupted writes). A known name
/// may be a relative path with one `*` in its last component
/// (`colmap/stereo/depth_maps/*.photometric.bin`): then the folders on its way are the job's
/// too, and inside them the files the pattern matches.
pub fn check_replaceable(out: &Path, known: &[&str], option: &str) -> Result<()> {
    let meta = match std::fs::symlink_metadata(out) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(Error::io(out, e)),
    };
    if !meta.is_dir() {
        return Err(Error::invalid(
            out,
            format!("{option} exists and is not a folder; name a new or existing output folder"),
        ));
    }
    let mut foreign = Vec::new();
    collect_foreign(out, "", known, &mut foreign)?;
    if !foreign.is_empty() {
        foreign.sort();
        let shown: Vec<&str> = foreign.iter().take(3).map(String::as_str).collect();
        return Err(Error::invalid(
            out,
            format!(
                "{option} holds {} that this command does not write ({}{}); the folder is replaced as a whole, so name a new or empty folder",
                if foreign.len() == 1 { "an entry" } else { "entries" },
                shown.join(", "),
                if foreign.len() > 3 { ", …" } else { "" }
            ),
        ));
    }
    Ok(())
}

/// Adds to `foreign` the entries of `dir` (at `rel` below the output folder) that no known
/// name accounts for, descending into the folders that known paths go through.
fn collect_foreign(dir: &Path, rel: &str, known: &[&str], foreign: &mut Vec<String>) -> Result<()> {
    for entry in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let entry = entry.map_err(|e| Error::io(dir, e))?;
        let name = format!("{rel}{}", entry.file_name().to_string_lossy());
        let kind = entry.file_type().ok();
        if kind.is_some_and(|t| t.is_dir()) {
            let sub = format!("{name}/");
            let on_the_way = |k: &&str| {
                k.starts_with(&sub)
                    || (k.contains('*') && pattern_prefix(k).ends_with('/') && sub.starts_with(pattern_prefix(k)))
            };
            if known.iter().any(on_the_way) {
                collect_foreign(&entry.path(), &sub, known, foreign)?;
                continue;
            }
        } else if kind.is_some_and(|t| t.is_file())
            && (name.ends_with(".tmp") || known.iter().any(|k| matches_known(k, &name)))
        {
            continue;
        }
        foreign.push(name);
    }
    Ok(())
}

/// The part of a known name before its `*` (all of it without one).
fn pattern_prefix(known: &str) -> &str {
    known.split_once('*').map_or(known, |(p, _)| p)
}

/// Whether the relative path `name` is the known name, or matches it as a pattern (`*` stands
/// for one or more characters).
fn matches_known(known: &str, name: &str) -> bool {
    match known.split_once('*') {
        None => known == name,
        Some((prefix, suffix)) => {
            name.len() > prefix.len() + suffix.len() && name.starts_with(prefix) && name.ends_with(suffix)
        }
    }
}

/// A staging folder that becomes `out` on [`commit`](Self::commit), and is removed if dropped
/// uncommitted.
#[derive(Debug)]
pub struct StagedDir {
    out: PathBuf,
    staging: PathBuf,
    committed: bool,
}

/// `.NAME.KIND-PID-N` beside `out`.
fn sibling(out: &Path, kind: &str) -> PathBuf {
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let file = format!(".{name}.{kind}-{}-{n}", std::process::id());
    match out.parent().filter(|p| !p.as_os_str().is_empty()) {
        Some(dir) => dir.join(file),
        None => PathBuf::from(file),
    }
}

impl StagedDir {
    /// Checks `out` ([`check_replaceable`]) and creates a fresh staging folder beside it.
    pub fn begin(out: &Path, known: &[&str], option: &str) -> Result<StagedDir> {
        if out.file_name().is_none() {
            return Err(Error::invalid(
                out,
                format!("{option} must name a folder (not '..' or '/')"),
            ));
        }
        check_replaceable(out, known, option)?;
        if let Some(dir) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
        let staging = sibling(out, "staging");
        std::fs::create_dir(&staging).map_err(|e| Error::io(&staging, e))?;
        Ok(StagedDir {
            out: out.to_path_buf(),
            staging,
            committed: false,
        })
    }

    /// Where the job writes its files.
    pub fn path(&self) -> &Path {
        &self.staging
    }

    /// Swaps the staging folder in as `out` (see the module docs).
    pub fn commit(mut self) -> Result<()> {
        sync_dir(&self.staging);
        if std::fs::symlink_metadata(&self.out).is_err() {
            std::fs::rename(&self.staging, &self.out).map_err(|e| Error::io(&self.out, e))?;
            self.committed = true;
            sync_parent(&self.out);
            return Ok(());
        }
        let backup = sibling(&self.out, "previous");
        std::fs::rename(&self.out, &backup).map_err(|e| {
            Error::invalid(
                &self.out,
                format!("cannot move the previous result aside to {}: {e}", backup.display()),
            )
        })?;
        if let Err(e) = std::fs::rename(&self.staging, &self.out) {
            return Err(match std::fs::rename(&backup, &self.out) {
                Ok(()) => Error::invalid(
                    &self.out,
                    format!("cannot move the new result into place ({e}); the previous result is unchanged"),
                ),
                Err(e2) => Error::invalid(
                    &self.out,
                    format!(
                        "cannot move the new result into place ({e}) nor the previous one back ({e2}); the previous result is in {}",
                        backup.display()
                    ),
                ),
            });
        }
        self.committed = true;
        sync_parent(&self.out);
        if let Err(e) = std::fs::remove_dir_all(&backup) {
            eprintln!(
                "warning: the new result is in {}, but the previous one could not be deleted from {}: {e}",
                self.out.display(),
                backup.display()
            );
        }
        Ok(())
    }
}

impl Drop for StagedDir {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.staging);
        }
    }
}

/// Flushes a folder's entries (best effort: not every platform can open folders).
fn sync_dir(dir: &Path) {
    if let Ok(f) = std::fs::File::open(dir) {
        let _ = f.sync_all();
    }
}

fn sync_parent(path: &Path) {
    match path.parent().filter(|p| !p.as_os_str().is_empty()) {
        Some(dir) => sync_dir(dir),
        None => sync_dir(Path::new(".")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const KNOWN: &[&str] = &["a.txt", "b.txt"];

    fn write(dir: &Path, name: &str, text: &str) {
        std::fs::write(dir.join(name), text).unwrap();
    }

    #[test]
    fn commit_replaces_the_whole_folder_and_drop_keeps_the_old_one() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("out");
        let s = StagedDir::begin(&out, KNOWN, "--out").unwrap();
        write(s.path(), "a.txt", "1");
        write(s.path(), "b.txt", "1");
        s.commit().unwrap();
        assert_eq!(std::fs::read_to_string(out.join("b.txt")).unwrap(), "1");

        // A failed job (dropped before commit) leaves the previous result untouched.
        let s = StagedDir::begin(&out, KNOWN, "--out").unwrap();
        write(s.path(), "a.txt", "2");
        drop(s);
        assert_eq!(std::fs::read_to_string(out.join("a.txt")).unwrap(), "1");
        assert_eq!(
            std::fs::read_dir(tmp.path()).unwrap().count(),
            1,
            "staging folder left behind"
        );

        // A rerun that writes fewer files leaves no stale one.
        let s = StagedDir::begin(&out, KNOWN, "--out").unwrap();
        write(s.path(), "a.txt", "3");
        s.commit().unwrap();
        assert_eq!(std::fs::read_to_string(out.join("a.txt")).unwrap(), "3");
        assert!(!out.join("b.txt").exists(), "stale b.txt survived the rerun");
        assert_eq!(std::fs::read_dir(tmp.path()).unwrap().count(), 1, "backup left behind");
    }

    #[test]
    fn refuses_a_file_or_a_folder_with_foreign_entries() {
        let tmp = tempfile::tempdir().unwrap();
        let file = tmp.path().join("f");
        write(tmp.path(), "f", "x");
        let e = StagedDir::begin(&file, KNOWN, "--out").unwrap_err().to_string();
        assert!(e.contains("not a folder") && e.contains("--out"), "{e}");
        let dir = tmp.path().join("d");
        std::fs::create_dir(&dir).unwrap();
        write(&dir, "a.txt", "x");
        write(&dir, "a.txt.tmp", "x");
        check_replaceable(&dir, KNOWN, "--out").unwrap();
        write(&dir, "notes.md", "mine");
        let e = check_replaceable(&dir, KNOWN, "--out").unwrap_err().to_string();
        assert!(e.contains("notes.md") && e.contains("new or empty folder"), "{e}");
        assert!(dir.join("notes.md").exists());
    }

    #[test]
    fn known_paths_with_a_pattern_allow_their_folders_only() {
        let tmp = tempfile::tempdir().unwrap();
        let known = &["a.txt", "c/d/*.x.bin"];
        let dir = tmp.path().join("d");
        std::fs::create_dir_all(dir.join("c/d/sub")).unwrap();
        write(&dir.join("c/d"), "img.png.x.bin", "x");
        write(&dir.join("c/d/sub"), "img.png.x.bin", "x");
        write(&dir.join("c/d"), "img.png.x.bin.tmp", "x");
        check_replaceable(&dir, known, "--out").unwrap();
        write(&dir.join("c/d"), ".x.bin", "x");
        write(&dir.join("c"), "mine.txt", "x");
        let e = check_replaceable(&dir, known, "--out").unwrap_err().to_string();
        assert!(e.contains("c/d/.x.bin") && e.contains("c/mine.txt"), "{e}");
        let e = check_replaceable(&tmp.path().join("d/c"), known, "--out")
            .unwrap_err()
            .to_string();
        assert!(e.contains("does not write (d, mine.txt)"), "{e}");
    }
}
