//! The VRPN tracker client source: TCP to a VRPN server (Vicon Tracker, OptiTrack Motive), tracker
//! reports in, the same [`MocapFrame`]s out as the Vicon UDP source.
//!
//! Two layers, so everything but the socket is tested without one:
//!
//! * [`VrpnSource`] is the per-connection protocol state and the bodies: feed it the bytes read
//!   from the socket ([`VrpnSource::received`] / [`VrpnSource::feed`]) and it calls back with
//!   each frame to publish. It allocates nothing per message: one receive buffer of
//!   [`vrpn::MAX_MESSAGE_LEN`] plus slack and two 2000-entry id tables are made at start.
//! * [`run`] is the `onav-ingest` loop for `source_kind = "vrpn"`: connect (with exponential
//!   backoff), send [`VrpnSource::hello`], read, publish, reconnect, until shutdown.
//!
//! # What the client does on a connection
//!
//! 1. Connects to `server` over TCP (the `tcp://` style: the server then sends everything over
//!    this stream) and writes its cookie (log mode 0) followed by its own sender descriptions
//!    (`VRPN Control`, then each configured tracker name) and type descriptions (the four
//!    connection notifications, then `vrpn_Tracker Pos_Quat`), as a `vrpn_Tracker_Remote` does.
//! 2. Reads and checks the server's cookie (VRPN 07.xx; any minor version).
//! 3. Learns the server's sender and type ids from its descriptions: a sender whose name is a
//!    configured tracker maps to it, a type named `vrpn_Tracker Pos_Quat` is a report. Ids are
//!    per connection; the tables are cleared on reconnect.
//! 4. Each report from a configured (tracker, sensor) updates that body: position (m), the
//!    quaternion reordered from VRPN's `x, y, z, w` to the bus's `[w, x, y, z]` and normalised,
//!    the sender's time stamp. Reports of sensors no entry maps are counted
//!    (`unconfigured_ignored`) and dropped; other message types (velocity, text, ...) are
//!    counted (`ignored`) and dropped.
//!
//! # Frames
//!
//! Like the Vicon [`crate::assemble::Assembler`]: every frame carries every configured body in
//! the order of `bodies` (id = index), never removing one. A body is [`Body::TRACKED`] when it
//! has been reported within `occluded_after_s`, else [`Body::OCCLUDED`] at its last pose (zero
//! position and identity orientation if never seen); when the connection drops, every body is
//! flagged not tracked at once. `frame_number` counts report batches (reports sharing one
//! sender time stamp), monotonic across reconnects; `source_time_ns` is the latest report's
//! sender time stamp (the server's clock, normally Unix time); `receive_time_ns` is
//! CLOCK_MONOTONIC at the socket read that delivered the latest report.
//!
//! With `rate_hz = 0` a frame is published per report batch: when the bytes read so far hold no
//! further complete message, or a report with another time stamp starts the next batch (so a
//! server that trickles a batch over several reads yields a frame per read). When no frame has
//! been published for `occluded_after_s` (server gone, or silent) a frame is published anyway,
//! every `occluded_after_s`, so readers see the bodies flagged. With `rate_hz > 0` frames are
//! published at that rate whatever arrives.
//!
//! # Failures
//!
//! Nothing panics and nothing is thrown out of the loop: a connect failure waits
//! `reconnect_min_s`, doubling per failure up to `reconnect_max_s`; a bad cookie, a length word
//! that breaks the framing ([`vrpn::VrpnError::loses_framing`]), the server closing, a read
//! error, or no byte for `silence_timeout_s` drops the connection and reconnects. A message
//! that is malformed inside a sane length (bad name, a report that is not 64 bytes, NaN, ...) is
//! counted (`malformed`) and skipped; the stream carries on. Occlusion is counted
//! (`occlusions`: bodies going from tracked to not; `stale_frames`: frames with a body not
//! tracked) and traced (the first occlusion and the first of each kind of drop as warnings,
//! later ones at debug level).
//!
//! ```
//! use onav_ingest::config::{VrpnConfig, VrpnSensor};
//! use onav_wire::vrpn::{self, Message, MessageBody, PosQuat, Timestamp};
//! use onav_ingest::vrpn_client::VrpnSource;
//!
//! let config = VrpnConfig::new("127.0.0.1", vec![VrpnSensor::new("Tracker0", 0, "jackal")]);
//! let mut source = VrpnSource::new(&["jackal".to_owned()], &config);
//! source.connection_opened();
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
//! source.feed(&wire, 1_000, &mut frame, &mut |f| { published.push(*f); true }).unwrap();
//! let jackal = published[0].body_by_name("jackal").unwrap();
//! assert!(jackal.is_tracked());
//! assert_eq!((jackal.pos, jackal.quat), ([1.0, 2.0, 0.0], [1.0, 0.0, 0.0, 0.0]));
//! assert_eq!(published[0].source_time_ns, 1_700_000_000_000_000_000);
//! ```

