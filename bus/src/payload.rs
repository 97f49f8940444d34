//! The `#[repr(C)]` payloads carried on the onav services: fixed size, `Copy`, no pointers.
//!
//! Every payload carries `seq` (per publisher, starting at 0, no gaps) and
//! CLOCK_MONOTONIC nanosecond stamps (see [`crate::clock`]). Enumerations are
//! stored as `u32` codes so a reader can never observe an invalid enum value
//! in shared memory; the typed views ([`DriveMode`], [`TrialEventKind`], [`Origin`]) are
//! obtained with `TryFrom`.
//!
//! Each struct here is the one description of its message: `#[derive(Message)]` makes its
//! ROS 2 type (`onav_msgs/msg/...`), its `ros2msg` schema text (the field lines from the
//! fields, the comments from these doc comments) and its CDR encoding both ways, and
//! `#[derive(MsgEnum)]` the codes' `TryFrom`, `as_str` and schema constants (see `onav_msg`).
//! A field added here is logged, read back and shown by Foxglove with no other edit.

use iceoryx2::prelude::ZeroCopySend;
use onav_msg::{Message, MsgEnum};

pub use onav_msg::UnknownCode;

/// Most bodies one mocap frame can carry.
pub const MAX_BODIES: usize = 32;
/// Bytes of a body name, NUL padded (names longer than this are truncated).
pub const BODY_NAME_LEN: usize = 32;
/// Bytes of a trial event's reason text, NUL padded.
pub const REASON_LEN: usize = 64;

/// The text of a fixed-size NUL-padded name (up to the first NUL; invalid UTF-8 yields "").
fn read_fixed(src: &[u8]) -> &str {
    let end = src.iter().position(|&b| b == 0).unwrap_or(src.len());
    core::str::from_utf8(&src[..end]).unwrap_or("")
}

/// One tracked rigid body of a mocap frame.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, Message)]
#[type_name("onav::Body")]
#[msg(
    name = "onav_msgs/msg/Body",
    constant = Body::TRACKED,
    constant = Body::OCCLUDED
)]
pub struct Body {
    /// Body id: the index in the configured body list, or the source's id.
    pub id: u32,
    /// `TRACKED` and/or `OCCLUDED` ([`Body::TRACKED`], [`Body::OCCLUDED`]).
    pub flags: u32,
    /// Body name (at most [`BODY_NAME_LEN`] bytes; NUL padded in shared memory).
    #[msg(string)]
    pub name: [u8; BODY_NAME_LEN],
    /// Position in the lab frame, metres.
    pub pos: [f64; 3],
    /// Orientation as a unit quaternion, `[w, x, y, z]`.
    pub quat: [f64; 4],
}

impl Body {
    /// The body's pose in this frame is valid.
    pub const TRACKED: u32 = 1;
    /// The source reported the body but could not see it (pose is the last known one or zero).
    pub const OCCLUDED: u32 = 2;

    /// An untracked body with identity orientation.
    pub const EMPTY: Body = Body {
        id: 0,
        flags: 0,
        name: [0; BODY_NAME_LEN],
        pos: [0.0; 3],
        quat: [1.0, 0.0, 0.0, 0.0],
    };

    /// A tracked body.
    pub fn tracked(id: u32, name: &str, pos: [f64; 3], quat: [f64; 4]) -> Body {
        let mut body = Body {
            id,
            flags: Body::TRACKED,
            pos,
            quat,
            ..Body::EMPTY
        };
        body.set_name(name);
        body
    }

    /// The body's name.
    pub fn name(&self) -> &str {
        read_fixed(&self.name)
    }

    /// Sets the body's name (truncated to [`BODY_NAME_LEN`] bytes).
    pub fn set_name(&mut self, name: &str) {
        onav_msg::text::store(&mut self.name, name);
    }

    /// The pose is valid: tracked, and every number finite.
    pub fn is_tracked(&self) -> bool {
        self.flags & Body::TRACKED != 0
            && self.pos.iter().all(|v| v.is_finite())
            && self.quat.iter().all(|v| v.is_finite())
    }
}

impl Default for Body {
    fn default() -> Self {
        Body::EMPTY
    }
}

