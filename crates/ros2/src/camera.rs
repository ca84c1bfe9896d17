//! The robot's own camera: a live ROS 2 image topic (`sensor_msgs/Image` or `CompressedImage`)
//! as a [`LiveSource`] of the frame loop (`run --source ros2:TOPIC`), over the same DDS
//! participant as the ROS4HRI output.
//!
//! A thread owns the subscription and keeps only the newest message: the pipeline, when it asks,
//! decodes that one, and the messages it replaced are counted as skipped — a camera's frames are
//! never queued behind a busy CPU. The message type is the one the topic's publishers announce
//! in discovery; the reader is best effort and volatile, which matches camera drivers'
//! sensor-data QoS and reliable publishers alike.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use beckon_sources::bag::{compressed_image, raw_image};
use beckon_sources::{LiveSource, SourceError, SourceFrame};
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::qos::History;
use ros2_client::{Context, MessageTypeName, Name, Node, NodeName, NodeOptions, QosProfile, Subscription};
use serde::Deserialize;

use crate::msgs::Header;
use crate::Ros2Error;

/// The DDS name of `sensor_msgs/msg/Image`.
const IMAGE_DDS: &str = "sensor_msgs::msg::dds_::Image_";
/// The DDS name of `sensor_msgs/msg/CompressedImage`.
const COMPRESSED_DDS: &str = "sensor_msgs::msg::dds_::CompressedImage_";

/// The UDP receive buffer each DDS socket asks for: a camera's image arrives as a burst of
/// fragments (a 640 x 480 bgr8 image is 0.9 MB, a 4K one 25 MB) and best effort loses the whole
/// image if one is dropped. The kernel caps it at `net.core.rmem_max` (Linux's default 4 MiB
/// holds raw images up to about 1080p; docs/ros2.md says how to raise it for raw 4K).
const SOCKET_RECEIVE_BUFFER: usize = 64 << 20;

/// The largest image message reassembled from DDS fragments: 64 MiB holds a raw 4096 x 4096
/// rgba8 frame (a 4K bgr8 one is 25 MB). A fragment declaring more is refused before anything is
/// allocated, and so is one from a writer this participant has not matched.
pub const MAX_FRAGMENTED_SAMPLE_BYTES: usize = 64 << 20;

/// What incomplete fragmented samples may hold at once, in all: two of the largest. Discovery's
/// own samples, which any sender may address, have RustDDS's smaller bound (1 MiB each, 8 MiB in
/// all) apart from this one.
pub const FRAGMENT_BUDGET_BYTES: usize = 2 * MAX_FRAGMENTED_SAMPLE_BYTES;

/// Frames whose stamps give the rate (their median interval).
const RATE_FRAMES: usize = 31;

/// How often the threads look at their stop flags and the topic's discovery.
const POLL: Duration = Duration::from_millis(100);

/// How far DDS discovery reaches, as ROS 2's own variables say (`ROS_AUTOMATIC_DISCOVERY_RANGE`,
/// and the older `ROS_LOCALHOST_ONLY`), so that a robot can keep its DDS traffic on loopback.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DiscoveryRange {
    /// Every network of the machine (`SUBNET`, `SYSTEM_DEFAULT`, or neither variable set).
    Subnet,
    /// Loopback alone (`LOCALHOST`, or `ROS_LOCALHOST_ONLY=1`): multicast joined and locators
    /// advertised on loopback only, unicast sockets bound to 127.0.0.1 and multicast ones to
    /// their group address (patches/rustdds).
    Localhost,
}

impl DiscoveryRange {
    /// The range this process's environment asks for.
    pub fn from_env() -> Result<Self, Ros2Error> {
        let var = |name: &str| std::env::var(name).ok();
        Self::from_vars(var("ROS_AUTOMATIC_DISCOVERY_RANGE").as_deref(), var("ROS_LOCALHOST_ONLY").as_deref())
    }

