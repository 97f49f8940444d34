//! The ROS 2 side: a DDS writer of `geometry_msgs/msg/Twist` or `TwistStamped` on
//! `rt/<namespace>/<topic>`, made with `ros2-client` (pure Rust DDS, no ROS installation).
//!
//! `ros2-client`'s [`Context`] opens the DDS domain participant and creates the topic with the
//! ROS 2 conventions (the `rt/` prefix, the `pkg::msg::dds_::Type_` type name, the ROS QoS
//! profile). The writer itself is made on that participant through `ros2-client`'s RustDDS
//! escape hatch ([`ros2_client::dds::rustdds`]), because the drive needs what `ros2-client`'s
//! own `Publisher` does not expose: waiting for the readers' acknowledgement of the last zero
//! before the process exits ([`CmdVelPublisher::wait_for_acknowledgments`]).
//!
//! QoS: reliable (or best effort) by config, keep last `history_depth` (1), volatile. A write
//! never blocks: when the reliable send window is full (a reader that stopped acknowledging)
//! the write fails at once and is counted by the caller.

use std::time::Duration;

use ros2_client::dds::rustdds;
use ros2_client::qos::{Durability, History, QosProfile, WhenFull};
use ros2_client::{Context, ContextOptions, MessageTypeName};
use std::cell::Cell;

use rustdds::no_key::DataWriterCdr;
use rustdds::QosPolicies;
use rustdds::{DataWriterStatus, StatusEvented};

use crate::config::{DriveConfig, MessageType, Reliability};
use crate::msg::{Header, Time, Twist, TwistStamped};
use crate::stream::Velocity;

/// Why the DDS writer could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum DdsOpenError {
    /// The DDS domain participant could not be created (sockets, domain id).
    #[error("cannot join DDS domain {domain_id}: {detail}")]
    Participant {
        /// The domain.
        domain_id: u16,
        /// ros2-client's reason.
        detail: String,
    },
    /// The topic could not be created.
    #[error("cannot create DDS topic {topic}: {detail}")]
    Topic {
        /// The DDS topic name.
        topic: String,
        /// ros2-client's reason.
        detail: String,
    },
    /// The DDS publisher or writer could not be created.
    #[error("cannot create a DDS writer on {topic}: {detail}")]
    Writer {
        /// The DDS topic name.
        topic: String,
        /// RustDDS's reason.
        detail: String,
    },
}

/// Why one velocity could not be written.
#[derive(Debug, thiserror::Error)]
pub enum DdsWriteError {
    /// The reliable send window is full (a matched reader stopped acknowledging).
    #[error("DDS write on {topic} would block: send window full")]
    WouldBlock {
        /// The DDS topic name.
        topic: String,
    },
    /// Any other failure of the writer.
    #[error("DDS write on {topic} failed: {detail}")]
    Failed {
        /// The DDS topic name.
        topic: String,
        /// RustDDS's reason.
        detail: String,
    },
}

enum Writer {
    Twist(DataWriterCdr<Twist>),
    Stamped(DataWriterCdr<TwistStamped>),
}

/// The velocity writer on `rt/<namespace>/<topic>`.
pub struct CmdVelPublisher {
    writer: Writer,
    frame_id: String,
    topic: String,
    message: MessageType,
    domain_id: u16,
    matched: Cell<usize>,
    // Last: the participant outlives the writer made on it.
    _context: Context,
}

impl std::fmt::Debug for CmdVelPublisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CmdVelPublisher")
            .field("topic", &self.topic)
            .field("message", &self.message)
            .field("domain_id", &self.domain_id)
            .finish()
    }
}

/// The ROS QoS profile of the velocity topic: reliability by config, keep last `depth`,
/// volatile, never blocking a write.
pub fn qos_profile(reliability: Reliability, depth: usize) -> QosProfile {
    let base = QosProfile::publisher_default()
        .durability(Durability::Volatile)
        .history(History::KeepLast {
            depth: depth.max(1),
        });
    match reliability {
        Reliability::Reliable => base.reliability_reliable(WhenFull::Fail),
        Reliability::BestEffort => base.reliability_best_effort(),
    }
}

/// A ros2-client context on `domain_id`.
pub fn open_context(domain_id: u16) -> Result<Context, DdsOpenError> {
    Context::with_options(ContextOptions::new().domain_id(domain_id)).map_err(|e| {
        DdsOpenError::Participant {
            domain_id,
            detail: e.to_string(),
        }
    })
}

/// The `geometry_msgs` type name of `message` as ros2-client names it.
pub fn type_name(message: MessageType) -> MessageTypeName {
    MessageTypeName::new("geometry_msgs", message.name())
}

