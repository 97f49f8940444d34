//! The `onav-logger` process: every bus service recorded, one MCAP file per trial.
//!
//! Two threads joined by a bounded `crossbeam-channel` queue:
//! - the **drain** thread (the caller's) owns the bus: it sleeps on a WaitSet with every
//!   subscriber's event attached (attached anew for each wait, since a WaitSet guard borrows a
//!   subscriber's listener and receiving needs the subscriber mutably), and on each wake takes
//!   every pending sample of every subscriber and `try_send`s it to the queue. It never touches the disk and never waits on
//!   the queue: a full queue is counted as a drop on that channel ([`RunReport::queue_drops`]).
//! - the **write** thread encodes and writes ([`TrialWriter`]), and calls
//!   [`TrialWriter::maybe_flush`] at least every flush interval.
//!
//! Trials: the first file is created at start. A `TrialEvent` of kind Start keeps writing into
//! a file that has not seen a Start yet, or else finishes the current file and opens a new
//! one. A Stop is written, and the file stays open for [`STOP_GRACE`] more (or until the next
//! Start, or the logger's own stop), so what comes after the loop's stop is in it too: the
//! actuator's keep-alives and its final zero (`onav/robot/sent`), the other processes' stop
//! events. Then the file is finished. Between that and the next Start nothing is written
//! (counted in [`RunReport::outside_trial`]). Events stamped before the logger started (a late
//! subscriber's history) are written but change no trial.
//!
//! When `stop` becomes true (SIGINT/SIGTERM in the binary), the drain thread drains once more
//! and closes the queue; the write thread writes what is queued, finishes the current file and
//! ends. A write error (disk full) never stops the drain thread, so the publishers are never
//! affected; the failed file's messages are counted `lost` and reported.

use crate::meta::TrialMeta;
use crate::options::{LoggerTable, WriterOptions};
use crate::schema::{Channel, Sample};
use crate::subscribe::PayloadSubscribers;
use crate::writer::{FinishError, TrialSummary, TrialWriter, WriteError};
use crossbeam_channel::{Receiver, RecvTimeoutError, Sender, TrySendError};
use onav_bus::ipc::{waitset, Bus, BusError};
use onav_bus::TrialEventKind;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::Duration;

pub use crate::options::DEFAULT_QUEUE_CAPACITY;

/// How long a trial's file stays open after its Stop event: time for the actuator, stopped
/// after the loop, to send and publish its final zero (the launcher stops the loop, then the
/// drive, then the logger, which finishes the file at once).
pub const STOP_GRACE: Duration = Duration::from_secs(2);

/// What the logger process does.
#[derive(Clone, Debug)]
pub struct LoggerConfig {
    /// Directory of the trial files.
    pub out_dir: PathBuf,
    /// Trial name, scenario, parameters, config attachment.
    pub meta: TrialMeta,
    /// Chunking, compression, flush interval.
    pub writer: WriterOptions,
    /// Capacity of the drain-to-write queue, samples.
    pub queue_capacity: usize,
    /// The iceoryx2 prefix (None: `ONAV_IOX_PREFIX`, else the default).
    pub prefix: Option<String>,
    /// Longest sleep of the drain thread, so a stop request is seen (default 50 ms).
    pub poll: Duration,
}

impl LoggerConfig {
    /// Defaults for everything but the output directory and the trial.
    pub fn new(out_dir: PathBuf, meta: TrialMeta) -> LoggerConfig {
        LoggerConfig {
            out_dir,
            meta,
            writer: WriterOptions::default(),
            queue_capacity: DEFAULT_QUEUE_CAPACITY,
            prefix: None,
            poll: Duration::from_millis(50),
        }
    }

    /// Writer options and queue capacity from a `[logger]` table.
    pub fn with_table(mut self, table: &LoggerTable) -> LoggerConfig {
        self.writer = table.writer_options();
        self.queue_capacity = table.queue_capacity;
        self
    }
}

