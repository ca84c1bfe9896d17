//! Where frames come from: a video file (decoded by FFmpeg), a folder of PNG/JPEG images, a ROS 2
//! bag's image topic (MCAP), a recorded session's tracked observations (replay), or a live source
//! that another crate implements ([`LiveSource`]: a ROS 2 camera topic, in `beckon-ros2`).
//! Each frame is an RGB image with its time in seconds from the start.

pub mod bag;
pub mod recorded;
pub mod writer;

use std::path::{Path, PathBuf};

use ffmpeg_next as ffmpeg;

pub use bag::BagSource;
use image::RgbImage;
pub use recorded::Recorded;
pub use writer::VideoWriter;

/// What this build's FFmpeg offers the pipeline (`beckon doctor`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FfmpegFacts {
    /// libavcodec's version, `major.minor.micro`.
    pub libavcodec: String,
    /// The encoder `--out-video` uses: `libx264` (H.264), else `mpeg4`; `None`: neither.
    pub video_encoder: Option<&'static str>,
    /// Whether cameras can be read (the video4linux2 input device).
    pub v4l2: bool,
}

/// FFmpeg's version and what it can encode and read.
pub fn ffmpeg_facts() -> Result<FfmpegFacts, SourceError> {
    ffmpeg::init().map_err(|e| SourceError::Open { path: "ffmpeg".into(), detail: e.to_string() })?;
    ffmpeg::device::register_all();
    let v = ffmpeg::codec::version();
    let video_encoder = if ffmpeg::encoder::find_by_name("libx264").is_some() {
        Some("libx264")
    } else if ffmpeg::encoder::find(ffmpeg::codec::Id::MPEG4).is_some() {
        Some("mpeg4")
    } else {
        None
    };
    let v4l2 = ffmpeg::device::input::video().any(|f| f.name().split(',').any(|n| n == "v4l2" || n == "video4linux2"));
    Ok(FfmpegFacts { libavcodec: format!("{}.{}.{}", v >> 16, (v >> 8) & 0xff, v & 0xff), video_encoder, v4l2 })
}

/// Why a source could not be opened or read.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// The file or folder is missing or unreadable.
    #[error("{}: {detail}", path.display())]
    Open {
        /// The source.
        path: PathBuf,
        /// What failed.
        detail: String,
    },
    /// A frame could not be decoded.
    #[error("{}: frame {frame}: {detail}", path.display())]
    Frame {
        /// The source.
        path: PathBuf,
        /// Frame index.
        frame: usize,
        /// What failed.
        detail: String,
    },
}

mod fifo {
    //! Waiting for a FIFO's writer without blocking in `open()`.

    use std::os::fd::AsRawFd;
    use std::os::unix::fs::{FileTypeExt, OpenOptionsExt};
    use std::path::Path;

    use super::SourceError;

    /// How often the wait looks at `stop`, in milliseconds.
    const POLL_MS: i32 = 100;

    /// For a FIFO at `path`: waits until a writer has sent its first bytes, or `stop` says so
    /// (an error then). Returns a read end held open until the caller has opened its own, so the
    /// writer never sees the pipe without a reader; `None` for anything that is not a FIFO.
    pub(super) fn wait_for_writer(path: &Path, stop: &dyn Fn() -> bool) -> Result<Option<std::fs::File>, SourceError> {
        let is_fifo = std::fs::metadata(path).is_ok_and(|m| m.file_type().is_fifo());
        if !is_fifo {
            return Ok(None);
        }
        let err = |detail: String| SourceError::Open { path: path.to_owned(), detail };
        loop {
            // Non-blocking, a read end opens at once, writer or not.
            let end = std::fs::OpenOptions::new()
                .read(true)
                .custom_flags(libc::O_NONBLOCK)
                .open(path)
                .map_err(|e| err(format!("cannot open the FIFO ({e})")))?;
            loop {
                if stop() {
                    return Err(err("stopped while waiting for the FIFO's writer".into()));
                }
                let mut pfd = libc::pollfd { fd: end.as_raw_fd(), events: libc::POLLIN, revents: 0 };
                // SAFETY: one valid pollfd, for the duration of the call.
                let ready = unsafe { libc::poll(&mut pfd, 1, POLL_MS) };
                if ready > 0 && pfd.revents & libc::POLLIN != 0 {
                    return Ok(Some(end));
                }
                if ready > 0 && pfd.revents & libc::POLLHUP != 0 {
                    // A writer came and went without a byte: wait for the next on a fresh end.
                    std::thread::sleep(std::time::Duration::from_millis(POLL_MS as u64));
                    break;
                }
            }
        }
    }
}

