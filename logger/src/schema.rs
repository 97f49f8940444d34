//! The logged channels: their topics and `ros2msg` schemas, and the CDR of every bus payload,
//! both ways.
//!
//! | topic | schema | from |
//! |---|---|---|
//! | `/onav/mocap/frames` | `onav_msgs/msg/MocapFrame` | [`MocapFrame`] |
//! | `/onav/robot/cmd` | `onav_msgs/msg/DriveCommand` | [`DriveCommand`] |
//! | `/onav/control/state` | `onav_msgs/msg/NavState` | [`NavState`] |
//! | `/onav/control/timing` | `onav_msgs/msg/TickTiming` | [`TickTiming`] |
//! | `/onav/trial/events` | `onav_msgs/msg/TrialEvent` | [`TrialEvent`] |
//! | `/onav/robot/sent` | `onav_msgs/msg/SentCommand` | [`SentCommand`] |
//! | `/cmd_vel` | `geometry_msgs/msg/Twist` | [`SentCommand`]: linear.x = v, angular.z = omega |
//! | `/tf` | `tf2_msgs/msg/TFMessage` | [`MocapFrame`]: one transform per tracked body |
//! | `/onav/control/goal` | `geometry_msgs/msg/PoseStamped` | [`NavState`]: the goal the law steered to (the Foxglove 3D panel) |
//!
//! [`CHANNELS`] is that table in code, the one place that says which topics exist, with which
//! schema, from which payload, stamped with which of its fields, in which chunks
//! ([`ChannelSpec`]): the writer, the readers and the live view all work from it.
//!
//! The `onav_msgs` types are the bus payloads themselves: each payload's
//! `#[derive(onav_msg::Message)]` (in `onav_bus`) is its one description, so its schema text
//! ([`Channel::schema_text`]), its type name and its CDR ([`Logged::encode_cdr`],
//! [`Logged::decode_cdr`]) carry every field of the payload in the payload's order, and
//! decode gives back the payload bit for bit (f64s included). Two details: a body's name and
//! an event's reason are CDR strings (the text up to the first NUL of the fixed-size field),
//! and a frame's bodies are a sequence of exactly `body_count` elements (the unused slots of
//! the payload are [`onav_bus::Body::EMPTY`], and decode restores them so).
//!
//! `/cmd_vel` and `/tf` are ROS's own types, written here with ROS's own definition texts;
//! `/tf`, one transform per tracked body of a frame, has its own encoder, tuned for the
//! logger's hot path.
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
    Body, DriveCommand, MocapFrame, NavState, Payload, SentCommand, TickTiming, TrialEvent,
    BODY_NAME_LEN,
};
use onav_msg::cdr::{Block, CdrReader, CdrWriter, BLOCK_LEN, PREFIX_LEN};
use onav_msg::text::text_len;
use onav_msg::Message;

pub use onav_msg::DecodeError;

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

/// `geometry_msgs/msg/Twist` with its dependency (ROS's own text).
pub const TWIST_SCHEMA: &str = concat!(
    "# This expresses velocity in free space broken into its linear and angular parts.\n\n",
    "Vector3  linear\nVector3  angular\n",
    sep!(),
    "MSG: geometry_msgs/Vector3\n",
    vector3!(),
);

/// `tf2_msgs/msg/TFMessage` with its dependencies (ROS's own text).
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

/// `geometry_msgs/msg/PoseStamped` with its dependencies (ROS's own text).
pub const POSE_STAMPED_SCHEMA: &str = concat!(
    "# A Pose with reference coordinate frame and timestamp\n\n",
    "std_msgs/Header header\n",
    "Pose pose\n",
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
    "MSG: geometry_msgs/Pose\n",
    "# A representation of pose in free space, composed of position and orientation.\n\n",
    "Point position\n",
    "Quaternion orientation\n",
    sep!(),
    "MSG: geometry_msgs/Point\n",
    "# This contains the position of a point in free space\n",
    "float64 x\nfloat64 y\nfloat64 z\n",
    sep!(),
    "MSG: geometry_msgs/Quaternion\n",
    "# This represents an orientation in free space in quaternion form.\n\n",
    "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
);

/// One logged channel of an onav MCAP file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Channel {
    /// `/onav/mocap/frames`: [`MocapFrame`].
    MocapFrames,
    /// `/onav/robot/cmd`: [`DriveCommand`], the loop's intent.
    RobotCmd,
    /// `/onav/control/state`: [`NavState`].
    ControlState,
    /// `/onav/control/timing`: [`TickTiming`].
    ControlTiming,
    /// `/onav/trial/events`: [`TrialEvent`].
    TrialEvents,
    /// `/onav/robot/sent`: [`SentCommand`], what the actuator sent the robot.
    RobotSent,
    /// `/cmd_vel`: `geometry_msgs/msg/Twist` from each [`SentCommand`].
    CmdVel,
    /// `/tf`: `tf2_msgs/msg/TFMessage` from each [`MocapFrame`].
    Tf,
    /// `/onav/control/goal`: `geometry_msgs/msg/PoseStamped` from each [`NavState`] (its goal).
    Goal,
}

/// Which chunks a channel's messages go in: the bus payloads together, the channels derived
/// for ROS tools (`/tf`, `/cmd_vel`, `/onav/control/goal`) in chunks of their own, so a reader that needs only
/// payloads (resim, play, recover) never decompresses them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ChunkGroup {
    /// The bus payloads, recorded as they travelled.
    Payloads,
    /// Derived from a payload for ROS tools (Foxglove's 3D panel, plots of `/cmd_vel`).
    Derived,
}

