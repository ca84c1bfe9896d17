//! A data-only Python pickle reader (protocols 2 to 5).
//!
//! The pickle machine is interpreted, never trusted: a `GLOBAL` is looked up in a fixed table of
//! callables whose effect we re-implement as data (numpy's `_reconstruct`, `dtype`, `scalar`,
//! `ndarray.__setstate__`, `_codecs.encode`, `collections.OrderedDict`). Any other global is an
//! error naming it — unlike `np.load(allow_pickle=True)`, reading a file can never run code.
//!
//! Objects live in an arena while the machine runs, because pickles mutate objects after they
//! were memoised (`BUILD`, `APPENDS`, `SETITEMS`) and later `BINGET`s must see those changes. At
//! `STOP` the arena is turned into an owned [`Value`] tree with limits on depth and size, so a
//! self-referencing or exponentially shared pickle is an error, not a hang.

use crate::array::{ArrayData, Dtype, DtypeKind, NdArray};
// The values a pickle holds are defined beside the arrays they hold and are held in (`array`).
pub use crate::array::{TorchDtype, TorchTensor, Value};

impl Value {
    /// The Python type name, for error messages.
    pub fn type_name(&self) -> &'static str {
        match self {
            Value::None => "None",
            Value::Bool(_) => "bool",
            Value::Int(_) => "int",
            Value::Float(_) => "float",
            Value::Str(_) => "str",
            Value::Bytes(_) => "bytes",
            Value::List(_) => "list",
            Value::Tuple(_) => "tuple",
            Value::Dict(_) => "dict",
            Value::Set(_) => "set",
            Value::Array(_) => "ndarray",
            Value::Dtype(_) => "dtype",
            Value::Object { .. } => "object",
            Value::Tensor(_) => "tensor",
            Value::Name(_) => "name",
        }
    }

    /// Looks up a string key in a dict, or in an object's state dict.
    pub fn get(&self, key: &str) -> Option<&Value> {
        match self {
            Value::Dict(items) => items.iter().find(|(k, _)| matches!(k, Value::Str(s) if s == key)).map(|(_, v)| v),
            Value::Object { state, .. } => state.get(key),
            _ => None,
        }
    }

    /// The text of a `str`.
    pub fn as_str(&self) -> Option<&str> {
        match self {
            Value::Str(s) => Some(s),
            _ => None,
        }
    }

    /// An integer (`int` or `bool`).
    pub fn as_i64(&self) -> Option<i64> {
        match *self {
            Value::Int(i) => Some(i),
            Value::Bool(b) => Some(i64::from(b)),
            _ => None,
        }
    }

    /// A number as f64 (`int`, `float`, `bool`).
    pub fn as_f64(&self) -> Option<f64> {
        match *self {
            Value::Int(i) => Some(i as f64),
            Value::Float(f) => Some(f),
            Value::Bool(b) => Some(f64::from(u8::from(b))),
            _ => None,
        }
    }

    /// The elements of a list or tuple.
    pub fn as_seq(&self) -> Option<&[Value]> {
        match self {
            Value::List(v) | Value::Tuple(v) => Some(v),
            _ => None,
        }
    }
}

/// Where and why a pickle was refused.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("pickle byte {offset}: {kind}")]
pub struct PickleError {
    /// Byte offset of the opcode that failed.
    pub offset: usize,
    /// What failed.
    pub kind: PickleErrorKind,
}

/// What failed in a pickle.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum PickleErrorKind {
    /// The stream ended before `STOP`.
    #[error("unexpected end of data (truncated?)")]
    Truncated,
    /// An opcode this reader does not implement.
    #[error("unsupported opcode 0x{0:02x}")]
    UnsupportedOpcode(u8),
    /// A protocol newer than 5.
    #[error("unsupported pickle protocol {0}")]
    UnsupportedProtocol(u8),
    /// A global outside the data-only table: refused, never imported.
    #[error("refusing global `{0}`: only numpy arrays and plain Python data are read (nothing a pickle names is ever executed)")]
    ForbiddenGlobal(String),
    /// The stack or mark stack was used wrongly.
    #[error("malformed pickle: {0}")]
    Malformed(String),
    /// A memo key that was never stored.
    #[error("memo key {0} was never stored")]
    MissingMemo(u64),
    /// A structure nests too deep or references itself.
    #[error("structure nests deeper than {0} levels (self-referencing?)")]
    TooDeep(usize),
    /// Shared references would expand past the memory budget.
    #[error("structure expands to more than {0} bytes in memory (shared references repeated?)")]
    TooLarge(usize),
    /// An integer that does not fit in 64 bits.
    #[error("integer wider than 64 bits")]
    IntegerTooLarge,
    /// A numpy detail we could not interpret.
    #[error("numpy: {0}")]
    Numpy(String),
}

/// The callables a pickle may name, each re-implemented here as pure data construction.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Global {
    /// `numpy.core.multiarray._reconstruct(cls, shape, dtype_code)`: an empty array to BUILD.
    NumpyReconstruct,
    /// `numpy.ndarray`: only ever passed to `_reconstruct`.
    NumpyNdarray,
    /// `numpy.core.numeric._frombuffer(buffer, dtype, shape, order)`: protocol 5's array form.
    NumpyFrombuffer,
    /// `numpy.dtype(descr, align, copy)`.
    NumpyDtype,
    /// `numpy.core.multiarray.scalar(dtype, bytes)`: a numpy scalar value.
    NumpyScalar,
    /// `_codecs.encode(text, "latin1")`: how protocol-2 pickles store bytes.
    CodecsEncode,
    /// `collections.OrderedDict()`: a dict.
    OrderedDict,
    /// `torch._utils._rebuild_tensor_v2(storage, offset, size, stride, ...)` (torch mode only).
    TorchRebuildTensor,
    /// `torch._utils._rebuild_parameter(tensor, requires_grad, hooks)` (torch mode only).
    TorchRebuildParameter,
    /// `torch.HalfStorage` and the like: only ever named inside a persistent id.
    TorchStorage(TorchDtype),
    /// `torch.Size(tuple)`: a tuple.
    TorchSize,
    /// `builtins.set(list)`.
    Set,
    /// `builtins.getattr(class, name)`: only on a class, giving its attribute's name.
    Getattr,
    /// A torch or Ultralytics class: instances become [`Value::Object`] (torch mode only).
    Class(String),
}

