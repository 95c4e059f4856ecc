//! The whole pipeline through the real binary. Without trained weights in the
//! repository the test-only template predictor (DENSEBODY_TEST_PREDICTOR=template)
//! stands in for the network: framing, re-sampling, fitting and export are real.

mod common;
use common::*;

#[test]
fn reconstruct_end_to_end_with_the_template_predictor() {
    let d = tempfile::tempdir().unwrap();
    let photo = write(&d.path().join("person.jpg"), &jpeg_bytes(&figure(120, 200)));
    let out = d.path().join("out");
    let (glb, json, prev) = (
        out.join("person.glb"),
        out.join("person.json"),
        out.join("prev.png"),
    );
    let r = run_env(
        &[
            "reconstruct",
            s(&photo),
            "-o",
            s(&glb),
            "-o",
            s(&json),
            "--preview",
            s(&prev),
            "--json",
        ],
        &[TEMPLATE],
    );
    eprintln!("{}", r.stderr);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(glb.is_file() && json.is_file() && prev.is_file());
    let v: serde_json::Value = serde_json::from_str(&r.stdout).unwrap();
    assert!(v["fit_residual_mm"].as_f64().unwrap().is_finite());
    assert_eq!(files_under(&out), ["person.glb", "person.json", "prev.png"]);
}
