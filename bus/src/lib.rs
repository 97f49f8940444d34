//! The onav bus contract: the `#[repr(C)]` payloads every process exchanges, the
//! service names, and the clock.
//!
//! | service | payload | publisher |
//! |---|---|---|
//! | [`service::MOCAP_FRAMES`] | [`MocapFrame`] | ingest, sim, replay |
//! | [`service::ROBOT_CMD`] | [`DriveCommand`] | rt-loop |
//! | [`service::ROBOT_SENT`] | [`SentCommand`] | drive, sim (the actuator) |
//! | [`service::CONTROL_STATE`] | [`NavState`] | rt-loop |
//! | [`service::CONTROL_TIMING`] | [`TickTiming`] | rt-loop |
//! | [`service::TRIAL_EVENTS`] | [`TrialEvent`] | all |
//! | [`service::LAUNCH_HEALTH`] | [`ProcessHealth`] | the launcher (`onav run`) |
//!
//! ```
//! use onav_bus::{Body, MocapFrame};
//! let mut frame = MocapFrame::EMPTY;
//! frame.push(Body::tracked(0, "jackal", [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]));
//! assert_eq!(frame.body_by_name("jackal").map(|b| b.id), Some(0));
//! ```

pub mod ipc;
pub mod payload;
pub mod prefix;

pub use ipc::{
    Bus, BusError, IpcService, Loan, LocalService, Payload, Publisher, Received, Subscriber,
    PREFIX_ENV,
};
pub use onav_rt::clock;
pub use onav_rt::monotonic_ns;
pub use payload::*;

/// Service names of the onav bus (the iceoryx2 prefix keeps runs apart, not these).
pub mod service {
    /// Mocap frames from ingest, sim or replay.
    pub const MOCAP_FRAMES: &str = "onav/mocap/frames";
    /// Drive commands from the loop.
    pub const ROBOT_CMD: &str = "onav/robot/cmd";
    /// What the actuator (the drive, or the sim's Jackal) actually sent the robot.
    pub const ROBOT_SENT: &str = "onav/robot/sent";
    /// Navigation state from the loop.
    pub const CONTROL_STATE: &str = "onav/control/state";
    /// Tick timing from the loop.
    pub const CONTROL_TIMING: &str = "onav/control/timing";
    /// Trial events from every process.
    pub const TRIAL_EVENTS: &str = "onav/trial/events";
    /// The stack's processes as the launcher sees them (for monitors: `onav top`).
    pub const LAUNCH_HEALTH: &str = "onav/launch/health";
}
