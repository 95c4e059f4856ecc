//! The pose models' own runtime: an ONNX graph of a small op set (Conv, Add,
//! Clip, Pad, MaxPool, Resize, DepthToSpace, Sigmoid, Transpose, Reshape,
//! Concat, Cast) compiled once for a fixed input shape and run on the NHWC
//! kernels in [`ops`]. Activations keep the channels-last layout the models'
//! inputs and outputs have, so the converter's NHWC <-> NCHW transposes cost
//! nothing; `Clip` after `Conv` / `Add` is fused into them.
//!
//! Anything outside that op set, or a file that does not decode, is an error
//! naming what is unsupported: model files are untrusted input.

mod compile;
mod nodes;
mod ops;
mod proto;
#[cfg(test)]
mod tract_check;

pub(crate) use compile::{compile, CompileError};

use ops::{Buffers, Clamp, Conv};

/// Logical shape of a value. `Act` is ONNX's `[1, c, h, w]` stored channels-last
/// (`h x w x c`); `Flat` is any other tensor, stored row-major as ONNX orders it.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum Shape {
    Act { c: usize, h: usize, w: usize },
    Flat(Vec<usize>),
}

impl Shape {
    pub(crate) fn len(&self) -> usize {
        match self {
            Shape::Act { c, h, w } => c * h * w,
            Shape::Flat(d) => d.iter().product(),
        }
    }

    /// The ONNX dimensions.
    pub(crate) fn dims(&self) -> Vec<usize> {
        match self {
            Shape::Act { c, h, w } => vec![1, *c, *h, *w],
            Shape::Flat(d) => d.clone(),
        }
    }

    /// `(h, w, c)` of an activation.
    fn hwc(&self) -> (usize, usize, usize) {
        match self {
            Shape::Act { c, h, w } => (*h, *w, *c),
            Shape::Flat(_) => (1, 1, self.len()),
        }
    }

    /// Floats per output row (the unit the kernels parallelise over).
    fn row(&self) -> usize {
        match self {
            Shape::Act { c, w, .. } => c * w,
            Shape::Flat(d) => d.last().copied().unwrap_or(1),
        }
    }
}

#[derive(Clone, Debug)]
enum Op {
    /// Reinterprets the buffer (layout-only transposes, Reshape, Identity).
    Relabel,
    Conv(Box<Conv>),
    Add(Option<Clamp>),
    Clip(Clamp),
    Sigmoid,
    Pad {
        before: [usize; 3],
        after: [usize; 3],
        value: f32,
    },
    MaxPool {
        k: usize,
        s: usize,
    },
    Resize {
        oh: usize,
        ow: usize,
    },
    DepthToSpace(usize),
    /// Concatenation along an axis: `outer` blocks, each input giving its
    /// `inner[i]` floats per block.
    Concat {
        outer: usize,
        inner: Vec<usize>,
    },
    /// An activation that leaves the graph: channels-last to ONNX's NCHW order.
    ToNchw,
}

#[derive(Clone, Debug)]
struct Step {
    op: Op,
    inputs: Vec<usize>,
    output: usize,
}

/// A compiled graph for one input shape.
#[derive(Clone, Debug)]
pub(crate) struct Graph {
    steps: Vec<Step>,
    /// Value 0 is the graph input.
    shapes: Vec<Shape>,
    input_len: usize,
    /// Graph outputs: value, ONNX dimensions.
    outputs: Vec<(usize, Vec<usize>)>,
    /// The outputs' names in the file, same order.
    output_names: Vec<String>,
    /// Per step, the values no later step reads (dropped after it).
    dead_after: Vec<Vec<usize>>,
}

impl Graph {
    /// Element counts of the outputs, in the file's order.
    pub(crate) fn output_sizes(&self) -> Vec<usize> {
        self.outputs
            .iter()
            .map(|(_, d)| d.iter().product())
            .collect()
    }

    /// Names of the outputs, in the file's order.
    pub(crate) fn output_names(&self) -> &[String] {
        &self.output_names
    }

