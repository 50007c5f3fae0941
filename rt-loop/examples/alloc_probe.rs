use std::time::Duration;
use rt_support::alloc_counter::allocations;
use shm_types::services::{self, Domain};
use shm_types::*;
#[global_allocator]
static A: rt_support::CountingAllocator = rt_support::CountingAllocator;
fn main() {
    let d = Domain::new(&format!("probe_{}", std::process::id())).unwrap();
    let node = d.node("a").unwrap();
    let s = services::sensors(&node).unwrap();
    let p = s.publisher_builder().create().unwrap();
    let sub = s.subscriber_builder().create().unwrap();
    let ev = services::sensors_event(&node).unwrap();
    let n = ev.notifier_builder().create().unwrap();
    let l = ev.listener_builder().create().unwrap();
    let pv = services::previews(&node).unwrap();
    let psub = pv.subscriber_builder().create().unwrap();
    for round in 0..3 {
        let a0 = allocations();
        let smp = p.loan_uninit().unwrap().write_payload(SensorFrame::zeroed()); 
        let a1 = allocations();
        smp.send().unwrap();
        let a2 = allocations();
        n.notify().unwrap();
        let a3 = allocations();
        let r = sub.receive().unwrap();
        let a4 = allocations();
        drop(r);
        let a5 = allocations();
        let _ = l.timed_wait(|_| {}, Duration::from_micros(100));
        let a6 = allocations();
        let _ = l.timed_wait(|_| {}, Duration::from_micros(100));
        let a7 = allocations();
        let _ = psub.has_samples();
        let a8 = allocations();
        let _ = psub.receive();
        let a9 = allocations();
        let _ = l.try_wait(|_| {});
        let a10 = allocations();
        println!("round {round}: loan {} send {} notify {} receive {} drop {} timed_wait(hit) {} timed_wait(timeout) {} has_samples {} receive-empty {} try_wait {}", a1-a0, a2-a1, a3-a2, a4-a3, a5-a4, a6-a5, a7-a6, a8-a7, a9-a8, a10-a9);
    }
}
