//! The real `onav-loop` binary over real iceoryx2 services: commands from frames, failsafe when the
//! frames stop, resumption when they come back, and a clean stop on SIGTERM.
#![allow(clippy::unwrap_used)]

mod common;
mod support;

use std::time::{Duration, Instant};

use common::{bin, stack_lock, Prefix};
use onav_bus::ipc::{Bus, PREFIX_ENV};
use onav_bus::{
    monotonic_ns, Body, DriveCommand, DriveMode, MocapFrame, TickTiming, TrialEvent, TrialEventKind,
};
use support::{trip_of, write_file, Proc};

const PERIOD_NS: u64 = 10_000_000; // 100 Hz
const STALE_AFTER_NS: u64 = 50_000_000;
const WAIT: Duration = Duration::from_secs(10);

/// Starts `onav-loop` on `config` (written into `dir`) under `prefix`, READY awaited.
fn start_loop(prefix: &Prefix, dir: &tempfile::TempDir, config: &str) -> Proc {
    let path = write_file(dir.path(), "loop.toml", config);
    support::start_loop(&path, prefix.as_str())
}

fn frame(n: u64, robot_tracked: bool) -> MocapFrame {
    let mut frame = MocapFrame::EMPTY;
    frame.frame_number = n;
    let mut robot = Body::tracked(0, "jackal", [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]);
    if !robot_tracked {
        robot.flags = Body::OCCLUDED;
    }
    frame.push(robot);
    frame.push(Body::tracked(
        1,
        "human",
        [6.0, 0.2, 0.0],
        [0.0, 0.0, 0.0, 1.0], // facing -x, towards the robot
    ));
    frame
}

struct Probe {
    cmd: onav_bus::Subscriber<DriveCommand>,
    timing: onav_bus::Subscriber<TickTiming>,
    events: onav_bus::Subscriber<TrialEvent>,
    frames: onav_bus::Publisher<MocapFrame>,
    next_frame: u64,
    timings: std::collections::BTreeMap<u64, TickTiming>,
}

impl Probe {
    /// Looks at every subscriber once, which connects them to the loop's new publishers (see
    /// `onav_bus::ipc` on connecting); done right after READY.
    fn connect(&mut self) {
        self.cmd.has_samples().unwrap();
        self.timing.has_samples().unwrap();
        self.events.has_samples().unwrap();
    }

    /// Publishes a frame every period until `until` says stop (on a command), or `WAIT` passes.
    fn feed_until(
        &mut self,
        tracked: bool,
        mut until: impl FnMut(&DriveCommand) -> bool,
    ) -> DriveCommand {
        let deadline = Instant::now() + WAIT;
        while Instant::now() < deadline {
            self.frames
                .publish(&mut frame(self.next_frame, tracked))
                .unwrap();
            self.next_frame += 1;
            let next_frame_at = monotonic_ns() + PERIOD_NS;
            while monotonic_ns() < next_frame_at {
                let left = Duration::from_nanos(next_frame_at.saturating_sub(monotonic_ns()));
                self.cmd.wait(left).unwrap();
                self.drain_timings();
                while let Some(c) = self.cmd.try_recv().unwrap() {
                    if until(&c) {
                        return c;
                    }
                }
            }
        }
        panic!("no matching command within {WAIT:?}");
    }

    /// Waits (no frames sent) for a command matching `until`.
    fn watch_until(&mut self, mut until: impl FnMut(&DriveCommand) -> bool) -> DriveCommand {
        let deadline = Instant::now() + WAIT;
        while Instant::now() < deadline {
            self.cmd.wait(Duration::from_millis(100)).unwrap();
            self.drain_timings();
            while let Some(c) = self.cmd.try_recv().unwrap() {
                if until(&c) {
                    return c;
                }
            }
        }
        panic!("no matching command within {WAIT:?}");
    }

    fn events_until(&mut self, kind: TrialEventKind) -> TrialEvent {
        let deadline = Instant::now() + WAIT;
        while Instant::now() < deadline {
            self.events.wait(Duration::from_millis(100)).unwrap();
            while let Some(e) = self.events.try_recv().unwrap() {
                if e.event_kind() == Ok(kind) {
                    return e;
                }
            }
        }
        panic!("no {kind:?} event within {WAIT:?}");
    }

