//! The logged channels: their topics, `ros2msg` schemas and the CDR encoding of every bus
//! payload, both ways.
//!
//! | topic | schema | from |
//! |---|---|---|
//! | `/onav/mocap/frames` | `onav_msgs/msg/MocapFrame` | [`MocapFrame`] |
//! | `/onav/robot/cmd` | `onav_msgs/msg/DriveCommand` | [`DriveCommand`] |
//! | `/onav/control/state` | `onav_msgs/msg/NavState` | [`NavState`] |
//! | `/onav/control/timing` | `onav_msgs/msg/TickTiming` | [`TickTiming`] |
//! | `/onav/trial/events` | `onav_msgs/msg/TrialEvent` | [`TrialEvent`] |
//! | `/cmd_vel` | `geometry_msgs/msg/Twist` | [`DriveCommand`]: linear.x = v, angular.z = omega |
//! | `/tf` | `tf2_msgs/msg/TFMessage` | [`MocapFrame`]: one transform per tracked body |
//!
//! The `onav_msgs` definitions carry every field of the bus payload, in the payload's order, so
//! [`Logged::decode_cdr`] gives back the payload bit for bit (f64s included). Two details:
//! a body's name and an event's reason are CDR strings (the text up to the first NUL of the
//! fixed-size field), and a frame's bodies are a sequence of exactly `body_count` elements
//! (the unused slots of the payload are [`onav_bus::Body::EMPTY`], and decode restores them so).
//!
//! Schema texts follow the ROS 2 concatenated form that `mcap-ros2-support`, Foxglove and
//! rosbag2 read: the top-level definition, then each dependency after a line of 80 `=` and a
//! `MSG: pkg/Name` line.
//!
//! ```
//! use onav_logger::schema::Logged;
//! use onav_bus::NavState;
//! let state = NavState { z: 0.1 + 0.2, ..NavState::default() };
//! let mut buf = Vec::new();
//! state.encode_cdr(&mut buf);
//! assert_eq!(NavState::decode_cdr(&buf).unwrap(), state);
//! ```

use onav_bus::{
    Body, DriveCommand, MocapFrame, NavState, TickTiming, TrialEvent, BODY_NAME_LEN, MAX_BODIES,
    REASON_LEN,
};
use onav_msg::cdr::{Block, CdrError, CdrReader, CdrWriter, BLOCK_LEN, KEEP_LOW_BYTES, PREFIX_LEN};

/// MCAP schema encoding of every channel.
pub const SCHEMA_ENCODING: &str = "ros2msg";
/// MCAP message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "cdr";
/// The default parent frame of the `/tf` transforms (the mocap's lab frame).
pub const DEFAULT_TF_FRAME: &str = "world";

/// The separator line between concatenated definitions.
macro_rules! sep {
    () => {
        "\n================================================================================\n"
    };
}

/// The `geometry_msgs/msg/Vector3` definition.
macro_rules! vector3 {
    () => {
        "# This represents a vector in free space.\n\nfloat64 x\nfloat64 y\nfloat64 z\n"
    };
}

/// `geometry_msgs/msg/Twist` with its dependency.
pub const TWIST_SCHEMA: &str = concat!(
    "# This expresses velocity in free space broken into its linear and angular parts.\n\n",
    "Vector3  linear\nVector3  angular\n",
    sep!(),
    "MSG: geometry_msgs/Vector3\n",
    vector3!(),
);

/// `tf2_msgs/msg/TFMessage` with its dependencies.
pub const TF_MESSAGE_SCHEMA: &str = concat!(
    "geometry_msgs/TransformStamped[] transforms\n",
    sep!(),
    "MSG: geometry_msgs/TransformStamped\n",
    "# This expresses a transform from coordinate frame header.frame_id\n",
    "# to the coordinate frame child_frame_id at the time of header.stamp\n\n",
    "std_msgs/Header header\n",
    "string child_frame_id\n",
    "Transform transform\n",
    sep!(),
    "MSG: std_msgs/Header\n",
    "# Standard metadata for higher-level stamped data types.\n\n",
    "builtin_interfaces/Time stamp\n",
    "string frame_id\n",
    sep!(),
    "MSG: builtin_interfaces/Time\n",
    "# Time indicates a specific point in time, relative to a clock's 0 point.\n\n",
    "int32 sec\n",
    "uint32 nanosec\n",
    sep!(),
    "MSG: geometry_msgs/Transform\n",
    "# This represents the transform between two coordinate frames in free space.\n\n",
    "Vector3 translation\n",
    "Quaternion rotation\n",
    sep!(),
    "MSG: geometry_msgs/Vector3\n",
    vector3!(),
    sep!(),
    "MSG: geometry_msgs/Quaternion\n",
    "# This represents an orientation in free space in quaternion form.\n\n",
    "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
);

/// The `onav_msgs/msg/Body` definition, the element of [`MOCAP_FRAME_SCHEMA`]'s `bodies`.
macro_rules! body_definition {
    () => {
        concat!(
            "# One tracked rigid body of a mocap frame.\n\n",
            "uint32 TRACKED=1\n",
            "uint32 OCCLUDED=2\n\n",
            "# Body id: the index in the configured body list, or the source's id.\n",
            "uint32 id\n",
            "# TRACKED and/or OCCLUDED.\n",
            "uint32 flags\n",
            "# Body name (at most 32 bytes).\n",
            "string name\n",
            "# Position in the lab frame, metres.\n",
            "float64[3] pos\n",
            "# Orientation as a unit quaternion, [w, x, y, z].\n",
            "float64[4] quat\n",
        )
    };
}

/// `onav_msgs/msg/MocapFrame` with `onav_msgs/msg/Body`.
pub const MOCAP_FRAME_SCHEMA: &str = concat!(
    "# One motion-capture frame: every body the source reports at one instant.\n",
    "# Stamps are CLOCK_MONOTONIC nanoseconds unless noted.\n\n",
    "# Publisher sequence number (no gaps).\n",
    "uint64 seq\n",
    "# The source's own frame number (Vicon frame counter, VRPN sequence, sim tick).\n",
    "uint64 frame_number\n",
    "# The source's time stamp of the frame, ns (source clock; 0 if unknown).\n",
    "uint64 source_time_ns\n",
    "# When ingest received the frame (socket read).\n",
    "uint64 receive_time_ns\n",
    "# Just before the frame was sent on the bus.\n",
    "uint64 publish_time_ns\n",
    "# How many bodies are in use (the length of bodies).\n",
    "uint32 body_count\n",
    "# Reserved, zero.\n",
    "uint32 reserved\n",
    "# The bodies in use.\n",
    "Body[] bodies\n",
    sep!(),
    "MSG: onav_msgs/Body\n",
    body_definition!(),
);

