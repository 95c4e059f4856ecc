//! Wavefront OBJ writer: the avatar's mesh as displayed (fitted pose), with UVs and
//! normals, split at UV seams like the glTF mesh.

use crate::error::Result;
use crate::skeleton::Prepared;
use crate::{write_atomic, Avatar, ExportOptions};
use std::fmt::Write as _;
use std::path::Path;

/// OBJ text of the posed avatar (vertex positions as a glTF viewer would show them).
pub fn obj_text(avatar: &Avatar<'_>, opts: &ExportOptions) -> Result<String> {
    let p = Prepared::new(avatar, opts)?;
    let verts = p.skinned(&p.pose_world, &[]);
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# densebody avatar: body model '{}' ({})",
        avatar.model.name, avatar.model.licence
    );
    let _ = writeln!(s, "o {}", opts.name);
    for v in &verts {
        let _ = writeln!(s, "v {:.6} {:.6} {:.6}", v[0], v[1], v[2]);
    }
    if let Some(uv) = &p.uvs {
        for t in uv {
            // OBJ UVs have v up.
            let _ = writeln!(s, "vt {:.6} {:.6}", t[0], 1.0 - t[1]);
        }
    }
    let normals = posed_normals(&verts, &p.indices);
    for n in &normals {
        let _ = writeln!(s, "vn {:.6} {:.6} {:.6}", n[0], n[1], n[2]);
    }
    for t in p.indices.chunks_exact(3) {
        let c = |i: u32| {
            let i = i + 1;
            if p.uvs.is_some() {
                format!("{i}/{i}/{i}")
            } else {
                format!("{i}//{i}")
            }
        };
        let _ = writeln!(s, "f {} {} {}", c(t[0]), c(t[1]), c(t[2]));
    }
    Ok(s)
}

fn posed_normals(v: &[[f32; 3]], idx: &[u32]) -> Vec<[f32; 3]> {
    let mut n = vec![[0f64; 3]; v.len()];
    for t in idx.chunks_exact(3) {
        let [a, b, c] = [t[0] as usize, t[1] as usize, t[2] as usize];
        let e1 = [0, 1, 2].map(|k| (v[b][k] - v[a][k]) as f64);
        let e2 = [0, 1, 2].map(|k| (v[c][k] - v[a][k]) as f64);
        let f = [
            e1[1] * e2[2] - e1[2] * e2[1],
            e1[2] * e2[0] - e1[0] * e2[2],
            e1[0] * e2[1] - e1[1] * e2[0],
        ];
        for i in [a, b, c] {
            for k in 0..3 {
                n[i][k] += f[k];
            }
        }
    }
    n.iter()
        .map(|x| {
            let l = (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt().max(1e-20);
            [(x[0] / l) as f32, (x[1] / l) as f32, (x[2] / l) as f32]
        })
        .collect()
}

/// Writes the OBJ.
pub fn write_obj(avatar: &Avatar<'_>, opts: &ExportOptions, path: &Path) -> Result<()> {
    write_atomic(path, obj_text(avatar, opts)?.as_bytes())
}
