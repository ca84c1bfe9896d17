//! `beckon run`: video or image folder -> tracked people -> streaming intent -> events; and the
//! outputs it shares with `beckon replay`.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Result;
use beckon_record::{RecordConfig, RecordSink};
use beckon_ros2::{BagConfig, BagSink, FramesConfig, Ros2Config, Ros2Sink};
use beckon_runtime::sinks::{EventsSink, FramesSink, LinesTarget, SummarySink, VideoSink};
use beckon_runtime::{run_frames, EngagementConfig, LateFrames, LoopConfig, Pipeline, Reconnect, RunSummary, Sink};
use beckon_serve::{Limits, LiveView, ServeConfig};
use beckon_sources::{Source, SourceError, SourceOptions};
use clap::Args;

use super::perceive::PerceptionArgs;

/// The outputs of a run, each a sink of the one frame loop.
#[derive(Debug, Args)]
pub struct OutputArgs {
    /// JSON-lines events (`engage` / `disengage` with track, frame, time_s, probability, box):
    /// a file (written through a temporary file, complete when the run ends) or `-` for
    /// standard output, one flushed line per event.
    #[arg(long, default_value = "-")]
    pub events: PathBuf,
    /// Also write one JSON line per frame with every track's probability and state.
    #[arg(long)]
    pub frames: Option<PathBuf>,
    /// Also write the annotated video here (.mp4, .mkv or .avi; H.264 when FFmpeg has libx264,
    /// else MPEG-4): boxes, skeletons and an intent bar per person, grey for low intent, yellow
    /// transitional, green engaged; the bar's white tick marks tau. Processed frames only.
    #[arg(long)]
    pub out_video: Option<PathBuf>,
    /// Also write the run's summary (frames, dropped, fps, people, engagements) as JSON here.
    #[arg(long)]
    pub summary: Option<PathBuf>,
    /// Serve a live view to a browser at this address, `IP:PORT` or `NAME:PORT` [bare flag:
    /// 127.0.0.1:8080; port 0: any free port]. The URL to open, with the run's random token, is
    /// printed on standard error; requests without the token, with another Host or (WebSockets)
    /// from another site's page are refused. Listening on anything but loopback only when such
    /// an address is given, with a warning: people's images then leave this machine.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8080")]
    pub serve: Option<String>,
    #[command(flatten)]
    pub access: ServeAccessArgs,
    /// Blur every person's face (the face box from the head keypoints, else the top of the
    /// person's box) in every image this run emits — the annotated video and the live view's
    /// frames — before anything is drawn on or encoded.
    #[arg(long)]
    pub blur_faces: bool,
    /// With --serve: start processing only once a browser has connected.
    #[arg(long, requires = "serve")]
    pub wait_for_viewer: bool,
    #[command(flatten)]
    pub ros2: Ros2Args,
    #[command(flatten)]
    pub bag: BagArgs,
}

/// The ROS 2 output recorded into a bag.
#[derive(Debug, Clone, Default, Args)]
pub struct BagArgs {
    /// Record what --ros2 publishes — the same topics, types and stamps, nothing dropped — into
    /// a rosbag2 bag: the folder DIR (new, or empty) with metadata.yaml and DIR_0.mcap (MCAP,
    /// zstd), complete when the run ends, Ctrl-C included; for Foxglove or `ros2 bag play DIR`.
    /// Needs no --ros2: without it nothing goes on the network.
    #[arg(long, value_name = "DIR")]
    pub mcap: Option<PathBuf>,
    /// With --mcap: also the annotated frames (boxes, skeletons, intent bars; faces blurred with
    /// --blur-faces) as sensor_msgs/CompressedImage (JPEG) on /beckon/annotated/compressed.
    /// People's images are in the bag only with this flag.
    #[arg(long, requires = "mcap")]
    pub mcap_frames: bool,
}