/// `onav_msgs/msg/DriveCommand`.
pub const DRIVE_COMMAND_SCHEMA: &str = concat!(
    "# The velocity command for the robot, once per loop tick.\n\n",
    "uint32 MODE_RUN=0\n",
    "uint32 MODE_HOLD=1\n",
    "uint32 MODE_FAILSAFE=2\n",
    "uint32 MODE_ARRIVED=3\n\n",
    "# Publisher sequence number (no gaps).\n",
    "uint64 seq\n",
    "# Loop tick this command belongs to.\n",
    "uint64 tick\n",
    "# CLOCK_MONOTONIC at publish, ns.\n",
    "uint64 stamp_ns\n",
    "# Forward speed, m/s (clamped to the platform's limits).\n",
    "float64 v\n",
    "# Turn rate, rad/s, counter-clockwise positive (clamped).\n",
    "float64 omega\n",
    "# One of MODE_*.\n",
    "uint32 mode\n",
    "# Reserved, zero.\n",
    "uint32 reserved\n",
    "# frame_number of the mocap frame the command was computed from (0 if none).\n",
    "uint64 input_frame_number\n",
    "# seq of the mocap frame the command was computed from (2^64-1 if none).\n",
    "uint64 input_seq\n",
);

/// `onav_msgs/msg/NavState`.
pub const NAV_STATE_SCHEMA: &str = concat!(
    "# The law's state and the geometry it used, once per loop tick.\n\n",
    "uint32 MODE_RUN=0\n",
    "uint32 MODE_HOLD=1\n",
    "uint32 MODE_FAILSAFE=2\n",
    "uint32 MODE_ARRIVED=3\n",
    "int64 NO_FOCAL=-1\n\n",
    "# Publisher sequence number (no gaps).\n",
    "uint64 seq\n",
    "# Loop tick.\n",
    "uint64 tick\n",
    "# CLOCK_MONOTONIC at publish, ns.\n",
    "uint64 stamp_ns\n",
    "# Opinion z (> 0: pass left, < 0: pass right).\n",
    "float64 z\n",
    "# Attention u.\n",
    "float64 u\n",
    "# Body id of the focal human, or NO_FOCAL.\n",
    "int64 focal_id\n",
    "# Focal human's heading relative to the human-to-robot line, rad.\n",
    "float64 eta_h\n",
    "# Distance robot to focal human, m.\n",
    "float64 chi\n",
    "# cos(eta_h).\n",
    "float64 kappa\n",
    "# Bearing to the goal relative to the robot's heading, rad.\n",
    "float64 phi\n",
    "# Robot position x used, m.\n",
    "float64 robot_x\n",
    "# Robot position y used, m.\n",
    "float64 robot_y\n",
    "# Robot heading used, rad.\n",
    "float64 robot_theta\n",
    "# One of MODE_*.\n",
    "uint32 mode\n",
    "# How many humans were candidates (in range, in view, approaching).\n",
    "uint32 candidates\n",
);

/// `onav_msgs/msg/TickTiming`.
pub const TICK_TIMING_SCHEMA: &str = concat!(
    "# When each phase of one loop tick happened (CLOCK_MONOTONIC ns).\n\n",
    "# Publisher sequence number (no gaps).\n",
    "uint64 seq\n",
    "# Loop tick.\n",
    "uint64 tick\n",
    "# The absolute deadline the loop slept until.\n",
    "uint64 deadline_ns\n",
    "# When the loop woke (wake - deadline = lateness).\n",
    "uint64 wake_ns\n",
    "# When the loop took the input frame off the bus.\n",
    "uint64 input_received_ns\n",
    "# publish_time_ns of the input frame used (0 if none).\n",
    "uint64 input_published_ns\n",
    "# When the law's step returned.\n",
    "uint64 compute_done_ns\n",
    "# When the DriveCommand was sent.\n",
    "uint64 publish_ns\n",
    "# Missed deadlines since the loop started.\n",
    "uint64 overruns\n",
    "# Mocap frames lost by the loop's subscriber (seq gaps) since start.\n",
    "uint64 input_gaps\n",
);

/// `onav_msgs/msg/TrialEvent`.
pub const TRIAL_EVENT_SCHEMA: &str = concat!(
    "# A change in the trial: start, goal, failsafe in/out, stop, with a reason.\n\n",
    "uint32 KIND_START=0\n",
    "uint32 KIND_GOAL_REACHED=1\n",
    "uint32 KIND_FAILSAFE_ENTERED=2\n",
    "uint32 KIND_FAILSAFE_LEFT=3\n",
    "uint32 KIND_STOP=4\n",
    "uint32 KIND_NOTE=5\n",
    "uint32 ORIGIN_LOOP=0\n",
    "uint32 ORIGIN_INGEST=1\n",
    "uint32 ORIGIN_SIM=2\n",
    "uint32 ORIGIN_LOGGER=3\n",
    "uint32 ORIGIN_LAUNCHER=4\n",
    "uint32 ORIGIN_REPLAY=5\n",
    "uint32 ORIGIN_DRIVE=6\n\n",
    "# Publisher sequence number (no gaps, per publishing process).\n",
    "uint64 seq\n",
    "# CLOCK_MONOTONIC at publish, ns.\n",
    "uint64 stamp_ns\n",
    "# Loop tick at the event (0 outside the loop).\n",
    "uint64 tick\n",
    "# One of KIND_*.\n",
    "uint32 kind\n",
    "# One of ORIGIN_*: which process published the event.\n",
    "uint32 origin\n",
    "# Why (at most 64 bytes).\n",
    "string reason\n",
);

/// One logged channel of an onav MCAP file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Channel {
    /// `/onav/mocap/frames`: [`MocapFrame`].
    MocapFrames,
    /// `/onav/robot/cmd`: [`DriveCommand`].
    RobotCmd,
    /// `/onav/control/state`: [`NavState`].
    ControlState,
    /// `/onav/control/timing`: [`TickTiming`].
    ControlTiming,
    /// `/onav/trial/events`: [`TrialEvent`].
    TrialEvents,
    /// `/cmd_vel`: `geometry_msgs/msg/Twist` from each [`DriveCommand`].
    CmdVel,
    /// `/tf`: `tf2_msgs/msg/TFMessage` from each [`MocapFrame`].
    Tf,
}

