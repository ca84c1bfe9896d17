//! A read-only HDF5 reader for the subset Keras/h5py files use: superblock 0/1, version-1
//! object headers, symbol-table groups (v1 B-trees, local heaps), contiguous or compact datasets
//! of little/big-endian integers and floats, and attributes holding numbers, fixed-length or
//! variable-length strings (global heap). Anything else is an error naming the feature, so a
//! file written by newer HDF5 options fails loudly instead of being misread.
//!
//! Every address and length is checked against the file before use; recursion and message
//! counts are bounded.

use std::collections::HashSet;

/// What can go wrong reading HDF5.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum Hdf5Error {
    /// No HDF5 signature at 0, 512, 1024, ...
    #[error("not an HDF5 file (no signature)")]
    NotHdf5,
    /// A structure points outside the file or has a wrong signature.
    #[error("corrupt HDF5 file: {0}")]
    Corrupt(String),
    /// A feature outside the supported subset.
    #[error("unsupported HDF5 feature: {0}")]
    Unsupported(String),
    /// A path that does not exist.
    #[error("no HDF5 object `{0}`")]
    NotFound(String),
    /// An attribute that does not exist.
    #[error("HDF5 object `{0}` has no attribute `{1}`")]
    NoAttribute(String, String),
}

fn corrupt(what: impl Into<String>) -> Hdf5Error {
    Hdf5Error::Corrupt(what.into())
}

const SIGNATURE: &[u8; 8] = b"\x89HDF\r\n\x1a\n";
const UNDEFINED: u64 = u64::MAX;
/// Bounds against hostile files: B-tree depth, continuation blocks, messages per header.
const MAX_DEPTH: usize = 32;
const MAX_MESSAGES: usize = 65_536;

/// An element type, as far as we read them.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Datatype {
    Int { size: usize, signed: bool, big_endian: bool },
    Float { size: usize, big_endian: bool },
    FixedString { size: usize },
    VarString,
}

/// An attribute's value.
#[derive(Debug, Clone, PartialEq)]
pub enum AttrValue {
    /// Strings (fixed- or variable-length), one per element.
    Strings(Vec<String>),
    /// Numbers, one per element, as f64.
    Numbers(Vec<f64>),
}

/// An HDF5 file over borrowed bytes.
#[derive(Debug)]
pub struct Hdf5File<'a> {
    data: &'a [u8],
    base: u64,
    offset_size: usize,
    length_size: usize,
    root: u64,
}

#[derive(Debug)]
struct Message {
    kind: u16,
    start: usize,
    len: usize,
}

struct Cursor<'f, 'a> {
    file: &'f Hdf5File<'a>,
    at: usize,
    end: usize,
}

impl Cursor<'_, '_> {
    fn bytes(&mut self, n: usize) -> Result<&[u8], Hdf5Error> {
        let e = self.at.checked_add(n).filter(|&e| e <= self.end).ok_or_else(|| corrupt("structure runs past its end"))?;
        let s = &self.file.data[self.at..e];
        self.at = e;
        Ok(s)
    }
    fn uint(&mut self, n: usize) -> Result<u64, Hdf5Error> {
        let b = self.bytes(n)?;
        Ok(b.iter().rev().fold(0u64, |acc, &x| (acc << 8) | u64::from(x)))
    }
    fn u8(&mut self) -> Result<u8, Hdf5Error> {
        Ok(self.bytes(1)?[0])
    }
    fn offset(&mut self) -> Result<u64, Hdf5Error> {
        let n = self.file.offset_size;
        let v = self.uint(n)?;
        Ok(if n < 8 && v == (1u64 << (8 * n)) - 1 { UNDEFINED } else { v })
    }
    fn length(&mut self) -> Result<u64, Hdf5Error> {
        self.uint(self.file.length_size)
    }
    fn skip(&mut self, n: usize) -> Result<(), Hdf5Error> {
        self.bytes(n).map(|_| ())
    }
}

fn to_usize(v: u64) -> Result<usize, Hdf5Error> {
    usize::try_from(v).map_err(|_| corrupt("value does not fit in memory"))
}

