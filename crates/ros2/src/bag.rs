//! The ROS 2 output as a bag (`beckon run --mcap DIR`): every message the DDS output publishes
//! (the same topics, types, headers and CDR bytes; see the crate's topic table) written into a
//! rosbag2 folder — `metadata.yaml` and one MCAP file with each type's `ros2msg` schema — so a
//! team opens a run in Foxglove or plays it into a robot's graph with `ros2 bag play DIR`.
//! With [`BagConfig::frames`], the annotated frames too, as `sensor_msgs/msg/CompressedImage`
//! (JPEG) on [`FRAMES_TOPIC`]: people's images are written only when asked.
//!
//! Unlike the network, a bag loses nothing: no stream message is dropped under load. Log and
//! publish times are the messages' header stamps (the frame's capture time, as the DDS output
//! stamps it; a bag played as the source keeps its images' stamps, so Beckon's bag lines up with
//! the robot's). The MCAP file is written under a hidden temporary name and takes its final name
//! only when the run ends, followed by `metadata.yaml`: a folder with `metadata.yaml` is a
//! complete bag.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use beckon_runtime::{Event, LoopFrame, RunSummary, Sink, SinkError, Step};
use serde::Serialize;

use crate::msgs::{Header, RosType};
use crate::{Durability, Messages, Outgoing, Payload};

/// The annotated frames' topic (image_transport's `compressed` under the base topic).
pub const FRAMES_TOPIC: &str = "/beckon/annotated/compressed";

/// The annotated frames' JPEG quality.
const JPEG_QUALITY: u8 = 80;

/// What the bag holds.
#[derive(Debug, Clone, PartialEq)]
pub struct BagConfig {
    /// `header.frame_id` of every stamped message (`None`: the source's, else
    /// [`DEFAULT_FRAME_ID`](crate::DEFAULT_FRAME_ID)).
    pub frame_id: Option<String>,
    /// The annotated frames (`--mcap-frames`): the engagement rule's threshold for the bars,
    /// and whether faces are blurred first.
    pub frames: Option<FramesConfig>,
}

/// How the annotated frames are drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FramesConfig {
    /// The engagement threshold the overlay ticks.
    pub tau: f32,
    /// Blur faces before drawing and encoding.
    pub blur_faces: bool,
}

/// The bag could not be started or written.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    /// The folder is unusable.
    #[error("--mcap {}: {detail}", path.display())]
    Folder {
        /// The folder.
        path: PathBuf,
        /// Why.
        detail: String,
    },
    /// Writing failed.
    #[error("--mcap {}: {detail}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// What failed.
        detail: String,
    },
}

/// `sensor_msgs/msg/CompressedImage`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CompressedImage {
    /// Capture time and camera frame.
    pub header: Header,
    /// `jpeg`.
    pub format: String,
    /// The encoded image (`uint8[]`: a length, then the bytes).
    pub data: ByteSeq,
}

impl RosType for CompressedImage {
    const PACKAGE: &'static str = "sensor_msgs";
    const NAME: &'static str = "CompressedImage";
}

/// A `uint8[]` serialised as one block of bytes (serde's per-element sequence writes the same
/// bytes, one call each).
#[derive(Debug, Clone, PartialEq)]
pub struct ByteSeq(pub Vec<u8>);

impl Serialize for ByteSeq {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_bytes(&self.0)
    }
}

/// A message as it goes into the bag.
#[derive(Debug)]
struct Encoded {
    type_name: String,
    cdr: Vec<u8>,
}

/// CDR, little-endian, with its encapsulation header (as rmw serialises and rosbag2 stores).
fn encode<T: RosType + Serialize>(msg: &T) -> Result<Encoded, String> {
    let type_name = format!("{}/msg/{}", T::PACKAGE, T::NAME);
    let mut cdr = vec![0x00, 0x01, 0x00, 0x00];
    cdr.extend(cdr_encoding::to_vec::<T, byteorder::LittleEndian>(msg).map_err(|e| format!("{type_name}: {e}"))?);
    Ok(Encoded { type_name, cdr })
}

