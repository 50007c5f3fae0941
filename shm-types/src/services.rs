//! Service names and quality of service of every stream of the stack, in one place.
//!
//! Each stream is an iceoryx2 publish-subscribe service with a single publisher
//! (`max_publishers = 1`), paired with an event service where the receiver is woken. A stack
//! instance lives in a *domain*: the iceoryx2 resource prefix, so that several stacks (parallel
//! tests, for example) never see each other's data, and the resources of one run can be found and
//! removed.
//!
//! # Examples
//!
//! ```
//! use iceoryx2::prelude::*;
//! use shm_types::services::{self, Domain};
//! # fn main() -> Result<(), Box<dyn core::error::Error>> {
//! let domain = Domain::new("doctest_services")?;
//! let node = domain.node("example")?;
//! let sensors = services::sensors(&node)?;
//! let publisher = sensors.publisher_builder().create()?;
//! // A second publisher on the same service is refused.
//! assert!(sensors.publisher_builder().create().is_err());
//! # drop(publisher);
//! # drop(sensors);
//! # drop(node);
//! # assert!(domain.remove_global_segment_if_unused());
//! # Ok(())
//! # }
//! ```

use core::fmt;

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;
use iceoryx2::service::port_factory::{event, publish_subscribe};

use crate::{GroundTruth, HalStatus, JointCommand, PlanRequest, Preview, SensorFrame, Telemetry, WalkCommandMessage};

/// Sensor frames, HAL to rt-loop (and logger).
pub const SENSORS: &str = "hrp4/sensors";
/// Joint commands, rt-loop to HAL.
pub const COMMANDS: &str = "hrp4/commands";
/// Plan requests, rt-loop to pattern worker.
pub const PLAN_REQUESTS: &str = "hrp4/plan_requests";
/// Previews, pattern worker to rt-loop.
pub const PREVIEWS: &str = "hrp4/previews";
/// Telemetry, rt-loop to logger and supervisor.
pub const TELEMETRY: &str = "hrp4/telemetry";
/// HAL status, HAL to supervisor and logger.
pub const HAL_STATUS: &str = "hrp4/hal_status";
/// Simulation ground truth, loopback HAL to logger and tests (never to the controller).
pub const GROUND_TRUTH: &str = "hrp4/ground_truth";
/// A pattern worker restarted, supervisor to rt-loop (an event only: in lockstep, simulated time
/// then waits for the new worker's first preview instead of running on while it starts).
pub const WORKER_RESTARTS: &str = "hrp4/worker_restarts";

/// Walk commands, `stack teleop` to pattern worker (and logger).
pub const WALK_COMMANDS: &str = "hrp4/walk_commands";
/// Node name of `stack teleop`, which may be in a domain before the stack starts.
pub const TELEOP_NODE: &str = "teleop";

/// Default domain of a stack started by hand.
pub const DEFAULT_DOMAIN: &str = "hrp4";

/// Buffer of a telemetry subscriber [samples]: 20 s of telemetry at 200 Hz, so that a logger
/// reading in bursts does not lose samples even when lockstep runs far faster than real time.
pub const TELEMETRY_BUFFER: usize = 4096;

/// A port of a service that could not be created, with iceoryx2's own error.
#[derive(Debug)]
pub enum PortError {
    /// A publisher.
    Publisher(iceoryx2::port::publisher::PublisherCreateError),
    /// A subscriber.
    Subscriber(iceoryx2::port::subscriber::SubscriberCreateError),
    /// An event notifier.
    Notifier(iceoryx2::port::notifier::NotifierCreateError),
    /// An event listener.
    Listener(iceoryx2::port::listener::ListenerCreateError),
}

impl fmt::Display for PortError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Publisher(e) => write!(f, "cannot create a publisher: {e}"),
            Self::Subscriber(e) => write!(f, "cannot create a subscriber: {e}"),
            Self::Notifier(e) => write!(f, "cannot create an event notifier: {e}"),
            Self::Listener(e) => write!(f, "cannot create an event listener: {e}"),
        }
    }
}

