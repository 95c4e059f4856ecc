//! Anatomical roles of rig joints, recognised from their names (Anny/MakeHuman,
//! CMU and Mixamo naming), and each joint's anatomical axes from the rest skeleton.

use densebody_body::Rig;
use nalgebra::Vector3;

/// Body side of a joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    Centre,
    Left,
    Right,
}

/// What a joint does anatomically (drives the procedural pose limits).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Root,
    Spine,
    Neck,
    Head,
    Clavicle,
    Shoulder,
    Elbow,
    Wrist,
    Hip,
    Knee,
    Ankle,
    /// Twist helpers, fingers, toes, face: left at rest.
    Other,
}

/// Splits a joint name into its side and the name without the side marker.
fn split_side(name: &str) -> (Side, String) {
    let base = name.rsplit(':').next().unwrap_or(name);
    let lower = base.to_ascii_lowercase();
    for (suffix, side) in [
        (".l", Side::Left),
        ("_l", Side::Left),
        (".r", Side::Right),
        ("_r", Side::Right),
    ] {
        if let Some(s) = lower.strip_suffix(suffix) {
            return (side, s.to_string());
        }
    }
    for (prefix, side) in [("left", Side::Left), ("right", Side::Right)] {
        if let Some(s) = lower.strip_prefix(prefix) {
            return (side, s.trim_start_matches('_').to_string());
        }
    }
    // CMU's "LHipJoint", "RThumb": a single capital L/R before another capital.
    let b = base.as_bytes();
    if b.len() > 2 && (b[0] == b'L' || b[0] == b'R') && b[1].is_ascii_uppercase() {
        let side = if b[0] == b'L' {
            Side::Left
        } else {
            Side::Right
        };
        return (side, base[1..].to_ascii_lowercase());
    }
    (Side::Centre, lower)
}

/// Classifies a joint by name (CMU/Mixamo convention: "Shoulder" is the clavicle).
pub fn classify(name: &str) -> (Role, Side) {
    classify_in(name, false)
}

/// Classifies a joint by name; `smpl_naming` (the rig has "collar" joints) makes
/// "shoulder" the upper-arm joint, as in SMPL.
pub fn classify_in(name: &str, smpl_naming: bool) -> (Role, Side) {
    let (side, n) = split_side(name);
    if smpl_naming && n == "shoulder" {
        return (Role::Shoulder, side);
    }
    let role = match n.as_str() {
        // Anny / MakeHuman default rig
        "root" | "hips" | "pelvis" if side == Side::Centre => Role::Root,
        "upperleg01" | "upleg" | "thigh" | "hip" => Role::Hip,
        "lowerleg01" | "leg" | "shin" | "calf" | "knee" => Role::Knee,
        "foot" | "ankle" => Role::Ankle,
        "upperarm01" | "arm" | "upperarm" => Role::Shoulder,
        "lowerarm01" | "forearm" | "elbow" => Role::Elbow,
        "wrist" | "hand" => Role::Wrist,
        "clavicle" | "shoulder" | "collar" => Role::Clavicle,
        "head" => Role::Head,
        _ if side == Side::Centre
            && (n.starts_with("spine") || n == "lowerback" || n == "chest" || n == "ab") =>
        {
            Role::Spine
        }
        _ if side == Side::Centre && n.starts_with("neck") => Role::Neck,
        _ => Role::Other,
    };
    (role, side)
}

/// A joint's anatomical axes in the rest (world-aligned) frame.
#[derive(Debug, Clone, Copy)]
pub struct Axes {
    /// Rotation about it by a positive angle swings the bone forward (+Z).
    pub flex: Vector3<f32>,
    /// Rotation about it swings the bone sideways.
    pub abduct: Vector3<f32>,
    /// The bone direction (twist axis).
    pub twist: Vector3<f32>,
}

/// Rest direction of joint `j`'s bone: towards its first child, else its tail.
pub fn bone_direction(rig: &Rig, rest: &[[f32; 3]], tails: &[[f32; 3]], j: usize) -> Vector3<f32> {
    let head = Vector3::from(rest[j]);
    let child = rig.parents.iter().position(|p| *p == Some(j));
    let target = match child {
        Some(c) if (Vector3::from(rest[c]) - head).norm() > 1e-4 => Vector3::from(rest[c]),
        _ => Vector3::from(tails[j]),
    };
    let d = target - head;
    if d.norm() > 1e-6 {
        d.normalize()
    } else {
        Vector3::y()
    }
}

/// Anatomical axes for a bone pointing along `d`.
pub fn axes_for(role: Role, d: Vector3<f32>) -> Axes {
    match role {
        Role::Spine | Role::Neck | Role::Head | Role::Root | Role::Ankle | Role::Other => Axes {
            flex: Vector3::x(),
            abduct: Vector3::z(),
            twist: Vector3::y(),
        },
        _ => {
            let f = d.cross(&Vector3::z());
            let flex = if f.norm() > 1e-3 {
                f.normalize()
            } else {
                Vector3::x()
            };
            let abduct = flex.cross(&d).normalize();
            Axes {
                flex,
                abduct,
                twist: d,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_of_three_rig_families() {
        assert_eq!(classify("upperleg01.L"), (Role::Hip, Side::Left));
        assert_eq!(classify("lowerarm01.R"), (Role::Elbow, Side::Right));
        assert_eq!(classify("upperarm02.R"), (Role::Other, Side::Right));
        assert_eq!(classify("spine03"), (Role::Spine, Side::Centre));
        assert_eq!(classify("LeftUpLeg"), (Role::Hip, Side::Left));
        assert_eq!(classify("RightForeArm"), (Role::Elbow, Side::Right));
        assert_eq!(classify("LHipJoint"), (Role::Other, Side::Left));
        assert_eq!(classify("LeftShoulder"), (Role::Clavicle, Side::Left));
        assert_eq!(classify("mixamorig:LeftArm"), (Role::Shoulder, Side::Left));
        assert_eq!(classify("mixamorig:Spine2"), (Role::Spine, Side::Centre));
        assert_eq!(classify("Hips"), (Role::Root, Side::Centre));
        assert_eq!(classify("Neck1"), (Role::Neck, Side::Centre));
        assert_eq!(classify("finger2-1.L"), (Role::Other, Side::Left));
        assert_eq!(
            classify_in("left_shoulder", true),
            (Role::Shoulder, Side::Left)
        );
        assert_eq!(
            classify_in("left_collar", true),
            (Role::Clavicle, Side::Left)
        );
        assert_eq!(classify("right_knee"), (Role::Knee, Side::Right));
        assert_eq!(classify("spine2"), (Role::Spine, Side::Centre));
    }

    #[test]
    fn positive_flex_swings_forward() {
        for d in [
            Vector3::new(0.0, -1.0, 0.0),
            Vector3::new(0.669, -0.743, 0.0),
            Vector3::new(-0.669, -0.743, 0.0),
        ] {
            let a = axes_for(Role::Hip, d);
            let r =
                nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(a.flex), 0.3);
            assert!((r * d).z > 0.2, "{d:?}");
            assert!(a.abduct.dot(&d).abs() < 1e-5 && a.flex.dot(&d).abs() < 1e-5);
        }
    }
}
