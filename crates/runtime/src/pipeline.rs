//! The live pipeline for one frame: perceive -> track -> stream intent -> events, with the time
//! each stage took. The frame loop ([`crate::frame_loop`]) drives it for `beckon run`, `bench
//! run`, `eval trials` and `extract`, so what is measured and evaluated is what runs on the robot.

use std::collections::VecDeque;
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::Instant;

use beckon_core::Observation;
use beckon_intent::LiveCheckpoint;
use beckon_perception::windows::{regions_for, LAG_FRAMES};
use beckon_perception::{Looked, Looking, Perceiver, PerceptionConfig, PerceptionError, Regions};
use beckon_sources::SourceFrame;
use beckon_tracking::{assign_tracks, Tracker, TrackerConfig};
use image::RgbImage;

use crate::{EngagementConfig, Event, IntentRuntime, TrackState};

/// Milliseconds per stage for one frame (serialised by the live view under these names).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct StepTimes {
    /// Reading and decoding the frame (set by the frame loop; 0 when stepped directly).
    pub decode_ms: f64,
    /// Letterbox, YOLO-pose, decode and NMS.
    pub pose_ms: f64,
    /// Face boxes and emotion.
    pub face_emotion_ms: f64,
    /// Track assignment.
    pub tracking_ms: f64,
    /// Features, temporal model and the engagement rule for every track.
    pub intent_ms: f64,
    /// From the start of the frame's read to its probabilities and events (set by the frame
    /// loop). With one perception worker this is the stage total; with several, frames overlap
    /// and it also holds the wait for the frame perceived before.
    pub latency_ms: f64,
}

impl StepTimes {
    /// All stages together (the work done on the frame, not its latency).
    pub fn total_ms(&self) -> f64 {
        self.decode_ms + self.pose_ms + self.face_emotion_ms + self.tracking_ms + self.intent_ms
    }
}

/// What one frame gave.
#[derive(Debug, Clone)]
pub struct Step {
    /// The frame's people, with track ids.
    pub observations: Vec<Observation>,
    /// Engage / disengage events this frame.
    pub events: Vec<Event>,
    /// Every track's state this frame.
    pub states: Vec<TrackState>,
    /// Stage times.
    pub times: StepTimes,
    /// Windows pose ran on (0: the whole frame, or no perception).
    pub pose_windows: usize,
    /// Not perceived (`--perceive-every`): the people are the last perceived frame's, and
    /// every track's features are held from there.
    pub held: bool,
    /// Model steps the frame took on the model's clock ([`crate::ModelClock`]): 1 when the
    /// source runs at the model's rate, 0 between steps of a faster one, more for a slower one.
    pub model_steps: u64,
}

/// Perceiver and tracker (absent when replaying recorded observations) and intent runtime
/// (absent when perception only), stepped one frame at a time.
pub struct Pipeline<'a> {
    /// The perceiver of the loop's own thread (`None` when the workers have them all, or when
    /// replaying recorded observations).
    perceiver: Option<Perceiver>,
    /// The tracker (absent when replaying recorded observations).
    tracker: Option<Tracker>,
    /// Perceivers on threads of their own (`with_workers`): frames are perceived
    /// several at once, tracked and scored in order.
    pool: Option<Pool>,
    runtime: Option<IntentRuntime<'a>>,
    /// Which frames pose sees whole ([`Looking`]), and what the last frames' pose gave, by
    /// the order frames were perceived in.
    looking: Looking,
    looked: VecDeque<(u64, Looked)>,
    perceived: u64,
    /// Frames with images taken so far, and every how many one is perceived.
    taken: u64,
    perceive_every: u32,
    /// The last perceived frame's tracked people, repeated on the frames between.
    held: Vec<Observation>,
}

/// A frame read from the source, handed to [`Pipeline::push`].
#[derive(Debug)]
pub struct Submitted {
    /// The frame (with recorded observations, perception and tracking are skipped).
    pub frame: SourceFrame,
    /// Index and time on the loop's clock (they run on across passes).
    pub index: u64,
    /// Seconds on the loop's clock.
    pub time_s: f64,
    /// Reading and decoding it.
    pub decode_ms: f64,
    /// When its read started.
    pub read_at: Instant,
}