/// One motion-capture frame: every body the source reports at one instant.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, Message)]
#[type_name("onav::MocapFrame")]
#[msg(name = "onav_msgs/msg/MocapFrame")]
pub struct MocapFrame {
    /// Publisher sequence number (no gaps).
    pub seq: u64,
    /// The source's own frame number (Vicon frame counter, VRPN report batch count, sim frame).
    pub frame_number: u64,
    /// The source's time stamp of the frame, nanoseconds (source clock; 0 if unknown).
    pub source_time_ns: u64,
    /// CLOCK_MONOTONIC when ingest received the frame (socket read), ns.
    pub receive_time_ns: u64,
    /// CLOCK_MONOTONIC just before the frame was sent on the bus, ns.
    pub publish_time_ns: u64,
    /// How many entries of `bodies` are in use (the length of `bodies` in CDR).
    pub body_count: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// The bodies in use (in shared memory, entries at and after `body_count` are
    /// [`Body::EMPTY`]).
    #[msg(sequence(len = body_count))]
    pub bodies: [Body; MAX_BODIES],
}

impl MocapFrame {
    /// An empty frame.
    pub const EMPTY: MocapFrame = MocapFrame {
        seq: 0,
        frame_number: 0,
        source_time_ns: 0,
        receive_time_ns: 0,
        publish_time_ns: 0,
        body_count: 0,
        reserved: 0,
        bodies: [Body::EMPTY; MAX_BODIES],
    };

    /// The bodies in use.
    pub fn bodies(&self) -> &[Body] {
        let n = (self.body_count as usize).min(MAX_BODIES);
        &self.bodies[..n]
    }

    /// The first body with this name.
    pub fn body_by_name(&self, name: &str) -> Option<&Body> {
        self.bodies().iter().find(|b| b.name() == name)
    }

    /// Appends a body; returns `false` (and changes nothing) when the frame is full.
    pub fn push(&mut self, body: Body) -> bool {
        let n = self.body_count as usize;
        if n >= MAX_BODIES {
            return false;
        }
        self.bodies[n] = body;
        self.body_count += 1;
        true
    }

    /// Removes every body.
    pub fn clear(&mut self) {
        self.bodies = [Body::EMPTY; MAX_BODIES];
        self.body_count = 0;
    }
}

impl Default for MocapFrame {
    fn default() -> Self {
        MocapFrame::EMPTY
    }
}

/// What the loop is doing with the robot, as carried in [`DriveCommand::mode`] and [`NavState::mode`].
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, MsgEnum)]
#[msg(prefix = "MODE_")]
pub enum DriveMode {
    /// Navigating: the command is the law's.
    Run = 0,
    /// Holding still before the trial starts or after it stops (command zero).
    Hold = 1,
    /// The watchdog tripped: stale or invalid input (command zero).
    Failsafe = 2,
    /// The goal was reached (command zero).
    Arrived = 3,
}

/// The velocity command for the robot, once per loop tick.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, Message)]
#[type_name("onav::DriveCommand")]
#[msg(name = "onav_msgs/msg/DriveCommand", constants = DriveMode)]
pub struct DriveCommand {
    /// Publisher sequence number (no gaps).
    pub seq: u64,
    /// Loop tick this command belongs to.
    pub tick: u64,
    /// CLOCK_MONOTONIC at publish, ns.
    pub stamp_ns: u64,
    /// Forward speed, m/s (already clamped to the platform's limits).
    pub v: f64,
    /// Turn rate, rad/s, counter-clockwise positive (already clamped).
    pub omega: f64,
    /// A [`DriveMode`] code, one of `MODE_*`.
    pub mode: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// `frame_number` of the mocap frame the command was computed from (0 if none).
    pub input_frame_number: u64,
    /// `seq` of the mocap frame the command was computed from (`u64::MAX` if none).
    pub input_seq: u64,
}

impl DriveCommand {
    /// A zero command in the given mode.
    pub fn zero(mode: DriveMode) -> DriveCommand {
        DriveCommand {
            seq: 0,
            tick: 0,
            stamp_ns: 0,
            v: 0.0,
            omega: 0.0,
            mode: mode as u32,
            reserved: 0,
            input_frame_number: 0,
            input_seq: u64::MAX,
        }
    }

    /// The mode, if the code is valid.
    pub fn drive_mode(&self) -> Result<DriveMode, UnknownCode> {
        DriveMode::try_from(self.mode)
    }
}

