//! The `onav-ingest` process loop: UDP socket in, `onav/mocap/frames` out.
//!
//! One `std::net::UdpSocket` bound to `bind:port` with a read timeout of
//! [`RECEIVE_TIMEOUT`] (so the loop sees a shutdown request within that), one
//! receive buffer of `buffer_size + 1` bytes allocated at start and reused, one
//! [`MocapFrame`] reused; per datagram: CLOCK_MONOTONIC right after the read
//! ([`onav_bus::monotonic_ns`], the frame's `receive_time_ns`), then
//! [`Ingest::handle`], then [`Publisher::publish`] (which sets `seq` and
//! `publish_time_ns`). Nothing on that path allocates or blocks on a slower
//! consumer. The first drop of each kind is a warning, later ones are at debug
//! level; the counters are logged at debug level every `stats_interval_s` and
//! returned at the end.

use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use onav_bus::ipc::{Bus, BusError, Publisher};
use onav_bus::{monotonic_ns, MocapFrame};

use crate::assemble::{Handled, Ingest, IngestStats};
use crate::config::{ConfigError, IngestConfig};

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
}

/// Binds the socket, opens the mocap publisher on `bus`, calls `on_ready` with the bound address,
/// then ingests until `shutdown` is set; returns the counters.
pub fn run(
    config: &IngestConfig,
    bus: &Bus,
    shutdown: &AtomicBool,
    on_ready: impl FnOnce(SocketAddr),
) -> Result<IngestStats, RunError> {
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
    let mut publisher = bus.mocap_publisher()?;
    let mut ingest = Ingest::new(config);
    let mut buf = vec![0u8; ingest.receive_len()];
    let mut frame = MocapFrame::EMPTY;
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
    on_ready(local);

    while !shutdown.load(Ordering::SeqCst) {
        match socket.recv_from(&mut buf) {
            Ok((len, from)) => {
                consecutive_errors = 0;
                let receive_time_ns = monotonic_ns();
                let handled = ingest.handle(&buf[..len], from, receive_time_ns, &mut frame);
                on_handled(
                    handled,
                    from,
                    &mut ingest,
                    &mut publisher,
                    &mut frame,
                    &mut warned,
                );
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
        if !stats_interval.is_zero() && Instant::now() >= next_stats {
            tracing::debug!(stats = %ingest.stats(), "ingest counters");
            next_stats += stats_interval;
        }
    }
    Ok(*ingest.stats())
}

/// Publishes a frame or reports a drop (warning once per kind, then debug).
fn on_handled(
    handled: Handled,
    from: SocketAddr,
    ingest: &mut Ingest,
    publisher: &mut Publisher<MocapFrame>,
    frame: &mut MocapFrame,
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
        Handled::Publish => match publisher.publish(frame) {
            Ok(_) => ingest.note_published(),
            Err(e) => {
                ingest.note_publish_error();
                report(&mut warned.publish, format_args!("publish failed: {e}"));
            }
        },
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
