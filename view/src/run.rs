//! The `onav-view` process: every bus service read like the logger reads it, encoded by the
//! logger's own channel table and encoders ([`onav_logger::schema::encode_channels`]), and
//! served live to Foxglove over its WebSocket protocol by the Foxglove SDK's server, behind the
//! per-client queues of [`crate::relay`].
//!
//! One thread drains the bus: it sleeps on a WaitSet with every subscriber's event attached,
//! takes every pending sample, and hands each channel's CDR bytes to the SDK's channel
//! (`RawChannel::log_with_meta`, which never blocks: it try-sends into bounded per-client
//! queues). It never waits on a client. A rate-capped topic (`[view.rate_hz]`) passes at most
//! one message per 1/cap seconds of publish stamps; the rest are counted as capped. The log
//! time of every message is the one the trial file gives it (its publish stamp,
//! [`sample_stamp_ns`], in Unix time by an offset the viewer measures once at start, as the
//! logger does per trial: `onav_rt::clock::WallClock`), so the header stamps of `/tf` and the
//! goal agree with the log times live as they do in the file, and a panel behaves the same on
//! both. Nothing is encoded while
//! no client is subscribed.
//!
//! The viewer only reads: its subscribers are the bus's ordinary ones (a full buffer loses its
//! oldest sample, counted as a gap, and the publisher never waits), so neither a slow viewer
//! nor a vanished one can slow the loop or the logger.

use std::net::{IpAddr, SocketAddr};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer};
use onav_bus::clock::WallClock;
use onav_bus::ipc::{waitset, Bus, BusError};
use onav_logger::schema::{
    encode_channels, sample_stamp_ns, Channel, Sample, MESSAGE_ENCODING, SCHEMA_ENCODING,
};
use onav_logger::subscribe::PayloadSubscribers;

use crate::config::ViewTable;
use crate::relay::{ClientReport, Relay};

/// Channels of the trial file (and of the live view).
const CHANNELS: usize = Channel::ALL.len();
/// How long the clients' queues may take to drain to them at the stop.
const STOP_GRACE: Duration = Duration::from_secs(1);

/// What the viewer process does.
#[derive(Clone, Debug)]
pub struct ViewConfig {
    /// The `[view]` table.
    pub table: ViewTable,
    /// The iceoryx2 prefix (None: `ONAV_IOX_PREFIX`, else the default).
    pub prefix: Option<String>,
    /// Longest sleep of the drain thread, so a stop request is seen (default 50 ms).
    pub poll: Duration,
}

impl ViewConfig {
    /// The viewer of a `[view]` table.
    pub fn new(table: ViewTable) -> ViewConfig {
        ViewConfig {
            table,
            prefix: None,
            poll: Duration::from_millis(50),
        }
    }
}

/// What the viewer reports while running.
#[derive(Debug)]
pub enum ViewEvent {
    /// Subscribers open, the SDK's server and the relay listening.
    Ready {
        /// Where Foxglove connects (`ws://ADDR`).
        addr: SocketAddr,
    },
    /// A client connected.
    Client {
        /// Its address.
        addr: SocketAddr,
    },
}

