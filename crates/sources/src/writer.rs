//! Writing video: RGB frames -> H.264 (libx264, when Debian's FFmpeg has it) or MPEG-4 Part 2,
//! in the container the file name asks for (`.mp4`, `.mkv`, `.avi`).
//!
//! A regular file is written under a temporary name beside the target (a symlink's target) and
//! renamed by [`VideoWriter::finish`]; a writer dropped before that removes its temporary file,
//! so no half-written video is ever left under the requested name. A FIFO or device at the path
//! is written in place (Matroska unless the name says otherwise: it needs no seeking).

use std::path::{Path, PathBuf};

use ffmpeg_next as ffmpeg;
use image::RgbImage;

use crate::SourceError;

/// An open video file being written.
pub struct VideoWriter {
    path: PathBuf,
    /// The temporary renamed to `path` at the end (`None`: written in place).
    tmp: Option<PathBuf>,
    output: ffmpeg::format::context::Output,
    encoder: ffmpeg::encoder::Video,
    scaler: ffmpeg::software::scaling::Context,
    time_base: ffmpeg::Rational,
    stream_time_base: ffmpeg::Rational,
    width: u32,
    height: u32,
    frames: i64,
    finished: bool,
}

/// An I/O error's cause once: its kind in words, without the OS's repeat of it.
fn io_cause(e: &std::io::Error) -> String {
    match e.kind() {
        std::io::ErrorKind::NotFound => "the folder does not exist".to_owned(),
        std::io::ErrorKind::PermissionDenied => "permission denied".to_owned(),
        std::io::ErrorKind::ReadOnlyFilesystem => "read-only file system".to_owned(),
        _ => e.to_string(),
    }
}

fn err(path: &Path, detail: impl std::fmt::Display) -> SourceError {
    SourceError::Open { path: path.to_owned(), detail: detail.to_string() }
}

impl std::fmt::Debug for VideoWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VideoWriter").field("path", &self.path).finish_non_exhaustive()
    }
}

/// Containers the writer makes, by extension.
pub const VIDEO_EXTENSIONS: [&str; 4] = ["mp4", "mkv", "avi", "mov"];

