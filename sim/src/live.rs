//! `onav-sim live`: the virtual lab as a process. It films its [`World`] with the [`VirtualVicon`] at the
//! mocap rate and sends the frames either on the bus (`onav/mocap/frames`) or as Vicon Tracker UDP datagrams to
//! ingest (`emit = "vicon-udp"`), and it drives its Jackal with the newest `onav/robot/cmd`.
//!
//! The `[sim]` table (or a bare file with the same keys):
//!
//! | key | meaning | default |
//! |---|---|---|
//! | `scenario` | the scenario file (humans, robot start, mocap rate and noise) | required |
//! | `emit` | `"bus"` or `"vicon-udp"` | `"bus"` |
//! | `target` | where Vicon datagrams go | `"127.0.0.1:51001"` |
//! | `buffer_size` | Vicon datagram size (padded) | 1024 |
//! | `command_timeout_s` | with no fresh command for this long the Jackal stops, as twist_mux does | 0.5 |
//! | `actuator` | the sim's Jackal is the robot: it publishes what it applies on `onav/robot/sent`, logged as `/cmd_vel`; `false` when `onav-drive` drives a robot (the drive is then the actuator) | true |
//!
//! As the actuator, the lab publishes one [`SentCommand`] per mocap period, the velocity it
//! applied to the Jackal for that period: the newest command (`stream` when it is new,
//! `keep-alive` when held), zero when the command asks for failsafe or names no mode
//! (`zero on failsafe`), zero when the command is older than `command_timeout_s` (`zero on
//! loss`), and a last zero when the lab stops (`zero on shutdown`).
//!
//! Time runs on absolute deadlines (`clock_nanosleep(TIMER_ABSTIME)`) one mocap period apart; the world is
//! advanced to each frame's time before it is filmed, with the command held since the previous frame.

use onav_bus::ipc::{Bus, BusError, Publisher};
use onav_bus::{monotonic_ns, Actuator, DriveCommand, DriveMode, SentCommand, SentWhy};
use onav_world::scenario::{Scenario, ScenarioError};
use onav_world::vicon::{VirtualVicon, World, WorldError};
use serde::Deserialize;
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

/// Where the lab's mocap frames go.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Emit {
    /// Straight onto `onav/mocap/frames`.
    #[default]
    Bus,
    /// As Vicon Tracker UDP datagrams to `target` (for ingest).
    ViconUdp,
}

/// The `[sim]` table.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LiveConfig {
    /// The scenario file.
    pub scenario: PathBuf,
    /// Where frames go.
    #[serde(default)]
    pub emit: Emit,
    /// Destination of Vicon datagrams.
    #[serde(default = "default_target")]
    pub target: SocketAddr,
    /// Size of each Vicon datagram (padded), bytes.
    #[serde(default = "default_buffer")]
    pub buffer_size: usize,
    /// The Jackal stops when the newest command is older than this, s.
    #[serde(default = "default_timeout")]
    pub command_timeout_s: f64,
    /// The sim's Jackal is the robot's actuator: it publishes what it applies.
    #[serde(default = "default_actuator")]
    pub actuator: bool,
}

fn default_actuator() -> bool {
    true
}

fn default_target() -> SocketAddr {
    SocketAddr::from(([127, 0, 0, 1], 51001))
}
fn default_buffer() -> usize {
    1024
}
fn default_timeout() -> f64 {
    0.5
}

