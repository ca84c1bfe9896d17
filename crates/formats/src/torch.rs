//! PyTorch checkpoints (`torch.save`'s zip format), read as data.
//!
//! A checkpoint is a zip holding `<name>/data.pkl` (a pickle whose tensors are persistent ids
//! naming storages), `<name>/byteorder` and one raw storage per tensor under `<name>/data/<key>`.
//! The pickle goes through [`unpickle_torch`]: module objects come back as their class name and
//! state, never as code.

use crate::pickle::{unpickle_torch, PickleError, TorchDtype, TorchTensor, Value};
use crate::zip::{ZipArchive, ZipError};

/// What can go wrong reading a checkpoint.
#[derive(Debug, thiserror::Error)]
pub enum TorchError {
    /// The container.
    #[error(transparent)]
    Zip(#[from] ZipError),
    /// The pickle.
    #[error("data.pkl: {0}")]
    Pickle(#[from] PickleError),
    /// No `*/data.pkl` member.
    #[error("not a PyTorch checkpoint (no `data.pkl` in the zip)")]
    NotACheckpoint,
    /// Storages written big-endian.
    #[error("checkpoint storages are `{0}`-endian; only little-endian is read")]
    ByteOrder(String),
    /// A storage file whose size does not match the pickle's element count.
    #[error("storage `{key}` holds {bytes} bytes, the pickle says {len} elements of {item} bytes")]
    StorageSize {
        /// Storage key.
        key: String,
        /// Bytes found.
        bytes: usize,
        /// Elements the pickle declared.
        len: usize,
        /// Bytes per element.
        item: usize,
    },
    /// A tensor of a type that is not floating point was asked for as floats.
    #[error("tensor in storage `{0}` is not floating point ({1:?})")]
    NotFloat(String, TorchDtype),
}

/// An opened checkpoint: the unpickled tree and access to the storages.
#[derive(Debug)]
pub struct TorchCheckpoint<'a> {
    /// The value `torch.save` was given (for Ultralytics, a dict with `model`, `yaml`, ...).
    pub root: Value,
    zip: ZipArchive<'a>,
    prefix: String,
}

/// Opens a checkpoint over its bytes.
pub fn read_torch(data: &[u8]) -> Result<TorchCheckpoint<'_>, TorchError> {
    let zip = ZipArchive::parse(data)?;
    let pkl = zip
        .entries()
        .iter()
        .map(|e| e.name.clone())
        .find(|n| n == "data.pkl" || n.ends_with("/data.pkl"))
        .ok_or(TorchError::NotACheckpoint)?;
    let prefix = pkl.trim_end_matches("data.pkl").to_owned();
    if let Ok(order) = zip.read(&format!("{prefix}byteorder")) {
        let order = String::from_utf8_lossy(&order).trim().to_owned();
        if order != "little" {
            return Err(TorchError::ByteOrder(order));
        }
    }
    let root = unpickle_torch(&zip.read(&pkl)?)?;
    Ok(TorchCheckpoint { root, zip, prefix })
}

impl TorchCheckpoint<'_> {
    /// A floating-point tensor's elements as f32, in row-major order of its shape (views with any
    /// strides are gathered). f16/bf16 widen exactly; f64 rounds.
    pub fn tensor_f32(&self, t: &TorchTensor) -> Result<Vec<f32>, TorchError> {
        let item = t.dtype.item_size();
        let bytes = self.zip.read(&format!("{}data/{}", self.prefix, t.storage_key))?;
        if t.storage_len.checked_mul(item) != Some(bytes.len()) {
            return Err(TorchError::StorageSize { key: t.storage_key.clone(), bytes: bytes.len(), len: t.storage_len, item });
        }
        let read: fn(&[u8]) -> f32 = match t.dtype {
            TorchDtype::F16 => |b| half::f16::from_le_bytes([b[0], b[1]]).to_f32(),
            TorchDtype::BF16 => |b| f32::from_bits(u32::from(u16::from_le_bytes([b[0], b[1]])) << 16),
            TorchDtype::F32 => |b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
            TorchDtype::F64 => |b| f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]) as f32,
            other => return Err(TorchError::NotFloat(t.storage_key.clone(), other)),
        };
        let n: usize = t.shape.iter().product();
        let mut out = Vec::with_capacity(n);
        // Walk the view's indices in row-major order; the unpickler checked it stays in bounds.
        let mut index = vec![0usize; t.shape.len()];
        for _ in 0..n {
            let at = t.offset + index.iter().zip(&t.stride).map(|(i, s)| i * s).sum::<usize>();
            out.push(read(&bytes[at * item..(at + 1) * item]));
            for d in (0..index.len()).rev() {
                index[d] += 1;
                if index[d] < t.shape[d] {
                    break;
                }
                index[d] = 0;
            }
        }
        Ok(out)
    }
}
