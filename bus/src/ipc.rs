//! The onav services on iceoryx2: one function per service, with its QoS fixed here.
//!
//! Every process of a run opens a [`Bus`] (one iceoryx2 node) under the run's prefix, read from
//! [`PREFIX_ENV`] (`ONAV_IOX_PREFIX`), so parallel tests and CI runs never share shared-memory
//! resources. The iceoryx2 configuration is built in code: no `iceoryx2.toml` is read and no
//! warning about a missing one is printed. Dead nodes (a process killed with `kill -9`) are
//! cleaned up when a bus opens, so a restarted process can open its services again.
//!
//! Each publish-subscribe service has a companion event service (`<service>/event`). A
//! [`Publisher::publish`] sends the sample (never blocking: safe overflow loses the oldest sample
//! of a full subscriber buffer) and then notifies the event, so a reader sleeping in
//! [`Subscriber::wait`] (or on a [`WaitSet`] with [`Subscriber::listener`] attached) wakes.
//! Safe overflow still reports success to the sender, so every [`Subscriber`] counts seq gaps
//! itself, per publisher ([`Subscriber::gaps`]).
//!
//! | service | payload | buffer | history | publishers | subscribers |
//! |---|---|---|---|---|---|
//! | `onav/mocap/frames` | [`MocapFrame`] | 512 | 1 | 4 | 16 |
//! | `onav/robot/cmd` | [`DriveCommand`] | 256 | 1 | 4 | 16 |
//! | `onav/robot/sent` | [`SentCommand`] | 256 | 1 | 4 | 16 |
//! | `onav/control/state` | [`NavState`] | 256 | 1 | 4 | 16 |
//! | `onav/control/timing` | [`TickTiming`] | 256 | 1 | 4 | 16 |
//! | `onav/trial/events` | [`TrialEvent`] | 64 | 16 | 16 | 16 |
//! | `onav/launch/health` | [`ProcessHealth`] | 16 | 1 | 2 | 16 |
//!
//! **Zero copy.** [`Publisher::loan`] lends a sample in shared memory that the publisher writes
//! in place (ingest parses each datagram straight into it) and [`Loan::send`]s; a subscriber's
//! [`Subscriber::latest_ref`] and [`Subscriber::try_recv_ref`] lend the received sample in place
//! ([`Received`]), so a 3 KiB [`MocapFrame`] goes from ingest's parser to the loop's law and the
//! logger's encoder with no copy. A sample is visible to readers only once sent and the
//! publisher cannot write it after, so a reader never sees a torn sample; seq and the publish
//! stamp are set by the bus at send, and gap accounting is the same as for every receive.
//!
//! **Receiving by value.** [`Subscriber::try_recv`] and [`Subscriber::latest`] return the
//! payload by value; [`Subscriber::try_recv_into`] and [`Subscriber::latest_into`] copy it
//! straight from shared memory into the caller's storage. `latest` reads every older sample's
//! seq in place (gap counting) and copies out only the newest. [`Publisher::publish`] copies
//! the caller's value into a sample (small payloads: commands, events).
//!
//! **Connecting.** A subscriber connects to a publisher that appeared since its last look on its
//! next receive ([`Subscriber::try_recv`], [`Subscriber::latest`] and their `_into` forms),
//! [`Subscriber::has_samples`] or [`Subscriber::wait`] (each looks). Measured with iceoryx2
//! 0.10: samples that a new publisher in *another process* sends before the subscriber has
//! looked once after it appeared can be lost, though the send reports a recipient (within one
//! process they arrive). So a new publisher notifies the event once when created, which makes
//! subscribers sleeping in [`Subscriber::wait`] look at once; a consumer that must not miss a
//! process's first samples looks (e.g. [`Subscriber::has_samples`]) once that process printed
//! `READY`, and every process opens its publishers before printing `READY`.
//!
//! Buffers hold at least 2.5 times what a logger draining every 100 ms sees at the highest rate
//! (2 kHz mocap, 1 kHz loop). iceoryx2's own log is quiet (errors only) unless `IOX2_LOG_LEVEL`
//! or an `iceoryx2=LEVEL` directive in `RUST_LOG` asks for more.
//!
//! **Service types.** [`Bus`], [`Publisher`] and [`Subscriber`] are generic over the iceoryx2
//! service type `S`, as iceoryx2's own ports are. The default, [`IpcService`], is what every
//! process uses: shared memory in `/dev/shm`, seen by every process under the same prefix
//! ([`Bus::open`], [`Bus::open_with_prefix`]). [`LocalService`] is the same ports on heap memory
//! of one process ([`Bus::open_local`]): tests of the bus's logic, or of a process body driven
//! from a test, run on it without touching `/dev/shm`, and leave nothing behind if they crash.
//! Only what crosses processes needs [`IpcService`]. The QoS, seq and gap accounting and the
//! wake-ups are the same code for both.
//!
//! ```
//! use onav_bus::ipc::Bus;
//! use onav_bus::DriveCommand;
//! use std::time::Duration;
//!
//! // In-process (nothing in /dev/shm); `Bus::open_with_prefix` is the same across processes.
//! // A prefix of this example's own (never the default `onav_`).
//! let prefix = onav_bus::prefix::OwnedPrefix::unique("ipcdoc");
//! let bus = Bus::open_local("doc", prefix.as_str())?;
//! let mut publisher = bus.cmd_publisher()?;
//! let mut subscriber = bus.cmd_subscriber()?;
//! let mut command = DriveCommand::default();
//! command.v = 0.5;
//! assert_eq!(publisher.publish(&mut command)?, 0);
//! assert!(subscriber.wait(Duration::from_secs(1))?);
//! assert_eq!(subscriber.latest()?.map(|c| c.v), Some(0.5));
//! # Ok::<(), onav_bus::ipc::BusError>(())
//! ```