    /// The range of the two variables' values (ROS 2 Jazzy's rules: the range, else
    /// `ROS_LOCALHOST_ONLY=1`; an empty value is unset).
    pub fn from_vars(range: Option<&str>, localhost_only: Option<&str>) -> Result<Self, Ros2Error> {
        let localhost_only = localhost_only.map(str::trim) == Some("1");
        match range.map(str::trim).map(str::to_ascii_uppercase).as_deref() {
            None | Some("") | Some("SYSTEM_DEFAULT") if localhost_only => Ok(Self::Localhost),
            None | Some("") | Some("SYSTEM_DEFAULT") | Some("SUBNET") => Ok(Self::Subnet),
            Some("LOCALHOST") => Ok(Self::Localhost),
            Some("OFF") => Err(Ros2Error::Discovery(
                "ROS_AUTOMATIC_DISCOVERY_RANGE=OFF: a camera's publisher could never be found (ROS_STATIC_PEERS is not read); use LOCALHOST to keep DDS on this machine".into(),
            )),
            Some(_) => Err(Ros2Error::Discovery(format!(
                "ROS_AUTOMATIC_DISCOVERY_RANGE={:?} is not one of SUBNET, LOCALHOST, OFF, SYSTEM_DEFAULT",
                range.unwrap_or("").chars().take(40).collect::<String>()
            ))),
        }
    }
}

/// A DDS participant (ROS 2's `Context`) on one domain, shared by the camera's subscription and
/// the ROS4HRI publisher: one participant in the graph, as a ROS 2 node has.
#[derive(Clone)]
pub struct Participant {
    context: Context,
    domain_id: u16,
}

impl std::fmt::Debug for Participant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Participant").field("domain_id", &self.domain_id).finish_non_exhaustive()
    }
}

impl Participant {
    /// Joins `domain_id` (0-232), as far as [`DiscoveryRange::from_env`] says.
    pub fn open(domain_id: u16) -> Result<Self, Ros2Error> {
        Self::open_in(domain_id, DiscoveryRange::from_env()?)
    }

    /// Joins `domain_id` (0-232) with discovery reaching `range`.
    pub fn open_in(domain_id: u16, range: DiscoveryRange) -> Result<Self, Ros2Error> {
        let start = |e: String| Ros2Error::Start { domain_id, reason: e };
        use ros2_client::dds::rustdds::{set_fragment_limits, FragmentLimits};
        set_fragment_limits(FragmentLimits {
            max_sample_bytes: MAX_FRAGMENTED_SAMPLE_BYTES,
            budget_bytes: FRAGMENT_BUDGET_BYTES,
            ..FragmentLimits::default()
        });
        let mut builder =
            ros2_client::dds::rustdds::DomainParticipantBuilder::new(domain_id).socket_receive_buffer_size(SOCKET_RECEIVE_BUFFER);
        if range == DiscoveryRange::Localhost {
            builder = builder.with_only_networks([std::net::Ipv4Addr::LOCALHOST]);
        }
        let participant = builder.build().map_err(|e| start(e.to_string()))?;
        let context = Context::from_domain_participant(participant).map_err(|e| start(e.to_string()))?;
        Ok(Self { context, domain_id })
    }

    /// The domain joined.
    pub fn domain_id(&self) -> u16 {
        self.domain_id
    }

    pub(crate) fn context(&self) -> &Context {
        &self.context
    }

    /// The image topics this participant has discovered publishers of, by name, with each
    /// publisher's reliability and durability.
    pub fn image_topics(&self) -> Vec<ImageTopic> {
        let mut topics: Vec<ImageTopic> = Vec::new();
        for w in self.context.domain_participant().discovered_writers() {
            let data = &w.publication_topic_data;
            let Some(kind) = ImageType::of_dds(&data.type_name) else { continue };
            let Some(name) = data.topic_name.strip_prefix("rt") else { continue };
            let qos = QosProfile::from(&data.qos());
            let publisher = PublisherQos {
                reliable: matches!(qos.reliability, ros2_client::qos::Reliability::Reliable { .. }),
                transient_local: qos.durability == ros2_client::qos::Durability::TransientLocal,
            };
            match topics.iter_mut().find(|t| t.name == name && t.kind == kind) {
                Some(t) => t.publishers.push(publisher),
                None => topics.push(ImageTopic { name: name.to_owned(), kind, publishers: vec![publisher] }),
            }
        }
        topics.sort_by(|a, b| a.name.cmp(&b.name));
        topics
    }

