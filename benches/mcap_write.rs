//! Logger throughput: `onav_logger`'s [`TrialWriter`] against the bare `mcap` 0.26 crate with
//! the same compression (zstd), chunk size (128 KiB) and compression threads (none), measured
//! in the same run (docs/targets.md: the logger at least 0.9x bare).
//!
//! Workloads (one iteration = one bus message):
//! - `loop`: DriveCommand and NavState alternating, as the loop publishes at every tick;
//! - `mocap32`: MocapFrames with 32 tracked bodies.
//!
//! Variants:
//! - `stack`: what the logger's write thread does per message (`logger/src/run.rs`):
//!   [`TrialWriter::write_sample`] (CDR into the writer's reused buffer, seq-gap accounting, the
//!   derived `/cmd_vel` Twist or `/tf` TFMessage) and [`TrialWriter::maybe_flush`] with a
//!   CLOCK_MONOTONIC reading, default [`WriterOptions`];
//! - `bare`: `mcap::Writer::write_to_known_channel` of pre-encoded byte payloads on one
//!   channel: the very records the stack writes for the same messages, byte for byte (same
//!   count, sizes, sequence numbers and times; bare holds the first few chunks' worth and
//!   wraps around), so zstd gets the same work and only the stack's own work differs.
//!
//! Both write into a fresh file in a temporary directory for every criterion sample; the timed
//! part is the messages and one final `flush` (closing the last chunk); the file's creation
//! and footer are not timed. At the end the medians are read back from criterion's
//! `estimates.json`, and messages per second and the ratio stack/bare (throughput) printed per
//! workload. Then a paired phase alternates stack and bare (31 rounds of 50,000 loop messages
//! or 4,000 frames, the order swapping each round, plus the CDR encoding alone) and reports
//! the median of the same-round ratios: on a shared 2-core VM whose load changes between
//! criterion's (sequential) benchmarks, the steadier figure. Both go to
//! `target/criterion/mcap_write_ratio.json`. Figures, not assertions.
//!
//! Run: `cargo bench -p onav --bench mcap_write -- --warm-up-time 1 --measurement-time 5`.

#[path = "support/ratio.rs"]
mod ratio;

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime};

use criterion::{BenchmarkId, Criterion, Throughput};
use onav_bus::{Body, DriveCommand, DriveMode, MocapFrame, NavState, MAX_BODIES};
use onav_logger::options::DEFAULT_CHUNK_SIZE;
use onav_logger::schema::{encode_tf, Logged, Sample, Twist};
use onav_logger::{TrialMeta, TrialWriter, WriterOptions};
use serde_json::json;

/// The group every mcap_write benchmark belongs to (its directory under `target/criterion`).
const GROUP: &str = "mcap_write";
/// Distinct payloads each workload cycles through (positions and values differ among them).
const RING: usize = 64;
/// The fake publish period between consecutive messages, ns (stamps only; nothing sleeps).
const PERIOD_NS: u64 = 10_000;
/// The stamp of message 0, ns (fixed, so both sides write the same bytes).
const BASE_NS: u64 = 1_000_000_000_000;
/// Buffer of the file sink, as `TrialWriter::create_at` uses.
const SINK_BUFFER: usize = 256 * 1024;

/// One MCAP record bare writes: its bytes in [`BareRecords::bytes`], and its header fields.
#[derive(Clone, Copy)]
struct Record {
    start: usize,
    end: usize,
    sequence: u32,
}

/// The records the stack writes for the first messages of a workload, byte for byte, stored
/// back to back (read in order, as a producer's buffer would be).
struct BareRecords {
    bytes: Vec<u8>,
    records: Vec<Record>,
    /// Message `i`'s records are `records[first[i]..first[i + 1]]`.
    first: Vec<usize>,
}

impl BareRecords {
    /// Messages held; bare wraps around after that (more than a chunk holds, so no chunk ever
    /// sees a repeat the stack's would not).
    fn messages(&self) -> usize {
        self.first.len() - 1
    }
}

