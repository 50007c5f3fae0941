//! Why the rt-loop's allocator has a block pool, and that it works: iceoryx2 0.10 allocates one
//! bookkeeping object per loaned sample (upstream eclipse-iceoryx/iceoryx2#101). With the pool
//! active, steady-state publish, notify, receive and wait make no call into the system heap.

use std::time::Duration;

use rt_support::alloc_counter::{activate_pool, pool_allocations, pool_in_use, thread_heap_allocations};
use shm_types::services::{self, Domain};
use shm_types::wake::{self, Woken};
use shm_types::{JointCommand, SensorFrame, Telemetry};

#[global_allocator]
static ALLOCATOR: rt_support::CountingAllocator = rt_support::CountingAllocator;

#[test]
fn steady_state_shared_memory_traffic_makes_no_system_heap_call_with_the_pool() {
    let domain = Domain::new(&format!("alloc_probe_{}", std::process::id())).unwrap();
    probe(&domain);
    // Nothing of the run is left behind: its node and ports are gone, then the domain's segment.
    assert!(domain.remove_global_segment_if_unused(), "the domain's global segment was in use");
    assert!(domain.leftover_files().is_empty(), "{:?}", domain.leftover_files());
}

fn probe(domain: &Domain) {
    let node = domain.node("probe").unwrap();
    let sensors = services::sensors(&node).unwrap();
    let sensor_pub = sensors.publisher_builder().create().unwrap();
    let sensor_sub = sensors.subscriber_builder().create().unwrap();
    let event = services::sensors_event(&node).unwrap();
    let notifier = event.notifier_builder().create().unwrap();
    let listener = event.listener_builder().create().unwrap();
    let commands = services::commands(&node).unwrap();
    let command_pub = commands.publisher_builder().create().unwrap();
    let command_sub = commands.subscriber_builder().create().unwrap();
    let telemetry = services::telemetry(&node).unwrap();
    let telemetry_pub = telemetry.publisher_builder().create().unwrap();
    let _telemetry_sub = telemetry.subscriber_builder().create().unwrap();

    let cycle = |k: u64| {
        let mut frame = SensorFrame::zeroed();
        frame.header.seq = k;
        sensor_pub.loan_uninit().unwrap().write_payload(frame).send().unwrap();
        notifier.notify().unwrap();
        // The rt-loop's wait (ppoll, then recvfrom taking the notification).
        assert_eq!(wake::wait(&listener, Duration::from_micros(100)), Woken::Notified);
        let received = sensor_sub.receive().unwrap().expect("frame");
        assert_eq!(received.header.seq, k);
        drop(received);
        let mut command = JointCommand::zeroed();
        command.sensor_seq = k;
        command_pub.loan_uninit().unwrap().write_payload(command).send().unwrap();
        assert_eq!(command_sub.receive().unwrap().expect("command").sensor_seq, k);
        telemetry_pub.loan_uninit().unwrap().write_payload(Telemetry::zeroed()).send().unwrap();
    };
    // Warm-up: connections are set up on first use.
    for k in 1..=10 {
        cycle(k);
    }
    // Without the pool every loan is a heap allocation (this documents the upstream behaviour;
    // if a future iceoryx2 stops allocating, this assertion tells us the pool can go).
    let before = thread_heap_allocations();
    cycle(11);
    assert_eq!(thread_heap_allocations() - before, 3, "one allocation per loaned sample (3 publishes)");

    activate_pool();
    let heap_before = thread_heap_allocations();
    let pool_before = pool_allocations();
    for k in 12..1012 {
        cycle(k);
    }
    assert_eq!(thread_heap_allocations(), heap_before, "no system heap call in 1000 cycles");
    assert_eq!(pool_allocations() - pool_before, 3000, "the loans were served by the pool");
    assert_eq!(pool_in_use(), 0, "every block was returned");
}
