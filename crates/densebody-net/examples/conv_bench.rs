//! Times single conv kernels (forward, and backward with `--bwd`) on the network's
//! shapes: `cargo run --release -p densebody-net --example conv_bench -- [--bwd] [FILTER]`
//! prints min ms and GFLOP/s (of the 3x3 conv as PyTorch counts it) per shape.
use densebody_net::kernels::conv::{
    conv_backward, conv_forward, ConvGeom, ConvGrads, ConvSpec, Epilogue, Workspace,
};
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let bwd = args.iter().any(|a| a == "--bwd");
    // --profile: also sum the kernels' own profile scopes per shape.
    let prof = args.iter().any(|a| a == "--profile");
    densebody_net::profile::enable(prof);
    let filter = args.iter().find(|a| !a.starts_with("--")).cloned();
    // (n, h, w, cin, cout, k, stride, pad, up)
    let shapes = [
        (1, 256, 256, 3, 64, 7, 2, 3, 1),
        (1, 64, 64, 64, 64, 3, 1, 1, 1),
        (1, 32, 32, 128, 128, 3, 1, 1, 1),
        (1, 16, 16, 256, 256, 3, 1, 1, 1),
        (1, 8, 8, 512, 512, 3, 1, 1, 1),
        (1, 8, 8, 512, 256, 3, 1, 1, 2),
        (1, 64, 64, 64, 32, 3, 1, 1, 2),
        (1, 128, 128, 32, 16, 3, 1, 1, 2),
        (1, 256, 256, 16, 3, 3, 1, 1, 1),
        (16, 32, 32, 64, 64, 3, 1, 1, 1),
        (16, 64, 64, 32, 16, 3, 1, 1, 2),
        (16, 128, 128, 16, 3, 3, 1, 1, 1),
    ];
    let mut ws = Workspace::new();
    for (n, h, w, cin, cout, k, s, p, up) in shapes {
        let spec = ConvSpec {
            cin,
            cout,
            k,
            stride: s,
            pad: p,
            up,
        };
        let g = ConvGeom::new(n, h, w, spec).expect("valid shape");
        let label = g.label();
        if filter.as_ref().is_some_and(|f| !label.contains(f.as_str())) {
            continue;
        }
        let x: Vec<f32> = (0..n * h * w * cin)
            .map(|i| (i % 13) as f32 * 0.1 - 0.6)
            .collect();
        let wt: Vec<f32> = (0..g.kdim() * cout)
            .map(|i| (i % 7) as f32 * 0.01)
            .collect();
        let mut y = vec![0f32; g.rows() * cout];
        let mut gw = vec![0f32; wt.len()];
        let mut gx = vec![0f32; x.len()];
        let ep = Epilogue::default();
        let mut best = f64::MAX;
        let reps = (4e9 / (2.0 * g.macs() as f64)).clamp(3.0, 50.0) as usize;
        for _ in 0..reps {
            let t = Instant::now();
            if bwd {
                let grads = ConvGrads {
                    gw: &mut gw,
                    gb: None,
                    gx: Some(&mut gx),
                };
                conv_backward(&g, &x, &wt, &y, grads, &mut ws);
            } else {
                conv_forward(&g, &x, &wt, &ep, &mut y, &mut ws);
            }
            best = best.min(t.elapsed().as_secs_f64());
        }
        let flop = if bwd { 4.0 } else { 2.0 } * g.macs() as f64;
        let mut parts: Vec<(String, f64, f64)> = Vec::new();
        for r in densebody_net::profile::take() {
            match parts.iter_mut().find(|p| p.0 == r.name) {
                Some(p) => {
                    p.1 += r.secs;
                    p.2 += r.flops
                }
                None => parts.push((r.name, r.secs, r.flops)),
            }
        }
        for (name, secs, fl) in parts {
            println!(
                "    {name:50} {:8.3} ms/rep {:7.1} GFLOP/s",
                secs / reps as f64 * 1e3,
                fl / secs.max(1e-12) / 1e9
            );
        }
        println!(
            "{} {label:40} {:8.3} ms {:7.1} GFLOP/s",
            if bwd { "bwd" } else { "fwd" },
            best * 1e3,
            flop / best / 1e9
        );
    }
}
