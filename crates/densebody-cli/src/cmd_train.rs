//! `densebody train`.

/// Arguments of `densebody train`.
#[derive(clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`densebody train` is not implemented yet")
}