impl std::error::Error for PortError {}

impl From<iceoryx2::port::publisher::PublisherCreateError> for PortError {
    fn from(e: iceoryx2::port::publisher::PublisherCreateError) -> Self {
        Self::Publisher(e)
    }
}

impl From<iceoryx2::port::subscriber::SubscriberCreateError> for PortError {
    fn from(e: iceoryx2::port::subscriber::SubscriberCreateError) -> Self {
        Self::Subscriber(e)
    }
}

impl From<iceoryx2::port::notifier::NotifierCreateError> for PortError {
    fn from(e: iceoryx2::port::notifier::NotifierCreateError) -> Self {
        Self::Notifier(e)
    }
}

impl From<iceoryx2::port::listener::ListenerCreateError> for PortError {
    fn from(e: iceoryx2::port::listener::ListenerCreateError) -> Self {
        Self::Listener(e)
    }
}

/// Errors when opening a domain or a service.
#[derive(Debug)]
pub enum ServiceError {
    /// The domain name is empty, too long, or holds characters other than `[a-z0-9_]`.
    InvalidDomain(String),
    /// The node's name is not a valid iceoryx2 node name.
    NodeName(String, iceoryx2::prelude::SemanticStringError),
    /// The node could not be created.
    Node(iceoryx2::node::NodeCreationFailure),
    /// A publish-subscribe service could not be opened or created.
    PublishSubscribe(&'static str, PublishSubscribeOpenOrCreateError),
    /// An event service could not be opened or created.
    Event(&'static str, EventOpenOrCreateError),
}

impl fmt::Display for ServiceError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::InvalidDomain(d) => {
                write!(f, "invalid domain {d:?}: 1 to 40 characters out of [a-z0-9_]")
            }
            Self::NodeName(name, e) => write!(f, "invalid iceoryx2 node name {name:?}: {e}"),
            Self::Node(e) => write!(f, "cannot create iceoryx2 node: {e}"),
            Self::PublishSubscribe(name, e) => write!(f, "cannot open service {name}: {e}"),
            Self::Event(name, e) => write!(f, "cannot open event service {name}: {e}"),
        }
    }
}

impl std::error::Error for ServiceError {}

/// The iceoryx2 resource domain of one stack instance.
#[derive(Debug, Clone)]
pub struct Domain {
    name: String,
    config: Config,
}

impl Domain {
    /// A domain named `name` (`[a-z0-9_]`, 1 to 40 characters). Its iceoryx2 resources are
    /// prefixed `<name>_`.
    pub fn new(name: &str) -> Result<Self, ServiceError> {
        let valid = !name.is_empty()
            && name.len() <= 40
            && name.bytes().all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_');
        if !valid {
            return Err(ServiceError::InvalidDomain(name.to_string()));
        }
        // The defaults, not `Config::global_config()`: the stack needs no iceoryx2 config file, and
        // the global one would warn on every start that there is none.
        let mut config = Config::default();
        let prefix = format!("{name}_");
        config.global.prefix =
            FileName::new(prefix.as_bytes()).map_err(|_| ServiceError::InvalidDomain(name.to_string()))?;
        Ok(Self { name: name.to_string(), config })
    }

    /// The domain's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The prefix of every file the domain's iceoryx2 resources use.
    pub fn resource_prefix(&self) -> String {
        format!("{}_", self.name)
    }

