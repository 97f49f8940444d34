//! The logger against a bad disk (docs/logging.md, docs/faults.md): a filesystem that fills up
//! mid-trial (a 1 MiB tmpfs the test mounts), one that is full when the footer is written, and
//! a folder it cannot write (a read-only tmpfs).
//! The logger says so clearly and counts, per channel, what it could not record; the loop does
//! not notice. Mounting needs root (as here and in CI); every mount is unmounted whatever happens.

mod common;
mod support;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use onav_bus::{DriveMode, TrialEventKind};
use support::*;

/// A tmpfs mounted for one test, unmounted (lazily, so a straggler cannot keep it) on drop.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(at: &Path, options: &str) -> Tmpfs {
        std::fs::create_dir_all(at).expect("mount point");
        let out = Command::new("mount")
            .args([
                "-t",
                "tmpfs",
                "-o",
                options,
                "onav-test",
                &at.to_string_lossy(),
            ])
            .output()
            .expect("run mount");
        assert!(
            out.status.success(),
            "mount -t tmpfs -o {options} failed (the disk drills need root): {}",
            String::from_utf8_lossy(&out.stderr)
        );
        Tmpfs(at.to_path_buf())
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
    }
}

/// The loop at 100 Hz fed frames on the bus by the test (as a sim would), with the logger on `out`.
struct Bench {
    probe: Probe,
    publisher: onav_bus::Publisher<onav_bus::MocapFrame>,
    onav_loop: Proc,
    next_frame: u64,
}

impl Bench {
    fn start(prefix: &Prefix, dir: &Path) -> Bench {
        let loop_cfg = write_file(dir, "loop.toml", &loop_toml(100.0, ""));
        let mut probe = Probe::open(prefix.as_str());
        let publisher = probe.bus.mocap_publisher().expect("publisher");
        let onav_loop = start_loop(&loop_cfg, prefix.as_str());
        probe.connect();
        Bench {
            probe,
            publisher,
            onav_loop,
            next_frame: 1,
        }
    }

    /// Publishes a frame every 10 ms for `d`, reading the loop's outputs.
    fn run_for(&mut self, d: Duration) {
        let end = Instant::now() + d;
        let mut next = monotonic_now();
        while Instant::now() < end {
            let mut frame = lab_frame(1);
            frame.frame_number = self.next_frame;
            self.next_frame += 1;
            self.publisher.publish(&mut frame).expect("publish");
            next += 10_000_000;
            self.probe.pump_until_ns(next);
        }
        self.probe.pump();
    }

    /// The loop did not notice, on its own stamps, from `from_ns` on: it kept its period and
    /// ticked on (every tick on the bus), its commands never stopped, it never went to failsafe
    /// and drove on every tick. Its overruns are printed, never asserted (a loaded machine can
    /// always cause one).
    fn assert_loop_unaffected(&self, from_ns: u64) {
        assert!(self
            .probe
            .events_of(TrialEventKind::FailsafeEntered)
            .is_empty());
        let after: Vec<_> = self
            .probe
            .cmds
            .iter()
            .filter(|c| c.stamp_ns > from_ns)
            .collect();
        assert!(
            after.len() > 50,
            "{} commands after the disk failed",
            after.len()
        );
        assert!(after.iter().all(|c| mode(c) == DriveMode::Run));
        let to = self
            .probe
            .timings
            .values()
            .next_back()
            .map_or(0, |t| t.deadline_ns);
        let ticking = Ticking::of(&self.probe, from_ns, to);
        ticking.assert_kept(10_000_000, "after the disk failed");
        eprintln!(
            "the loop after the disk failed: {} ticks, {} overruns",
            ticking.ticks, ticking.overruns
        );
    }
}

