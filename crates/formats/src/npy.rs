//! `.npy` arrays and `.npz` archives (numpy's `save`, `savez`, `savez_compressed`).
//!
//! Object arrays (`dtype=object`) are pickles; they go through the data-only reader in
//! [`crate::pickle`], so loading never executes anything the file names.

use crate::array::{ArrayData, Dtype, DtypeKind, NdArray};
use crate::pickle::{unpickle, PickleError, Value};
use crate::zip::{ZipArchive, ZipError};

/// Why an `.npy` or `.npz` could not be read.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum NpyError {
    /// The zip container is broken.
    #[error(transparent)]
    Zip(#[from] ZipError),
    /// The magic string `\x93NUMPY` is missing.
    #[error("not a .npy array (bad magic)")]
    BadMagic,
    /// A format version other than 1.0, 2.0 or 3.0.
    #[error("unsupported .npy format version {0}.{1}")]
    UnsupportedVersion(u8, u8),
    /// The header dict is not what numpy writes.
    #[error("bad .npy header: {0}")]
    BadHeader(String),
    /// The data is shorter or longer than the header promises.
    #[error(".npy data has {got} bytes, header promises {want} (truncated?)")]
    SizeMismatch {
        /// Bytes present.
        got: usize,
        /// Bytes the header needs.
        want: usize,
    },
    /// The object payload is not a valid data-only pickle.
    #[error("object array pickle: {0}")]
    Pickle(#[from] PickleError),
    /// The pickle decoded, but not to an array matching the header.
    #[error("object array pickle holds {0}, not the array the header describes")]
    PickleMismatch(String),
}

/// The header of an `.npy` array.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NpyHeader {
    /// Element type.
    pub dtype: Dtype,
    /// Column-major data.
    pub fortran_order: bool,
    /// Dimensions.
    pub shape: Vec<usize>,
}

/// Reads an `.npy` array from bytes.
pub fn read_npy(bytes: &[u8]) -> Result<NdArray, NpyError> {
    let (header, payload) = split_header(bytes)?;
    let count =
        header.shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d)).ok_or_else(|| NpyError::BadHeader("shape too large".into()))?;
    if header.dtype.kind == DtypeKind::Object {
        let value = unpickle(payload)?;
        let Value::Array(array) = value else {
            return Err(NpyError::PickleMismatch(value.type_name().to_owned()));
        };
        if array.shape != header.shape || array.dtype.kind != DtypeKind::Object {
            return Err(NpyError::PickleMismatch(format!("an array of shape {:?} and dtype {}", array.shape, array.dtype.descr())));
        }
        return Ok(array);
    }
    let want = count.checked_mul(header.dtype.item_size).ok_or_else(|| NpyError::BadHeader("shape too large".into()))?;
    if payload.len() != want {
        return Err(NpyError::SizeMismatch { got: payload.len(), want });
    }
    Ok(NdArray { dtype: header.dtype, shape: header.shape, fortran_order: header.fortran_order, data: ArrayData::Raw(payload.to_vec()) })
}

/// Reads every `.npy` member of an `.npz` archive, in archive order, keyed by name without `.npy`.
pub fn read_npz(bytes: &[u8]) -> Result<Vec<(String, NdArray)>, NpyError> {
    let archive = ZipArchive::parse(bytes)?;
    let mut out = Vec::new();
    for entry in archive.entries() {
        let Some(key) = entry.name.strip_suffix(".npy") else { continue };
        let member = archive.read_entry(entry)?;
        out.push((key.to_owned(), read_npy(&member)?));
    }
    Ok(out)
}

fn split_header(bytes: &[u8]) -> Result<(NpyHeader, &[u8]), NpyError> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(NpyError::BadMagic);
    }
    let (major, minor) = (bytes[6], bytes[7]);
    let (len, start): (usize, usize) = match major {
        1 => (usize::from(u16::from_le_bytes([bytes[8], bytes[9]])), 10),
        2 | 3 => {
            let b = bytes.get(8..12).ok_or(NpyError::BadMagic)?;
            (u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize, 12)
        }
        _ => return Err(NpyError::UnsupportedVersion(major, minor)),
    };
    let end = start.checked_add(len).filter(|&e| e <= bytes.len()).ok_or_else(|| NpyError::BadHeader("header runs past the end".into()))?;
    let text = std::str::from_utf8(&bytes[start..end]).map_err(|_| NpyError::BadHeader("not text".into()))?;
    Ok((parse_header(text)?, &bytes[end..]))
}

