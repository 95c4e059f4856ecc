//! `densebody reconstruct`: one photo to a rigged avatar.

use std::path::PathBuf;

use densebody_photo::{load_photo, PhotoLimits};
use densebody_pipeline::{output_format, GroupOutputs, People, PersonBox, PersonChoice};

use super::args::{ExportArgs, PipelineArgs};
use crate::exit::{bad_input, pipeline as pipeline_error, usage};

const EXAMPLE: &str = "Examples:
  densebody reconstruct photo.jpg -o avatar.glb
  densebody reconstruct photo.jpg -o avatar.glb -o avatar.json --rig mixamo --preview check.png
  densebody reconstruct group.jpg -o left.usda --bbox 120,40,300,820   # pick one person
  densebody reconstruct group.jpg -o team.glb --people all --scene     # team.person0.glb, ..., team.scene.glb + .usda";

/// Arguments of `densebody reconstruct`.
#[derive(clap::Args)]
#[command(after_help = EXAMPLE)]
pub struct Args {
    /// The photo (JPEG or PNG, any size up to the limits in docs/cli.md).
    pub photo: PathBuf,
    /// Output file(s); the extension picks the format: .glb, .gltf, .usda, .usdc, .usdz,
    /// .obj, .bvh (skeleton + pose) or .json (fit parameters and joints).
    #[arg(short, long, required = true)]
    pub output: Vec<PathBuf>,
    /// The person's box in photo pixels, X,Y,W,H: the detected person that best
    /// overlaps it (without a pose model, the box frames the crop).
    #[arg(long, value_name = "X,Y,W,H", conflicts_with = "person")]
    pub bbox: Option<String>,
    /// Which person, counted from the left from 0 (default: the largest).
    #[arg(long, value_name = "N", conflicts_with = "people")]
    pub person: Option<usize>,
    /// Whose avatars: `largest` (default), `all` (one avatar each, OUT.glb ->
    /// OUT.person0.glb, OUT.person1.glb, ... from the left; needs the pose model)
    /// or an index N (as --person N).
    #[arg(long, value_name = "WHO", conflicts_with = "bbox", value_parser = parse_people)]
    pub people: Option<People>,
    /// With --people all: also every person together at their places in the
    /// photo, standing on one floor, as OUT.scene.glb and OUT.scene.usda.
    #[arg(long)]
    pub scene: bool,
    /// Also write a PNG with the fitted outline and joints over the photo.
    #[arg(long, value_name = "P.png")]
    pub preview: Option<PathBuf>,
    /// Print the outcome (crop box, fit residual, warnings) as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// Print machine-readable progress lines ("progress: FRACTION STAGE") on
    /// stderr, for front-ends such as the Blender add-on.
    #[arg(long)]
    pub progress_lines: bool,
    #[command(flatten)]
    pub pipeline: PipelineArgs,
    #[command(flatten)]
    pub export: ExportArgs,
}

/// Parses `--people` (largest, all or an index).
pub fn parse_people(s: &str) -> Result<People, String> {
    s.parse()
        .map_err(|e: densebody_pipeline::PipelineError| e.to_string())
}

