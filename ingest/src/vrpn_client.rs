//! The VRPN tracker client source: TCP to a VRPN server (Vicon Tracker, OptiTrack Motive), tracker
//! reports in, the same [`MocapFrame`]s out as the Vicon UDP source.
//!
//! Two layers, so everything but the socket is tested without one:
//!
//! * The protocol state is [`onav_wire::vrpn_client::VrpnClient`], pure (bytes in, frames and
//!   events out, no socket, no clock): the handshake, the server's sender and type ids, reports
//!   into bodies, staleness and occlusion. Its module doc says what the client does on a
//!   connection and what its frames hold. [`VrpnSource`] is that state configured from the
//!   `[ingest.vrpn]` table, with its events logged: the handshake at info level, the first
//!   malformed message, the first unmapped report and the first occlusion as warnings, later
//!   ones (and the server's sender names, and bodies tracked again) at debug level.
//! * [`run`] is the `onav-ingest` loop for `source_kind = "vrpn"`: connect (a short backoff),
//!   send [`VrpnSource::hello`], read, keep the connection alive (the pings of
//!   [`VrpnSource::keepalive`]), publish, reconnect, until shutdown.
//!
//! With `rate_hz = 0` a frame is published per mocap cycle (see the protocol state: the reports
//! of one cycle gathered; the loop wakes at the cycle's deadline when a tracker is missing);
//! when no frame has been published for `occluded_after_s` (server gone, or silent) a frame is
//! published anyway, every `occluded_after_s`, so readers see the bodies flagged. With
//! `rate_hz > 0` frames are published at that rate whatever arrives. `receive_time_ns` is
//! CLOCK_MONOTONIC at the socket read that delivered the latest report.
//!
//! A source that says nothing is reported ([`crate::silence`]): no report from the server for a
//! second (naming the server, and whether the connection is up), or none of a configured body's
//! tracker for a second while others come (naming the body, its tracker and the server's own
//! sender names: a misspelled tracker is silent forever), as a warning and a trial event
//! (`Note`, origin ingest), and once when it comes back. An unusable pose flags its body not
//! tracked and is counted per body (the first of each body a warning).
//!
//! # Failures
//!
//! Nothing panics and nothing is thrown out of the loop: a connect failure waits
//! `reconnect_min_s`, doubling per failure up to `reconnect_max_s` (0.25 s by default, and a
//! connect attempt lasts at most [`CONNECT_TIMEOUT`], so a server that comes back is connected
//! to within about half a second); a bad cookie, a length word that breaks the framing
//! ([`onav_wire::vrpn::VrpnError::loses_framing`]), the server closing, a read or keep-alive
//! write error, or no byte for `silence_timeout_s` (a live server answers the pings well
//! within it) drops the connection and reconnects (the first connect failure and each drop as
//! warnings). A message that is malformed inside a sane length is counted (`malformed`) and
//! skipped; the stream carries on.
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
//! // What a server sends: its cookie, its names, one report (the only sensor: a whole cycle).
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

use std::io::{self, Read, Write};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use onav_bus::ipc::{Bus, BusError, Publisher};
use onav_bus::{monotonic_ns, Body, MocapFrame};
use onav_wire::vrpn::Timestamp;
use onav_wire::vrpn_client::{ClientEvent, ClientOutput, ClientSettings, VrpnClient};
pub use onav_wire::vrpn_client::{LinkError, VrpnStats};

use crate::config::{ConfigError, IngestConfig, VrpnConfig};
use crate::run::{secs, Notes, Summary};
use crate::silence::{Report, Silence, REPORT_AFTER};

/// Longest a socket read (or a disconnected wait) lasts before the loop looks at its timers and
/// the shutdown flag again.
pub const RECEIVE_TIMEOUT: Duration = Duration::from_millis(100);
/// Longest a TCP connect may take (a LAN answers in milliseconds; a host that is down must not
/// hold the next attempt back).
pub const CONNECT_TIMEOUT: Duration = Duration::from_millis(250);
/// Longest a write of the hello or a ping may block.
pub const WRITE_TIMEOUT: Duration = Duration::from_secs(1);
/// Most server sender names kept for the warning about a body that is never reported.
const MAX_SENDER_NAMES: usize = 64;

