//! The whole live stack as a user runs it: `onav run` on the sim lab's head-on trial, real processes over
//! real iceoryx2 services and real Vicon UDP on 127.0.0.1, and the trial's MCAP read back by Python's
//! `mcap` + `mcap-ros2-support` with no code of ours.

mod common;

use common::*;
use serde_json::Value;
use std::time::Duration;

fn f(v: &Value) -> f64 {
    match v {
        Value::String(s) => s.parse().expect("float text"),
        Value::Number(n) => n.as_f64().expect("number"),
        other => panic!("not a number: {other}"),
    }
}

#[test]
fn onav_run_records_a_head_on_trial_in_which_the_robot_reaches_its_goal() {
    let _stack = stack_lock();
    let prefix = Prefix::unique("livestack");
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("trials");
    // The shipped sim config, on a port of this test's own.
    let cfg = sim_stack(dir.path(), "sim.toml", free_udp_port(), &[]);
    let log = onav_run(&cfg, &out, &prefix, Duration::from_secs(90)).stdout;

    let files = mcaps_in(&out);
    assert_eq!(files.len(), 1, "one MCAP for the trial: {files:?}\n{log}");
    let report = read_mcap_with_python(&files[0], &["--all"]);
    let channels = report["channels"].as_object().expect("channels");
    for topic in [
        "/onav/mocap/frames",
        "/onav/robot/cmd",
        "/onav/control/state",
        "/onav/control/timing",
        "/onav/trial/events",
        "/cmd_vel",
        "/tf",
    ] {
        let ch = &channels
            .get(topic)
            .unwrap_or_else(|| panic!("{topic} missing: {:?}", channels.keys()));
        assert!(ch["count"].as_u64().expect("count") > 0, "{topic} empty");
        assert_eq!(ch["seq_gaps"], 0, "{topic} has seq gaps");
        assert_eq!(
            ch["log_time_is_stamp"], true,
            "{topic} log time is not the publish stamp"
        );
    }

    // The events: start, goal reached, stop.
    let events = channels["/onav/trial/events"]["messages"]
        .as_array()
        .expect("events");
    let kind_stamp = |kind: u64| {
        events
            .iter()
            .find(|e| e["kind"].as_u64() == Some(kind))
            .map(|e| e["stamp_ns"].as_u64().expect("stamp"))
    };
    let start = kind_stamp(0).expect("a Start event");
    let goal =
        kind_stamp(1).unwrap_or_else(|| panic!("the robot never reached its goal: {events:?}"));
    let stop = kind_stamp(4).expect("a Stop event");
    assert!(start < goal && goal <= stop);

    // One NavState, DriveCommand and TickTiming per tick, none missing, on the loop's own tick
    // numbers; and the loop kept its 100 Hz period on average over the trial (its TickTiming
    // stamps: at most one deadline in ten missed). Its overruns are printed, not asserted.
    let ticks_of = |topic: &str| -> Vec<u64> {
        channels[topic]["messages"]
            .as_array()
            .expect("messages")
            .iter()
            .map(|m| m["tick"].as_u64().expect("tick"))
            .collect()
    };
    for topic in [
        "/onav/control/state",
        "/onav/robot/cmd",
        "/onav/control/timing",
    ] {
        let ticks = ticks_of(topic);
        assert!(ticks.len() > 100, "{topic}: {} messages", ticks.len());
        assert!(
            ticks.windows(2).all(|w| w[1] == w[0] + 1),
            "{topic}: ticks missing or out of order"
        );
    }
    let timings = channels["/onav/control/timing"]["messages"]
        .as_array()
        .expect("timings");
    let stamp = |m: &Value, k: &str| m[k].as_u64().expect("a stamp");
    let (first, last) = (&timings[0], &timings[timings.len() - 1]);
    let mean_interval_ms = (stamp(last, "wake_ns") - stamp(first, "wake_ns")) as f64
        / 1e6
        / (timings.len() - 1) as f64;
    assert!(
        mean_interval_ms <= 11.0,
        "the loop did not keep its 10 ms period: mean interval {mean_interval_ms:.2} ms"
    );
    eprintln!(
        "live stack: {} ticks over {:.2} s, mean interval {mean_interval_ms:.3} ms, {} overruns",
        timings.len(),
        (stop - start) as f64 / 1e9,
        stamp(last, "overruns") - stamp(first, "overruns")
    );

    // Attention rises and the opinion leaves zero while the human is still more than 1 m away.
    let states = channels["/onav/control/state"]["messages"]
        .as_array()
        .expect("states");
    let with_focal: Vec<&Value> = states
        .iter()
        .filter(|s| s["focal_id"].as_i64() != Some(-1))
        .collect();
    assert!(!with_focal.is_empty(), "the loop never saw the human");
    let u_first = f(&with_focal[0]["u"]);
    let u_max = with_focal.iter().map(|s| f(&s["u"])).fold(0.0, f64::max);
    assert!(
        u_max > 5.0 && u_max > 10.0 * u_first.max(0.01),
        "attention rose from {u_first} to {u_max}"
    );
    let decided = with_focal
        .iter()
        .find(|s| f(&s["z"]).abs() > 0.1)
        .expect("the opinion left zero");
    assert!(
        f(&decided["chi"]) > 1.0,
        "decided only at chi = {}",
        f(&decided["chi"])
    );
    let last = states.last().expect("a state");
    assert!(
        f(&last["robot_y"]) > 5.0,
        "the robot ended near its goal: y = {}",
        f(&last["robot_y"])
    );
}
