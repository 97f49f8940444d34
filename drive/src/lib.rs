//! The robot edge of onav: DriveCommands from `onav/robot/cmd` out to the Jackal as ROS 2
//! velocity commands over DDS, with `ros2-client` (pure Rust DDS, no ROS installation).
//!
//! - [`config`]: the `[drive]` table (topic, namespace, Twist or TwistStamped, frame id,
//!   domain id, QoS, stream rate, loss-of-loop timeout, platform limits).
//! - [`stream`]: the pure decision of what to send now, given the newest command, its age,
//!   its mode and the previous output (limits, stop modes, loss of the loop).
//! - [`msg`]: `geometry_msgs/Twist`, `TwistStamped`, `std_msgs/Header` as serde types.
//! - [`dds`]: the DDS writer on `rt/<namespace>/<topic>`.
//! - [`mod@run`]: the process loop of `onav-drive` ([`run()`]).
//!
//! docs/drive.md: the Jackal takes `cmd_vel` through twist_mux, which times out after
//! 0.25-0.5 s, so the drive streams at least `rate_hz` (never below 10 Hz) even when the
//! command is unchanged; it sends zero then stops on failsafe, on loss of the loop and on
//! shutdown.
//!
//! ```
//! use onav_drive::config::DriveConfig;
//! use onav_drive::stream::{decide, StreamState};
//! let config = DriveConfig::from_toml_str("enabled = true").unwrap();
//! // Before the loop's first command the drive sends nothing.
//! let step = decide(&config.limits(), config.command_timeout_s, None, StreamState::Silent, config.period_s());
//! assert_eq!(step.publish, None);
//! ```

pub mod config;
pub mod dds;
pub mod msg;
pub mod run;
pub mod stream;

pub use config::{ConfigError, DriveConfig, MessageType};
pub use dds::CmdVelPublisher;
pub use run::{run, RunError, RunStats};
pub use stream::{decide, Latest, Limits, Step, StreamState, Velocity};
