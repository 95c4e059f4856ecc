//! A restricted pickle decoder for SMPL-family `.pkl` files (protocols 2-4, and the
//! protocol-0/1 opcodes Python 2 still emits).
//!
//! It never executes anything: GLOBAL/STACK_GLOBAL may only name the few numpy, scipy
//! and chumpy constructors SMPL files use, and those are emulated here. Any other
//! callable is refused with an error naming it, before anything is built.

use crate::error::BodyError;
use std::collections::HashMap;
use std::rc::Rc;

mod arrays;
use arrays::decode;
pub(crate) use arrays::fortran_to_c;

/// Largest array (elements) any SMPL loader builds: 2^26 (512 MiB as f64). SMPL-X's
/// posedirs, the largest known array, has 15.3 M.
pub const MAX_ELEMENTS: usize = 1 << 26;
/// Largest dense expansion of a sparse matrix (elements): 2^24. A sparse matrix costs
/// little in the file, so its dense size is capped separately (J_regressor: 165 k).
pub const MAX_SPARSE_DENSE: usize = 1 << 24;

/// A decoded value. Containers and objects live in the [`Pickle`] arena.
#[derive(Debug, Clone)]
pub enum Value {
    None,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(Rc<str>),
    /// Python 2 `str` and Python 3 `bytes`.
    Bytes(Rc<[u8]>),
    /// Index into the arena.
    Obj(usize),
}

/// The emulated callables and classes.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Global {
    Reconstruct,
    NdArray,
    Dtype,
    Scalar,
    CodecsEncode,
    CopyregReconstructor,
    Object,
    /// `set` / `frozenset` (chumpy keeps its `_dirty_vars` in a set): a list here.
    Set,
    Class(Class),
}

/// The classes whose instances may appear (state only, never constructed by code).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Class {
    /// `chumpy.ch.Ch`: the array is in state key `x`.
    Chumpy,
    /// `scipy.sparse` CSC matrix.
    Csc,
    /// `scipy.sparse` CSR matrix.
    Csr,
}

#[derive(Debug)]
enum Obj {
    List(Vec<Value>),
    Tuple(Vec<Value>),
    Dict(Vec<(Value, Value)>),
    Global(Global),
    Dtype { code: String, little: bool },
    PendingArray,
    Array(Rc<NdArray>),
    Instance { class: Class, state: Option<Value> },
}

/// A dense array in C order, values widened to f64 (ints up to 2^53 are exact).
#[derive(Debug, Clone, PartialEq)]
pub struct NdArray {
    pub shape: Vec<usize>,
    pub data: Vec<f64>,
}

/// A decoded pickle: the root value and the arena it points into.
#[derive(Debug)]
pub struct Pickle {
    arena: Vec<Obj>,
    pub root: Value,
}

fn resolve(module: &str, name: &str) -> Option<Global> {
    Some(match (module, name) {
        ("numpy.core.multiarray" | "numpy._core.multiarray", "_reconstruct") => Global::Reconstruct,
        ("numpy.core.multiarray" | "numpy._core.multiarray", "scalar") => Global::Scalar,
        ("numpy", "ndarray") => Global::NdArray,
        ("numpy", "dtype") => Global::Dtype,
        ("_codecs", "encode") => Global::CodecsEncode,
        ("copy_reg" | "copyreg", "_reconstructor") => Global::CopyregReconstructor,
        ("__builtin__" | "builtins", "object") => Global::Object,
        ("__builtin__" | "builtins", "set" | "frozenset") => Global::Set,
        ("chumpy.ch", "Ch") => Global::Class(Class::Chumpy),
        ("scipy.sparse.csc" | "scipy.sparse._csc", "csc_matrix") => Global::Class(Class::Csc),
        ("scipy.sparse.csr" | "scipy.sparse._csr", "csr_matrix") => Global::Class(Class::Csr),
        _ => return None,
    })
}

struct Parser<'a> {
    b: &'a [u8],
    pos: usize,
    stack: Vec<Value>,
    marks: Vec<usize>,
    memo: HashMap<u64, Value>,
    arena: Vec<Obj>,
}

type Res<T> = Result<T, String>;

