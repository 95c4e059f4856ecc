//! Structural validation of a `BodyModel`: every loader runs it before handing a
//! model out, so downstream code may index without checks.

use crate::error::BodyError;
use crate::model::{BodyModel, Rig, SMPL24_NAMES};

/// Skin weights of a vertex must sum to 1 within this tolerance.
pub const WEIGHT_SUM_TOL: f32 = 1e-4;
/// Terms of a named joint (smpl24) must sum to 1 within this tolerance.
pub const TERM_SUM_TOL: f32 = 1e-4;

type R = Result<(), BodyError>;

fn bad(origin: &str, problem: String) -> BodyError {
    BodyError::invalid(origin, problem)
}

fn check_len(origin: &str, what: &str, got: usize, want: usize) -> R {
    if got != want {
        return Err(bad(
            origin,
            format!("{what} has {got} values, expected {want}"),
        ));
    }
    Ok(())
}

fn check_finite(origin: &str, what: &str, vals: impl IntoIterator<Item = f32>) -> R {
    if let Some((i, x)) = vals.into_iter().enumerate().find(|(_, x)| !x.is_finite()) {
        return Err(bad(origin, format!("{what} value {i} is not finite ({x})")));
    }
    Ok(())
}

impl BodyModel {
    /// Checks every shape, index range, finiteness, weight sum and the parent trees.
    /// `origin` names the source in the error.
    pub fn validate(&self, origin: &str) -> R {
        validate(self, origin)
    }
}

/// See [`BodyModel::validate`].
pub fn validate(m: &BodyModel, origin: &str) -> R {
    let v = m.template.len();
    let f = m.faces.len();
    if v == 0 || f == 0 {
        return Err(bad(
            origin,
            format!("model has {v} vertices and {f} faces; both must be > 0"),
        ));
    }
    if v > u32::MAX as usize {
        return Err(bad(origin, format!("{v} vertices is too many")));
    }
    check_finite(origin, "template", m.template.iter().flatten().copied())?;
    for (i, t) in m.faces.iter().enumerate() {
        if t.iter().any(|&x| x as usize >= v) {
            return Err(bad(
                origin,
                format!("face {i} {t:?} indexes past the {v} vertices"),
            ));
        }
        if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
            return Err(bad(origin, format!("face {i} {t:?} repeats a vertex")));
        }
    }
    check_len(
        origin,
        "shape_dirs",
        m.shape_dirs.len(),
        m.num_shapes * v * 3,
    )?;
    check_finite(origin, "shape_dirs", m.shape_dirs.iter().copied())?;
    if let Some(pd) = &m.pose_dirs {
        if !pd.num_features.is_multiple_of(9) || pd.num_features == 0 {
            return Err(bad(
                origin,
                format!(
                    "pose_dirs has {} features, not a positive multiple of 9",
                    pd.num_features
                ),
            ));
        }
        check_len(origin, "pose_dirs", pd.dirs.len(), pd.num_features * v * 3)?;
        check_finite(origin, "pose_dirs", pd.dirs.iter().copied())?;
    }
    if let Some(uv) = &m.uv {
        let c = uv.coords.len();
        check_len(origin, "face_uvs", uv.face_uvs.len(), f)?;
        check_len(origin, "face_island", uv.face_island.len(), f)?;
        for (i, p) in uv.coords.iter().enumerate() {
            if !p.iter().all(|x| (0.0..=1.0).contains(x)) {
                return Err(bad(
                    origin,
                    format!("UV coordinate {i} {p:?} is outside [0, 1]"),
                ));
            }
        }
        if let Some((i, t)) = uv
            .face_uvs
            .iter()
            .enumerate()
            .find(|(_, t)| t.iter().any(|&x| x as usize >= c))
        {
            return Err(bad(
                origin,
                format!("face_uvs of face {i} {t:?} indexes past the {c} UV coordinates"),
            ));
        }
        if let Some((i, s)) = uv
            .face_island
            .iter()
            .enumerate()
            .find(|(_, &s)| s as usize >= uv.num_islands)
        {
            return Err(bad(
                origin,
                format!(
                    "face {i} is in UV island {s}, but there are {} islands",
                    uv.num_islands
                ),
            ));
        }
    }
    if m.part_names.is_empty() {
        return Err(bad(origin, "no part names".into()));
    }
    check_len(origin, "vertex_part", m.vertex_part.len(), v)?;
    if let Some((i, p)) = m
        .vertex_part
        .iter()
        .enumerate()
        .find(|(_, &p)| p as usize >= m.part_names.len())
    {
        return Err(bad(
            origin,
            format!(
                "vertex {i} has part label {p}, but there are {} part names",
                m.part_names.len()
            ),
        ));
    }
    if let Some(mir) = &m.mirror {
        check_len(origin, "mirror", mir.len(), v)?;
        for (i, &j) in mir.iter().enumerate() {
            if j as usize >= v {
                return Err(bad(
                    origin,
                    format!("mirror of vertex {i} is {j}, past the {v} vertices"),
                ));
            }
            if mir[j as usize] as usize != i {
                return Err(bad(
                    origin,
                    format!(
                        "mirror table is not an involution: {i} -> {j} -> {}",
                        mir[j as usize]
                    ),
                ));
            }
        }
    }
    if m.rigs.is_empty() {
        return Err(bad(origin, "model has no rigs".into()));
    }
    for (i, r) in m.rigs.iter().enumerate() {
        if m.rigs[..i].iter().any(|o| o.name == r.name) {
            return Err(bad(origin, format!("rig name '{}' appears twice", r.name)));
        }
        validate_rig(m, r, origin)?;
    }
    if m.fit_rig >= m.rigs.len() {
        return Err(bad(
            origin,
            format!("fit_rig {} out of range ({} rigs)", m.fit_rig, m.rigs.len()),
        ));
    }
    validate_smpl24(m, origin)
}