/// Something the logger reports while running (the binary prints them). A few per trial, so
/// the summary's counts travel by value.
#[derive(Debug)]
#[allow(clippy::large_enum_variant)]
pub enum LoggerEvent {
    /// Subscribers are open and the first file is created.
    Ready {
        /// The first file.
        path: PathBuf,
    },
    /// A new trial file was opened (after the first).
    Opened {
        /// The file.
        path: PathBuf,
    },
    /// A trial file was finished (footer written).
    Finished(TrialSummary),
    /// A trial file failed (disk full, ...): what was recorded up to the error stays readable.
    Failed(FinishError),
    /// A write error; the file stops growing, later messages are counted lost.
    WriteFailed(WriteError),
    /// A new trial file could not be created; messages until the next Start are not recorded.
    CreateFailed(WriteError),
}

/// The logger could not start or run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The bus (node, subscribers, WaitSet) failed.
    #[error("bus: {0}")]
    Bus(#[from] BusError),
    /// The first trial file could not be created.
    #[error(transparent)]
    Create(WriteError),
    /// The WaitSet failed while waiting.
    #[error("waiting on the bus events: {0}")]
    Wait(String),
    /// The write thread panicked (a bug).
    #[error("the write thread panicked")]
    WriterPanicked,
}

/// Totals of one logger run.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RunReport {
    /// Every trial file, finished or failed, in order.
    pub trials: Vec<TrialSummary>,
    /// Samples the drain thread could not queue (queue full), per channel ([`Channel::index`]).
    pub queue_drops: [u64; Channel::COUNT],
    /// Samples received outside any trial (after a Stop, before the next Start), per channel.
    pub outside_trial: [u64; Channel::COUNT],
    /// Seq gaps the bus subscribers counted (overflow before the logger took them), per channel.
    pub bus_gaps: [u64; Channel::COUNT],
}

/// Runs the logger until `stop` is true: opens the bus and the first file, reports
/// [`LoggerEvent::Ready`], records, finishes the current file, and returns the totals.
/// `on_event` is called from both threads (one at a time).
pub fn run<F>(config: &LoggerConfig, stop: &AtomicBool, on_event: F) -> Result<RunReport, RunError>
where
    F: FnMut(LoggerEvent) + Send,
{
    config
        .writer
        .validate()
        .map_err(|e| RunError::Create(e.into()))?;
    let bus = match &config.prefix {
        Some(prefix) => Bus::open_with_prefix("onav-logger", prefix)?,
        None => Bus::open("onav-logger")?,
    };
    let mut subs = PayloadSubscribers::open(&bus)?;
    let ws = waitset()?;
    let start_ns = onav_bus::monotonic_ns();
    let first = TrialWriter::create(&config.out_dir, &config.meta, &config.writer)
        .map_err(RunError::Create)?;
    let on_event = Mutex::new(on_event);
    let emit = |e: LoggerEvent| {
        if let Ok(mut f) = on_event.lock() {
            f(e)
        }
    };
    let (tx, rx) = crossbeam_channel::bounded::<Sample>(config.queue_capacity.max(1));
    let mut queue_drops = [0u64; Channel::COUNT];

    std::thread::scope(|scope| {
        let first_path = first.path().to_owned();
        let emit = &emit;
        let writer = scope.spawn(move || write_thread(config, first, rx, start_ns, emit));
        emit(LoggerEvent::Ready { path: first_path });

        let drained = drain_loop(&ws, &mut subs, &tx, &mut queue_drops, stop, config.poll);
        drop(tx);
        let written = writer.join().map_err(|_| RunError::WriterPanicked);
        drained?;
        let (trials, outside_trial) = written?;
        Ok(RunReport {
            trials,
            queue_drops,
            outside_trial,
            bus_gaps: subs.gaps(),
        })
    })
}

