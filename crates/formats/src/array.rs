//! N-dimensional arrays as numpy stores them: a dtype, a shape and the raw little- or big-endian
//! bytes (or, for `dtype=object`, the Python values of each element), and those Python values as
//! data ([`Value`], which holds arrays in turn: the two types are one data model, read by
//! `pickle`).

/// The kind of a numpy element type (`dtype.kind`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DtypeKind {
    /// `b`: bool, one byte.
    Bool,
    /// `i`: signed integer.
    Int,
    /// `u`: unsigned integer.
    UInt,
    /// `f`: IEEE float (2, 4 or 8 bytes).
    Float,
    /// `O`: a Python object per element.
    Object,
    /// `U`: fixed-length UTF-32 text.
    Unicode,
    /// `S`: fixed-length bytes.
    Bytes,
}

/// A numpy dtype: kind, element size in bytes and byte order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dtype {
    /// What the elements are.
    pub kind: DtypeKind,
    /// Bytes per element (`itemsize`).
    pub item_size: usize,
    /// True when multi-byte elements are big-endian (`>`).
    pub big_endian: bool,
}

/// Why a dtype string was refused.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("unsupported numpy dtype `{0}`")]
pub struct DtypeError(pub String);

impl Dtype {
    /// Parses a numpy type string such as `<f4`, `|O`, `i8`, `O8`, `<U14`, `|b1`.
    /// A missing byte-order character means the writer's native order, little-endian everywhere
    /// numpy files come from in practice.
    pub fn from_descr(descr: &str) -> Result<Self, DtypeError> {
        let err = || DtypeError(descr.to_owned());
        let (big_endian, rest) = match descr.as_bytes().first() {
            Some(b'>') => (true, &descr[1..]),
            Some(b'<' | b'|' | b'=') => (false, &descr[1..]),
            _ => (false, descr),
        };
        let mut chars = rest.chars();
        let kind = match chars.next().ok_or_else(err)? {
            'b' => DtypeKind::Bool,
            '?' => DtypeKind::Bool,
            'i' => DtypeKind::Int,
            'u' => DtypeKind::UInt,
            'f' => DtypeKind::Float,
            'O' => DtypeKind::Object,
            'U' => DtypeKind::Unicode,
            'S' => DtypeKind::Bytes,
            _ => return Err(err()),
        };
        let digits = chars.as_str();
        let count: usize = if digits.is_empty() {
            match kind {
                DtypeKind::Bool => 1,
                DtypeKind::Object => 8,
                _ => return Err(err()),
            }
        } else {
            digits.parse().map_err(|_| err())?
        };
        let item_size = match kind {
            DtypeKind::Unicode => count.checked_mul(4).ok_or_else(err)?,
            _ => count,
        };
        let valid = match kind {
            DtypeKind::Bool => item_size == 1,
            DtypeKind::Int | DtypeKind::UInt => matches!(item_size, 1 | 2 | 4 | 8),
            DtypeKind::Float => matches!(item_size, 2 | 4 | 8),
            DtypeKind::Object => item_size == 8,
            DtypeKind::Unicode | DtypeKind::Bytes => true,
        };
        if !valid {
            return Err(err());
        }
        Ok(Self { kind, item_size, big_endian })
    }

    /// The numpy descr string, e.g. `<f4`.
    pub fn descr(&self) -> String {
        let order = if self.item_size == 1 || matches!(self.kind, DtypeKind::Object | DtypeKind::Bytes) {
            '|'
        } else if self.big_endian {
            '>'
        } else {
            '<'
        };
        let (c, n) = match self.kind {
            DtypeKind::Bool => ('b', 1),
            DtypeKind::Int => ('i', self.item_size),
            DtypeKind::UInt => ('u', self.item_size),
            DtypeKind::Float => ('f', self.item_size),
            DtypeKind::Object => return "|O".to_owned(),
            DtypeKind::Unicode => ('U', self.item_size / 4),
            DtypeKind::Bytes => ('S', self.item_size),
        };
        format!("{order}{c}{n}")
    }
}

