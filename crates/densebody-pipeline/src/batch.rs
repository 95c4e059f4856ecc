//! Batch mechanics of `densebody batch`: discovery, deterministic sharding, output
//! naming, resume, temp-file + rename, per-file failure isolation and the report.
//! The per-file work is injected (`ItemOp`), so all of this is tested with cheap
//! operations and the real pipeline plugs in unchanged.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// File extensions taken for photos (compared case-insensitively).
pub const IMAGE_EXTENSIONS: [&str; 3] = ["jpg", "jpeg", "png"];

use crate::error::{ErrorKind, PipelineError};
use crate::staging::{remove_stale_temps, write_atomic, Staged};

/// Batch-level errors (per-file errors go into the report instead).
#[derive(Debug, thiserror::Error)]
pub enum BatchError {
    #[error("input folder {path} cannot be read: {source}")]
    ReadDir {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("input {path} is not a folder")]
    NotADir { path: PathBuf },
    #[error("invalid --shard {spec:?}: {reason} (expected I/N with 0 <= I < N, e.g. 0/4)")]
    BadShard { spec: String, reason: String },
    #[error("cannot write {path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// One shard of the work: files whose shard key modulo `count` is `index`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Shard {
    pub index: u32,
    pub count: u32,
}

impl Shard {
    /// The whole input as one shard.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Parses `I/N` (0-based I, as Kubernetes' JOB_COMPLETION_INDEX and Slurm arrays
    /// started at 0 give it).
    pub fn parse(spec: &str) -> Result<Shard, BatchError> {
        let bad = |reason: &str| BatchError::BadShard {
            spec: spec.to_string(),
            reason: reason.to_string(),
        };
        let (i, n) = spec.split_once('/').ok_or_else(|| bad("no '/'"))?;
        let index: u32 = i.trim().parse().map_err(|_| bad("I is not a number"))?;
        let count: u32 = n.trim().parse().map_err(|_| bad("N is not a number"))?;
        if count == 0 {
            return Err(bad("N must be at least 1"));
        }
        if index >= count {
            return Err(bad("I must be less than N"));
        }
        Ok(Shard { index, count })
    }

    /// Whether the file with relative path `rel` belongs to this shard.
    pub fn contains(&self, rel: &str) -> bool {
        shard_key(rel) % u64::from(self.count) == u64::from(self.index)
    }
}

/// The shard key of a relative path: 64-bit FNV-1a of its UTF-8 bytes with `/`
/// separators. It depends on the path alone, so every machine agrees without
/// coordination and adding files never moves other files between shards.
pub fn shard_key(rel: &str) -> u64 {
    rel.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// The relative path as a `/`-separated string (the shard key and report name).
pub fn rel_string(rel: &Path) -> String {
    rel.components()
        .map(|c| c.as_os_str().to_string_lossy())
        .collect::<Vec<_>>()
        .join("/")
}

fn is_image(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| IMAGE_EXTENSIONS.iter().any(|x| e.eq_ignore_ascii_case(x)))
}

/// All photos under `dir`, recursively, as sorted relative paths. Hidden entries
/// (names starting with '.') are skipped: they hold our own temp files and
/// editor/OS clutter. Symlinked folders are not followed (no cycles).
pub fn discover(dir: &Path) -> Result<Vec<PathBuf>, BatchError> {
    let meta = std::fs::metadata(dir).map_err(|source| BatchError::ReadDir {
        path: dir.to_path_buf(),
        source,
    })?;
    if !meta.is_dir() {
        return Err(BatchError::NotADir {
            path: dir.to_path_buf(),
        });
    }
    let mut out = Vec::new();
    let mut stack = vec![PathBuf::new()];
    while let Some(rel) = stack.pop() {
        let abs = dir.join(&rel);
        let entries = std::fs::read_dir(&abs).map_err(|source| BatchError::ReadDir {
            path: abs.clone(),
            source,
        })?;
        for entry in entries {
            let entry = entry.map_err(|source| BatchError::ReadDir {
                path: abs.clone(),
                source,
            })?;
            let name = entry.file_name();
            if name.to_string_lossy().starts_with('.') {
                continue;
            }
            let child = rel.join(&name);
            let ft = entry.file_type().map_err(|source| BatchError::ReadDir {
                path: abs.clone(),
                source,
            })?;
            if ft.is_dir() {
                stack.push(child);
            } else if is_image(&child) && (ft.is_file() || dir.join(&child).is_file()) {
                out.push(child);
            }
        }
    }
    out.sort_by_key(|p| rel_string(p));
    Ok(out)
}