    /// The iceoryx2 configuration of the domain.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// Creates a node named `node_name` in the domain. The node does not install signal
    /// handlers: each process handles SIGINT and SIGTERM itself.
    pub fn node(&self, node_name: &str) -> Result<Node<ipc::Service>, ServiceError> {
        let name = NodeName::new(node_name).map_err(|e| ServiceError::NodeName(node_name.to_string(), e))?;
        NodeBuilder::new()
            .name(&name)
            .config(&self.config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(ServiceError::Node)
    }

    /// Removes the stale resources of every dead node of the domain (a process killed with
    /// SIGKILL leaves them behind). Returns how many dead nodes were found and how many could
    /// not be cleaned.
    pub fn remove_stale_resources(&self) -> (usize, usize) {
        let mut found = 0;
        let mut failed = 0;
        let _ = Node::<ipc::Service>::list(&self.config, |state| {
            if let NodeState::Dead(dead) = state {
                found += 1;
                if dead.try_remove_stale_resources().is_err() {
                    failed += 1;
                }
            }
            CallbackProgression::Continue
        });
        (found, failed)
    }

    /// Number of nodes of the domain whose process is alive.
    pub fn live_node_count(&self) -> usize {
        self.live_node_count_except(&[])
    }

    /// Number of nodes of the domain whose process is alive, but for those named in `except`
    /// (a `stack teleop` may wait in a domain for the stack to start).
    pub fn live_node_count_except(&self, except: &[&str]) -> usize {
        let mut count = 0;
        let _ = Node::<ipc::Service>::list(&self.config, |state| {
            if let NodeState::Alive(view) = &state {
                let name = view.details().as_ref().map(|d| d.name().as_str().to_string());
                if !name.is_some_and(|n| except.contains(&n.as_str())) {
                    count += 1;
                }
            }
            CallbackProgression::Continue
        });
        count
    }

    /// Removes the domain's global management segment (a node counter iceoryx2 keeps per domain
    /// and never removes), once no node of the domain is left. Returns whether it was removed.
    pub fn remove_global_segment_if_unused(&self) -> bool {
        if self.node_count() != 0 {
            return false;
        }
        // SAFETY: no node of the domain exists, so no process uses the segment. The function is
        // in iceoryx2's `testing` module (documentation-hidden) because removing the segment
        // under a live process would break it; the check above rules that out.
        unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&self.config).unwrap_or(false) }
    }

    /// Removes what dead processes left of the domain and, with no node left, its management
    /// segment (the end of a run). Returns the dead nodes found and those not cleaned.
    pub fn release(&self) -> (usize, usize) {
        let stale = self.remove_stale_resources();
        self.remove_global_segment_if_unused();
        stale
    }

    /// Files of the domain left in shared memory (`/dev/shm`) or in iceoryx2's directory, for
    /// tests and diagnostics.
    pub fn leftover_files(&self) -> Vec<std::path::PathBuf> {
        fn walk(dir: &std::path::Path, prefix: &str, out: &mut Vec<std::path::PathBuf>) {
            let Ok(entries) = std::fs::read_dir(dir) else { return };
            for entry in entries.flatten() {
                let path = entry.path();
                if path.is_dir() {
                    walk(&path, prefix, out);
                } else if entry.file_name().to_string_lossy().starts_with(prefix) {
                    out.push(path);
                }
            }
        }
        let prefix = self.resource_prefix();
        let mut out = Vec::new();
        walk(std::path::Path::new("/dev/shm"), &prefix, &mut out);
        let root = self.config.global.root_path().to_string();
        walk(std::path::Path::new(&root), &prefix, &mut out);
        out
    }

    /// Number of nodes (alive or dead) registered in the domain.
    pub fn node_count(&self) -> usize {
        let mut count = 0;
        let _ = Node::<ipc::Service>::list(&self.config, |_| {
            count += 1;
            CallbackProgression::Continue
        });
        count
    }

    /// Number of services existing in the domain.
    pub fn service_count(&self) -> usize {
        let mut count = 0;
        let _ = ipc::Service::list(&self.config, |_| {
            count += 1;
            CallbackProgression::Continue
        });
        count
    }
}

/// A publish-subscribe service of the stack.
pub type PubSub<T> = publish_subscribe::PortFactory<ipc::Service, T, ()>;
/// An event service of the stack.
pub type Event = event::PortFactory<ipc::Service>;

