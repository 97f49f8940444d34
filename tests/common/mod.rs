//! Shared helpers of the workspace integration tests: unique iceoryx2 prefixes, free ports, the Python
//! MCAP reader, bounded waits on child processes.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

/// The workspace root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A unique iceoryx2 prefix for one test (pid + name), so parallel tests and runs never meet.
pub fn unique_prefix(test: &str) -> String {
    let short: String = test
        .chars()
        .filter(|c| c.is_ascii_alphanumeric())
        .take(12)
        .collect();
    format!("onavt{}{}_", std::process::id(), short)
}

/// Removes what iceoryx2 left in /dev/shm and /tmp/iceoryx2 under `prefix`.
pub fn clean_prefix(prefix: &str) {
    for dir in ["/dev/shm", "/tmp/iceoryx2"] {
        if let Ok(entries) = std::fs::read_dir(dir) {
            for e in entries.flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                if name.starts_with(prefix) || name.starts_with(&format!("iox2_{prefix}")) {
                    let _ = std::fs::remove_file(e.path())
                        .or_else(|_| std::fs::remove_dir_all(e.path()));
                }
            }
        }
    }
}

/// A UDP port on 127.0.0.1 that was free a moment ago.
pub fn free_udp_port() -> u16 {
    let s = std::net::UdpSocket::bind("127.0.0.1:0").expect("bind");
    s.local_addr().expect("addr").port()
}

/// The Python with the independent MCAP readers (ONAV_PYTHON, else the workspace venv).
pub fn python() -> PathBuf {
    std::env::var_os("ONAV_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join(".venv/bin/python"))
}

/// Decodes every channel of an MCAP with Python `mcap` + `mcap-ros2-support` (no code of ours) and
/// returns the JSON report of tests/py/read_mcap.py.
pub fn read_mcap_with_python(path: &Path, args: &[&str]) -> serde_json::Value {
    let out = Command::new(python())
        .arg(root().join("tests/py/read_mcap.py"))
        .arg(path)
        .args(args)
        .output()
        .expect("run the Python MCAP reader (make the venv with scripts/test.sh)");
    assert!(
        out.status.success(),
        "python reader failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("reader JSON")
}

/// Waits for a child to exit, up to `limit`; kills it and fails the test past that.
pub fn wait_bounded(child: &mut Child, limit: Duration) -> ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().expect("try_wait") {
            return status;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("process did not exit within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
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

/// Set inside a test's own network namespace, so the re-executed test knows it is there.
pub const NETNS_ENV: &str = "ONAV_TEST_NETNS";

/// Runs the calling test inside its own network namespace with only loopback (up, multicast on): returns
/// true when already inside (run the body), else re-executes this test binary for `name` alone under
/// `unshare -n`, asserts it passed, and returns false. DDS discovery multicasts; no packet of these tests
/// may leave loopback.
pub fn in_loopback_netns(name: &str) -> bool {
    if std::env::var(NETNS_ENV).as_deref() == Ok("1") {
        let dev = std::fs::read_to_string("/proc/self/net/dev").expect("/proc/self/net/dev");
        let names: Vec<&str> = dev
            .lines()
            .skip(2)
            .filter_map(|l| l.split(':').next())
            .map(str::trim)
            .collect();
        assert_eq!(
            names,
            ["lo"],
            "DDS tests run only where loopback is the only interface"
        );
        return true;
    }
    let exe = std::env::current_exe().expect("test binary");
    let mut child = Command::new("unshare")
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
        .spawn()
        .expect("unshare -n (util-linux) and ip (iproute2) are needed, as root");
    let status = wait_bounded(&mut child, Duration::from_secs(240));
    assert!(
        status.success(),
        "{name} inside its network namespace: {status}"
    );
    false
}
