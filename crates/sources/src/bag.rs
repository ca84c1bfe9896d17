//! ROS 2 bags as a source: rosbag2's MCAP storage (its default since Iron), read as the frames
//! of one image topic — `sensor_msgs/msg/Image` (raw pixels) or `sensor_msgs/msg/CompressedImage`
//! (JPEG or PNG) — with each frame's time from its header stamp (the message's log time when a
//! driver leaves the stamp at 0), counted from the first frame.
//!
//! A bag is a rosbag2 folder (`metadata.yaml` and its `.mcap` files, read in name order, so a
//! split bag plays whole) or one `.mcap` file. The file is streamed (one chunk in memory at a
//! time, zstd-compressed chunks as `ros2 bag record` writes them by default); the summary at its
//! end, when there is one, names the topics and counts their messages before any frame is read.
//! A recording that was cut off (a robot switched off while recording) plays up to its last
//! complete record, as `ros2 bag reindex` would recover it.

use std::collections::{BTreeMap, HashSet};
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use image::RgbImage;
use mcap::records::Record;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader};
use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader};
use mcap::McapError;

use crate::{SourceError, SourceFrame};

/// The first bytes of every MCAP file.
pub const MCAP_MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// An image side larger than this is refused as damaged rather than allocated.
const MAX_SIDE: u32 = 16_384;

/// An image of more pixels than an 8K camera's (7680 x 4320, 33 MP; 100 MB as RGB) is refused
/// too, before it is decoded.
const MAX_PIXELS: u64 = 7680 * 4320;

/// The longest record (a message, a chunk, a chunk's decompressed records) a file of `len`
/// bytes is read with: a damaged length field must be an error, not an allocation of terabytes.
/// 16 times the file, for chunks that compress well, within 64 MiB to 1 GiB.
fn record_limit(len: u64) -> usize {
    usize::try_from(len.saturating_mul(16).clamp(64 << 20, 1 << 30)).unwrap_or(1 << 30)
}

/// Frames read ahead at opening to measure the topic's rate.
const RATE_PROBE_FRAMES: usize = 30;

/// The two image types a bag's camera topic can carry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageKind {
    /// `sensor_msgs/msg/Image`: pixels as they are.
    Raw,
    /// `sensor_msgs/msg/CompressedImage`: a JPEG or PNG.
    Compressed,
}

impl ImageKind {
    /// The type of a channel's schema name, `None` when it is not an image (both the ROS 2
    /// spelling `pkg/msg/Type` and the short `pkg/Type` are accepted).
    pub fn of_schema(name: &str) -> Option<Self> {
        match name {
            "sensor_msgs/msg/Image" | "sensor_msgs/Image" => Some(Self::Raw),
            "sensor_msgs/msg/CompressedImage" | "sensor_msgs/CompressedImage" => Some(Self::Compressed),
            _ => None,
        }
    }
}

/// Whether `path` is a ROS 2 bag: a folder with `metadata.yaml` or `.mcap` files, or a file
/// named `.mcap` or that starts with MCAP's magic. Only regular files are looked into (a FIFO's first bytes
/// belong to its reader).
pub fn is_bag(path: &Path) -> bool {
    if path.is_dir() {
        let compressed = || {
            std::fs::read_dir(path).into_iter().flatten().flatten().any(|e| {
                let name = e.file_name().to_string_lossy().to_ascii_lowercase();
                name.ends_with(".mcap.zstd") || name.ends_with(".mcap.zst")
            })
        };
        return path.join("metadata.yaml").is_file() || mcap_files(path).is_ok_and(|f| !f.is_empty()) || compressed();
    }
    if !std::fs::metadata(path).is_ok_and(|m| m.is_file()) {
        return false;
    }
    // A file named .mcap is one (a damaged one is then refused as such, not as a video).
    if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("mcap")) {
        return true;
    }
    // A compressed one, to be refused as such.
    let name = path.file_name().map(|n| n.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
    if name.ends_with(".mcap.zstd") || name.ends_with(".mcap.zst") {
        return true;
    }
    let mut magic = [0u8; 8];
    File::open(path).and_then(|mut f| f.read_exact(&mut magic)).is_ok() && &magic == MCAP_MAGIC
}

/// Whether `path` is a ROS 1 bag (`#ROSBAG V2.0` first), to say so rather than fail as a video.
pub fn is_ros1_bag(path: &Path) -> bool {
    let mut magic = [0u8; 7];
    std::fs::metadata(path).is_ok_and(|m| m.is_file())
        && File::open(path).and_then(|mut f| f.read_exact(&mut magic)).is_ok()
        && &magic == b"#ROSBAG"
}

/// A folder's `.mcap` files in rosbag2's order: by name, the split index compared as a number
/// (`bag_2.mcap` before `bag_10.mcap`).
fn mcap_files(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "mcap") && p.is_file())
        .collect();
    let key = |p: &PathBuf| {
        let stem = p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let digits = stem.len() - stem.trim_end_matches(|c: char| c.is_ascii_digit()).len();
        let (head, tail) = stem.split_at(stem.len() - digits);
        (head.to_owned(), tail.parse::<u64>().unwrap_or(0), stem.clone())
    };
    files.sort_by_key(key);
    Ok(files)
}

/// One image topic of a bag.
#[derive(Debug, Clone, PartialEq, Eq)]
struct ImageTopic {
    name: String,
    kind: ImageKind,
    /// Messages, when every file's summary counts them.
    messages: Option<u64>,
}

/// What a bag holds: its image topics, and every topic with its type (for messages).
#[derive(Debug, Default)]
struct Contents {
    images: Vec<ImageTopic>,
    topics: BTreeMap<String, String>,
    /// A file has no summary: its recording was cut off before it was closed.
    cut_off: bool,
}

/// A ROS 2 bag's image topic, frame by frame.
pub struct BagSource {
    path: PathBuf,
    topic: String,
    kind: ImageKind,
    fps: Option<f64>,
    frames_hint: Option<usize>,
    /// A file of the bag was cut off (no summary): reading it to its end is not the whole bag.
    cut_off: bool,
    messages: MessageReader,
    index: usize,
    first_ns: Option<i64>,
    last_time_s: f64,
}

