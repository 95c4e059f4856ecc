//! Library half of the `densebody` binary: the photo-to-avatar pipeline and helpers
//! shared by subcommands (and fuzz targets).

use std::fmt::Display;

pub mod batch;
pub mod batch_temp;
pub mod eval_metrics;
pub mod photo;
pub mod photo_frame;
pub mod photo_preview;
pub mod pipeline;
pub mod pipeline_export;
pub mod pipeline_texture;
pub mod train;
pub mod tta;

/// Process exit codes (documented in docs/cli.md).
pub mod exit {
    /// Generic failure.
    pub const FAILURE: i32 = 1;
    /// Bad command-line usage (clap uses 2 as well).
    pub const USAGE: i32 = 2;
    /// An input file is missing, unreadable or invalid.
    pub const BAD_INPUT: i32 = 3;
    /// A batch finished but some items failed.
    pub const PARTIAL: i32 = 4;
}

/// An error that carries its process exit code. Anywhere in an `anyhow` chain, `main`
/// finds it and exits with `code`.
#[derive(Debug, thiserror::Error)]
#[error("{message}")]
pub struct CliError {
    pub code: i32,
    pub message: String,
}

/// An input-file error (exit code 3): `message` should name the file and the problem.
pub fn bad_input(message: impl Display) -> anyhow::Error {
    CliError {
        code: exit::BAD_INPUT,
        message: message.to_string(),
    }
    .into()
}

/// A command-line usage error (exit code 2) that clap cannot catch, e.g. conflicting
/// values.
pub fn usage(message: impl Display) -> anyhow::Error {
    CliError {
        code: exit::USAGE,
        message: message.to_string(),
    }
    .into()
}

/// The exit code for an error: the first `CliError` in its chain, else 1.
pub fn exit_code_of(e: &anyhow::Error) -> i32 {
    e.chain()
        .find_map(|c| c.downcast_ref::<CliError>())
        .map(|c| c.code)
        .unwrap_or(exit::FAILURE)
}
