//! `densebody batch`.

/// Arguments of `densebody batch`.
#[derive(clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`densebody batch` is not implemented yet")
}
