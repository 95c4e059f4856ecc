//! One inference network shared by several plain threads, as `batch` shares it
//! between its workers: every pass finishes (no deadlock between the network's
//! buffer lock and the pool's work stealing) and gives the single-caller output.

mod common;

use common::randn;
use densebody_net::{DenseBodyNet, NetConfig, Tensor};
use std::sync::{mpsc, Arc};
use std::time::Duration;

#[test]
fn concurrent_callers_all_finish_with_the_single_caller_output() {
    let net = Arc::new(
        DenseBodyNet::new(
            NetConfig {
                resolution: 64,
                ..Default::default()
            },
            3,
        )
        .unwrap(),
    );
    let inputs: Vec<Tensor> = (0..4).map(|seed| randn(1, 64, 64, 3, seed)).collect();
    let want: Vec<Vec<f32>> = inputs.iter().map(|x| net.infer(x).unwrap().data).collect();
    let (tx, rx) = mpsc::channel();
    // More callers than pool workers, each with several passes.
    for t in 0..6 {
        let (net, inputs, want, tx) = (net.clone(), inputs.clone(), want.clone(), tx.clone());
        std::thread::spawn(move || {
            for i in 0..8 {
                let k = (t + i) % inputs.len();
                let y = net.infer(&inputs[k]).unwrap();
                assert_eq!(y.data, want[k], "caller {t}, pass {i}");
            }
            tx.send(t).unwrap();
        });
    }
    drop(tx);
    let mut done = 0;
    while done < 6 {
        match rx.recv_timeout(Duration::from_secs(120)) {
            Ok(_) => done += 1,
            Err(mpsc::RecvTimeoutError::Timeout) => {
                panic!("{done} of 6 callers finished in 120 s: the passes deadlocked")
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                panic!("a caller panicked ({done} of 6 finished)")
            }
        }
    }
}