fn encode_payload(payload: &Payload) -> Result<Encoded, String> {
    match payload {
        Payload::Ids(m) => encode(m),
        Payload::Roi(m) => encode(m),
        Payload::Skeleton(m) => encode(m.as_ref()),
        Payload::Engagement(m) => encode(m),
        Payload::Expression(m) => encode(m),
        Payload::Intent(m) => encode(m),
        Payload::Text(m) => encode(m),
        Payload::Flag(m) => encode(m),
        Payload::Value(m) => encode(m),
    }
}

/// rosbag2's separator between a type and each type it uses, in a `ros2msg` schema.
const SEPARATOR: &str = "================================================================================\n";

const TIME: (&str, &str) = ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n");
const HEADER: (&str, &str) = ("std_msgs/Header", "builtin_interfaces/Time stamp\nstring frame_id\n");
const POINT: (&str, &str) = ("hri_msgs/NormalizedPointOfInterest2D", "float32 x\nfloat32 y\nfloat32 c\n");

/// The `ros2msg` schema of each type Beckon writes: its fields (and the constants a reader needs
/// to interpret them), then every type it uses after a separator and `MSG: <type>`, as rosbag2
/// writes them. The definitions are those the DDS output follows (see [`crate::msgs`]).
fn definition(type_name: &str) -> Option<String> {
    let stamped = [HEADER, TIME];
    let (fields, uses): (&str, &[(&str, &str)]) = match type_name {
        "hri_msgs/msg/IdsList" => ("std_msgs/Header header\nstring[] ids\n", &stamped),
        "hri_msgs/msg/NormalizedRegionOfInterest2D" => {
            ("std_msgs/Header header\nfloat32 xmin\nfloat32 ymin\nfloat32 xmax\nfloat32 ymax\nfloat32 c\n", &stamped)
        }
        "hri_msgs/msg/Skeleton2D" => (
            concat!(
                "std_msgs/Header header\n",
                "uint8 NOSE=0\nuint8 NECK=1\nuint8 RIGHT_SHOULDER=2\nuint8 RIGHT_ELBOW=3\nuint8 RIGHT_WRIST=4\n",
                "uint8 LEFT_SHOULDER=5\nuint8 LEFT_ELBOW=6\nuint8 LEFT_WRIST=7\nuint8 RIGHT_HIP=8\nuint8 RIGHT_KNEE=9\n",
                "uint8 RIGHT_ANKLE=10\nuint8 LEFT_HIP=11\nuint8 LEFT_KNEE=12\nuint8 LEFT_ANKLE=13\nuint8 LEFT_EYE=14\n",
                "uint8 RIGHT_EYE=15\nuint8 LEFT_EAR=16\nuint8 RIGHT_EAR=17\n",
                "hri_msgs/NormalizedPointOfInterest2D[18] skeleton\n"
            ),
            &[HEADER, TIME, POINT],
        ),
        "hri_msgs/msg/EngagementLevel" => (
            "std_msgs/Header header\nuint8 UNKNOWN=0\nuint8 DISENGAGED=1\nuint8 ENGAGING=2\nuint8 ENGAGED=3\nuint8 DISENGAGING=4\nuint8 level\n",
            &stamped,
        ),
        "hri_msgs/msg/Expression" => {
            ("std_msgs/Header header\nstring expression\nfloat32 valence\nfloat32 arousal\nfloat32 confidence\n", &stamped)
        }
        "hri_actions_msgs/msg/Intent" => (
            concat!(
                "string ENGAGE_WITH=__intent_engage_with__\n",
                "string MODALITY_MOTION=motion\n",
                "string action\nstring data\nstring source\nstring modality\nuint8 priority\nfloat32 confidence\n"
            ),
            &[],
        ),
        "std_msgs/msg/String" => ("string data\n", &[]),
        "std_msgs/msg/Bool" => ("bool data\n", &[]),
        "std_msgs/msg/Float32" => ("float32 data\n", &[]),
        "sensor_msgs/msg/CompressedImage" => ("std_msgs/Header header\nstring format\nuint8[] data\n", &stamped),
        _ => return None,
    };
    let mut text = fields.to_owned();
    for (name, fields) in uses {
        text += &format!("{SEPARATOR}MSG: {name}\n{fields}");
    }
    Some(text)
}

