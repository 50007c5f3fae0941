//! Waiting on an event listener in two system calls (docs/design.md §2, "Wake-ups").
//!
//! iceoryx2's inter-process event is a Unix datagram socket, and its notifier sends a datagram
//! only when the listener has taken the previous one (a flag in shared memory records a pending
//! notification), so at most one datagram waits. `Listener::timed_wait` costs seven system calls
//! per wake-up on this path: the socket is switched to blocking mode (two `fcntl`), given the
//! timeout (`setsockopt`), received from, then switched back to non-blocking (two `fcntl`) to empty
//! the buffer, which fails with `EAGAIN`. [`wait`] blocks in `ppoll` on the listener's socket with
//! the timeout, then takes the notification with `Listener::try_wait`, whose non-blocking mode
//! iceoryx2 caches once set: one `ppoll` and one `recvfrom` per wake-up. The mode is set by the
//! first `try_wait` and never flips back as long as the listener is only waited on here (a
//! `timed_wait` or `blocking_wait` on it would set it blocking again and cost two `fcntl` at the
//! next `try_wait`).

use core::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;

/// Whether [`wait`] returned because of a notification.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Woken {
    /// A notification was pending or arrived, and was taken.
    Notified,
    /// The timeout passed (or a signal interrupted the wait) with no notification.
    TimedOut,
}

/// Blocks until `listener` is notified or `timeout` passes, then takes the notification (its
/// event ids are not reported: every event of the stack is a bare wake-up). Allocates nothing.
pub fn wait(listener: &Listener<ipc::Service>, timeout: Duration) -> Woken {
    // SAFETY: the descriptor is only polled; the listener keeps it open for its lifetime.
    let fd = unsafe { listener.file_descriptor().native_handle() };
    let mut poll = libc::pollfd { fd, events: libc::POLLIN, revents: 0 };
    let timeout =
        libc::timespec { tv_sec: timeout.as_secs() as libc::time_t, tv_nsec: timeout.subsec_nanos() as libc::c_long };
    // SAFETY: one valid pollfd, a valid timespec, no signal mask change.
    let ready = unsafe { libc::ppoll(&mut poll, 1, &timeout, core::ptr::null()) };
    if ready <= 0 {
        return Woken::TimedOut;
    }
    take(listener)
}

/// Takes a pending notification of `listener` without blocking (one `recvfrom` when there is
/// one): after a frame was read without waiting, so that its notification does not wake the next
/// [`wait`] at once.
pub fn take(listener: &Listener<ipc::Service>) -> Woken {
    match listener.try_wait(|_| {}) {
        Ok(n) if n > 0 => Woken::Notified,
        _ => Woken::TimedOut,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::services::{self, Domain};
    use std::time::Instant;

    #[test]
    fn a_wait_returns_on_a_notification_and_times_out_without_one() {
        let domain = Domain::new(&format!("wake_test_{}", std::process::id())).unwrap();
        let node = domain.node("wake").unwrap();
        let event = services::sensors_event(&node).unwrap();
        let listener = event.listener_builder().create().unwrap();
        let notifier = event.notifier_builder().create().unwrap();

        let start = Instant::now();
        assert_eq!(wait(&listener, Duration::from_millis(20)), Woken::TimedOut);
        assert!(start.elapsed() >= Duration::from_millis(19), "waited the timeout: {:?}", start.elapsed());

        notifier.notify().unwrap();
        assert_eq!(wait(&listener, Duration::from_secs(5)), Woken::Notified);
        // Taken: the next wait blocks again.
        assert_eq!(wait(&listener, Duration::from_millis(5)), Woken::TimedOut);

        // A notification pending before the wait wakes it at once; two before one wait are one.
        notifier.notify().unwrap();
        notifier.notify().unwrap();
        let start = Instant::now();
        assert_eq!(wait(&listener, Duration::from_secs(5)), Woken::Notified);
        assert!(start.elapsed() < Duration::from_secs(1));
        assert_eq!(take(&listener), Woken::TimedOut);

        drop((notifier, listener, event, node));
        let _ = domain.remove_global_segment_if_unused();
    }
}
