//! No process of the stack needs root unless its real-time options ask for it, and a refused
//! real-time option is reported, not fatal (docs/loop.md, docs/faults.md). Each process here runs
//! as `nobody` (`setpriv --reuid=65534`), inside a private mount namespace whose
//! `/tmp/iceoryx2` is a fresh world-writable tmpfs: on a host where root already ran an iceoryx2
//! process that folder is root's (mode 0750) and another user could not open the bus at all,
//! which is a deployment rule (run the whole stack as one user), not what is tested here.
//! (The source filter and the length checks are in tests/faults_input.rs and the fuzz targets.)

mod common;
mod support;

use onav_proc::Spec;
use std::os::unix::fs::PermissionsExt;
use std::path::Path;

use support::*;

/// `program args` as `nobody` in its own mount namespace (see the module docs).
fn as_nobody(name: &str, program: &Path, args: &[&str]) -> Spec {
    let mut line = String::from(
        "mount -t tmpfs -o mode=1777,size=16m onav-iox2 /tmp/iceoryx2 && \
         exec setpriv --reuid=65534 --regid=65534 --clear-groups --",
    );
    for a in std::iter::once(program.to_string_lossy().as_ref()).chain(args.iter().copied()) {
        line.push_str(&format!(" '{}'", a.replace('\'', "'\\''")));
    }
    std::fs::create_dir_all("/tmp/iceoryx2").expect("/tmp/iceoryx2");
    Spec::new(name, "unshare").args(["-m", "sh", "-c", &line])
}

/// A folder `nobody` can read (and write).
fn open_dir() -> tempfile::TempDir {
    let dir = tempfile::tempdir().expect("tempdir");
    std::fs::set_permissions(dir.path(), std::fs::Permissions::from_mode(0o1777)).expect("chmod");
    dir
}

#[test]
fn the_loop_runs_unprivileged_and_reports_the_real_time_settings_it_was_refused() {
    let prefix = Prefix::unique("nobodyloop");
    // A CPU this test may run on (its affinity mask; CPU 0 may not be one of them).
    let cpu = *onav_rt::sched::allowed_cpus()
        .expect("sched_getaffinity")
        .last()
        .expect("a CPU");
    let dir = open_dir();
    let cfg = write_file(
        dir.path(),
        "loop.toml",
        &loop_toml(
            100.0,
            &format!("[rt]\nfifo_priority = 50\nmlockall = true\ncpu = {cpu}\n"),
        ),
    );
    let mut p = Proc::start(
        as_nobody(
            "loop",
            &bin("onav-loop"),
            &["--config", &cfg, "--duration", "0.5"],
        ),
        prefix.as_str(),
    );
    p.wait_ready();
    let status = p.wait_exit(WAIT);
    let stdout = p.stdout().text();
    assert!(
        status.success(),
        "{status}\n{stdout}\n{}",
        p.stderr().text()
    );
    let report = stdout
        .lines()
        .find(|l| l.starts_with("rt: "))
        .expect("the rt report line");
    // EPERM, by its number (the OS's text for it is not ours to match).
    assert!(
        report.starts_with("rt: SCHED_FIFO 50 refused (")
            && report.contains(&format!("(os error {}))", libc::EPERM)),
        "the refused FIFO request is reported: {report}"
    );
    // Pinning needs no privilege: it took effect.
    assert!(report.contains(&format!("cpu {cpu} ok")), "{report}");
    assert!(stdout.contains("stopped: duration elapsed"), "{stdout}");
}

#[test]
fn ingest_and_the_logger_run_unprivileged() {
    let prefix = Prefix::unique("nobodyio");
    let dir = open_dir();
    let port = common::free_udp_port();
    let cfg = write_file(
        dir.path(),
        "ingest.toml",
        &ingest_toml(port, &["jackal"], ""),
    );
    std::fs::set_permissions(&cfg, std::fs::Permissions::from_mode(0o644)).expect("chmod");
    let mut ingest = Proc::start(
        as_nobody("ingest", &bin("onav-ingest"), &["--config", &cfg]),
        prefix.as_str(),
    );
    ingest.wait_ready();
    let out = dir.path().join("trials");
    let mut logger = Proc::start(
        as_nobody(
            "logger",
            &bin("onav-logger"),
            &["--out", &out.to_string_lossy(), "--name", "nobody"],
        ),
        prefix.as_str(),
    );
    logger.wait_ready();
    assert!(
        ingest.interrupt(WAIT).success(),
        "{}",
        ingest.stderr().text()
    );
    assert!(
        logger.interrupt(WAIT).success(),
        "{}",
        logger.stderr().text()
    );
    let files = common::mcaps_in(&out);
    assert_eq!(files.len(), 1, "{files:?}");
    let meta = std::fs::metadata(&files[0]).expect("file");
    use std::os::unix::fs::MetadataExt;
    assert_eq!(
        meta.uid(),
        65534,
        "the trial file belongs to the unprivileged user"
    );
}