/// One decoded frame.
#[derive(Debug, Clone)]
pub struct SourceFrame {
    /// Index from 0.
    pub index: usize,
    /// Seconds from the start (presentation time, or index / fps).
    pub time_s: f64,
    /// The pixels.
    pub image: RgbImage,
    /// Tracked people already known for this frame (a recorded session): perception and
    /// tracking are skipped. `None` from cameras, videos and images.
    pub observations: Option<Vec<beckon_core::Observation>>,
}

/// What [`Source::seek_frame`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Seek {
    /// The next frame read is the one asked for.
    At,
    /// The source has fewer frames: the next read is the end.
    PastTheEnd,
    /// This kind of source is read from its start only; nothing moved.
    NotSeekable,
}

/// A source of frames.
pub enum Source {
    /// A video file.
    Video(Box<VideoSource>),
    /// A folder of images.
    Images(ImageFolder),
    /// A ROS 2 bag's image topic.
    Bag(Box<BagSource>),
    /// A recorded session's tracked observations on a blank canvas.
    Recorded(Recorded),
    /// Frames as they happen, on the source's own clock (a ROS 2 camera topic).
    Live(Box<dyn LiveSource>),
}

/// A source whose frames come on their own clock, whatever the reader does — a camera driver's
/// topic. It never queues: when the reader asks, it gets the newest frame, and the frames that
/// came meanwhile are skipped and counted ([`skipped`](Self::skipped)), as a camera drops the
/// frames nobody reads. Implemented outside this crate (its transport is not a file's).
pub trait LiveSource: Send {
    /// The source as the user named it (`ros2:/camera/image_raw`).
    fn name(&self) -> &str;
    /// Waits for the next frame (the newest); `None` when the source has ended (asked to stop,
    /// or silent for longer than it may be). `index` counts the skipped frames too.
    fn next_frame(&mut self) -> Result<Option<SourceFrame>, SourceError>;
    /// The rate frames arrive at, once measured.
    fn fps(&self) -> Option<f64>;
    /// Unix nanoseconds of time 0 (the first frame's stamp), once a frame has come.
    fn start_unix_ns(&self) -> Option<i64>;
    /// Frames that came and were replaced by a newer one before the reader asked.
    fn skipped(&self) -> usize;
    /// Messages that never became frames: refused by the network stack (a DDS fragment declaring
    /// more than a frame may be, over its memory bound, or from a writer never matched), or not
    /// readable as the topic's type — what an attack, or a camera past the bounds, costs.
    fn refused(&self) -> u64 {
        0
    }
    /// The camera's coordinate frame, as its frames name it (ROS's `header.frame_id`).
    fn frame_id(&self) -> Option<String>;
}

/// How to open a source, beyond its path.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SourceOptions {
    /// A folder of images plays at this rate (else 1 frame a second for times, rate unknown).
    pub fps: Option<f64>,
    /// A bag's image topic (else its only one).
    pub topic: Option<String>,
}

impl std::fmt::Debug for Source {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Source::Video(v) => write!(f, "Video({})", v.path.display()),
            Source::Images(i) => write!(f, "Images({})", i.dir.display()),
            Source::Bag(b) => write!(f, "Bag({})", b.topic()),
            Source::Recorded(r) => write!(f, "Recorded({})", r.id()),
            Source::Live(l) => write!(f, "Live({})", l.name()),
        }
    }
}

impl Source {
    /// Opens `path`: a folder of images, else a video file.
    pub fn open(path: &Path) -> Result<Self, SourceError> {
        Self::open_with(path, &SourceOptions::default())
    }

    /// As [`open`](Self::open), giving up when `stop` says so while a FIFO waits for its
    /// writer (`run --reconnect` on a pipe whose writer has gone: opening a FIFO for reading
    /// blocks in the kernel until a writer comes, where no signal handler can end it).
    pub fn open_until(path: &Path, options: &SourceOptions, stop: &dyn Fn() -> bool) -> Result<Self, SourceError> {
        let _writer_is_there = fifo::wait_for_writer(path, stop)?;
        Self::open_with(path, options)
    }

