//! The live view (`beckon run --serve`, `beckon replay --serve`): a [`Sink`] of the one frame
//! loop that serves one page, the annotated frame as JPEG and the run's state as JSON over a
//! WebSocket.
//!
//! Serving never slows the pipeline: the frame loop only serialises a small JSON message per
//! frame and, while someone watches, offers a copy of the frame at most [`MAX_VIEW_FPS`] times a
//! second. Drawing and JPEG encoding happen on an encoder thread of their own, HTTP and
//! WebSockets on a current-thread tokio runtime of its own. Every client reads from bounded
//! broadcast queues: a slow or stalled client misses the oldest messages (frames first), and
//! nothing it does reaches the loop.
//!
//! ## Messages on `/ws`
//! Text messages are JSON objects with a `type`:
//! - `hello` (first, once): `source`, `rule` (`tau`, `release_tau`, `engage_s`, `window_s`, `release_s`),
//!   `history_s` (how far back the `frame` messages that follow reach);
//! - `frame` (one per processed frame, the last [`HISTORY_S`] seconds replayed on connect):
//!   `frame`, `time_s`, `tracks` (as `--frames` writes them: `track`, `probability`, `engaged`,
//!   `box`), `events` (as `--events` writes them), `fps` (the pipeline's, over the last 30
//!   frames), `times` (per-stage milliseconds: `decode_ms`, `pose_ms`, `face_emotion_ms`,
//!   `tracking_ms`, `intent_ms`, `latency_ms`, `total_ms`);
//! - `end` (last): `events` (the tracks still engaged at the end disengage) and `summary` (as
//!   `--summary` writes it); the server then closes the socket.
//!
//! Binary messages are JPEG images of the annotated frame (the overlay of `--out-video`).
//!
//! ## Who may read it
//! People's images leave the process here, so every request is checked before anything is
//! served (see [`access`]): the run's token (`?token=`, random per run unless given), a `Host`
//! header naming the bound address, `localhost` or a name the operator allowed (DNS rebinding
//! sends a foreign name), and, for the WebSocket, an `Origin` that is the served page's own (a
//! browser always sends one, so another site's page cannot open the socket). A refused request
//! gets 403 and nothing else.

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use axum::body::Bytes;
use axum::extract::ws::{Message, Utf8Bytes, WebSocket, WebSocketUpgrade};
use axum::extract::State;
use axum::http::{HeaderMap, StatusCode, Uri};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::get;
use axum::Router;
use beckon_core::Observation;
use beckon_runtime::overlay::annotated_jpeg;
use beckon_runtime::{EngagementConfig, Event, LoopFrame, RunSummary, Sink, SinkError, Step, StepTimes, StopRequest, TrackState};
use image::RgbImage;
use serde::Serialize;
use tokio::sync::broadcast;

pub mod access;
pub mod label;
pub mod limits;

pub use access::{Access, AccessError};
pub use limits::Limits;

/// The page, shipped inside the binary: no CDN, no build step.
const PAGE: &str = include_str!("page.html");

/// Frames per second the view is sent at most: enough to watch, cheap to encode.
pub const MAX_VIEW_FPS: f64 = 15.0;

/// Seconds of `frame` messages a client gets on connecting (the page's chart span).
pub const HISTORY_S: f64 = 30.0;

/// JPEG quality of the view's frames.
const JPEG_QUALITY: u8 = 80;

/// Queue lengths per client: frames are big and only the newest matters; states are small and
/// a client should not lose them to a short stall (30 s at 30 fps).
const FRAME_QUEUE: usize = 2;
const STATE_QUEUE: usize = 1024;

/// How long the end of a run waits for clients to take the `end` message before closing.
const END_GRACE: Duration = Duration::from_secs(2);