#[test]
fn a_full_disk_is_reported_with_per_channel_counts_of_what_was_lost_and_the_loop_runs_on() {
    let _stack = common::stack_lock();
    let prefix = Prefix::unique("diskfull");
    let dir = tempfile::tempdir().expect("tempdir");
    let mnt = Tmpfs::mount(&dir.path().join("full"), "size=1m");
    let mut bench = Bench::start(&prefix, dir.path());
    let mut logger = Proc::spawn(
        "logger",
        &bin("onav-logger"),
        &[
            "--out",
            &mnt.0.to_string_lossy(),
            "--name",
            "full",
            "--flush-ms",
            "50",
            "--compression",
            "none",
        ],
        prefix.as_str(),
    );
    bench.probe.connect();
    // Uncompressed, the trial fills 1 MiB in about ten seconds at 100 Hz: leave ~150 KB free.
    let filler = mnt.0.join("filler");
    let mut fill = Vec::new();
    fill.resize(1024 * 1024 - 150 * 1024, 0xAB);
    let _ = std::fs::write(&filler, &fill);
    bench.run_for(Duration::from_millis(300));
    let end = Instant::now() + Duration::from_secs(20);
    while logger
        .wait_stderr(|l| l.contains("ERROR"), Duration::ZERO)
        .is_none()
    {
        assert!(
            Instant::now() < end,
            "the disk never filled\n{}",
            logger.stderr().text()
        );
        bench.run_for(Duration::from_millis(100));
    }
    let failed_at = monotonic_now();
    // The loop runs on for a second with the logger's disk full.
    bench.run_for(Duration::from_secs(1));
    bench.assert_loop_unaffected(failed_at);
    let error = logger
        .wait_stderr(|l| l.contains("ERROR"), Duration::ZERO)
        .expect("error line");
    // ENOSPC, by its number (the OS's text for it is not ours to match).
    assert!(
        error.contains(&format!("(os error {})", libc::ENOSPC)),
        "{error}"
    );
    assert!(
        error.contains("later messages of this trial are counted lost"),
        "{error}"
    );

    // The trial ends: the logger reports the failed file with what it could not record.
    assert!(bench.onav_loop.interrupt(WAIT).success());
    let failed = logger
        .wait_line(|l| l.starts_with("FAILED "), WAIT)
        .unwrap_or_else(|| panic!("no FAILED line\n{}", logger.stdout().text()));
    assert!(failed.contains(&*mnt.0.to_string_lossy()), "{failed}");
    let status = logger.interrupt(WAIT);
    assert_eq!(
        status.code(),
        Some(2),
        "a trial file could not be written completely"
    );
    let counts = Counts::of(&logger);
    let lost = |topic: &str| counts.get(topic, "lost");
    for topic in [
        "/onav/robot/cmd",
        "/onav/control/state",
        "/onav/control/timing",
        "/onav/mocap/frames",
    ] {
        assert!(
            lost(topic) >= 100,
            "{topic}: lost={} (a second of ticks at least)",
            lost(topic)
        );
    }
    // What did get to disk before it filled is still readable.
    let mut reader = onav_logger::TrialReader::open(
        Path::new(failed.trim_start_matches("FAILED ").trim()),
        onav_logger::Select::ALL,
    )
    .expect("open the failed file");
    let read = reader.by_ref().filter(|m| m.is_ok()).count();
    assert!(read > 0, "nothing readable in the failed file");
    eprintln!(
        "disk full: {read} messages readable; {}",
        counts.0.join("; ")
    );
}

/// Writes `path` in 4 KiB blocks until the filesystem is full.
fn fill_up(path: &Path) {
    use std::io::Write;
    let mut file = std::fs::File::create(path).expect("filler");
    let block = [0xABu8; 4096];
    while file.write_all(&block).is_ok() {}
    let _ = file.sync_all();
}

