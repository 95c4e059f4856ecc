//! Property tests: random and mutated bytes never make a loader panic.

mod common;

use common::synth::{smpl_arrays, uv_obj_text};
use common::{smpl_entries, smpl_pickle, write_npz, Flavour};
use densebody_body::smpl::{from_arrays, read_npz, read_pkl, SmplOptions};
use densebody_body::{asset, pickle, smpl_uv};
use proptest::prelude::*;
use std::sync::OnceLock;

struct Seeds {
    asset: Vec<u8>,
    npz: Vec<u8>,
    pkl: Vec<Vec<u8>>,
    obj: Vec<u8>,
    faces: Vec<[u32; 3]>,
}

fn seeds() -> &'static Seeds {
    static S: OnceLock<Seeds> = OnceLock::new();
    S.get_or_init(|| {
        let mut a = smpl_arrays(2);
        a.posedirs = None; // keep the seeds small so many cases run
        let m = from_arrays(&a, "fuzz", "<fuzz>", &SmplOptions::default()).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.npz");
        write_npz(&p, &smpl_entries(&a));
        Seeds {
            asset: asset::to_bytes(&m).unwrap(),
            npz: std::fs::read(&p).unwrap(),
            pkl: [
                Flavour::Py2,
                Flavour::Py3Proto2,
                Flavour::Py3Proto3,
                Flavour::Py3Proto4,
            ]
            .map(|f| smpl_pickle(&a, f))
            .to_vec(),
            obj: uv_obj_text(&a).into_bytes(),
            faces: m.faces.clone(),
        }
    })
}

/// Applies byte edits (position fraction, value) and an optional truncation.
fn mutate(seed: &[u8], edits: &[(f64, u8)], cut: Option<f64>) -> Vec<u8> {
    let mut b = seed.to_vec();
    for &(at, v) in edits {
        let i = ((at * b.len() as f64) as usize).min(b.len().saturating_sub(1));
        if let Some(x) = b.get_mut(i) {
            *x = v;
        }
    }
    if let Some(c) = cut {
        b.truncate((c * b.len() as f64) as usize);
    }
    b
}

fn edits() -> impl Strategy<Value = (Vec<(f64, u8)>, Option<f64>)> {
    (
        prop::collection::vec((0.0..1.0f64, any::<u8>()), 1..8),
        prop::option::of(0.0..1.0f64),
    )
}

fn npz_pipeline(b: &[u8]) {
    if let Ok(a) = read_npz(b, "fuzz.npz") {
        let _ = from_arrays(&a, "f", "fuzz.npz", &SmplOptions::default());
    }
}

fn pkl_pipeline(b: &[u8]) {
    if let Ok(a) = read_pkl(b, "fuzz.pkl") {
        let _ = from_arrays(&a, "f", "fuzz.pkl", &SmplOptions::default());
    }
}

proptest! {

    #[test]
    fn random_bytes_never_panic(b in prop::collection::vec(any::<u8>(), 0..512)) {
        let _ = asset::load_bytes(&b, "fuzz");
        npz_pipeline(&b);
        let _ = pickle::parse(&b, "fuzz");
        let mut with_proto = vec![0x80, 2];
        with_proto.extend(&b);
        let _ = pickle::parse(&with_proto, "fuzz");
        let _ = smpl_uv::uv_from_obj_bytes(&b, "fuzz", &seeds().faces, 144);
    }

    #[test]
    fn random_opcode_streams_never_panic(ops in prop::collection::vec(prop_oneof![
        3 => prop::sample::select(b"().0123NJKMUTCBXa]el}dsucibRbpqrghjt".to_vec()),
        1 => prop::sample::select(vec![0x81u8, 0x85, 0x86, 0x87, 0x88, 0x89, 0x8a, 0x8c, 0x8f, 0x90, 0x91, 0x92, 0x93, 0x94, 0x95]),
        1 => any::<u8>(),
    ], 0..300)) {
        let mut b = vec![0x80, 2];
        b.extend(&ops);
        if let Ok(p) = pickle::parse(&b, "fuzz") {
            let _ = p.array(&p.root);
            for k in p.keys(&p.root) {
                if let Some(v) = p.get(&p.root, &k) {
                    let _ = p.array(v);
                }
            }
        }
    }

    #[test]
    fn mutated_assets_never_panic((e, cut) in edits()) {
        let b = mutate(&seeds().asset, &e, cut);
        let _ = asset::load_bytes(&b, "fuzz");
        let _ = asset::pca_info(&b);
    }

    #[test]
    fn mutated_npz_never_panic((e, cut) in edits()) {
        npz_pipeline(&mutate(&seeds().npz, &e, cut));
    }

    #[test]
    fn mutated_pickles_never_panic((e, cut) in edits(), which in 0usize..4) {
        pkl_pipeline(&mutate(&seeds().pkl[which], &e, cut));
    }

    #[test]
    fn mutated_uv_obj_never_panics((e, cut) in edits()) {
        let b = mutate(&seeds().obj, &e, cut);
        let _ = smpl_uv::uv_from_obj_bytes(&b, "fuzz", &seeds().faces, 144);
    }
}

#[test]
fn unmutated_seeds_load() {
    let s = seeds();
    asset::load_bytes(&s.asset, "seed").unwrap();
    from_arrays(
        &read_npz(&s.npz, "seed").unwrap(),
        "f",
        "seed",
        &SmplOptions::default(),
    )
    .unwrap();
    for p in &s.pkl {
        from_arrays(
            &read_pkl(p, "seed").unwrap(),
            "f",
            "seed",
            &SmplOptions::default(),
        )
        .unwrap();
    }
    smpl_uv::uv_from_obj_bytes(&s.obj, "seed", &s.faces, 144).unwrap();
}
