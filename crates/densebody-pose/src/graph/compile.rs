//! ONNX model -> [`Graph`]: constants decoded (f16 weights widened once), shapes
//! inferred for the fixed input, weights repacked for the kernels, `Clip` fused
//! into the `Conv` / `Add` before it, and buffer lifetimes planned.

use super::nodes::Builder;
use super::ops::ConvKind;
use super::proto::{self, TensorProto};
use super::{Graph, Op, Shape, Step};
use std::collections::HashMap;

/// Why a model cannot be compiled.
#[derive(Debug, PartialEq)]
pub(crate) enum CompileError {
    /// Not a decodable ONNX model.
    Invalid(String),
    /// A valid model outside what this runtime runs (op, attribute, shape).
    Unsupported(String),
}

type Result<T> = std::result::Result<T, CompileError>;

pub(super) fn unsupported<T>(msg: impl Into<String>) -> Result<T> {
    Err(CompileError::Unsupported(msg.into()))
}

pub(super) fn invalid<T>(msg: impl Into<String>) -> Result<T> {
    Err(CompileError::Invalid(msg.into()))
}

#[derive(Clone, Debug)]
pub(super) enum Data {
    F32(Vec<f32>),
    I64(Vec<i64>),
}

#[derive(Clone, Debug)]
pub(super) struct Const {
    pub dims: Vec<usize>,
    pub data: Data,
}

impl Const {
    pub(super) fn f32s(&self) -> Vec<f32> {
        match &self.data {
            Data::F32(v) => v.clone(),
            Data::I64(v) => v.iter().map(|&x| x as f32).collect(),
        }
    }

    pub(super) fn i64s(&self) -> Vec<i64> {
        match &self.data {
            Data::F32(v) => v.iter().map(|&x| x as i64).collect(),
            Data::I64(v) => v.clone(),
        }
    }
}

/// Largest tensor the decoder accepts (elements), far above the models' largest
/// weight; a hostile file's dimensions must not size an allocation.
const MAX_ELEMENTS: usize = 1 << 28;

fn element_count(dims: &[i64], what: &str) -> Result<(Vec<usize>, usize)> {
    let mut n: usize = 1;
    let mut out = Vec::with_capacity(dims.len());
    for &d in dims {
        let Ok(d) = usize::try_from(d) else {
            return invalid(format!("{what}: negative dimension {d}"));
        };
        n = match n.checked_mul(d) {
            Some(n) if n <= MAX_ELEMENTS => n,
            _ => return invalid(format!("{what}: dimensions {dims:?} are too large")),
        };
        out.push(d);
    }
    Ok((out, n))
}