    fn drain_timings(&mut self) {
        while let Some(t) = self.timing.try_recv().unwrap() {
            self.timings.insert(t.tick, t);
        }
    }

    /// The timing record of `tick` (the loop publishes it right after the tick's command).
    fn timing_of(&mut self, tick: u64) -> TickTiming {
        let deadline = Instant::now() + WAIT;
        while Instant::now() < deadline {
            self.drain_timings();
            if let Some(t) = self.timings.get(&tick) {
                return *t;
            }
            self.timing.wait(Duration::from_millis(100)).unwrap();
        }
        panic!("no timing for tick {tick}");
    }
}

fn mode(c: &DriveCommand) -> DriveMode {
    c.drive_mode().unwrap()
}

#[test]
fn loop_drives_from_frames_fails_safe_when_they_stop_and_resumes() {
    let _stack = stack_lock();
    let prefix = Prefix::unique("fs");
    let dir = tempfile::tempdir().unwrap();
    let bus = Bus::open_with_prefix("test", prefix.as_str()).unwrap();
    let mut probe = Probe {
        cmd: bus.cmd_subscriber().unwrap(),
        timing: bus.timing_subscriber().unwrap(),
        events: bus.events_subscriber().unwrap(),
        frames: bus.mocap_publisher().unwrap(),
        next_frame: 1,
        timings: Default::default(),
    };
    let mut onav_loop = start_loop(
        &prefix,
        &dir,
        "rate_hz = 100.0\nrobot = \"jackal\"\ngoal = [20.0, 0.0]\nstale_after_s = 0.05\n",
    );
    probe.connect();
    // Connect to the loop's publishers (see onav_bus::ipc on connecting), then look for hold.
    let hold = probe.watch_until(|c| mode(c) == DriveMode::Hold);
    assert_eq!((hold.v, hold.omega), (0.0, 0.0));

    // Frames in: the law drives.
    let run = probe.feed_until(true, |c| mode(c) == DriveMode::Run && c.v > 0.0);
    assert!(run.input_frame_number >= 1);
    probe.events_until(TrialEventKind::Start);

    // Frames stop: failsafe and zero within stale_after + one period of the last frame's arrival.
    let failsafe = probe.watch_until(|c| mode(c) == DriveMode::Failsafe);
    assert_eq!((failsafe.v, failsafe.omega), (0.0, 0.0));
    probe.timing_of(failsafe.tick);
    probe.timing_of(failsafe.tick - 1);
    // On the loop's own stamps (the watchdog's clock): more than stale_after after the tick
    // that took the last frame, and within stale_after + one period (+ a period per missed
    // deadline, + the failsafe tick's own wake-up lateness).
    let trip = trip_of(&probe.timings, failsafe.tick);
    assert!(
        trip.after_ns > STALE_AFTER_NS && trip.after_ns <= trip.bound_ns(STALE_AFTER_NS, PERIOD_NS),
        "tripped {} ms after the last fresh frame ({trip:?})",
        trip.after_ns as f64 / 1e6
    );
    let entered = probe.events_until(TrialEventKind::FailsafeEntered);
    assert_eq!(entered.reason(), "stale input");

    // Frames again: failsafe left after fresh valid frames, the law drives again.
    probe.feed_until(true, |c| mode(c) == DriveMode::Run && c.v > 0.0);
    probe.events_until(TrialEventKind::FailsafeLeft);

    // Robot occluded: failsafe at once.
    probe.feed_until(false, |c| mode(c) == DriveMode::Failsafe);
    assert_eq!(
        probe.events_until(TrialEventKind::FailsafeEntered).reason(),
        "robot not tracked"
    );

    // SIGTERM: zero and Stop first, exit 0.
    onav_loop.signal(libc::SIGTERM);
    let stop = probe.events_until(TrialEventKind::Stop);
    assert_eq!(stop.reason(), "signal");
    let status = onav_loop.wait_exit(WAIT);
    assert!(status.success(), "{status}");
}