/// A frame the pipeline has finished, in the order frames were pushed.
#[derive(Debug)]
pub struct Done {
    /// The pixels.
    pub image: RgbImage,
    /// Index on the loop's clock.
    pub index: u64,
    /// Seconds on the loop's clock.
    pub time_s: f64,
    /// What the pipeline made of it.
    pub step: Step,
}

/// The most `--perceive-every` may be: a track held longer would be forgotten between two
/// perceived frames.
pub const MAX_PERCEIVE_EVERY: u32 = beckon_features::TRACK_MEMORY_FRAMES as u32;

type Perceived = (RgbImage, Result<(Vec<beckon_perception::PersonPerception>, beckon_perception::StageMs), PerceptionError>);

/// A frame for a worker and where to look in it.
type Job = (RgbImage, Regions);

/// A frame in a worker's hands (its place in perception order and the boxes it was given),
/// or waiting for the frames before it to repeat the last perceived people (`worker: None`).
#[derive(Debug)]
struct InFlight {
    submitted: Submitted,
    worker: Option<usize>,
    order: u64,
    given: usize,
}

/// Perceivers on threads of their own, fed round robin; results are taken back in order.
struct Pool {
    workers: Vec<(mpsc::Sender<Job>, mpsc::Receiver<Perceived>, JoinHandle<()>)>,
    /// Frames in flight, oldest first.
    in_flight: VecDeque<InFlight>,
    next: usize,
}

impl Pool {
    fn new(perceivers: Vec<Perceiver>) -> Result<Self, PerceptionError> {
        let mut workers = Vec::new();
        for (k, mut perceiver) in perceivers.into_iter().enumerate() {
            let (tx, jobs) = mpsc::channel::<Job>();
            let (done, rx) = mpsc::channel::<Perceived>();
            let handle = std::thread::Builder::new()
                .name(format!("beckon-perceive-{k}"))
                .spawn(move || {
                    for (image, regions) in jobs {
                        let r = perceiver.perceive_in(&image, &regions);
                        if done.send((image, r)).is_err() {
                            break;
                        }
                    }
                })
                .map_err(|e| PerceptionError::Image(format!("perception worker {k}: {e}")))?;
            workers.push((tx, rx, handle));
        }
        Ok(Self { workers, in_flight: VecDeque::new(), next: 0 })
    }

    /// Whether the oldest frame can be finished now: a held frame at once (every frame before
    /// it is finished), a perceived one once every worker has one, or (`lagging`) once it is
    /// `LAG_FRAMES` or more before perception order `order`.
    fn oldest_due(&self, lagging: Option<u64>) -> bool {
        self.in_flight.front().is_some_and(|f| {
            let perceiving = self.in_flight.iter().filter(|f| f.worker.is_some()).count();
            f.worker.is_none() || perceiving >= self.workers.len() || lagging.is_some_and(|order| f.order + LAG_FRAMES <= order)
        })
    }
}

impl Drop for Pool {
    fn drop(&mut self) {
        for (tx, rx, handle) in std::mem::take(&mut self.workers) {
            drop(tx);
            drop(rx);
            let _ = handle.join();
        }
    }
}

impl std::fmt::Debug for Pipeline<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pipeline").finish_non_exhaustive()
    }
}

impl<'a> Pipeline<'a> {
    /// A pipeline with the default tracker.
    pub fn new(checkpoint: &'a LiveCheckpoint, perceiver: Perceiver, rule: EngagementConfig) -> Self {
        let bare = Self::bare(Some(perceiver.config()));
        Self {
            perceiver: Some(perceiver),
            tracker: Some(bare.tracker()),
            pool: None,
            runtime: Some(IntentRuntime::new(checkpoint, rule)),
            ..bare
        }
    }

    /// No stage at all yet, looking and perceiving as `config` says (`None`: every frame
    /// whole).
    fn bare(config: Option<&PerceptionConfig>) -> Self {
        Self {
            perceiver: None,
            tracker: None,
            pool: None,
            runtime: None,
            looking: config.map_or(Looking::WholeFrames, |c| c.looking),
            looked: VecDeque::new(),
            perceived: 0,
            taken: 0,
            perceive_every: config.map_or(1, |c| c.perceive_every.clamp(1, MAX_PERCEIVE_EVERY)),
            held: Vec::new(),
        }
    }

