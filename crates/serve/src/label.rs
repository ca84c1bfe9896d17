//! The labelling page (`beckon label`): a Beckon dataset's sessions in the browser, each track's
//! labels set from the frames, saved back into the dataset.
//!
//! Served like the live view and behind the same doors ([`crate::access`]): the run's token on
//! every request, a Host naming this server, and an Origin that is the page's own on every
//! request a browser sends one with (saves included, so another site's page cannot post
//! labels). Recorded frames (`run --record-video`) are decoded on a thread of their own (a far
//! frame reached by seeking, [`beckon_sources::VideoSource::seek_frame`]), kept in memory as JPEG
//! for the session open (blurred first with `--blur-faces`) and never written anywhere.
//!
//! ## Endpoints (all take `token=`)
//! - `GET /`: the page;
//! - `GET /api/sessions`: `[{"id","frames","video","tracks","labelled_tracks","intent_tracks"}]`;
//! - `GET /api/session?id=ID`: `{"id","frames","image_size","fps","video","version","model",
//!   "persons":[[{"track","box","label","suggested","probability"}] per frame]}` — `suggested`
//!   with `--suggest`, `probability` with `--model`, else `null`;
//! - `GET /api/frame?id=ID&frame=N`: frame N of the session's video as JPEG (404 without one);
//! - `POST /api/save?id=ID` with `{"version","marks":[{"frame","track","label"}]}`: the labels
//!   saved ([`beckon_dataset::labels::save_labels`]), answered `{"version","backup","changed"}`;
//!   409 with `{"error"}` when the session was saved by someone else since `version`.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::Duration;

use axum::body::Bytes;
use axum::extract::State;
use axum::http::{header, HeaderMap, StatusCode, Uri};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::{get, post};
use axum::Router;
use beckon_dataset::labels::{read_versioned, save_labels, LabelError, LabelMark};
use beckon_dataset::suggest::{suggest_labels, SuggestConfig};
use beckon_dataset::{native, Session};
use serde::Serialize;

use crate::{access, lock, Access, Limits, ServeError};

/// The page, shipped inside the binary.
const PAGE: &str = include_str!("label.html");

/// JPEG quality of the served frames.
const JPEG_QUALITY: u8 = 85;

/// Frames decoded ahead of the one asked for, so playing does not wait on the decoder.
const READ_AHEAD: usize = 30;

/// JPEG bytes held in memory at most (about 700 frames of 640 x 480); those furthest behind
/// the one asked for go first.
pub const MAX_HELD_BYTES: usize = 48 << 20;

/// A frame asked for further ahead than this, or behind the decoder, is reached by seeking
/// (to the key frame before it) rather than by decoding every frame on the way: a jump costs
/// at most a key frame interval of decoding wherever it lands. Frames decoded on the way to
/// one further on are not encoded or kept.
const SEEK_AHEAD: usize = 2 * READ_AHEAD;

/// Frames behind the one asked for that are kept when decoded (stepping back a little is free).
const KEEP_BEHIND: usize = 60;

/// How long a frame request waits for the decoder.
const FRAME_WAIT: Duration = Duration::from_secs(30);

/// Biggest save request read (a long session's every observation, with room).
const MAX_SAVE_BYTES: usize = 64 << 20;

/// A checkpoint's live probability per session id, then per frame: (track, probability).
pub type SessionProbabilities = BTreeMap<String, Vec<Vec<(u32, f32)>>>;

/// What the labelling page serves.
#[derive(Debug, Clone)]
pub struct LabelConfig {
    /// Where to listen (port 0: any free port).
    pub addr: SocketAddr,
    /// Who may open it.
    pub access: Access,
    /// Connection bounds.
    pub limits: Limits,
    /// The Beckon dataset labelled.
    pub dataset: PathBuf,
    /// Suggested labels shown beside the labels (`--suggest`).
    pub suggest: Option<SuggestConfig>,
    /// Frame rate for sessions that do not state theirs (the suggestion's times).
    pub fps: f64,
    /// Blur faces in every frame before it is encoded.
    pub blur_faces: bool,
    /// A checkpoint's probability per session id, frame and track (`--model`), and its name.
    pub probabilities: Option<(String, SessionProbabilities)>,
}

