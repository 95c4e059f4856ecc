//! USD writer: UsdSkel text (.usda) written directly; .usdc / .usdz converted from it
//! by Pixar's usd-core (PyPI `usd-core`) when a Python with it is available.
//!
//! Layout: SkelRoot `/<name>` (the default prim) holding `Skeleton` (joint paths,
//! world-space bindTransforms, local restTransforms, `skel:animationSource` to the
//! `Pose` SkelAnimation with the fitted pose) and `Body` (the bind-pose mesh with
//! SkelBindingAPI joint indices/weights, UVs, optional BlendShapes), plus `Looks`.
//! USD joint names must be identifiers, so `pelvis.L` is written `pelvis_L`.

use crate::error::{ExportError, Result};
use crate::skeleton::Prepared;
use crate::{write_atomic, Avatar, ExportOptions};
use nalgebra::Matrix4;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// A USD identifier for a joint name (invalid characters become `_`).
pub fn usd_identifier(name: &str) -> String {
    let mut s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if s.is_empty() || s.starts_with(|c: char| c.is_ascii_digit()) {
        s.insert(0, '_');
    }
    s
}

/// Unique USD joint names (sanitised; a clash gets a numeric suffix).
pub fn usd_joint_names(names: &[String]) -> Vec<String> {
    let mut seen = std::collections::HashSet::new();
    names
        .iter()
        .map(|n| {
            let base = usd_identifier(n);
            let mut s = base.clone();
            let mut i = 1;
            while !seen.insert(s.clone()) {
                s = format!("{base}_{i}");
                i += 1;
            }
            s
        })
        .collect()
}

/// Joint paths (`root/pelvis_L/upperleg01_L`).
pub fn joint_paths(p: &Prepared) -> Vec<String> {
    let ids = usd_joint_names(&p.names);
    let mut paths: Vec<String> = Vec::with_capacity(ids.len());
    for (c, id) in ids.iter().enumerate() {
        paths.push(match p.parents[c] {
            Some(q) => format!("{}/{id}", paths[q]),
            None => id.clone(),
        });
    }
    paths
}

pub(crate) fn fmt_matrix(m: &Matrix4<f64>) -> String {
    // USD matrices are row-vector: rows are the columns of our column-vector matrix.
    let row = |c: usize| {
        format!(
            "({}, {}, {}, {})",
            g(m[(0, c)]),
            g(m[(1, c)]),
            g(m[(2, c)]),
            if c == 3 { "1" } else { "0" }
        )
    };
    format!("( {}, {}, {}, {} )", row(0), row(1), row(2), row(3))
}

fn g(x: f64) -> String {
    let v = if x.abs() < 1e-15 { 0.0 } else { x };
    format!("{v}")
}

fn list<T>(items: &[T], f: impl Fn(&T) -> String) -> String {
    let parts: Vec<String> = items.iter().map(f).collect();
    format!("[{}]", parts.join(", "))
}

fn v3(p: &[f32; 3]) -> String {
    format!("({}, {}, {})", p[0], p[1], p[2])
}

/// The .usda text; `texture_file` is the PNG's path relative to the .usda, if any.
pub fn usda_text(
    avatar: &Avatar<'_>,
    opts: &ExportOptions,
    texture_file: Option<&str>,
) -> Result<(String, Prepared)> {
    let root = usd_identifier(&opts.name);
    let mut s = stage_header(avatar.model, &root, "densebody avatar");
    let p = write_skel_root(
        &mut s,
        avatar,
        opts,
        &format!("/{root}"),
        None,
        texture_file,
    )?;
    Ok((s, p))
}

/// The layer header: `default` the default prim, Y up, metres, one time code.
pub(crate) fn stage_header(model: &densebody_body::BodyModel, default: &str, doc: &str) -> String {
    format!(
        "#usda 1.0\n(\n    defaultPrim = \"{default}\"\n    doc = \"{doc}; body model '{}': {}\"\n    metersPerUnit = 1\n    startTimeCode = 0\n    endTimeCode = 0\n    upAxis = \"Y\"\n)\n\n",
        model.name,
        model.licence.replace('"', "'")
    )
}

