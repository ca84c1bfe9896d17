//! ROS 2 output (`beckon run --ros2`): a [`Sink`] of the one frame loop that publishes the
//! people it tracks and their engagement as ROS4HRI (REP-155) topics, over DDS with
//! `ros2-client` (pure Rust, on RustDDS). Nothing of ROS is needed to build or run it; a robot
//! with `hri_msgs` installed subscribes as it would to `hri_engagement`.
//!
//! ## Topics
//! | topic | type | QoS | when |
//! |---|---|---|---|
//! | `/humans/bodies/tracked` | `hri_msgs/IdsList` | reliable, volatile, last 1 | every frame |
//! | `/humans/persons/tracked` | `hri_msgs/IdsList` | reliable, volatile, last 1 | every frame |
//! | `/humans/faces/tracked` | `hri_msgs/IdsList` | reliable, volatile, last 1 | every frame |
//! | `/humans/bodies/<id>/roi` | `hri_msgs/NormalizedRegionOfInterest2D` | reliable, volatile, last 1 | each frame the body is seen |
//! | `/humans/bodies/<id>/skeleton2d` | `hri_msgs/Skeleton2D` | reliable, volatile, last 1 | each frame the body is seen |
//! | `/humans/persons/<id>/engagement_status` | `hri_msgs/EngagementLevel` | reliable, volatile, last 10 | each frame the person is seen; `UNKNOWN` once when forgotten |
//! | `/humans/persons/<id>/intent_probability` | `std_msgs/Float32` | reliable, volatile, last 10 | each frame with a probability |
//! | `/humans/persons/<id>/body_id` | `std_msgs/String` | reliable, transient local (latched), last 1 | once, when the person appears |
//! | `/humans/persons/<id>/anonymous` | `std_msgs/Bool` | reliable, transient local (latched), last 1 | once (`true`) |
//! | `/humans/persons/<id>/face_id` | `std_msgs/String` | reliable, transient local (latched), last 1 | once, when the face is first seen |
//! | `/humans/faces/<id>/expression` | `hri_msgs/Expression` | reliable, volatile, last 1 | each frame a face is seen |
//! | `/intents` | `hri_actions_msgs/Intent` | reliable, volatile, last 10 | once per engagement |
//!
//! Ids: body `b00007`, person `p00007`, face `f00007` for track 7 (see [`convert`]). The QoS
//! are those of the ROS4HRI nodes (`hri_face_detect`, `hri_engagement`, `hri_person_manager`):
//! ROS 2's default (reliable, volatile) for streams, transient local where REP-155 says latched
//! (a person's `*_id` and `anonymous`). Headers carry the frame's capture time and
//! [`Ros2Config::frame_id`].
//!
//! ## Never in the pipeline's way
//! The loop builds the frame's messages (microseconds) and offers them to a publishing thread
//! through a queue of [`QUEUE_FRAMES`] frames; when the queue is full the frame's stream
//! messages are dropped (counted in [`Ros2Stats`]) — never the latched values, the `UNKNOWN` of a
//! forgotten person or the intents, which wait for the next frame that gets through. Writers
//! never wait for a subscriber (a full reliable send window fails the one message, counted), so
//! no subscriber, a slow one or no network only costs messages. At the end every person is
//! published `UNKNOWN`, then the tracked lists empty, and the participant stays [`END_GRACE`]
//! for reliable retransmissions before it is shut down.

pub mod bag;
pub mod camera;
pub mod convert;
pub mod msgs;
mod publisher;