use core::fmt::Debug;
use std::sync::Once;
use std::time::Duration;

use iceoryx2::config::Config;
use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};

pub use iceoryx2::prelude::{CallbackProgression, WaitSet, WaitSetAttachmentId, WaitSetGuard};
pub use iceoryx2::service::Service;
/// The iceoryx2 service type of every onav process: inter-process, in shared memory (the
/// default type parameter of [`Bus`], [`Publisher`] and [`Subscriber`]).
pub type IpcService = iceoryx2::service::ipc::Service;
/// The in-process iceoryx2 service type: the same ports on heap memory, no `/dev/shm` (tests of
/// the bus's own logic, and of a process body driven in one test process).
pub type LocalService = iceoryx2::service::local::Service;
/// A received sample of `T`, still in (shared) memory (released when dropped).
type ReceivedSample<S, T> = iceoryx2::sample::Sample<S, T, ()>;

use crate::clock::monotonic_ns;
use crate::payload::{
    DriveCommand, MocapFrame, NavState, ProcessHealth, SentCommand, TickTiming, TrialEvent,
};
use crate::service;

/// Environment variable holding the per-run iceoryx2 prefix; every process of a run reads it.
pub const PREFIX_ENV: &str = "ONAV_IOX_PREFIX";
/// The prefix used when [`PREFIX_ENV`] is unset.
pub const DEFAULT_PREFIX: &str = "onav_";
/// Suffix of the event service that accompanies each publish-subscribe service.
pub const EVENT_SUFFIX: &str = "/event";
/// Most publishers a [`Subscriber`] tracks seq numbers for at once.
const MAX_TRACKED_PUBLISHERS: usize = 16;

/// The QoS of one service; the first process to create a service fixes it, so only this module
/// chooses it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Qos {
    /// Samples a subscriber buffers before safe overflow drops the oldest.
    pub buffer: usize,
    /// Samples a late subscriber is handed on connecting (the newest ones).
    pub history: usize,
    /// Publishers that may coexist.
    pub max_publishers: usize,
    /// Subscribers that may coexist.
    pub max_subscribers: usize,
    /// Nodes (processes) that may have the service open at once.
    pub max_nodes: usize,
}

/// QoS of every service.
pub mod qos {
    use super::Qos;

    /// `onav/mocap/frames`: ingest, sim and replay may coexist (plus a test); up to 2 kHz.
    pub const MOCAP_FRAMES: Qos = Qos {
        buffer: 512,
        history: 1,
        max_publishers: 4,
        max_subscribers: 16,
        max_nodes: 32,
    };
    /// `onav/robot/cmd`, `onav/control/state`, `onav/control/timing`: the loop (plus replay or
    /// a test); up to 1 kHz.
    pub const LOOP_OUTPUT: Qos = Qos {
        buffer: 256,
        history: 1,
        max_publishers: 4,
        max_subscribers: 16,
        max_nodes: 32,
    };
    /// `onav/robot/sent`: the actuator (the drive, or the sim's Jackal; plus a test), at the
    /// stream rate (the loop's rate, up to 1 kHz, and keep-alives).
    pub const ROBOT_SENT: Qos = LOOP_OUTPUT;
    /// `onav/trial/events`: every process publishes, on change.
    pub const TRIAL_EVENTS: Qos = Qos {
        buffer: 64,
        history: 16,
        max_publishers: 16,
        max_subscribers: 16,
        max_nodes: 32,
    };
    /// `onav/launch/health`: the launcher, on change and every second; a late monitor gets the
    /// newest.
    pub const LAUNCH_HEALTH: Qos = Qos {
        buffer: 16,
        history: 1,
        max_publishers: 2,
        max_subscribers: 16,
        max_nodes: 32,
    };
}

/// A bus payload: a fixed-size `#[repr(C)]` value with a per-publisher seq and a publish stamp.
pub trait Payload: Copy + Debug + ZeroCopySend + 'static {
    /// The service the payload travels on.
    const SERVICE: &'static str;
    /// The service's QoS.
    const QOS: Qos;
    /// Publisher sequence number.
    fn seq(&self) -> u64;
    /// Sets the publisher sequence number.
    fn set_seq(&mut self, seq: u64);
    /// CLOCK_MONOTONIC ns at publish.
    fn stamp_ns(&self) -> u64;
    /// Sets the publish stamp.
    fn set_stamp_ns(&mut self, ns: u64);
}

/// `Payload` for a payload whose `seq` and publish stamp are plain fields.
macro_rules! stamped_payload {
    ($payload:ty, $service:ident, $qos:ident, $stamp:ident) => {
        impl Payload for $payload {
            const SERVICE: &'static str = service::$service;
            const QOS: Qos = qos::$qos;
            fn seq(&self) -> u64 {
                self.seq
            }
            fn set_seq(&mut self, seq: u64) {
                self.seq = seq;
            }
            fn stamp_ns(&self) -> u64 {
                self.$stamp
            }
            fn set_stamp_ns(&mut self, ns: u64) {
                self.$stamp = ns;
            }
        }
    };
}