impl<'a> Hdf5File<'a> {
    /// Parses the superblock.
    pub fn open(data: &'a [u8]) -> Result<Self, Hdf5Error> {
        let mut at = 0usize;
        while data.get(at..at + 8) != Some(SIGNATURE) {
            at = if at == 0 { 512 } else { at.checked_mul(2).ok_or(Hdf5Error::NotHdf5)? };
            if at + 8 > data.len() {
                return Err(Hdf5Error::NotHdf5);
            }
        }
        let version = *data.get(at + 8).ok_or(Hdf5Error::NotHdf5)?;
        if version > 1 {
            return Err(Hdf5Error::Unsupported(format!("superblock version {version} (written with libver latest?)")));
        }
        let offset_size = usize::from(*data.get(at + 13).ok_or_else(|| corrupt("superblock"))?);
        let length_size = usize::from(*data.get(at + 14).ok_or_else(|| corrupt("superblock"))?);
        if ![2, 4, 8].contains(&offset_size) || ![2, 4, 8].contains(&length_size) {
            return Err(corrupt("superblock offset/length sizes"));
        }
        let mut file = Self { data, base: 0, offset_size, length_size, root: 0 };
        // v0: 24 fixed bytes; v1 adds 4 (indexed storage K + reserved).
        let fixed = if version == 0 { 24 } else { 28 };
        let mut c = Cursor { file: &file, at: at + fixed, end: data.len() };
        let base = c.offset()?;
        let _free_space = c.offset()?;
        let _eof = c.offset()?;
        let _driver = c.offset()?;
        // Root group symbol table entry: link name offset, object header address, ...
        let _name = c.offset()?;
        let root = c.offset()?;
        file.base = if base == UNDEFINED { 0 } else { base };
        file.root = root;
        Ok(file)
    }

    fn addr(&self, a: u64) -> Result<usize, Hdf5Error> {
        let p = a.checked_add(self.base).ok_or_else(|| corrupt("address overflows"))?;
        let p = to_usize(p)?;
        if p >= self.data.len() {
            return Err(corrupt(format!("address {a:#x} lies outside the file")));
        }
        Ok(p)
    }

    fn cursor(&self, a: u64) -> Result<Cursor<'_, 'a>, Hdf5Error> {
        Ok(Cursor { file: self, at: self.addr(a)?, end: self.data.len() })
    }

    /// The messages of the version-1 object header at `a` (continuations followed).
    fn messages(&self, a: u64) -> Result<Vec<Message>, Hdf5Error> {
        let mut c = self.cursor(a)?;
        if self.data.get(c.at..c.at + 4) == Some(b"OHDR") {
            return Err(Hdf5Error::Unsupported("version-2 object headers".into()));
        }
        let version = c.u8()?;
        if version != 1 {
            return Err(corrupt(format!("object header version {version} at {a:#x}")));
        }
        c.skip(1)?;
        // The message count is not trusted: blocks are walked to their end, up to MAX_MESSAGES.
        let _count = c.uint(2)?;
        c.skip(4)?;
        let size = to_usize(c.uint(4)?)?;
        c.skip(4)?; // align to 8
        let mut blocks = vec![(c.at, size)];
        let mut out = Vec::new();
        let mut seen = HashSet::new();
        while let Some((start, len)) = blocks.pop() {
            if !seen.insert(start) || out.len() > MAX_MESSAGES {
                return Err(corrupt("object header continuations loop"));
            }
            let end = start.checked_add(len).filter(|&e| e <= self.data.len()).ok_or_else(|| corrupt("object header past the end"))?;
            let mut m = Cursor { file: self, at: start, end };
            while m.at + 8 <= end && out.len() < MAX_MESSAGES {
                let kind = m.uint(2)? as u16;
                let mlen = m.uint(2)? as usize;
                m.skip(4)?; // flags, reserved
                let body = m.at;
                m.skip(mlen)?;
                if kind == 0x0010 {
                    let mut cc = Cursor { file: self, at: body, end: body + mlen };
                    let off = cc.offset()?;
                    let l = to_usize(cc.length()?)?;
                    blocks.push((self.addr(off)?, l));
                } else if kind != 0 {
                    out.push(Message { kind, start: body, len: mlen });
                }
            }
        }
        Ok(out)
    }

    /// Children (name, object header address) of the group at `a`.
    fn group_entries(&self, a: u64) -> Result<Vec<(String, u64)>, Hdf5Error> {
        let msgs = self.messages(a)?;
        let st = msgs.iter().find(|m| m.kind == 0x0011);
        let Some(st) = st else {
            if msgs.iter().any(|m| m.kind == 0x0006 || m.kind == 0x0002) {
                return Err(Hdf5Error::Unsupported("link-message groups (new-style)".into()));
            }
            return Err(corrupt(format!("object at {a:#x} is not a group")));
        };
        let mut c = Cursor { file: self, at: st.start, end: st.start + st.len };
        let btree = c.offset()?;
        let heap = c.offset()?;
        let heap_data = self.local_heap(heap)?;
        let mut out = Vec::new();
        self.btree_group(btree, heap_data, &mut out, 0)?;
        Ok(out)
    }