    /// The default tracker, its memory counted in perceived frames: a track unmatched for
    /// longer than the intent runtime remembers it (in frames) ends; with frames skipped, boxes
    /// matched where their motion takes them.
    fn tracker(&self) -> Tracker {
        let config = TrackerConfig::default();
        let max_missed_frames = (config.max_missed_frames / self.perceive_every).max(1);
        Tracker::new(TrackerConfig { max_missed_frames, frames_per_update: self.perceive_every, ..config })
    }

    /// A pipeline whose perception runs on one thread per perceiver, several frames at once
    /// (one perceiver: as [`Pipeline::new`]). Tracking and intent stay in frame order, so the
    /// events are those of one perceiver; throughput rises, a frame's latency does not fall.
    pub fn with_workers(
        checkpoint: &'a LiveCheckpoint,
        mut perceivers: Vec<Perceiver>,
        rule: EngagementConfig,
    ) -> Result<Self, PerceptionError> {
        match perceivers.len() {
            0 => Err(PerceptionError::Image("no perceiver".into())),
            1 => Ok(Self::new(checkpoint, perceivers.remove(0), rule)),
            _ => {
                let bare = Self::bare(Some(perceivers[0].config()));
                Ok(Self {
                    tracker: Some(bare.tracker()),
                    pool: Some(Pool::new(perceivers)?),
                    runtime: Some(IntentRuntime::new(checkpoint, rule)),
                    ..bare
                })
            }
        }
    }

    /// The intent runtime alone, for sources that carry tracked observations (`beckon replay`):
    /// an image without them is an error.
    pub fn recorded(checkpoint: &'a LiveCheckpoint, rule: EngagementConfig) -> Self {
        Self { runtime: Some(IntentRuntime::new(checkpoint, rule)), ..Self::bare(None) }
    }

    /// Perception and tracking only (`beckon extract`): no model, no events, no states.
    pub fn perception_only(perceiver: Perceiver) -> Self {
        let bare = Self::bare(Some(perceiver.config()));
        Self { tracker: Some(bare.tracker()), perceiver: Some(perceiver), ..bare }
    }

    /// Which frames pose sees whole.
    pub fn looking(&self) -> Looking {
        self.looking
    }

    /// Every how many frames one is perceived.
    pub fn perceive_every(&self) -> u32 {
        self.perceive_every
    }

    /// Counts a frame with an image in and says whether it is held (not perceived).
    fn take_frame(&mut self) -> bool {
        let k = self.taken;
        self.taken += 1;
        !k.is_multiple_of(u64::from(self.perceive_every))
    }

    /// Takes the next frame and returns the frames finished by now, in order: the frame itself
    /// with one perceiver (or recorded people), else the oldest in flight once every worker
    /// has one.
    pub fn push(&mut self, submitted: Submitted) -> Result<Vec<Done>, PerceptionError> {
        if self.pool.is_none() || submitted.frame.observations.is_some() {
            // Recorded frames never overtake frames in flight.
            let mut done = self.flush()?;
            done.push(self.finish_one(submitted, None)?);
            return Ok(done);
        }
        let mut done = Vec::new();
        if self.take_frame() {
            if let Some(pool) = self.pool.as_mut() {
                pool.in_flight.push_back(InFlight { submitted, worker: None, order: 0, given: 0 });
            }
            return self.take_due(None);
        }
        // Windows need the frame LAG_FRAMES before finished (with more workers than that,
        // fewer frames are in flight).
        if self.looking != Looking::WholeFrames {
            done = self.take_due(Some(self.perceived))?;
        }
        let (order, regions) = self.next_regions();
        let Some(pool) = self.pool.as_mut() else {
            return Err(PerceptionError::Image(format!("frame {}: no perception workers", submitted.index)));
        };
        let k = pool.next;
        pool.next = (k + 1) % pool.workers.len();
        let mut submitted = submitted;
        let image = std::mem::take(&mut submitted.frame.image);
        let given = regions.boxes();
        if pool.workers[k].0.send((image, regions)).is_err() {
            return Err(PerceptionError::Image(format!("frame {}: perception worker {k} stopped", submitted.index)));
        }
        pool.in_flight.push_back(InFlight { submitted, worker: Some(k), order, given });
        done.extend(self.take_due(None)?);
        Ok(done)
    }

