//! Bad configuration is refused at start, naming the field (docs/faults.md): table-driven
//! over every field with a bound of every config the stack reads, each case run through the real
//! binary (`onav-loop`, `onav-ingest`, `onav-sim live`, `onav-logger`, `onav run`), which must
//! exit non-zero, never print READY, and name the field on stderr; and through the same binary's
//! `--check`, which must exit 2, naming the field, and open no bus (no iceoryx2 file under the
//! test's prefix). A stack refused by `onav run` leaves nothing in its output folder: every
//! table goes through its process's `--check` before anything starts.

mod common;
mod support;

use onav_proc::Spec;
use std::time::Duration;

use support::*;

/// One refused config: what is wrong, the config text (or flags), and the text stderr must hold.
struct Case {
    what: String,
    text: String,
    names: &'static str,
}

fn case(what: impl Into<String>, text: impl Into<String>, names: &'static str) -> Case {
    Case {
        what: what.into(),
        text: text.into(),
        names,
    }
}

/// Runs `command`, bounded, and checks it refused the config as `c` says.
fn refused(tool: &str, c: &Case, spec: Spec, prefix: &str) -> Option<String> {
    let mut p = Proc::start(spec, prefix);
    let status = p.wait_exit(Duration::from_secs(20));
    let stderr = p.stderr().text();
    let stdout = p.stdout().text();
    if status.success() || status.code().is_none() {
        return Some(format!(
            "{tool}: {}: exit {status}, not refused\n{stderr}",
            c.what
        ));
    }
    if stdout
        .lines()
        .any(|l| l.trim() == "READY" || l.trim() == "ok")
    {
        return Some(format!(
            "{tool}: {}: printed READY or ok before refusing",
            c.what
        ));
    }
    if !stderr.contains(c.names) {
        return Some(format!(
            "{tool}: {}: stderr does not name {:?}:\n{stderr}",
            c.what, c.names
        ));
    }
    None
}

/// Runs `spec` with `--check` added, bounded: it must exit 2, refusing as `c` says, under a
/// prefix of its own that must stay empty (no bus opened).
fn refused_by_check(tool: &str, c: &Case, spec: Spec) -> Option<String> {
    let prefix = Prefix::unique("check");
    let mut p = Proc::start(spec.arg("--check"), prefix.as_str());
    let status = p.wait_exit(Duration::from_secs(20));
    let stderr = p.stderr().text();
    if status.code() != Some(2) {
        return Some(format!(
            "{tool} --check: {}: exit {status}, not 2\n{stderr}",
            c.what
        ));
    }
    if p.stdout().all().iter().any(|l| l.trim() == "ok") {
        return Some(format!("{tool} --check: {}: printed ok", c.what));
    }
    if !stderr.contains(c.names) {
        return Some(format!(
            "{tool} --check: {}: stderr does not name {:?}:\n{stderr}",
            c.what, c.names
        ));
    }
    let files = prefix.files();
    if !files.is_empty() {
        return Some(format!(
            "{tool} --check: {}: opened the bus: {files:?}",
            c.what
        ));
    }
    None
}

fn check_all(failures: Vec<String>, cases: usize) {
    assert!(
        failures.is_empty(),
        "{} of {cases} cases failed:\n{}",
        failures.len(),
        failures.join("\n---\n")
    );
}

const LOOP_BASE: &str = "robot = \"jackal\"\ngoal = [10.0, 0.0]\n";

