//! TensorFlow Lite model files (`.tflite`): the FlatBuffers encoding of TFLite's schema, read
//! into plain structs — tensors (shape, type, constant data), operators (builtin code, inputs,
//! outputs, options table) and the subgraph's inputs/outputs.
//!
//! FlatBuffers tables are reached through offsets and vtables; every offset is bounds-checked,
//! so a damaged file is an error, never a panic. Only what a converter needs is decoded; option
//! tables are kept as raw [`Table`]s that the converter reads by field index.

/// What can go wrong reading a `.tflite` file.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum TfliteError {
    /// The buffer is not a TFLite flatbuffer.
    #[error("not a TFLite model (no `TFL3` identifier)")]
    NotTflite,
    /// An offset or length points outside the buffer.
    #[error("corrupt TFLite model: {0}")]
    Corrupt(String),
}

fn corrupt(what: &str) -> TfliteError {
    TfliteError::Corrupt(what.to_owned())
}

/// A FlatBuffers table: its position in the buffer.
#[derive(Debug, Clone, Copy)]
pub struct Table<'a> {
    buf: &'a [u8],
    pos: usize,
}

fn read<const N: usize>(buf: &[u8], at: usize) -> Result<[u8; N], TfliteError> {
    let b = buf.get(at..at.checked_add(N).ok_or_else(|| corrupt("offset overflows"))?).ok_or_else(|| corrupt("offset outside the file"))?;
    let mut a = [0u8; N];
    a.copy_from_slice(b);
    Ok(a)
}

fn u32_at(buf: &[u8], at: usize) -> Result<u32, TfliteError> {
    Ok(u32::from_le_bytes(read::<4>(buf, at)?))
}

impl<'a> Table<'a> {
    fn at(buf: &'a [u8], pos: usize) -> Self {
        Self { buf, pos }
    }

    /// Position of field `index`'s value, or `None` when the field is absent.
    fn field(&self, index: usize) -> Result<Option<usize>, TfliteError> {
        let soffset = i32::from_le_bytes(read::<4>(self.buf, self.pos)?);
        let vtable = (self.pos as i64 - i64::from(soffset)).try_into().map_err(|_| corrupt("vtable offset"))?;
        let vsize = usize::from(u16::from_le_bytes(read::<2>(self.buf, vtable)?));
        let entry = 4 + 2 * index;
        if entry + 2 > vsize {
            return Ok(None);
        }
        let off = usize::from(u16::from_le_bytes(read::<2>(self.buf, vtable + entry)?));
        Ok((off != 0).then_some(self.pos + off))
    }

    /// A scalar field as i64 (`size` bytes, signed when `signed`), or `default`.
    pub fn int(&self, index: usize, size: usize, signed: bool, default: i64) -> Result<i64, TfliteError> {
        let Some(p) = self.field(index)? else { return Ok(default) };
        Ok(match (size, signed) {
            (1, false) => i64::from(read::<1>(self.buf, p)?[0]),
            (1, true) => i64::from(read::<1>(self.buf, p)?[0] as i8),
            (2, _) => i64::from(i16::from_le_bytes(read::<2>(self.buf, p)?)),
            (4, true) => i64::from(i32::from_le_bytes(read::<4>(self.buf, p)?)),
            (4, false) => i64::from(u32_at(self.buf, p)?),
            _ => i64::from_le_bytes(read::<8>(self.buf, p)?),
        })
    }

    fn deref(&self, index: usize) -> Result<Option<usize>, TfliteError> {
        let Some(p) = self.field(index)? else { return Ok(None) };
        let off = u32_at(self.buf, p)? as usize;
        Ok(Some(p.checked_add(off).ok_or_else(|| corrupt("offset overflows"))?))
    }

    /// A sub-table field.
    pub fn table(&self, index: usize) -> Result<Option<Table<'a>>, TfliteError> {
        Ok(self.deref(index)?.map(|p| Table::at(self.buf, p)))
    }

    fn vector(&self, index: usize, item: usize) -> Result<Option<(usize, usize)>, TfliteError> {
        let Some(p) = self.deref(index)? else { return Ok(None) };
        let n = u32_at(self.buf, p)? as usize;
        let bytes = n.checked_mul(item).ok_or_else(|| corrupt("vector length"))?;
        if p + 4 + bytes > self.buf.len() {
            return Err(corrupt("vector runs past the end"));
        }
        Ok(Some((p + 4, n)))
    }

    /// A vector of i32.
    pub fn ints(&self, index: usize) -> Result<Vec<i32>, TfliteError> {
        let Some((start, n)) = self.vector(index, 4)? else { return Ok(Vec::new()) };
        (0..n).map(|i| Ok(i32::from_le_bytes(read::<4>(self.buf, start + 4 * i)?))).collect()
    }

    /// A vector of bytes.
    pub fn bytes(&self, index: usize) -> Result<&'a [u8], TfliteError> {
        let Some((start, n)) = self.vector(index, 1)? else { return Ok(&[]) };
        Ok(&self.buf[start..start + n])
    }

    /// A string.
    pub fn string(&self, index: usize) -> Result<String, TfliteError> {
        Ok(String::from_utf8_lossy(self.bytes(index)?).into_owned())
    }

    /// A vector of tables.
    pub fn tables(&self, index: usize) -> Result<Vec<Table<'a>>, TfliteError> {
        let Some((start, n)) = self.vector(index, 4)? else { return Ok(Vec::new()) };
        (0..n)
            .map(|i| {
                let p = start + 4 * i;
                Ok(Table::at(self.buf, p + u32_at(self.buf, p)? as usize))
            })
            .collect()
    }
}