use std::collections::{BTreeMap, BTreeSet};
use std::sync::mpsc::{self, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use beckon_core::Observation;
use beckon_runtime::{Event, EventKind, LoopFrame, RunSummary, Sink, SinkError, Step, TrackState, FORGET_AFTER_FRAMES};

pub use crate::bag::{BagConfig, BagSink, FramesConfig};
pub use crate::camera::{DiscoveryRange, ImageTopic, ImageType, Participant, TopicOptions, TopicSource};
use crate::convert::{body_id, face_id, person_id};
use crate::msgs::{
    Bool, EngagementLevel, Expression, Float32, Header, IdsList, Intent, Level, NormalizedRegionOfInterest2D, Skeleton2D, StringMsg, Time,
};
pub use crate::publisher::Ros2Stats;

/// The lists of what is tracked (bodies, persons, faces).
pub const TRACKED_TOPICS: [&str; 3] = ["/humans/bodies/tracked", "/humans/persons/tracked", "/humans/faces/tracked"];

/// Where engagements are announced.
pub const INTENTS_TOPIC: &str = "/intents";

/// Frames of messages waiting for the publishing thread at most.
pub const QUEUE_FRAMES: usize = 4;

/// How long the participant stays after the last message, for reliable retransmissions to reach
/// subscribers before it announces its end.
pub const END_GRACE: Duration = Duration::from_millis(1000);

/// Must-deliver messages kept for a full queue at most (a publishing thread that stopped
/// taking frames altogether): beyond this the oldest are dropped and counted.
const PENDING_MAX: usize = 10_000;

/// Where and as whom to publish.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Ros2Config {
    /// The node's namespace (`/` for none). Topics are absolute (`/humans/...`), as REP-155
    /// names them: the namespace only names the node.
    pub namespace: String,
    /// The node's name.
    pub node_name: String,
    /// `header.frame_id` of every stamped message: the camera's optical frame; `None`: the
    /// source's own (a ROS 2 camera topic's), else [`DEFAULT_FRAME_ID`].
    pub frame_id: Option<String>,
}

/// The camera frame messages are stamped in when neither the user nor the source names one.
pub const DEFAULT_FRAME_ID: &str = "camera_color_optical_frame";

/// ROS 2's longest node name (rmw's `RMW_NODE_NAME_MAX_NAME_LENGTH`).
pub const NODE_NAME_MAX: usize = 255;
/// ROS 2's longest namespace (rmw's `RMW_NAMESPACE_MAX_LENGTH`).
pub const NAMESPACE_MAX: usize = 245;

/// ROS 2's rule for a node name (as rmw validates it): letters, digits and `_`, not starting
/// with a digit, 1 to [`NODE_NAME_MAX`] characters.
pub fn check_node_name(name: &str) -> Result<(), String> {
    if name.is_empty() {
        return Err("a node name cannot be empty".into());
    }
    if name.len() > NODE_NAME_MAX {
        return Err(format!("a node name has at most {NODE_NAME_MAX} characters, this one {}", name.len()));
    }
    if let Some(c) = name.chars().find(|c| !(c.is_ascii_alphanumeric() || *c == '_')) {
        return Err(format!("a node name has only letters, digits and `_`, not {c:?}"));
    }
    if name.starts_with(|c: char| c.is_ascii_digit()) {
        return Err("a node name cannot start with a digit".into());
    }
    Ok(())
}

/// ROS 2's rule for a namespace (as rmw validates it): absolute (`/` first), `/`-separated
/// tokens of letters, digits and `_`, none starting with a digit, no empty token (`//`) and no
/// trailing `/` but for `/` itself, at most [`NAMESPACE_MAX`] characters.
pub fn check_namespace(ns: &str) -> Result<(), String> {
    if !ns.starts_with('/') {
        return Err("a namespace is absolute: it starts with `/`".into());
    }
    if ns.len() > NAMESPACE_MAX {
        return Err(format!("a namespace has at most {NAMESPACE_MAX} characters, this one {}", ns.len()));
    }
    if ns == "/" {
        return Ok(());
    }
    for token in ns[1..].split('/') {
        if token.is_empty() {
            return Err("a namespace has no empty part (`//` or a trailing `/`)".into());
        }
        if let Some(c) = token.chars().find(|c| !(c.is_ascii_alphanumeric() || *c == '_')) {
            return Err(format!("a namespace has only letters, digits, `_` and `/`, not {c:?}"));
        }
        if token.starts_with(|c: char| c.is_ascii_digit()) {
            return Err(format!("a namespace part cannot start with a digit (`{token}`)"));
        }
    }
    Ok(())
}