    fn local_heap(&self, a: u64) -> Result<(usize, usize), Hdf5Error> {
        let mut c = self.cursor(a)?;
        if c.bytes(4)? != b"HEAP" {
            return Err(corrupt("local heap signature"));
        }
        c.skip(4)?;
        let size = to_usize(c.length()?)?;
        let _free = c.length()?;
        let data = self.addr(c.offset()?)?;
        if data.checked_add(size).is_none_or(|e| e > self.data.len()) {
            return Err(corrupt("local heap past the end"));
        }
        Ok((data, size))
    }

    fn heap_name(&self, heap: (usize, usize), offset: u64) -> Result<String, Hdf5Error> {
        let off = to_usize(offset)?;
        let seg = &self.data[heap.0..heap.0 + heap.1];
        let s = seg.get(off..).ok_or_else(|| corrupt("link name outside its heap"))?;
        let n = s.iter().position(|&b| b == 0).ok_or_else(|| corrupt("unterminated link name"))?;
        String::from_utf8(s[..n].to_vec()).map_err(|_| corrupt("link name is not UTF-8"))
    }

    fn btree_group(&self, a: u64, heap: (usize, usize), out: &mut Vec<(String, u64)>, depth: usize) -> Result<(), Hdf5Error> {
        if depth > MAX_DEPTH {
            return Err(corrupt("group B-tree too deep"));
        }
        let mut c = self.cursor(a)?;
        match c.bytes(4)? {
            b"TREE" => {
                let node_type = c.u8()?;
                let level = c.u8()?;
                let used = c.uint(2)? as usize;
                if node_type != 0 {
                    return Err(corrupt("group B-tree of chunk type"));
                }
                c.offset()?;
                c.offset()?;
                for _ in 0..used {
                    c.length()?; // key
                    let child = c.offset()?;
                    if level > 0 {
                        self.btree_group(child, heap, out, depth + 1)?;
                    } else {
                        self.symbol_node(child, heap, out)?;
                    }
                }
                Ok(())
            }
            _ => Err(corrupt("group B-tree signature")),
        }
    }

    fn symbol_node(&self, a: u64, heap: (usize, usize), out: &mut Vec<(String, u64)>) -> Result<(), Hdf5Error> {
        let mut c = self.cursor(a)?;
        if c.bytes(4)? != b"SNOD" {
            return Err(corrupt("symbol table node signature"));
        }
        c.skip(2)?;
        let n = c.uint(2)? as usize;
        for _ in 0..n {
            let name = c.offset()?;
            let header = c.offset()?;
            c.skip(4 + 4 + 16)?;
            out.push((self.heap_name(heap, name)?, header));
        }
        Ok(())
    }

    fn resolve(&self, path: &str) -> Result<u64, Hdf5Error> {
        let mut a = self.root;
        for part in path.split('/').filter(|p| !p.is_empty()) {
            a = self
                .group_entries(a)?
                .into_iter()
                .find(|(n, _)| n == part)
                .map(|(_, h)| h)
                .ok_or_else(|| Hdf5Error::NotFound(path.to_owned()))?;
        }
        Ok(a)
    }

    /// Names of the members of the group at `path` (`""` or `/` is the root).
    pub fn children(&self, path: &str) -> Result<Vec<String>, Hdf5Error> {
        Ok(self.group_entries(self.resolve(path)?)?.into_iter().map(|(n, _)| n).collect())
    }

    fn datatype(&self, c: &mut Cursor<'_, 'a>) -> Result<Datatype, Hdf5Error> {
        let cv = c.u8()?;
        let bits = c.bytes(3)?.to_vec();
        let size = to_usize(c.uint(4)?)?;
        let class = cv & 0x0f;
        Ok(match class {
            0 => {
                c.skip(4)?;
                Datatype::Int { size, signed: bits[0] & 0x08 != 0, big_endian: bits[0] & 1 != 0 }
            }
            1 => {
                c.skip(12)?;
                if ![4, 8].contains(&size) {
                    return Err(Hdf5Error::Unsupported(format!("{size}-byte floats")));
                }
                Datatype::Float { size, big_endian: bits[0] & 1 != 0 }
            }
            3 => Datatype::FixedString { size },
            9 if bits[0] & 0x0f == 1 => {
                // Base type follows; for strings it is a 1-byte char type we do not need.
                Datatype::VarString
            }
            other => return Err(Hdf5Error::Unsupported(format!("datatype class {other}"))),
        })
    }