/// Publishes a frame; returns whether the bus took it.
pub type PublishFn<'a> = dyn FnMut(&mut MocapFrame) -> bool + 'a;

/// The VRPN client's protocol state ([`VrpnClient`]) configured from the `[ingest.vrpn]` table,
/// its events logged (see the module doc).
#[derive(Clone, Debug)]
pub struct VrpnSource {
    client: VrpnClient,
    log: EventLog,
}

impl VrpnSource {
    /// A source for these bodies (their order fixes the ids) and this (validated) `[vrpn]`
    /// table. Sensors naming a body not in `bodies` are left out.
    pub fn new<S: AsRef<str>>(bodies: &[S], config: &VrpnConfig) -> VrpnSource {
        VrpnSource::with_settings(bodies, &config.client_settings())
    }

    /// A source for these bodies with the protocol state's settings as given.
    pub fn with_settings<S: AsRef<str>>(bodies: &[S], settings: &ClientSettings) -> VrpnSource {
        VrpnSource {
            client: VrpnClient::new(bodies, settings),
            log: EventLog::default(),
        }
    }

    /// The distinct tracker (sender) names this client asks for, in config order.
    pub fn trackers(&self) -> &[String] {
        self.client.trackers()
    }

    /// What the client writes first on a new connection ([`VrpnClient::hello`]).
    pub fn hello(&self, time: Timestamp) -> Vec<u8> {
        self.client.hello(time)
    }

    /// A new TCP connection: forget the previous one's ids and bytes, expect the cookie.
    pub fn connection_opened(&mut self) {
        self.client.connection_opened();
    }

    /// The connection is gone: every body is not tracked from the next frame on.
    pub fn connection_closed(&mut self) {
        self.client.connection_closed();
    }

    /// The handshake is done and messages flow.
    pub fn is_streaming(&self) -> bool {
        self.client.is_streaming()
    }

    /// Counts a failed connect.
    pub fn note_connect_failure(&mut self) {
        self.client.note_connect_failure();
    }

    /// Where the next socket read should go.
    pub fn receive_buffer(&mut self) -> &mut [u8] {
        self.client.receive_buffer()
    }

    /// `n` bytes were read into [`VrpnSource::receive_buffer`] at `receive_time_ns`
    /// (CLOCK_MONOTONIC): handles every complete message, calling `publish` for each frame (per
    /// cycle mode). An error means the connection must be dropped.
    pub fn received(
        &mut self,
        n: usize,
        receive_time_ns: u64,
        frame: &mut MocapFrame,
        publish: &mut PublishFn<'_>,
    ) -> Result<(), LinkError> {
        let mut out = Output {
            publish,
            log: &mut self.log,
        };
        self.client.received(n, receive_time_ns, frame, &mut out)
    }

    /// [`VrpnSource::received`] for bytes held elsewhere (tests, replays).
    pub fn feed(
        &mut self,
        bytes: &[u8],
        receive_time_ns: u64,
        frame: &mut MocapFrame,
        publish: &mut PublishFn<'_>,
    ) -> Result<(), LinkError> {
        let mut out = Output {
            publish,
            log: &mut self.log,
        };
        self.client.feed(bytes, receive_time_ns, frame, &mut out)
    }

    /// When the open cycle is due for want of a missing tracker (CLOCK_MONOTONIC ns), if one is
    /// open ([`VrpnClient::cycle_deadline_ns`]).
    pub fn cycle_deadline_ns(&self) -> Option<u64> {
        self.client.cycle_deadline_ns()
    }

    /// Publishes the open cycle through `publish` if its wait is over at `now_ns`.
    pub fn poll(&mut self, now_ns: u64, frame: &mut MocapFrame, publish: &mut PublishFn<'_>) {
        let mut out = Output {
            publish,
            log: &mut self.log,
        };
        self.client.poll(now_ns, frame, &mut out);
    }

