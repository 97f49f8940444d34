//! `onav-drive` against a DDS peer we did not write (Cyclone DDS from PyPI), each test in its
//! own network namespace with only loopback, fed DriveCommands over the bus as the loop would.
#![allow(clippy::unwrap_used)]

mod common;
mod drive_support;
use drive_support as support;

use std::time::Duration;

use onav_bus::DriveMode;
use support::{in_loopback_netns, prefix, report, DriveProcess, FakeLoop, Peer, Sample, WAIT};

const LOOP_PERIOD: Duration = Duration::from_millis(10);

/// Awkward f64 values: each must come out bit for bit.
const VALUES: [(f64, f64); 5] = [
    (0.1 + 0.2, -0.0),
    (1.0 / 3.0, std::f64::consts::FRAC_1_SQRT_2),
    (0.123_456_789_012_345_67, -1.234_567_890_123_456_7),
    (-0.25, 2.0e-300),
    (1.5, -3.999_999_999_999_999),
];

fn table(extra: &str) -> String {
    format!("enabled = true\nrate_hz = 50\ncommand_timeout_s = 1.0\naccel_max = 1000.0\nangular_accel_max = 1000.0\n{extra}")
}

fn exactly(s: &Sample, (v, omega): (f64, f64)) -> bool {
    let (sv, so) = s.v_omega();
    sv.to_bits() == v.to_bits() && so.to_bits() == omega.to_bits()
}

#[test]
fn the_peer_receives_the_commands_bit_for_bit_at_the_stream_rate() {
    if !in_loopback_netns("the_peer_receives_the_commands_bit_for_bit_at_the_stream_rate") {
        return;
    }
    let _stack = common::stack_lock();
    let prefix = prefix("exact");
    let mut peer = Peer::start("rt/cmd_vel", "Twist", 0);
    let drive = DriveProcess::start(&prefix, &table(""));
    let mut fake = FakeLoop::open(&prefix);

    for value in VALUES {
        let got = fake.stream_until(
            &mut peer,
            (value.0, value.1, DriveMode::Run),
            LOOP_PERIOD,
            WAIT,
            |s| exactly(s, value),
        );
        let last = got.last().expect("a sample");
        assert_eq!(last.linear[1..], [0.0, 0.0], "only linear.x moves");
        assert_eq!(last.angular[..2], [0.0, 0.0], "only angular.z turns");
        // Every sample is a commanded value (no value the loop did not send).
        for s in &got {
            assert!(
                s.is_zero() || VALUES.iter().any(|v| exactly(s, *v)),
                "unexpected {s:?}"
            );
        }
    }

    // The loop goes quiet (but within the timeout): the drive keeps streaming the last value
    // at rate_hz (50 Hz), so twist_mux never times out.
    let window = Duration::from_millis(600);
    let kept = peer.samples_for(window);
    let last = VALUES[VALUES.len() - 1];
    assert!(kept.iter().all(|s| exactly(s, last)), "{kept:?}");
    let gaps: Vec<f64> = kept
        .windows(2)
        .map(|w| (w[1].t_ns - w[0].t_ns) as f64 * 1e-9)
        .collect();
    let worst = gaps.iter().cloned().fold(0.0, f64::max);
    report(&format!(
        "keep-alive: {} samples in {window:?} at rate_hz 50 (expected ~30), largest gap {:.1} ms",
        kept.len(),
        worst * 1e3
    ));
    assert!(
        kept.len() >= 15,
        "{} keep-alives in {window:?} at 50 Hz",
        kept.len()
    );
    assert!(worst < 0.25, "a {worst} s gap would let twist_mux time out");

    let (status, lines) = drive.interrupt();
    assert!(status.is_some_and(|s| s.success()), "{status:?}");
    assert!(
        lines.iter().any(|l| l.starts_with("onav-drive stats:")),
        "{lines:?}"
    );
    peer.stop();
}