/// The server could not start.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// Binding the address failed.
    #[error("--serve {addr}: {source}")]
    Bind {
        /// The address asked for.
        addr: SocketAddr,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A thread or the runtime could not start.
    #[error("--serve: {0}")]
    Start(#[source] std::io::Error),
}

/// What the live view shows besides the frames.
#[derive(Debug, Clone)]
pub struct ServeConfig {
    /// Where to listen (port 0: any free port; see [`LiveView::local_addr`]).
    pub addr: SocketAddr,
    /// The source's name, shown on the page.
    pub source: String,
    /// The engagement rule in use (its tau is drawn on the chart and the bars).
    pub rule: EngagementConfig,
    /// Who may read the view.
    pub access: Access,
    /// Blur every face before a frame is drawn on and encoded (`--blur-faces`).
    pub blur_faces: bool,
    /// How many connections it holds, and how long an unanswered one may stay.
    pub limits: Limits,
}

#[derive(Serialize)]
struct Hello<'a> {
    #[serde(rename = "type")]
    kind: &'static str,
    source: &'a str,
    rule: &'a EngagementConfig,
    history_s: f64,
}

#[derive(Serialize)]
struct Times<'a> {
    #[serde(flatten)]
    stages: &'a StepTimes,
    total_ms: f64,
}

#[derive(Serialize)]
struct FrameMessage<'a> {
    #[serde(rename = "type")]
    kind: &'static str,
    frame: u64,
    time_s: f64,
    tracks: &'a [TrackState],
    events: &'a [Event],
    fps: Option<f64>,
    times: Times<'a>,
}

#[derive(Serialize)]
struct EndMessage<'a> {
    #[serde(rename = "type")]
    kind: &'static str,
    events: &'a [Event],
    summary: &'a RunSummary,
}

/// A frame waiting for the encoder (the newest replaces an older one not yet taken).
struct Pending {
    image: RgbImage,
    observations: Vec<Observation>,
    states: Vec<TrackState>,
}

#[derive(Default)]
struct Slot {
    pending: Option<Pending>,
    closed: bool,
}

struct Shared {
    /// Checked on every request; its allowed hosts name the bound port.
    access: access::Checker,
    clients: AtomicUsize,
    hello: Utf8Bytes,
    tau: f32,
    blur_faces: bool,
    slot: Mutex<Slot>,
    wake: Condvar,
    frames: broadcast::Sender<Bytes>,
    states: broadcast::Sender<Utf8Bytes>,
    history: Mutex<History>,
}

/// What a client that connects late is sent first.
#[derive(Default)]
struct History {
    /// The last [`HISTORY_S`] seconds (source time) of `frame` messages.
    frames: VecDeque<(f64, Utf8Bytes)>,
    /// The `end` message, once the run has ended.
    end: Option<Utf8Bytes>,
}

/// A listener on `addr` (port 0: any free one), non-blocking for tokio, and the address it got.
fn bind(addr: SocketAddr) -> Result<(std::net::TcpListener, SocketAddr), ServeError> {
    let listener = std::net::TcpListener::bind(addr).map_err(|source| ServeError::Bind { addr, source })?;
    let bound = listener.local_addr().map_err(ServeError::Start)?;
    listener.set_nonblocking(true).map_err(ServeError::Start)?;
    Ok((listener, bound))
}

/// Serves `app` on `listener` under `limits` from a thread (`name`) with a current-thread tokio
/// runtime of its own, until the sender returned is used (or dropped).
fn serve_on(
    listener: std::net::TcpListener,
    app: Router,
    access: access::Checker,
    limits: Limits,
    name: &str,
) -> Result<(tokio::sync::oneshot::Sender<()>, JoinHandle<()>), ServeError> {
    let runtime = tokio::runtime::Builder::new_current_thread().enable_io().enable_time().build().map_err(ServeError::Start)?;
    let (shutdown, stopped) = tokio::sync::oneshot::channel::<()>();
    let server = std::thread::Builder::new()
        .name(name.into())
        .spawn(move || {
            runtime.block_on(async move {
                let Ok(listener) = tokio::net::TcpListener::from_std(listener) else { return };
                let listener = limits::CappedListener::new(listener, limits);
                let access = Arc::new(access);
                let app = app.layer(axum::middleware::from_fn(move |request: axum::extract::Request, next: axum::middleware::Next| {
                    checked(Arc::clone(&access), request, next)
                }));
                let app = app.into_make_service_with_connect_info::<limits::Connection>();
                let serving = axum::serve(listener, app).with_graceful_shutdown(async {
                    let _ = stopped.await;
                });
                let _ = serving.await;
            });
            // Dropping the runtime cancels what is left (a socket still open after the grace).
        })
        .map_err(ServeError::Start)?;
    Ok((shutdown, server))
}

