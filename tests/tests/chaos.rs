//! Whatever dies, nothing is lost and nothing is left behind (issue 20): real processes over real
//! shared memory, each of the supervisor, the HAL, the rt-loop, the worker and the logger killed
//! (SIGKILL) or stopped for 0.3 s (SIGSTOP, then SIGCONT) at seeded random instants of a run, in
//! lockstep and in real time. After each event: no process of the run is left, the MCAP log is
//! readable (`stack log recover` where the logger itself was killed) and holds every control cycle
//! in order up to the event, there is a summary or a clear exit status, the robot is up wherever
//! the surviving processes can keep it up, nothing of the run is left once a killed supervisor's
//! children are gone, and a following run in the same domain starts and leaves no iceoryx2
//! resource and no run directory.

use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;
use stack_tests::*;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Victim {
    Supervisor,
    Hal,
    RtLoop,
    Worker,
    Logger,
}

impl Victim {
    const ALL: [Victim; 5] = [Self::Supervisor, Self::Hal, Self::RtLoop, Self::Worker, Self::Logger];

    /// How the process names itself in the faults of the summary, and how to find it by its
    /// command line.
    fn name(self) -> &'static str {
        match self {
            Self::Supervisor => "stack",
            Self::Hal => "hal-hrp4",
            Self::RtLoop => "rt-loop",
            Self::Worker => "pattern-worker",
            Self::Logger => "logger",
        }
    }

    fn matches(self, args: &[String]) -> bool {
        let exe = args.first().map(|a| a.rsplit('/').next().unwrap_or(a)).unwrap_or("");
        match self {
            Self::Supervisor => exe == "stack" && args.get(1).is_some_and(|a| a == "run"),
            Self::Logger => exe == "stack" && args.get(1).is_some_and(|a| a == "log"),
            _ => exe == self.name(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Event {
    Kill,
    Stop,
}

fn signal(pid: i32, sig: i32) {
    // SAFETY: kill(2) on a process of this test's run.
    unsafe { libc::kill(pid, sig) };
}

/// Waits for `child` up to `limit`; kills it past that (the test then fails on the status).
fn wait(child: &mut Child, limit: Duration) -> ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().expect("wait for stack") {
            return status;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            return child.wait().expect("wait for stack");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// The telemetry cycle numbers of a log, in file order.
fn logged_cycles(mcap: &Path) -> Result<Vec<u64>, String> {
    let messages = tools::logger::read_json_messages(mcap)?;
    Ok(messages.get("/telemetry").map_or(vec![], |t| t.iter().filter_map(|m| m["cycle"].as_u64()).collect()))
}

/// The robot time [s] of the last telemetry sample of a log.
fn logged_last_time(mcap: &Path) -> Option<f64> {
    let messages = tools::logger::read_json_messages(mcap).ok()?;
    messages.get("/telemetry")?.last()?["time_s"].as_f64()
}

/// The simulated time [s] of the first fault that starts with `prefix` and says `at t=X s`.
fn fault_time(summary: &Value, prefix: &str) -> Option<f64> {
    faults(summary).iter().filter(|f| f.starts_with(prefix)).find_map(|f| {
        let rest = &f[f.find("at t=")? + 5..];
        rest[..rest.find(' ')?].parse().ok()
    })
}

/// The robot time of a run, read from the HAL's status by a node of this test in the run's domain.
struct RobotClock {
    // Declared before the node: a port is dropped before its node.
    status: iceoryx2::port::subscriber::Subscriber<iceoryx2::prelude::ipc::Service, shm_types::HalStatus, ()>,
    _node: iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>,
}

impl RobotClock {
    fn attach(domain: &str) -> Self {
        let domain = shm_types::services::Domain::new(domain).expect("domain");
        let node = domain.node("chaos_clock").expect("a node");
        let status = shm_types::services::hal_status(&node)
            .expect("the HAL status service")
            .subscriber_builder()
            .create()
            .expect("a HAL status subscriber");
        Self { status, _node: node }
    }

    /// The stamp [s] of the newest status the HAL has published, if any; drops the clock (its node
    /// leaves the domain before the run's end-of-run clean-up).
    fn now(self) -> Option<f64> {
        let mut newest = None;
        while let Ok(Some(s)) = self.status.receive() {
            newest = Some(s.header.stamp_ns as f64 * 1e-9);
        }
        newest
    }
}

/// A small deterministic generator for the instants.
struct Lcg(u64);

impl Lcg {
    /// Uniform in [0, 1).
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// The real-time runs share 2 cores: one real-time test at a time, and the lockstep runs (which
/// take every cycle they can) at the lowest priority (nice 19), so that neither stalls a
/// real-time run, whose cycle and loss counts are what is checked.
#[allow(clippy::disallowed_types)] // test code, not the rt-loop
static ONE_REAL_TIME_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Waits until the supervisor's four children of `domain` have started (at most 20 s), so that an
/// instant is counted from the run's start and not from a start-up that a loaded machine slows.
fn wait_for_children(domain: &str) {
    let children = [Victim::Hal, Victim::RtLoop, Victim::Worker, Victim::Logger];
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(20) {
        let running = processes_of(domain);
        if children.iter().all(|v| running.iter().any(|(_, args)| v.matches(args))) {
            return;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// One event in one run; panics with what went wrong.
#[allow(clippy::too_many_arguments)]
fn one(
    dir: &Path,
    scenario: &Path,
    follow_up: &Path,
    victim: Victim,
    event: Event,
    delay: Duration,
    lowest_priority: bool,
    tag: &str,
) {
    let domain = domain(tag);
    let run = dir.join(tag);
    std::fs::create_dir_all(&run).expect("a run directory");
    let (mcap, summary_path) = (run.join("run.mcap"), run.join("summary.json"));
    let mut command = stack_command(scenario, &summary_path, &domain);
    if lowest_priority {
        use std::os::unix::process::CommandExt;
        // SAFETY: setpriority(2) on the child itself between fork and exec; async-signal-safe.
        unsafe {
            command.pre_exec(|| {
                libc::setpriority(libc::PRIO_PROCESS, 0, 19);
                Ok(())
            })
        };
    }
    let mut child = command
        .arg("--log")
        .arg(&mcap)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(run.join("stderr.txt")).expect("stderr file"))
        .spawn()
        .expect("spawn stack");
    wait_for_children(&domain);
    // Where the logger or the rt-loop is killed, the robot time of the kill is read from the HAL's
    // status at the kill, not from the supervisor's fault, which comes up to one poll (and a
    // loaded machine's scheduling delay) later: in lockstep that is tens of cycles, not lost but
    // counted as lost.
    let clock = (event == Event::Kill && matches!(victim, Victim::Logger | Victim::RtLoop))
        .then(|| RobotClock::attach(&domain));
    std::thread::sleep(delay);
    let target = if victim == Victim::Supervisor {
        Some(child.id() as i32)
    } else {
        processes_of(&domain).into_iter().find(|(_, args)| victim.matches(args)).map(|(pid, _)| pid)
    };
    let Some(pid) = target else { panic!("{tag}: no {} to signal after {delay:?}", victim.name()) };
    match event {
        Event::Kill => signal(pid, libc::SIGKILL),
        Event::Stop => {
            signal(pid, libc::SIGSTOP);
            std::thread::sleep(Duration::from_millis(300));
            signal(pid, libc::SIGCONT);
        }
    }
    // Read just after the kill, an upper bound of its instant (by the few microseconds of the read,
    // or more if this test is descheduled): read before, the bound would be a lower one.
    let killed_at = clock.map(|c| c.now());
    let status = wait(&mut child, Duration::from_secs(60));
    // No process of the run is left (those of a killed supervisor end on their own, at once).
    let start = Instant::now();
    while !processes_of(&domain).is_empty() && start.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let orphans = processes_of(&domain);
    assert!(orphans.is_empty(), "{tag}: processes left: {orphans:?}");
    let summary = read_summary(&summary_path);
    // A summary, or a clear exit status.
    match (victim, event) {
        (Victim::Supervisor, Event::Kill) => {
            use std::os::unix::process::ExitStatusExt;
            assert_eq!(status.signal(), Some(libc::SIGKILL), "{tag}: {status:?}");
            assert!(summary.is_none(), "{tag}: a killed supervisor writes no summary");
            // Its children clean up after it: the last one out leaves nothing of the domain.
            assert_nothing_left(&domain, tag);
        }
        _ => assert!(summary.is_some(), "{tag}: no summary ({status:?})"),
    }
    // The log: readable, every cycle in order from the first.
    let cycles = if (victim, event) == (Victim::Logger, Event::Kill) {
        let repaired = run.join("recovered.mcap");
        tools::logger::recover(&mcap, &repaired).unwrap_or_else(|e| panic!("{tag}: recover: {e}"));
        logged_cycles(&repaired)
    } else {
        logged_cycles(&mcap)
    }
    .unwrap_or_else(|e| panic!("{tag}: the log is not readable: {e}"));
    // Nothing to log only when the run never ran a cycle (the HAL killed while it loaded its
    // model: "died at t=0.000 s"); otherwise every cycle of the run is in the log (below).
    let ran_no_cycle = (victim, event) == (Victim::Hal, Event::Kill)
        && summary.as_ref().is_some_and(|s| s["cycles"].as_u64() == Some(0));
    assert!(!cycles.is_empty() || ran_no_cycle, "{tag}: nothing logged");
    assert!(cycles.iter().enumerate().all(|(i, c)| *c == i as u64), "{tag}: cycles missing or out of order");
    if let Some(s) = &summary {
        if (victim, event) == (Victim::Logger, Event::Kill) {
            // At most 0.5 s (100 cycles) lost: the logger's open chunk (CHUNK_CYCLES, 0.125 s) and
            // what it had not yet received (a logger behind under this test's load). Counted in
            // robot time, as for the rt-loop below: in real time on a loaded machine the rt-loop
            // runs fewer cycles than the robot time over 5 ms without anything being lost. The
            // supervisor says the logger died.
            assert!(fault_time(s, "logger died").is_some(), "{tag}: {:?}", faults(s));
            let t = killed_at.flatten().unwrap_or_else(|| panic!("{tag}: no HAL status at the kill"));
            let last =
                logged_last_time(&run.join("recovered.mcap")).unwrap_or_else(|| panic!("{tag}: no telemetry time"));
            eprintln!("{tag}: {:.3} s of robot time lost", t - last);
            assert!(last + 0.5 >= t, "{tag}: the log ends at t={last} s, the logger was killed at t={t} s");
        } else if let Some(run_cycles) = s["cycles"].as_u64() {
            assert_eq!(cycles.len() as u64, run_cycles, "{tag}: every cycle of the run is in the log");
        } else {
            // A killed rt-loop reports nothing: its last cycles before the kill are in the log.
            // Counted in robot time, not in cycles: in real time on a loaded machine the rt-loop
            // answers fewer frames than the HAL sent (a late start, a stall the HAL reports as
            // "no command"), so its cycle count trails the kill time without anything being lost.
            assert!(fault_time(s, "rt-loop died").is_some(), "{tag}: {:?}", faults(s));
            let t = killed_at.flatten().unwrap_or_else(|| panic!("{tag}: no HAL status at the kill"));
            let last = logged_last_time(&mcap).unwrap_or_else(|| panic!("{tag}: no telemetry time"));
            eprintln!("{tag}: {:.3} s of robot time past the log", t - last);
            assert!(
                last + 0.1 >= t,
                "{tag}: the log ends at t={last} s ({} cycles), the rt-loop was killed at t={t} s",
                cycles.len()
            );
        }
        if event == Event::Kill {
            let fault = format!("{} ", victim.name());
            assert!(
                faults(s).iter().any(|f| f.starts_with(&fault) && f.contains("SIGKILL")),
                "{tag}: the summary says what died: {:?}",
                faults(s)
            );
        }
        // Up, wherever what survives can keep it up: all but a dead HAL (the run stops).
        if !(victim == Victim::Hal && event == Event::Kill) {
            assert_eq!(s["fell"], false, "{tag}: fell; faults {:?}", faults(s));
        }
    }
    // The next run in the same domain starts, and leaves nothing.
    let (output, next) = run_stack(follow_up, &run, &domain);
    assert!(output.status.success(), "{tag}: the following run: {}", String::from_utf8_lossy(&output.stderr));
    assert_eq!(next.expect("a summary")["fell"], false);
    assert_nothing_left(&domain, tag);
}

/// No iceoryx2 resource and no supervisor run directory of `domain` is left.
fn assert_nothing_left(domain: &str, tag: &str) {
    assert_no_resources_left(domain);
    let suffix = format!("-{domain}");
    let run_dirs: Vec<_> = std::fs::read_dir(std::env::temp_dir())
        .expect("temp dir")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("hrp4-stack-") && n.ends_with(&suffix))
        .collect();
    assert!(run_dirs.is_empty(), "{tag}: run directories left: {run_dirs:?}");
}

/// Every victim, both events, five seeded instants each.
fn chaos(mode: &str, duration: f64, delays: (f64, f64), seed: u64) {
    let dir = temp_dir(&format!("chaos_{mode}"));
    let scenario = write_scenario(
        &dir,
        "run",
        &format!("name = \"chaos-{mode}\"\nduration = {duration}\nmode = \"{mode}\"\nseed = 3\nstabilizer = \"dcm\"\n"),
    );
    let follow_up = write_scenario(
        &dir,
        "follow_up",
        "name = \"follow-up\"\nduration = 0.5\nmode = \"lockstep\"\nseed = 3\nstabilizer = \"none\"\n",
    );
    let mut rng = Lcg(seed);
    let mut injected = 0;
    for victim in Victim::ALL {
        for event in [Event::Kill, Event::Stop] {
            for i in 0..5 {
                let delay = Duration::from_secs_f64(delays.0 + (delays.1 - delays.0) * rng.next());
                // Domain names: lower case, at most 40 characters.
                let tag = format!("{}_{}_{event:?}_{i}", &mode[..4], victim.name().replace('-', "_")).to_lowercase();
                one(&dir, &scenario, &follow_up, victim, event, delay, mode == "lockstep", &tag);
                injected += 1;
            }
        }
    }
    assert_eq!(injected, 50);
}

#[test]
fn chaos_in_lockstep_every_process_killed_or_stopped_at_five_instants() {
    // 50 s simulated take 5.3 s of wall time here alone (2026-12-22, logged), longer at nice 19
    // beside the real-time tests: the instants (at most 1.8 s after the processes started, then
    // 0.3 s stopped) fall within the run on a machine up to twice as fast.
    chaos("lockstep", 50.0, (0.3, 1.8), 20);
}

#[test]
fn chaos_in_real_time_every_process_killed_or_stopped_at_five_instants() {
    let _turn = ONE_REAL_TIME_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    chaos("realtime", 3.0, (0.4, 2.2), 21);
}

#[test]
fn a_stopped_rt_loop_counts_its_stall_as_deadline_misses() {
    let _turn = ONE_REAL_TIME_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    // Real time, 1 s of SIGSTOP: 200 periods without a cycle, counted as misses, the stall in the
    // faults with its length.
    let dir = temp_dir("stall");
    let scenario = write_scenario(
        &dir,
        "run",
        "name = \"stall\"\nduration = 4.0\nmode = \"realtime\"\nseed = 3\nstabilizer = \"dcm\"\n",
    );
    let domain = domain("stall");
    let mut child = stack_command(&scenario, &dir.join("summary.json"), &domain)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn stack");
    std::thread::sleep(Duration::from_millis(1500));
    let (pid, _) =
        processes_of(&domain).into_iter().find(|(_, args)| Victim::RtLoop.matches(args)).expect("the rt-loop runs");
    signal(pid, libc::SIGSTOP);
    std::thread::sleep(Duration::from_secs(1));
    signal(pid, libc::SIGCONT);
    assert!(wait(&mut child, Duration::from_secs(30)).success());
    let s = read_summary(&dir.join("summary.json")).expect("a summary");
    let misses = s["deadline_misses"].as_u64().unwrap();
    let longest = s["longest_stall_ms"].as_f64().unwrap();
    assert!(misses >= 190, "deadline misses {misses}");
    assert!((990.0..1500.0).contains(&longest), "longest stall {longest} ms");
    assert!(faults(&s).iter().any(|f| f.starts_with("rt-loop: stalled ")), "{:?}", faults(&s));
    assert_eq!(s["fell"], false);
    // The cycles run and the misses add up to the run's periods.
    let cycles = s["cycles"].as_u64().unwrap();
    let hal_missed = s["processes"]["hal"]["commands_missed"].as_u64().unwrap();
    let skipped = s["processes"]["rt_loop"]["frames_skipped"].as_u64().unwrap();
    eprintln!(
        "{cycles} cycles, {misses} misses, {skipped} frames skipped; the HAL: {hal_missed} periods without a command"
    );
    assert!(cycles + misses >= 790 && cycles + misses <= 810, "{cycles} cycles + {misses} misses");
    // Each miss is a period in which the HAL had no new command, as the HAL counts them (the
    // former wall-clock count gave 238 against the HAL's 226 in a loaded CI run). Not the
    // converse: a frame answered after the HAL's next period began is a period without a command
    // there, and no miss here (230 against 234 in a CI run; docs/faults.md).
    assert!(misses <= hal_missed + 2, "{misses} misses, the HAL {hal_missed} periods without a command");
    assert_no_resources_left(&domain);
}

#[test]
fn stack_clean_removes_the_run_directory_of_a_dead_supervisor() {
    // What a power loss leaves: a run directory whose supervisor is gone, for a domain where no
    // process runs; `stack clean` removes it and says so.
    let domain = domain("clean");
    let stale = std::env::temp_dir().join(format!("hrp4-stack-{}-{domain}", i32::MAX - 1));
    std::fs::create_dir_all(&stale).expect("a stale run directory");
    let output = Command::new(bin_dir().join("stack")).args(["clean", "--domain", &domain]).output().expect("clean");
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let text = String::from_utf8_lossy(&output.stdout);
    assert!(text.contains("1 run directory"), "{text}");
    assert!(!stale.exists());
}