    /// Opens `path`: a ROS 2 bag (a rosbag2 folder or an `.mcap` file), a folder of images,
    /// else a video file or a camera.
    pub fn open_with(path: &Path, options: &SourceOptions) -> Result<Self, SourceError> {
        if bag::is_bag(path) {
            return Ok(Source::Bag(Box::new(BagSource::open(path, options.topic.as_deref())?)));
        }
        if bag::is_ros1_bag(path) {
            return Err(SourceError::Open {
                path: path.to_owned(),
                detail: "a ROS 1 bag, which Beckon does not read: `rosbags-convert --src IN --dst OUT --dst-storage mcap --compress zstd --compress-mode storage` (PyPI's rosbags) converts it to a ROS 2 bag".into(),
            });
        }
        if let Some(topic) = &options.topic {
            return Err(SourceError::Open {
                path: path.to_owned(),
                detail: format!("--topic {topic} is for a ROS 2 bag, and this is not one (no metadata.yaml, .mcap file or MCAP magic)"),
            });
        }
        if path.is_dir() {
            Ok(Source::Images(ImageFolder::open(path, options.fps)?))
        } else {
            Ok(Source::Video(Box::new(VideoSource::open(path)?)))
        }
    }

    /// Frames per second, when known.
    pub fn fps(&self) -> Option<f64> {
        match self {
            Source::Video(v) => v.fps,
            Source::Images(i) => i.fps,
            Source::Bag(b) => b.fps(),
            Source::Recorded(r) => Some(r.fps()),
            Source::Live(l) => l.fps(),
        }
    }

    /// Frame count, when known in advance.
    pub fn len_hint(&self) -> Option<usize> {
        match self {
            Source::Video(v) => v.frames_hint,
            Source::Images(i) => Some(i.files.len()),
            Source::Bag(b) => b.len_hint(),
            Source::Recorded(r) => Some(r.len()),
            Source::Live(_) => None,
        }
    }

    /// Whether the source is known to be cut off (a ROS 2 bag whose file was never closed):
    /// read to its end, it still did not give what was recorded.
    pub fn cut_off(&self) -> bool {
        matches!(self, Source::Bag(b) if b.cut_off())
    }

    /// Unix nanoseconds of the first frame's time 0, for a source whose frames carry absolute
    /// stamps (a ROS 2 bag or topic), once its first frame is read.
    pub fn start_unix_ns(&self) -> Option<i64> {
        match self {
            Source::Bag(b) => b.start_unix_ns(),
            Source::Live(l) => l.start_unix_ns(),
            _ => None,
        }
    }

    /// Whether frames come on the source's own clock ([`LiveSource`]): reading it never runs
    /// ahead of them, and it drops what the reader is too slow for itself.
    pub fn is_live(&self) -> bool {
        matches!(self, Source::Live(_))
    }

    /// Messages a live source refused before they were frames (0 for any other source).
    pub fn refused(&self) -> u64 {
        match self {
            Source::Live(l) => l.refused(),
            _ => 0,
        }
    }

    /// Frames a live source skipped because the reader was busy (0 for any other source).
    pub fn skipped(&self) -> usize {
        match self {
            Source::Live(l) => l.skipped(),
            _ => 0,
        }
    }

    /// The camera's coordinate frame as a live source's frames name it.
    pub fn frame_id(&self) -> Option<String> {
        match self {
            Source::Live(l) => l.frame_id(),
            _ => None,
        }
    }

    /// Moves to frame `n`, so that the next frame read is frame `n`: a video seeks
    /// ([`VideoSource::seek_frame`]); other sources cannot.
    pub fn seek_frame(&mut self, n: usize) -> Result<Seek, SourceError> {
        match self {
            Source::Video(v) => Ok(if v.seek_frame(n)? { Seek::At } else { Seek::PastTheEnd }),
            _ => Ok(Seek::NotSeekable),
        }
    }

    /// The next frame, or `None` at the end.
    pub fn next_frame(&mut self) -> Result<Option<SourceFrame>, SourceError> {
        match self {
            Source::Video(v) => v.next_frame(),
            Source::Images(i) => i.next_frame(),
            Source::Bag(b) => b.next_frame(),
            Source::Recorded(r) => Ok(r.next_frame()),
            Source::Live(l) => l.next_frame(),
        }
    }
}