    /// The ping bytes to write now, if a ping is due ([`VrpnClient::keepalive`]).
    pub fn keepalive(&mut self, now_ns: u64, time: Timestamp) -> Option<&[u8]> {
        self.client.keepalive(now_ns, time)
    }

    /// Which bodies (bit = id) were reported since the last call ([`VrpnClient::take_reported`]).
    pub fn take_reported(&mut self) -> u64 {
        self.client.take_reported()
    }

    /// Fills `frame` with every body as of `now_ns` (CLOCK_MONOTONIC) and hands it to `publish`;
    /// for the fixed rate and the frames published while no report arrives.
    pub fn publish_now(
        &mut self,
        now_ns: u64,
        frame: &mut MocapFrame,
        publish: &mut PublishFn<'_>,
    ) {
        let mut out = Output {
            publish,
            log: &mut self.log,
        };
        self.client.publish_now(now_ns, frame, &mut out);
    }

    /// Fills `frame` with every configured body as of `now_ns`, counting occlusions; `seq` and
    /// `publish_time_ns` are left for the publisher.
    pub fn fill_frame(&mut self, now_ns: u64, frame: &mut MocapFrame) {
        let mut out = Output {
            publish: &mut |_| false,
            log: &mut self.log,
        };
        self.client.fill_frame(now_ns, frame, &mut out);
    }

    /// The configured bodies' last state (id order; flags as of the last frame).
    pub fn bodies(&self) -> &[Body] {
        self.client.bodies()
    }

    /// Reports with an unusable pose per configured body, in id order.
    pub fn bad_poses_by_body(&self) -> impl Iterator<Item = (&str, u64)> + '_ {
        self.client.bad_poses_by_body()
    }

    /// The sender names the server has described (since start, at most 64: kept across
    /// reconnects, so a reconnect allocates nothing).
    pub fn server_senders(&self) -> &[String] {
        &self.log.senders
    }

    /// The counters so far.
    pub fn stats(&self) -> &VrpnStats {
        self.client.stats()
    }
}

/// Which kinds of event have been warned about once (later ones go to debug level), and the
/// server's sender names.
#[derive(Clone, Debug, Default)]
struct EventLog {
    malformed: bool,
    unmapped: bool,
    occlusion: bool,
    /// Bodies whose unusable pose was warned about.
    bad_pose: Vec<String>,
    /// The server's sender names (since start).
    senders: Vec<String>,
}

impl EventLog {
    fn log(&mut self, event: ClientEvent<'_>) {
        match event {
            ClientEvent::Handshake { server_minor } => {
                tracing::info!(server_minor_version = server_minor, "VRPN handshake done");
            }
            ClientEvent::SenderDescribed {
                id,
                name,
                configured,
            } => {
                tracing::debug!(id, name, configured, "VRPN server sender");
                if self.senders.len() < MAX_SENDER_NAMES && !self.senders.iter().any(|s| s == name)
                {
                    self.senders.push(name.to_owned());
                }
            }
            ClientEvent::Malformed(error) => {
                if self.malformed {
                    tracing::debug!(%error, "malformed VRPN message dropped");
                } else {
                    self.malformed = true;
                    tracing::warn!(%error, "malformed VRPN message dropped (further ones at debug level)");
                }
            }
            ClientEvent::Unmapped { sender, sensor } => {
                if !self.unmapped {
                    self.unmapped = true;
                    tracing::warn!(
                        sender,
                        sensor,
                        "VRPN report of a tracker sensor no vrpn.sensors entry maps, ignored \
                         (the server's sender names are logged at debug level; further ones \
                         are only counted)"
                    );
                }
            }
            ClientEvent::BadPose { body, error } => {
                if self.bad_pose.iter().any(|b| b == body) {
                    tracing::debug!(body, %error, "unusable VRPN pose");
                } else {
                    self.bad_pose.push(body.to_owned());
                    tracing::warn!(
                        body,
                        %error,
                        "unusable VRPN pose: body flagged not tracked, the rest of the frame \
                         kept (further ones of this body at debug level)"
                    );
                }
            }
            ClientEvent::Occluded { body, age_ns } => {
                let age_ms = age_ns.map(|a| a / 1_000_000);
                if self.occlusion {
                    tracing::debug!(body, ?age_ms, "body not tracked");
                } else {
                    self.occlusion = true;
                    tracing::warn!(
                        body,
                        ?age_ms,
                        "body not reported within occluded_after_s (or the server is gone): \
                         flagged not tracked (further occlusions at debug level)"
                    );
                }
            }
            ClientEvent::TrackedAgain { body } => tracing::debug!(body, "body tracked again"),
        }
    }
}