/// Every request passes the access check before a route sees it or its body is read: the page
/// (`/`) by its token and Host, everything else (the WebSocket, the label page's API) by token,
/// Host, Origin and `Sec-Fetch-Site` too. A refused request is answered 403 and its connection
/// closed, so it holds no place under the connection bound; one that passes makes its connection
/// trusted (see [`limits`]). The handlers keep their own checks as a second line (a route
/// added without thought still refuses), at the cost of one header comparison.
async fn checked(access: Arc<access::Checker>, request: axum::extract::Request, next: axum::middleware::Next) -> Response {
    let passed = if request.uri().path() == "/" {
        access.page(request.uri(), request.headers())
    } else {
        access.socket(request.uri(), request.headers())
    };
    if passed.is_err() {
        let mut refused = StatusCode::FORBIDDEN.into_response();
        refused.headers_mut().insert(axum::http::header::CONNECTION, axum::http::HeaderValue::from_static("close"));
        return refused;
    }
    if let Some(axum::extract::ConnectInfo(connection)) = request.extensions().get::<axum::extract::ConnectInfo<limits::Connection>>() {
        connection.trust();
    }
    next.run(request).await
}

/// A lock that a panicked holder did not leave unusable (the data are plain values).
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// Counts a connected client while it lives.
struct ClientGuard(Arc<Shared>);

impl ClientGuard {
    fn new(shared: Arc<Shared>) -> Self {
        shared.clients.fetch_add(1, Ordering::SeqCst);
        Self(shared)
    }
}

impl Drop for ClientGuard {
    fn drop(&mut self) {
        self.0.clients.fetch_sub(1, Ordering::SeqCst);
    }
}

/// The running server; as a [`Sink`] it takes the loop's frames. Finishing it (or dropping it)
/// sends `end`, gives clients [`END_GRACE`] to take it, and stops the server and its threads.
pub struct LiveView {
    shared: Arc<Shared>,
    addr: SocketAddr,
    shutdown: Option<tokio::sync::oneshot::Sender<()>>,
    server: Option<JoinHandle<()>>,
    encoder: Option<JoinHandle<()>>,
    /// Wall times of the last frames, for the pipeline's fps.
    recent: VecDeque<Instant>,
    last_offer: Option<Instant>,
}

impl std::fmt::Debug for LiveView {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveView").field("addr", &self.addr).finish_non_exhaustive()
    }
}

impl LiveView {
    /// Binds `config.addr` and starts serving (the page at `/`, the WebSocket at `/ws`).
    pub fn start(config: &ServeConfig) -> Result<Self, ServeError> {
        let (listener, addr) = bind(config.addr)?;
        let hello = Hello { kind: "hello", source: &config.source, rule: &config.rule, history_s: HISTORY_S };
        let hello = serde_json::to_string(&hello).map_err(|e| ServeError::Start(e.into()))?;
        let shared = Arc::new(Shared {
            access: config.access.checker(addr),
            clients: AtomicUsize::new(0),
            hello: Utf8Bytes::from(hello),
            tau: config.rule.tau,
            blur_faces: config.blur_faces,
            slot: Mutex::new(Slot::default()),
            wake: Condvar::new(),
            frames: broadcast::channel(FRAME_QUEUE).0,
            states: broadcast::channel(STATE_QUEUE).0,
            history: Mutex::new(History::default()),
        });
        let app = Router::new().route("/", get(page)).route("/ws", get(upgrade)).with_state(Arc::clone(&shared));
        let (shutdown, server) = serve_on(listener, app, shared.access.clone(), config.limits, "beckon-serve")?;
        let for_encoder = Arc::clone(&shared);
        let encoder = std::thread::Builder::new().name("beckon-view-jpeg".into()).spawn(move || encode_frames(&for_encoder));
        let encoder = match encoder {
            Ok(e) => e,
            Err(e) => {
                let _ = shutdown.send(());
                let _ = server.join();
                return Err(ServeError::Start(e));
            }
        };
        Ok(Self {
            shared,
            addr,
            shutdown: Some(shutdown),
            server: Some(server),
            encoder: Some(encoder),
            recent: VecDeque::new(),
            last_offer: None,
        })
    }