stamped_payload!(MocapFrame, MOCAP_FRAMES, MOCAP_FRAMES, publish_time_ns);
stamped_payload!(DriveCommand, ROBOT_CMD, LOOP_OUTPUT, stamp_ns);
stamped_payload!(NavState, CONTROL_STATE, LOOP_OUTPUT, stamp_ns);
stamped_payload!(TrialEvent, TRIAL_EVENTS, TRIAL_EVENTS, stamp_ns);
stamped_payload!(ProcessHealth, LAUNCH_HEALTH, LAUNCH_HEALTH, stamp_ns);

/// [`TickTiming`] has no stamp of its own: its stamp is `publish_ns` (when the tick's
/// DriveCommand was sent), which the loop sets; publishing leaves it unchanged.
impl Payload for TickTiming {
    const SERVICE: &'static str = service::CONTROL_TIMING;
    const QOS: Qos = qos::LOOP_OUTPUT;
    fn seq(&self) -> u64 {
        self.seq
    }
    fn set_seq(&mut self, seq: u64) {
        self.seq = seq;
    }
    fn stamp_ns(&self) -> u64 {
        self.publish_ns
    }
    fn set_stamp_ns(&mut self, _ns: u64) {}
}

/// [`SentCommand`]'s stamp is the moment the velocity was written to the actuator, which the
/// actuator sets (the drive stamps a `TwistStamped` from the same read); publishing leaves it
/// unchanged.
impl Payload for SentCommand {
    const SERVICE: &'static str = service::ROBOT_SENT;
    const QOS: Qos = qos::ROBOT_SENT;
    fn seq(&self) -> u64 {
        self.seq
    }
    fn set_seq(&mut self, seq: u64) {
        self.seq = seq;
    }
    fn stamp_ns(&self) -> u64 {
        self.stamp_ns
    }
    fn set_stamp_ns(&mut self, _ns: u64) {}
}

/// What went wrong on the bus; every variant names the node or service and the failed step.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BusError {
    /// The prefix is not a valid iceoryx2 file name (letters, digits, `_`, `-`, `.`).
    #[error("invalid iceoryx2 prefix {prefix:?} (from {PREFIX_ENV} or the caller): {detail}")]
    InvalidPrefix {
        /// The refused prefix.
        prefix: String,
        /// iceoryx2's reason.
        detail: String,
    },
    /// The node name is not valid for iceoryx2.
    #[error("invalid node name {name:?}: {detail}")]
    InvalidNodeName {
        /// The refused name.
        name: String,
        /// iceoryx2's reason.
        detail: String,
    },
    /// The node could not be created.
    #[error("cannot create bus node {name:?} under prefix {prefix:?}: {detail}")]
    NodeCreate {
        /// The node's name.
        name: String,
        /// The prefix in use.
        prefix: String,
        /// iceoryx2's reason.
        detail: String,
    },
    /// The service name is not valid for iceoryx2.
    #[error("invalid service name {service:?}: {detail}")]
    InvalidServiceName {
        /// The refused name.
        service: String,
        /// iceoryx2's reason.
        detail: String,
    },
    /// The publish-subscribe service could not be opened or created (e.g. its QoS or payload
    /// type differs from what this build expects).
    #[error("cannot open service {service}: {detail}")]
    ServiceOpen {
        /// The service.
        service: &'static str,
        /// iceoryx2's reason.
        detail: String,
    },
    /// The companion event service could not be opened or created.
    #[error("cannot open event service of {service}: {detail}")]
    EventOpen {
        /// The service the event belongs to.
        service: &'static str,
        /// iceoryx2's reason.
        detail: String,
    },
    /// No publisher port (e.g. too many publishers already).
    #[error("cannot create a publisher on {service}: {detail}")]
    PublisherCreate {
        /// The service.
        service: &'static str,
        /// iceoryx2's reason.
        detail: String,
    },
    /// No subscriber port (e.g. too many subscribers already).
    #[error("cannot create a subscriber on {service}: {detail}")]
    SubscriberCreate {
        /// The service.
        service: &'static str,
        /// iceoryx2's reason.
        detail: String,
    },
    /// No notifier port on the event service.
    #[error("cannot create a notifier on the event of {service}: {detail}")]
    NotifierCreate {
        /// The service.
        service: &'static str,
        /// iceoryx2's reason.
        detail: String,
    },
    /// No listener port on the event service.
    #[error("cannot create a listener on the event of {service}: {detail}")]
    ListenerCreate {
        /// The service.
        service: &'static str,
        /// iceoryx2's reason.
        detail: String,
    },
    /// Sending a sample failed.
    #[error("cannot send on {service}: {detail}")]
    Send {
        /// The service.
        service: &'static str,
        /// iceoryx2's reason.
        detail: String,
    },
    /// No sample could be loaned (the publisher's loans are used up).
    #[error("cannot loan a sample on {service}: {detail}")]
    Loan {
        /// The service.
        service: &'static str,
        /// iceoryx2's reason.
        detail: String,
    },
    /// Receiving a sample failed.
    #[error("cannot receive on {service}: {detail}")]
    Receive {
        /// The service.
        service: &'static str,
        /// iceoryx2's reason.
        detail: String,
    },
    /// Waiting on the event service failed.
    #[error("cannot wait on the event of {service}: {detail}")]
    Wait {
        /// The service.
        service: &'static str,
        /// iceoryx2's reason.
        detail: String,
    },
    /// Updating a port's connections failed.
    #[error("cannot update the connections of {service}: {detail}")]
    Connections {
        /// The service.
        service: &'static str,
        /// iceoryx2's reason.
        detail: String,
    },
    /// A WaitSet could not be created.
    #[error("cannot create a WaitSet: {detail}")]
    WaitSetCreate {
        /// iceoryx2's reason.
        detail: String,
    },
}

