//! Times the memory-bound ops (max-pool, batch norm) on the network's training
//! shapes: `cargo run --release -p densebody-net --example ops_bench`.
use densebody_net::kernels::{bn, pool, Nhwc};
use std::time::Instant;

fn time(mut f: impl FnMut()) -> f64 {
    let mut best = f64::MAX;
    for _ in 0..10 {
        let t = Instant::now();
        f();
        best = best.min(t.elapsed().as_secs_f64());
    }
    best * 1e3
}

fn main() {
    let (n, h, w, c) = (16, 64, 64, 64);
    let dims = Nhwc { n, h, w, c };
    let x: Vec<f32> = (0..n * h * w * c)
        .map(|i| ((i * 7919) % 101) as f32 * 0.01 - 0.5)
        .collect();
    let mut y = vec![0f32; n * 32 * 32 * c];
    let mut idx = vec![0u32; y.len()];
    let t = time(|| {
        pool::maxpool_forward(
            &x,
            dims,
            pool::Window {
                k: 3,
                stride: 2,
                pad: 1,
            },
            &mut y,
            Some(&mut idx),
        )
    });
    println!("pool fwd+idx {h}x{w}x{c} n{n}: {t:.2} ms");
    let t = time(|| {
        pool::maxpool_forward(
            &x,
            dims,
            pool::Window {
                k: 3,
                stride: 2,
                pad: 1,
            },
            &mut y,
            None,
        )
    });
    println!("pool fwd     {h}x{w}x{c} n{n}: {t:.2} ms");
    for (h, c) in [(64, 64), (128, 16)] {
        let x: Vec<f32> = (0..n * h * h * c)
            .map(|i| ((i * 7919) % 101) as f32 * 0.01 - 0.5)
            .collect();
        let mut y = vec![0f32; x.len()];
        let mut gx = vec![0f32; x.len()];
        let g = vec![1f32; c];
        let b = vec![0f32; c];
        let (mut gg, mut gb) = (vec![0f32; c], vec![0f32; c]);
        let mut st = (vec![], vec![], vec![]);
        let t = time(|| st = bn::bn_train_forward(&x, &mut y, &g, &b, 1e-5, true));
        println!("bn fwd {h}x{h}x{c} n{n}: {t:.2} ms");
        let t = time(|| {
            let saved = bn::Saved {
                gamma: &g,
                mean: &st.0,
                invstd: &st.1,
            };
            let grads = bn::BnGrads {
                gx: &mut gx,
                ggamma: &mut gg,
                gbeta: &mut gb,
            };
            bn::bn_train_backward(&x, &y, &x, saved, true, grads)
        });
        println!("bn bwd {h}x{h}x{c} n{n}: {t:.2} ms");
    }
}
