//! The VRPN tracker client's protocol state, pure: bytes in, frames and events out, no socket and
//! no clock (every time is an argument). [`vrpn`] is the message codec; this is what a
//! `vrpn_Tracker_Remote` does with the messages of one TCP connection; `onav_ingest::vrpn_client`
//! runs it on a socket (connect, reconnect, read, keep-alive, publish).
//!
//! # What the client does on a connection
//!
//! 1. Writes its cookie (log mode 0) followed by its own sender descriptions (`VRPN Control`,
//!    then each configured tracker name) and type descriptions (the four connection
//!    notifications, then `vrpn_Tracker Pos_Quat`, `vrpn_Base ping_message` and
//!    `vrpn_Base pong_message`), as a `vrpn_Tracker_Remote` does ([`VrpnClient::hello`]).
//! 2. Reads and checks the server's cookie (VRPN 07.xx; any minor version).
//! 3. Learns the server's sender and type ids from its descriptions: a sender whose name is a
//!    configured tracker maps to it, a type named `vrpn_Tracker Pos_Quat` is a report, one named
//!    `vrpn_Base pong_message` a pong. Ids are per connection; the tables are cleared on
//!    reconnect ([`VrpnClient::connection_opened`]).
//! 4. Each report from a configured (tracker, sensor) updates that body: position (m), the
//!    quaternion reordered from VRPN's `x, y, z, w` to the bus's `[w, x, y, z]` and normalised,
//!    the sender's time stamp. Reports of sensors no entry maps are counted
//!    (`unconfigured_ignored`) and dropped; other message types (velocity, text, ...) are
//!    counted (`ignored`) and dropped.
//! 5. Keeps the connection alive: pings every configured tracker once the handshake is done and
//!    then every `ping_interval_ns` ([`VrpnClient::keepalive`]: zero-length
//!    `vrpn_Base ping_message`s from the tracker's sender, what a `vrpn_BaseClass` client sends);
//!    the server's device of that name answers each with a pong (counted, `pongs`). A server
//!    with nothing to report (no body in view, a paused stream) still sends bytes, so the
//!    caller's silence timeout drops only a connection whose server is really gone.
//!
//! # Frames: one per mocap cycle
//!
//! Like the Vicon frame assembly: every frame carries every configured body in the order of
//! `bodies` (id = index), never removing one. A body is [`Body::TRACKED`] when it has been
//! reported within `occluded_after_ns`, else [`Body::OCCLUDED`] at its last pose (zero position
//! and identity orientation if never seen); when the connection drops, every body is flagged not
//! tracked at once. A report whose pose is unusable (a NaN or infinite number, a coordinate
//! beyond `max_position_m`, a quaternion whose norm is not within
//! [`vrpn::MAX_QUAT_NORM_ERROR`] of 1) flags only its own body not tracked (flags 0, its last
//! good pose kept) until a good report of it comes; it is counted per body (`bad_poses`) and
//! reported ([`ClientEvent::BadPose`]); the rest of the cycle is used.
//!
//! A VRPN server sends one report per tracker sensor per mocap cycle: Vicon Tracker and Motive
//! one tracker per object, the reference `vrpn_server` one message per sensor of each of its
//! devices. The reports of one cycle share a time stamp, or, where each tracker stamps its own
//! reports (the reference server's devices each read the clock), lie within microseconds of
//! each other; they may come in one read or several. The client gathers them into one *cycle*
//! and publishes one frame per cycle (with `per_cycle`):
//!
//! - a cycle opens with the first report after the last frame;
//! - it is published at once when every configured sensor has reported in it;
//! - a report that starts the next cycle publishes the open one first: one of a sensor that has
//!   already reported in the open cycle with another time stamp, or one whose time stamp is
//!   more than `cycle_wait_ns` from the cycle's first (a new time stamp);
//! - else it is published `cycle_wait_ns` after its first report was received (a sensor is
//!   missing: occluded, or a tracker the server does not have), by the read that finds the time
//!   past ([`VrpnClient::received`]) or by the caller's [`VrpnClient::poll`] at
//!   [`VrpnClient::cycle_deadline_ns`].
//!
//! So three trackers at 100 Hz give 100 frames a second, not 300, and a frame-triggered loop
//! ticks once per cycle. `frame_number` counts cycles, monotonic across reconnects;
//! `source_time_ns` is the latest report's sender time stamp (the server's clock, normally Unix
//! time); `receive_time_ns` is the time the caller gave for the read that delivered the latest
//! report. Without `per_cycle` the caller publishes at its own rate
//! ([`VrpnClient::publish_now`]).
//!
//! # Failures
//!
//! A bad cookie or a length word that breaks the framing ([`vrpn::VrpnError::loses_framing`])
//! is a [`LinkError`]: the caller drops the connection. A message that is malformed inside a
//! sane length (bad name, a report that is not 64 bytes or has a negative sensor, ...) is
//! counted (`malformed`) and skipped; the stream carries on. Occlusion is counted
//! (`occlusions`: bodies going from tracked to not; `stale_frames`: frames with a body not
//! tracked). What a user may want to read about (handshake, the server's sender names, drops,
//! occlusions, bad poses) goes to [`ClientOutput::event`] as a [`ClientEvent`].
//!
//! Nothing allocates per message: one receive buffer of [`vrpn::MAX_MESSAGE_LEN`] plus slack,
//! three 2000-entry id tables and the ping's bytes are made at start.
//!
//! ```
//! use onav_wire::vrpn::{self, Message, MessageBody, PosQuat, Timestamp};
//! use onav_wire::vrpn_client::{ClientSettings, Frames, TrackerSensor, VrpnClient};
//!
//! let settings = ClientSettings::new(vec![TrackerSensor::new("Tracker0", 0, "jackal")]);
//! let mut client = VrpnClient::new(&["jackal"], &settings);
//! client.connection_opened();
//!
//! // What a server sends: its cookie, its names, one report.
//! let time = Timestamp { sec: 1_700_000_000, usec: 0 };
//! let report = PosQuat { sensor: 0, pos: [1.0, 2.0, 0.0], quat_xyzw: [0.0, 0.0, 0.0, 1.0] }.encode();
//! let mut wire = vrpn::encode_cookie(0).to_vec();
//! for body in [
//!     MessageBody::SenderDescription { id: 0, name: "Tracker0" },
//!     MessageBody::TypeDescription { id: 0, name: vrpn::POS_QUAT_TYPE },
//!     MessageBody::User { type_id: 0, sender: 0, payload: &report },
//! ] {
//!     let mut out = [0u8; 128];
//!     let n = vrpn::encode(&Message { time, seq: 0, body }, &mut out).unwrap();
//!     wire.extend_from_slice(&out[..n]);
//! }
//!
//! let mut frame = onav_bus::MocapFrame::EMPTY;
//! let mut published = Vec::new();
//! client.feed(&wire, 1_000, &mut frame, &mut Frames(|f: &mut onav_bus::MocapFrame| {
//!     published.push(*f);
//!     true
//! })).unwrap();
//! // The only configured sensor reported: the cycle is complete, one frame.
//! let jackal = published[0].body_by_name("jackal").unwrap();
//! assert!(jackal.is_tracked());
//! assert_eq!((jackal.pos, jackal.quat), ([1.0, 2.0, 0.0], [1.0, 0.0, 0.0, 0.0]));
//! assert_eq!(published[0].source_time_ns, 1_700_000_000_000_000_000);
//! ```

use std::fmt;

use onav_bus::{Body, MocapFrame};

use crate::vrpn::{self, Message, MessageBody, PosQuat, Timestamp, VrpnError, MAX_IDS};

/// Receive buffer bytes beyond the largest message, so a read always has room.
const READ_SLACK: usize = 16 * 1024;
/// A remote sender that is no configured tracker.
const NO_TRACKER: u8 = u8::MAX;
/// This client's own type id of `vrpn_Base ping_message` (its place in [`VrpnClient::hello`]).
const LOCAL_PING_TYPE: i32 = vrpn::CONTROL_TYPES.len() as i32 + 1;
/// How long a cycle waits for missing sensors by default, ns (2 ms: below the period of any
/// mocap rate up to 500 Hz, far above the microseconds between the reports of one cycle).
pub const DEFAULT_CYCLE_WAIT_NS: u64 = 2_000_000;
/// How often a connection is pinged by default, ns (VRPN's own ping period, 1 s).
pub const DEFAULT_PING_INTERVAL_NS: u64 = 1_000_000_000;

/// The counters of a VRPN client.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct VrpnStats {
    /// Bytes read from the server(s).
    pub bytes: u64,
    /// Messages framed (cookies excluded), malformed ones included.
    pub messages: u64,
    /// Tracker reports of configured sensors used (bad poses excluded).
    pub reports: u64,
    /// Mocap cycles (reports gathered into one frame); the frames' `frame_number`.
    pub cycles: u64,
    /// Frames sent on the bus.
    pub frames_published: u64,
    /// Messages dropped as malformed (and framing losses, which also drop the connection).
    pub malformed: u64,
    /// Reports of configured sensors whose pose was unusable (the body flagged not tracked).
    pub bad_poses: u64,
    /// Well-formed reports of a tracker or sensor no configured sensor maps.
    pub unconfigured_ignored: u64,
    /// User messages of other types (velocity, acceleration, text, ...) and system messages
    /// this TCP-only client has no use for.
    pub ignored: u64,
    /// Ping rounds sent (one ping per configured tracker each).
    pub pings: u64,
    /// Pongs received.
    pub pongs: u64,
    /// Handshakes completed (the server's cookie accepted).
    pub connects: u64,
    /// TCP connects (or hello writes) that failed.
    pub connect_failures: u64,
    /// Connections dropped because the server's cookie was not VRPN 07.
    pub handshake_failures: u64,
    /// Connections lost or dropped after the handshake (closed, read error, framing, silence).
    pub disconnects: u64,
    /// Bodies that went from tracked to not tracked.
    pub occlusions: u64,
    /// Frames published with at least one body not tracked.
    pub stale_frames: u64,
    /// Publishes the bus refused.
    pub publish_errors: u64,
}