static LOG_LEVEL: Once = Once::new();

/// Sets iceoryx2's log level once per process: `IOX2_LOG_LEVEL` if set, else an `iceoryx2=LEVEL`
/// directive of `RUST_LOG`, else errors only.
fn quiet_iceoryx2_log() {
    LOG_LEVEL.call_once(|| {
        let from_rust_log = std::env::var("RUST_LOG").ok().and_then(|v| {
            v.split(',').find_map(|directive| {
                let (target, level) = directive.split_once('=')?;
                (target.trim() == "iceoryx2").then(|| level.trim().to_ascii_lowercase())
            })
        });
        let fallback = match from_rust_log.as_deref() {
            Some("trace") => LogLevel::Trace,
            Some("debug") => LogLevel::Debug,
            Some("info") => LogLevel::Info,
            Some("warn") => LogLevel::Warn,
            Some("off") => LogLevel::Fatal,
            _ => LogLevel::Error,
        };
        set_log_level_from_env_or(fallback);
    });
}

/// The iceoryx2 configuration of a run: defaults, the run's prefix, dead-node cleanup on.
fn config_for(prefix: &str) -> Result<Config, BusError> {
    let mut config = Config::default();
    config.global.prefix =
        FileName::new(prefix.as_bytes()).map_err(|e| BusError::InvalidPrefix {
            prefix: prefix.to_string(),
            detail: format!("{e:?}"),
        })?;
    config.global.node.cleanup_dead_nodes_on_creation = true;
    config.global.node.cleanup_dead_nodes_on_destruction = true;
    config.global.service.cleanup_dead_nodes_on_open = true;
    Ok(config)
}

/// The prefix of this run: [`PREFIX_ENV`] if set and non-empty, else [`DEFAULT_PREFIX`].
pub fn run_prefix() -> String {
    match std::env::var(PREFIX_ENV) {
        Ok(p) if !p.is_empty() => p,
        _ => DEFAULT_PREFIX.to_string(),
    }
}

/// A fresh inter-process WaitSet (signal handling left to the process) to attach
/// [`Subscriber::listener`]s to; [`Bus::waitset`] makes one of any bus's service type.
pub fn waitset() -> Result<WaitSet<IpcService>, BusError> {
    waitset_of::<IpcService>()
}

/// A fresh WaitSet of service type `S` (signal handling left to the process).
fn waitset_of<S: Service>() -> Result<WaitSet<S>, BusError> {
    WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<S>()
        .map_err(|e| BusError::WaitSetCreate {
            detail: e.to_string(),
        })
}

/// One process's handle on the bus: an iceoryx2 node under the run's prefix, of service type
/// `S` (inter-process unless a test asks for [`LocalService`]).
pub struct Bus<S: Service = IpcService> {
    node: Node<S>,
    prefix: String,
    dead_nodes_cleaned: u64,
}

impl<S: Service> Debug for Bus<S> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Bus")
            .field("node", &self.node.name())
            .field("prefix", &self.prefix)
            .field("dead_nodes_cleaned", &self.dead_nodes_cleaned)
            .finish()
    }
}

/// The inter-process bus every onav process opens.
impl Bus {
    /// Node `name` under the prefix from [`PREFIX_ENV`] ([`DEFAULT_PREFIX`] when unset); dead
    /// nodes are cleaned at open.
    pub fn open(name: &str) -> Result<Bus, BusError> {
        Bus::open_with_prefix(name, &run_prefix())
    }

    /// Node `name` under an explicit prefix (tests use a unique one each).
    pub fn open_with_prefix(name: &str, prefix: &str) -> Result<Bus, BusError> {
        Bus::open_as(name, prefix)
    }
}

/// The in-process bus: nothing in `/dev/shm`, nothing another process can see.
impl Bus<LocalService> {
    /// Node `name` of the in-process bus under `prefix` (which keeps the threads of one test
    /// process apart, as it keeps processes apart on the inter-process bus).
    pub fn open_local(name: &str, prefix: &str) -> Result<Bus<LocalService>, BusError> {
        Bus::open_as(name, prefix)
    }
}

impl<S: Service> Bus<S> {
    /// Node `name` under `prefix` on service type `S` (`Bus::<LocalService>::open_as`, or in
    /// code generic over the service type); [`Bus::open_with_prefix`] and [`Bus::open_local`]
    /// are this for the two service types.
    pub fn open_as(name: &str, prefix: &str) -> Result<Bus<S>, BusError> {
        quiet_iceoryx2_log();
        let config = config_for(prefix)?;
        let node_name = NodeName::new(name).map_err(|e| BusError::InvalidNodeName {
            name: name.to_string(),
            detail: format!("{e:?}"),
        })?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<S>()
            .map_err(|e| BusError::NodeCreate {
                name: name.to_string(),
                prefix: prefix.to_string(),
                detail: e.to_string(),
            })?;
        // Creation already cleaned dead nodes once; a second pass counts what is left and
        // catches nodes that died while we were starting.
        let mut dead = 0u64;
        let _ = Node::<S>::list(&config, |state| {
            if let NodeState::Dead(view) = state {
                if view.try_remove_stale_resources().is_ok() {
                    dead += 1;
                }
            }
            CallbackProgression::Continue
        });
        Ok(Bus {
            node,
            prefix: prefix.to_string(),
            dead_nodes_cleaned: dead,
        })
    }

    /// The iceoryx2 prefix this bus lives under.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// Dead nodes whose resources this open removed (after iceoryx2's own cleanup at creation).
    pub fn dead_nodes_cleaned(&self) -> u64 {
        self.dead_nodes_cleaned
    }