    /// The address listened on (with the port chosen when 0 was asked for).
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// The URL an operator opens: the bound address (or `host` when given, e.g. a name the
    /// operator allowed) and the token.
    pub fn url(&self, host: Option<&str>) -> String {
        self.shared.access.url(host)
    }

    /// The URLs to open from other machines (each address of a wildcard bind), empty for a
    /// loopback view.
    pub fn urls_beyond(&self) -> Vec<String> {
        self.shared.access.urls_beyond()
    }

    /// Clients connected now.
    pub fn clients(&self) -> usize {
        self.shared.clients.load(Ordering::SeqCst)
    }

    /// Blocks until a client connects (true) or `stop` is set (false).
    pub fn wait_for_viewer(&self, stop: Option<StopRequest>) -> bool {
        loop {
            if self.clients() > 0 {
                return true;
            }
            if stop.is_some_and(|s| s.load(Ordering::SeqCst) != 0) {
                return false;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn publish(&self, time_s: f64, text: String) {
        let text = Utf8Bytes::from(text);
        {
            let mut history = lock(&self.shared.history);
            history.frames.push_back((time_s, text.clone()));
            while history.frames.front().is_some_and(|(t, _)| *t < time_s - HISTORY_S) {
                history.frames.pop_front();
            }
        }
        // No receiver is fine: nobody is watching.
        let _ = self.shared.states.send(text);
    }

    /// Ends the view once: `end` to every client, a short grace, then the server stops.
    fn close(&mut self, end: Option<String>) {
        let Some(shutdown) = self.shutdown.take() else { return };
        if let Some(end) = end {
            let end = Utf8Bytes::from(end);
            lock(&self.shared.history).end = Some(end.clone());
            let _ = self.shared.states.send(end);
            let deadline = Instant::now() + END_GRACE;
            while self.clients() > 0 && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(10));
            }
        }
        lock(&self.shared.slot).closed = true;
        self.shared.wake.notify_all();
        let _ = shutdown.send(());
        for thread in [self.encoder.take(), self.server.take()].into_iter().flatten() {
            let _ = thread.join();
        }
    }
}

impl Drop for LiveView {
    fn drop(&mut self) {
        self.close(None);
    }
}

impl Sink for LiveView {
    fn frame(&mut self, frame: &LoopFrame<'_>, step: &Step) -> Result<(), SinkError> {
        let now = Instant::now();
        self.recent.push_back(now);
        if self.recent.len() > 30 {
            self.recent.pop_front();
        }
        let fps = match (self.recent.front(), self.recent.len()) {
            (Some(first), n) if n > 1 => Some((n - 1) as f64 / now.duration_since(*first).as_secs_f64().max(1e-9)),
            _ => None,
        };
        let message = FrameMessage {
            kind: "frame",
            frame: frame.index,
            time_s: frame.time_s,
            tracks: &step.states,
            events: &step.events,
            fps,
            times: Times { stages: &step.times, total_ms: step.times.total_ms() },
        };
        self.publish(frame.time_s, json(&message)?);
        // Pixels only while someone watches, and no more often than the view is sent.
        let due = self.last_offer.is_none_or(|t| now.duration_since(t).as_secs_f64() >= 1.0 / MAX_VIEW_FPS);
        if self.clients() > 0 && due {
            self.last_offer = Some(now);
            let mut slot = lock(&self.shared.slot);
            slot.pending =
                Some(Pending { image: frame.image.clone(), observations: step.observations.clone(), states: step.states.clone() });
            drop(slot);
            self.shared.wake.notify_one();
        }
        Ok(())
    }