/// Appends the avatar as `def SkelRoot` at the absolute prim path `prim` (its
/// last element the prim's name), placed by `xform` (parent from avatar,
/// column-vector) when given.
pub(crate) fn write_skel_root(
    s: &mut String,
    avatar: &Avatar<'_>,
    opts: &ExportOptions,
    prim: &str,
    xform: Option<&Matrix4<f64>>,
    texture_file: Option<&str>,
) -> Result<Prepared> {
    let p = Prepared::new(avatar, opts)?;
    let name = prim.rsplit('/').next().unwrap_or(prim);
    let paths = joint_paths(&p);
    let tokens = list(&paths, |s| format!("\"{s}\""));
    let _ = writeln!(s, "def SkelRoot \"{name}\"\n{{");
    if let Some(m) = xform {
        let _ = writeln!(
            s,
            "    matrix4d xformOp:transform = {}\n    uniform token[] xformOpOrder = [\"xformOp:transform\"]\n",
            fmt_matrix(m)
        );
    }
    // Skeleton.
    let rest = p.local_trs(&p.bind_world);
    let rest_m: Vec<Matrix4<f64>> = rest
        .iter()
        .map(|(t, q)| {
            let mut m = q.to_homogeneous();
            m.fixed_view_mut::<3, 1>(0, 3).copy_from(t);
            m
        })
        .collect();
    let _ = writeln!(s, "    def Skeleton \"Skeleton\" (\n        prepend apiSchemas = [\"SkelBindingAPI\"]\n    )\n    {{");
    let _ = writeln!(s, "        uniform token[] joints = {tokens}");
    let _ = writeln!(
        s,
        "        uniform matrix4d[] bindTransforms = {}",
        list(&p.bind_world, fmt_matrix)
    );
    let _ = writeln!(
        s,
        "        uniform matrix4d[] restTransforms = {}",
        list(&rest_m, fmt_matrix)
    );
    let _ = writeln!(
        s,
        "        rel skel:animationSource = <{prim}/Skeleton/Pose>\n"
    );
    let pose = p.local_trs(&p.pose_world);
    let _ = writeln!(s, "        def SkelAnimation \"Pose\"\n        {{");
    let _ = writeln!(s, "            uniform token[] joints = {tokens}");
    let tr = list(&pose, |(t, _)| {
        format!("({}, {}, {})", t.x as f32, t.y as f32, t.z as f32)
    });
    let rot = list(&pose, |(_, q)| {
        let c = q.as_ref().coords;
        format!(
            "({}, {}, {}, {})",
            c.w as f32, c.x as f32, c.y as f32, c.z as f32
        )
    });
    let sc = list(&pose, |_| "(1, 1, 1)".to_string());
    // Default values for UsdSkel queries, plus one time sample: Blender's importer
    // only reads time-sampled animation.
    for (ty, name, v) in [
        ("float3[]", "translations", &tr),
        ("quatf[]", "rotations", &rot),
        ("half3[]", "scales", &sc),
    ] {
        let _ = writeln!(s, "            {ty} {name} = {v}");
        let _ = writeln!(
            s,
            "            {ty} {name}.timeSamples = {{\n                0: {v},\n            }}"
        );
    }
    let _ = writeln!(s, "        }}\n    }}\n");
    // Mesh.
    let k = p.influences;
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for v in &p.positions {
        for a in 0..3 {
            lo[a] = lo[a].min(v[a]);
            hi[a] = hi[a].max(v[a]);
        }
    }
    let _ = writeln!(
        s,
        "    def Mesh \"Body\" (\n        prepend apiSchemas = [\"SkelBindingAPI\", \"MaterialBindingAPI\"]\n    )\n    {{"
    );
    let _ = writeln!(s, "        uniform bool doubleSided = 0");
    let _ = writeln!(s, "        float3[] extent = [{}, {}]", v3(&lo), v3(&hi));
    let _ = writeln!(
        s,
        "        int[] faceVertexCounts = {}",
        list(&vec![3; p.indices.len() / 3], |x| x.to_string())
    );
    let _ = writeln!(
        s,
        "        int[] faceVertexIndices = {}",
        list(&p.indices, |x| x.to_string())
    );
    let _ = writeln!(s, "        point3f[] points = {}", list(&p.positions, v3));
    let _ = writeln!(
        s,
        "        normal3f[] normals = {} (\n            interpolation = \"vertex\"\n        )",
        list(&p.normals, v3)
    );
    if let Some(uv) = &p.uvs {
        // USD st has v up (like OBJ), glTF has v down.
        let _ = writeln!(
            s,
            "        texCoord2f[] primvars:st = {} (\n            interpolation = \"vertex\"\n        )",
            list(uv, |t| format!("({}, {})", t[0], 1.0 - t[1]))
        );
    }
    let _ = writeln!(
        s,
        "        int[] primvars:skel:jointIndices = {} (\n            elementSize = {k}\n            interpolation = \"vertex\"\n        )",
        list(&p.joints, |x| x.to_string())
    );
    let _ = writeln!(
        s,
        "        float[] primvars:skel:jointWeights = {} (\n            elementSize = {k}\n            interpolation = \"vertex\"\n        )",
        list(&p.weights, |x| x.to_string())
    );
    let _ = writeln!(
        s,
        "        matrix4d primvars:skel:geomBindTransform = {}",
        fmt_matrix(&Matrix4::identity())
    );
    let _ = writeln!(s, "        rel skel:skeleton = <{prim}/Skeleton>");
    let _ = writeln!(s, "        rel material:binding = <{prim}/Looks/skin>");
    let _ = writeln!(s, "        uniform token subdivisionScheme = \"none\"");
    if !p.morphs.is_empty() {
        let names: Vec<String> = p.morphs.iter().map(|m| m.0.clone()).collect();
        let _ = writeln!(
            s,
            "        uniform token[] skel:blendShapes = {}",
            list(&names, |n| format!("\"{n}\""))
        );
        let _ = writeln!(
            s,
            "        rel skel:blendShapeTargets = {}",
            list(&names, |n| format!("<{prim}/Body/{n}>"))
        );
        for (n, offs) in &p.morphs {
            let _ = writeln!(s, "\n        def BlendShape \"{n}\"\n        {{\n            uniform vector3f[] offsets = {}\n        }}", list(offs, v3));
        }
    }
    let _ = writeln!(s, "    }}\n");
    // Material.
    let _ = writeln!(
        s,
        "    def Scope \"Looks\"\n    {{\n        def Material \"skin\"\n        {{"
    );
    let _ = writeln!(
        s,
        "            token outputs:surface.connect = <{prim}/Looks/skin/Surface.outputs:surface>"
    );
    let _ = writeln!(s, "            def Shader \"Surface\"\n            {{\n                uniform token info:id = \"UsdPreviewSurface\"");
    match texture_file {
        Some(_) => {
            let _ = writeln!(s, "                color3f inputs:diffuseColor.connect = <{prim}/Looks/skin/Texture.outputs:rgb>");
        }
        None => {
            let _ = writeln!(
                s,
                "                color3f inputs:diffuseColor = (0.8, 0.62, 0.52)"
            );
        }
    }
    let _ = writeln!(s, "                float inputs:metallic = 0\n                float inputs:roughness = 0.8\n                token outputs:surface\n            }}");
    if let Some(f) = texture_file {
        let _ = writeln!(
            s,
            "\n            def Shader \"Texture\"\n            {{\n                uniform token info:id = \"UsdUVTexture\"\n                asset inputs:file = @./{f}@\n                float2 inputs:st.connect = <{prim}/Looks/skin/St.outputs:result>\n                float3 outputs:rgb\n            }}"
        );
        let _ = writeln!(
            s,
            "\n            def Shader \"St\"\n            {{\n                uniform token info:id = \"UsdPrimvarReader_float2\"\n                string inputs:varname = \"st\"\n                float2 outputs:result\n            }}"
        );
    }
    let _ = writeln!(s, "        }}\n    }}\n}}");
    Ok(p)
}