/// One workload: the payloads the stack cycles through, and bare's copy of what it writes.
struct Workload {
    name: &'static str,
    samples: Vec<Sample>,
    bare: BareRecords,
}

/// A frame of 32 tracked bodies, slightly different for each `j`.
fn frame(j: usize) -> MocapFrame {
    let mut frame = MocapFrame::EMPTY;
    for i in 0..MAX_BODIES {
        let a = (i * 7 + j) as f64 * 0.013;
        let (s, c) = a.sin_cos();
        frame.push(Body::tracked(
            i as u32,
            &format!("body_{i:02}"),
            [3.0 * c + 0.001 * j as f64, 4.0 + 3.0 * s, 0.9],
            [(a * 0.5).cos(), 0.0, 0.0, (a * 0.5).sin()],
        ));
    }
    frame.frame_number = j as u64;
    frame
}

/// A loop-rate command and state, slightly different for each `j`.
fn loop_pair(j: usize) -> (DriveCommand, NavState) {
    let x = j as f64 * 0.01;
    let mut cmd = DriveCommand::zero(DriveMode::Run);
    cmd.tick = j as u64;
    cmd.v = 0.5 + 0.001 * x;
    cmd.omega = -0.1 * x.sin();
    cmd.input_frame_number = j as u64;
    cmd.input_seq = j as u64;
    let state = NavState {
        tick: j as u64,
        z: 0.3 * x.sin(),
        u: 2.0 + x,
        eta_h: 0.8,
        chi: 0.1 * x,
        kappa: 1.2,
        phi: -0.4 + x,
        robot_x: 0.01 * x,
        robot_y: x,
        robot_theta: 1.57,
        ..NavState::default()
    };
    (cmd, state)
}

/// Appends the records the stack writes for one sample (default options: with `/cmd_vel`
/// and `/tf`).
fn append_records(sample: &Sample, tf_frame_id: &str, out: &mut BareRecords) {
    let seq = match sample {
        Sample::Mocap(m) => m.seq,
        Sample::Cmd(m) => m.seq,
        Sample::State(m) => m.seq,
        Sample::Timing(m) => m.seq,
        Sample::Event(m) => m.seq,
        Sample::Sent(m) => m.seq,
    };
    let mut main = Vec::new();
    let mut derived = Vec::new();
    match sample {
        Sample::Mocap(m) => {
            m.encode_cdr(&mut main);
            encode_tf(m, m.publish_time_ns, tf_frame_id, &mut derived);
        }
        Sample::Cmd(m) => m.encode_cdr(&mut main),
        Sample::Sent(m) => {
            m.encode_cdr(&mut main);
            Twist::from_sent(m).encode_cdr(&mut derived);
        }
        Sample::State(m) => m.encode_cdr(&mut main),
        Sample::Timing(m) => m.encode_cdr(&mut main),
        Sample::Event(m) => m.encode_cdr(&mut main),
    }
    for bytes in [main, derived] {
        if bytes.is_empty() {
            continue;
        }
        let start = out.bytes.len();
        out.bytes.extend_from_slice(&bytes);
        out.records.push(Record {
            start,
            end: out.bytes.len(),
            sequence: seq as u32,
        });
    }
}

/// The stamp of message `i`.
fn stamp_of(i: u64) -> u64 {
    BASE_NS + i * PERIOD_NS
}

/// Bare's records: what the stack writes for messages `0..messages` of `samples`.
fn bare_records(samples: &[Sample], messages: usize, tf_frame_id: &str) -> BareRecords {
    let mut out = BareRecords {
        bytes: Vec::new(),
        records: Vec::new(),
        first: vec![0],
    };
    let mut seqs = [0u64; onav_logger::Channel::COUNT];
    for i in 0..messages {
        let mut sample = samples[i % samples.len()];
        let channel = sample.channel().index();
        stamp(&mut sample, seqs[channel], stamp_of(i as u64));
        seqs[channel] += 1;
        append_records(&sample, tf_frame_id, &mut out);
        out.first.push(out.records.len());
    }
    out
}