/// The ROS 2 participant could not start.
#[derive(Debug, thiserror::Error)]
pub enum Ros2Error {
    /// A name is not a valid ROS name.
    #[error("--ros2: node {name} in namespace {namespace}: {reason}")]
    Name {
        /// The namespace given.
        namespace: String,
        /// The name given.
        name: String,
        /// Why.
        reason: String,
    },
    /// DDS could not start (a domain id out of range, no sockets).
    #[error("--ros2: domain {domain_id}: {reason}")]
    Start {
        /// The domain asked for.
        domain_id: u16,
        /// Why.
        reason: String,
    },
    /// The publishing thread could not start.
    #[error("--ros2: {0}")]
    Thread(#[source] std::io::Error),
    /// ROS 2's discovery-range variables ask for what cannot be done here.
    #[error("{0}")]
    Discovery(String),
}

/// How a topic keeps its samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Durability {
    /// A stream: the newest sample matters (reliable, volatile, last 1).
    Stream,
    /// A stream whose every sample matters (reliable, volatile, last 10).
    Queued,
    /// Latched: late subscribers get the last sample (reliable, transient local, last 1).
    Latched,
}

impl Durability {
    /// The samples a writer keeps (keep-last depth), for the DDS writers and the bag's QoS alike.
    pub(crate) fn depth(self) -> u8 {
        match self {
            Durability::Stream | Durability::Latched => 1,
            Durability::Queued => 10,
        }
    }

    /// Whether late subscribers get the kept samples (transient local), else volatile.
    pub(crate) fn transient_local(self) -> bool {
        self == Durability::Latched
    }
}

/// One message's payload.
#[derive(Debug, Clone, PartialEq)]
pub enum Payload {
    /// `hri_msgs/IdsList`.
    Ids(IdsList),
    /// `hri_msgs/NormalizedRegionOfInterest2D`.
    Roi(NormalizedRegionOfInterest2D),
    /// `hri_msgs/Skeleton2D`.
    Skeleton(Box<Skeleton2D>),
    /// `hri_msgs/EngagementLevel`.
    Engagement(EngagementLevel),
    /// `hri_msgs/Expression`.
    Expression(Expression),
    /// `hri_actions_msgs/Intent`.
    Intent(Intent),
    /// `std_msgs/String`.
    Text(StringMsg),
    /// `std_msgs/Bool`.
    Flag(Bool),
    /// `std_msgs/Float32`.
    Value(Float32),
}

/// One message for one topic.
#[derive(Debug, Clone, PartialEq)]
pub struct Outgoing {
    /// The ROS topic name (absolute).
    pub topic: String,
    /// Its QoS.
    pub durability: Durability,
    /// The message.
    pub payload: Payload,
}

impl Outgoing {
    fn new(topic: String, durability: Durability, payload: Payload) -> Self {
        Self { topic, durability, payload }
    }
}

/// What the loop hands the publishing thread.
#[derive(Debug)]
enum Command {
    /// Publish these, then drop the writers of these topics (people forgotten).
    Frame { messages: Vec<Outgoing>, must: Vec<Outgoing>, retire: Vec<String> },
    /// The run is over.
    End,
}

/// The topics of one track's body, person and face, as REP-155 names them: the one place they
/// are spelled, for publishing and for retiring them together when the person is forgotten.
#[derive(Debug, Clone, PartialEq, Eq)]
struct PersonTopics {
    roi: String,
    skeleton: String,
    engagement: String,
    probability: String,
    body_id: String,
    anonymous: String,
    face_id: String,
    expression: String,
}

impl PersonTopics {
    fn of(track: u32) -> Self {
        let (b, p, f) = (body_id(track), person_id(track), face_id(track));
        Self {
            roi: format!("/humans/bodies/{b}/roi"),
            skeleton: format!("/humans/bodies/{b}/skeleton2d"),
            engagement: format!("/humans/persons/{p}/engagement_status"),
            probability: format!("/humans/persons/{p}/intent_probability"),
            body_id: format!("/humans/persons/{p}/body_id"),
            anonymous: format!("/humans/persons/{p}/anonymous"),
            face_id: format!("/humans/persons/{p}/face_id"),
            expression: format!("/humans/faces/{f}/expression"),
        }
    }

