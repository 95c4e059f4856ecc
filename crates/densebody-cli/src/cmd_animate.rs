//! `densebody animate`.

/// Arguments of `densebody animate`.
#[derive(clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`densebody animate` is not implemented yet")
}
