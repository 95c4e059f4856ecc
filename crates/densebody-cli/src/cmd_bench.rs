//! `densebody bench`.

/// Arguments of `densebody bench`.
#[derive(clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`densebody bench` is not implemented yet")
}