    /// The DDS type names of `topic`'s publishers as discovered, sorted, unique.
    fn publisher_types(&self, topic: &str) -> Vec<String> {
        let dds_name = format!("rt{topic}");
        let mut types: Vec<String> = self
            .context
            .domain_participant()
            .discovered_writers()
            .into_iter()
            .filter(|w| w.publication_topic_data.topic_name == dds_name)
            .map(|w| w.publication_topic_data.type_name)
            .collect();
        types.sort();
        types.dedup();
        types
    }
}

/// Frames per second from (stamp in ns, message number) pairs of consecutive frames taken: the
/// median interval per message, so that one stamp that jumps (a clock set, a driver restarted)
/// moves it by one interval, not by the jump (a 68-year jump made the mean rate 7.8e-9 fps).
fn median_rate(recent: &std::collections::VecDeque<(i64, usize)>) -> Option<f64> {
    let mut per_message: Vec<f64> = recent
        .iter()
        .zip(recent.iter().skip(1))
        .filter(|((t0, n0), (t1, n1))| n1 > n0 && t1 > t0)
        .map(|((t0, n0), (t1, n1))| (t1 - t0) as f64 / 1e9 / (n1 - n0) as f64)
        .collect();
    if per_message.is_empty() {
        return None;
    }
    per_message.sort_by(f64::total_cmp);
    Some(1.0 / per_message[per_message.len() / 2])
}

/// Fragmented samples the process's DDS stack has refused so far (patches/rustdds).
fn refused_now() -> u64 {
    ros2_client::dds::rustdds::refused_fragmented_samples()
}

/// `pkg::msg::dds_::Type_` as ROS 2 spells it, `pkg/msg/Type` (other names as they are).
fn ros_type_name(dds: &str) -> String {
    match dds.split_once("::msg::dds_::") {
        Some((pkg, ty)) => format!("{pkg}/msg/{}", ty.strip_suffix('_').unwrap_or(ty)),
        None => dds.to_owned(),
    }
}

/// The two image types a camera topic carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageType {
    /// `sensor_msgs/msg/Image`.
    Raw,
    /// `sensor_msgs/msg/CompressedImage`.
    Compressed,
}

impl ImageType {
    fn of_dds(name: &str) -> Option<Self> {
        match name {
            IMAGE_DDS => Some(Self::Raw),
            COMPRESSED_DDS => Some(Self::Compressed),
            _ => None,
        }
    }

    /// The type's ROS name.
    pub fn ros_name(self) -> &'static str {
        match self {
            Self::Raw => "sensor_msgs/msg/Image",
            Self::Compressed => "sensor_msgs/msg/CompressedImage",
        }
    }
}

/// An image topic seen in discovery.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ImageTopic {
    /// Its ROS name (`/camera/image_raw`).
    pub name: String,
    /// Its type.
    pub kind: ImageType,
    /// One entry per publisher.
    pub publishers: Vec<PublisherQos>,
}

/// What a publisher offers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PublisherQos {
    /// Reliable (else best effort, as camera drivers' sensor-data QoS).
    pub reliable: bool,
    /// Transient local (else volatile).
    pub transient_local: bool,
}

impl std::fmt::Display for PublisherQos {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let r = if self.reliable { "reliable" } else { "best effort" };
        let d = if self.transient_local { "transient local" } else { "volatile" };
        write!(f, "{r}, {d}")
    }
}

/// A CDR byte sequence read at once (serde's default would read it byte by byte).
#[derive(Debug, Default)]
struct Bytes(Vec<u8>);