impl std::fmt::Debug for BagSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BagSource").field("path", &self.path).field("topic", &self.topic).finish_non_exhaustive()
    }
}

impl BagSource {
    /// Opens the bag at `path` on `topic`, or on its only image topic.
    pub fn open(path: &Path, topic: Option<&str>) -> Result<Self, SourceError> {
        let err = |detail: String| SourceError::Open { path: path.to_owned(), detail };
        let compressed_file = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("zstd") || e.eq_ignore_ascii_case("zst"));
        if compressed_file && path.is_file() {
            return Err(err("a zstd-compressed bag file (rosbag2's `--compression-mode file`): `zstd -d` it to its .mcap first".into()));
        }
        let files = if path.is_dir() { mcap_files(path).map_err(|e| err(e.to_string()))? } else { vec![path.to_owned()] };
        if files.is_empty()
            && path.is_dir()
            && std::fs::read_dir(path).into_iter().flatten().flatten().any(|e| {
                let name = e.file_name().to_string_lossy().to_ascii_lowercase();
                name.ends_with(".mcap.zstd") || name.ends_with(".mcap.zst")
            })
        {
            return Err(
                err("its .mcap files are zstd-compressed whole (rosbag2's `--compression-mode file`): `zstd -d` them first".into()),
            );
        }
        if files.is_empty() {
            return Err(err(
                "a rosbag2 folder without .mcap files: only the MCAP storage is read; `rosbags-convert --src IN --dst OUT --dst-storage mcap --compress zstd --compress-mode storage` (PyPI's rosbags) converts a .db3 bag".into(),
            ));
        }
        let contents = contents(&files).map_err(|(file, e)| SourceError::Open { path: file, detail: e })?;
        let list = |topics: &[ImageTopic]| topics.iter().map(|t| t.name.as_str()).collect::<Vec<_>>().join(", ");
        let chosen = match topic {
            Some(name) => match contents.images.iter().find(|t| t.name == name) {
                Some(t) => t.clone(),
                None => {
                    return Err(err(match contents.topics.get(name) {
                        Some(ty) => format!("--topic {name} is {ty}, not sensor_msgs/msg/Image or CompressedImage"),
                        None if contents.images.is_empty() => format!("--topic {name}: no such topic, and the bag has no image topic"),
                        None => format!("--topic {name}: no such topic (image topics: {})", list(&contents.images)),
                    }))
                }
            },
            None => match contents.images.as_slice() {
                [only] => only.clone(),
                [] => {
                    let all = contents.topics.iter().map(|(t, ty)| format!("{t} ({ty})")).collect::<Vec<_>>().join(", ");
                    return Err(err(format!(
                        "no sensor_msgs/msg/Image or CompressedImage topic (topics: {})",
                        if all.is_empty() { "none".into() } else { all }
                    )));
                }
                many => return Err(err(format!("{} image topics ({}): choose one with --topic", many.len(), list(many)))),
            },
        };
        let fps = probe_rate(&files, &chosen.name).map_err(|(file, e)| SourceError::Open { path: file, detail: e })?;
        // A cut-off file has no count of its own; the folder's metadata.yaml may still say it.
        let declared =
            chosen.messages.or_else(|| path.is_dir().then(|| declared_count(&path.join("metadata.yaml"), &chosen.name)).flatten());
        Ok(Self {
            path: path.to_owned(),
            messages: MessageReader::new(files, &chosen.name),
            topic: chosen.name,
            kind: chosen.kind,
            fps,
            frames_hint: declared.and_then(|n| usize::try_from(n).ok()).filter(|&n| n > 0),
            cut_off: contents.cut_off,
            index: 0,
            first_ns: None,
            last_time_s: 0.0,
        })
    }

    /// The topic read.
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// The topic's rate, measured on its first frames' stamps.
    pub fn fps(&self) -> Option<f64> {
        self.fps
    }

    /// The topic's message count, from the bag's summary, else its folder's `metadata.yaml`.
    pub fn len_hint(&self) -> Option<usize> {
        self.frames_hint
    }

    /// Whether a file of the bag was cut off before its recorder closed it (no summary section):
    /// its last complete chunk is where the recording stops, not where the bag ended.
    pub fn cut_off(&self) -> bool {
        self.cut_off
    }

    /// The first frame's stamp (Unix nanoseconds), once it is read.
    pub fn start_unix_ns(&self) -> Option<i64> {
        self.first_ns
    }

    /// The next frame, or `None` at the end of the bag.
    pub fn next_frame(&mut self) -> Result<Option<SourceFrame>, SourceError> {
        let frame = self.index;
        let message = self.messages.next().map_err(|(path, detail)| SourceError::Frame { path, frame, detail })?;
        let Some((log_time_ns, data)) = message else { return Ok(None) };
        let err = |detail: String| SourceError::Frame { path: self.path.clone(), frame, detail: format!("{}: {detail}", self.topic) };
        let (stamp_ns, image) = decode(self.kind, &data).map_err(err)?;
        // A stamp of 0 is a driver that does not stamp: the recorder's clock stands in.
        let ns = if stamp_ns != 0 { stamp_ns } else { i64::try_from(log_time_ns).unwrap_or(i64::MAX) };
        let first = *self.first_ns.get_or_insert(ns);
        // Times never go back (a stamp out of order would read as a jump back in time).
        let time_s = ((ns - first) as f64 / 1e9).max(self.last_time_s);
        self.last_time_s = time_s;
        self.index += 1;
        Ok(Some(SourceFrame { index: frame, time_s, image, observations: None }))
    }
}

/// What failed, and in which file.
type FileError = (PathBuf, String);

fn mcap_error(file: &Path, e: McapError) -> FileError {
    if let McapError::UnsupportedCompression(name) = &e {
        // lz4 is left out of the build (rosbag2 writes zstd by default).
        return (
            file.to_owned(),
            format!(
                "chunks compressed with {name}, which Beckon does not read (zstd and uncompressed chunks only): `rosbags-convert --src IN --dst OUT --dst-storage mcap --compress zstd --compress-mode storage` (PyPI's rosbags) rewrites the bag"
            ),
        );
    }
    (file.to_owned(), format!("not a readable MCAP file ({e})"))
}