impl Channel {
    /// Every channel, in the order of [`Channel::index`].
    pub const ALL: [Channel; 7] = [
        Channel::MocapFrames,
        Channel::RobotCmd,
        Channel::ControlState,
        Channel::ControlTiming,
        Channel::TrialEvents,
        Channel::CmdVel,
        Channel::Tf,
    ];

    /// Position in [`Channel::ALL`] (for per-channel tables).
    pub fn index(self) -> usize {
        self as usize
    }

    /// The MCAP topic.
    pub fn topic(self) -> &'static str {
        match self {
            Channel::MocapFrames => "/onav/mocap/frames",
            Channel::RobotCmd => "/onav/robot/cmd",
            Channel::ControlState => "/onav/control/state",
            Channel::ControlTiming => "/onav/control/timing",
            Channel::TrialEvents => "/onav/trial/events",
            Channel::CmdVel => "/cmd_vel",
            Channel::Tf => "/tf",
        }
    }

    /// The channel of a topic.
    pub fn from_topic(topic: &str) -> Option<Channel> {
        Channel::ALL.into_iter().find(|c| c.topic() == topic)
    }

    /// The ROS 2 type name, the MCAP schema name.
    pub fn schema_name(self) -> &'static str {
        match self {
            Channel::MocapFrames => "onav_msgs/msg/MocapFrame",
            Channel::RobotCmd => "onav_msgs/msg/DriveCommand",
            Channel::ControlState => "onav_msgs/msg/NavState",
            Channel::ControlTiming => "onav_msgs/msg/TickTiming",
            Channel::TrialEvents => "onav_msgs/msg/TrialEvent",
            Channel::CmdVel => "geometry_msgs/msg/Twist",
            Channel::Tf => "tf2_msgs/msg/TFMessage",
        }
    }

    /// The full `ros2msg` definition, dependencies concatenated.
    pub fn schema_text(self) -> &'static str {
        match self {
            Channel::MocapFrames => MOCAP_FRAME_SCHEMA,
            Channel::RobotCmd => DRIVE_COMMAND_SCHEMA,
            Channel::ControlState => NAV_STATE_SCHEMA,
            Channel::ControlTiming => TICK_TIMING_SCHEMA,
            Channel::TrialEvents => TRIAL_EVENT_SCHEMA,
            Channel::CmdVel => TWIST_SCHEMA,
            Channel::Tf => TF_MESSAGE_SCHEMA,
        }
    }
}

/// Why a logged message could not be decoded into its payload.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The CDR itself is malformed or too short.
    #[error("{schema}: {source}")]
    Cdr {
        /// The schema being decoded.
        schema: &'static str,
        /// What was wrong.
        source: CdrError,
    },
    /// A mocap frame's `body_count` disagrees with its bodies, or exceeds [`MAX_BODIES`].
    #[error("onav_msgs/msg/MocapFrame: body_count {body_count} with {bodies} bodies (at most {max})", max = MAX_BODIES)]
    BodyCount {
        /// The `body_count` field.
        body_count: u32,
        /// The length of the `bodies` sequence.
        bodies: u32,
    },
    /// The topic is not one of [`Channel::ALL`].
    #[error("topic {0:?} is not an onav channel")]
    UnknownTopic(String),
}

/// Wraps a [`CdrError`] with the schema name.
fn cdr(schema: &'static str) -> impl Fn(CdrError) -> DecodeError {
    move |source| DecodeError::Cdr { schema, source }
}

/// A bus payload that is logged on its own channel, encoded to and decoded from CDR.
pub trait Logged: Copy + Sized + 'static {
    /// The channel it is logged on.
    const CHANNEL: Channel;
    /// Writes the CDR message into `buf` (cleared first; reuse it to avoid allocating).
    fn encode_cdr(&self, buf: &mut Vec<u8>);
    /// Reads a CDR message back into the payload, bit for bit.
    fn decode_cdr(data: &[u8]) -> Result<Self, DecodeError>;
    /// The publisher's sequence number (the MCAP message sequence, truncated to u32).
    fn log_seq(&self) -> u64;
    /// The publish stamp, CLOCK_MONOTONIC ns (the MCAP log time and publish time).
    fn log_time_ns(&self) -> u64;
    /// Who published it, for per-publisher gap counting (0 when there is one publisher).
    fn publisher_key(&self) -> u32 {
        0
    }
}

/// Writes a fixed-size NUL-padded text field as a CDR string (up to the first NUL; text that
/// is not UTF-8 is cut at its last valid character).
#[inline]
fn write_fixed_text(w: &mut CdrWriter<'_>, field: &[u8]) {
    w.text(&field[..fixed_text_len(field)]);
}

/// The length of a fixed-size NUL-padded field's text: its bytes up to the first NUL, cut to
/// their longest valid UTF-8 prefix. The field comes from shared memory, so it is checked
/// here: one pass eight bytes at a time finds the NUL and whether the text is ASCII (the
/// usual case); only other text goes through the full UTF-8 check.
#[inline]
fn fixed_text_len(field: &[u8]) -> usize {
    const LOW: u64 = 0x0101_0101_0101_0101;
    const HIGH: u64 = 0x8080_8080_8080_8080;
    let mut words = field.chunks_exact(8);
    let mut offset = 0;
    // The high bits of the text's bytes so far: zero while it is ASCII.
    let mut high = 0u64;
    let mut end = None;
    for chunk in &mut words {
        let mut bytes = [0u8; 8];
        bytes.copy_from_slice(chunk);
        let w = u64::from_le_bytes(bytes);
        // The high bit of each zero byte's lane; a lane above a zero byte may be set too, so
        // only the lowest set lane counts, and it is exact.
        let zero = w.wrapping_sub(LOW) & !w & HIGH;
        if zero != 0 {
            let n = (zero.trailing_zeros() / 8) as usize;
            high |= w & KEEP_LOW_BYTES[n] & HIGH;
            end = Some(offset + n);
            break;
        }
        high |= w & HIGH;
        offset += 8;
    }
    let end = end.unwrap_or_else(|| {
        let rest = words.remainder();
        let n = rest.iter().position(|&b| b == 0).unwrap_or(rest.len());
        if !rest[..n].is_ascii() {
            high |= HIGH;
        }
        offset + n
    });
    if high == 0 {
        return end;
    }
    match core::str::from_utf8(&field[..end]) {
        Ok(_) => end,
        Err(e) => e.valid_up_to(),
    }
}

/// Copies text into a fixed-size NUL-padded field, truncated on a char boundary.
fn read_fixed_text<const N: usize>(text: &str) -> [u8; N] {
    let mut out = [0u8; N];
    let mut len = text.len().min(N);
    while len > 0 && !text.is_char_boundary(len) {
        len -= 1;
    }
    out[..len].copy_from_slice(&text.as_bytes()[..len]);
    out
}

