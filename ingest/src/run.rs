//! The `onav-ingest` process loop: UDP socket in, `onav/mocap/frames` out.
//!
//! One `std::net::UdpSocket` bound to `bind:port` with a read timeout of
//! [`RECEIVE_TIMEOUT`] (so the loop sees a shutdown request within that), one
//! receive buffer of `buffer_size + 1` bytes allocated at start and reused (its kernel side,
//! `rcvbuf_bytes` and the kernel's drop count, in [`crate::socket`]); per datagram:
//! CLOCK_MONOTONIC right after the read ([`onav_bus::monotonic_ns`], the frame's
//! `receive_time_ns`), then [`ingest_datagram`]: a sample loaned from the bus, the datagram
//! parsed and assembled straight into it ([`Ingest::handle`]), sent
//! ([`onav_bus::ipc::Loan::send`] sets `seq` and `publish_time_ns`): the frame is written
//! once, in shared memory, and never copied. Nothing on that path allocates or blocks on a
//! slower consumer. The first drop of each kind is a warning, later ones are at debug
//! level; so is the first unusable pose of each body (flagged not tracked, the rest
//! of the frame kept). The counters are logged at debug level every
//! `stats_interval_s` and returned at the end, with the unusable poses per body
//! ([`Summary`]).
//!
//! A source that says nothing is reported ([`crate::silence`]): when no datagram
//! from the accepted source has come for a second (naming the port and the accepted
//! source, and how many datagrams from other addresses were turned away), and when
//! a configured body has not been in the stream for a second (naming it, and the
//! names Tracker does send), a warning and a trial event (`Note`, origin ingest);
//! and once when it comes back (info and an event). The events publisher is opened
//! before READY, like the frames'.

use std::fmt;
use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsFd;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use onav_bus::ipc::{Bus, BusError, Publisher, Service};
use onav_bus::{monotonic_ns, MocapFrame, Origin, TrialEvent, TrialEventKind};

use crate::assemble::{Handled, Ingest, IngestStats};
use crate::config::{ConfigError, IngestConfig};
use crate::silence::{Report, Silence, REPORT_AFTER};
use crate::socket::{set_receive_buffer, socket_drops, RcvbufHow};

/// The bus node name of the ingest process.
pub const NODE_NAME: &str = "onav-ingest";
/// Longest a socket read waits before the loop looks at the shutdown flag again.
pub const RECEIVE_TIMEOUT: Duration = Duration::from_millis(100);
/// Consecutive failed socket reads (other than timeouts) after which the loop gives up.
pub const MAX_CONSECUTIVE_RECEIVE_ERRORS: u32 = 100;

/// Why the ingest loop could not start or had to stop.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The UDP socket could not be bound (address in use, address not on this host, ...).
    #[error("cannot bind UDP {addr}: {source}")]
    Bind {
        /// The address asked for.
        addr: SocketAddr,
        /// The OS error.
        source: io::Error,
    },
    /// A socket option or query failed.
    #[error("UDP socket {what}: {source}")]
    Socket {
        /// What was being done.
        what: &'static str,
        /// The OS error.
        source: io::Error,
    },
    /// Socket reads kept failing.
    #[error("UDP receive failed {count} times in a row, last: {source}")]
    Receive {
        /// How many in a row.
        count: u32,
        /// The last OS error.
        source: io::Error,
    },
    /// The mocap publisher could not be opened.
    #[error(transparent)]
    Bus(#[from] BusError),
    /// The config holds a value the loop cannot run with (a config that passed
    /// [`IngestConfig::validate`] never does).
    #[error(transparent)]
    Config(#[from] ConfigError),
}

/// Drop kinds that have already been warned about once.
#[derive(Default)]
struct Warned {
    rejected: bool,
    malformed: bool,
    order: bool,
    publish: bool,
    /// Bodies (bit = id) whose unusable pose was warned about.
    bad_pose: u64,
}

/// What an ingest run did: its counters and the unusable poses per body. Printed as one
/// line: the counters, then `bad_poses[NAME]=N` for every configured body.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Summary<S> {
    /// The counters.
    pub stats: S,
    /// Unusable poses per body (every configured body, then passed-through ones that had one).
    pub bad_poses: Vec<(String, u64)>,
}

