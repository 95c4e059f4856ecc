//! Golden tests of the embedded default body model against the anny package.
//!
//! `tests/fixtures/anny_golden.safetensors` holds posed vertices and joints that
//! anny 0.6.2's own forward kinematics and skinning computed
//! (tools/convert_anny/fixtures.py) for a few (beta, theta, translation) per rig.
//! Our LBS must reproduce them within 0.1 mm.

use densebody_body::{default_model, BodyModel, Pose, SMPL24_NAMES};
use safetensors::{Dtype, SafeTensors};

const FIXTURES: &[u8] = include_bytes!("fixtures/anny_golden.safetensors");
const TOLERANCE_M: f32 = 1e-4;

struct Case {
    name: String,
    rig: String,
    beta: Vec<f32>,
    theta: Vec<[f32; 3]>,
    translation: [f32; 3],
    vertex_ids: Vec<u32>,
    vertices: Vec<[f32; 3]>,
    joints: Vec<[f32; 3]>,
}

fn f32s(st: &SafeTensors, name: &str) -> Vec<f32> {
    let t = st
        .tensor(name)
        .unwrap_or_else(|e| panic!("fixture tensor {name}: {e}"));
    assert_eq!(t.dtype(), Dtype::F32, "{name}");
    t.data()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect()
}

fn u32s(st: &SafeTensors, name: &str) -> Vec<u32> {
    let t = st
        .tensor(name)
        .unwrap_or_else(|e| panic!("fixture tensor {name}: {e}"));
    assert_eq!(t.dtype(), Dtype::U32, "{name}");
    t.data()
        .chunks_exact(4)
        .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect()
}