/// Smallest CDR size of one `onav_msgs/Body` (id, flags, empty string, 7 f64s).
const MIN_BODY_CDR: usize = 4 + 4 + 5 + 56;
/// Largest CDR size of one `onav_msgs/Body` (id, flags, a full name with its NUL, padding to
/// 8, 7 f64s).
const MAX_BODY_CDR: usize = 4 + 4 + 4 + BODY_NAME_LEN + 1 + 7 + 56;

impl Logged for MocapFrame {
    const CHANNEL: Channel = Channel::MocapFrames;

    fn encode_cdr(&self, buf: &mut Vec<u8>) {
        let mut w = CdrWriter::new(buf);
        w.u64(self.seq);
        w.u64(self.frame_number);
        w.u64(self.source_time_ns);
        w.u64(self.receive_time_ns);
        w.u64(self.publish_time_ns);
        let bodies = self.bodies();
        w.reserve(52 + bodies.len() * MAX_BODY_CDR + BLOCK_LEN);
        w.u32(self.body_count);
        w.u32(self.reserved);
        w.sequence_len(bodies.len() as u32);
        for body in bodies {
            // One body in one append: id, flags, name, then pos and quat (pos ends 8-aligned,
            // so no padding between them).
            w.block(|b| {
                b.u32(body.id);
                b.u32(body.flags);
                b.fixed_text(&body.name, fixed_text_len(&body.name));
                let ([x, y, z], [qw, qx, qy, qz]) = (body.pos, body.quat);
                b.f64_array(&[x, y, z, qw, qx, qy, qz]);
            });
        }
    }

    fn decode_cdr(data: &[u8]) -> Result<Self, DecodeError> {
        let e = cdr(Channel::MocapFrames.schema_name());
        let mut r = CdrReader::new(data).map_err(&e)?;
        let mut frame = MocapFrame::EMPTY;
        frame.seq = r.u64().map_err(&e)?;
        frame.frame_number = r.u64().map_err(&e)?;
        frame.source_time_ns = r.u64().map_err(&e)?;
        frame.receive_time_ns = r.u64().map_err(&e)?;
        frame.publish_time_ns = r.u64().map_err(&e)?;
        let body_count = r.u32().map_err(&e)?;
        frame.reserved = r.u32().map_err(&e)?;
        let bodies = r.sequence_len(MIN_BODY_CDR).map_err(&e)?;
        if bodies != body_count || body_count as usize > MAX_BODIES {
            return Err(DecodeError::BodyCount { body_count, bodies });
        }
        for slot in frame.bodies.iter_mut().take(bodies as usize) {
            slot.id = r.u32().map_err(&e)?;
            slot.flags = r.u32().map_err(&e)?;
            slot.name = read_fixed_text::<BODY_NAME_LEN>(r.string().map_err(&e)?);
            slot.pos = r.f64_array().map_err(&e)?;
            slot.quat = r.f64_array().map_err(&e)?;
        }
        frame.body_count = body_count;
        Ok(frame)
    }

    fn log_seq(&self) -> u64 {
        self.seq
    }

    fn log_time_ns(&self) -> u64 {
        self.publish_time_ns
    }
}

impl Logged for DriveCommand {
    const CHANNEL: Channel = Channel::RobotCmd;

    fn encode_cdr(&self, buf: &mut Vec<u8>) {
        let mut w = CdrWriter::new(buf);
        w.u64(self.seq);
        w.u64(self.tick);
        w.u64(self.stamp_ns);
        w.f64(self.v);
        w.f64(self.omega);
        w.u32(self.mode);
        w.u32(self.reserved);
        w.u64(self.input_frame_number);
        w.u64(self.input_seq);
    }

    fn decode_cdr(data: &[u8]) -> Result<Self, DecodeError> {
        let e = cdr(Channel::RobotCmd.schema_name());
        let mut r = CdrReader::new(data).map_err(&e)?;
        Ok(DriveCommand {
            seq: r.u64().map_err(&e)?,
            tick: r.u64().map_err(&e)?,
            stamp_ns: r.u64().map_err(&e)?,
            v: r.f64().map_err(&e)?,
            omega: r.f64().map_err(&e)?,
            mode: r.u32().map_err(&e)?,
            reserved: r.u32().map_err(&e)?,
            input_frame_number: r.u64().map_err(&e)?,
            input_seq: r.u64().map_err(&e)?,
        })
    }

    fn log_seq(&self) -> u64 {
        self.seq
    }

    fn log_time_ns(&self) -> u64 {
        self.stamp_ns
    }
}

impl Logged for NavState {
    const CHANNEL: Channel = Channel::ControlState;

    fn encode_cdr(&self, buf: &mut Vec<u8>) {
        let mut w = CdrWriter::new(buf);
        w.u64(self.seq);
        w.u64(self.tick);
        w.u64(self.stamp_ns);
        w.f64(self.z);
        w.f64(self.u);
        w.i64(self.focal_id);
        w.f64(self.eta_h);
        w.f64(self.chi);
        w.f64(self.kappa);
        w.f64(self.phi);
        w.f64(self.robot_x);
        w.f64(self.robot_y);
        w.f64(self.robot_theta);
        w.u32(self.mode);
        w.u32(self.candidates);
    }

    fn decode_cdr(data: &[u8]) -> Result<Self, DecodeError> {
        let e = cdr(Channel::ControlState.schema_name());
        let mut r = CdrReader::new(data).map_err(&e)?;
        Ok(NavState {
            seq: r.u64().map_err(&e)?,
            tick: r.u64().map_err(&e)?,
            stamp_ns: r.u64().map_err(&e)?,
            z: r.f64().map_err(&e)?,
            u: r.f64().map_err(&e)?,
            focal_id: r.i64().map_err(&e)?,
            eta_h: r.f64().map_err(&e)?,
            chi: r.f64().map_err(&e)?,
            kappa: r.f64().map_err(&e)?,
            phi: r.f64().map_err(&e)?,
            robot_x: r.f64().map_err(&e)?,
            robot_y: r.f64().map_err(&e)?,
            robot_theta: r.f64().map_err(&e)?,
            mode: r.u32().map_err(&e)?,
            candidates: r.u32().map_err(&e)?,
        })
    }

    fn log_seq(&self) -> u64 {
        self.seq
    }

    fn log_time_ns(&self) -> u64 {
        self.stamp_ns
    }
}

