//! Trial files written by [`TrialWriter`] decode with the independent Python readers
//! (`mcap` + `mcap-ros2-support`, and `rosbags` with its own message parser and CDR), finished
//! or cut short by a crash.

#![allow(clippy::unwrap_used)]

mod common;

use common::*;
use onav_bus::{Origin, TrialEventKind};
use onav_logger::schema::Channel;
use onav_logger::{read_trial, TrialMeta, TrialWriter, WriterOptions};
use std::path::Path;

/// Writes `ticks` loop ticks of every payload, with a start and a stop event.
fn write_trial(dir: &Path, ticks: u64, options: &WriterOptions) -> std::path::PathBuf {
    let cfg = dir.join("sim.toml");
    std::fs::write(&cfg, "scenario = \"head_on\"\n[loop]\nrate_hz = 100\n").unwrap();
    let meta = TrialMeta::new("head_on").with_config_file(&cfg).unwrap();
    let mut w = TrialWriter::create(dir, &meta, options).unwrap();
    w.write(&event(0, TrialEventKind::Start, Origin::Loop, "go"))
        .unwrap();
    for seq in 0..ticks {
        w.write(&frame(seq)).unwrap();
        w.write(&state(seq)).unwrap();
        w.write(&cmd(seq)).unwrap();
        w.write(&timing(seq)).unwrap();
        w.write(&sent(seq)).unwrap();
        w.maybe_flush(T0 + seq * 10_000_000).unwrap();
    }
    w.write(&event(1, TrialEventKind::Stop, Origin::Loop, "done"))
        .unwrap();
    w.finish().unwrap().path
}