/// One topic of the bag.
#[derive(Debug)]
struct Topic {
    channel: u16,
    type_name: String,
    durability: Durability,
    messages: u64,
}

/// The bag output: a sink of the frame loop.
pub struct BagSink {
    dir: PathBuf,
    file_name: String,
    temporary: PathBuf,
    writer: Option<mcap::Writer<BufWriter<File>>>,
    messages: Messages,
    frames: Option<FramesConfig>,
    canvas: image::RgbImage,
    topics: BTreeMap<String, Topic>,
    schemas: HashMap<String, u16>,
    sequence: u32,
    first_ns: Option<u64>,
    last_ns: u64,
    last_time_s: f64,
    /// Whether `dir` was made for this bag (and goes again if the bag is never finished).
    created_dir: bool,
}

impl std::fmt::Debug for BagSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BagSink").field("dir", &self.dir).field("topics", &self.topics.len()).finish_non_exhaustive()
    }
}

impl BagSink {
    /// Starts a bag in `dir`, which must not exist or be an empty folder (a bag is never
    /// written over another; a symlink to an empty folder is written through).
    pub fn create(dir: &Path, config: &BagConfig) -> Result<Self, BagError> {
        let folder = |detail: String| BagError::Folder { path: dir.to_owned(), detail };
        // rosbag2 names the file after its folder, and metadata.yaml lists it as text: a name
        // that is not UTF-8 would be a bag no reader finds its file in.
        if dir.file_name().is_some_and(|n| n.to_str().is_none()) {
            return Err(folder("the folder's name is not UTF-8, which rosbag2's metadata.yaml needs".into()));
        }
        let meta = std::fs::metadata(dir);
        let created_dir = meta.is_err();
        match meta {
            Ok(m) if !m.is_dir() => return Err(folder("exists and is not a folder".into())),
            Ok(_) => {
                let mut entries = std::fs::read_dir(dir).map_err(|e| folder(e.to_string()))?;
                if entries.next().is_some() {
                    return Err(folder("exists and is not empty (a bag is a folder of its own)".into()));
                }
            }
            Err(_) => std::fs::create_dir_all(dir).map_err(|e| folder(format!("cannot create it ({e})")))?,
        }
        // rosbag2 names the file after its folder.
        let stem = dir.file_name().and_then(|n| n.to_str()).filter(|n| !n.is_empty() && !n.starts_with('.')).unwrap_or("beckon");
        let file_name = format!("{stem}_0.mcap");
        let temporary = dir.join(format!(".{file_name}.partial"));
        if created_dir {
            beckon_core::atomic::made_folder(dir);
        }
        let file = File::create(&temporary).map_err(|e| BagError::Write { path: temporary.clone(), detail: e.to_string() })?;
        beckon_core::atomic::writing(&temporary);
        let options = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("beckon ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd));
        let writer =
            options.create(BufWriter::new(file)).map_err(|e| BagError::Write { path: temporary.clone(), detail: e.to_string() })?;
        Ok(Self {
            dir: dir.to_owned(),
            file_name,
            temporary,
            writer: Some(writer),
            messages: Messages::new(config.frame_id.as_deref()),
            frames: config.frames,
            canvas: image::RgbImage::new(0, 0),
            topics: BTreeMap::new(),
            schemas: HashMap::new(),
            sequence: 0,
            first_ns: None,
            last_ns: 0,
            last_time_s: 0.0,
            created_dir,
        })
    }

    /// The MCAP file the finished bag holds.
    pub fn mcap_path(&self) -> PathBuf {
        self.dir.join(&self.file_name)
    }

    /// Messages written so far.
    pub fn message_count(&self) -> u64 {
        self.topics.values().map(|t| t.messages).sum()
    }

    fn write_error(&self, detail: impl std::fmt::Display) -> SinkError {
        write_error(&self.temporary, detail)
    }

    fn write(&mut self, topic: &str, durability: Durability, encoded: Encoded, at_ns: u64) -> Result<(), SinkError> {
        let Some(writer) = self.writer.as_mut() else { return Ok(()) };
        let channel = match self.topics.get_mut(topic) {
            Some(t) => {
                t.messages += 1;
                t.channel
            }
            None => {
                let schema = match self.schemas.get(&encoded.type_name) {
                    Some(&id) => id,
                    None => {
                        let text = definition(&encoded.type_name)
                            .ok_or_else(|| write_error(&self.temporary, format!("{}: no definition", encoded.type_name)))?;
                        let id = writer
                            .add_schema(&encoded.type_name, "ros2msg", text.as_bytes())
                            .map_err(|e| write_error(&self.temporary, e))?;
                        self.schemas.insert(encoded.type_name.clone(), id);
                        id
                    }
                };
                let metadata = BTreeMap::from([("offered_qos_profiles".to_string(), qos_yaml(durability))]);
                let channel = writer.add_channel(schema, topic, "cdr", &metadata).map_err(|e| write_error(&self.temporary, e))?;
                self.topics.insert(topic.to_owned(), Topic { channel, type_name: encoded.type_name, durability, messages: 1 });
                channel
            }
        };
        self.sequence = self.sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader { channel_id: channel, sequence: self.sequence, log_time: at_ns, publish_time: at_ns };
        let written = writer.write_to_known_channel(&header, &encoded.cdr);
        self.first_ns.get_or_insert(at_ns);
        self.last_ns = self.last_ns.max(at_ns);
        written.map_err(|e| self.write_error(e))
    }

    fn write_all(&mut self, messages: Vec<Outgoing>, at_ns: u64) -> Result<(), SinkError> {
        for m in messages {
            let encoded = encode_payload(&m.payload).map_err(|e| self.write_error(e))?;
            self.write(&m.topic, m.durability, encoded, at_ns)?;
        }
        Ok(())
    }

    /// `metadata.yaml` as rosbag2 writes it (version 5, which every ROS 2 release from Humble
    /// on reads).
    fn metadata_yaml(&self) -> String {
        let start = self.first_ns.unwrap_or(0);
        let duration = self.last_ns.saturating_sub(start);
        let count = self.message_count();
        let mut y = String::from("rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n");
        y += &format!("  duration:\n    nanoseconds: {duration}\n  starting_time:\n    nanoseconds_since_epoch: {start}\n");
        y += &format!("  message_count: {count}\n  topics_with_message_count:\n");
        for (name, t) in &self.topics {
            y += &format!(
                "    - topic_metadata:\n        name: {}\n        type: {}\n        serialization_format: cdr\n        offered_qos_profiles: {}\n      message_count: {}\n",
                quoted(name),
                quoted(&t.type_name),
                quoted(&qos_yaml(t.durability)),
                t.messages
            );
        }
        let file = quoted(&self.file_name);
        y += &format!("  compression_format: \"\"\n  compression_mode: \"\"\n  relative_file_paths:\n    - {file}\n");
        y += &format!(
            "  files:\n    - path: {file}\n      starting_time:\n        nanoseconds_since_epoch: {start}\n      duration:\n        nanoseconds: {duration}\n      message_count: {count}\n"
        );
        y
    }

    fn close(&mut self) -> Result<(), SinkError> {
        let Some(mut writer) = self.writer.take() else { return Ok(()) };
        writer.finish().map_err(|e| self.write_error(e))?;
        let file = writer.into_inner().into_inner().map_err(|e| self.write_error(e.error()))?;
        file.sync_all().map_err(|e| self.write_error(e))?;
        drop(file);
        let path = self.mcap_path();
        beckon_core::atomic::rename_durably(&self.temporary, &path).map_err(|e| self.write_error(e))?;
        beckon_core::atomic::done_with(&self.temporary);
        beckon_core::atomic::done_with(&self.dir);
        let meta = self.dir.join("metadata.yaml");
        let io = |e: std::io::Error| write_error(&meta, e);
        let mut out = beckon_core::atomic::OutputFile::create(&meta).map_err(io)?;
        std::io::Write::write_all(&mut out, self.metadata_yaml().as_bytes()).map_err(io)?;
        out.commit().map_err(io)
    }
}

impl Drop for BagSink {
    /// A bag never finished (the run failed before its first frame) leaves nothing behind.
    fn drop(&mut self) {
        if self.writer.take().is_some() {
            let _ = std::fs::remove_file(&self.temporary);
            if self.created_dir {
                let _ = std::fs::remove_dir(&self.dir);
            }
            beckon_core::atomic::done_with(&self.temporary);
            beckon_core::atomic::done_with(&self.dir);
        }
    }
}

fn write_error(path: &Path, detail: impl std::fmt::Display) -> SinkError {
    SinkError::Other(Box::new(BagError::Write { path: path.to_owned(), detail: detail.to_string() }))
}

/// A YAML double-quoted scalar (JSON's escapes are YAML's).
fn quoted(s: &str) -> String {
    serde_json::Value::String(s.to_owned()).to_string()
}

/// The offered QoS of a topic, as rosbag2 records it (rmw's enum values: history 1 keep last;
/// reliability 1 reliable; durability 1 transient local, 2 volatile; liveliness 1 automatic;
/// durations infinite).
fn qos_yaml(durability: Durability) -> String {
    let (depth, durability) = (durability.depth(), if durability.transient_local() { 1 } else { 2 });
    let infinite = "\n    sec: 2147483647\n    nsec: 4294967295";
    format!(
        "- history: 1\n  depth: {depth}\n  reliability: 1\n  durability: {durability}\n  deadline:{infinite}\n  lifespan:{infinite}\n  liveliness: 1\n  liveliness_lease_duration:{infinite}\n  avoid_ros_namespace_conventions: false"
    )
}

impl Sink for BagSink {
    fn frame(&mut self, frame: &LoopFrame<'_>, step: &Step) -> Result<(), SinkError> {
        // The bag is the record of the run: the system clock anchors it as the DDS output's does.
        let out = self.messages.frame(frame, step, crate::unix_now_ns(), step.times.latency_ms / 1e3);
        let header = self.messages.header(frame.time_s);
        let at_ns = stamp_ns(&header);
        self.last_time_s = frame.time_s;
        self.write_all(out.must, at_ns)?;
        self.write_all(out.stream, at_ns)?;
        if let Some(config) = self.frames {
            beckon_runtime::overlay::copy_into(&mut self.canvas, frame.image);
            let jpeg = beckon_runtime::overlay::annotated_jpeg(
                &mut self.canvas,
                &step.observations,
                &step.states,
                config.tau,
                config.blur_faces,
                JPEG_QUALITY,
            )
            .ok_or_else(|| self.write_error(format!("frame {}: JPEG encoding failed", frame.index)))?;
            let msg = CompressedImage { header, format: "jpeg".into(), data: ByteSeq(jpeg) };
            let encoded = encode(&msg).map_err(|e| self.write_error(e))?;
            self.write(FRAMES_TOPIC, Durability::Stream, encoded, at_ns)?;
        }
        Ok(())
    }