    fn dataspace(&self, c: &mut Cursor<'_, 'a>) -> Result<Vec<usize>, Hdf5Error> {
        let version = c.u8()?;
        let rank = usize::from(c.u8()?);
        let flags = c.u8()?;
        match version {
            1 => c.skip(5)?,
            2 => {
                let kind = c.u8()?;
                if kind == 2 {
                    return Ok(vec![0]);
                }
            }
            v => return Err(Hdf5Error::Unsupported(format!("dataspace version {v}"))),
        }
        let dims = (0..rank).map(|_| c.length().and_then(to_usize)).collect::<Result<Vec<_>, _>>()?;
        if flags & 1 != 0 {
            for _ in 0..rank {
                c.length()?;
            }
        }
        Ok(dims)
    }

    fn element_count(dims: &[usize]) -> Result<usize, Hdf5Error> {
        dims.iter().try_fold(1usize, |a, &d| a.checked_mul(d)).ok_or_else(|| corrupt("dataspace too large"))
    }

    fn numbers(&self, t: &Datatype, raw: &[u8], n: usize) -> Result<Vec<f64>, Hdf5Error> {
        let size = match *t {
            Datatype::Int { size, .. } | Datatype::Float { size, .. } => size,
            _ => return Err(corrupt("numbers of a string type")),
        };
        if size == 0 || size > 8 || raw.len() < n.checked_mul(size).ok_or_else(|| corrupt("data too large"))? {
            return Err(corrupt("data shorter than its dataspace"));
        }
        Ok(raw[..n * size]
            .chunks_exact(size)
            .map(|b| {
                let le: Vec<u8> = match *t {
                    Datatype::Int { big_endian: true, .. } | Datatype::Float { big_endian: true, .. } => b.iter().rev().copied().collect(),
                    _ => b.to_vec(),
                };
                let mut a = [0u8; 8];
                a[..size].copy_from_slice(&le);
                match *t {
                    Datatype::Float { size: 4, .. } => f64::from(f32::from_le_bytes([a[0], a[1], a[2], a[3]])),
                    Datatype::Float { .. } => f64::from_le_bytes(a),
                    Datatype::Int { signed: true, .. } => {
                        let shift = 64 - 8 * size as u32;
                        ((u64::from_le_bytes(a) << shift) as i64 >> shift) as f64
                    }
                    _ => u64::from_le_bytes(a) as f64,
                }
            })
            .collect())
    }

    fn strings(&self, t: &Datatype, raw: &[u8], n: usize) -> Result<Vec<String>, Hdf5Error> {
        match *t {
            Datatype::FixedString { size } => {
                if raw.len() < n.checked_mul(size).ok_or_else(|| corrupt("data too large"))? {
                    return Err(corrupt("string data shorter than its dataspace"));
                }
                Ok((0..n)
                    .map(|i| {
                        let s = &raw[i * size..(i + 1) * size];
                        let end = s.iter().position(|&b| b == 0).unwrap_or(s.len());
                        String::from_utf8_lossy(&s[..end]).trim_end().to_owned()
                    })
                    .collect())
            }
            Datatype::VarString => {
                let item = 4 + self.offset_size + 4;
                if raw.len() < n.checked_mul(item).ok_or_else(|| corrupt("data too large"))? {
                    return Err(corrupt("string data shorter than its dataspace"));
                }
                (0..n)
                    .map(|i| {
                        let r = &raw[i * item..(i + 1) * item];
                        let le = |b: &[u8]| b.iter().rev().fold(0u64, |acc, &x| (acc << 8) | u64::from(x));
                        let len = to_usize(le(&r[..4]))?;
                        let heap = le(&r[4..4 + self.offset_size]);
                        let index = le(&r[4 + self.offset_size..]);
                        let bytes = self.global_heap_object(heap, index)?;
                        let bytes = bytes.get(..len).ok_or_else(|| corrupt("string longer than its heap object"))?;
                        Ok(String::from_utf8_lossy(bytes).into_owned())
                    })
                    .collect()
            }
            _ => Err(corrupt("strings of a numeric type")),
        }
    }