impl Logged for TickTiming {
    const CHANNEL: Channel = Channel::ControlTiming;

    fn encode_cdr(&self, buf: &mut Vec<u8>) {
        let mut w = CdrWriter::new(buf);
        w.u64(self.seq);
        w.u64(self.tick);
        w.u64(self.deadline_ns);
        w.u64(self.wake_ns);
        w.u64(self.input_received_ns);
        w.u64(self.input_published_ns);
        w.u64(self.compute_done_ns);
        w.u64(self.publish_ns);
        w.u64(self.overruns);
        w.u64(self.input_gaps);
    }

    fn decode_cdr(data: &[u8]) -> Result<Self, DecodeError> {
        let e = cdr(Channel::ControlTiming.schema_name());
        let mut r = CdrReader::new(data).map_err(&e)?;
        Ok(TickTiming {
            seq: r.u64().map_err(&e)?,
            tick: r.u64().map_err(&e)?,
            deadline_ns: r.u64().map_err(&e)?,
            wake_ns: r.u64().map_err(&e)?,
            input_received_ns: r.u64().map_err(&e)?,
            input_published_ns: r.u64().map_err(&e)?,
            compute_done_ns: r.u64().map_err(&e)?,
            publish_ns: r.u64().map_err(&e)?,
            overruns: r.u64().map_err(&e)?,
            input_gaps: r.u64().map_err(&e)?,
        })
    }

    fn log_seq(&self) -> u64 {
        self.seq
    }

    /// TickTiming's publish stamp is `publish_ns`, the moment the tick's DriveCommand was sent.
    fn log_time_ns(&self) -> u64 {
        self.publish_ns
    }
}

impl Logged for TrialEvent {
    const CHANNEL: Channel = Channel::TrialEvents;

    fn encode_cdr(&self, buf: &mut Vec<u8>) {
        let mut w = CdrWriter::new(buf);
        w.u64(self.seq);
        w.u64(self.stamp_ns);
        w.u64(self.tick);
        w.u32(self.kind);
        w.u32(self.origin);
        write_fixed_text(&mut w, &self.reason);
    }

    fn decode_cdr(data: &[u8]) -> Result<Self, DecodeError> {
        let e = cdr(Channel::TrialEvents.schema_name());
        let mut r = CdrReader::new(data).map_err(&e)?;
        Ok(TrialEvent {
            seq: r.u64().map_err(&e)?,
            stamp_ns: r.u64().map_err(&e)?,
            tick: r.u64().map_err(&e)?,
            kind: r.u32().map_err(&e)?,
            origin: r.u32().map_err(&e)?,
            reason: read_fixed_text::<REASON_LEN>(r.string().map_err(&e)?),
        })
    }

    fn log_seq(&self) -> u64 {
        self.seq
    }

    fn log_time_ns(&self) -> u64 {
        self.stamp_ns
    }

    /// Every process publishes events, each with its own seq: the origin tells them apart.
    fn publisher_key(&self) -> u32 {
        self.origin
    }
}

/// A `geometry_msgs/msg/Twist`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Twist {
    /// Linear velocity x, y, z, m/s.
    pub linear: [f64; 3],
    /// Angular velocity x, y, z, rad/s.
    pub angular: [f64; 3],
}

impl Twist {
    /// The planar command: linear.x = v, angular.z = omega.
    pub fn from_command(cmd: &DriveCommand) -> Twist {
        Twist {
            linear: [cmd.v, 0.0, 0.0],
            angular: [0.0, 0.0, cmd.omega],
        }
    }

    /// Writes the CDR message into `buf` (cleared first).
    pub fn encode_cdr(&self, buf: &mut Vec<u8>) {
        let mut w = CdrWriter::new(buf);
        w.f64_array(&self.linear);
        w.f64_array(&self.angular);
    }

    /// Reads a CDR `geometry_msgs/msg/Twist`.
    pub fn decode_cdr(data: &[u8]) -> Result<Twist, DecodeError> {
        let e = cdr(Channel::CmdVel.schema_name());
        let mut r = CdrReader::new(data).map_err(&e)?;
        Ok(Twist {
            linear: r.f64_array().map_err(&e)?,
            angular: r.f64_array().map_err(&e)?,
        })
    }
}

/// The `builtin_interfaces/msg/Time` of a CLOCK_MONOTONIC stamp: (sec, nanosec).
///
/// Seconds saturate at `i32::MAX` (68 years of uptime).
pub fn ros_time(stamp_ns: u64) -> (i32, u32) {
    let sec = i32::try_from(stamp_ns / 1_000_000_000).unwrap_or(i32::MAX);
    (sec, (stamp_ns % 1_000_000_000) as u32)
}

/// Writes the `tf2_msgs/msg/TFMessage` of a mocap frame into `buf` (cleared first), with no
/// allocation: one `TransformStamped` per tracked body ([`onav_bus::Body::is_tracked`]), stamped with the
/// frame's publish time, parent `frame_id`, child frame the body's name, rotation reordered
/// from the payload's `[w, x, y, z]` to ROS's `x, y, z, w`.
pub fn encode_tf(frame: &MocapFrame, frame_id: &str, buf: &mut Vec<u8>) {
    let mut w = CdrWriter::new(buf);
    let bodies = frame.bodies();
    // Per transform: stamp 8, frame_id string, padding, child string, padding, 7 f64s.
    w.reserve(4 + bodies.len() * (8 + 4 + frame_id.len() + 1 + 3 + MAX_BODY_CDR - 8) + BLOCK_LEN);
    // One pass over the bodies: the count is filled in after them.
    let count = w.sequence_len_later();
    let (sec, nanosec) = ros_time(frame.publish_time_ns);
    // Every transform starts 4-aligned with the same stamp and frame_id: their bytes (padding
    // to 4 included) are built once and copied, when they are short enough to.
    let mut prefix_bytes = [0; BLOCK_LEN];
    let mut prefix = Block::over(&mut prefix_bytes, 0);
    prefix.i32(sec);
    prefix.u32(nanosec);
    let short_frame_id = prefix.string_in_prefix(frame_id);
    prefix.align(4);
    let short_frame_id = short_frame_id && prefix.len() <= PREFIX_LEN;
    let mut tracked = 0u32;
    for body in bodies.iter().filter(|b| is_tracked(b)) {
        tracked += 1;
        if !short_frame_id {
            w.i32(sec);
            w.u32(nanosec);
            w.string(frame_id);
        }
        w.block(|b| {
            if short_frame_id {
                b.prefix(&prefix);
            }
            // The child frame and the pose: translation, then rotation reordered to x, y,
            // z, w (all 8-aligned, no padding between).
            b.fixed_text(&body.name, fixed_text_len(&body.name));
            let ([x, y, z], [qw, qx, qy, qz]) = (body.pos, body.quat);
            b.f64_array(&[x, y, z, qx, qy, qz, qw]);
        });
    }
    w.set_sequence_len(count, tracked);
}