/// Writes a .usda (and `<stem>_texture.png` next to it when a texture is given).
pub fn write_usda(avatar: &Avatar<'_>, opts: &ExportOptions, path: &Path) -> Result<()> {
    let tex_name = match &opts.texture {
        Some(img) => {
            let stem = path
                .file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or("avatar");
            let name = format!("{stem}_texture.png");
            write_texture_png(img, &path.with_file_name(&name))?;
            Some(name)
        }
        None => None,
    };
    let (text, _) = usda_text(avatar, opts, tex_name.as_deref())?;
    write_atomic(path, text.as_bytes())
}

/// Writes a texture as PNG (atomically).
pub(crate) fn write_texture_png(img: &image::RgbImage, path: &Path) -> Result<()> {
    let mut png = Vec::new();
    image::DynamicImage::ImageRgb8(img.clone())
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| ExportError::Param(format!("cannot encode texture PNG: {e}")))?;
    write_atomic(path, &png)
}

/// A Python interpreter that can `import pxr` (usd-core): `$DENSEBODY_USD_PYTHON`,
/// then `python3` on the PATH.
pub fn find_usd_python() -> Option<PathBuf> {
    let candidates = std::env::var_os("DENSEBODY_USD_PYTHON")
        .map(PathBuf::from)
        .into_iter()
        .chain([PathBuf::from("python3"), PathBuf::from("python")]);
    for c in candidates {
        let ok = std::process::Command::new(&c)
            .args(["-c", "import pxr.Usd"])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        if ok {
            return Some(c);
        }
    }
    None
}