use std::fmt;
use std::io::{self, Read, Write};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use onav_bus::ipc::{Bus, BusError, Publisher};
use onav_bus::{monotonic_ns, Body, MocapFrame};

use crate::config::{ConfigError, IngestConfig, VrpnConfig};
use onav_wire::vrpn::{self, Message, MessageBody, PosQuat, Timestamp, VrpnError, MAX_IDS};

/// Longest a socket read (or a disconnected wait) lasts before the loop looks at its timers and
/// the shutdown flag again.
pub const RECEIVE_TIMEOUT: Duration = Duration::from_millis(100);
/// Longest a TCP connect may take.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(1);
/// Longest a write of the hello may block.
pub const WRITE_TIMEOUT: Duration = Duration::from_secs(1);
/// Receive buffer bytes beyond the largest message, so a read always has room.
const READ_SLACK: usize = 16 * 1024;
/// A remote sender that is no configured tracker.
const NO_TRACKER: u8 = u8::MAX;

/// The counters of a VRPN ingest run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct VrpnStats {
    /// Bytes read from the server(s).
    pub bytes: u64,
    /// Messages framed (cookies excluded), malformed ones included.
    pub messages: u64,
    /// Tracker reports of configured sensors used.
    pub reports: u64,
    /// Report batches (runs of reports with one time stamp); the frames' `frame_number`.
    pub batches: u64,
    /// Frames sent on the bus.
    pub frames_published: u64,
    /// Messages dropped as malformed (and framing losses, which also drop the connection).
    pub malformed: u64,
    /// Well-formed reports of a tracker or sensor no `vrpn.sensors` entry maps.
    pub unconfigured_ignored: u64,
    /// User messages of other types (velocity, acceleration, text, ...) and system messages
    /// this TCP-only client has no use for.
    pub ignored: u64,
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
            "bytes={} messages={} reports={} batches={} frames_published={} malformed={} \
             unconfigured_ignored={} ignored={} connects={} connect_failures={} \
             handshake_failures={} disconnects={} occlusions={} stale_frames={} publish_errors={}",
            self.bytes,
            self.messages,
            self.reports,
            self.batches,
            self.frames_published,
            self.malformed,
            self.unconfigured_ignored,
            self.ignored,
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

/// Why [`VrpnSource`] gave up on a connection (the caller drops it and reconnects).
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum LinkError {
    /// The server's cookie is not VRPN 07.xx.
    #[error("server handshake refused: {0}")]
    Cookie(VrpnError),
    /// A length word broke the message framing.
    #[error("message framing lost: {0}")]
    Framing(VrpnError),
    /// No connection is open ([`VrpnSource::connection_opened`] not called).
    #[error("no connection open")]
    Closed,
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
    warned: bool,
}

/// Drop kinds that have already been warned about once.
#[derive(Clone, Copy, Debug, Default)]
struct Warned {
    malformed: bool,
    unmapped: bool,
    occlusion: bool,
}

/// Everything but the receive buffer (so a message borrowed from the buffer can be handled).
#[derive(Clone, Debug)]
struct Core {
    trackers: Vec<String>,
    sensors: Vec<SensorMap>,
    bodies: Vec<Body>,
    meta: Vec<BodyMeta>,
    occluded_after_ns: u64,
    per_batch: bool,
    phase: Phase,
    /// Remote sender id -> tracker index (or [`NO_TRACKER`]).
    senders: Box<[u8; MAX_IDS]>,
    /// Remote type id -> is `vrpn_Tracker Pos_Quat`.
    pos_quat: Box<[bool; MAX_IDS]>,
    /// The time stamp of the batch being gathered.
    batch: Option<Timestamp>,
    last_source_time_ns: u64,
    last_receive_ns: u64,
    warned: Warned,
    stats: VrpnStats,
}

/// The VRPN client's protocol state and bodies, without a socket (see the module doc).
#[derive(Clone, Debug)]
pub struct VrpnSource {
    buffer: StreamBuffer,
    core: Core,
}

