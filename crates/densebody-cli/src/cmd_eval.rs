//! `densebody eval`.

/// Arguments of `densebody eval`.
#[derive(clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`densebody eval` is not implemented yet")
}
