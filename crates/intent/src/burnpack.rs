//! The weights section of a checkpoint, read without burn: burn 0.22's "burnpack" container as
//! its writer lays it out — a 10-byte header (magic `BURN` as a little-endian u32, a u16
//! version, a u32 metadata length), CBOR metadata (`tensors`: name -> dtype, shape,
//! `data_offsets` relative to the data section, optional `param_id`), then the data section
//! from the next 256-byte boundary. Beckon's files hold little-endian f32 tensors only, and
//! that is all this reads. Hostile bytes give an error naming what is wrong, never a panic, and
//! nothing is allocated beyond what the input itself holds.

use std::collections::BTreeMap;

/// `BURN`, as the writer stores it (a little-endian u32).
const MAGIC: u32 = 0x4255_524E;
/// The container version burn 0.22 writes.
const VERSION: u16 = 1;
const HEADER_LEN: usize = 10;
/// Where the data section starts: the first 256-byte boundary after the metadata.
const ALIGNMENT: usize = 256;
/// Nesting a checkpoint's metadata needs (map, descriptor, shape): anything deeper is refused
/// before it can exhaust the stack.
const MAX_DEPTH: usize = 8;

/// One tensor: its shape and values, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Tensor {
    /// Its dimensions.
    pub shape: Vec<usize>,
    /// Its values, row-major.
    pub values: Vec<f32>,
}

/// Every tensor of the weights bytes, by name; or what is wrong with them.
pub fn read(bytes: &[u8]) -> Result<BTreeMap<String, Tensor>, String> {
    if bytes.len() < HEADER_LEN {
        return Err("truncated (no burnpack header)".into());
    }
    let u32_at = |i: usize| u32::from_le_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
    if u32_at(0) != MAGIC {
        return Err("not burnpack weights (bad magic)".into());
    }
    let version = u16::from_le_bytes([bytes[4], bytes[5]]);
    if version != VERSION {
        return Err(format!("burnpack version {version} is not supported (this build reads {VERSION})"));
    }
    let metadata_len = u32_at(6) as usize;
    let metadata_end = HEADER_LEN.checked_add(metadata_len).filter(|&e| e <= bytes.len()).ok_or("truncated metadata")?;
    let mut cbor = Cbor { bytes: &bytes[HEADER_LEN..metadata_end], at: 0 };
    let metadata = cbor.value(0)?;
    let data_start = metadata_end.div_ceil(ALIGNMENT) * ALIGNMENT;
    let data = bytes.get(data_start..).unwrap_or_default();
    let tensors = metadata.field("tensors").and_then(Value::as_map).ok_or("metadata has no `tensors` map")?;
    let mut out = BTreeMap::new();
    for (name, descriptor) in tensors {
        let name = name.as_text().ok_or("a tensor name is not text")?;
        let tensor = tensor(descriptor, data).map_err(|e| format!("tensor `{name}`: {e}"))?;
        out.insert(name.to_owned(), tensor);
    }
    Ok(out)
}

fn tensor(descriptor: &Value, data: &[u8]) -> Result<Tensor, String> {
    match descriptor.field("dtype") {
        Some(Value::Text(t)) if t == "F32" => {}
        Some(Value::Text(t)) => return Err(format!("dtype {t} (only F32 is read)")),
        _ => return Err("dtype is missing or not one this build reads (only F32)".into()),
    }
    let shape: Vec<usize> = descriptor
        .field("shape")
        .and_then(Value::as_array)
        .ok_or("no shape")?
        .iter()
        .map(|d| d.as_uint().and_then(|d| usize::try_from(d).ok()).ok_or("a dimension is not a count"))
        .collect::<Result<_, _>>()?;
    let offsets = descriptor.field("data_offsets").and_then(Value::as_array).ok_or("no data_offsets")?;
    let [start, end] = offsets else { return Err("data_offsets is not (start, end)".into()) };
    let (start, end) = (start.as_uint().ok_or("bad start offset")?, end.as_uint().ok_or("bad end offset")?);
    let elements = shape.iter().try_fold(1usize, |n, &d| n.checked_mul(d)).ok_or("shape overflows")?;
    let len = elements.checked_mul(4).ok_or("shape overflows")?;
    let range = usize::try_from(start)
        .ok()
        .zip(usize::try_from(end).ok())
        .filter(|(s, e)| s <= e && e - s == len)
        .ok_or_else(|| format!("data_offsets {start}..{end} do not hold a {shape:?} f32 tensor"))?;
    let raw = data.get(range.0..range.1).ok_or("its data lies past the end of the file (truncated)")?;
    let values = raw.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
    Ok(Tensor { shape, values })
}

