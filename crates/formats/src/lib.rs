//! Data-only readers for the file formats Beckon meets: zip archives, numpy `.npy`/`.npz`, and
//! Python pickles (as numpy object arrays and PyTorch checkpoints use them).
//!
//! Nothing here imports, calls or evaluates what a file names: a pickle global outside a short
//! table of numpy/plain-data constructors is an error. Every reader takes bytes and returns
//! owned values or an error; none panics on any input (see `fuzz/`).

pub mod array;
pub mod hdf5;
pub mod npy;
pub mod pickle;
pub mod tflite;
pub mod torch;
pub mod zip;

pub use array::{ArrayData, ArrayError, Dtype, DtypeKind, NdArray};
pub use hdf5::{AttrValue, Hdf5Error, Hdf5File};
pub use npy::{read_npy, read_npz, NpyError};
pub use pickle::{unpickle, unpickle_torch, PickleError, PickleErrorKind, TorchDtype, TorchTensor, Value};
pub use tflite::{read_tflite, Table as TfliteTable, TfliteError, TfliteModel, TfliteOp, TfliteTensor, TfliteType};
pub use torch::{read_torch, TorchCheckpoint, TorchError};
pub use zip::{ZipArchive, ZipEntry, ZipError};