fn loop_cases() -> Vec<Case> {
    let top = |what: &str, line: &str, names: &'static str| {
        case(what, format!("{LOOP_BASE}{line}\n"), names)
    };
    let nav = |line: &str, names: &'static str| {
        case(
            format!("[nav] {line}"),
            format!("{LOOP_BASE}[nav]\n{line}\n"),
            names,
        )
    };
    let hill = |line: &str, names: &'static str| {
        case(
            format!("[nav] hill {line}"),
            format!("{LOOP_BASE}[nav]\nattention = \"hill\"\n{line}\n"),
            names,
        )
    };
    let rt = |line: &str, names: &'static str| {
        case(
            format!("[rt] {line}"),
            format!("{LOOP_BASE}[rt]\n{line}\n"),
            names,
        )
    };
    vec![
        top("rate above 1 kHz", "rate_hz = 2000.0", "rate_hz"),
        top("rate zero", "rate_hz = 0.0", "rate_hz"),
        top("rate negative", "rate_hz = -10.0", "rate_hz"),
        top("rate nan", "rate_hz = nan", "rate_hz"),
        top("period zero", "period_s = 0.0", "period_s"),
        top("period below 1 ms", "period_s = 0.0005", "period_s"),
        top("period infinite", "period_s = inf", "period_s"),
        top(
            "rate and period",
            "rate_hz = 100.0\nperiod_s = 0.01",
            "rate_hz or period_s",
        ),
        case("robot empty", "robot = \"\"\ngoal = [1.0, 0.0]\n", "robot"),
        case("robot missing", "goal = [1.0, 0.0]\n", "robot"),
        top("human empty", "humans = [\"h1\", \"\"]", "humans[1]"),
        top("human is the robot", "humans = [\"jackal\"]", "humans[0]"),
        case(
            "goal nan",
            "robot = \"jackal\"\ngoal = [nan, 0.0]\n",
            "goal",
        ),
        case("goal missing", "robot = \"jackal\"\n", "goal"),
        top("stale_after zero", "stale_after_s = 0.0", "stale_after_s"),
        top(
            "stale_after negative",
            "stale_after_s = -1.0",
            "stale_after_s",
        ),
        top(
            "stop_after_arrival negative",
            "stop_after_arrival_s = -1.0",
            "stop_after_arrival_s",
        ),
        top("mode unknown", "mode = \"sometimes\"", "mode"),
        top("unknown key", "speed = 1.0", "speed"),
        nav("preset = \"fast\"", "nav.preset"),
        nav("d = 0.0", "nav.d"),
        nav("d = -0.5", "nav.d"),
        nav("alpha = 0.0", "nav.alpha"),
        nav("gamma = -3.0", "nav.gamma"),
        nav("bias = inf", "nav.bias"),
        nav("k = 0.0", "nav.k"),
        nav("beta_deg = 0.0", "nav.beta_deg"),
        nav("beta_deg = 91.0", "nav.beta_deg"),
        nav("speed = 0.0", "nav.speed"),
        nav("speed = 3.0", "nav.speed"),
        nav("tau_u = 0.0", "nav.tau_u"),
        nav("r = -1.0", "nav.r"),
        nav("e_max = 0.0", "nav.e_max"),
        nav("e_max = 701.0", "nav.e_max"),
        nav("u_lo = 0.0", "nav.u_lo"),
        hill("u_lo = -1.0", "nav.u_lo"),
        hill("u_hi = 0.0", "nav.u_hi"),
        hill("n = 0.0", "nav.n"),
        hill("tau_u = 1.0", "nav.tau_u"),
        nav("range_m = 0.0", "nav.range_m"),
        nav("fov_deg = 0.0", "nav.fov_deg"),
        nav("fov_deg = 181.0", "nav.fov_deg"),
        nav("eta_max_deg = 90.0", "nav.eta_max_deg"),
        nav("goal_radius_m = 0.0", "nav.goal_radius_m"),
        nav(
            "goal_line_half_width_m = -1.0",
            "nav.goal_line_half_width_m",
        ),
        nav("v_max = 0.0", "nav.v_max"),
        nav("omega_max = -4.0", "nav.omega_max"),
        nav("accel_max = 0.0", "nav.accel_max"),
        nav("angular_accel_max = nan", "nav.angular_accel_max"),
        nav("attention = \"sigmoid\"", "attention"),
        nav("beta = 45.0", "beta"),
        rt("fifo_priority = 0", "rt.fifo_priority"),
        rt("fifo_priority = 100", "rt.fifo_priority"),
        rt("cpu = 4096", "rt.cpu"),
        rt("realtime = true", "realtime"),
    ]
}

