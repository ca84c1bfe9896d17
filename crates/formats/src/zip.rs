//! A read-only zip archive reader: enough for `.npz` (numpy) and `.pt` (PyTorch) files.
//!
//! Only the central directory is trusted for sizes; every member's CRC-32 is checked on read, so a
//! corrupt or truncated archive is reported, never silently decoded. Methods: stored (0) and
//! deflate (8). Zip64 sizes and offsets are understood (numpy always writes a zip64 extra field).

use std::borrow::Cow;

/// What can go wrong reading a zip archive.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum ZipError {
    /// The end-of-central-directory record is missing: not a zip, or cut short.
    #[error("not a zip archive (no end-of-central-directory record; truncated?)")]
    NoEndOfCentralDirectory,
    /// A structure points outside the file or has a wrong signature.
    #[error("corrupt zip archive: {0}")]
    Corrupt(String),
    /// The archive has no member of that name.
    #[error("zip archive has no member `{0}`")]
    MissingMember(String),
    /// A compression method other than stored or deflate.
    #[error("zip member `{name}` uses compression method {method}; only stored (0) and deflate (8) are supported")]
    UnsupportedMethod {
        /// Member name.
        name: String,
        /// The zip method number.
        method: u16,
    },
    /// Encrypted members cannot be read.
    #[error("zip member `{0}` is encrypted")]
    Encrypted(String),
    /// Decompressed bytes do not match the recorded checksum or size.
    #[error("zip member `{0}` is corrupt (CRC-32 or size mismatch)")]
    ChecksumMismatch(String),
    /// A member declares more bytes than the reader's budget.
    #[error("zip member `{name}` inflates to {bytes} bytes, more than the {limit}-byte budget")]
    TooLarge {
        /// Member name.
        name: String,
        /// Its declared size.
        bytes: u64,
        /// The budget.
        limit: u64,
    },
    /// Two members share a name.
    #[error("zip archive has two members named `{0}`")]
    DuplicateMember(String),
}

const EOCD_SIGNATURE: u32 = 0x0605_4b50;
const ZIP64_EOCD_LOCATOR_SIGNATURE: u32 = 0x0706_4b50;
const ZIP64_EOCD_SIGNATURE: u32 = 0x0606_4b50;
const CENTRAL_SIGNATURE: u32 = 0x0201_4b50;
const LOCAL_SIGNATURE: u32 = 0x0403_4b50;
const EOCD_LEN: usize = 22;
/// The EOCD is followed by a comment of at most 65,535 bytes.
const MAX_EOCD_SEARCH: usize = EOCD_LEN + u16::MAX as usize;

/// One member as the central directory describes it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ZipEntry {
    /// Path inside the archive (UTF-8, or lossily decoded).
    pub name: String,
    /// Compression method (0 stored, 8 deflate).
    pub method: u16,
    /// General-purpose flags; bit 0 means encrypted.
    pub flags: u16,
    /// CRC-32 of the uncompressed bytes.
    pub crc32: u32,
    /// Size in the archive.
    pub compressed_size: u64,
    /// Size once decompressed.
    pub uncompressed_size: u64,
    /// Offset of the member's local header.
    pub local_header_offset: u64,
}

/// A zip archive over borrowed bytes.
#[derive(Debug)]
pub struct ZipArchive<'a> {
    data: &'a [u8],
    entries: Vec<ZipEntry>,
}

fn u16_at(data: &[u8], at: usize) -> Option<u16> {
    data.get(at..at.checked_add(2)?).map(|b| u16::from_le_bytes([b[0], b[1]]))
}

fn u32_at(data: &[u8], at: usize) -> Option<u32> {
    data.get(at..at.checked_add(4)?).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
}

fn u64_at(data: &[u8], at: usize) -> Option<u64> {
    let b = data.get(at..at.checked_add(8)?)?;
    let mut a = [0u8; 8];
    a.copy_from_slice(b);
    Some(u64::from_le_bytes(a))
}

fn corrupt(what: &str) -> ZipError {
    ZipError::Corrupt(what.to_owned())
}

/// Most bytes one member may inflate to: a `.npz` member of the release is ~100 kB; a member
/// declaring gigabytes (12.5 MB of deflated zeros can) is refused before any allocation.
pub const MAX_MEMBER_BYTES: u64 = 512 << 20;