/// Everything the file says of one channel: the one table the writer, the readers and the
/// live view work from (docs/logging.md, "Channels").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ChannelSpec {
    /// The channel.
    pub channel: Channel,
    /// The MCAP topic.
    pub topic: &'static str,
    /// The ROS 2 type name, the MCAP schema name.
    pub schema_name: &'static str,
    /// The full `ros2msg` definition, dependencies concatenated.
    pub schema_text: &'static str,
    /// The payload channel its messages are made from (itself for a payload channel).
    pub from: Channel,
    /// The payload field whose CLOCK_MONOTONIC stamp, moved to Unix time by the trial's one
    /// offset, is each message's log time, publish time (and header stamp, for `/tf`).
    pub stamp: &'static str,
    /// The chunks it is written in.
    pub group: ChunkGroup,
}

/// The channels, in [`Channel::index`] order.
pub const CHANNELS: [ChannelSpec; Channel::COUNT] = [
    ChannelSpec {
        channel: Channel::MocapFrames,
        topic: "/onav/mocap/frames",
        schema_name: MocapFrame::TYPE_NAME,
        schema_text: MocapFrame::SCHEMA_TEXT,
        from: Channel::MocapFrames,
        stamp: "publish_time_ns",
        group: ChunkGroup::Payloads,
    },
    ChannelSpec {
        channel: Channel::RobotCmd,
        topic: "/onav/robot/cmd",
        schema_name: DriveCommand::TYPE_NAME,
        schema_text: DriveCommand::SCHEMA_TEXT,
        from: Channel::RobotCmd,
        stamp: "stamp_ns",
        group: ChunkGroup::Payloads,
    },
    ChannelSpec {
        channel: Channel::ControlState,
        topic: "/onav/control/state",
        schema_name: NavState::TYPE_NAME,
        schema_text: NavState::SCHEMA_TEXT,
        from: Channel::ControlState,
        stamp: "stamp_ns",
        group: ChunkGroup::Payloads,
    },
    ChannelSpec {
        channel: Channel::ControlTiming,
        topic: "/onav/control/timing",
        schema_name: TickTiming::TYPE_NAME,
        schema_text: TickTiming::SCHEMA_TEXT,
        from: Channel::ControlTiming,
        stamp: "publish_ns",
        group: ChunkGroup::Payloads,
    },
    ChannelSpec {
        channel: Channel::TrialEvents,
        topic: "/onav/trial/events",
        schema_name: TrialEvent::TYPE_NAME,
        schema_text: TrialEvent::SCHEMA_TEXT,
        from: Channel::TrialEvents,
        stamp: "stamp_ns",
        group: ChunkGroup::Payloads,
    },
    ChannelSpec {
        channel: Channel::RobotSent,
        topic: "/onav/robot/sent",
        schema_name: SentCommand::TYPE_NAME,
        schema_text: SentCommand::SCHEMA_TEXT,
        from: Channel::RobotSent,
        stamp: "stamp_ns",
        group: ChunkGroup::Payloads,
    },
    ChannelSpec {
        channel: Channel::CmdVel,
        topic: "/cmd_vel",
        schema_name: "geometry_msgs/msg/Twist",
        schema_text: TWIST_SCHEMA,
        from: Channel::RobotSent,
        stamp: "stamp_ns",
        group: ChunkGroup::Derived,
    },
    ChannelSpec {
        channel: Channel::Tf,
        topic: "/tf",
        schema_name: "tf2_msgs/msg/TFMessage",
        schema_text: TF_MESSAGE_SCHEMA,
        from: Channel::MocapFrames,
        stamp: "publish_time_ns",
        group: ChunkGroup::Derived,
    },
    ChannelSpec {
        channel: Channel::Goal,
        topic: "/onav/control/goal",
        schema_name: "geometry_msgs/msg/PoseStamped",
        schema_text: POSE_STAMPED_SCHEMA,
        from: Channel::ControlState,
        stamp: "stamp_ns",
        group: ChunkGroup::Derived,
    },
];

impl Channel {
    /// How many channels there are.
    pub const COUNT: usize = 9;

    /// Every channel, in the order of [`Channel::index`].
    pub const ALL: [Channel; Channel::COUNT] = [
        Channel::MocapFrames,
        Channel::RobotCmd,
        Channel::ControlState,
        Channel::ControlTiming,
        Channel::TrialEvents,
        Channel::RobotSent,
        Channel::CmdVel,
        Channel::Tf,
        Channel::Goal,
    ];

    /// The bus payload channels (what a copy of a trial needs: the others derive from them).
    pub const PAYLOADS: [Channel; 6] = [
        Channel::MocapFrames,
        Channel::RobotCmd,
        Channel::ControlState,
        Channel::ControlTiming,
        Channel::TrialEvents,
        Channel::RobotSent,
    ];

    /// Position in [`Channel::ALL`] (for per-channel tables).
    pub const fn index(self) -> usize {
        self as usize
    }

    /// The channel's row of [`CHANNELS`].
    pub const fn spec(self) -> &'static ChannelSpec {
        &CHANNELS[self as usize]
    }

    /// The MCAP topic.
    pub fn topic(self) -> &'static str {
        self.spec().topic
    }

    /// The channel of a topic.
    pub fn from_topic(topic: &str) -> Option<Channel> {
        Channel::ALL.into_iter().find(|c| c.topic() == topic)
    }

    /// The ROS 2 type name, the MCAP schema name.
    pub fn schema_name(self) -> &'static str {
        self.spec().schema_name
    }

    /// The full `ros2msg` definition, dependencies concatenated.
    pub fn schema_text(self) -> &'static str {
        self.spec().schema_text
    }

    /// The chunks its messages go in.
    pub fn group(self) -> ChunkGroup {
        self.spec().group
    }

    /// Whether it is derived from another channel's payload (`/tf`, `/cmd_vel`).
    pub fn is_derived(self) -> bool {
        self.spec().from != self
    }
}

