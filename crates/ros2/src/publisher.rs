//! The publishing thread: owns the node (on the run's one DDS participant) and one writer per
//! topic, created when a topic is first published and dropped when its person is forgotten.

use std::any::Any;
use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc::Receiver;
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::Instant;

use ros2_client::qos::{Durability as QosDurability, History, WhenFull};
use ros2_client::{MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher, QosProfile};
use serde::Serialize;

use crate::camera::Participant;
use crate::msgs::{IdsList, Intent, RosType};
use crate::{Command, Durability, Outgoing, Payload, Ros2Config, Ros2Error, END_GRACE, INTENTS_TOPIC, TRACKED_TOPICS};

/// What the ROS 2 output did, for the run's last line.
#[derive(Debug, Default)]
pub struct Ros2Stats {
    published: AtomicUsize,
    failed: AtomicUsize,
    dropped_frames: AtomicUsize,
    first_failure: Mutex<Option<String>>,
}

impl Ros2Stats {
    /// Messages handed to DDS.
    pub fn published(&self) -> usize {
        self.published.load(Ordering::Relaxed)
    }

    /// Messages DDS refused or that could not be kept (a writer that could not be created, a
    /// full reliable send window).
    pub fn failed(&self) -> usize {
        self.failed.load(Ordering::Relaxed)
    }

    /// Frames whose stream messages were dropped because the publishing thread was behind.
    pub fn dropped_frames(&self) -> usize {
        self.dropped_frames.load(Ordering::Relaxed)
    }

    /// Why the first failure happened.
    pub fn first_failure(&self) -> Option<String> {
        self.first_failure.lock().unwrap_or_else(PoisonError::into_inner).clone()
    }

    pub(crate) fn count_dropped_frame(&self) {
        self.dropped_frames.fetch_add(1, Ordering::Relaxed);
    }

    pub(crate) fn count_failed(&self, n: usize) {
        self.failed.fetch_add(n, Ordering::Relaxed);
    }

    fn fail(&self, why: String) {
        self.failed.fetch_add(1, Ordering::Relaxed);
        self.first_failure.lock().unwrap_or_else(PoisonError::into_inner).get_or_insert(why);
    }
}

fn qos(durability: Durability) -> QosProfile {
    // Writers never wait: a full reliable window fails the message instead of the pipeline.
    let base = QosProfile::publisher_default().reliability_reliable(WhenFull::Fail);
    let kept = if durability.transient_local() { QosDurability::TransientLocal } else { QosDurability::Volatile };
    base.durability(kept).history(History::KeepLast { depth: usize::from(durability.depth()) })
}

/// Starts the thread; returns once the node exists on `participant` (or could not be made).
pub(crate) fn spawn(
    config: &Ros2Config,
    participant: &Participant,
    rx: Receiver<Command>,
    stats: Arc<Ros2Stats>,
) -> Result<JoinHandle<()>, Ros2Error> {
    let node = open(config, participant)?;
    let participant = participant.clone();
    std::thread::Builder::new()
        .name("beckon-ros2".into())
        .spawn(move || {
            serve(node, &rx, &stats);
            // The participant goes when its last user does (the camera's subscription may share it).
            drop(participant);
        })
        .map_err(Ros2Error::Thread)
}

fn open(config: &Ros2Config, participant: &Participant) -> Result<Node, Ros2Error> {
    let name = NodeName::new(&config.namespace, &config.node_name).map_err(|e| Ros2Error::Name {
        namespace: config.namespace.clone(),
        name: config.node_name.clone(),
        reason: e.to_string(),
    })?;
    participant
        .context()
        .new_node(name, NodeOptions::new().enable_rosout(false))
        .map_err(|e| Ros2Error::Start { domain_id: participant.domain_id(), reason: e.to_string() })
}

/// One writer per topic, of whichever message type the topic carries.
type Writers = HashMap<String, Box<dyn Any>>;