/// Publishes a frame; returns whether the bus took it.
pub type PublishFn<'a> = dyn FnMut(&mut MocapFrame) -> bool + 'a;

impl VrpnSource {
    /// A source for these bodies (their order fixes the ids) and this (validated) `[vrpn]`
    /// table. Sensors naming a body not in `bodies` are left out.
    pub fn new<S: AsRef<str>>(bodies: &[S], config: &VrpnConfig) -> VrpnSource {
        let mut trackers: Vec<String> = Vec::new();
        let mut sensors = Vec::new();
        for s in &config.sensors {
            let Some(body) = bodies.iter().position(|b| b.as_ref() == s.body) else {
                continue;
            };
            let name = s.tracker_name();
            let tracker = match trackers.iter().position(|t| t == name) {
                Some(t) => t,
                None => {
                    trackers.push(name.to_owned());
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
        let occluded_after_ns = (config.occluded_after_s * 1e9) as u64;
        VrpnSource {
            buffer: StreamBuffer::new(),
            core: Core {
                trackers,
                sensors,
                meta: vec![BodyMeta::default(); bodies.len()],
                bodies,
                occluded_after_ns,
                per_batch: config.rate_hz <= 0.0,
                phase: Phase::Closed,
                senders: Box::new([NO_TRACKER; MAX_IDS]),
                pos_quat: Box::new([false; MAX_IDS]),
                batch: None,
                last_source_time_ns: 0,
                last_receive_ns: 0,
                warned: Warned::default(),
                stats: VrpnStats::default(),
            },
        }
    }

    /// The distinct tracker (sender) names this client asks for, in config order.
    pub fn trackers(&self) -> &[String] {
        &self.core.trackers
    }

    /// What the client writes first on a new connection: its cookie (log mode 0), then its
    /// sender descriptions (`VRPN Control`, the trackers) and type descriptions (the four
    /// connection notifications, `vrpn_Tracker Pos_Quat`), stamped `time`.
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
            .chain(core::iter::once(vrpn::POS_QUAT_TYPE))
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
            match vrpn::encode(&message, &mut buf) {
                Ok(n) => out.extend_from_slice(&buf[..n]),
                // Names are validated to fit; should one not, the server just never maps it.
                Err(e) => tracing::warn!(error = %e, "VRPN description not sent"),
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
        core.batch = None;
    }

    /// The connection is gone: every body is not tracked from the next frame on; a
    /// connection past its handshake counts as a disconnect.
    pub fn connection_closed(&mut self) {
        let core = &mut self.core;
        if core.phase == Phase::Streaming {
            core.stats.disconnects += 1;
        }
        core.phase = Phase::Closed;
        core.batch = None;
        for meta in &mut core.meta {
            meta.last_seen_ns = None;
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

    /// `n` bytes were read into [`VrpnSource::receive_buffer`] at `receive_time_ns`
    /// (CLOCK_MONOTONIC): handles every complete message, calling `publish` for each frame (per
    /// batch mode). An error means the connection must be dropped.
    pub fn received(
        &mut self,
        n: usize,
        receive_time_ns: u64,
        frame: &mut MocapFrame,
        publish: &mut PublishFn<'_>,
    ) -> Result<(), LinkError> {
        self.buffer.commit(n);
        self.core.stats.bytes += n as u64;
        let result = self.process(receive_time_ns, frame, publish);
        // The end of what has arrived ends the batch.
        self.core.end_batch(receive_time_ns, frame, publish);
        result
    }

    /// [`VrpnSource::received`] for bytes held elsewhere (tests, replays): copies them in as
    /// the buffer allows.
    pub fn feed(
        &mut self,
        mut bytes: &[u8],
        receive_time_ns: u64,
        frame: &mut MocapFrame,
        publish: &mut PublishFn<'_>,
    ) -> Result<(), LinkError> {
        loop {
            let spare = self.buffer.spare_mut();
            let n = spare.len().min(bytes.len());
            spare[..n].copy_from_slice(&bytes[..n]);
            bytes = &bytes[n..];
            self.received(n, receive_time_ns, frame, publish)?;
            // n is never 0 while bytes remain (a message fits the buffer); guard regardless.
            if bytes.is_empty() || n == 0 {
                return Ok(());
            }
        }
    }

    fn process(
        &mut self,
        receive_time_ns: u64,
        frame: &mut MocapFrame,
        publish: &mut PublishFn<'_>,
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
                        tracing::info!(server_minor_version = cookie.minor, "VRPN handshake done");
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
                        Ok((message, _)) => {
                            self.core.handle(&message, receive_time_ns, frame, publish)
                        }
                        Err(e) => self.core.malformed(e),
                    }
                    self.buffer.consume(used);
                }
            }
        }
    }

    /// Fills `frame` with every body as of `now_ns` (CLOCK_MONOTONIC) and hands it to `publish`;
    /// for the fixed rate and the frames published while no report arrives.
    pub fn publish_now(
        &mut self,
        now_ns: u64,
        frame: &mut MocapFrame,
        publish: &mut PublishFn<'_>,
    ) {
        self.core.publish(now_ns, frame, publish);
    }

    /// Fills `frame` with every configured body as of `now_ns` (see the module doc), counting
    /// occlusions; `seq` and `publish_time_ns` are left for the publisher.
    pub fn fill_frame(&mut self, now_ns: u64, frame: &mut MocapFrame) {
        self.core.fill_frame(now_ns, frame);
    }

    /// The configured bodies' last state (id order; flags as of the last frame).
    pub fn bodies(&self) -> &[Body] {
        &self.core.bodies
    }

    /// The counters so far.
    pub fn stats(&self) -> &VrpnStats {
        &self.core.stats
    }
}

impl Core {
    fn malformed(&mut self, e: VrpnError) {
        self.stats.malformed += 1;
        if self.warned.malformed {
            tracing::debug!(error = %e, "malformed VRPN message dropped");
        } else {
            self.warned.malformed = true;
            tracing::warn!(error = %e, "malformed VRPN message dropped (further ones at debug level)");
        }
    }