/// The elements of an array.
#[derive(Debug, Clone, PartialEq)]
pub enum ArrayData {
    /// Raw element bytes in C or Fortran order, as the dtype says.
    Raw(Vec<u8>),
    /// One Python value per element (`dtype=object`).
    Objects(Vec<Value>),
}

/// A numpy array: `[shape...]` elements of `dtype`.
#[derive(Debug, Clone, PartialEq)]
pub struct NdArray {
    /// Element type.
    pub dtype: Dtype,
    /// Dimensions; empty for a 0-d array (one element).
    pub shape: Vec<usize>,
    /// True when the bytes are in Fortran (column-major) order.
    pub fortran_order: bool,
    /// The elements.
    pub data: ArrayData,
}

/// Why an array's elements could not be read as the numbers asked for.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum ArrayError {
    /// The array holds objects or text, not numbers.
    #[error("array of dtype {0} is not numeric")]
    NotNumeric(String),
    /// The byte count does not match shape x item size.
    #[error("array data has {got} bytes, shape {shape:?} of {item_size}-byte items needs {want}")]
    SizeMismatch {
        /// Bytes present.
        got: usize,
        /// Bytes the shape needs.
        want: usize,
        /// The shape.
        shape: Vec<usize>,
        /// Bytes per element.
        item_size: usize,
    },
    /// The shape's element count overflows.
    #[error("array shape {0:?} is too large")]
    ShapeOverflow(Vec<usize>),
}

impl NdArray {
    /// Number of elements (product of the shape; 1 for 0-d).
    pub fn len(&self) -> Result<usize, ArrayError> {
        self.shape.iter().try_fold(1usize, |acc, &d| acc.checked_mul(d)).ok_or_else(|| ArrayError::ShapeOverflow(self.shape.clone()))
    }

    /// True when the array has no elements.
    pub fn is_empty(&self) -> bool {
        self.len().is_ok_and(|n| n == 0)
    }

    /// The object elements, when `dtype=object`.
    pub fn objects(&self) -> Option<&[Value]> {
        match &self.data {
            ArrayData::Objects(v) => Some(v),
            ArrayData::Raw(_) => None,
        }
    }

    fn raw_checked(&self) -> Result<&[u8], ArrayError> {
        let bytes = match &self.data {
            ArrayData::Raw(b) => b,
            ArrayData::Objects(_) => return Err(ArrayError::NotNumeric(self.dtype.descr())),
        };
        let want = self.len()?.checked_mul(self.dtype.item_size).ok_or_else(|| ArrayError::ShapeOverflow(self.shape.clone()))?;
        if bytes.len() != want {
            return Err(ArrayError::SizeMismatch { got: bytes.len(), want, shape: self.shape.clone(), item_size: self.dtype.item_size });
        }
        Ok(bytes)
    }

    /// The elements as f64 in C (row-major) order: a Fortran-ordered array is reordered, so
    /// callers never see column-major data as if it were row-major. Integers and bools convert
    /// exactly; 64-bit integers beyond 2^53 round.
    pub fn to_f64_vec(&self) -> Result<Vec<f64>, ArrayError> {
        let stored = self.storage_order_f64()?;
        Ok(if self.fortran_order && self.shape.len() > 1 { c_order(&stored, &self.shape) } else { stored })
    }

    fn storage_order_f64(&self) -> Result<Vec<f64>, ArrayError> {
        let bytes = self.raw_checked()?;
        let n = self.dtype.item_size;
        let be = self.dtype.big_endian;
        let word = |chunk: &[u8]| -> u64 {
            let mut a = [0u8; 8];
            if be {
                a[8 - n..].copy_from_slice(chunk);
                u64::from_be_bytes(a)
            } else {
                a[..n].copy_from_slice(chunk);
                u64::from_le_bytes(a)
            }
        };
        let kind = self.dtype.kind;
        if !matches!(kind, DtypeKind::Bool | DtypeKind::Int | DtypeKind::UInt | DtypeKind::Float) {
            return Err(ArrayError::NotNumeric(self.dtype.descr()));
        }
        Ok(bytes
            .chunks_exact(n)
            .map(|c| {
                let w = word(c);
                match (kind, n) {
                    (DtypeKind::Float, 2) => f64::from(half::f16::from_bits(w as u16).to_f32()),
                    (DtypeKind::Float, 4) => f64::from(f32::from_bits(w as u32)),
                    (DtypeKind::Float, _) => f64::from_bits(w),
                    (DtypeKind::Int, _) => {
                        // Sign-extend from n bytes.
                        let shift = 64 - 8 * n as u32;
                        (((w << shift) as i64) >> shift) as f64
                    }
                    _ => w as f64,
                }
            })
            .collect())
    }

