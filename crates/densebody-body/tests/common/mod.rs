//! Test helpers: synthetic SMPL-format files written from scratch (.npz with npyz,
//! .pkl as hand-assembled pickle opcodes).
#![allow(dead_code)]

pub mod synth;

use densebody_body::pickle::NdArray;
use densebody_body::smpl::SmplArrays;
use npyz::WriterBuilder;
use std::io::Write;
use std::path::Path;

/// How to store an array in a test .npz.
#[derive(Clone, Copy, PartialEq)]
pub enum Store {
    F64,
    F32,
    I64,
    U32,
}

/// One array as .npy bytes.
pub fn npy_bytes(a: &NdArray, store: Store) -> Vec<u8> {
    let shape: Vec<u64> = a.shape.iter().map(|&d| d as u64).collect();
    let mut out = Vec::new();
    macro_rules! put {
        ($t:ty) => {{
            let mut w = npyz::WriteOptions::<$t>::new()
                .default_dtype()
                .shape(&shape)
                .writer(&mut out)
                .begin_nd()
                .unwrap();
            w.extend(a.data.iter().map(|&x| x as $t)).unwrap();
            w.finish().unwrap();
        }};
    }
    match store {
        Store::F64 => put!(f64),
        Store::F32 => put!(f32),
        Store::I64 => put!(i64),
        Store::U32 => put!(u32),
    }
    out
}

/// Writes `entries` as an .npz file, plus `raw` entries given as ready .npy bytes.
pub fn write_npz_raw(path: &Path, entries: &[(&str, &NdArray, Store)], raw: &[(&str, Vec<u8>)]) {
    let mut zw = npyz::zip::ZipWriter::new(std::fs::File::create(path).unwrap());
    let all = entries
        .iter()
        .map(|(n, a, s)| (n.to_string(), npy_bytes(a, *s)))
        .chain(raw.iter().map(|(n, b)| (n.to_string(), b.clone())));
    for (name, bytes) in all {
        zw.start_file(
            format!("{name}.npy"),
            npyz::zip::write::FileOptions::default(),
        )
        .unwrap();
        zw.write_all(&bytes).unwrap();
    }
    zw.finish().unwrap();
}

/// Writes `entries` as an .npz file.
pub fn write_npz(path: &Path, entries: &[(&str, &NdArray, Store)]) {
    write_npz_raw(path, entries, &[]);
}

/// A .npy file header (version 1.0) for `descr` and `shape`.
pub fn npy_header(descr: &str, shape: &[usize]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_s = if dims.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    let mut dict = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape_s}, }}");
    while (10 + dict.len() + 1) % 64 != 0 {
        dict.push(' ');
    }
    dict.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend((dict.len() as u16).to_le_bytes());
    out.extend(dict.as_bytes());
    out
}

/// The standard entries of a synthetic SMPL .npz (SMPL's own dtypes: f64, i64 kintree, u32 faces).
pub fn smpl_entries(a: &SmplArrays) -> Vec<(&'static str, &NdArray, Store)> {
    let mut e = vec![
        ("v_template", &a.v_template, Store::F64),
        ("shapedirs", &a.shapedirs, Store::F64),
        ("J_regressor", &a.j_regressor, Store::F64),
        ("weights", &a.weights, Store::F32),
        ("kintree_table", &a.kintree_table, Store::I64),
        ("f", &a.f, Store::U32),
    ];
    if let Some(pd) = &a.posedirs {
        e.push(("posedirs", pd, Store::F64));
    }
    e
}

/// Pickle protocol flavour of the writer.
#[derive(Clone, Copy, PartialEq, Debug)]
pub enum Flavour {
    /// Python 2 cPickle protocol 2: byte strings (SHORT_BINSTRING/BINSTRING) everywhere.
    Py2,
    /// Python 3 protocol 2: text keys, array bytes via `_codecs.encode(text, 'latin1')`.
    Py3Proto2,
    /// Python 3 protocol 3: BINBYTES.
    Py3Proto3,
    /// Python 3 protocol 4: FRAME, STACK_GLOBAL, MEMOIZE.
    Py3Proto4,
}

/// Assembles pickle opcodes the way CPython's pickler emits them.
pub struct Pkl {
    pub b: Vec<u8>,
    pub fl: Flavour,
    memo: u32,
}