    fn global_heap_object(&self, a: u64, index: u64) -> Result<&'a [u8], Hdf5Error> {
        let mut c = self.cursor(a)?;
        if c.bytes(4)? != b"GCOL" {
            return Err(corrupt("global heap signature"));
        }
        c.skip(4)?;
        let size = to_usize(c.length()?)?;
        let start = self.addr(a)?;
        c.end = start.checked_add(size).filter(|&e| e <= self.data.len()).ok_or_else(|| corrupt("global heap past the end"))?;
        while c.at + 8 + self.length_size <= c.end {
            let i = c.uint(2)?;
            c.skip(6)?;
            let len = to_usize(c.length()?)?;
            if i == 0 {
                break;
            }
            let body = c.at;
            c.skip(len.checked_add(7).ok_or_else(|| corrupt("heap object size"))? / 8 * 8)?;
            if i == index {
                let data: &'a [u8] = self.data;
                return Ok(&data[body..body + len]);
            }
        }
        Err(corrupt(format!("global heap object {index} not found")))
    }

    /// An attribute of the object at `path`.
    pub fn attribute(&self, path: &str, name: &str) -> Result<AttrValue, Hdf5Error> {
        for m in self.messages(self.resolve(path)?)?.iter().filter(|m| m.kind == 0x000c) {
            let mut c = Cursor { file: self, at: m.start, end: m.start + m.len };
            let version = c.u8()?;
            c.skip(1)?;
            let name_len = c.uint(2)? as usize;
            let type_len = c.uint(2)? as usize;
            let space_len = c.uint(2)? as usize;
            if version == 3 {
                c.skip(1)?;
            }
            let pad = |n: usize| if version == 1 { n.div_ceil(8) * 8 } else { n };
            let raw_name = c.bytes(pad(name_len))?;
            let end = raw_name.iter().position(|&b| b == 0).unwrap_or(raw_name.len().min(name_len));
            if &raw_name[..end] != name.as_bytes() {
                continue;
            }
            let type_start = c.at;
            let t = self.datatype(&mut c)?;
            c.at = type_start + pad(type_len);
            let space_start = c.at;
            let dims = self.dataspace(&mut c)?;
            c.at = space_start + pad(space_len);
            let n = Self::element_count(&dims)?;
            let raw = &self.data[c.at.min(c.end)..c.end];
            return Ok(match t {
                Datatype::FixedString { .. } | Datatype::VarString => AttrValue::Strings(self.strings(&t, raw, n)?),
                _ => AttrValue::Numbers(self.numbers(&t, raw, n)?),
            });
        }
        Err(Hdf5Error::NoAttribute(path.to_owned(), name.to_owned()))
    }

    /// A numeric dataset as f32 (row-major) with its shape.
    pub fn dataset_f32(&self, path: &str) -> Result<(Vec<usize>, Vec<f32>), Hdf5Error> {
        let msgs = self.messages(self.resolve(path)?)?;
        let find = |kind: u16| msgs.iter().find(|m| m.kind == kind).ok_or_else(|| corrupt(format!("`{path}` is not a dataset")));
        let (tm, sm, lm) = (find(0x0003)?, find(0x0001)?, find(0x0008)?);
        let t = self.datatype(&mut Cursor { file: self, at: tm.start, end: tm.start + tm.len })?;
        let dims = self.dataspace(&mut Cursor { file: self, at: sm.start, end: sm.start + sm.len })?;
        let n = Self::element_count(&dims)?;
        let mut c = Cursor { file: self, at: lm.start, end: lm.start + lm.len };
        let version = c.u8()?;
        let raw: &[u8] = match version {
            3 => match c.u8()? {
                0 => {
                    let size = c.uint(2)? as usize;
                    c.bytes(size)?
                }
                1 => {
                    let a = c.offset()?;
                    let size = to_usize(c.length()?)?;
                    if a == UNDEFINED {
                        return Err(corrupt(format!("`{path}` has no data written")));
                    }
                    let s = self.addr(a)?;
                    self.data
                        .get(s..s.checked_add(size).ok_or_else(|| corrupt("dataset size"))?)
                        .ok_or_else(|| corrupt("dataset past the end"))?
                }
                2 => return Err(Hdf5Error::Unsupported(format!("chunked dataset `{path}`"))),
                k => return Err(corrupt(format!("layout class {k}"))),
            },
            v => return Err(Hdf5Error::Unsupported(format!("data layout message version {v}"))),
        };
        let values = self.numbers(&t, raw, n)?;
        Ok((dims, values.into_iter().map(|v| v as f32).collect()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn not_hdf5_and_truncated_files_are_errors() {
        assert_eq!(Hdf5File::open(b"not an hdf5 file at all").unwrap_err(), Hdf5Error::NotHdf5);
        let mut sb = SIGNATURE.to_vec();
        sb.extend_from_slice(&[0, 0, 0, 0, 0, 8, 8, 0]);
        // Superblock cut short after the sizes.
        assert!(matches!(Hdf5File::open(&sb).unwrap_err(), Hdf5Error::Corrupt(_)));
        let mut v2 = SIGNATURE.to_vec();
        v2.extend_from_slice(&[2, 8, 8, 0]);
        assert!(matches!(Hdf5File::open(&v2).unwrap_err(), Hdf5Error::Unsupported(_)));
    }
}
