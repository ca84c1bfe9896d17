//! Writing files so that a reader never sees half of one.

use std::io::Write;
use std::path::Path;

use crate::DatasetError;

/// Writes `path` by filling a temporary file beside it and renaming it into place, so a crash
/// or a full disk leaves the old file (or none), never a truncated one.
pub fn write_atomic(path: &Path, fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>) -> Result<(), DatasetError> {
    if path.file_name().is_none() {
        return Err(DatasetError::file(path, "not a file path"));
    }
    beckon_core::atomic::write_atomic(path, fill).map_err(|e| DatasetError::io(path, e))
}