#[test]
fn a_footer_the_full_disk_refuses_fails_the_logger_naming_the_os_error() {
    let prefix = Prefix::new("diskfooter");
    let dir = tempfile::tempdir().expect("tempdir");
    let mnt = Tmpfs::mount(&dir.path().join("footer"), "size=1m");
    // Nothing reaches the disk between the file's head (on disk at READY) and the end of the
    // trial: no timed flush within the test, one open chunk far larger than the trial,
    // uncompressed, so the end writes the whole trial (about 100 KB, beyond any page's slack).
    let mut logger = Proc::spawn(
        "logger",
        &bin("onav-logger"),
        &[
            "--out",
            &mnt.0.to_string_lossy(),
            "--name",
            "footer",
            "--flush-ms",
            "60000",
            "--chunk-kib",
            "16384",
            "--compression",
            "none",
        ],
        prefix.as_str(),
    );
    fill_up(&mnt.0.join("filler"));
    let bus = onav_bus::ipc::Bus::open_with_prefix("footer-test", prefix.as_str()).expect("bus");
    let mut frames = bus.mocap_publisher().expect("publisher");
    let mut states = bus.state_publisher().expect("publisher");
    let start = Instant::now();
    for k in 0..200u64 {
        frames.publish(&mut lab_frame(1)).expect("publish");
        states
            .publish(&mut onav_bus::NavState {
                tick: k,
                ..onav_bus::NavState::default()
            })
            .expect("publish");
        // A publisher's pace (1 kHz), not a synchronisation.
        let next = start + Duration::from_millis(k + 1);
        std::thread::sleep(next.saturating_duration_since(Instant::now()));
    }

    let status = logger.interrupt(WAIT);
    let stdout = logger.stdout().text();
    let stderr = logger.stderr().text();
    assert_eq!(
        status.code(),
        Some(2),
        "the footer could not be written: the file is incomplete\n{stdout}\n{stderr}"
    );
    assert!(stdout.contains("FAILED "), "{stdout}");
    assert!(!stdout.contains("FINISHED "), "{stdout}");
    assert!(stderr.contains("No space left on device"), "{stderr}");
    assert!(stderr.contains("the trial file is incomplete"), "{stderr}");
    assert!(stderr.contains(&*mnt.0.to_string_lossy()), "{stderr}");
    // Only the end failed: every message was accepted, none counted lost.
    assert!(!stderr.contains("counted lost"), "{stderr}");
    let counts: Vec<String> = logger
        .stdout()
        .all()
        .into_iter()
        .filter(|l| l.starts_with("COUNTS "))
        .collect();
    assert_eq!(counts.len(), onav_logger::Channel::ALL.len(), "{stdout}");
    assert!(
        counts.iter().all(|l| field(l, "lost") == Some(0)),
        "{counts:?}"
    );
    let written = |topic: &str| {
        counts
            .iter()
            .find(|l| l.split_whitespace().nth(1) == Some(topic))
            .and_then(|l| field(l, "written"))
    };
    assert!(written("/onav/control/state") > Some(100), "{counts:?}");
}

#[test]
fn an_unwritable_folder_is_refused_at_start_with_a_clear_error_and_the_loop_runs_without_it() {
    let _stack = common::stack_lock();
    let prefix = Prefix::unique("diskro");
    let dir = tempfile::tempdir().expect("tempdir");
    let mnt = Tmpfs::mount(&dir.path().join("ro"), "size=1m,ro");
    let mut bench = Bench::start(&prefix, dir.path());
    let mut logger = Proc::spawn_raw(
        "logger",
        &bin("onav-logger"),
        &["--out", &mnt.0.to_string_lossy(), "--name", "ro"],
        prefix.as_str(),
    );
    let status = logger.wait_exit(WAIT);
    assert_eq!(status.code(), Some(1), "the logger could not start");
    assert!(!logger.stdout().text().contains("READY"));
    let stderr = logger.stderr().text();
    assert!(stderr.contains("cannot create trial file"), "{stderr}");
    assert!(stderr.contains(&*mnt.0.to_string_lossy()), "{stderr}");
    assert!(
        stderr.contains(&format!("(os error {})", libc::EROFS)),
        "EROFS: {stderr}"
    );
    let from = monotonic_now();
    bench.run_for(Duration::from_millis(800));
    bench.assert_loop_unaffected(from);
}
