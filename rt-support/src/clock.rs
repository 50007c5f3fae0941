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

/// The current UTC time as RFC 3339 (`2026-12-15T14:05:09Z`), for files that record when they
/// were made.
pub fn utc_rfc3339() -> String {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    rfc3339_of_unix(secs)
}

/// RFC 3339 of a Unix time [s] (the proleptic Gregorian calendar from days since 1970-01-01).
fn rfc3339_of_unix(secs: u64) -> String {
    let (days, rest) = ((secs / 86_400) as i64, secs % 86_400);
    // Days to a civil date, counted in 400-year eras that start on 1 March.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z", rest / 3600, rest / 60 % 60, rest % 60)
}

#[cfg(test)]
mod tests {
    #[test]
    fn unix_times_become_their_utc_dates() {
        assert_eq!(super::rfc3339_of_unix(0), "1970-01-01T00:00:00Z");
        // 2000-02-29 (a leap day of a century divisible by 400) and 2026-12-15 14:05:09.
        assert_eq!(super::rfc3339_of_unix(951_782_400), "2000-02-29T00:00:00Z");
        assert_eq!(super::rfc3339_of_unix(1_797_343_509), "2026-12-15T14:05:09Z");
    }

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
