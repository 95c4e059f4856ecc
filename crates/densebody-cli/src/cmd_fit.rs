//! `densebody fit`.

/// Arguments of `densebody fit`.
#[derive(clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`densebody fit` is not implemented yet")
}