impl fmt::Display for VrpnStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "bytes={} messages={} reports={} cycles={} frames_published={} malformed={} \
             bad_poses={} unconfigured_ignored={} ignored={} pings={} pongs={} connects={} \
             connect_failures={} handshake_failures={} disconnects={} occlusions={} \
             stale_frames={} publish_errors={}",
            self.bytes,
            self.messages,
            self.reports,
            self.cycles,
            self.frames_published,
            self.malformed,
            self.bad_poses,
            self.unconfigured_ignored,
            self.ignored,
            self.pings,
            self.pongs,
            self.connects,
            self.connect_failures,
            self.handshake_failures,
            self.disconnects,
            self.occlusions,
            self.stale_frames,
            self.publish_errors
        )
    }
}

/// Why [`VrpnClient`] gave up on a connection (the caller drops it and reconnects).
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum LinkError {
    /// The server's cookie is not VRPN 07.xx.
    #[error("server handshake refused: {0}")]
    Cookie(VrpnError),
    /// A length word broke the message framing.
    #[error("message framing lost: {0}")]
    Framing(VrpnError),
    /// No connection is open ([`VrpnClient::connection_opened`] not called).
    #[error("no connection open")]
    Closed,
}

/// What happened on the way from bytes to frames that a user may want to read about (ingest
/// logs these); none changes what is published.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ClientEvent<'a> {
    /// The server's cookie was accepted: messages flow.
    Handshake {
        /// The server's VRPN minor version.
        server_minor: u8,
    },
    /// The server named one of its senders.
    SenderDescribed {
        /// The server's id for it.
        id: i32,
        /// Its name.
        name: &'a str,
        /// Whether it is a configured tracker.
        configured: bool,
    },
    /// A message malformed inside a sane length was dropped.
    Malformed(VrpnError),
    /// A well-formed report of a (tracker, sensor) no configured sensor maps was dropped.
    Unmapped {
        /// The server's sender id.
        sender: i32,
        /// The sensor.
        sensor: i32,
    },
    /// A report of a configured sensor had an unusable pose: its body is flagged not tracked.
    BadPose {
        /// The body's name.
        body: &'a str,
        /// What was wrong ([`VrpnError::NotFinite`], [`VrpnError::OutOfRange`],
        /// [`VrpnError::BadQuaternion`]).
        error: VrpnError,
    },
    /// A body went from tracked to not tracked.
    Occluded {
        /// The body's name.
        body: &'a str,
        /// How long ago it was last reported, ns (`None`: not since the connection opened).
        age_ns: Option<u64>,
    },
    /// A body occluded before is tracked again.
    TrackedAgain {
        /// The body's name.
        body: &'a str,
    },
}

/// Where a [`VrpnClient`]'s output goes: the frames to publish, and the events on the way.
pub trait ClientOutput {
    /// Publishes a frame; returns whether the bus took it.
    fn frame(&mut self, frame: &mut MocapFrame) -> bool;
    /// Something a user may want to know; dropped unless the output wants it.
    fn event(&mut self, event: ClientEvent<'_>) {
        let _ = event;
    }
}

/// A [`ClientOutput`] that hands frames to a function and drops the events.
#[derive(Debug)]
pub struct Frames<F>(pub F);

impl<F: FnMut(&mut MocapFrame) -> bool> ClientOutput for Frames<F> {
    fn frame(&mut self, frame: &mut MocapFrame) -> bool {
        (self.0)(frame)
    }
}

/// One tracker sensor and the body it is.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TrackerSensor {
    /// The tracker's VRPN sender name (`"Tracker0"`): 1 to [`vrpn::MAX_NAME_LEN`] bytes, no NUL
    /// (a longer name is never described to the server, so it never maps).
    pub tracker: String,
    /// The sensor id within the tracker.
    pub sensor: u32,
    /// The body's name (one of the client's `bodies`).
    pub body: String,
}

impl TrackerSensor {
    /// A sensor mapping.
    pub fn new(tracker: &str, sensor: u32, body: &str) -> TrackerSensor {
        TrackerSensor {
            tracker: tracker.to_owned(),
            sensor,
            body: body.to_owned(),
        }
    }
}

/// What a [`VrpnClient`] is configured with.
#[derive(Clone, Debug, PartialEq)]
pub struct ClientSettings {
    /// The tracker sensors and the bodies they are.
    pub sensors: Vec<TrackerSensor>,
    /// A body not reported for this long is flagged not tracked, ns.
    pub occluded_after_ns: u64,
    /// A frame per mocap cycle (else the caller publishes at its own rate).
    pub per_cycle: bool,
    /// How long a cycle waits for a missing sensor, and how far apart the time stamps of one
    /// cycle may lie, ns.
    pub cycle_wait_ns: u64,
    /// Largest |coordinate| of a usable report, m (at most [`vrpn::MAX_POSITION_M`]).
    pub max_position_m: f64,
    /// Time between pings of a streaming connection, ns.
    pub ping_interval_ns: u64,
}

impl ClientSettings {
    /// These sensors, bodies occluded after 0.1 s, a frame per cycle (a 2 ms wait), poses
    /// within 1 km, a ping a second.
    pub fn new(sensors: Vec<TrackerSensor>) -> ClientSettings {
        ClientSettings {
            sensors,
            occluded_after_ns: 100_000_000,
            per_cycle: true,
            cycle_wait_ns: DEFAULT_CYCLE_WAIT_NS,
            max_position_m: vrpn::MAX_POSITION_M,
            ping_interval_ns: DEFAULT_PING_INTERVAL_NS,
        }
    }
}

/// A fixed receive buffer: bytes read but not yet consumed.
#[derive(Clone, Debug)]
struct StreamBuffer {
    buf: Box<[u8]>,
    start: usize,
    end: usize,
}

impl StreamBuffer {
    fn new() -> StreamBuffer {
        StreamBuffer {
            buf: vec![0u8; vrpn::MAX_MESSAGE_LEN + READ_SLACK].into_boxed_slice(),
            start: 0,
            end: 0,
        }
    }

    fn clear(&mut self) {
        self.start = 0;
        self.end = 0;
    }

    fn data(&self) -> &[u8] {
        &self.buf[self.start..self.end]
    }

    fn consume(&mut self, n: usize) {
        self.start = (self.start + n).min(self.end);
        if self.start == self.end {
            self.clear();
        }
    }

    /// Free space after the data, compacting first when the tail is short.
    fn spare_mut(&mut self) -> &mut [u8] {
        if self.start > 0 && self.buf.len() - self.end < READ_SLACK {
            self.buf.copy_within(self.start..self.end, 0);
            self.end -= self.start;
            self.start = 0;
        }
        &mut self.buf[self.end..]
    }

    fn commit(&mut self, n: usize) {
        self.end = (self.end + n).min(self.buf.len());
    }
}

/// Where a connection stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Phase {
    /// No connection.
    Closed,
    /// Connected, the server's cookie not yet read.
    AwaitCookie,
    /// Handshake done: messages.
    Streaming,
}

/// One configured (tracker, sensor) -> body.
#[derive(Clone, Copy, Debug)]
struct SensorMap {
    tracker: u8,
    sensor: i32,
    body: u8,
}

/// Per body: when it was last reported and what the last frame said.
#[derive(Clone, Copy, Debug, Default)]
struct BodyMeta {
    last_seen_ns: Option<u64>,
    tracked: bool,
    occluded_before: bool,
    /// The latest report of it had an unusable pose.
    bad: bool,
    /// Reports of it with an unusable pose.
    bad_poses: u64,
}

/// The cycle being gathered.
#[derive(Clone, Copy, Debug)]
struct Cycle {
    /// The time stamp of its first report.
    first_time: Timestamp,
    /// When its first report was received, ns.
    opened_ns: u64,
    /// Which sensors (bit = index in `Core::sensors`) have reported in it.
    reported: u64,
}

/// Everything but the receive buffer (so a message borrowed from the buffer can be handled).
#[derive(Clone, Debug)]
struct Core {
    trackers: Vec<String>,
    sensors: Vec<SensorMap>,
    /// The time stamp of each sensor's latest report.
    sensor_times: Vec<Timestamp>,
    /// Every sensor's bit (the sensors a complete cycle has).
    all_sensors: u64,
    bodies: Vec<Body>,
    meta: Vec<BodyMeta>,
    occluded_after_ns: u64,
    per_cycle: bool,
    cycle_wait_ns: u64,
    max_position_m: f64,
    ping_interval_ns: u64,
    phase: Phase,
    /// Remote sender id -> tracker index (or [`NO_TRACKER`]).
    senders: Box<[u8; MAX_IDS]>,
    /// Remote type id -> is `vrpn_Tracker Pos_Quat`.
    pos_quat: Box<[bool; MAX_IDS]>,
    /// Remote type id -> is `vrpn_Base pong_message`.
    pong: Box<[bool; MAX_IDS]>,
    cycle: Option<Cycle>,
    /// Bodies reported (good pose or bad) since [`VrpnClient::take_reported`].
    reported: u64,
    /// When the next ping is due (`None`: no streaming connection), ns.
    next_ping_ns: Option<u64>,
    ping_seq: u32,
    ping_bytes: Vec<u8>,
    last_source_time_ns: u64,
    last_receive_ns: u64,
    stats: VrpnStats,
}