/// Writes .usdc or .usdz through usd-core (converting our .usda).
pub fn write_usd_binary(avatar: &Avatar<'_>, opts: &ExportOptions, path: &Path) -> Result<()> {
    let py = find_usd_python().ok_or_else(|| {
        ExportError::MissingTool(format!(
            "{}: writing .usdc/.usdz needs Pixar's usd-core: `pip install usd-core` (or set DENSEBODY_USD_PYTHON to a Python that has it); .usda needs nothing",
            path.display()
        ))
    })?;
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let tmp = tempfile_dir(dir)?;
    let usda = tmp.join("avatar.usda");
    write_usda(avatar, opts, &usda)?;
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("usdc")
        .to_ascii_lowercase();
    let out_tmp = tmp.join(format!("avatar.{ext}"));
    let script = "import sys\nfrom pxr import Usd, UsdUtils\nsrc, dst = sys.argv[1], sys.argv[2]\nif dst.endswith('.usdz'):\n    c = dst[:-5] + '.usdc'\n    Usd.Stage.Open(src).Export(c)\n    ok = UsdUtils.CreateNewUsdzPackage(c, dst)\nelse:\n    ok = Usd.Stage.Open(src).Export(dst)\nsys.exit(0 if ok else 1)\n";
    let out = std::process::Command::new(&py)
        .args(["-c", script])
        .arg(&usda)
        .arg(&out_tmp)
        .output()
        .map_err(|e| ExportError::io(&py, e))?;
    let res = if out.status.success() {
        std::fs::rename(&out_tmp, path).map_err(|e| ExportError::io(path, e))
    } else {
        Err(ExportError::Param(format!(
            "{}: usd-core conversion failed: {}",
            path.display(),
            String::from_utf8_lossy(&out.stderr).trim()
        )))
    };
    let _ = std::fs::remove_dir_all(&tmp);
    res
}

fn tempfile_dir(dir: &Path) -> Result<PathBuf> {
    let t = dir.join(format!(
        ".densebody-usd-{}-{}",
        std::process::id(),
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos())
    ));
    std::fs::create_dir_all(&t).map_err(|e| ExportError::io(&t, e))?;
    Ok(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identifiers_are_valid_and_unique() {
        assert_eq!(usd_identifier("mixamorig:Hips"), "mixamorig_Hips");
        assert_eq!(usd_identifier("toe1-1.L"), "toe1_1_L");
        assert_eq!(usd_identifier("1st"), "_1st");
        let n = usd_joint_names(&["a.b".into(), "a_b".into(), "a:b".into()]);
        assert_eq!(n, vec!["a_b", "a_b_1", "a_b_2"]);
    }
}