/// PNG/JPEG files of a folder, in name order.
#[derive(Debug)]
pub struct ImageFolder {
    dir: PathBuf,
    files: Vec<PathBuf>,
    next: usize,
    fps: Option<f64>,
}

impl ImageFolder {
    /// Lists the images of `dir`; `fps` sets frame times (else 1 frame per second is assumed
    /// for times, and `fps()` says unknown).
    pub fn open(dir: &Path, fps: Option<f64>) -> Result<Self, SourceError> {
        let err = |d: String| SourceError::Open { path: dir.to_owned(), detail: d };
        let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(|e| err(e.to_string()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.extension().and_then(|e| e.to_str()).is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"))
            })
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(err("no .png or .jpg frames".into()));
        }
        Ok(Self { dir: dir.to_owned(), files, next: 0, fps })
    }

    fn next_frame(&mut self) -> Result<Option<SourceFrame>, SourceError> {
        let Some(path) = self.files.get(self.next) else { return Ok(None) };
        let index = self.next;
        self.next += 1;
        let img = image::open(path).map_err(|e| SourceError::Frame {
            path: path.clone(),
            frame: index,
            detail: format!("not a readable image: {e}"),
        })?;
        if img.width() == 0 || img.height() == 0 {
            return Err(SourceError::Frame { path: path.clone(), frame: index, detail: "image is 0 x 0 pixels".into() });
        }
        Ok(Some(SourceFrame {
            index,
            time_s: beckon_core::time::seconds_at(index as f64, self.fps.unwrap_or(beckon_core::time::STILLS_RATE_HZ)),
            image: img.to_rgb8(),
            observations: None,
        }))
    }
}

/// Opens `path` as a local file only: `concat:a|b` or `http:...` in a name is not a protocol,
/// and a playlist may not pull in anything but local files.
fn open_local_file(path: &Path) -> Result<ffmpeg::format::context::Input, ffmpeg::Error> {
    let mut options = ffmpeg::Dictionary::new();
    options.set("protocol_whitelist", "file");
    ffmpeg::format::input_with_dictionary(&format!("file:{}", path.display()), options)
}

/// A video file decoded by FFmpeg, converted to RGB.
/// (Debug shows the path: FFmpeg's contexts have no Debug.)
pub struct VideoSource {
    path: PathBuf,
    input: ffmpeg::format::context::Input,
    stream: usize,
    decoder: ffmpeg::decoder::Video,
    scaler: ffmpeg::software::scaling::Context,
    time_base: f64,
    fps: Option<f64>,
    frames_hint: Option<usize>,
    index: usize,
    flushed: bool,
    pending: std::collections::VecDeque<SourceFrame>,
    /// The first frame's timestamp: times count from it (cameras stamp with the clock).
    first_pts: Option<i64>,
    /// Every frame's timestamp in presentation order, read from the packets when a seek first
    /// needs it: a frame's index is its place here, wherever decoding started.
    pts_index: Option<Vec<i64>>,
    /// Frames before this index are decoded (to reach a frame after a seek) but not converted
    /// or returned.
    skip_before: usize,
    /// Frames the decoder has produced since the file was opened, those skipped included.
    decoded: usize,
    /// The index of the frame decoded last.
    last_decoded: Option<usize>,
}

impl std::fmt::Debug for VideoSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VideoSource").field("path", &self.path).finish_non_exhaustive()
    }
}

