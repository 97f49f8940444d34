//! The one reader of trial files against what a crash leaves: a finished file read every way;
//! the file of a writer process killed with SIGKILL while a chunk is open (the open chunk was
//! never on disk: the file ends with the last closed chunk; the stream ends there, the head is
//! whole, recovery says so and rewrites it); and a finished
//! file cut at hundreds of byte offsets, every chunk boundary among them (never a panic, never
//! an error before the cut, exactly the messages of the chunks wholly before it).

#![allow(clippy::unwrap_used)]

mod common;

use common::*;
use onav_logger::schema::Channel;
use onav_logger::{
    read_trial, recover_trial, Compression, ReadMessage, Select, TrialHead, TrialMeta, TrialReader,
    TrialWriter, WriterOptions,
};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

/// Writes `ticks` ticks of every payload in small chunks, the config attached.
fn finished_trial(dir: &Path, ticks: u64, compression: Compression) -> PathBuf {
    let cfg = dir.join("lab.toml");
    std::fs::write(&cfg, "scenario = \"crossing\"\n[loop]\nrate_hz = 100\n").unwrap();
    let meta = TrialMeta::new("cut").with_config_file(&cfg).unwrap();
    let options = WriterOptions {
        chunk_size: 4096,
        compression,
        ..WriterOptions::default()
    };
    let mut w = TrialWriter::create(dir, &meta, &options).unwrap();
    for seq in 0..ticks {
        w.write(&frame(seq)).unwrap();
        w.write(&cmd(seq)).unwrap();
        w.write(&state(seq)).unwrap();
        w.write(&timing(seq)).unwrap();
        w.write(&sent(seq)).unwrap();
    }
    w.finish().unwrap().path
}

#[test]
fn a_finished_file_reads_the_same_streamed_whole_and_by_its_head() {
    let dir = tempfile::tempdir().unwrap();
    let path = finished_trial(dir.path(), 100, Compression::Zstd);
    let mut reader = TrialReader::open(&path, Select::ALL).unwrap();
    let streamed: Vec<ReadMessage> = reader.by_ref().map(Result::unwrap).collect();
    let recovery = reader.recovery().clone();
    assert!(recovery.complete, "{recovery}");
    assert_eq!(recovery.error, None);
    assert_eq!(streamed.len(), 800);
    assert_eq!(recovery.to_string(), "read 800 messages (file complete)");
    let trial = read_trial(&path).unwrap();
    assert!(trial.complete);
    assert_eq!(trial.messages(), 800);
    assert_eq!(trial.sent[42], sent(42));
    assert_eq!(trial.states[42], state(42));
    assert_eq!(trial.frames[99], frame(99));
    assert_eq!(&trial.metadata, reader.metadata());
    assert_eq!(
        trial.metadata["onav_counts"]["/onav/control/state.written"],
        "100"
    );
    let head = TrialHead::read(&path).unwrap();
    assert_eq!(head.error, None);
    assert_eq!(head.metadata["onav"], trial.metadata["onav"]);
    assert_eq!(head.attachments, trial.attachments);
    assert_eq!(head.config().unwrap().name, "lab.toml");
}

/// The writer process of the SIGKILL test (run by it, as a child of the test binary): writes
/// `ONAV_READER_CHILD_TICKS` states, flushes (the chunk closes), prints `FLUSHED <bytes>`,
/// then writes as many again without flushing, more than the file's write buffer holds (a
/// writer that streamed its open chunk to the file would have put part of it on disk);
/// prints `OPEN` and waits to be killed.
#[test]
#[ignore = "the child process of the SIGKILL test"]
fn child_writer_killed_mid_chunk() {
    let Some(path) = std::env::var_os("ONAV_READER_CHILD_FILE") else {
        return;
    };
    let ticks: u64 = std::env::var("ONAV_READER_CHILD_TICKS")
        .unwrap()
        .parse()
        .unwrap();
    let cfg = Path::new(&path).with_file_name("lab.toml");
    let meta = TrialMeta::new("killed").with_config_file(&cfg).unwrap();
    let options = WriterOptions {
        chunk_size: 16 * 1024 * 1024,
        compression: Compression::None,
        ..WriterOptions::default()
    };
    let mut w = TrialWriter::create_at(Path::new(&path), &meta, &options).unwrap();
    for seq in 0..ticks {
        w.write(&state(seq)).unwrap();
    }
    w.flush().unwrap();
    let flushed = std::fs::metadata(&path).unwrap().len();
    let mut out = std::io::stdout().lock();
    writeln!(out, "FLUSHED {flushed}").unwrap();
    for seq in ticks..3 * ticks {
        w.write(&state(seq)).unwrap();
    }
    writeln!(out, "OPEN").unwrap();
    out.flush().unwrap();
    drop(out);
    loop {
        std::thread::sleep(Duration::from_secs(1));
    }
}