    fn all(self) -> Vec<String> {
        vec![self.roi, self.skeleton, self.engagement, self.probability, self.body_id, self.anonymous, self.face_id, self.expression]
    }
}

/// What the sink remembers of a person between frames.
#[derive(Debug, Clone, Copy)]
struct Known {
    seen_frame: u64,
    face_announced: bool,
}

/// Turns frames into messages: the part of the sink that needs no network (tested as is).
#[derive(Debug)]
pub struct Messages {
    /// Chosen at the first frame when not given: the source's, else [`DEFAULT_FRAME_ID`].
    frame_id: Option<String>,
    /// Unix nanoseconds of the source's time 0, set at the first frame.
    epoch_ns: Option<i64>,
    known: BTreeMap<u32, Known>,
}

/// One frame's messages: the stream (may be dropped under load), the must-deliver ones, and
/// the topics whose writers can go.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct FrameMessages {
    /// Per-frame values, superseded by the next frame's.
    pub stream: Vec<Outgoing>,
    /// Latched values, intents, the `UNKNOWN` of a forgotten person.
    pub must: Vec<Outgoing>,
    /// Topics of people forgotten.
    pub retire: Vec<String>,
}

impl Messages {
    /// Messages stamped in `frame_id` (`None`: the source's, else [`DEFAULT_FRAME_ID`]).
    pub fn new(frame_id: Option<&str>) -> Self {
        Self { frame_id: frame_id.map(str::to_owned), epoch_ns: None, known: BTreeMap::new() }
    }

    pub(crate) fn header(&self, time_s: f64) -> Header {
        Header {
            stamp: Time::from_unix_ns(self.epoch_ns.unwrap_or(0).saturating_add(ns(time_s))),
            frame_id: self.frame_id.clone().unwrap_or_else(|| DEFAULT_FRAME_ID.to_owned()),
        }
    }