/// The protocol state's output in ingest: frames to the caller's publish function, events to
/// the log.
struct Output<'a, 'p> {
    publish: &'a mut PublishFn<'p>,
    log: &'a mut EventLog,
}

impl ClientOutput for Output<'_, '_> {
    fn frame(&mut self, frame: &mut MocapFrame) -> bool {
        (self.publish)(frame)
    }
    fn event(&mut self, event: ClientEvent<'_>) {
        self.log.log(event);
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

/// The silence report of the VRPN stream, logged and published as a trial event.
fn report_silence(
    report: Report,
    config: &IngestConfig,
    vrpn: &VrpnConfig,
    source: &VrpnSource,
    notes: &mut Notes,
) {
    let server = vrpn.server.as_str();
    let body_name = |i: usize| config.bodies.get(i).map_or("?", String::as_str);
    let tracker_of = |body: &str| {
        vrpn.sensors
            .iter()
            .find(|s| s.body == body)
            .map_or("?", |s| s.tracker_name())
    };
    match report {
        Report::StreamSilent { for_ns } => {
            tracing::warn!(
                server,
                connected = source.is_streaming(),
                "no VRPN report for {:.1} s from {server} ({}): is the server streaming, and \
                 are the trackers in vrpn.sensors its own?",
                secs(for_ns),
                if source.is_streaming() {
                    "connected"
                } else {
                    "not connected"
                }
            );
            notes.note(&format!(
                "no VRPN report for {} s from {server}",
                REPORT_AFTER.as_secs_f64()
            ));
        }
        Report::StreamBack { after_ns } => {
            tracing::info!(server, "VRPN reports again after {:.1} s", secs(after_ns));
            notes.note(&format!("VRPN reports again after {:.1} s", secs(after_ns)));
        }
        Report::BodySilent { body, for_ns } => {
            let name = body_name(body);
            let tracker = tracker_of(name);
            tracing::warn!(
                body = name,
                tracker,
                server_senders = ?source.server_senders(),
                "body {name:?} (VRPN tracker {tracker:?}) not reported for {:.1} s while \
                 others are (flagged not tracked): is the tracker's name the server's, and is \
                 the body in view?",
                secs(for_ns)
            );
            notes.note(&format!(
                "body {name:?} (tracker {tracker:?}) not reported for {} s",
                REPORT_AFTER.as_secs_f64()
            ));
        }
        Report::BodyBack { body, after_ns } => {
            let name = body_name(body);
            tracing::info!(
                body = name,
                "body reported again after {:.1} s",
                secs(after_ns)
            );
            notes.note(&format!(
                "body {name:?} reported again after {:.1} s",
                secs(after_ns)
            ));
        }
    }
}

/// Feeds the bodies `source` reported since the last look to the silence watch, reporting what
/// ends.
fn note_reported(
    source: &mut VrpnSource,
    silence: &mut Silence,
    now_ns: u64,
    mut say: impl FnMut(Report, &VrpnSource),
) {
    let reported = source.take_reported();
    if reported == 0 {
        return;
    }
    if let Some(r) = silence.stream_seen(now_ns) {
        say(r, source);
    }
    for body in (0..64).filter(|b| reported & (1 << b) != 0) {
        if let Some(r) = silence.body_seen(body, now_ns) {
            say(r, source);
        }
    }
}

/// Opens the mocap and events publishers on `bus`, calls `on_ready`, then runs the VRPN client
/// (see the module doc) until `shutdown` is set; returns the counters. Only a missing `[vrpn]`
/// table or the bus stops it; server trouble is retried forever.
pub fn run(
    config: &IngestConfig,
    bus: &Bus,
    shutdown: &AtomicBool,
    on_ready: impl FnOnce(),
) -> Result<Summary<VrpnStats>, VrpnRunError> {
    let vrpn = config.vrpn.as_ref().ok_or(VrpnRunError::NotConfigured)?;
    let (host, port) = vrpn.server_host_port()?;
    let mut sink = Sink {
        publisher: bus.mocap_publisher()?,
        warned: false,
    };
    let mut notes = Notes::open(bus)?;
    let mut settings = vrpn.client_settings();
    settings.max_position_m = config.position_limit_m;
    let mut source = VrpnSource::with_settings(&config.bodies, &settings);
    let mut frame = MocapFrame::EMPTY;
    let reconnect_min = vrpn.reconnect_min()?;
    let reconnect_max = vrpn.reconnect_max()?;
    let silence_timeout = vrpn.silence_timeout()?;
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
    let mut silence = Silence::new(
        config.bodies.len(),
        REPORT_AFTER.as_nanos() as u64,
        monotonic_ns(),
    );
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
                    last_bytes = Instant::now();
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
                            "VRPN connect failed (retrying; further failures at debug level)"
                        );
                    }
                    next_attempt = Instant::now() + backoff;
                    backoff = (backoff * 2).min(reconnect_max);
                }
            }
        }

        let now = Instant::now();
        let mut deadline = next_frame.min(now + RECEIVE_TIMEOUT);
        if !stats_interval.is_zero() {
            deadline = deadline.min(next_stats);
        }
        if stream.is_none() {
            deadline = deadline.min(next_attempt);
        }
        if let Some(due_ns) = source.cycle_deadline_ns() {
            let left = Duration::from_nanos(due_ns.saturating_sub(monotonic_ns()));
            deadline = deadline.min(now + left);
        }
        let wait = deadline
            .saturating_duration_since(now)
            .max(Duration::from_millis(1));
        let mut drop_reason: Option<String> = None;
        let published = source.stats().frames_published;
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
                        let result = source
                            .received(n, receive_time_ns, &mut frame, &mut |f| sink.publish(f));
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
                        if let Some(timeout) = silence_timeout {
                            if last_bytes.elapsed() >= timeout {
                                drop_reason = Some(format!("no byte for {timeout:?}"));
                            }
                        }
                    }
                    Err(e) => drop_reason = Some(format!("read failed: {e}")),
                }
            }
        }
        // A cycle waiting for a tracker that did not report goes out at its deadline.
        source.poll(monotonic_ns(), &mut frame, &mut |f| sink.publish(f));
        note_reported(&mut source, &mut silence, monotonic_ns(), |r, source| {
            report_silence(r, config, vrpn, source, &mut notes)
        });
        // Keep-alive: the pings of a streaming connection.
        if drop_reason.is_none() {
            if let (Some(s), Some(ping)) = (
                stream.as_mut(),
                source.keepalive(monotonic_ns(), Timestamp::now()),
            ) {
                if let Err(e) = s.write_all(ping) {
                    drop_reason = Some(format!("ping write failed: {e}"));
                }
            }
        }
        if source.stats().frames_published != published && rate_period.is_none() {
            next_frame = Instant::now() + heartbeat;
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
        silence.poll(monotonic_ns(), |r| {
            report_silence(r, config, vrpn, &source, &mut notes)
        });
        if !stats_interval.is_zero() && now >= next_stats {
            tracing::debug!(stats = %source.stats(), connected = source.is_streaming(), "VRPN ingest counters");
            next_stats += stats_interval;
        }
    }
    Ok(Summary {
        stats: *source.stats(),
        bad_poses: source
            .bad_poses_by_body()
            .map(|(name, n)| (name.to_owned(), n))
            .collect(),
    })
}