    /// The underlying iceoryx2 node (for services this module does not define; there should be
    /// none on the onav bus).
    pub fn node(&self) -> &Node<S> {
        &self.node
    }

    /// A fresh WaitSet of this bus's service type (signal handling left to the process) to
    /// attach [`Subscriber::listener`]s to.
    pub fn waitset(&self) -> Result<WaitSet<S>, BusError> {
        waitset_of::<S>()
    }

    fn open_service<T: Payload>(&self) -> Result<Ports<S, T>, BusError> {
        let qos = T::QOS;
        let name = ServiceName::new(T::SERVICE).map_err(|e| BusError::InvalidServiceName {
            service: T::SERVICE.to_string(),
            detail: format!("{e:?}"),
        })?;
        let event_name_text = format!("{}{EVENT_SUFFIX}", T::SERVICE);
        let event_name =
            ServiceName::new(&event_name_text).map_err(|e| BusError::InvalidServiceName {
                service: event_name_text.clone(),
                detail: format!("{e:?}"),
            })?;
        let pubsub = self
            .node
            .service_builder(&name)
            .publish_subscribe::<T>()
            .enable_safe_overflow(true)
            .subscriber_max_buffer_size(qos.buffer)
            .subscriber_max_borrowed_samples(2)
            .history_size(qos.history)
            .max_publishers(qos.max_publishers)
            .max_subscribers(qos.max_subscribers)
            .max_nodes(qos.max_nodes)
            .open_or_create()
            .map_err(|e| BusError::ServiceOpen {
                service: T::SERVICE,
                detail: e.to_string(),
            })?;
        let event = self
            .node
            .service_builder(&event_name)
            .event()
            .max_notifiers(qos.max_publishers)
            .max_listeners(qos.max_subscribers)
            .max_nodes(qos.max_nodes)
            .open_or_create()
            .map_err(|e| BusError::EventOpen {
                service: T::SERVICE,
                detail: e.to_string(),
            })?;
        Ok(Ports { pubsub, event })
    }

    /// A publisher of `T` on its service (generic form of the per-service functions).
    pub fn publisher<T: Payload>(&self) -> Result<Publisher<T, S>, BusError> {
        let ports = self.open_service::<T>()?;
        let port =
            ports
                .pubsub
                .publisher_builder()
                .create()
                .map_err(|e| BusError::PublisherCreate {
                    service: T::SERVICE,
                    detail: e.to_string(),
                })?;
        let notifier =
            ports
                .event
                .notifier_builder()
                .create()
                .map_err(|e| BusError::NotifierCreate {
                    service: T::SERVICE,
                    detail: e.to_string(),
                })?;
        // Wake sleeping subscribers so they connect to this publisher before it first sends
        // (see the module doc: iceoryx2 drops what a new publisher sends before that).
        let notify_failures = u64::from(notifier.notify().is_err());
        Ok(Publisher {
            port,
            notifier,
            next_seq: 0,
            notify_failures,
            _ports: ports,
        })
    }

    /// A subscriber of `T` on its service (generic form of the per-service functions), with
    /// the service's full buffer and history.
    pub fn subscriber<T: Payload>(&self) -> Result<Subscriber<T, S>, BusError> {
        let ports = self.open_service::<T>()?;
        let port = ports
            .pubsub
            .subscriber_builder()
            .buffer_size(T::QOS.buffer)
            .create()
            .map_err(|e| BusError::SubscriberCreate {
                service: T::SERVICE,
                detail: e.to_string(),
            })?;
        let listener =
            ports
                .event
                .listener_builder()
                .create()
                .map_err(|e| BusError::ListenerCreate {
                    service: T::SERVICE,
                    detail: e.to_string(),
                })?;
        Ok(Subscriber {
            port,
            listener,
            tracks: [None; MAX_TRACKED_PUBLISHERS],
            use_clock: 0,
            gaps: 0,
            received: 0,
            _ports: ports,
        })
    }

    /// Publisher of [`MocapFrame`]s on `onav/mocap/frames`.
    pub fn mocap_publisher(&self) -> Result<Publisher<MocapFrame, S>, BusError> {
        self.publisher()
    }
    /// Subscriber of [`MocapFrame`]s on `onav/mocap/frames`.
    pub fn mocap_subscriber(&self) -> Result<Subscriber<MocapFrame, S>, BusError> {
        self.subscriber()
    }
    /// Publisher of [`DriveCommand`]s on `onav/robot/cmd`.
    pub fn cmd_publisher(&self) -> Result<Publisher<DriveCommand, S>, BusError> {
        self.publisher()
    }
    /// Subscriber of [`DriveCommand`]s on `onav/robot/cmd`.
    pub fn cmd_subscriber(&self) -> Result<Subscriber<DriveCommand, S>, BusError> {
        self.subscriber()
    }
    /// Publisher of [`SentCommand`]s on `onav/robot/sent` (the actuator: the drive, or the
    /// sim's Jackal).
    pub fn sent_publisher(&self) -> Result<Publisher<SentCommand, S>, BusError> {
        self.publisher()
    }
    /// Subscriber of [`SentCommand`]s on `onav/robot/sent`.
    pub fn sent_subscriber(&self) -> Result<Subscriber<SentCommand, S>, BusError> {
        self.subscriber()
    }
    /// Publisher of [`NavState`]s on `onav/control/state`.
    pub fn state_publisher(&self) -> Result<Publisher<NavState, S>, BusError> {
        self.publisher()
    }
    /// Subscriber of [`NavState`]s on `onav/control/state`.
    pub fn state_subscriber(&self) -> Result<Subscriber<NavState, S>, BusError> {
        self.subscriber()
    }
    /// Publisher of [`TickTiming`]s on `onav/control/timing`.
    pub fn timing_publisher(&self) -> Result<Publisher<TickTiming, S>, BusError> {
        self.publisher()
    }
    /// Subscriber of [`TickTiming`]s on `onav/control/timing`.
    pub fn timing_subscriber(&self) -> Result<Subscriber<TickTiming, S>, BusError> {
        self.subscriber()
    }
    /// Publisher of [`TrialEvent`]s on `onav/trial/events`.
    pub fn events_publisher(&self) -> Result<Publisher<TrialEvent, S>, BusError> {
        self.publisher()
    }
    /// Subscriber of [`TrialEvent`]s on `onav/trial/events`.
    pub fn events_subscriber(&self) -> Result<Subscriber<TrialEvent, S>, BusError> {
        self.subscriber()
    }
    /// Publisher of [`ProcessHealth`] on `onav/launch/health` (the launcher).
    pub fn health_publisher(&self) -> Result<Publisher<ProcessHealth, S>, BusError> {
        self.publisher()
    }
    /// Subscriber of [`ProcessHealth`] on `onav/launch/health` (monitors).
    pub fn health_subscriber(&self) -> Result<Subscriber<ProcessHealth, S>, BusError> {
        self.subscriber()
    }
}