/// The decoded frames of one session's video.
#[derive(Default)]
struct Frames {
    /// The frame the page asked for last (another session's request gives way to it).
    want: Option<(String, usize)>,
    /// Every frame a request is waiting for, oldest first (one entry a request): the decoder
    /// works towards the newest it can still make progress on, then the others — the page asks
    /// several at once, and a request it is not working for must not wait until it times out.
    pending: Vec<(String, usize)>,
    /// The session they are of.
    id: Option<String>,
    /// The frames held, as JPEG, by index.
    jpegs: BTreeMap<usize, Bytes>,
    /// The index of the frame the decoder gives next.
    next: usize,
    /// The video's frame count, when its timestamps tell it.
    count: Option<usize>,
    /// The decoder has reached the end (from where it last started).
    ended: bool,
    /// The frame the decoder last sought: if it is still not held once the decoder is past it,
    /// it cannot be decoded (a damaged packet), and seeking to it again would loop.
    sought: Option<usize>,
    error: Option<String>,
    closed: bool,
}

/// What the decoder does next for the frame asked for.
#[derive(Debug, PartialEq, Eq)]
enum Step {
    /// Open the session's video (another session, or one read from its start only).
    Open,
    /// Seek to the frame asked for.
    Seek(usize),
    /// Decode the next frame.
    Decode,
    /// Nothing until asked again.
    Wait,
}

impl Frames {
    /// The pending request the decoder works for next and its step: the newest one that is not
    /// waiting (a frame not yet held, or read-ahead of one held).
    fn target(&self, seekable: bool) -> Option<(String, usize, Step)> {
        self.pending.iter().rev().find_map(|(id, n)| match self.step(id, *n, seekable) {
            Step::Wait => None,
            step => Some((id.clone(), *n, step)),
        })
    }

    /// Whether a decoded frame is worth encoding: a pending request of its session wants it or
    /// a frame at most [`KEEP_BEHIND`] after it (frames on the way to one further on are not).
    fn worth_keeping(&self, id: &str, index: usize) -> bool {
        let mut wanted = self.pending.iter().filter(|(i, _)| i == id).map(|(_, n)| *n).peekable();
        wanted.peek().is_none() || wanted.any(|n| n >= index && n <= index + KEEP_BEHIND)
    }

    /// Whether frame `n` was sought and the decoder went past it without it.
    fn unreadable(&self, n: usize) -> bool {
        self.sought == Some(n) && n < self.next && !self.jpegs.contains_key(&n)
    }

    /// The decoder's next step towards frame `n` of session `id`, with read-ahead.
    fn step(&self, id: &str, n: usize, seekable: bool) -> Step {
        if self.id.as_deref() != Some(id) {
            return Step::Open;
        }
        if self.error.is_some() || self.count.is_some_and(|c| n >= c) {
            return Step::Wait;
        }
        if self.jpegs.contains_key(&n) {
            // Read ahead of a frame held, from where the decoder is, if that is near.
            let near = self.next > n && self.next <= n + READ_AHEAD;
            return if near && !self.ended { Step::Decode } else { Step::Wait };
        }
        if self.unreadable(n) {
            return Step::Wait;
        }
        let behind = n < self.next;
        let far = n > self.next + SEEK_AHEAD;
        match (behind, far, seekable) {
            (true, _, true) | (_, true, true) => Step::Seek(n),
            (true, _, false) => Step::Open,
            _ if self.ended => Step::Wait,
            _ => Step::Decode,
        }
    }
}

struct Shared {
    access: access::Checker,
    config: LabelConfig,
    frames: Mutex<Frames>,
    /// Wakes the decoder.
    wake: Condvar,
    /// Wakes frame requests.
    ready: Condvar,
    /// One save at a time: the version check and the write are one step for this server.
    saving: Mutex<()>,
}

/// The running page; dropping it stops the server and the decoder.
pub struct LabelServer {
    shared: Arc<Shared>,
    addr: SocketAddr,
    shutdown: Option<tokio::sync::oneshot::Sender<()>>,
    server: Option<JoinHandle<()>>,
    decoder: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for LabelServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LabelServer").field("addr", &self.addr).finish_non_exhaustive()
    }
}

