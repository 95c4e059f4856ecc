//! SMPL-family loaders for user-supplied files (`.npz` read with npyz, `.pkl` through
//! the restricted decoder in [`crate::pickle`]), converted into a [`BodyModel`].
//!
//! SMPL is already in the canonical frame (metres, +Y up, facing +Z). The model gets
//! one rig "smpl" with the 24 SMPL joints; J(beta) is the joint regressor applied to
//! the template and shape basis, which is exact because the regressor is linear.

use crate::asset::read_limited;
use crate::error::BodyError;
use crate::model::{BodyModel, JointSet, PoseDirs, Rig, SkinWeights, SMPL24_NAMES};
use crate::pickle::NdArray;
use std::path::{Path, PathBuf};

/// Options for [`load_smpl`].
#[derive(Debug, Clone, Default)]
pub struct SmplOptions {
    /// The user's SMPL UV .obj (same vertices and faces); without it the model has no UVs.
    pub uv_obj: Option<PathBuf>,
    /// Keep only the first this many shape directions (default: all in the file).
    pub num_betas: Option<usize>,
}

/// The arrays of an SMPL file, before conversion (C order, f64).
#[derive(Debug, Clone)]
pub struct SmplArrays {
    /// V x 3.
    pub v_template: NdArray,
    /// V x 3 x K.
    pub shapedirs: NdArray,
    /// V x 3 x 9(J-1), optional.
    pub posedirs: Option<NdArray>,
    /// J x V.
    pub j_regressor: NdArray,
    /// V x J.
    pub weights: NdArray,
    /// 2 x J: row 0 parents, row 1 joint ids.
    pub kintree_table: NdArray,
    /// F x 3.
    pub f: NdArray,
}

/// Loads an SMPL-family `.npz` or `.pkl` file (by extension).
pub fn load_smpl(path: &Path, opts: &SmplOptions) -> Result<BodyModel, BodyError> {
    let origin = path.display().to_string();
    let bytes = read_limited(path)?;
    let name = format!(
        "smpl:{}",
        path.file_stem()
            .map(|s| s.to_string_lossy())
            .unwrap_or_default()
    );
    let arrays = match path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .as_deref()
    {
        Some("npz") => read_npz(&bytes, &origin)?,
        Some("pkl") => read_pkl(&bytes, &origin)?,
        _ => {
            return Err(BodyError::invalid(
                &origin,
                "SMPL files must end in .npz or .pkl",
            ))
        }
    };
    from_arrays(&arrays, &name, &origin, opts)
}

/// Parses SMPL arrays from `.npz` bytes.
pub fn read_npz(bytes: &[u8], origin: &str) -> Result<SmplArrays, BodyError> {
    check_npy_headers(bytes, origin)?;
    let mut ar = npyz::npz::NpzArchive::new(std::io::Cursor::new(bytes))
        .map_err(|e| BodyError::invalid(origin, format!("not a readable .npz (zip) file: {e}")))?;
    let mut get = |key: &str| -> Result<Option<NdArray>, BodyError> {
        let bad = |p: String| BodyError::invalid(origin, format!("array '{key}': {p}"));
        match ar
            .by_name(key)
            .map_err(|e| bad(format!("cannot read: {e}")))?
        {
            Some(npy) => read_npy(npy).map(Some).map_err(bad),
            None => Ok(None),
        }
    };
    let req = |v: Option<NdArray>, key: &str| {
        v.ok_or_else(|| BodyError::invalid(origin, format!("array '{key}' is missing")))
    };
    Ok(SmplArrays {
        v_template: req(get("v_template")?, "v_template")?,
        shapedirs: req(get("shapedirs")?, "shapedirs")?,
        posedirs: get("posedirs")?,
        j_regressor: req(get("J_regressor")?, "J_regressor")?,
        weights: req(get("weights")?, "weights")?,
        kintree_table: req(get("kintree_table")?, "kintree_table")?,
        f: req(get("f")?, "f")?,
    })
}

/// Largest `.npy` header accepted: numpy's own default limit is 10,000 bytes.
pub const MAX_NPY_HEADER_BYTES: usize = 65_536;

/// Deepest bracket nesting accepted in a `.npy` header (numpy writes 2: the dict and
/// the shape tuple; structured dtypes need a few more).
pub const MAX_NPY_HEADER_NESTING: i32 = 4;

