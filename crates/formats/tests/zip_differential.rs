//! Our zip reader against the `zip` crate on the same archives: the release's `.npz` files (when
//! ../shared is beside the checkout; required in CI), the dataset fixtures, the crafted bad ones,
//! and damaged copies (truncations, a flipped data byte, a lying entry count). Either both read
//! the same members with the same bytes, or both refuse — except where we refuse on purpose what
//! `zip` accepts (duplicate member names: readers disagree on which counts), asserted as such.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

use std::io::Read;
use std::path::{Path, PathBuf};

use beckon_formats::{ZipArchive, ZipError};

type Members = Vec<(String, Vec<u8>)>;

fn ours(data: &[u8]) -> Result<Members, ZipError> {
    let archive = ZipArchive::parse(data)?;
    archive.entries().iter().map(|e| Ok((e.name.clone(), archive.read_entry(e)?.into_owned()))).collect()
}

fn theirs(data: &[u8]) -> Result<Members, String> {
    let mut archive = zip::ZipArchive::new(std::io::Cursor::new(data)).map_err(|e| e.to_string())?;
    (0..archive.len())
        .map(|i| {
            let mut f = archive.by_index(i).map_err(|e| e.to_string())?;
            let mut bytes = Vec::new();
            f.read_to_end(&mut bytes).map_err(|e| e.to_string())?;
            let name = f.name().map_err(|e| e.to_string())?.into_owned();
            Ok((name, bytes))
        })
        .collect()
}

/// Both read the same, or both refuse; the outcome.
fn agree(what: &str, data: &[u8]) -> Option<Members> {
    match (ours(data), theirs(data)) {
        (Ok(a), Ok(b)) => {
            assert_eq!(a.len(), b.len(), "{what}: member count");
            for ((na, ba), (nb, bb)) in a.iter().zip(&b) {
                assert_eq!(na, nb, "{what}: member names");
                assert!(ba == bb, "{what}: bytes of {na}");
            }
            Some(a)
        }
        (Err(_), Err(_)) => None,
        (a, b) => panic!("{what}: we say {:?}, zip says {:?}", a.map(|m| m.len()), b.map(|m| m.len())),
    }
}

fn npz_files(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|e| e == "npz")).collect())
        .unwrap_or_default();
    files.sort();
    files
}

#[test]
fn the_release_and_the_fixtures_read_the_same_as_with_the_zip_crate() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let release = npz_files(&root.join("../shared/data/mint-rvae/Env1_2"));
    if release.is_empty() && std::env::var_os("CI").is_some() {
        panic!("CI needs ../shared/data/mint-rvae/Env1_2");
    }
    let fixtures = root.join("crates/dataset/tests/fixtures");
    let mut read = 0;
    for path in release.iter().chain(&npz_files(&fixtures)).chain(&npz_files(&fixtures.join("bad"))) {
        let data = std::fs::read(path).unwrap();
        read += usize::from(agree(&path.display().to_string(), &data).is_some());
    }
    assert!(read >= release.len() + 3, "every release file and the good fixtures read ({read})");
}

#[test]
fn damaged_archives_are_refused_by_both() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../dataset/tests/fixtures/feature_session_20250507_120000.npz");
    let data = std::fs::read(path).unwrap();
    assert!(agree("intact", &data).is_some());
    // Cut anywhere: the end record or the members are gone.
    for keep in [data.len() / 4, data.len() / 2, data.len() - 30, data.len() - 1] {
        assert!(agree(&format!("first {keep} bytes"), &data[..keep]).is_none(), "cut at {keep}");
    }
    // A flipped byte inside the first member's data: the CRC no longer matches.
    let archive = ZipArchive::parse(&data).unwrap();
    let first = &archive.entries()[0];
    let name_len = u16::from_le_bytes([data[first.local_header_offset as usize + 26], data[first.local_header_offset as usize + 27]]);
    let extra_len = u16::from_le_bytes([data[first.local_header_offset as usize + 28], data[first.local_header_offset as usize + 29]]);
    let data_at = first.local_header_offset as usize + 30 + usize::from(name_len) + usize::from(extra_len);
    let mut flipped = data.clone();
    flipped[data_at + 10] ^= 0x40;
    assert!(agree("a flipped data byte", &flipped).is_none());
    // The end record's entry count says more members than the directory holds.
    let eocd = data.windows(4).rposition(|w| w == b"PK\x05\x06").unwrap();
    let mut lying = data.clone();
    lying[eocd + 8] = 0xFF;
    lying[eocd + 10] = 0xFF;
    assert!(agree("a lying entry count", &lying).is_none());
}

#[test]
fn duplicate_members_are_refused_here_on_purpose() {
    // Two stored members named `a.npy`, built by hand: we refuse, whatever `zip` does.
    let mut z = Vec::new();
    let mut central = Vec::new();
    for body in [b"first".as_slice(), b"second"] {
        let offset = z.len() as u32;
        let crc = crc(body);
        let header = |sig: u32, central: bool| {
            let mut h = sig.to_le_bytes().to_vec();
            if central {
                h.extend(20u16.to_le_bytes());
            }
            h.extend(20u16.to_le_bytes());
            h.extend([0u8; 4]); // flags, method (stored)
            h.extend([0u8; 4]); // time, date
            h.extend(crc.to_le_bytes());
            h.extend((body.len() as u32).to_le_bytes());
            h.extend((body.len() as u32).to_le_bytes());
            h.extend(5u16.to_le_bytes());
            h.extend(0u16.to_le_bytes());
            if central {
                h.extend([0u8; 6]); // comment length, disk, internal attributes
                h.extend([0u8; 4]); // external attributes
                h.extend(offset.to_le_bytes());
            }
            h.extend(b"a.npy");
            h
        };
        z.extend(header(0x0403_4b50, false));
        z.extend(body);
        central.extend(header(0x0201_4b50, true));
    }
    let cd_offset = z.len() as u32;
    z.extend(&central);
    z.extend(0x0605_4b50u32.to_le_bytes());
    z.extend([0u8; 4]);
    z.extend(2u16.to_le_bytes());
    z.extend(2u16.to_le_bytes());
    z.extend((central.len() as u32).to_le_bytes());
    z.extend(cd_offset.to_le_bytes());
    z.extend(0u16.to_le_bytes());
    let refused = ours(&z);
    assert!(matches!(&refused, Err(ZipError::DuplicateMember(n)) if n == "a.npy"), "{:?}", refused.map(|m| m.len()));
    // The archive itself is well formed: `zip` opens it (and picks one of the two).
    if let Ok(members) = theirs(&z) {
        assert!(!members.is_empty());
    }
}

fn crc(bytes: &[u8]) -> u32 {
    let mut h = flate2::Crc::new();
    h.update(bytes);
    h.sum()
}
