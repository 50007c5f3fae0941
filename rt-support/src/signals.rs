//! SIGINT and SIGTERM as a flag: the handler only stores into an atomic, every loop polls it and
//! shuts down through its normal exit path (summaries written, shared memory released).

use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};

static REQUESTED: AtomicBool = AtomicBool::new(false);
static SIGNAL: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(signal: libc::c_int) {
    SIGNAL.store(signal, Ordering::SeqCst);
    REQUESTED.store(true, Ordering::SeqCst);
}

/// Installs the SIGINT and SIGTERM handlers. SA_RESTART is not set, so blocking calls return
/// early with EINTR and the loop sees the flag at once.
pub fn install_termination_handler() {
    for signal in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: `sigaction` with a zeroed struct and an async-signal-safe handler that only
        // stores into atomics.
        unsafe {
            let mut action: libc::sigaction = std::mem::zeroed();
            action.sa_sigaction = on_signal as *const () as libc::sighandler_t;
            libc::sigemptyset(&mut action.sa_mask);
            libc::sigaction(signal, &action, std::ptr::null_mut());
        }
    }
}

/// Whether SIGINT or SIGTERM was received.
pub fn termination_requested() -> bool {
    REQUESTED.load(Ordering::Relaxed)
}

/// Forgets a termination request, so that the next SIGINT or SIGTERM is seen anew (a process that
/// decided to go on after the first one).
pub fn clear_termination_request() {
    REQUESTED.store(false, Ordering::SeqCst);
}

/// The last termination signal received, 0 if none.
pub fn received_signal() -> i32 {
    SIGNAL.load(Ordering::Relaxed)
}