/// The two services behind one payload, kept open as long as a port uses them.
struct Ports<S: Service, T: Payload> {
    pubsub: publish_subscribe::PortFactory<S, T, ()>,
    event: event::PortFactory<S>,
}

/// A publisher of one payload type; numbers its samples and wakes sleeping readers.
pub struct Publisher<T: Payload, S: Service = IpcService> {
    port: iceoryx2::port::publisher::Publisher<S, T, ()>,
    notifier: Notifier<S>,
    next_seq: u64,
    notify_failures: u64,
    _ports: Ports<S, T>,
}

impl<T: Payload, S: Service> Debug for Publisher<T, S> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Publisher")
            .field("service", &T::SERVICE)
            .field("next_seq", &self.next_seq)
            .finish()
    }
}

impl<T: Payload, S: Service> Publisher<T, S> {
    /// Sets seq (per publisher, from 0, no gaps) and the publish stamp (CLOCK_MONOTONIC now),
    /// sends (never blocks: safe overflow), then notifies the service's event so sleeping
    /// readers wake. Returns the seq. A failed notification is counted
    /// ([`Publisher::notify_failures`]), not returned: the sample itself went out.
    pub fn publish(&mut self, value: &mut T) -> Result<u64, BusError> {
        let seq = self.next_seq;
        value.set_seq(seq);
        value.set_stamp_ns(monotonic_ns());
        self.port.send_copy(*value).map_err(|e| BusError::Send {
            service: T::SERVICE,
            detail: e.to_string(),
        })?;
        self.next_seq += 1;
        if self.notifier.notify().is_err() {
            self.notify_failures += 1;
        }
        Ok(seq)
    }

    /// Lends a sample in shared memory to write in place: the zero-copy publish. The sample
    /// starts as `T::default()` (a reused chunk never shows a reader an older sample's bytes);
    /// write it through the guard, then [`Loan::send`] sets seq and the publish stamp, sends and
    /// notifies as [`Publisher::publish`] does. A loan dropped unsent goes back to the pool,
    /// never seen by a subscriber, so a reader never sees a half-written (torn) sample: it sees
    /// a sample only once it is sent, and the publisher cannot touch it after.
    ///
    /// ```
    /// # use onav_bus::ipc::Bus;
    /// # let prefix = onav_bus::prefix::OwnedPrefix::unique("loandoc");
    /// # let bus = Bus::open_local("doc", prefix.as_str())?;
    /// let mut publisher = bus.mocap_publisher()?;
    /// let mut subscriber = bus.mocap_subscriber()?;
    /// let mut loan = publisher.loan()?;
    /// loan.frame_number = 7;
    /// let written: *const onav_bus::MocapFrame = &*loan;
    /// assert_eq!(loan.send()?, 0);
    /// let frame = subscriber.latest_ref()?.expect("sent");
    /// // The subscriber reads the very bytes the publisher wrote: no copy in between.
    /// assert_eq!((frame.frame_number, &*frame as *const _), (7, written));
    /// # Ok::<(), onav_bus::ipc::BusError>(())
    /// ```
    pub fn loan(&mut self) -> Result<Loan<'_, T, S>, BusError>
    where
        T: Default,
    {
        let sample = self
            .port
            .loan_uninit()
            .map_err(|e| BusError::Loan {
                service: T::SERVICE,
                detail: e.to_string(),
            })?
            .write_payload(T::default());
        Ok(Loan {
            sample,
            publisher: self,
        })
    }

    /// The seq the next publish will carry (= samples published so far).
    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }

    /// Notifications that failed after a successful send.
    pub fn notify_failures(&self) -> u64 {
        self.notify_failures
    }

    /// Connects subscribers that appeared since the last publish and hands them the history
    /// (a publish does this too; call it when publishing rarely, e.g. trial events).
    pub fn update_connections(&self) -> Result<(), BusError> {
        self.port
            .update_connections()
            .map_err(|e| BusError::Connections {
                service: T::SERVICE,
                detail: e.to_string(),
            })
    }

    /// The service this publisher sends on.
    pub fn service(&self) -> &'static str {
        T::SERVICE
    }
}

