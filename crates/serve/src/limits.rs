//! Bounds on what the live view holds for the connections it is offered: at most
//! `max_connections` at once, and a connection must have been answered within
//! `first_response_within` of being accepted or it is closed — a client that opens sockets and
//! sends nothing, or a header a byte at a time, cannot pile them up (hyper reads headers without
//! a deadline unless given a timer; axum gives it none). When every place is taken, a new
//! connection takes the place of the oldest one not yet answered (closed for it), so a local
//! process holding and reopening connections cannot keep the operator out: the operator's
//! browser sends its request as it connects and, answered, is never the one closed. A refused
//! request (no token, another Host or Origin) is answered and its connection closed, so refusals
//! cannot hold places either.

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

/// A connection's state that the listener shares with it: whether it was answered, whether it
/// was closed to make room, and the task to wake when it is.
#[derive(Default)]
struct Shared {
    answered: AtomicBool,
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
    /// The connections not yet answered, oldest first (answered or closed ones are pruned).
    unanswered: VecDeque<Arc<Shared>>,
}

impl CappedListener {
    pub(crate) fn new(inner: TcpListener, limits: Limits) -> Self {
        Self { inner, permits: Arc::new(Semaphore::new(limits.max_connections)), limits, unanswered: VecDeque::new() }
    }

    /// Closes the oldest connection not yet answered; whether there was one.
    fn evict_oldest_unanswered(&mut self) -> bool {
        // Pruned: answered, evicted, or gone (only this queue still holds it).
        self.unanswered.retain(|c| !c.answered.load(Ordering::SeqCst) && !c.evicted.load(Ordering::SeqCst) && Arc::strong_count(c) > 1);
        match self.unanswered.pop_front() {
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
                // Every place taken: the oldest connection not yet answered makes room (its place
                // is free once its task has closed it); with none, this one is closed as it came.
                Err(_) if self.evict_oldest_unanswered() => {
                    tokio::time::timeout(EVICTION_WAIT, Arc::clone(&self.permits).acquire_owned()).await.ok().and_then(Result::ok)
                }
                Err(_) => None,
            };
            let Some(permit) = permit else {
                drop(stream);
                continue;
            };
            let shared = Arc::new(Shared::default());
            self.unanswered.push_back(Arc::clone(&shared));
            return (Guarded::new(stream, permit, self.limits.first_response_within, shared), addr);
        }
    }

    fn local_addr(&self) -> io::Result<SocketAddr> {
        self.inner.local_addr()
    }
}

/// A connection with its place under the cap and, until the server first writes to it, a
/// deadline.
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
        if this.deadline.is_some() {
            // Until answered, the listener may close it for a newer connection: woken then.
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
        let this = &mut *self;
        let written = Pin::new(&mut this.inner).poll_write(cx, buf);
        if matches!(written, Poll::Ready(Ok(n)) if n > 0) {
            // Answered: from here the connection is the client's (a WebSocket may stay quiet).
            this.deadline = None;
            this.shared.answered.store(true, Ordering::SeqCst);
        }
        written
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }
}