impl<'a> Parser<'a> {
    fn take(&mut self, n: usize) -> Res<&'a [u8]> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.b.len())
            .ok_or("truncated pickle")?;
        let s = &self.b[self.pos..end];
        self.pos = end;
        Ok(s)
    }
    fn u8(&mut self) -> Res<u8> {
        Ok(self.take(1)?[0])
    }
    fn le(&mut self, n: usize) -> Res<u64> {
        Ok(self
            .take(n)?
            .iter()
            .rev()
            .fold(0u64, |a, &x| (a << 8) | x as u64))
    }
    fn len_of(&mut self, n: usize) -> Res<usize> {
        let l = self.le(n)?;
        usize::try_from(l)
            .ok()
            .filter(|&l| l <= self.b.len() - self.pos)
            .ok_or_else(|| "truncated pickle (length past the end)".to_string())
    }
    fn line(&mut self) -> Res<&'a str> {
        let rest = &self.b[self.pos..];
        let n = rest
            .iter()
            .position(|&c| c == b'\n')
            .ok_or("truncated pickle (unterminated line)")?;
        self.pos += n + 1;
        std::str::from_utf8(&rest[..n]).map_err(|_| "non-UTF-8 text in pickle".to_string())
    }
    fn pop(&mut self) -> Res<Value> {
        if self.marks.last().is_some_and(|&m| m >= self.stack.len()) {
            return Err("pickle stack underflow (popping past a mark)".into());
        }
        self.stack
            .pop()
            .ok_or_else(|| "pickle stack underflow".into())
    }
    fn top(&mut self) -> Res<&mut Value> {
        self.stack
            .last_mut()
            .ok_or_else(|| "pickle stack underflow".into())
    }
    fn pop_mark(&mut self) -> Res<Vec<Value>> {
        let m = self.marks.pop().ok_or("pickle has no mark to pop to")?;
        if m > self.stack.len() {
            return Err("corrupt pickle mark".into());
        }
        Ok(self.stack.split_off(m))
    }
    fn alloc(&mut self, o: Obj) -> Value {
        self.arena.push(o);
        Value::Obj(self.arena.len() - 1)
    }
    fn obj_mut(&mut self, v: &Value) -> Res<&mut Obj> {
        match v {
            Value::Obj(i) => self
                .arena
                .get_mut(*i)
                .ok_or_else(|| "corrupt object reference".into()),
            _ => Err("expected a container or object on the pickle stack".into()),
        }
    }
    fn global(&mut self, module: &str, name: &str) -> Res<Value> {
        match resolve(module, name) {
            Some(g) => Ok(self.alloc(Obj::Global(g))),
            None => Err(format!(
                "pickle refers to the callable `{module}.{name}`, which is not one of the numpy/scipy/chumpy \
                 array constructors this loader emulates; refusing to load it (nothing was executed)"
            )),
        }
    }
    fn global_of(&self, v: &Value) -> Option<Global> {
        match v {
            Value::Obj(i) => match self.arena.get(*i) {
                Some(Obj::Global(g)) => Some(*g),
                _ => None,
            },
            _ => None,
        }
    }
    fn tuple_items(&self, v: &Value) -> Res<Vec<Value>> {
        match v {
            Value::Obj(i) => match self.arena.get(*i) {
                Some(Obj::Tuple(t)) | Some(Obj::List(t)) => Ok(t.clone()),
                _ => Err("expected a tuple".into()),
            },
            _ => Err("expected a tuple".into()),
        }
    }

    /// Emulates calling a whitelisted global (REDUCE, NEWOBJ, INST, OBJ).
    fn call(&mut self, f: &Value, args: Vec<Value>, newobj: bool) -> Res<Value> {
        let g = self
            .global_of(f)
            .ok_or("pickle calls something that is not an allowed global")?;
        match (g, newobj) {
            (Global::Reconstruct, false) => Ok(self.alloc(Obj::PendingArray)),
            (Global::Dtype, false) => {
                let code = match args.first() {
                    Some(Value::Str(s)) => s.to_string(),
                    Some(Value::Bytes(b)) => b.iter().map(|&c| c as char).collect(),
                    _ => return Err("numpy.dtype called without a type code".into()),
                };
                Ok(self.alloc(Obj::Dtype { code, little: true }))
            }
            (Global::Scalar, false) => {
                let (dt, raw) = match (args.first(), args.get(1)) {
                    (Some(d), Some(Value::Bytes(b))) => (self.dtype(d)?, b.clone()),
                    _ => return Err("numpy scalar with unexpected arguments".into()),
                };
                let a = decode(&dt.0, dt.1, vec![], &raw)?;
                Ok(Value::Float(a.data.first().copied().unwrap_or(0.0)))
            }
            (Global::CodecsEncode, false) => match (args.first(), args.get(1)) {
                (Some(Value::Str(s)), Some(Value::Str(enc)))
                    if matches!(&**enc, "latin1" | "latin-1" | "iso-8859-1") =>
                {
                    let bytes: Res<Vec<u8>> = s
                        .chars()
                        .map(|c| u8::try_from(c as u32).map_err(|_| "non-latin1 text".into()))
                        .collect();
                    Ok(Value::Bytes(bytes?.into()))
                }
                _ => Err("_codecs.encode is only emulated for latin1 text".into()),
            },
            (Global::CopyregReconstructor, false) => match (
                args.first().and_then(|a| self.global_of(a)),
                args.get(1).and_then(|a| self.global_of(a)),
            ) {
                (Some(Global::Class(class)), Some(Global::Object)) => {
                    Ok(self.alloc(Obj::Instance { class, state: None }))
                }
                _ => Err(
                    "copy_reg._reconstructor is only emulated for chumpy/scipy classes over object"
                        .into(),
                ),
            },
            (Global::Set, false) => {
                let items = match args.first() {
                    Some(v) => self.tuple_items(v)?,
                    None => vec![],
                };
                Ok(self.alloc(Obj::List(items)))
            }
            (Global::Class(class), true) => Ok(self.alloc(Obj::Instance { class, state: None })),
            (g, _) => Err(format!(
                "pickle calls {g:?} in a way SMPL files never do; refusing"
            )),
        }
    }

    fn dtype(&self, v: &Value) -> Res<(String, bool)> {
        match v {
            Value::Obj(i) => match self.arena.get(*i) {
                Some(Obj::Dtype { code, little }) => Ok((code.clone(), *little)),
                _ => Err("expected a numpy dtype".into()),
            },
            _ => Err("expected a numpy dtype".into()),
        }
    }

    fn build(&mut self, target: &Value, state: Value) -> Res<()> {
        let idx = match target {
            Value::Obj(i) if *i < self.arena.len() => *i,
            _ => return Err("BUILD on a value that is not an object".into()),
        };
        match &self.arena[idx] {
            Obj::PendingArray => {
                let mut t = self.tuple_items(&state)?;
                if t.len() == 5 {
                    t.remove(0); // version
                }
                let [shape, dtype, fortran, raw] = <[Value; 4]>::try_from(t)
                    .map_err(|_| "numpy array state has the wrong length".to_string())?;
                let shape: Vec<usize> = self
                    .tuple_items(&shape)?
                    .iter()
                    .map(|x| match x {
                        Value::Int(n) if *n >= 0 => Ok(*n as usize),
                        _ => Err("bad numpy array shape".to_string()),
                    })
                    .collect::<Res<_>>()?;
                let (code, little) = self.dtype(&dtype)?;
                let raw = match raw {
                    Value::Bytes(b) => b,
                    Value::Str(s) => s.chars().map(|c| c as u32 as u8).collect::<Vec<u8>>().into(),
                    _ => return Err(format!("numpy array of dtype '{code}' holds Python objects; object arrays are not supported")),
                };
                let fortran = matches!(fortran, Value::Bool(true) | Value::Int(1));
                let mut a = decode(&code, little, shape, &raw)?;
                if fortran {
                    a = fortran_to_c(a);
                }
                self.arena[idx] = Obj::Array(Rc::new(a));
            }
            Obj::Dtype { .. } => {
                let t = self.tuple_items(&state)?;
                let little = !matches!(t.get(1), Some(Value::Str(s)) if &**s == ">");
                if let Obj::Dtype { little: l, .. } = &mut self.arena[idx] {
                    *l = little;
                }
            }
            Obj::Instance { .. } => {
                // (state, slotstate) tuples carry the dict first.
                let st = match self.arena.get(match &state {
                    Value::Obj(i) => *i,
                    _ => usize::MAX,
                }) {
                    Some(Obj::Tuple(t)) if t.len() == 2 => t[0].clone(),
                    _ => state,
                };
                if let Obj::Instance { state, .. } = &mut self.arena[idx] {
                    *state = Some(st);
                }
            }
            _ => return Err("BUILD on an object that has no settable state".into()),
        }
        Ok(())
    }

    fn run(&mut self) -> Res<Value> {
        loop {
            let op = self.u8()?;
            match op {
                0x80 => {
                    let p = self.u8()?;
                    if p > 5 {
                        return Err(format!("unsupported pickle protocol {p}"));
                    }
                }
                0x95 => {
                    self.take(8)?;
                }
                b'.' => return self.pop(),
                b'(' => self.marks.push(self.stack.len()),
                b'0' => {
                    self.pop()?;
                }
                b'1' => {
                    self.pop_mark()?;
                }
                b'2' => {
                    let v = self.top()?.clone();
                    self.stack.push(v);
                }
                b'N' => self.stack.push(Value::None),
                0x88 => self.stack.push(Value::Bool(true)),
                0x89 => self.stack.push(Value::Bool(false)),
                b'J' => {
                    let v = self.le(4)? as u32 as i32;
                    self.stack.push(Value::Int(v as i64))
                }
                b'K' => {
                    let v = self.u8()?;
                    self.stack.push(Value::Int(v as i64))
                }
                b'M' => {
                    let v = self.le(2)?;
                    self.stack.push(Value::Int(v as i64))
                }
                0x8a | 0x8b => {
                    let n = if op == 0x8a {
                        self.u8()? as usize
                    } else {
                        self.len_of(4)?
                    };
                    if n > 8 {
                        return Err("pickled integer wider than 64 bits".into());
                    }
                    let raw = self.take(n)?;
                    let mut v = raw.iter().rev().fold(0u64, |a, &x| (a << 8) | x as u64);
                    if n > 0 && n < 8 && raw[n - 1] & 0x80 != 0 {
                        v |= u64::MAX << (8 * n);
                    }
                    self.stack.push(Value::Int(v as i64))
                }
                b'I' => {
                    let v = match self.line()?.trim() {
                        "00" => Value::Bool(false),
                        "01" => Value::Bool(true),
                        s => Value::Int(s.parse().map_err(|_| format!("bad INT '{s}'"))?),
                    };
                    self.stack.push(v)
                }
                b'L' => {
                    let s = self.line()?.trim().trim_end_matches('L').to_string();
                    self.stack.push(Value::Int(
                        s.parse().map_err(|_| format!("bad LONG '{s}'"))?,
                    ))
                }
                b'F' => {
                    let s = self.line()?.trim().to_string();
                    self.stack.push(Value::Float(
                        s.parse().map_err(|_| format!("bad FLOAT '{s}'"))?,
                    ))
                }
                b'G' => {
                    let b = self.take(8)?;
                    let mut a = [0u8; 8];
                    a.copy_from_slice(b);
                    self.stack.push(Value::Float(f64::from_be_bytes(a)))
                }
                b'U' | b'T' | b'C' | b'B' | 0x8e | 0x96 => {
                    let n = match op {
                        b'U' | b'C' => self.u8()? as usize,
                        b'T' | b'B' => self.len_of(4)?,
                        _ => self.len_of(8)?,
                    };
                    let b = self.take(n)?;
                    self.stack.push(Value::Bytes(b.into()))
                }
                b'X' | 0x8c | 0x8d => {
                    let n = match op {
                        0x8c => self.u8()? as usize,
                        b'X' => self.len_of(4)?,
                        _ => self.len_of(8)?,
                    };
                    let b = self.take(n)?;
                    let s = std::str::from_utf8(b)
                        .map_err(|_| "invalid UTF-8 in pickled text".to_string())?;
                    self.stack.push(Value::Str(s.into()))
                }
                b')' => {
                    let v = self.alloc(Obj::Tuple(vec![]));
                    self.stack.push(v)
                }
                b't' => {
                    let items = self.pop_mark()?;
                    let v = self.alloc(Obj::Tuple(items));
                    self.stack.push(v)
                }
                0x85..=0x87 => {
                    let n = (op - 0x84) as usize;
                    let mut items = Vec::with_capacity(n);
                    for _ in 0..n {
                        items.push(self.pop()?);
                    }
                    items.reverse();
                    let v = self.alloc(Obj::Tuple(items));
                    self.stack.push(v)
                }
                b']' | 0x8f => {
                    let v = self.alloc(Obj::List(vec![]));
                    self.stack.push(v)
                }
                b'l' | 0x91 => {
                    let items = self.pop_mark()?;
                    let v = self.alloc(Obj::List(items));
                    self.stack.push(v)
                }
                b'}' => {
                    let v = self.alloc(Obj::Dict(vec![]));
                    self.stack.push(v)
                }
                b'd' => {
                    let items = self.pop_mark()?;
                    let v = self.alloc(Obj::Dict(pairs(items)?));
                    self.stack.push(v)
                }
                b'a' => {
                    let x = self.pop()?;
                    let l = self.top()?.clone();
                    match self.obj_mut(&l)? {
                        Obj::List(v) => v.push(x),
                        _ => return Err("APPEND to a non-list".into()),
                    }
                }
                b'e' | 0x90 => {
                    let items = self.pop_mark()?;
                    let l = self.top()?.clone();
                    match self.obj_mut(&l)? {
                        Obj::List(v) => v.extend(items),
                        _ => return Err("APPENDS to a non-list".into()),
                    }
                }
                b's' | b'u' => {
                    let items = if op == b's' {
                        let v = self.pop()?;
                        let k = self.pop()?;
                        vec![(k, v)]
                    } else {
                        let items = self.pop_mark()?;
                        pairs(items)?
                    };
                    let d = self.top()?.clone();
                    match self.obj_mut(&d)? {
                        Obj::Dict(v) => v.extend(items),
                        _ => return Err("SETITEM on a non-dict".into()),
                    }
                }
                b'c' | b'i' => {
                    let module = self.line()?.to_string();
                    let name = self.line()?.to_string();
                    let g = self.global(&module, &name)?;
                    if op == b'c' {
                        self.stack.push(g)
                    } else {
                        let args = self.pop_mark()?;
                        let v = self.call(&g, args, true)?;
                        self.stack.push(v)
                    }
                }
                0x93 => {
                    let name = self.pop()?;
                    let module = self.pop()?;
                    match (module, name) {
                        (Value::Str(m), Value::Str(n)) => {
                            let g = self.global(&m, &n)?;
                            self.stack.push(g)
                        }
                        _ => return Err("STACK_GLOBAL without module and name strings".into()),
                    }
                }
                b'R' | 0x81 => {
                    let args = self.pop()?;
                    let f = self.pop()?;
                    let args = self.tuple_items(&args)?;
                    let v = self.call(&f, args, op == 0x81)?;
                    self.stack.push(v)
                }
                0x92 => {
                    let _kwargs = self.pop()?;
                    let args = self.pop()?;
                    let f = self.pop()?;
                    let args = self.tuple_items(&args)?;
                    let v = self.call(&f, args, true)?;
                    self.stack.push(v)
                }
                b'o' => {
                    let mut items = self.pop_mark()?;
                    if items.is_empty() {
                        return Err("OBJ without a class".into());
                    }
                    let f = items.remove(0);
                    let v = self.call(&f, items, true)?;
                    self.stack.push(v)
                }
                b'b' => {
                    let state = self.pop()?;
                    let target = self.top()?.clone();
                    self.build(&target, state)?;
                }
                b'p' | b'q' | b'r' | 0x94 => {
                    let key = match op {
                        b'p' => self
                            .line()?
                            .trim()
                            .parse()
                            .map_err(|_| "bad PUT index".to_string())?,
                        b'q' => self.u8()? as u64,
                        b'r' => self.le(4)?,
                        _ => self.memo.len() as u64,
                    };
                    let v = self.top()?.clone();
                    self.memo.insert(key, v);
                }
                b'g' | b'h' | b'j' => {
                    let key = match op {
                        b'g' => self
                            .line()?
                            .trim()
                            .parse()
                            .map_err(|_| "bad GET index".to_string())?,
                        b'h' => self.u8()? as u64,
                        _ => self.le(4)?,
                    };
                    let v = self
                        .memo
                        .get(&key)
                        .cloned()
                        .ok_or_else(|| format!("pickle memo key {key} is not set"))?;
                    self.stack.push(v)
                }
                b'P' | b'Q' => {
                    return Err(
                        "pickle uses persistent ids, which are refused (nothing was executed)"
                            .into(),
                    )
                }
                0x82..=0x84 => {
                    return Err(
                        "pickle uses the extension registry (a callable lookup), which is refused"
                            .into(),
                    )
                }
                op => {
                    return Err(format!(
                        "unsupported pickle opcode 0x{op:02x} at byte {}",
                        self.pos - 1
                    ))
                }
            }
        }
    }
}

fn pairs(items: Vec<Value>) -> Res<Vec<(Value, Value)>> {
    if !items.len().is_multiple_of(2) {
        return Err("odd number of items for a dict".into());
    }
    let mut it = items.into_iter();
    let mut out = Vec::new();
    while let (Some(k), Some(v)) = (it.next(), it.next()) {
        out.push((k, v));
    }
    Ok(out)
}

/// Decodes a pickle; `origin` names the file in errors.
pub fn parse(bytes: &[u8], origin: &str) -> Result<Pickle, BodyError> {
    let mut p = Parser {
        b: bytes,
        pos: 0,
        stack: Vec::new(),
        marks: Vec::new(),
        memo: HashMap::new(),
        arena: Vec::new(),
    };
    let root = p.run().map_err(|e| BodyError::invalid(origin, e))?;
    Ok(Pickle {
        arena: p.arena,
        root,
    })
}