impl VideoSource {
    /// Opens a video file.
    pub fn open(path: &Path) -> Result<Self, SourceError> {
        let err = |d: String| SourceError::Open { path: path.to_owned(), detail: d };
        let camera = path.starts_with("/dev");
        if !path.exists() {
            return Err(err(if camera { "no such camera device".into() } else { "no such file".into() }));
        }
        if path.to_str().is_none() {
            return Err(err("the path is not valid UTF-8, which FFmpeg needs".into()));
        }
        ffmpeg::init().map_err(|e| err(e.to_string()))?;
        // FFmpeg's own log would add lines to our one-line errors; we report what matters.
        ffmpeg::util::log::set_level(ffmpeg::util::log::Level::Fatal);
        let input = if camera {
            // A V4L2 camera (/dev/videoN) through libavdevice.
            ffmpeg::device::register_all();
            let v4l2 = ffmpeg::device::input::video()
                .find(|f| f.name().split(',').any(|n| n == "v4l2" || n == "video4linux2"))
                .ok_or_else(|| err("this FFmpeg has no video4linux2 input device".into()))?;
            ffmpeg::format::open_with(&path, &v4l2, ffmpeg::Dictionary::new())
                .map_err(|e| err(format!("cannot open the camera ({e})")))?
                .input()
        } else {
            open_local_file(path).map_err(|e| err(format!("not a video FFmpeg can read ({e})")))?
        };
        let stream = input.streams().best(ffmpeg::media::Type::Video).ok_or_else(|| err("no video stream".into()))?;
        let index = stream.index();
        let tb = stream.time_base();
        let time_base = f64::from(tb.numerator()) / f64::from(tb.denominator().max(1));
        let rate = stream.avg_frame_rate();
        let fps = (rate.denominator() != 0 && rate.numerator() > 0).then(|| f64::from(rate.numerator()) / f64::from(rate.denominator()));
        let frames_hint = usize::try_from(stream.frames()).ok().filter(|&n| n > 0);
        let context = ffmpeg::codec::context::Context::from_parameters(stream.parameters()).map_err(|e| err(e.to_string()))?;
        let decoder = context.decoder().video().map_err(|e| err(format!("cannot decode its video ({e})")))?;
        if decoder.width() == 0 || decoder.height() == 0 {
            return Err(err("video is 0 x 0 pixels".into()));
        }
        let scaler = ffmpeg::software::scaling::Context::get(
            decoder.format(),
            decoder.width(),
            decoder.height(),
            ffmpeg::format::Pixel::RGB24,
            decoder.width(),
            decoder.height(),
            ffmpeg::software::scaling::Flags::BILINEAR,
        )
        .map_err(|e| err(e.to_string()))?;
        Ok(Self {
            path: path.to_owned(),
            input,
            stream: index,
            decoder,
            scaler,
            time_base,
            fps,
            frames_hint,
            index: 0,
            flushed: false,
            pending: Default::default(),
            first_pts: None,
            pts_index: None,
            skip_before: 0,
            decoded: 0,
            last_decoded: None,
        })
    }

    /// Frames the decoder has produced since the file was opened (those passed over on the way
    /// to a frame included): the work a reader's requests cost.
    pub fn frames_decoded(&self) -> usize {
        self.decoded
    }

    /// The frame count, from the packets' timestamps (read once, without decoding).
    pub fn frame_count(&mut self) -> Result<usize, SourceError> {
        Ok(self.index_pts()?.map_or(0, <[i64]>::len))
    }

    /// Reads every packet's timestamp of the video stream, without decoding, once. `None` when
    /// a packet has none (frames then have no place but their count from the start).
    fn index_pts(&mut self) -> Result<Option<&[i64]>, SourceError> {
        if self.pts_index.is_none() {
            let mut input = open_local_file(&self.path)
                .map_err(|e| SourceError::Open { path: self.path.clone(), detail: format!("not a video FFmpeg can read ({e})") })?;
            let mut all = Vec::new();
            let mut complete = true;
            for (stream, packet) in input.packets() {
                if stream.index() != self.stream {
                    continue;
                }
                match packet.pts() {
                    Some(pts) => all.push(pts),
                    None => complete = false,
                }
            }
            all.sort_unstable();
            all.dedup();
            self.pts_index = Some(if complete { all } else { Vec::new() });
        }
        Ok(self.pts_index.as_deref().filter(|p| !p.is_empty()))
    }

    /// Moves to frame `n`: the next frame read is frame `n` (or the end, past the last). Seeks
    /// to the key frame at or before it and decodes from there, so a jump costs at most a key
    /// frame interval of decoding, wherever `n` is. A file without timestamps on every packet
    /// (or one whose seek lands after `n`) is decoded from the start instead. Returns whether
    /// the file has frame `n`.
    pub fn seek_frame(&mut self, n: usize) -> Result<bool, SourceError> {
        let Some(index) = self.index_pts()? else {
            // No timestamps to place frames by: from the start, counting.
            self.rewind(None, n)?;
            return Ok(self.frames_hint.is_none_or(|len| n < len));
        };
        let count = index.len();
        let (first, target) = (index[0], index.get(n).copied());
        self.first_pts = Some(first);
        let Some(target) = target else {
            self.pending.clear();
            self.flushed = true;
            self.index = count;
            return Ok(false);
        };
        // Stream time base -> FFmpeg's microseconds (seeking with no stream named takes them),
        // rounded down so that the key frame found is at or before the target.
        let target_us = (target as f64 * self.time_base * 1e6).floor() as i64;
        self.rewind(Some(target_us), n)?;
        // A container that cannot seek exactly may land after the target: then from the start.
        let landed = self.peek_next_index()?;
        if landed.is_some_and(|i| i > n) {
            self.rewind(None, n)?;
        }
        Ok(true)
    }