impl Default for DriveCommand {
    fn default() -> Self {
        DriveCommand::zero(DriveMode::Hold)
    }
}

/// Which actuator a [`SentCommand`] went to, as carried in [`SentCommand::actuator`].
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, MsgEnum)]
#[msg(prefix = "ACTUATOR_")]
pub enum Actuator {
    /// The sim lab's Jackal (`onav-sim live`).
    Sim = 0,
    /// A ROS 2 robot, `geometry_msgs/msg/Twist` over DDS (`onav-drive`).
    Ros2Twist = 1,
    /// A ROS 2 robot, `geometry_msgs/msg/TwistStamped` over DDS (`onav-drive`).
    Ros2TwistStamped = 2,
}

/// Why a [`SentCommand`] was sent, as carried in [`SentCommand::why`].
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, MsgEnum)]
#[msg(prefix = "WHY_")]
pub enum SentWhy {
    /// A new DriveCommand, followed (held to the limits if `limited`; a hold or arrived
    /// command's zero).
    Stream = 0,
    /// No new DriveCommand for one stream period: the current output again.
    KeepAlive = 1,
    /// Zero because the command asked for failsafe, had an unknown mode, or was not finite.
    ZeroOnFailsafe = 2,
    /// Zero because no command came for the timeout (loss of the loop).
    ZeroOnLoss = 3,
    /// Zero because the actuator is shutting down.
    ZeroOnShutdown = 4,
}

/// What the robot was actually sent: one per velocity written to the actuator (after the
/// drive's limits, keep-alives and zeros), so the log's `/cmd_vel` is what the robot heard,
/// not the loop's intent ([`DriveCommand`]).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, Message)]
#[type_name("onav::SentCommand")]
#[msg(
    name = "onav_msgs/msg/SentCommand",
    constants = Actuator,
    constants = SentWhy
)]
pub struct SentCommand {
    /// Publisher sequence number (no gaps).
    pub seq: u64,
    /// CLOCK_MONOTONIC when the velocity was written to the actuator, ns.
    pub stamp_ns: u64,
    /// Forward speed sent, m/s (`linear.x`).
    pub v: f64,
    /// Turn rate sent, rad/s, counter-clockwise positive (`angular.z`).
    pub omega: f64,
    /// An [`Actuator`] code, one of `ACTUATOR_*`.
    pub actuator: u32,
    /// A [`SentWhy`] code, one of `WHY_*`.
    pub why: u32,
    /// 1 when the command was held to the speed or acceleration limits, else 0.
    pub limited: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// `tick` of the DriveCommand it came from (`u64::MAX` if none).
    pub cmd_tick: u64,
    /// `seq` of the DriveCommand it came from (`u64::MAX` if none).
    pub cmd_seq: u64,
    /// The header stamp written with it, Unix ns (`TwistStamped`; 0 when the message has no
    /// header).
    pub header_stamp_ns: u64,
}

impl SentCommand {
    /// A velocity sent to `actuator` for `why`, from no command (seq and stamp are filled in
    /// by the publisher).
    pub fn new(actuator: Actuator, why: SentWhy, v: f64, omega: f64) -> SentCommand {
        SentCommand {
            seq: 0,
            stamp_ns: 0,
            v,
            omega,
            actuator: actuator as u32,
            why: why as u32,
            limited: 0,
            reserved: 0,
            cmd_tick: u64::MAX,
            cmd_seq: u64::MAX,
            header_stamp_ns: 0,
        }
    }

    /// The same, from the DriveCommand `cmd`.
    pub fn from_command(mut self, cmd: &DriveCommand) -> SentCommand {
        self.cmd_tick = cmd.tick;
        self.cmd_seq = cmd.seq;
        self
    }

    /// The actuator, if the code is valid.
    pub fn actuator_kind(&self) -> Result<Actuator, UnknownCode> {
        Actuator::try_from(self.actuator)
    }

    /// Why it was sent, if the code is valid.
    pub fn sent_why(&self) -> Result<SentWhy, UnknownCode> {
        SentWhy::try_from(self.why)
    }
}

impl Default for SentCommand {
    fn default() -> Self {
        SentCommand::new(Actuator::Sim, SentWhy::Stream, 0.0, 0.0)
    }
}

/// No focal human (stored in [`NavState::focal_id`]).
pub const NO_FOCAL: i64 = -1;

