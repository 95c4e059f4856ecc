//! One module per subcommand: argument parsing and output; the work is in the
//! library crates.

pub mod animate;
pub mod args;
pub mod batch;
pub mod bench;
pub mod bench_pipeline;
pub mod eval;
pub mod fit;
pub mod landmarks;
pub mod model;
pub mod poses;
pub mod reconstruct;
pub mod synth;
pub mod train;
pub mod uvmap;