#[test]
fn a_failsafe_command_is_zero_within_one_period_and_stays_zero() {
    if !in_loopback_netns("a_failsafe_command_is_zero_within_one_period_and_stays_zero") {
        return;
    }
    let _stack = common::stack_lock();
    let prefix = prefix("failsafe");
    let mut peer = Peer::start("rt/cmd_vel", "Twist", 0);
    // rate_hz 100: one stream period is 10 ms.
    let drive = DriveProcess::start(&prefix, "enabled = true\n");
    let mut fake = FakeLoop::open(&prefix);
    let moving = (0.5, 0.25);
    fake.stream_until(
        &mut peer,
        (0.5, 0.25, DriveMode::Run),
        LOOP_PERIOD,
        WAIT,
        |s| exactly(s, moving),
    );

    // The watchdog trips: the loop's command says failsafe (its v and omega are not zero, to
    // show that the drive zeroes by mode, not by value).
    let t_failsafe = fake.send(0.5, 0.25, DriveMode::Failsafe);
    let before_zero = peer.samples_until(WAIT, Sample::is_zero);
    let zero = before_zero.last().expect("the zero");
    let late: Vec<&Sample> = before_zero
        .iter()
        .filter(|s| s.t_ns > t_failsafe && !s.is_zero())
        .collect();
    report(&format!(
        "failsafe -> zero at the peer: {:.3} ms ({} moving sample(s) still in flight)",
        zero.t_ns.saturating_sub(t_failsafe) as f64 * 1e-6,
        late.len()
    ));
    // Within one period: at most the one sample that was already on its way.
    assert!(
        late.len() <= 1,
        "moving samples after the failsafe: {late:?}"
    );

    // The failsafe lasts: zeros keep streaming, nothing else.
    let mut zeros = Vec::new();
    for _ in 0..30 {
        fake.send(0.5, 0.25, DriveMode::Failsafe);
        zeros.extend(peer.samples_for(LOOP_PERIOD));
    }
    assert!(
        zeros.len() >= 10,
        "{} zeros while the failsafe lasted",
        zeros.len()
    );
    assert!(zeros.iter().all(Sample::is_zero), "{zeros:?}");

    // Hold and arrived are stops too.
    for mode in [
        DriveMode::Run,
        DriveMode::Hold,
        DriveMode::Run,
        DriveMode::Arrived,
    ] {
        let want = if mode == DriveMode::Run {
            moving
        } else {
            (0.0, 0.0)
        };
        fake.stream_until(&mut peer, (0.5, 0.25, mode), LOOP_PERIOD, WAIT, |s| {
            exactly(s, want)
        });
    }
    let (status, _) = drive.interrupt();
    assert!(status.is_some_and(|s| s.success()), "{status:?}");
    peer.stop();
}

#[test]
fn sigint_sends_zero_then_exits_0() {
    if !in_loopback_netns("sigint_sends_zero_then_exits_0") {
        return;
    }
    let _stack = common::stack_lock();
    let prefix = prefix("sigint");
    let mut peer = Peer::start("rt/cmd_vel", "Twist", 0);
    let drive = DriveProcess::start(&prefix, &table(""));
    let mut fake = FakeLoop::open(&prefix);
    fake.stream_until(
        &mut peer,
        (0.4, -0.3, DriveMode::Run),
        LOOP_PERIOD,
        WAIT,
        |s| exactly(s, (0.4, -0.3)),
    );
    let (status, lines) = drive.interrupt();
    assert!(status.is_some_and(|s| s.success()), "{status:?}");
    assert!(
        lines.iter().any(|l| l.starts_with("onav-drive stats:")),
        "{lines:?}"
    );
    // The last thing the robot hears is a zero.
    let rest = peer.samples_until(WAIT, Sample::is_zero);
    assert!(rest.last().is_some_and(Sample::is_zero));
    let after = peer.samples_for(Duration::from_millis(300));
    assert!(
        after.is_empty(),
        "samples after the shutdown zero: {after:?}"
    );
    peer.stop();
}