impl<S: fmt::Display> fmt::Display for Summary<S> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.stats)?;
        for (name, n) in &self.bad_poses {
            write!(f, " bad_poses[{name}]={n}")?;
        }
        Ok(())
    }
}

/// Publishes what ingest has to say on `onav/trial/events` (`Note`, origin ingest); a refused
/// publish is logged, never fatal.
pub struct Notes {
    events: Publisher<TrialEvent>,
}

impl Notes {
    /// Opens the events publisher on `bus` (before READY).
    pub fn open(bus: &Bus) -> Result<Notes, BusError> {
        Ok(Notes {
            events: bus.events_publisher()?,
        })
    }

    /// Publishes a note (its reason cut to the event's 64 bytes).
    pub fn note(&mut self, reason: &str) {
        let mut event = TrialEvent::new(TrialEventKind::Note, Origin::Ingest, 0, reason);
        if let Err(e) = self.events.publish(&mut event) {
            tracing::warn!(error = %e, reason, "trial event not published");
        }
    }
}

/// Seconds, for messages.
pub(crate) fn secs(ns: u64) -> f64 {
    ns as f64 * 1e-9
}

/// Binds the socket, opens the mocap and events publishers on `bus`, calls `on_ready` with the
/// bound address, then ingests until `shutdown` is set; returns the counters.
pub fn run(
    config: &IngestConfig,
    bus: &Bus,
    shutdown: &AtomicBool,
    on_ready: impl FnOnce(SocketAddr),
) -> Result<Summary<IngestStats>, RunError> {
    let addr = SocketAddr::new(config.bind, config.port);
    let socket = UdpSocket::bind(addr).map_err(|source| RunError::Bind { addr, source })?;
    socket
        .set_read_timeout(Some(RECEIVE_TIMEOUT))
        .map_err(|source| RunError::Socket {
            what: "set_read_timeout",
            source,
        })?;
    let local = socket.local_addr().map_err(|source| RunError::Socket {
        what: "local_addr",
        source,
    })?;
    if let Some(bytes) = config.rcvbuf_bytes {
        let report = set_receive_buffer(socket.as_fd(), bytes);
        if report.how == RcvbufHow::Refused || report.granted < bytes {
            tracing::warn!("UDP socket: {report}");
        } else {
            tracing::info!("UDP socket: {report}");
        }
    }
    let mut publisher = bus.mocap_publisher()?;
    let mut notes = Notes::open(bus)?;
    let mut ingest = Ingest::new(config);
    let mut buf = vec![0u8; ingest.receive_len()];
    // Used only when the bus lends no sample (never in a healthy run): the datagram is then
    // still parsed and counted, its frame not published.
    let mut unsent = Box::new(MocapFrame::EMPTY);
    let stats_interval = config.stats_interval()?;
    let mut next_stats = Instant::now() + stats_interval;
    let mut warned = Warned::default();
    let mut consecutive_errors = 0u32;
    tracing::info!(
        %local,
        source = ?config.source,
        buffer_size = config.buffer_size,
        bodies = ?config.bodies,
        "ingest ready"
    );
    let source = match config.source {
        Some(ip) => ip.to_string(),
        None => "any address".to_owned(),
    };
    let mut silence = Silence::new(
        config.bodies.len(),
        REPORT_AFTER.as_nanos() as u64,
        monotonic_ns(),
    );
    on_ready(local);

    while !shutdown.load(Ordering::SeqCst) {
        match socket.recv_from(&mut buf) {
            Ok((len, from)) => {
                consecutive_errors = 0;
                let receive_time_ns = monotonic_ns();
                let (handled, sent) = ingest_datagram(
                    &mut ingest,
                    &mut publisher,
                    &buf[..len],
                    from,
                    receive_time_ns,
                    &mut unsent,
                );
                if handled == Handled::Publish {
                    let mut say = |r| report_silence(r, config, &source, &ingest, &mut notes);
                    if let Some(r) = silence.stream_seen(receive_time_ns) {
                        say(r);
                    }
                    let seen = ingest.seen();
                    for body in (0..config.bodies.len()).filter(|i| seen & (1 << i) != 0) {
                        if let Some(r) = silence.body_seen(body, receive_time_ns) {
                            say(r);
                        }
                    }
                }
                on_handled(handled, sent, from, &mut ingest, &mut warned);
            }
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock
                        | io::ErrorKind::TimedOut
                        | io::ErrorKind::Interrupted
                ) => {}
            Err(source) => {
                ingest.note_receive_error();
                consecutive_errors += 1;
                tracing::warn!(error = %source, "UDP receive failed");
                if consecutive_errors >= MAX_CONSECUTIVE_RECEIVE_ERRORS {
                    return Err(RunError::Receive {
                        count: consecutive_errors,
                        source,
                    });
                }
            }
        }
        silence.poll(monotonic_ns(), |r| {
            report_silence(r, config, &source, &ingest, &mut notes)
        });
        if !stats_interval.is_zero() && Instant::now() >= next_stats {
            tracing::debug!(stats = %ingest.stats(), "ingest counters");
            next_stats += stats_interval;
        }
    }
    // The kernel's own count of datagrams it dropped on this socket (receive buffer full).
    match socket_drops(socket.as_fd()) {
        Ok(drops) => ingest.note_socket_drops(drops),
        Err(e) => tracing::warn!(error = %e, "cannot read the socket's drop count"),
    }
    Ok(Summary {
        stats: *ingest.stats(),
        bad_poses: ingest
            .bad_poses_by_body()
            .map(|(name, n)| (name.to_owned(), n))
            .collect(),
    })
}