/// The CBOR values a burnpack's metadata uses.
#[derive(Debug)]
enum Value {
    Uint(u64),
    Other,
    Text(String),
    Array(Vec<Value>),
    Map(Vec<(Value, Value)>),
}

impl Value {
    fn as_uint(&self) -> Option<u64> {
        match self {
            Value::Uint(v) => Some(*v),
            _ => None,
        }
    }

    fn as_text(&self) -> Option<&str> {
        match self {
            Value::Text(t) => Some(t),
            _ => None,
        }
    }

    fn as_array(&self) -> Option<&[Value]> {
        match self {
            Value::Array(a) => Some(a),
            _ => None,
        }
    }

    fn as_map(&self) -> Option<&[(Value, Value)]> {
        match self {
            Value::Map(m) => Some(m),
            _ => None,
        }
    }

    fn field(&self, name: &str) -> Option<&Value> {
        self.as_map()?.iter().find(|(k, _)| k.as_text() == Some(name)).map(|(_, v)| v)
    }
}

/// A reader of definite-length CBOR (RFC 8949), the form burn's writer emits.
struct Cbor<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl Cbor<'_> {
    fn take(&mut self, n: usize) -> Result<&[u8], String> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.bytes.len()).ok_or("truncated metadata")?;
        let s = &self.bytes[self.at..end];
        self.at = end;
        Ok(s)
    }

    /// The argument of an initial byte's additional information `info`.
    fn argument(&mut self, info: u8) -> Result<u64, String> {
        Ok(match info {
            0..=23 => u64::from(info),
            24 => u64::from(self.take(1)?[0]),
            25 => self.take(2)?.iter().fold(0, |v, &b| (v << 8) | u64::from(b)),
            26 => self.take(4)?.iter().fold(0, |v, &b| (v << 8) | u64::from(b)),
            27 => self.take(8)?.iter().fold(0, |v, &b| (v << 8) | u64::from(b)),
            _ => return Err("metadata uses an indefinite or reserved CBOR length".into()),
        })
    }

    /// A count of items still to come: each takes at least a byte, so a count above what is
    /// left is a lie, refused before anything is allocated for it.
    fn count(&mut self, info: u8) -> Result<usize, String> {
        let n = self.argument(info)?;
        usize::try_from(n).ok().filter(|&n| n <= self.bytes.len() - self.at).ok_or_else(|| "truncated metadata".into())
    }

    fn value(&mut self, depth: usize) -> Result<Value, String> {
        if depth > MAX_DEPTH {
            return Err("metadata is nested too deeply".into());
        }
        let initial = self.take(1)?[0];
        let (major, info) = (initial >> 5, initial & 0x1f);
        Ok(match major {
            0 => Value::Uint(self.argument(info)?),
            1 => {
                self.argument(info)?;
                Value::Other
            }
            2 => {
                let n = self.count(info)?;
                self.take(n)?;
                Value::Other
            }
            3 => {
                let n = self.count(info)?;
                Value::Text(String::from_utf8(self.take(n)?.to_vec()).map_err(|_| "a metadata string is not UTF-8")?)
            }
            4 => {
                let n = self.count(info)?;
                Value::Array((0..n).map(|_| self.value(depth + 1)).collect::<Result<_, _>>()?)
            }
            5 => {
                let n = self.count(info)?;
                Value::Map((0..n).map(|_| Ok((self.value(depth + 1)?, self.value(depth + 1)?))).collect::<Result<_, String>>()?)
            }
            6 => {
                self.argument(info)?;
                self.value(depth + 1)?
            }
            _ => {
                // Simple values and floats: their argument bytes, nothing read from them.
                if info >= 24 {
                    self.argument(info)?;
                }
                Value::Other
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A burnpack as burn 0.22 writes one (its layout byte for byte, the CBOR by hand): two
    /// tensors, the second's data at the next aligned offset.
    fn pack(names: &[(&str, &[usize], &[f32])]) -> Vec<u8> {
        fn head(out: &mut Vec<u8>, major: u8, n: usize) {
            if n < 24 {
                out.push((major << 5) | n as u8);
            } else {
                out.push((major << 5) | 26);
                out.extend((n as u32).to_be_bytes());
            }
        }
        fn text(out: &mut Vec<u8>, s: &str) {
            head(out, 3, s.len());
            out.extend(s.as_bytes());
        }
        let (mut meta, mut data) = (Vec::new(), Vec::new());
        head(&mut meta, 5, 1);
        text(&mut meta, "tensors");
        head(&mut meta, 5, names.len());
        for (name, shape, values) in names {
            while !data.len().is_multiple_of(256) {
                data.push(0);
            }
            text(&mut meta, name);
            head(&mut meta, 5, 3);
            text(&mut meta, "dtype");
            text(&mut meta, "F32");
            text(&mut meta, "shape");
            head(&mut meta, 4, shape.len());
            shape.iter().for_each(|&d| head(&mut meta, 0, d));
            text(&mut meta, "data_offsets");
            head(&mut meta, 4, 2);
            head(&mut meta, 0, data.len());
            head(&mut meta, 0, data.len() + 4 * values.len());
            data.extend(values.iter().flat_map(|v| v.to_le_bytes()));
        }
        let mut out = MAGIC.to_le_bytes().to_vec();
        out.extend(VERSION.to_le_bytes());
        out.extend((meta.len() as u32).to_le_bytes());
        out.extend(meta);
        while !out.len().is_multiple_of(256) {
            out.push(0);
        }
        out.extend(data);
        out
    }

    #[test]
    fn tensors_are_read_by_name_with_their_shapes() {
        let bytes = pack(&[("a.weight", &[2, 3], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]), ("a.bias", &[3], &[-1.0, 0.5, 7.0])]);
        let t = read(&bytes).unwrap();
        assert_eq!(t["a.weight"], Tensor { shape: vec![2, 3], values: vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0] });
        assert_eq!(t["a.bias"].values, [-1.0, 0.5, 7.0]);
    }

    /// Every cut of a valid pack, and a lying shape, is an error, never a panic.
    #[test]
    fn damaged_packs_are_refused() {
        let bytes = pack(&[("w", &[4], &[1.0, 2.0, 3.0, 4.0])]);
        for cut in 0..bytes.len() {
            assert!(read(&bytes[..cut]).is_err(), "cut at {cut} read");
        }
        let lying = pack(&[("w", &[5], &[1.0, 2.0, 3.0, 4.0])]);
        assert!(read(&lying).unwrap_err().contains("do not hold a [5]"));
        let mut magic = bytes.clone();
        magic[0] ^= 1;
        assert!(read(&magic).unwrap_err().contains("bad magic"));
        // A map claiming 2^32 entries in a few bytes is refused before anything is allocated.
        let mut huge = MAGIC.to_le_bytes().to_vec();
        huge.extend(VERSION.to_le_bytes());
        huge.extend(5u32.to_le_bytes());
        huge.extend([0xba, 0xff, 0xff, 0xff, 0xff]);
        assert!(read(&huge).unwrap_err().contains("truncated"));
    }
}