#[test]
fn loss_of_the_loop_sends_zero_then_silence_and_the_stream_resumes() {
    if !in_loopback_netns("loss_of_the_loop_sends_zero_then_silence_and_the_stream_resumes") {
        return;
    }
    let _stack = common::stack_lock();
    let prefix = prefix("loss");
    let mut peer = Peer::start("rt/cmd_vel", "Twist", 0);
    let drive = DriveProcess::start(
        &prefix,
        "enabled = true\nrate_hz = 100\ncommand_timeout_s = 0.25\n",
    );
    let mut fake = FakeLoop::open(&prefix);
    let moving = (0.3, 0.1);
    fake.stream_until(
        &mut peer,
        (0.3, 0.1, DriveMode::Run),
        LOOP_PERIOD,
        WAIT,
        |s| exactly(s, moving),
    );
    // The loop dies: nothing more on onav/robot/cmd.
    let t_last = fake.send(0.3, 0.1, DriveMode::Run);
    let until_zero = peer.samples_until(WAIT, Sample::is_zero);
    let zero = until_zero.last().expect("zero");
    let kept = &until_zero[..until_zero.len() - 1];
    assert!(kept.iter().all(|s| exactly(s, moving)), "{kept:?}");
    let after_s = zero.t_ns.saturating_sub(t_last) as f64 * 1e-9;
    report(&format!(
        "loss of the loop: {} keep-alives, then zero {after_s:.3} s after the last command (timeout 0.25 s)",
        kept.len()
    ));
    assert!(
        after_s >= 0.25,
        "zero after {after_s} s, before the timeout"
    );
    // Then silence.
    let silence = peer.samples_for(Duration::from_millis(500));
    assert!(
        silence.is_empty(),
        "samples after the loss zero: {silence:?}"
    );

    // The loop comes back: the stream resumes (ramped from rest, here within the limits).
    fake.stream_until(
        &mut peer,
        (0.1, 0.1, DriveMode::Run),
        LOOP_PERIOD,
        WAIT,
        |s| exactly(s, (0.1, 0.1)),
    );
    let (status, _) = drive.interrupt();
    assert!(status.is_some_and(|s| s.success()), "{status:?}");
    peer.stop();
}

#[test]
fn twist_stamped_goes_out_under_the_robot_namespace() {
    if !in_loopback_netns("twist_stamped_goes_out_under_the_robot_namespace") {
        return;
    }
    let _stack = common::stack_lock();
    let prefix = prefix("stamped");
    // Domain 3: the drive must join the configured domain to be heard at all.
    let mut peer = Peer::start("rt/j100_0000/cmd_vel", "TwistStamped", 3);
    let drive = DriveProcess::start(
        &prefix,
        &table("namespace = \"j100_0000\"\nmessage = \"TwistStamped\"\nframe_id = \"base_link\"\ndomain_id = 3\n"),
    );
    let mut fake = FakeLoop::open(&prefix);
    for value in VALUES {
        let got = fake.stream_until(
            &mut peer,
            (value.0, value.1, DriveMode::Run),
            LOOP_PERIOD,
            WAIT,
            |s| exactly(s, value),
        );
        let last = got.last().expect("sample");
        assert_eq!(last.frame_id.as_deref(), Some("base_link"));
        let (sec, nanosec) = last.stamp.expect("a header stamp");
        let wall = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .expect("clock")
            .as_secs_f64();
        let stamp = sec as f64 + nanosec as f64 * 1e-9;
        assert!(nanosec < 1_000_000_000);
        assert!(
            (wall - stamp).abs() < 5.0,
            "stamp {stamp} vs wall clock {wall}"
        );
    }
    let (status, _) = drive.interrupt();
    assert!(status.is_some_and(|s| s.success()), "{status:?}");
    let rest = peer.samples_until(WAIT, Sample::is_zero);
    assert!(rest.last().is_some_and(Sample::is_zero));
    peer.stop();
}

#[test]
fn a_stale_command_handed_over_as_history_is_not_replayed() {
    if !in_loopback_netns("a_stale_command_handed_over_as_history_is_not_replayed") {
        return;
    }
    let _stack = common::stack_lock();
    let prefix = prefix("history");
    let mut peer = Peer::start("rt/cmd_vel", "Twist", 0);
    // The loop sends one command and stalls; the bus keeps it as history for late subscribers.
    let mut fake = FakeLoop::open(&prefix);
    let sent = fake.send(0.7, 0.7, DriveMode::Run);
    // Let it age past the timeout (the age is the condition under test, not a synchronisation).
    let timeout_s = 0.5;
    while (onav_bus::monotonic_ns() - sent) as f64 * 1e-9 < 2.0 * timeout_s {
        std::thread::sleep(Duration::from_millis(10));
    }
    let drive = DriveProcess::start(
        &prefix,
        &format!("enabled = true\ncommand_timeout_s = {timeout_s}\n"),
    );
    // The drive gets the old command as history.
    fake.hand_over_history();
    let replayed = peer.samples_for(Duration::from_millis(700));
    assert!(
        replayed.is_empty(),
        "a stale command was replayed: {replayed:?}"
    );
    // A live loop is followed.
    fake.stream_until(
        &mut peer,
        (0.1, 0.0, DriveMode::Run),
        LOOP_PERIOD,
        WAIT,
        |s| exactly(s, (0.1, 0.0)),
    );
    let (status, _) = drive.interrupt();
    assert!(status.is_some_and(|s| s.success()), "{status:?}");
    peer.stop();
}