fn serve(mut node: Node, rx: &Receiver<Command>, stats: &Ros2Stats) {
    let mut writers = Writers::new();
    // The topics that exist for the whole run get their writers now, so that subscribers have
    // matched them before the first message: a reliable, volatile writer created at its first
    // message loses it for readers that have not discovered it yet — fatal for an intent,
    // published once. (Per-person topics start with their person: their first few frames may
    // reach only subscribers that matched fast.)
    for topic in TRACKED_TOPICS {
        if let Err(why) = writer::<IdsList>(&mut node, &mut writers, topic, Durability::Stream) {
            stats.fail(why);
        }
    }
    if let Err(why) = writer::<Intent>(&mut node, &mut writers, INTENTS_TOPIC, Durability::Queued) {
        stats.fail(why);
    }
    // Writers of forgotten people go only after END_GRACE: their last message (UNKNOWN) must
    // still be retransmitted to a subscriber that lost it.
    let mut retiring: HashMap<String, Instant> = HashMap::new();
    while let Ok(command) = rx.recv() {
        match command {
            Command::Frame { messages, must, retire } => {
                // Latched values and intents first: they were waiting.
                for m in must.into_iter().chain(messages) {
                    retiring.remove(&m.topic);
                    match publish(&mut node, &mut writers, m) {
                        Ok(()) => {
                            stats.published.fetch_add(1, Ordering::Relaxed);
                        }
                        Err(why) => stats.fail(why),
                    }
                }
                let now = Instant::now();
                retiring.extend(retire.into_iter().map(|t| (t, now + END_GRACE)));
                retiring.retain(|topic, at| {
                    let keep = *at > now;
                    if !keep {
                        writers.remove(topic);
                    }
                    keep
                });
            }
            Command::End => break,
        }
    }
    std::thread::sleep(END_GRACE);
    drop(writers);
}

fn publish(node: &mut Node, writers: &mut Writers, m: Outgoing) -> Result<(), String> {
    let Outgoing { topic, durability, payload } = m;
    match payload {
        Payload::Ids(msg) => publish_as(node, writers, &topic, durability, msg),
        Payload::Roi(msg) => publish_as(node, writers, &topic, durability, msg),
        Payload::Skeleton(msg) => publish_as(node, writers, &topic, durability, *msg),
        Payload::Engagement(msg) => publish_as(node, writers, &topic, durability, msg),
        Payload::Expression(msg) => publish_as(node, writers, &topic, durability, msg),
        Payload::Intent(msg) => publish_as(node, writers, &topic, durability, msg),
        Payload::Text(msg) => publish_as(node, writers, &topic, durability, msg),
        Payload::Flag(msg) => publish_as(node, writers, &topic, durability, msg),
        Payload::Value(msg) => publish_as(node, writers, &topic, durability, msg),
    }
}

fn publish_as<T: RosType + Serialize + 'static>(
    node: &mut Node,
    writers: &mut Writers,
    topic: &str,
    durability: Durability,
    msg: T,
) -> Result<(), String> {
    writer::<T>(node, writers, topic, durability)?.publish(msg).map_err(|e| format!("{topic}: {e}"))
}

/// The topic's writer, created on first use.
fn writer<'w, T: RosType + Serialize + 'static>(
    node: &mut Node,
    writers: &'w mut Writers,
    topic: &str,
    durability: Durability,
) -> Result<&'w Publisher<T>, String> {
    if !writers.contains_key(topic) {
        let name = Name::parse(topic).map_err(|e| format!("{topic}: {e}"))?;
        let qos = qos(durability);
        let t = node.create_topic(&name, MessageTypeName::new(T::PACKAGE, T::NAME), &qos).map_err(|e| format!("{topic}: {e}"))?;
        let writer = node.create_publisher::<T>(&t, None).map_err(|e| format!("{topic}: {e}"))?;
        writers.insert(topic.to_owned(), Box::new(writer));
    }
    writers.get(topic).and_then(|w| w.downcast_ref::<Publisher<T>>()).ok_or_else(|| format!("{topic}: published with two message types"))
}