impl VideoWriter {
    /// Checks, before any work, that a video can be written at `path`: a container it knows
    /// by the extension, and a folder that exists and takes a new file. Each error names its
    /// cause (the folder's permission, not the extension). The file itself is made only by
    /// [`VideoWriter::create`], at the first frame.
    pub fn check(path: &Path) -> Result<(), SourceError> {
        if path.to_str().is_none() {
            return Err(err(path, "the path is not valid UTF-8, which FFmpeg needs"));
        }
        let target = beckon_core::atomic::resolve_output(path).map_err(|e| err(path, e))?;
        let beckon_core::atomic::OutputTarget::Replace(file) = &target else { return Ok(()) };
        match file.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase) {
            Some(e) if VIDEO_EXTENSIONS.contains(&e.as_str()) => {}
            Some(e) => return Err(err(path, format!("no video container for `.{e}`; use .mp4, .mkv, .avi or .mov"))),
            None => {}
        }
        let folder = match file.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        // A probe file beside the target: the only sure test that the folder takes a new file.
        let probe = folder.join(format!(".beckon-write-check.{}", std::process::id()));
        match std::fs::OpenOptions::new().write(true).create_new(true).open(&probe) {
            Ok(_) => {
                let _ = std::fs::remove_file(&probe);
                Ok(())
            }
            // "Not found" from a folder that is there: one that takes no new files (/proc, /sys).
            Err(e) if e.kind() == std::io::ErrorKind::NotFound && folder.is_dir() => Err(err(
                path,
                format!("cannot create a file in {}: the folder takes no new files (a special file system?)", folder.display()),
            )),
            Err(e) => Err(err(path, format!("cannot create a file in {}: {}", folder.display(), io_cause(&e)))),
        }
    }

    /// Creates `path` for `width x height` frames at `fps` (both sides are rounded down to even,
    /// as 4:2:0 video needs; frames are scaled to that).
    pub fn create(path: &Path, width: u32, height: u32, fps: f64) -> Result<Self, SourceError> {
        ffmpeg::init().map_err(|e| err(path, e))?;
        ffmpeg::util::log::set_level(ffmpeg::util::log::Level::Fatal);
        let (w, h) = (width & !1, height & !1);
        if w == 0 || h == 0 {
            return Err(err(path, format!("cannot write {width} x {height} video")));
        }
        if path.to_str().is_none() {
            return Err(err(path, "the path is not valid UTF-8, which FFmpeg needs"));
        }
        let target = beckon_core::atomic::resolve_output(path).map_err(|e| err(path, e))?;
        // The container from the name (FFmpeg's format names are the extensions but for
        // Matroska); without one, MP4 for a file and Matroska, which needs no seeking, for a
        // FIFO or device.
        let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
        let (tmp, at) = match &target {
            beckon_core::atomic::OutputTarget::Replace(p) => {
                beckon_core::atomic::remove_stale_temporaries(p);
                let tmp = beckon_core::atomic::temporary_for(p).ok_or_else(|| err(path, "not a file path"))?;
                beckon_core::atomic::writing(&tmp);
                (Some(tmp.clone()), tmp)
            }
            beckon_core::atomic::OutputTarget::WriteThrough(p) => (None, p.clone()),
        };
        let format = match ext.as_deref() {
            Some("mkv") => "matroska",
            Some(other) => other,
            None if tmp.is_some() => "mp4",
            None => "matroska",
        };
        let mut output =
            ffmpeg::format::output_as(&at, format).map_err(|e| err(path, format!("cannot create ({e}); use .mp4, .mkv or .avi")))?;
        let path = target.path();
        let codec = ffmpeg::encoder::find_by_name("libx264")
            .or_else(|| ffmpeg::encoder::find(ffmpeg::codec::Id::MPEG4))
            .ok_or_else(|| err(path, "FFmpeg has neither libx264 nor an MPEG-4 encoder"))?;
        let global_header = output.format().flags().contains(ffmpeg::format::Flags::GLOBAL_HEADER);
        let mut stream = output.add_stream(codec).map_err(|e| err(path, e))?;
        let fps_milli = (fps.clamp(1.0, 240.0) * 1000.0).round() as i32;
        let time_base = ffmpeg::Rational::new(1000, fps_milli);
        let mut enc = ffmpeg::codec::context::Context::new_with_codec(codec).encoder().video().map_err(|e| err(path, e))?;
        enc.set_width(w);
        enc.set_height(h);
        enc.set_format(ffmpeg::format::Pixel::YUV420P);
        enc.set_time_base(time_base);
        enc.set_frame_rate(Some(ffmpeg::Rational::new(fps_milli, 1000)));
        enc.set_bit_rate(1_500_000);
        enc.set_gop(fps.round().max(1.0) as u32);
        // No B-frames: each frame leaves the encoder as it enters (no reordering delay live).
        enc.set_max_b_frames(0);
        if global_header {
            enc.set_flags(ffmpeg::codec::Flags::GLOBAL_HEADER);
        }
        let encoder = enc.open_as(codec).map_err(|e| err(path, format!("cannot open the encoder ({e})")))?;
        stream.set_parameters(&encoder);
        stream.set_time_base(time_base);
        let scaler = ffmpeg::software::scaling::Context::get(
            ffmpeg::format::Pixel::RGB24,
            width,
            height,
            ffmpeg::format::Pixel::YUV420P,
            w,
            h,
            ffmpeg::software::scaling::Flags::BILINEAR,
        )
        .map_err(|e| err(path, e))?;
        output.write_header().map_err(|e| err(path, e))?;
        let stream_time_base = output.stream(0).map(|s| s.time_base()).unwrap_or(time_base);
        Ok(Self {
            path: path.to_owned(),
            tmp,
            output,
            encoder,
            scaler,
            time_base,
            stream_time_base,
            width,
            height,
            frames: 0,
            finished: false,
        })
    }

    fn drain(&mut self) -> Result<(), SourceError> {
        let mut packet = ffmpeg::Packet::empty();
        while self.encoder.receive_packet(&mut packet).is_ok() {
            packet.set_stream(0);
            // One frame long: without a duration MP4 gives the last sample none, and it is lost.
            packet.set_duration(1);
            packet.rescale_ts(self.time_base, self.stream_time_base);
            packet.write_interleaved(&mut self.output).map_err(|e| err(&self.path, e))?;
        }
        Ok(())
    }

    /// Appends one frame (it must have the size given to [`VideoWriter::create`]).
    pub fn write(&mut self, image: &RgbImage) -> Result<(), SourceError> {
        if image.width() != self.width || image.height() != self.height {
            return Err(err(
                &self.path,
                format!("frame is {} x {}, the video {} x {}", image.width(), image.height(), self.width, self.height),
            ));
        }
        let mut rgb = ffmpeg::frame::Video::new(ffmpeg::format::Pixel::RGB24, self.width, self.height);
        let stride = rgb.stride(0);
        let row = self.width as usize * 3;
        let raw = image.as_raw();
        let data = rgb.data_mut(0);
        for y in 0..self.height as usize {
            data[y * stride..y * stride + row].copy_from_slice(&raw[y * row..(y + 1) * row]);
        }
        let mut yuv = ffmpeg::frame::Video::empty();
        self.scaler.run(&rgb, &mut yuv).map_err(|e| err(&self.path, e))?;
        yuv.set_pts(Some(self.frames));
        self.frames += 1;
        self.encoder.send_frame(&yuv).map_err(|e| err(&self.path, e))?;
        self.drain()
    }

    /// Frames written so far.
    pub fn frames(&self) -> usize {
        self.frames as usize
    }

    /// Flushes the encoder, writes the trailer and renames the file into place.
    pub fn finish(mut self) -> Result<(), SourceError> {
        self.encoder.send_eof().map_err(|e| err(&self.path, e))?;
        self.drain()?;
        self.output.write_trailer().map_err(|e| err(&self.path, e))?;
        if let Some(tmp) = &self.tmp {
            beckon_core::atomic::rename_durably(tmp, &self.path).map_err(|e| err(&self.path, e))?;
            beckon_core::atomic::done_with(tmp);
        }
        self.finished = true;
        Ok(())
    }
}

impl Drop for VideoWriter {
    fn drop(&mut self) {
        if let Some(tmp) = self.tmp.as_ref().filter(|_| !self.finished) {
            let _ = std::fs::remove_file(tmp);
            beckon_core::atomic::done_with(tmp);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_folder_that_takes_no_new_files_is_named_as_such() {
        // /proc exists but creating a file in it reports "not found": not "the folder does not exist".
        let e = VideoWriter::check(Path::new("/proc/x.mp4")).unwrap_err().to_string();
        assert!(e.contains("takes no new files") && !e.contains("does not exist"), "{e}");
        let e = VideoWriter::check(Path::new("/nonexistent-beckon-folder/x.mp4")).unwrap_err().to_string();
        assert!(e.contains("does not exist"), "{e}");
    }
}