impl CmdVelPublisher {
    /// Joins the config's DDS domain and opens the writer of its topic and message type.
    pub fn open(config: &DriveConfig) -> Result<CmdVelPublisher, DdsOpenError> {
        let context = open_context(config.domain_id)?;
        let topic_name = config.dds_topic();
        let qos = qos_profile(config.reliability, config.history_depth);
        let topic = context
            .create_topic(topic_name.clone(), type_name(config.message), &qos)
            .map_err(|e| DdsOpenError::Topic {
                topic: topic_name.clone(),
                detail: e.to_string(),
            })?;
        let writer_error = |detail: String| DdsOpenError::Writer {
            topic: topic_name.clone(),
            detail,
        };
        let policies = QosPolicies::from(&qos);
        let publisher = context
            .domain_participant()
            .create_publisher(&policies)
            .map_err(|e| writer_error(e.to_string()))?;
        let writer = match config.message {
            MessageType::Twist => Writer::Twist(
                publisher
                    .create_datawriter_no_key_cdr::<Twist>(&topic, Some(policies.clone()))
                    .map_err(|e| writer_error(e.to_string()))?,
            ),
            MessageType::TwistStamped => Writer::Stamped(
                publisher
                    .create_datawriter_no_key_cdr::<TwistStamped>(&topic, Some(policies.clone()))
                    .map_err(|e| writer_error(e.to_string()))?,
            ),
        };
        Ok(CmdVelPublisher {
            writer,
            frame_id: config.frame_id.clone(),
            topic: topic_name,
            message: config.message,
            domain_id: config.domain_id,
            matched: Cell::new(0),
            _context: context,
        })
    }

    /// Writes one velocity (a `TwistStamped` is stamped with the wall clock now).
    pub fn publish(&self, velocity: Velocity) -> Result<(), DdsWriteError> {
        self.publish_stamped(velocity, Time::now().to_nanos().max(0) as u64)
            .map(|_| ())
    }

    /// Writes one velocity; a `TwistStamped` gets `stamp_unix_ns` (Unix ns) as its header
    /// stamp. Returns the header stamp written (0 for a `Twist`, which has no header).
    pub fn publish_stamped(
        &self,
        velocity: Velocity,
        stamp_unix_ns: u64,
    ) -> Result<u64, DdsWriteError> {
        let twist = Twist::from_velocity(velocity);
        match &self.writer {
            Writer::Twist(w) => w
                .write(twist, None)
                .map(|()| 0)
                .map_err(|e| self.write_error(e)),
            Writer::Stamped(w) => {
                let message = TwistStamped {
                    header: Header {
                        stamp: Time::from_nanos(stamp_unix_ns.min(i64::MAX as u64) as i64),
                        frame_id: self.frame_id.clone(),
                    },
                    twist,
                };
                w.write(message, None)
                    .map(|()| stamp_unix_ns)
                    .map_err(|e| self.write_error(e))
            }
        }
    }

    fn write_error<D>(&self, e: rustdds::dds::WriteError<D>) -> DdsWriteError {
        match e {
            rustdds::dds::WriteError::WouldBlock { .. } => DdsWriteError::WouldBlock {
                topic: self.topic.clone(),
            },
            other => DdsWriteError::Failed {
                topic: self.topic.clone(),
                detail: other.to_string(),
            },
        }
    }

    /// Waits up to `max_wait` until every matched reliable reader acknowledged every sample
    /// written; `Ok(true)` when they did (also when there are none).
    pub fn wait_for_acknowledgments(&self, max_wait: Duration) -> Result<bool, DdsWriteError> {
        let result = match &self.writer {
            Writer::Twist(w) => w.wait_for_acknowledgments(max_wait),
            Writer::Stamped(w) => w.wait_for_acknowledgments(max_wait),
        };
        result.map_err(|e| self.write_error(e))
    }

    /// Readers matched with the writer now (discovered peers subscribed to the topic with a
    /// compatible QoS). Takes the writer's pending status events, logging each match, unmatch
    /// and incompatible-QoS offer.
    pub fn matched_readers(&self) -> usize {
        loop {
            let status = match &self.writer {
                Writer::Twist(w) => w.try_recv_status(),
                Writer::Stamped(w) => w.try_recv_status(),
            };
            let Some(status) = status else { break };
            match status {
                DataWriterStatus::PublicationMatched { current, .. } => {
                    let now = current.count().max(0) as usize;
                    if now > self.matched.get() {
                        tracing::info!("{}: a reader matched ({now} now)", self.topic);
                    } else {
                        tracing::info!("{}: a reader left ({now} now)", self.topic);
                    }
                    self.matched.set(now);
                }
                DataWriterStatus::OfferedIncompatibleQos { last_policy_id, .. } => {
                    tracing::warn!(
                        "{}: a reader asks for a QoS this writer does not offer ({last_policy_id:?})",
                        self.topic
                    );
                }
                DataWriterStatus::LivelinessLost { .. }
                | DataWriterStatus::OfferedDeadlineMissed { .. } => {}
            }
        }
        self.matched.get()
    }

    /// The DDS topic name (`rt/...`).
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// The message type written.
    pub fn message(&self) -> MessageType {
        self.message
    }

    /// The DDS domain.
    pub fn domain_id(&self) -> u16 {
        self.domain_id
    }
}
