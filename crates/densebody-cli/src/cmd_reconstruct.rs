//! `densebody reconstruct`.

/// Arguments of `densebody reconstruct`.
#[derive(clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`densebody reconstruct` is not implemented yet")
}