/// [`Body::is_tracked`] (tracked, every pose number finite) without its short-circuits: a few
/// branch-free operations per body, as `/tf` tests every body of every frame.
#[inline]
fn is_tracked(body: &Body) -> bool {
    let finite = |values: &[f64]| values.iter().fold(true, |all, v| all & v.is_finite());
    (body.flags & Body::TRACKED != 0) & finite(&body.pos) & finite(&body.quat)
}

/// One `geometry_msgs/msg/TransformStamped` read back from `/tf`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Transform {
    /// header.stamp.sec.
    pub sec: i32,
    /// header.stamp.nanosec.
    pub nanosec: u32,
    /// header.frame_id (the parent frame).
    pub frame_id: String,
    /// child_frame_id (the body name).
    pub child_frame_id: String,
    /// transform.translation x, y, z, m.
    pub translation: [f64; 3],
    /// transform.rotation in ROS order x, y, z, w.
    pub rotation_xyzw: [f64; 4],
}

/// Reads a CDR `tf2_msgs/msg/TFMessage` (allocates: for reading logs, not the hot path).
pub fn decode_tf(data: &[u8]) -> Result<Vec<Transform>, DecodeError> {
    let e = cdr(Channel::Tf.schema_name());
    let mut r = CdrReader::new(data).map_err(&e)?;
    // Smallest TransformStamped: stamp 8, two empty strings 5 + 5 (+ padding), 7 f64s.
    let count = r.sequence_len(8 + 10 + 56).map_err(&e)?;
    let mut out = Vec::with_capacity(count as usize);
    for _ in 0..count {
        out.push(Transform {
            sec: r.i32().map_err(&e)?,
            nanosec: r.u32().map_err(&e)?,
            frame_id: r.string().map_err(&e)?.to_owned(),
            child_frame_id: r.string().map_err(&e)?.to_owned(),
            translation: r.f64_array().map_err(&e)?,
            rotation_xyzw: r.f64_array().map_err(&e)?,
        });
    }
    Ok(out)
}

/// Any bus payload the logger records (what its drain thread hands to its write thread).
///
/// Not boxed: the queue between the threads holds the samples by value, so no sample
/// allocates.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Sample {
    /// A mocap frame.
    Mocap(MocapFrame),
    /// A drive command.
    Cmd(DriveCommand),
    /// A navigation state.
    State(NavState),
    /// A tick timing.
    Timing(TickTiming),
    /// A trial event.
    Event(TrialEvent),
}

impl Sample {
    /// The channel the payload is logged on.
    pub fn channel(&self) -> Channel {
        match self {
            Sample::Mocap(_) => Channel::MocapFrames,
            Sample::Cmd(_) => Channel::RobotCmd,
            Sample::State(_) => Channel::ControlState,
            Sample::Timing(_) => Channel::ControlTiming,
            Sample::Event(_) => Channel::TrialEvents,
        }
    }
}

/// One decoded message of an onav MCAP file (frames by value, like the bus carries them).
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq)]
pub enum LoggedMessage {
    /// From `/onav/mocap/frames`.
    Mocap(MocapFrame),
    /// From `/onav/robot/cmd`.
    Cmd(DriveCommand),
    /// From `/onav/control/state`.
    State(NavState),
    /// From `/onav/control/timing`.
    Timing(TickTiming),
    /// From `/onav/trial/events`.
    Event(TrialEvent),
    /// From `/cmd_vel`.
    CmdVel(Twist),
    /// From `/tf`.
    Tf(Vec<Transform>),
}

impl LoggedMessage {
    /// Decodes the CDR data of a message on `channel`.
    pub fn decode(channel: Channel, data: &[u8]) -> Result<LoggedMessage, DecodeError> {
        Ok(match channel {
            Channel::MocapFrames => LoggedMessage::Mocap(MocapFrame::decode_cdr(data)?),
            Channel::RobotCmd => LoggedMessage::Cmd(DriveCommand::decode_cdr(data)?),
            Channel::ControlState => LoggedMessage::State(NavState::decode_cdr(data)?),
            Channel::ControlTiming => LoggedMessage::Timing(TickTiming::decode_cdr(data)?),
            Channel::TrialEvents => LoggedMessage::Event(TrialEvent::decode_cdr(data)?),
            Channel::CmdVel => LoggedMessage::CmdVel(Twist::decode_cdr(data)?),
            Channel::Tf => LoggedMessage::Tf(decode_tf(data)?),
        })
    }