    /// The frames in flight that are due (see [`Pool::oldest_due`]), oldest first.
    fn take_due(&mut self, lagging: Option<u64>) -> Result<Vec<Done>, PerceptionError> {
        let mut done = Vec::new();
        while self.pool.as_ref().is_some_and(|p| p.oldest_due(lagging)) {
            done.push(self.take_oldest()?);
        }
        Ok(done)
    }

    /// Takes the next frame without perceiving it, as a frame between perceived ones: the last
    /// perceived frame's tracked people again, every track's features held, the model stepping
    /// on its clock — for a frame the run is behind for (`run --realtime`), which is then
    /// processed in about a millisecond instead of dropped. A recorded frame (its people known)
    /// is taken as it is. Returns the frames finished by now, in order.
    pub fn push_held(&mut self, submitted: Submitted) -> Result<Vec<Done>, PerceptionError> {
        if submitted.frame.observations.is_some() {
            return self.push(submitted);
        }
        if let Some(pool) = self.pool.as_mut() {
            // Behind the frames in flight, in order.
            pool.in_flight.push_back(InFlight { submitted, worker: None, order: 0, given: 0 });
            return self.take_due(None);
        }
        let step = self.step_held(submitted.index, submitted.time_s);
        Ok(vec![Self::done(submitted, step)])
    }

    /// Waits for every frame in flight and returns them, in order.
    pub fn flush(&mut self) -> Result<Vec<Done>, PerceptionError> {
        let mut done = Vec::new();
        while self.pool.as_ref().is_some_and(|p| !p.in_flight.is_empty()) {
            done.push(self.take_oldest()?);
        }
        Ok(done)
    }

    fn take_oldest(&mut self) -> Result<Done, PerceptionError> {
        let Some(InFlight { mut submitted, worker, order, given }) = self.pool.as_mut().and_then(|p| p.in_flight.pop_front()) else {
            return Err(PerceptionError::Image("no frame in flight".into()));
        };
        let Some(k) = worker else {
            let step = self.step_held(submitted.index, submitted.time_s);
            return Ok(Self::done(submitted, step));
        };
        let received = self.pool.as_ref().and_then(|p| p.workers[k].1.recv().ok());
        let Some((image, perceived)) = received else {
            return Err(PerceptionError::Image(format!("frame {}: perception worker {k} stopped", submitted.index)));
        };
        submitted.frame.image = image;
        let done = self.finish_one(submitted, Some(perceived?))?;
        self.remember(order, &done.step, given);
        Ok(done)
    }

    /// The next frame's place in perception order and where it looks ([`regions_for`]).
    fn next_regions(&mut self) -> (u64, Regions) {
        let order = self.perceived;
        self.perceived += 1;
        let before = order.checked_sub(LAG_FRAMES).and_then(|o| self.looked.iter().find(|(k, _)| *k == o)).map(|(_, l)| l);
        (order, regions_for(self.looking, order, before))
    }

    /// Keeps what the frame perceived `order`-th gave, for the frames after it.
    fn remember(&mut self, order: u64, step: &Step, given: usize) {
        if self.looking == Looking::WholeFrames {
            return;
        }
        // Tracked people only: a detection no track took (a duplicate, a low-score figure that
        // started nothing) is left to the next whole frame.
        let boxes = step.observations.iter().filter(|o| o.track.is_some()).map(|o| o.box_in_image).collect();
        self.looked.push_back((order, Looked { boxes, windows: step.pose_windows, given }));
        while self.looked.len() as u64 > LAG_FRAMES {
            self.looked.pop_front();
        }
    }

    /// Tracking and intent for a frame perceived by a worker (`perceived`), else the whole step.
    fn finish_one(
        &mut self,
        mut s: Submitted,
        perceived: Option<(Vec<beckon_perception::PersonPerception>, beckon_perception::StageMs)>,
    ) -> Result<Done, PerceptionError> {
        let (index, time_s) = (s.index, s.time_s);
        let step = match (s.frame.observations.take(), perceived) {
            (Some(observed), _) => self.step_observed(observed, [s.frame.image.width(), s.frame.image.height()], index, time_s),
            (None, Some((persons, ms))) => self.track_and_score(&s.frame.image, persons, ms, index, time_s)?,
            (None, None) => self.step(&s.frame.image, index, time_s)?,
        };
        Ok(Self::done(s, step))
    }