impl BagArgs {
    /// The bag's sink, its folder checked and its file started.
    fn start(&self, frame_id: Option<&str>, tau: f32, blur_faces: bool) -> Result<Option<BagSink>> {
        let Some(dir) = self.mcap.as_deref() else { return Ok(None) };
        let frames = self.mcap_frames.then_some(FramesConfig { tau, blur_faces });
        Ok(Some(BagSink::create(dir, &BagConfig { frame_id: frame_id.map(str::to_owned), frames })?))
    }
}

/// Who may open a served page (`run --serve`, `replay --serve`, `label`).
#[derive(Debug, Clone, Default, Args)]
pub struct ServeAccessArgs {
    /// With --serve: this token instead of a random one (16-128 characters of A-Z a-z 0-9 - _).
    #[arg(long, requires = "serve", conflicts_with = "serve_no_token")]
    pub serve_token: Option<String>,
    /// With --serve on a loopback address only: no token (anyone with an account on this machine
    /// can then watch).
    #[arg(long, requires = "serve")]
    pub serve_no_token: bool,
    /// With --serve: a host name the browser may use besides the bound address and localhost
    /// (e.g. the robot's name on its network); repeatable.
    #[arg(long, requires = "serve", value_name = "NAME")]
    pub serve_host: Vec<String>,
}

/// ROS 2 output: the people and their engagement as ROS4HRI topics over DDS.
#[derive(Debug, Clone, Args)]
pub struct Ros2Args {
    /// Publish over ROS 2 (DDS, no ROS install needed): /humans/{bodies,persons,faces}/tracked,
    /// each body's roi and skeleton2d, each person's engagement_status (hri_msgs/EngagementLevel),
    /// intent_probability (std_msgs/Float32) and latched body_id, each face's expression, and an
    /// ENGAGE_WITH on /intents per engagement (docs/ros2.md).
    #[arg(long)]
    pub ros2: bool,
    /// With --ros2 or a `ros2:` source: the DDS domain, 0-232 [default: $ROS_DOMAIN_ID, else 0;
    /// an empty ROS_DOMAIN_ID is 0, as in ROS 2].
    #[arg(long, value_parser = super::values::ros_domain_id)]
    pub ros_domain_id: Option<u16>,
    /// With --ros2 or a `ros2:` source: the node's name (ROS 2's rule: letters, digits and `_`, not starting with
    /// a digit, at most 255 characters).
    #[arg(long, default_value = "beckon", value_parser = node_name)]
    pub ros_node: String,
    /// With --ros2: the node's namespace (topics stay absolute, /humans/..., as REP-155 names
    /// them; ROS 2's rule: `/`, or `/`-separated parts of letters, digits and `_`).
    #[arg(long, default_value = "/", value_parser = namespace)]
    pub ros_namespace: String,
    /// With --ros2 or --mcap: header.frame_id of every stamped message (the camera's optical
    /// frame) [default: a `ros2:` source's own, else camera_color_optical_frame].
    #[arg(long)]
    pub ros_frame_id: Option<String>,
    /// The run's one DDS participant, shared by a `ros2:` source and --ros2.
    #[arg(skip)]
    pub participant: std::sync::OnceLock<beckon_ros2::Participant>,
}

fn node_name(value: &str) -> Result<String, String> {
    beckon_ros2::check_node_name(value).map(|()| value.to_owned())
}

fn namespace(value: &str) -> Result<String, String> {
    beckon_ros2::check_namespace(value).map(|()| value.to_owned())
}

/// The address `--serve` names: an address literal, or a name resolved here (its first
/// address), whose name the Host check then accepts.
fn serve_addr(asked: &str) -> Result<(SocketAddr, Option<String>)> {
    if let Ok(addr) = asked.parse::<SocketAddr>() {
        return Ok((addr, None));
    }
    let (name, _) = asked.rsplit_once(':').ok_or_else(|| anyhow::anyhow!("--serve {asked}: expected IP:PORT or NAME:PORT"))?;
    let addr = std::net::ToSocketAddrs::to_socket_addrs(asked)
        .map_err(|e| anyhow::anyhow!("--serve {asked}: {e}"))?
        .next()
        .ok_or_else(|| anyhow::anyhow!("--serve {asked}: the name has no address"))?;
    Ok((addr, Some(name.to_owned())))
}