    /// The bus payload, for the five onav channels (None for `/cmd_vel` and `/tf`).
    pub fn sample(&self) -> Option<Sample> {
        Some(match self {
            LoggedMessage::Mocap(m) => Sample::Mocap(*m),
            LoggedMessage::Cmd(m) => Sample::Cmd(*m),
            LoggedMessage::State(m) => Sample::State(*m),
            LoggedMessage::Timing(m) => Sample::Timing(*m),
            LoggedMessage::Event(m) => Sample::Event(*m),
            LoggedMessage::CmdVel(_) | LoggedMessage::Tf(_) => return None,
        })
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use onav_bus::{Body, DriveMode, Origin, TrialEventKind};

    /// A frame with a few bodies and awkward floats.
    pub(crate) fn sample_frame(seq: u64) -> MocapFrame {
        let mut frame = MocapFrame::EMPTY;
        frame.seq = seq;
        frame.frame_number = 1000 + seq;
        frame.source_time_ns = 17;
        frame.receive_time_ns = 5_000_000_000 + seq * 10_000_000;
        frame.publish_time_ns = 5_000_000_100 + seq * 10_000_000;
        frame.push(Body::tracked(
            0,
            "jackal",
            [0.1 + 0.2, -1.0 / 3.0, 0.0],
            [0.5f64.sqrt(), 0.0, 0.0, 0.5f64.sqrt()],
        ));
        frame.push(Body::tracked(
            1,
            "human_1",
            [4.0, f64::MIN_POSITIVE, 1e-300],
            [1.0, 0.0, 0.0, 0.0],
        ));
        let mut occluded = Body::EMPTY;
        occluded.id = 2;
        occluded.flags = Body::OCCLUDED;
        occluded.set_name("human_2");
        frame.push(occluded);
        frame
    }

    pub(crate) fn sample_state(seq: u64) -> NavState {
        NavState {
            seq,
            tick: seq,
            stamp_ns: 5_000_000_000 + seq * 10_000_000,
            z: 0.1 + 0.2,
            u: 1.0 / 3.0,
            focal_id: 1,
            eta_h: -0.25,
            chi: 7.5,
            kappa: 0.75f64.sqrt(),
            phi: std::f64::consts::PI,
            robot_x: -0.0,
            robot_y: 1e-310,
            robot_theta: 2.0f64.sqrt(),
            mode: DriveMode::Run as u32,
            candidates: 2,
        }
    }

    pub(crate) fn sample_cmd(seq: u64) -> DriveCommand {
        DriveCommand {
            seq,
            tick: seq,
            stamp_ns: 5_000_000_000 + seq * 10_000_000,
            v: 0.75,
            omega: 0.1 + 0.2,
            mode: DriveMode::Run as u32,
            reserved: 0,
            input_frame_number: 1000 + seq,
            input_seq: u64::MAX,
        }
    }

    pub(crate) fn sample_timing(seq: u64) -> TickTiming {
        let base = 5_000_000_000 + seq * 10_000_000;
        TickTiming {
            seq,
            tick: seq,
            deadline_ns: base,
            wake_ns: base + 50_000,
            input_received_ns: base + 60_000,
            input_published_ns: base - 1_000_000,
            compute_done_ns: base + 70_000,
            publish_ns: base + 80_000,
            overruns: 3,
            input_gaps: u64::MAX,
        }
    }

    fn round_trip<M: Logged + PartialEq + core::fmt::Debug>(value: M) -> Vec<u8> {
        let mut buf = Vec::new();
        value.encode_cdr(&mut buf);
        let back = M::decode_cdr(&buf).unwrap();
        assert_eq!(back, value);
        buf
    }

    #[test]
    fn every_payload_round_trips_bit_exact() {
        let frame = sample_frame(3);
        round_trip(frame);
        let state = sample_state(4);
        round_trip(state);
        let back = NavState::decode_cdr(&round_trip(state)).unwrap();
        assert_eq!(back.z.to_bits(), (0.1f64 + 0.2).to_bits());
        assert_eq!(back.robot_x.to_bits(), (-0.0f64).to_bits());
        assert_eq!(back.robot_y.to_bits(), 1e-310f64.to_bits());
        round_trip(sample_cmd(5));
        round_trip(sample_timing(6));
        let mut event = TrialEvent::new(TrialEventKind::FailsafeEntered, Origin::Loop, 9, "stale");
        event.seq = 2;
        event.stamp_ns = 77;
        round_trip(event);
        round_trip(TrialEvent::new(
            TrialEventKind::Stop,
            Origin::Launcher,
            0,
            &"é".repeat(32),
        ));
    }

    #[test]
    fn nan_payloads_keep_their_bits() {
        let mut state = sample_state(1);
        state.chi = f64::from_bits(0x7ff8_0000_0000_beef);
        let mut buf = Vec::new();
        state.encode_cdr(&mut buf);
        let back = NavState::decode_cdr(&buf).unwrap();
        assert_eq!(back.chi.to_bits(), 0x7ff8_0000_0000_beef);
    }

    #[test]
    fn full_frame_round_trips() {
        let mut frame = MocapFrame::EMPTY;
        for i in 0..MAX_BODIES {
            let name = "b".repeat(BODY_NAME_LEN);
            frame.push(Body::tracked(
                i as u32,
                &name,
                [i as f64; 3],
                [1.0, 0.0, 0.0, 0.0],
            ));
        }
        round_trip(frame);
    }

    #[test]
    fn lying_body_count_is_an_error() {
        let frame = sample_frame(1);
        let mut buf = Vec::new();
        frame.encode_cdr(&mut buf);
        // body_count sits after five u64s: offset 4 + 40.
        buf[44..48].copy_from_slice(&2u32.to_le_bytes());
        assert_eq!(
            MocapFrame::decode_cdr(&buf),
            Err(DecodeError::BodyCount {
                body_count: 2,
                bodies: 3
            })
        );
        // Truncated anywhere: an error, never a panic.
        frame.encode_cdr(&mut buf);
        for len in 0..buf.len() {
            assert!(MocapFrame::decode_cdr(&buf[..len]).is_err(), "len {len}");
        }
    }

    #[test]
    fn cmd_vel_carries_v_and_omega() {
        let cmd = sample_cmd(1);
        let mut buf = Vec::new();
        Twist::from_command(&cmd).encode_cdr(&mut buf);
        assert_eq!(buf.len(), 4 + 48);
        let twist = Twist::decode_cdr(&buf).unwrap();
        assert_eq!(twist.linear, [0.75, 0.0, 0.0]);
        assert_eq!(twist.angular[2].to_bits(), (0.1f64 + 0.2).to_bits());
    }

    #[test]
    fn tf_has_one_transform_per_tracked_body() {
        let frame = sample_frame(1);
        let mut buf = Vec::new();
        encode_tf(&frame, "world", &mut buf);
        let tf = decode_tf(&buf).unwrap();
        assert_eq!(tf.len(), 2, "the occluded body is left out");
        assert_eq!(tf[0].child_frame_id, "jackal");
        assert_eq!(tf[1].child_frame_id, "human_1");
        assert_eq!(tf[0].frame_id, "world");
        assert_eq!((tf[0].sec, tf[0].nanosec), (5, 10_000_100));
        assert_eq!(tf[0].translation[0].to_bits(), (0.1f64 + 0.2).to_bits());
        let h = 0.5f64.sqrt();
        assert_eq!(tf[0].rotation_xyzw, [0.0, 0.0, h, h]);
    }

    #[test]
    fn schemas_name_their_dependencies() {
        for channel in Channel::ALL {
            let text = channel.schema_text();
            assert_eq!(Channel::from_topic(channel.topic()), Some(channel));
            for section in text.split(sep!()).skip(1) {
                assert!(section.starts_with("MSG: "), "{channel:?}: {section}");
            }
        }
        assert!(MOCAP_FRAME_SCHEMA.ends_with(body_definition!()));
        assert!(TWIST_SCHEMA.ends_with(vector3!()));
        assert!(TF_MESSAGE_SCHEMA.contains(vector3!()));
    }

    /// The encoders as first written, field by field through [`CdrWriter`]'s public calls:
    /// the reference the bulk encoders must match byte for byte.
    mod reference {
        use super::*;

        pub(super) fn fixed_text(w: &mut CdrWriter<'_>, field: &[u8]) {
            let end = field.iter().position(|&b| b == 0).unwrap_or(field.len());
            let text = match core::str::from_utf8(&field[..end]) {
                Ok(text) => text,
                Err(e) => core::str::from_utf8(&field[..e.valid_up_to()]).unwrap(),
            };
            w.string(text);
        }

        pub(super) fn frame(frame: &MocapFrame, buf: &mut Vec<u8>) {
            let mut w = CdrWriter::new(buf);
            w.u64(frame.seq);
            w.u64(frame.frame_number);
            w.u64(frame.source_time_ns);
            w.u64(frame.receive_time_ns);
            w.u64(frame.publish_time_ns);
            let bodies = frame.bodies();
            w.u32(frame.body_count);
            w.u32(frame.reserved);
            w.sequence_len(bodies.len() as u32);
            for body in bodies {
                w.u32(body.id);
                w.u32(body.flags);
                fixed_text(&mut w, &body.name);
                for &v in &body.pos {
                    w.f64(v);
                }
                for &v in &body.quat {
                    w.f64(v);
                }
            }
        }

        pub(super) fn tf(frame: &MocapFrame, frame_id: &str, buf: &mut Vec<u8>) {
            let mut w = CdrWriter::new(buf);
            let tracked = frame.bodies().iter().filter(|b| b.is_tracked()).count();
            w.sequence_len(tracked as u32);
            let (sec, nanosec) = ros_time(frame.publish_time_ns);
            for body in frame.bodies().iter().filter(|b| b.is_tracked()) {
                w.i32(sec);
                w.u32(nanosec);
                w.string(frame_id);
                fixed_text(&mut w, &body.name);
                let [qw, qx, qy, qz] = body.quat;
                for v in body.pos.into_iter().chain([qx, qy, qz, qw]) {
                    w.f64(v);
                }
            }
        }

        pub(super) fn event(event: &TrialEvent, buf: &mut Vec<u8>) {
            let mut w = CdrWriter::new(buf);
            w.u64(event.seq);
            w.u64(event.stamp_ns);
            w.u64(event.tick);
            w.u32(event.kind);
            w.u32(event.origin);
            fixed_text(&mut w, &event.reason);
        }
    }

    /// A deterministic xorshift stream for the generated payloads.
    struct Noise(u64);

    impl Noise {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            self.0
        }

        fn below(&mut self, n: u64) -> u64 {
            self.next() % n
        }

        /// A fixed-size field as shared memory may hold it: a text (ASCII, multi-byte, cut
        /// mid-character, or invalid), then a NUL or not, then zeros or garbage.
        fn field<const N: usize>(&mut self) -> [u8; N] {
            let mut out = [0u8; N];
            let len = self.below(N as u64 + 1) as usize;
            for b in out.iter_mut().take(len) {
                *b = match self.below(10) {
                    0 => 0xc3,
                    1 => 0xa9,
                    2 => 0xff,
                    3 => 0x80 | self.below(64) as u8,
                    _ => b'a' + self.below(26) as u8,
                };
            }
            if self.below(3) == 0 {
                for b in out.iter_mut().skip(len + 1) {
                    *b = self.next() as u8;
                }
            }
            out
        }

        fn float(&mut self) -> f64 {
            match self.below(12) {
                0 => f64::NAN,
                1 => f64::INFINITY,
                2 => -0.0,
                _ => f64::from_bits(self.next() >> 2) - 1.0,
            }
        }
    }