/// A sample lent by [`Publisher::loan`]: the payload in shared memory, written in place
/// through `DerefMut`, then [`Loan::send`]. Dropped unsent, it goes back to the pool unseen.
pub struct Loan<'p, T: Payload, S: Service = IpcService> {
    sample: iceoryx2::sample_mut::SampleMut<S, T, ()>,
    publisher: &'p mut Publisher<T, S>,
}

impl<T: Payload, S: Service> Debug for Loan<'_, T, S> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Loan")
            .field("service", &T::SERVICE)
            .field("next_seq", &self.publisher.next_seq)
            .finish()
    }
}

impl<T: Payload, S: Service> core::ops::Deref for Loan<'_, T, S> {
    type Target = T;
    #[inline]
    fn deref(&self) -> &T {
        self.sample.payload()
    }
}

impl<T: Payload, S: Service> core::ops::DerefMut for Loan<'_, T, S> {
    #[inline]
    fn deref_mut(&mut self) -> &mut T {
        self.sample.payload_mut()
    }
}

impl<T: Payload, S: Service> Loan<'_, T, S> {
    /// Sets seq (per publisher, from 0, no gaps) and the publish stamp (CLOCK_MONOTONIC now)
    /// in place, sends the sample (never blocks: safe overflow), then notifies the service's
    /// event; returns the seq. As [`Publisher::publish`], without the copy.
    #[inline]
    pub fn send(mut self) -> Result<u64, BusError> {
        let seq = self.publisher.next_seq;
        let payload = self.sample.payload_mut();
        payload.set_seq(seq);
        payload.set_stamp_ns(monotonic_ns());
        self.sample.send().map_err(|e| BusError::Send {
            service: T::SERVICE,
            detail: e.to_string(),
        })?;
        self.publisher.next_seq += 1;
        if self.publisher.notifier.notify().is_err() {
            self.publisher.notify_failures += 1;
        }
        Ok(seq)
    }
}

/// A received sample, still in shared memory, read in place through `Deref` (no copy); the
/// sample goes back to its publisher's pool when this is dropped. Hold it no longer than
/// needed: a subscriber may borrow at most two samples at once.
pub struct Received<T: Payload, S: Service = IpcService>(ReceivedSample<S, T>);

impl<T: Payload, S: Service> Debug for Received<T, S> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_tuple("Received").field(self.0.payload()).finish()
    }
}

impl<T: Payload, S: Service> core::ops::Deref for Received<T, S> {
    type Target = T;
    #[inline]
    fn deref(&self) -> &T {
        self.0.payload()
    }
}

/// The last seq seen from one publisher.
#[derive(Clone, Copy)]
struct Track {
    publisher: UniquePublisherId,
    last_seq: u64,
    last_use: u64,
}

/// A subscriber of one payload type; counts seq gaps per publisher.
pub struct Subscriber<T: Payload, S: Service = IpcService> {
    port: iceoryx2::port::subscriber::Subscriber<S, T, ()>,
    listener: Listener<S>,
    tracks: [Option<Track>; MAX_TRACKED_PUBLISHERS],
    use_clock: u64,
    gaps: u64,
    received: u64,
    _ports: Ports<S, T>,
}

impl<T: Payload, S: Service> Debug for Subscriber<T, S> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Subscriber")
            .field("service", &T::SERVICE)
            .field("received", &self.received)
            .field("gaps", &self.gaps)
            .finish()
    }
}

impl<T: Payload, S: Service> Subscriber<T, S> {
    /// Takes the next sample off the buffer (if any), counting it and its seq gap; the sample
    /// stays in shared memory until dropped, so a caller copies the payload at most once.
    #[inline]
    fn receive_sample(&mut self) -> Result<Option<ReceivedSample<S, T>>, BusError> {
        let sample = self.port.receive().map_err(|e| BusError::Receive {
            service: T::SERVICE,
            detail: e.to_string(),
        })?;
        if let Some(sample) = &sample {
            self.received += 1;
            self.account(sample.header().publisher_id(), sample.payload().seq());
        }
        Ok(sample)
    }

    /// The next sample in order, if any; counts seq gaps per publisher.
    ///
    /// Copies the payload out of shared memory; [`Subscriber::try_recv_into`] copies it
    /// straight into the caller's storage instead (for [`MocapFrame`], 3 KiB).
    #[inline]
    pub fn try_recv(&mut self) -> Result<Option<T>, BusError> {
        let Some(sample) = self.receive_sample()? else {
            return Ok(None);
        };
        // A tail expression: the copy lands in the return value, then `sample` is released.
        Ok(Some(*sample.payload()))
    }

    /// Like [`Subscriber::try_recv`], but writes the next sample into `dst` (one copy, out of
    /// shared memory into `dst`); returns whether there was one (`dst` is left unchanged when
    /// not).
    #[inline]
    pub fn try_recv_into(&mut self, dst: &mut T) -> Result<bool, BusError> {
        match self.receive_sample()? {
            Some(sample) => {
                *dst = *sample.payload();
                Ok(true)
            }
            None => Ok(false),
        }
    }

    /// Like [`Subscriber::try_recv`], but lends the sample in place instead of copying it out
    /// (the logger's drain): seq gaps are counted as for every receive.
    #[inline]
    pub fn try_recv_ref(&mut self) -> Result<Option<Received<T, S>>, BusError> {
        Ok(self.receive_sample()?.map(Received))
    }

