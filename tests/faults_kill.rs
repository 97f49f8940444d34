//! Kill drills (docs/faults.md): `kill -9` of ingest, of the logger and of the loop in the
//! middle of a trial, on the real processes over real iceoryx2 services and real UDP.
//!
//! - ingest, 20 times in a row: the loop fails safe with a zero command within `stale_after` and
//!   one period (measured on the loop's own tick stamps), the log has every failsafe event, and
//!   the restarted ingest's frames bring the loop back with no shared-memory complaints;
//! - the logger, under `onav run`: the loop does not notice (it keeps its period, ticks on, its
//!   commands never stop, no failsafe: on its own stamps; its overruns are printed), the killed
//!   logger's unfinished file gives every message up to its last flush, and the launcher starts
//!   a new logger into a new file;
//! - the loop: the sim Jackal stops within its command timeout, the ROS 2 drive sends zero within
//!   its own and then falls silent (a Cyclone DDS peer in a loopback-only network namespace
//!   listens), and a restarted loop opens the services again and drives.

mod common;
mod support;

use std::time::Duration;

use onav_bus::{DriveMode, TrialEventKind};
use onav_logger::{read_trial, schema::Channel};
use support::*;

const PERIOD_NS: u64 = 10_000_000; // 100 Hz
const STALE_AFTER_NS: u64 = 50_000_000;
const KILLS: usize = 20;