/// The law's state and the geometry it used, once per loop tick.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, Message)]
#[type_name("onav::NavState")]
#[msg(
    name = "onav_msgs/msg/NavState",
    constants = DriveMode,
    constant = NO_FOCAL
)]
pub struct NavState {
    /// Publisher sequence number (no gaps).
    pub seq: u64,
    /// Loop tick.
    pub tick: u64,
    /// CLOCK_MONOTONIC at publish, ns.
    pub stamp_ns: u64,
    /// Opinion z (> 0: pass left, < 0: pass right).
    pub z: f64,
    /// Attention u.
    pub u: f64,
    /// Body id of the focal human, or [`NO_FOCAL`].
    pub focal_id: i64,
    /// Focal human's heading relative to the human-to-robot line, rad (0 with no focal human).
    pub eta_h: f64,
    /// Distance robot to focal human, m (0 with no focal human).
    pub chi: f64,
    /// cos(eta_h) (0 with no focal human).
    pub kappa: f64,
    /// Bearing to the goal relative to the robot's heading, rad.
    pub phi: f64,
    /// Robot position x used, m.
    pub robot_x: f64,
    /// Robot position y used, m.
    pub robot_y: f64,
    /// Robot heading used, rad.
    pub robot_theta: f64,
    /// A [`DriveMode`] code, one of `MODE_*`.
    pub mode: u32,
    /// How many humans were candidates (in range, in view, approaching).
    pub candidates: u32,
    /// tanh(z): the opinion as it turns the heading (omega = k sin(beta tanh(z) + phi)).
    #[msg(default_if_absent)]
    pub tanh_z: f64,
    /// The critical attention u* = d / alpha: above it the robot leaves deadlock (z = 0).
    #[msg(default_if_absent)]
    pub u_star: f64,
    /// The goal the law steered to, x, m.
    #[msg(default_if_absent)]
    pub goal_x: f64,
    /// The goal the law steered to, y, m.
    #[msg(default_if_absent)]
    pub goal_y: f64,
    /// The speed governor's scale of the law's forward speed, in [0, 1] (1 with the governor
    /// off, and in files written before the governor existed).
    #[msg(default_if_absent)]
    pub speed_scale: f64,
    /// The least time to collision over the humans ahead, s (inf: none on a collision course,
    /// or the governor off).
    #[msg(default_if_absent)]
    pub ttc: f64,
    /// Body id of the human with the least time to collision, or [`NO_FOCAL`].
    #[msg(default_if_absent)]
    pub ttc_id: i64,
}

impl Default for NavState {
    fn default() -> Self {
        NavState {
            seq: 0,
            tick: 0,
            stamp_ns: 0,
            z: 0.0,
            u: 0.0,
            focal_id: NO_FOCAL,
            eta_h: 0.0,
            chi: 0.0,
            kappa: 0.0,
            phi: 0.0,
            robot_x: 0.0,
            robot_y: 0.0,
            robot_theta: 0.0,
            mode: DriveMode::Hold as u32,
            candidates: 0,
            tanh_z: 0.0,
            u_star: 0.0,
            goal_x: 0.0,
            goal_y: 0.0,
            speed_scale: 1.0,
            ttc: f64::INFINITY,
            ttc_id: NO_FOCAL,
        }
    }
}

/// When each phase of one loop tick happened (CLOCK_MONOTONIC ns).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend, Message)]
#[type_name("onav::TickTiming")]
#[msg(name = "onav_msgs/msg/TickTiming")]
pub struct TickTiming {
    /// Publisher sequence number (no gaps).
    pub seq: u64,
    /// Loop tick.
    pub tick: u64,
    /// The absolute deadline the loop slept until.
    pub deadline_ns: u64,
    /// When the loop woke (wake - deadline = lateness).
    pub wake_ns: u64,
    /// When the loop took the input frame off the bus.
    pub input_received_ns: u64,
    /// `publish_time_ns` of the input frame used (0 if none): the hop starts there.
    pub input_published_ns: u64,
    /// When the law's step returned.
    pub compute_done_ns: u64,
    /// When the DriveCommand was sent.
    pub publish_ns: u64,
    /// Missed deadlines since the loop started.
    pub overruns: u64,
    /// Mocap frames lost by the loop's subscriber (seq gaps) since start.
    pub input_gaps: u64,
    /// wake_ns - deadline_ns (0 if it woke early): the wake-up lateness, for plots.
    pub lateness_ns: u64,
}

