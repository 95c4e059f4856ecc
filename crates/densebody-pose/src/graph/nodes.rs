//! ONNX nodes -> compiled steps: each supported op checked against what the
//! kernels run, its output shape inferred, convolution weights repacked.

use super::compile::{invalid, unsupported, CompileError, Const, Data};
use super::ops::{Clamp, Conv, ConvGeom, ConvKind, FEW_OUT};
use super::proto::{self, AttributeProto, NodeProto};
use super::{Op, Shape, Step};
use std::collections::HashMap;

type Result<T> = std::result::Result<T, CompileError>;

/// Largest activation (values) a model may ask for: 16x the landmark model's
/// largest (256 x 256 x 24 after its stem would be 1.5 M).
const MAX_ACTIVATION: usize = 1 << 26;

fn attr<'a>(node: &'a NodeProto, name: &str) -> Option<&'a AttributeProto> {
    node.attribute.iter().find(|a| a.name == name)
}

fn attr_ints(node: &NodeProto, name: &str) -> Option<Vec<i64>> {
    attr(node, name).map(|a| a.ints.clone())
}

fn attr_int(node: &NodeProto, name: &str, default: i64) -> i64 {
    attr(node, name).map_or(default, |a| a.i)
}

fn attr_str(node: &NodeProto, name: &str) -> Option<String> {
    attr(node, name).map(|a| String::from_utf8_lossy(&a.s).into_owned())
}

fn to_usizes(v: &[i64], what: &str) -> Result<Vec<usize>> {
    v.iter()
        .map(|&x| usize::try_from(x).or_else(|_| unsupported(format!("{what}: {v:?}"))))
        .collect()
}

pub(super) struct Builder {
    pub ids: HashMap<String, usize>,
    pub shapes: Vec<Shape>,
    pub consts: HashMap<String, Const>,
    pub steps: Vec<Step>,
}

impl Builder {
    fn value(&self, node: &NodeProto, k: usize) -> Result<usize> {
        let name = node.input.get(k).filter(|n| !n.is_empty());
        let Some(name) = name else {
            return invalid(format!(
                "{} {:?}: input {k} missing",
                node.op_type, node.name
            ));
        };
        match self.ids.get(name) {
            Some(&v) => Ok(v),
            None if self.consts.contains_key(name) => unsupported(format!(
                "{} {:?}: a constant as data input {k}",
                node.op_type, node.name
            )),
            None => invalid(format!(
                "{} {:?}: input {name:?} is computed nowhere before it",
                node.op_type, node.name
            )),
        }
    }

    fn constant(&self, node: &NodeProto, k: usize) -> Result<Option<&Const>> {
        match node.input.get(k).filter(|n| !n.is_empty()) {
            None => Ok(None),
            Some(name) => match self.consts.get(name) {
                Some(c) => Ok(Some(c)),
                None => unsupported(format!(
                    "{} {:?}: input {k} ({name:?}) must be a constant",
                    node.op_type, node.name
                )),
            },
        }
    }

    fn output_name(node: &NodeProto) -> Result<&str> {
        match node.output.as_slice() {
            [one] if !one.is_empty() => Ok(one),
            _ => unsupported(format!(
                "{} {:?}: {} outputs (one expected)",
                node.op_type,
                node.name,
                node.output.len()
            )),
        }
    }

    fn push(&mut self, node: &NodeProto, op: Op, inputs: Vec<usize>, shape: Shape) -> Result<()> {
        let name = Self::output_name(node)?.to_string();
        // Shapes come from the file: one that would need an absurd buffer is
        // refused here, before anything is allocated for it.
        let dims = shape.dims();
        let size = dims.iter().try_fold(1usize, |n, &d| n.checked_mul(d));
        if size.is_none_or(|n| n > MAX_ACTIVATION) {
            return unsupported(format!(
                "{} {:?}: output {dims:?} is larger than {MAX_ACTIVATION} values",
                node.op_type, node.name
            ));
        }
        let output = self.shapes.len();
        self.shapes.push(shape);
        self.ids.insert(name, output);
        self.steps.push(Step { op, inputs, output });
        Ok(())
    }