#[test]
fn frame_triggered_loop_ticks_on_frames_and_still_fails_safe() {
    let _stack = stack_lock();
    let prefix = Prefix::unique("ft");
    let dir = tempfile::tempdir().unwrap();
    let bus = Bus::open_with_prefix("test", prefix.as_str()).unwrap();
    let mut probe = Probe {
        cmd: bus.cmd_subscriber().unwrap(),
        timing: bus.timing_subscriber().unwrap(),
        events: bus.events_subscriber().unwrap(),
        frames: bus.mocap_publisher().unwrap(),
        next_frame: 1,
        timings: Default::default(),
    };
    let mut onav_loop = start_loop(
        &prefix,
        &dir,
        "rate_hz = 100.0\nmode = \"frame-triggered\"\nrobot = \"jackal\"\ngoal = [20.0, 0.0]\n",
    );
    probe.connect();
    let run = probe.feed_until(true, |c| mode(c) == DriveMode::Run && c.v > 0.0);
    // Each tick is triggered by a frame: its timing shows the frame it was woken by.
    let timing = probe.timing_of(run.tick);
    assert!(timing.input_published_ns > 0);
    assert!(timing.wake_ns >= timing.input_published_ns);
    let failsafe = probe.watch_until(|c| mode(c) == DriveMode::Failsafe);
    assert_eq!((failsafe.v, failsafe.omega), (0.0, 0.0));
    probe.feed_until(true, |c| mode(c) == DriveMode::Run);
    onav_loop.signal(libc::SIGINT);
    probe.events_until(TrialEventKind::Stop);
    assert!(onav_loop.wait_exit(WAIT).success());
}

#[test]
fn a_bad_config_is_refused_naming_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let prefix = Prefix::unique("bad");
    let path = write_file(
        dir.path(),
        "bad.toml",
        "rate_hz = 5000.0\nrobot = \"jackal\"\ngoal = [1.0, 0.0]\n",
    );
    let out = common::run_bounded(
        &bin("onav-loop"),
        &["--config", &path],
        &[(PREFIX_ENV, prefix.as_str())],
        WAIT,
    );
    assert!(!out.status.success());
    assert!(out.stderr.contains("rate_hz"), "{}", out.stderr);
    assert!(!out.stdout.contains("READY"));
}

#[test]
fn at_the_goal_the_loop_commands_zero_arrived_and_stops_after_the_configured_time() {
    let _stack = stack_lock();
    let prefix = Prefix::unique("goal");
    let dir = tempfile::tempdir().unwrap();
    let bus = Bus::open_with_prefix("test", prefix.as_str()).unwrap();
    let mut probe = Probe {
        cmd: bus.cmd_subscriber().unwrap(),
        timing: bus.timing_subscriber().unwrap(),
        events: bus.events_subscriber().unwrap(),
        frames: bus.mocap_publisher().unwrap(),
        next_frame: 1,
        timings: Default::default(),
    };
    // The robot stands within the goal radius (0.2 m) of its goal.
    let mut onav_loop = start_loop(
        &prefix,
        &dir,
        "rate_hz = 100.0\nrobot = \"jackal\"\ngoal = [0.1, 0.0]\nstop_after_arrival_s = 0.2\n",
    );
    probe.connect();
    let arrived = probe.feed_until(true, |c| mode(c) == DriveMode::Arrived);
    assert_eq!((arrived.v, arrived.omega), (0.0, 0.0));
    probe.events_until(TrialEventKind::GoalReached);
    // Still zero and arrived while frames keep coming, until the loop stops itself.
    let stop = loop {
        probe
            .frames
            .publish(&mut frame(probe.next_frame, true))
            .unwrap();
        probe.next_frame += 1;
        probe.cmd.wait(Duration::from_millis(10)).unwrap();
        while let Some(c) = probe.cmd.try_recv().unwrap() {
            if mode(&c) != DriveMode::Hold {
                assert_eq!(mode(&c), DriveMode::Arrived);
                assert_eq!((c.v, c.omega), (0.0, 0.0));
            }
        }
        if let Some(e) = probe.events.try_recv().unwrap() {
            if e.event_kind() == Ok(TrialEventKind::Stop) {
                break e;
            }
        }
    };
    assert_eq!(stop.reason(), "goal reached");
    assert!(onav_loop.wait_exit(WAIT).success());
}
