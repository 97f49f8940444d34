//! The frame-triggered bench (`onav-replay bench --mode frame-triggered`): frame publish to
//! command publish of a real `onav-loop` in frame-triggered mode, beside a bare iceoryx2
//! publisher and listener doing one wake-up with the same real-time settings, in one run.
//!
//! **Which frames.** The bench publishes the trial's frames on `onav/mocap/frames` itself,
//! through ingest's own bus path ([`Publisher::loan`], the frame written into the loaned
//! sample, [`onav_bus::ipc::Loan::send`], which stamps `publish_time_ns` and notifies), rather
//! than running `onav-ingest` fed Vicon datagrams: the figure starts at the frame's publish
//! stamp, so what ingest does before it (the socket read, the parse) is not in it, and a third
//! busy process (ingest and its UDP sender) on this 2-core machine would only add noise to both
//! sides. The frames go out at `--rate-hz` on absolute deadlines from a thread pinned off the
//! loop's CPU, each stamped received now (so the loop's watchdog takes them as fresh).
//!
//! **The bare side.** A thread with the same [`RtSettings`] (FIFO priority, CPU, mlockall)
//! sleeps on an iceoryx2 listener; the player sends a frame (loan, write in place, stamp, send,
//! notify) on a bare service of the same QoS; the thread wakes, takes the newest sample in
//! place, and sends a small reply (a [`DriveCommand`], as the loop does), recording reply stamp
//! minus frame stamp. That is the floor the loop's tick sits on: one wake-up, one receive, one
//! publish.
//!
//! **Windows.** The loop and the bare side take turns in `--window-s` windows over `--windows`
//! rounds (at least one), alternating which goes first; the loop is stopped (SIGSTOP) during
//! the bare windows so nothing else runs on its CPU. Reported: both sides' p50, p99, p99.9 and
//! max over all windows, their ratios, and the per-round ratios with their interval.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Duration;

use hdrhistogram::Histogram;
use iceoryx2::config::Config;
use iceoryx2::prelude::*;
use onav_bus::ipc::{IpcService, Payload, Publisher};
use onav_bus::prefix::OwnedPrefix;
use onav_bus::{monotonic_ns, Bus, DriveCommand, DriveMode, MocapFrame, TickTiming};
use onav_rt::sched::{apply_rt_settings, sleep_until_ns, RtSettings};
use serde::Serialize;

use crate::loop_config::{loop_config_of, LoopConfigError};
use crate::play::ns_histogram;
use crate::source::McapFrames;
use crate::stats::{hgrm, ratio, Summary};
use onav_logger::TrialHead;

use super::machine::{Interval, Machine};
use super::measure::{player_cpu_for, warm_up, Collector};
use super::options::{bench_loop_table, BenchOptions};
use super::processes::start_loop;
use super::report::{write, Settings};
use super::BenchError;

/// Most frames of the trial the player cycles through.
const MAX_FRAMES: usize = 10_000;
/// How long the bare listener sleeps before looking at its stop flag.
const BARE_WAIT: Duration = Duration::from_millis(200);

/// One round: each side's latency in its window.
#[derive(Clone, Debug, Serialize)]
pub struct FrameRound {
    /// The round (0-based).
    pub round: usize,
    /// Which side went first.
    pub first: &'static str,
    /// The loop: frame publish to command publish.
    pub loop_latency: Summary,
    /// The bare wake-up: frame publish to reply publish.
    pub bare_latency: Summary,
    /// Loop p50 / bare p50.
    pub ratio_p50: Option<f64>,
    /// Loop p99 / bare p99.
    pub ratio_p99: Option<f64>,
}