    /// The elements as f32 (floats narrowed, integers converted).
    pub fn to_f32_vec(&self) -> Result<Vec<f32>, ArrayError> {
        Ok(self.to_f64_vec()?.into_iter().map(|v| v as f32).collect())
    }
}

/// `stored` (column-major, of `shape`) in row-major order.
fn c_order(stored: &[f64], shape: &[usize]) -> Vec<f64> {
    let mut stride = vec![1usize; shape.len()];
    for d in 1..shape.len() {
        stride[d] = stride[d - 1] * shape[d - 1];
    }
    let mut index = vec![0usize; shape.len()];
    let mut out = Vec::with_capacity(stored.len());
    for _ in 0..stored.len() {
        out.push(stored[index.iter().zip(&stride).map(|(i, s)| i * s).sum::<usize>()]);
        // The last axis runs fastest in C order.
        for d in (0..shape.len()).rev() {
            index[d] += 1;
            if index[d] < shape[d] {
                break;
            }
            index[d] = 0;
        }
    }
    out
}

/// A Python value, as data.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// `None`.
    None,
    /// `True` / `False`.
    Bool(bool),
    /// An `int` that fits in 64 bits.
    Int(i64),
    /// A `float`.
    Float(f64),
    /// A `str`.
    Str(String),
    /// `bytes` or `bytearray`.
    Bytes(Vec<u8>),
    /// A `list`.
    List(Vec<Value>),
    /// A `tuple`.
    Tuple(Vec<Value>),
    /// A `dict` (or `OrderedDict`), in insertion order.
    Dict(Vec<(Value, Value)>),
    /// A `set` or `frozenset`.
    Set(Vec<Value>),
    /// A numpy array.
    Array(NdArray),
    /// A numpy dtype on its own (rare outside arrays).
    Dtype(Dtype),
    /// An instance of a class (torch/Ultralytics modules in a checkpoint), as its name and the
    /// state `BUILD` gave it; nothing of the class is run. Only read by [`crate::pickle::unpickle_torch`].
    Object {
        /// `module.Class`.
        class: String,
        /// The `__dict__` the pickle set (`None` when it set none).
        state: Box<Value>,
    },
    /// A PyTorch tensor: a view into a storage held outside the pickle. Only read by [`crate::pickle::unpickle_torch`].
    Tensor(TorchTensor),
    /// A class or function named as a value (e.g. a method stored as an attribute), kept as its name.
    Name(String),
}

/// The element type of a PyTorch storage.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TorchDtype {
    /// `torch.HalfStorage`.
    F16,
    /// `torch.BFloat16Storage`.
    BF16,
    /// `torch.FloatStorage`.
    F32,
    /// `torch.DoubleStorage`.
    F64,
    /// `torch.LongStorage`.
    I64,
    /// `torch.IntStorage`.
    I32,
    /// `torch.ByteStorage`.
    U8,
    /// `torch.BoolStorage`.
    Bool,
}

impl TorchDtype {
    pub(crate) fn from_storage_class(name: &str) -> Option<Self> {
        Some(match name {
            "HalfStorage" => Self::F16,
            "BFloat16Storage" => Self::BF16,
            "FloatStorage" => Self::F32,
            "DoubleStorage" => Self::F64,
            "LongStorage" => Self::I64,
            "IntStorage" => Self::I32,
            "ByteStorage" => Self::U8,
            "BoolStorage" => Self::Bool,
            _ => return None,
        })
    }