/// Logs a silence report of the UDP stream and publishes it as a trial event.
fn report_silence(
    report: Report,
    config: &IngestConfig,
    source: &str,
    ingest: &Ingest,
    notes: &mut Notes,
) {
    let port = config.port;
    let body_name = |i: usize| config.bodies.get(i).map_or("?", String::as_str);
    match report {
        Report::StreamSilent { for_ns } => {
            tracing::warn!(
                bind = %config.bind,
                port,
                source,
                rejected_from_other_addresses = ingest.stats().rejected_source,
                "no Vicon datagram for {:.1} s on UDP port {port} from {source}: is Tracker \
                 streaming to this host and port (and is `source` its address)?",
                secs(for_ns)
            );
            notes.note(&format!(
                "no datagram for {} s on UDP {port} from {source}",
                REPORT_AFTER.as_secs_f64()
            ));
        }
        Report::StreamBack { after_ns } => {
            tracing::info!(
                port,
                source,
                "Vicon datagrams again after {:.1} s",
                secs(after_ns)
            );
            notes.note(&format!(
                "datagrams again on UDP {port} after {:.1} s",
                secs(after_ns)
            ));
        }
        Report::BodySilent { body, for_ns } => {
            let sent: Vec<&str> = ingest
                .last_datagram()
                .objects()
                .iter()
                .map(|o| o.name())
                .collect();
            tracing::warn!(
                body = body_name(body),
                tracker_sends = ?sent,
                "body {:?} not in the Vicon stream for {:.1} s (flagged not tracked): is the \
                 subject's name in Tracker spelled as in `bodies`, and is it in view?",
                body_name(body),
                secs(for_ns)
            );
            notes.note(&format!(
                "body {:?} not seen for {} s",
                body_name(body),
                REPORT_AFTER.as_secs_f64()
            ));
        }
        Report::BodyBack { body, after_ns } => {
            tracing::info!(
                body = body_name(body),
                "body seen again after {:.1} s",
                secs(after_ns)
            );
            notes.note(&format!(
                "body {:?} seen again after {:.1} s",
                body_name(body),
                secs(after_ns)
            ));
        }
    }
}