impl LabelServer {
    /// Binds `config.addr` and serves the page.
    pub fn start(config: LabelConfig) -> Result<Self, ServeError> {
        let (listener, addr) = crate::bind(config.addr)?;
        let limits = config.limits;
        let shared = Arc::new(Shared {
            access: config.access.checker(addr),
            config,
            frames: Mutex::new(Frames::default()),
            wake: Condvar::new(),
            ready: Condvar::new(),
            saving: Mutex::new(()),
        });
        let app = Router::new()
            .route("/", get(page))
            .route("/api/sessions", get(sessions))
            .route("/api/session", get(session))
            .route("/api/frame", get(frame))
            // axum's own 2 MB body limit would refuse a long session's save before `save` sees it.
            .route("/api/save", post(save).layer(axum::extract::DefaultBodyLimit::max(MAX_SAVE_BYTES)))
            .with_state(Arc::clone(&shared));
        let (shutdown, server) = crate::serve_on(listener, app, shared.access.clone(), limits, "beckon-label")?;
        let for_decoder = Arc::clone(&shared);
        let decoder = match std::thread::Builder::new().name("beckon-label-video".into()).spawn(move || decode_frames(&for_decoder)) {
            Ok(d) => d,
            Err(e) => {
                let _ = shutdown.send(());
                let _ = server.join();
                return Err(ServeError::Start(e));
            }
        };
        Ok(Self { shared, addr, shutdown: Some(shutdown), server: Some(server), decoder: Some(decoder) })
    }

    /// The address listened on.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// The URL an operator opens.
    pub fn url(&self, host: Option<&str>) -> String {
        self.shared.access.url(host)
    }

    /// The URLs to open from other machines (a wildcard bind), empty on loopback.
    pub fn urls_beyond(&self) -> Vec<String> {
        self.shared.access.urls_beyond()
    }
}

impl Drop for LabelServer {
    fn drop(&mut self) {
        lock(&self.shared.frames).closed = true;
        self.shared.wake.notify_all();
        self.shared.ready.notify_all();
        if let Some(s) = self.shutdown.take() {
            let _ = s.send(());
        }
        for handle in [self.server.take(), self.decoder.take()].into_iter().flatten() {
            let _ = handle.join();
        }
    }
}

/// The value of `key` in the request's query (no percent-decoding: ids and numbers need none).
fn query<'u>(uri: &'u Uri, key: &str) -> Option<&'u str> {
    uri.query()?.split('&').find_map(|kv| kv.strip_prefix(key)?.strip_prefix('='))
}

fn json_response(status: StatusCode, body: &impl Serialize) -> Response {
    match serde_json::to_vec(body) {
        Ok(bytes) => (status, [(header::CONTENT_TYPE, "application/json")], bytes).into_response(),
        Err(_) => StatusCode::INTERNAL_SERVER_ERROR.into_response(),
    }
}

fn error_response(status: StatusCode, message: impl std::fmt::Display) -> Response {
    json_response(status, &serde_json::json!({ "error": message.to_string() }))
}

/// Runs blocking work (files, the decoder) off the server's one thread.
async fn blocking(f: impl FnOnce() -> Response + Send + 'static) -> Response {
    tokio::task::spawn_blocking(f).await.unwrap_or_else(|_| StatusCode::INTERNAL_SERVER_ERROR.into_response())
}

async fn page(State(shared): State<Arc<Shared>>, uri: Uri, headers: HeaderMap) -> Response {
    match shared.access.page(&uri, &headers) {
        Ok(()) => Html(PAGE).into_response(),
        Err(_) => StatusCode::FORBIDDEN.into_response(),
    }
}

#[derive(Serialize)]
struct SessionLine {
    id: String,
    frames: usize,
    video: bool,
    tracks: usize,
    labelled_tracks: usize,
    intent_tracks: usize,
}