    /// Bytes per element.
    pub fn item_size(self) -> usize {
        match self {
            Self::F16 | Self::BF16 => 2,
            Self::F32 | Self::I32 => 4,
            Self::F64 | Self::I64 => 8,
            Self::U8 | Self::Bool => 1,
        }
    }
}

/// A tensor as `torch._utils._rebuild_tensor_v2` describes it: a strided view of a storage
/// whose bytes live in the checkpoint's `data/<storage_key>` member.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TorchTensor {
    /// The storage's key (its file name under `data/`).
    pub storage_key: String,
    /// Element type of the storage.
    pub dtype: TorchDtype,
    /// Elements in the storage.
    pub storage_len: usize,
    /// First element of the view, in elements.
    pub offset: usize,
    /// Shape of the view.
    pub shape: Vec<usize>,
    /// Strides of the view, in elements.
    pub stride: Vec<usize>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fortran_ordered_arrays_come_out_in_c_order() {
        // numpy: np.asfortranarray([[1, 2, 3], [4, 5, 6]]) stores 1 4 2 5 3 6.
        let raw: Vec<u8> = [1f32, 4.0, 2.0, 5.0, 3.0, 6.0].iter().flat_map(|v| v.to_le_bytes()).collect();
        let a = NdArray { dtype: Dtype::from_descr("<f4").unwrap(), shape: vec![2, 3], fortran_order: true, data: ArrayData::Raw(raw) };
        assert_eq!(a.to_f64_vec().unwrap(), vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        // Three axes: element [i][j][k] sits at i + 2 j + 4 k in storage.
        let stored: Vec<f64> = (0..8).map(f64::from).collect();
        let c = c_order(&stored, &[2, 2, 2]);
        assert_eq!(c, vec![0.0, 4.0, 2.0, 6.0, 1.0, 5.0, 3.0, 7.0]);
    }

    #[test]
    fn descr_round_trips() {
        for d in ["<f4", "<f8", "|b1", "<i4", ">i2", "|u1", "<f2", "|O", "<U14", "|S3"] {
            assert_eq!(Dtype::from_descr(d).unwrap().descr(), d);
        }
        assert_eq!(Dtype::from_descr("O8").unwrap().kind, DtypeKind::Object);
        assert_eq!(Dtype::from_descr("f4").unwrap(), Dtype::from_descr("<f4").unwrap());
        assert!(Dtype::from_descr("<f3").is_err());
        assert!(Dtype::from_descr("<c8").is_err());
        assert!(Dtype::from_descr("").is_err());
    }

    #[test]
    fn half_floats_decode_exactly() {
        // Values worked out from the IEEE 754 binary16 layout: 1, -2, the largest normal, the
        // smallest subnormal.
        let bits: [u16; 4] = [0x3c00, 0xc000, 0x7bff, 0x0001];
        let a = NdArray {
            dtype: Dtype::from_descr("<f2").unwrap(),
            shape: vec![4],
            fortran_order: false,
            data: ArrayData::Raw(bits.iter().flat_map(|b| b.to_le_bytes()).collect()),
        };
        assert_eq!(a.to_f64_vec().unwrap(), vec![1.0, -2.0, 65504.0, 2f64.powi(-24)]);
    }

    #[test]
    fn numbers_decode_in_both_byte_orders() {
        let be = NdArray {
            dtype: Dtype::from_descr(">i2").unwrap(),
            shape: vec![2],
            fortran_order: false,
            data: ArrayData::Raw(vec![0xff, 0xfe, 0x01, 0x00]),
        };
        assert_eq!(be.to_f64_vec().unwrap(), vec![-2.0, 256.0]);
        let le = NdArray {
            dtype: Dtype::from_descr("<f4").unwrap(),
            data: ArrayData::Raw(1.5f32.to_le_bytes().to_vec()),
            shape: vec![],
            ..be.clone()
        };
        assert_eq!(le.to_f32_vec().unwrap(), vec![1.5]);
        let short = NdArray { shape: vec![3], ..be };
        assert!(matches!(short.to_f64_vec(), Err(ArrayError::SizeMismatch { .. })));
    }
}