/// The kind of a [`TrialEvent`].
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, MsgEnum)]
#[msg(prefix = "KIND_")]
pub enum TrialEventKind {
    /// The trial started.
    Start = 0,
    /// The robot reached its goal.
    GoalReached = 1,
    /// The watchdog tripped.
    FailsafeEntered = 2,
    /// Fresh valid input came back.
    FailsafeLeft = 3,
    /// The trial stopped.
    Stop = 4,
    /// A process reports something worth a line in the log (restart, warning).
    Note = 5,
}

/// Which process published a [`TrialEvent`].
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, MsgEnum)]
#[msg(prefix = "ORIGIN_")]
pub enum Origin {
    /// The control loop.
    Loop = 0,
    /// Mocap ingest.
    Ingest = 1,
    /// The sim lab.
    Sim = 2,
    /// The logger.
    Logger = 3,
    /// The launcher.
    Launcher = 4,
    /// Replay.
    Replay = 5,
    /// The robot drive.
    Drive = 6,
}

/// A change in the trial: start, goal, failsafe in/out, stop, with a reason.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, Message)]
#[type_name("onav::TrialEvent")]
#[msg(
    name = "onav_msgs/msg/TrialEvent",
    constants = TrialEventKind,
    constants = Origin
)]
pub struct TrialEvent {
    /// Publisher sequence number (no gaps, per publishing process).
    pub seq: u64,
    /// CLOCK_MONOTONIC at publish, ns.
    pub stamp_ns: u64,
    /// Loop tick at the event (0 outside the loop).
    pub tick: u64,
    /// A [`TrialEventKind`] code, one of `KIND_*`.
    pub kind: u32,
    /// An [`Origin`] code, one of `ORIGIN_*`: which process published the event.
    pub origin: u32,
    /// Why (at most [`REASON_LEN`] bytes; NUL padded in shared memory).
    #[msg(string)]
    pub reason: [u8; REASON_LEN],
}

impl TrialEvent {
    /// A new event (seq and stamp are filled in by the publisher).
    pub fn new(kind: TrialEventKind, origin: Origin, tick: u64, reason: &str) -> TrialEvent {
        let mut event = TrialEvent {
            seq: 0,
            stamp_ns: 0,
            tick,
            kind: kind as u32,
            origin: origin as u32,
            reason: [0; REASON_LEN],
        };
        onav_msg::text::store(&mut event.reason, reason);
        event
    }

    /// The reason text.
    pub fn reason(&self) -> &str {
        read_fixed(&self.reason)
    }

    /// The kind, if the code is valid.
    pub fn event_kind(&self) -> Result<TrialEventKind, UnknownCode> {
        TrialEventKind::try_from(self.kind)
    }
}

impl Default for TrialEvent {
    fn default() -> Self {
        TrialEvent::new(TrialEventKind::Note, Origin::Launcher, 0, "")
    }
}

/// Most processes one [`ProcessHealth`] describes.
pub const MAX_PROCESSES: usize = 8;
/// Bytes of a process name, NUL padded.
pub const PROCESS_NAME_LEN: usize = 16;

/// What the launcher sees of one of its processes, as carried in [`ProcessEntry::state`].
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, MsgEnum)]
#[msg(prefix = "STATE_")]
pub enum ProcessState {
    /// In the plan, not started yet.
    Waiting = 0,
    /// Started, its READY not seen yet.
    Starting = 1,
    /// Ready and running.
    Running = 2,
    /// It died and is being started again.
    Restarting = 3,
    /// Being stopped (SIGINT sent).
    Stopping = 4,
    /// It ended (see the exit code).
    Stopped = 5,
    /// It could not start, or died and cannot be restarted.
    Failed = 6,
}

/// One process of the stack as the launcher sees it.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, Message)]
#[type_name("onav::ProcessEntry")]
#[msg(name = "onav_msgs/msg/ProcessEntry", constants = ProcessState)]
pub struct ProcessEntry {
    /// The process's short name (`logger`, `view`, `loop`, `drive`, `ingest`, `sim`).
    #[msg(string)]
    pub name: [u8; PROCESS_NAME_LEN],
    /// A [`ProcessState`] code, one of `STATE_*`.
    pub state: u32,
    /// Its pid (0 when not running).
    pub pid: u32,
    /// Times it was restarted.
    pub restarts: u32,
    /// Exit code of its last end (-1: none yet, or ended by a signal).
    pub exit_code: i32,
    /// CLOCK_MONOTONIC when it entered its state, ns.
    pub since_ns: u64,
}

