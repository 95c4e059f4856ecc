//! Temp names and the final rename. Each photo's outputs are written inside a
//! private hidden folder next to them, `.<stem>.tmp-<pid>/`, under their final file
//! names, so writers that add side files (a .gltf's .bin and textures, an .obj's
//! .mtl) name and reference them correctly. On success the side files and then
//! the main files are renamed into place (same file system: atomic per file) and
//! the folder removed; a final main file therefore means a complete output.
//!
//! [`Staged`] is the one way the pipeline's callers use this: prepare, write to the
//! temps, commit; dropped without a commit, the temps go.

use std::path::{Path, PathBuf};

use crate::error::PipelineError;
use crate::options::OutputFile;

/// Outputs being written under temp names next to their final names. Made by
/// [`Staged::prepare`], written through [`Staged::temps`] (or
/// [`Staged::output_files`]), moved into place by [`Staged::commit`]. Dropped
/// without a commit (an error, a panic), it removes its temps: no partial output
/// stays behind.
#[derive(Debug)]
pub struct Staged {
    finals: Vec<PathBuf>,
    temps: Vec<PathBuf>,
    committed: bool,
}

/// A file-system error about `path`, as a pipeline failure.
fn io_error(what: &str, path: &Path, e: std::io::Error) -> PipelineError {
    PipelineError::Failed(format!("{what} {}: {e}", path.display()))
}

impl Staged {
    /// Removes what an earlier (killed) run left for `finals`, creates their
    /// folders and the temp folders beside them.
    pub fn prepare(finals: &[PathBuf]) -> Result<Staged, PipelineError> {
        for o in finals {
            remove_stale_temps(o).map_err(|e| io_error("cannot clean temp files next to", o, e))?;
            if let Some(dir) = o.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir)
                    .map_err(|e| io_error("cannot create output folder", dir, e))?;
            }
        }
        let temps = prepare_temps(finals).map_err(|e| {
            let first = finals
                .first()
                .map(PathBuf::as_path)
                .unwrap_or(Path::new("."));
            io_error("cannot create a temp folder next to", first, e)
        })?;
        Ok(Staged {
            finals: finals.to_vec(),
            temps,
            committed: false,
        })
    }

    /// Where each output is written, in the order of the final names.
    pub fn temps(&self) -> &[PathBuf] {
        &self.temps
    }

    /// The final names.
    pub fn finals(&self) -> &[PathBuf] {
        &self.finals
    }

    /// The outputs for [`crate::Pipeline::reconstruct`]: each final name with its
    /// temp (the format from the final name; an options error if unknown).
    pub fn output_files(&self) -> Result<Vec<OutputFile>, PipelineError> {
        self.finals
            .iter()
            .zip(&self.temps)
            .map(|(f, t)| OutputFile::new(f, t))
            .collect()
    }

    /// Moves every output into place. `Err` (and the temps removed) if one was not
    /// written or a rename fails.
    pub fn commit(mut self) -> Result<(), PipelineError> {
        for (t, o) in self.temps.iter().zip(&self.finals) {
            if !t.is_file() {
                return Err(PipelineError::Failed(format!(
                    "internal error: {} was not written",
                    o.display()
                )));
            }
        }
        let pairs: Vec<(PathBuf, PathBuf)> = self
            .temps
            .iter()
            .cloned()
            .zip(self.finals.iter().cloned())
            .collect();
        commit_temps(&pairs).map_err(|e| {
            let first = self
                .finals
                .first()
                .map(PathBuf::as_path)
                .unwrap_or(Path::new("."));
            io_error("cannot move into place the outputs beside", first, e)
        })?;
        self.committed = true;
        Ok(())
    }
}

impl Drop for Staged {
    fn drop(&mut self) {
        if !self.committed {
            discard_temps(&self.temps);
        }
    }
}

/// Name of the temp folder of outputs with stem `stem` written by process `pid`.
fn temp_dir_name(stem: &str, pid: u32) -> String {
    format!(".{stem}.tmp-{pid}")
}