/// The VRPN client's protocol state and bodies, without a socket (see the module doc).
#[derive(Clone, Debug)]
pub struct VrpnClient {
    buffer: StreamBuffer,
    core: Core,
}

/// A sensor's bit in a cycle's `reported` set (sensors past 64 are never waited for).
fn sensor_bit(index: usize) -> u64 {
    if index < 64 {
        1 << index
    } else {
        0
    }
}

impl VrpnClient {
    /// A client for these bodies (their order fixes the ids) and settings. Sensors naming a
    /// body not in `bodies` are left out.
    pub fn new<S: AsRef<str>>(bodies: &[S], settings: &ClientSettings) -> VrpnClient {
        let mut trackers: Vec<String> = Vec::new();
        let mut sensors = Vec::new();
        for s in &settings.sensors {
            let Some(body) = bodies.iter().position(|b| b.as_ref() == s.body) else {
                continue;
            };
            let tracker = match trackers.iter().position(|t| *t == s.tracker) {
                Some(t) => t,
                None => {
                    trackers.push(s.tracker.clone());
                    trackers.len() - 1
                }
            };
            if let (Ok(tracker @ 0..=254), Ok(body), Ok(sensor)) = (
                u8::try_from(tracker),
                u8::try_from(body),
                i32::try_from(s.sensor),
            ) {
                sensors.push(SensorMap {
                    tracker,
                    sensor,
                    body,
                });
            }
        }
        let bodies: Vec<Body> = bodies
            .iter()
            .take(onav_bus::MAX_BODIES)
            .enumerate()
            .map(|(i, name)| {
                let mut body = Body {
                    id: i as u32,
                    flags: Body::OCCLUDED,
                    ..Body::EMPTY
                };
                body.set_name(name.as_ref());
                body
            })
            .collect();
        let all_sensors = (0..sensors.len()).fold(0, |all, i| all | sensor_bit(i));
        let mut client = VrpnClient {
            buffer: StreamBuffer::new(),
            core: Core {
                trackers,
                sensor_times: vec![Timestamp::default(); sensors.len()],
                sensors,
                all_sensors,
                meta: vec![BodyMeta::default(); bodies.len()],
                bodies,
                occluded_after_ns: settings.occluded_after_ns,
                per_cycle: settings.per_cycle,
                cycle_wait_ns: settings.cycle_wait_ns,
                max_position_m: settings.max_position_m,
                ping_interval_ns: settings.ping_interval_ns.max(1),
                phase: Phase::Closed,
                senders: Box::new([NO_TRACKER; MAX_IDS]),
                pos_quat: Box::new([false; MAX_IDS]),
                pong: Box::new([false; MAX_IDS]),
                cycle: None,
                reported: 0,
                next_ping_ns: None,
                ping_seq: 0,
                ping_bytes: Vec::new(),
                last_source_time_ns: 0,
                last_receive_ns: 0,
                stats: VrpnStats::default(),
            },
        };
        // The ping's bytes have their final size from the start (only the stamps change).
        client.core.encode_pings(Timestamp::default());
        client
    }

    /// The distinct tracker (sender) names this client asks for, in config order.
    pub fn trackers(&self) -> &[String] {
        &self.core.trackers
    }

    /// What the client writes first on a new connection: its cookie (log mode 0), then its
    /// sender descriptions (`VRPN Control`, the trackers) and type descriptions (the four
    /// connection notifications, `vrpn_Tracker Pos_Quat`, `vrpn_Base ping_message`,
    /// `vrpn_Base pong_message`), stamped `time`. A tracker name that cannot be described (see
    /// [`TrackerSensor::tracker`]) is left out.
    pub fn hello(&self, time: Timestamp) -> Vec<u8> {
        let mut out = vrpn::encode_cookie(0).to_vec();
        let senders = core::iter::once(vrpn::CONTROL_SENDER)
            .chain(self.core.trackers.iter().map(String::as_str))
            .enumerate()
            .map(|(id, name)| MessageBody::SenderDescription {
                id: id as i32,
                name,
            });
        let types = vrpn::CONTROL_TYPES
            .into_iter()
            .chain([vrpn::POS_QUAT_TYPE, vrpn::PING_TYPE, vrpn::PONG_TYPE])
            .enumerate()
            .map(|(id, name)| MessageBody::TypeDescription {
                id: id as i32,
                name,
            });
        let mut buf = [0u8; vrpn::HEADER_LEN + vrpn::NAME_PAYLOAD_MAX + vrpn::ALIGN];
        for (seq, body) in senders.chain(types).enumerate() {
            let message = Message {
                time,
                seq: seq as u32,
                body,
            };
            if let Ok(n) = vrpn::encode(&message, &mut buf) {
                out.extend_from_slice(&buf[..n]);
            }
        }
        out
    }

    /// A new TCP connection: forget the previous one's ids and bytes, expect the cookie.
    pub fn connection_opened(&mut self) {
        self.buffer.clear();
        let core = &mut self.core;
        core.phase = Phase::AwaitCookie;
        core.senders.fill(NO_TRACKER);
        core.pos_quat.fill(false);
        core.pong.fill(false);
        core.cycle = None;
        core.next_ping_ns = None;
    }

    /// The connection is gone: every body is not tracked from the next frame on; a
    /// connection past its handshake counts as a disconnect.
    pub fn connection_closed(&mut self) {
        let core = &mut self.core;
        if core.phase == Phase::Streaming {
            core.stats.disconnects += 1;
        }
        core.phase = Phase::Closed;
        core.cycle = None;
        core.next_ping_ns = None;
        for meta in &mut core.meta {
            meta.last_seen_ns = None;
            meta.bad = false;
        }
        self.buffer.clear();
    }

    /// The handshake is done and messages flow.
    pub fn is_streaming(&self) -> bool {
        self.core.phase == Phase::Streaming
    }

    /// Counts a failed connect.
    pub fn note_connect_failure(&mut self) {
        self.core.stats.connect_failures += 1;
    }

    /// Where the next socket read should go.
    pub fn receive_buffer(&mut self) -> &mut [u8] {
        self.buffer.spare_mut()
    }

    /// `n` bytes were read into [`VrpnClient::receive_buffer`] at `receive_time_ns`: handles
    /// every complete message, handing `out` each frame (per cycle mode) and event; a cycle
    /// whose wait is over by `receive_time_ns` is published too. An error means the connection
    /// must be dropped.
    pub fn received(
        &mut self,
        n: usize,
        receive_time_ns: u64,
        frame: &mut MocapFrame,
        out: &mut dyn ClientOutput,
    ) -> Result<(), LinkError> {
        self.buffer.commit(n);
        self.core.stats.bytes += n as u64;
        let result = self.process(receive_time_ns, frame, out);
        self.core.poll(receive_time_ns, frame, out);
        result
    }

    /// [`VrpnClient::received`] for bytes held elsewhere (tests, replays): copies them in as
    /// the buffer allows.
    pub fn feed(
        &mut self,
        mut bytes: &[u8],
        receive_time_ns: u64,
        frame: &mut MocapFrame,
        out: &mut dyn ClientOutput,
    ) -> Result<(), LinkError> {
        loop {
            let spare = self.buffer.spare_mut();
            let n = spare.len().min(bytes.len());
            spare[..n].copy_from_slice(&bytes[..n]);
            bytes = &bytes[n..];
            self.received(n, receive_time_ns, frame, out)?;
            // n is never 0 while bytes remain (a message fits the buffer); guard regardless.
            if bytes.is_empty() || n == 0 {
                return Ok(());
            }
        }
    }

    /// When the open cycle is due to be published for want of a missing sensor (CLOCK of the
    /// caller's times, ns), or `None` with no cycle open: the caller calls [`VrpnClient::poll`]
    /// then if no byte came.
    pub fn cycle_deadline_ns(&self) -> Option<u64> {
        self.core
            .cycle
            .filter(|_| self.core.per_cycle)
            .map(|c| c.opened_ns.saturating_add(self.core.cycle_wait_ns))
    }

    /// Publishes the open cycle if its wait is over at `now_ns` (see the module doc).
    pub fn poll(&mut self, now_ns: u64, frame: &mut MocapFrame, out: &mut dyn ClientOutput) {
        self.core.poll(now_ns, frame, out);
    }