#[test]
fn every_bounded_field_of_the_loop_config_is_refused_by_name() {
    let prefix = Prefix::unique("badloop");
    let dir = tempfile::tempdir().expect("tempdir");
    let cases = loop_cases();
    let mut failures = Vec::new();
    for (i, c) in cases.iter().enumerate() {
        let path = write_file(dir.path(), &format!("loop{i}.toml"), &c.text);
        let spec =
            Spec::new("onav-loop", bin("onav-loop")).args(["--config", &path, "--duration", "0.2"]);
        failures.extend(refused_by_check("onav-loop", c, spec.clone()));
        failures.extend(refused("onav-loop", c, spec, prefix.as_str()));
    }
    check_all(failures, cases.len());
}

fn ingest_cases() -> Vec<Case> {
    let base =
        |line: &str| format!("bind = \"127.0.0.1\"\nbodies = [\"jackal\", \"h1\"]\n{line}\n");
    let c = |what: &str, line: &str, names: &'static str| case(what, base(line), names);
    let vrpn = |what: &str, table: &str, names: &'static str| {
        case(
            what,
            format!("source_kind = \"vrpn\"\nbodies = [\"jackal\"]\n[vrpn]\n{table}\n"),
            names,
        )
    };
    let many: Vec<String> = (0..33).map(|i| format!("\"b{i}\"")).collect();
    vec![
        c("port zero", "port = 0", "port"),
        c("port too large", "port = 70000", "port"),
        c("source unspecified", "source = \"0.0.0.0\"", "source"),
        c("source not an address", "source = \"vicon.lab\"", "source"),
        case("bodies empty", "bodies = []\n", "bodies"),
        case("bodies missing", "port = 51001\n", "bodies"),
        case("33 bodies", format!("bodies = [{}]\n", many.join(", ")), "bodies"),
        case("body name empty", "bodies = [\"jackal\", \"\"]\n", "bodies[1]"),
        case("body name over 24 bytes", "bodies = [\"jackal\", \"a-name-longer-than-24-bytes\"]\n", "bodies[1]"),
        case("body name with NUL", "bodies = [\"jac\\u0000kal\"]\n", "bodies[0]"),
        case("body named twice", "bodies = [\"jackal\", \"h1\", \"jackal\"]\n", "bodies[2]"),
        c("buffer below one datagram", "buffer_size = 100", "buffer_size"),
        c("buffer above 65535", "buffer_size = 70000", "buffer_size"),
        case(
            "buffer too small for the bodies",
            format!(
                "bodies = [{}]\nbuffer_size = 1024\n",
                (0..20).map(|i| format!("\"b{i}\"")).collect::<Vec<_>>().join(", ")
            ),
            "buffer_size",
        ),
        c("stats interval negative", "stats_interval_s = -1.0", "stats_interval_s"),
        c("stats interval nan", "stats_interval_s = nan", "stats_interval_s"),
        c("source kind unknown", "source_kind = \"optitrack\"", "source_kind"),
        c("vrpn without its table", "source_kind = \"vrpn\"", "vrpn"),
        c("unknown key", "prot = 51001", "prot"),
        vrpn("vrpn server empty", "server = \"\"\nsensors = [{ tracker = \"jackal\", body = \"jackal\" }]", "vrpn.server"),
        vrpn("vrpn server port", "server = \"lab:99999\"\nsensors = [{ tracker = \"jackal\", body = \"jackal\" }]", "vrpn.server"),
        vrpn("vrpn no sensors", "server = \"lab\"\nsensors = []", "vrpn.sensors"),
        vrpn("vrpn tracker empty", "server = \"lab\"\nsensors = [{ tracker = \"\", body = \"jackal\" }]", "vrpn.sensors[0].tracker"),
        vrpn("vrpn unknown body", "server = \"lab\"\nsensors = [{ tracker = \"t\", body = \"robot\" }]", "vrpn.sensors[0].body"),
        vrpn(
            "vrpn occluded_after negative",
            "server = \"lab\"\nsensors = [{ tracker = \"t\", body = \"jackal\" }]\noccluded_after_s = -1.0",
            "vrpn.occluded_after_s",
        ),
        vrpn(
            "vrpn unknown key",
            "server = \"lab\"\nsensors = [{ tracker = \"t\", body = \"jackal\" }]\nrate = 1.0",
            "rate",
        ),
    ]
}