/// Checks every `.npy` member's declared header length before npyz reads it: npyz
/// allocates the declared length up front, so a 300-byte file could ask for 4 GiB.
fn check_npy_headers(bytes: &[u8], origin: &str) -> Result<(), BodyError> {
    use std::io::Read;
    let bad = |p: String| BodyError::invalid(origin, p);
    let mut ar = zip::ZipArchive::new(std::io::Cursor::new(bytes))
        .map_err(|e| bad(format!("not a readable .npz (zip) file: {e}")))?;
    for i in 0..ar.len() {
        let mut entry = ar
            .by_index(i)
            .map_err(|e| bad(format!("zip entry {i}: {e}")))?;
        let name = entry.name().to_string();
        let mut head = [0u8; 12];
        let mut got = 0;
        while got < head.len() {
            match entry.read(&mut head[got..]) {
                Ok(0) => break,
                Ok(n) => got += n,
                Err(e) => return Err(bad(format!("array '{name}': unreadable data: {e}"))),
            }
        }
        if got < 10 || &head[..6] != b"\x93NUMPY" {
            // Not an .npy member: npyz reports it if the member is one we need.
            continue;
        }
        let header_len = match head[6] {
            1 => u16::from_le_bytes([head[8], head[9]]) as usize,
            2 | 3 if got >= 12 => {
                u32::from_le_bytes([head[8], head[9], head[10], head[11]]) as usize
            }
            v => {
                return Err(bad(format!(
                    "array '{name}': unsupported .npy format version {v}"
                )))
            }
        };
        if header_len > MAX_NPY_HEADER_BYTES {
            return Err(bad(format!(
                "array '{name}': .npy header claims {header_len} bytes (limit {MAX_NPY_HEADER_BYTES})"
            )));
        }
        // The header is a flat Python dict with one shape tuple. npyz's parser takes
        // time exponential in bracket nesting (a fuzz finding), so refuse deep nesting.
        let start = if head[6] == 1 { 10 } else { 12 };
        let mut header = head[start.min(got)..got].to_vec();
        header.resize(header_len.max(header.len()), 0);
        let have = got - start.min(got);
        let mut filled = have.min(header_len);
        while filled < header_len {
            match entry.read(&mut header[filled..header_len]) {
                Ok(0) => break,
                Ok(n) => filled += n,
                Err(e) => return Err(bad(format!("array '{name}': unreadable header: {e}"))),
            }
        }
        let mut depth = 0i32;
        for &c in &header[..filled] {
            match c {
                b'(' | b'[' | b'{' => depth += 1,
                b')' | b']' | b'}' => depth -= 1,
                _ => {}
            }
            if depth > MAX_NPY_HEADER_NESTING {
                return Err(bad(format!(
                    "array '{name}': malformed .npy header (brackets nested deeper than {MAX_NPY_HEADER_NESTING})"
                )));
            }
        }
    }
    Ok(())
}

fn read_npy<R: std::io::Read>(npy: npyz::NpyFile<R>) -> Result<NdArray, String> {
    use npyz::{DType, TypeChar};
    let shape: Vec<usize> = npy.shape().iter().map(|&d| d as usize).collect();
    let DType::Plain(ts) = npy.dtype() else {
        return Err("structured dtypes are not supported".into());
    };
    if npy.uses_pickled_array() {
        return Err("numpy object arrays (dtype 'O') are not supported; re-save the file with plain numeric arrays".into());
    }
    let n = shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .filter(|&n| n <= crate::pickle::MAX_ELEMENTS);
    if n.is_none() {
        return Err(format!("shape {shape:?} is too large"));
    }
    let fortran = npy.order() == npyz::Order::Fortran;
    let e = |e: std::io::Error| format!("truncated or unreadable data: {e}");
    let data: Vec<f64> = match (ts.type_char(), ts.size_field()) {
        (TypeChar::Float, 8) => npy.into_vec::<f64>().map_err(e)?,
        (TypeChar::Float, 4) => npy
            .into_vec::<f32>()
            .map_err(e)?
            .into_iter()
            .map(f64::from)
            .collect(),
        (TypeChar::Int, 8) => npy
            .into_vec::<i64>()
            .map_err(e)?
            .into_iter()
            .map(|x| x as f64)
            .collect(),
        (TypeChar::Int, 4) => npy
            .into_vec::<i32>()
            .map_err(e)?
            .into_iter()
            .map(f64::from)
            .collect(),
        (TypeChar::Uint, 8) => npy
            .into_vec::<u64>()
            .map_err(e)?
            .into_iter()
            .map(|x| x as f64)
            .collect(),
        (TypeChar::Uint, 4) => npy
            .into_vec::<u32>()
            .map_err(e)?
            .into_iter()
            .map(f64::from)
            .collect(),
        _ => return Err(format!("unsupported dtype '{ts}'")),
    };
    let a = NdArray { shape, data };
    Ok(if fortran {
        crate::pickle::fortran_to_c(a)
    } else {
        a
    })
}

