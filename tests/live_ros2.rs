//! The stack drives a ROS 2 robot with no ROS install: `onav run` on the sim lab with the ROS 2 drive
//! enabled, and a DDS peer we did not write (Python `cyclonedds`, the IDL types ROS 2 generates) in the
//! same loopback-only network namespace receives exactly what the log says the robot was sent: the
//! logged `/cmd_vel` (from the drive's `onav/robot/sent`) and the peer's stream match one message for
//! one, values bit for bit, keep-alives and the final zero included.

mod common;

use common::*;
use onav_proc::{Output, Process, Spec};
use serde_json::Value;
use std::time::Duration;

/// What the peer received: (linear.x, angular.z, every other field zero, frame_id, header
/// stamp in Unix ns for a TwistStamped).
type Twist = (f64, f64, bool, Option<String>, Option<u64>);

/// What the log says was sent: `/cmd_vel` (linear.x, angular.z, every other field zero) and
/// `/onav/robot/sent` (why code, header stamp), one for one.
struct Logged {
    cmd_vel: Vec<(f64, f64, bool)>,
    sent: Vec<(u64, u64)>,
}

fn run_trial_with_peer(test: &str, message: &str, namespace: &str) -> (Vec<Twist>, Logged) {
    let topic = if namespace.is_empty() {
        "rt/cmd_vel".to_string()
    } else {
        format!("rt/{namespace}/cmd_vel")
    };
    let mut peer = Process::spawn(
        &Spec::new("peer", python())
            .arg(root().join("tests/py/cmd_vel_peer.py"))
            .args(["--topic", &topic, "--type", message, "--domain", "0"])
            .stdin_piped()
            .stdout(Output::keep()),
    )
    .expect("start the cyclonedds peer (scripts/test.sh makes the venv)");
    let event = |line: &str| serde_json::from_str::<Value>(line).ok();
    let is = |line: &str, what: &str| event(line).is_some_and(|v| v["event"] == what);
    peer.wait_stdout_line(Duration::from_secs(30), |l| is(l, "ready"))
        .expect("peer ready");

    let prefix = Prefix::unique(test);
    let dir = tempfile::tempdir().expect("tempdir");
    let mut text = std::fs::read_to_string(root().join("configs/sim-ros2.toml"))
        .expect("configs/sim-ros2.toml")
        .replace("51001", &free_udp_port().to_string())
        .replace(
            "scenarios/head-on.toml",
            &root()
                .join("configs/scenarios/head-on.toml")
                .to_string_lossy(),
        )
        .replace("message = \"Twist\"", &format!("message = \"{message}\""))
        // A least stream rate above the loop's 100 Hz: keep-alives between the loop's commands.
        .replace("# rate_hz = 100 ", "rate_hz = 150 ");
    if !namespace.is_empty() {
        text = text.replace(
            "# namespace = \"j100_0000\"",
            &format!("namespace = \"{namespace}\""),
        );
    }
    let cfg = dir.path().join("stack.toml");
    std::fs::write(&cfg, text).expect("write config");
    let trials = dir.path().join("trials");
    onav_run(&cfg, &trials, &prefix, Duration::from_secs(120));

    // Close the peer's stdin: it says exit; everything it received is in its output by then.
    peer.close_stdin();
    peer.wait_stdout_line(Duration::from_secs(20), |l| is(l, "exit"))
        .expect("peer exit");
    let mut twists = Vec::new();
    for v in peer.stdout().all().iter().filter_map(|l| event(l)) {
        if v["event"] == "twist" {
            let bits = |k: &str, i: usize| f64::from_bits(v[k][i].as_u64().expect("bits"));
            let zero = (0..3).all(|i| bits("linear", i) == 0.0 && bits("angular", i) == 0.0);
            let stamp = v["sec"]
                .as_u64()
                .map(|sec| sec * 1_000_000_000 + v["nanosec"].as_u64().expect("nanosec"));
            twists.push((
                bits("linear", 0),
                bits("angular", 2),
                zero,
                v["frame_id"].as_str().map(String::from),
                stamp,
            ));
        }
    }
    let _ = peer.wait_exit(Duration::from_secs(10));

    let files = mcaps_in(&trials);
    assert_eq!(files.len(), 1, "{files:?}");
    let report = read_mcap_with_python(&files[0], &["--all"]);
    let parse = |v: &Value| -> f64 { v.as_str().expect("repr").parse().expect("float") };
    let messages = |topic: &str| {
        report["channels"][topic]["messages"]
            .as_array()
            .unwrap_or_else(|| panic!("{topic} in the log"))
            .clone()
    };
    let cmd_vel = messages("/cmd_vel")
        .iter()
        .map(|t| {
            let others = [
                &t["linear"]["y"],
                &t["linear"]["z"],
                &t["angular"]["x"],
                &t["angular"]["y"],
            ];
            (
                parse(&t["linear"]["x"]),
                parse(&t["angular"]["z"]),
                others.iter().all(|v| parse(v) == 0.0),
            )
        })
        .collect();
    let sent = messages("/onav/robot/sent")
        .iter()
        .map(|s| {
            (
                s["why"].as_u64().expect("why"),
                s["header_stamp_ns"].as_u64().expect("stamp"),
            )
        })
        .collect();
    (twists, Logged { cmd_vel, sent })
}

