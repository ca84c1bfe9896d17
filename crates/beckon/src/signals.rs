//! SIGINT and SIGTERM end a live run cleanly: the handler only records the signal, and the frame
//! loop, which checks it before every frame, ends as if the source had — events flushed, video
//! finalised, summary written. A second signal ends the process at once, but first removes
//! every temporary still being written (a bag's `.partial`, a video's `.tmp`, a recording's
//! session): nothing half-written stays under any name, and no images are left behind.

use std::sync::atomic::{AtomicUsize, Ordering};

/// The first stop signal received (0: none).
static STOP: AtomicUsize = AtomicUsize::new(0);

/// The second stop signal (0: none): the watcher thread removes the temporaries and exits.
static ABORT: AtomicUsize = AtomicUsize::new(0);

extern "C" fn on_stop(signal: libc::c_int) {
    // Only async-signal-safe work here: atomic swaps (the watcher does the rest).
    if STOP.swap(signal as usize, Ordering::SeqCst) != 0 {
        ABORT.store(signal as usize, Ordering::SeqCst);
    }
}

/// Waits for a second signal, then removes what is half-written and ends the process.
fn watch_for_abort() {
    loop {
        std::thread::sleep(std::time::Duration::from_millis(20));
        let signal = ABORT.load(Ordering::SeqCst);
        if signal != 0 {
            let removed = beckon_core::atomic::remove_in_progress();
            eprintln!("beckon: stopped at once; {removed} unfinished output file(s) removed");
            // SAFETY: `_exit` ends the process without running destructors of other threads,
            // which may be mid-write; what they were writing was removed above.
            unsafe { libc::_exit(128 + signal as libc::c_int) }
        }
    }
}

/// Installs the handlers; the flag the frame loop watches.
pub fn stop_on_signals() -> anyhow::Result<&'static AtomicUsize> {
    std::thread::Builder::new().name("beckon-abort".into()).spawn(watch_for_abort)?;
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
