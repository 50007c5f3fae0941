//! `CLOCK_MONOTONIC` time and absolute-deadline sleeps.

/// The `CLOCK_MONOTONIC` time [ns].
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `clock_gettime` only writes into the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// CPU time consumed by the calling thread [ns] (`CLOCK_THREAD_CPUTIME_ID`): unlike wall time, it
/// does not grow while the thread is preempted or its CPU is stolen by a hypervisor.
pub fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `clock_gettime` only writes into the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until the `CLOCK_MONOTONIC` time `deadline_ns` (absolute, so that periods do not drift),
/// resuming after signals until the deadline has passed or `interrupted` says to stop.
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: plain syscall with a valid timespec; the remainder pointer may be null for
        // TIMER_ABSTIME.
        let rc =
            unsafe { libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut()) };
        if rc != libc::EINTR || crate::signals::termination_requested() {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sleeping_until_a_deadline_does_not_return_early() {
        let start = monotonic_ns();
        for k in 1..=5 {
            let deadline = start + k * 1_000_000;
            sleep_until_ns(deadline);
            assert!(monotonic_ns() >= deadline);
        }
    }
}