    fn act(&self, v: usize, node: &NodeProto) -> Result<(usize, usize, usize)> {
        match &self.shapes[v] {
            Shape::Act { c, h, w } if *c > 0 && *h > 0 && *w > 0 => Ok((*h, *w, *c)),
            s => unsupported(format!(
                "{} {:?}: input of shape {:?} (a non-empty NCHW image expected)",
                node.op_type,
                node.name,
                s.dims()
            )),
        }
    }

    pub(super) fn node(&mut self, node: &NodeProto) -> Result<()> {
        if !node.domain.is_empty() && node.domain != "ai.onnx" {
            return unsupported(format!("op domain {:?}", node.domain));
        }
        let op = node.op_type.as_str();
        match op {
            "Cast" => {
                let to = attr_int(node, "to", 0);
                let name = Self::output_name(node)?.to_string();
                if let Some(c) = node.input.first().and_then(|n| self.consts.get(n)) {
                    let data = match to as i32 {
                        proto::FLOAT | proto::FLOAT16 => Data::F32(c.f32s()),
                        proto::INT64 | proto::INT32 => Data::I64(c.i64s()),
                        t => return unsupported(format!("Cast {:?} to type {t}", node.name)),
                    };
                    let c = Const {
                        dims: c.dims.clone(),
                        data,
                    };
                    self.consts.insert(name, c);
                    return Ok(());
                }
                if to as i32 != proto::FLOAT {
                    return unsupported(format!(
                        "Cast {:?} of a computed value to type {to}",
                        node.name
                    ));
                }
                let v = self.value(node, 0)?;
                self.ids.insert(name, v);
                Ok(())
            }
            "Identity" => {
                let v = self.value(node, 0)?;
                let name = Self::output_name(node)?.to_string();
                self.ids.insert(name, v);
                Ok(())
            }
            "Transpose" => {
                let v = self.value(node, 0)?;
                let perm = attr_ints(node, "perm").unwrap_or_default();
                let shape = match (&self.shapes[v], perm.as_slice()) {
                    (Shape::Flat(d), [0, 3, 1, 2]) if d.len() == 4 && d[0] == 1 => Shape::Act {
                        c: d[3],
                        h: d[1],
                        w: d[2],
                    },
                    (Shape::Act { c, h, w }, [0, 2, 3, 1]) => Shape::Flat(vec![1, *h, *w, *c]),
                    (s, p) => {
                        return unsupported(format!(
                            "Transpose {:?}: perm {p:?} of shape {:?} (only NHWC <-> NCHW)",
                            node.name,
                            s.dims()
                        ))
                    }
                };
                self.push(node, Op::Relabel, vec![v], shape)
            }
            "Reshape" => {
                let v = self.value(node, 0)?;
                let Some(target) = self.constant(node, 1)? else {
                    return invalid(format!("Reshape {:?} without a shape", node.name));
                };
                let src = self.shapes[v].clone();
                // Channels-last data is in ONNX order only when one of c, h*w is 1.
                if let Shape::Act { c, h, w } = src {
                    if c != 1 && h * w != 1 {
                        return unsupported(format!("Reshape {:?} of an NCHW image", node.name));
                    }
                }
                let dims = src.dims();
                let mut out: Vec<i64> = target.i64s();
                for (i, d) in out.iter_mut().enumerate() {
                    if *d == 0 {
                        *d = dims.get(i).map_or(0, |&x| x as i64);
                    }
                }
                let known: i64 = out.iter().filter(|&&d| d != -1).product();
                let holes = out.iter().filter(|&&d| d == -1).count();
                let total = src.len() as i64;
                if holes > 1 || (holes == 1 && (known == 0 || total % known != 0)) {
                    return unsupported(format!("Reshape {:?} to {out:?}", node.name));
                }
                for d in out.iter_mut() {
                    if *d == -1 {
                        *d = total / known;
                    }
                }
                let out = to_usizes(&out, &format!("Reshape {:?}", node.name))?;
                if out.iter().product::<usize>() != src.len() {
                    return unsupported(format!("Reshape {:?}: {dims:?} to {out:?}", node.name));
                }
                self.push(node, Op::Relabel, vec![v], Shape::Flat(out))
            }
            "Conv" => self.conv(node),
            "Clip" => {
                let v = self.value(node, 0)?;
                let scalar = |c: Option<&Const>, default: f32| match c {
                    Some(c) => c.f32s().first().copied().unwrap_or(default),
                    None => default,
                };
                let (lo, hi) = if node.input.len() > 1 {
                    (
                        scalar(self.constant(node, 1)?, f32::NEG_INFINITY),
                        scalar(self.constant(node, 2)?, f32::INFINITY),
                    )
                } else {
                    (
                        attr(node, "min").map_or(f32::NEG_INFINITY, |a| a.f),
                        attr(node, "max").map_or(f32::INFINITY, |a| a.f),
                    )
                };
                let shape = self.shapes[v].clone();
                self.push(node, Op::Clip(Clamp { lo, hi }), vec![v], shape)
            }
            "Relu" => {
                let v = self.value(node, 0)?;
                let shape = self.shapes[v].clone();
                let clamp = Clamp {
                    lo: 0.0,
                    hi: f32::INFINITY,
                };
                self.push(node, Op::Clip(clamp), vec![v], shape)
            }
            "Sigmoid" => {
                let v = self.value(node, 0)?;
                let shape = self.shapes[v].clone();
                self.push(node, Op::Sigmoid, vec![v], shape)
            }
            "Add" => {
                let (a, b) = (self.value(node, 0)?, self.value(node, 1)?);
                if self.shapes[a] != self.shapes[b] {
                    return unsupported(format!(
                        "Add {:?}: shapes {:?} and {:?} (broadcasting)",
                        node.name,
                        self.shapes[a].dims(),
                        self.shapes[b].dims()
                    ));
                }
                let shape = self.shapes[a].clone();
                self.push(node, Op::Add(None), vec![a, b], shape)
            }
            "Pad" => {
                let v = self.value(node, 0)?;
                let (h, w, c) = self.act(v, node)?;
                let mode = attr_str(node, "mode").unwrap_or_else(|| "constant".into());
                let pads = match self.constant(node, 1)? {
                    Some(p) => p.i64s(),
                    None => attr_ints(node, "pads").unwrap_or_default(),
                };
                let value = match self.constant(node, 2)? {
                    Some(c) => c.f32s().first().copied().unwrap_or(0.0),
                    None => 0.0,
                };
                if mode != "constant" || pads.len() != 8 || pads[0] != 0 || pads[4] != 0 {
                    return unsupported(format!("Pad {:?}: mode {mode}, pads {pads:?}", node.name));
                }
                let p = to_usizes(&pads, &format!("Pad {:?} (negative pads)", node.name))?;
                let (before, after) = ([p[1], p[2], p[3]], [p[5], p[6], p[7]]);
                let shape = Shape::Act {
                    c: c + before[0] + after[0],
                    h: h + before[1] + after[1],
                    w: w + before[2] + after[2],
                };
                self.push(
                    node,
                    Op::Pad {
                        before,
                        after,
                        value,
                    },
                    vec![v],
                    shape,
                )
            }
            "MaxPool" => {
                let v = self.value(node, 0)?;
                let (h, w, c) = self.act(v, node)?;
                let k = attr_ints(node, "kernel_shape").unwrap_or_default();
                let s = attr_ints(node, "strides").unwrap_or_else(|| vec![1, 1]);
                let pads = attr_ints(node, "pads").unwrap_or_default();
                let square = k.len() == 2 && k[0] == k[1] && s.len() == 2 && s[0] == s[1];
                if !square
                    || k[0] < 1
                    || s[0] < 1
                    || pads.iter().any(|&p| p != 0)
                    || attr_int(node, "ceil_mode", 0) != 0
                    || attr_ints(node, "dilations").is_some_and(|d| d.iter().any(|&x| x != 1))
                    || (k[0] as usize) > h.min(w)
                {
                    return unsupported(format!(
                        "MaxPool {:?}: kernel {k:?}, strides {s:?}, pads {pads:?}",
                        node.name
                    ));
                }
                let (k, s) = (k[0] as usize, s[0] as usize);
                let shape = Shape::Act {
                    c,
                    h: (h - k) / s + 1,
                    w: (w - k) / s + 1,
                };
                self.push(node, Op::MaxPool { k, s }, vec![v], shape)
            }
            "Resize" => {
                let v = self.value(node, 0)?;
                let (h, w, c) = self.act(v, node)?;
                let mode = attr_str(node, "mode").unwrap_or_else(|| "nearest".into());
                let coords = attr_str(node, "coordinate_transformation_mode")
                    .unwrap_or_else(|| "half_pixel".into());
                if mode != "linear" || coords != "half_pixel" {
                    return unsupported(format!(
                        "Resize {:?}: mode {mode}, coordinates {coords}",
                        node.name
                    ));
                }
                let (oh, ow) = if let Some(sizes) = self.constant(node, 3)? {
                    let s = sizes.i64s();
                    if s.len() != 4 || s[0] != 1 || s[1] != c as i64 || s[2] < 1 || s[3] < 1 {
                        return unsupported(format!("Resize {:?} to {s:?}", node.name));
                    }
                    (s[2] as usize, s[3] as usize)
                } else if let Some(scales) = self.constant(node, 2)? {
                    let s = scales.f32s();
                    let size = |n: usize, f: f32| (n as f32 * f).floor();
                    if s.len() != 4
                        || s[0] != 1.0
                        || s[1] != 1.0
                        || !(size(h, s[2]) >= 1.0 && size(w, s[3]) >= 1.0)
                        || s[2] > 64.0
                        || s[3] > 64.0
                    {
                        return unsupported(format!("Resize {:?} by {s:?}", node.name));
                    }
                    (size(h, s[2]) as usize, size(w, s[3]) as usize)
                } else {
                    return invalid(format!("Resize {:?} without scales or sizes", node.name));
                };
                self.push(
                    node,
                    Op::Resize { oh, ow },
                    vec![v],
                    Shape::Act { c, h: oh, w: ow },
                )
            }
            "DepthToSpace" => {
                let v = self.value(node, 0)?;
                let (h, w, c) = self.act(v, node)?;
                let b = attr_int(node, "blocksize", 0);
                let mode = attr_str(node, "mode").unwrap_or_else(|| "DCR".into());
                if !(1..=16).contains(&b) || mode != "DCR" || c % (b * b) as usize != 0 {
                    return unsupported(format!(
                        "DepthToSpace {:?}: blocksize {b}, mode {mode}, {c} channels",
                        node.name
                    ));
                }
                let b = b as usize;
                let shape = Shape::Act {
                    c: c / (b * b),
                    h: h * b,
                    w: w * b,
                };
                self.push(node, Op::DepthToSpace(b), vec![v], shape)
            }
            "Concat" => {
                let inputs: Vec<usize> = (0..node.input.len())
                    .map(|k| self.value(node, k))
                    .collect::<Result<_>>()?;
                let dims: Vec<Vec<usize>> = inputs
                    .iter()
                    .map(|&v| match &self.shapes[v] {
                        Shape::Flat(d) => Ok(d.clone()),
                        s => unsupported(format!(
                            "Concat {:?} of an NCHW image {:?}",
                            node.name,
                            s.dims()
                        )),
                    })
                    .collect::<Result<_>>()?;
                let Some(first) = dims.first() else {
                    return invalid(format!("Concat {:?} without inputs", node.name));
                };
                let rank = first.len() as i64;
                let axis = attr_int(node, "axis", 0);
                let axis = if axis < 0 { axis + rank } else { axis };
                if axis < 0 || axis >= rank {
                    return invalid(format!(
                        "Concat {:?}: axis {axis} of rank {rank}",
                        node.name
                    ));
                }
                let axis = axis as usize;
                let same = dims.iter().all(|d| {
                    d.len() == first.len()
                        && d.iter()
                            .zip(first)
                            .enumerate()
                            .all(|(i, (a, b))| i == axis || a == b)
                });
                if !same {
                    return unsupported(format!("Concat {:?}: shapes {dims:?}", node.name));
                }
                let outer: usize = first[..axis].iter().product();
                let inner: Vec<usize> = dims.iter().map(|d| d[axis..].iter().product()).collect();
                let mut out = first.clone();
                out[axis] = dims.iter().map(|d| d[axis]).sum();
                self.push(node, Op::Concat { outer, inner }, inputs, Shape::Flat(out))
            }
            other => unsupported(format!("op {other} (node {:?})", node.name)),
        }
    }