    /// A finished frame, with its read time and latency.
    fn done(s: Submitted, mut step: Step) -> Done {
        step.times.decode_ms = s.decode_ms;
        step.times.latency_ms = s.read_at.elapsed().as_secs_f64() * 1e3;
        Done { image: s.frame.image, index: s.index, time_s: s.time_s, step }
    }

    /// One frame (`index` from 0, `time_s` from the start of the source).
    pub fn step(&mut self, image: &RgbImage, index: u64, time_s: f64) -> Result<Step, PerceptionError> {
        if self.perceiver.is_none() {
            if self.pool.is_some() {
                // The workers have the perceivers: through them, waiting for this frame.
                let frame = SourceFrame { index: index as usize, time_s, image: image.clone(), observations: None };
                let mut done = self.push(Submitted { frame, index, time_s, decode_ms: 0.0, read_at: Instant::now() })?;
                done.extend(self.flush()?);
                return done.pop().map(|d| d.step).ok_or_else(|| PerceptionError::Image(format!("frame {index}: not perceived")));
            }
            return Err(PerceptionError::Image(format!("frame {index}: an image without recorded people, and no perception models")));
        }
        if self.take_frame() {
            return Ok(self.step_held(index, time_s));
        }
        let (order, regions) = self.next_regions();
        let given = regions.boxes();
        let perceiver = self.perceiver.as_mut().ok_or_else(|| PerceptionError::Image(format!("frame {index}: no perception models")))?;
        let (persons, ms) = perceiver.perceive_in(image, &regions)?;
        let step = self.track_and_score(image, persons, ms, index, time_s)?;
        self.remember(order, &step, given);
        Ok(step)
    }

    fn track_and_score(
        &mut self,
        image: &RgbImage,
        persons: Vec<beckon_perception::PersonPerception>,
        ms: beckon_perception::StageMs,
        index: u64,
        time_s: f64,
    ) -> Result<Step, PerceptionError> {
        let Some(tracker) = self.tracker.as_mut() else {
            return Err(PerceptionError::Image(format!("frame {index}: an image without recorded people, and no tracker")));
        };
        let t = Instant::now();
        let mut observations: Vec<Observation> = persons.iter().map(|p| p.observation()).collect();
        assign_tracks(tracker, &mut observations);
        let tracking_ms = t.elapsed().as_secs_f64() * 1e3;
        let mut step = self.intent(observations, [image.width(), image.height()], index, time_s);
        step.times.pose_ms = ms.pose_ms;
        step.times.face_emotion_ms = ms.face_emotion_ms;
        step.times.tracking_ms = tracking_ms;
        step.pose_windows = ms.pose_windows;
        // Kept for the frames between perceived ones (`--perceive-every`, or a frame the run
        // is behind for: [`Pipeline::push_held`]).
        self.held = step.observations.iter().filter(|o| o.track.is_some()).cloned().collect();
        Ok(step)
    }

    /// A frame between perceived ones: the last perceived frame's tracked people again, and
    /// every track's features held ([`IntentRuntime::repeat`]); the tracker is not stepped.
    fn step_held(&mut self, index: u64, time_s: f64) -> Step {
        let observations = self.held.clone();
        let mut step = self.scored(observations, |r, o| r.repeat(index, time_s, o));
        step.held = true;
        step
    }

    /// One frame whose people are already perceived and tracked (a recorded session), in an
    /// image of `image_size` (width, height): from here on it is the live code.
    pub fn step_observed(&mut self, observations: Vec<Observation>, image_size: [u32; 2], index: u64, time_s: f64) -> Step {
        self.intent(observations, image_size, index, time_s)
    }

    fn intent(&mut self, observations: Vec<Observation>, image_size: [u32; 2], index: u64, time_s: f64) -> Step {
        self.scored(observations, |r, o| r.step(index, time_s, o, Some(image_size)))
    }