/// Quality of service of one publish-subscribe stream.
#[derive(Debug, Clone, Copy)]
struct Qos {
    buffer: usize,
    history: usize,
    max_subscribers: usize,
    borrowed: usize,
}

fn open_pubsub<T: core::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    name: &'static str,
    qos: Qos,
) -> Result<PubSub<T>, ServiceError> {
    let service_name: ServiceName = name.try_into().expect("service names are valid constants");
    node.service_builder(&service_name)
        .publish_subscribe::<T>()
        .max_publishers(1)
        .max_subscribers(qos.max_subscribers)
        .subscriber_max_buffer_size(qos.buffer)
        .history_size(qos.history)
        // The newest data wins: a slow reader loses old samples, the writer never blocks.
        .enable_safe_overflow(true)
        .subscriber_max_borrowed_samples(qos.borrowed)
        .max_nodes(16)
        .open_or_create()
        .map_err(|e| ServiceError::PublishSubscribe(name, e))
}

fn open_event(node: &Node<ipc::Service>, name: &'static str) -> Result<Event, ServiceError> {
    let service_name: ServiceName = name.try_into().expect("service names are valid constants");
    node.service_builder(&service_name)
        .event()
        .max_notifiers(2)
        .max_listeners(4)
        .max_nodes(16)
        .open_or_create()
        .map_err(|e| ServiceError::Event(name, e))
}

/// Buffer a control subscriber asks for [samples]: it only wants the newest.
pub const CONTROL_BUFFER: usize = 4;
/// Largest buffer a subscriber (the logger) may ask for on the sensor and command streams.
pub const LOG_BUFFER: usize = 2048;

/// Sensor frames: newest wins. Control subscribers ask for [`CONTROL_BUFFER`], the logger for
/// [`LOG_BUFFER`].
pub fn sensors(node: &Node<ipc::Service>) -> Result<PubSub<SensorFrame>, ServiceError> {
    open_pubsub(node, SENSORS, Qos { buffer: LOG_BUFFER, history: 0, max_subscribers: 4, borrowed: 2 })
}

/// Wake-up event of a new sensor frame.
pub fn sensors_event(node: &Node<ipc::Service>) -> Result<Event, ServiceError> {
    open_event(node, SENSORS)
}

/// Joint commands: one publisher only (a second one fails to attach), newest wins.
pub fn commands(node: &Node<ipc::Service>) -> Result<PubSub<JointCommand>, ServiceError> {
    open_pubsub(node, COMMANDS, Qos { buffer: LOG_BUFFER, history: 0, max_subscribers: 4, borrowed: 2 })
}

/// Wake-up event of a new joint command (used by the HAL in lockstep).
pub fn commands_event(node: &Node<ipc::Service>) -> Result<Event, ServiceError> {
    open_event(node, COMMANDS)
}

/// Plan requests: newest wins; a late worker gets the last request.
pub fn plan_requests(node: &Node<ipc::Service>) -> Result<PubSub<PlanRequest>, ServiceError> {
    open_pubsub(node, PLAN_REQUESTS, Qos { buffer: 4, history: 1, max_subscribers: 4, borrowed: 2 })
}

/// Wake-up event of a new plan request.
pub fn plan_requests_event(node: &Node<ipc::Service>) -> Result<Event, ServiceError> {
    open_event(node, PLAN_REQUESTS)
}

/// Previews: newest wins; a restarted rt-loop gets the last preview. A subscriber may hold three
/// previews at once (the one in use, the next one, and one being received).
pub fn previews(node: &Node<ipc::Service>) -> Result<PubSub<Preview>, ServiceError> {
    open_pubsub(node, PREVIEWS, Qos { buffer: 2, history: 1, max_subscribers: 4, borrowed: 3 })
}

/// The event of a restarted pattern worker ([`WORKER_RESTARTS`]).
pub fn worker_restarts_event(node: &Node<ipc::Service>) -> Result<Event, ServiceError> {
    open_event(node, WORKER_RESTARTS)
}