fn check(twists: &[Twist], logged: &Logged) {
    use onav_bus::SentWhy;
    assert!(!twists.is_empty(), "the peer received nothing");
    assert_eq!(
        logged.cmd_vel.len(),
        logged.sent.len(),
        "/cmd_vel is /onav/robot/sent"
    );
    // The peer hears everything the drive wrote once it matched: its stream is the logged
    // /cmd_vel's last messages, one for one, bit for bit. Only what the drive wrote before DDS
    // discovery matched the peer is missing (a prefix: on a loaded machine discovery can take
    // longer than the loop's first moving commands, so the prefix need not be all zeros).
    let n = twists.len();
    assert!(
        n <= logged.cmd_vel.len(),
        "{n} received, {} logged",
        logged.cmd_vel.len()
    );
    let missed = logged.cmd_vel.len() - n;
    let tail = &logged.cmd_vel[missed..];
    for (i, (twist, (v, omega, rest_zero))) in twists.iter().zip(tail).enumerate() {
        assert!(
            twist.0.to_bits() == v.to_bits() && twist.1.to_bits() == omega.to_bits(),
            "message {i} of the peer ({}, {}) is not logged /cmd_vel #{} ({v}, {omega})",
            twist.0,
            twist.1,
            missed + i
        );
        assert!(*rest_zero, "only linear.x and angular.z move");
        if let Some(stamp) = twist.4 {
            assert_eq!(
                stamp,
                logged.sent[missed + i].1,
                "header stamp of message {i}"
            );
        }
    }
    assert!(
        missed < n / 4,
        "{missed} missed of {}",
        logged.cmd_vel.len()
    );
    let whys = |why: SentWhy| logged.sent.iter().filter(|s| s.0 == why as u64).count();
    let (stream, keep_alive) = (whys(SentWhy::Stream), whys(SentWhy::KeepAlive));
    eprintln!(
        "{n} twists received, {} logged ({missed} before the peer matched): {stream} stream, {keep_alive} keep-alive, {} zero on shutdown",
        logged.cmd_vel.len(),
        whys(SentWhy::ZeroOnShutdown)
    );
    assert!(
        stream > 100 && keep_alive > 0,
        "{stream} stream, {keep_alive} keep-alives"
    );
    // The robot is left with zero, the drive's shutdown zero: the last thing it heard, and the
    // last thing logged.
    let last = twists.last().expect("a twist");
    assert!(last.2, "the last twist is zero: {last:?}");
    assert_eq!(
        logged.sent.last().map(|s| s.0),
        Some(SentWhy::ZeroOnShutdown as u64)
    );
}

#[test]
fn the_ros2_drive_streams_the_logged_commands_as_twist_on_cmd_vel() {
    if !in_loopback_netns("the_ros2_drive_streams_the_logged_commands_as_twist_on_cmd_vel") {
        return;
    }
    let _stack = stack_lock();
    let (twists, logged) = run_trial_with_peer("ros2twist", "Twist", "");
    check(&twists, &logged);
    assert!(
        twists.iter().all(|t| t.4.is_none()),
        "a Twist has no header"
    );
}

#[test]
fn the_ros2_drive_speaks_twist_stamped_under_the_robot_namespace() {
    if !in_loopback_netns("the_ros2_drive_speaks_twist_stamped_under_the_robot_namespace") {
        return;
    }
    let _stack = stack_lock();
    let (twists, logged) = run_trial_with_peer("ros2stamped", "TwistStamped", "j100_0000");
    check(&twists, &logged);
    // The stamps are Unix time (after 2020), as the robot's own clock reads.
    assert!(twists
        .iter()
        .all(|t| t.4.is_some_and(|s| s > 1_577_836_800_000_000_000)));
    assert!(
        twists.iter().all(|t| t.3.as_deref() == Some("base_link")),
        "frame_id base_link"
    );
}