impl<'de> Deserialize<'de> for Bytes {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visit;
        impl<'de> serde::de::Visitor<'de> for Visit {
            type Value = Bytes;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a byte sequence")
            }
            fn visit_byte_buf<E>(self, v: Vec<u8>) -> Result<Bytes, E> {
                Ok(Bytes(v))
            }
            fn visit_bytes<E>(self, v: &[u8]) -> Result<Bytes, E> {
                Ok(Bytes(v.to_vec()))
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<Bytes, A::Error> {
                let mut v = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(1 << 24));
                while let Some(b) = seq.next_element::<u8>()? {
                    v.push(b);
                }
                Ok(Bytes(v))
            }
        }
        d.deserialize_byte_buf(Visit)
    }
}

/// `sensor_msgs/msg/Image`.
#[derive(Debug, Deserialize)]
struct ImageMsg {
    header: Header,
    height: u32,
    width: u32,
    encoding: String,
    _is_bigendian: u8,
    step: u32,
    data: Bytes,
}

/// `sensor_msgs/msg/CompressedImage`.
#[derive(Debug, Deserialize)]
struct CompressedImageMsg {
    header: Header,
    format: String,
    data: Bytes,
}

/// One message, not yet decoded (a replaced one costs no decoding).
#[derive(Debug)]
enum Message {
    Raw(ImageMsg),
    Compressed(CompressedImageMsg),
}

impl Message {
    fn header(&self) -> &Header {
        match self {
            Message::Raw(m) => &m.header,
            Message::Compressed(m) => &m.header,
        }
    }

    fn image(&self) -> Result<image::RgbImage, String> {
        match self {
            Message::Raw(m) => raw_image(m.width, m.height, &m.encoding, m.step, &m.data.0),
            Message::Compressed(m) => compressed_image(&m.format, &m.data.0),
        }
    }
}

/// What the subscription thread hands over.
#[derive(Debug, Default)]
struct Slot {
    /// The newest message not yet taken, with its number (from 0) and when it came.
    latest: Option<(usize, Message, Instant)>,
    /// Messages received in all.
    received: usize,
    /// Messages replaced before they were taken.
    skipped: usize,
    /// Samples that came but could not be read as the topic's type.
    undecodable: u64,
    /// When the first sample came, readable or not: the publisher is there from then on.
    first_sample_at: Option<Instant>,
    /// A fault that ends the source (a publisher of another type).
    fault: Option<String>,
}

#[derive(Debug, Default)]
struct Shared {
    slot: Mutex<Slot>,
    arrived: Condvar,
    stop: AtomicBool,
}

/// How a topic is read.
#[derive(Debug, Clone)]
pub struct TopicOptions {
    /// The topic's ROS name (`/camera/image_raw`).
    pub topic: String,
    /// The subscribing node's name and namespace.
    pub node_name: String,
    /// See `node_name`.
    pub namespace: String,
    /// Silence after which it says so (and again when images are back).
    pub silence_note: Duration,
    /// Silence after the last image after which the source ends (`None`: it waits for ever;
    /// before the first image it always waits).
    pub end_after: Option<Duration>,
    /// Asked to stop (a signal): the wait for an image ends.
    pub stop: fn() -> bool,
    /// Told what happens (no publisher yet, silence, images back), for a log line.
    pub notify: fn(&str),
}

/// A live ROS 2 image topic as a source.
pub struct TopicSource {
    name: String,
    options: TopicOptions,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
    first_stamp_ns: Option<i64>,
    frame_id: Option<String>,
    size: Option<(u32, u32)>,
    /// Stamps and message numbers of the latest frames taken, for the rate.
    recent: std::collections::VecDeque<(i64, usize)>,
    /// The last time an image came (or the subscription started).
    last_image_at: Instant,
    /// The process's refused fragmented samples when the topic was opened, and when the last
    /// image came.
    refused_at_open: u64,
    refused_at_last_image: u64,
    silent_said: bool,
    unstamped_said: bool,
}

impl std::fmt::Debug for TopicSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TopicSource").field("name", &self.name).finish_non_exhaustive()
    }
}