    fn finish(&mut self, _final_events: &[Event], _summary: &RunSummary) -> Result<(), SinkError> {
        // The end's messages (everyone UNKNOWN, empty lists) only after frames: a run that read
        // none has no clock to stamp them with.
        if self.writer.is_some() && self.first_ns.is_some() {
            let end = self.messages.finish(self.last_time_s);
            let at_ns = stamp_ns(&self.messages.header(self.last_time_s));
            self.write_all(end.must, at_ns)?;
        }
        self.close()
    }
}

fn stamp_ns(header: &Header) -> u64 {
    u64::try_from(header.stamp.sec).unwrap_or(0) * 1_000_000_000 + u64::from(header.stamp.nanosec)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msgs::{IdsList, Time};

    #[test]
    fn schemas_spell_their_dependencies_as_rosbag2_does() {
        let header = format!("{SEPARATOR}MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n");
        let time = format!("{SEPARATOR}MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n");
        for ty in ["hri_msgs/msg/IdsList", "hri_msgs/msg/Skeleton2D", "sensor_msgs/msg/CompressedImage"] {
            let text = definition(ty).unwrap();
            assert!(text.starts_with("std_msgs/Header header\n") && text.contains(&format!("{header}{time}")), "{ty}: {text}");
        }
        assert!(definition("hri_msgs/msg/Skeleton2D").unwrap().contains("NormalizedPointOfInterest2D[18] skeleton"));
        assert!(definition("std_msgs/msg/Int8").is_none());
    }

    #[test]
    fn messages_are_cdr_with_rmws_header_and_alignment() {
        let msg = IdsList { header: Header { stamp: Time { sec: 5, nanosec: 1 }, frame_id: "cam".into() }, ids: vec!["b00001".into()] };
        let e = encode(&msg).unwrap();
        assert_eq!(e.type_name, "hri_msgs/msg/IdsList");
        let expected: Vec<u8> = [
            &[0u8, 1, 0, 0][..],
            &5u32.to_le_bytes(),
            &1u32.to_le_bytes(),
            &4u32.to_le_bytes(),
            b"cam\0",
            &1u32.to_le_bytes(),
            &7u32.to_le_bytes(),
            b"b00001\0",
        ]
        .concat();
        assert_eq!(e.cdr, expected);
        let img = CompressedImage { header: msg.header.clone(), format: "jpeg".into(), data: ByteSeq(vec![0xff, 0xd8]) };
        let e = encode(&img).unwrap();
        // "jpeg\0" ends at 21 of the body: the data's length is aligned to 24.
        assert_eq!(&e.cdr[4 + 16..], &[5, 0, 0, 0, b'j', b'p', b'e', b'g', 0, 0, 0, 0, 2, 0, 0, 0, 0xff, 0xd8]);
    }

    #[test]
    fn a_bag_is_never_written_into_a_folder_that_holds_something() {
        let root = std::env::temp_dir().join(format!("beckon-bag-create-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(root.join("full")).unwrap();
        std::fs::write(root.join("full/x"), b"x").unwrap();
        std::fs::write(root.join("file"), b"x").unwrap();
        let config = BagConfig { frame_id: Some("cam".into()), frames: None };
        let e = BagSink::create(&root.join("full"), &config).unwrap_err().to_string();
        assert!(e.contains("not empty"), "{e}");
        let e = BagSink::create(&root.join("file"), &config).unwrap_err().to_string();
        assert!(e.contains("not a folder"), "{e}");
        // A name that is not UTF-8 would be a bag whose metadata.yaml names another file.
        use std::os::unix::ffi::OsStrExt;
        let odd = root.join(std::ffi::OsStr::from_bytes(b"bag-\xff"));
        let e = BagSink::create(&odd, &config).unwrap_err().to_string();
        assert!(e.contains("not UTF-8") && !odd.exists(), "{e}");
        // A new folder: only the hidden temporary until the end.
        let mut sink = BagSink::create(&root.join("new"), &config).unwrap();
        let names = |d: &str| {
            let mut v: Vec<String> =
                std::fs::read_dir(root.join(d)).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
            v.sort();
            v
        };
        assert_eq!(names("new"), [".new_0.mcap.partial"]);
        sink.close().unwrap();
        assert_eq!(names("new"), ["metadata.yaml", "new_0.mcap"]);
        // A bag dropped unfinished (the run failed before it began) leaves nothing.
        drop(BagSink::create(&root.join("never"), &config).unwrap());
        assert!(!root.join("never").exists());
        std::fs::create_dir(root.join("empty")).unwrap();
        drop(BagSink::create(&root.join("empty"), &config).unwrap());
        assert!(names("empty").is_empty(), "a folder that was there stays, empty");
        let yaml = std::fs::read_to_string(root.join("new/metadata.yaml")).unwrap();
        assert!(yaml.contains("storage_identifier: mcap") && yaml.contains("- \"new_0.mcap\""), "{yaml}");
        std::fs::remove_dir_all(&root).unwrap();
    }
}
