//! UVs for SMPL-family models from the user's SMPL UV `.obj` (read with tobj).
//!
//! tobj renumbers vertices per object in first-use order, so vertex identity is
//! recovered through the faces: face i of the .obj must be face i of the model
//! (the SMPL UV .obj lists the model's faces in order).

use crate::error::BodyError;
use crate::model::UvLayout;
use std::collections::HashMap;
use std::path::Path;

fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        parent[x as usize] = parent[parent[x as usize] as usize];
        x = parent[x as usize];
    }
    x
}

/// FNV-1a, for a stable layout id derived from the UV data.
fn fnv(data: impl Iterator<Item = u32>) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for w in data {
        for b in w.to_le_bytes() {
            h = (h ^ b as u64).wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

/// Reads the UV layout of a model with `faces` over `num_vertices` vertices from `path`.
pub fn load_uv_obj(
    path: &Path,
    faces: &[[u32; 3]],
    num_vertices: usize,
) -> Result<UvLayout, BodyError> {
    let bytes = crate::asset::read_limited(path)?;
    uv_from_obj_bytes(&bytes, &path.display().to_string(), faces, num_vertices)
}

/// See [`load_uv_obj`]; `origin` names the file in errors.
pub fn uv_from_obj_bytes(
    bytes: &[u8],
    origin: &str,
    faces: &[[u32; 3]],
    num_vertices: usize,
) -> Result<UvLayout, BodyError> {
    let bad = |p: String| BodyError::invalid(origin, p);
    check_face_indices(bytes).map_err(&bad)?;
    let opts = tobj::LoadOptions {
        triangulate: true,
        single_index: false,
        ignore_points: true,
        ignore_lines: true,
    };
    let mut rd = std::io::Cursor::new(bytes);
    let (models, _) = tobj::load_obj_buf(&mut rd, &opts, |_| Err(tobj::LoadError::OpenFileFailed))
        .map_err(|e| bad(format!("not a readable OBJ file: {e}")))?;
    let mut coords: Vec<[f32; 2]> = Vec::new();
    let mut face_uvs: Vec<[u32; 3]> = Vec::with_capacity(faces.len());
    let mut local_to_model: HashMap<(usize, u32), u32> = HashMap::new();
    let mut used = vec![false; num_vertices];
    for (mi, m) in models.iter().enumerate() {
        let mesh = &m.mesh;
        if mesh.texcoord_indices.len() != mesh.indices.len() {
            return Err(bad(format!(
                "object '{}' has faces without UV (vt) indices",
                m.name
            )));
        }
        let base = coords.len() as u32;
        for (t, c) in mesh.texcoords.chunks_exact(2).enumerate() {
            let uv = [c[0], c[1]];
            if !uv.iter().all(|x| (0.0..=1.0).contains(x)) {
                return Err(bad(format!(
                    "UV coordinate {} {uv:?} is outside [0, 1]",
                    base as usize + t
                )));
            }
            coords.push(uv);
        }
        for (tri, tuv) in mesh
            .indices
            .chunks_exact(3)
            .zip(mesh.texcoord_indices.chunks_exact(3))
        {
            let fi = face_uvs.len();
            let Some(model_face) = faces.get(fi) else {
                return Err(bad(format!(
                    "has more faces than the model's {}",
                    faces.len()
                )));
            };
            for c in 0..3 {
                let want = model_face[c];
                let got = *local_to_model.entry((mi, tri[c])).or_insert(want);
                if got != want || want as usize >= num_vertices {
                    return Err(bad(format!(
                        "face {fi} does not use the same vertices as the model's face {fi} {model_face:?}; \
                         the UV .obj must list the model's faces in order"
                    )));
                }
                used[want as usize] = true;
            }
            let t = [tuv[0] + base, tuv[1] + base, tuv[2] + base];
            // tobj silently substitutes a missing vt index: two corners then share one UV.
            if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
                return Err(bad(format!(
                    "face {fi} has corners sharing one UV index (faces without UV (vt) indices?)"
                )));
            }
            if t.iter().any(|&x| x as usize >= coords.len()) {
                return Err(bad(format!(
                    "face {fi} has a UV index past the UV coordinates"
                )));
            }
            face_uvs.push(t);
        }
    }
    if face_uvs.len() != faces.len() {
        return Err(bad(format!(
            "has {} faces, the model has {}",
            face_uvs.len(),
            faces.len()
        )));
    }
    let nused = used.iter().filter(|&&u| u).count();
    if nused != num_vertices {
        return Err(bad(format!(
            "uses {nused} vertices, the model has {num_vertices}"
        )));
    }
    // Islands: faces connected through shared UV coordinates.
    let mut parent: Vec<u32> = (0..coords.len() as u32).collect();
    for t in &face_uvs {
        for c in 1..3 {
            let (a, b) = (find(&mut parent, t[0]), find(&mut parent, t[c]));
            parent[a as usize] = b;
        }
    }
    let mut island_of: HashMap<u32, u16> = HashMap::new();
    let mut face_island = Vec::with_capacity(face_uvs.len());
    for t in &face_uvs {
        let root = find(&mut parent, t[0]);
        let n = island_of.len();
        let id = *island_of
            .entry(root)
            .or_insert(n.min(u16::MAX as usize) as u16);
        face_island.push(id);
    }
    if island_of.len() > u16::MAX as usize {
        return Err(bad(format!("has {} UV islands, too many", island_of.len())));
    }
    let hash = fnv(coords
        .iter()
        .flatten()
        .map(|x| x.to_bits())
        .chain(face_uvs.iter().flatten().copied()));
    Ok(UvLayout {
        id: format!("smpl-uv-{hash:016x}"),
        coords,
        face_uvs,
        face_island,
        num_islands: island_of.len(),
    })
}

/// Rejects face indices that point before the first element (0, or a negative
/// relative index larger than the count so far): tobj 4.0.5 computes them with an
/// unchecked subtraction (a fuzz finding, docs/fuzzing.md).
fn check_face_indices(bytes: &[u8]) -> Result<(), String> {
    let text = String::from_utf8_lossy(bytes);
    let mut counts = [0i64; 3]; // v, vt, vn
    for (ln, line) in text.lines().enumerate() {
        let mut it = line.split_whitespace();
        match it.next() {
            Some("v") => counts[0] += 1,
            Some("vt") => counts[1] += 1,
            Some("vn") => counts[2] += 1,
            Some("f") => {
                for tok in it {
                    for (slot, part) in tok.split('/').take(3).enumerate() {
                        if part.is_empty() {
                            continue;
                        }
                        let Ok(i) = part.parse::<i64>() else {
                            return Err(format!("line {}: bad face index '{part}'", ln + 1));
                        };
                        if i == 0 || (i < 0 && -i > counts[slot]) {
                            return Err(format!("line {}: face index {i} out of range", ln + 1));
                        }
                    }
                }
            }
            _ => {}
        }
    }
    Ok(())
}

#[cfg(test)]
mod index_check_tests {
    use super::*;

    #[test]
    fn indices_before_the_first_element_are_refused() {
        let faces = [[0u32, 1, 2]];
        for (text, want) in [
            (
                "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nvt 0 0\nf 1/1/-11 2/1/1 3/1/1\n",
                "-11",
            ),
            ("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/-2 2/1 3/1\n", "-2"),
            (
                "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 0/1 2/1 3/1\n",
                "index 0",
            ),
            (
                "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/x 2/1 3/1\n",
                "bad face index",
            ),
        ] {
            let e = uv_from_obj_bytes(text.as_bytes(), "uv.obj", &faces, 3).unwrap_err();
            let msg = e.to_string();
            assert!(msg.starts_with("uv.obj") && msg.contains(want), "{msg}");
        }
        // Valid relative indices still load.
        let ok = "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf -3/-3 -2/-2 -1/-1\n";
        let uv = uv_from_obj_bytes(ok.as_bytes(), "uv.obj", &faces, 3).unwrap();
        assert_eq!(uv.face_uvs.len(), 1);
    }
}