impl TopicSource {
    /// Starts reading `options.topic` on `participant`: returns at once; the first
    /// [`next_frame`](LiveSource::next_frame) waits for a publisher and its first image.
    pub fn open(participant: &Participant, options: TopicOptions) -> Result<Self, SourceError> {
        let name = format!("ros2:{}", options.topic);
        let err = |detail: String| SourceError::Open { path: name.clone().into(), detail };
        let topic_name = Name::parse(&options.topic).map_err(|e| err(format!("not a ROS 2 topic name ({e})")))?;
        if !topic_name.is_absolute() {
            return Err(err("the topic name must be absolute (start with `/`)".into()));
        }
        let node_name = NodeName::new(&options.namespace, &options.node_name).map_err(|e| err(format!("node name: {e}")))?;
        let node = participant
            .context()
            .new_node(node_name, NodeOptions::new().enable_rosout(false))
            .map_err(|e| err(format!("cannot start a node on domain {} ({e})", participant.domain_id())))?;
        let shared = Arc::new(Shared::default());
        let thread = {
            let (shared, participant, options, name) = (Arc::clone(&shared), participant.clone(), options.clone(), name.clone());
            std::thread::Builder::new()
                .name("beckon-ros2-camera".into())
                .spawn(move || subscribe(node, &participant, &topic_name, &options, &name, &shared))
                .map_err(|e| err(format!("cannot start its thread ({e})")))?
        };
        Ok(Self {
            name,
            options,
            shared,
            thread: Some(thread),
            first_stamp_ns: None,
            frame_id: None,
            size: None,
            recent: std::collections::VecDeque::new(),
            last_image_at: Instant::now(),
            refused_at_open: refused_now(),
            refused_at_last_image: refused_now(),
            silent_said: false,
            unstamped_said: false,
        })
    }

    fn frame_error(&self, frame: usize, detail: String) -> SourceError {
        SourceError::Frame { path: self.name.clone().into(), frame, detail }
    }
}

impl Drop for TopicSource {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl LiveSource for TopicSource {
    fn name(&self) -> &str {
        &self.name
    }

