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

/// Landscape frame aspects (width : height) with a fitted YOLO input installed at every size:
/// 4:3 (the paper's and the release's 640 x 480 camera) and 16:9 (HD cameras).
pub const FITTED_ASPECTS: [(u32, u32); 2] = [(4, 3), (16, 9)];

/// The largest YOLO stride: input sides are multiples of it.
const YOLO_STRIDE: u32 = 32;

/// A YOLO-pose model's input in pixels; each side a multiple of 32.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct YoloInput {
    /// Width.
    pub width: u32,
    /// Height.
    pub height: u32,
}

impl YoloInput {
    /// `side` x `side`: the frame letterboxed into a square, as the ONNX export expects.
    pub fn square(side: u32) -> Self {
        Self { width: side, height: side }
    }

    /// Ultralytics' minimal padding for a `frame_width` x `frame_height` frame at `size`: the
    /// frame scaled by r = min(size / w, size / h) to (round(w r), round(h r)), each side then
    /// rounded up to a multiple of 32 (its `LetterBox(auto=True)`, used with PyTorch weights).
    /// 640 x 480 at 640 stays 640 x 480; 1280 x 720 at 640 is 640 x 384.
    pub fn fitted(size: u32, frame_width: u32, frame_height: u32) -> Self {
        let (w, h) = (f64::from(frame_width.max(1)), f64::from(frame_height.max(1)));
        let r = (f64::from(size) / w).min(f64::from(size) / h);
        let side = |v: f64| {
            let scaled = ((v * r).round_ties_even() as u32).clamp(1, size);
            scaled.div_ceil(YOLO_STRIDE) * YOLO_STRIDE
        };
        Self { width: side(w), height: side(h) }
    }

    /// The model's file name in a models folder.
    pub fn file_name(self) -> String {
        if self.width == self.height {
            yolo_file(self.width)
        } else {
            format!("yolo11n-pose-{}x{}.onnx", self.width, self.height)
        }
    }
}

impl std::fmt::Display for YoloInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}x{}", self.width, self.height)
    }
}

/// Every YOLO input an install converts: at each size the square, then the fitted input of each
/// of [`FITTED_ASPECTS`].
pub fn installed_yolo_inputs() -> Vec<YoloInput> {
    let mut out: Vec<YoloInput> = Vec::new();
    for size in YOLO_SIZES {
        let fitted = FITTED_ASPECTS.iter().map(|&(w, h)| YoloInput::fitted(size, w * 1000, h * 1000));
        for input in std::iter::once(YoloInput::square(size)).chain(fitted) {
            if !out.contains(&input) {
                out.push(input);
            }
        }
    }
    out
}

/// YOLO11n-pose's file name at a square input size.
pub fn yolo_file(size_px: u32) -> String {
    format!("yolo11n-pose-{size_px}.onnx")
}

/// Every file a complete install holds, in install order (the manifest aside).
pub fn installed_files() -> Vec<String> {
    installed_yolo_inputs()
        .into_iter()
        .map(YoloInput::file_name)
        .chain([EMOTION_FILE, BLAZEFACE_FILE, ORT_LIBRARY_FILE].map(str::to_owned))
        .collect()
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

    /// YOLO11n-pose at `size_px` x `size_px`.
    pub fn yolo(&self, size_px: u32) -> PathBuf {
        self.root.join(yolo_file(size_px))
    }

    /// YOLO11n-pose for `input`.
    pub fn yolo_for(&self, input: YoloInput) -> PathBuf {
        self.root.join(input.file_name())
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
    fn every_input_has_a_file_of_its_own_in_the_folder() {
        // That the names are the ones install writes is install's test (crates/install/tests).
        let d = ModelsDir::at("/m");
        assert_eq!(d.yolo_for(YoloInput::square(320)), d.yolo(320), "a square input is its size's file");
        let inputs = installed_yolo_inputs();
        // Three squares and two fitted inputs at each of the three sizes.
        assert_eq!(inputs.len(), 9);
        let mut paths: Vec<PathBuf> = inputs.iter().map(|&i| d.yolo_for(i)).collect();
        paths.extend([d.emotion(), d.blazeface(), d.own_ort_library(), d.manifest()]);
        assert!(paths.iter().all(|p| p.parent() == Some(Path::new("/m"))), "{paths:?}");
        let n = paths.len();
        paths.sort();
        paths.dedup();
        assert_eq!(paths.len(), n, "two inputs share a file: {paths:?}");
        // Every installed file is one of these, and the manifest is not among the models.
        let named: Vec<String> = paths.iter().filter_map(|p| p.file_name()).map(|f| f.to_string_lossy().into_owned()).collect();
        assert!(installed_files().iter().all(|f| named.contains(f)), "{:?}", installed_files());
        assert_eq!(installed_files().len(), n - 1);
    }

    #[test]
    fn fitted_inputs_pad_the_short_side_to_a_multiple_of_32_as_ultralytics() {
        let fit = |s, w, h| {
            let i = YoloInput::fitted(s, w, h);
            (i.width, i.height)
        };
        assert_eq!(fit(640, 640, 480), (640, 480));
        assert_eq!(fit(640, 1280, 720), (640, 384)); // 360 rows -> 384
        assert_eq!(fit(480, 640, 480), (480, 384)); // 360 -> 384
        assert_eq!(fit(480, 1920, 1080), (480, 288)); // 270 -> 288
        assert_eq!(fit(320, 640, 480), (320, 256)); // 240 -> 256
        assert_eq!(fit(640, 480, 640), (480, 640)); // portrait
        assert_eq!(fit(640, 640, 640), (640, 640));
        assert_eq!(fit(640, 2000, 10), (640, 32)); // a sliver keeps one stride
        assert_eq!(fit(640, 320, 240), (640, 480)); // small frames are scaled up, as Ultralytics
        let names: Vec<String> = installed_yolo_inputs().into_iter().map(YoloInput::file_name).collect();
        assert!(names.contains(&"yolo11n-pose-640x480.onnx".to_owned()) && names.contains(&"yolo11n-pose-480x288.onnx".to_owned()));
    }
}