fn workloads(options: &WriterOptions) -> Vec<Workload> {
    assert!(
        options.ros_channels,
        "the bare records mirror the default options"
    );
    let loop_samples: Vec<Sample> = (0..RING / 2)
        .flat_map(|j| {
            let (cmd, state) = loop_pair(j);
            [Sample::Cmd(cmd), Sample::State(state)]
        })
        .collect();
    let frames: Vec<Sample> = (0..RING).map(|j| Sample::Mocap(frame(j))).collect();
    // Bare holds about 8 chunks of each workload (128 KiB of records each).
    vec![
        Workload {
            name: "loop",
            bare: bare_records(&loop_samples, 8192, &options.tf_frame_id),
            samples: loop_samples,
        },
        Workload {
            name: "mocap32",
            bare: bare_records(&frames, 192, &options.tf_frame_id),
            samples: frames,
        },
    ]
}

/// Sets a sample's seq and publish stamp, as its publisher would have.
fn stamp(sample: &mut Sample, seq: u64, ns: u64) {
    match sample {
        Sample::Mocap(m) => {
            m.seq = seq;
            m.publish_time_ns = ns;
        }
        Sample::Cmd(m) => {
            m.seq = seq;
            m.stamp_ns = ns;
        }
        Sample::State(m) => {
            m.seq = seq;
            m.stamp_ns = ns;
        }
        Sample::Timing(m) => {
            m.seq = seq;
            m.publish_ns = ns;
        }
        Sample::Sent(m) => {
            m.seq = seq;
            m.stamp_ns = ns;
        }
        Sample::Event(m) => {
            m.seq = seq;
            m.stamp_ns = ns;
        }
    }
}

/// A fresh file path for one criterion sample.
fn next_path(dir: &Path, side: &str, n: &mut u64) -> PathBuf {
    *n += 1;
    dir.join(format!("{side}-{n}.mcap"))
}

/// Times `iters` messages through the logger's writer, into a fresh file.
fn run_stack(
    dir: &Path,
    n: &mut u64,
    options: &WriterOptions,
    workload: &mut Workload,
    iters: u64,
) -> Duration {
    let path = next_path(dir, "stack", n);
    let meta = TrialMeta::new("bench");
    let mut writer = TrialWriter::create_at(&path, &meta, options).expect("create stack file");
    let mut seqs = [0u64; onav_logger::Channel::COUNT];
    let start = Instant::now();
    for i in 0..iters {
        let sample = &mut workload.samples[i as usize % RING];
        let channel = sample.channel().index();
        stamp(sample, seqs[channel], stamp_of(i));
        seqs[channel] += 1;
        writer.write_sample(sample).expect("stack write");
        writer
            .maybe_flush(onav_bus::monotonic_ns())
            .expect("stack timed flush");
    }
    writer.flush().expect("stack flush");
    let elapsed = start.elapsed();
    drop(writer.finish());
    let _ = std::fs::remove_file(&path);
    elapsed
}

/// Times `iters` messages' records through a bare `mcap::Writer`, into a fresh file.
fn run_bare(
    dir: &Path,
    n: &mut u64,
    options: &WriterOptions,
    workload: &Workload,
    iters: u64,
) -> Duration {
    let path = next_path(dir, "bare", n);
    let file = File::create(&path).expect("create bare file");
    // The same mcap options as the logger's writer (writer.rs), but for the library name.
    let mut mcap = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .chunk_size(Some(options.chunk_size))
        .profile("ros2")
        .compression_threads(0)
        .create(BufWriter::with_capacity(SINK_BUFFER, file))
        .expect("bare writer");
    let schema = mcap
        .add_schema("bench/msg/Bytes", "ros2msg", b"uint8[] data\n")
        .expect("bare schema");
    let channel_id = mcap
        .add_channel(schema, "/bench", "cdr", &BTreeMap::new())
        .expect("bare channel");
    mcap.flush().expect("bare header flush");
    let bare = &workload.bare;
    let ring = bare.messages();
    let start = Instant::now();
    for i in 0..iters {
        let time = stamp_of(i);
        let m = i as usize % ring;
        for record in &bare.records[bare.first[m]..bare.first[m + 1]] {
            let header = mcap::records::MessageHeader {
                channel_id,
                sequence: record.sequence,
                log_time: time,
                publish_time: time,
            };
            mcap.write_to_known_channel(&header, &bare.bytes[record.start..record.end])
                .expect("bare write");
        }
    }
    mcap.flush().expect("bare flush");
    let elapsed = start.elapsed();
    drop(mcap.finish());
    drop(mcap);
    let _ = std::fs::remove_file(&path);
    elapsed
}

