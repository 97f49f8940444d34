//! The stack drives a ROS 2 robot with no ROS install: `onav run` on the sim lab with the ROS 2 drive
//! enabled, and a DDS peer we did not write (Python `cyclonedds`, the IDL types ROS 2 generates) in the
//! same loopback-only network namespace receives the commands the log says the loop sent.

mod common;

use common::*;
use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// What the peer received: (linear.x, angular.z, every field zero, frame_id).
type Twist = (f64, f64, bool, Option<String>);

fn run_trial_with_peer(
    test: &str,
    message: &str,
    namespace: &str,
) -> (Vec<Twist>, Vec<(f64, f64)>, f64) {
    let topic = if namespace.is_empty() {
        "rt/cmd_vel".to_string()
    } else {
        format!("rt/{namespace}/cmd_vel")
    };
    let mut peer = Command::new(python())
        .arg(root().join("tests/py/cmd_vel_peer.py"))
        .args(["--topic", &topic, "--type", message, "--domain", "0"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("start the cyclonedds peer (scripts/test.sh makes the venv)");
    let (tx, rx) = mpsc::channel::<Value>();
    let out = peer.stdout.take().expect("peer stdout");
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            if let Ok(v) = serde_json::from_str::<Value>(&line) {
                let _ = tx.send(v);
            }
        }
    });
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let v = rx
            .recv_timeout(deadline.saturating_duration_since(Instant::now()))
            .expect("peer ready");
        if v["event"] == "ready" {
            break;
        }
    }

    let prefix = unique_prefix(test);
    let dir = tempfile::tempdir().expect("tempdir");
    let port = free_udp_port();
    let mut text = std::fs::read_to_string(root().join("configs/sim-ros2.toml"))
        .expect("configs/sim-ros2.toml")
        .replace("51001", &port.to_string())
        .replace(
            "scenarios/head-on.toml",
            &root()
                .join("configs/scenarios/head-on.toml")
                .to_string_lossy(),
        )
        .replace("message = \"Twist\"", &format!("message = \"{message}\""));
    if !namespace.is_empty() {
        text = text.replace(
            "# namespace = \"j100_0000\"",
            &format!("namespace = \"{namespace}\""),
        );
    }
    let cfg = dir.path().join("stack.toml");
    std::fs::write(&cfg, text).expect("write config");
    let trials = dir.path().join("trials");
    let mut stack = Command::new(env!("CARGO_BIN_EXE_onav"))
        .args([
            "run",
            cfg.to_str().expect("utf8"),
            "--duration",
            "20",
            "--out",
        ])
        .arg(&trials)
        .env("ONAV_IOX_PREFIX", &prefix)
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("start onav");
    let status = wait_bounded(&mut stack, Duration::from_secs(120));
    clean_prefix(&prefix);
    assert!(status.success(), "onav run: {status}");

    // Close the peer's stdin: it says exit; everything it received is in the channel by then.
    drop(peer.stdin.take());
    let mut twists = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let v = rx
            .recv_timeout(deadline.saturating_duration_since(Instant::now()))
            .expect("peer exit");
        match v["event"].as_str() {
            Some("twist") => {
                let bits = |k: &str, i: usize| f64::from_bits(v[k][i].as_u64().expect("bits"));
                let zero = (0..3).all(|i| bits("linear", i) == 0.0 && bits("angular", i) == 0.0);
                twists.push((
                    bits("linear", 0),
                    bits("angular", 2),
                    zero,
                    v["frame_id"].as_str().map(String::from),
                ));
            }
            Some("exit") => break,
            _ => {}
        }
    }
    let _ = wait_bounded(&mut peer, Duration::from_secs(10));

    let files = mcaps_in(&trials);
    assert_eq!(files.len(), 1, "{files:?}");
    let report = read_mcap_with_python(&files[0], &["--all"]);
    let parse = |v: &Value| -> f64 { v.as_str().expect("repr").parse().expect("float") };
    let commands: Vec<(f64, f64)> = report["channels"]["/onav/robot/cmd"]["messages"]
        .as_array()
        .expect("commands")
        .iter()
        .map(|c| (parse(&c["v"]), parse(&c["omega"])))
        .collect();
    let events = report["channels"]["/onav/trial/events"]["messages"]
        .as_array()
        .expect("events");
    let stamp = |kind: u64| {
        events
            .iter()
            .find(|e| e["kind"].as_u64() == Some(kind))
            .and_then(|e| e["stamp_ns"].as_u64())
    };
    let trial_s = (stamp(4).expect("stop") - stamp(0).expect("start")) as f64 / 1e9;
    (twists, commands, trial_s)
}

fn check(twists: &[Twist], commands: &[(f64, f64)], trial_s: f64) {
    assert!(!twists.is_empty(), "the peer received nothing");
    // At the loop rate (100 Hz) over the trial, never slower.
    assert!(
        twists.len() as f64 >= 0.9 * 100.0 * trial_s,
        "{} twists over a {trial_s:.1} s trial",
        twists.len()
    );
    // Every moving twist is a logged command, bit for bit, in the logged order.
    let mut next = 0;
    let mut matched = 0;
    for (v, omega, zero, _) in twists {
        if *zero {
            continue;
        }
        let found = commands[next..]
            .iter()
            .position(|(cv, co)| cv.to_bits() == v.to_bits() && co.to_bits() == omega.to_bits())
            .unwrap_or_else(|| {
                panic!("twist ({v}, {omega}) is not a logged command after #{next}")
            });
        next += found;
        matched += 1;
    }
    assert!(
        matched as f64 >= 0.8 * 100.0 * (trial_s - 2.0),
        "{matched} moving twists matched the log"
    );
    // The robot is left with zero: the last thing it heard.
    let last = twists.last().expect("a twist");
    assert!(last.2, "the last twist is zero: {last:?}");
}

#[test]
fn the_ros2_drive_streams_the_logged_commands_as_twist_on_cmd_vel() {
    if !in_loopback_netns("the_ros2_drive_streams_the_logged_commands_as_twist_on_cmd_vel") {
        return;
    }
    let (twists, commands, trial_s) = run_trial_with_peer("ros2twist", "Twist", "");
    check(&twists, &commands, trial_s);
}

#[test]
fn the_ros2_drive_speaks_twist_stamped_under_the_robot_namespace() {
    if !in_loopback_netns("the_ros2_drive_speaks_twist_stamped_under_the_robot_namespace") {
        return;
    }
    let (twists, commands, trial_s) =
        run_trial_with_peer("ros2stamped", "TwistStamped", "j100_0000");
    check(&twists, &commands, trial_s);
    assert!(
        twists.iter().all(|t| t.3.as_deref() == Some("base_link")),
        "frame_id base_link"
    );
}