fn validate_rig(m: &BodyModel, r: &Rig, origin: &str) -> R {
    let v = m.template.len();
    let k = m.num_shapes;
    let j = r.joint_names.len();
    let name = &r.name;
    if j == 0 {
        return Err(bad(origin, format!("rig '{name}' has no joints")));
    }
    if j > u16::MAX as usize {
        return Err(bad(
            origin,
            format!("rig '{name}' has {j} joints, more than skin indices can address"),
        ));
    }
    for (a, n) in r.joint_names.iter().enumerate() {
        if r.joint_names[..a].contains(n) {
            return Err(bad(
                origin,
                format!("rig '{name}': joint name '{n}' appears twice"),
            ));
        }
    }
    check_len(origin, &format!("rig '{name}' parents"), r.parents.len(), j)?;
    for (c, p) in r.parents.iter().enumerate() {
        match (c, p) {
            (0, None) => {}
            (0, Some(p)) => {
                return Err(bad(
                    origin,
                    format!("rig '{name}': joint 0 must be the root, has parent {p}"),
                ))
            }
            (c, None) => {
                return Err(bad(
                    origin,
                    format!(
                    "rig '{name}': joint {c} '{}' is a second root; the joints must form one tree",
                    r.joint_names[c]
                ),
                ))
            }
            (c, Some(p)) if *p >= c => {
                return Err(bad(
                    origin,
                    format!(
                        "rig '{name}': joint {c} has parent {p}; parents must come before children"
                    ),
                ))
            }
            _ => {}
        }
    }
    check_len(
        origin,
        &format!("rig '{name}' joint_template"),
        r.joint_template.len(),
        j,
    )?;
    check_len(
        origin,
        &format!("rig '{name}' tail_template"),
        r.tail_template.len(),
        j,
    )?;
    check_len(
        origin,
        &format!("rig '{name}' joint_shape_dirs"),
        r.joint_shape_dirs.len(),
        k * j * 3,
    )?;
    check_len(
        origin,
        &format!("rig '{name}' tail_shape_dirs"),
        r.tail_shape_dirs.len(),
        k * j * 3,
    )?;
    check_finite(
        origin,
        &format!("rig '{name}' joint_template"),
        r.joint_template.iter().flatten().copied(),
    )?;
    check_finite(
        origin,
        &format!("rig '{name}' tail_template"),
        r.tail_template.iter().flatten().copied(),
    )?;
    check_finite(
        origin,
        &format!("rig '{name}' joint_shape_dirs"),
        r.joint_shape_dirs.iter().copied(),
    )?;
    check_finite(
        origin,
        &format!("rig '{name}' tail_shape_dirs"),
        r.tail_shape_dirs.iter().copied(),
    )?;
    let s = &r.skin;
    let mi = s.influences;
    if mi == 0 {
        return Err(bad(
            origin,
            format!("rig '{name}' has 0 skin influences per vertex"),
        ));
    }
    check_len(
        origin,
        &format!("rig '{name}' skin_joints"),
        s.joints.len(),
        v * mi,
    )?;
    check_len(
        origin,
        &format!("rig '{name}' skin_weights"),
        s.weights.len(),
        v * mi,
    )?;
    for vi in 0..v {
        let js = &s.joints[vi * mi..(vi + 1) * mi];
        let ws = &s.weights[vi * mi..(vi + 1) * mi];
        let mut sum = 0.0f32;
        for (slot, (&jj, &w)) in js.iter().zip(ws).enumerate() {
            if !w.is_finite() || w < 0.0 {
                return Err(bad(origin, format!("rig '{name}': vertex {vi} has skin weight {w}; weights must be finite and >= 0")));
            }
            if jj as usize >= j {
                return Err(bad(
                    origin,
                    format!(
                        "rig '{name}': vertex {vi} is skinned to joint {jj}, past the {j} joints"
                    ),
                ));
            }
            if slot > 0 && w > ws[slot - 1] {
                return Err(bad(
                    origin,
                    format!("rig '{name}': skin weights of vertex {vi} are not sorted descending"),
                ));
            }
            if w > 0.0
                && js[..slot]
                    .iter()
                    .zip(ws)
                    .any(|(&o, &ow)| o == jj && ow > 0.0)
            {
                return Err(bad(
                    origin,
                    format!("rig '{name}': vertex {vi} lists joint {jj} twice"),
                ));
            }
            sum += w;
        }
        if (sum - 1.0).abs() > WEIGHT_SUM_TOL {
            return Err(bad(
                origin,
                format!("rig '{name}': skin weights of vertex {vi} sum to {sum}, not 1"),
            ));
        }
    }
    Ok(())
}

