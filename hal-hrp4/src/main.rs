//! `hal-hrp4`: the HAL process. Started by `stack run`; see the crate documentation.

use hal_hrp4::process::{self, HalOptions};

fn main() -> std::process::ExitCode {
    rt_support::child_process::child_main(
        "hal-hrp4",
        "The HAL process of the HRP-4 stack",
        shm_types::services::release_domain,
        |args| {
            process::run(&HalOptions { scenario: args.scenario, domain: args.domain, summary_out: args.summary_out })
                .map(|_| ())
        },
    )
}