/// The drain thread's loop: wake on any subscriber's event (or the poll timeout), take
/// everything into the queue (a full queue's losses counted per channel), until `stop`; then a
/// last drain.
fn drain_loop(
    ws: &onav_bus::ipc::WaitSet<onav_bus::ipc::IpcService>,
    subs: &mut PayloadSubscribers,
    tx: &Sender<Sample>,
    queue_drops: &mut [u64; Channel::COUNT],
    stop: &AtomicBool,
    poll: Duration,
) -> Result<(), RunError> {
    let mut queue = |sample: Sample| {
        if let Err(TrySendError::Full(s) | TrySendError::Disconnected(s)) = tx.try_send(sample) {
            queue_drops[s.channel().index()] += 1;
        }
    };
    while !stop.load(Ordering::Relaxed) {
        subs.wait(ws, poll).map_err(|e| RunError::Wait(e.0))?;
        subs.drain(&mut queue)?;
    }
    subs.drain(&mut queue)?;
    Ok(())
}

/// The write thread: trials, files, flushes. Returns every trial's summary and the samples
/// received outside a trial.
fn write_thread(
    config: &LoggerConfig,
    first: TrialWriter,
    rx: Receiver<Sample>,
    start_ns: u64,
    emit: &(dyn Fn(LoggerEvent) + Sync),
) -> (Vec<TrialSummary>, [u64; Channel::COUNT]) {
    let mut trials = Vec::new();
    let mut outside = [0u64; Channel::COUNT];
    let mut current = Some(first);
    let mut started = false;
    let tick = Duration::from_millis(config.writer.flush_ms.clamp(1, 100));

    let finish = |w: TrialWriter, trials: &mut Vec<TrialSummary>| match w.finish() {
        Ok(summary) => {
            trials.push(summary.clone());
            emit(LoggerEvent::Finished(summary));
        }
        Err(e) => {
            trials.push((*e.summary).clone());
            emit(LoggerEvent::Failed(e));
        }
    };
    let write = |w: &mut TrialWriter, s: &Sample| {
        if let Err(e) = w.write_sample(s) {
            emit(LoggerEvent::WriteFailed(e));
        }
    };
    let open = || match TrialWriter::create(&config.out_dir, &config.meta, &config.writer) {
        Ok(w) => {
            emit(LoggerEvent::Opened {
                path: w.path().to_owned(),
            });
            Some(w)
        }
        Err(e) => {
            emit(LoggerEvent::CreateFailed(e));
            None
        }
    };

    // When the current trial's Stop was written (CLOCK_MONOTONIC ns), while its file stays
    // open for the grace.
    let mut stopping: Option<u64> = None;
    let grace_ns = STOP_GRACE.as_nanos() as u64;
    loop {
        match rx.recv_timeout(tick) {
            Ok(sample) => {
                let kind = match &sample {
                    Sample::Event(e) if e.stamp_ns >= start_ns => e.event_kind().ok(),
                    _ => None,
                };
                match kind {
                    Some(TrialEventKind::Start) => {
                        if started || stopping.is_some() {
                            if let Some(w) = current.take() {
                                finish(w, &mut trials);
                            }
                        }
                        stopping = None;
                        if current.is_none() {
                            current = open();
                        }
                        started = true;
                        match current.as_mut() {
                            Some(w) => write(w, &sample),
                            None => outside[sample.channel().index()] += 1,
                        }
                    }
                    Some(TrialEventKind::Stop) => match current.as_mut() {
                        Some(w) => {
                            write(w, &sample);
                            if stopping.is_none() {
                                stopping = Some(onav_bus::monotonic_ns());
                            }
                            started = false;
                        }
                        None => outside[sample.channel().index()] += 1,
                    },
                    _ => match current.as_mut() {
                        Some(w) => write(w, &sample),
                        None => outside[sample.channel().index()] += 1,
                    },
                }
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => break,
        }
        let now = onav_bus::monotonic_ns();
        if stopping.is_some_and(|at| now.saturating_sub(at) >= grace_ns) {
            stopping = None;
            if let Some(w) = current.take() {
                finish(w, &mut trials);
            }
        }
        if let Some(w) = current.as_mut() {
            if let Err(e) = w.maybe_flush(now) {
                emit(LoggerEvent::WriteFailed(e));
            }
        }
    }
    if let Some(w) = current.take() {
        finish(w, &mut trials);
    }
    (trials, outside)
}
