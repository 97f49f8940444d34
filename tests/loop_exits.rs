//! Every exit of the real `onav-loop` commands zero and publishes a Stop event naming why
//! (docs/loop.md, "Every exit commands zero"): SIGINT, SIGTERM and SIGHUP, the duration, the
//! arrival, an error (a failed DriveCommand publish), a panic; and a failed publish of
//! telemetry or an event, a failed receive of the frames or a failed wait on them is counted
//! and reported, never an exit.
//!
//! The error, the panic and the failed publishes are made on purpose by the loop's
//! `fault-injection` feature (`ONAV_LOOP_FAULT`, see `onav_rt_loop::live::fault`): the root
//! package's dev-dependency turns it on for the binaries cargo builds for these tests only.
#![allow(clippy::unwrap_used)]

mod common;
mod support;

use std::time::{Duration, Instant};

use common::{bin, stack_lock, Prefix};
use onav_bus::ipc::Publisher;
use onav_bus::{DriveMode, MocapFrame, TrialEventKind};
use onav_proc::Spec;
use support::{lab_frame, loop_toml, mode, write_file, Probe, Proc, WAIT};

const PERIOD: Duration = Duration::from_millis(10);

/// A loop under test: the process, the test's probe on its outputs, and a source of frames.
struct Drill {
    onav_loop: Proc,
    probe: Probe,
    frames: Publisher<MocapFrame>,
    next_frame: u64,
    // Dropped last: the prefix's files go once every port is closed.
    _dir: tempfile::TempDir,
    _prefix: Prefix,
}

impl Drill {
    /// Starts `onav-loop` on `config` with `args` and `env` under a prefix of its own, READY
    /// awaited, the probe connected.
    fn start(tag: &str, config: &str, args: &[&str], env: &[(&str, &str)]) -> Drill {
        let prefix = Prefix::unique(tag);
        let dir = tempfile::tempdir().unwrap();
        let path = write_file(dir.path(), "loop.toml", config);
        let mut probe = Probe::open(prefix.as_str());
        let frames = probe.bus.mocap_publisher().unwrap();
        let mut spec = Spec::new("loop", bin("onav-loop"))
            .args(["--config", &path])
            .args(args);
        for (k, v) in env {
            spec = spec.env(k, v);
        }
        let mut onav_loop = Proc::start(spec, prefix.as_str());
        onav_loop.wait_ready();
        probe.connect();
        Drill {
            onav_loop,
            probe,
            frames,
            next_frame: 1,
            _dir: dir,
            _prefix: prefix,
        }
    }

    /// Publishes a frame of the robot at the origin and a human ahead every period, taking in
    /// what the loop publishes, until `until` holds (true) or the loop exited or `WAIT`
    /// passed (false).
    fn feed_until(&mut self, mut until: impl FnMut(&Probe) -> bool) -> bool {
        let end = Instant::now() + WAIT;
        let mut frame = lab_frame(1);
        while Instant::now() < end {
            frame.frame_number = self.next_frame;
            self.next_frame += 1;
            self.frames.publish(&mut frame).unwrap();
            let next = Instant::now() + PERIOD;
            while Instant::now() < next {
                self.probe.pump();
                if until(&self.probe) {
                    return true;
                }
                self.probe
                    .cmd
                    .wait(next.saturating_duration_since(Instant::now()))
                    .unwrap();
            }
            if self.onav_loop.try_wait().is_some() {
                self.probe.pump();
                return until(&self.probe);
            }
        }
        false
    }

    /// Feeds frames until the law drives (mode run, v > 0).
    fn until_driving(&mut self) {
        let driving = self.feed_until(|p| {
            p.cmds
                .iter()
                .any(|c| mode(c) == DriveMode::Run && c.v > 0.0)
        });
        assert!(
            driving,
            "the loop never drove: {:?}",
            self.probe.cmds.last()
        );
    }

    /// Feeds frames until the loop exits (bounded), then takes in everything it published.
    fn until_exit(&mut self) -> std::process::ExitStatus {
        let end = Instant::now() + WAIT;
        while self.onav_loop.try_wait().is_none() {
            assert!(
                Instant::now() < end,
                "the loop did not exit within {WAIT:?}"
            );
            self.feed_until(|_| false);
        }
        let status = self.onav_loop.wait_exit(WAIT);
        self.probe.pump();
        status
    }

    /// What every exit must leave: the last command zero (mode hold) after the loop drove, the
    /// last event a Stop whose reason starts with `reason`.
    fn assert_zero_and_stop(&self, reason: &str, what: &str) {
        let last = self.probe.cmds.last().expect("commands");
        assert_eq!(
            (last.v, last.omega, mode(last)),
            (0.0, 0.0, DriveMode::Hold),
            "{what}: the last command is not zero: {last:?}"
        );
        let stop = self.probe.event_log.last().expect("events");
        assert_eq!(
            stop.event_kind(),
            Ok(TrialEventKind::Stop),
            "{what}: the last event is not a Stop: {:?}",
            self.probe.event_log
        );
        assert!(
            stop.reason().starts_with(reason),
            "{what}: Stop says {:?}, not {reason:?}",
            stop.reason()
        );
        assert_eq!(
            self.probe.events_of(TrialEventKind::Stop).len(),
            1,
            "{what}: one Stop"
        );
    }
}

fn driving_loop() -> String {
    loop_toml(100.0, "")
}

#[test]
fn sigint_sigterm_and_sighup_each_stop_the_loop_with_zero_and_a_stop_event() {
    let _stack = stack_lock();
    for (signal, name) in [
        (libc::SIGINT, "SIGINT"),
        (libc::SIGTERM, "SIGTERM"),
        (libc::SIGHUP, "SIGHUP"),
    ] {
        let mut drill = Drill::start(name, &driving_loop(), &[], &[]);
        drill.until_driving();
        drill.onav_loop.signal(signal);
        let status = drill.until_exit();
        assert!(status.success(), "{name}: {status}");
        drill.assert_zero_and_stop("signal", name);
        drill.onav_loop.first_line("stopped: signal");
    }
}