impl ProcessEntry {
    /// An unused entry.
    pub const EMPTY: ProcessEntry = ProcessEntry {
        name: [0; PROCESS_NAME_LEN],
        state: ProcessState::Waiting as u32,
        pid: 0,
        restarts: 0,
        exit_code: -1,
        since_ns: 0,
    };

    /// The process's name.
    pub fn name(&self) -> &str {
        read_fixed(&self.name)
    }

    /// Sets the name (truncated to [`PROCESS_NAME_LEN`] bytes).
    pub fn set_name(&mut self, name: &str) {
        onav_msg::text::store(&mut self.name, name);
    }

    /// The state, if the code is valid.
    pub fn process_state(&self) -> Result<ProcessState, UnknownCode> {
        ProcessState::try_from(self.state)
    }
}

impl Default for ProcessEntry {
    fn default() -> Self {
        ProcessEntry::EMPTY
    }
}

/// The stack's processes as the launcher sees them: published by `onav run` on change and
/// every second, read by `onav top`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, Message)]
#[type_name("onav::ProcessHealth")]
#[msg(name = "onav_msgs/msg/ProcessHealth")]
pub struct ProcessHealth {
    /// Publisher sequence number (no gaps).
    pub seq: u64,
    /// CLOCK_MONOTONIC at publish, ns.
    pub stamp_ns: u64,
    /// The launcher's own pid.
    pub launcher_pid: u32,
    /// How many entries of `processes` are in use (the length of `processes` in CDR).
    pub process_count: u32,
    /// The processes, in start order.
    #[msg(sequence(len = process_count))]
    pub processes: [ProcessEntry; MAX_PROCESSES],
}

impl ProcessHealth {
    /// No process.
    pub const EMPTY: ProcessHealth = ProcessHealth {
        seq: 0,
        stamp_ns: 0,
        launcher_pid: 0,
        process_count: 0,
        processes: [ProcessEntry::EMPTY; MAX_PROCESSES],
    };

    /// The entries in use.
    pub fn processes(&self) -> &[ProcessEntry] {
        &self.processes[..(self.process_count as usize).min(MAX_PROCESSES)]
    }
}

impl Default for ProcessHealth {
    fn default() -> Self {
        ProcessHealth::EMPTY
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn body_names_round_trip_and_truncate_on_char_boundaries() {
        let mut body = Body::EMPTY;
        body.set_name("jackal");
        assert_eq!(body.name(), "jackal");
        let long = "é".repeat(20); // 40 bytes
        body.set_name(&long);
        assert_eq!(body.name(), "é".repeat(16));
    }

    #[test]
    fn frame_push_stops_at_capacity() {
        let mut frame = MocapFrame::EMPTY;
        for i in 0..MAX_BODIES {
            assert!(frame.push(Body::tracked(i as u32, "h", [0.0; 3], [1.0, 0.0, 0.0, 0.0])));
        }
        assert!(!frame.push(Body::EMPTY));
        assert_eq!(frame.bodies().len(), MAX_BODIES);
    }

    #[test]
    fn non_finite_pose_is_not_tracked() {
        let body = Body::tracked(1, "robot", [f64::NAN, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]);
        assert!(!body.is_tracked());
    }

    #[test]
    fn codes_convert_both_ways() {
        for mode in [
            DriveMode::Run,
            DriveMode::Hold,
            DriveMode::Failsafe,
            DriveMode::Arrived,
        ] {
            assert_eq!(DriveMode::try_from(mode as u32), Ok(mode));
        }
        assert_eq!(DriveMode::try_from(9), Err(UnknownCode(9)));
        let event = TrialEvent::new(
            TrialEventKind::FailsafeEntered,
            Origin::Loop,
            7,
            "stale input",
        );
        assert_eq!(event.event_kind(), Ok(TrialEventKind::FailsafeEntered));
        assert_eq!(event.reason(), "stale input");
    }
}