    fn next_frame(&mut self) -> Result<Option<SourceFrame>, SourceError> {
        let (number, message, arrived_at) = {
            let mut slot = self.shared.slot.lock().unwrap_or_else(PoisonError::into_inner);
            loop {
                if let Some(fault) = slot.fault.take() {
                    return Err(SourceError::Open { path: self.name.clone().into(), detail: fault });
                }
                if let Some(latest) = slot.latest.take() {
                    break latest;
                }
                if (self.options.stop)() {
                    return Ok(None);
                }
                // Before the first image the wait is for a publisher; once samples come that
                // cannot be read, the silence counts from the first of them.
                let silent = match (self.size, slot.first_sample_at) {
                    (None, Some(first)) if slot.undecodable > 0 => first.elapsed(),
                    _ => self.last_image_at.elapsed(),
                };
                if let Some(end) = self.options.end_after.filter(|end| silent >= *end && self.size.is_none() && slot.undecodable > 0) {
                    return Err(SourceError::Open {
                        path: self.name.clone().into(),
                        detail: format!(
                            "no readable image for {:.1} s: {} samples came that could not be read as the topic's type",
                            end.as_secs_f64(),
                            slot.undecodable
                        ),
                    });
                }
                if !self.silent_said && silent >= self.options.silence_note && self.size.is_some() {
                    let more = match self.options.end_after {
                        Some(end) => format!("ending after {:.1} s without one", end.as_secs_f64()),
                        None => "waiting".to_owned(),
                    };
                    (self.options.notify)(&format!("{}: no image for {:.1} s; {more}", self.name, self.options.silence_note.as_secs_f64()));
                    self.silent_said = true;
                }
                // Only images that stop end it: before the first one, it waits for a publisher.
                if let Some(end) = self.options.end_after.filter(|end| silent >= *end && self.size.is_some()) {
                    // Silence while the network refuses samples is not a camera that stopped.
                    let refused = refused_now().saturating_sub(self.refused_at_last_image);
                    if refused > 0 {
                        return Err(SourceError::Frame {
                            path: self.name.clone().into(),
                            frame: slot.received,
                            detail: format!(
                                "no image for {:.1} s while DDS refused {refused} fragmented samples (over {} MiB declared, over the {} MiB bound, or from an unmatched writer): not the camera's end",
                                end.as_secs_f64(),
                                MAX_FRAGMENTED_SAMPLE_BYTES >> 20,
                                FRAGMENT_BUDGET_BYTES >> 20
                            ),
                        });
                    }
                    (self.options.notify)(&format!("{}: no image for {:.1} s: the source ends", self.name, end.as_secs_f64()));
                    return Ok(None);
                }
                slot = self.shared.arrived.wait_timeout(slot, POLL).unwrap_or_else(PoisonError::into_inner).0;
            }
        };
        if self.silent_said {
            let after = self.last_image_at.elapsed().as_secs_f64();
            (self.options.notify)(&format!("{}: images again after {after:.1} s", self.name));
            self.silent_said = false;
        }
        self.last_image_at = arrived_at;
        self.refused_at_last_image = refused_now();
        let image = message.image().map_err(|e| self.frame_error(number, e))?;
        let size = (image.width(), image.height());
        match self.size {
            None => self.size = Some(size),
            Some(first) if first != size => {
                return Err(self.frame_error(
                    number,
                    format!(
                        "the image size changed from {} x {} to {} x {} (the run ends; with --reconnect it starts again at the new size)",
                        first.0, first.1, size.0, size.1
                    ),
                ))
            }
            Some(_) => {}
        }
        let header = message.header();
        let mut stamp_ns = header.stamp.to_unix_ns();
        if stamp_ns == 0 {
            // A driver that does not stamp: the time it came is the best there is.
            if !self.unstamped_said {
                (self.options.notify)(&format!("{}: images carry no stamp (0): frame times are their arrival times", self.name));
                self.unstamped_said = true;
            }
            stamp_ns = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX));
        }
        let first = *self.first_stamp_ns.get_or_insert(stamp_ns);
        self.frame_id.get_or_insert_with(|| header.frame_id.clone());
        if self.recent.len() == RATE_FRAMES {
            self.recent.pop_front();
        }
        self.recent.push_back((stamp_ns, number));
        // Stamps that go back are the frame loop's to keep monotonic (it warns).
        let time_s = (stamp_ns - first) as f64 / 1e9;
        Ok(Some(SourceFrame { index: number, time_s, image, observations: None }))
    }

    fn fps(&self) -> Option<f64> {
        median_rate(&self.recent)
    }

    fn start_unix_ns(&self) -> Option<i64> {
        self.first_stamp_ns
    }

    fn skipped(&self) -> usize {
        self.shared.slot.lock().unwrap_or_else(PoisonError::into_inner).skipped
    }

    fn refused(&self) -> u64 {
        let undecodable = self.shared.slot.lock().unwrap_or_else(PoisonError::into_inner).undecodable;
        refused_now().saturating_sub(self.refused_at_open) + undecodable
    }

    fn frame_id(&self) -> Option<String> {
        self.frame_id.clone()
    }
}

