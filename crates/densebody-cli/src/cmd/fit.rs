//! `densebody fit`: fit the body model to a mesh or scan (or benchmark the fitter).

use crate::exit::bad_input;
use anyhow::Context;
use densebody_export::obj::{obj_mesh_text, ObjMesh};
use densebody_fit::testing::{bench_fit, CaseSpec};
use densebody_fit::{fit_json, fit_mesh, fit_npz, validate_mesh, FitOptions, MeshFitOptions};
use std::path::PathBuf;

use super::args::load_body;

/// Arguments of `densebody fit`.
#[derive(clap::Args)]
#[command(
    after_help = "Examples:\n  densebody fit scan.obj -o fitted.json\n  densebody fit scan.obj -o fitted.npz\n  densebody fit scan.obj -o fitted.obj\n  densebody fit --bench 20 --noise 10 --outliers 0.05 --json"
)]
pub struct Args {
    /// Triangle mesh (.obj) to fit.
    mesh: Option<PathBuf>,
    /// Body model (.safetensors asset, SMPL-family .npz/.pkl); default: the embedded model.
    #[arg(long, value_name = "MODEL")]
    body: Option<PathBuf>,
    /// Output: .json (params, joints_3d, fit_residual_mm), .npz (SMPL-style parameter
    /// arrays: betas, global_orient, body_pose, transl, scale, ...; see docs/fitting.md)
    /// or .obj (fitted mesh).
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Run N random synthetic fits on the embedded model and print timing and errors.
    #[arg(long, value_name = "N")]
    bench: Option<usize>,
    /// Bench: Gaussian noise per axis, millimetres.
    #[arg(long, default_value_t = 0.0)]
    noise: f32,
    /// Bench: fraction of targets moved 100-300 mm away.
    #[arg(long, default_value_t = 0.0)]
    outliers: f32,
    /// Print results as JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if let Some(n) = args.bench {
        return bench(n, &args);
    }
    let mesh = args
        .mesh
        .as_ref()
        .ok_or_else(|| anyhow::anyhow!("a MESH.obj argument (or --bench N) is required"))?;
    let out = args
        .output
        .as_ref()
        .ok_or_else(|| anyhow::anyhow!("-o OUT.{{json,npz,obj}} is required"))?;
    let ext = out
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    if !matches!(ext.as_str(), "json" | "npz" | "obj") {
        anyhow::bail!(
            "{}: unsupported output type (use .json, .npz or .obj)",
            out.display()
        );
    }
    let m = densebody_body::obj_mesh::read_obj_mesh(mesh).map_err(bad_input)?;
    let (verts, faces) = (&m.vertices, &m.triangles);
    validate_mesh(verts, faces).map_err(|e| bad_input(format!("{}: {e}", mesh.display())))?;
    let model = load_body(args.body.as_deref())?;
    let fit = fit_mesh(&model, verts, faces, &MeshFitOptions::default())?;
    tracing::info!(residual_mm = fit.residual_mm, "fitted {}", mesh.display());
    let bytes = match ext.as_str() {
        "json" => fit_json(&model, &fit).to_string().into_bytes(),
        "npz" => fit_npz(&model, &fit, &out.display().to_string())?,
        _ => obj_mesh_text(&ObjMesh {
            header: "densebody fit",
            object: None,
            positions: &fit.vertices_input,
            triangles: &model.faces,
            uvs: None,
            uv_triangles: None,
            normals: None,
        })
        .with_context(|| format!("encoding {}", out.display()))?
        .into_bytes(),
    };
    densebody_pipeline::staging::write_atomic(out, &bytes).map_err(crate::exit::pipeline)?;
    if args.json {
        println!(
            "{}",
            serde_json::json!({"output": out.display().to_string(), "fit_residual_mm": fit.residual_mm})
        );
    } else {
        println!(
            "{}: fit residual {:.2} mm -> {}",
            mesh.display(),
            fit.residual_mm,
            out.display()
        );
    }
    Ok(())
}

fn bench(n: usize, args: &Args) -> anyhow::Result<()> {
    let model = load_body(None)?;
    let spec = CaseSpec {
        noise_m: args.noise / 1000.0,
        outlier_fraction: args.outliers,
        ..Default::default()
    };
    let r = bench_fit(&model, n, &spec, &FitOptions::default(), |_| {})?;
    if args.json {
        println!(
            "{}",
            serde_json::json!({"fits": r.fits, "vertices": r.vertices, "median_ms": r.median_ms, "min_ms": r.min_ms,
                "max_ms": r.max_ms, "vertex_mean_mm": r.vertex_mean_mm, "joint_mean_mm": r.joint_mean_mm,
                "vertex_mean_mm_worst": r.vertex_mean_mm_worst, "vertex_max_mm_worst": r.vertex_max_mm_worst,
                "joint_max_mm_worst": r.joint_max_mm_worst, "iterations_median": r.iterations_median})
        );
    } else {
        println!("{r:#?}");
    }
    Ok(())
}