#[test]
fn every_bounded_field_of_the_ingest_config_is_refused_by_name() {
    let prefix = Prefix::unique("badingest");
    let dir = tempfile::tempdir().expect("tempdir");
    let cases = ingest_cases();
    let mut failures = Vec::new();
    for (i, c) in cases.iter().enumerate() {
        let path = write_file(dir.path(), &format!("ingest{i}.toml"), &c.text);
        let spec = Spec::new("onav-ingest", bin("onav-ingest")).args(["--config", &path]);
        failures.extend(refused_by_check("onav-ingest", c, spec.clone()));
        failures.extend(refused("onav-ingest", c, spec, prefix.as_str()));
    }
    check_all(failures, cases.len());
}

#[test]
fn every_bounded_field_of_the_sim_live_config_is_refused_by_name() {
    let prefix = Prefix::unique("badsim");
    let dir = tempfile::tempdir().expect("tempdir");
    let scenario = common::root().join("configs/scenarios/head-on.toml");
    let base = |line: &str| {
        format!(
            "scenario = {:?}\nemit = \"vicon-udp\"\n{line}\n",
            scenario.to_string_lossy()
        )
    };
    let c = |what: &str, line: &str, names: &'static str| case(what, base(line), names);
    let cases = vec![
        c(
            "command timeout zero",
            "command_timeout_s = 0.0",
            "command_timeout_s",
        ),
        c(
            "command timeout negative",
            "command_timeout_s = -0.5",
            "command_timeout_s",
        ),
        c(
            "command timeout nan",
            "command_timeout_s = nan",
            "command_timeout_s",
        ),
        c("buffer below one body", "buffer_size = 10", "buffer_size"),
        c("buffer above 65535", "buffer_size = 70000", "buffer_size"),
        c("emit unknown", "emit = \"carrier-pigeon\"", "emit"),
        c("target not an address", "target = \"ingest\"", "target"),
        c("unknown key", "rate_hz = 100", "rate_hz"),
        case("scenario missing", "emit = \"bus\"\n", "scenario"),
        case(
            "scenario file absent",
            "scenario = \"/nonexistent/scenario.toml\"\n",
            "/nonexistent/scenario.toml",
        ),
    ];
    let mut failures = Vec::new();
    for (i, c) in cases.iter().enumerate() {
        let path = write_file(dir.path(), &format!("sim{i}.toml"), &c.text);
        let spec = Spec::new("onav-sim", bin("onav-sim")).args(["live", &path]);
        failures.extend(refused_by_check("onav-sim live", c, spec.clone()));
        failures.extend(refused("onav-sim live", c, spec, prefix.as_str()));
    }
    check_all(failures, cases.len());
}