#[test]
fn python_decodes_every_channel_of_a_finished_trial() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_trial(dir.path(), 300, &WriterOptions::default());
    let r = python_report(&path, &[]);
    let ch = &r["channels"];
    for (topic, n) in [
        ("/onav/mocap/frames", 300),
        ("/onav/control/state", 300),
        ("/onav/robot/cmd", 300),
        ("/onav/control/timing", 300),
        ("/onav/trial/events", 2),
        ("/onav/robot/sent", 300),
        ("/cmd_vel", 300),
        ("/tf", 300),
    ] {
        assert_eq!(ch[topic]["count"], n, "{topic}: {}", ch[topic]);
        assert_eq!(ch[topic]["schema_encoding"], "ros2msg");
        assert_eq!(ch[topic]["message_encoding"], "cdr");
        assert_eq!(ch[topic]["seq_gaps"], 0, "{topic}");
        assert_eq!(ch[topic]["log_time_is_stamp"], true, "{topic}");
        assert_eq!(r["summary_counts"][topic], n, "{topic}");
    }
    // NavState: every field, the f64s exactly.
    let s = &ch["/onav/control/state"]["last"];
    let want = state(299);
    assert_eq!(
        ch["/onav/control/state"]["schema"],
        "onav_msgs/msg/NavState"
    );
    assert_eq!(s["seq"], 299);
    assert_eq!(s["stamp_ns"], want.stamp_ns);
    assert_eq!(f64_of(&s["z"]).to_bits(), (0.1f64 + 0.2).to_bits());
    assert_eq!(f64_of(&s["u"]).to_bits(), want.u.to_bits());
    assert_eq!(f64_of(&s["chi"]).to_bits(), want.chi.to_bits());
    assert_eq!(f64_of(&s["phi"]).to_bits(), (1.0f64 / 3.0).to_bits());
    assert_eq!(s["focal_id"], 1);
    assert_eq!(s["mode"], 0);
    assert_eq!(s["candidates"], 1);
    // Twist: linear.x = v, angular.z = omega.
    let t = &ch["/cmd_vel"]["first"];
    assert_eq!(ch["/cmd_vel"]["schema"], "geometry_msgs/msg/Twist");
    assert_eq!(f64_of(&t["linear"]["x"]), 0.75);
    assert_eq!(
        f64_of(&t["angular"]["z"]).to_bits(),
        (0.1f64 + 0.2).to_bits()
    );
    assert_eq!(f64_of(&t["linear"]["y"]), 0.0);
    // Log times: the payloads' stamps plus the trial's one offset, Unix time.
    let offset: i64 = r["metadata"]["onav"]["clock_offset_ns"]
        .as_str()
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(r["log_time_offset"], offset);
    assert!(
        offset > 1_577_836_800_000_000_000,
        "Unix time after 2020: {offset}"
    );
    // TFMessage: one transform per body, child frame = body name, stamp = publish time (Unix).
    let tf = &ch["/tf"]["first"]["transforms"];
    assert_eq!(ch["/tf"]["schema"], "tf2_msgs/msg/TFMessage");
    assert_eq!(tf.as_array().unwrap().len(), 2);
    assert_eq!(tf[0]["child_frame_id"], "jackal");
    assert_eq!(tf[1]["child_frame_id"], "human_1");
    assert_eq!(tf[0]["header"]["frame_id"], "world");
    let stamp = frame(0).publish_time_ns.checked_add_signed(offset).unwrap();
    assert_eq!(tf[0]["header"]["stamp"]["sec"], stamp / 1_000_000_000);
    assert_eq!(tf[0]["header"]["stamp"]["nanosec"], stamp % 1_000_000_000);
    assert_eq!(
        f64_of(&tf[0]["transform"]["translation"]["x"]).to_bits(),
        (0.1f64 + 0.2).to_bits()
    );
    assert_eq!(f64_of(&tf[1]["transform"]["rotation"]["z"]), 1.0);
    assert_eq!(f64_of(&tf[1]["transform"]["rotation"]["w"]), 0.0);
    // MocapFrame: bodies as a sequence of body_count Body, names as strings.
    let f = &ch["/onav/mocap/frames"]["first"];
    assert_eq!(f["body_count"], 2);
    assert_eq!(f["bodies"][1]["name"], "human_1");
    assert_eq!(
        f64_of(&f["bodies"][0]["pos"][0]).to_bits(),
        (0.1f64 + 0.2).to_bits()
    );
    assert_eq!(f["bodies"][0]["quat"].as_array().unwrap().len(), 4);
    // DriveCommand, TickTiming, TrialEvent: every field.
    let sc = &ch["/onav/robot/sent"]["first"];
    assert_eq!(
        ch["/onav/robot/sent"]["schema"],
        "onav_msgs/msg/SentCommand"
    );
    assert_eq!(
        (sc["cmd_tick"].as_u64(), sc["why"].as_u64()),
        (Some(0), Some(0))
    );
    assert_eq!(sc["actuator"], 1);
    let c = &ch["/onav/robot/cmd"]["first"];
    assert_eq!(c["input_frame_number"], 10_000);
    assert_eq!(c["reserved"], 0);
    let tt = &ch["/onav/control/timing"]["last"];
    assert_eq!(tt["publish_ns"], timing(299).publish_ns);
    assert_eq!(tt["input_gaps"], 0);
    let e = &ch["/onav/trial/events"]["last"];
    assert_eq!(
        (e["kind"].as_u64(), e["origin"].as_u64()),
        (Some(4), Some(0))
    );
    assert_eq!(e["reason"], "done");
    // Metadata and the config attachment.
    let md = &r["metadata"];
    assert_eq!(md["onav"]["scenario"], "head_on");
    assert_eq!(md["onav"]["software_version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(md["parameters"]["loop.rate_hz"], "100");
    assert_eq!(md["onav_counts"]["/onav/mocap/frames.written"], "300");
    assert_eq!(md["onav_counts"]["/onav/mocap/frames.drops"], "0");
    assert_eq!(r["attachments"][0]["name"], "sim.toml");
    assert_eq!(r["attachments"][0]["media_type"], "application/toml");

    // The streaming reader gets the same.
    let s = python_report(&path, &["--stream"]);
    assert!(s["error"].is_null(), "{}", s["error"]);
    assert_eq!(s["channels"]["/onav/control/state"]["count"], 300);
}

#[test]
fn a_file_cut_mid_chunk_recovers_its_closed_chunks_in_rust_and_python() {
    let dir = tempfile::tempdir().unwrap();
    let options = WriterOptions {
        chunk_size: 16 * 1024,
        ..WriterOptions::default()
    };
    let path = write_trial(dir.path(), 2000, &options);
    let bytes = std::fs::read(&path).unwrap();
    let total = read_trial(&path).unwrap().messages();
    // Cut at 60 %: inside a chunk (the summary is far smaller than 40 % of the file).
    let cut = dir.path().join("crashed.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();

    let rust = read_trial(&cut).unwrap();
    assert!(!rust.complete);
    assert!(rust.error.is_some());
    let recovered = rust.messages();
    assert!(
        recovered > total / 3 && recovered < total,
        "{recovered} of {total}"
    );
    // What came back is a prefix of the trial, bit for bit.
    for (i, s) in rust.states.iter().enumerate() {
        assert_eq!(*s, state(i as u64));
    }

    let py = python_report(&cut, &["--stream"]);
    assert!(
        !py["error"].is_null(),
        "python should report the truncation"
    );
    let py_total: u64 = py["channels"]
        .as_object()
        .unwrap()
        .values()
        .map(|c| c["count"].as_u64().unwrap())
        .sum();
    assert_eq!(py_total, recovered);
    assert_eq!(
        py["channels"]["/onav/control/state"]["count"].as_u64(),
        Some(rust.counts[Channel::ControlState.index()])
    );
}

/// `rosbags` (its own ros2msg parser, its own CDR) on a finished trial: every channel with the
/// counts our reader gives, the types named as in the file, and the values bit for bit.
fn rosbags_report(file: &Path) -> serde_json::Value {
    let script = workspace().join("tests/py/read_rosbags.py");
    let out = std::process::Command::new(python())
        .arg(&script)
        .arg(file)
        .output()
        .expect("run python");
    assert!(
        out.status.success(),
        "read_rosbags.py failed: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn rosbags_decodes_every_channel_of_a_finished_trial_as_our_reader_does() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_trial(dir.path(), 300, &WriterOptions::default());
    let ours = read_trial(&path).unwrap();
    let r = rosbags_report(&path);
    let ch = &r["channels"];
    for channel in Channel::ALL {
        let n = ours.counts[channel.index()];
        if n == 0 {
            continue;
        }
        let topic = channel.topic();
        assert_eq!(ch[topic]["count"], n, "{topic}: {}", ch[topic]);
        assert_eq!(ch[topic]["msgtype"], channel.schema_name(), "{topic}");
        assert_eq!(ch[topic]["log_times_ascending"], true, "{topic}");
    }
    assert_eq!(ch["/onav/control/goal"]["count"], 300);
    // NavState, the last: the law's floats exactly, the governor's fields too.
    let s = &ch["/onav/control/state"]["last"];
    let want = &ours.states[299];
    assert_eq!(s["seq"], want.seq);
    for (name, value) in [
        ("z", want.z),
        ("u", want.u),
        ("chi", want.chi),
        ("phi", want.phi),
        ("tanh_z", want.tanh_z),
        ("speed_scale", want.speed_scale),
    ] {
        assert_eq!(
            f64_of(&s[name]).to_bits(),
            value.to_bits(),
            "NavState.{name}"
        );
    }
    // What the robot was sent: /cmd_vel from SentCommand.
    let t = &ch["/cmd_vel"]["last"];
    let sent = &ours.sent[299];
    assert_eq!(f64_of(&t["linear"]["x"]).to_bits(), sent.v.to_bits());
    assert_eq!(f64_of(&t["angular"]["z"]).to_bits(), sent.omega.to_bits());
    // /tf: one transform per tracked body, named.
    let tf = &ch["/tf"]["first"]["transforms"];
    assert_eq!(tf[0]["child_frame_id"], "jackal");
    assert_eq!(tf[1]["child_frame_id"], "human_1");
    // MocapFrame's bodies and names, TrialEvent's text.
    let f = &ch["/onav/mocap/frames"]["first"];
    assert_eq!(f["bodies"][1]["name"], "human_1");
    assert_eq!(ch["/onav/trial/events"]["last"]["reason"], "done");
}
