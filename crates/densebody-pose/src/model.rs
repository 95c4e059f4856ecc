//! The pose models: loading (once, shared by threads) and inference on the
//! crate's own ONNX runtime ([`crate::graph`]).

use crate::graph::{self, Graph};
use crate::PoseError;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, OnceLock};

/// Threads of the pose models: `DENSEBODY_POSE_THREADS`, else what
/// [`set_pose_threads`] asked for, else every core.
pub const POSE_THREADS_ENV: &str = "DENSEBODY_POSE_THREADS";

static REQUESTED_THREADS: AtomicUsize = AtomicUsize::new(0);

/// Asks for `n` threads in the pose models (0: every core); takes effect only
/// before the first inference of the process, and the environment variable
/// [`POSE_THREADS_ENV`] wins. A batch running one photo per core wants 1: its
/// workers already use every core, and threads on top of them cost time.
pub fn set_pose_threads(n: usize) {
    REQUESTED_THREADS.store(n, Ordering::Relaxed);
}

/// The one pool the pose models run on (built on first use; shared by all models
/// and callers, so parallel photos in a batch do not multiply threads). `None`:
/// single-threaded.
fn pool() -> Option<Arc<rayon::ThreadPool>> {
    static POOL: OnceLock<Option<Arc<rayon::ThreadPool>>> = OnceLock::new();
    POOL.get_or_init(|| {
        let n = std::env::var(POSE_THREADS_ENV)
            .ok()
            .and_then(|v| v.parse::<usize>().ok())
            .filter(|&n| n > 0)
            .or_else(|| Some(REQUESTED_THREADS.load(Ordering::Relaxed)).filter(|&n| n > 0))
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
        // A pool that cannot be built (no threads to be had) means single-threaded.
        (n > 1)
            .then(|| {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n)
                    .thread_name(|i| format!("densebody-pose-{i}"))
                    .build()
                    .ok()
            })
            .flatten()
            .map(Arc::new)
    })
    .clone()
}

/// Runs `f(threads)` on the pose models' pool with its thread count, or here with
/// 1 when there is no pool (one pose thread) or the caller is already a rayon
/// worker: the caller then has the cores, and entering the pool would make it
/// steal its own caller's jobs while it waits.
fn on_pool<R: Send>(f: impl FnOnce(usize) -> R + Send) -> R {
    match pool() {
        Some(p) if rayon::current_thread_index().is_none() => {
            let n = p.current_num_threads();
            p.install(|| f(n))
        }
        _ => f(1),
    }
}

/// `f` over `items`, in order: side by side on the pose models' pool (each call
/// then runs its models on one thread), or one after the other (see [`on_pool`]).
pub(crate) fn map_on_pool<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    use rayon::prelude::*;
    on_pool(|threads| {
        if threads > 1 {
            items.par_iter().map(&f).collect()
        } else {
            items.iter().map(&f).collect()
        }
    })
}

/// One compiled model with a fixed NHWC `[1, side, side, 3]` input.
pub(crate) struct Net {
    path: PathBuf,
    graph: Graph,
    /// For each requested output (by element count), its index in the model's
    /// outputs. Sizes identify the outputs unambiguously and do not depend on how
    /// the converter named them.
    picks: Vec<usize>,
}

impl Net {
    /// `outputs`: (description, element count) of the tensors `run` returns, in
    /// that order, found by their element counts.
    pub(crate) fn load(
        path: &Path,
        side: usize,
        outputs: &[(&str, usize)],
    ) -> Result<Net, PoseError> {
        Net::load_picking(path, side, outputs, |sizes, _, (_, count)| {
            sizes.iter().position(|s| s == count)
        })
    }

    /// [`Net::load`] for models with outputs of equal sizes: `outputs` are
    /// (output name, element count), found by name and checked by count.
    pub(crate) fn load_named(
        path: &Path,
        side: usize,
        outputs: &[(&str, usize)],
    ) -> Result<Net, PoseError> {
        Net::load_picking(path, side, outputs, |sizes, names, (name, count)| {
            names
                .iter()
                .position(|n| n == name)
                .filter(|&i| sizes[i] == *count)
        })
    }

