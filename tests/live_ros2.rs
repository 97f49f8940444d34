//! The stack drives a ROS 2 robot with no ROS install: `onav run` on the sim lab with the ROS 2 drive
//! enabled, and a DDS peer we did not write (Python `cyclonedds`, the IDL types ROS 2 generates) in the
//! same loopback-only network namespace receives the commands the log says the loop sent.

mod common;

use common::*;
use onav_proc::{Output, Process, Spec};
use serde_json::Value;
use std::time::Duration;

/// What the peer received: (linear.x, angular.z, every field zero, frame_id).
type Twist = (f64, f64, bool, Option<String>);

fn run_trial_with_peer(
    test: &str,
    message: &str,
    namespace: &str,
) -> (Vec<Twist>, Vec<(f64, f64)>) {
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
            twists.push((
                bits("linear", 0),
                bits("angular", 2),
                zero,
                v["frame_id"].as_str().map(String::from),
            ));
        }
    }
    let _ = peer.wait_exit(Duration::from_secs(10));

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
    (twists, commands)
}

fn check(twists: &[Twist], commands: &[(f64, f64)]) {
    assert!(!twists.is_empty(), "the peer received nothing");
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
    // The robot heard the loop: most of its moving commands reached the peer (the drive sends
    // the newest at each of its ticks, so one it took over may be skipped, never a stretch).
    let moving = commands
        .iter()
        .filter(|(v, o)| *v != 0.0 || *o != 0.0)
        .count();
    assert!(
        matched as f64 >= 0.8 * moving as f64,
        "{matched} of {moving} moving commands reached the peer"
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
    let _stack = stack_lock();
    let (twists, commands) = run_trial_with_peer("ros2twist", "Twist", "");
    check(&twists, &commands);
}

#[test]
fn the_ros2_drive_speaks_twist_stamped_under_the_robot_namespace() {
    if !in_loopback_netns("the_ros2_drive_speaks_twist_stamped_under_the_robot_namespace") {
        return;
    }
    let _stack = stack_lock();
    let (twists, commands) = run_trial_with_peer("ros2stamped", "TwistStamped", "j100_0000");
    check(&twists, &commands);
    assert!(
        twists.iter().all(|t| t.3.as_deref() == Some("base_link")),
        "frame_id base_link"
    );
}