fn triples(v: Vec<f32>) -> Vec<[f32; 3]> {
    v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

fn load_cases() -> Vec<Case> {
    let st = SafeTensors::deserialize(FIXTURES).expect("fixture file is valid safetensors");
    let (_, meta) = SafeTensors::read_metadata(FIXTURES).expect("fixture header");
    let json = meta
        .metadata()
        .as_ref()
        .and_then(|m| m.get("golden"))
        .expect("fixture metadata 'golden'");
    let meta: serde_json::Value = serde_json::from_str(json).expect("fixture metadata JSON");
    meta["cases"]
        .as_array()
        .expect("cases array")
        .iter()
        .map(|c| {
            let name = c["name"].as_str().expect("case name").to_string();
            let t = f32s(&st, &format!("{name}.translation"));
            Case {
                rig: c["rig"].as_str().expect("case rig").to_string(),
                beta: f32s(&st, &format!("{name}.beta")),
                theta: triples(f32s(&st, &format!("{name}.theta"))),
                translation: [t[0], t[1], t[2]],
                vertex_ids: u32s(&st, &format!("{name}.vertex_ids")),
                vertices: triples(f32s(&st, &format!("{name}.vertices"))),
                joints: triples(f32s(&st, &format!("{name}.joints"))),
                name,
            }
        })
        .collect()
}

fn dist(a: [f32; 3], b: [f32; 3]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Largest vertex and joint error (metres) of our posing against one fixture case.
fn case_error(model: &BodyModel, case: &Case, theta: &[[f32; 3]]) -> (f32, f32) {
    let rig = model
        .rig_index(&case.rig)
        .unwrap_or_else(|| panic!("{}: rig '{}' missing", case.name, case.rig));
    let pose = Pose {
        rotations: theta.to_vec(),
        translation: case.translation,
    };
    let posed = model
        .pose(rig, &case.beta, &pose)
        .unwrap_or_else(|e| panic!("{}: {e}", case.name));
    let v_err = case
        .vertex_ids
        .iter()
        .zip(&case.vertices)
        .map(|(&i, &want)| dist(posed.vertices[i as usize], want))
        .fold(0.0f32, f32::max);
    assert_eq!(
        posed.joints.len(),
        case.joints.len(),
        "{}: joint count",
        case.name
    );
    let j_err = posed
        .joints
        .iter()
        .zip(&case.joints)
        .map(|(&a, &b)| dist(a, b))
        .fold(0.0f32, f32::max);
    (v_err, j_err)
}

#[test]
fn embedded_model_reproduces_anny_posing() {
    let model = default_model().expect("embedded model loads");
    let cases = load_cases();
    for rig in ["mixamo", "body"] {
        assert!(
            cases.iter().any(|c| c.rig == rig),
            "no fixture for rig {rig}"
        );
    }
    for case in &cases {
        assert_eq!(
            case.beta.len(),
            model.num_shapes,
            "{}: beta length",
            case.name
        );
        let (v_err, j_err) = case_error(&model, case, &case.theta);
        println!(
            "{}: max vertex error {:.4} mm, max joint error {:.4} mm",
            case.name,
            v_err * 1e3,
            j_err * 1e3
        );
        assert!(v_err < TOLERANCE_M, "{}: vertex error {v_err} m", case.name);
        assert!(j_err < TOLERANCE_M, "{}: joint error {j_err} m", case.name);
    }
}

#[test]
fn perturbed_pose_is_detected() {
    // The comparison must be sensitive: a 0.05 rad change of one elbow-level joint fails it.
    let model = default_model().expect("embedded model loads");
    let case = load_cases()
        .into_iter()
        .find(|c| c.rig == "mixamo")
        .expect("a mixamo case");
    let rig = &model.rigs[model.rig_index("mixamo").expect("mixamo rig")];
    let j = rig
        .joint_names
        .iter()
        .position(|n| n == "mixamorig:LeftForeArm")
        .expect("LeftForeArm");
    let mut theta = case.theta.clone();
    theta[j][0] += 0.05;
    let (v_err, _) = case_error(&model, &case, &theta);
    assert!(
        v_err > 10.0 * TOLERANCE_M,
        "perturbation went unnoticed: {v_err} m"
    );
}

#[test]
fn embedded_model_structure() {
    let m = default_model().expect("embedded model loads");
    assert_eq!(m.num_vertices(), 13_348);
    assert!(m.num_shapes >= 16);
    let uv = m.uv.as_ref().expect("UV layout");
    assert_eq!(uv.num_islands, 9);
    for name in ["body", "default", "mixamo", "game_engine", "cmu_mb"] {
        assert!(m.rig_index(name).is_some(), "rig {name} missing");
    }
    assert_eq!(m.rigs[m.fit_rig].name, "body");
    // Closed surface wound counter-clockwise seen from outside: positive volume.
    let vol: f32 = m
        .faces
        .iter()
        .map(|f| {
            let [a, b, c] = f.map(|i| nalgebra::Vector3::from(m.template[i as usize]));
            a.dot(&b.cross(&c)) / 6.0
        })
        .sum();
    assert!(vol > 0.03 && vol < 0.2, "template volume {vol} m^3");
    // Mirror table: an involution mapping x to -x.
    let mirror = m.mirror.as_ref().expect("mirror table");
    let mut worst = 0.0f32;
    for (v, &w) in mirror.iter().enumerate() {
        assert_eq!(
            mirror[w as usize] as usize, v,
            "mirror is not an involution at {v}"
        );
        let (p, q) = (m.template[v], m.template[w as usize]);
        worst = worst.max(dist(p, [-q[0], q[1], q[2]]));
    }
    assert!(worst < 0.005, "mirror error {worst} m");
    // Frame: subject's left hand at +X, head on top.
    let centre = |part: &str| {
        let p = m
            .part_names
            .iter()
            .position(|n| n == part)
            .expect("part name") as u8;
        let (mut s, mut n) = ([0.0f32; 3], 0.0f32);
        for (x, _) in m
            .template
            .iter()
            .zip(&m.vertex_part)
            .filter(|(_, &l)| l == p)
        {
            s = [s[0] + x[0], s[1] + x[1], s[2] + x[2]];
            n += 1.0;
        }
        assert!(n > 0.0, "part {part} has no vertices");
        [s[0] / n, s[1] / n, s[2] / n]
    };
    assert!(centre("hand_l")[0] > 0.3 && centre("hand_r")[0] < -0.3);
    assert!(centre("head")[1] > centre("body")[1] + 0.4);
    assert!(centre("foot_l")[1] < centre("body")[1] - 0.5);
}

#[test]
fn smpl24_joints_are_plausible() {
    let m = default_model().expect("embedded model loads");
    assert_eq!(m.smpl24.names, SMPL24_NAMES.map(String::from).to_vec());
    let rest = m.rest_joints(m.smpl24.rig, &[]).expect("rest joints");
    let j = m.smpl24_joints(&rest);
    let at = |n: &str| j[SMPL24_NAMES.iter().position(|s| *s == n).expect("name")];
    let chain = ["pelvis", "spine1", "spine2", "spine3", "neck", "head"];
    for w in chain.windows(2) {
        assert!(
            at(w[1])[1] > at(w[0])[1] + 0.02,
            "{} not above {}",
            w[1],
            w[0]
        );
    }
    for part in [
        "hip", "knee", "ankle", "foot", "collar", "shoulder", "elbow", "wrist", "hand",
    ] {
        let (l, r) = (at(&format!("left_{part}")), at(&format!("right_{part}")));
        assert!(l[0] > 0.0 && r[0] < 0.0, "{part}: left must be +X");
        assert!(
            dist(l, [-r[0], r[1], r[2]]) < 0.005,
            "{part}: not symmetric"
        );
    }
    // A-pose arm chain goes outwards and down; the toes are in front of the ankles.
    assert!(
        at("left_wrist")[0] > at("left_elbow")[0] && at("left_elbow")[0] > at("left_shoulder")[0]
    );
    assert!(at("left_wrist")[1] < at("left_shoulder")[1]);
    assert!(at("left_foot")[2] > at("left_ankle")[2] + 0.05);
}
