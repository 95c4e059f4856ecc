//! The acceptance figures on the embedded default body model.

use densebody_fit::testing::{bench_fit, CaseSpec};
use densebody_fit::FitOptions;

#[test]
fn embedded_model_noise_free_and_noisy() {
    let model = densebody_body::default_model().expect("embedded model loads");
    let clean = bench_fit(
        &model,
        8,
        &CaseSpec::default(),
        &FitOptions::default(),
        |_| {},
    )
    .unwrap();
    println!("clean: {clean:?}");
    assert!(clean.vertex_max_mm_worst <= 1.0, "{clean:?}");
    assert!(clean.joint_max_mm_worst <= 2.0, "{clean:?}");
    let spec = CaseSpec {
        noise_m: 0.01,
        outlier_fraction: 0.05,
        ..Default::default()
    };
    let noisy = bench_fit(&model, 8, &spec, &FitOptions::default(), |_| {}).unwrap();
    println!("noisy: {noisy:?}");
    assert!(noisy.vertex_mean_mm_worst <= 5.0, "{noisy:?}");
}