    /// The messages of one processed frame; `now_unix_ns` anchors the source's clock to the
    /// system's at the first frame (the frame's capture is `latency_s` before it), unless the
    /// source has stamps of its own (`source_start_unix_ns`, a bag's).
    pub fn frame(&mut self, frame: &LoopFrame<'_>, step: &Step, now_unix_ns: i64, latency_s: f64) -> FrameMessages {
        // A source with its own stamps (a bag) keeps them; a camera's frames were captured
        // `latency_s` before now.
        self.epoch_ns.get_or_insert(frame.source_start_unix_ns.unwrap_or(now_unix_ns - ns(latency_s) - ns(frame.time_s)));
        if self.frame_id.is_none() {
            self.frame_id = Some(frame.source_frame_id.unwrap_or(DEFAULT_FRAME_ID).to_owned());
        }
        let size = [frame.image.width(), frame.image.height()];
        let header = self.header(frame.time_s);
        let mut out = FrameMessages::default();
        let tracked: Vec<(&Observation, &TrackState)> = step
            .observations
            .iter()
            .filter(|o| o.track.is_some())
            .zip(step.states.iter())
            .filter(|(o, s)| o.track == Some(s.track))
            .collect();
        let ids = |f: fn(u32) -> String, faces_only: bool| IdsList {
            header: header.clone(),
            ids: tracked.iter().filter(|(o, _)| !faces_only || o.emotion.is_some()).map(|(_, s)| f(s.track)).collect(),
        };
        let [bodies, persons, faces] = TRACKED_TOPICS;
        out.stream.push(Outgoing::new(bodies.into(), Durability::Stream, Payload::Ids(ids(body_id, false))));
        out.stream.push(Outgoing::new(persons.into(), Durability::Stream, Payload::Ids(ids(person_id, false))));
        out.stream.push(Outgoing::new(faces.into(), Durability::Stream, Payload::Ids(ids(face_id, true))));
        for (obs, state) in &tracked {
            let track = state.track;
            let topics = PersonTopics::of(track);
            let known = self.known.entry(track).or_insert_with(|| {
                out.must.push(Outgoing::new(topics.body_id, Durability::Latched, Payload::Text(StringMsg { data: body_id(track) })));
                out.must.push(Outgoing::new(topics.anonymous, Durability::Latched, Payload::Flag(Bool { data: true })));
                Known { seen_frame: frame.index, face_announced: false }
            });
            known.seen_frame = frame.index;
            let [xmin, ymin, xmax, ymax] = convert::normalised_box(state.box_in_image, size);
            let c = obs.score.unwrap_or(1.0).clamp(0.0, 1.0);
            out.stream.push(Outgoing::new(
                topics.roi,
                Durability::Stream,
                Payload::Roi(NormalizedRegionOfInterest2D { header: header.clone(), xmin, ymin, xmax, ymax, c }),
            ));
            out.stream.push(Outgoing::new(
                topics.skeleton,
                Durability::Stream,
                Payload::Skeleton(Box::new(Skeleton2D { header: header.clone(), skeleton: convert::skeleton(obs, size) })),
            ));
            let level = convert::level(state.phase) as u8;
            out.stream.push(Outgoing::new(
                topics.engagement,
                Durability::Queued,
                Payload::Engagement(EngagementLevel { header: header.clone(), level }),
            ));
            if let Some(probability) = state.probability {
                out.stream.push(Outgoing::new(topics.probability, Durability::Queued, Payload::Value(Float32 { data: probability })));
            }
            if let Some((expression, confidence)) = obs.emotion.as_ref().and_then(convert::expression) {
                if !known.face_announced {
                    known.face_announced = true;
                    out.must.push(Outgoing::new(topics.face_id, Durability::Latched, Payload::Text(StringMsg { data: face_id(track) })));
                }
                // Valence and arousal are not estimated: the emotion model is categorical.
                let msg = Expression { header: header.clone(), expression: expression.to_owned(), valence: 0.0, arousal: 0.0, confidence };
                out.stream.push(Outgoing::new(topics.expression, Durability::Stream, Payload::Expression(msg)));
            }
        }
        out.must.extend(step.events.iter().filter_map(intent));
        // People the runtime has forgotten by now (unseen longer than its memory).
        let gone: Vec<u32> =
            self.known.iter().filter(|(_, k)| frame.index.saturating_sub(k.seen_frame) > FORGET_AFTER_FRAMES).map(|(&t, _)| t).collect();
        for track in gone {
            self.forget(track, &header, &mut out);
        }
        out
    }

    fn forget(&mut self, track: u32, header: &Header, out: &mut FrameMessages) {
        self.known.remove(&track);
        let unknown = EngagementLevel { header: header.clone(), level: Level::Unknown as u8 };
        let topics = PersonTopics::of(track);
        out.must.push(Outgoing::new(topics.engagement.clone(), Durability::Queued, Payload::Engagement(unknown)));
        out.retire.extend(topics.all());
    }

    /// The end of the run at `time_s`: nobody is tracked any more and every person's engagement
    /// is `UNKNOWN`; `final_events` (tracks still engaged) publish no intent.
    pub fn finish(&mut self, time_s: f64) -> FrameMessages {
        let header = self.header(time_s);
        let mut out = FrameMessages::default();
        // Everyone's UNKNOWN is sent before the empty lists, which a subscriber may take as the end.
        let tracks: BTreeSet<u32> = self.known.keys().copied().collect();
        for track in tracks {
            self.forget(track, &header, &mut out);
        }
        for topic in TRACKED_TOPICS {
            out.must.push(Outgoing::new(
                topic.into(),
                Durability::Stream,
                Payload::Ids(IdsList { header: header.clone(), ids: Vec::new() }),
            ));
        }
        out
    }
}

/// `ENGAGE_WITH` for an engage event, as `hri_engagement` publishes it: the person is the
/// recipient (the robot, the agent, is left out) and the source.
fn intent(event: &Event) -> Option<Outgoing> {
    (event.event == EventKind::Engage).then(|| {
        let p = person_id(event.track);
        let data = serde_json::json!({ "recipient": p }).to_string();
        let msg = Intent {
            action: msgs::ENGAGE_WITH.to_owned(),
            data,
            source: p,
            modality: msgs::MODALITY_MOTION.to_owned(),
            priority: msgs::DEFAULT_PRIORITY,
            confidence: event.probability.unwrap_or(1.0).clamp(0.0, 1.0),
        };
        Outgoing::new(INTENTS_TOPIC.into(), Durability::Queued, Payload::Intent(msg))
    })
}