fn validate_smpl24(m: &BodyModel, origin: &str) -> R {
    let s = &m.smpl24;
    if s.names.len() != SMPL24_NAMES.len() || s.names.iter().zip(SMPL24_NAMES).any(|(a, b)| a != b)
    {
        return Err(bad(
            origin,
            format!(
                "smpl24 names {:?} are not the 24 SMPL joint names in order",
                s.names
            ),
        ));
    }
    let Some(rig) = m.rigs.get(s.rig) else {
        return Err(bad(
            origin,
            format!("smpl24 refers to rig {} of {}", s.rig, m.rigs.len()),
        ));
    };
    check_len(origin, "smpl24 terms", s.terms.len(), 24)?;
    let j = rig.joint_names.len();
    for (n, terms) in s.terms.iter().enumerate() {
        let label = SMPL24_NAMES[n];
        if terms.is_empty() {
            return Err(bad(origin, format!("smpl24 joint '{label}' has no terms")));
        }
        let mut sum = 0.0;
        for &(ji, w) in terms {
            if ji >= j {
                return Err(bad(
                    origin,
                    format!(
                        "smpl24 joint '{label}' uses joint {ji}, past the {j} joints of rig '{}'",
                        rig.name
                    ),
                ));
            }
            if !w.is_finite() {
                return Err(bad(
                    origin,
                    format!("smpl24 joint '{label}' has a non-finite weight"),
                ));
            }
            sum += w;
        }
        if (sum - 1.0).abs() > TERM_SUM_TOL {
            return Err(bad(
                origin,
                format!("smpl24 joint '{label}' weights sum to {sum}, not 1"),
            ));
        }
    }
    Ok(())
}