/// The bag's topics from each file's summary (a file without one is scanned).
fn contents(files: &[PathBuf]) -> Result<Contents, FileError> {
    let mut out = Contents::default();
    for file in files {
        let io = |e: std::io::Error| (file.clone(), e.to_string());
        let mut f = File::open(file).map_err(io)?;
        let mut magic = [0u8; 8];
        f.read_exact(&mut magic).map_err(|_| (file.clone(), "shorter than an MCAP header".to_string()))?;
        if &magic != MCAP_MAGIC {
            return Err((file.clone(), "not an MCAP file (no MCAP magic)".into()));
        }
        let mut channels: Vec<(u16, String, String, String)> = Vec::new();
        let mut counts: Option<BTreeMap<u16, u64>> = None;
        match summary(&mut f).map_err(|e| mcap_error(file, e))? {
            Some(s) => {
                for c in s.channels.values() {
                    let schema = c.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default();
                    channels.push((c.id, c.topic.clone(), schema, c.message_encoding.clone()));
                }
                counts = s.stats.map(|st| st.channel_message_counts);
            }
            None => {
                channels = scan_channels(file)?;
                out.cut_off = true;
            }
        }
        for (id, topic, schema, encoding) in channels {
            out.topics.entry(topic.clone()).or_insert_with(|| schema.clone());
            let Some(kind) = ImageKind::of_schema(&schema) else { continue };
            if encoding != "cdr" {
                return Err((file.clone(), format!("{topic}: messages encoded as {encoding:?}, not ROS 2's cdr")));
            }
            // Counted only when every file's summary counts it.
            let n = counts.as_ref().map(|c| c.get(&id).copied().unwrap_or(0));
            match out.images.iter_mut().find(|t| t.name == topic) {
                Some(t) => t.messages = t.messages.zip(n).map(|(a, b)| a + b),
                None => out.images.push(ImageTopic { name: topic, kind, messages: n }),
            }
        }
    }
    Ok(out)
}

/// The `message_count` rosbag2's `metadata.yaml` at `path` gives `topic` (the count that follows
/// the topic's `name:` line), if it gives one.
fn declared_count(path: &Path, topic: &str) -> Option<u64> {
    let text = std::fs::read_to_string(path).ok()?;
    let unquote = |v: &str| v.trim().trim_matches(|c| c == '"' || c == '\'').to_owned();
    let mut in_topic = false;
    for line in text.lines() {
        let line = line.trim_start().trim_start_matches("- ");
        if let Some(name) = line.strip_prefix("name:") {
            in_topic = unquote(name) == topic;
        } else if let Some(n) = line.strip_prefix("message_count:").filter(|_| in_topic) {
            return n.trim().parse().ok();
        }
    }
    None
}

/// The summary section of an MCAP file, `None` when it has none (a recording cut off).
fn summary(f: &mut File) -> Result<Option<mcap::Summary>, McapError> {
    use std::io::Seek;
    let len = f.metadata()?.len();
    let options =
        mcap::sans_io::summary_reader::SummaryReaderOptions::default().with_file_size(len).with_record_length_limit(record_limit(len));
    let mut reader = SummaryReader::new_with_options(options);
    while let Some(event) = reader.next_event() {
        match event {
            Ok(SummaryReadEvent::ReadRequest(need)) => {
                let got = f.read(reader.insert(need))?;
                reader.notify_read(got);
            }
            Ok(SummaryReadEvent::SeekRequest(to)) => {
                let at = f.seek(to)?;
                reader.notify_seeked(at);
            }
            // No footer or a damaged one: no summary to trust.
            Err(_) => return Ok(None),
        }
    }
    Ok(reader.finish())
}

/// Channels of a file without a summary, by reading it through.
fn scan_channels(file: &Path) -> Result<Vec<(u16, String, String, String)>, FileError> {
    let mut schemas: BTreeMap<u16, String> = BTreeMap::new();
    let mut channels = Vec::new();
    each_record(file, &mut |record| {
        match record {
            Record::Schema { header, .. } => {
                schemas.insert(header.id, header.name);
            }
            Record::Channel(c) => {
                let schema = schemas.get(&c.schema_id).cloned().unwrap_or_default();
                channels.push((c.id, c.topic, schema, c.message_encoding));
            }
            _ => {}
        }
        true
    })?;
    channels.sort();
    channels.dedup();
    Ok(channels)
}