/// Where `final_path` is written before the rename: `.<stem>.tmp-<pid>/<name>` in
/// the same folder.
pub fn temp_path(final_path: &Path) -> PathBuf {
    let stem = final_path.file_stem().unwrap_or_default().to_string_lossy();
    let name = final_path.file_name().unwrap_or_default();
    final_path
        .with_file_name(temp_dir_name(&stem, std::process::id()))
        .join(name)
}

/// The temp paths of `finals`, with their folders created.
pub fn prepare_temps(finals: &[PathBuf]) -> std::io::Result<Vec<PathBuf>> {
    let temps: Vec<PathBuf> = finals.iter().map(|f| temp_path(f)).collect();
    for t in &temps {
        if let Some(d) = t.parent() {
            std::fs::create_dir_all(d)?;
        }
    }
    Ok(temps)
}

/// Moves written temps into place: first every side file of the temp folders, then
/// the main files (the order in `pairs`), then removes the emptied folders.
pub fn commit_temps(pairs: &[(PathBuf, PathBuf)]) -> std::io::Result<()> {
    let mut dirs: Vec<(PathBuf, PathBuf)> = Vec::new();
    for (t, f) in pairs {
        if let (Some(td), Some(fd)) = (t.parent(), f.parent()) {
            if !dirs.iter().any(|(d, _)| d == td) {
                dirs.push((td.to_path_buf(), fd.to_path_buf()));
            }
        }
    }
    for (td, fd) in &dirs {
        for entry in std::fs::read_dir(td)? {
            let p = entry?.path();
            if !pairs.iter().any(|(t, _)| *t == p) {
                let name = p.file_name().unwrap_or_default();
                std::fs::rename(&p, fd.join(name))?;
            }
        }
    }
    for (t, f) in pairs {
        std::fs::rename(t, f)?;
    }
    for (td, _) in &dirs {
        std::fs::remove_dir(td)?;
    }
    Ok(())
}

/// Removes the temp folders of `temps` (after a failure). Only folders named like
/// ours are removed.
pub fn discard_temps(temps: &[PathBuf]) {
    for t in temps {
        if let Some(d) = t.parent() {
            let is_ours = d
                .file_name()
                .is_some_and(|n| n.to_string_lossy().contains(".tmp-"));
            if is_ours && d.exists() {
                let _ = std::fs::remove_dir_all(d);
            } else {
                let _ = std::fs::remove_file(t);
            }
        }
    }
}

/// Whether `entry` (a file or folder name) is a temp of the output named `name`:
/// our temp folder (`.<stem>.tmp-<digits>`, also `.<stem>.tmp-<digits>.<ext>` and
/// `..` forms of older layouts and writers' temps) or a writer's temp of the final
/// name (`.<name>.tmp<digits>` of older writers, `.<name>.<pid>.<n>.tmp` of
/// densebody_body::fsutil::write_atomic).
pub fn is_temp_of(entry: &str, name: &str) -> bool {
    let stem = Path::new(name)
        .file_stem()
        .unwrap_or_default()
        .to_string_lossy()
        .into_owned();
    let starts_digit = |rest: Option<&str>| {
        rest.and_then(|r| r.chars().next())
            .is_some_and(|c| c.is_ascii_digit())
    };
    let ours = |e: &str| starts_digit(e.strip_prefix(&format!(".{stem}.tmp-")));
    ours(entry)
        || entry.strip_prefix('.').is_some_and(ours)
        || starts_digit(entry.strip_prefix(&format!(".{name}.tmp")))
        || densebody_body::fsutil::is_temp_of(entry, name)
}