/// One photo to convert.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BatchItem {
    /// Absolute (or caller-relative) input path.
    pub input: PathBuf,
    /// Path relative to the input folder, `/`-separated.
    pub rel: String,
    /// Final output paths, one per format, in the order of the formats.
    pub outputs: Vec<PathBuf>,
}

/// Plans the work of one shard: output paths mirror the input folders, `a/b.jpg` ->
/// `a/b.glb`. If two photos would share an output (`b.jpg` and `b.png` in one
/// folder) both keep their extension (`b.jpg.glb`, `b.png.glb`). Collisions are
/// resolved over the whole listing, before sharding, so all shards agree.
pub fn plan(
    in_dir: &Path,
    out_dir: &Path,
    files: &[PathBuf],
    formats: &[String],
    shard: Shard,
) -> Vec<BatchItem> {
    let stem_key = |p: &Path| rel_string(&p.with_extension("")).to_lowercase();
    let mut count: HashMap<String, usize> = HashMap::new();
    for f in files {
        *count.entry(stem_key(f)).or_default() += 1;
    }
    files
        .iter()
        .filter(|f| shard.contains(&rel_string(f)))
        .map(|f| {
            let base = if count[&stem_key(f)] > 1 {
                f.clone()
            } else {
                f.with_extension("")
            };
            let outputs = formats
                .iter()
                .map(|fmt| {
                    let mut name = base.file_name().unwrap_or_default().to_os_string();
                    name.push(".");
                    name.push(fmt);
                    out_dir.join(base.with_file_name(name))
                })
                .collect();
            BatchItem {
                input: in_dir.join(f),
                rel: rel_string(f),
                outputs,
            }
        })
        .collect()
}

/// The output of person `index` of a photo: `a/b.glb` -> `a/b.person<index>.glb`
/// (`--people all`).
pub fn person_output(path: &Path, index: usize) -> PathBuf {
    let ext = path.extension().map(|e| e.to_string_lossy().into_owned());
    let stem = path.file_stem().unwrap_or_default().to_string_lossy();
    let name = match ext {
        Some(e) => format!("{stem}.person{index}.{e}"),
        None => format!("{stem}.person{index}"),
    };
    path.with_file_name(name)
}

/// The name an output of person `N` had before `--people all` (`batch
/// --all-people` wrote `a/b.pN.glb` for `a/b.personN.glb`); None for other names.
pub fn legacy_person_output(path: &Path) -> Option<PathBuf> {
    let name = path.file_name()?.to_str()?;
    let (head, ext) = name.rsplit_once('.')?;
    let (stem, index) = head.rsplit_once(".person")?;
    index.parse::<usize>().ok()?;
    Some(path.with_file_name(format!("{stem}.p{index}.{ext}")))
}

/// Whether every output of `item` exists under its final name. Outputs only get
/// their final name by a rename after a complete write, so existing means complete.
/// A person's output also counts under its earlier name ([`legacy_person_output`]),
/// so `--resume` skips photos that `--all-people` finished before the rename.
pub fn is_complete(item: &BatchItem) -> bool {
    item.outputs.iter().all(|o| o.is_file())
        || item
            .outputs
            .iter()
            .all(|o| legacy_person_output(o).is_some_and(|l| l.is_file()))
}