/// Why the live lab cannot start or stopped.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// The config file cannot be read.
    #[error("{path}: cannot read: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The config is not valid.
    #[error("{path}: {message}")]
    Config {
        /// The file.
        path: PathBuf,
        /// What is wrong (names the key).
        message: String,
    },
    /// The scenario is not valid.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The world cannot be built.
    #[error(transparent)]
    World(#[from] WorldError),
    /// The bus failed.
    #[error(transparent)]
    Bus(#[from] BusError),
    /// The UDP socket failed.
    #[error("vicon-udp to {target}: {source}")]
    Udp {
        /// Where the datagrams go.
        target: SocketAddr,
        /// The OS error.
        source: std::io::Error,
    },
}

impl LiveConfig {
    /// Reads a bare `[sim]` table file, or the `[sim]` table of a stack config. Relative paths are relative to
    /// the file's folder.
    pub fn load(path: &Path) -> Result<LiveConfig, LiveError> {
        let text = std::fs::read_to_string(path).map_err(|source| LiveError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let bad = |message: String| LiveError::Config {
            path: path.to_path_buf(),
            message,
        };
        let mut table: toml::Table = toml::from_str(&text).map_err(|e| bad(e.to_string()))?;
        if let Some(toml::Value::Table(sim)) = table.remove("sim") {
            table = sim;
        }
        let mut cfg: LiveConfig = table
            .try_into()
            .map_err(|e: toml::de::Error| bad(format!("sim: {e}")))?;
        if cfg.scenario.is_relative() {
            if let Some(dir) = path.parent() {
                cfg.scenario = dir.join(&cfg.scenario);
            }
        }
        cfg.validate().map_err(bad)?;
        Ok(cfg)
    }

    /// Checks the bounds; the message names the key.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.command_timeout_s.is_finite() && self.command_timeout_s > 0.0) {
            return Err(format!(
                "sim.command_timeout_s: {} is not > 0",
                self.command_timeout_s
            ));
        }
        let min = onav_wire::vicon::encoded_len(1);
        if self.buffer_size < min || self.buffer_size > onav_wire::vicon::MAX_BUFFER_SIZE {
            return Err(format!(
                "sim.buffer_size: {} is not in [{min}, {}]",
                self.buffer_size,
                onav_wire::vicon::MAX_BUFFER_SIZE
            ));
        }
        Ok(())
    }
}

/// What the live lab did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LiveStats {
    /// Frames sent.
    pub frames: u64,
    /// Commands taken off the bus.
    pub commands: u64,
    /// Frames whose deadline had already passed when the lab woke.
    pub late_frames: u64,
    /// Ticks on which the Jackal was stopped for lack of a fresh command.
    pub command_timeouts: u64,
    /// Frames that could not be sent (socket or bus errors).
    pub send_errors: u64,
    /// Velocities published on `onav/robot/sent` (as the actuator).
    pub sent: u64,
}

/// Publishes what the Jackal applied, when the lab is the actuator.
fn publish_sent(
    publisher: &mut Option<Publisher<SentCommand>>,
    stats: &mut LiveStats,
    sent: SentCommand,
) {
    if let Some(p) = publisher.as_mut() {
        let mut sent = sent;
        sent.stamp_ns = monotonic_ns();
        if p.publish(&mut sent).is_ok() {
            stats.sent += 1;
        }
    }
}

/// The scenario and the world `cfg` makes, checked against `cfg` (the datagram must carry every
/// body): what [`run`] starts from, and all that [`check`] does.
fn world_of(cfg: &LiveConfig) -> Result<(Scenario, World), LiveError> {
    let scenario = Scenario::load(&cfg.scenario)?;
    let world = World::from_scenario(&scenario)?;
    let needed = onav_wire::vicon::encoded_len(1 + world.humans.len());
    if cfg.emit == Emit::ViconUdp && needed > cfg.buffer_size {
        return Err(LiveError::Config {
            path: cfg.scenario.clone(),
            message: format!(
                "sim.buffer_size: {} bytes cannot carry the scenario's {} bodies ({needed} needed; raise it, and ingest's buffer_size with it)",
                cfg.buffer_size,
                1 + world.humans.len()
            ),
        });
    }
    Ok((scenario, world))
}

/// Checks `cfg` as [`run`] would before it starts (the scenario loads, the world builds, the
/// datagram carries every body), opening no bus and no socket (`onav-sim live --check`).
pub fn check(cfg: &LiveConfig) -> Result<(), LiveError> {
    world_of(cfg).map(|_| ())
}

