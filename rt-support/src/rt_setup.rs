//! Real-time set-up of a process (docs/design.md §4): pin to a core, SCHED_FIFO priority, `mlockall`,
//! prefault stack and heap. Where a step is not permitted (an unprivileged CI container, say), it
//! is reported once as a warning and the process continues.

use std::hint::black_box;

/// What to set up.
#[derive(Debug, Clone, Default)]
pub struct RtSettings {
    /// Core to pin the calling thread to.
    pub core: Option<usize>,
    /// SCHED_FIFO priority (1..=99) of the calling thread.
    pub fifo_priority: Option<i32>,
    /// Nice value for a non-real-time process (0..=19).
    pub nice: Option<i32>,
    /// Lock current and future memory (`mlockall`) and keep freed heap in the process.
    pub lock_memory: bool,
    /// Bytes of stack to touch once, so the loop never page-faults on its stack.
    pub prefault_stack_bytes: usize,
    /// Bytes of heap to touch once and keep.
    pub prefault_heap_bytes: usize,
}

/// What could be set up.
#[derive(Debug, Clone, Default)]
pub struct RtSetupReport {
    /// The core pinned to, if pinning worked.
    pub pinned_core: Option<usize>,
    /// Whether SCHED_FIFO was granted.
    pub fifo: bool,
    /// Whether memory is locked.
    pub memory_locked: bool,
    /// One line per step that failed.
    pub warnings: Vec<String>,
}

impl RtSetupReport {
    /// Prints the warnings once, prefixed by the process name.
    pub fn warn(&self, process: &str) {
        for w in &self.warnings {
            eprintln!("warning: {process}: {w}; continuing without it");
        }
    }
}

fn errno_string() -> String {
    std::io::Error::last_os_error().to_string()
}

#[inline(never)]
fn prefault_stack(bytes: usize) {
    const CHUNK: usize = 64 * 1024;
    let mut buf = [0u8; CHUNK];
    // Touch one byte per page of this frame, then recurse for the rest.
    for i in (0..CHUNK).step_by(4096) {
        buf[i] = 1;
    }
    black_box(&buf);
    if bytes > CHUNK {
        prefault_stack(bytes - CHUNK);
    }
}

/// Applies `settings` to the calling thread and process.
pub fn apply(settings: &RtSettings) -> RtSetupReport {
    let mut report = RtSetupReport::default();
    if let Some(core) = settings.core {
        let cores = core_affinity::get_core_ids().unwrap_or_default();
        match cores.iter().find(|c| c.id == core) {
            Some(id) if core_affinity::set_for_current(*id) => report.pinned_core = Some(core),
            Some(_) => report.warnings.push(format!("cannot pin to core {core}")),
            None => report.warnings.push(format!("core {core} does not exist (cores: {})", cores.len())),
        }
    }
    if let Some(priority) = settings.fifo_priority {
        let param = libc::sched_param { sched_priority: priority };
        // SAFETY: plain syscall on the calling thread with a valid parameter struct.
        let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
        if rc == 0 {
            report.fifo = true;
        } else {
            report.warnings.push(format!("SCHED_FIFO priority {priority} not permitted ({})", errno_string()));
        }
    }
    if let Some(nice) = settings.nice {
        // SAFETY: plain syscall; raising the nice value is always permitted.
        let rc = unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, nice) };
        if rc != 0 {
            report.warnings.push(format!("cannot set nice {nice} ({})", errno_string()));
        }
    }
    if settings.lock_memory {
        // SAFETY: glibc tunables and mlockall take plain integers.
        unsafe {
            // Keep freed memory in the process and never serve allocations by mmap, so that
            // prefaulted, locked heap stays locked.
            libc::mallopt(libc::M_TRIM_THRESHOLD, -1);
            libc::mallopt(libc::M_MMAP_MAX, 0);
            if libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) == 0 {
                report.memory_locked = true;
            } else {
                report.warnings.push(format!("mlockall not permitted ({})", errno_string()));
            }
        }
    }
    if settings.prefault_stack_bytes > 0 {
        prefault_stack(settings.prefault_stack_bytes);
    }
    if settings.prefault_heap_bytes > 0 {
        let mut heap = vec![0u8; settings.prefault_heap_bytes];
        for i in (0..heap.len()).step_by(4096) {
            heap[i] = 1;
        }
        black_box(&heap);
    }
    report
}

/// Restricts the calling thread to `cpu` (and what it starts or execs afterwards: between `fork`
/// and `exec`, the process): a plain `sched_setaffinity(2)` call, async-signal-safe.
pub fn pin_to_cpu(cpu: usize) -> std::io::Result<()> {
    if cpu >= libc::CPU_SETSIZE as usize {
        return Err(std::io::Error::from_raw_os_error(libc::EINVAL));
    }
    // SAFETY: a zeroed cpu_set_t is the empty set; `cpu` is within its fixed size, and
    // sched_setaffinity reads the set within its size.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0 {
            Ok(())
        } else {
            Err(std::io::Error::last_os_error())
        }
    }
}

/// The CPUs the calling thread may run on, ascending.
pub fn allowed_cpus() -> Vec<usize> {
    // SAFETY: a zeroed cpu_set_t is the empty set; sched_getaffinity writes at most its size, and
    // CPU_ISSET reads within it.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return Vec::new();
        }
        (0..libc::CPU_SETSIZE as usize).filter(|&c| libc::CPU_ISSET(c, &set)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_up_that_is_not_permitted_is_reported_not_fatal() {
        let report = apply(&RtSettings {
            core: Some(10_000),
            fifo_priority: None,
            nice: None,
            lock_memory: false,
            prefault_stack_bytes: 256 * 1024,
            prefault_heap_bytes: 1 << 20,
        });
        assert!(report.pinned_core.is_none());
        assert_eq!(report.warnings.len(), 1, "{:?}", report.warnings);
    }

    #[test]
    fn a_thread_pinned_to_one_of_its_cpus_may_run_on_that_one_only() {
        let cpus = allowed_cpus();
        assert!(!cpus.is_empty(), "the calling thread runs somewhere");
        let last = *cpus.last().unwrap();
        // In a thread of its own: the affinity is the calling thread's.
        let pinned = std::thread::spawn(move || {
            pin_to_cpu(last).expect("a CPU of our own set");
            allowed_cpus()
        })
        .join()
        .unwrap();
        assert_eq!(pinned, vec![last]);
        assert_eq!(allowed_cpus(), cpus, "the other threads keep their set");
        assert!(pin_to_cpu(libc::CPU_SETSIZE as usize).is_err(), "beyond the set's size");
    }
}