#[test]
fn every_bounded_logger_flag_is_refused_by_name() {
    let prefix = Prefix::unique("badlogger");
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("trials").to_string_lossy().into_owned();
    let cases = vec![
        case("chunk below 4 KiB", "--chunk-kib 1", "--chunk-kib"),
        case("chunk above 16 MiB", "--chunk-kib 20000", "--chunk-kib"),
        case("flush above a minute", "--flush-ms 70000", "--flush-ms"),
        case("flush negative", "--flush-ms=-1", "--flush-ms"),
        case("queue zero", "--queue 0", "--queue"),
        case("tf frame empty", "--tf-frame=", "--tf-frame"),
        case(
            "compression unknown",
            "--compression brotli",
            "--compression",
        ),
        case(
            "config file absent",
            "--config /nonexistent/stack.toml",
            "/nonexistent/stack.toml",
        ),
        case("unknown flag", "--flush 100", "--flush"),
        case(
            "table file absent",
            "--config-table /nonexistent/logger.toml",
            "/nonexistent/logger.toml",
        ),
    ];
    // `--config-table` files, each refused naming the key.
    let tables = [
        ("table unknown key", "flush = 100\n", "logger.flush"),
        (
            "table value type",
            "flush_ms = \"fast\"\n",
            "logger.flush_ms",
        ),
        (
            "table chunk bound",
            "chunk_size = 1024\n",
            "logger.chunk_size",
        ),
        (
            "table queue bound",
            "queue_capacity = 0\n",
            "logger.queue_capacity",
        ),
        (
            "table compression",
            "compression = \"brotli\"\n",
            "logger.compression",
        ),
    ];
    let mut cases = cases;
    for (i, (what, text, names)) in tables.into_iter().enumerate() {
        let path = write_file(dir.path(), &format!("logger{i}.toml"), text);
        cases.push(case(what, format!("--config-table {path}"), names));
    }
    let mut failures = Vec::new();
    for c in &cases {
        let spec = Spec::new("onav-logger", bin("onav-logger"))
            .args(["--out", &out])
            .args(c.text.split(' '));
        failures.extend(refused_by_check("onav-logger", c, spec.clone()));
        failures.extend(refused("onav-logger", c, spec, prefix.as_str()));
    }
    check_all(failures, cases.len());
}