/// What became of a frame [`ingest_datagram`] sent.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Sent {
    /// The frame's seq on the bus.
    pub seq: u64,
    /// Where the frame was written: the loaned sample in shared memory that ingest's parser
    /// filled and subscribers read in place (the zero-copy check compares it with what the
    /// loop reads).
    pub written_at: *const MocapFrame,
}

/// One datagram through ingest's zero-copy path: a sample is loaned from the bus, the datagram
/// is parsed and assembled straight into it ([`Ingest::handle`]), and it is sent when it makes
/// a frame ([`onav_bus::ipc::Loan::send`] sets seq and the publish stamp), else handed back
/// unsent. Returns what the datagram was and, for a frame, the send's outcome: `None` when
/// nothing was sent (a drop), `Some(Err)` when the bus lent no sample (the datagram is then
/// handled into `unsent`, counted, not published) or refused the send.
pub fn ingest_datagram<S: Service>(
    ingest: &mut Ingest,
    publisher: &mut Publisher<MocapFrame, S>,
    bytes: &[u8],
    from: SocketAddr,
    receive_time_ns: u64,
    unsent: &mut MocapFrame,
) -> (Handled, Option<Result<Sent, BusError>>) {
    match publisher.loan() {
        Ok(mut loan) => {
            let handled = ingest.handle(bytes, from, receive_time_ns, &mut loan);
            if handled != Handled::Publish {
                return (handled, None);
            }
            let written_at: *const MocapFrame = &*loan;
            let sent = loan.send().map(|seq| Sent { seq, written_at });
            (handled, Some(sent))
        }
        Err(e) => {
            let handled = ingest.handle(bytes, from, receive_time_ns, unsent);
            let sent = (handled == Handled::Publish).then_some(Err(e));
            (handled, sent)
        }
    }
}

/// Counts a sent frame or reports a drop (warning once per kind, then debug).
fn on_handled(
    handled: Handled,
    sent: Option<Result<Sent, BusError>>,
    from: SocketAddr,
    ingest: &mut Ingest,
    warned: &mut Warned,
) {
    fn report(warned_before: &mut bool, text: core::fmt::Arguments<'_>) {
        if *warned_before {
            tracing::debug!("{text}");
        } else {
            *warned_before = true;
            tracing::warn!("{text} (further ones at debug level)");
        }
    }
    match handled {
        Handled::Publish => {
            for (id, body, fault) in ingest.faults() {
                let bit = 1u64 << id.min(63);
                let mut warned_before = warned.bad_pose & bit != 0;
                report(
                    &mut warned_before,
                    format_args!(
                        "body {body:?}: unusable pose ({fault}): flagged not tracked, the rest \
                         of the frame kept"
                    ),
                );
                warned.bad_pose |= bit;
            }
            match sent {
                Some(Ok(_)) => ingest.note_published(),
                Some(Err(e)) => {
                    ingest.note_publish_error();
                    report(&mut warned.publish, format_args!("publish failed: {e}"));
                }
                None => {}
            }
        }
        Handled::RejectedSource(ip) => report(
            &mut warned.rejected,
            format_args!("datagram from {ip} dropped: not the configured source"),
        ),
        Handled::Oversize(len) => report(
            &mut warned.malformed,
            format_args!("malformed datagram from {from} dropped: {len} bytes exceed buffer_size"),
        ),
        Handled::Malformed(e) => report(
            &mut warned.malformed,
            format_args!("malformed datagram from {from} dropped: {e}"),
        ),
        Handled::Repeated(n) => report(
            &mut warned.order,
            format_args!("frame {n} dropped: repeated"),
        ),
        Handled::Reordered(n) => report(
            &mut warned.order,
            format_args!("frame {n} dropped: behind the last frame"),
        ),
    }
}
