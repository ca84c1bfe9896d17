//! Errors that name the file, session, frame and field at fault.

use std::path::PathBuf;

/// Why a dataset could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// The file could not be opened, read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file as a whole is not what it should be.
    #[error("{}: {detail}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
    /// One field of one person in one frame is wrong.
    #[error("{}: frame {frame}, person {person}, field `{field}`: {detail}", path.display())]
    Field {
        /// The file.
        path: PathBuf,
        /// Frame index.
        frame: usize,
        /// Person index within the frame.
        person: usize,
        /// The field name.
        field: String,
        /// What is wrong.
        detail: String,
    },
}

impl DatasetError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io { path: path.into(), source }
    }

    pub(crate) fn file(path: impl Into<PathBuf>, detail: impl Into<String>) -> Self {
        Self::File { path: path.into(), detail: detail.into() }
    }
}