/// The subscription thread: waits for the topic's publishers, subscribes with their type, and
/// keeps the newest message in the slot.
fn subscribe(mut node: Node, participant: &Participant, topic: &Name, options: &TopicOptions, name: &str, shared: &Shared) {
    let fault = |why: String| {
        shared.slot.lock().unwrap_or_else(PoisonError::into_inner).fault = Some(why);
        shared.arrived.notify_all();
    };
    let started = Instant::now();
    let mut waiting_said = false;
    let kind = loop {
        if shared.stop.load(Ordering::SeqCst) {
            return;
        }
        let types = participant.publisher_types(&options.topic);
        if let [one] = types.as_slice() {
            if let Some(kind) = ImageType::of_dds(one) {
                break kind;
            }
        }
        if !types.is_empty() {
            let named: Vec<String> = types.iter().map(|t| ros_type_name(t)).collect();
            return fault(format!(
                "its publishers carry {}, not sensor_msgs/msg/Image or sensor_msgs/msg/CompressedImage (alone)",
                named.join(" and ")
            ));
        }
        if !waiting_said && started.elapsed() >= Duration::from_secs(1) {
            (options.notify)(&format!("{name}: no publisher yet on domain {}; waiting", participant.domain_id()));
            waiting_said = true;
        }
        std::thread::sleep(POLL);
    };
    // Sensor data: best effort (matches best-effort and reliable publishers), volatile, and
    // only the newest kept — the slot keeps one anyway.
    let qos = QosProfile::subscription_default().reliability_best_effort().history(History::KeepLast { depth: 2 });
    let type_name = match kind {
        ImageType::Raw => MessageTypeName::new("sensor_msgs", "Image"),
        ImageType::Compressed => MessageTypeName::new("sensor_msgs", "CompressedImage"),
    };
    let t = match node.create_topic(topic, type_name, &qos) {
        Ok(t) => t,
        Err(e) => return fault(format!("cannot make the topic ({e})")),
    };
    let made = match kind {
        ImageType::Raw => node.create_subscription::<ImageMsg>(&t, Some(qos)).map(Reader::Raw),
        ImageType::Compressed => node.create_subscription::<CompressedImageMsg>(&t, Some(qos)).map(Reader::Compressed),
    };
    let mut reader = match made {
        Ok(r) => r,
        Err(e) => return fault(format!("cannot subscribe ({e})")),
    };
    let Ok(mut poll) = Poll::new() else { return fault("cannot poll the subscription".into()) };
    let registered = match &mut reader {
        Reader::Raw(s) => poll.registry().register(s, Token(0), Interest::READABLE),
        Reader::Compressed(s) => poll.registry().register(s, Token(0), Interest::READABLE),
    };
    if let Err(e) = registered {
        return fault(format!("cannot poll the subscription ({e})"));
    }
    let mut events = Events::with_capacity(4);
    let mut bad_samples_said = false;
    while !shared.stop.load(Ordering::SeqCst) {
        // Readable is edge-triggered: everything that came is taken each time, and the timeout
        // looks at the stop flag.
        let _ = poll.poll(&mut events, Some(POLL));
        loop {
            let taken = match &reader {
                Reader::Raw(s) => s.take().map(|m| m.map(|(m, _)| Message::Raw(m))),
                Reader::Compressed(s) => s.take().map(|m| m.map(|(m, _)| Message::Compressed(m))),
            };
            match taken {
                Ok(Some(message)) => {
                    let mut slot = shared.slot.lock().unwrap_or_else(PoisonError::into_inner);
                    slot.first_sample_at.get_or_insert_with(Instant::now);
                    let number = slot.received;
                    slot.received += 1;
                    if slot.latest.replace((number, message, Instant::now())).is_some() {
                        slot.skipped += 1;
                    }
                    drop(slot);
                    shared.arrived.notify_all();
                }
                Ok(None) => break,
                Err(e) => {
                    // A sample that does not decode as the type: counted and said once, the next
                    // ones read.
                    {
                        let mut slot = shared.slot.lock().unwrap_or_else(PoisonError::into_inner);
                        slot.undecodable += 1;
                        slot.first_sample_at.get_or_insert_with(Instant::now);
                    }
                    shared.arrived.notify_all();
                    if !bad_samples_said {
                        (options.notify)(&format!("{name}: a message could not be read as {} ({e}); skipped", kind.ros_name()));
                        bad_samples_said = true;
                    }
                    break;
                }
            }
        }
    }
}