impl ServeAccessArgs {
    /// The address `asked` names, the host name it was given by (if any) and who may open it.
    pub fn access(&self, asked: &str) -> Result<(SocketAddr, Option<String>, beckon_serve::Access)> {
        let (addr, host_name) = serve_addr(asked)?;
        let mut names = self.serve_host.clone();
        names.extend(host_name.clone());
        let access = beckon_serve::Access::checked(addr, self.serve_token.clone(), self.serve_no_token, names)?;
        Ok((addr, host_name, access))
    }
}

/// Prints where a served page (`what`) can be opened, with a warning when it listens beyond this
/// machine: `url(host)` is the page's URL under a host name, `beyond` its URLs on every address.
pub fn announce(what: &str, local: SocketAddr, host_name: Option<&str>, url: impl Fn(Option<&str>) -> String, beyond: Vec<String>) {
    if local.ip().is_loopback() {
        eprintln!("beckon: {what} at {}", url(host_name));
        return;
    }
    eprintln!("beckon: warning: the {what} listens on {local}, beyond this machine: people's images leave it to anyone on the network who has the URL");
    match host_name {
        Some(h) => eprintln!("beckon: {what} at {}", url(Some(h))),
        None => beyond.iter().for_each(|u| eprintln!("beckon: {what} at {u}")),
    }
}

impl OutputArgs {
    /// Starts the live view and prints where to open it.
    fn start_view(&self, asked: &str, name: &str, rule: EngagementConfig) -> Result<LiveView> {
        let (addr, host_name, access) = self.access.access(asked)?;
        // The page shows the source's file name: a path can say more about the machine than needed.
        let source = Path::new(name).file_name().map_or_else(|| name.to_owned(), |n| n.to_string_lossy().into_owned());
        let view = LiveView::start(&ServeConfig { addr, source, rule, access, blur_faces: self.blur_faces, limits: Limits::default() })?;
        announce("live view", view.local_addr(), host_name.as_deref(), |h| view.url(h), view.urls_beyond());
        Ok(view)
    }
}

impl Ros2Args {
    /// The run's DDS participant, joined at the first call.
    pub fn participant(&self) -> Result<&beckon_ros2::Participant> {
        if let Some(p) = self.participant.get() {
            return Ok(p);
        }
        let p = beckon_ros2::Participant::open(super::values::domain_from_env(self.ros_domain_id)?)?;
        Ok(self.participant.get_or_init(|| p))
    }

    fn start(&self) -> Result<Option<Ros2Sink>> {
        if !self.ros2 {
            return Ok(None);
        }
        let config =
            Ros2Config { namespace: self.ros_namespace.clone(), node_name: self.ros_node.clone(), frame_id: self.ros_frame_id.clone() };
        let participant = self.participant()?;
        let sink = Ros2Sink::start(&config, participant)?;
        eprintln!("beckon: publishing ROS 2 topics on domain {} as node {}", participant.domain_id(), self.node_path());
        Ok(Some(sink))
    }

    fn node_path(&self) -> String {
        format!("{}/{}", self.ros_namespace.trim_end_matches('/'), self.ros_node)
    }
}