async fn sessions(State(shared): State<Arc<Shared>>, uri: Uri, headers: HeaderMap) -> Response {
    if shared.access.socket(&uri, &headers).is_err() {
        return StatusCode::FORBIDDEN.into_response();
    }
    blocking(move || {
        let dir = &shared.config.dataset;
        let manifest = match native::read_manifest(dir) {
            Ok(m) => m,
            Err(e) => return error_response(StatusCode::INTERNAL_SERVER_ERROR, e),
        };
        let mut lines = Vec::with_capacity(manifest.sessions.len());
        for entry in &manifest.sessions {
            let s = match native::read_session(dir, entry) {
                Ok(s) => s,
                Err(e) => return error_response(StatusCode::INTERNAL_SERVER_ERROR, e),
            };
            let tracks = s.tracks();
            let labelled = tracks.iter().filter(|t| t.observations.iter().all(|(_, o)| o.label.is_some())).count();
            let intent = tracks.iter().filter(|t| t.observations.iter().any(|(_, o)| o.label == Some(true))).count();
            lines.push(SessionLine {
                id: entry.meta.id.clone(),
                frames: entry.frames,
                video: entry.video.is_some(),
                tracks: tracks.len(),
                labelled_tracks: labelled,
                intent_tracks: intent,
            });
        }
        json_response(StatusCode::OK, &lines)
    })
    .await
}

#[derive(Serialize)]
struct PersonView {
    track: Option<u32>,
    #[serde(rename = "box")]
    box_in_image: [f32; 4],
    label: Option<bool>,
    suggested: Option<bool>,
    probability: Option<f32>,
}

#[derive(Serialize)]
struct SessionView<'a> {
    id: &'a str,
    frames: usize,
    image_size: [u32; 2],
    fps: f64,
    video: bool,
    version: String,
    model: Option<&'a str>,
    persons: Vec<Vec<PersonView>>,
}

/// The session as the page draws it.
fn session_view<'a>(config: &'a LabelConfig, id: &'a str, s: &Session, version: String, video: bool) -> SessionView<'a> {
    let fps = s.meta.fps.unwrap_or(config.fps);
    let suggested = config.suggest.as_ref().map(|cfg| suggest_labels(s, fps, cfg));
    let probs = config.probabilities.as_ref().and_then(|(_, p)| p.get(id));
    let persons = s
        .frames
        .iter()
        .enumerate()
        .map(|(f, frame)| {
            frame
                .persons
                .iter()
                .enumerate()
                .map(|(p, o)| PersonView {
                    track: o.track,
                    box_in_image: o.box_in_image,
                    label: o.label,
                    suggested: suggested.as_ref().and_then(|g| g.frames[f].persons[p].label),
                    probability: o
                        .track
                        .and_then(|t| probs.and_then(|pf| pf.get(f)).and_then(|row| row.iter().find(|(k, _)| *k == t)).map(|(_, v)| *v)),
                })
                .collect()
        })
        .collect();
    SessionView {
        id,
        frames: s.frames.len(),
        image_size: s.meta.image_size.unwrap_or([640, 480]),
        fps,
        video,
        version,
        model: config.probabilities.as_ref().map(|(name, _)| name.as_str()),
        persons,
    }
}

async fn session(State(shared): State<Arc<Shared>>, uri: Uri, headers: HeaderMap) -> Response {
    if shared.access.socket(&uri, &headers).is_err() {
        return StatusCode::FORBIDDEN.into_response();
    }
    let Some(id) = query(&uri, "id").map(str::to_owned) else {
        return error_response(StatusCode::BAD_REQUEST, "no session id");
    };
    blocking(move || {
        let dir = &shared.config.dataset;
        let video = beckon_dataset::labels::entry(dir, &id).map(|e| e.video.is_some());
        match (read_versioned(dir, &id), video) {
            (Ok((s, version)), Ok(video)) => json_response(StatusCode::OK, &session_view(&shared.config, &id, &s, version, video)),
            (Err(e @ LabelError::NoSession { .. }), _) | (_, Err(e @ LabelError::NoSession { .. })) => {
                error_response(StatusCode::NOT_FOUND, e)
            }
            (Err(e), _) | (_, Err(e)) => error_response(StatusCode::INTERNAL_SERVER_ERROR, e),
        }
    })
    .await
}

