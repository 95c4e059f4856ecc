//! `densebody uvmap`.

/// Arguments of `densebody uvmap`.
#[derive(clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`densebody uvmap` is not implemented yet")
}