/// Recording the run as a session of a Beckon dataset.
#[derive(Debug, Clone, Default, Args)]
pub struct RecordArgs {
    /// Append this run as a session of the Beckon dataset in DIR (created if missing): the
    /// tracked people (boxes, keypoints, emotions; no pixels), the frame times, the image size
    /// and rate, unlabelled. Named by the run's start time (UTC). Complete at the end of the
    /// run, Ctrl-C included, or absent: never half-written.
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,
    /// With --record: also keep the source's frames as sessions/ID.mp4 beside the session, for
    /// labelling. People's images are then stored (faces blurred with --blur-faces).
    #[arg(long, requires = "record")]
    pub record_video: bool,
    /// With --record: the session's scene (e.g. where the robot stands).
    #[arg(long, requires = "record", value_name = "NAME")]
    pub record_scene: Option<String>,
}

#[derive(Debug, Args)]
pub struct RunArgs {
    /// A video file, a camera (/dev/videoN, through FFmpeg's video4linux2 device), a folder
    /// of frames, a ROS 2 bag (a rosbag2 folder or an .mcap file; frame times from the images'
    /// stamps), or `ros2:TOPIC`: a live ROS 2 image topic (sensor_msgs/Image or
    /// CompressedImage, as a camera driver publishes it; e.g. ros2:/camera/image_raw), on the
    /// domain of --ros-domain-id, read as a camera: the newest image when the pipeline is ready,
    /// the ones it was too busy for skipped (`frames_dropped`), times from header.stamp.
    #[arg(long)]
    pub source: PathBuf,
    /// With a `ros2:` source: end the run when no image has come for this many seconds
    /// [default: keep waiting, saying so after 5 s without one].
    #[arg(long, value_name = "SECONDS", value_parser = super::values::positive)]
    pub topic_timeout: Option<f64>,
    /// A bag's image topic (sensor_msgs/Image or CompressedImage) [default: its only one].
    #[arg(long)]
    pub topic: Option<String>,
    /// Frames per second of an image folder: its frame times, which the motion values, the
    /// engagement rule and --realtime count in seconds [default: one frame a second]. A video,
    /// bag or topic has its own clock.
    #[arg(long, value_parser = super::values::frame_rate)]
    pub fps: Option<f64>,
    /// Intent checkpoint from `beckon train`. Motion values and the engagement rule count
    /// seconds of the source's timestamps; the default model steps on a 10 Hz clock whatever
    /// the camera's rate (trained for cameras from 5 to 30 fps), a checkpoint with `stepping:
    /// per-frame` once per perceived frame (`beckon models card` says which; docs/running.md).
    #[arg(long)]
    pub model: PathBuf,
    #[command(flatten)]
    pub outputs: OutputArgs,
    #[command(flatten)]
    pub record: RecordArgs,
    /// Behave like a live camera: hold the source's clock (a file plays at its own rate, not
    /// faster), and never queue frames behind it: a frame that comes when the pipeline is more
    /// than a frame period behind is not perceived but held — the last perceived frame's people,
    /// the model stepping on them, in about a millisecond — so perception runs as often as the
    /// CPU allows and every frame still carries people and a probability (the summary counts
    /// `frames_held`; frame records say `"held":true`). A camera (`/dev/videoN`) always runs so.
    #[arg(long)]
    pub realtime: bool,
    /// With --realtime (or a camera): drop a frame the pipeline is behind for instead of
    /// holding it (the outputs skip it; `frames_dropped`).
    #[arg(long)]
    pub drop_late: bool,
    /// The engagement rule's threshold [default: the checkpoint's rule, else its threshold].
    #[arg(long, value_parser = super::values::probability)]
    pub tau: Option<f32>,
    /// The checkpoint's stored rule of least lag with at most this many false engagements a
    /// minute on its validation sessions (`beckon models card` lists the curve's points).
    #[arg(long, value_parser = super::values::non_negative)]
    pub operating_point: Option<f64>,
    /// Stop after this many frames.
    #[arg(long, value_parser = super::values::at_least_one)]
    pub max_frames: Option<usize>,
    /// When the source fails (a camera unplugged) — or a camera's stream ends — say so on
    /// standard error and reopen it every this many seconds until it is back, then go on
    /// (`"reconnects"` in the summary; the people tracked before are forgotten). Without it a
    /// fault ends the run with exit code 1. A file that fails is reopened from its start.
    #[arg(long, value_name = "SECONDS", num_args = 0..=1, default_missing_value = "1", value_parser = super::values::positive)]
    pub reconnect: Option<f64>,
    #[command(flatten)]
    pub perception: PerceptionArgs,
}