/// Calls `f` on each record of `file` (chunks opened) until it returns false. A file that ends
/// mid-record ends there.
fn each_record(file: &Path, f: &mut dyn FnMut(Record<'_>) -> bool) -> Result<(), FileError> {
    let mut input = File::open(file).map_err(|e| (file.to_owned(), e.to_string()))?;
    let mut reader = linear_reader(&input);
    while let Some(event) = reader.next_event() {
        match event {
            Ok(LinearReadEvent::ReadRequest(need)) => {
                let got = input.read(reader.insert(need)).map_err(|e| (file.to_owned(), e.to_string()))?;
                reader.notify_read(got);
            }
            Ok(LinearReadEvent::Record { opcode, data }) => {
                let record = mcap::parse_record(opcode, data).map_err(|e| mcap_error(file, e))?;
                if !f(record) {
                    return Ok(());
                }
            }
            Err(McapError::UnexpectedEof) => return Ok(()),
            Err(e) => return Err(mcap_error(file, e)),
        }
    }
    Ok(())
}

/// A reader of `file` whose records are bounded by its size.
fn linear_reader(file: &File) -> LinearReader {
    let len = file.metadata().map_or(0, |m| m.len());
    // Chunk CRCs checked: a damaged chunk is an error, not frames of garbage.
    LinearReader::new_with_options(
        mcap::sans_io::linear_reader::LinearReaderOptions::default()
            .with_record_length_limit(record_limit(len))
            .with_validate_chunk_crcs(true),
    )
}

/// The messages of one topic through a bag's files in order: (log time, CDR bytes).
struct MessageReader {
    files: std::vec::IntoIter<PathBuf>,
    topic: String,
    current: Option<(PathBuf, File, LinearReader)>,
    /// The topic's channel ids in the current file.
    channels: HashSet<u16>,
}

impl MessageReader {
    fn new(files: Vec<PathBuf>, topic: &str) -> Self {
        Self { files: files.into_iter(), topic: topic.to_owned(), current: None, channels: HashSet::new() }
    }

    fn next(&mut self) -> Result<Option<(u64, Vec<u8>)>, FileError> {
        loop {
            let Some((path, input, reader)) = &mut self.current else {
                let Some(path) = self.files.next() else { return Ok(None) };
                let input = File::open(&path).map_err(|e| (path.clone(), e.to_string()))?;
                let reader = linear_reader(&input);
                self.current = Some((path, input, reader));
                self.channels.clear();
                continue;
            };
            let event = match reader.next_event() {
                None | Some(Err(McapError::UnexpectedEof)) => {
                    self.current = None;
                    continue;
                }
                Some(Err(e)) => return Err(mcap_error(path, e)),
                Some(Ok(event)) => event,
            };
            match event {
                LinearReadEvent::ReadRequest(need) => {
                    let got = input.read(reader.insert(need)).map_err(|e| (path.clone(), e.to_string()))?;
                    reader.notify_read(got);
                }
                LinearReadEvent::Record { opcode, data } => match mcap::parse_record(opcode, data).map_err(|e| mcap_error(path, e))? {
                    Record::Channel(c) if c.topic == self.topic => {
                        self.channels.insert(c.id);
                    }
                    Record::Message { header, data } if self.channels.contains(&header.channel_id) => {
                        return Ok(Some((header.log_time, data.into_owned())));
                    }
                    _ => {}
                },
            }
        }
    }
}

/// The topic's rate: the median interval of its first frames' stamps (`None` under two frames
/// or when they all share one time).
fn probe_rate(files: &[PathBuf], topic: &str) -> Result<Option<f64>, FileError> {
    let mut reader = MessageReader::new(files.to_vec(), topic);
    let mut times_ns = Vec::new();
    while times_ns.len() < RATE_PROBE_FRAMES {
        let Some((log_time, data)) = reader.next()? else { break };
        let stamp = Cdr::new(&data).and_then(|mut c| c.stamp_ns()).unwrap_or(0);
        times_ns.push(if stamp != 0 { stamp } else { i64::try_from(log_time).unwrap_or(i64::MAX) });
    }
    let mut gaps: Vec<i64> = times_ns.windows(2).map(|w| w[1] - w[0]).filter(|&d| d > 0).collect();
    gaps.sort_unstable();
    Ok(gaps.get(gaps.len() / 2).map(|&median| 1e9 / median as f64))
}

/// A reader of ROS 2's CDR (XCDR version 1, as rmw serialises): a 4-byte encapsulation header,
/// then fields aligned to their size from the end of that header.
struct Cdr<'a> {
    body: &'a [u8],
    at: usize,
    little_endian: bool,
}

impl<'a> Cdr<'a> {
    fn new(data: &'a [u8]) -> Result<Self, String> {
        let (head, body) = data.split_at_checked(4).ok_or("shorter than a CDR header")?;
        let little_endian = match head[1] {
            0x00 => false,
            0x01 => true,
            // zstd's magic, 28 b5 2f fd: rosbag2's per-message compression.
            _ if data.starts_with(&[0x28, 0xb5, 0x2f, 0xfd]) => {
                return Err("the message is zstd-compressed on its own (rosbag2's `--compression-mode message`), which is not read: \
                     `rosbags-convert --src IN --dst OUT --dst-storage mcap --compress zstd --compress-mode storage` (PyPI's rosbags) \
                     rewrites it with the chunk compression that is"
                    .into())
            }
            other => return Err(format!("CDR encapsulation {other:#04x} is not plain CDR (0x00 / 0x01)")),
        };
        Ok(Self { body, at: 0, little_endian })
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.body.len()).ok_or("the message ends inside a field")?;
        let bytes = &self.body[self.at..end];
        self.at = end;
        Ok(bytes)
    }

    fn u32(&mut self) -> Result<u32, String> {
        self.at = self.at.next_multiple_of(4);
        let b: [u8; 4] = self.take(4)?.try_into().map_err(|_| "short field")?;
        Ok(if self.little_endian { u32::from_le_bytes(b) } else { u32::from_be_bytes(b) })
    }

    fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take(1)?[0])
    }

    fn bytes(&mut self) -> Result<&'a [u8], String> {
        let n = self.u32()? as usize;
        self.take(n)
    }

    /// A string: its length counts the terminating NUL.
    fn string(&mut self) -> Result<String, String> {
        let b = self.bytes()?;
        let b = b.strip_suffix(&[0]).unwrap_or(b);
        Ok(String::from_utf8_lossy(b).into_owned())
    }

    /// `std_msgs/Header`'s stamp in nanoseconds since the epoch (then its `frame_id`).
    fn stamp_ns(&mut self) -> Result<i64, String> {
        let sec = self.u32()? as i32;
        let nanosec = self.u32()?;
        Ok(i64::from(sec) * 1_000_000_000 + i64::from(nanosec))
    }
}

/// A CDR `sensor_msgs/Image` or `CompressedImage` (a bag's record: the encapsulation header
/// first) as its stamp (ns) and image; the entry point of the `ros_image` fuzz target.
pub fn decode(kind: ImageKind, data: &[u8]) -> Result<(i64, RgbImage), String> {
    let mut cdr = Cdr::new(data)?;
    let stamp = cdr.stamp_ns()?;
    let _frame_id = cdr.string()?;
    let image = match kind {
        ImageKind::Raw => {
            let height = cdr.u32()?;
            let width = cdr.u32()?;
            let encoding = cdr.string()?;
            let _big_endian = cdr.u8()?;
            let step = cdr.u32()?;
            let pixels = cdr.bytes()?;
            raw_image(width, height, &encoding, step, pixels)?
        }
        ImageKind::Compressed => {
            let format = cdr.string()?;
            compressed_image(&format, cdr.bytes()?)?
        }
    };
    Ok((stamp, image))
}