/// `DIR/frame-triggered.json`.
#[derive(Clone, Debug, Serialize)]
pub struct FrameReport {
    /// The trial whose frames were published.
    pub trial: String,
    /// Where the frames came from (see the module doc).
    pub source: &'static str,
    /// Frames per second published.
    pub rate_hz: f64,
    /// Window length, s.
    pub window_s: f64,
    /// The loop: frame publish (`MocapFrame.publish_time_ns`) to command publish
    /// (`TickTiming.publish_ns`), every frame the loop ticked on, all windows.
    pub loop_latency: Summary,
    /// The bare wake-up: frame publish to reply publish, all windows.
    pub bare_latency: Summary,
    /// Loop p50 / bare p50, all windows.
    pub ratio_p50: Option<f64>,
    /// Loop p99 / bare p99.
    pub ratio_p99: Option<f64>,
    /// Loop p99.9 / bare p99.9.
    pub ratio_p999: Option<f64>,
    /// Loop max / bare max.
    pub ratio_max: Option<f64>,
    /// The per-round p50 ratio across rounds.
    pub ratio_p50_rounds: Option<Interval>,
    /// The per-round p99 ratio across rounds.
    pub ratio_p99_rounds: Option<Interval>,
    /// Frames published to the loop in its windows.
    pub loop_frames: u64,
    /// Of those, frames the loop did not tick on (a newer one had come before it woke).
    pub loop_frames_skipped: u64,
    /// Frames the loop's subscriber lost (its `input_gaps`, over the run).
    pub loop_input_gaps: u64,
    /// Frames published to the bare listener, and those it did not wake on.
    pub bare_frames: u64,
    /// Of those, the ones the bare listener did not reply to.
    pub bare_frames_skipped: u64,
    /// The loop's real-time settings as it reported them.
    pub settings: Option<Settings>,
    /// The bare listener's.
    pub bare_settings: Settings,
    /// The CPU the player ran on.
    pub player_cpu: Option<usize>,
    /// Every round.
    pub rounds: Vec<FrameRound>,
    /// The machine.
    pub machine: Machine,
}

