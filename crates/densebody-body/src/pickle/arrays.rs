//! Arrays out of decoded pickles: numpy data decoding, chumpy unwrapping, scipy
//! sparse expansion.

use super::{Class, NdArray, Obj, Pickle, Res, Value, MAX_ELEMENTS, MAX_SPARSE_DENSE};

/// Decodes raw numpy data of type `code` (e.g. "f8", "<i4", "b1").
pub(super) fn decode(code: &str, little: bool, shape: Vec<usize>, raw: &[u8]) -> Res<NdArray> {
    let (order, code) = match code.as_bytes().first() {
        Some(b'<') => (Some(true), &code[1..]),
        Some(b'>') => (Some(false), &code[1..]),
        Some(b'|' | b'=') => (None, &code[1..]),
        _ => (None, code),
    };
    let little = order.unwrap_or(little);
    if code.starts_with('O') {
        return Err("numpy object arrays (dtype 'O') are not supported".into());
    }
    let size: usize = code
        .get(1..)
        .and_then(|s| s.parse().ok())
        .filter(|s| matches!(s, 1 | 2 | 4 | 8))
        .ok_or_else(|| format!("unsupported numpy dtype '{code}'"))?;
    let n = shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .filter(|&n| n <= MAX_ELEMENTS)
        .ok_or("numpy array is too large")?;
    if n.checked_mul(size) != Some(raw.len()) {
        return Err(format!(
            "numpy array data is {} bytes, shape {shape:?} of '{code}' needs {}",
            raw.len(),
            n.saturating_mul(size)
        ));
    }
    let kind = code.as_bytes()[0];
    let data = raw
        .chunks_exact(size)
        .map(|c| {
            let mut b = [0u8; 8];
            if little {
                b[..size].copy_from_slice(c);
            } else {
                for (d, s) in b[..size].iter_mut().zip(c.iter().rev()) {
                    *d = *s;
                }
            }
            let u = u64::from_le_bytes(b);
            Ok(match (kind, size) {
                (b'f', 8) => f64::from_bits(u),
                (b'f', 4) => f32::from_bits(u as u32) as f64,
                (b'f', 2) => half::f16::from_bits(u as u16).to_f64(),
                (b'i', s) => ((u << (64 - 8 * s)) as i64 >> (64 - 8 * s)) as f64,
                (b'u' | b'b', _) => u as f64,
                _ => return Err(format!("unsupported numpy dtype '{code}'")),
            })
        })
        .collect::<Res<Vec<f64>>>()?;
    Ok(NdArray { shape, data })
}

/// Reorders a Fortran-order array into C order.
pub(crate) fn fortran_to_c(a: NdArray) -> NdArray {
    let nd = a.shape.len();
    if nd < 2 {
        return a;
    }
    let mut out = vec![0.0; a.data.len()];
    let mut idx = vec![0usize; nd];
    for (c_pos, o) in out.iter_mut().enumerate() {
        // Fortran offset of the C-order multi-index.
        let mut rem = c_pos;
        for d in (0..nd).rev() {
            idx[d] = rem % a.shape[d];
            rem /= a.shape[d];
        }
        let mut f = 0;
        for d in (0..nd).rev() {
            f = f * a.shape[d] + idx[d];
        }
        *o = a.data[f];
    }
    NdArray {
        shape: a.shape,
        data: out,
    }
}

impl Pickle {
    fn obj(&self, v: &Value) -> Option<&Obj> {
        match v {
            Value::Obj(i) => self.arena.get(*i),
            _ => None,
        }
    }

