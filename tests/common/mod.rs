//! Shared helpers of the workspace integration tests: the stack lock, iceoryx2 prefixes that
//! clean up after themselves, free ports, the Python MCAP reader, the loopback-only network
//! namespace, and the stack's binaries as cargo built them.
#![allow(dead_code)]

use std::fs::File;
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use onav_proc::{Output, Process, Spec};

/// A test's own iceoryx2 prefix (`onavt...`, never the default `onav_`): every file iceoryx2
/// keeps under it is removed when it is dropped, a panic included. Declare it before the buses
/// and processes that use it, so it is dropped after them.
#[allow(unused_imports)]
pub use onav_bus::prefix::OwnedPrefix as Prefix;

/// The workspace root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A binary of the stack, as cargo built it for this test run from the current source (cargo
/// rebuilds every binary of this package before it runs its tests, so none can be stale).
pub fn bin(name: &str) -> PathBuf {
    PathBuf::from(match name {
        "onav" => env!("CARGO_BIN_EXE_onav"),
        "onav-loop" => env!("CARGO_BIN_EXE_onav-loop"),
        "onav-ingest" => env!("CARGO_BIN_EXE_onav-ingest"),
        "onav-logger" => env!("CARGO_BIN_EXE_onav-logger"),
        "onav-drive" => env!("CARGO_BIN_EXE_onav-drive"),
        "onav-sim" => env!("CARGO_BIN_EXE_onav-sim"),
        "onav-replay" => env!("CARGO_BIN_EXE_onav-replay"),
        "onav-view" => env!("CARGO_BIN_EXE_onav-view"),
        other => panic!("{other} is not a binary of the onav package"),
    })
}

/// The longest a test waits for the stack lock (another test's whole stack may hold it).
const STACK_LOCK_WAIT: Duration = Duration::from_secs(30 * 60);

/// Held by a test that starts a whole stack, or a real-time process whose deadlines it checks,
/// while it runs: an exclusive `flock` on a file in cargo's target tmp dir, so such tests never
/// run at once, in one test binary or in several (two test runs of one target dir included).
/// Released when dropped (the file is closed).
pub struct StackLock(File);