/// Runs the lab until `stop` is set: builds the world, opens the bus (and socket), calls `on_ready`, then
/// films and drives at the mocap rate.
pub fn run(
    cfg: &LiveConfig,
    bus: &Bus,
    stop: &AtomicBool,
    on_ready: impl FnOnce(),
) -> Result<LiveStats, LiveError> {
    let (scenario, mut world) = world_of(cfg)?;
    let mut vicon = VirtualVicon::new(&scenario.mocap, &world);
    let mut commands = bus.cmd_subscriber()?;
    let mut sent_publisher = match cfg.actuator {
        true => Some(bus.sent_publisher()?),
        false => None,
    };
    let mut publisher = match cfg.emit {
        Emit::Bus => Some(bus.mocap_publisher()?),
        Emit::ViconUdp => None,
    };
    let socket = match cfg.emit {
        Emit::ViconUdp => {
            let udp = |source| LiveError::Udp {
                target: cfg.target,
                source,
            };
            let any: SocketAddr = if cfg.target.is_ipv4() {
                SocketAddr::from(([0, 0, 0, 0], 0))
            } else {
                SocketAddr::from(([0u16; 8], 0))
            };
            let s = UdpSocket::bind(any).map_err(udp)?;
            s.connect(cfg.target).map_err(udp)?;
            Some(s)
        }
        Emit::Bus => None,
    };
    let mut datagram = vec![0u8; cfg.buffer_size];
    let timeout_ns = (cfg.command_timeout_s * 1e9) as u64;
    let period_ns = vicon.frame_period_ns();
    let period_s = period_ns as f64 / 1e9;
    let mut stats = LiveStats::default();
    let mut last_command: Option<(DriveCommand, u64)> = None;
    let mut newest_command = DriveCommand::default();
    on_ready();
    let t0 = monotonic_ns();
    while !stop.load(Ordering::SeqCst) {
        let due = t0 + vicon.next_frame_ns();
        let now = monotonic_ns();
        if now < due {
            onav_rt::sched::sleep_until_ns(due);
            continue;
        }
        if now > due + period_ns {
            stats.late_frames += 1;
        }
        // Drive: the newest command (every pending one counted, only the newest copied out),
        // or stop when it is stale.
        let received_before = commands.received();
        let fresh = commands.latest_into(&mut newest_command)?;
        if fresh {
            last_command = Some((newest_command, monotonic_ns()));
        }
        stats.commands += commands.received() - received_before;
        let sent = match last_command {
            Some((cmd, at)) if monotonic_ns().saturating_sub(at) <= timeout_ns => {
                let held = if fresh {
                    SentWhy::Stream
                } else {
                    SentWhy::KeepAlive
                };
                let (why, v, omega) = match cmd.drive_mode() {
                    Ok(DriveMode::Run) => (held, cmd.v, cmd.omega),
                    Ok(DriveMode::Hold | DriveMode::Arrived) => (held, 0.0, 0.0),
                    Ok(DriveMode::Failsafe) | Err(_) => (SentWhy::ZeroOnFailsafe, 0.0, 0.0),
                };
                SentCommand::new(Actuator::Sim, why, v, omega).from_command(&cmd)
            }
            last => {
                stats.command_timeouts += 1;
                let zero = SentCommand::new(Actuator::Sim, SentWhy::ZeroOnLoss, 0.0, 0.0);
                match last {
                    Some((cmd, _)) => zero.from_command(&cmd),
                    None => zero,
                }
            }
        };
        let (v, omega) = (sent.v, sent.omega);
        publish_sent(&mut sent_publisher, &mut stats, sent);
        world.jackal.command(v, omega, period_s);
        world.advance_to(vicon.next_frame_ns());
        let mut frame = vicon.capture(&world);
        frame.receive_time_ns = monotonic_ns();
        let sent = match (&mut publisher, &socket) {
            (Some(p), _) => p.publish(&mut frame).is_ok(),
            (None, Some(s)) => {
                match onav_wire::vicon::encode_frame(
                    frame.frame_number as u32,
                    &frame,
                    cfg.buffer_size,
                    &mut datagram,
                ) {
                    Ok(n) => s.send(&datagram[..n]).is_ok(),
                    Err(_) => false,
                }
            }
            (None, None) => false,
        };
        if sent {
            stats.frames += 1;
        } else {
            stats.send_errors += 1;
        }
    }
    // The lab stops: the Jackal is left with zero, and the log says so.
    world.jackal.command(0.0, 0.0, period_s);
    let last = SentCommand::new(Actuator::Sim, SentWhy::ZeroOnShutdown, 0.0, 0.0);
    let last = match last_command {
        Some((cmd, _)) => last.from_command(&cmd),
        None => last,
    };
    publish_sent(&mut sent_publisher, &mut stats, last);
    Ok(stats)
}