/// `sensor_msgs/CompressedImage`'s data (`format` as the message names it) as RGB: a JPEG or PNG.
pub fn compressed_image(format: &str, data: &[u8]) -> Result<RgbImage, String> {
    if format.contains("compressedDepth") {
        return Err(format!("format {format:?} is a depth image, not a camera's"));
    }
    let unreadable = |e: &dyn std::fmt::Display| format!("format {format:?}: not a readable JPEG or PNG ({e})");
    let reader = || image::ImageReader::new(std::io::Cursor::new(data)).with_guessed_format().map_err(|e| unreadable(&e));
    // The size from the header, before anything is decoded: a 33 KB 1-bit PNG can declare
    // 16384 x 16384 and decode to 805 MB of RGB.
    let (width, height) = reader()?.into_dimensions().map_err(|e| unreadable(&e))?;
    check_size(width, height)?;
    let mut decoding = reader()?;
    let mut limits = image::Limits::default();
    (limits.max_image_width, limits.max_image_height) = (Some(width), Some(height));
    // The decoded image and its RGB copy, with room for a decoder's rows.
    limits.max_alloc = Some(2 * 4 * u64::from(width) * u64::from(height) + (16 << 20));
    decoding.limits(limits);
    let img = decoding.decode().map_err(|e| unreadable(&e))?;
    check_size(img.width(), img.height())?;
    Ok(img.to_rgb8())
}

/// Refuses an image no camera makes: empty, over [`MAX_SIDE`] a side, or over [`MAX_PIXELS`].
fn check_size(width: u32, height: u32) -> Result<(), String> {
    if width == 0 || height == 0 {
        return Err("image is 0 x 0 pixels".into());
    }
    if width > MAX_SIDE || height > MAX_SIDE {
        return Err(format!("{width} x {height} pixels is larger than any camera's ({MAX_SIDE} a side at most)"));
    }
    if u64::from(width) * u64::from(height) > MAX_PIXELS {
        return Err(format!("{width} x {height} pixels is larger than any camera's ({} megapixels at most, 8K)", MAX_PIXELS / 1_000_000));
    }
    Ok(())
}

/// `sensor_msgs/Image` pixels as RGB. The encodings of colour cameras' drivers: `rgb8`,
/// `bgr8` (and OpenCV's `8UC3`, which is BGR), `rgba8`, `bgra8`, `mono8` (`8UC1`), the two
/// 4:2:2 YUV orders (`yuv422` = UYVY, `yuv422_yuy2` / `yuyv` = YUYV; BT.601, limited range), and
/// the four 8-bit Bayer mosaics of machine-vision cameras (`bayer_rggb8`, `bayer_bggr8`,
/// `bayer_gbrg8`, `bayer_grbg8`; each pixel the colours of its 2 x 2 cell, the two greens
/// averaged — half the sensor's colour resolution, enough for a person detector).
pub fn raw_image(width: u32, height: u32, encoding: &str, step: u32, pixels: &[u8]) -> Result<RgbImage, String> {
    check_size(width, height)?;
    #[derive(Clone, Copy)]
    enum Layout {
        Rgb,
        Bgr,
        Rgba,
        Bgra,
        Mono,
        Uyvy,
        Yuyv,
        /// The offsets of red and blue in a 2 x 2 cell (index = 2 y + x); green is the other two.
        Bayer {
            red: usize,
            blue: usize,
        },
    }
    let (layout, bytes_per_pixel) = match encoding {
        "rgb8" => (Layout::Rgb, 3),
        "bgr8" | "8UC3" => (Layout::Bgr, 3),
        "rgba8" => (Layout::Rgba, 4),
        "bgra8" => (Layout::Bgra, 4),
        "mono8" | "8UC1" => (Layout::Mono, 1),
        "yuv422" | "uyvy" => (Layout::Uyvy, 2),
        "yuv422_yuy2" | "yuyv" => (Layout::Yuyv, 2),
        "bayer_rggb8" => (Layout::Bayer { red: 0, blue: 3 }, 1),
        "bayer_bggr8" => (Layout::Bayer { red: 3, blue: 0 }, 1),
        "bayer_gbrg8" => (Layout::Bayer { red: 2, blue: 1 }, 1),
        "bayer_grbg8" => (Layout::Bayer { red: 1, blue: 2 }, 1),
        other => {
            return Err(format!(
                "encoding {other:?} is not read (rgb8, bgr8, rgba8, bgra8, mono8, yuv422, yuv422_yuy2, bayer_*8; a depth or 16-bit image is not a colour camera's)"
            ))
        }
    };
    let row = width as usize * bytes_per_pixel;
    let step = step as usize;
    if step < row {
        return Err(format!("step {step} is shorter than a row of {width} {encoding} pixels ({row} bytes)"));
    }
    let needed = step.checked_mul(height as usize - 1).and_then(|n| n.checked_add(row)).unwrap_or(usize::MAX);
    if pixels.len() < needed {
        return Err(format!("{} bytes of pixels, {width} x {height} {encoding} needs {needed}", pixels.len()));
    }
    let mut out = Vec::with_capacity(width as usize * height as usize * 3);
    for y in 0..height as usize {
        let line = &pixels[y * step..y * step + row];
        match layout {
            Layout::Rgb => out.extend_from_slice(line),
            Layout::Bgr => line.chunks_exact(3).for_each(|p| out.extend_from_slice(&[p[2], p[1], p[0]])),
            Layout::Rgba => line.chunks_exact(4).for_each(|p| out.extend_from_slice(&p[..3])),
            Layout::Bgra => line.chunks_exact(4).for_each(|p| out.extend_from_slice(&[p[2], p[1], p[0]])),
            Layout::Mono => line.iter().for_each(|&v| out.extend_from_slice(&[v, v, v])),
            Layout::Bayer { red, blue } => {
                // A pixel takes its 2 x 2 cell's colours; an odd last row or column repeats its
                // neighbour.
                let cell_row = |dy: usize| {
                    let y = ((y & !1) + dy).min(height as usize - 1);
                    &pixels[y * step..y * step + row]
                };
                let (top, bottom) = (cell_row(0), cell_row(1));
                for x in 0..width as usize {
                    let (x0, x1) = (x & !1, ((x & !1) + 1).min(width as usize - 1));
                    let cell = [top[x0], top[x1], bottom[x0], bottom[x1]];
                    let green: u16 = (0..4).filter(|&k| k != red && k != blue).map(|k| u16::from(cell[k])).sum();
                    out.extend_from_slice(&[cell[red], (green / 2) as u8, cell[blue]]);
                }
            }
            Layout::Uyvy | Layout::Yuyv => {
                let pairs = line.chunks_exact(4);
                let half = pairs.remainder();
                // The chroma of the last whole pair, for a last pixel that has only half of one.
                let mut v_before = 128;
                for pair in pairs {
                    let (y0, u, y1, v) = match layout {
                        Layout::Uyvy => (pair[1], pair[0], pair[3], pair[2]),
                        _ => (pair[0], pair[1], pair[2], pair[3]),
                    };
                    out.extend_from_slice(&yuv_to_rgb(y0, u, v));
                    out.extend_from_slice(&yuv_to_rgb(y1, u, v));
                    v_before = v;
                }
                // An odd width leaves the last pixel its luma and U alone (a 1-pixel-wide image
                // has nothing else): V comes from the pair before it, or is neutral.
                if let [a, b] = *half {
                    let (y, u) = match layout {
                        Layout::Uyvy => (b, a),
                        _ => (a, b),
                    };
                    out.extend_from_slice(&yuv_to_rgb(y, u, v_before));
                }
            }
        }
    }
    out.truncate(width as usize * height as usize * 3);
    RgbImage::from_raw(width, height, out).ok_or_else(|| "short image".into())
}