/// A bus payload that is logged on its own channel: its CDR is its [`Message`] encoding, its
/// MCAP sequence and time its [`Payload`] seq and stamp.
pub trait Logged: Message + Payload {
    /// The channel it is logged on.
    const CHANNEL: Channel;

    /// Writes the CDR message into `buf` (cleared first; reuse it to avoid allocating).
    #[inline]
    fn encode_cdr(&self, buf: &mut Vec<u8>) {
        self.encode(buf);
    }

    /// Reads a CDR message back into the payload, bit for bit.
    #[inline]
    fn decode_cdr(data: &[u8]) -> Result<Self, DecodeError> {
        Self::decode(data)
    }

    /// The publisher's sequence number (the MCAP message sequence, truncated to u32).
    #[inline]
    fn log_seq(&self) -> u64 {
        self.seq()
    }

    /// The publish stamp, CLOCK_MONOTONIC ns (the MCAP log time and publish time); for
    /// [`TickTiming`], `publish_ns`, the moment the tick's DriveCommand was sent.
    #[inline]
    fn log_time_ns(&self) -> u64 {
        self.stamp_ns()
    }

    /// Who published it, for per-publisher gap counting (0 when there is one publisher).
    fn publisher_key(&self) -> u32 {
        0
    }
}

impl Logged for MocapFrame {
    const CHANNEL: Channel = Channel::MocapFrames;
}

impl Logged for DriveCommand {
    const CHANNEL: Channel = Channel::RobotCmd;
}

impl Logged for NavState {
    const CHANNEL: Channel = Channel::ControlState;
}

impl Logged for TickTiming {
    const CHANNEL: Channel = Channel::ControlTiming;
}

impl Logged for SentCommand {
    const CHANNEL: Channel = Channel::RobotSent;
}

impl Logged for TrialEvent {
    const CHANNEL: Channel = Channel::TrialEvents;

    /// Every process publishes events, each with its own seq: the origin tells them apart.
    fn publisher_key(&self) -> u32 {
        self.origin
    }
}

/// Largest CDR size of a `TransformStamped` after its frame_id: padding to 4, the child frame
/// (a body name: length, at most [`BODY_NAME_LEN`] bytes, NUL), padding to 8, 7 f64s.
const MAX_TRANSFORM_TAIL: usize = 3 + 4 + BODY_NAME_LEN + 1 + 7 + 56;

/// A `geometry_msgs/msg/Twist`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Twist {
    /// Linear velocity x, y, z, m/s.
    pub linear: [f64; 3],
    /// Angular velocity x, y, z, rad/s.
    pub angular: [f64; 3],
}

impl Twist {
    /// The planar velocity: linear.x = v, angular.z = omega.
    pub fn planar(v: f64, omega: f64) -> Twist {
        Twist {
            linear: [v, 0.0, 0.0],
            angular: [0.0, 0.0, omega],
        }
    }

    /// What the robot was sent: linear.x = v, angular.z = omega.
    pub fn from_sent(sent: &SentCommand) -> Twist {
        Twist::planar(sent.v, sent.omega)
    }

    /// The loop's intent: linear.x = v, angular.z = omega.
    pub fn from_command(cmd: &DriveCommand) -> Twist {
        Twist::planar(cmd.v, cmd.omega)
    }

    /// Writes the CDR message into `buf` (cleared first).
    pub fn encode_cdr(&self, buf: &mut Vec<u8>) {
        let mut w = CdrWriter::new(buf);
        w.f64_array(&self.linear);
        w.f64_array(&self.angular);
    }

    /// Reads a CDR `geometry_msgs/msg/Twist`.
    pub fn decode_cdr(data: &[u8]) -> Result<Twist, DecodeError> {
        let e = DecodeError::cdr(Channel::CmdVel.schema_name());
        let mut r = CdrReader::new(data).map_err(&e)?;
        Ok(Twist {
            linear: r.f64_array().map_err(&e)?,
            angular: r.f64_array().map_err(&e)?,
        })
    }
}

/// The `builtin_interfaces/msg/Time` of a stamp in ns (Unix ns in a trial file; the
/// epoch is the stamp's): (sec, nanosec).
///
/// Seconds saturate at `i32::MAX` (the year 2038 for Unix time, as ROS 2's own `Time`).
pub fn ros_time(stamp_ns: u64) -> (i32, u32) {
    let sec = i32::try_from(stamp_ns / 1_000_000_000).unwrap_or(i32::MAX);
    (sec, (stamp_ns % 1_000_000_000) as u32)
}