/// The subscription, of the type the topic carries.
enum Reader {
    Raw(Subscription<ImageMsg>),
    Compressed(Subscription<CompressedImageMsg>),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ros_2_discovery_variables_read_as_jazzy_reads_them() {
        use DiscoveryRange::{Localhost, Subnet};
        let range = |r: Option<&str>, l: Option<&str>| DiscoveryRange::from_vars(r, l).map_err(|e| e.to_string());
        assert_eq!(range(None, None), Ok(Subnet));
        assert_eq!(range(Some("LOCALHOST"), None), Ok(Localhost));
        assert_eq!(range(Some("localhost"), Some("0")), Ok(Localhost));
        assert_eq!(range(None, Some("1")), Ok(Localhost));
        assert_eq!(range(Some(""), Some("1")), Ok(Localhost));
        assert_eq!(range(Some("SUBNET"), Some("1")), Ok(Subnet), "the range wins over the older variable");
        assert_eq!(range(Some("SYSTEM_DEFAULT"), None), Ok(Subnet));
        assert!(range(Some("OFF"), None).is_err_and(|e| e.contains("OFF") && e.contains("LOCALHOST")));
        assert!(range(Some("MOON"), None).is_err_and(|e| e.contains("\"MOON\"")));
    }

    #[test]
    fn the_rate_is_the_median_interval_and_survives_a_stamp_jump() {
        // 30 fps with every third message skipped by the reader, then a 68-year jump.
        let period = 33_333_333i64;
        let mut recent: std::collections::VecDeque<(i64, usize)> = (0..20).map(|k| (k as i64 * 3 * period, k * 3)).collect();
        let fps = median_rate(&recent).unwrap();
        assert!((fps - 30.0).abs() < 0.01, "{fps}");
        recent.push_back((68 * 365 * 86_400 * 1_000_000_000, 61));
        recent.push_back((68 * 365 * 86_400 * 1_000_000_000 + period, 62));
        let fps = median_rate(&recent).unwrap();
        assert!((fps - 30.0).abs() < 0.01, "after the jump: {fps}");
        assert_eq!(median_rate(&std::collections::VecDeque::from([(5, 1)])), None);
    }

    #[test]
    fn dds_type_names_read_as_ros_names() {
        assert_eq!(ros_type_name(IMAGE_DDS), "sensor_msgs/msg/Image");
        assert_eq!(ros_type_name("std_msgs::msg::dds_::String_"), "std_msgs/msg/String");
        assert_eq!(ros_type_name("odd"), "odd");
        assert_eq!(ImageType::of_dds(COMPRESSED_DDS), Some(ImageType::Compressed));
        assert_eq!(ImageType::of_dds("std_msgs::msg::dds_::String_"), None);
    }

    #[test]
    fn an_image_message_decodes_from_cdr_with_its_bytes_at_once() {
        // sensor_msgs/Image as rmw lays it out (little endian, no encapsulation header: the
        // reader strips it): stamp, frame_id, height, width, encoding, is_bigendian, step, data.
        let mut b: Vec<u8> = Vec::new();
        let string = |b: &mut Vec<u8>, s: &str| {
            while !b.len().is_multiple_of(4) {
                b.push(0);
            }
            b.extend_from_slice(&(s.len() as u32 + 1).to_le_bytes());
            b.extend_from_slice(s.as_bytes());
            b.push(0);
        };
        let u32_at = |b: &mut Vec<u8>, v: u32| {
            while !b.len().is_multiple_of(4) {
                b.push(0);
            }
            b.extend_from_slice(&v.to_le_bytes());
        };
        u32_at(&mut b, 7);
        u32_at(&mut b, 500);
        string(&mut b, "cam");
        u32_at(&mut b, 1);
        u32_at(&mut b, 2);
        string(&mut b, "bgr8");
        b.push(0);
        u32_at(&mut b, 6);
        u32_at(&mut b, 6);
        b.extend_from_slice(&[1, 2, 3, 4, 5, 6]);
        let (m, _): (ImageMsg, usize) = cdr_encoding::from_bytes::<ImageMsg, byteorder::LittleEndian>(&b).unwrap();
        assert_eq!((m.header.stamp.to_unix_ns(), m.header.frame_id.as_str()), (7_000_000_500, "cam"));
        assert_eq!((m.width, m.height, m.encoding.as_str(), m.step), (2, 1, "bgr8", 6));
        let img = Message::Raw(m).image().unwrap();
        assert_eq!(img.get_pixel(0, 0).0, [3, 2, 1], "bgr8 read as RGB");
        assert_eq!(img.get_pixel(1, 0).0, [6, 5, 4]);
    }
}