    /// Seeks the file to the key frame at or before `us` (FFmpeg's microseconds; `None`: the
    /// file's start, frame counting from 0 again), empties the decoder and passes over the
    /// frames before `frame`, the one sought (which an error names).
    fn rewind(&mut self, us: Option<i64>, frame: usize) -> Result<(), SourceError> {
        let sought = match us {
            Some(us) => self.input.seek(us, ..us),
            None => self.input.seek(i64::MIN, ..),
        };
        sought.map_err(|e| SourceError::Frame { path: self.path.clone(), frame, detail: format!("seek failed: {e}") })?;
        self.decoder.flush();
        self.pending.clear();
        self.flushed = false;
        self.skip_before = frame;
        if us.is_none() {
            self.index = 0;
        }
        Ok(())
    }

    /// Decodes until the decoder gives a frame and returns that frame's index (`None` at the
    /// end): where a seek landed. Frames before [`skip_before`](Self::skip_before) are not kept.
    fn peek_next_index(&mut self) -> Result<Option<usize>, SourceError> {
        let before = self.decoded;
        while self.decoded == before && !self.flushed {
            self.read_packet()?;
        }
        Ok(if self.decoded > before { self.last_decoded } else { None })
    }

    fn drain(&mut self) -> Result<(), SourceError> {
        let mut decoded = ffmpeg::frame::Video::empty();
        while self.decoder.receive_frame(&mut decoded).is_ok() {
            self.decoded += 1;
            let pts = decoded.timestamp();
            // Its place among the file's frames when they are indexed, else the count so far.
            let index = match (pts, &self.pts_index) {
                (Some(pts), Some(all)) if !all.is_empty() => all.binary_search(&pts).unwrap_or_else(|i| i),
                _ => self.index,
            };
            self.index = index + 1;
            self.last_decoded = Some(index);
            if index < self.skip_before {
                continue;
            }
            let mut rgb = ffmpeg::frame::Video::empty();
            self.scaler.run(&decoded, &mut rgb).map_err(|e| SourceError::Frame {
                path: self.path.clone(),
                frame: index,
                detail: e.to_string(),
            })?;
            let (w, h) = (rgb.width(), rgb.height());
            let stride = rgb.stride(0);
            let data = rgb.data(0);
            let mut buf = Vec::with_capacity((w * h * 3) as usize);
            for y in 0..h as usize {
                buf.extend_from_slice(&data[y * stride..y * stride + w as usize * 3]);
            }
            let image = RgbImage::from_raw(w, h, buf).ok_or_else(|| SourceError::Frame {
                path: self.path.clone(),
                frame: index,
                detail: "short frame".into(),
            })?;
            let time_s = match pts {
                Some(pts) => {
                    let first = *self.first_pts.get_or_insert(pts);
                    (pts - first) as f64 * self.time_base
                }
                None => beckon_core::time::seconds_at(index as f64, self.fps.unwrap_or(beckon_core::time::UNSTATED_SOURCE_RATE_HZ)),
            };
            self.pending.push_back(SourceFrame { index, time_s, image, observations: None });
        }
        Ok(())
    }