#[test]
fn kill_9_ingest_twenty_times_fails_safe_each_time_and_resumes_after_each_restart() {
    let _stack = common::stack_lock();
    let prefix = Prefix::unique("killingest");
    let dir = tempfile::tempdir().expect("tempdir");
    let port = common::free_udp_port();
    let loop_cfg = write_file(dir.path(), "loop.toml", &loop_toml(100.0, ""));
    let ingest_cfg = write_file(
        dir.path(),
        "ingest.toml",
        &ingest_toml(port, &["jackal", "h1"], ""),
    );
    let out = dir.path().join("trials");
    let out_text = out.to_string_lossy().into_owned();

    let mut probe = Probe::open(prefix.as_str());
    let mut logger = Proc::spawn(
        "logger",
        &bin("onav-logger"),
        &[
            "--out",
            &out_text,
            "--name",
            "killingest",
            "--flush-ms",
            "100",
        ],
        prefix.as_str(),
    );
    let mut onav_loop = start_loop(&loop_cfg, prefix.as_str());
    probe.connect();
    let ingest_args = ["--config", ingest_cfg.as_str()];
    let mut ingest = Proc::spawn("ingest", &bin("onav-ingest"), &ingest_args, prefix.as_str());
    probe.connect();
    let vicon = ViconStream::start(port, 1024, 100.0, lab_frame(1));

    let mut delays_ms = Vec::new();
    let mut resume_ms = Vec::new();
    for round in 0..KILLS {
        // Driving on fresh frames.
        let run = probe
            .cmd_until(WAIT, |c| mode(c) == DriveMode::Run && c.v > 0.0)
            .unwrap_or_else(|| {
                panic!(
                    "round {round}: the loop never drove\n{}",
                    onav_loop.stderr().text()
                )
            });
        let events_before = probe.event_log.len();

        let killed_at = ingest.kill9();
        assert!(
            ingest.error_lines().is_empty(),
            "round {round}: ingest complained: {:?}",
            ingest.error_lines()
        );
        let failsafe = probe
            .cmd_until(WAIT, |c| {
                c.tick > run.tick && mode(c) == DriveMode::Failsafe
            })
            .unwrap_or_else(|| panic!("round {round}: no failsafe after kill -9 ingest"));
        assert_eq!((failsafe.v, failsafe.omega), (0.0, 0.0), "round {round}");
        let trip = trip_delay(&mut probe, failsafe.tick);
        assert!(
            trip.after_ns > STALE_AFTER_NS
                && trip.after_ns <= trip.bound_ns(STALE_AFTER_NS, PERIOD_NS),
            "round {round}: tripped {:.1} ms after the last fresh frame ({trip:?})\n{}",
            trip.after_ns as f64 / 1e6,
            timing_dump(&probe, failsafe.tick)
        );
        let after = trip.after_ns;
        delays_ms.push(after as f64 / 1e6);
        let entered = probe
            .event_until(WAIT, events_before, TrialEventKind::FailsafeEntered)
            .unwrap_or_else(|| panic!("round {round}: no FailsafeEntered event"));
        assert_eq!(entered.reason(), "stale input");
        // While ingest is dead every command is a zero failsafe.
        probe.pump();
        assert!(probe
            .cmds
            .iter()
            .filter(|c| c.tick > failsafe.tick)
            .all(|c| { mode(c) == DriveMode::Failsafe && c.v == 0.0 && c.omega == 0.0 }));

        // Restart: the new ingest opens the bus over the dead one's leftovers and publishes.
        ingest = Proc::spawn("ingest", &bin("onav-ingest"), &ingest_args, prefix.as_str());
        probe.connect();
        let resumed = probe
            .cmd_until(WAIT, |c| c.tick > failsafe.tick && mode(c) == DriveMode::Run)
            .unwrap_or_else(|| {
                panic!(
                    "round {round}: the loop did not resume after the restart\ningest:\n{}\nloop:\n{}",
                    ingest.stderr().text(),
                    onav_loop.stderr().text()
                )
            });
        resume_ms.push((resumed.stamp_ns.saturating_sub(killed_at)) as f64 / 1e6);
        probe
            .event_until(WAIT, events_before, TrialEventKind::FailsafeLeft)
            .unwrap_or_else(|| panic!("round {round}: no FailsafeLeft event"));
    }
    let sent = vicon.stop();
    assert!(
        ingest.error_lines().is_empty(),
        "ingest: {:?}",
        ingest.error_lines()
    );
    let loop_errors = onav_loop.error_lines();
    assert!(loop_errors.is_empty(), "loop: {loop_errors:?}");
    assert_eq!(probe.non_finite_outputs, 0);

    // The trial ends: the loop's Stop closes the file, the logger exits cleanly.
    assert!(onav_loop.interrupt(WAIT).success());
    ingest.interrupt(WAIT);
    probe
        .event_until(WAIT, 0, TrialEventKind::Stop)
        .expect("Stop event");
    let finished = logger
        .wait_line(|l| l.starts_with("FINISHED "), WAIT)
        .expect("the logger finished the trial file");
    let status = logger.interrupt(WAIT);
    assert!(
        status.success(),
        "logger: {status}\n{}",
        logger.stderr().text()
    );
    let path = finished.trim_start_matches("FINISHED ").trim();
    let trial = read_trial(std::path::Path::new(path)).expect("read the trial");
    assert!(trial.complete, "the trial file is finished");
    let kinds = |k: TrialEventKind| {
        trial
            .events
            .iter()
            .filter(|e| e.event_kind() == Ok(k))
            .count()
    };
    assert_eq!(kinds(TrialEventKind::Start), 1);
    assert_eq!(
        kinds(TrialEventKind::FailsafeEntered),
        KILLS,
        "{:?}",
        trial.events
    );
    assert_eq!(kinds(TrialEventKind::FailsafeLeft), KILLS);
    assert_eq!(kinds(TrialEventKind::Stop), 1);
    assert!(trial
        .events
        .iter()
        .filter(|e| e.event_kind() == Ok(TrialEventKind::FailsafeEntered))
        .all(|e| e.reason() == "stale input"));
    // Every loop tick is in the log, each new ingest's frames too (its seq starts again at 0).
    let counts = |c: Channel| trial.counts[c.index()];
    assert_eq!(trial.cmds.len() as u64, counts(Channel::RobotCmd));
    let cmd_seqs: Vec<u64> = trial.cmds.iter().map(|c| c.seq).collect();
    assert!(
        cmd_seqs.windows(2).all(|w| w[1] == w[0] + 1),
        "commands missing from the log"
    );
    // Between two failsafes (and after the last) the log has the frames of the restarted ingest
    // that ended the failsafe (at least `recover_frames` = 3 of them).
    let mut entered: Vec<u64> = trial
        .events
        .iter()
        .filter(|e| e.event_kind() == Ok(TrialEventKind::FailsafeEntered))
        .map(|e| e.stamp_ns)
        .collect();
    entered.push(u64::MAX);
    for (i, w) in entered.windows(2).enumerate() {
        let n = trial
            .frames
            .iter()
            .filter(|f| f.publish_time_ns > w[0] && f.publish_time_ns < w[1])
            .count();
        assert!(
            n >= 3,
            "after failsafe {i}: {n} frames of the restarted ingest in the log"
        );
    }
    eprintln!(
        "kill -9 ingest x{KILLS}: failsafe {:.1}..{:.1} ms after the last fresh frame; \
         driving again {:.0}..{:.0} ms after each kill; {sent} datagrams sent",
        delays_ms.iter().cloned().fold(f64::MAX, f64::min),
        delays_ms.iter().cloned().fold(0.0, f64::max),
        resume_ms.iter().cloned().fold(f64::MAX, f64::min),
        resume_ms.iter().cloned().fold(0.0, f64::max),
    );
}

