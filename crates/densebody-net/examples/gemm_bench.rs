//! GEMM throughput of the backend on square and conv-shaped problems (2 threads).
//! `cargo run --release -p densebody-net --example gemm_bench`
use densebody_net::kernels::gemm::{gemm, Mat};
use std::time::Instant;

fn run(m: usize, n: usize, k: usize, par: bool) -> f64 {
    let a: Vec<f32> = (0..m * k).map(|i| (i % 7) as f32 * 0.1).collect();
    let b: Vec<f32> = (0..k * n).map(|i| (i % 5) as f32 * 0.1).collect();
    let mut c = vec![0f32; m * n];
    gemm(
        m,
        n,
        k,
        Mat::rows(&a, k),
        Mat::rows(&b, n),
        &mut c,
        n,
        false,
        par,
    );
    let reps = (2e10 / (2.0 * (m * n * k) as f64)).clamp(3.0, 200.0) as usize;
    let mut best = f64::MAX;
    for _ in 0..reps {
        let t = Instant::now();
        gemm(
            m,
            n,
            k,
            Mat::rows(&a, k),
            Mat::rows(&b, n),
            &mut c,
            n,
            false,
            par,
        );
        best = best.min(t.elapsed().as_secs_f64());
    }
    2.0 * (m * n * k) as f64 / best / 1e9
}

fn main() {
    for (m, n, k, par) in [
        (2048, 2048, 2048, true),
        (16384, 64, 576, true),
        (4096, 128, 1152, true),
        (1024, 256, 2304, true),
        (256, 512, 4608, true),
        (65536, 16, 288, true),
        (16384, 32, 576, true),
        (8192, 64, 147, true),
        (512, 64, 576, false),
        (256, 128, 1152, false),
        (1024, 16, 288, false),
    ] {
        println!(
            "m {m:6} n {n:4} k {k:5} par {par}: {:6.1} GFLOP/s",
            run(m, n, k, par)
        );
    }
}