/// BT.601 limited-range YUV to RGB.
fn yuv_to_rgb(y: u8, u: u8, v: u8) -> [u8; 3] {
    let c = 1.164 * (f32::from(y) - 16.0);
    let (d, e) = (f32::from(u) - 128.0, f32::from(v) - 128.0);
    let q = |x: f32| x.round().clamp(0.0, 255.0) as u8;
    [q(c + 1.596 * e), q(c - 0.392 * d - 0.813 * e), q(c + 2.017 * d)]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A CDR (little-endian) `sensor_msgs/Image`, written field by field as rmw lays it out.
    fn image_message(frame_id: &str, width: u32, height: u32, encoding: &str, step: u32, data: &[u8]) -> Vec<u8> {
        let mut b = vec![0u8, 1, 0, 0];
        let mut body: Vec<u8> = Vec::new();
        let pad = |body: &mut Vec<u8>, n: usize| {
            while !body.len().is_multiple_of(n) {
                body.push(0);
            }
        };
        let string = |body: &mut Vec<u8>, s: &str| {
            pad(body, 4);
            body.extend_from_slice(&(s.len() as u32 + 1).to_le_bytes());
            body.extend_from_slice(s.as_bytes());
            body.push(0);
        };
        body.extend_from_slice(&7i32.to_le_bytes());
        body.extend_from_slice(&250_000_000u32.to_le_bytes());
        string(&mut body, frame_id);
        pad(&mut body, 4);
        body.extend_from_slice(&height.to_le_bytes());
        body.extend_from_slice(&width.to_le_bytes());
        string(&mut body, encoding);
        body.push(0);
        pad(&mut body, 4);
        body.extend_from_slice(&step.to_le_bytes());
        body.extend_from_slice(&(data.len() as u32).to_le_bytes());
        body.extend_from_slice(data);
        b.extend(body);
        b
    }

    #[test]
    fn raw_images_decode_in_every_channel_order_with_padded_rows() {
        // 2 x 2, rows padded to 8 bytes; frame ids of every length mod 4 shift the alignment.
        let bgr = [10, 20, 30, 40, 50, 60, 0, 0, 70, 80, 90, 100, 110, 120, 0, 0];
        for frame_id in ["", "c", "ca", "cam", "cam0"] {
            let (stamp, img) = decode(ImageKind::Raw, &image_message(frame_id, 2, 2, "bgr8", 8, &bgr)).unwrap();
            assert_eq!(stamp, 7_250_000_000, "{frame_id:?}");
            assert_eq!(img.as_raw(), &[30, 20, 10, 60, 50, 40, 90, 80, 70, 120, 110, 100], "{frame_id:?}");
        }
        let rgba = [1, 2, 3, 255, 4, 5, 6, 255];
        let (_, img) = decode(ImageKind::Raw, &image_message("cam", 2, 1, "rgba8", 8, &rgba)).unwrap();
        assert_eq!(img.as_raw(), &[1, 2, 3, 4, 5, 6]);
        let (_, img) = decode(ImageKind::Raw, &image_message("cam", 3, 1, "mono8", 3, &[0, 128, 255])).unwrap();
        assert_eq!(img.as_raw(), &[0, 0, 0, 128, 128, 128, 255, 255, 255]);
        // YUYV white and black: Y 235 / 16 at neutral chroma.
        let (_, img) = decode(ImageKind::Raw, &image_message("cam", 2, 1, "yuv422_yuy2", 4, &[235, 128, 16, 128])).unwrap();
        assert_eq!(img.as_raw(), &[255, 255, 255, 0, 0, 0]);
        let (_, uyvy) = decode(ImageKind::Raw, &image_message("cam", 2, 1, "yuv422", 4, &[128, 235, 128, 16])).unwrap();
        assert_eq!(uyvy.as_raw(), img.as_raw());
        // Odd widths: the last pixel has half a pair (its Y and U), down to a 1-pixel-wide image
        // whose every row is half a pair (a panic before: the neighbour it copied did not exist).
        for (encoding, row) in [("yuv422_yuy2", [235u8, 128, 16, 128, 235, 128]), ("yuv422", [128, 235, 128, 16, 128, 235])] {
            let (_, img) = decode(ImageKind::Raw, &image_message("cam", 3, 1, encoding, 6, &row)).unwrap();
            assert_eq!(img.as_raw(), &[255, 255, 255, 0, 0, 0, 255, 255, 255], "{encoding}");
            let column = [row[0], row[1], row[0], row[1], row[0], row[1], row[0], row[1]];
            let (_, img) = decode(ImageKind::Raw, &image_message("cam", 1, 4, encoding, 2, &column)).unwrap();
            assert_eq!((img.width(), img.height()), (1, 4), "{encoding}");
            assert!(img.pixels().all(|p| p.0 == [255, 255, 255]), "{encoding}: {:?}", img.as_raw());
        }
        // Bayer: each 2 x 2 cell's red, mean green and blue, whatever the cell's order.
        for (encoding, cell) in [
            ("bayer_rggb8", [10, 20, 30, 40]),
            ("bayer_bggr8", [40, 20, 30, 10]),
            ("bayer_gbrg8", [20, 40, 10, 30]),
            ("bayer_grbg8", [20, 10, 40, 30]),
        ] {
            // 3 x 3: the odd last row and column repeat their neighbours.
            let pixels = [cell[0], cell[1], cell[0], cell[2], cell[3], cell[2], cell[0], cell[1], cell[0]];
            let (_, img) = decode(ImageKind::Raw, &image_message("cam", 3, 3, encoding, 3, &pixels)).unwrap();
            assert_eq!(img.get_pixel(0, 0).0, [10, 25, 40], "{encoding}");
            assert_eq!(img.get_pixel(1, 1).0, [10, 25, 40], "{encoding}");
            // The last cell is clamped to its one sensor value.
            assert_eq!(img.get_pixel(2, 2).0, [cell[0]; 3], "{encoding}");
        }
    }

    #[test]
    fn a_png_declaring_a_huge_image_is_refused_before_it_is_decoded() {
        // A 1-bit 16384 x 16384 PNG of zeros: ~33 KB compressed, 805 MB as RGB once decoded.
        let (w, h) = (16_384u32, 16_384u32);
        let mut png = Vec::new();
        {
            let mut encoder = png::Encoder::new(&mut png, w, h);
            encoder.set_color(png::ColorType::Grayscale);
            encoder.set_depth(png::BitDepth::One);
            let mut writer = encoder.write_header().unwrap();
            let mut stream = writer.stream_writer().unwrap();
            let row = vec![0u8; (w / 8) as usize];
            for _ in 0..h {
                std::io::Write::write_all(&mut stream, &row).unwrap();
            }
            stream.finish().unwrap();
        }
        assert!(png.len() < 200_000, "{} bytes", png.len());
        // It passed the side check (16384 a side) and was decoded whole; now its header's size
        // is refused before decoding (and a decode is bounded by the size its header gives).
        let e = compressed_image("png", &png).unwrap_err();
        assert!(e.contains("16384 x 16384") && e.contains("megapixels"), "{e}");
        // A camera's size still decodes.
        let mut small = Vec::new();
        image::RgbImage::new(64, 48).write_to(&mut std::io::Cursor::new(&mut small), image::ImageFormat::Png).unwrap();
        assert_eq!(compressed_image("png", &small).unwrap().dimensions(), (64, 48));
    }

    #[test]
    fn big_endian_cdr_reads_the_same() {
        let mut body = Vec::new();
        body.extend_from_slice(&[0, 0, 0, 0]); // BE encapsulation
        body.extend_from_slice(&3i32.to_be_bytes());
        body.extend_from_slice(&5u32.to_be_bytes());
        body.extend_from_slice(&1u32.to_be_bytes()); // frame_id "" (its NUL)
        body.extend_from_slice(&[0, 0, 0, 0]);
        body.extend_from_slice(&1u32.to_be_bytes()); // height
        body.extend_from_slice(&1u32.to_be_bytes()); // width
        body.extend_from_slice(&5u32.to_be_bytes());
        body.extend_from_slice(b"rgb8\0");
        body.extend_from_slice(&[0, 0, 0]); // is_bigendian + padding
        body.extend_from_slice(&3u32.to_be_bytes());
        body.extend_from_slice(&3u32.to_be_bytes());
        body.extend_from_slice(&[9, 8, 7]);
        let (stamp, img) = decode(ImageKind::Raw, &body).unwrap();
        assert_eq!((stamp, img.as_raw().as_slice()), (3_000_000_005, &[9u8, 8, 7][..]));
    }

    #[test]
    fn bad_images_are_refused_with_what_is_wrong() {
        let short = image_message("cam", 4, 4, "rgb8", 12, &[0; 20]);
        assert!(decode(ImageKind::Raw, &short).unwrap_err().contains("20 bytes of pixels"));
        let depth = image_message("cam", 1, 1, "16UC1", 2, &[0, 0]);
        assert!(decode(ImageKind::Raw, &depth).unwrap_err().contains("\"16UC1\" is not read"));
        let narrow = image_message("cam", 4, 1, "rgb8", 6, &[0; 12]);
        assert!(decode(ImageKind::Raw, &narrow).unwrap_err().contains("step 6"));
        let huge = image_message("cam", 100_000, 1, "rgb8", 300_000, &[]);
        assert!(decode(ImageKind::Raw, &huge).unwrap_err().contains("larger than any camera"));
        let mut cut = image_message("cam", 1, 1, "rgb8", 3, &[1, 2, 3]);
        cut.truncate(20);
        assert!(decode(ImageKind::Raw, &cut).unwrap_err().contains("ends inside a field"));
        assert!(decode(ImageKind::Raw, &[0, 2, 0, 0, 1]).unwrap_err().contains("not plain CDR"));
        // A message compressed on its own says so, not "encapsulation 0xb5".
        let e = decode(ImageKind::Raw, &[0x28, 0xb5, 0x2f, 0xfd, 0, 0, 0, 0]).unwrap_err();
        assert!(e.contains("zstd-compressed on its own") && !e.contains("0xb5"), "{e}");
    }

    /// A small MCAP file of `frames` 2 x 2 `rgb8` images on `/cam`, `compression` for its chunks.
    fn small_bag(frames: u32, compression: Option<mcap::Compression>) -> Vec<u8> {
        let mut out = std::io::Cursor::new(Vec::new());
        {
            let mut w = mcap::WriteOptions::new().profile("ros2").compression(compression).chunk_size(Some(300)).create(&mut out).unwrap();
            let schema = w.add_schema("sensor_msgs/msg/Image", "ros2msg", b"std_msgs/Header header\n").unwrap();
            let chan = w.add_channel(schema, "/cam", "cdr", &BTreeMap::new()).unwrap();
            for i in 0..frames {
                let mut msg = image_message("cam", 2, 2, "rgb8", 6, &[i as u8; 12]);
                // Stamped 0.2 s apart, logged 0.1 s apart: the stamps are the clock.
                let stamp_ns = 5_000_000_000 + u64::from(i) * 200_000_000;
                msg[4..8].copy_from_slice(&((stamp_ns / 1_000_000_000) as u32).to_le_bytes());
                msg[8..12].copy_from_slice(&((stamp_ns % 1_000_000_000) as u32).to_le_bytes());
                let t = 1_000_000_000 + u64::from(i) * 100_000_000;
                let header = mcap::records::MessageHeader { channel_id: chan, sequence: i, log_time: t, publish_time: t };
                w.write_to_known_channel(&header, &msg).unwrap();
            }
            w.finish().unwrap();
        }
        out.into_inner()
    }

    #[test]
    fn a_pixel_changed_inside_a_chunk_fails_its_crc_instead_of_playing() {
        let dir = std::env::temp_dir().join(format!("beckon-bag-crc-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("b.mcap");
        let mut bag = small_bag(6, None);
        // Frame 3's pixels, [3; 12], in its (uncompressed) chunk: one of them changed.
        let at = bag.windows(12).position(|w| w == [3u8; 12]).unwrap();
        bag[at] = 200;
        std::fs::write(&path, &bag).unwrap();
        // Refused at opening (the rate probe reads the first frames) or while playing.
        let mut played = Vec::new();
        let error = match BagSource::open(&path, None) {
            Err(e) => e.to_string(),
            Ok(mut source) => loop {
                match source.next_frame() {
                    Ok(Some(f)) => played.push(f.image.get_pixel(0, 0).0[0]),
                    Ok(None) => panic!("a damaged chunk played to the end: {played:?}"),
                    Err(e) => break e.to_string(),
                }
            },
        };
        assert!(error.contains("Chunk CRC failed") && error.contains("b.mcap"), "{error}");
        assert!(!played.contains(&200), "the changed pixel never reaches a frame: {played:?}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_bag_plays_on_its_stamps_and_any_damage_is_an_error_or_an_end_never_a_panic() {
        let dir = std::env::temp_dir().join(format!("beckon-bag-damage-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("b.mcap");
        for compression in [None, Some(mcap::Compression::Zstd)] {
            let good = small_bag(6, compression);
            std::fs::write(&path, &good).unwrap();
            let mut bag = BagSource::open(&path, None).unwrap();
            assert_eq!((bag.topic(), bag.len_hint(), bag.fps().map(|f| f.round())), ("/cam", Some(6), Some(5.0)));
            let mut n = 0;
            while let Some(f) = bag.next_frame().unwrap() {
                assert_eq!((f.index, f.image.get_pixel(1, 1).0), (n, [n as u8; 3]));
                assert!((f.time_s - 0.2 * n as f64).abs() < 1e-9, "frame {n} at {}", f.time_s);
                assert_eq!(bag.start_unix_ns(), Some(5_000_000_000));
                n += 1;
            }
            assert_eq!(n, 6);
            assert!(!bag.cut_off(), "a finished bag is whole");
            // Its first 60 %: cut off (no summary), said so.
            std::fs::write(&path, &good[..good.len() * 3 / 5]).unwrap();
            assert!(BagSource::open(&path, None).is_ok_and(|b| b.cut_off()));
            // Every prefix and every byte inverted: frames then an end or a one-line error.
            let mut damaged: Vec<Vec<u8>> = (0..good.len()).map(|k| good[..k].to_vec()).collect();
            damaged.extend((0..good.len()).map(|k| {
                let mut b = good.clone();
                b[k] ^= 0xff;
                b
            }));
            for bytes in damaged {
                std::fs::write(&path, &bytes).unwrap();
                let Ok(mut bag) = BagSource::open(&path, None) else { continue };
                for _ in 0..10 {
                    match bag.next_frame() {
                        Ok(Some(_)) => {}
                        Ok(None) => break,
                        Err(e) => {
                            assert!(!e.to_string().contains('\n'), "{e}");
                            break;
                        }
                    }
                }
            }
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bags_beckon_does_not_read_are_named_with_the_command_that_converts_them() {
        let dir = std::env::temp_dir().join(format!("beckon-bag-other-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("db3")).unwrap();
        std::fs::write(dir.join("old.bag"), b"#ROSBAG V2.0\n").unwrap();
        std::fs::write(dir.join("db3/metadata.yaml"), b"rosbag2_bagfile_information: {}\n").unwrap();
        std::fs::write(dir.join("db3/db3_0.db3"), b"").unwrap();
        std::fs::create_dir_all(dir.join("zst")).unwrap();
        std::fs::write(dir.join("zst/zst_0.mcap.zstd"), [0x28, 0xb5, 0x2f, 0xfd, 0, 0]).unwrap();
        std::fs::write(dir.join("one.mcap.zstd"), [0x28, 0xb5, 0x2f, 0xfd, 0, 0]).unwrap();
        for path in ["zst", "one.mcap.zstd"] {
            let e = crate::Source::open(&dir.join(path)).unwrap_err().to_string();
            assert!(e.contains("zstd -d") && !e.contains(".db3"), "{path}: {e}");
        }
        for (path, says) in [("old.bag", "a ROS 1 bag"), ("db3", "without .mcap files")] {
            let e = crate::Source::open(&dir.join(path)).unwrap_err().to_string();
            assert!(e.contains(says) && e.contains("rosbags-convert"), "{e}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn split_bags_play_in_index_order() {
        let dir = std::env::temp_dir().join(format!("beckon-bag-order-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for n in ["run_10.mcap", "run_2.mcap", "run_0.mcap", "notes.txt"] {
            std::fs::write(dir.join(n), b"").unwrap();
        }
        let names: Vec<String> = mcap_files(&dir).unwrap().iter().map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect();
        assert_eq!(names, ["run_0.mcap", "run_2.mcap", "run_10.mcap"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