async fn frame(State(shared): State<Arc<Shared>>, uri: Uri, headers: HeaderMap) -> Response {
    if shared.access.socket(&uri, &headers).is_err() {
        return StatusCode::FORBIDDEN.into_response();
    }
    let (Some(id), Some(n)) = (query(&uri, "id").map(str::to_owned), query(&uri, "frame").and_then(|f| f.parse::<usize>().ok())) else {
        return error_response(StatusCode::BAD_REQUEST, "frame needs id= and frame=");
    };
    blocking(move || {
        let mut frames = lock(&shared.frames);
        frames.want = Some((id.clone(), n));
        frames.pending.push((id.clone(), n));
        shared.wake.notify_all();
        let answer = wait_for_frame(&shared, frames, &id, n);
        let mut frames = lock(&shared.frames);
        if let Some(at) = frames.pending.iter().position(|(i, k)| i == &id && *k == n) {
            frames.pending.remove(at);
        }
        answer
    })
    .await
}

/// Waits for frame `n` of session `id` (a pending request of `frames`) and answers it.
fn wait_for_frame(shared: &Shared, mut frames: MutexGuard<'_, Frames>, id: &str, n: usize) -> Response {
    {
        let deadline = std::time::Instant::now() + FRAME_WAIT;
        loop {
            if frames.id.as_deref() == Some(id) {
                if let Some(jpeg) = frames.jpegs.get(&n) {
                    return ([(header::CONTENT_TYPE, "image/jpeg"), (header::CACHE_CONTROL, "no-store")], jpeg.clone()).into_response();
                }
                if let Some(e) = &frames.error {
                    return error_response(StatusCode::NOT_FOUND, e);
                }
                if frames.unreadable(n) {
                    return error_response(StatusCode::NOT_FOUND, format!("frame {n} of session {id} cannot be decoded"));
                }
                if frames.count.is_some_and(|c| n >= c) || (frames.ended && n >= frames.next) {
                    return error_response(StatusCode::NOT_FOUND, format!("session {id} has no video frame {n}"));
                }
            }
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            if left.is_zero() || frames.closed {
                return error_response(StatusCode::SERVICE_UNAVAILABLE, "the video decoder did not answer");
            }
            frames = shared.ready.wait_timeout(frames, left).unwrap_or_else(PoisonError::into_inner).0;
            if frames.want.as_ref().is_some_and(|(w, _)| w != id) {
                return error_response(StatusCode::CONFLICT, "another session was opened");
            }
        }
    }
}

#[derive(serde::Deserialize)]
struct SaveRequest {
    version: String,
    marks: Vec<LabelMark>,
}

async fn save(State(shared): State<Arc<Shared>>, uri: Uri, headers: HeaderMap, body: Bytes) -> Response {
    if shared.access.socket(&uri, &headers).is_err() {
        return StatusCode::FORBIDDEN.into_response();
    }
    let Some(id) = query(&uri, "id").map(str::to_owned) else {
        return error_response(StatusCode::BAD_REQUEST, "no session id");
    };
    if body.len() > MAX_SAVE_BYTES {
        return error_response(StatusCode::PAYLOAD_TOO_LARGE, "save request too large");
    }
    let request: SaveRequest = match serde_json::from_slice(&body) {
        Ok(r) => r,
        Err(e) => return error_response(StatusCode::BAD_REQUEST, format!("save request: {e}")),
    };
    blocking(move || {
        let _one = lock(&shared.saving);
        match save_labels(&shared.config.dataset, &id, &request.version, &request.marks) {
            Ok(saved) => json_response(
                StatusCode::OK,
                &serde_json::json!({
                    "version": saved.version,
                    "backup": saved.backup.as_deref().map(|b| relative(&shared.config.dataset, b)),
                    "changed": saved.changed,
                }),
            ),
            Err(e @ LabelError::Conflict { .. }) => error_response(StatusCode::CONFLICT, e),
            Err(e @ (LabelError::NoObservation { .. } | LabelError::NoSession { .. })) => error_response(StatusCode::BAD_REQUEST, e),
            Err(e) => error_response(StatusCode::INTERNAL_SERVER_ERROR, e),
        }
    })
    .await
}

/// `path` inside the dataset, as the page shows it.
fn relative(dir: &Path, path: &Path) -> String {
    path.strip_prefix(dir).unwrap_or(path).display().to_string()
}