/// The viewer could not start or run.
#[derive(Debug, thiserror::Error)]
pub enum ViewError {
    /// The `[view]` table is out of range.
    #[error(transparent)]
    Table(#[from] crate::config::ViewTableError),
    /// The bus failed.
    #[error("bus: {0}")]
    Bus(#[from] BusError),
    /// The SDK's server or a channel could not be made.
    #[error("Foxglove SDK: {0}")]
    Sdk(#[from] foxglove::FoxgloveError),
    /// The viewer's address could not be listened on.
    #[error("cannot listen on {addr}: {source}")]
    Listen {
        /// The address.
        addr: SocketAddr,
        /// The OS error.
        source: std::io::Error,
    },
    /// The WaitSet failed while waiting.
    #[error("waiting on the bus events: {0}")]
    Wait(String),
}

/// Totals of one viewer run, per channel ([`Channel::index`]) and per client.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ViewReport {
    /// Messages handed to the SDK (to every subscribed client).
    pub served: [u64; CHANNELS],
    /// Messages held back by a rate cap.
    pub capped: [u64; CHANNELS],
    /// Samples the viewer's bus subscribers lost (seq gaps: the viewer fell behind the bus).
    pub bus_gaps: [u64; CHANNELS],
    /// Every client: data frames written to it, and dropped from its queue.
    pub clients: Vec<ClientReport>,
}

impl ViewReport {
    /// Lines `VIEW <topic> served=N capped=N bus_gaps=N` and `VIEW client ADDR sent=N
    /// dropped=N`.
    pub fn lines(&self) -> Vec<String> {
        let mut out: Vec<String> = Channel::ALL
            .iter()
            .map(|c| {
                let i = c.index();
                format!(
                    "VIEW {} served={} capped={} bus_gaps={}",
                    c.topic(),
                    self.served[i],
                    self.capped[i],
                    self.bus_gaps[i]
                )
            })
            .collect();
        out.extend(self.clients.iter().map(client_line));
        out
    }
}

/// `VIEW client ADDR sent=N dropped=N`.
pub fn client_line(c: &ClientReport) -> String {
    format!(
        "VIEW client {} sent={} dropped={}",
        c.addr, c.sent, c.dropped
    )
}

/// A per-topic rate cap: on average at most one message per `min_gap_ns` of publish stamps
/// (each passing message moves the next allowed stamp one gap on, so a 100 Hz topic capped at
/// 30 Hz passes 30 a second, not every fourth; after a silence it starts afresh, no burst).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RateCap {
    /// The gap between two messages that pass, ns (None: every message passes).
    pub min_gap_ns: Option<u64>,
    /// The earliest stamp the next message may have to pass.
    pub next_ns: u64,
}

impl RateCap {
    /// A cap of `hz` messages per second (None: no cap).
    pub fn new(hz: Option<f64>) -> RateCap {
        RateCap {
            min_gap_ns: hz.map(|hz| (1e9 / hz).round() as u64),
            next_ns: 0,
        }
    }