/// The live ROS 2 topic a `--source ros2:TOPIC` names.
fn ros2_topic(source: &Path) -> Option<&str> {
    source.to_str().and_then(|s| s.strip_prefix("ros2:"))
}

/// Opens what `--source` names: a live ROS 2 topic (on the run's participant), else a path; a
/// reopen gives up when a signal asks the run to end.
fn open_source(args: &RunArgs, options: &SourceOptions) -> Result<Source, SourceError> {
    let stop = || crate::signals::stopped_by().is_some();
    let Some(topic) = ros2_topic(&args.source) else { return Source::open_until(&args.source, options, &stop) };
    let ros2 = &args.outputs.ros2;
    let participant = ros2.participant().map_err(|e| SourceError::Open { path: args.source.clone(), detail: format!("{e:#}") })?;
    let topic_options = beckon_ros2::TopicOptions {
        topic: topic.to_owned(),
        node_name: format!("{}_camera", ros2.ros_node),
        namespace: ros2.ros_namespace.clone(),
        silence_note: Duration::from_secs(5),
        end_after: args.topic_timeout.map(Duration::from_secs_f64),
        stop: || crate::signals::stopped_by().is_some(),
        notify: |m| eprintln!("beckon: {m}"),
    };
    Ok(Source::Live(Box::new(beckon_ros2::TopicSource::open(participant, topic_options)?)))
}

pub fn run(args: RunArgs) -> Result<()> {
    let ckpt = beckon_intent::load(&args.model)?;
    if ros2_topic(&args.source).is_some() && args.topic.is_some() {
        return Err(super::UsageError("--topic is for a bag; a `ros2:` source names its topic itself".into()).into());
    }
    if ros2_topic(&args.source).is_none() && args.topic_timeout.is_some() {
        return Err(super::UsageError("--topic-timeout is for a `ros2:` source".into()).into());
    }
    // The source opens before any output is created: a bad source leaves nothing behind.
    let options = SourceOptions { topic: args.topic.clone(), fps: args.fps };
    let source = open_source(&args, &options)?;
    if args.fps.is_some() && !matches!(source, Source::Images(_)) {
        return Err(super::UsageError("--fps is for a folder of frames; a video, bag or topic has its own clock".into()).into());
    }
    let rule = super::engagement_rule(&ckpt, args.tau, args.operating_point)?;
    let mut pipeline = Pipeline::with_workers(&ckpt, args.perception.perceivers()?, rule)?;
    let name = args.source.display().to_string();
    let inputs = [("--source", args.source.as_path()), ("--model", args.model.as_path())];
    let reconnect = args.reconnect.map(|s| Reconnect { every: Duration::from_secs_f64(s), notify: |m| eprintln!("beckon: {m}") });
    let late_frames = if args.drop_late { LateFrames::Drop } else { LateFrames::Hold };
    let realtime = realtime_for(&args.source, args.realtime);
    let looping = LoopConfig { max_frames: args.max_frames, realtime, late_frames, reconnect, ..LoopConfig::default() };
    // A reopen waiting on a FIFO's writer gives up when a signal asks the run to end.
    let mut reopen = || open_source(&args, &options);
    run_outputs(&name, source, &mut reopen, &mut pipeline, rule, &args.outputs, &inputs, looping, Some(&args.record)).map(|_| ())
}

/// Whether a run on `source` holds the source's clock: when asked, and always for a camera
/// (`/dev/...`), whose frames come at their own rate whatever the pipeline does — queued
/// behind it they would only grow stale.
fn realtime_for(source: &Path, asked: bool) -> bool {
    asked || source.starts_with("/dev")
}