/// The decoder thread: decodes the video of the session asked for, from the frame asked for
/// (seeking to it) and [`READ_AHEAD`] beyond, into JPEGs held in [`Frames`].
fn decode_frames(shared: &Shared) {
    let mut source: Option<(beckon_sources::Source, Option<Session>)> = None;
    loop {
        let (id, step) = {
            let mut f = lock(&shared.frames);
            loop {
                if f.closed {
                    return;
                }
                let seekable = source.as_ref().is_some_and(|(s, _)| matches!(s, beckon_sources::Source::Video(_)));
                if let Some((id, _, step)) = f.target(seekable) {
                    break (id, step);
                }
                // Read ahead of the last frame asked once no request waits.
                if let Some((id, n)) = f.want.clone() {
                    let step = f.step(&id, n, seekable);
                    if step != Step::Wait {
                        break (id, step);
                    }
                }
                f = shared.wake.wait(f).unwrap_or_else(PoisonError::into_inner);
            }
        };
        match step {
            Step::Open => {
                let opened = open_video(&shared.config, &id);
                let mut f = lock(&shared.frames);
                (f.id, f.jpegs, f.next, f.count, f.ended, f.error, f.sought) = (Some(id), BTreeMap::new(), 0, None, false, None, None);
                match opened {
                    Ok((s, session, count)) => {
                        f.count = count;
                        source = Some((s, session));
                    }
                    Err(e) => {
                        source = None;
                        f.error = Some(e);
                    }
                }
            }
            Step::Seek(n) => {
                let Some((src, _)) = source.as_mut() else { continue };
                let sought = src.seek_frame(n);
                let mut f = lock(&shared.frames);
                match sought {
                    Ok(beckon_sources::Seek::At) => (f.next, f.ended, f.sought) = (n, false, Some(n)),
                    Ok(beckon_sources::Seek::PastTheEnd) => (f.next, f.ended) = (n, true),
                    // Not seekable after all: from the start.
                    Ok(beckon_sources::Seek::NotSeekable) => f.id = None,
                    Err(e) => f.error = Some(e.to_string()),
                }
            }
            Step::Decode => {
                let Some((src, session)) = source.as_mut() else { continue };
                let next = src.next_frame();
                let mut f = lock(&shared.frames);
                if f.id.as_deref() != Some(id.as_str()) {
                    continue;
                }
                match next {
                    Ok(Some(frame)) => {
                        // `next` moves past a frame only once it is held (a request waiting for
                        // it must never see the decoder past it without it).
                        let next = frame.index + 1;
                        // On the way to a frame further on: decoded, not encoded or kept.
                        if !f.worth_keeping(&id, frame.index) {
                            f.next = next;
                        } else {
                            let index = frame.index;
                            let blur = shared.config.blur_faces.then_some(session.as_ref()).flatten();
                            drop(f);
                            let encoded = encode(frame, blur);
                            f = lock(&shared.frames);
                            if f.id.as_deref() != Some(id.as_str()) {
                                continue;
                            }
                            if let Some(jpeg) = encoded {
                                f.jpegs.insert(index, jpeg);
                                // Found: if it is dropped from memory later, it is sought again.
                                if f.sought == Some(index) {
                                    f.sought = None;
                                }
                            }
                            f.next = next;
                            forget_far_frames(&mut f);
                        }
                    }
                    Ok(None) => f.ended = true,
                    Err(e) => f.error = Some(e.to_string()),
                }
            }
            Step::Wait => continue,
        }
        shared.ready.notify_all();
    }
}

/// A frame as the page shows it: faces blurred (with the session's observations), as JPEG.
fn encode(mut frame: beckon_sources::SourceFrame, blur: Option<&Session>) -> Option<Bytes> {
    if let Some(session) = blur {
        let persons = session.frames.get(frame.index).map_or(&[][..], |fr| &fr.persons[..]);
        beckon_runtime::overlay::blur_faces(&mut frame.image, persons);
    }
    let mut jpeg = Vec::with_capacity(64 * 1024);
    let encoder = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, JPEG_QUALITY);
    frame.image.write_with_encoder(encoder).ok().map(|()| Bytes::from(jpeg))
}

