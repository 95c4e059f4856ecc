//! Photo in, rigged .glb out, through the library API.
//!
//! usage: cargo run --release -p densebody-pipeline --example photo_to_glb -- PHOTO OUT.glb

use std::path::PathBuf;

use densebody_pipeline::{PersonChoice, Pipeline, PipelineOptions, ReconstructOptions};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args_os().skip(1).map(PathBuf::from);
    let (Some(photo), Some(out)) = (args.next(), args.next()) else {
        return Err("usage: photo_to_glb PHOTO OUT.glb".into());
    };
    let pipeline = Pipeline::load(&PipelineOptions::default())?;
    let image = densebody_photo::load_photo(&photo, &pipeline.limits)?;
    // Written under a temp name first and renamed: a reader never sees half a file.
    let outcome = pipeline.reconstruct_to(
        &image,
        &ReconstructOptions::default(),
        PersonChoice::Largest,
        std::slice::from_ref(&out),
        None,
    )?;
    println!(
        "{} -> {} (fit residual {:.1} mm)",
        photo.display(),
        out.display(),
        outcome.fit_residual_mm
    );
    for w in outcome.warnings {
        eprintln!("warning: {w}");
    }
    Ok(())
}
