//! A triangle mesh (a scan, another tool's body) read from Wavefront OBJ: `v` and
//! `f` lines only (polygons fan-triangulated, negative relative indices allowed),
//! with the model loaders' size limit. The one OBJ writer is `densebody_export::obj`.

use crate::asset::MAX_FILE_BYTES;
use crate::error::BodyError;
use std::io::Read;
use std::path::Path;

/// Vertices and triangles (0-based indices) of a mesh.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TriMesh {
    pub vertices: Vec<[f32; 3]>,
    pub triangles: Vec<[u32; 3]>,
}

/// Reads the OBJ mesh at `path`. Files over [`MAX_FILE_BYTES`] are refused before
/// they are read; errors name the file (and the line).
pub fn read_obj_mesh(path: &Path) -> Result<TriMesh, BodyError> {
    let origin = path.display().to_string();
    let io = |source| BodyError::Io {
        path: origin.clone(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let len = file.metadata().map_err(io)?.len();
    let too_large = |size: String| {
        BodyError::invalid(
            &origin,
            format!("file is too large ({size} bytes, over the {MAX_FILE_BYTES}-byte limit)"),
        )
    };
    if len > MAX_FILE_BYTES {
        return Err(too_large(len.to_string()));
    }
    // Bounded read as well: the size can change, or not be known (a pipe).
    let mut text = String::new();
    file.take(MAX_FILE_BYTES + 1)
        .read_to_string(&mut text)
        .map_err(io)?;
    if text.len() as u64 > MAX_FILE_BYTES {
        return Err(too_large(format!("more than {MAX_FILE_BYTES}")));
    }
    parse_obj_mesh(&text, &origin)
}

/// Parses OBJ text; `origin` names the source in errors.
pub fn parse_obj_mesh(text: &str, origin: &str) -> Result<TriMesh, BodyError> {
    let bad = |line: usize, what: &str| BodyError::invalid(format!("{origin}:{line}"), what);
    let mut v = Vec::new();
    let mut f = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        let mut it = line.split_whitespace();
        match it.next() {
            Some("v") => {
                let c: Vec<f32> = it
                    .take(3)
                    .map(|x| x.parse::<f32>())
                    .collect::<Result<_, _>>()
                    .map_err(|_| bad(ln + 1, "bad vertex coordinate"))?;
                if c.len() != 3 {
                    return Err(bad(ln + 1, "vertex needs 3 coordinates"));
                }
                v.push([c[0], c[1], c[2]]);
            }
            Some("f") => {
                let mut idx = Vec::new();
                for tok in it {
                    let i: i64 = tok
                        .split('/')
                        .next()
                        .unwrap_or("")
                        .parse()
                        .map_err(|_| bad(ln + 1, "bad face index"))?;
                    let i = if i < 0 { v.len() as i64 + i } else { i - 1 };
                    if i < 0 || i > u32::MAX as i64 {
                        return Err(bad(ln + 1, "face index out of range"));
                    }
                    idx.push(i as u32);
                }
                if idx.len() < 3 {
                    return Err(bad(ln + 1, "face needs at least 3 vertices"));
                }
                for k in 1..idx.len() - 1 {
                    f.push([idx[0], idx[k], idx[k + 1]]);
                }
            }
            _ => {}
        }
    }
    if v.is_empty() && f.is_empty() {
        return Err(BodyError::invalid(
            origin,
            "not an OBJ mesh (no vertices, no faces)",
        ));
    }
    Ok(TriMesh {
        vertices: v,
        triangles: f,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quads_fan_and_relative_indices_resolve() {
        let m = parse_obj_mesh(
            "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1/1 2 3 -1\n",
            "q.obj",
        )
        .unwrap();
        assert_eq!(m.vertices.len(), 4);
        assert_eq!(m.triangles, [[0, 1, 2], [0, 2, 3]]);
        let e = parse_obj_mesh("v 0 0 0\nf 1 2\n", "q.obj").unwrap_err();
        assert_eq!(e.to_string(), "q.obj:2: face needs at least 3 vertices");
    }
}