/// Element types (TFLite's `TensorType`) we meet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TfliteType {
    /// FLOAT32.
    F32,
    /// FLOAT16.
    F16,
    /// INT32.
    I32,
    /// Anything else, by code.
    Other(i64),
}

/// One tensor.
#[derive(Debug, Clone)]
pub struct TfliteTensor<'a> {
    /// Name.
    pub name: String,
    /// Shape.
    pub shape: Vec<usize>,
    /// Element type.
    pub dtype: TfliteType,
    /// Constant data (empty for activations).
    pub data: &'a [u8],
}

/// One operator.
#[derive(Debug, Clone)]
pub struct TfliteOp<'a> {
    /// Builtin operator code (TFLite's `BuiltinOperator`), e.g. 3 = CONV_2D.
    pub code: i64,
    /// Input tensor indices (-1 = none).
    pub inputs: Vec<i32>,
    /// Output tensor indices.
    pub outputs: Vec<i32>,
    /// The builtin options table, if any.
    pub options: Option<Table<'a>>,
}

/// The first subgraph of a model.
#[derive(Debug, Clone)]
pub struct TfliteModel<'a> {
    /// Tensors.
    pub tensors: Vec<TfliteTensor<'a>>,
    /// Operators in execution order.
    pub ops: Vec<TfliteOp<'a>>,
    /// Graph inputs.
    pub inputs: Vec<usize>,
    /// Graph outputs.
    pub outputs: Vec<usize>,
}

/// Reads the first subgraph of a `.tflite` file.
pub fn read_tflite(buf: &[u8]) -> Result<TfliteModel<'_>, TfliteError> {
    if buf.get(4..8) != Some(b"TFL3") {
        return Err(TfliteError::NotTflite);
    }
    let model = Table::at(buf, u32_at(buf, 0)? as usize);
    // Model: operator_codes 1, subgraphs 2, buffers 4.
    let codes = model
        .tables(1)?
        .iter()
        .map(|c| {
            // OperatorCode: deprecated_builtin_code (i8) 0, builtin_code (i32) 3; the larger wins.
            let old = c.int(0, 1, true, 0)?;
            let new = c.int(3, 4, true, 0)?;
            Ok(old.max(new))
        })
        .collect::<Result<Vec<_>, TfliteError>>()?;
    let buffers = model.tables(4)?;
    let sub = *model.tables(2)?.first().ok_or_else(|| corrupt("no subgraph"))?;
    let tensors = sub
        .tables(0)?
        .iter()
        .map(|t| {
            // Tensor: shape 0, type 1, buffer 2, name 3.
            let shape =
                t.ints(0)?.into_iter().map(|d| usize::try_from(d).map_err(|_| corrupt("negative dimension"))).collect::<Result<_, _>>()?;
            let dtype = match t.int(1, 1, true, 0)? {
                0 => TfliteType::F32,
                1 => TfliteType::F16,
                2 => TfliteType::I32,
                o => TfliteType::Other(o),
            };
            let b = t.int(2, 4, false, 0)? as usize;
            let data = match buffers.get(b) {
                Some(buffer) => buffer.bytes(0)?,
                None => return Err(corrupt("tensor names a missing buffer")),
            };
            Ok(TfliteTensor { name: t.string(3)?, shape, dtype, data })
        })
        .collect::<Result<Vec<_>, TfliteError>>()?;
    let ops = sub
        .tables(3)?
        .iter()
        .map(|o| {
            let idx = o.int(0, 4, false, 0)? as usize;
            let code = *codes.get(idx).ok_or_else(|| corrupt("operator names a missing code"))?;
            Ok(TfliteOp { code, inputs: o.ints(1)?, outputs: o.ints(2)?, options: o.table(4)? })
        })
        .collect::<Result<Vec<_>, TfliteError>>()?;
    let index = |v: Vec<i32>| -> Result<Vec<usize>, TfliteError> {
        v.into_iter().map(|i| usize::try_from(i).ok().filter(|&i| i < tensors.len()).ok_or_else(|| corrupt("graph io index"))).collect()
    };
    let inputs = index(sub.ints(1)?)?;
    let outputs = index(sub.ints(2)?)?;
    Ok(TfliteModel { tensors, ops, inputs, outputs })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn not_tflite_and_damaged_offsets_are_errors() {
        assert_eq!(read_tflite(b"short").unwrap_err(), TfliteError::NotTflite);
        // Identifier right, root offset pointing past the end.
        let mut b = vec![0xff, 0xff, 0, 0];
        b.extend_from_slice(b"TFL3");
        assert!(matches!(read_tflite(&b).unwrap_err(), TfliteError::Corrupt(_)));
    }
}
