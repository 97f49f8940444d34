//! `onav-replay bench`'s interleaved windows (`--windows`) and its frame-triggered mode
//! (`--mode frame-triggered`) write the report a user reads: every round's figures, each ratio's
//! interval across rounds, the machine, and for the frame-triggered mode both sides' latency
//! (the loop and the bare iceoryx2 wake-up). Figures are not asserted (benchmarks measure);
//! that they were measured, and the loop left running nowhere, is.
#![allow(clippy::unwrap_used)]

mod common;
mod replay_support;

use common::*;
use replay_support::*;

const TRIAL: &str = "tests/data/old-format-head-on.mcap";

fn report(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

#[test]
fn interleaved_windows_report_every_round_and_the_ratios_intervals() {
    let _stack = stack_lock();
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("bench");
    let out = replay(
        &[
            "bench",
            TRIAL,
            "--out",
            out_dir.to_str().unwrap(),
            "--rate-hz",
            "500",
            "--windows",
            "3",
            "--window-s",
            "0.3",
        ],
        &[],
    );
    let text = stdout(&out);
    assert!(out.status.success(), "{text}{}", out.stderr);
    assert!(
        text.contains("interleaved, 3 rounds of 0.3 s windows"),
        "{text}"
    );
    assert!(text.contains("machine: Linux"), "{text}");
    let r = report(&out_dir.join("report.json"));
    let rounds = r["windows"]["rounds"].as_array().unwrap();
    assert_eq!(rounds.len(), 3, "{r}");
    for round in rounds {
        // Each window is about 0.3 s at 500 Hz: the loop's and the baseline's wake-ups.
        assert!(round["lateness"]["count"].as_u64().unwrap() > 50, "{round}");
        assert!(round["baseline"]["count"].as_u64().unwrap() > 50, "{round}");
        assert_eq!(round["order"].as_array().unwrap().len(), 3);
    }
    // The orders rotate, so no side always runs first.
    assert_ne!(rounds[0]["order"][0], rounds[1]["order"][0]);
    assert!(r["windows"]["ratio_p99"]["median"].is_f64(), "{r}");
    assert_eq!(r["windows"]["ratio_p99"]["n"], 3);
    assert!(r["lateness"]["count"].as_u64().unwrap() > 150);
    assert!(r["machine"]["cpus"].as_u64().unwrap() > 0);
    assert!(r["machine"]["preemption"].is_string());
}

#[test]
fn frame_triggered_mode_reports_the_loop_beside_the_bare_wake_up() {
    let _stack = stack_lock();
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("ft");
    let out = replay(
        &[
            "bench",
            TRIAL,
            "--out",
            out_dir.to_str().unwrap(),
            "--mode",
            "frame-triggered",
            "--rate-hz",
            "200",
            "--windows",
            "2",
            "--window-s",
            "0.5",
        ],
        &[],
    );
    let text = stdout(&out);
    assert!(out.status.success(), "{text}{}", out.stderr);
    assert!(text.contains("| loop command publish |"), "{text}");
    assert!(text.contains("| bare wake-up reply |"), "{text}");
    let r = report(&out_dir.join("frame-triggered.json"));
    // 2 rounds of 100 frames to each side.
    assert_eq!(r["loop_frames"], 200, "{r}");
    assert_eq!(r["bare_frames"], 200, "{r}");
    // At 200 Hz the loop ticks on (nearly) every frame, and the bare listener wakes on them.
    assert!(r["loop_latency"]["count"].as_u64().unwrap() > 150, "{r}");
    assert!(r["bare_latency"]["count"].as_u64().unwrap() > 150, "{r}");
    for key in ["p50", "p99", "p999", "max"] {
        assert!(r["loop_latency"][key].as_u64().unwrap() > 0, "{key}: {r}");
    }
    assert_eq!(r["rounds"].as_array().unwrap().len(), 2);
    assert!(r["ratio_p99"].is_f64(), "{r}");
    assert!(r["settings"]["fifo"].is_string(), "{r}");
    assert!(out_dir.join("loop_latency.hgrm").exists());
    assert!(out_dir.join("bare_latency.hgrm").exists());
}