fn decode_tensor(t: &TensorProto) -> Result<Const> {
    let what = format!("tensor {:?}", t.name);
    if t.data_location == 1 {
        return unsupported(format!("{what}: external data is not read"));
    }
    let (dims, n) = element_count(&t.dims, &what)?;
    let raw = &t.raw_data;
    let width = match t.data_type {
        proto::FLOAT | proto::INT32 => 4,
        proto::INT64 => 8,
        proto::FLOAT16 => 2,
        other => return unsupported(format!("{what}: element type {other}")),
    };
    if !raw.is_empty() && raw.len() != n * width {
        return invalid(format!("{what}: {} data bytes for {n} elements", raw.len()));
    }
    let data = match t.data_type {
        proto::FLOAT if !raw.is_empty() => Data::F32(
            raw.chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect(),
        ),
        proto::FLOAT => Data::F32(t.float_data.clone()),
        proto::FLOAT16 if !raw.is_empty() => Data::F32(
            raw.chunks_exact(2)
                .map(|b| half::f16::from_le_bytes([b[0], b[1]]).to_f32())
                .collect(),
        ),
        // Non-raw f16 values sit in `int32_data`, one per entry.
        proto::FLOAT16 => Data::F32(
            t.int32_data
                .iter()
                .map(|&v| half::f16::from_bits(v as u16).to_f32())
                .collect(),
        ),
        proto::INT64 if !raw.is_empty() => Data::I64(
            raw.chunks_exact(8)
                .map(|b| i64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
                .collect(),
        ),
        proto::INT64 => Data::I64(t.int64_data.clone()),
        proto::INT32 if !raw.is_empty() => Data::I64(
            raw.chunks_exact(4)
                .map(|b| i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as i64)
                .collect(),
        ),
        _ => Data::I64(t.int32_data.iter().map(|&v| v as i64).collect()),
    };
    let len = match &data {
        Data::F32(v) => v.len(),
        Data::I64(v) => v.len(),
    };
    if len != n {
        return invalid(format!("{what}: {len} values for dimensions {dims:?}"));
    }
    Ok(Const { dims, data })
}

/// Why the declared input cannot take `want`, if it cannot (symbolic dimensions,
/// given as 0, fit anything).
fn input_mismatch(declared: &[i64], want: &[usize]) -> Option<String> {
    let fits = declared.is_empty()
        || declared.len() == want.len()
            && declared
                .iter()
                .zip(want)
                .all(|(&d, &w)| d <= 0 || d as usize == w);
    (!fits).then(|| format!("input is {declared:?} (0: any), expected {want:?} (NHWC)"))
}

/// Compiles an ONNX file's bytes for the input shape `input` (row-major dims).
pub(crate) fn compile(bytes: &[u8], input: &[usize]) -> Result<Graph> {
    let model =
        proto::decode_model(bytes).or_else(|e| invalid(format!("not an ONNX model: {e}")))?;
    let Some(graph) = model.graph else {
        return invalid("no graph in the file");
    };
    if let Some(op) = model
        .opset_import
        .iter()
        .find(|o| (o.domain.is_empty() || o.domain == "ai.onnx") && !(11..=21).contains(&o.version))
    {
        return unsupported(format!("opset {} (11 to 21 are run)", op.version));
    }
    let mut b = Builder {
        ids: HashMap::new(),
        shapes: Vec::new(),
        consts: HashMap::new(),
        steps: Vec::new(),
    };
    for t in &graph.initializer {
        let c = decode_tensor(t)?;
        b.consts.insert(t.name.clone(), c);
    }
    let inputs: Vec<_> = graph
        .input
        .iter()
        .filter(|i| !b.consts.contains_key(&i.name))
        .collect();
    let [inp] = inputs.as_slice() else {
        return unsupported(format!("{} inputs (one image expected)", inputs.len()));
    };
    let declared: Vec<i64> = inp
        .r#type
        .as_ref()
        .and_then(|t| t.tensor_type.as_ref())
        .and_then(|t| t.shape.as_ref())
        .map(|s| s.dim.iter().map(|d| d.dim_value).collect())
        .unwrap_or_default();
    if let Some(problem) = input_mismatch(&declared, input) {
        return unsupported(problem);
    }
    b.shapes.push(Shape::Flat(input.to_vec()));
    b.ids.insert(inp.name.clone(), 0);
    for node in &graph.node {
        b.node(node)?;
    }
    let mut outputs = Vec::with_capacity(graph.output.len());
    for o in &graph.output {
        let Some(&v) = b.ids.get(&o.name) else {
            return unsupported(format!(
                "output {:?} is not computed from the input",
                o.name
            ));
        };
        outputs.push(v);
    }
    let Builder { shapes, steps, .. } = b;
    let mut g = finish(shapes, steps, outputs, input);
    g.output_names = graph.output.iter().map(|o| o.name.clone()).collect();
    Ok(g)
}

/// Fuses clamps, converts image outputs to NCHW order and plans buffer lifetimes.
fn finish(mut shapes: Vec<Shape>, steps: Vec<Step>, outputs: Vec<usize>, input: &[usize]) -> Graph {
    let mut readers = vec![0usize; shapes.len()];
    for s in &steps {
        for &i in &s.inputs {
            readers[i] += 1;
        }
    }
    for &o in &outputs {
        readers[o] += 1;
    }
    // Clip whose input is a Conv / Add read by nothing else: fold it into that op.
    let mut producer: Vec<Option<usize>> = vec![None; shapes.len()];
    let mut fused: Vec<Step> = Vec::with_capacity(steps.len());
    for s in steps {
        if let Op::Clip(clamp) = s.op {
            let src = s.inputs[0];
            if readers[src] == 1 {
                if let Some(p) = producer[src] {
                    let target = &mut fused[p];
                    let slot = match &mut target.op {
                        Op::Conv(c) if c.clamp.is_none() => Some(&mut c.clamp),
                        Op::Add(c @ None) => Some(c),
                        _ => None,
                    };
                    if let Some(slot) = slot {
                        *slot = Some(clamp);
                        target.output = s.output;
                        producer[s.output] = Some(p);
                        continue;
                    }
                }
            }
        }
        producer[s.output] = Some(fused.len());
        fused.push(s);
    }
    let mut steps = fuse_padding(fused, &shapes, &readers);

    // Image outputs leave in ONNX's NCHW order.
    let outputs: Vec<(usize, Vec<usize>)> = outputs
        .into_iter()
        .map(|v| {
            let dims = shapes[v].dims();
            if matches!(shapes[v], Shape::Act { .. }) {
                let out = shapes.len();
                shapes.push(Shape::Flat(dims.clone()));
                steps.push(Step {
                    op: Op::ToNchw,
                    inputs: vec![v],
                    output: out,
                });
                (out, dims)
            } else {
                (v, dims)
            }
        })
        .collect();
    let mut last = vec![None; shapes.len()];
    for (i, s) in steps.iter().enumerate() {
        for &v in &s.inputs {
            last[v] = Some(i);
        }
    }
    let mut dead_after = vec![Vec::new(); steps.len()];
    for (v, l) in last.iter().enumerate() {
        if let Some(l) = l {
            if !outputs.iter().any(|(o, _)| *o == v) {
                dead_after[*l].push(v);
            }
        }
    }
    Graph {
        steps,
        shapes,
        input_len: input.iter().product(),
        outputs,
        output_names: Vec::new(),
        dead_after,
    }
}

/// A zero spatial `Pad` read only by a `Conv` becomes that convolution's padding
/// (the converter spells TensorFlow's asymmetric "SAME" padding that way).
fn fuse_padding(steps: Vec<Step>, shapes: &[Shape], readers: &[usize]) -> Vec<Step> {
    let mut producer: Vec<Option<usize>> = vec![None; shapes.len()];
    let mut out: Vec<Option<Step>> = Vec::with_capacity(steps.len());
    for mut s in steps {
        if let Op::Conv(conv) = &mut s.op {
            let src = s.inputs[0];
            if let Some(p) = producer[src].filter(|_| readers[src] == 1) {
                if let Some(Step {
                    op:
                        Op::Pad {
                            before,
                            after,
                            value,
                        },
                    inputs,
                    ..
                }) = &out[p]
                {
                    let spatial = !matches!(conv.kind, ConvKind::Pointwise);
                    if spatial && *value == 0.0 && before[0] == 0 && after[0] == 0 {
                        if let Shape::Act { h, w, .. } = shapes[inputs[0]] {
                            let g = &mut conv.geom;
                            g.pt += before[1];
                            g.pl += before[2];
                            g.h = h;
                            g.w = w;
                            s.inputs[0] = inputs[0];
                            out[p] = None;
                        }
                    }
                }
            }
        }
        producer[s.output] = Some(out.len());
        out.push(Some(s));
    }
    out.into_iter().flatten().collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn garbage_and_hostile_shapes_are_errors() {
        assert!(matches!(
            compile(b"\x08\x07garbage \xff\xff\xff", &[1, 8, 8, 3]),
            Err(CompileError::Invalid(_))
        ));
        assert!(matches!(
            compile(b"", &[1, 8, 8, 3]),
            Err(CompileError::Invalid(_))
        ));
        let huge = TensorProto {
            dims: vec![1 << 20, 1 << 20],
            data_type: proto::FLOAT,
            ..Default::default()
        };
        assert!(matches!(
            decode_tensor(&huge),
            Err(CompileError::Invalid(_))
        ));
        let short = TensorProto {
            dims: vec![4],
            data_type: proto::FLOAT,
            raw_data: vec![0; 12],
            ..Default::default()
        };
        assert!(matches!(
            decode_tensor(&short),
            Err(CompileError::Invalid(_))
        ));
    }

    /// Damaged copies of the shipped detector (bytes flipped, cut short) compile
    /// or fail with an error, and what compiles runs without a panic.
    #[test]
    fn damaged_models_fail_cleanly() {
        let Some(path) = crate::graph::tract_check::model(crate::DETECTOR_FILE) else {
            return;
        };
        let good = std::fs::read(&path).expect("read the detector");
        let side = crate::DETECTOR_INPUT;
        let input = vec![0.25f32; side * side * 3];
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let (mut compiled, mut refused) = (0, 0);
        for round in 0..60 {
            let mut bytes = good.clone();
            if round % 3 == 0 {
                bytes.truncate((next() as usize) % good.len());
            } else {
                // Flips in the first 64 KiB, where the graph structure and the
                // small tensors' headers are.
                for _ in 0..1 + round % 8 {
                    let i = (next() as usize) % good.len().min(65_536);
                    bytes[i] ^= 1 << (next() % 8);
                }
            }
            match compile(&bytes, &[1, side, side, 3]) {
                Ok(g) => {
                    compiled += 1;
                    let _ = g.run(&input, 1);
                }
                Err(_) => refused += 1,
            }
        }
        assert!(
            refused > 0,
            "no damaged copy was refused ({compiled} compiled)"
        );
    }

    #[test]
    fn declared_input_shape_is_checked() {
        assert_eq!(input_mismatch(&[1, 256, 256, 3], &[1, 256, 256, 3]), None);
        let problem = input_mismatch(&[1, 256, 256, 3], &[1, 224, 224, 3]).expect("mismatch");
        assert!(problem.contains("224"), "{problem}");
        assert_eq!(input_mismatch(&[0, 0, 0, 3], &[1, 8, 8, 3]), None);
    }
}