/// Parses SMPL arrays from `.pkl` bytes (restricted decoder; never runs code).
pub fn read_pkl(bytes: &[u8], origin: &str) -> Result<SmplArrays, BodyError> {
    let p = crate::pickle::parse(bytes, origin)?;
    let get = |key: &str| -> Result<Option<NdArray>, BodyError> {
        match p.get(&p.root, key) {
            Some(v) => p
                .array(v)
                .map(Some)
                .map_err(|e| BodyError::invalid(origin, format!("entry '{key}': {e}"))),
            None => Ok(None),
        }
    };
    let req = |v: Option<NdArray>, key: &str| {
        v.ok_or_else(|| {
            BodyError::invalid(
                origin,
                format!(
                    "entry '{key}' is missing (the pickle holds {:?})",
                    p.keys(&p.root)
                ),
            )
        })
    };
    Ok(SmplArrays {
        v_template: req(get("v_template")?, "v_template")?,
        shapedirs: req(get("shapedirs")?, "shapedirs")?,
        posedirs: get("posedirs")?,
        j_regressor: req(get("J_regressor")?, "J_regressor")?,
        weights: req(get("weights")?, "weights")?,
        kintree_table: req(get("kintree_table")?, "kintree_table")?,
        f: req(get("f")?, "f")?,
    })
}

fn expect_shape(
    origin: &str,
    key: &str,
    a: &NdArray,
    want: &[Option<usize>],
) -> Result<(), BodyError> {
    let ok = a.shape.len() == want.len()
        && a.shape
            .iter()
            .zip(want)
            .all(|(&g, w)| w.is_none_or(|w| g == w));
    if !ok {
        let w: Vec<String> = want
            .iter()
            .map(|w| w.map_or("?".into(), |w| w.to_string()))
            .collect();
        return Err(BodyError::invalid(
            origin,
            format!(
                "'{key}' has shape {:?}, expected ({})",
                a.shape,
                w.join(", ")
            ),
        ));
    }
    if let Some(i) = a.data.iter().position(|x| !x.is_finite()) {
        return Err(BodyError::invalid(
            origin,
            format!("'{key}' value {i} is not finite ({})", a.data[i]),
        ));
    }
    Ok(())
}

