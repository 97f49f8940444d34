//! The live view as Foxglove sees it: `onav run configs/sim.toml` with its viewer on, read by
//! Foxglove's own WebSocket client library (`@foxglove/ws-protocol`'s FoxgloveClient, every
//! message decoded by `@foxglove/rosmsg2-serialization`: tests/node/view_client.mjs, no code of
//! ours), compared with the trial file of the same run read by Python's `mcap`; and a viewer
//! that stops reading, which loses its own messages (counted) and nobody else's.
//!
//! Node 20 and `npm ci` in tests/node (scripts/test.sh does it) are needed.

mod common;

use common::*;
use onav_proc::{Output, Process, Spec};
use serde_json::Value;
use std::path::Path;
use std::time::Duration;

/// The viewer's port in a stack file written by [`sim_stack`].
fn view_port(cfg: &Path) -> u16 {
    let text = std::fs::read_to_string(cfg).expect("stack file");
    let table: toml::Table = toml::from_str(&text).expect("stack TOML");
    table["view"]["port"].as_integer().expect("[view] port") as u16
}

/// tests/node/view_client.mjs on `url` (started before the stack: it retries until the viewer
/// listens).
fn node_client(url: &str, extra: &[&str]) -> Process {
    let script = root().join("tests/node/view_client.mjs");
    assert!(
        root()
            .join("tests/node/node_modules/@foxglove/ws-protocol")
            .exists(),
        "run `npm ci` in tests/node first (scripts/test.sh does)"
    );
    let spec = Spec::new("node", "node")
        .arg(script)
        .arg(url)
        .args(extra)
        .stdin_piped()
        .stdout(Output::keep())
        .stderr(Output::keep());
    Process::spawn(&spec).expect("node (Node 20) on PATH")
}

/// The client's JSON report once the server closed the connection.
fn client_report(client: &mut Process) -> Value {
    client.close_stdin();
    let status = client
        .wait_exit(Duration::from_secs(60))
        .unwrap_or_else(|e| panic!("the node client did not end: {e}"));
    let lines = client.stdout().all();
    assert!(
        status.success(),
        "node client: {status}\n{lines:?}\n{}",
        client.stderr().text()
    );
    let json = lines
        .iter()
        .rev()
        .find(|l| l.starts_with('{'))
        .unwrap_or_else(|| panic!("no report from the node client: {lines:?}"));
    serde_json::from_str(json).expect("the client's JSON")
}

#[test]
fn foxglove_s_own_client_receives_every_channel_of_the_trial_file_live() {
    let _stack = stack_lock();
    let prefix = Prefix::unique("viewlive");
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("trials");
    let cfg = sim_stack(dir.path(), "sim.toml", free_udp_port(), &[]);
    let url = format!("ws://127.0.0.1:{}", view_port(&cfg));
    let mut client = node_client(&url, &[]);
    let log = onav_run(&cfg, &out, &prefix, Duration::from_secs(90)).stdout;
    let live = client_report(&mut client);

    let files = mcaps_in(&out);
    assert_eq!(files.len(), 1, "one MCAP for the trial: {files:?}\n{log}");
    let recorded = read_mcap_with_python(&files[0], &[]);
    let recorded = recorded["channels"].as_object().expect("channels");
    let live = live["channels"].as_object().expect("live channels");
    let mut topics: Vec<&String> = recorded.keys().collect();
    topics.sort();
    let mut live_topics: Vec<&String> = live.keys().collect();
    live_topics.sort();
    assert_eq!(
        live_topics, topics,
        "the viewer advertises the trial file's topics"
    );
    for topic in topics {
        let (rec, got) = (&recorded[topic], &live[topic]);
        assert_eq!(got["schema_name"], rec["schema"], "{topic}: schema name");
        assert_eq!(got["schema_encoding"], "ros2msg", "{topic}");
        assert_eq!(got["encoding"], "cdr", "{topic}");
        assert_eq!(
            got["decode_errors"], 0,
            "{topic}: messages Foxglove cannot decode"
        );
        let (n_rec, n_got) = (
            rec["count"].as_u64().expect("count"),
            got["count"].as_u64().expect("count"),
        );
        assert!(n_rec > 0, "{topic}: nothing recorded");
        eprintln!("{topic}: live {n_got} of {n_rec} recorded");
        assert!(
            n_got as f64 >= 0.95 * n_rec as f64,
            "{topic}: the viewer delivered {n_got} of the {n_rec} messages the trial file holds\n{log}"
        );
    }
}

/// `[launcher]`-forwarded lines of one process, `[name] ...`, without the prefix.
fn lines_of<'a>(log: &'a str, name: &str) -> Vec<&'a str> {
    let tag = format!("[{name}] ");
    log.lines().filter_map(|l| l.strip_prefix(&tag)).collect()
}

/// `key=N` in a line.
fn field(line: &str, key: &str) -> u64 {
    line.split_whitespace()
        .find_map(|w| w.strip_prefix(&format!("{key}=")))
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no {key}= in {line:?}"))
}

#[test]
fn a_viewer_that_stops_reading_loses_its_own_messages_counted_and_nobody_else_s() {
    let _stack = stack_lock();
    let prefix = Prefix::unique("viewstall");
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("trials");
    // A short queue, so a stalled client's losses show within the trial.
    let cfg = sim_stack(
        dir.path(),
        "sim.toml",
        free_udp_port(),
        &[("[view]", "[view]\nclient_queue = 8")],
    );
    let url = format!("ws://127.0.0.1:{}", view_port(&cfg));
    let mut client = node_client(&url, &["--stall"]);
    let log = onav_run(&cfg, &out, &prefix, Duration::from_secs(90)).stdout;
    let _ = client_report(&mut client);

    // The viewer counted what the stalled client lost.
    let view = lines_of(&log, "view");
    let clients: Vec<&&str> = view
        .iter()
        .filter(|l| l.starts_with("VIEW client") && l.contains("dropped="))
        .collect();
    assert_eq!(clients.len(), 1, "one client: {view:?}");
    let dropped = field(clients[0], "dropped");
    assert!(dropped > 0, "the stalled client lost nothing? {view:?}");

    // The logger lost nothing, and the loop published every tick.
    let counts: Vec<&str> = lines_of(&log, "logger")
        .into_iter()
        .filter(|l| l.starts_with("COUNTS "))
        .collect();
    assert_eq!(counts.len(), onav_logger::Channel::ALL.len(), "{log}");
    for line in &counts {
        assert_eq!(field(line, "drops"), 0, "the logger dropped: {line}");
        assert_eq!(field(line, "lost"), 0, "the logger lost: {line}");
    }
    let files = mcaps_in(&out);
    let recorded = read_mcap_with_python(&files[0], &["--all"]);
    let timings = recorded["channels"]["/onav/control/timing"]["messages"]
        .as_array()
        .expect("timings");
    let ticks: Vec<u64> = timings
        .iter()
        .map(|m| m["tick"].as_u64().expect("tick"))
        .collect();
    assert!(ticks.len() > 100);
    assert!(ticks.windows(2).all(|w| w[1] == w[0] + 1), "ticks missing");
    let overruns = |m: &Value| m["overruns"].as_u64().expect("overruns");
    eprintln!(
        "stalled viewer: {dropped} frames dropped for it; the loop's overruns over the trial: {}",
        overruns(&timings[timings.len() - 1]) - overruns(&timings[0])
    );
}