/// Wake-up event of a new preview (used by the rt-loop in lockstep only, to model the worker's
/// latency deterministically).
pub fn previews_event(node: &Node<ipc::Service>) -> Result<Event, ServiceError> {
    open_event(node, PREVIEWS)
}

/// Telemetry: every cycle, deep buffers for the logger.
pub fn telemetry(node: &Node<ipc::Service>) -> Result<PubSub<Telemetry>, ServiceError> {
    open_pubsub(node, TELEMETRY, Qos { buffer: TELEMETRY_BUFFER, history: 0, max_subscribers: 4, borrowed: 2 })
}

/// HAL status: every period.
pub fn hal_status(node: &Node<ipc::Service>) -> Result<PubSub<HalStatus>, ServiceError> {
    open_pubsub(node, HAL_STATUS, Qos { buffer: LOG_BUFFER, history: 1, max_subscribers: 4, borrowed: 2 })
}

/// Walk commands: the newest holds; a worker started (or restarted) after the command was sent
/// gets it from the history.
pub fn walk_commands(node: &Node<ipc::Service>) -> Result<PubSub<WalkCommandMessage>, ServiceError> {
    open_pubsub(node, WALK_COMMANDS, Qos { buffer: 16, history: 1, max_subscribers: 4, borrowed: 2 })
}

/// Simulation ground truth: every period, for logs and tests only.
pub fn ground_truth(node: &Node<ipc::Service>) -> Result<PubSub<GroundTruth>, ServiceError> {
    open_pubsub(node, GROUND_TRUTH, Qos { buffer: LOG_BUFFER, history: 1, max_subscribers: 4, borrowed: 2 })
}

/// Publishes `value` in a sample loaned from `publisher` (written once, in place, into shared
/// memory); returns whether the loan and the send succeeded. A failure drops the message, so
/// every caller counts it and reports it in its summary: nothing is lost without a trace.
pub fn publish<T: fmt::Debug + ZeroCopySend>(
    publisher: &iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>,
    value: T,
) -> bool {
    match publisher.loan_uninit() {
        Ok(sample) => sample.write_payload(value).send().is_ok(),
        Err(_) => false,
    }
}

/// A message type for which all-zero bytes are a valid value, so that it can be built in place in
/// a loaned sample ([`publish_in_place`]).
///
/// # Safety
/// Every field, recursively, must be a number or an array of numbers (no references, `bool`s,
/// enums or `NonZero`s), so that the all-zero bit pattern is a value of the type.
pub unsafe trait ZeroValid {}

// SAFETY: `Preview` is `u32`/`u64` counters and `PreviewSample`s of `f64`s and `u32`s.
unsafe impl ZeroValid for crate::Preview {}
// SAFETY: `WalkCommandMessage` is a `Header` of `u32`/`u64`s and three `f64`s.
unsafe impl ZeroValid for crate::WalkCommandMessage {}

/// Publishes a message built in place in a sample loaned from `publisher`: the sample is zeroed
/// in shared memory, `build` writes the message into it, and it is sent; nothing is built
/// elsewhere and copied (the zero-copy path of the large messages). Returns whether the loan and
/// the send succeeded; `build` is not called when the loan fails. As with [`publish`], the caller
/// counts a failure and reports it.
pub fn publish_in_place<T: fmt::Debug + ZeroCopySend + ZeroValid>(
    publisher: &iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>,
    build: impl FnOnce(&mut T),
) -> bool {
    let Ok(mut sample) = publisher.loan_uninit() else { return false };
    // SAFETY: the payload is zeroed first, and all-zero bytes are a value of `T` (`ZeroValid`).
    let mut sample = unsafe {
        core::ptr::write_bytes(sample.payload_mut().as_mut_ptr(), 0, 1);
        sample.assume_init()
    };
    build(sample.payload_mut());
    sample.send().is_ok()
}