/// Converts SMPL arrays into a validated [`BodyModel`].
pub fn from_arrays(
    a: &SmplArrays,
    name: &str,
    origin: &str,
    opts: &SmplOptions,
) -> Result<BodyModel, BodyError> {
    let bad = |p: String| BodyError::invalid(origin, p);
    let v = a.v_template.shape.first().copied().unwrap_or(0);
    expect_shape(origin, "v_template", &a.v_template, &[Some(v), Some(3)])?;
    expect_shape(origin, "shapedirs", &a.shapedirs, &[Some(v), Some(3), None])?;
    let kf = a.shapedirs.shape[2];
    let k = opts.num_betas.unwrap_or(kf);
    if k > kf {
        return Err(bad(format!(
            "{k} shape directions requested, the file has {kf}"
        )));
    }
    let j = a.kintree_table.shape.get(1).copied().unwrap_or(0);
    expect_shape(
        origin,
        "kintree_table",
        &a.kintree_table,
        &[Some(2), Some(j)],
    )?;
    if j != 24 {
        return Err(bad(format!(
            "kintree_table has {j} joints; only SMPL (24 joints) is supported"
        )));
    }
    expect_shape(origin, "J_regressor", &a.j_regressor, &[Some(j), Some(v)])?;
    expect_shape(origin, "weights", &a.weights, &[Some(v), Some(j)])?;
    let nf = a.f.shape.first().copied().unwrap_or(0);
    expect_shape(origin, "f", &a.f, &[Some(nf), Some(3)])?;
    if let Some(pd) = &a.posedirs {
        expect_shape(
            origin,
            "posedirs",
            pd,
            &[Some(v), Some(3), Some(9 * (j - 1))],
        )?;
    }
    if v == 0 || nf == 0 {
        return Err(bad("the model has no vertices or no faces".into()));
    }
    let template: Vec<[f32; 3]> = a
        .v_template
        .data
        .chunks_exact(3)
        .map(|c| [c[0] as f32, c[1] as f32, c[2] as f32])
        .collect();
    let faces = a
        .f
        .data
        .chunks_exact(3)
        .enumerate()
        .map(|(i, c)| {
            let idx = |x: f64| (x >= 0.0 && x < v as f64 && x.fract() == 0.0).then_some(x as u32);
            match (idx(c[0]), idx(c[1]), idx(c[2])) {
                (Some(a), Some(b), Some(cc)) => Ok([a, b, cc]),
                _ => Err(bad(format!("face {i} {c:?} indexes past the {v} vertices"))),
            }
        })
        .collect::<Result<Vec<_>, _>>()?;
    // shapedirs V x 3 x Kf -> K x V x 3; posedirs V x 3 x P -> P x V x 3.
    let transpose = |src: &[f64], last: usize, keep: usize| -> Vec<f32> {
        let mut out = vec![0f32; keep * v * 3];
        for p in 0..keep {
            for i in 0..v * 3 {
                out[p * v * 3 + i] = src[i * last + p] as f32;
            }
        }
        out
    };
    let shape_dirs = transpose(&a.shapedirs.data, kf, k);
    let pose_dirs = a.posedirs.as_ref().map(|pd| PoseDirs {
        num_features: 9 * (j - 1),
        dirs: transpose(&pd.data, 9 * (j - 1), 9 * (j - 1)),
    });
    let parents = parents_from_kintree(&a.kintree_table, origin)?;
    // J(beta) = Jreg (v_template + shapedirs beta).
    let jr = &a.j_regressor.data;
    let mut joints = vec![[0f64; 3]; j];
    let mut joint_dirs = vec![0f64; k * j * 3];
    for ji in 0..j {
        for vi in 0..v {
            let w = jr[ji * v + vi];
            if w == 0.0 {
                continue;
            }
            for c in 0..3 {
                joints[ji][c] += w * a.v_template.data[vi * 3 + c];
                for kk in 0..k {
                    joint_dirs[(kk * j + ji) * 3 + c] +=
                        w * a.shapedirs.data[(vi * 3 + c) * kf + kk];
                }
            }
        }
    }
    let (tails, tail_dirs) = tails(&parents, &joints, &joint_dirs, k);
    let skin = sparse_weights(&a.weights, v, j, origin)?;
    let vertex_part: Vec<u8> = (0..v)
        .map(|vi| skin.joints[vi * skin.influences] as u8)
        .collect();
    let mut model = BodyModel {
        name: name.to_string(),
        licence: "User-supplied SMPL-family model: licence-gated, not redistributable; see the licence that came with the file".into(),
        mirror: compute_mirror(&template),
        template,
        faces,
        num_shapes: k,
        shape_dirs,
        pose_dirs,
        uv: None,
        part_names: SMPL24_NAMES.iter().map(|s| s.to_string()).collect(),
        vertex_part,
        rigs: vec![Rig {
            name: "smpl".into(),
            joint_names: SMPL24_NAMES.iter().map(|s| s.to_string()).collect(),
            parents,
            joint_template: joints.iter().map(|p| p.map(|x| x as f32)).collect(),
            joint_shape_dirs: joint_dirs.iter().map(|&x| x as f32).collect(),
            tail_template: tails,
            tail_shape_dirs: tail_dirs,
            skin,
        }],
        fit_rig: 0,
        smpl24: JointSet {
            names: SMPL24_NAMES.iter().map(|s| s.to_string()).collect(),
            rig: 0,
            terms: (0..24).map(|i| vec![(i, 1.0)]).collect(),
        },
    };
    if let Some(obj) = &opts.uv_obj {
        model.uv = Some(crate::smpl_uv::load_uv_obj(obj, &model.faces, v)?);
    }
    model.validate(origin)?;
    Ok(model)
}

fn parents_from_kintree(kt: &NdArray, origin: &str) -> Result<Vec<Option<usize>>, BodyError> {
    let j = kt.shape[1];
    let (row0, row1) = kt.data.split_at(j);
    // Row 1 holds the joint ids; SMPL files use 0..J in order.
    if row1.iter().enumerate().any(|(i, &id)| id != i as f64) {
        return Err(BodyError::invalid(
            origin,
            format!("kintree_table row 1 is {row1:?}, expected joint ids 0..{j} in order"),
        ));
    }
    (0..j)
        .map(|c| {
            let p = row0[c];
            match c {
                // The root's parent is a sentinel (-1 or 2^32-1).
                0 if !(0.0..j as f64).contains(&p) => Ok(None),
                _ if p >= 0.0 && p < c as f64 && p.fract() == 0.0 => Ok(Some(p as usize)),
                _ => Err(BodyError::invalid(
                    origin,
                    format!("kintree_table: joint {c} has parent {p}; the joints must form one tree with parents first"),
                )),
            }
        })
        .collect()
}