/// Takes the stack lock (bounded wait); see [`StackLock`].
pub fn stack_lock() -> StackLock {
    let path = Path::new(env!("CARGO_TARGET_TMPDIR")).join("onav-stack.lock");
    let file = File::options()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let end = Instant::now() + STACK_LOCK_WAIT;
    loop {
        // SAFETY: flock(2) on a descriptor `file` owns and keeps open; no memory is involved.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } == 0 {
            return StackLock(file);
        }
        let e = std::io::Error::last_os_error();
        if !matches!(
            e.raw_os_error(),
            Some(libc::EWOULDBLOCK) | Some(libc::EINTR)
        ) {
            panic!("flock {}: {e}", path.display());
        }
        assert!(
            Instant::now() < end,
            "the stack lock {} was not free within {STACK_LOCK_WAIT:?}",
            path.display()
        );
        // No event tells when another process lets go of a flock: look again shortly.
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A UDP port on 127.0.0.1 that was free a moment ago.
pub fn free_udp_port() -> u16 {
    let s = std::net::UdpSocket::bind("127.0.0.1:0").expect("bind");
    s.local_addr().expect("addr").port()
}

/// A TCP port on 127.0.0.1 that was free a moment ago.
pub fn free_tcp_port() -> u16 {
    let s = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
    s.local_addr().expect("addr").port()
}

/// The Python with the independent MCAP readers and `cyclonedds` (ONAV_PYTHON, else the
/// workspace venv).
pub fn python() -> PathBuf {
    match std::env::var_os("ONAV_PYTHON") {
        Some(p) if !p.is_empty() => PathBuf::from(p),
        _ => root().join(".venv/bin/python"),
    }
}

/// Runs one of tests/py's scripts (`script`, with `args`) with [`python`] and returns the JSON
/// it prints.
pub fn python_json(script: &str, args: &[&std::ffi::OsStr]) -> serde_json::Value {
    let out = std::process::Command::new(python())
        .arg(root().join("tests/py").join(script))
        .args(args)
        .output()
        .expect("run the Python MCAP reader (make the venv with scripts/test.sh)");
    assert!(
        out.status.success(),
        "{script} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("the script's JSON")
}

/// Decodes every channel of an MCAP with Python `mcap` + `mcap-ros2-support` (no code of ours) and
/// returns the JSON report of tests/py/read_mcap.py.
pub fn read_mcap_with_python(path: &Path, args: &[&str]) -> serde_json::Value {
    let mut all = vec![path.as_os_str()];
    all.extend(args.iter().map(std::ffi::OsStr::new));
    python_json("read_mcap.py", &all)
}

/// How a bounded run of a binary ended, with everything it printed.
pub struct Ran {
    /// Its exit status.
    pub status: std::process::ExitStatus,
    /// Its stdout (each line ended by a newline).
    pub stdout: String,
    /// Its stderr.
    pub stderr: String,
}

/// Runs `program` with `args` and `env` to its end, bounded by `limit` (killed, and a failed
/// test, past that).
pub fn run_bounded(program: &Path, args: &[&str], env: &[(&str, &str)], limit: Duration) -> Ran {
    let mut spec = Spec::new("run", program)
        .args(args)
        .stdout(Output::keep())
        .stderr(Output::keep());
    for (k, v) in env {
        spec = spec.env(k, v);
    }
    let mut p = Process::spawn(&spec).unwrap_or_else(|e| panic!("{e}"));
    let status = p
        .wait_exit(limit)
        .unwrap_or_else(|e| panic!("{} {args:?}: {e}\n{}", program.display(), p.stderr().text()));
    Ran {
        status,
        stdout: p.stdout().all().iter().map(|l| format!("{l}\n")).collect(),
        stderr: p.stderr().text(),
    }
}

/// `onav run CONFIG --duration 20 --out OUT` under `prefix`, bounded by `limit`; fails the test
/// when it does not succeed.
pub fn onav_run(config: &Path, out: &Path, prefix: &Prefix, limit: Duration) -> Ran {
    let (config, out) = (config.to_string_lossy(), out.to_string_lossy());
    let ran = run_bounded(
        &bin("onav"),
        &["run", &config, "--duration", "20", "--out", &out],
        &[("ONAV_IOX_PREFIX", prefix.as_str())],
        limit,
    );
    assert!(
        ran.status.success(),
        "onav run failed: {}\n{}{}",
        ran.status,
        ran.stdout,
        ran.stderr
    );
    ran
}

/// The MCAP files in a folder.
pub fn mcaps_in(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|r| {
            r.flatten()
                .map(|e| e.path())
                .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// The shipped sim lab (configs/sim.toml) on a UDP port of the test's own (and its live viewer
/// on a free TCP port, never Foxglove's 8765 that a stack on this host may hold), its scenario
/// by absolute path, with `edits` (`(from, to)` text replacements) applied; written to
/// `dir/name`, whose path it returns.
pub fn sim_stack(dir: &Path, name: &str, port: u16, edits: &[(&str, &str)]) -> PathBuf {
    let mut text = std::fs::read_to_string(root().join("configs/sim.toml"))
        .expect("configs/sim.toml")
        .replace("51001", &port.to_string())
        .replace("port = 8765", &format!("port = {}", free_tcp_port()))
        .replace(
            "scenarios/head-on.toml",
            &root()
                .join("configs/scenarios/head-on.toml")
                .to_string_lossy(),
        );
    for (from, to) in edits {
        text = text.replace(from, to);
    }
    let path = dir.join(name);
    std::fs::write(&path, text).expect("write the stack config");
    path
}

/// Set inside a test's own network namespace, so the re-executed test knows it is there.
pub const NETNS_ENV: &str = "ONAV_TEST_NETNS";

/// The network interfaces of this process's network namespace (from `/proc/self/net/dev`,
/// which follows the namespace; `/sys/class/net` shows the namespace sysfs was mounted in).
pub fn interfaces() -> Vec<String> {
    let dev = std::fs::read_to_string("/proc/self/net/dev").expect("/proc/self/net/dev");
    let mut names: Vec<String> = dev
        .lines()
        .skip(2)
        .filter_map(|l| l.split(':').next())
        .map(|n| n.trim().to_owned())
        .collect();
    names.sort();
    names
}

/// The flags of `lo` as `ip` shows them (`LOOPBACK,MULTICAST,UP,...`).
pub fn lo_flags() -> String {
    let out = std::process::Command::new("ip")
        .args(["-o", "link", "show", "lo"])
        .output()
        .expect("ip (iproute2)");
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    text.split('<')
        .nth(1)
        .and_then(|r| r.split('>').next())
        .unwrap_or("")
        .to_owned()
}

/// Runs the calling test inside its own network namespace with only loopback (up, multicast
/// on): returns true when already inside (run the body), else re-executes this test binary for
/// `name` alone under `unshare -n`, asserts it passed, and returns false. DDS discovery
/// multicasts; no packet of these tests may leave loopback.
pub fn in_loopback_netns(name: &str) -> bool {
    if std::env::var(NETNS_ENV).as_deref() == Ok("1") {
        assert_eq!(
            interfaces(),
            ["lo"],
            "DDS tests run only where loopback is the only interface"
        );
        let flags = lo_flags();
        let flags: Vec<&str> = flags.split(',').collect();
        assert!(flags.contains(&"UP"), "lo is up: {flags:?}");
        assert!(
            flags.contains(&"MULTICAST"),
            "lo has multicast on: {flags:?}"
        );
        return true;
    }
    let exe = std::env::current_exe().expect("test binary");
    // The inner test runner's own summary is kept out of this one's output (stderr, with the
    // test's reports and logs, passes through).
    let spec = Spec::new(name, "unshare")
        .args([
            "-n",
            "--",
            "sh",
            "-c",
            "ip link set lo up && ip link set lo multicast on && exec \"$@\"",
            "sh",
        ])
        .arg(&exe)
        .args([name, "--exact", "--nocapture", "--test-threads=1"])
        .env(NETNS_ENV, "1")
        .stdout(Output::keep());
    let mut inner = Process::spawn(&spec)
        .expect("unshare -n (util-linux) and ip (iproute2) are needed, as root");
    let status = inner
        .wait_exit(Duration::from_secs(240))
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(
        status.success(),
        "{name} inside its network namespace: {status}\n{}",
        inner.stdout().text()
    );
    false
}

/// Streams an MCAP file through Foxglove's own reader (tests/node/stream_mcap.mjs: @mcap/core's
/// `McapStreamReader` and @foxglove/rosmsg2-serialization, installed by scripts/test.sh with
/// `npm ci`): the whole file, or its first `cut` bytes for each of `cuts`. One JSON report per
/// stream (see the script's header).
pub fn foxglove_stream(path: &Path, cuts: Option<&[u64]>) -> Vec<serde_json::Value> {
    let node_dir = root().join("tests/node");
    assert!(
        node_dir.join("node_modules/@mcap/core").exists(),
        "Foxglove's reader is not installed: run scripts/test.sh (npm ci in tests/node)"
    );
    let mut command = std::process::Command::new("node");
    command
        .current_dir(&node_dir)
        .arg(node_dir.join("stream_mcap.mjs"))
        .arg(path);
    let cuts_file = tempfile::NamedTempFile::new().expect("a cuts file");
    if let Some(cuts) = cuts {
        let text: String = cuts.iter().map(|c| format!("{c}\n")).collect();
        std::fs::write(cuts_file.path(), text).expect("write the cuts");
        command.arg("--cuts").arg(cuts_file.path());
    }
    let out = command
        .output()
        .expect("run node (Node 20 is on the machine)");
    assert!(
        out.status.success(),
        "stream_mcap.mjs failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON report"))
        .collect()
}

/// The chunk records of an MCAP file's bytes, in file order, read from the record framing (a
/// chunk record cut short by the end of the bytes is left out): where each ends (the offset
/// just past it) and how many messages it holds (decompressed with the `mcap` crate). Panics
/// on a chunk whose length is the placeholder a writer puts down before it knows the length
/// (all `ff` bytes): what a file written with seeking leaves after a crash.
pub fn whole_chunks(bytes: &[u8]) -> Vec<(u64, u64)> {
    use mcap::records::{op, Record};
    let mut out = Vec::new();
    let mut at = 8usize;
    while at + 9 <= bytes.len() {
        let opcode = bytes[at];
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().expect("8 bytes"));
        assert!(
            !(opcode == op::CHUNK && len == u64::MAX),
            "a chunk at byte {at} has the placeholder length (all ff)"
        );
        let Some(end) = (at as u64 + 9).checked_add(len) else {
            break;
        };
        if end > bytes.len() as u64 {
            break;
        }
        if opcode == op::CHUNK {
            let body = &bytes[at + 9..end as usize];
            let Ok(Record::Chunk { header, data }) = mcap::parse_record(opcode, body) else {
                panic!("chunk at byte {at} does not parse")
            };
            let messages = mcap::read::ChunkReader::new(header, &data)
                .expect("a known compression")
                .filter(|r| matches!(r, Ok(Record::Message { .. })))
                .count() as u64;
            out.push((end, messages));
        }
        at = end as usize;
    }
    out
}

/// Messages in the chunks that end at or before `cut` (what a streaming reader can give of
/// the file's first `cut` bytes).
pub fn messages_before(chunks: &[(u64, u64)], cut: u64) -> u64 {
    chunks
        .iter()
        .take_while(|(end, _)| *end <= cut)
        .map(|(_, n)| n)
        .sum()
}