/// Writes the `tf2_msgs/msg/TFMessage` of a mocap frame into `buf` (cleared first), with no
/// allocation: one `TransformStamped` per tracked body ([`onav_bus::Body::is_tracked`]), stamped
/// `stamp_ns` (the writer passes the frame's publish time in Unix ns), parent `frame_id`, child
/// frame the body's name, rotation reordered from the payload's `[w, x, y, z]` to ROS's `x, y,
/// z, w`.
pub fn encode_tf(frame: &MocapFrame, stamp_ns: u64, frame_id: &str, buf: &mut Vec<u8>) {
    let mut w = CdrWriter::new(buf);
    let bodies = frame.bodies();
    // Per transform: stamp 8, frame_id string, padding, child string, padding, 7 f64s.
    w.reserve(4 + bodies.len() * (8 + 4 + frame_id.len() + 1 + MAX_TRANSFORM_TAIL) + BLOCK_LEN);
    // One pass over the bodies: the count is filled in after them.
    let count = w.sequence_len_later();
    let (sec, nanosec) = ros_time(stamp_ns);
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
            b.fixed_text(&body.name, text_len(&body.name));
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
    let e = DecodeError::cdr(Channel::Tf.schema_name());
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

/// Writes the `geometry_msgs/msg/PoseStamped` of a state's goal into `buf` (cleared first):
/// stamped `stamp_ns` (the state's stamp in Unix time, as its log time), in `frame_id`, at (goal_x, goal_y, 0), identity
/// orientation (a goal has no heading).
pub fn encode_goal(state: &NavState, stamp_ns: u64, frame_id: &str, buf: &mut Vec<u8>) {
    let mut w = CdrWriter::new(buf);
    let (sec, nanosec) = ros_time(stamp_ns);
    w.i32(sec);
    w.u32(nanosec);
    w.string(frame_id);
    w.f64_array(&[state.goal_x, state.goal_y, 0.0, 0.0, 0.0, 0.0, 1.0]);
}

/// One `geometry_msgs/msg/PoseStamped` read back from `/onav/control/goal`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GoalPose {
    /// header.stamp.sec.
    pub sec: i32,
    /// header.stamp.nanosec.
    pub nanosec: u32,
    /// header.frame_id.
    pub frame_id: String,
    /// pose.position x, y, z, m.
    pub position: [f64; 3],
    /// pose.orientation x, y, z, w.
    pub orientation_xyzw: [f64; 4],
}

/// Reads a CDR `geometry_msgs/msg/PoseStamped`.
pub fn decode_goal(data: &[u8]) -> Result<GoalPose, DecodeError> {
    let e = DecodeError::cdr(Channel::Goal.schema_name());
    let mut r = CdrReader::new(data).map_err(&e)?;
    Ok(GoalPose {
        sec: r.i32().map_err(&e)?,
        nanosec: r.u32().map_err(&e)?,
        frame_id: r.string().map_err(&e)?.to_owned(),
        position: r.f64_array().map_err(&e)?,
        orientation_xyzw: r.f64_array().map_err(&e)?,
    })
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
    /// What the robot was sent.
    Sent(SentCommand),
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
            Sample::Sent(_) => Channel::RobotSent,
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
    /// From `/onav/robot/sent`.
    Sent(SentCommand),
    /// From `/cmd_vel`.
    CmdVel(Twist),
    /// From `/tf`.
    Tf(Vec<Transform>),
    /// From `/onav/control/goal`.
    Goal(GoalPose),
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
            Channel::RobotSent => LoggedMessage::Sent(SentCommand::decode_cdr(data)?),
            Channel::CmdVel => LoggedMessage::CmdVel(Twist::decode_cdr(data)?),
            Channel::Tf => LoggedMessage::Tf(decode_tf(data)?),
            Channel::Goal => LoggedMessage::Goal(decode_goal(data)?),
        })
    }

    /// The bus payload, for the payload channels (None for the derived `/cmd_vel`, `/tf` and
    /// `/onav/control/goal`).
    pub fn sample(&self) -> Option<Sample> {
        Some(match self {
            LoggedMessage::Mocap(m) => Sample::Mocap(*m),
            LoggedMessage::Cmd(m) => Sample::Cmd(*m),
            LoggedMessage::State(m) => Sample::State(*m),
            LoggedMessage::Timing(m) => Sample::Timing(*m),
            LoggedMessage::Event(m) => Sample::Event(*m),
            LoggedMessage::Sent(m) => Sample::Sent(*m),
            LoggedMessage::CmdVel(_) | LoggedMessage::Tf(_) | LoggedMessage::Goal(_) => {
                return None
            }
        })
    }
}

/// Encodes a bus sample into every channel it is recorded on, as the trial file holds it: its
/// own channel, and, when `ros_channels` is on, `/tf` from a frame, `/cmd_vel` from a sent
/// command and `/onav/control/goal` from a state, their header stamps `time_ns` (the sample's
/// stamp in Unix time, [`ChannelSpec::stamp`] moved by the trial's offset). `put` is called
/// once per channel with the CDR bytes (in `buf`, reused). The live viewer (`onav-view`)
/// serves what this gives, so Foxglove sees the same topics, schemas and bytes live as in a
/// recorded trial; the trial writer makes the same bytes in the same order.
pub fn encode_channels(
    sample: &Sample,
    time_ns: u64,
    tf_frame_id: &str,
    ros_channels: bool,
    buf: &mut Vec<u8>,
    mut put: impl FnMut(Channel, &[u8]),
) {
    match sample {
        Sample::Mocap(frame) => {
            frame.encode_cdr(buf);
            put(Channel::MocapFrames, buf);
            if ros_channels {
                encode_tf(frame, time_ns, tf_frame_id, buf);
                put(Channel::Tf, buf);
            }
        }
        Sample::Cmd(cmd) => {
            cmd.encode_cdr(buf);
            put(Channel::RobotCmd, buf);
        }
        Sample::Sent(sent) => {
            sent.encode_cdr(buf);
            put(Channel::RobotSent, buf);
            if ros_channels {
                Twist::from_sent(sent).encode_cdr(buf);
                put(Channel::CmdVel, buf);
            }
        }
        Sample::State(state) => {
            state.encode_cdr(buf);
            put(Channel::ControlState, buf);
            if ros_channels {
                encode_goal(state, time_ns, tf_frame_id, buf);
                put(Channel::Goal, buf);
            }
        }
        Sample::Timing(timing) => {
            timing.encode_cdr(buf);
            put(Channel::ControlTiming, buf);
        }
        Sample::Event(event) => {
            event.encode_cdr(buf);
            put(Channel::TrialEvents, buf);
        }
    }
}