    /// A step of `observations` scored by `score` on the intent runtime (none: no events or
    /// states), timed as the intent stage.
    fn scored(
        &mut self,
        observations: Vec<Observation>,
        score: impl FnOnce(&mut IntentRuntime<'a>, &[Observation]) -> (Vec<Event>, Vec<TrackState>),
    ) -> Step {
        let t = Instant::now();
        let (events, states) = self.runtime.as_mut().map_or_else(|| (Vec::new(), Vec::new()), |r| score(r, &observations));
        let model_steps = self.runtime.as_ref().map_or(0, IntentRuntime::last_steps);
        let intent_ms = t.elapsed().as_secs_f64() * 1e3;
        Step {
            observations,
            events,
            states,
            times: StepTimes { intent_ms, ..StepTimes::default() },
            pose_windows: 0,
            held: false,
            model_steps,
        }
    }

    /// The source ended (or failed) after frame `index`: engaged tracks disengage.
    pub fn finish(&mut self, index: u64, time_s: f64) -> Vec<Event> {
        self.runtime.as_mut().map_or_else(Vec::new, |r| r.finish(index, time_s))
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)] // a test fails loudly on purpose
    use super::*;
    use beckon_core::KEYPOINTS;

    fn person(track: u32, x: f32) -> Observation {
        Observation {
            track: Some(track),
            box_in_image: [x, 50.0, x + 100.0, 400.0],
            score: None,
            keypoints_in_image: [[x + 50.0, 200.0, 0.9]; KEYPOINTS],
            emotion: None,
            label: None,
        }
    }

    /// Frame `index` as the loop submits it: recorded people, or none to be held.
    fn submitted(index: u64, people: Option<Vec<Observation>>) -> Submitted {
        let time_s = index as f64 * 0.1;
        let frame = SourceFrame { index: index as usize, time_s, image: RgbImage::new(640, 480), observations: people };
        Submitted { frame, index, time_s, decode_ms: 0.0, read_at: Instant::now() }
    }

    #[test]
    fn recorded_frames_come_back_in_the_order_pushed_each_with_its_own_people() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/default.bkn");
        let checkpoint = beckon_intent::load(&path).unwrap();
        let mut pipeline = Pipeline::recorded(&checkpoint, checkpoint.header.engagement_rule(None));
        let people = |k: u64| -> Vec<Observation> {
            (0..=k % 3).map(|t| person(t as u32 + 1, 100.0 + 10.0 * k as f32 + 200.0 * t as f32)).collect()
        };
        let mut done = Vec::new();
        for k in 0..6u64 {
            // A recorded frame the run is behind for is taken as it is (its people are known).
            let d =
                if k % 2 == 1 { pipeline.push_held(submitted(k, Some(people(k)))) } else { pipeline.push(submitted(k, Some(people(k)))) };
            let d = d.unwrap();
            assert_eq!(d.len(), 1, "with no workers a frame is finished as it is pushed");
            done.extend(d);
        }
        done.extend(pipeline.flush().unwrap());
        assert_eq!(done.iter().map(|d| d.index).collect::<Vec<_>>(), [0, 1, 2, 3, 4, 5], "in the order pushed");
        assert!(done.iter().all(|d| !d.step.held), "recorded frames are never held");
        for d in &done {
            let boxes: Vec<_> = d.step.observations.iter().map(|o| (o.track, o.box_in_image)).collect();
            let want: Vec<_> = people(d.index).iter().map(|o| (o.track, o.box_in_image)).collect();
            assert_eq!(boxes, want, "frame {}: its own people", d.index);
            // Every track has a state (the model steps on every frame).
            let mut tracks: Vec<u32> = d.step.states.iter().map(|s| s.track).collect();
            tracks.sort_unstable();
            assert_eq!(tracks, (1..=d.index as u32 % 3 + 1).collect::<Vec<_>>(), "frame {}", d.index);
            // Times and indices are the loop's, not recomputed.
            assert!((d.time_s - d.index as f64 * 0.1).abs() < 1e-12);
        }
        // A frame of pixels alone has no tracker here: an error naming the frame, not a guess.
        let e = pipeline.push(submitted(6, None)).unwrap_err().to_string();
        assert!(e.contains("frame 6"), "{e}");
    }
}