    /// The bytes to write now to keep the connection alive, if a ping is due at `now_ns`: one
    /// zero-length `vrpn_Base ping_message` per configured tracker, stamped `time` (the wall
    /// clock, as VRPN stamps). The first is due as soon as the handshake is done, then one
    /// every `ping_interval_ns`. `None` without a streaming connection.
    pub fn keepalive(&mut self, now_ns: u64, time: Timestamp) -> Option<&[u8]> {
        let core = &mut self.core;
        if core.phase != Phase::Streaming {
            return None;
        }
        let due = *core.next_ping_ns.get_or_insert(now_ns);
        if now_ns < due {
            return None;
        }
        core.next_ping_ns = Some(now_ns.saturating_add(core.ping_interval_ns));
        core.encode_pings(time);
        core.stats.pings += 1;
        Some(&core.ping_bytes)
    }

    /// Which bodies (bit = id) have been reported, with a good pose or a bad one, since the
    /// last call; clears the set.
    pub fn take_reported(&mut self) -> u64 {
        core::mem::take(&mut self.core.reported)
    }

    fn process(
        &mut self,
        receive_time_ns: u64,
        frame: &mut MocapFrame,
        out: &mut dyn ClientOutput,
    ) -> Result<(), LinkError> {
        loop {
            let data = self.buffer.data();
            match self.core.phase {
                Phase::Closed => return Err(LinkError::Closed),
                Phase::AwaitCookie => match vrpn::check_cookie(data) {
                    Err(e) if e.is_truncated() => return Ok(()),
                    Err(e) => {
                        self.core.stats.handshake_failures += 1;
                        self.core.phase = Phase::Closed;
                        return Err(LinkError::Cookie(e));
                    }
                    Ok(cookie) => {
                        self.buffer.consume(vrpn::COOKIE_SIZE);
                        self.core.phase = Phase::Streaming;
                        self.core.stats.connects += 1;
                        out.event(ClientEvent::Handshake {
                            server_minor: cookie.minor,
                        });
                    }
                },
                Phase::Streaming => {
                    let used = match vrpn::frame_len(data) {
                        Err(e) if e.is_truncated() => return Ok(()),
                        Err(e) => {
                            // The caller drops the connection (counted as a disconnect there).
                            self.core.stats.malformed += 1;
                            return Err(LinkError::Framing(e));
                        }
                        Ok(used) if data.len() < used => return Ok(()),
                        Ok(used) => used,
                    };
                    self.core.stats.messages += 1;
                    match vrpn::decode(&data[..used]) {
                        Ok((message, _)) => self.core.handle(&message, receive_time_ns, frame, out),
                        Err(e) => self.core.malformed(e, out),
                    }
                    self.buffer.consume(used);
                }
            }
        }
    }

    /// Fills `frame` with every body as of `now_ns` and hands it to `out`; for a fixed rate and
    /// the frames published while no report arrives.
    pub fn publish_now(&mut self, now_ns: u64, frame: &mut MocapFrame, out: &mut dyn ClientOutput) {
        self.core.publish(now_ns, frame, out);
    }

    /// Fills `frame` with every configured body as of `now_ns` (see the module doc), counting
    /// occlusions (reported to `out`); `seq` and `publish_time_ns` are left for the publisher.
    pub fn fill_frame(&mut self, now_ns: u64, frame: &mut MocapFrame, out: &mut dyn ClientOutput) {
        self.core.fill_frame(now_ns, frame, out);
    }

    /// The configured bodies' last state (id order; flags as of the last frame).
    pub fn bodies(&self) -> &[Body] {
        &self.core.bodies
    }

    /// Reports with an unusable pose per configured body, in id order.
    pub fn bad_poses_by_body(&self) -> impl Iterator<Item = (&str, u64)> + '_ {
        self.core
            .bodies
            .iter()
            .zip(&self.core.meta)
            .map(|(b, m)| (b.name(), m.bad_poses))
    }

    /// The counters so far.
    pub fn stats(&self) -> &VrpnStats {
        &self.core.stats
    }
}

/// How far apart two time stamps are, ns.
fn time_gap_ns(a: Timestamp, b: Timestamp) -> u64 {
    a.as_ns().abs_diff(b.as_ns())
}

impl Core {
    fn malformed(&mut self, e: VrpnError, out: &mut dyn ClientOutput) {
        self.stats.malformed += 1;
        out.event(ClientEvent::Malformed(e));
    }

    /// The pings of every configured tracker, stamped `time`, into `ping_bytes`.
    fn encode_pings(&mut self, time: Timestamp) {
        self.ping_bytes.clear();
        let mut buf = [0u8; vrpn::HEADER_LEN];
        for t in 0..self.trackers.len() {
            let message = Message {
                time,
                seq: self.ping_seq,
                body: MessageBody::User {
                    type_id: LOCAL_PING_TYPE,
                    // The tracker's own sender id: its place after `VRPN Control` in the hello.
                    sender: t as i32 + 1,
                    payload: &[],
                },
            };
            if let Ok(n) = vrpn::encode(&message, &mut buf) {
                self.ping_bytes.extend_from_slice(&buf[..n]);
                self.ping_seq = self.ping_seq.wrapping_add(1);
            }
        }
    }

    fn handle(
        &mut self,
        message: &Message<'_>,
        receive_time_ns: u64,
        frame: &mut MocapFrame,
        out: &mut dyn ClientOutput,
    ) {
        match message.body {
            MessageBody::SenderDescription { id, name } => {
                let tracker = self
                    .trackers
                    .iter()
                    .position(|t| t == name)
                    .and_then(|t| u8::try_from(t).ok())
                    .unwrap_or(NO_TRACKER);
                if let Some(slot) = usize::try_from(id)
                    .ok()
                    .and_then(|i| self.senders.get_mut(i))
                {
                    *slot = tracker;
                }
                out.event(ClientEvent::SenderDescribed {
                    id,
                    name,
                    configured: tracker != NO_TRACKER,
                });
            }
            MessageBody::TypeDescription { id, name } => {
                if let Some(i) = usize::try_from(id).ok().filter(|&i| i < MAX_IDS) {
                    self.pos_quat[i] = name == vrpn::POS_QUAT_TYPE;
                    self.pong[i] = name == vrpn::PONG_TYPE;
                }
            }
            MessageBody::User {
                type_id,
                sender,
                payload,
            } => {
                let type_index = usize::try_from(type_id).ok().filter(|&t| t < MAX_IDS);
                if type_index.is_some_and(|t| self.pong[t]) {
                    self.stats.pongs += 1;
                    return;
                }
                if !type_index.is_some_and(|t| self.pos_quat[t]) {
                    self.stats.ignored += 1;
                    return;
                }
                let report = match PosQuat::read(payload) {
                    Ok(report) => report,
                    Err(e) => return self.malformed(e, out),
                };
                let tracker = usize::try_from(sender)
                    .ok()
                    .and_then(|s| self.senders.get(s).copied())
                    .unwrap_or(NO_TRACKER);
                let mapped = self
                    .sensors
                    .iter()
                    .position(|m| m.tracker == tracker && m.sensor == report.sensor)
                    .map(|s| (s, usize::from(self.sensors[s].body)));
                let Some((sensor, body)) = mapped.filter(|&(_, b)| b < self.bodies.len()) else {
                    self.stats.unconfigured_ignored += 1;
                    out.event(ClientEvent::Unmapped {
                        sender,
                        sensor: report.sensor,
                    });
                    return;
                };
                self.report(
                    sensor,
                    body,
                    &report,
                    message.time,
                    receive_time_ns,
                    frame,
                    out,
                );
            }
            MessageBody::UdpDescription { .. }
            | MessageBody::LogDescription { .. }
            | MessageBody::Disconnect
            | MessageBody::System { .. } => self.stats.ignored += 1,
        }
    }

    /// A report of configured `sensor` (index), which is `body` (id): into the cycle (see the
    /// module doc).
    #[allow(clippy::too_many_arguments)] // The report's parts, the clock and the output.
    fn report(
        &mut self,
        sensor: usize,
        body: usize,
        report: &PosQuat,
        time: Timestamp,
        receive_time_ns: u64,
        frame: &mut MocapFrame,
        out: &mut dyn ClientOutput,
    ) {
        let bit = sensor_bit(sensor);
        if let Some(cycle) = self.cycle {
            let again = cycle.reported & bit != 0 && self.sensor_times[sensor] != time;
            let new_time = time_gap_ns(cycle.first_time, time) > self.cycle_wait_ns;
            if again || new_time {
                self.end_cycle(receive_time_ns, frame, out);
            }
        }
        let cycle = self.cycle.get_or_insert(Cycle {
            first_time: time,
            opened_ns: receive_time_ns,
            reported: 0,
        });
        if cycle.reported == 0 {
            self.stats.cycles += 1;
        }
        cycle.reported |= bit;
        self.sensor_times[sensor] = time;
        self.reported |= if body < 64 { 1 << body } else { 0 };
        match report.check(self.max_position_m) {
            Ok(()) => {
                let b = &mut self.bodies[body];
                b.pos = report.pos;
                b.quat = report.quaternion_wxyz();
                let meta = &mut self.meta[body];
                meta.last_seen_ns = Some(receive_time_ns);
                meta.bad = false;
                self.stats.reports += 1;
            }
            Err(error) => {
                let meta = &mut self.meta[body];
                meta.bad = true;
                meta.bad_poses += 1;
                self.stats.bad_poses += 1;
                out.event(ClientEvent::BadPose {
                    body: self.bodies[body].name(),
                    error,
                });
            }
        }
        self.last_source_time_ns = time.as_ns();
        self.last_receive_ns = receive_time_ns;
        if self
            .cycle
            .is_some_and(|c| c.reported & self.all_sensors == self.all_sensors)
        {
            self.end_cycle(receive_time_ns, frame, out);
        }
    }