    fn finish(&mut self, final_events: &[Event], summary: &RunSummary) -> Result<(), SinkError> {
        let end = EndMessage { kind: "end", events: final_events, summary };
        self.close(Some(json(&end)?));
        Ok(())
    }
}

fn json(message: &impl Serialize) -> Result<String, SinkError> {
    serde_json::to_string(message).map_err(|e| SinkError::Io { path: "--serve".into(), source: e.into() })
}

/// The encoder thread: draws and encodes the newest pending frame, until closed.
fn encode_frames(shared: &Shared) {
    loop {
        let pending = {
            let mut slot = lock(&shared.slot);
            while slot.pending.is_none() && !slot.closed {
                slot = shared.wake.wait(slot).unwrap_or_else(PoisonError::into_inner);
            }
            match slot.pending.take() {
                Some(p) if !slot.closed => p,
                _ => return,
            }
        };
        let Pending { mut image, observations, states } = pending;
        if let Some(jpeg) = annotated_jpeg(&mut image, &observations, &states, shared.tau, shared.blur_faces, JPEG_QUALITY) {
            let _ = shared.frames.send(Bytes::from(jpeg));
        }
    }
}

async fn page(State(shared): State<Arc<Shared>>, uri: Uri, headers: HeaderMap) -> Response {
    match shared.access.page(&uri, &headers) {
        Ok(()) => Html(PAGE).into_response(),
        Err(_) => StatusCode::FORBIDDEN.into_response(),
    }
}

async fn upgrade(ws: WebSocketUpgrade, State(shared): State<Arc<Shared>>, uri: Uri, headers: HeaderMap) -> Response {
    match shared.access.socket(&uri, &headers) {
        Ok(()) => ws.on_upgrade(move |socket| client(socket, shared)).into_response(),
        Err(_) => StatusCode::FORBIDDEN.into_response(),
    }
}

/// One client: `hello`, the recent history, then live messages until `end` or it leaves.
async fn client(mut ws: WebSocket, shared: Arc<Shared>) {
    let _counted = ClientGuard::new(Arc::clone(&shared));
    // Subscribed before the history is read, so nothing falls between (a repeat is possible:
    // the page ignores a frame it has).
    let mut states = shared.states.subscribe();
    let mut frames = shared.frames.subscribe();
    let (backlog, ended) = {
        let history = lock(&shared.history);
        (history.frames.iter().map(|(_, m)| m.clone()).collect::<Vec<_>>(), history.end.clone())
    };
    if ws.send(Message::Text(shared.hello.clone())).await.is_err() {
        return;
    }
    for m in backlog {
        if ws.send(Message::Text(m)).await.is_err() {
            return;
        }
    }
    if let Some(end) = ended {
        let _ = ws.send(Message::Text(end)).await;
        let _ = ws.send(Message::Close(None)).await;
        return;
    }
    loop {
        tokio::select! {
            state = states.recv() => match state {
                Ok(text) => {
                    let end = text.as_str().starts_with(r#"{"type":"end""#);
                    if ws.send(Message::Text(text)).await.is_err() {
                        return;
                    }
                    if end {
                        let _ = ws.send(Message::Close(None)).await;
                        return;
                    }
                }
                Err(broadcast::error::RecvError::Lagged(_)) => continue,
                Err(broadcast::error::RecvError::Closed) => return,
            },
            jpeg = frames.recv() => match jpeg {
                Ok(bytes) => {
                    if ws.send(Message::Binary(bytes)).await.is_err() {
                        return;
                    }
                }
                Err(broadcast::error::RecvError::Lagged(_)) => continue,
                Err(broadcast::error::RecvError::Closed) => return,
            },
            incoming = ws.recv() => match incoming {
                Some(Ok(Message::Close(_))) | Some(Err(_)) | None => return,
                Some(Ok(_)) => {}
            },
        }
    }
}
