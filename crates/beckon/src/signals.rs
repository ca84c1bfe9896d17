//! SIGINT and SIGTERM end a live run cleanly: the handler only records the signal, and the frame
//! loop, which checks it before every frame, ends as if the source had — events flushed, video
//! finalised, summary written. A second signal ends the process at once.

use std::sync::atomic::{AtomicUsize, Ordering};

/// The first stop signal received (0: none).
static STOP: AtomicUsize = AtomicUsize::new(0);

extern "C" fn on_stop(signal: libc::c_int) {
    // Only async-signal-safe work here: an atomic swap and `_exit`.
    if STOP.swap(signal as usize, Ordering::SeqCst) != 0 {
        // SAFETY: `_exit` is async-signal-safe and never returns.
        unsafe { libc::_exit(128 + signal) }
    }
}

/// Installs the handlers; the flag the frame loop watches.
pub fn stop_on_signals() -> anyhow::Result<&'static AtomicUsize> {
    for signal in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: `on_stop` is a valid `extern "C" fn(c_int)` that does only async-signal-safe
        // work; glibc's `signal` installs it with SA_RESTART, so reads in progress resume.
        let previous = unsafe { libc::signal(signal, on_stop as extern "C" fn(libc::c_int) as libc::sighandler_t) };
        if previous == libc::SIG_ERR {
            anyhow::bail!("cannot install a handler for signal {signal}");
        }
    }
    Ok(&STOP)
}

/// The signal that stopped the run, if one did.
pub fn stopped_by() -> Option<u8> {
    u8::try_from(STOP.load(Ordering::SeqCst)).ok().filter(|&s| s != 0)
}
