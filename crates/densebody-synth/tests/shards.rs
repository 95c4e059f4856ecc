//! Shards on disk: streaming write, read-back, validation by the safetensors crate.

use densebody_synth::shard::{DatasetIndex, ShardReader, ShardWriter};
use densebody_synth::*;
use std::sync::Arc;

fn setup() -> Arc<Synthesizer> {
    let model = Arc::new(testmodel::tube_man());
    let poses = PoseSources::procedural_only(&model).unwrap();
    let cfg = SynthConfig {
        resolution: 64,
        map_resolution: 32,
        ..SynthConfig::default()
    };
    Arc::new(Synthesizer::new(model, cfg, poses).unwrap())
}

fn index(s: &Synthesizer, count: u64) -> DatasetIndex {
    DatasetIndex {
        format: String::new(),
        model: s.model().name.clone(),
        uv_layout: s.mapper().layout_id().to_string(),
        seed: 3,
        split: Split::Train,
        count,
        resolution: s.config().resolution,
        map_resolution: s.config().map_resolution,
        joint_names: densebody_body::SMPL24_NAMES
            .iter()
            .map(|n| n.to_string())
            .collect(),
        config: s.config().clone(),
        clips: vec![],
        shards: vec![],
    }
}

#[test]
fn write_then_read_back() {
    let s = setup();
    let dir = tempfile::tempdir().unwrap();
    let mut w = ShardWriter::create(dir.path(), 2, index(&s, 5)).unwrap();
    let samples: Vec<Sample> = SampleStream::new(s.clone(), 3, Split::Train, 0, Some(5), 2)
        .map(|r| r.unwrap())
        .collect();
    for x in &samples {
        w.push(x).unwrap();
    }
    let idx = w.finish().unwrap();
    assert_eq!(idx.shards.len(), 3);
    assert_eq!(
        idx.shards.iter().map(|s| s.count).collect::<Vec<_>>(),
        [2, 2, 1]
    );
    let bytes = std::fs::read(dir.path().join("shard-00001/maps.safetensors")).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let t = st.tensor("maps").unwrap();
    assert_eq!(t.shape(), &[2, 32, 32, 3]);
    assert_eq!(t.dtype(), safetensors::Dtype::F16);
    let mut r = ShardReader::open(dir.path()).unwrap();
    assert_eq!(r.len(), 5);
    for (i, x) in samples.iter().enumerate() {
        let y = r.get(i as u64).unwrap();
        assert_eq!(y.image, x.image, "PNG is lossless");
        assert_eq!(y.meta, x.meta);
        for (a, b) in y.map.iter().zip(&x.map) {
            assert!(
                (a - b).abs() <= 2e-3 * b.abs().max(1.0),
                "f16 map value {a} vs {b}"
            );
        }
    }
    assert!(r.get(5).is_err());
    assert!(!dir.path().join("shard-00000.partial").exists());
}

#[test]
fn writer_and_reader_reject_bad_use_and_files() {
    let s = setup();
    let dir = tempfile::tempdir().unwrap();
    let mut w = ShardWriter::create(dir.path(), 4, index(&s, 3)).unwrap();
    let x1 = s.generate(3, Split::Train, 1).unwrap();
    assert!(w.push(&x1).is_err(), "out of order");
    w.push(&s.generate(3, Split::Train, 0).unwrap()).unwrap();
    assert!(w.finish().is_err(), "fewer samples than announced");
    assert!(ShardWriter::create(dir.path(), 0, index(&s, 3)).is_err());

    let bad = tempfile::tempdir().unwrap();
    let err = ShardReader::open(bad.path()).err().unwrap().to_string();
    assert!(err.contains("index.json"), "{err}");
    std::fs::write(bad.path().join("index.json"), "{\"format\": 1}").unwrap();
    let err = ShardReader::open(bad.path()).err().unwrap().to_string();
    assert!(
        err.contains("index.json") && err.contains("not a dataset index"),
        "{err}"
    );

    // A truncated maps file is reported with its path.
    let good = tempfile::tempdir().unwrap();
    let mut w = ShardWriter::create(good.path(), 4, index(&s, 1)).unwrap();
    w.push(&s.generate(3, Split::Train, 0).unwrap()).unwrap();
    w.finish().unwrap();
    let maps = good.path().join("shard-00000/maps.safetensors");
    let b = std::fs::read(&maps).unwrap();
    std::fs::write(&maps, &b[..b.len() - 10]).unwrap();
    let err = ShardReader::open(good.path())
        .unwrap()
        .get(0)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("maps.safetensors"), "{err}");
}