/// [`Domain::release`] of the domain `name`: what the last process of a run whose supervisor
/// died does on its way out.
pub fn release_domain(name: &str) {
    if let Ok(domain) = Domain::new(name) {
        domain.release();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn domain_names_are_checked() {
        assert!(Domain::new("hrp4_test_1").is_ok());
        assert!(Domain::new("").is_err());
        assert!(Domain::new("Bad-Name").is_err());
        assert!(Domain::new(&"x".repeat(41)).is_err());
    }

    #[test]
    fn a_second_command_publisher_fails_to_attach() {
        let domain = Domain::new(&format!("unit_cmd_{}", std::process::id())).unwrap();
        {
            let node_a = domain.node("rt_loop").unwrap();
            let node_b = domain.node("rogue").unwrap();
            let service_a = commands(&node_a).unwrap();
            let _first = service_a.publisher_builder().create().unwrap();
            let service_b = commands(&node_b).unwrap();
            let second = service_b.publisher_builder().create();
            assert!(second.is_err(), "a second command publisher must be refused");
        }
        assert_nothing_left(&domain);
    }

    /// Removes the domain's global segment and checks that no file of it is left.
    fn assert_nothing_left(domain: &Domain) {
        assert!(domain.remove_global_segment_if_unused(), "the domain's global segment was in use");
        assert!(domain.leftover_files().is_empty(), "{:?}", domain.leftover_files());
    }

    #[test]
    fn a_sensor_frame_crosses_shared_memory_unchanged() {
        let domain = Domain::new(&format!("unit_sens_{}", std::process::id())).unwrap();
        {
            let node = domain.node("t").unwrap();
            let service = sensors(&node).unwrap();
            let publisher = service.publisher_builder().create().unwrap();
            let subscriber = service.subscriber_builder().create().unwrap();
            let mut frame = crate::SensorFrame::zeroed();
            frame.header.seq = 42;
            frame.joint_count = 2;
            frame.q[1] = 0.5;
            let sample = publisher.loan_uninit().unwrap().write_payload(frame);
            sample.send().unwrap();
            let received = subscriber.receive().unwrap().expect("one sample");
            assert_eq!(*received, frame);
        }
        assert_nothing_left(&domain);
    }

    #[test]
    fn a_preview_built_in_place_arrives_whole_and_starts_from_zero() {
        let domain = Domain::new(&format!("unit_prev_{}", std::process::id())).unwrap();
        {
            let node = domain.node("t").unwrap();
            let service = previews(&node).unwrap();
            let publisher = service.publisher_builder().create().unwrap();
            let subscriber = service.subscriber_builder().create().unwrap();
            // The first message fills every sample; the second writes only its header and one
            // sample, and must not show the first's (or any earlier slot's) numbers elsewhere.
            for round in 0..3u64 {
                assert!(publish_in_place(&publisher, |p: &mut crate::Preview| {
                    p.header = crate::Header::new();
                    p.header.seq = 2 * round + 1;
                    for (k, s) in p.samples.iter_mut().enumerate() {
                        s.com = [k as f64, 1.0, 0.8];
                        s.step = 9;
                    }
                    p.sample_count = crate::PREVIEW_CAPACITY as u32;
                }));
                let first = subscriber.receive().unwrap().expect("the first preview");
                assert_eq!(first.header.seq, 2 * round + 1);
                assert!(first.header.is_compatible());
                assert_eq!(first.samples[399].com, [399.0, 1.0, 0.8]);
                drop(first);
                assert!(publish_in_place(&publisher, |p: &mut crate::Preview| {
                    p.header = crate::Header::new();
                    p.header.seq = 2 * round + 2;
                    p.samples[5].omega = 3.5;
                }));
                let second = subscriber.receive().unwrap().expect("the second preview");
                assert_eq!(second.header.seq, 2 * round + 2);
                assert_eq!(second.samples[5].omega, 3.5);
                assert_eq!(second.sample_count, 0);
                assert!(second.samples.iter().all(|s| s.com == [0.0; 3] && s.step == 0));
            }
        }
        assert_nothing_left(&domain);
    }
}