/// The report and its two histograms (`loop_latency`, `bare_latency`).
pub struct FrameRun {
    /// The report.
    pub report: FrameReport,
    /// Histograms by name.
    pub histograms: Vec<(&'static str, Histogram<u64>)>,
}

fn bare_err(what: &str, e: impl std::fmt::Debug) -> BenchError {
    BenchError::Baseline(format!("bare iceoryx2 {what}: {e:?}"))
}

fn bare_node(prefix: &str, name: &str) -> Result<Node<IpcService>, BenchError> {
    // The configuration onav_bus builds: defaults, the prefix, dead-node cleanup.
    let mut config = Config::default();
    config.global.prefix = FileName::new(prefix.as_bytes()).map_err(|e| bare_err("prefix", e))?;
    config.global.node.cleanup_dead_nodes_on_creation = true;
    config.global.node.cleanup_dead_nodes_on_destruction = true;
    config.global.service.cleanup_dead_nodes_on_open = true;
    NodeBuilder::new()
        .name(&NodeName::new(name).map_err(|e| bare_err("node name", e))?)
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<IpcService>()
        .map_err(|e| bare_err("node", e))
}

type PubSub<T> = iceoryx2::service::port_factory::publish_subscribe::PortFactory<IpcService, T, ()>;
type Event = iceoryx2::service::port_factory::event::PortFactory<IpcService>;

/// The bare services, with the QoS onav_bus gives the same payloads.
fn bare_services(
    node: &Node<IpcService>,
) -> Result<(PubSub<MocapFrame>, Event, PubSub<DriveCommand>), BenchError> {
    fn pubsub<T: Payload>(node: &Node<IpcService>, name: &str) -> Result<PubSub<T>, BenchError> {
        let qos = T::QOS;
        node.service_builder(&ServiceName::new(name).map_err(|e| bare_err("name", e))?)
            .publish_subscribe::<T>()
            .enable_safe_overflow(true)
            .subscriber_max_buffer_size(qos.buffer)
            .subscriber_max_borrowed_samples(2)
            .history_size(qos.history)
            .max_publishers(qos.max_publishers)
            .max_subscribers(qos.max_subscribers)
            .max_nodes(qos.max_nodes)
            .open_or_create()
            .map_err(|e| bare_err("service", e))
    }
    let qos = MocapFrame::QOS;
    let event = node
        .service_builder(&ServiceName::new("bare/frames/event").map_err(|e| bare_err("name", e))?)
        .event()
        .max_notifiers(qos.max_publishers)
        .max_listeners(qos.max_subscribers)
        .max_nodes(qos.max_nodes)
        .open_or_create()
        .map_err(|e| bare_err("event service", e))?;
    Ok((
        pubsub::<MocapFrame>(node, "bare/frames")?,
        event,
        pubsub::<DriveCommand>(node, "bare/cmd")?,
    ))
}

/// The bare listener thread's body: one wake-up per frame, reply, record; until `stop`.
fn bare_listener(
    prefix: &str,
    rt: &RtSettings,
    stop: &AtomicBool,
    ready: mpsc::Sender<Result<onav_rt::sched::RtReport, BenchError>>,
    latencies: mpsc::Sender<(u64, u64)>,
) {
    let report = apply_rt_settings(rt);
    let opened = (|| {
        let node = bare_node(prefix, "bare-listener")?;
        let (frames, event, cmd) = bare_services(&node)?;
        let subscriber = frames
            .subscriber_builder()
            .buffer_size(MocapFrame::QOS.buffer)
            .create()
            .map_err(|e| bare_err("subscriber", e))?;
        let listener = event
            .listener_builder()
            .create()
            .map_err(|e| bare_err("listener", e))?;
        let reply = cmd
            .publisher_builder()
            .create()
            .map_err(|e| bare_err("publisher", e))?;
        Ok((node, subscriber, listener, reply))
    })();
    let (_node, subscriber, listener, reply) = match opened {
        Ok(ports) => {
            let _ = ready.send(Ok(report));
            ports
        }
        Err(e) => {
            let _ = ready.send(Err(e));
            return;
        }
    };
    let mut command = DriveCommand::zero(DriveMode::Run);
    while !stop.load(Ordering::Relaxed) {
        if listener.timed_wait(|_| {}, BARE_WAIT).is_err() {
            continue;
        }
        // The newest frame, read in place (the loop's `latest_ref`).
        let mut newest = None;
        while let Ok(Some(sample)) = subscriber.receive() {
            newest = Some(sample);
        }
        let Some(sample) = newest else { continue };
        let frame_ns = sample.payload().publish_time_ns;
        drop(sample);
        command.stamp_ns = monotonic_ns();
        if reply.send_copy(command).is_ok() {
            let _ = latencies.send((frame_ns, command.stamp_ns.saturating_sub(frame_ns)));
        }
    }
}

/// One window of frames at `period_ns` through `send`, draining after each; returns the first
/// and last publish stamps and the count.
fn window(
    frames: &[MocapFrame],
    next: &mut usize,
    count: u64,
    period_ns: u64,
    stop: &AtomicBool,
    mut send: impl FnMut(&MocapFrame) -> Result<(), BenchError>,
) -> Result<(u64, u64, u64), BenchError> {
    let from = monotonic_ns();
    let mut deadline = from;
    let mut sent = 0;
    while sent < count && !stop.load(Ordering::Relaxed) {
        deadline += period_ns;
        sleep_until_ns(deadline);
        send(&frames[*next % frames.len()])?;
        *next += 1;
        sent += 1;
    }
    Ok((from, monotonic_ns(), sent))
}

/// Runs the frame-triggered bench (see the module doc).
pub fn run_frame_triggered(
    options: &BenchOptions,
    stop: &AtomicBool,
) -> Result<FrameRun, BenchError> {
    std::fs::create_dir_all(&options.out).map_err(|error| BenchError::Write {
        path: options.out.clone(),
        error,
    })?;
    let mut options = options.clone();
    options.frame_triggered = true;
    let options = &options;
    let head = TrialHead::read(&options.trial).map_err(LoopConfigError::from)?;
    let table = bench_loop_table(&head, options)?;
    let config = loop_config_of(&table).map_err(|e| BenchError::Config(e.to_string()))?;
    let period_ns = (1e9 / options.rate_hz).round() as u64;
    let rt = options.rt();
    let machine = Machine::read();
    let frames: Vec<MocapFrame> = McapFrames::open(&options.trial)
        .map_err(|e| BenchError::Play(e.to_string()))?
        .take(MAX_FRAMES)
        .map(|f| f.frame)
        .collect();
    if frames.is_empty() {
        return Err(BenchError::Play("the trial holds no mocap frame".into()));
    }

    let own_prefix = format!("onavbench{}_", std::process::id());
    let bare_prefix = format!("onavbenchbare{}_", std::process::id());
    let _own_files = OwnedPrefix::new(own_prefix.clone());
    let _bare_files = OwnedPrefix::new(bare_prefix.clone());
    let mut process = start_loop(options, &table, &own_prefix)?;
    let bus = Bus::open_with_prefix("onav-replay-bench", &own_prefix)?;
    let mut publisher: Publisher<MocapFrame> = bus.mocap_publisher()?;
    let mut collector = Collector::open(&bus)?;
    warm_up(
        options,
        &mut publisher,
        &mut collector,
        config.period_ns(),
        &own_prefix,
    )?;
    collector.ticks.clear();

    let bare_stop = AtomicBool::new(false);
    let (ready_tx, ready_rx) = mpsc::channel();
    let (lat_tx, lat_rx) = mpsc::channel::<(u64, u64)>();
    let result = std::thread::scope(|scope| {
        let bare_stop = &bare_stop;
        let rt_bare = rt.clone();
        let prefix = bare_prefix.clone();
        scope.spawn(move || bare_listener(&prefix, &rt_bare, bare_stop, ready_tx, lat_tx));
        let outcome = (|| {
            let bare_report = ready_rx
                .recv()
                .map_err(|_| BenchError::Baseline("the bare listener did not start".into()))??;
            let node = bare_node(&bare_prefix, "bare-player")?;
            let (bare_frames, event, cmd) = bare_services(&node)?;
            let bare_pub = bare_frames
                .publisher_builder()
                .create()
                .map_err(|e| bare_err("publisher", e))?;
            let notifier = event
                .notifier_builder()
                .create()
                .map_err(|e| bare_err("notifier", e))?;
            // The replies' subscriber, so they are delivered (as the loop's commands are).
            let replies = cmd
                .subscriber_builder()
                .create()
                .map_err(|e| bare_err("subscriber", e))?;
            let player = apply_rt_settings(&RtSettings {
                cpu: options.cpu.and_then(player_cpu_for),
                ..RtSettings::default()
            });
            let player_cpu = options
                .cpu
                .and_then(player_cpu_for)
                .filter(|_| player.affinity.applied());
            let mut next = 0usize;
            let count = ((options.window_s * options.rate_hz).round() as u64).max(10);
            let mut send_bare = |frame: &MocapFrame| -> Result<(), BenchError> {
                let mut sample = bare_pub
                    .loan_uninit()
                    .map_err(|e| bare_err("loan", e))?
                    .write_payload(*frame);
                let payload = sample.payload_mut();
                payload.receive_time_ns = monotonic_ns();
                payload.publish_time_ns = monotonic_ns();
                sample.send().map_err(|e| bare_err("send", e))?;
                notifier.notify().map_err(|e| bare_err("notify", e))?;
                while let Ok(Some(_)) = replies.receive() {}
                Ok(())
            };
            // Warm-up of the bare side: connections are made on first use.
            window(&frames, &mut next, 20, period_ns, stop, &mut send_bare)?;
            std::thread::sleep(Duration::from_millis(50));
            while lat_rx.try_recv().is_ok() {}

            let mut loop_hist = ns_histogram();
            let mut bare_hist = ns_histogram();
            let mut rounds = Vec::new();
            let (mut loop_frames, mut loop_ticked, mut bare_frames_n, mut bare_woke) =
                (0u64, 0u64, 0u64, 0u64);
            for round in 0..options.windows.max(1) {
                if stop.load(Ordering::Relaxed) {
                    break;
                }
                let loop_first = round % 2 == 0;
                let mut round_loop = ns_histogram();
                let mut round_bare = ns_histogram();
                for side_loop in [loop_first, !loop_first] {
                    if side_loop {
                        process
                            .signal(libc::SIGCONT)
                            .map_err(|e| BenchError::Loop(e.to_string()))?;
                        std::thread::sleep(Duration::from_millis(20));
                        collector.drain()?;
                        collector.ticks.clear();
                        let (from, to, sent) =
                            window(&frames, &mut next, count, period_ns, stop, |frame| {
                                let mut loan = publisher.loan()?;
                                *loan = *frame;
                                loan.receive_time_ns = monotonic_ns();
                                loan.send()?;
                                collector.drain()?;
                                Ok(())
                            })?;
                        std::thread::sleep(Duration::from_nanos(period_ns * 5));
                        collector.drain()?;
                        loop_frames += sent;
                        let mut last_input = 0;
                        for t in &collector.ticks {
                            let used = t.input_published_ns;
                            if used >= from && used <= to && used != last_input {
                                let _ = round_loop.record(t.publish_ns.saturating_sub(used).max(1));
                                loop_ticked += 1;
                            }
                            last_input = used;
                        }
                        process
                            .signal(libc::SIGSTOP)
                            .map_err(|e| BenchError::Loop(e.to_string()))?;
                    } else {
                        let (from, to, sent) =
                            window(&frames, &mut next, count, period_ns, stop, &mut send_bare)?;
                        std::thread::sleep(Duration::from_nanos(period_ns * 5));
                        bare_frames_n += sent;
                        while let Ok((frame_ns, latency)) = lat_rx.try_recv() {
                            if frame_ns >= from && frame_ns <= to {
                                let _ = round_bare.record(latency.max(1));
                                bare_woke += 1;
                            }
                        }
                    }
                }
                let (l, b) = (Summary::of(&round_loop), Summary::of(&round_bare));
                rounds.push(FrameRound {
                    round,
                    first: if loop_first { "loop" } else { "bare" },
                    loop_latency: l,
                    bare_latency: b,
                    ratio_p50: ratio(l.p50, b.p50),
                    ratio_p99: ratio(l.p99, b.p99),
                });
                let _ = loop_hist.add(&round_loop);
                let _ = bare_hist.add(&round_bare);
            }
            let _ = process.signal(libc::SIGCONT);
            let input_gaps = collector
                .ticks
                .last()
                .map_or(0, |t: &TickTiming| t.input_gaps);
            Ok::<_, BenchError>((
                bare_report,
                player_cpu,
                loop_hist,
                bare_hist,
                rounds,
                (
                    loop_frames,
                    loop_ticked,
                    bare_frames_n,
                    bare_woke,
                    input_gaps,
                ),
            ))
        })();
        bare_stop.store(true, Ordering::Relaxed);
        outcome
    });
    let _ = process.signal(libc::SIGCONT);
    let rt_line = process.rt_line.clone();
    process.stop(options.timeout);
    let (bare_report, player_cpu, loop_hist, bare_hist, rounds, counts) = result?;
    let (loop_frames, loop_ticked, bare_frames, bare_woke, input_gaps) = counts;
    let (l, b) = (Summary::of(&loop_hist), Summary::of(&bare_hist));
    let report = FrameReport {
        trial: options.trial.display().to_string(),
        source: "the bench publishing the trial's frames through ingest's bus path \
                 (Publisher::loan, Loan::send)",
        rate_hz: options.rate_hz,
        window_s: options.window_s,
        loop_latency: l,
        bare_latency: b,
        ratio_p50: ratio(l.p50, b.p50),
        ratio_p99: ratio(l.p99, b.p99),
        ratio_p999: ratio(l.p999, b.p999),
        ratio_max: ratio(l.max, b.max),
        ratio_p50_rounds: Interval::of(rounds.iter().map(|r| r.ratio_p50)),
        ratio_p99_rounds: Interval::of(rounds.iter().map(|r| r.ratio_p99)),
        loop_frames,
        loop_frames_skipped: loop_frames.saturating_sub(loop_ticked),
        loop_input_gaps: input_gaps,
        bare_frames,
        bare_frames_skipped: bare_frames.saturating_sub(bare_woke),
        settings: rt_line.map(|line| Settings::parse(&line, &rt)),
        bare_settings: Settings::of(&bare_report),
        player_cpu,
        rounds,
        machine,
    };
    Ok(FrameRun {
        report,
        histograms: vec![("loop_latency", loop_hist), ("bare_latency", bare_hist)],
    })
}

/// Writes `frame-triggered.json` and one `.hgrm` per side into `dir`.
pub fn write_frame_outputs(run: &FrameRun, dir: &Path) -> Result<(), BenchError> {
    let json = serde_json::to_vec_pretty(&run.report).map_err(|e| BenchError::Write {
        path: dir.join("frame-triggered.json"),
        error: std::io::Error::other(e),
    })?;
    write(&dir.join("frame-triggered.json"), &json)?;
    for (name, h) in &run.histograms {
        write(&dir.join(format!("{name}.hgrm")), hgrm(h).as_bytes())?;
    }
    Ok(())
}

/// The stdout table of the frame-triggered bench, microseconds.
pub fn frame_table(r: &FrameReport) -> String {
    let us = |ns: u64| format!("{:.1}", ns as f64 / 1000.0);
    let row = |name: &str, s: &Summary| {
        format!(
            "| {name} | {} | {} | {} | {} | {} | {} |\n",
            s.count,
            us(s.min),
            us(s.p50),
            us(s.p99),
            us(s.p999),
            us(s.max)
        )
    };
    let f = |v: Option<f64>| v.map_or("n/a".to_owned(), |x| format!("{x:.2}"));
    let iv = |i: &Option<Interval>| i.as_ref().map_or("n/a".to_owned(), ToString::to_string);
    let mut out = String::from(
        "| frame publish -> (us) | count | min | p50 | p99 | p99.9 | max |\n|---|---:|---:|---:|---:|---:|---:|\n",
    );
    out += &row("loop command publish", &r.loop_latency);
    out += &row("bare wake-up reply", &r.bare_latency);
    out += &format!(
        "\nloop/bare: p50 {} p99 {} p99.9 {} max {}; per round p50 {}, p99 {}\n",
        f(r.ratio_p50),
        f(r.ratio_p99),
        f(r.ratio_p999),
        f(r.ratio_max),
        iv(&r.ratio_p50_rounds),
        iv(&r.ratio_p99_rounds)
    );
    out += &format!(
        "frames: loop {} ({} not ticked on, input gaps {}), bare {} ({} not woken on)\n",
        r.loop_frames,
        r.loop_frames_skipped,
        r.loop_input_gaps,
        r.bare_frames,
        r.bare_frames_skipped
    );
    if let Some(s) = &r.settings {
        out += &format!("loop {}\n", s.line);
    }
    out += &format!("bare {}\n{}\n", r.bare_settings.line, r.machine);
    out
}