/// Times `iters` messages' CDR encoding alone (what the stack does that bare does not), into
/// reused buffers, as the writer encodes.
fn run_encode(workload: &mut Workload, tf_frame_id: &str, iters: u64) -> Duration {
    let mut main = Vec::with_capacity(8192);
    let mut derived = Vec::with_capacity(8192);
    let mut bytes = 0usize;
    let start = Instant::now();
    for i in 0..iters {
        let sample = &mut workload.samples[i as usize % RING];
        stamp(sample, i, stamp_of(i));
        match sample {
            Sample::Mocap(m) => {
                m.encode_cdr(&mut main);
                encode_tf(m, m.publish_time_ns, tf_frame_id, &mut derived);
            }
            Sample::Cmd(m) => m.encode_cdr(&mut main),
            Sample::Sent(m) => {
                m.encode_cdr(&mut main);
                Twist::from_sent(m).encode_cdr(&mut derived);
            }
            Sample::State(m) => m.encode_cdr(&mut main),
            Sample::Timing(m) => m.encode_cdr(&mut main),
            Sample::Event(m) => m.encode_cdr(&mut main),
        }
        bytes += main.len() + derived.len();
    }
    let elapsed = start.elapsed();
    std::hint::black_box(bytes);
    elapsed
}

/// Medians of the paired rounds of one workload, ns per message.
struct Paired {
    stack: f64,
    bare: f64,
    encode: f64,
    /// Median over rounds of (bare time / stack time) in the same round.
    ratio: f64,
}

/// The median of `values` (sorted in place).
fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

/// Stack, bare and encode-only alternating in `rounds` rounds of `per_round` messages each
/// (stack first in even rounds, bare first in odd ones), so that load changes on a shared
/// machine hit both sides alike.
fn paired(
    dir: &Path,
    options: &WriterOptions,
    workload: &mut Workload,
    rounds: usize,
    per_round: u64,
) -> Paired {
    let mut n = 0u64;
    let (mut stack, mut bare, mut encode, mut ratios) = (vec![], vec![], vec![], vec![]);
    // One untimed round each to warm caches and the page cache.
    run_stack(dir, &mut n, options, workload, per_round);
    run_bare(dir, &mut n, options, workload, per_round);
    for round in 0..rounds {
        let (s, b) = if round % 2 == 0 {
            let s = run_stack(dir, &mut n, options, workload, per_round);
            (s, run_bare(dir, &mut n, options, workload, per_round))
        } else {
            let b = run_bare(dir, &mut n, options, workload, per_round);
            (run_stack(dir, &mut n, options, workload, per_round), b)
        };
        let e = run_encode(workload, &options.tf_frame_id, per_round);
        let per = |d: Duration| d.as_nanos() as f64 / per_round as f64;
        stack.push(per(s));
        bare.push(per(b));
        encode.push(per(e));
        ratios.push(b.as_secs_f64() / s.as_secs_f64());
    }
    Paired {
        stack: median(&mut stack),
        bare: median(&mut bare),
        encode: median(&mut encode),
        ratio: median(&mut ratios),
    }
}