    /// Publishes the open cycle if its wait is over at `now_ns`.
    fn poll(&mut self, now_ns: u64, frame: &mut MocapFrame, out: &mut dyn ClientOutput) {
        if self
            .cycle
            .is_some_and(|c| now_ns.saturating_sub(c.opened_ns) >= self.cycle_wait_ns)
        {
            self.end_cycle(now_ns, frame, out);
        }
    }

    /// Closes the cycle being gathered, publishing it in per-cycle mode.
    fn end_cycle(&mut self, now_ns: u64, frame: &mut MocapFrame, out: &mut dyn ClientOutput) {
        if self.cycle.take().is_some() && self.per_cycle {
            self.publish(now_ns, frame, out);
        }
    }

    fn publish(&mut self, now_ns: u64, frame: &mut MocapFrame, out: &mut dyn ClientOutput) {
        self.fill_frame(now_ns, frame, out);
        if out.frame(frame) {
            self.stats.frames_published += 1;
        } else {
            self.stats.publish_errors += 1;
        }
    }

    fn fill_frame(&mut self, now_ns: u64, frame: &mut MocapFrame, out: &mut dyn ClientOutput) {
        frame.clear();
        frame.frame_number = self.stats.cycles;
        frame.source_time_ns = self.last_source_time_ns;
        frame.receive_time_ns = self.last_receive_ns;
        frame.publish_time_ns = 0;
        let mut stale = false;
        for (body, meta) in self.bodies.iter_mut().zip(&mut self.meta) {
            let age_ns = meta.last_seen_ns.map(|t| now_ns.saturating_sub(t));
            let fresh = age_ns.is_some_and(|age| age <= self.occluded_after_ns);
            if meta.bad {
                // Reported, but with an unusable pose: not tracked, not occluded, last good
                // pose kept (the BadPose event said so).
                body.flags = 0;
                meta.tracked = false;
                stale = true;
                frame.push(*body);
                continue;
            }
            body.flags = if fresh { Body::TRACKED } else { Body::OCCLUDED };
            if meta.tracked && !fresh {
                self.stats.occlusions += 1;
                meta.occluded_before = true;
                out.event(ClientEvent::Occluded {
                    body: body.name(),
                    age_ns,
                });
            } else if !meta.tracked && fresh && meta.occluded_before {
                out.event(ClientEvent::TrackedAgain { body: body.name() });
            }
            meta.tracked = fresh;
            stale |= !fresh;
            frame.push(*body);
        }
        if stale {
            self.stats.stale_frames += 1;
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).
mod tests {
    use super::*;

    const T0: Timestamp = Timestamp {
        sec: 1_700_000_000,
        usec: 0,
    };

    fn settings() -> ClientSettings {
        ClientSettings::new(vec![
            TrackerSensor::new("Tracker0", 0, "jackal"),
            TrackerSensor::new("Tracker0", 1, "h1"),
        ])
    }

    fn client() -> VrpnClient {
        let mut c = VrpnClient::new(&["jackal", "h1"], &settings());
        c.connection_opened();
        c
    }

    /// Frames and events as the client handed them out (events as their Debug text).
    #[derive(Default)]
    struct Recorder {
        frames: Vec<MocapFrame>,
        events: Vec<String>,
        refuse: bool,
    }

    impl ClientOutput for Recorder {
        fn frame(&mut self, frame: &mut MocapFrame) -> bool {
            self.frames.push(*frame);
            !self.refuse
        }
        fn event(&mut self, event: ClientEvent<'_>) {
            self.events.push(format!("{event:?}"));
        }
    }

    /// Feeds `bytes` at `t`, then polls when the cycle's wait is over; everything handed out.
    fn run_cycle(client: &mut VrpnClient, bytes: &[u8], t: u64) -> Recorder {
        let (mut out, r) = run_bytes(client, bytes, t);
        r.unwrap();
        let waited = poll_at(client, t + DEFAULT_CYCLE_WAIT_NS);
        out.frames.extend(waited.frames);
        out.events.extend(waited.events);
        out
    }

    /// What [`VrpnClient::poll`] at `t` hands out.
    fn poll_at(client: &mut VrpnClient, t: u64) -> Recorder {
        let mut frame = MocapFrame::EMPTY;
        let mut out = Recorder::default();
        client.poll(t, &mut frame, &mut out);
        out
    }

    fn run_bytes(
        client: &mut VrpnClient,
        bytes: &[u8],
        t: u64,
    ) -> (Recorder, Result<(), LinkError>) {
        let mut frame = MocapFrame::EMPTY;
        let mut out = Recorder::default();
        let r = client.feed(bytes, t, &mut frame, &mut out);
        (out, r)
    }

    fn message(time: Timestamp, body: MessageBody<'_>) -> Vec<u8> {
        let mut out = vec![0u8; vrpn::MAX_MESSAGE_LEN];
        let n = vrpn::encode(&Message { time, seq: 0, body }, &mut out).unwrap();
        out.truncate(n);
        out
    }

    /// The server's side of a connection up to streaming: cookie, senders, types, in an id
    /// numbering unlike the client's.
    fn server_hello() -> Vec<u8> {
        let mut wire = vrpn::encode_cookie(0).to_vec();
        for body in [
            MessageBody::SenderDescription {
                id: 0,
                name: vrpn::CONTROL_SENDER,
            },
            MessageBody::SenderDescription {
                id: 1,
                name: "Wand",
            },
            MessageBody::SenderDescription {
                id: 5,
                name: "Tracker0",
            },
            MessageBody::TypeDescription {
                id: 0,
                name: "vrpn_Tracker Velocity",
            },
            MessageBody::TypeDescription {
                id: 9,
                name: vrpn::POS_QUAT_TYPE,
            },
        ] {
            wire.extend(message(T0, body));
        }
        wire
    }

    fn report(time: Timestamp, sender: i32, sensor: i32, pos: [f64; 3]) -> Vec<u8> {
        let payload = PosQuat {
            sensor,
            pos,
            quat_xyzw: [0.0, 0.0, 0.0, 1.0],
        }
        .encode();
        message(
            time,
            MessageBody::User {
                type_id: 9,
                sender,
                payload: &payload,
            },
        )
    }

    fn at(usec: u32) -> Timestamp {
        Timestamp { sec: T0.sec, usec }
    }

    /// A message header as `vrpn_Connection.C` marshals it, written out by hand (big-endian).
    fn header(len: u32, sec: u32, usec: u32, sender: i32, type_id: i32, seq: u32) -> Vec<u8> {
        [
            len.to_be_bytes(),
            sec.to_be_bytes(),
            usec.to_be_bytes(),
            sender.to_be_bytes(),
            type_id.to_be_bytes(),
            seq.to_be_bytes(),
        ]
        .concat()
    }

    /// A sender or type description written out by hand: `i32 n = strlen + 1`, the name, its
    /// NUL, zero padding to 8.
    fn description(type_id: i32, id: i32, name: &str) -> Vec<u8> {
        let payload_len = 4 + name.len() + 1;
        let mut bytes = header((24 + payload_len) as u32, 7, 0, id, type_id, 0);
        bytes.extend(((name.len() + 1) as i32).to_be_bytes());
        bytes.extend(name.as_bytes());
        bytes.push(0);
        bytes.resize(24 + payload_len.div_ceil(8) * 8, 0);
        bytes
    }

    #[test]
    fn a_server_session_in_literal_bytes_becomes_one_frame_and_these_events() {
        // The server's cookie: "vrpn: ver. 07.35", two spaces, log mode '0', five NULs.
        let mut wire = b"vrpn: ver. 07.35  0\0\0\0\0\0".to_vec();
        assert_eq!(wire.len(), 24);
        // Sender 3 is "Tracker0" (37 bytes + 3 of padding), type 12 is Pos_Quat.
        let sender = description(-1, 3, "Tracker0");
        assert_eq!(
            sender,
            [
                &[0, 0, 0, 37, 0, 0, 0, 7, 0, 0, 0, 0, 0, 0, 0, 3, 0xff, 0xff, 0xff, 0xff][..],
                &[0, 0, 0, 0, 0, 0, 0, 9],
                b"Tracker0\0\0\0\0",
            ]
            .concat()
        );
        wire.extend(&sender);
        wire.extend(description(-2, 12, "vrpn_Tracker Pos_Quat"));
        // A report of sensor 1 at 1_700_000_000.25 s: sensor twice, then x y z, then x y z w.
        let mut report = header(88, 1_700_000_000, 250_000, 3, 12, 41);
        report.extend(1i32.to_be_bytes());
        report.extend(1i32.to_be_bytes());
        for v in [1.5f64, -2.0, 0.25, 0.0, 0.0, 0.6, 0.8] {
            report.extend(v.to_be_bytes());
        }
        assert_eq!(report.len(), 88);
        wire.extend(&report);
        // The codec agrees byte for byte with the hand-written messages.
        assert_eq!(
            message(
                Timestamp { sec: 7, usec: 0 },
                MessageBody::SenderDescription {
                    id: 3,
                    name: "Tracker0"
                }
            ),
            sender
        );

        let mut c = client();
        let (out, r) = run_bytes(&mut c, &wire, 5_000);
        r.unwrap();
        // The jackal's report of this cycle may still come: the cycle waits for it.
        assert!(out.frames.is_empty());
        assert_eq!(c.cycle_deadline_ns(), Some(5_000 + DEFAULT_CYCLE_WAIT_NS));
        assert!(poll_at(&mut c, 5_000 + DEFAULT_CYCLE_WAIT_NS - 1)
            .frames
            .is_empty());
        let waited = poll_at(&mut c, 5_000 + DEFAULT_CYCLE_WAIT_NS);
        assert_eq!(waited.frames.len(), 1);
        assert_eq!(c.cycle_deadline_ns(), None);
        let f = waited.frames[0];
        let h1 = f.bodies()[1];
        assert_eq!((h1.id, h1.name()), (1, "h1"));
        assert!(h1.is_tracked());
        assert_eq!(h1.pos, [1.5, -2.0, 0.25]);
        // x y z w = 0 0 0.6 0.8 -> w x y z.
        assert_eq!(h1.quat, [0.8, 0.0, 0.0, 0.6]);
        assert!(!f.bodies()[0].is_tracked(), "the jackal was never reported");
        assert_eq!(f.source_time_ns, 1_700_000_000_250_000_000);
        assert_eq!((f.frame_number, f.receive_time_ns), (1, 5_000));
        assert_eq!(
            out.events,
            [
                "Handshake { server_minor: 35 }",
                "SenderDescribed { id: 3, name: \"Tracker0\", configured: true }",
            ]
        );
        assert_eq!(c.stats().bytes, wire.len() as u64);
        assert_eq!((c.stats().messages, c.stats().reports), (3, 1));
    }

    #[test]
    fn the_hello_is_these_bytes_then_names_a_server_can_decode() {
        let c = client();
        let hello = c.hello(T0);
        let mut first = b"vrpn: ver. 07.35  0\0\0\0\0\0".to_vec();
        // Sender 0 is "VRPN Control": 24 + 4 + 13 = 41 bytes, padded to 48.
        first.extend(header(41, T0.sec, 0, 0, -1, 0));
        first.extend(13i32.to_be_bytes());
        first.extend(b"VRPN Control\0\0\0\0\0\0\0\0");
        assert_eq!(hello[..first.len()], first[..]);

        let mut at = vrpn::COOKIE_SIZE;
        let mut names = Vec::new();
        while at < hello.len() {
            let (m, used) = vrpn::decode(&hello[at..]).unwrap();
            match m.body {
                MessageBody::SenderDescription { id, name } => names.push(format!("s{id}:{name}")),
                MessageBody::TypeDescription { id, name } => names.push(format!("t{id}:{name}")),
                other => panic!("unexpected {other:?}"),
            }
            at += used;
        }
        assert_eq!(names[..2], ["s0:VRPN Control", "s1:Tracker0"]);
        assert_eq!(
            names[names.len() - 3..],
            [
                "t4:vrpn_Tracker Pos_Quat",
                "t5:vrpn_Base ping_message",
                "t6:vrpn_Base pong_message"
            ]
        );
        assert_eq!(names.len(), 2 + 7);
    }

    #[test]
    fn one_cycle_of_two_sensors_is_one_frame_in_config_order() {
        let mut c = client();
        let mut wire = server_hello();
        wire.extend(report(at(10), 5, 1, [3.0, 0.0, 0.0]));
        wire.extend(report(at(10), 5, 0, [1.0, 2.0, 0.0]));
        let (out, r) = run_bytes(&mut c, &wire, 1000);
        r.unwrap();
        assert_eq!(out.frames.len(), 1, "one cycle");
        let f = out.frames[0];
        let names: Vec<_> = f.bodies().iter().map(|b| (b.id, b.name())).collect();
        assert_eq!(names, [(0, "jackal"), (1, "h1")]);
        assert_eq!(f.bodies()[0].pos, [1.0, 2.0, 0.0]);
        assert_eq!(f.bodies()[1].pos, [3.0, 0.0, 0.0]);
        assert!(f.bodies().iter().all(Body::is_tracked));
        assert_eq!((f.frame_number, f.receive_time_ns), (1, 1000));
        assert_eq!(f.source_time_ns, at(10).as_ns());
        assert_eq!(c.stats().connects, 1);
        assert_eq!(c.stats().reports, 2);
        assert_eq!(
            out.events[1..],
            [
                "SenderDescribed { id: 0, name: \"VRPN Control\", configured: false }",
                "SenderDescribed { id: 1, name: \"Wand\", configured: false }",
                "SenderDescribed { id: 5, name: \"Tracker0\", configured: true }",
            ]
        );
    }

    #[test]
    fn a_sensor_reporting_again_with_another_time_stamp_starts_a_new_cycle() {
        let mut c = client();
        let mut wire = server_hello();
        wire.extend(report(at(10), 5, 0, [1.0, 0.0, 0.0]));
        wire.extend(report(at(20), 5, 0, [1.1, 0.0, 0.0]));
        wire.extend(report(at(20), 5, 1, [3.0, 0.0, 0.0]));
        let (out, _) = run_bytes(&mut c, &wire, 1000);
        let frames = out.frames;
        assert_eq!(frames.len(), 2);
        assert_eq!(frames[0].bodies()[0].pos, [1.0, 0.0, 0.0]);
        assert!(!frames[0].bodies()[1].is_tracked(), "h1 not yet seen");
        assert_eq!(frames[1].bodies()[0].pos, [1.1, 0.0, 0.0]);
        assert_eq!(frames[1].frame_number, 2);
        assert_eq!(frames[1].source_time_ns, at(20).as_ns());
    }

    #[test]
    fn without_per_cycle_frames_come_only_when_the_caller_asks() {
        let mut c = VrpnClient::new(
            &["jackal", "h1"],
            &ClientSettings {
                per_cycle: false,
                ..settings()
            },
        );
        c.connection_opened();
        let mut wire = server_hello();
        wire.extend(report(at(10), 5, 0, [1.0, 0.0, 0.0]));
        let (out, r) = run_bytes(&mut c, &wire, 1000);
        r.unwrap();
        assert!(out.frames.is_empty());
        let mut frame = MocapFrame::EMPTY;
        let mut out = Recorder::default();
        c.publish_now(2000, &mut frame, &mut out);
        assert_eq!(out.frames.len(), 1);
        assert_eq!(out.frames[0].bodies()[0].pos, [1.0, 0.0, 0.0]);
        assert_eq!(c.stats().frames_published, 1);
    }

    #[test]
    fn byte_by_byte_arrival_gives_the_same_bodies() {
        let mut whole = client();
        let mut trickle = client();
        let mut wire = server_hello();
        wire.extend(report(at(10), 5, 0, [1.0, 2.0, 0.0]));
        wire.extend(report(at(10), 5, 1, [3.0, 4.0, 0.0]));
        let (out, _) = run_bytes(&mut whole, &wire, 1000);
        let mut last = Vec::new();
        for byte in &wire {
            let (f, r) = run_bytes(&mut trickle, std::slice::from_ref(byte), 1000);
            r.unwrap();
            last.extend(f.frames);
        }
        // One frame, when the cycle's second report was complete, whatever the reads.
        assert_eq!(last.len(), 1);
        assert_eq!(last[0].bodies(), out.frames[0].bodies());
        assert_eq!(last[0].frame_number, 1);
    }

    #[test]
    fn unmapped_sensors_and_other_types_are_counted_not_published() {
        let mut c = client();
        let mut wire = server_hello();
        wire.extend(report(at(10), 1, 0, [9.0, 0.0, 0.0])); // "Wand": no entry
        wire.extend(report(at(10), 5, 7, [9.0, 0.0, 0.0])); // Tracker0 sensor 7: no entry
        let velocity = [0u8; 72];
        wire.extend(message(
            at(10),
            MessageBody::User {
                type_id: 0,
                sender: 5,
                payload: &velocity,
            },
        ));
        let (out, r) = run_bytes(&mut c, &wire, 1000);
        r.unwrap();
        assert!(out.frames.is_empty());
        assert_eq!(c.stats().unconfigured_ignored, 2);
        assert_eq!(c.stats().ignored, 1);
        assert_eq!(
            out.events[4..],
            [
                "Unmapped { sender: 1, sensor: 0 }",
                "Unmapped { sender: 5, sensor: 7 }"
            ]
        );
    }

    #[test]
    fn malformed_messages_inside_a_sane_length_are_skipped() {
        let mut c = client();
        let mut wire = server_hello();
        let short = [0u8; 56];
        wire.extend(message(
            at(10),
            MessageBody::User {
                type_id: 9,
                sender: 5,
                payload: &short,
            },
        ));
        let mut nan = report(at(10), 5, 0, [1.0, 2.0, 0.0]);
        nan[24 + 8..24 + 16].copy_from_slice(&f64::NAN.to_be_bytes());
        wire.extend(nan);
        let mut bad_name = message(T0, MessageBody::SenderDescription { id: 3, name: "x" });
        bad_name[24..28].copy_from_slice(&60i32.to_be_bytes());
        wire.extend(bad_name);
        wire.extend(report(at(20), 5, 0, [1.0, 2.0, 0.0]));
        let (out, r) = run_bytes(&mut c, &wire, 1000);
        r.unwrap();
        assert_eq!(c.stats().malformed, 2);
        // The NaN is the jackal's (sensor 0): a bad pose of that body, not a lost message.
        assert_eq!(c.stats().bad_poses, 1);
        // Its cycle ended when the jackal reported again with another time stamp: the jackal
        // not tracked in it (never seen with a good pose: at the origin).
        assert_eq!(out.frames.len(), 1);
        let bad = out.frames[0].bodies()[0];
        assert_eq!((bad.flags, bad.pos), (0, [0.0; 3]));
        let next = poll_at(&mut c, 1000 + DEFAULT_CYCLE_WAIT_NS);
        assert_eq!(next.frames.len(), 1);
        assert!(next.frames[0].bodies()[0].is_tracked());
        assert_eq!(next.frames[0].bodies()[0].pos, [1.0, 2.0, 0.0]);
        let reported: Vec<_> = out
            .events
            .iter()
            .filter(|e| e.starts_with("Malformed") || e.starts_with("BadPose"))
            .collect();
        assert_eq!(
            reported,
            [
                "Malformed(BadReportLength(56))",
                "BadPose { body: \"jackal\", error: NotFinite }",
                "Malformed(BadName(\"length word disagrees with the payload\"))"
            ]
        );
    }

    #[test]
    fn a_broken_length_or_cookie_drops_the_connection() {
        let mut c = client();
        let mut wire = server_hello();
        wire.extend(report(at(10), 5, 0, [1.0, 2.0, 0.0]));
        wire.extend(report(at(10), 5, 1, [3.0, 0.0, 0.0]));
        wire.extend(3u32.to_be_bytes());
        wire.extend([0u8; 20]);
        let (out, r) = run_bytes(&mut c, &wire, 1000);
        assert_eq!(r, Err(LinkError::Framing(VrpnError::BadLength(3))));
        assert_eq!(
            out.frames.len(),
            1,
            "the good report before it still made a frame"
        );
        c.connection_closed();
        assert!(!c.is_streaming());
        assert_eq!(c.stats().disconnects, 1);

        let mut c = client();
        let (_, r) = run_bytes(&mut c, b"SSH-2.0-OpenSSH_9.6\r\n...", 0);
        assert_eq!(r, Err(LinkError::Cookie(VrpnError::BadCookie)));
        assert_eq!(c.stats().handshake_failures, 1);
    }

    #[test]
    fn a_refused_publish_is_counted() {
        let mut c = client();
        let mut wire = server_hello();
        wire.extend(report(at(10), 5, 0, [1.0, 2.0, 0.0]));
        wire.extend(report(at(10), 5, 1, [3.0, 0.0, 0.0]));
        let mut frame = MocapFrame::EMPTY;
        let mut out = Recorder {
            refuse: true,
            ..Recorder::default()
        };
        c.feed(&wire, 1000, &mut frame, &mut out).unwrap();
        assert_eq!(out.frames.len(), 1);
        assert_eq!(
            (c.stats().frames_published, c.stats().publish_errors),
            (0, 1)
        );
    }

    #[test]
    fn a_body_not_reported_for_occluded_after_is_flagged_and_kept() {
        let mut c = client();
        let mut wire = server_hello();
        wire.extend(report(at(10), 5, 0, [1.0, 2.0, 0.0]));
        wire.extend(report(at(10), 5, 1, [3.0, 0.0, 0.0]));
        let t = 1_000_000_000;
        run_bytes(&mut c, &wire, t).1.unwrap();
        // 50 ms later only the jackal is reported (its cycle published after the wait for
        // h1): h1 still within 0.1 s.
        let out = run_cycle(
            &mut c,
            &report(at(20), 5, 0, [1.1, 2.0, 0.0]),
            t + 50_000_000,
        );
        assert!(out.frames[0].bodies()[1].is_tracked());
        // 150 ms after h1's report: flagged, last pose kept, never removed.
        let out = run_cycle(
            &mut c,
            &report(at(30), 5, 0, [1.2, 2.0, 0.0]),
            t + 148_000_000,
        );
        let h1 = out.frames[0].bodies()[1];
        assert_eq!(
            (h1.name(), h1.flags, h1.pos),
            ("h1", Body::OCCLUDED, [3.0, 0.0, 0.0])
        );
        assert!(out.frames[0].bodies()[0].is_tracked());
        assert_eq!(
            out.events,
            ["Occluded { body: \"h1\", age_ns: Some(150000000) }"]
        );
        assert_eq!(c.stats().occlusions, 1);
        assert_eq!(c.stats().stale_frames, 1);
        // The connection goes: everything is flagged at once.
        c.connection_closed();
        let mut frame = MocapFrame::EMPTY;
        let mut out = Recorder::default();
        c.fill_frame(t + 151_000_000, &mut frame, &mut out);
        assert!(frame.bodies().iter().all(|b| !b.is_tracked()));
        assert_eq!(frame.bodies()[0].pos, [1.2, 2.0, 0.0]);
        assert_eq!(out.events, ["Occluded { body: \"jackal\", age_ns: None }"]);
        assert_eq!(c.stats().disconnects, 1);
        assert_eq!(c.stats().occlusions, 2);
        // Reconnected, ids learnt afresh (the server may number differently now).
        c.connection_opened();
        let mut wire = vrpn::encode_cookie(0).to_vec();
        wire.extend(message(
            T0,
            MessageBody::SenderDescription {
                id: 2,
                name: "Tracker0",
            },
        ));
        wire.extend(message(
            T0,
            MessageBody::TypeDescription {
                id: 4,
                name: vrpn::POS_QUAT_TYPE,
            },
        ));
        let payload = PosQuat {
            sensor: 1,
            pos: [5.0, 0.0, 0.0],
            quat_xyzw: [0.0, 0.0, 0.0, 1.0],
        }
        .encode();
        wire.extend(message(
            at(40),
            MessageBody::User {
                type_id: 4,
                sender: 2,
                payload: &payload,
            },
        ));
        // The old ids mean nothing now.
        wire.extend(report(at(40), 5, 0, [7.0, 0.0, 0.0]));
        let out = run_cycle(&mut c, &wire, t + 200_000_000);
        let f = out.frames.last().unwrap();
        assert_eq!(f.bodies()[1].pos, [5.0, 0.0, 0.0]);
        assert!(f.bodies()[1].is_tracked());
        assert!(!f.bodies()[0].is_tracked());
        assert!(out
            .events
            .contains(&"TrackedAgain { body: \"h1\" }".to_owned()));
        assert_eq!(c.stats().connects, 2);
        assert_eq!(c.stats().ignored, 1, "the report with a stale type id");
    }

    #[test]
    fn bytes_without_a_connection_are_refused() {
        let mut c = VrpnClient::new(&["jackal"], &settings());
        let (_, r) = run_bytes(&mut c, &vrpn::encode_cookie(0), 0);
        assert_eq!(r, Err(LinkError::Closed));
    }

    /// A server like the reference `vrpn_server` with one device per body: trackers "jackal",
    /// "h1", "h2" (sensor 0 each), every device stamping its own report (microseconds apart).
    fn three_tracker_client() -> VrpnClient {
        let settings = ClientSettings::new(vec![
            TrackerSensor::new("jackal", 0, "jackal"),
            TrackerSensor::new("h1", 0, "h1"),
            TrackerSensor::new("h2", 0, "h2"),
        ]);
        let mut c = VrpnClient::new(&["jackal", "h1", "h2"], &settings);
        c.connection_opened();
        c
    }

    fn three_tracker_hello() -> Vec<u8> {
        let mut wire = vrpn::encode_cookie(0).to_vec();
        for (id, name) in [
            (0, vrpn::CONTROL_SENDER),
            (1, "jackal"),
            (2, "h1"),
            (3, "h2"),
        ] {
            wire.extend(message(T0, MessageBody::SenderDescription { id, name }));
        }
        wire.extend(message(
            T0,
            MessageBody::TypeDescription {
                id: 9,
                name: vrpn::POS_QUAT_TYPE,
            },
        ));
        wire.extend(message(
            T0,
            MessageBody::TypeDescription {
                id: 11,
                name: vrpn::PONG_TYPE,
            },
        ));
        wire
    }

    /// Cycle `k` at 100 Hz: sender `s`'s report stamped `s` microseconds after the cycle.
    fn device_report(k: u64, sender: i32, pos: [f64; 3]) -> Vec<u8> {
        let usec = (k % 100) * 10_000 + sender as u64;
        report(
            Timestamp {
                sec: T0.sec + (k / 100) as u32,
                usec: usec as u32,
            },
            sender,
            0,
            pos,
        )
    }

    #[test]
    fn three_trackers_with_their_own_stamps_give_one_frame_per_cycle() {
        let mut c = three_tracker_client();
        let (_, r) = run_bytes(&mut c, &three_tracker_hello(), 0);
        r.unwrap();
        let mut frames = Vec::new();
        for k in 0..100u64 {
            let t = 1_000_000_000 + k * 10_000_000;
            // Each device's report in a read of its own, microseconds apart.
            for sender in 1..=3 {
                let (out, r) = run_bytes(
                    &mut c,
                    &device_report(k, sender, [k as f64, sender as f64, 0.0]),
                    t + sender as u64 * 50_000,
                );
                r.unwrap();
                frames.extend(out.frames);
            }
        }
        assert_eq!(
            frames.len(),
            100,
            "one frame per cycle, not one per tracker"
        );
        for (k, f) in frames.iter().enumerate() {
            assert_eq!(f.frame_number, k as u64 + 1);
            assert!(f.bodies().iter().all(Body::is_tracked));
            let xs: Vec<f64> = f.bodies().iter().map(|b| b.pos[0]).collect();
            assert_eq!(xs, [k as f64; 3], "every body of cycle {k}");
        }
        assert_eq!(c.stats().cycles, 100);
        assert_eq!(c.stats().reports, 300);
    }

    #[test]
    fn a_new_time_stamp_starts_a_new_cycle_and_a_missing_tracker_waits_only_so_long() {
        // Trackers sharing the cycle's stamp; h2 is not reported (occluded, or misspelled).
        let mut c = three_tracker_client();
        run_bytes(&mut c, &three_tracker_hello(), 0).1.unwrap();
        let stamp = |k: u64| Timestamp {
            sec: T0.sec,
            usec: (k * 10_000) as u32,
        };
        let t = 1_000_000_000;
        let (out, _) = run_bytes(&mut c, &report(stamp(1), 1, 0, [1.0, 0.0, 0.0]), t);
        assert!(out.frames.is_empty());
        let (out, _) = run_bytes(&mut c, &report(stamp(1), 2, 0, [1.0, 0.0, 0.0]), t + 10);
        assert!(out.frames.is_empty(), "h2 may still come");
        // h1's next report carries the next cycle's stamp (10 ms later): cycle 1 is published
        // first, though the jackal has not reported again.
        let (out, _) = run_bytes(
            &mut c,
            &report(stamp(2), 2, 0, [2.0, 0.0, 0.0]),
            t + 1_000_000,
        );
        assert_eq!(out.frames.len(), 1);
        assert_eq!(out.frames[0].bodies()[1].pos, [1.0, 0.0, 0.0]);
        // No more bytes: the caller's poll at the deadline publishes cycle 2.
        let deadline = c.cycle_deadline_ns().unwrap();
        assert_eq!(deadline, t + 1_000_000 + DEFAULT_CYCLE_WAIT_NS);
        assert!(poll_at(&mut c, deadline - 1).frames.is_empty());
        let out = poll_at(&mut c, deadline);
        assert_eq!(out.frames.len(), 1);
        let f = out.frames[0];
        assert_eq!((f.frame_number, f.bodies()[1].pos), (2, [2.0, 0.0, 0.0]));
        assert!(!f.bodies()[2].is_tracked(), "h2 never reported");
        // A read that comes after the deadline publishes the overdue cycle itself.
        let (out, _) = run_bytes(
            &mut c,
            &report(stamp(3), 1, 0, [3.0, 0.0, 0.0]),
            t + 30_000_000,
        );
        assert!(out.frames.is_empty());
        let (out, _) = run_bytes(&mut c, &[], t + 40_000_000);
        assert_eq!(out.frames.len(), 1);
        assert_eq!(out.frames[0].bodies()[0].pos, [3.0, 0.0, 0.0]);
    }

    #[test]
    fn a_bad_pose_flags_only_its_body_counted_per_body_and_the_cycle_is_kept() {
        let mut c = three_tracker_client();
        run_bytes(&mut c, &three_tracker_hello(), 0).1.unwrap();
        let t = 1_000_000_000;
        for k in 0..2u64 {
            let mut wire = device_report(k, 1, [1.0, 0.0, 0.0]);
            wire.extend(device_report(k, 2, [2.0, 0.0, 0.0]));
            wire.extend(device_report(k, 3, [3.0, 0.0, 0.0]));
            run_bytes(&mut c, &wire, t + k * 10_000_000).1.unwrap();
        }
        // Cycle 2: h1 NaN, h2 two km away, the jackal fine.
        let mut wire = device_report(2, 1, [1.5, 0.0, 0.0]);
        wire.extend(device_report(2, 2, [f64::NAN, 0.0, 0.0]));
        wire.extend(device_report(2, 3, [2000.0, 0.0, 0.0]));
        let (out, r) = run_bytes(&mut c, &wire, t + 20_000_000);
        r.unwrap();
        assert_eq!(out.frames.len(), 1, "the cycle is published whole");
        let f = out.frames[0];
        assert!(f.bodies()[0].is_tracked());
        assert_eq!(f.bodies()[0].pos, [1.5, 0.0, 0.0]);
        for (i, last) in [(1, [2.0, 0.0, 0.0]), (2, [3.0, 0.0, 0.0])] {
            let b = f.bodies()[i];
            assert_eq!(
                (b.flags, b.pos),
                (0, last),
                "{}: flagged, last good pose",
                b.name()
            );
        }
        assert_eq!(
            out.events,
            [
                "BadPose { body: \"h1\", error: NotFinite }",
                "BadPose { body: \"h2\", error: OutOfRange }",
            ]
        );
        // A quaternion far from unit is bad too.
        let mut q = PosQuat {
            sensor: 0,
            pos: [2.0, 0.0, 0.0],
            quat_xyzw: [0.0, 0.0, 0.0, 1.3],
        }
        .encode()
        .to_vec();
        let mut wire = device_report(3, 1, [1.6, 0.0, 0.0]);
        wire.extend(message(
            Timestamp {
                sec: T0.sec,
                usec: 30_002,
            },
            MessageBody::User {
                type_id: 9,
                sender: 2,
                payload: &q,
            },
        ));
        wire.extend(device_report(3, 3, [3.1, 0.0, 0.0]));
        let (out, _) = run_bytes(&mut c, &wire, t + 30_000_000);
        let f = out.frames[0];
        assert_eq!(f.bodies()[1].flags, 0, "h1: quaternion norm 1.3");
        assert!(f.bodies()[2].is_tracked(), "h2 good again");
        assert_eq!(f.bodies()[2].pos, [3.1, 0.0, 0.0]);
        let counts: Vec<_> = c.bad_poses_by_body().collect();
        assert_eq!(counts, [("jackal", 0), ("h1", 2), ("h2", 1)]);
        assert_eq!(c.stats().bad_poses, 3);
        assert_eq!(c.stats().malformed, 0);
        // A configured bound tighter than 1 km.
        q.clear();
        let mut tight = VrpnClient::new(
            &["jackal", "h1", "h2"],
            &ClientSettings {
                max_position_m: 20.0,
                ..ClientSettings::new(vec![TrackerSensor::new("jackal", 0, "jackal")])
            },
        );
        tight.connection_opened();
        let mut wire = three_tracker_hello();
        wire.extend(device_report(0, 1, [25.0, 0.0, 0.0]));
        let (out, _) = run_bytes(&mut tight, &wire, t);
        assert_eq!(out.frames[0].bodies()[0].flags, 0);
        // The reported set says who was heard from, good or bad.
        assert_eq!(tight.take_reported(), 0b001);
        assert_eq!(tight.take_reported(), 0);
    }

    #[test]
    fn pings_go_out_from_every_tracker_once_streaming_and_pongs_are_counted() {
        let mut c = three_tracker_client();
        let now = Timestamp {
            sec: T0.sec,
            usec: 5,
        };
        assert!(
            c.keepalive(0, now).is_none(),
            "no ping before the handshake"
        );
        run_bytes(&mut c, &three_tracker_hello(), 0).1.unwrap();
        let t = 1_000_000_000;
        let ping = c.keepalive(t, now).expect("a ping at once").to_vec();
        // Three zero-length messages of the client's ping type (5), from senders 1, 2, 3.
        let mut at_byte = 0;
        let mut from = Vec::new();
        while at_byte < ping.len() {
            let (m, used) = vrpn::decode(&ping[at_byte..]).unwrap();
            assert_eq!(m.time, now);
            match m.body {
                MessageBody::User {
                    type_id: 5,
                    sender,
                    payload: [],
                } => from.push(sender),
                other => panic!("not a ping: {other:?}"),
            }
            at_byte += used;
        }
        assert_eq!(from, [1, 2, 3]);
        let hello = c.hello(T0);
        assert!(
            hello
                .windows(vrpn::PING_TYPE.len())
                .any(|w| w == vrpn::PING_TYPE.as_bytes()),
            "the hello names the ping type"
        );
        assert!(c.keepalive(t + DEFAULT_PING_INTERVAL_NS - 1, now).is_none());
        assert!(c.keepalive(t + DEFAULT_PING_INTERVAL_NS, now).is_some());
        assert_eq!(c.stats().pings, 2);
        // The server's pongs (its type 11, from its senders): counted, nothing published.
        let mut pongs = Vec::new();
        for sender in 1..=3 {
            pongs.extend(message(
                now,
                MessageBody::User {
                    type_id: 11,
                    sender,
                    payload: &[],
                },
            ));
        }
        let (out, r) = run_bytes(&mut c, &pongs, t + 10);
        r.unwrap();
        assert!(out.frames.is_empty());
        assert_eq!((c.stats().pongs, c.stats().ignored), (3, 0));
        // A closed connection pings no more; a new one pings again once it streams.
        c.connection_closed();
        assert!(c.keepalive(t + 5 * DEFAULT_PING_INTERVAL_NS, now).is_none());
        c.connection_opened();
        assert!(c.keepalive(t + 5 * DEFAULT_PING_INTERVAL_NS, now).is_none());
        run_bytes(&mut c, &three_tracker_hello(), t).1.unwrap();
        assert!(c.keepalive(t + 5 * DEFAULT_PING_INTERVAL_NS, now).is_some());
    }
}