    fn conv(&mut self, node: &NodeProto) -> Result<()> {
        let name = format!("Conv {:?}", node.name);
        let v = self.value(node, 0)?;
        let (h, w, cin) = self.act(v, node)?;
        let Some(weight) = self.constant(node, 1)? else {
            return invalid(format!("{name} without weights"));
        };
        let wd = weight.dims.clone();
        let wv = weight.f32s();
        let bias = self.constant(node, 2)?.map(Const::f32s);
        let group = attr_int(node, "group", 1);
        let strides = attr_ints(node, "strides").unwrap_or_else(|| vec![1, 1]);
        let pads = attr_ints(node, "pads").unwrap_or_else(|| vec![0, 0, 0, 0]);
        let auto_pad = attr_str(node, "auto_pad").unwrap_or_else(|| "NOTSET".into());
        let dilated = attr_ints(node, "dilations").is_some_and(|d| d.iter().any(|&x| x != 1));
        if wd.len() != 4 || strides.len() != 2 || pads.len() != 4 || dilated || auto_pad != "NOTSET"
        {
            return unsupported(format!(
                "{name}: weights {wd:?}, strides {strides:?}, pads {pads:?}, auto_pad {auto_pad}, dilated {dilated}"
            ));
        }
        let (cout, cig, kh, kw) = (wd[0], wd[1], wd[2], wd[3]);
        let depthwise = group as usize == cin && cig == 1 && cout == cin && group > 1;
        if !(depthwise || (group == 1 && cig == cin)) {
            return unsupported(format!(
                "{name}: group {group}, weights {wd:?}, {cin} input channels"
            ));
        }
        if bias.as_ref().is_some_and(|b| b.len() != cout) {
            return invalid(format!("{name}: bias length differs from {cout} outputs"));
        }
        let s = to_usizes(&strides, &name)?;
        let p = to_usizes(&pads, &name)?;
        let (pt, pl, pb, pr) = (p[0], p[1], p[2], p[3]);
        let fits = |len: usize, a: usize, b: usize, k: usize, s: usize| {
            (s >= 1 && k >= 1 && len + a + b >= k).then(|| (len + a + b - k) / s + 1)
        };
        let (Some(oh), Some(ow)) = (fits(h, pt, pb, kh, s[0]), fits(w, pl, pr, kw, s[1])) else {
            return unsupported(format!("{name}: kernel {kh}x{kw} strides {s:?} on {h}x{w}"));
        };
        if pt >= kh || pl >= kw {
            return unsupported(format!("{name}: padding {p:?} not smaller than the kernel"));
        }
        let geom = ConvGeom {
            h,
            w,
            cin,
            cout,
            kh,
            kw,
            sh: s[0],
            sw: s[1],
            pt,
            pl,
            oh,
            ow,
        };
        let taps = kh * kw;
        let (kind, weights) = if depthwise {
            let mut r = vec![0.0; taps * cin];
            for c in 0..cin {
                for t in 0..taps {
                    r[t * cin + c] = wv[c * taps + t];
                }
            }
            (ConvKind::Depthwise, r)
        } else {
            let mut r = vec![0.0; taps * cin * cout];
            for co in 0..cout {
                for ci in 0..cin {
                    for t in 0..taps {
                        r[(t * cin + ci) * cout + co] = wv[(co * cin + ci) * taps + t];
                    }
                }
            }
            let pointwise = taps == 1 && s == [1, 1] && p.iter().all(|&x| x == 0);
            if pointwise {
                (ConvKind::Pointwise, r)
            } else if cout <= FEW_OUT {
                // Back to [cout][tap][cin] for the direct kernel.
                let mut d = vec![0.0; r.len()];
                for co in 0..cout {
                    for t in 0..taps {
                        for ci in 0..cin {
                            d[(co * taps + t) * cin + ci] = r[(t * cin + ci) * cout + co];
                        }
                    }
                }
                (ConvKind::FewOut, d)
            } else {
                (ConvKind::General, r)
            }
        };
        let conv = Conv {
            geom,
            kind,
            weights,
            bias: bias.unwrap_or_else(|| vec![0.0; cout]),
            clamp: None,
        };
        self.push(
            node,
            Op::Conv(Box::new(conv)),
            vec![v],
            Shape::Act {
                c: cout,
                h: oh,
                w: ow,
            },
        )
    }
}