#[test]
fn a_file_cut_by_sigkill_mid_chunk_streams_to_its_last_closed_chunk_and_recovers() {
    const TICKS: u64 = 4000; // about 600 KB of states: more than the 256 KiB write buffer.
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("lab.toml"), "scenario = \"crossing\"\n").unwrap();
    let file = dir.path().join("killed.mcap");
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "--ignored",
            "--exact",
            "child_writer_killed_mid_chunk",
            "--nocapture",
            "--test-threads=1",
        ])
        .env("ONAV_READER_CHILD_FILE", &file)
        .env("ONAV_READER_CHILD_TICKS", TICKS.to_string())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut flushed = None;
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    for line in lines.by_ref() {
        // The harness prints `test <name> ... ` before the child's first line.
        let line = line.unwrap();
        if let Some((_, n)) = line.split_once("FLUSHED ") {
            flushed = Some(n.trim().parse::<u64>().unwrap());
        }
        if line.trim_end().ends_with("OPEN") {
            break;
        }
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let flushed = flushed.expect("the child flushed");
    let len = std::fs::metadata(&file).unwrap().len();
    assert_eq!(
        len, flushed,
        "the open chunk (more than the write buffer) is held whole in memory, none of it on disk"
    );

    // The stream: every state of the closed chunk, bit for bit, none of the open one.
    let mut reader = TrialReader::open(&file, Select::ALL).unwrap();
    let states: Vec<_> = reader.samples().collect();
    let recovery = reader.recovery().clone();
    assert_eq!(states.len() as u64, TICKS, "{recovery}");
    for (i, s) in states.iter().enumerate() {
        assert_eq!(*s, onav_logger::Sample::State(state(i as u64)));
    }
    assert!(!recovery.complete);
    assert!(recovery.error.is_some());
    assert_eq!(recovery.counts[Channel::ControlState.index()], TICKS);
    assert!(
        recovery.to_string().contains("unfinished or damaged"),
        "{recovery}"
    );
    // The head is whole.
    let head = TrialHead::read(&file).unwrap();
    assert_eq!(head.error, None);
    assert_eq!(head.name(), Some("killed"));
    assert_eq!(head.config().unwrap().name, "lab.toml");

    // Recovery: a finished copy with the closed chunk's states and the trial's start time.
    let copy = dir.path().join("recovered.mcap");
    let (summary, recovered) = recover_trial(&file, &copy).unwrap();
    assert_eq!(recovered, recovery);
    assert_eq!(summary.channel(Channel::ControlState).written, TICKS);
    let trial = read_trial(&copy).unwrap();
    assert!(trial.complete);
    assert_eq!(trial.states.len() as u64, TICKS);
    let onav = &trial.metadata["onav"];
    assert_eq!(onav["start_unix_ns"], head.onav().unwrap()["start_unix_ns"]);
    assert_eq!(
        onav["start_time_utc"],
        head.onav().unwrap()["start_time_utc"]
    );
    // Each state and its goal.
    assert_eq!(onav["recovered_messages"], (2 * TICKS).to_string());
    assert_eq!(onav["recovery_error"], *recovery.error.as_ref().unwrap());
    assert_eq!(trial.attachments, head.attachments);
}

/// Messages in the chunks that end at or before each byte offset of a finished file:
/// `(chunk end, messages in it)` in file order.
fn chunk_ends(bytes: &[u8]) -> Vec<(u64, u64)> {
    let summary = mcap::Summary::read(bytes).unwrap().unwrap();
    let mut ends: Vec<(u64, u64)> = summary
        .chunk_indexes
        .iter()
        .map(|ci| {
            let n = summary.stream_chunk(bytes, ci).unwrap().count() as u64;
            (ci.chunk_start_offset + ci.chunk_length, n)
        })
        .collect();
    ends.sort();
    ends
}

fn cut_everywhere(compression: Compression) {
    let dir = tempfile::tempdir().unwrap();
    let path = finished_trial(dir.path(), 60, compression);
    let bytes = std::fs::read(&path).unwrap();
    let all: Vec<ReadMessage> = TrialReader::new(&bytes[..], Select::ALL)
        .map(Result::unwrap)
        .collect();
    let ends = chunk_ends(&bytes);
    assert!(ends.len() > 10, "{} chunks", ends.len());
    let data_end = ends.last().unwrap().0 as usize;
    // About 600 offsets spread over the file (an odd stride, so they fall at every position
    // inside records), every chunk's end and its neighbours, and every byte of the first
    // 600 (the magic, the header, the first chunk).
    let stride = (bytes.len() / 600) | 1;
    let mut cuts: Vec<usize> = (0..bytes.len()).step_by(stride).chain(0..600).collect();
    for &(end, _) in &ends {
        let end = end as usize;
        cuts.extend([end - 1, end, end + 1]);
    }
    let mut heads_whole = 0;
    for cut in cuts {
        let part = &bytes[..cut.min(bytes.len())];
        let mut reader = TrialReader::new(part, Select::ALL);
        let got: Vec<_> = reader.by_ref().collect();
        let recovery = reader.recovery();
        let whole: u64 = ends
            .iter()
            .filter(|(end, _)| *end as usize <= part.len())
            .map(|(_, n)| n)
            .sum();
        let expected = if part.len() > data_end {
            all.len() as u64
        } else {
            whole
        };
        assert_eq!(got.len() as u64, expected, "cut at {cut}: {recovery}");
        for (i, m) in got.into_iter().enumerate() {
            let m = m.unwrap_or_else(|e| panic!("cut at {cut}: message {i}: {e}"));
            assert_eq!(m, all[i], "cut at {cut}");
        }
        assert_eq!(recovery.messages(), expected, "cut at {cut}");
        assert_eq!(recovery.complete, part.len() == bytes.len(), "cut at {cut}");
        assert_eq!(
            recovery.error.is_some(),
            part.len() < bytes.len(),
            "cut at {cut}"
        );
        // The head never panics; cut after the attachment it is whole.
        if let Ok(head) = TrialHead::from_source(part, &path) {
            if head.error.is_none() && head.config().is_some() {
                heads_whole += 1;
                assert_eq!(head.name(), Some("cut"));
            }
        }
    }
    assert!(heads_whole > 0);
}

#[test]
fn a_zstd_file_cut_anywhere_yields_exactly_its_whole_chunks() {
    cut_everywhere(Compression::Zstd);
}

#[test]
fn an_uncompressed_file_cut_anywhere_yields_exactly_its_whole_chunks() {
    cut_everywhere(Compression::None);
}
