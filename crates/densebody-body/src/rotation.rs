//! Rotation helpers (axis-angle <-> matrix <-> quaternion), f32, nalgebra-backed.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// Axis-angle (rotation vector, radians) to a rotation matrix.
pub fn axis_angle_to_matrix(aa: [f32; 3]) -> Matrix3<f32> {
    let v = Vector3::new(aa[0], aa[1], aa[2]);
    *Rotation3::new(v).matrix()
}

/// Rotation matrix to axis-angle (rotation vector). The input is re-orthonormalised.
pub fn matrix_to_axis_angle(m: &Matrix3<f32>) -> [f32; 3] {
    let r = Rotation3::from_matrix_eps(m, 1e-7, 50, Rotation3::identity());
    let v = r.scaled_axis();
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