/// Removes temps an earlier (killed) run left for `final_path`. Only this output's
/// own temp names are touched, so other shards' live temps are safe.
pub fn remove_stale_temps(final_path: &Path) -> std::io::Result<()> {
    let Some(dir) = final_path.parent() else {
        return Ok(());
    };
    let name = final_path
        .file_name()
        .unwrap_or_default()
        .to_string_lossy()
        .into_owned();
    let dir = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(e),
    };
    for entry in entries.flatten() {
        if is_temp_of(&entry.file_name().to_string_lossy(), &name) {
            let p = entry.path();
            if entry.file_type().is_ok_and(|t| t.is_dir()) {
                std::fs::remove_dir_all(p)?;
            } else {
                std::fs::remove_file(p)?;
            }
        }
    }
    Ok(())
}

/// Writes `bytes` to `path` through a temp file and a rename: a reader never sees
/// a half-written file; a crash leaves only a hidden temp.
/// The folder is created if needed; the error names the file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), PipelineError> {
    let err = |source| PipelineError::Write {
        path: path.to_path_buf(),
        source,
    };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(err)?;
    }
    densebody_body::fsutil::write_atomic(path, bytes).map_err(err)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn side_files_move_with_their_main_file() {
        let d = tempfile::tempdir().unwrap();
        let finals = vec![d.path().join("sub/a.gltf"), d.path().join("sub/a.json")];
        std::fs::create_dir_all(d.path().join("sub")).unwrap();
        let temps = prepare_temps(&finals).unwrap();
        assert_eq!(temps[0].parent(), temps[1].parent());
        std::fs::write(&temps[0], "gltf referencing a.bin").unwrap();
        std::fs::write(temps[0].with_file_name("a.bin"), "buffer").unwrap();
        std::fs::write(&temps[1], "{}").unwrap();
        let pairs: Vec<_> = temps.iter().cloned().zip(finals.iter().cloned()).collect();
        commit_temps(&pairs).unwrap();
        let mut names: Vec<String> = std::fs::read_dir(d.path().join("sub"))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(names, ["a.bin", "a.gltf", "a.json"]);
    }

    #[test]
    fn discard_removes_the_temp_folder() {
        let d = tempfile::tempdir().unwrap();
        let finals = vec![d.path().join("a.glb")];
        let temps = prepare_temps(&finals).unwrap();
        std::fs::write(&temps[0], "partial").unwrap();
        std::fs::write(temps[0].with_file_name("a.bin"), "side").unwrap();
        discard_temps(&temps);
        assert_eq!(std::fs::read_dir(d.path()).unwrap().count(), 0);
    }

    #[test]
    fn staged_outputs_commit_or_vanish() {
        let d = tempfile::tempdir().unwrap();
        let finals = vec![d.path().join("sub/a.glb"), d.path().join("sub/a.json")];
        let staged = Staged::prepare(&finals).unwrap();
        std::fs::write(&staged.temps()[0], "glb").unwrap();
        drop(staged);
        assert_eq!(std::fs::read_dir(d.path().join("sub")).unwrap().count(), 0);
        let staged = Staged::prepare(&finals).unwrap();
        std::fs::write(&staged.temps()[0], "glb").unwrap();
        let e = Staged::commit(staged).unwrap_err().to_string();
        assert!(e.contains("a.json was not written"), "{e}");
        assert_eq!(std::fs::read_dir(d.path().join("sub")).unwrap().count(), 0);
        let staged = Staged::prepare(&finals).unwrap();
        for t in staged.temps() {
            std::fs::write(t, "x").unwrap();
        }
        staged.commit().unwrap();
        assert!(finals.iter().all(|f| f.is_file()));
        assert_eq!(std::fs::read_dir(d.path().join("sub")).unwrap().count(), 2);
    }

    #[test]
    fn stale_temp_folders_are_removed() {
        let d = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(d.path().join(".a.tmp-77")).unwrap();
        std::fs::write(d.path().join(".a.tmp-77/a.glb"), "x").unwrap();
        std::fs::write(d.path().join(".a.glb.tmp12"), "x").unwrap();
        std::fs::create_dir_all(d.path().join(".b.tmp-77")).unwrap();
        remove_stale_temps(&d.path().join("a.glb")).unwrap();
        let names: Vec<String> = std::fs::read_dir(d.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, [".b.tmp-77"]);
    }
}