/// Bone tails: the child nearest the mid-plane (so pelvis and spine tails follow the
/// spine), or for leaves the head extended by half the parent bone.
fn tails(
    parents: &[Option<usize>],
    joints: &[[f64; 3]],
    dirs: &[f64],
    k: usize,
) -> (Vec<[f32; 3]>, Vec<f32>) {
    let j = joints.len();
    let mut tails = Vec::with_capacity(j);
    let mut tail_dirs = vec![0f32; k * j * 3];
    for c in 0..j {
        let child = (0..j)
            .filter(|&d| parents[d] == Some(c))
            .min_by(|&a, &b| joints[a][0].abs().total_cmp(&joints[b][0].abs()));
        // tail = sum_i coef_i * joint_i (linear, so the shape basis follows).
        let coefs: Vec<(usize, f64)> = match (child, parents[c]) {
            (Some(d), _) => vec![(d, 1.0)],
            (None, Some(p)) => vec![(c, 1.5), (p, -0.5)],
            (None, None) => vec![(c, 1.0)],
        };
        let mut t = [0f64; 3];
        for &(i, w) in &coefs {
            for a in 0..3 {
                t[a] += w * joints[i][a];
                for kk in 0..k {
                    tail_dirs[(kk * j + c) * 3 + a] += (w * dirs[(kk * j + i) * 3 + a]) as f32;
                }
            }
        }
        if child.is_none() && parents[c].is_none() {
            t[1] += 0.1; // a lone root: any non-zero bone
        }
        tails.push(t.map(|x| x as f32));
    }
    (tails, tail_dirs)
}

/// Dense V x J weights to sorted sparse influences, renormalised.
fn sparse_weights(w: &NdArray, v: usize, j: usize, origin: &str) -> Result<SkinWeights, BodyError> {
    let mut m = 1;
    for vi in 0..v {
        let row = &w.data[vi * j..(vi + 1) * j];
        if let Some(x) = row.iter().find(|&&x| x < 0.0) {
            return Err(BodyError::invalid(
                origin,
                format!("'weights' of vertex {vi} has a negative value {x}"),
            ));
        }
        let s: f64 = row.iter().sum();
        if (s - 1.0).abs() > 1e-3 {
            return Err(BodyError::invalid(
                origin,
                format!("'weights' of vertex {vi} sum to {s}, not 1"),
            ));
        }
        m = m.max(row.iter().filter(|&&x| x > 0.0).count());
    }
    let mut joints = vec![0u16; v * m];
    let mut weights = vec![0f32; v * m];
    for vi in 0..v {
        let row = &w.data[vi * j..(vi + 1) * j];
        let mut nz: Vec<(usize, f64)> = row
            .iter()
            .copied()
            .enumerate()
            .filter(|&(_, x)| x > 0.0)
            .collect();
        nz.sort_by(|a, b| b.1.total_cmp(&a.1));
        let s: f64 = nz.iter().map(|x| x.1).sum();
        for (slot, &(ji, x)) in nz.iter().enumerate() {
            joints[vi * m + slot] = ji as u16;
            weights[vi * m + slot] = (x / s) as f32;
        }
    }
    Ok(SkinWeights {
        influences: m,
        joints,
        weights,
    })
}

/// Mirror table by nearest mirrored vertex (x -> -x), kept only when it is an
/// involution with every match within 2 mm; otherwise the model has no mirror table.
pub fn compute_mirror(template: &[[f32; 3]]) -> Option<Vec<u32>> {
    const TOL2: f32 = 0.002 * 0.002;
    let mut mir = Vec::with_capacity(template.len());
    for p in template {
        let q = [-p[0], p[1], p[2]];
        let (best, d2) = template
            .iter()
            .enumerate()
            .map(|(i, o)| {
                (
                    i,
                    (o[0] - q[0]).powi(2) + (o[1] - q[1]).powi(2) + (o[2] - q[2]).powi(2),
                )
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))?;
        if d2 > TOL2 {
            return None;
        }
        mir.push(best as u32);
    }
    mir.iter()
        .enumerate()
        .all(|(i, &m)| mir[m as usize] as usize == i)
        .then_some(mir)
}