impl Pkl {
    pub fn new(fl: Flavour) -> Self {
        let proto = match fl {
            Flavour::Py2 | Flavour::Py3Proto2 => 2,
            Flavour::Py3Proto3 => 3,
            Flavour::Py3Proto4 => 4,
        };
        Pkl {
            b: vec![0x80, proto],
            fl,
            memo: 0,
        }
    }
    pub fn op(&mut self, o: u8) -> &mut Self {
        self.b.push(o);
        self
    }
    pub fn memoize(&mut self) -> &mut Self {
        if self.fl == Flavour::Py3Proto4 {
            self.b.push(0x94);
        } else {
            self.b.push(b'q');
            self.b.push(self.memo as u8);
        }
        self.memo += 1;
        self
    }
    pub fn int(&mut self, n: i64) -> &mut Self {
        if (0..256).contains(&n) {
            self.b.extend([b'K', n as u8]);
        } else if (0..65536).contains(&n) {
            self.b.push(b'M');
            self.b.extend((n as u16).to_le_bytes());
        } else if i32::try_from(n).is_ok() {
            self.b.push(b'J');
            self.b.extend((n as i32).to_le_bytes());
        } else {
            self.b.extend([0x8a, 8]);
            self.b.extend(n.to_le_bytes());
        }
        self
    }
    /// A text string (str in Python 3, byte string in Python 2).
    pub fn text(&mut self, s: &str) -> &mut Self {
        if self.fl == Flavour::Py2 {
            self.b.extend([b'U', s.len() as u8]);
        } else if self.fl == Flavour::Py3Proto4 {
            self.b.extend([0x8c, s.len() as u8]);
        } else {
            self.b.push(b'X');
            self.b.extend((s.len() as u32).to_le_bytes());
        }
        self.b.extend(s.as_bytes());
        self.memoize()
    }
    pub fn global(&mut self, module: &str, name: &str) -> &mut Self {
        if self.fl == Flavour::Py3Proto4 {
            self.text(module);
            self.text(name);
            self.op(0x93);
        } else {
            self.b.push(b'c');
            self.b.extend(format!("{module}\n{name}\n").as_bytes());
        }
        self.memoize()
    }
    /// Raw bytes (numpy array data).
    pub fn bytes(&mut self, raw: &[u8]) -> &mut Self {
        match self.fl {
            Flavour::Py2 => {
                self.b.push(b'T');
                self.b.extend((raw.len() as u32).to_le_bytes());
                self.b.extend(raw);
            }
            Flavour::Py3Proto2 => {
                self.global("_codecs", "encode");
                let s: String = raw.iter().map(|&c| c as char).collect();
                self.text(&s);
                self.text("latin1");
                self.op(0x86).memoize().op(b'R');
            }
            _ => {
                self.b.push(b'B');
                self.b.extend((raw.len() as u32).to_le_bytes());
                self.b.extend(raw);
            }
        }
        self.memoize()
    }
    /// A numpy array via `_reconstruct` + `__setstate__`, float64 or int64.
    pub fn ndarray(&mut self, a: &NdArray, int: bool) -> &mut Self {
        self.global("numpy.core.multiarray", "_reconstruct");
        self.global("numpy", "ndarray");
        self.int(0).op(0x85).memoize();
        self.bytes(b"b");
        self.op(0x87).memoize().op(b'R').memoize();
        self.op(b'(').int(1).op(b'(');
        for &d in &a.shape {
            self.int(d as i64);
        }
        self.op(b't').memoize();
        self.global("numpy", "dtype");
        self.text(if int { "i8" } else { "f8" })
            .op(0x89)
            .op(0x88)
            .op(0x87)
            .memoize()
            .op(b'R')
            .memoize();
        self.op(b'(')
            .int(3)
            .text("<")
            .op(b'N')
            .op(b'N')
            .op(b'N')
            .int(-1)
            .int(-1)
            .int(0)
            .op(b't')
            .memoize()
            .op(b'b');
        self.op(0x89);
        let raw: Vec<u8> = if int {
            a.data
                .iter()
                .flat_map(|&x| (x as i64).to_le_bytes())
                .collect()
        } else {
            a.data.iter().flat_map(|&x| x.to_le_bytes()).collect()
        };
        self.bytes(&raw);
        self.op(b't').memoize().op(b'b')
    }
    /// A chumpy `Ch` wrapping an array (state dict with key 'x').
    pub fn chumpy(&mut self, a: &NdArray) -> &mut Self {
        self.global("chumpy.ch", "Ch");
        self.op(b')').op(0x81).memoize();
        self.op(b'}').memoize().op(b'(');
        self.text("x").ndarray(a, false);
        // chumpy's own state: a set (REDUCE of set([...]) before protocol 4), None, a dict.
        self.text("_dirty_vars");
        if self.fl == Flavour::Py3Proto4 {
            self.op(0x8f).memoize().op(b'(').text("x").op(0x90);
        } else {
            let m = if self.fl == Flavour::Py2 {
                "__builtin__"
            } else {
                "builtins"
            };
            self.global(m, "set")
                .op(b']')
                .memoize()
                .op(b'(')
                .text("x")
                .op(b'e')
                .op(0x85)
                .memoize()
                .op(b'R')
                .memoize();
        }
        self.text("_itr").op(b'N');
        self.text("_depends_on_deps").op(b'}').memoize();
        self.op(b'u').op(b'b')
    }
    /// A scipy CSC matrix of a dense row-major `a`, via copy_reg._reconstructor.
    pub fn csc(&mut self, a: &NdArray) -> &mut Self {
        let (rows, cols) = (a.shape[0], a.shape[1]);
        let (mut data, mut indices, mut indptr) = (vec![], vec![], vec![0.0]);
        for c in 0..cols {
            for r in 0..rows {
                let x = a.data[r * cols + c];
                if x != 0.0 {
                    data.push(x);
                    indices.push(r as f64);
                }
            }
            indptr.push(data.len() as f64);
        }
        let module = if self.fl == Flavour::Py2 {
            "copy_reg"
        } else {
            "copyreg"
        };
        self.global(module, "_reconstructor");
        self.op(b'(').global("scipy.sparse.csc", "csc_matrix");
        self.global(
            if self.fl == Flavour::Py2 {
                "__builtin__"
            } else {
                "builtins"
            },
            "object",
        );
        self.op(b'N').op(b't').memoize().op(b'R').memoize();
        self.op(b'}').memoize().op(b'(');
        self.text("_shape")
            .int(rows as i64)
            .int(cols as i64)
            .op(0x86)
            .memoize();
        self.text("maxprint").int(50);
        self.text("indices").ndarray(
            &NdArray {
                shape: vec![indices.len()],
                data: indices,
            },
            true,
        );
        self.text("indptr").ndarray(
            &NdArray {
                shape: vec![indptr.len()],
                data: indptr,
            },
            true,
        );
        self.text("format").text("csc");
        let n = data.len();
        self.text("data").ndarray(
            &NdArray {
                shape: vec![n],
                data,
            },
            false,
        );
        self.op(b'u').op(b'b')
    }
    pub fn finish(&mut self) -> Vec<u8> {
        self.b.push(b'.');
        if self.fl == Flavour::Py3Proto4 {
            // One FRAME around everything after the PROTO opcode.
            let body = self.b.split_off(2);
            self.b.push(0x95);
            self.b.extend((body.len() as u64).to_le_bytes());
            self.b.extend(body);
        }
        std::mem::take(&mut self.b)
    }
}

/// A synthetic SMPL .pkl in the layout of the official files: shapedirs as a chumpy
/// `Ch`, J_regressor a scipy CSC matrix, the rest numpy arrays, plus string entries.
pub fn smpl_pickle(a: &SmplArrays, fl: Flavour) -> Vec<u8> {
    let mut p = Pkl::new(fl);
    p.op(b'}').memoize().op(b'(');
    p.text("J_regressor_prior").csc(&a.j_regressor);
    p.text("f").ndarray(&a.f, true);
    p.text("J_regressor").csc(&a.j_regressor);
    p.text("kintree_table").ndarray(&a.kintree_table, true);
    p.text("weights").ndarray(&a.weights, false);
    p.text("bs_style").text("lbs");
    p.text("v_template").ndarray(&a.v_template, false);
    p.text("shapedirs").chumpy(&a.shapedirs);
    if let Some(pd) = &a.posedirs {
        p.text("posedirs").ndarray(pd, false);
    }
    p.text("bs_type").text("lrotmin");
    p.op(b'u');
    p.finish()
}
