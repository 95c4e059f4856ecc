//! `densebody model`.

/// Arguments of `densebody model`.
#[derive(clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`densebody model` is not implemented yet")
}