impl Global {
    /// The extra table of [`unpickle_torch`]: tensors, storages, and the classes of torch and
    /// Ultralytics modules, which are recorded by name and state, never imported.
    fn lookup_torch(module: &str, name: &str) -> Option<Self> {
        let builtins = matches!(module, "__builtin__" | "builtins");
        Some(match (module, name) {
            ("torch._utils", "_rebuild_tensor_v2") => Global::TorchRebuildTensor,
            ("torch._utils", "_rebuild_parameter") => Global::TorchRebuildParameter,
            ("torch", "Size") => Global::TorchSize,
            ("torch", storage) => Global::TorchStorage(TorchDtype::from_storage_class(storage)?),
            (_, "set") if builtins => Global::Set,
            (_, "getattr") if builtins => Global::Getattr,
            (m, n) if m.starts_with("torch.nn.modules.") || m.starts_with("ultralytics.nn.") => Global::Class(format!("{m}.{n}")),
            _ => return Self::lookup(module, name),
        })
    }

    fn lookup(module: &str, name: &str) -> Option<Self> {
        // numpy >= 2 writes `numpy._core`; older numpy `numpy.core`.
        let numpy_core = matches!(module, "numpy.core.multiarray" | "numpy._core.multiarray");
        let numpy_numeric = matches!(module, "numpy.core.numeric" | "numpy._core.numeric");
        Some(match (module, name) {
            (_, "_reconstruct") if numpy_core => Global::NumpyReconstruct,
            (_, "scalar") if numpy_core => Global::NumpyScalar,
            (_, "_frombuffer") if numpy_numeric => Global::NumpyFrombuffer,
            ("numpy", "ndarray") => Global::NumpyNdarray,
            ("numpy", "dtype") => Global::NumpyDtype,
            ("_codecs", "encode") => Global::CodecsEncode,
            ("collections", "OrderedDict") => Global::OrderedDict,
            _ => return None,
        })
    }
}

type Id = usize;

/// An object while the machine runs: children are arena ids.
#[derive(Debug, Clone)]
enum Obj {
    None,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
    Bytes(Vec<u8>),
    List(Vec<Id>),
    Tuple(Vec<Id>),
    Dict(Vec<(Id, Id)>),
    Set(Vec<Id>),
    Global(Global),
    Dtype(Dtype),
    /// An array made by `_reconstruct`, filled by `BUILD`.
    Array {
        built: Option<BuiltArray>,
    },
    /// An instance of an allowed class; `state` is set by `BUILD`.
    Object {
        class: String,
        state: Option<Id>,
    },
    /// A storage named by a persistent id.
    Storage {
        key: String,
        dtype: TorchDtype,
        len: usize,
    },
    /// A tensor over a storage.
    Tensor(TorchTensor),
    /// A class or attribute kept as its name.
    Name(String),
}

#[derive(Debug, Clone)]
struct BuiltArray {
    dtype: Dtype,
    shape: Vec<usize>,
    fortran_order: bool,
    data: BuiltData,
}

#[derive(Debug, Clone)]
enum BuiltData {
    Raw(Vec<u8>),
    Objects(Id),
}

/// Limits that keep a hostile pickle from exhausting memory or stack.
const MAX_DEPTH: usize = 200;
/// Bytes the materialised tree may take per byte of pickle (a value costs its in-memory size;
/// the release's files need about 3).
const TREE_BYTES_PER_INPUT_BYTE: usize = 64;

struct Machine<'a> {
    data: &'a [u8],
    pos: usize,
    op_at: usize,
    arena: Vec<Obj>,
    stack: Vec<Id>,
    marks: Vec<usize>,
    memo: std::collections::HashMap<u64, Id>,
    torch: bool,
}

/// Reads one pickle from `data` (trailing bytes after `STOP` are ignored, as Python does).
pub fn unpickle(data: &[u8]) -> Result<Value, PickleError> {
    unpickle_with(data, false)
}

/// Reads the `data.pkl` of a PyTorch checkpoint: as [`unpickle`], plus tensors (persistent ids
/// naming storages; read their bytes with [`crate::torch`]) and instances of `torch.nn.modules.*`
/// and `ultralytics.nn.*` classes as [`Value::Object`]s. Still nothing is imported or run: any
/// other global is refused.
pub fn unpickle_torch(data: &[u8]) -> Result<Value, PickleError> {
    unpickle_with(data, true)
}

fn unpickle_with(data: &[u8], torch: bool) -> Result<Value, PickleError> {
    let mut m = Machine {
        torch,
        data,
        pos: 0,
        op_at: 0,
        arena: Vec::new(),
        stack: Vec::new(),
        marks: Vec::new(),
        memo: std::collections::HashMap::new(),
    };
    let root = m.run()?;
    // Every value the tree can hold was created by an opcode, plus shared references: a memory
    // budget proportional to the input bounds what sharing can expand to (a 1 MB file whose
    // frames all point at one memoised dict would otherwise become gigabytes).
    let budget = data.len().saturating_mul(TREE_BYTES_PER_INPUT_BYTE).saturating_add(1 << 20);
    let mut left = budget;
    m.materialise(root, 0, &mut left, budget).map_err(|kind| PickleError { offset: data.len(), kind })
}

impl<'a> Machine<'a> {
    fn err(&self, kind: PickleErrorKind) -> PickleError {
        PickleError { offset: self.op_at, kind }
    }