/// Runs the frame loop into the sinks `outputs` asks for, after checking that no output would
/// overwrite another or one of `inputs`; prints the summary line on standard error. SIGINT and
/// SIGTERM end it cleanly.
#[allow(clippy::too_many_arguments)]
pub fn run_outputs(
    name: &str,
    source: Source,
    reopen: &mut dyn FnMut() -> Result<Source, SourceError>,
    pipeline: &mut Pipeline<'_>,
    rule: EngagementConfig,
    outputs: &OutputArgs,
    inputs: &[(&str, &Path)],
    looping: LoopConfig,
    record: Option<&RecordArgs>,
) -> Result<RunSummary> {
    // Outputs that would overwrite each other or an input are refused before anything is written.
    let mut paths: Vec<(&str, &Path)> = Vec::new();
    paths.extend((outputs.events != Path::new("-")).then_some(("--events", outputs.events.as_path())));
    paths.extend(outputs.frames.as_deref().map(|p| ("--frames", p)));
    paths.extend(outputs.out_video.as_deref().map(|p| ("--out-video", p)));
    paths.extend(outputs.summary.as_deref().map(|p| ("--summary", p)));
    beckon_core::atomic::check_outputs(&paths, inputs).map_err(anyhow::Error::msg)?;
    // The video is written from the first frame on: whether it can be is checked now, before
    // any other output exists.
    if let Some(p) = outputs.out_video.as_deref() {
        beckon_sources::writer::VideoWriter::check(p).map_err(|e| anyhow::anyhow!("--out-video: {e}"))?;
    }
    let record = record.and_then(|r| r.record.as_deref().map(|dir| (dir, r)));
    // Held for the run: a labelling page on the same dataset is refused while it records.
    let _claim = match record {
        Some((dir, _)) => {
            beckon_dataset::native::check_recordable(dir).map_err(|e| anyhow::anyhow!("--record: {e}"))?;
            Some(
                beckon_dataset::native::claim(dir, beckon_dataset::native::DatasetUse::Recording)
                    .map_err(|e| anyhow::anyhow!("--record: {e}"))?,
            )
        }
        None => None,
    };
    let stop = crate::signals::stop_on_signals()?;
    // ROS 2 first: a bad domain or node name fails before any file is opened.
    let mut ros2 = outputs.ros2.start()?;
    let mut bag = outputs.bag.start(outputs.ros2.ros_frame_id.as_deref(), rule.tau, outputs.blur_faces)?;
    // Outputs open before the first frame, so a bad path fails before any work.
    let mut events = EventsSink::open(&LinesTarget::of_path(&outputs.events))?;
    let mut frames = outputs.frames.as_deref().map(FramesSink::open).transpose()?;
    let mut video = outputs.out_video.as_deref().map(|p| VideoSink::new(p, rule.tau).blurring_faces(outputs.blur_faces));
    let mut summary_file = outputs.summary.as_deref().map(SummarySink::open).transpose()?;
    let mut view = match &outputs.serve {
        Some(asked) => {
            let view = outputs.start_view(asked, name, rule)?;
            if outputs.wait_for_viewer {
                eprintln!("beckon: waiting for a browser to connect");
                view.wait_for_viewer(Some(stop));
            }
            Some(view)
        }
        None => None,
    };
    let mut recording = record.map(|(dir, r)| {
        let config = RecordConfig { video: r.record_video, blur_faces: outputs.blur_faces, scene: r.record_scene.clone() };
        RecordSink::new(dir, name, config)
    });
    let mut sinks: Vec<&mut dyn Sink> = vec![&mut events];
    sinks.extend(recording.as_mut().map(|s| s as &mut dyn Sink));
    sinks.extend(frames.as_mut().map(|s| s as &mut dyn Sink));
    sinks.extend(video.as_mut().map(|s| s as &mut dyn Sink));
    sinks.extend(summary_file.as_mut().map(|s| s as &mut dyn Sink));
    sinks.extend(view.as_mut().map(|s| s as &mut dyn Sink));
    sinks.extend(ros2.as_mut().map(|s| s as &mut dyn Sink));
    sinks.extend(bag.as_mut().map(|s| s as &mut dyn Sink));
    let config = LoopConfig { stop: Some(stop), ..looping };
    let (summary, outcome) = run_frames(name, source, reopen, pipeline, &config, &mut sinks);
    if let Some(stats) = ros2.as_ref().map(Ros2Sink::stats) {
        eprintln!(
            "beckon: ROS 2: {} messages published, {} not, {} frames dropped",
            stats.published(),
            stats.failed(),
            stats.dropped_frames()
        );
        if let Some(why) = stats.first_failure() {
            eprintln!("beckon: ROS 2: first failure: {why}");
        }
    }
    if let (Some(b), Some(dir)) = (&bag, &outputs.bag.mcap) {
        eprintln!("beckon: bag {}: {} messages in {}", dir.display(), b.message_count(), b.mcap_path().display());
    }
    eprintln!("{}", serde_json::to_string(&summary)?);
    if let (Some(r), Some((dir, _))) = (&recording, record) {
        match r.session_id() {
            Some(id) if outcome.is_ok() => eprintln!("beckon: recorded session {id} into {}", dir.display()),
            _ => {}
        }
    }
    outcome?;
    if summary.stamps_corrected > 0 {
        eprintln!(
            "beckon: warning: {name}: {} frames' timestamps did not move forward; their times continue one frame period after the frame before",
            summary.stamps_corrected
        );
    }
    if summary.ended_early {
        match summary.frames_declared {
            Some(declared) => eprintln!(
                "beckon: warning: {name}: the source ended after {} of the {declared} frames its header declares (truncated or damaged?)",
                summary.frames_read
            ),
            None => eprintln!(
                "beckon: warning: {name}: the recording was cut off (never closed by its recorder); {} frames read",
                summary.frames_read
            ),
        }
        return Err(super::EndedEarly.into());
    }
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::super::values::ros_domain_id as domain_id;
    use super::{namespace, node_name, realtime_for};
    use std::path::Path;

    #[test]
    fn ros_domain_ids_and_names_follow_ros_2s_rules() {
        assert_eq!(domain_id(" 42 "), Ok(42));
        assert_eq!(domain_id("500"), Err("`500` is not a ROS 2 domain id (0-232)".into()));
        assert!(domain_id("abc").is_err() && domain_id("233").is_err());
        for good in ["/", "/a", "/a/b_2", "/robot_1/x"] {
            assert!(namespace(good).is_ok(), "{good}");
        }
        for (bad, why) in [("/a//b", "empty part"), ("/9abc", "digit"), ("a", "absolute"), ("/a/", "empty part"), ("/a-b", "'-'")] {
            let e = namespace(bad).unwrap_err();
            assert!(e.contains(why), "{bad}: {e}");
        }
        assert!(namespace(&format!("/{}", "a".repeat(300))).unwrap_err().contains("at most 245"));
        assert!(node_name("beckon_2").is_ok());
        for bad in ["", "2b", "a b", "a/b"] {
            assert!(node_name(bad).is_err(), "{bad:?}");
        }
        assert!(node_name(&"n".repeat(300)).unwrap_err().contains("at most 255"));
    }

    #[test]
    fn a_camera_always_runs_on_its_own_clock_and_a_file_when_asked() {
        assert!(realtime_for(Path::new("/dev/video0"), false));
        assert!(!realtime_for(Path::new("clip.mp4"), false));
        assert!(realtime_for(Path::new("clip.mp4"), true));
        assert!(!realtime_for(Path::new("devices/video0.mp4"), false));
    }
}