/// The ROS 2 output: a sink that hands each frame's messages to a publishing thread.
#[derive(Debug)]
pub struct Ros2Sink {
    messages: Messages,
    queue: Option<SyncSender<Command>>,
    thread: Option<JoinHandle<()>>,
    stats: Arc<Ros2Stats>,
    /// Must-deliver messages and retirements not yet through the queue.
    pending: FrameMessages,
    last_time_s: f64,
}

impl Ros2Sink {
    /// Starts the node on `participant` (a DDS error is returned here, before any frame).
    pub fn start(config: &Ros2Config, participant: &Participant) -> Result<Self, Ros2Error> {
        let stats = Arc::new(Ros2Stats::default());
        let (queue, rx) = mpsc::sync_channel(QUEUE_FRAMES);
        let thread = publisher::spawn(config, participant, rx, Arc::clone(&stats))?;
        Ok(Self {
            messages: Messages::new(config.frame_id.as_deref()),
            queue: Some(queue),
            thread: Some(thread),
            stats,
            pending: FrameMessages::default(),
            last_time_s: 0.0,
        })
    }

    /// What was published and what was not.
    pub fn stats(&self) -> &Ros2Stats {
        &self.stats
    }

    /// `next` as a command, with the must-deliver messages and retirements still pending first.
    fn command(&mut self, next: FrameMessages) -> Command {
        let mut must = std::mem::take(&mut self.pending.must);
        must.extend(next.must);
        let mut retire = std::mem::take(&mut self.pending.retire);
        retire.extend(next.retire);
        Command::Frame { messages: next.stream, must, retire }
    }

    /// Ends the publishing thread (after what was queued) and waits for it.
    fn stop(&mut self) {
        if let Some(queue) = self.queue.take() {
            let _ = queue.send(Command::End);
        }
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }

    fn offer(&mut self, next: FrameMessages) {
        if self.queue.is_none() {
            return;
        }
        let command = self.command(next);
        let Some(queue) = self.queue.as_ref() else { return };
        match queue.try_send(command) {
            Ok(()) => {}
            Err(TrySendError::Full(Command::Frame { must, retire, .. })) => {
                self.stats.count_dropped_frame();
                self.pending.must = must;
                self.pending.retire = retire;
                let over = self.pending.must.len().saturating_sub(PENDING_MAX);
                if over > 0 {
                    self.pending.must.drain(..over);
                    self.stats.count_failed(over);
                }
            }
            Err(_) => {
                // The publishing thread is gone (it counted why): nothing more can be sent.
                self.stats.count_dropped_frame();
                self.queue = None;
            }
        }
    }
}

pub(crate) fn unix_now_ns() -> i64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
}

/// Seconds as whole nanoseconds (0 for what is not a number).
fn ns(seconds: f64) -> i64 {
    if seconds.is_finite() {
        (seconds * 1e9).round() as i64
    } else {
        0
    }
}

impl Sink for Ros2Sink {
    fn frame(&mut self, frame: &LoopFrame<'_>, step: &Step) -> Result<(), SinkError> {
        let msgs = self.messages.frame(frame, step, unix_now_ns(), step.times.latency_ms / 1e3);
        self.last_time_s = frame.time_s;
        self.offer(msgs);
        Ok(())
    }

    fn finish(&mut self, _final_events: &[Event], _summary: &RunSummary) -> Result<(), SinkError> {
        let end = self.messages.finish(self.last_time_s);
        let command = self.command(end);
        if let Some(queue) = self.queue.as_ref() {
            // The loop is over: waiting for the thread to take these is fine now.
            let _ = queue.send(command);
        }
        self.stop();
        Ok(())
    }
}