    /// Reads one packet into the decoder and takes what it decodes.
    fn read_packet(&mut self) -> Result<(), SourceError> {
        let mut packet = ffmpeg::Packet::empty();
        match packet.read(&mut self.input) {
            Ok(()) => {
                if packet.stream() != self.stream {
                    return Ok(());
                }
                // A corrupt packet is skipped, as players do; the decoder resynchronises.
                if self.decoder.send_packet(&packet).is_err() {
                    return Ok(());
                }
            }
            Err(ffmpeg::Error::Eof) => {
                let _ = self.decoder.send_eof();
                self.flushed = true;
            }
            // Corrupt data: skip it and read on (the demuxer resynchronises).
            Err(ffmpeg::Error::InvalidData) => return Ok(()),
            // A live device with nothing ready yet.
            Err(ffmpeg::Error::Other { errno }) if errno == ffmpeg::util::error::EAGAIN => {
                std::thread::sleep(std::time::Duration::from_millis(2));
                return Ok(());
            }
            // Anything else (a camera unplugged, an I/O error) ends the stream with an error,
            // never as if the source had ended normally.
            Err(e) => {
                return Err(SourceError::Frame { path: self.path.clone(), frame: self.index, detail: format!("read failed: {e}") });
            }
        }
        self.drain()
    }

    fn next_frame(&mut self) -> Result<Option<SourceFrame>, SourceError> {
        loop {
            if let Some(f) = self.pending.pop_front() {
                return Ok(Some(f));
            }
            if self.flushed {
                return Ok(None);
            }
            self.read_packet()?;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every frame of `path` decoded from the start: (index, time, pixels).
    fn decode_all(path: &Path) -> Vec<(usize, f64, Vec<u8>)> {
        let mut v = VideoSource::open(path).unwrap();
        std::iter::from_fn(|| v.next_frame().unwrap()).map(|f| (f.index, f.time_s, f.image.into_raw())).collect()
    }

    /// Seeks a fresh source to each of `targets` in turn and checks the frame read next is that
    /// frame of a decoding from the start, pixel for pixel, and that each jump decoded at most
    /// `max_decoded_per_jump` frames.
    fn check_seeks(path: &Path, targets: &[usize], max_decoded_per_jump: usize) {
        let all = decode_all(path);
        let mut v = VideoSource::open(path).unwrap();
        assert_eq!(v.frame_count().unwrap(), all.len(), "{}", path.display());
        for &n in targets {
            let before = v.frames_decoded();
            assert!(v.seek_frame(n).unwrap(), "frame {n}");
            let f = v.next_frame().unwrap().unwrap();
            let cost = v.frames_decoded() - before;
            assert_eq!((f.index, f.time_s), (all[n].0, all[n].1), "frame {n}");
            assert!(f.image.as_raw() == &all[n].2, "frame {n} of {}: other pixels after the seek", path.display());
            assert!(cost <= max_decoded_per_jump, "frame {n}: {cost} frames decoded to reach it");
            eprintln!("{}: frame {n} reached decoding {cost} frames", path.display());
        }
        // Past the end: nothing more, and back again.
        assert!(!v.seek_frame(all.len()).unwrap());
        assert!(v.next_frame().unwrap().is_none());
        assert!(v.seek_frame(3).unwrap());
        assert_eq!(v.next_frame().unwrap().unwrap().index, 3);
    }

    #[test]
    fn a_video_written_by_beckon_seeks_to_any_frame_decoding_at_most_a_key_frame_interval() {
        let path = std::env::temp_dir().join(format!("beckon-seek-{}.mp4", std::process::id()));
        // 90 frames at 30 fps, each its own picture (a bar whose place is the frame's number).
        let mut w = VideoWriter::create(&path, 64, 48, 30.0).unwrap();
        for i in 0..90u32 {
            let image = RgbImage::from_fn(64, 48, |x, y| {
                if (x + y / 8) % 64 == (i * 5) % 64 {
                    image::Rgb([250, 250, 250])
                } else {
                    image::Rgb([20, 40, 60])
                }
            });
            w.write(&image).unwrap();
        }
        w.finish().unwrap();
        // Key frames every 30 frames: a jump decodes at most those since the last one (+ the
        // decoder's delay).
        check_seeks(&path, &[75, 89, 10, 45, 44, 0], 30 + 8);
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn a_real_avi_seeks_to_any_frame_as_decoded_from_the_start() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/media/vtest.avi");
        if !path.exists() {
            eprintln!("skipped: {} is not there", path.display());
            return;
        }
        // OpenCV's sample (MPEG-4 Part 2 in AVI, 795 frames): its key frames are far apart, so
        // only the result is checked against decoding from the start, and that the last frame
        // costs less than decoding everything.
        check_seeks(&path, &[794, 400, 17, 793], 700);
    }
}
