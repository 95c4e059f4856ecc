//! Rotation helpers (axis-angle <-> matrix <-> quaternion), f32, nalgebra-backed.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// Axis-angle (rotation vector, radians) to a rotation matrix.
pub fn axis_angle_to_matrix(aa: [f32; 3]) -> Matrix3<f32> {
    let v = Vector3::new(aa[0], aa[1], aa[2]);
    *Rotation3::new(v).matrix()
}

/// Rotation matrix to axis-angle (rotation vector). The input is re-orthonormalised.
///
/// Beyond about 120 degrees (trace below 0) the axis read from the matrix's
/// antisymmetric part loses its precision, and near half a turn it points anywhere
/// (or is NaN, when the f32 trace rounds below -1). There the rotation goes through
/// a unit quaternion instead, which is stable at every angle. Smaller rotations keep
/// the direct path, so their results are unchanged bit for bit.
pub fn matrix_to_axis_angle(m: &Matrix3<f32>) -> [f32; 3] {
    let r = Rotation3::from_matrix_eps(m, 1e-7, 50, Rotation3::identity());
    let v = r.scaled_axis();
    if r.matrix().trace() >= 0.0 && v.iter().all(|x| x.is_finite()) {
        return [v.x, v.y, v.z];
    }
    let q = UnitQuaternion::from_rotation_matrix(&r);
    let v = q.scaled_axis();
    [v.x, v.y, v.z]
}

/// Axis-angle to a unit quaternion.
pub fn axis_angle_to_quat(aa: [f32; 3]) -> UnitQuaternion<f32> {
    UnitQuaternion::from_scaled_axis(Vector3::new(aa[0], aa[1], aa[2]))
}

/// Unit quaternion to axis-angle.
pub fn quat_to_axis_angle(q: &UnitQuaternion<f32>) -> [f32; 3] {
    let v = q.scaled_axis();
    [v.x, v.y, v.z]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extreme_angles_give_finite_axis_angles() {
        // Rotations by almost nothing and by almost half a turn: in f32 the trace can
        // round past 3 or -1, where the angle's acos is NaN.
        let mut bad = 0;
        for i in 0..20_000 {
            let t = i as f32 * 0.618_034;
            let axis = Vector3::new(t.sin(), (1.7 * t).cos(), (0.3 * t).sin() + 0.1).normalize();
            let small = 1e-6 + 1e-3 * ((i % 997) as f32 / 997.0);
            let angle = if i % 2 == 0 {
                small
            } else {
                std::f32::consts::PI - small
            };
            let m = *Rotation3::new(axis * angle).matrix();
            let v = matrix_to_axis_angle(&m);
            if !v.iter().all(|x| x.is_finite()) {
                bad += 1;
                continue;
            }
            // Same rotation back (the axis of a half turn may flip sign).
            let back = axis_angle_to_matrix(v);
            assert!((back - m).abs().max() < 1e-3, "{m:?} -> {v:?}");
        }
        assert_eq!(bad, 0, "non-finite axis-angles");
    }

    #[test]
    fn axis_angle_round_trip() {
        for aa in [[0.3f32, -0.2, 0.9], [0.0, 0.0, 0.0], [2.5, 0.1, -0.4]] {
            let back = matrix_to_axis_angle(&axis_angle_to_matrix(aa));
            for i in 0..3 {
                assert!((back[i] - aa[i]).abs() < 1e-5, "{aa:?} -> {back:?}");
            }
            let q = quat_to_axis_angle(&axis_angle_to_quat(aa));
            for i in 0..3 {
                assert!((q[i] - aa[i]).abs() < 1e-5);
            }
        }
    }
}