fn bench(c: &mut Criterion, dir: &Path) {
    let options = WriterOptions::default();
    assert_eq!(options.chunk_size, DEFAULT_CHUNK_SIZE);
    let mut group = c.benchmark_group(GROUP);
    group.throughput(Throughput::Elements(1));
    let mut n = 0u64;
    for mut workload in workloads(&options) {
        let name = workload.name;
        group.bench_function(BenchmarkId::new("stack", name), |b| {
            b.iter_custom(|iters| run_stack(dir, &mut n, &options, &mut workload, iters))
        });
        group.bench_function(BenchmarkId::new("bare", name), |b| {
            b.iter_custom(|iters| run_bare(dir, &mut n, &options, &workload, iters))
        });
    }
    group.finish();
}

/// Rounds of the paired phase.
const PAIRED_ROUNDS: usize = 31;

/// Messages per paired round of a workload (some tens of ms each).
fn per_round(name: &str) -> u64 {
    if name == "mocap32" {
        4_000
    } else {
        50_000
    }
}

/// Prints messages per second and the stack/bare throughput ratio per workload (from the
/// criterion medians, then from the paired rounds) and writes `mcap_write_ratio.json`.
fn report(since: SystemTime, paired: &[(&'static str, Paired)]) {
    let mut out = serde_json::Map::new();
    let rate = |ns: f64| 1e9 / ns;
    let mps = |ns: f64| format!("{:.3} M msg/s", rate(ns) / 1e6);
    for (name, p) in paired {
        let stack = ratio::median_ns(&format!("{GROUP}/stack/{name}"), since);
        let bare = ratio::median_ns(&format!("{GROUP}/bare/{name}"), since);
        let ratio = match (stack, bare) {
            (Some(s), Some(b)) => Some(b / s),
            _ => None,
        };
        match (ratio, stack, bare) {
            (Some(r), Some(s), Some(b)) => println!(
                "mcap_write ratio {name}: {r:.2}x (stack {}, bare {})",
                mps(s),
                mps(b)
            ),
            _ => println!("mcap_write ratio {name}: not measured by criterion in this run"),
        }
        println!(
            "mcap_write paired ratio {name}: {:.2}x (stack {}, bare {}; CDR encoding alone {:.0} ns/msg; median of {PAIRED_ROUNDS} alternating rounds of {} msgs)",
            p.ratio,
            mps(p.stack),
            mps(p.bare),
            p.encode,
            per_round(name),
        );
        out.insert(
            (*name).to_owned(),
            json!({
                "criterion": {
                    "median_ns_per_message": { "stack": stack, "bare": bare },
                    "messages_per_s": { "stack": stack.map(rate), "bare": bare.map(rate) },
                    "ratio_stack_over_bare_throughput": ratio,
                },
                "paired": {
                    "rounds": PAIRED_ROUNDS,
                    "messages_per_round": per_round(name),
                    "median_ns_per_message": {
                        "stack": p.stack,
                        "bare": p.bare,
                        "encode_only": p.encode,
                    },
                    "messages_per_s": { "stack": rate(p.stack), "bare": rate(p.bare) },
                    "ratio_stack_over_bare_throughput": p.ratio,
                },
                "target": 0.9,
            }),
        );
    }
    ratio::write_report(
        "mcap_write_ratio",
        &json!({
            "bench": GROUP,
            "what": "bus messages per second into one MCAP file, zstd, 128 KiB chunks, one thread",
            "workloads": out,
        }),
    );
}

fn main() {
    let since = SystemTime::now() - Duration::from_secs(1);
    let dir = tempfile::tempdir().expect("temporary directory");
    let mut c = Criterion::default().configure_from_args();
    bench(&mut c, dir.path());
    c.final_summary();
    let ids: Vec<String> = ["stack", "bare"]
        .iter()
        .flat_map(|v| ["loop", "mocap32"].map(|w| format!("{GROUP}/{v}/{w}")))
        .collect();
    if !ratio::measuring() || !ratio::any_measured(&ids, since) {
        return;
    }
    let options = WriterOptions::default();
    let paired: Vec<_> = workloads(&options)
        .into_iter()
        .map(|mut w| {
            let (name, messages) = (w.name, per_round(w.name));
            let p = paired(dir.path(), &options, &mut w, PAIRED_ROUNDS, messages);
            (name, p)
        })
        .collect();
    report(since, &paired);
}