    /// Runs on `input` (the declared input's element count, row-major); returns
    /// every output, in the file's order.
    pub(crate) fn run(&self, input: &[f32], threads: usize) -> Result<Vec<Vec<f32>>, String> {
        if input.len() != self.input_len {
            return Err(format!(
                "input has {} values, the graph takes {}",
                input.len(),
                self.input_len
            ));
        }
        let mut vals: Vec<Option<Vec<f32>>> = vec![None; self.shapes.len()];
        let mut bufs = Buffers::default();
        vals[0] = Some(input.to_vec());
        for (i, step) in self.steps.iter().enumerate() {
            let out = self.eval(step, &mut vals, &self.dead_after[i], threads, &mut bufs)?;
            vals[step.output] = Some(out);
            for &v in &self.dead_after[i] {
                if let Some(b) = vals[v].take() {
                    bufs.give(b);
                }
            }
        }
        // Moved out, except where the file lists one value as several outputs.
        (0..self.outputs.len())
            .map(|i| {
                let v = self.outputs[i].0;
                let again = self.outputs[i + 1..].iter().any(|(o, _)| *o == v);
                let value = if again {
                    vals[v].clone()
                } else {
                    vals[v].take()
                };
                value.ok_or_else(|| format!("output value {v} was never computed"))
            })
            .collect()
    }

    fn eval(
        &self,
        step: &Step,
        vals: &mut [Option<Vec<f32>>],
        dead: &[usize],
        threads: usize,
        bufs: &mut Buffers,
    ) -> Result<Vec<f32>, String> {
        let shape = &self.shapes[step.inputs[0]];
        let take_first = |vals: &mut [Option<Vec<f32>>]| take_or_clone(vals, step, dead);
        Ok(match &step.op {
            Op::Relabel => take_first(vals)?,
            Op::Conv(c) => c.forward(read(vals, step.inputs[0])?, threads, bufs),
            Op::Add(clamp) => {
                let mut a = take_first(vals)?;
                let b = read(vals, step.inputs[1])?;
                ops::add_into(&mut a, b, *clamp, shape.row(), threads);
                a
            }
            Op::Clip(clamp) => {
                let mut a = take_first(vals)?;
                ops::clamp_into(&mut a, *clamp, shape.row(), threads);
                a
            }
            Op::Sigmoid => {
                let mut a = take_first(vals)?;
                ops::sigmoid_into(&mut a);
                a
            }
            Op::Pad {
                before,
                after,
                value,
            } => ops::pad(
                read(vals, step.inputs[0])?,
                shape.hwc(),
                *before,
                *after,
                *value,
                threads,
                bufs,
            ),
            Op::MaxPool { k, s } => ops::max_pool(
                read(vals, step.inputs[0])?,
                shape.hwc(),
                *k,
                *s,
                threads,
                bufs,
            ),
            Op::Resize { oh, ow } => ops::resize_bilinear(
                read(vals, step.inputs[0])?,
                shape.hwc(),
                (*oh, *ow),
                threads,
                bufs,
            ),
            Op::DepthToSpace(b) => {
                ops::depth_to_space(read(vals, step.inputs[0])?, shape.hwc(), *b, bufs)
            }
            Op::Concat { outer, inner } => {
                let total: usize = inner.iter().sum();
                let mut out = Vec::with_capacity(outer * total);
                for o in 0..*outer {
                    for (k, &n) in inner.iter().enumerate() {
                        out.extend_from_slice(&read(vals, step.inputs[k])?[o * n..(o + 1) * n]);
                    }
                }
                out
            }
            Op::ToNchw => {
                let (h, w, c) = shape.hwc();
                let x = read(vals, step.inputs[0])?;
                let mut out = bufs.take(x.len());
                for p in 0..h * w {
                    for ch in 0..c {
                        out[ch * h * w + p] = x[p * c + ch];
                    }
                }
                out
            }
        })
    }
}

fn missing(v: usize) -> String {
    format!("value {v} read before it was computed")
}

fn read(vals: &[Option<Vec<f32>>], v: usize) -> Result<&Vec<f32>, String> {
    vals[v].as_ref().ok_or_else(|| missing(v))
}

/// A step's first input, moved out when the step is its last reader (so in-place
/// ops and relabelling do not copy), else cloned.
fn take_or_clone(
    vals: &mut [Option<Vec<f32>>],
    step: &Step,
    dead: &[usize],
) -> Result<Vec<f32>, String> {
    let v = step.inputs[0];
    if dead.contains(&v) && step.inputs[1..].iter().all(|&o| o != v) {
        vals[v].take().ok_or_else(|| missing(v))
    } else {
        vals[v].clone().ok_or_else(|| missing(v))
    }
}