    fn malformed(&self, what: &str) -> PickleError {
        self.err(PickleErrorKind::Malformed(what.to_owned()))
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], PickleError> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.data.len());
        match end {
            Some(end) => {
                let s = &self.data[self.pos..end];
                self.pos = end;
                Ok(s)
            }
            None => Err(self.err(PickleErrorKind::Truncated)),
        }
    }

    fn u8(&mut self) -> Result<u8, PickleError> {
        Ok(self.take(1)?[0])
    }

    fn u16(&mut self) -> Result<u16, PickleError> {
        let b = self.take(2)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }

    fn u32(&mut self) -> Result<u32, PickleError> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    fn u64(&mut self) -> Result<u64, PickleError> {
        let b = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }

    fn len_u64(&mut self) -> Result<usize, PickleError> {
        let n = self.u64()?;
        usize::try_from(n).map_err(|_| self.err(PickleErrorKind::Truncated))
    }

    fn alloc(&mut self, obj: Obj) -> Id {
        self.arena.push(obj);
        self.arena.len() - 1
    }

    fn push(&mut self, obj: Obj) {
        let id = self.alloc(obj);
        self.stack.push(id);
    }

    fn pop(&mut self) -> Result<Id, PickleError> {
        let floor = self.marks.last().copied().unwrap_or(0);
        if self.stack.len() <= floor {
            return Err(self.malformed("pop from an empty stack"));
        }
        self.stack.pop().ok_or_else(|| self.malformed("pop from an empty stack"))
    }

    fn top(&self) -> Result<Id, PickleError> {
        self.stack.last().copied().ok_or_else(|| self.malformed("empty stack"))
    }

    fn pop_mark(&mut self) -> Result<Vec<Id>, PickleError> {
        let mark = self.marks.pop().ok_or_else(|| self.malformed("no MARK on the stack"))?;
        Ok(self.stack.split_off(mark))
    }

    fn text(&self, bytes: &[u8]) -> Result<String, PickleError> {
        String::from_utf8(bytes.to_vec()).map_err(|_| self.malformed("string is not UTF-8"))
    }

    fn str_of(&self, id: Id) -> Result<&str, PickleError> {
        match &self.arena[id] {
            Obj::Str(s) => Ok(s),
            _ => Err(self.malformed("expected a str")),
        }
    }

    fn run(&mut self) -> Result<Id, PickleError> {
        loop {
            self.op_at = self.pos;
            let op = self.u8()?;
            match op {
                0x80 => {
                    // PROTO
                    let p = self.u8()?;
                    if p > 5 {
                        return Err(self.err(PickleErrorKind::UnsupportedProtocol(p)));
                    }
                }
                0x95 => {
                    // FRAME: a length hint only.
                    self.u64()?;
                }
                b'.' => {
                    // STOP
                    let root = self.pop()?;
                    return Ok(root);
                }
                b'(' => self.marks.push(self.stack.len()),
                b'0' => {
                    self.pop()?;
                }
                b'1' => {
                    self.pop_mark()?;
                }
                b'2' => {
                    let t = self.top()?;
                    self.stack.push(t);
                }
                b'N' => self.push(Obj::None),
                0x88 => self.push(Obj::Bool(true)),
                0x89 => self.push(Obj::Bool(false)),
                b'J' => {
                    let v = self.u32()? as i32;
                    self.push(Obj::Int(i64::from(v)));
                }
                b'K' => {
                    let v = self.u8()?;
                    self.push(Obj::Int(i64::from(v)));
                }
                b'M' => {
                    let v = self.u16()?;
                    self.push(Obj::Int(i64::from(v)));
                }
                0x8a => {
                    // LONG1
                    let n = usize::from(self.u8()?);
                    let b = self.take(n)?;
                    let v = self.long(b)?;
                    self.push(Obj::Int(v));
                }
                0x8b => {
                    // LONG4
                    let n = self.u32()? as usize;
                    let b = self.take(n)?;
                    let v = self.long(b)?;
                    self.push(Obj::Int(v));
                }
                b'G' => {
                    let b = self.take(8)?;
                    let mut a = [0u8; 8];
                    a.copy_from_slice(b);
                    self.push(Obj::Float(f64::from_be_bytes(a)));
                }
                b'X' => {
                    let n = self.u32()? as usize;
                    let s = self.take(n)?;
                    let s = self.text(s)?;
                    self.push(Obj::Str(s));
                }
                0x8c => {
                    let n = usize::from(self.u8()?);
                    let s = self.take(n)?;
                    let s = self.text(s)?;
                    self.push(Obj::Str(s));
                }
                0x8d => {
                    let n = self.len_u64()?;
                    let s = self.take(n)?;
                    let s = self.text(s)?;
                    self.push(Obj::Str(s));
                }
                b'T' | b'U' => {
                    // BINSTRING / SHORT_BINSTRING (Python 2 str): read as latin-1 text.
                    let n = if op == b'T' { self.u32()? as usize } else { usize::from(self.u8()?) };
                    let s = self.take(n)?.iter().map(|&b| char::from(b)).collect();
                    self.push(Obj::Str(s));
                }
                b'B' => {
                    let n = self.u32()? as usize;
                    let b = self.take(n)?.to_vec();
                    self.push(Obj::Bytes(b));
                }
                b'C' => {
                    let n = usize::from(self.u8()?);
                    let b = self.take(n)?.to_vec();
                    self.push(Obj::Bytes(b));
                }
                0x8e | 0x96 => {
                    // BINBYTES8 / BYTEARRAY8
                    let n = self.len_u64()?;
                    let b = self.take(n)?.to_vec();
                    self.push(Obj::Bytes(b));
                }
                b')' => self.push(Obj::Tuple(Vec::new())),
                b't' => {
                    let items = self.pop_mark()?;
                    self.push(Obj::Tuple(items));
                }
                0x85..=0x87 => {
                    let n = usize::from(op - 0x84);
                    let floor = self.marks.last().copied().unwrap_or(0);
                    if self.stack.len() < floor + n {
                        return Err(self.malformed("TUPLE needs more items"));
                    }
                    let items = self.stack.split_off(self.stack.len() - n);
                    self.push(Obj::Tuple(items));
                }
                b']' => self.push(Obj::List(Vec::new())),
                b'l' => {
                    let items = self.pop_mark()?;
                    self.push(Obj::List(items));
                }
                b'a' => {
                    let item = self.pop()?;
                    let list = self.top()?;
                    self.extend_list(list, vec![item])?;
                }
                b'e' => {
                    let items = self.pop_mark()?;
                    let list = self.top()?;
                    self.extend_list(list, items)?;
                }
                b'}' => self.push(Obj::Dict(Vec::new())),
                b'd' => {
                    let items = self.pop_mark()?;
                    let pairs = self.pairs(items)?;
                    self.push(Obj::Dict(pairs));
                }
                b's' => {
                    let v = self.pop()?;
                    let k = self.pop()?;
                    let dict = self.top()?;
                    self.extend_dict(dict, vec![(k, v)])?;
                }
                b'u' => {
                    let items = self.pop_mark()?;
                    let pairs = self.pairs(items)?;
                    let dict = self.top()?;
                    self.extend_dict(dict, pairs)?;
                }
                0x8f => self.push(Obj::Set(Vec::new())),
                0x90 => {
                    // ADDITEMS
                    let items = self.pop_mark()?;
                    let set = self.top()?;
                    match &mut self.arena[set] {
                        Obj::Set(v) => v.extend(items),
                        _ => return Err(self.malformed("ADDITEMS on a non-set")),
                    }
                }
                0x91 => {
                    // FROZENSET
                    let items = self.pop_mark()?;
                    self.push(Obj::Set(items));
                }
                b'q' => {
                    let k = u64::from(self.u8()?);
                    let t = self.top()?;
                    self.memo.insert(k, t);
                }
                b'r' => {
                    let k = u64::from(self.u32()?);
                    let t = self.top()?;
                    self.memo.insert(k, t);
                }
                0x94 => {
                    // MEMOIZE
                    let k = self.memo.len() as u64;
                    let t = self.top()?;
                    self.memo.insert(k, t);
                }
                b'h' => {
                    let k = u64::from(self.u8()?);
                    self.get_memo(k)?;
                }
                b'j' => {
                    let k = u64::from(self.u32()?);
                    self.get_memo(k)?;
                }
                b'c' => {
                    let module = self.line()?;
                    let name = self.line()?;
                    self.push_global(&module, &name)?;
                }
                0x93 => {
                    // STACK_GLOBAL
                    let name = self.pop()?;
                    let module = self.pop()?;
                    let (module, name) = (self.str_of(module)?.to_owned(), self.str_of(name)?.to_owned());
                    self.push_global(&module, &name)?;
                }
                b'R' | 0x81 => {
                    // REDUCE / NEWOBJ: callable(*args), for callables in our table only.
                    let args = self.pop()?;
                    let callable = self.pop()?;
                    let result = self.call(callable, args)?;
                    self.push(result);
                }
                b'Q' if self.torch => {
                    // BINPERSID: torch's ('storage', StorageClass, key, location, numel).
                    let pid = self.pop()?;
                    let storage = self.storage(pid)?;
                    self.push(storage);
                }
                b'b' => {
                    let state = self.pop()?;
                    let target = self.top()?;
                    self.build(target, state)?;
                }
                other => return Err(self.err(PickleErrorKind::UnsupportedOpcode(other))),
            }
        }
    }

    fn line(&mut self) -> Result<String, PickleError> {
        let rest = &self.data[self.pos..];
        let n = rest.iter().position(|&b| b == b'\n').ok_or_else(|| self.err(PickleErrorKind::Truncated))?;
        let s = self.text(&rest[..n])?;
        self.pos += n + 1;
        Ok(s)
    }

    fn long(&self, b: &[u8]) -> Result<i64, PickleError> {
        if b.len() > 8 {
            // Python writes the shortest two's-complement form, so >8 bytes is really wide.
            return Err(self.err(PickleErrorKind::IntegerTooLarge));
        }
        if b.is_empty() {
            return Ok(0);
        }
        let negative = b[b.len() - 1] & 0x80 != 0;
        let mut a = if negative { [0xffu8; 8] } else { [0u8; 8] };
        a[..b.len()].copy_from_slice(b);
        Ok(i64::from_le_bytes(a))
    }

    fn get_memo(&mut self, k: u64) -> Result<(), PickleError> {
        let id = *self.memo.get(&k).ok_or_else(|| self.err(PickleErrorKind::MissingMemo(k)))?;
        self.stack.push(id);
        Ok(())
    }

    fn push_global(&mut self, module: &str, name: &str) -> Result<(), PickleError> {
        let g = if self.torch { Global::lookup_torch(module, name) } else { Global::lookup(module, name) };
        let g = g.ok_or_else(|| self.err(PickleErrorKind::ForbiddenGlobal(format!("{module}.{name}"))))?;
        self.push(Obj::Global(g));
        Ok(())
    }

    fn pairs(&self, items: Vec<Id>) -> Result<Vec<(Id, Id)>, PickleError> {
        if !items.len().is_multiple_of(2) {
            return Err(self.malformed("odd number of items for a dict"));
        }
        Ok(items.chunks_exact(2).map(|p| (p[0], p[1])).collect())
    }

    fn extend_list(&mut self, list: Id, items: Vec<Id>) -> Result<(), PickleError> {
        match &mut self.arena[list] {
            Obj::List(v) => {
                v.extend(items);
                Ok(())
            }
            _ => Err(self.malformed("APPEND to a non-list")),
        }
    }

    fn extend_dict(&mut self, dict: Id, pairs: Vec<(Id, Id)>) -> Result<(), PickleError> {
        match &mut self.arena[dict] {
            Obj::Dict(v) => {
                v.extend(pairs);
                Ok(())
            }
            _ => Err(self.malformed("SETITEM on a non-dict")),
        }
    }

    fn tuple_items(&self, id: Id, what: &str) -> Result<Vec<Id>, PickleError> {
        match &self.arena[id] {
            Obj::Tuple(v) => Ok(v.clone()),
            _ => Err(self.malformed(&format!("{what} must be a tuple"))),
        }
    }

    fn shape(&self, id: Id) -> Result<Vec<usize>, PickleError> {
        self.tuple_items(id, "ndarray shape")?
            .iter()
            .map(|&d| match self.arena[d] {
                Obj::Int(n) => usize::try_from(n).map_err(|_| self.numpy("negative dimension".into())),
                _ => Err(self.numpy("dimension is not an int".into())),
            })
            .collect()
    }

    fn numpy(&self, what: String) -> PickleError {
        self.err(PickleErrorKind::Numpy(what))
    }

    fn call(&mut self, callable: Id, args: Id) -> Result<Obj, PickleError> {
        let g = match &self.arena[callable] {
            Obj::Global(g) => g.clone(),
            _ => return Err(self.malformed("REDUCE on something that is not an allowed global")),
        };
        let args = self.tuple_items(args, "REDUCE arguments")?;
        match g {
            Global::NumpyReconstruct => match args.first().map(|&a| &self.arena[a]) {
                Some(Obj::Global(Global::NumpyNdarray)) => Ok(Obj::Array { built: None }),
                _ => Err(self.numpy("_reconstruct of something other than numpy.ndarray".into())),
            },
            Global::NumpyFrombuffer => {
                let [buffer, dtype, shape, order] = args[..] else {
                    return Err(self.numpy("_frombuffer() takes (buffer, dtype, shape, order)".into()));
                };
                let (Obj::Bytes(bytes), Obj::Dtype(dtype)) = (&self.arena[buffer], &self.arena[dtype]) else {
                    return Err(self.numpy("_frombuffer() needs bytes and a dtype".into()));
                };
                if dtype.kind == DtypeKind::Object {
                    return Err(self.numpy("_frombuffer() of an object dtype".into()));
                }
                let (bytes, dtype) = (bytes.clone(), *dtype);
                let shape = self.shape(shape)?;
                let fortran_order = self.str_of(order)? == "F";
                Ok(Obj::Array { built: Some(BuiltArray { dtype, shape, fortran_order, data: BuiltData::Raw(bytes) }) })
            }
            Global::NumpyDtype => {
                let descr = args.first().ok_or_else(|| self.numpy("dtype() without a type string".into()))?;
                let descr = self.str_of(*descr)?;
                let dtype = Dtype::from_descr(descr).map_err(|e| self.numpy(e.to_string()))?;
                Ok(Obj::Dtype(dtype))
            }
            Global::NumpyScalar => {
                let [dtype, bytes] = args[..] else {
                    return Err(self.numpy("scalar() takes (dtype, bytes)".into()));
                };
                let dtype = match &self.arena[dtype] {
                    Obj::Dtype(d) => *d,
                    _ => return Err(self.numpy("scalar() without a dtype".into())),
                };
                let bytes = match &self.arena[bytes] {
                    Obj::Bytes(b) => b.clone(),
                    _ => return Err(self.numpy("scalar() of a non-bytes value".into())),
                };
                let one = NdArray { dtype, shape: vec![], fortran_order: false, data: ArrayData::Raw(bytes) };
                let v = one.to_f64_vec().map_err(|e| self.numpy(e.to_string()))?;
                let v = v.first().copied().ok_or_else(|| self.numpy("empty scalar".into()))?;
                Ok(match dtype.kind {
                    DtypeKind::Bool => Obj::Bool(v != 0.0),
                    DtypeKind::Int | DtypeKind::UInt => Obj::Int(v as i64),
                    _ => Obj::Float(v),
                })
            }
            Global::CodecsEncode => {
                let text = args.first().ok_or_else(|| self.malformed("encode() without text"))?;
                let text = self.str_of(*text)?;
                let bytes: Option<Vec<u8>> = text.chars().map(|c| u8::try_from(u32::from(c)).ok()).collect();
                Ok(Obj::Bytes(bytes.ok_or_else(|| self.malformed("latin-1 text out of range"))?))
            }
            Global::OrderedDict => Ok(Obj::Dict(Vec::new())),
            Global::NumpyNdarray => Err(self.numpy("ndarray() called directly".into())),
            Global::Class(class) => Ok(Obj::Object { class, state: None }),
            Global::TorchSize => Ok(Obj::Tuple(match args.first() {
                Some(&t) => self.tuple_items(t, "torch.Size argument")?,
                None => Vec::new(),
            })),
            Global::Set => Ok(Obj::Set(match args.first().map(|&a| &self.arena[a]) {
                Some(Obj::List(v) | Obj::Tuple(v) | Obj::Set(v)) => v.clone(),
                None => Vec::new(),
                Some(_) => return Err(self.malformed("set() of a non-sequence")),
            })),
            Global::Getattr => match args[..] {
                [owner, name] => match (&self.arena[owner], &self.arena[name]) {
                    (Obj::Global(Global::Class(class)), Obj::Str(attr)) => Ok(Obj::Name(format!("{class}.{attr}"))),
                    _ => Err(self.malformed("getattr() is only read on an allowed class")),
                },
                _ => Err(self.malformed("getattr() takes (object, name)")),
            },
            Global::TorchStorage(_) => Err(self.malformed("a storage class called directly")),
            Global::TorchRebuildParameter => match args.first().map(|&a| &self.arena[a]) {
                Some(Obj::Tensor(t)) => Ok(Obj::Tensor(t.clone())),
                _ => Err(self.malformed("_rebuild_parameter() of a non-tensor")),
            },
            Global::TorchRebuildTensor => self.rebuild_tensor(&args),
        }
    }

    fn int_of(&self, id: Id, what: &str) -> Result<usize, PickleError> {
        match self.arena[id] {
            Obj::Int(n) => usize::try_from(n).map_err(|_| self.malformed(&format!("{what} is negative"))),
            _ => Err(self.malformed(&format!("{what} is not an int"))),
        }
    }

    fn storage(&self, pid: Id) -> Result<Obj, PickleError> {
        let items = self.tuple_items(pid, "persistent id")?;
        let [kind, class, key, _location, len] = items[..] else {
            return Err(self.malformed("persistent id is not ('storage', class, key, location, numel)"));
        };
        if self.str_of(kind)? != "storage" {
            return Err(self.malformed("persistent id of something other than a storage"));
        }
        let dtype = match &self.arena[class] {
            Obj::Global(Global::TorchStorage(d)) => *d,
            _ => return Err(self.malformed("persistent id without a storage class")),
        };
        let key = self.str_of(key)?.to_owned();
        let len = self.int_of(len, "storage size")?;
        Ok(Obj::Storage { key, dtype, len })
    }

    fn rebuild_tensor(&self, args: &[Id]) -> Result<Obj, PickleError> {
        let [storage, offset, shape, stride, ..] = args[..] else {
            return Err(self.malformed("_rebuild_tensor_v2() takes (storage, offset, size, stride, ...)"));
        };
        let Obj::Storage { key, dtype, len } = &self.arena[storage] else {
            return Err(self.malformed("_rebuild_tensor_v2() of a non-storage"));
        };
        let offset = self.int_of(offset, "tensor offset")?;
        let ints = |id: Id, what: &str| -> Result<Vec<usize>, PickleError> {
            self.tuple_items(id, what)?.iter().map(|&d| self.int_of(d, what)).collect()
        };
        let shape = ints(shape, "tensor size")?;
        let stride = ints(stride, "tensor stride")?;
        if shape.len() != stride.len() {
            return Err(self.malformed("tensor size and stride differ in length"));
        }
        // The view must stay inside its storage (checked here so readers can index freely).
        let mut last = offset;
        for (&n, &s) in shape.iter().zip(&stride) {
            if n == 0 {
                last = offset;
                break;
            }
            last = (n - 1).checked_mul(s).and_then(|d| last.checked_add(d)).ok_or_else(|| self.malformed("tensor view overflows"))?;
        }
        let empty = shape.contains(&0);
        if !empty && last >= *len {
            return Err(self.malformed("tensor view reaches past its storage"));
        }
        Ok(Obj::Tensor(TorchTensor { storage_key: key.clone(), dtype: *dtype, storage_len: *len, offset, shape, stride }))
    }

    fn build(&mut self, target: Id, state: Id) -> Result<(), PickleError> {
        match self.arena[target].clone() {
            Obj::Dtype(mut dtype) => {
                // (version, byteorder, subarray, names, fields, elsize, alignment, flags[, metadata])
                let s = self.tuple_items(state, "dtype state")?;
                let order = s.get(1).ok_or_else(|| self.numpy("short dtype state".into()))?;
                dtype.big_endian = self.str_of(*order)? == ">";
                let structured = s.get(3).is_some_and(|&n| !matches!(self.arena[n], Obj::None));
                if structured {
                    return Err(self.numpy("structured dtypes are not supported".into()));
                }
                self.arena[target] = Obj::Dtype(dtype);
                Ok(())
            }
            Obj::Array { built: None } => {
                // (version, shape, dtype, is_fortran, data) or the same without the version.
                let mut s = self.tuple_items(state, "ndarray state")?;
                if s.len() == 5 {
                    s.remove(0);
                }
                let [shape, dtype, fortran, data] = s[..] else {
                    return Err(self.numpy("ndarray state must have 4 or 5 items".into()));
                };
                let shape = self.shape(shape)?;
                let dtype = match &self.arena[dtype] {
                    Obj::Dtype(d) => *d,
                    _ => return Err(self.numpy("ndarray state without a dtype".into())),
                };
                let fortran_order = matches!(self.arena[fortran], Obj::Bool(true));
                let data = match (&self.arena[data], dtype.kind) {
                    (Obj::List(_), DtypeKind::Object) => BuiltData::Objects(data),
                    (Obj::Bytes(b), k) if k != DtypeKind::Object => BuiltData::Raw(b.clone()),
                    _ => return Err(self.numpy("ndarray data does not match its dtype".into())),
                };
                self.arena[target] = Obj::Array { built: Some(BuiltArray { dtype, shape, fortran_order, data }) };
                Ok(())
            }
            Obj::Dict(_) => {
                // BUILD on a dict sets items from a dict state (OrderedDict subclasses do this).
                match self.arena[state].clone() {
                    Obj::Dict(pairs) => self.extend_dict(target, pairs),
                    Obj::None => Ok(()),
                    _ => Err(self.malformed("BUILD on a dict with a non-dict state")),
                }
            }
            Obj::Object { class, .. } => {
                self.arena[target] = Obj::Object { class, state: Some(state) };
                Ok(())
            }
            _ => Err(self.malformed("BUILD on an object that takes no state")),
        }
    }

    fn materialise(&self, id: Id, depth: usize, left: &mut usize, budget: usize) -> Result<Value, PickleErrorKind> {
        if depth > MAX_DEPTH {
            return Err(PickleErrorKind::TooDeep(MAX_DEPTH));
        }
        *left = left.checked_sub(std::mem::size_of::<Value>()).ok_or(PickleErrorKind::TooLarge(budget))?;
        let all = |ids: &[Id], left: &mut usize| -> Result<Vec<Value>, PickleErrorKind> {
            ids.iter().map(|&c| self.materialise(c, depth + 1, left, budget)).collect()
        };
        Ok(match &self.arena[id] {
            Obj::None => Value::None,
            Obj::Bool(b) => Value::Bool(*b),
            Obj::Int(i) => Value::Int(*i),
            Obj::Float(f) => Value::Float(*f),
            Obj::Str(s) => {
                *left = left.checked_sub(s.len()).ok_or(PickleErrorKind::TooLarge(budget))?;
                Value::Str(s.clone())
            }
            Obj::Bytes(b) => {
                *left = left.checked_sub(b.len()).ok_or(PickleErrorKind::TooLarge(budget))?;
                Value::Bytes(b.clone())
            }
            Obj::List(v) => Value::List(all(v, left)?),
            Obj::Tuple(v) => Value::Tuple(all(v, left)?),
            Obj::Set(v) => Value::Set(all(v, left)?),
            Obj::Dict(pairs) => {
                let mut out = Vec::with_capacity(pairs.len());
                for &(k, v) in pairs {
                    out.push((self.materialise(k, depth + 1, left, budget)?, self.materialise(v, depth + 1, left, budget)?));
                }
                Value::Dict(out)
            }
            Obj::Dtype(d) => Value::Dtype(*d),
            Obj::Global(Global::Class(class)) => Value::Name(class.clone()),
            Obj::Global(_) => return Err(PickleErrorKind::Malformed("a bare global in the result".into())),
            Obj::Name(n) => Value::Name(n.clone()),
            Obj::Tensor(t) => Value::Tensor(t.clone()),
            Obj::Storage { .. } => return Err(PickleErrorKind::Malformed("a bare storage in the result".into())),
            Obj::Object { class, state } => Value::Object {
                class: class.clone(),
                state: Box::new(match state {
                    Some(s) => self.materialise(*s, depth + 1, left, budget)?,
                    None => Value::None,
                }),
            },
            Obj::Array { built: None } => return Err(PickleErrorKind::Numpy("array was never given its state".into())),
            Obj::Array { built: Some(a) } => {
                let data = match &a.data {
                    BuiltData::Raw(b) => {
                        *left = left.checked_sub(b.len()).ok_or(PickleErrorKind::TooLarge(budget))?;
                        ArrayData::Raw(b.clone())
                    }
                    BuiltData::Objects(list) => match self.materialise(*list, depth + 1, left, budget)? {
                        Value::List(items) => ArrayData::Objects(items),
                        _ => return Err(PickleErrorKind::Numpy("object array data is not a list".into())),
                    },
                };
                let array = NdArray { dtype: a.dtype, shape: a.shape.clone(), fortran_order: a.fortran_order, data };
                let n = array.len().map_err(|e| PickleErrorKind::Numpy(e.to_string()))?;
                let consistent = match &array.data {
                    ArrayData::Objects(items) => items.len() == n,
                    ArrayData::Raw(b) => n.checked_mul(a.dtype.item_size) == Some(b.len()),
                };
                if !consistent {
                    return Err(PickleErrorKind::Numpy(format!("array data does not fill its shape {:?}", a.shape)));
                }
                Value::Array(array)
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // Opcode streams written by hand from the pickle protocol's opcode table (CPython's
    // `pickletools` documents each opcode); the expected values follow from that table.

    #[test]
    fn plain_data_with_memo_and_mutation_after_memoisation() {
        // [1, {'a': 2.5}, (True, None)] where the list is memoised empty and filled later,
        // and the dict is fetched back by BINGET after being filled.
        let mut p = vec![0x80, 3, b']', b'q', 0, b'(', b'K', 1, b'}', b'q', 1, b'X', 1, 0, 0, 0, b'a', b'G'];
        p.extend_from_slice(&2.5f64.to_be_bytes());
        p.extend_from_slice(&[b's', 0x88, b'N', 0x86, b'h', 1, b'e', b'.']);
        let v = unpickle(&p).unwrap();
        let dict = Value::Dict(vec![(Value::Str("a".into()), Value::Float(2.5))]);
        assert_eq!(v, Value::List(vec![Value::Int(1), dict.clone(), Value::Tuple(vec![Value::Bool(true), Value::None]), dict]));
    }

    #[test]
    fn integers_of_every_width() {
        // BININT -2, BININT2 513, LONG1 with 2 bytes ff 7f = 32767, LONG1 0x80 one byte = -128.
        let p = [0x80, 2, b'(', b'J', 0xfe, 0xff, 0xff, 0xff, b'M', 1, 2, 0x8a, 2, 0xff, 0x7f, 0x8a, 1, 0x80, b'l', b'.'];
        assert_eq!(unpickle(&p).unwrap(), Value::List(vec![Value::Int(-2), Value::Int(513), Value::Int(32767), Value::Int(-128)]));
    }

    #[test]
    fn a_forbidden_global_is_refused_by_name() {
        let p = b"\x80\x03cos\nsystem\nq\x00X\x02\x00\x00\x00lsq\x01\x85R.";
        let e = unpickle(p).unwrap_err();
        assert_eq!(e.kind, PickleErrorKind::ForbiddenGlobal("os.system".into()));
        assert_eq!(e.offset, 2);
        // STACK_GLOBAL too (protocol 4).
        let p = b"\x80\x04\x8c\x08builtins\x8c\x04eval\x93.";
        assert_eq!(unpickle(p).unwrap_err().kind, PickleErrorKind::ForbiddenGlobal("builtins.eval".into()));
    }

    #[test]
    fn self_reference_and_exponential_sharing_are_bounded() {
        // l = []; l.append(l)
        let p = [0x80, 2, b']', b'q', 0, b'h', 0, b'a', b'.'];
        assert_eq!(unpickle(&p).unwrap_err().kind, PickleErrorKind::TooDeep(MAX_DEPTH));
        // x0 = []; x(n+1) = [xn, xn] forty times: 2^40 values if expanded naively.
        let mut p = vec![0x80, 2, b']'];
        for _ in 0..40 {
            p.extend_from_slice(&[b'2', 0x86]);
        }
        p.push(b'.');
        assert!(matches!(unpickle(&p).unwrap_err().kind, PickleErrorKind::TooLarge(_)));
        // One memoised 1 kB value referenced n times in a list.
        let referenced = |n: usize| {
            let mut p = vec![0x80, 3, b']', b'(', b'B'];
            p.extend_from_slice(&1024u32.to_le_bytes());
            p.extend_from_slice(&[7; 1024]);
            p.extend_from_slice(&[b'q', 0]);
            (0..n).for_each(|_| p.extend_from_slice(&[b'h', 0]));
            p.extend_from_slice(b"e.");
            p
        };
        // 100,000 times: a 200 kB file that would take 100 MB materialised; the memory budget
        // (64 bytes per input byte) refuses it. A hundred times is fine.
        assert!(matches!(unpickle(&referenced(100_000)).unwrap_err().kind, PickleErrorKind::TooLarge(_)));
        let p = referenced(100);
        assert!(matches!(unpickle(&p), Ok(Value::List(v)) if v.len() == 101));
    }

    #[test]
    fn truncation_and_stack_abuse_are_errors() {
        assert_eq!(unpickle(&[0x80, 3, b'X', 5, 0, 0, 0, b'a']).unwrap_err().kind, PickleErrorKind::Truncated);
        assert_eq!(unpickle(&[0x80, 3]).unwrap_err().kind, PickleErrorKind::Truncated);
        assert!(matches!(unpickle(b"a.").unwrap_err().kind, PickleErrorKind::Malformed(_)));
        assert!(matches!(unpickle(b"(.").unwrap_err().kind, PickleErrorKind::Malformed(_)));
        assert_eq!(unpickle(b"h\x07.").unwrap_err().kind, PickleErrorKind::MissingMemo(7));
        assert_eq!(unpickle(&[0x80, 6]).unwrap_err().kind, PickleErrorKind::UnsupportedProtocol(6));
    }

    #[test]
    fn numpy_array_with_memoised_dtype() {
        // _reconstruct(ndarray, (0,), b'b') then BUILD((1, (2,), dtype('f4') built '<', False, bytes)).
        let mut p = b"\x80\x03cnumpy.core.multiarray\n_reconstruct\nq\x00cnumpy\nndarray\nq\x01K\x00\x85C\x01b\x87R".to_vec();
        p.extend_from_slice(b"(K\x01K\x02\x85cnumpy\ndtype\nX\x02\x00\x00\x00f4\x89\x88\x87R");
        p.extend_from_slice(b"q\x02(K\x03X\x01\x00\x00\x00<NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00tb\x89C\x08");
        p.extend_from_slice(&1.5f32.to_le_bytes());
        p.extend_from_slice(&(-3.0f32).to_le_bytes());
        p.extend_from_slice(b"tb.");
        let Value::Array(a) = unpickle(&p).unwrap() else { panic!("not an array") };
        assert_eq!(a.shape, vec![2]);
        assert_eq!(a.dtype.descr(), "<f4");
        assert_eq!(a.to_f32_vec().unwrap(), vec![1.5, -3.0]);
    }

    #[test]
    fn torch_tensors_and_module_objects_are_read_as_data() {
        // obj = Conv2d.__new__(Conv2d); obj.__dict__ = {'w': _rebuild_tensor_v2(
        //   persistent_load(('storage', HalfStorage, '0', 'cpu', 6)), 0, (2, 3), (3, 1), False, OrderedDict())}
        let mut p = b"\x80\x02ctorch.nn.modules.conv\nConv2d\n)\x81}(X\x01\x00\x00\x00w".to_vec();
        p.extend_from_slice(b"ctorch._utils\n_rebuild_tensor_v2\n((X\x07\x00\x00\x00storagectorch\nHalfStorage\n");
        p.extend_from_slice(
            b"X\x01\x00\x00\x000X\x03\x00\x00\x00cpuK\x06tQK\x00K\x02K\x03\x86K\x03K\x01\x86\x89ccollections\nOrderedDict\n)RtR",
        );
        p.extend_from_slice(b"ub.");
        let v = unpickle_torch(&p).unwrap();
        let Value::Object { class, state } = &v else { panic!("not an object: {v:?}") };
        assert_eq!(class, "torch.nn.modules.conv.Conv2d");
        let Some(Value::Tensor(t)) = state.get("w") else { panic!("no tensor") };
        assert_eq!((t.storage_key.as_str(), t.dtype, t.storage_len), ("0", TorchDtype::F16, 6));
        assert_eq!((t.shape.clone(), t.stride.clone()), (vec![2, 3], vec![3, 1]));
        // The plain reader refuses the same bytes: torch classes are only read when asked for.
        assert!(matches!(unpickle(&p).unwrap_err().kind, PickleErrorKind::ForbiddenGlobal(_)));
    }

    #[test]
    fn torch_mode_still_refuses_code_and_views_past_their_storage() {
        let p = b"\x80\x02cposix\nsystem\nX\x02\x00\x00\x00ls\x85R.";
        assert_eq!(unpickle_torch(p).unwrap_err().kind, PickleErrorKind::ForbiddenGlobal("posix.system".into()));
        let p = b"\x80\x02ctorch\nload\n.";
        assert_eq!(unpickle_torch(p).unwrap_err().kind, PickleErrorKind::ForbiddenGlobal("torch.load".into()));
        // A (4,) view with stride 2 over a 6-element storage reaches element 6: refused.
        let mut p = b"\x80\x02ctorch._utils\n_rebuild_tensor_v2\n((X\x07\x00\x00\x00storagectorch\nFloatStorage\n".to_vec();
        p.extend_from_slice(b"X\x01\x00\x00\x000X\x03\x00\x00\x00cpuK\x06tQK\x00K\x04\x85K\x02\x85\x89NtR.");
        assert!(matches!(unpickle_torch(&p).unwrap_err().kind, PickleErrorKind::Malformed(_)));
    }
}
