//! Bounds on what the live view holds for the connections it is offered: at most
//! `max_connections` at once, and a connection must have carried a request that passed the
//! access check (token, Host, Origin: it is then *trusted*) within `first_response_within` of
//! being accepted, or it is closed — a client that opens sockets and sends nothing, a header a
//! byte at a time, or requests without the token, cannot pile them up (hyper reads headers
//! without a deadline unless given a timer; axum gives it none). When every place is taken, a
//! new connection takes the place of the oldest one not yet trusted (closed for it), so a local
//! process holding and reopening connections cannot keep the operator out: the operator's
//! browser sends its request with the token as it connects and, trusted, is never the one closed.
//! Every request is checked before its body is read or a route answers, and a refused one is
//! answered 403 and its connection closed (`serve_on`), so no answer without the token — a 404, a
//! 400 — can make a connection trusted or hold a place.

use std::collections::VecDeque;
use std::future::Future;
use std::io;
use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll, Waker};
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{OwnedSemaphorePermit, Semaphore};

/// The live view's connection bounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Connections held at once; one more is closed as it is accepted.
    pub max_connections: usize,
    /// A connection the server has not answered within this is closed.
    pub first_response_within: Duration,
}

impl Default for Limits {
    /// 64 connections (a viewer holds two: the page and its WebSocket), 10 s to a first answer.
    fn default() -> Self {
        Self { max_connections: 64, first_response_within: Duration::from_secs(10) }
    }
}

/// How long a new connection waits for the place of the connection closed for it.
const EVICTION_WAIT: Duration = Duration::from_millis(200);

/// A connection's state that the listener shares with it: whether a request on it passed the
/// access check, whether it was closed to make room, and the task to wake when it is.
#[derive(Default)]
struct Shared {
    trusted: AtomicBool,
    evicted: AtomicBool,
    waker: Mutex<Option<Waker>>,
}

impl Shared {
    fn evict(&self) {
        self.evicted.store(true, Ordering::SeqCst);
        if let Some(w) = self.waker.lock().unwrap_or_else(std::sync::PoisonError::into_inner).take() {
            w.wake();
        }
    }
}

/// A listener that holds at most `limits.max_connections` connections.
pub(crate) struct CappedListener {
    inner: TcpListener,
    permits: Arc<Semaphore>,
    limits: Limits,
    /// The connections not yet trusted, oldest first (trusted or closed ones are pruned).
    untrusted: VecDeque<Arc<Shared>>,
}

impl CappedListener {
    pub(crate) fn new(inner: TcpListener, limits: Limits) -> Self {
        Self { inner, permits: Arc::new(Semaphore::new(limits.max_connections)), limits, untrusted: VecDeque::new() }
    }

    /// Closes the oldest connection not yet trusted; whether there was one.
    fn evict_oldest_untrusted(&mut self) -> bool {
        // Pruned: trusted, evicted, or gone (only this queue still holds it).
        self.untrusted.retain(|c| !c.trusted.load(Ordering::SeqCst) && !c.evicted.load(Ordering::SeqCst) && Arc::strong_count(c) > 1);
        match self.untrusted.pop_front() {
            Some(oldest) => {
                oldest.evict();
                true
            }
            None => false,
        }
    }
}

impl axum::serve::Listener for CappedListener {
    type Io = Guarded;
    type Addr = SocketAddr;

    async fn accept(&mut self) -> (Guarded, SocketAddr) {
        loop {
            let (stream, addr) = match self.inner.accept().await {
                Ok(accepted) => accepted,
                // Out of file descriptors and the like: wait a little, as axum's own listener does.
                Err(_) => {
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            };
            let permit = match Arc::clone(&self.permits).try_acquire_owned() {
                Ok(permit) => Some(permit),
                // Every place taken: the oldest connection not yet trusted makes room (its place
                // is free once its task has closed it); with none, this one is closed as it came.
                Err(_) if self.evict_oldest_untrusted() => {
                    tokio::time::timeout(EVICTION_WAIT, Arc::clone(&self.permits).acquire_owned()).await.ok().and_then(Result::ok)
                }
                Err(_) => None,
            };
            let Some(permit) = permit else {
                drop(stream);
                continue;
            };
            let shared = Arc::new(Shared::default());
            self.untrusted.push_back(Arc::clone(&shared));
            return (Guarded::new(stream, permit, self.limits.first_response_within, shared), addr);
        }
    }

    fn local_addr(&self) -> io::Result<SocketAddr> {
        self.inner.local_addr()
    }
}

/// A connection with its place under the cap and, until it is trusted, a deadline.
pub(crate) struct Guarded {
    inner: TcpStream,
    deadline: Option<Pin<Box<tokio::time::Sleep>>>,
    shared: Arc<Shared>,
    _permit: OwnedSemaphorePermit,
}

impl Guarded {
    fn new(inner: TcpStream, permit: OwnedSemaphorePermit, within: Duration, shared: Arc<Shared>) -> Self {
        Self { inner, deadline: Some(Box::pin(tokio::time::sleep(within))), shared, _permit: permit }
    }
}

impl AsyncRead for Guarded {
    fn poll_read(mut self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &mut ReadBuf<'_>) -> Poll<io::Result<()>> {
        let this = &mut *self;
        if this.deadline.is_some() && this.shared.trusted.load(Ordering::SeqCst) {
            // Trusted: from here the connection is the operator's (a WebSocket may stay quiet, a
            // label frame may wait for its decoding).
            this.deadline = None;
        }
        if this.deadline.is_some() {
            // Until trusted, the listener may close it for a newer connection: woken then.
            *this.shared.waker.lock().unwrap_or_else(std::sync::PoisonError::into_inner) = Some(cx.waker().clone());
            if this.shared.evicted.load(Ordering::SeqCst) {
                return Poll::Ready(Err(io::Error::new(io::ErrorKind::ConnectionAborted, "closed for a newer connection")));
            }
        }
        // Polled first so that a pending read is woken at the deadline too.
        if let Some(deadline) = this.deadline.as_mut() {
            if deadline.as_mut().poll(cx).is_ready() {
                return Poll::Ready(Err(io::Error::new(io::ErrorKind::TimedOut, "no request answered in time")));
            }
        }
        Pin::new(&mut this.inner).poll_read(cx, buf)
    }
}

impl AsyncWrite for Guarded {
    fn poll_write(mut self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &[u8]) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.inner).poll_write(cx, buf)
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }
}

/// A connection as a request sees it (axum's connect info): what marks it trusted.
#[derive(Clone)]
pub(crate) struct Connection(Arc<Shared>);

impl Connection {
    /// A request on this connection passed the access check: it keeps its place and has no
    /// deadline from now on.
    pub(crate) fn trust(&self) {
        self.0.trusted.store(true, Ordering::SeqCst);
        // A read parked on the deadline is woken to drop it.
        if let Some(w) = self.0.waker.lock().unwrap_or_else(std::sync::PoisonError::into_inner).take() {
            w.wake();
        }
    }
}

impl axum::extract::connect_info::Connected<axum::serve::IncomingStream<'_, CappedListener>> for Connection {
    fn connect_info(stream: axum::serve::IncomingStream<'_, CappedListener>) -> Self {
        Connection(Arc::clone(&stream.io().shared))
    }
}