    fn noisy_frame(noise: &mut Noise) -> MocapFrame {
        let mut frame = MocapFrame::EMPTY;
        frame.seq = noise.next();
        frame.frame_number = noise.next();
        frame.source_time_ns = noise.next();
        frame.receive_time_ns = noise.next();
        frame.publish_time_ns = noise.next();
        frame.reserved = noise.below(3) as u32;
        for slot in frame.bodies.iter_mut() {
            slot.id = noise.next() as u32;
            slot.flags = noise.below(4) as u32;
            slot.name = noise.field();
            slot.pos = [noise.float(), noise.float(), noise.float()];
            slot.quat = [noise.float(), noise.float(), noise.float(), noise.float()];
        }
        // Any count, a lying one (more than the slots) included.
        frame.body_count = match noise.below(8) {
            0 => 1000,
            _ => noise.below(MAX_BODIES as u64 + 1) as u32,
        };
        frame
    }

    #[test]
    fn bulk_encoders_write_the_reference_bytes() {
        let mut noise = Noise(0x9e37_79b9_7f4a_7c15);
        let frame_ids = [
            String::new(),
            "world".to_owned(),
            "w".repeat(10),
            "w".repeat(11),
            "w".repeat(12),
            "é".repeat(7),
            "lab/vicon_origin_frame".to_owned(),
            "x".repeat(300),
        ];
        let (mut got, mut want) = (Vec::new(), Vec::new());
        for round in 0..3000 {
            let frame = noisy_frame(&mut noise);
            frame.encode_cdr(&mut got);
            reference::frame(&frame, &mut want);
            assert_eq!(got, want, "frame of round {round}");
            let frame_id = &frame_ids[round % frame_ids.len()];
            encode_tf(&frame, frame_id, &mut got);
            reference::tf(&frame, frame_id, &mut want);
            assert_eq!(got, want, "/tf of round {round}, frame_id {frame_id:?}");

            let mut event = TrialEvent::new(TrialEventKind::Note, Origin::Sim, 3, "");
            event.reason = noise.field();
            event.encode_cdr(&mut got);
            reference::event(&event, &mut want);
            assert_eq!(got, want, "event of round {round}");
        }
    }

    #[test]
    fn branch_free_tracking_agrees_with_the_payloads() {
        let mut noise = Noise(0x1234_5678_9abc_def1);
        for _ in 0..2000 {
            let frame = noisy_frame(&mut noise);
            for body in &frame.bodies {
                assert_eq!(is_tracked(body), body.is_tracked(), "{body:?}");
            }
        }
    }

    #[test]
    fn text_fields_stop_at_the_first_nul_and_the_last_valid_character() {
        let cases: [(&[u8], usize); 7] = [
            (b"", 0),
            (b"jackal\0\0", 6),
            (b"abcdefghijklmnop", 16),
            (b"abcdefgh\0zzzzzzz", 8),
            ("é".as_bytes(), 2),
            (&[b'a', 0xc3], 1),
            (&[0xff, b'a', 0], 0),
        ];
        for (field, len) in cases {
            assert_eq!(fixed_text_len(field), len, "{field:?}");
        }
    }
}