/// Parses `X,Y,W,H` (photo pixels, W and H > 0).
pub fn parse_bbox(s: &str) -> Result<PersonBox, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("--bbox {s:?}: expected four numbers X,Y,W,H"))?;
    match v[..] {
        [x, y, w, h] if PersonBox::new(x, y, w, h).is_valid() => Ok(PersonBox::new(x, y, w, h)),
        [_, _, _, _] => Err(format!(
            "--bbox {s:?}: W and H must be positive and all values finite"
        )),
        _ => Err(format!(
            "--bbox {s:?}: expected four numbers X,Y,W,H, got {}",
            v.len()
        )),
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    for p in &args.output {
        output_format(p).map_err(pipeline_error)?;
    }
    let export = args.export.options();
    let outputs = &args.output;
    if let Some(p) = &args.preview {
        if !p.extension().is_some_and(|e| e.eq_ignore_ascii_case("png")) {
            return Err(usage(format!(
                "--preview {} must be a .png file",
                p.display()
            )));
        }
    }
    let bbox = args
        .bbox
        .as_deref()
        .map(parse_bbox)
        .transpose()
        .map_err(usage)?;
    let progress = |f: f32, stage: &str| {
        if args.progress_lines {
            eprintln!("progress: {f:.2} {stage}");
        }
        tracing::info!(stage, "reconstruct");
    };
    // The photo first: a bad photo is reported before the (slower) model loading.
    progress(0.0, "reading photo");
    let photo = load_photo(&args.photo, &PhotoLimits::default()).map_err(bad_input)?;
    if let Some(PersonBox { x, y, w, h }) = bbox {
        let (pw, ph) = (f64::from(photo.rgb.width()), f64::from(photo.rgb.height()));
        if x + w <= 0.0 || y + h <= 0.0 || x >= pw || y >= ph {
            return Err(usage(format!(
                "--bbox {x},{y},{w},{h} lies outside the {pw}x{ph} photo {}",
                args.photo.display()
            )));
        }
    }
    let people = args.people.unwrap_or_default();
    if args.scene && people != People::All {
        return Err(usage("--scene needs --people all"));
    }
    progress(0.1, "loading network and body model");
    let pipeline = args.pipeline.load()?;
    progress(0.3, "predicting and fitting");
    if people == People::All {
        return run_all(&args, &pipeline, &photo, &export, progress);
    }
    let choice = match (bbox, args.person, people) {
        (Some(b), _, _) => PersonChoice::Box(b),
        (None, Some(n), _) | (None, None, People::Index(n)) => PersonChoice::Index(n),
        (None, None, _) => PersonChoice::Largest,
    };
    let outcome = pipeline
        .reconstruct_to(&photo, &export, choice, outputs, args.preview.as_deref())
        .map_err(pipeline_error)?;
    progress(0.95, "writing outputs");
    for w in &outcome.warnings {
        eprintln!("warning: {}: {w}", args.photo.display());
    }
    if args.json {
        let c = outcome.crop;
        let mut json = serde_json::json!({
            "photo": args.photo.display().to_string(),
            "outputs": outputs.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
            "crop_box": [c.x, c.y, c.w, c.h],
            "fit_residual_mm": outcome.fit_residual_mm,
            "landmark_error_px": outcome.landmark_error_px,
            "landmark_pck": outcome.landmark_pck.map(|[a, b]| serde_json::json!({"0.05": a, "0.1": b})),
            "warnings": outcome.warnings,
        });
        if let Some(p) = &outcome.person {
            json["person"] = serde_json::json!({
                "index": p.index,
                "count": p.count,
                "box": p.body_box,
                "score": p.score,
                "landmarks_seen": p.seen.iter().filter(|&&s| s).count(),
            });
        }
        println!("{}", serde_json::to_string_pretty(&json)?);
    } else if let Some(px) = outcome.landmark_error_px {
        eprintln!("landmark error {px:.1} px (median, fitted vs detected)");
    } else {
        eprintln!("fit residual {:.1} mm", outcome.fit_residual_mm);
    }
    progress(1.0, "done");
    Ok(())
}

/// `--people all`: every person's outputs, the scene and the group preview.
fn run_all(
    args: &Args,
    pipeline: &densebody_pipeline::Pipeline,
    photo: &densebody_photo::Photo,
    export: &densebody_pipeline::ReconstructOptions,
    progress: impl Fn(f32, &str),
) -> anyhow::Result<()> {
    if !pipeline.has_pose_model() {
        return Err(usage(
            "--people all needs the pose model (drop --no-pose-model)",
        ));
    }
    let group = GroupOutputs {
        scene: args.scene,
        preview: args.preview.clone(),
    };
    let info = pipeline
        .reconstruct_people_to(photo, export, &args.output, &group)
        .map_err(pipeline_error)?;
    progress(0.95, "writing outputs");
    for w in &info.warnings {
        eprintln!("warning: {}: {w}", args.photo.display());
    }
    if args.json {
        let json = serde_json::json!({
            "photo": args.photo.display().to_string(),
            "people": info.people,
            "scene": info.scene,
            "warnings": info.warnings,
        });
        println!("{}", serde_json::to_string_pretty(&json)?);
    } else {
        eprintln!(
            "{} people{}",
            info.people.len(),
            if info.scene.is_empty() {
                String::new()
            } else {
                format!(", scene {}", info.scene.join(", "))
            }
        );
    }
    progress(1.0, "done");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::parse_bbox;

    #[test]
    fn bbox_parsing() {
        assert_eq!(
            parse_bbox("1,2,3,4").unwrap().to_array(),
            [1.0, 2.0, 3.0, 4.0]
        );
        assert_eq!(
            parse_bbox(" -5.5, 0,10 ,20").unwrap().to_array(),
            [-5.5, 0.0, 10.0, 20.0]
        );
        for bad in [
            "1,2,3",
            "1,2,3,4,5",
            "a,b,c,d",
            "0,0,0,10",
            "0,0,10,-1",
            "0,0,inf,1",
            "",
        ] {
            assert!(parse_bbox(bad).is_err(), "{bad}");
        }
    }
}