/// Parses numpy's header: a Python dict literal such as
/// `{'descr': '<f4', 'fortran_order': False, 'shape': (3, 4), }`.
pub fn parse_header(text: &str) -> Result<NpyHeader, NpyError> {
    let bad = |w: &str| NpyError::BadHeader(format!("{w} in `{}`", text.trim_end()));
    let mut p = Lit { s: text.trim().as_bytes(), i: 0 };
    p.expect(b'{').ok_or_else(|| bad("expected `{`"))?;
    let (mut descr, mut fortran, mut shape) = (None, None, None);
    loop {
        p.ws();
        if p.eat(b'}') {
            break;
        }
        let key = p.string().ok_or_else(|| bad("expected a quoted key"))?;
        p.ws();
        p.expect(b':').ok_or_else(|| bad("expected `:`"))?;
        p.ws();
        match key.as_str() {
            "descr" => descr = Some(p.string().ok_or_else(|| bad("descr must be a string (structured dtypes are not supported)"))?),
            "fortran_order" => fortran = Some(p.boolean().ok_or_else(|| bad("fortran_order must be True or False"))?),
            "shape" => shape = Some(p.int_tuple().ok_or_else(|| bad("shape must be a tuple of ints"))?),
            _ => return Err(bad(&format!("unknown key `{key}`"))),
        }
        p.ws();
        if !p.eat(b',') {
            p.ws();
            p.expect(b'}').ok_or_else(|| bad("expected `,` or `}`"))?;
            break;
        }
    }
    let descr = descr.ok_or_else(|| bad("missing descr"))?;
    let dtype = Dtype::from_descr(&descr).map_err(|e| NpyError::BadHeader(e.to_string()))?;
    Ok(NpyHeader {
        dtype,
        fortran_order: fortran.ok_or_else(|| bad("missing fortran_order"))?,
        shape: shape.ok_or_else(|| bad("missing shape"))?,
    })
}

/// A tiny cursor over a Python literal.
struct Lit<'a> {
    s: &'a [u8],
    i: usize,
}

impl Lit<'_> {
    fn ws(&mut self) {
        while self.s.get(self.i).is_some_and(|c| c.is_ascii_whitespace()) {
            self.i += 1;
        }
    }
    fn eat(&mut self, c: u8) -> bool {
        let hit = self.s.get(self.i) == Some(&c);
        if hit {
            self.i += 1;
        }
        hit
    }
    fn expect(&mut self, c: u8) -> Option<()> {
        self.eat(c).then_some(())
    }
    fn string(&mut self) -> Option<String> {
        let q = *self.s.get(self.i)?;
        if q != b'\'' && q != b'"' {
            return None;
        }
        let start = self.i + 1;
        let len = self.s.get(start..)?.iter().position(|&c| c == q)?;
        self.i = start + len + 1;
        String::from_utf8(self.s[start..start + len].to_vec()).ok()
    }
    fn boolean(&mut self) -> Option<bool> {
        for (word, v) in [(&b"True"[..], true), (&b"False"[..], false)] {
            if self.s.get(self.i..self.i + word.len()) == Some(word) {
                self.i += word.len();
                return Some(v);
            }
        }
        None
    }
    fn int_tuple(&mut self) -> Option<Vec<usize>> {
        self.expect(b'(')?;
        let mut dims = Vec::new();
        loop {
            self.ws();
            if self.eat(b')') {
                return Some(dims);
            }
            let start = self.i;
            while self.s.get(self.i).is_some_and(u8::is_ascii_digit) {
                self.i += 1;
            }
            dims.push(std::str::from_utf8(&self.s[start..self.i]).ok()?.parse().ok()?);
            self.ws();
            if !self.eat(b',') {
                self.ws();
                self.expect(b')')?;
                return Some(dims);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn headers_as_numpy_writes_them() {
        let h = parse_header("{'descr': '<f4', 'fortran_order': False, 'shape': (3, 4), }          \n").unwrap();
        assert_eq!(h.shape, vec![3, 4]);
        assert_eq!(h.dtype.descr(), "<f4");
        assert!(!h.fortran_order);
        assert_eq!(parse_header("{'descr': '|O', 'fortran_order': True, 'shape': (130,), }").unwrap().shape, vec![130]);
        assert_eq!(parse_header("{'shape': (), 'descr': '<i8', 'fortran_order': False}").unwrap().shape, Vec::<usize>::new());
        assert!(parse_header("{'descr': [('a', '<f4')], 'fortran_order': False, 'shape': (1,), }").is_err());
        assert!(parse_header("{'descr': '<f4', 'shape': (1,), }").is_err());
        assert!(parse_header("{'descr': '<f4', 'fortran_order': False, 'shape': (-1,), }").is_err());
    }

    #[test]
    fn a_plain_npy_round_trips_and_a_short_one_fails() {
        let header = "{'descr': '<i2', 'fortran_order': False, 'shape': (2,), }";
        let mut b = b"\x93NUMPY\x01\x00".to_vec();
        b.extend_from_slice(&(header.len() as u16).to_le_bytes());
        b.extend_from_slice(header.as_bytes());
        b.extend_from_slice(&[5, 0, 0xfb, 0xff]);
        assert_eq!(read_npy(&b).unwrap().to_f64_vec().unwrap(), vec![5.0, -5.0]);
        assert_eq!(read_npy(&b[..b.len() - 1]), Err(NpyError::SizeMismatch { got: 3, want: 4 }));
        assert_eq!(read_npy(b"\x93NUMPX\x01\x00\x00\x00"), Err(NpyError::BadMagic));
    }
}