fn to_usize(v: u64, what: &str) -> Result<usize, ZipError> {
    usize::try_from(v).map_err(|_| corrupt(what))
}

impl<'a> ZipArchive<'a> {
    /// Parses the central directory of `data`.
    pub fn parse(data: &'a [u8]) -> Result<Self, ZipError> {
        let eocd = find_eocd(data)?;
        let mut entry_count = u64::from(u16_at(data, eocd + 10).ok_or_else(|| corrupt("end record"))?);
        let mut cd_size = u64::from(u32_at(data, eocd + 12).ok_or_else(|| corrupt("end record"))?);
        let mut cd_offset = u64::from(u32_at(data, eocd + 16).ok_or_else(|| corrupt("end record"))?);

        // Zip64: the real values live in the zip64 end record, found through its locator.
        if entry_count == 0xFFFF || cd_size == 0xFFFF_FFFF || cd_offset == 0xFFFF_FFFF {
            let locator = eocd.checked_sub(20).ok_or_else(|| corrupt("zip64 locator missing"))?;
            if u32_at(data, locator) == Some(ZIP64_EOCD_LOCATOR_SIGNATURE) {
                let z64 = to_usize(u64_at(data, locator + 8).ok_or_else(|| corrupt("zip64 locator"))?, "zip64 offset")?;
                if u32_at(data, z64) != Some(ZIP64_EOCD_SIGNATURE) {
                    return Err(corrupt("zip64 end record signature"));
                }
                entry_count = u64_at(data, z64 + 32).ok_or_else(|| corrupt("zip64 end record"))?;
                cd_size = u64_at(data, z64 + 40).ok_or_else(|| corrupt("zip64 end record"))?;
                cd_offset = u64_at(data, z64 + 48).ok_or_else(|| corrupt("zip64 end record"))?;
            }
        }

        let cd_start = to_usize(cd_offset, "central directory offset")?;
        let cd_end = cd_start
            .checked_add(to_usize(cd_size, "central directory size")?)
            .filter(|&e| e <= data.len())
            .ok_or_else(|| corrupt("central directory lies outside the file"))?;
        // Each central record is at least 46 bytes: a count beyond that is a lie, not an allocation.
        let max_entries = (cd_end - cd_start) / 46;
        if entry_count > max_entries as u64 {
            return Err(corrupt("entry count exceeds central directory size"));
        }

        let mut entries: Vec<ZipEntry> = Vec::with_capacity(entry_count as usize);
        let mut at = cd_start;
        for _ in 0..entry_count {
            let entry = parse_central_record(data, &mut at, cd_end)?;
            // Readers disagree on which of two same-named members counts (numpy takes the last).
            if entries.iter().any(|e| e.name == entry.name) {
                return Err(ZipError::DuplicateMember(entry.name));
            }
            entries.push(entry);
        }
        Ok(Self { data, entries })
    }

    /// The members, in central-directory order.
    pub fn entries(&self) -> &[ZipEntry] {
        &self.entries
    }

    /// The decompressed, CRC-checked bytes of member `name`.
    pub fn read(&self, name: &str) -> Result<Cow<'a, [u8]>, ZipError> {
        let entry = self.entries.iter().find(|e| e.name == name).ok_or_else(|| ZipError::MissingMember(name.to_owned()))?;
        self.read_entry(entry)
    }

    /// The decompressed, CRC-checked bytes of `entry`.
    pub fn read_entry(&self, entry: &ZipEntry) -> Result<Cow<'a, [u8]>, ZipError> {
        if entry.flags & 1 != 0 {
            return Err(ZipError::Encrypted(entry.name.clone()));
        }
        let data = self.data;
        let local = to_usize(entry.local_header_offset, "local header offset")?;
        if u32_at(data, local) != Some(LOCAL_SIGNATURE) {
            return Err(corrupt(&format!("local header of `{}`", entry.name)));
        }
        let name_len = usize::from(u16_at(data, local + 26).ok_or_else(|| corrupt("local header"))?);
        let extra_len = usize::from(u16_at(data, local + 28).ok_or_else(|| corrupt("local header"))?);
        let start = local + 30 + name_len + extra_len;
        let end = start
            .checked_add(to_usize(entry.compressed_size, "member size")?)
            .filter(|&e| e <= data.len())
            .ok_or_else(|| corrupt(&format!("member `{}` runs past the end of the file (truncated?)", entry.name)))?;
        let raw = &data[start..end];
        let bytes: Cow<'a, [u8]> = match entry.method {
            0 => Cow::Borrowed(raw),
            8 => {
                if entry.uncompressed_size > MAX_MEMBER_BYTES {
                    return Err(ZipError::TooLarge { name: entry.name.clone(), bytes: entry.uncompressed_size, limit: MAX_MEMBER_BYTES });
                }
                let limit = to_usize(entry.uncompressed_size, "member size")?;
                let out = miniz_oxide::inflate::decompress_to_vec_with_limit(raw, limit)
                    .map_err(|_| ZipError::ChecksumMismatch(entry.name.clone()))?;
                Cow::Owned(out)
            }
            method => return Err(ZipError::UnsupportedMethod { name: entry.name.clone(), method }),
        };
        if bytes.len() as u64 != entry.uncompressed_size || crc32fast::hash(&bytes) != entry.crc32 {
            return Err(ZipError::ChecksumMismatch(entry.name.clone()));
        }
        Ok(bytes)
    }
}

