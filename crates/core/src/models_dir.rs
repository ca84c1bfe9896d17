//! The models folder: which file holds which model, and where the folder and the ONNX Runtime
//! library are. `beckon models install` fills it, perception loads from it, `demo` checks it;
//! all three take the names from here.

use std::path::{Path, PathBuf};

/// YOLO-pose input sizes with a converted model, in pixels.
pub const YOLO_SIZES: [u32; 3] = [320, 480, 640];
/// The emotion model (FER mini-Xception).
pub const EMOTION_FILE: &str = "fer-emotion-mini-xception.onnx";
/// BlazeFace (optional: only with face refinement).
pub const BLAZEFACE_FILE: &str = "mp-face-detection-short-range.onnx";
/// The ONNX Runtime library taken from the `onnxruntime` wheel.
pub const ORT_LIBRARY_FILE: &str = "libonnxruntime.so.1.32.0";
/// The install manifest (every file's sha256), written last.
pub const MANIFEST_FILE: &str = "beckon-models.json";

/// YOLO11n-pose's file name at an input size.
pub fn yolo_file(size_px: u32) -> String {
    format!("yolo11n-pose-{size_px}.onnx")
}

/// Every file a complete install holds, in install order (the manifest aside).
pub fn installed_files() -> Vec<String> {
    YOLO_SIZES.iter().map(|&s| yolo_file(s)).chain([EMOTION_FILE, BLAZEFACE_FILE, ORT_LIBRARY_FILE].map(str::to_owned)).collect()
}

/// Beckon's cache folder: `$XDG_CACHE_HOME/beckon`, else `~/.cache/beckon`.
pub fn cache_dir() -> PathBuf {
    std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))
        .unwrap_or_else(|| PathBuf::from(".cache"))
        .join("beckon")
}

/// A models folder.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ModelsDir {
    root: PathBuf,
}

impl ModelsDir {
    /// The folder at `root`.
    pub fn at(root: impl Into<PathBuf>) -> Self {
        Self { root: root.into() }
    }

    /// The default: `$BECKON_MODELS`, else `models/` in [`cache_dir`].
    pub fn default_location() -> Self {
        Self::at(std::env::var_os("BECKON_MODELS").map(PathBuf::from).unwrap_or_else(|| cache_dir().join("models")))
    }

    /// The folder itself.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// YOLO11n-pose at `size_px`.
    pub fn yolo(&self, size_px: u32) -> PathBuf {
        self.root.join(yolo_file(size_px))
    }

    /// The emotion model.
    pub fn emotion(&self) -> PathBuf {
        self.root.join(EMOTION_FILE)
    }

    /// BlazeFace.
    pub fn blazeface(&self) -> PathBuf {
        self.root.join(BLAZEFACE_FILE)
    }

    /// The install manifest.
    pub fn manifest(&self) -> PathBuf {
        self.root.join(MANIFEST_FILE)
    }

    /// The folder's own copy of the ONNX Runtime library (it may not exist).
    pub fn own_ort_library(&self) -> PathBuf {
        self.root.join(ORT_LIBRARY_FILE)
    }

    /// The library to load for this folder: `$BECKON_ORT_LIB` when set, else the folder's own
    /// copy when it has one, else the default folder's.
    pub fn ort_library(&self) -> PathBuf {
        if let Some(p) = std::env::var_os("BECKON_ORT_LIB") {
            return PathBuf::from(p);
        }
        let own = self.own_ort_library();
        if own.is_file() {
            own
        } else {
            Self::default_location().own_ort_library()
        }
    }
}

/// The ONNX Runtime library for the default models folder (`$BECKON_ORT_LIB` first).
pub fn default_ort_library() -> PathBuf {
    ModelsDir::default_location().ort_library()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_match_what_install_writes() {
        let d = ModelsDir::at("/m");
        assert_eq!(d.yolo(480), Path::new("/m/yolo11n-pose-480.onnx"));
        assert_eq!(installed_files().len(), 6);
        assert_eq!(d.manifest(), Path::new("/m/beckon-models.json"));
    }
}