#[test]
fn the_end_of_the_duration_and_the_arrival_stop_the_loop_with_zero_and_a_stop_event() {
    let _stack = stack_lock();
    let mut drill = Drill::start("duration", &driving_loop(), &["--duration", "1"], &[]);
    drill.until_driving();
    assert!(drill.until_exit().success());
    drill.assert_zero_and_stop("duration elapsed", "--duration");

    // The robot stands within the goal radius: arrived at once, stopped 0.2 s later.
    let config =
        "rate_hz = 100.0\nrobot = \"jackal\"\ngoal = [0.1, 0.0]\nstop_after_arrival_s = 0.2\n";
    let mut drill = Drill::start("arrival", config, &[], &[]);
    assert!(drill.until_exit().success());
    assert!(!drill
        .probe
        .events_of(TrialEventKind::GoalReached)
        .is_empty());
    drill.assert_zero_and_stop("goal reached", "arrival");
}

#[test]
fn a_failed_drive_command_ends_the_loop_with_zero_and_a_stop_event_naming_the_error() {
    let _stack = stack_lock();
    let mut drill = Drill::start(
        "cmderror",
        &driving_loop(),
        &[],
        &[("ONAV_LOOP_FAULT", "command@100")],
    );
    drill.until_driving();
    let status = drill.until_exit();
    assert_eq!(status.code(), Some(1), "{status}");
    drill.assert_zero_and_stop("error: cannot send on onav/robot/cmd", "command error");
    let stderr = drill.onav_loop.stderr().text();
    assert!(
        stderr.contains("injected failure at tick 100"),
        "the error is on stderr: {stderr}"
    );
    // Nothing was commanded after the failed tick but the zero (stamped with that tick).
    assert!(drill.probe.cmds.iter().all(|c| c.tick <= 100));
    assert_eq!(drill.probe.cmds.last().unwrap().tick, 100);
}

#[test]
fn a_panic_in_a_tick_still_commands_zero_and_publishes_stop_while_unwinding() {
    let _stack = stack_lock();
    let mut drill = Drill::start(
        "panic",
        &driving_loop(),
        &[],
        &[("ONAV_LOOP_FAULT", "panic@100")],
    );
    drill.until_driving();
    let status = drill.until_exit();
    assert_eq!(status.code(), Some(101), "a panic's exit code: {status}");
    drill.assert_zero_and_stop("panic", "panic");
    let stderr = drill.onav_loop.stderr().text();
    assert!(stderr.contains("injected panic at tick 100"), "{stderr}");
}

#[test]
fn failed_telemetry_event_and_input_operations_are_counted_and_the_loop_drives_on() {
    let _stack = stack_lock();
    let cases = [
        ("state@30x20", "state=20", "NavState publish failed"),
        ("timing@30x20", "timing=20", "TickTiming publish failed"),
        // The first event fails: the Start, at the first valid frame.
        ("event@0", "events=1", "TrialEvent publish failed"),
        ("input@30x40", "input=40", "mocap frame receive failed"),
    ];
    for (fault, count, warning) in cases {
        let mut drill = Drill::start(
            fault.split('@').next().unwrap(),
            &driving_loop(),
            &[],
            &[("ONAV_LOOP_FAULT", fault)],
        );
        drill.until_driving();
        // Past the window of failures the loop is still there, driving.
        let later = drill.feed_until(|p| {
            p.cmds
                .last()
                .is_some_and(|c| c.tick > 80 && mode(c) == DriveMode::Run && c.v > 0.0)
        });
        assert!(
            later,
            "{fault}: the loop did not drive on past the failures"
        );
        if fault.starts_with("input") {
            // Without fresh frames for 400 ms the watchdog tripped, and the loop recovered.
            assert!(
                !drill
                    .probe
                    .events_of(TrialEventKind::FailsafeEntered)
                    .is_empty(),
                "{fault}: no failsafe without input"
            );
        }
        drill.onav_loop.signal(libc::SIGINT);
        let status = drill.until_exit();
        assert!(status.success(), "{fault}: {status}");
        let stderr = drill.onav_loop.stderr().text();
        assert!(stderr.contains(warning), "{fault}: no warning: {stderr}");
        assert!(
            stderr.contains("loop bus faults:") && stderr.contains(count),
            "{fault}: the faults are not summed up ({count}): {stderr}"
        );
        if fault.starts_with("event") {
            // The Start was lost (counted); the Stop is still the last word.
            assert!(drill.probe.events_of(TrialEventKind::Start).is_empty());
        }
        drill.assert_zero_and_stop("signal", fault);
    }
}

#[test]
fn a_failed_wait_on_the_frames_is_counted_and_the_frame_triggered_loop_ticks_on() {
    let _stack = stack_lock();
    let config = loop_toml(100.0, "mode = \"frame-triggered\"\n");
    let mut drill = Drill::start("wait", &config, &[], &[("ONAV_LOOP_FAULT", "wait@30x20")]);
    drill.until_driving();
    let later = drill.feed_until(|p| p.cmds.last().is_some_and(|c| c.tick > 80));
    assert!(later, "the loop did not tick on past the failed waits");
    drill.onav_loop.signal(libc::SIGTERM);
    assert!(drill.until_exit().success());
    let stderr = drill.onav_loop.stderr().text();
    assert!(stderr.contains("wait=20"), "{stderr}");
    drill.assert_zero_and_stop("signal", "wait");
}