fn find_eocd(data: &[u8]) -> Result<usize, ZipError> {
    if data.len() < EOCD_LEN {
        return Err(ZipError::NoEndOfCentralDirectory);
    }
    let lowest = data.len().saturating_sub(MAX_EOCD_SEARCH);
    (lowest..=data.len() - EOCD_LEN).rev().find(|&at| u32_at(data, at) == Some(EOCD_SIGNATURE)).ok_or(ZipError::NoEndOfCentralDirectory)
}

fn parse_central_record(data: &[u8], at: &mut usize, cd_end: usize) -> Result<ZipEntry, ZipError> {
    let p = *at;
    if p.checked_add(46).is_none_or(|e| e > cd_end) || u32_at(data, p) != Some(CENTRAL_SIGNATURE) {
        return Err(corrupt("central directory record"));
    }
    let field = |off: usize| u16_at(data, p + off).ok_or_else(|| corrupt("central directory record"));
    let field32 = |off: usize| u32_at(data, p + off).ok_or_else(|| corrupt("central directory record"));
    let flags = field(8)?;
    let method = field(10)?;
    let crc32 = field32(16)?;
    let mut compressed_size = u64::from(field32(20)?);
    let mut uncompressed_size = u64::from(field32(24)?);
    let name_len = usize::from(field(28)?);
    let extra_len = usize::from(field(30)?);
    let comment_len = usize::from(field(32)?);
    let mut local_header_offset = u64::from(field32(42)?);

    let name_start = p + 46;
    let extra_start = name_start + name_len;
    let next = extra_start + extra_len + comment_len;
    if next > cd_end {
        return Err(corrupt("central directory record runs past its directory"));
    }
    let name = String::from_utf8_lossy(&data[name_start..extra_start]).into_owned();

    // The zip64 extra field (id 1) holds, in order, only the values whose 32-bit slots are full.
    let mut e = extra_start;
    while e + 4 <= extra_start + extra_len {
        let id = u16_at(data, e).unwrap_or(0);
        let len = usize::from(u16_at(data, e + 2).unwrap_or(0));
        let body_end = (e + 4 + len).min(extra_start + extra_len);
        if id == 1 {
            let mut q = e + 4;
            for slot in [&mut uncompressed_size, &mut compressed_size, &mut local_header_offset] {
                if *slot == 0xFFFF_FFFF {
                    if q + 8 > body_end {
                        return Err(corrupt("zip64 extra field"));
                    }
                    *slot = u64_at(data, q).ok_or_else(|| corrupt("zip64 extra field"))?;
                    q += 8;
                }
            }
        }
        e += 4 + len;
    }
    *at = next;
    Ok(ZipEntry { name, method, flags, crc32, compressed_size, uncompressed_size, local_header_offset })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A hand-assembled archive with one stored member, built from the spec, not from a zip library.
    fn stored_zip(name: &str, body: &[u8]) -> Vec<u8> {
        let crc = crc32fast::hash(body);
        let mut z = Vec::new();
        z.extend_from_slice(&LOCAL_SIGNATURE.to_le_bytes());
        z.extend_from_slice(&[20, 0, 0, 0, 0, 0, 0, 0, 0, 0]);
        z.extend_from_slice(&crc.to_le_bytes());
        z.extend_from_slice(&(body.len() as u32).to_le_bytes());
        z.extend_from_slice(&(body.len() as u32).to_le_bytes());
        z.extend_from_slice(&(name.len() as u16).to_le_bytes());
        z.extend_from_slice(&0u16.to_le_bytes());
        z.extend_from_slice(name.as_bytes());
        z.extend_from_slice(body);
        let cd = z.len();
        z.extend_from_slice(&CENTRAL_SIGNATURE.to_le_bytes());
        z.extend_from_slice(&[20, 0, 20, 0, 0, 0, 0, 0, 0, 0, 0, 0]);
        z.extend_from_slice(&crc.to_le_bytes());
        z.extend_from_slice(&(body.len() as u32).to_le_bytes());
        z.extend_from_slice(&(body.len() as u32).to_le_bytes());
        z.extend_from_slice(&(name.len() as u16).to_le_bytes());
        z.extend_from_slice(&[0; 12]);
        z.extend_from_slice(&0u32.to_le_bytes());
        z.extend_from_slice(name.as_bytes());
        let cd_len = z.len() - cd;
        z.extend_from_slice(&EOCD_SIGNATURE.to_le_bytes());
        z.extend_from_slice(&[0, 0, 0, 0, 1, 0, 1, 0]);
        z.extend_from_slice(&(cd_len as u32).to_le_bytes());
        z.extend_from_slice(&(cd as u32).to_le_bytes());
        z.extend_from_slice(&0u16.to_le_bytes());
        z
    }

    #[test]
    fn reads_a_stored_member() {
        let z = stored_zip("a.npy", b"hello zip");
        let archive = ZipArchive::parse(&z).unwrap();
        assert_eq!(archive.entries().len(), 1);
        assert_eq!(archive.entries()[0].name, "a.npy");
        assert_eq!(&*archive.read("a.npy").unwrap(), b"hello zip");
        assert_eq!(archive.read("b.npy"), Err(ZipError::MissingMember("b.npy".into())));
    }

    #[test]
    fn a_flipped_byte_fails_the_crc() {
        let mut z = stored_zip("a.npy", b"hello zip");
        let body_at = 30 + "a.npy".len();
        z[body_at] ^= 0x20;
        let archive = ZipArchive::parse(&z).unwrap();
        assert_eq!(archive.read("a.npy"), Err(ZipError::ChecksumMismatch("a.npy".into())));
    }

    #[test]
    fn every_truncation_is_an_error_not_a_panic() {
        let z = stored_zip("a.npy", b"hello zip, a little longer");
        for cut in 0..z.len() {
            let r = ZipArchive::parse(&z[..cut]).and_then(|a| a.read("a.npy").map(|b| b.into_owned()));
            assert!(r.is_err(), "cut at {cut} was accepted");
        }
    }

    #[test]
    fn a_member_declaring_gigabytes_and_duplicate_names_are_refused() {
        // A deflated member whose central record declares 4 GB: refused before inflating.
        let mut z = stored_zip("a.npy", b"abc");
        let cd = z.windows(4).position(|w| w == CENTRAL_SIGNATURE.to_le_bytes()).unwrap();
        z[cd + 10..cd + 12].copy_from_slice(&8u16.to_le_bytes()); // method: deflate
        z[cd + 24..cd + 28].copy_from_slice(&0xF000_0000u32.to_le_bytes()); // uncompressed size: 4 GB
        let archive = ZipArchive::parse(&z).unwrap();
        let e = archive.read("a.npy").unwrap_err();
        assert!(matches!(e, ZipError::TooLarge { .. }), "{e}");
        // The same member twice.
        let one = stored_zip("a.npy", b"abc");
        let eocd = find_eocd(&one).unwrap();
        let cd_start = u32_at(&one, eocd + 16).unwrap() as usize;
        let record = one[cd_start..eocd].to_vec();
        let mut two = one[..eocd].to_vec();
        two.extend_from_slice(&record);
        let mut end = one[eocd..].to_vec();
        end[8..10].copy_from_slice(&2u16.to_le_bytes());
        end[10..12].copy_from_slice(&2u16.to_le_bytes());
        end[12..16].copy_from_slice(&(2 * record.len() as u32).to_le_bytes());
        two.extend_from_slice(&end);
        assert!(matches!(ZipArchive::parse(&two), Err(ZipError::DuplicateMember(n)) if n == "a.npy"));
    }
}