/// What a successful per-file operation reports back.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ItemInfo {
    /// Fit residual, millimetres, if the operation fitted a body.
    pub fit_residual_mm: Option<f64>,
    /// Non-fatal problems (e.g. a poor fit).
    pub warnings: Vec<String>,
    /// One entry per person written (`--people all`); empty otherwise.
    pub people: Vec<PersonReport>,
    /// The scene files written (`--scene`); empty otherwise.
    pub scene: Vec<String>,
}

/// One person of a photo in the report (`--people all`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PersonReport {
    /// Index from the left, as in the output names (`<stem>.person<index>.<ext>`).
    pub index: usize,
    /// Serialised as `[x, y, w, h]`, photo pixels.
    pub person_box: crate::PersonBox,
    pub fit_residual_mm: f64,
    pub outputs: Vec<String>,
}

/// The per-file work: read `item.input`, write each output to the given temp path
/// (same order as `item.outputs`). The batch renames them on success.
pub trait ItemOp: Sync {
    fn process(
        &self,
        item: &BatchItem,
        temp_outputs: &[PathBuf],
    ) -> Result<ItemInfo, PipelineError>;
}

impl<F> ItemOp for F
where
    F: Fn(&BatchItem, &[PathBuf]) -> Result<ItemInfo, PipelineError> + Sync,
{
    fn process(
        &self,
        item: &BatchItem,
        temp_outputs: &[PathBuf],
    ) -> Result<ItemInfo, PipelineError> {
        self(item, temp_outputs)
    }
}

/// Per-file status in the report.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    Ok,
    Failed,
    Skipped,
}

/// One line of the report.
#[derive(Debug, Clone, Serialize)]
pub struct ReportEntry {
    pub input: String,
    pub outputs: Vec<String>,
    pub status: Status,
    pub seconds: f64,
    pub fit_residual_mm: Option<f64>,
    pub warnings: Vec<String>,
    pub error: Option<String>,
    /// The exit code `densebody reconstruct` would give this file (0 when ok).
    pub exit_code: i32,
    /// The people written (`--people all`).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub people: Vec<PersonReport>,
    /// The scene of all people (`--scene`).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub scene: Vec<String>,
}

/// The `--report` file.
#[derive(Debug, Clone, Serialize)]
pub struct BatchReport {
    pub version: u32,
    pub shard: Shard,
    pub jobs: usize,
    pub seconds: f64,
    pub ok: usize,
    pub failed: usize,
    pub skipped: usize,
    pub files: Vec<ReportEntry>,
}

/// How to run a batch.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub jobs: usize,
    pub resume: bool,
    pub shard: Shard,
    /// Test-only delay between writing a file's temp outputs and renaming them.
    pub slow_ms: u64,
    /// The report's per-file exit code for a kind of failure (the caller's policy).
    pub exit_code_of: fn(ErrorKind) -> i32,
}