    /// Whether the message stamped `stamp_ns` passes.
    pub fn pass(&mut self, stamp_ns: u64) -> bool {
        let Some(gap) = self.min_gap_ns else {
            return true;
        };
        if stamp_ns < self.next_ns {
            return false;
        }
        self.next_ns = if stamp_ns - self.next_ns > gap {
            stamp_ns + gap
        } else {
            self.next_ns + gap
        };
        true
    }
}

/// The SDK's channels (None: not served) and what goes out on them.
struct Outlet {
    channels: [Option<Arc<RawChannel>>; CHANNELS],
    caps: [RateCap; CHANNELS],
    tf_frame_id: String,
    ros_channels: bool,
    clock: WallClock,
    buf: Vec<u8>,
    served: [u64; CHANNELS],
    capped: [u64; CHANNELS],
}

impl Outlet {
    fn serve(&mut self, sample: &Sample) {
        if !self.channels.iter().flatten().any(|c| c.has_sinks()) {
            return;
        }
        let stamp = sample_stamp_ns(sample);
        let time = self.clock.to_unix_ns(stamp);
        let meta = PartialMetadata {
            log_time: Some(time),
        };
        let (channels, caps) = (&self.channels, &mut self.caps);
        let (served, capped) = (&mut self.served, &mut self.capped);
        encode_channels(
            sample,
            time,
            &self.tf_frame_id,
            self.ros_channels,
            &mut self.buf,
            |channel, bytes| {
                let i = channel.index();
                let Some(out) = &channels[i] else { return };
                if !caps[i].pass(stamp) {
                    capped[i] += 1;
                    return;
                }
                out.log_with_meta(bytes, meta);
                served[i] += 1;
            },
        );
    }
}

/// Runs the viewer until `stop` is true: opens the bus, starts the SDK's server and the relay,
/// reports [`ViewEvent::Ready`], serves, and returns the totals.
pub fn run<F>(config: &ViewConfig, stop: &AtomicBool, on_event: F) -> Result<ViewReport, ViewError>
where
    F: Fn(ViewEvent) + Send + Sync + 'static,
{
    let table = &config.table;
    table.validate()?;
    let bus = match &config.prefix {
        Some(prefix) => Bus::open_with_prefix("onav-view", prefix)?,
        None => Bus::open("onav-view")?,
    };
    let mut subs = PayloadSubscribers::open(&bus)?;
    let ws = waitset()?;

    // The SDK's server on a loopback port of its own; clients reach it through the relay.
    let context = Context::new();
    let mut channels: [Option<Arc<RawChannel>>; CHANNELS] = Default::default();
    for channel in Channel::ALL {
        if !table.ros_channels && matches!(channel, Channel::Tf | Channel::CmdVel) {
            continue;
        }
        let schema = Schema::new(
            channel.schema_name(),
            SCHEMA_ENCODING,
            channel.schema_text().as_bytes(),
        );
        channels[channel.index()] = Some(
            ChannelBuilder::new(channel.topic())
                .message_encoding(MESSAGE_ENCODING)
                .schema(schema)
                .context(&context)
                .build_raw()?,
        );
    }
    let server = WebSocketServer::new()
        .name("onav")
        .bind("127.0.0.1", 0)
        .message_backlog_size(table.client_queue)
        .context(&context)
        .start_blocking()?;
    let upstream = SocketAddr::from(([127, 0, 0, 1], server.port()));
    let bind_ip: IpAddr = table
        .bind
        .parse()
        .map_err(|_| crate::config::ViewTableError::Key {
            key: "bind".into(),
            reason: format!("{:?} is not an IP address", table.bind),
        })?;
    let bind = SocketAddr::new(bind_ip, table.port);
    let on_event = Arc::new(on_event);
    let relay = {
        let on_event = on_event.clone();
        Relay::start(bind, upstream, table.client_queue, move |addr| {
            on_event(ViewEvent::Client { addr })
        })
        .map_err(|source| ViewError::Listen { addr: bind, source })?
    };

    let mut outlet = Outlet {
        channels,
        caps: table.caps().map(RateCap::new),
        tf_frame_id: table.tf_frame_id.clone(),
        ros_channels: table.ros_channels,
        clock: WallClock::measure(),
        buf: Vec::with_capacity(4096),
        served: [0; CHANNELS],
        capped: [0; CHANNELS],
    };
    on_event(ViewEvent::Ready {
        addr: relay.local_addr(),
    });

    let drained = drain_loop(&ws, &mut subs, &mut outlet, stop, config.poll);
    // The SDK's server closes its side of every relayed connection; each client's queue then
    // drains to its client (bounded), and the relay closes what is left.
    server.stop().wait_blocking();
    let clients = relay.stop(STOP_GRACE);
    drained?;
    Ok(ViewReport {
        served: outlet.served,
        capped: outlet.capped,
        bus_gaps: subs.gaps(),
        clients,
    })
}

/// Wakes on any subscriber's event (or the poll timeout) and serves everything pending, until
/// `stop`; then a last drain.
fn drain_loop(
    ws: &onav_bus::ipc::WaitSet<onav_bus::ipc::IpcService>,
    subs: &mut PayloadSubscribers,
    outlet: &mut Outlet,
    stop: &AtomicBool,
    poll: Duration,
) -> Result<(), ViewError> {
    while !stop.load(Ordering::Relaxed) {
        subs.wait(ws, poll).map_err(|e| ViewError::Wait(e.0))?;
        subs.drain(|sample| outlet.serve(&sample))?;
    }
    subs.drain(|sample| outlet.serve(&sample))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_capped_topic_passes_one_message_per_period_of_publish_stamps() {
        // 100 Hz published, capped at 30 Hz: one in every 33.3 ms passes.
        let mut cap = RateCap::new(Some(30.0));
        let passed = (0..1000u64)
            .filter(|k| cap.pass(1_000_000_000 + k * 10_000_000))
            .count();
        // 30 a second over the 10 s.
        assert!((299..=301).contains(&passed), "{passed}");
        let mut free = RateCap::new(None);
        assert!((0..1000u64).all(|k| free.pass(k)));
    }
}