    fn load_picking(
        path: &Path,
        side: usize,
        outputs: &[(&str, usize)],
        pick: impl Fn(&[usize], &[String], &(&str, usize)) -> Option<usize>,
    ) -> Result<Net, PoseError> {
        let graph = Net::compile(path, side)?;
        let sizes = graph.output_sizes();
        let names = graph.output_names();
        let mut picks = Vec::with_capacity(outputs.len());
        for wanted in outputs {
            let Some(i) = pick(&sizes, names, wanted) else {
                let (what, count) = wanted;
                return Err(PoseError::ModelInterface {
                    path: path.to_path_buf(),
                    problem: format!(
                        "no output of {count} values ({what}); outputs {names:?} have {sizes:?}"
                    ),
                });
            };
            picks.push(i);
        }
        Ok(Net {
            path: path.to_path_buf(),
            graph,
            picks,
        })
    }

    fn compile(path: &Path, side: usize) -> Result<Graph, PoseError> {
        match std::fs::metadata(path) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(PoseError::ModelMissing {
                    path: path.to_path_buf(),
                })
            }
            Err(source) => {
                return Err(PoseError::ModelUnreadable {
                    path: path.to_path_buf(),
                    source,
                })
            }
            Ok(m) if !m.is_file() => {
                let source = std::io::Error::other("not a regular file");
                return Err(PoseError::ModelUnreadable {
                    path: path.to_path_buf(),
                    source,
                });
            }
            Ok(_) => {}
        }
        let bytes = std::fs::read(path).map_err(|source| PoseError::ModelUnreadable {
            path: path.to_path_buf(),
            source,
        })?;
        graph::compile(&bytes, &[1, side, side, 3]).map_err(|e| match e {
            graph::CompileError::Invalid(message) => PoseError::ModelInvalid {
                path: path.to_path_buf(),
                message,
            },
            graph::CompileError::Unsupported(problem) => PoseError::ModelInterface {
                path: path.to_path_buf(),
                problem,
            },
        })
    }

    /// Runs on one NHWC image (`side * side * 3` floats); returns the requested
    /// outputs in the order given to `load`.
    pub(crate) fn run(&self, input: Vec<f32>) -> Result<Vec<Vec<f32>>, PoseError> {
        let results = on_pool(|threads| self.graph.run(&input, threads)).map_err(|message| {
            PoseError::Inference {
                path: self.path.clone(),
                message,
            }
        })?;
        let mut results: Vec<Option<Vec<f32>>> = results.into_iter().map(Some).collect();
        let mut out = Vec::with_capacity(self.picks.len());
        for &i in &self.picks {
            let values = results.get_mut(i).and_then(|r| r.take());
            let Some(values) = values else {
                return Err(PoseError::Inference {
                    path: self.path.clone(),
                    message: format!("output {i} missing from the results"),
                });
            };
            out.push(values);
        }
        Ok(out)
    }

    pub(crate) fn path(&self) -> &Path {
        &self.path
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn assert_send_sync<T: Send + Sync>() {}

    #[test]
    fn nets_are_shareable() {
        assert_send_sync::<Net>();
    }

    #[test]
    fn missing_and_garbage_files_name_the_file() {
        let dir = tempfile::tempdir().expect("temp dir");
        let missing = dir.path().join("nope.onnx");
        let e = Net::load(&missing, 8, &[])
            .err()
            .expect("missing file fails");
        assert!(matches!(e, PoseError::ModelMissing { .. }));
        assert!(e.to_string().contains("nope.onnx"), "{e}");
        let junk = dir.path().join("junk.onnx");
        std::fs::write(
            &junk,
            b"\x08\x07garbage that is not a protobuf \xff\xff\xff",
        )
        .expect("write");
        let e = Net::load(&junk, 8, &[]).err().expect("garbage fails");
        assert!(matches!(e, PoseError::ModelInvalid { .. }), "{e:?}");
        assert!(e.to_string().contains("junk.onnx"), "{e}");
        let e = Net::load(dir.path(), 8, &[])
            .err()
            .expect("a directory fails");
        assert!(matches!(e, PoseError::ModelUnreadable { .. }), "{e:?}");
    }
}