/// Runs `op` over `items` on `jobs` threads. A failing (or panicking) file is
/// recorded and the rest go on.
pub fn run_batch(
    items: &[BatchItem],
    opts: &RunOptions,
    op: &dyn ItemOp,
    on_done: &(dyn Fn(&ReportEntry) + Sync),
) -> Result<BatchReport, BatchError> {
    let t0 = Instant::now();
    // Plain worker threads pulling from a shared index, not a rayon pool: work the
    // per-file operation hands to rayon (the network's kernels) then runs on the
    // global pool with every core, whatever --jobs is.
    let next = AtomicUsize::new(0);
    let slots: Vec<Mutex<Option<ReportEntry>>> = items.iter().map(|_| Mutex::new(None)).collect();
    std::thread::scope(|scope| {
        for _ in 0..opts.jobs.max(1).min(items.len().max(1)) {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(item) = items.get(i) else { break };
                let entry = run_item(item, opts, op);
                on_done(&entry);
                if let Ok(mut slot) = slots[i].lock() {
                    *slot = Some(entry);
                }
            });
        }
    });
    let files: Vec<ReportEntry> = slots
        .into_iter()
        .zip(items)
        .map(|(slot, item)| {
            slot.into_inner()
                .ok()
                .flatten()
                .unwrap_or_else(|| ReportEntry {
                    input: item.rel.clone(),
                    outputs: Vec::new(),
                    status: Status::Failed,
                    seconds: 0.0,
                    fit_residual_mm: None,
                    warnings: Vec::new(),
                    error: Some("internal error: the worker thread stopped".into()),
                    exit_code: (opts.exit_code_of)(ErrorKind::Failure),
                    people: Vec::new(),
                    scene: Vec::new(),
                })
        })
        .collect();
    let count = |s| files.iter().filter(|e| e.status == s).count();
    Ok(BatchReport {
        version: 1,
        shard: opts.shard,
        jobs: opts.jobs.max(1),
        seconds: t0.elapsed().as_secs_f64(),
        ok: count(Status::Ok),
        failed: count(Status::Failed),
        skipped: count(Status::Skipped),
        files,
    })
}

fn run_item(item: &BatchItem, opts: &RunOptions, op: &dyn ItemOp) -> ReportEntry {
    let t0 = Instant::now();
    let mut entry = ReportEntry {
        input: item.rel.clone(),
        outputs: item
            .outputs
            .iter()
            .map(|o| o.display().to_string())
            .collect(),
        status: Status::Ok,
        seconds: 0.0,
        fit_residual_mm: None,
        warnings: Vec::new(),
        error: None,
        exit_code: 0,
        people: Vec::new(),
        scene: Vec::new(),
    };
    let result = (|| -> Result<Option<ItemInfo>, PipelineError> {
        if opts.resume && is_complete(item) {
            // A complete item's final names exist; temps of a killed run may too.
            for o in &item.outputs {
                remove_stale_temps(o).map_err(|e| {
                    PipelineError::Failed(format!(
                        "cannot clean temp files next to {}: {e}",
                        o.display()
                    ))
                })?;
            }
            return Ok(None);
        }
        let staged = Staged::prepare(&item.outputs)?;
        let info = match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            op.process(item, staged.temps())
        })) {
            Ok(r) => r,
            Err(p) => Err(PipelineError::Failed(format!(
                "internal error (panic) while processing {}: {}",
                item.input.display(),
                panic_text(&p)
            ))),
        }?;
        if opts.slow_ms > 0 {
            // Test hook (DENSEBODY_TEST_SLOW_MS): widens the window in which a kill
            // finds temp files on disk.
            std::thread::sleep(std::time::Duration::from_millis(opts.slow_ms));
        }
        staged.commit()?;
        Ok(Some(info))
    })();
    match result {
        Ok(Some(info)) => {
            entry.fit_residual_mm = info.fit_residual_mm;
            entry.warnings = info.warnings;
            entry.people = info.people;
            entry.scene = info.scene;
        }
        Ok(None) => entry.status = Status::Skipped,
        Err(e) => {
            entry.status = Status::Failed;
            entry.exit_code = (opts.exit_code_of)(e.kind());
            entry.error = Some(e.to_string());
        }
    }
    entry.seconds = t0.elapsed().as_secs_f64();
    entry
}

fn panic_text(p: &Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown".into())
}

/// Writes the report as pretty JSON, atomically.
pub fn write_report(path: &Path, report: &BatchReport) -> Result<(), BatchError> {
    let json = serde_json::to_vec_pretty(report).map_err(|e| BatchError::Write {
        path: path.to_path_buf(),
        source: e.into(),
    })?;
    write_atomic(path, &json).map_err(|e| match e {
        PipelineError::Write { path, source } => BatchError::Write { path, source },
        other => BatchError::Write {
            path: path.to_path_buf(),
            source: std::io::Error::other(other.to_string()),
        },
    })
}

#[cfg(test)]
mod tests;
