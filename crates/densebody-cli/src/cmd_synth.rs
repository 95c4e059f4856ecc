//! `densebody synth`.

/// Arguments of `densebody synth`.
#[derive(clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`densebody synth` is not implemented yet")
}