    /// Like [`Subscriber::latest`], but lends the newest pending sample in place instead of
    /// copying it out (the loop's newest-frame read): every older sample is counted (seq gaps
    /// included) and released; `None` when nothing was pending.
    #[inline]
    pub fn latest_ref(&mut self) -> Result<Option<Received<T, S>>, BusError> {
        Ok(self.newest_sample()?.map(Received))
    }

    /// Drains every pending sample and returns the newest (`None` when nothing was pending).
    ///
    /// Every sample drained is counted (seq gaps included), read in place; only the newest is
    /// copied out. [`Subscriber::latest_into`] copies it straight into the caller's storage.
    #[inline]
    pub fn latest(&mut self) -> Result<Option<T>, BusError> {
        let Some(sample) = self.newest_sample()? else {
            return Ok(None);
        };
        Ok(Some(*sample.payload()))
    }

    /// Like [`Subscriber::latest`], but writes the newest pending sample into `dst` (one copy);
    /// returns whether there was one (`dst` is left unchanged when nothing was pending).
    #[inline]
    pub fn latest_into(&mut self, dst: &mut T) -> Result<bool, BusError> {
        match self.newest_sample()? {
            Some(sample) => {
                *dst = *sample.payload();
                Ok(true)
            }
            None => Ok(false),
        }
    }

    /// Drains the buffer, keeping only the newest sample borrowed (the QoS allows two borrowed
    /// at once: the newest so far while the next is received). Ends with one receive that finds
    /// the buffer empty: iceoryx2 0.10 has no cheaper way to know ([`Subscriber::has_samples`]
    /// takes the same locks as a receive).
    #[inline]
    fn newest_sample(&mut self) -> Result<Option<ReceivedSample<S, T>>, BusError> {
        let mut newest = None;
        while let Some(sample) = self.receive_sample()? {
            // Assigning drops (releases) the previous newest.
            newest = Some(sample);
        }
        Ok(newest)
    }

    /// Sleeps on the service's event until a sample is pending or `timeout` passes; returns
    /// whether a sample is pending. Returns at once when one already is, and early when a
    /// signal interrupts the sleep (so a process whose SIGINT handler sets a stop flag sees it
    /// at once, rather than an error).
    pub fn wait(&mut self, timeout: Duration) -> Result<bool, BusError> {
        let deadline =
            monotonic_ns().saturating_add(timeout.as_nanos().min(u64::MAX as u128) as u64);
        loop {
            if self.has_samples()? {
                return Ok(true);
            }
            // Old notifications (for samples already taken) must not end the wait.
            self.take_notifications()?;
            if self.has_samples()? {
                return Ok(true);
            }
            let now = monotonic_ns();
            if now >= deadline {
                return Ok(false);
            }
            // Whole microseconds, rounded up: iceoryx2 0.10 hands the timeout to SO_RCVTIMEO
            // as a timeval, where less than 1 us truncates to 0, which means "no timeout": a
            // wait with under 1 us left would sleep until the next sample, forever if none
            // comes.
            let left_us = (deadline - now).div_ceil(1_000);
            match self
                .listener
                .timed_wait(|_| {}, Duration::from_micros(left_us))
            {
                Ok(_) => {}
                Err(ListenerWaitError::InterruptSignal) => return self.has_samples(),
                Err(e) => {
                    return Err(BusError::Wait {
                        service: T::SERVICE,
                        detail: e.to_string(),
                    })
                }
            }
        }
    }

    /// Whether a sample is pending.
    pub fn has_samples(&self) -> Result<bool, BusError> {
        self.port.has_samples().map_err(|e| BusError::Receive {
            service: T::SERVICE,
            detail: e.to_string(),
        })
    }

    /// Consumes pending wake-up notifications without blocking (after a [`WaitSet`] woke on
    /// [`Subscriber::listener`]); returns how many there were.
    pub fn take_notifications(&self) -> Result<u64, BusError> {
        self.listener.try_wait(|_| {}).map_err(|e| BusError::Wait {
            service: T::SERVICE,
            detail: e.to_string(),
        })
    }

    /// The event listener that wakes on every publish, to attach to a [`WaitSet`]
    /// (`waitset.attach_notification(subscriber.listener())`); after a wake, call
    /// [`Subscriber::take_notifications`] and then receive.
    pub fn listener(&self) -> &Listener<S> {
        &self.listener
    }

    /// Samples lost (seq gaps, summed over publishers) since this subscriber was created.
    pub fn gaps(&self) -> u64 {
        self.gaps
    }

    /// Samples received since this subscriber was created.
    pub fn received(&self) -> u64 {
        self.received
    }

    /// The service this subscriber reads.
    pub fn service(&self) -> &'static str {
        T::SERVICE
    }

    fn account(&mut self, publisher: UniquePublisherId, seq: u64) {
        self.use_clock += 1;
        let now = self.use_clock;
        if let Some(track) = self
            .tracks
            .iter_mut()
            .flatten()
            .find(|t| t.publisher == publisher)
        {
            if seq > track.last_seq + 1 {
                self.gaps += seq - track.last_seq - 1;
            }
            track.last_seq = seq;
            track.last_use = now;
            return;
        }
        // A publisher not seen before: the first sample seen starts its count (samples sent
        // before this subscriber connected are not losses). Evict the least recently used.
        let slot = match self.tracks.iter().position(Option::is_none) {
            Some(free) => free,
            None => self
                .tracks
                .iter()
                .enumerate()
                .min_by_key(|(_, t)| t.map_or(0, |t| t.last_use))
                .map_or(0, |(i, _)| i),
        };
        self.tracks[slot] = Some(Track {
            publisher,
            last_seq: seq,
            last_use: now,
        });
    }
}