    fn handle(
        &mut self,
        message: &Message<'_>,
        receive_time_ns: u64,
        frame: &mut MocapFrame,
        publish: &mut PublishFn<'_>,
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
                tracing::debug!(
                    id,
                    name,
                    configured = tracker != NO_TRACKER,
                    "VRPN server sender"
                );
            }
            MessageBody::TypeDescription { id, name } => {
                if let Some(slot) = usize::try_from(id)
                    .ok()
                    .and_then(|i| self.pos_quat.get_mut(i))
                {
                    *slot = name == vrpn::POS_QUAT_TYPE;
                }
            }
            MessageBody::User {
                type_id,
                sender,
                payload,
            } => {
                let is_report = usize::try_from(type_id)
                    .ok()
                    .and_then(|t| self.pos_quat.get(t).copied())
                    .unwrap_or(false);
                if !is_report {
                    self.stats.ignored += 1;
                    return;
                }
                let report = match PosQuat::decode(payload) {
                    Ok(report) => report,
                    Err(e) => return self.malformed(e),
                };
                let tracker = usize::try_from(sender)
                    .ok()
                    .and_then(|s| self.senders.get(s).copied())
                    .unwrap_or(NO_TRACKER);
                let mapped = self
                    .sensors
                    .iter()
                    .find(|m| m.tracker == tracker && m.sensor == report.sensor)
                    .map(|m| usize::from(m.body));
                let Some(body) = mapped.filter(|&b| b < self.bodies.len()) else {
                    self.stats.unconfigured_ignored += 1;
                    if !self.warned.unmapped {
                        self.warned.unmapped = true;
                        tracing::warn!(
                            sender,
                            sensor = report.sensor,
                            "VRPN report of a tracker sensor no vrpn.sensors entry maps, ignored \
                             (the server's sender names are logged at debug level; further ones \
                             are only counted)"
                        );
                    }
                    return;
                };
                if self.batch.is_some_and(|t| t != message.time) {
                    self.end_batch(receive_time_ns, frame, publish);
                }
                if self.batch.is_none() {
                    self.stats.batches += 1;
                    self.batch = Some(message.time);
                }
                let b = &mut self.bodies[body];
                b.pos = report.pos;
                b.quat = report.quaternion_wxyz();
                self.meta[body].last_seen_ns = Some(receive_time_ns);
                self.last_source_time_ns = message.time.as_ns();
                self.last_receive_ns = receive_time_ns;
                self.stats.reports += 1;
            }
            MessageBody::UdpDescription { .. }
            | MessageBody::LogDescription { .. }
            | MessageBody::Disconnect
            | MessageBody::System { .. } => self.stats.ignored += 1,
        }
    }

    /// Closes the batch being gathered, publishing it in per-batch mode.
    fn end_batch(&mut self, now_ns: u64, frame: &mut MocapFrame, publish: &mut PublishFn<'_>) {
        if self.batch.take().is_some() && self.per_batch {
            self.publish(now_ns, frame, publish);
        }
    }

    fn publish(&mut self, now_ns: u64, frame: &mut MocapFrame, publish: &mut PublishFn<'_>) {
        self.fill_frame(now_ns, frame);
        if publish(frame) {
            self.stats.frames_published += 1;
        } else {
            self.stats.publish_errors += 1;
        }
    }

    fn fill_frame(&mut self, now_ns: u64, frame: &mut MocapFrame) {
        frame.clear();
        frame.frame_number = self.stats.batches;
        frame.source_time_ns = self.last_source_time_ns;
        frame.receive_time_ns = self.last_receive_ns;
        frame.publish_time_ns = 0;
        let mut stale = false;
        for (body, meta) in self.bodies.iter_mut().zip(&mut self.meta) {
            let age_ns = meta.last_seen_ns.map(|t| now_ns.saturating_sub(t));
            let fresh = age_ns.is_some_and(|age| age <= self.occluded_after_ns);
            body.flags = if fresh { Body::TRACKED } else { Body::OCCLUDED };
            if meta.tracked && !fresh {
                self.stats.occlusions += 1;
                meta.warned = true;
                let age_ms = age_ns.map(|a| a / 1_000_000);
                if self.warned.occlusion {
                    tracing::debug!(body = body.name(), ?age_ms, "body not tracked");
                } else {
                    self.warned.occlusion = true;
                    tracing::warn!(
                        body = body.name(),
                        ?age_ms,
                        "body not reported within occluded_after_s (or the server is gone): \
                         flagged not tracked (further occlusions at debug level)"
                    );
                }
            } else if !meta.tracked && fresh && meta.warned {
                tracing::debug!(body = body.name(), "body tracked again");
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

/// Why the VRPN ingest loop could not start.
#[derive(Debug, thiserror::Error)]
pub enum VrpnRunError {
    /// The config has no `[vrpn]` table.
    #[error("source_kind = \"vrpn\" needs an [ingest.vrpn] table")]
    NotConfigured,
    /// The `[vrpn]` table is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The mocap publisher could not be opened.
    #[error(transparent)]
    Bus(#[from] BusError),
}

/// The bus end: publishes, warning on the first refusal.
struct Sink {
    publisher: Publisher<MocapFrame>,
    warned: bool,
}

impl Sink {
    fn publish(&mut self, frame: &mut MocapFrame) -> bool {
        match self.publisher.publish(frame) {
            Ok(_) => true,
            Err(e) => {
                if self.warned {
                    tracing::debug!(error = %e, "publish failed");
                } else {
                    self.warned = true;
                    tracing::warn!(error = %e, "publish failed (further ones at debug level)");
                }
                false
            }
        }
    }
}

/// Connects to the first address of `host:port` that answers within [`CONNECT_TIMEOUT`].
fn connect(host: &str, port: u16) -> io::Result<TcpStream> {
    let mut last = io::Error::new(io::ErrorKind::NotFound, "the host resolves to no address");
    for addr in (host, port).to_socket_addrs()? {
        match TcpStream::connect_timeout(&addr, CONNECT_TIMEOUT) {
            Ok(stream) => return Ok(stream),
            Err(e) => last = e,
        }
    }
    Err(last)
}

/// Opens a connection and writes the hello.
fn open(host: &str, port: u16, source: &VrpnSource) -> io::Result<(TcpStream, SocketAddr)> {
    let mut stream = connect(host, port)?;
    stream.set_nodelay(true)?;
    stream.set_write_timeout(Some(WRITE_TIMEOUT))?;
    stream.write_all(&source.hello(Timestamp::now()))?;
    let peer = stream.peer_addr()?;
    Ok((stream, peer))
}

/// Opens the mocap publisher on `bus`, calls `on_ready`, then runs the VRPN client (see the
/// module doc) until `shutdown` is set; returns the counters. Only a missing `[vrpn]` table or
/// the bus stops it; server trouble is retried forever.
pub fn run(
    config: &IngestConfig,
    bus: &Bus,
    shutdown: &AtomicBool,
    on_ready: impl FnOnce(),
) -> Result<VrpnStats, VrpnRunError> {
    let vrpn = config.vrpn.as_ref().ok_or(VrpnRunError::NotConfigured)?;
    let (host, port) = vrpn.server_host_port()?;
    let mut sink = Sink {
        publisher: bus.mocap_publisher()?,
        warned: false,
    };
    let mut source = VrpnSource::new(&config.bodies, vrpn);
    let mut frame = MocapFrame::EMPTY;
    let reconnect_min = vrpn.reconnect_min()?;
    let reconnect_max = vrpn.reconnect_max()?;
    let silence = vrpn.silence_timeout()?;
    let rate_period = vrpn.rate_period()?;
    let heartbeat = match rate_period {
        Some(period) => period,
        None => vrpn.occluded_after()?,
    };
    let stats_interval = config.stats_interval()?;

    let start = Instant::now();
    let mut next_frame = start + heartbeat;
    let mut next_stats = start + stats_interval;
    let mut next_attempt = start;
    let mut backoff = reconnect_min;
    let mut stream: Option<TcpStream> = None;
    let mut last_bytes = start;
    let mut warned_connect = false;
    tracing::info!(
        server = %vrpn.server,
        trackers = ?source.trackers(),
        bodies = ?config.bodies,
        rate_hz = vrpn.rate_hz,
        "VRPN ingest ready"
    );
    on_ready();

    while !shutdown.load(Ordering::SeqCst) {
        let now = Instant::now();
        if stream.is_none() && now >= next_attempt {
            match open(host, port, &source) {
                Ok((s, peer)) => {
                    tracing::info!(%peer, "VRPN connected, handshake pending");
                    source.connection_opened();
                    last_bytes = now;
                    warned_connect = false;
                    stream = Some(s);
                }
                Err(e) => {
                    source.note_connect_failure();
                    if warned_connect {
                        tracing::debug!(error = %e, retry_in = ?backoff, "VRPN connect failed");
                    } else {
                        warned_connect = true;
                        tracing::warn!(
                            server = %vrpn.server,
                            error = %e,
                            retry_in = ?backoff,
                            "VRPN connect failed (retrying with backoff; further failures at debug level)"
                        );
                    }
                    next_attempt = now + backoff;
                    backoff = (backoff * 2).min(reconnect_max);
                }
            }
        }

        let mut deadline = next_frame.min(now + RECEIVE_TIMEOUT);
        if !stats_interval.is_zero() {
            deadline = deadline.min(next_stats);
        }
        if stream.is_none() {
            deadline = deadline.min(next_attempt);
        }
        let wait = deadline
            .saturating_duration_since(now)
            .max(Duration::from_millis(1));
        let mut drop_reason: Option<String> = None;
        match stream.as_mut() {
            None => std::thread::sleep(wait),
            Some(s) => {
                let read = s
                    .set_read_timeout(Some(wait))
                    .and_then(|()| s.read(source.receive_buffer()));
                match read {
                    Ok(0) => drop_reason = Some("the server closed the connection".into()),
                    Ok(n) => {
                        let receive_time_ns = monotonic_ns();
                        last_bytes = Instant::now();
                        let published = source.stats().frames_published;
                        let result = source
                            .received(n, receive_time_ns, &mut frame, &mut |f| sink.publish(f));
                        if source.stats().frames_published != published && rate_period.is_none() {
                            next_frame = Instant::now() + heartbeat;
                        }
                        if source.is_streaming() {
                            backoff = reconnect_min;
                        }
                        if let Err(e) = result {
                            drop_reason = Some(e.to_string());
                        }
                    }
                    Err(e)
                        if matches!(
                            e.kind(),
                            io::ErrorKind::WouldBlock
                                | io::ErrorKind::TimedOut
                                | io::ErrorKind::Interrupted
                        ) =>
                    {
                        if let Some(silence) = silence {
                            if last_bytes.elapsed() >= silence {
                                drop_reason = Some(format!("no byte for {silence:?}"));
                            }
                        }
                    }
                    Err(e) => drop_reason = Some(format!("read failed: {e}")),
                }
            }
        }
        if let Some(reason) = drop_reason {
            tracing::warn!(%reason, retry_in = ?backoff, "VRPN connection dropped; bodies not tracked until it is back");
            stream = None;
            source.connection_closed();
            source.publish_now(monotonic_ns(), &mut frame, &mut |f| sink.publish(f));
            let now = Instant::now();
            next_attempt = now + backoff;
            backoff = (backoff * 2).min(reconnect_max);
            if rate_period.is_none() {
                next_frame = now + heartbeat;
            }
        }

        let now = Instant::now();
        if now >= next_frame {
            source.publish_now(monotonic_ns(), &mut frame, &mut |f| sink.publish(f));
            next_frame += heartbeat;
            if next_frame <= now {
                next_frame = now + heartbeat;
            }
        }
        if !stats_interval.is_zero() && now >= next_stats {
            tracing::debug!(stats = %source.stats(), connected = source.is_streaming(), "VRPN ingest counters");
            next_stats += stats_interval;
        }
    }
    Ok(*source.stats())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).
mod tests {
    use super::*;
    use crate::config::VrpnSensor;

    const T0: Timestamp = Timestamp {
        sec: 1_700_000_000,
        usec: 0,
    };

    fn config() -> VrpnConfig {
        VrpnConfig::new(
            "127.0.0.1",
            vec![
                VrpnSensor::new("Tracker0", 0, "jackal"),
                VrpnSensor::new("Tracker0", 1, "h1"),
            ],
        )
    }

    fn source() -> VrpnSource {
        let mut s = VrpnSource::new(&["jackal", "h1"], &config());
        s.connection_opened();
        s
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

    fn run_bytes(
        source: &mut VrpnSource,
        bytes: &[u8],
        t: u64,
    ) -> (Vec<MocapFrame>, Result<(), LinkError>) {
        let mut frame = MocapFrame::EMPTY;
        let mut out = Vec::new();
        let r = source.feed(bytes, t, &mut frame, &mut |f| {
            out.push(*f);
            true
        });
        (out, r)
    }

    #[test]
    fn the_hello_is_a_cookie_then_names_a_server_can_decode() {
        let source = source();
        let hello = source.hello(T0);
        assert_eq!(vrpn::check_cookie(&hello).unwrap().log_mode, 0);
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
        assert_eq!(names.last().unwrap(), "t4:vrpn_Tracker Pos_Quat");
        assert_eq!(names.len(), 2 + 5);
    }

    #[test]
    fn one_batch_of_two_sensors_is_one_frame_in_config_order() {
        let mut s = source();
        let mut wire = server_hello();
        wire.extend(report(at(10), 5, 1, [3.0, 0.0, 0.0]));
        wire.extend(report(at(10), 5, 0, [1.0, 2.0, 0.0]));
        let (frames, r) = run_bytes(&mut s, &wire, 1000);
        r.unwrap();
        assert_eq!(frames.len(), 1, "one batch");
        let f = frames[0];
        let names: Vec<_> = f.bodies().iter().map(|b| (b.id, b.name())).collect();
        assert_eq!(names, [(0, "jackal"), (1, "h1")]);
        assert_eq!(f.bodies()[0].pos, [1.0, 2.0, 0.0]);
        assert_eq!(f.bodies()[1].pos, [3.0, 0.0, 0.0]);
        assert!(f.bodies().iter().all(Body::is_tracked));
        assert_eq!((f.frame_number, f.receive_time_ns), (1, 1000));
        assert_eq!(f.source_time_ns, at(10).as_ns());
        assert_eq!(s.stats().connects, 1);
        assert_eq!(s.stats().reports, 2);
    }

    #[test]
    fn a_new_time_stamp_starts_a_new_batch() {
        let mut s = source();
        let mut wire = server_hello();
        wire.extend(report(at(10), 5, 0, [1.0, 0.0, 0.0]));
        wire.extend(report(at(20), 5, 0, [1.1, 0.0, 0.0]));
        wire.extend(report(at(20), 5, 1, [3.0, 0.0, 0.0]));
        let (frames, _) = run_bytes(&mut s, &wire, 1000);
        assert_eq!(frames.len(), 2);
        assert_eq!(frames[0].bodies()[0].pos, [1.0, 0.0, 0.0]);
        assert!(!frames[0].bodies()[1].is_tracked(), "h1 not yet seen");
        assert_eq!(frames[1].bodies()[0].pos, [1.1, 0.0, 0.0]);
        assert_eq!(frames[1].frame_number, 2);
        assert_eq!(frames[1].source_time_ns, at(20).as_ns());
    }

    #[test]
    fn byte_by_byte_arrival_gives_the_same_bodies() {
        let mut whole = source();
        let mut trickle = source();
        let mut wire = server_hello();
        wire.extend(report(at(10), 5, 0, [1.0, 2.0, 0.0]));
        wire.extend(report(at(10), 5, 1, [3.0, 4.0, 0.0]));
        let (frames, _) = run_bytes(&mut whole, &wire, 1000);
        let mut last = Vec::new();
        for byte in &wire {
            let (f, r) = run_bytes(&mut trickle, std::slice::from_ref(byte), 1000);
            r.unwrap();
            last.extend(f);
        }
        assert_eq!(last.len(), 2, "one frame per read that completed a report");
        assert_eq!(last[1].bodies(), frames[0].bodies());
    }

    #[test]
    fn unmapped_sensors_and_other_types_are_counted_not_published() {
        let mut s = source();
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
        let (frames, r) = run_bytes(&mut s, &wire, 1000);
        r.unwrap();
        assert!(frames.is_empty());
        assert_eq!(s.stats().unconfigured_ignored, 2);
        assert_eq!(s.stats().ignored, 1);
    }

    #[test]
    fn malformed_messages_inside_a_sane_length_are_skipped() {
        let mut s = source();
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
        let (frames, r) = run_bytes(&mut s, &wire, 1000);
        r.unwrap();
        assert_eq!(s.stats().malformed, 3);
        assert_eq!(frames.len(), 1);
        assert_eq!(frames[0].bodies()[0].pos, [1.0, 2.0, 0.0]);
    }

    #[test]
    fn a_broken_length_or_cookie_drops_the_connection() {
        let mut s = source();
        let mut wire = server_hello();
        wire.extend(report(at(10), 5, 0, [1.0, 2.0, 0.0]));
        wire.extend(3u32.to_be_bytes());
        wire.extend([0u8; 20]);
        let (frames, r) = run_bytes(&mut s, &wire, 1000);
        assert_eq!(r, Err(LinkError::Framing(VrpnError::BadLength(3))));
        assert_eq!(
            frames.len(),
            1,
            "the good report before it still made a frame"
        );
        s.connection_closed();
        assert!(!s.is_streaming());
        assert_eq!(s.stats().disconnects, 1);

        let mut s = source();
        let (_, r) = run_bytes(&mut s, b"SSH-2.0-OpenSSH_9.6\r\n...", 0);
        assert_eq!(r, Err(LinkError::Cookie(VrpnError::BadCookie)));
        assert_eq!(s.stats().handshake_failures, 1);
    }

    #[test]
    fn a_body_not_reported_for_occluded_after_s_is_flagged_and_kept() {
        let mut s = source();
        let mut wire = server_hello();
        wire.extend(report(at(10), 5, 0, [1.0, 2.0, 0.0]));
        wire.extend(report(at(10), 5, 1, [3.0, 0.0, 0.0]));
        let t = 1_000_000_000;
        run_bytes(&mut s, &wire, t).1.unwrap();
        // 50 ms later only the jackal is reported: h1 still within 0.1 s.
        let (f, _) = run_bytes(
            &mut s,
            &report(at(20), 5, 0, [1.1, 2.0, 0.0]),
            t + 50_000_000,
        );
        assert!(f[0].bodies()[1].is_tracked());
        // 150 ms after h1's report: flagged, last pose kept, never removed.
        let (f, _) = run_bytes(
            &mut s,
            &report(at(30), 5, 0, [1.2, 2.0, 0.0]),
            t + 150_000_000,
        );
        let h1 = f[0].bodies()[1];
        assert_eq!(
            (h1.name(), h1.flags, h1.pos),
            ("h1", Body::OCCLUDED, [3.0, 0.0, 0.0])
        );
        assert!(f[0].bodies()[0].is_tracked());
        assert_eq!(s.stats().occlusions, 1);
        assert_eq!(s.stats().stale_frames, 1);
        // The connection goes: everything is flagged at once.
        s.connection_closed();
        let mut frame = MocapFrame::EMPTY;
        s.fill_frame(t + 151_000_000, &mut frame);
        assert!(frame.bodies().iter().all(|b| !b.is_tracked()));
        assert_eq!(frame.bodies()[0].pos, [1.2, 2.0, 0.0]);
        assert_eq!(s.stats().disconnects, 1);
        assert_eq!(s.stats().occlusions, 2);
        // Reconnected, ids learnt afresh (the server may number differently now).
        s.connection_opened();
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
        let (f, r) = run_bytes(&mut s, &wire, t + 200_000_000);
        r.unwrap();
        let f = f.last().unwrap();
        assert_eq!(f.bodies()[1].pos, [5.0, 0.0, 0.0]);
        assert!(f.bodies()[1].is_tracked());
        assert!(!f.bodies()[0].is_tracked());
        assert_eq!(s.stats().connects, 2);
        assert_eq!(s.stats().ignored, 1, "the report with a stale type id");
    }

    #[test]
    fn bytes_without_a_connection_are_refused() {
        let mut s = VrpnSource::new(&["jackal"], &config());
        let (_, r) = run_bytes(&mut s, &vrpn::encode_cookie(0), 0);
        assert_eq!(r, Err(LinkError::Closed));
    }
}
