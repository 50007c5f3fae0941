//! `pattern-worker`: the walking-pattern process. Started by `stack run`.

use pattern_worker::process;

fn main() -> std::process::ExitCode {
    rt_support::child_process::child_main(
        "pattern-worker",
        "The walking-pattern worker of the HRP-4 stack",
        shm_types::services::release_domain,
        |args| process::run(&args).map(|_| ()),
    )
}