impl Drop for Ros2Sink {
    fn drop(&mut self) {
        self.stop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use beckon_runtime::{EngagementPhase, StepTimes};
    use image::RgbImage;

    fn person(track: Option<u32>, x: f32, face: bool) -> Observation {
        let mut emotion = [0.0; 7];
        emotion[3] = 1.0;
        Observation {
            track,
            box_in_image: [x, 10.0, x + 50.0, 110.0],
            score: Some(0.8),
            keypoints_in_image: [[x + 25.0, 50.0, 0.9]; 17],
            emotion: face.then_some(emotion),
            label: None,
        }
    }

    fn state(track: u32, x: f32, probability: Option<f32>, phase: EngagementPhase) -> TrackState {
        TrackState { track, probability, engaged: phase == EngagementPhase::Engaged, phase, box_in_image: [x, 10.0, x + 50.0, 110.0] }
    }

    fn step(observations: Vec<Observation>, states: Vec<TrackState>, events: Vec<Event>) -> Step {
        Step {
            observations,
            events,
            states,
            times: StepTimes { pose_ms: 100.0, ..StepTimes::default() },
            pose_windows: 0,
            held: false,
            model_steps: 1,
        }
    }

    fn topics(v: &[Outgoing]) -> Vec<&str> {
        v.iter().map(|m| m.topic.as_str()).collect()
    }

    #[test]
    fn a_frame_becomes_the_ros4hri_topics_and_latched_values_go_once() {
        let image = RgbImage::new(200, 100);
        let at = |index: u64| LoopFrame {
            index,
            time_s: index as f64 * 0.1,
            image: &image,
            source_fps: Some(10.0),
            source_start_unix_ns: None,
            source_frame_id: None,
        };
        let mut m = Messages::new(Some("cam"));
        // Track 1 with a face, track 2 without, and a duplicate detection without a track.
        let first = step(
            vec![person(Some(1), 0.0, true), person(None, 5.0, false), person(Some(2), 100.0, false)],
            vec![state(1, 0.0, None, EngagementPhase::Unknown), state(2, 100.0, None, EngagementPhase::Unknown)],
            vec![],
        );
        let out = m.frame(&at(0), &first, 1_000_500_000_000, 0.1);
        let Payload::Ids(bodies) = &out.stream[0].payload else { panic!() };
        assert_eq!(
            (out.stream[0].topic.as_str(), bodies.ids.clone()),
            ("/humans/bodies/tracked", vec!["b00001".to_string(), "b00002".into()])
        );
        // Captured 0.1 s before the wall clock said 1000.5.
        assert_eq!(bodies.header, Header { stamp: Time { sec: 1000, nanosec: 400_000_000 }, frame_id: "cam".into() });
        let Payload::Ids(faces) = &out.stream[2].payload else { panic!() };
        assert_eq!(faces.ids, ["f00001"]);
        assert_eq!(
            topics(&out.must),
            [
                "/humans/persons/p00001/body_id",
                "/humans/persons/p00001/anonymous",
                "/humans/persons/p00001/face_id",
                "/humans/persons/p00002/body_id",
                "/humans/persons/p00002/anonymous"
            ]
        );
        assert!(out.must.iter().all(|o| o.durability == Durability::Latched));
        let roi = out.stream.iter().find(|o| o.topic == "/humans/bodies/b00002/roi").unwrap();
        assert_eq!(
            roi.payload,
            Payload::Roi(NormalizedRegionOfInterest2D {
                header: bodies.header.clone(),
                xmin: 0.5,
                ymin: 0.1,
                xmax: 0.75,
                ymax: 1.0,
                c: 0.8
            })
        );
        let expression = out.stream.iter().find(|o| o.topic == "/humans/faces/f00001/expression").unwrap();
        assert!(matches!(&expression.payload, Payload::Expression(e) if e.expression == "happy" && e.confidence == 1.0));
        assert!(!out.stream.iter().any(|o| o.topic.ends_with("intent_probability")), "no probability yet");

        // Later: track 1 engages; nothing latched again; track 2 is unseen.
        let engage = Event {
            event: EventKind::Engage,
            track: 1,
            frame: 5,
            time_s: 0.5,
            probability: Some(0.9),
            box_in_image: [0.0; 4],
            reason: None,
        };
        let out = m.frame(
            &at(5),
            &step(vec![person(Some(1), 0.0, true)], vec![state(1, 0.0, Some(0.9), EngagementPhase::Engaged)], vec![engage]),
            2_000_000_000_000,
            0.0,
        );
        assert_eq!(topics(&out.must), ["/intents"]);
        let Payload::Intent(intent) = &out.must[0].payload else { panic!() };
        assert_eq!(
            (intent.action.as_str(), intent.data.as_str(), intent.source.as_str(), intent.confidence),
            (ENGAGE, r#"{"recipient":"p00001"}"#, "p00001", 0.9)
        );
        let level = out.stream.iter().find(|o| o.topic == "/humans/persons/p00001/engagement_status").unwrap();
        assert!(
            matches!(&level.payload, Payload::Engagement(l) if l.level == 3 && l.header.stamp == Time { sec: 1000, nanosec: 900_000_000 })
        );
        let p = out.stream.iter().find(|o| o.topic == "/humans/persons/p00001/intent_probability").unwrap();
        assert_eq!(p.payload, Payload::Value(Float32 { data: 0.9 }));

        // Track 2 unseen for longer than the runtime remembers: UNKNOWN once, its writers go.
        let later = 5 + FORGET_AFTER_FRAMES + 1;
        let out = m.frame(
            &at(later),
            &step(vec![person(Some(1), 0.0, false)], vec![state(1, 0.0, Some(0.9), EngagementPhase::Engaged)], vec![]),
            0,
            0.0,
        );
        assert_eq!(topics(&out.must), ["/humans/persons/p00002/engagement_status"]);
        assert!(matches!(&out.must[0].payload, Payload::Engagement(l) if l.level == 0));
        assert_eq!(out.retire, PersonTopics::of(2).all());

        // The end: everyone left UNKNOWN, then nobody tracked.
        let end = m.finish(9.0);
        assert_eq!(
            topics(&end.must),
            ["/humans/persons/p00001/engagement_status", "/humans/bodies/tracked", "/humans/persons/tracked", "/humans/faces/tracked"]
        );
        assert!(matches!(&end.must[0].payload, Payload::Engagement(l) if l.level == 0));
        assert!(matches!(&end.must[1].payload, Payload::Ids(l) if l.ids.is_empty()));
        assert_eq!(end.retire, PersonTopics::of(1).all());
    }

    const ENGAGE: &str = msgs::ENGAGE_WITH;

    #[test]
    fn a_full_queue_drops_the_stream_but_keeps_what_must_arrive() {
        let (tx, rx) = mpsc::sync_channel(1);
        let mut sink = Ros2Sink {
            messages: Messages::new(Some("cam")),
            queue: Some(tx),
            thread: None,
            stats: Arc::new(Ros2Stats::default()),
            pending: FrameMessages::default(),
            last_time_s: 0.0,
        };
        let msg = |topic: &str| Outgoing::new(topic.into(), Durability::Stream, Payload::Flag(Bool { data: true }));
        let frame = |stream: &str, must: &str, retire: &str| FrameMessages {
            stream: vec![msg(stream)],
            must: vec![msg(must)],
            retire: vec![retire.into()],
        };
        sink.offer(frame("s1", "m1", "r1"));
        // The thread has not taken the first frame: the second's stream is dropped, the rest kept.
        sink.offer(frame("s2", "m2", "r2"));
        assert_eq!(sink.stats.dropped_frames(), 1);
        let Ok(Command::Frame { messages, .. }) = rx.try_recv() else { panic!() };
        assert_eq!(topics(&messages), ["s1"]);
        sink.offer(frame("s3", "m3", "r3"));
        let Ok(Command::Frame { messages, must, retire }) = rx.try_recv() else { panic!() };
        assert_eq!((topics(&messages), topics(&must), retire), (vec!["s3"], vec!["m2", "m3"], vec!["r2".to_string(), "r3".into()]));
        // A thread that is gone: the sink stops offering, the run goes on.
        drop(rx);
        sink.offer(frame("s4", "m4", "r4"));
        assert!(sink.queue.is_none());
    }
}