    /// Looks `key` up in a dict value (keys may be text or Python 2 byte strings).
    pub fn get<'s>(&'s self, dict: &Value, key: &str) -> Option<&'s Value> {
        match self.obj(dict)? {
            Obj::Dict(items) => items
                .iter()
                .find(|(k, _)| text(k).is_some_and(|t| t == key))
                .map(|(_, v)| v),
            _ => None,
        }
    }

    /// The keys of a dict value that are text.
    pub fn keys(&self, dict: &Value) -> Vec<String> {
        match self.obj(dict) {
            Some(Obj::Dict(items)) => items.iter().filter_map(|(k, _)| text(k)).collect(),
            _ => vec![],
        }
    }

    /// The dense array held by `v`: a numpy array, a chumpy `Ch` wrapping one
    /// (state key `x`), or a scipy CSC/CSR matrix (expanded to dense).
    pub fn array(&self, v: &Value) -> Result<NdArray, String> {
        self.array_at(v, 0)
    }

    fn array_at(&self, v: &Value, depth: usize) -> Result<NdArray, String> {
        if depth > 4 {
            return Err("array is wrapped too deeply".into());
        }
        let mut cur = v.clone();
        for _ in 0..8 {
            match self.obj(&cur) {
                Some(Obj::Array(a)) => return Ok((**a).clone()),
                Some(Obj::Instance {
                    class: Class::Chumpy,
                    state: Some(s),
                }) => {
                    cur = self
                        .get(s, "x")
                        .ok_or("chumpy object has no 'x' array in its state")?
                        .clone();
                }
                Some(Obj::Instance {
                    class: c @ (Class::Csc | Class::Csr),
                    state: Some(s),
                }) => return self.sparse(s, *c, depth),
                Some(Obj::Instance { state: None, .. }) => return Err("object has no state".into()),
                Some(Obj::PendingArray) => return Err("numpy array was never filled in".into()),
                Some(Obj::List(_) | Obj::Tuple(_) | Obj::Dict(_)) => {
                    return Err("expected an array, found a Python container".into())
                }
                _ => return Err("expected an array".into()),
            }
        }
        Err("array is wrapped too deeply".into())
    }

    fn sparse(&self, s: &Value, class: Class, depth: usize) -> Result<NdArray, String> {
        let field = |k: &str| -> Result<NdArray, String> {
            self.array_at(
                self.get(s, k)
                    .ok_or_else(|| format!("sparse matrix has no '{k}'"))?,
                depth + 1,
            )
        };
        let shape = self
            .get(s, "_shape")
            .or_else(|| self.get(s, "shape"))
            .ok_or("sparse matrix has no shape")?;
        let dims: Vec<usize> = match self.obj(shape) {
            Some(Obj::Tuple(t)) => t
                .iter()
                .map(|x| match x {
                    Value::Int(n) if *n >= 0 => Ok(*n as usize),
                    _ => Err("bad sparse shape".to_string()),
                })
                .collect::<Result<_, _>>()?,
            _ => return Err("bad sparse shape".into()),
        };
        let [rows, cols] =
            <[usize; 2]>::try_from(dims).map_err(|_| "sparse matrix is not 2-D".to_string())?;
        let n = rows
            .checked_mul(cols)
            .filter(|&n| n <= MAX_SPARSE_DENSE)
            .ok_or("sparse matrix is too large")?;
        let (data, indices, indptr) = (
            field("data")?.data,
            field("indices")?.data,
            field("indptr")?.data,
        );
        let (outer, inner) = if class == Class::Csc {
            (cols, rows)
        } else {
            (rows, cols)
        };
        if indptr.len() != outer + 1 || indices.len() != data.len() {
            return Err("sparse matrix index arrays have inconsistent lengths".into());
        }
        let mut out = vec![0.0; n];
        for o in 0..outer {
            let (a, b) = (indptr[o], indptr[o + 1]);
            if !(a >= 0.0 && a <= b && b as usize <= data.len()) {
                return Err("sparse matrix indptr is out of range".into());
            }
            for e in a as usize..b as usize {
                let i = indices[e];
                if !(i >= 0.0 && (i as usize) < inner) {
                    return Err("sparse matrix index is out of range".into());
                }
                let (r, c) = if class == Class::Csc {
                    (i as usize, o)
                } else {
                    (o, i as usize)
                };
                out[r * cols + c] += data[e];
            }
        }
        Ok(NdArray {
            shape: vec![rows, cols],
            data: out,
        })
    }

    /// A text value (Python 3 str or Python 2 byte string decoded as latin1).
    pub fn text(&self, v: &Value) -> Option<String> {
        text(v)
    }
}

fn text(v: &Value) -> Option<String> {
    match v {
        Value::Str(s) => Some(s.to_string()),
        Value::Bytes(b) => Some(b.iter().map(|&c| c as char).collect()),
        _ => None,
    }
}