/// The loop's timing records of the ticks before `tick`, relative to the first, for a failure message.
fn timing_dump(probe: &Probe, tick: u64) -> String {
    let from = tick.saturating_sub(9);
    let t0 = probe.timings.get(&from).map_or(0, |t| t.deadline_ns);
    let ms = |ns: u64| ns.saturating_sub(t0) as f64 / 1e6;
    (from..=tick)
        .filter_map(|k| probe.timings.get(&k))
        .map(|t| {
            format!(
                "tick {} deadline {:.3} wake {:.3} input {:.3} frame published {:.3} overruns {}",
                t.tick,
                ms(t.deadline_ns),
                ms(t.wake_ns),
                ms(t.input_received_ns),
                ms(t.input_published_ns),
                t.overruns
            )
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn kill_9_logger_leaves_the_loop_alone_keeps_its_flushed_messages_and_the_launcher_starts_a_new_file(
) {
    let _stack = common::stack_lock();
    const FLUSH_MS: u64 = 100;
    const WINDOW_NS: u64 = 1_500_000_000;
    let prefix = Prefix::unique("killlogger");
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("trials");
    // The shipped sim lab (sim -> Vicon UDP -> ingest -> loop) on this test's port, the trial
    // ended by `--duration`.
    let stack = common::sim_stack(
        dir.path(),
        "stack.toml",
        common::free_udp_port(),
        &[("stop_after_arrival_s = 1.0", "")],
    );
    let stack = stack.to_string_lossy().into_owned();
    let mut probe = Probe::open(prefix.as_str());
    let mut onav = Proc::spawn_raw(
        "onav",
        &bin("onav"),
        &[
            "run",
            &stack,
            "--duration",
            "6",
            "--out",
            &out.to_string_lossy(),
        ],
        prefix.as_str(),
    );
    let logger_line = onav
        .wait_line(|l| l.contains("[launcher] logger ready (pid"), WAIT)
        .unwrap_or_else(|| panic!("no logger\n{}", onav.stderr().text()));
    let logger_pid: libc::pid_t = logger_line
        .rsplit("pid ")
        .next()
        .and_then(|p| p.trim_end_matches(')').parse().ok())
        .expect("logger pid");
    onav.wait_line(|l| l.contains("[launcher] sim ready"), WAIT)
        .unwrap_or_else(|| panic!("no sim\n{}", onav.stderr().text()));
    probe.connect();

    // Mid-trial: the robot has been driving for a while.
    probe
        .cmd_until(WAIT, |c| mode(c) == DriveMode::Run && c.tick >= 350)
        .expect("the trial runs");
    let killed_at = support::monotonic_now();
    // SAFETY: kill(2) on the logger the launcher started for this test, a standard signal.
    unsafe {
        libc::kill(logger_pid, libc::SIGKILL);
    }
    // Keep reading the bus (the probe must not fall behind) until the launcher ends the run.
    let end = std::time::Instant::now() + Duration::from_secs(40);
    while onav.try_wait().is_none() {
        probe.pump();
        assert!(std::time::Instant::now() < end, "onav run did not end");
        probe.timing.wait(Duration::from_millis(20)).expect("wait");
    }
    // Its output is all there once its pipes reach their end.
    let status = onav.wait_exit(WAIT);
    let died = onav
        .wait_stderr(|l| l.contains("logger died"), Duration::ZERO)
        .unwrap_or_else(|| {
            panic!(
                "the launcher did not see the logger die\n{}",
                onav.stderr().text()
            )
        });
    assert!(died.contains("restarting"), "{died}");
    let readies = onav
        .stdout()
        .all()
        .iter()
        .filter(|l| l.contains("[logger] READY"))
        .count();
    assert_eq!(readies, 2, "the launcher restarted the logger once");
    probe.pump();
    assert!(
        status.success(),
        "onav run: {status}\n{}",
        onav.stderr().text()
    );

    // The loop did not notice, on its own stamps: it kept its period and ticked on, its
    // commands never stopped, and it never went to failsafe (the loop's Stop came at the end of
    // the trial). How many deadlines it missed is printed: a loaded machine can always cause one.
    let before = Ticking::of(&probe, killed_at - WINDOW_NS, killed_at);
    let after = Ticking::of(&probe, killed_at, killed_at + WINDOW_NS);
    before.assert_kept(PERIOD_NS, "before the kill");
    after.assert_kept(PERIOD_NS, "after the kill");
    assert!(probe
        .timings
        .values()
        .any(|t| t.deadline_ns > killed_at + WINDOW_NS));
    // No failsafe either, unless the source itself was late: on a loaded 2-core machine the
    // sim can stall past stale_after (it counts frames sent over a period late), and then the
    // watchdog must trip, whatever the logger does. Such a failsafe is left within 0.5 s.
    let entered = probe.events_of(TrialEventKind::FailsafeEntered);
    if !entered.is_empty() {
        let sim_line = onav
            .stdout()
            .all()
            .iter()
            .chain(onav.stderr().all().iter())
            .find(|l| l.contains("onav-sim live:"))
            .cloned()
            .unwrap_or_default();
        let late: u64 = sim_line
            .split(", ")
            .find_map(|part| part.strip_suffix(" late frames"))
            .and_then(|n| n.parse().ok())
            .unwrap_or(0);
        assert!(
            late > 0,
            "the loop went to failsafe while the sim sent every frame on time: {:?}\n{sim_line}",
            probe.event_log
        );
        let left = probe.events_of(TrialEventKind::FailsafeLeft);
        for e in &entered {
            assert!(
                left.iter()
                    .any(|l| l.stamp_ns >= e.stamp_ns && l.stamp_ns - e.stamp_ns < 500_000_000),
                "a failsafe not left within 0.5 s: {:?}",
                probe.event_log
            );
        }
        println!(
            "the sim was late ({late} frames over a period late): {} brief failsafe(s) on stale input",
            entered.len()
        );
    }
    let (before, after) = (before.overruns, after.overruns);

    // Two files: the killed logger's (unfinished) and the restarted one's (finished).
    let files = common::mcaps_in(&out);
    assert_eq!(files.len(), 2, "{files:?}");
    let (partial, fresh) = if files[0].to_string_lossy().contains("-r1") {
        (&files[1], &files[0])
    } else {
        (&files[0], &files[1])
    };
    assert!(fresh.to_string_lossy().contains("head-on-r1"), "{fresh:?}");

    // The partial file: the streaming reader yields its closed chunks; every command published
    // up to its last flush is there, with no gap, and the loss is at most the flush interval.
    let mut reader =
        onav_logger::TrialReader::open(partial, onav_logger::Select::ALL).expect("open partial");
    let mut cmds = Vec::new();
    for m in reader.by_ref() {
        if let Ok(onav_logger::LoggedMessage::Cmd(c)) = m.map(|m| m.message) {
            cmds.push(c);
        }
    }
    let recovery = reader.recovery().clone();
    assert!(!recovery.complete, "the killed logger's file has no footer");
    assert!(cmds.len() > 100, "{} commands recovered", cmds.len());
    assert!(
        cmds.windows(2).all(|w| w[1].seq == w[0].seq + 1),
        "a gap inside the partial file"
    );
    let last = cmds.last().expect("a command");
    // The timed flush closes a chunk every flush interval: a kill loses what came since the
    // last one, at most one interval. Measured from the kill on the test's clock, one interval
    // more is allowed for the logger's own delays (it takes samples off the bus in batches, and
    // its timer is not a real-time one).
    let lost_ms = killed_at.saturating_sub(last.stamp_ns) as f64 / 1e6;
    assert!(
        lost_ms <= (2 * FLUSH_MS) as f64,
        "the partial file ends {lost_ms:.0} ms before the kill (flush every {FLUSH_MS} ms)"
    );
    // Python's streaming reader agrees.
    let report = common::read_mcap_with_python(partial, &["--stream"]);
    assert_eq!(
        report["channels"]["/onav/robot/cmd"]["count"].as_u64(),
        Some(cmds.len() as u64),
        "{report}"
    );

    // The new file: finished, from the restart to the trial's Stop, no gap.
    let trial = read_trial(fresh).expect("read the new file");
    assert!(trial.complete);
    assert!(trial.cmds.windows(2).all(|w| w[1].seq == w[0].seq + 1));
    assert!(trial
        .events
        .iter()
        .any(|e| e.event_kind() == Ok(TrialEventKind::Stop)));
    let first = trial.cmds.first().expect("commands in the new file");
    eprintln!(
        "kill -9 logger: partial file {} commands, ends {lost_ms:.0} ms before the kill; \
         the new logger records from {:.0} ms after it ({} commands); loop overruns in the 1.5 s before the kill {before}, after it {after}",
        cmds.len(),
        first.stamp_ns.saturating_sub(killed_at) as f64 / 1e6,
        trial.cmds.len()
    );
}

#[test]
fn kill_9_loop_stops_the_sim_jackal_within_its_command_timeout_and_a_new_loop_drives_again() {
    let _stack = common::stack_lock();
    const TIMEOUT_S: f64 = 0.3;
    let prefix = Prefix::unique("killloop");
    let dir = tempfile::tempdir().expect("tempdir");
    let scenario = write_file(
        dir.path(),
        "straight.toml",
        "name = \"straight\"\nperiod_s = 0.01\nduration_s = 60\n\
         [robot]\nstart = [0.0, 0.0]\nheading_deg = 0\ngoal = [30.0, 0.0]\n\
         [mocap]\nrate_hz = 100\nnoise_m = 0.0\nseed = 1\n\
         [[human]]\nstart = [-10.0, 10.0]\ngoal = [-20.0, 10.0]\nspeed = 0.5\n",
    );
    let sim_cfg = write_file(
        dir.path(),
        "sim.toml",
        &format!("scenario = {scenario:?}\nemit = \"bus\"\ncommand_timeout_s = {TIMEOUT_S}\n"),
    );
    let loop_cfg = write_file(
        dir.path(),
        "loop.toml",
        "rate_hz = 100\nrobot = \"jackal\"\ngoal = [30.0, 0.0]\n",
    );
    let mut probe = Probe::open(prefix.as_str());
    probe.keep_frames = true;
    let sim = Proc::spawn(
        "sim",
        &bin("onav-sim"),
        &["live", &sim_cfg],
        prefix.as_str(),
    );
    probe.connect();
    let mut onav_loop = start_loop(&loop_cfg, prefix.as_str());
    probe.connect();

    let robot_x = |f: &onav_bus::MocapFrame| f.body_by_name("jackal").map(|b| b.pos[0]);
    let moving = |probe: &mut Probe, beyond: f64| {
        let end = std::time::Instant::now() + WAIT;
        while std::time::Instant::now() < end {
            probe.pump();
            if probe
                .frames
                .last()
                .and_then(robot_x)
                .is_some_and(|x| x > beyond)
            {
                return;
            }
            probe.mocap.wait(Duration::from_millis(20)).expect("wait");
        }
        panic!("the robot did not pass x = {beyond}");
    };
    moving(&mut probe, 0.3);
    let killed_at = onav_loop.kill9();
    // The loop's last command (its own stamp): whatever it published before it died.
    probe.pump();
    let last_cmd = probe.cmds.last().map(|c| c.stamp_ns).unwrap_or(0);

    // The Jackal stops: find the first frame after which the robot no longer moves, over the
    // next 1.5 s of frames.
    let watch_until = killed_at + 1_500_000_000;
    let end = std::time::Instant::now() + WAIT;
    while probe
        .frames
        .last()
        .is_none_or(|f| f.publish_time_ns < watch_until)
    {
        assert!(
            std::time::Instant::now() < end,
            "the sim stopped publishing"
        );
        probe.mocap.wait(Duration::from_millis(50)).expect("wait");
        probe.pump();
    }
    let after: Vec<&onav_bus::MocapFrame> = probe
        .frames
        .iter()
        .filter(|f| f.publish_time_ns >= last_cmd)
        .collect();
    let final_x = after.last().and_then(|f| robot_x(f)).expect("robot");
    let stopped = after
        .iter()
        .find(|f| robot_x(f) == Some(final_x))
        .expect("a frame at the final pose");
    let stop_s = (stopped.publish_time_ns - last_cmd) as f64 / 1e9;
    // How late the sim itself ran, on its own stamps: a frame's publish stamp minus its place
    // on the sim's grid (`source_time_ns`, from the sim's start), less the least of that over
    // every frame (the grid's start).
    let offset = |f: &onav_bus::MocapFrame| f.publish_time_ns.saturating_sub(f.source_time_ns);
    let grid_start = probe.frames.iter().map(offset).min().expect("frames");
    let sim_late_s = after
        .iter()
        .filter(|f| f.publish_time_ns <= stopped.publish_time_ns)
        .map(|f| offset(f) - grid_start)
        .max()
        .unwrap_or(0) as f64
        / 1e9;
    // Decelerating from 0.7 m/s at the Jackal's 20 m/s^2 takes 35 ms; plus a frame for the
    // sim to see the command, a frame to show the stop, and however late the sim ran.
    assert!(
        stop_s <= TIMEOUT_S + 0.1 + sim_late_s,
        "the robot stopped {stop_s:.3} s after the last command (timeout {TIMEOUT_S} s, the sim \
         {sim_late_s:.3} s late)"
    );
    assert!(
        stop_s >= TIMEOUT_S * 0.9,
        "the robot stopped before the timeout: {stop_s:.3} s"
    );

    // A new loop opens the services over the dead one's and drives the robot again.
    let onav_loop = start_loop(&loop_cfg, prefix.as_str());
    probe.connect();
    probe
        .cmd_until(WAIT, |c| mode(c) == DriveMode::Run && c.v > 0.0)
        .unwrap_or_else(|| panic!("the new loop does not drive\n{}", onav_loop.stderr().text()));
    moving(&mut probe, final_x + 0.2);
    assert!(
        onav_loop.error_lines().is_empty(),
        "{:?}",
        onav_loop.error_lines()
    );
    assert!(sim.error_lines().is_empty(), "{:?}", sim.error_lines());
    eprintln!(
        "kill -9 loop: the sim Jackal stopped {stop_s:.3} s after the last command (timeout \
         {TIMEOUT_S} s; the sim at most {sim_late_s:.3} s late)"
    );
}

/// A sample the DDS peer received: (CLOCK_MONOTONIC at reception, linear.x, angular.z).
type PeerTwist = (u64, f64, f64);

#[test]
fn kill_9_loop_the_ros2_drive_sends_zero_then_silence_and_streams_again_for_a_new_loop() {
    if !common::in_loopback_netns(
        "kill_9_loop_the_ros2_drive_sends_zero_then_silence_and_streams_again_for_a_new_loop",
    ) {
        return;
    }
    let _stack = common::stack_lock();
    const DRIVE_TIMEOUT_S: f64 = 0.25;
    let prefix = Prefix::unique("killloopdrive");
    let dir = tempfile::tempdir().expect("tempdir");
    let mut peer = Proc::start(
        onav_proc::Spec::new("peer", common::python())
            .arg(common::root().join("tests/py/cmd_vel_peer.py"))
            .args(["--topic", "rt/cmd_vel", "--type", "Twist", "--domain", "0"]),
        prefix.as_str(),
    );
    peer.wait_line(|l| l.contains("\"ready\""), Duration::from_secs(30))
        .expect("the cyclonedds peer is ready");
    let scenario = write_file(
        dir.path(),
        "straight.toml",
        "name = \"straight\"\nperiod_s = 0.01\nduration_s = 60\n\
         [robot]\nstart = [0.0, 0.0]\nheading_deg = 0\ngoal = [30.0, 0.0]\n\
         [mocap]\nrate_hz = 100\nnoise_m = 0.0\nseed = 1\n\
         [[human]]\nstart = [-10.0, 10.0]\ngoal = [-20.0, 10.0]\nspeed = 0.5\n",
    );
    let sim_cfg = write_file(
        dir.path(),
        "sim.toml",
        &format!("scenario = {scenario:?}\nemit = \"bus\"\n"),
    );
    let loop_cfg = write_file(
        dir.path(),
        "loop.toml",
        "rate_hz = 100\nrobot = \"jackal\"\ngoal = [30.0, 0.0]\n",
    );
    let drive_cfg = write_file(
        dir.path(),
        "drive.toml",
        &format!(
            "enabled = true\ntopic = \"cmd_vel\"\nmessage = \"Twist\"\ndomain_id = 0\ncommand_timeout_s = {DRIVE_TIMEOUT_S}\n"
        ),
    );
    let mut probe = Probe::open(prefix.as_str());
    let _sim = Proc::spawn(
        "sim",
        &bin("onav-sim"),
        &["live", &sim_cfg],
        prefix.as_str(),
    );
    let drive = Proc::spawn(
        "drive",
        &bin("onav-drive"),
        &["--config", &drive_cfg],
        prefix.as_str(),
    );
    let mut onav_loop = start_loop(&loop_cfg, prefix.as_str());
    probe.connect();

    let twist = |line: &str| -> Option<PeerTwist> {
        let v: serde_json::Value = serde_json::from_str(line).ok()?;
        (v["event"] == "twist").then(|| {
            let bits = |k: &str, i: usize| f64::from_bits(v[k][i].as_u64().unwrap_or(0));
            (
                v["t_ns"].as_u64().unwrap_or(0),
                bits("linear", 0),
                bits("angular", 2),
            )
        })
    };
    let driving = |peer: &mut Proc| {
        peer.wait_line(|l| twist(l).is_some_and(|t| t.1 > 0.0), WAIT)
            .unwrap_or_else(|| panic!("the drive does not stream the loop's commands"))
    };
    driving(&mut peer);
    probe.pump();
    let events_before = probe.event_log.len();
    let _killed_at = onav_loop.kill9();
    // The loop's last command, on its own stamp.
    probe.pump();
    let last_cmd = probe.cmds.last().expect("the loop's commands").stamp_ns;
    // What the peer receives up to the zero (bounded), then for half a second: nothing.
    let mut after: Vec<PeerTwist> = Vec::new();
    while !after.last().is_some_and(|t| t.1 == 0.0 && t.2 == 0.0) {
        let line = peer
            .wait_line(|l| twist(l).is_some(), WAIT)
            .unwrap_or_else(|| panic!("no zero command after the loop died: {after:?}"));
        after.extend(twist(&line));
    }
    let moving_before_zero = after.len() - 1;
    let silence = Duration::from_millis(500);
    let heard = peer.wait_line(|l| twist(l).is_some(), silence);
    assert!(
        heard.is_none(),
        "the drive kept streaming after its zero: {heard:?}"
    );
    // When the drive sent it, on its own stamp (the trial event it publishes as it stops):
    // never before its command timeout, and within it plus a stream period and the same
    // margin as the sim's stop.
    let loss = probe
        .event_where(WAIT, events_before, |e| {
            e.event_kind() == Ok(TrialEventKind::Note) && e.reason().contains("loss of the loop")
        })
        .unwrap_or_else(|| panic!("no loss-of-the-loop event: {:?}", probe.event_log));
    let zero_s = loss.stamp_ns.saturating_sub(last_cmd) as f64 / 1e9;
    assert!(
        zero_s >= DRIVE_TIMEOUT_S,
        "zero came {zero_s:.3} s after the loop's last command, before the timeout ({DRIVE_TIMEOUT_S} s)"
    );
    assert!(
        zero_s <= DRIVE_TIMEOUT_S + 0.1,
        "zero came {zero_s:.3} s after the loop's last command (timeout {DRIVE_TIMEOUT_S} s)"
    );
    // A new loop: the drive streams its commands again.
    let onav_loop = start_loop(&loop_cfg, prefix.as_str());
    driving(&mut peer);
    // The drive says what happened (a warning), and nothing else went wrong.
    let (loss, other): (Vec<String>, Vec<String>) = drive
        .error_lines()
        .into_iter()
        .partition(|l| l.contains("loss of the loop"));
    assert_eq!(loss.len(), 1, "{loss:?}");
    assert!(other.is_empty(), "{other:?}");
    assert!(
        onav_loop.error_lines().is_empty(),
        "{:?}",
        onav_loop.error_lines()
    );
    eprintln!(
        "kill -9 loop: the ROS 2 drive sent zero {zero_s:.3} s after the loop's last command \
         ({moving_before_zero} keep-alives before it), then silence"
    );
}