/// Keeps at most [`MAX_HELD_BYTES`] of JPEGs in memory: drops the frames more than
/// [`KEEP_BEHIND`] before the one wanted first (oldest first), then those furthest after it,
/// then the few just behind it.
fn forget_far_frames(f: &mut Frames) {
    let mut held: usize = f.jpegs.values().map(Bytes::len).sum();
    if held <= MAX_HELD_BYTES {
        return;
    }
    let want = f.want.as_ref().map_or(0, |(_, n)| *n);
    let near = want.saturating_sub(KEEP_BEHIND);
    let far_behind = f.jpegs.range(..near).map(|(&i, _)| i);
    let ahead = f.jpegs.range(want..).rev().map(|(&i, _)| i);
    let just_behind = f.jpegs.range(near..want).map(|(&i, _)| i);
    let order: Vec<usize> = far_behind.chain(ahead).chain(just_behind).collect();
    for i in order {
        if held <= MAX_HELD_BYTES {
            break;
        }
        if let Some(b) = f.jpegs.remove(&i) {
            held -= b.len();
        }
    }
}

/// The video of session `id`, to blur faces its observations, and its frame count when the
/// video's timestamps tell it.
fn open_video(config: &LabelConfig, id: &str) -> Result<(beckon_sources::Source, Option<Session>, Option<usize>), String> {
    let entry = beckon_dataset::labels::entry(&config.dataset, id).map_err(|e| e.to_string())?;
    let Some(video) = &entry.video else { return Err(format!("session {id} was recorded without its video")) };
    let path = native::inside(&config.dataset, video).map_err(|e| e.to_string())?;
    let mut source = beckon_sources::Source::open(&path).map_err(|e| e.to_string())?;
    let count = match &mut source {
        beckon_sources::Source::Video(v) => Some(v.frame_count().map_err(|e| e.to_string())?).filter(|&c| c > 0),
        _ => None,
    };
    let session = if config.blur_faces { Some(native::read_session(&config.dataset, &entry).map_err(|e| e.to_string())?) } else { None };
    Ok((source, session, count))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn held_frames_stay_under_the_byte_bound_keeping_those_near_the_one_asked_for() {
        // 3,000 frames of 70 kB (a 640 x 480 JPEG): 210 MB if all were kept.
        let frame = Bytes::from(vec![0u8; 70_000]);
        let mut f = Frames { want: Some(("s".into(), 2_000)), id: Some("s".into()), ..Frames::default() };
        for i in 0..3_000 {
            f.jpegs.insert(i, frame.clone());
            forget_far_frames(&mut f);
        }
        let held: usize = f.jpegs.values().map(Bytes::len).sum();
        assert!(held <= MAX_HELD_BYTES, "{held} bytes held");
        // The frames around the one asked for are the ones kept.
        assert!((1_990..2_030).all(|n| f.jpegs.contains_key(&n)));
        assert!(!f.jpegs.contains_key(&0) && !f.jpegs.contains_key(&2_999));
    }

    #[test]
    fn a_frame_far_ahead_or_behind_is_sought_one_near_is_decoded_to() {
        let mut f = Frames { id: Some("s".into()), next: 100, count: Some(10_000), ..Frames::default() };
        assert_eq!(f.step("other", 5, true), Step::Open);
        // Just ahead: decode on; far ahead or behind: seek (or, unseekable, decode on / reopen).
        assert_eq!(f.step("s", 100 + SEEK_AHEAD, true), Step::Decode);
        assert_eq!(f.step("s", 101 + SEEK_AHEAD, true), Step::Seek(101 + SEEK_AHEAD));
        assert_eq!(f.step("s", 9_999, false), Step::Decode);
        assert_eq!(f.step("s", 50, true), Step::Seek(50));
        assert_eq!(f.step("s", 50, false), Step::Open);
        // Past the video's end: nothing to do (the request is answered 404).
        assert_eq!(f.step("s", 10_000, true), Step::Wait);
        // A frame held: read ahead of it while the decoder is near, then wait.
        f.jpegs.insert(90, Bytes::from_static(b"jpeg"));
        assert_eq!(f.step("s", 90, true), Step::Decode);
        f.next = 90 + READ_AHEAD + 1;
        assert_eq!(f.step("s", 90, true), Step::Wait);
        // Sought, and the decoder went past it without it (a damaged frame): not sought again.
        f.sought = Some(50);
        assert_eq!(f.step("s", 50, true), Step::Wait);
        assert!(f.unreadable(50) && !f.unreadable(90));
    }
}