#[test]
fn every_bounded_field_of_the_stack_file_is_refused_by_the_launcher_by_name() {
    let prefix = Prefix::unique("badstack");
    let dir = tempfile::tempdir().expect("tempdir");
    let port = common::free_udp_port();
    let ingest = format!("[ingest]\nbind = \"127.0.0.1\"\nport = {port}\nbodies = [\"jackal\"]\n");
    let lp = "[loop]\nrobot = \"jackal\"\ngoal = [10.0, 0.0]\n";
    let cases = vec![
        case("name missing", format!("{lp}{ingest}"), "name"),
        case(
            "name with a space",
            format!("name = \"my trial\"\n{lp}{ingest}"),
            "name",
        ),
        case("name not text", format!("name = 3\n{lp}{ingest}"), "name"),
        case(
            "unknown key",
            format!("name = \"t\"\nscenari = \"x\"\n{lp}{ingest}"),
            "scenari",
        ),
        case("loop missing", format!("name = \"t\"\n{ingest}"), "loop"),
        case(
            "loop not a table",
            format!("name = \"t\"\nloop = 1\n{ingest}"),
            "loop",
        ),
        case("no mocap source", format!("name = \"t\"\n{lp}"), "ingest"),
        case(
            "logger unknown key",
            format!("name = \"t\"\n[logger]\nflush = 100\n{lp}{ingest}"),
            "logger.flush",
        ),
        case(
            "logger value type",
            format!("name = \"t\"\n[logger]\nflush_ms = 0.5\n{lp}{ingest}"),
            "logger.flush_ms",
        ),
        case(
            "logger field bound",
            format!("name = \"t\"\n[logger]\nchunk_size = 1024\n{lp}{ingest}"),
            "logger.chunk_size",
        ),
        case(
            "logger key of the old flags",
            format!("name = \"t\"\n[logger]\nchunk_kib = 128\n{lp}{ingest}"),
            "logger.chunk_kib",
        ),
        case(
            "loop field bound",
            format!("name = \"t\"\n{lp}rate_hz = 5000.0\n{ingest}"),
            "rate_hz",
        ),
        case(
            "nav field bound",
            format!("name = \"t\"\n{lp}[loop.nav]\nbeta_deg = 120.0\n{ingest}"),
            "nav.beta_deg",
        ),
        case(
            "ingest field bound",
            format!("name = \"t\"\n{lp}{ingest}buffer_size = 1\n"),
            "buffer_size",
        ),
        case(
            "sim field bound",
            format!(
                "name = \"t\"\n{lp}[sim]\nscenario = {:?}\ncommand_timeout_s = -1.0\n",
                common::root()
                    .join("configs/scenarios/head-on.toml")
                    .to_string_lossy()
            ),
            "command_timeout_s",
        ),
        case(
            "replay rate bound",
            format!("name = \"t\"\n{lp}[replay]\nfile = \"t.mcap\"\nrate_hz = 0.0\n"),
            "rate_hz",
        ),
        case(
            "replay file absent",
            format!("name = \"t\"\n{lp}[replay]\nfile = \"/nonexistent/trial.mcap\"\n"),
            "/nonexistent/trial.mcap",
        ),
        case(
            "view field bound",
            format!("name = \"t\"\n{lp}{ingest}[view]\nclient_queue = 0\n"),
            "view.client_queue",
        ),
        case(
            "view bind not an address",
            format!("name = \"t\"\n{lp}{ingest}[view]\nbind = \"everywhere\"\n"),
            "view.bind",
        ),
        case(
            "duration negative",
            format!("name = \"t\"\n{lp}{ingest}"),
            "--duration",
        ),
    ];
    let mut failures = Vec::new();
    for (i, c) in cases.iter().enumerate() {
        let path = write_file(dir.path(), &format!("stack{i}.toml"), &c.text);
        // Each case's own output folder: nothing may appear in it.
        let out = dir.path().join(format!("trials{i}"));
        let out_text = out.to_string_lossy().into_owned();
        let mut spec = Spec::new("onav", bin("onav")).args([
            "run",
            &path,
            "--out",
            &out_text,
            "--ready-timeout",
            "10",
        ]);
        if c.what == "duration negative" {
            spec = spec.arg("--duration=-1");
        }
        failures.extend(refused_by_check("onav run", c, spec.clone()));
        failures.extend(refused("onav run", c, spec, prefix.as_str()));
        let left: Vec<_> = std::fs::read_dir(&out)
            .map(|d| d.flatten().map(|e| e.path()).collect())
            .unwrap_or_default();
        if !left.is_empty() {
            failures.push(format!("onav run: {}: left {left:?}", c.what));
        }
    }
    check_all(failures, cases.len());
    let files = prefix.files();
    assert!(
        files
            .iter()
            .all(|f| f.to_string_lossy().ends_with(".global_mgmt")),
        "a refused stack started processes on the bus: {files:?}"
    );
}

#[test]
fn every_shipped_stack_and_each_of_its_tables_passes_check_with_no_bus_and_no_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    for stack in ["sim.toml", "sim-ros2.toml", "lab.toml", "lab-vrpn.toml"] {
        let prefix = Prefix::unique("checkok");
        let out = dir.path().join(stack);
        let config = common::root().join("configs").join(stack);
        let ran = common::run_bounded(
            &bin("onav"),
            &[
                "run",
                &config.to_string_lossy(),
                "--out",
                &out.to_string_lossy(),
                "--check",
            ],
            &[("ONAV_IOX_PREFIX", prefix.as_str())],
            Duration::from_secs(60),
        );
        assert!(
            ran.status.success(),
            "{stack}: {}\n{}{}",
            ran.status,
            ran.stdout,
            ran.stderr
        );
        assert!(
            ran.stdout.lines().any(|l| l == "ok"),
            "{stack}: {}",
            ran.stdout
        );
        assert!(
            ran.stdout.contains("[launcher] tables checked: logger, ")
                && ran.stdout.contains(", loop"),
            "{stack}: {}",
            ran.stdout
        );
        assert!(!out.exists(), "{stack}: --check made {}", out.display());
        assert_eq!(prefix.files(), Vec::<std::path::PathBuf>::new(), "{stack}");
    }
}