/// The stamp of a bus sample that is the log time of all its channels, CLOCK_MONOTONIC ns
/// ([`ChannelSpec::stamp`]).
pub fn sample_stamp_ns(sample: &Sample) -> u64 {
    match sample {
        Sample::Mocap(m) => m.log_time_ns(),
        Sample::Cmd(m) => m.log_time_ns(),
        Sample::Sent(m) => m.log_time_ns(),
        Sample::State(m) => m.log_time_ns(),
        Sample::Timing(m) => m.log_time_ns(),
        Sample::Event(m) => m.log_time_ns(),
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use onav_bus::{DriveMode, Origin, TrialEventKind, MAX_BODIES, REASON_LEN};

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
            tanh_z: (0.1f64 + 0.2).tanh(),
            u_star: 5.0,
            goal_x: -0.0,
            goal_y: 6.1,
            speed_scale: 0.5,
            ttc: f64::INFINITY,
            ttc_id: -1,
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
            lateness_ns: 50_000,
        }
    }

    /// What the drive sent for tick `seq`: awkward floats, every field set.
    pub(crate) fn sample_sent(seq: u64) -> SentCommand {
        let mut sent = SentCommand::new(
            onav_bus::Actuator::Ros2Twist,
            onav_bus::SentWhy::Stream,
            0.75,
            0.1 + 0.2,
        )
        .from_command(&sample_cmd(seq));
        sent.seq = seq;
        sent.stamp_ns = 5_000_000_200 + seq * 10_000_000;
        sent.limited = (seq % 2) as u32;
        sent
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
        round_trip(sample_sent(7));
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
        let err = MocapFrame::decode_cdr(&buf).unwrap_err();
        assert_eq!(
            err,
            DecodeError::SequenceLength {
                schema: "onav_msgs/msg/MocapFrame",
                field: "bodies",
                count_field: "body_count",
                count: 2,
                len: 3,
                capacity: MAX_BODIES,
            }
        );
        assert_eq!(
            err.to_string(),
            "onav_msgs/msg/MocapFrame: body_count 2 with 3 bodies (at most 32)"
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
        encode_tf(&frame, frame.publish_time_ns, "world", &mut buf);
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
        assert!(Channel::MocapFrames
            .schema_text()
            .contains(concat!(sep!(), "MSG: onav_msgs/Body\n")));
        assert!(TWIST_SCHEMA.ends_with(vector3!()));
        assert!(TF_MESSAGE_SCHEMA.contains(vector3!()));
    }

    /// The encoders and decoders as they were written by hand before the payloads derived
    /// [`Message`] (field by field through [`CdrWriter`]'s public calls, and the bulk frame
    /// encoder), with the schema texts of then: the reference the derived code must match
    /// byte for byte.
    mod reference {
        use super::*;
        use onav_bus::BODY_NAME_LEN;

        /// Smallest CDR size of one `onav_msgs/Body` (id, flags, empty string, 7 f64s).
        const MIN_BODY_CDR: usize = 4 + 4 + 5 + 56;
        /// Largest CDR size of one `onav_msgs/Body`.
        const MAX_BODY_CDR: usize = 4 + 4 + 4 + BODY_NAME_LEN + 1 + 7 + 56;

        /// The text length of a NUL-padded field, the plain way.
        pub(super) fn simple_text_len(field: &[u8]) -> usize {
            let end = field.iter().position(|&b| b == 0).unwrap_or(field.len());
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

        /// The old hand-written encoder of MocapFrame.
        pub(super) fn frame_bulk(p: &MocapFrame, buf: &mut Vec<u8>) {
            let mut w = CdrWriter::new(buf);
            w.u64(p.seq);
            w.u64(p.frame_number);
            w.u64(p.source_time_ns);
            w.u64(p.receive_time_ns);
            w.u64(p.publish_time_ns);
            let bodies = p.bodies();
            w.reserve(52 + bodies.len() * MAX_BODY_CDR + BLOCK_LEN);
            w.u32(p.body_count);
            w.u32(p.reserved);
            w.sequence_len(bodies.len() as u32);
            for body in bodies {
                // One body in one append: id, flags, name, then pos and quat (pos ends 8-aligned,
                // so no padding between them).
                w.block(|b| {
                    b.u32(body.id);
                    b.u32(body.flags);
                    b.fixed_text(&body.name, simple_text_len(&body.name));
                    let ([x, y, z], [qw, qx, qy, qz]) = (body.pos, body.quat);
                    b.f64_array(&[x, y, z, qw, qx, qy, qz]);
                });
            }
        }

        /// The old hand-written encoder of DriveCommand.
        pub(super) fn cmd(p: &DriveCommand, buf: &mut Vec<u8>) {
            let mut w = CdrWriter::new(buf);
            w.u64(p.seq);
            w.u64(p.tick);
            w.u64(p.stamp_ns);
            w.f64(p.v);
            w.f64(p.omega);
            w.u32(p.mode);
            w.u32(p.reserved);
            w.u64(p.input_frame_number);
            w.u64(p.input_seq);
        }

        /// The old hand-written encoder of NavState, with the governor's fields at the end.
        pub(super) fn state(p: &NavState, buf: &mut Vec<u8>) {
            let mut w = CdrWriter::new(buf);
            state_fields_before_governor(p, &mut w);
            w.f64(p.speed_scale);
            w.f64(p.ttc);
            w.i64(p.ttc_id);
        }

        /// NavState as written before the speed governor (no `speed_scale`, `ttc`, `ttc_id`).
        pub(super) fn state_before_governor(p: &NavState, buf: &mut Vec<u8>) {
            let mut w = CdrWriter::new(buf);
            state_fields_before_governor(p, &mut w);
        }

        fn state_fields_before_governor(p: &NavState, w: &mut CdrWriter<'_>) {
            w.u64(p.seq);
            w.u64(p.tick);
            w.u64(p.stamp_ns);
            w.f64(p.z);
            w.f64(p.u);
            w.i64(p.focal_id);
            w.f64(p.eta_h);
            w.f64(p.chi);
            w.f64(p.kappa);
            w.f64(p.phi);
            w.f64(p.robot_x);
            w.f64(p.robot_y);
            w.f64(p.robot_theta);
            w.u32(p.mode);
            w.u32(p.candidates);
            w.f64(p.tanh_z);
            w.f64(p.u_star);
            w.f64(p.goal_x);
            w.f64(p.goal_y);
        }

        /// The old hand-written encoder of TickTiming.
        pub(super) fn timing(p: &TickTiming, buf: &mut Vec<u8>) {
            let mut w = CdrWriter::new(buf);
            w.u64(p.seq);
            w.u64(p.tick);
            w.u64(p.deadline_ns);
            w.u64(p.wake_ns);
            w.u64(p.input_received_ns);
            w.u64(p.input_published_ns);
            w.u64(p.compute_done_ns);
            w.u64(p.publish_ns);
            w.u64(p.overruns);
            w.u64(p.input_gaps);
            w.u64(p.lateness_ns);
        }

        /// The old hand-written decoder of MocapFrame.
        pub(super) fn decode_frame(data: &[u8]) -> Option<MocapFrame> {
            let mut r = CdrReader::new(data).ok()?;
            let mut frame = MocapFrame::EMPTY;
            frame.seq = r.u64().ok()?;
            frame.frame_number = r.u64().ok()?;
            frame.source_time_ns = r.u64().ok()?;
            frame.receive_time_ns = r.u64().ok()?;
            frame.publish_time_ns = r.u64().ok()?;
            let body_count = r.u32().ok()?;
            frame.reserved = r.u32().ok()?;
            let bodies = r.sequence_len(MIN_BODY_CDR).ok()?;
            if bodies != body_count || body_count as usize > MAX_BODIES {
                return None;
            }
            for slot in frame.bodies.iter_mut().take(bodies as usize) {
                slot.id = r.u32().ok()?;
                slot.flags = r.u32().ok()?;
                slot.name = read_fixed_text::<BODY_NAME_LEN>(r.string().ok()?);
                slot.pos = r.f64_array().ok()?;
                slot.quat = r.f64_array().ok()?;
            }
            frame.body_count = body_count;
            Some(frame)
        }

        /// The old hand-written decoder of DriveCommand.
        pub(super) fn decode_cmd(data: &[u8]) -> Option<DriveCommand> {
            let mut r = CdrReader::new(data).ok()?;
            Some(DriveCommand {
                seq: r.u64().ok()?,
                tick: r.u64().ok()?,
                stamp_ns: r.u64().ok()?,
                v: r.f64().ok()?,
                omega: r.f64().ok()?,
                mode: r.u32().ok()?,
                reserved: r.u32().ok()?,
                input_frame_number: r.u64().ok()?,
                input_seq: r.u64().ok()?,
            })
        }

        /// The next f64, or `absent` when the data ends before it (a field added at the end).
        fn or_absent(r: &mut CdrReader<'_>, absent: f64) -> Option<f64> {
            if r.remaining() == 0 {
                Some(absent)
            } else {
                r.f64().ok()
            }
        }

        /// The old hand-written decoder of NavState.
        pub(super) fn decode_state(data: &[u8]) -> Option<NavState> {
            let mut r = CdrReader::new(data).ok()?;
            Some(NavState {
                seq: r.u64().ok()?,
                tick: r.u64().ok()?,
                stamp_ns: r.u64().ok()?,
                z: r.f64().ok()?,
                u: r.f64().ok()?,
                focal_id: r.i64().ok()?,
                eta_h: r.f64().ok()?,
                chi: r.f64().ok()?,
                kappa: r.f64().ok()?,
                phi: r.f64().ok()?,
                robot_x: r.f64().ok()?,
                robot_y: r.f64().ok()?,
                robot_theta: r.f64().ok()?,
                mode: r.u32().ok()?,
                candidates: r.u32().ok()?,
                // Files written before the live view's fields, or the governor's, end here.
                tanh_z: or_absent(&mut r, 0.0)?,
                u_star: or_absent(&mut r, 0.0)?,
                goal_x: or_absent(&mut r, 0.0)?,
                goal_y: or_absent(&mut r, 0.0)?,
                speed_scale: or_absent(&mut r, 1.0)?,
                ttc: or_absent(&mut r, f64::INFINITY)?,
                ttc_id: if r.remaining() == 0 {
                    onav_bus::NO_FOCAL
                } else {
                    r.i64().ok()?
                },
            })
        }

        /// The old hand-written decoder of TickTiming.
        pub(super) fn decode_timing(data: &[u8]) -> Option<TickTiming> {
            let mut r = CdrReader::new(data).ok()?;
            Some(TickTiming {
                seq: r.u64().ok()?,
                tick: r.u64().ok()?,
                deadline_ns: r.u64().ok()?,
                wake_ns: r.u64().ok()?,
                input_received_ns: r.u64().ok()?,
                input_published_ns: r.u64().ok()?,
                compute_done_ns: r.u64().ok()?,
                publish_ns: r.u64().ok()?,
                overruns: r.u64().ok()?,
                input_gaps: r.u64().ok()?,
                lateness_ns: r.u64().ok()?,
            })
        }

        /// The old hand-written decoder of TrialEvent.
        pub(super) fn decode_event(data: &[u8]) -> Option<TrialEvent> {
            let mut r = CdrReader::new(data).ok()?;
            Some(TrialEvent {
                seq: r.u64().ok()?,
                stamp_ns: r.u64().ok()?,
                tick: r.u64().ok()?,
                kind: r.u32().ok()?,
                origin: r.u32().ok()?,
                reason: read_fixed_text::<REASON_LEN>(r.string().ok()?),
            })
        }

        // The schema texts as they were written by hand.

        /// The `onav_msgs/msg/Body` definition, the element of `MOCAP_FRAME_SCHEMA`'s `bodies`.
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
        pub(super) const MOCAP_FRAME_SCHEMA: &str = concat!(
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
        pub(super) const DRIVE_COMMAND_SCHEMA: &str = concat!(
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
        pub(super) const NAV_STATE_SCHEMA: &str = concat!(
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
            "float64 tanh_z\n",
            "float64 u_star\n",
            "float64 goal_x\n",
            "float64 goal_y\n",
            "# The governor's speed scale.\n",
            "float64 speed_scale\n",
            "# The least time to collision, s.\n",
            "float64 ttc\n",
            "# Body id of the human with the least time to collision.\n",
            "int64 ttc_id\n",
        );

        /// `onav_msgs/msg/TickTiming`.
        pub(super) const TICK_TIMING_SCHEMA: &str = concat!(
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
            "uint64 lateness_ns\n",
        );

        /// `onav_msgs/msg/TrialEvent`.
        pub(super) const TRIAL_EVENT_SCHEMA: &str = concat!(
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
            encode_tf(&frame, frame.publish_time_ns, frame_id, &mut got);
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

    fn noisy_cmd(noise: &mut Noise) -> DriveCommand {
        DriveCommand {
            seq: noise.next(),
            tick: noise.next(),
            stamp_ns: noise.next(),
            v: noise.float(),
            omega: noise.float(),
            mode: noise.below(6) as u32,
            reserved: noise.below(2) as u32,
            input_frame_number: noise.next(),
            input_seq: noise.next(),
        }
    }

    fn noisy_state(noise: &mut Noise) -> NavState {
        NavState {
            seq: noise.next(),
            tick: noise.next(),
            stamp_ns: noise.next(),
            z: noise.float(),
            u: noise.float(),
            focal_id: noise.next() as i64,
            eta_h: noise.float(),
            chi: noise.float(),
            kappa: noise.float(),
            phi: noise.float(),
            robot_x: noise.float(),
            robot_y: noise.float(),
            robot_theta: noise.float(),
            mode: noise.below(6) as u32,
            candidates: noise.next() as u32,
            tanh_z: noise.float(),
            u_star: noise.float(),
            goal_x: noise.float(),
            goal_y: noise.float(),
            speed_scale: noise.float(),
            ttc: noise.float(),
            ttc_id: noise.next() as i64,
        }
    }

    fn noisy_timing(noise: &mut Noise) -> TickTiming {
        TickTiming {
            seq: noise.next(),
            tick: noise.next(),
            deadline_ns: noise.next(),
            wake_ns: noise.next(),
            input_received_ns: noise.next(),
            input_published_ns: noise.next(),
            compute_done_ns: noise.next(),
            publish_ns: noise.next(),
            overruns: noise.next(),
            input_gaps: noise.next(),
            lateness_ns: noise.next(),
        }
    }

    fn noisy_event(noise: &mut Noise) -> TrialEvent {
        TrialEvent {
            seq: noise.next(),
            stamp_ns: noise.next(),
            tick: noise.next(),
            kind: noise.below(8) as u32,
            origin: noise.below(8) as u32,
            reason: noise.field::<REASON_LEN>(),
        }
    }

    #[test]
    fn schema_texts_change_only_in_comments() {
        let old = [
            (Channel::MocapFrames, reference::MOCAP_FRAME_SCHEMA),
            (Channel::RobotCmd, reference::DRIVE_COMMAND_SCHEMA),
            (Channel::ControlState, reference::NAV_STATE_SCHEMA),
            (Channel::ControlTiming, reference::TICK_TIMING_SCHEMA),
            (Channel::TrialEvents, reference::TRIAL_EVENT_SCHEMA),
        ];
        // Every line but the comments: field lines, constants, blank lines, separators and
        // `MSG:` lines, in order.
        let bare = |text: &str| -> Vec<String> {
            text.lines()
                .filter(|l| !l.trim_start().starts_with('#'))
                .map(str::to_owned)
                .collect()
        };
        for (channel, old) in old {
            let new = channel.schema_text();
            assert_eq!(bare(new), bare(old), "{channel:?}:\n{new}");
        }
        assert_eq!(
            Channel::MocapFrames.schema_name(),
            "onav_msgs/msg/MocapFrame"
        );
        assert_eq!(
            Channel::RobotCmd.schema_name(),
            "onav_msgs/msg/DriveCommand"
        );
        assert_eq!(
            Channel::ControlState.schema_name(),
            "onav_msgs/msg/NavState"
        );
        assert_eq!(
            Channel::ControlTiming.schema_name(),
            "onav_msgs/msg/TickTiming"
        );
        assert_eq!(
            Channel::TrialEvents.schema_name(),
            "onav_msgs/msg/TrialEvent"
        );
    }

    #[test]
    fn derived_encoders_write_the_old_bytes() {
        let mut noise = Noise(0x2545_f491_4f6c_dd1d);
        let (mut got, mut want) = (Vec::new(), Vec::new());
        for round in 0..3000 {
            let frame = noisy_frame(&mut noise);
            frame.encode_cdr(&mut got);
            reference::frame_bulk(&frame, &mut want);
            assert_eq!(got, want, "frame of round {round}");
            reference::frame(&frame, &mut want);
            assert_eq!(got, want, "frame of round {round}, field by field");

            let cmd = noisy_cmd(&mut noise);
            cmd.encode_cdr(&mut got);
            reference::cmd(&cmd, &mut want);
            assert_eq!(got, want, "command of round {round}");

            let state = noisy_state(&mut noise);
            state.encode_cdr(&mut got);
            reference::state(&state, &mut want);
            assert_eq!(got, want, "state of round {round}");

            let timing = noisy_timing(&mut noise);
            timing.encode_cdr(&mut got);
            reference::timing(&timing, &mut want);
            assert_eq!(got, want, "timing of round {round}");

            let event = noisy_event(&mut noise);
            event.encode_cdr(&mut got);
            reference::event(&event, &mut want);
            assert_eq!(got, want, "event of round {round}");
        }
    }

    #[test]
    fn a_state_written_before_the_governor_decodes_with_the_governor_off() {
        let mut noise = Noise(0x3c6e_f372_fe94_f82b);
        let mut buf = Vec::new();
        for _ in 0..100 {
            let state = noisy_state(&mut noise);
            reference::state_before_governor(&state, &mut buf);
            let old = NavState::decode_cdr(&buf).expect("an old state decodes");
            let want = NavState {
                speed_scale: 1.0,
                ttc: f64::INFINITY,
                ttc_id: onav_bus::NO_FOCAL,
                ..state
            };
            assert!(same(&old, &want), "{old:?}\nwant {want:?}");
            agree(&buf, reference::decode_state, "old state");
        }
    }

    /// Bit for bit the same payload (NaN payloads, unused slots and bytes after a NUL too).
    fn same<M: Logged + core::fmt::Debug>(a: &M, b: &M) -> bool {
        let (mut x, mut y) = (Vec::new(), Vec::new());
        a.encode_cdr(&mut x);
        b.encode_cdr(&mut y);
        x == y && format!("{a:?}") == format!("{b:?}")
    }

    /// The derived decoder and the old one agree on `data`: both refuse it, or both give the
    /// same payload.
    fn agree<M: Logged + core::fmt::Debug>(data: &[u8], old: fn(&[u8]) -> Option<M>, what: &str) {
        match (M::decode_cdr(data), old(data)) {
            (Err(_), None) => {}
            (Ok(new), Some(old)) => assert!(same(&new, &old), "{what}: {new:?}\nold {old:?}"),
            (new, old) => panic!("{what}: derived {new:?}, old {old:?}"),
        }
    }

    /// `data` and some damaged copies: cut short, and with a few bytes changed.
    fn damaged(data: &[u8], noise: &mut Noise) -> Vec<Vec<u8>> {
        let mut out = vec![data.to_vec()];
        for _ in 0..4 {
            out.push(data[..noise.below(data.len() as u64 + 1) as usize].to_vec());
            let mut bad = data.to_vec();
            for _ in 0..=noise.below(3) {
                let i = noise.below(bad.len() as u64) as usize;
                bad[i] = match noise.below(4) {
                    0 => 0,
                    1 => 0xff,
                    _ => noise.next() as u8,
                };
            }
            out.push(bad);
        }
        out
    }

    #[test]
    fn derived_decoders_agree_with_the_old_ones_on_good_cut_and_damaged_bytes() {
        let mut noise = Noise(0x6a09_e667_f3bc_c909);
        let mut buf = Vec::new();
        for round in 0..1500 {
            let mut frame = noisy_frame(&mut noise);
            if round % 2 == 0 {
                // Mostly valid frames, so damage lands in their bodies.
                frame.body_count = frame.body_count.min(MAX_BODIES as u32);
            }
            frame.encode_cdr(&mut buf);
            for data in damaged(&buf, &mut noise) {
                agree(&data, reference::decode_frame, "frame");
            }
            noisy_cmd(&mut noise).encode_cdr(&mut buf);
            for data in damaged(&buf, &mut noise) {
                agree(&data, reference::decode_cmd, "command");
            }
            noisy_state(&mut noise).encode_cdr(&mut buf);
            for data in damaged(&buf, &mut noise) {
                agree(&data, reference::decode_state, "state");
            }
            noisy_timing(&mut noise).encode_cdr(&mut buf);
            for data in damaged(&buf, &mut noise) {
                agree(&data, reference::decode_timing, "timing");
            }
            noisy_event(&mut noise).encode_cdr(&mut buf);
            for data in damaged(&buf, &mut noise) {
                agree(&data, reference::decode_event, "event");
            }
        }
    }
}
