//! The watchdog judges the data's age (docs/loop.md): the real `onav-loop`, fed on a real
//! iceoryx2 bus by a publisher of the test whose frames carry receive stamps in the past (a
//! stalled ingest flushing old frames, a late burst), stays in failsafe however many such frames
//! arrive; and a loop that starts after its source stopped does not start the trial on the old
//! frame the bus hands it as history.

mod common;
mod support;

use std::time::Duration;

use onav_bus::{monotonic_ns, DriveMode, MocapFrame, Publisher, TrialEventKind};
use support::*;

const PERIOD_NS: u64 = 10_000_000;
/// `loop_toml`'s `stale_after_s`.
const STALE_AFTER_NS: u64 = 50_000_000;
/// How old the stale frames' data is: four times `stale_after`.
const OLD_NS: u64 = 4 * STALE_AFTER_NS;

/// Publishes the lab frame (robot and one human) stamped as received `age_ns` ago.
fn publish_aged(publisher: &mut Publisher<MocapFrame>, frame_number: u64, age_ns: u64) {
    let mut frame = lab_frame(1);
    frame.frame_number = frame_number;
    frame.receive_time_ns = monotonic_ns().saturating_sub(age_ns);
    publisher.publish(&mut frame).expect("publish");
}

/// Feeds one frame a period (absolute deadlines), aged `age_ns`, from `*n` on, until a command
/// satisfies `pred` (returned) or `limit` passes (`None`).
fn feed_until(
    probe: &mut Probe,
    publisher: &mut Publisher<MocapFrame>,
    n: &mut u64,
    age_ns: u64,
    limit: Duration,
    pred: impl Fn(&onav_bus::DriveCommand) -> bool,
) -> Option<onav_bus::DriveCommand> {
    let end = monotonic_ns() + limit.as_nanos() as u64;
    let mut next = monotonic_ns();
    while monotonic_ns() < end {
        publish_aged(publisher, *n, age_ns);
        *n += 1;
        next += PERIOD_NS;
        let before = probe.cmds.len();
        probe.pump_until_ns(next);
        if let Some(c) = probe.cmds[before..].iter().find(|c| pred(c)) {
            return Some(*c);
        }
    }
    None
}

#[test]
fn frames_received_longer_ago_than_stale_after_keep_the_loop_in_failsafe() {
    let _stack = common::stack_lock();
    let prefix = Prefix::unique("age");
    let dir = tempfile::tempdir().expect("tempdir");
    let config = write_file(dir.path(), "loop.toml", &loop_toml(100.0, ""));
    let mut probe = Probe::open(prefix.as_str());
    let mut publisher = probe.bus.mocap_publisher().expect("publisher");
    let mut onav_loop = start_loop(&config, prefix.as_str());
    probe.connect();
    let mut n = 1;

    // Young frames: the law drives.
    feed_until(&mut probe, &mut publisher, &mut n, 0, WAIT, |c| {
        mode(c) == DriveMode::Run
    })
    .expect("the loop drives on young frames");
    let events_before = probe.event_log.len();
    let first_old = n;

    // One second of frames, one a period, each new to the loop, every one received 200 ms ago:
    // the watchdog trips as if nothing came, and the loop stays in failsafe commanding zero.
    let old_from = monotonic_ns();
    feed_until(
        &mut probe,
        &mut publisher,
        &mut n,
        OLD_NS,
        Duration::from_secs(1),
        |_| false,
    );
    let entered = probe
        .event_until(WAIT, events_before, TrialEventKind::FailsafeEntered)
        .expect("failsafe on old data");
    assert_eq!(entered.reason(), "stale input");
    probe.pump();
    assert!(
        probe.event_log[events_before..]
            .iter()
            .all(|e| e.event_kind() != Ok(TrialEventKind::FailsafeLeft)),
        "the old frames ended the failsafe: {:?}",
        &probe.event_log[events_before..]
    );
    // The failsafe tick is within stale_after (plus a period and the tick's lateness) of the
    // first old frame's publish, on the processes' own stamps: the old frames did not count.
    let failsafe_timing = probe.timing_of(entered.tick);
    let trip_after = failsafe_timing.input_received_ns.saturating_sub(old_from);
    let lateness = failsafe_timing
        .input_received_ns
        .saturating_sub(failsafe_timing.deadline_ns);
    let overruns = failsafe_timing.overruns;
    assert!(
        trip_after <= STALE_AFTER_NS + PERIOD_NS * (1 + overruns) + lateness,
        "tripped {:.1} ms after the old frames began",
        trip_after as f64 / 1e6
    );
    // From the trip to the end of the old frames: every command failsafe and zero, and none
    // of the old frames was used by the law.
    let after: Vec<_> = probe
        .cmds
        .iter()
        .filter(|c| c.tick >= entered.tick)
        .collect();
    assert!(after.len() > 50, "{} ticks in failsafe", after.len());
    assert!(after
        .iter()
        .all(|c| mode(c) == DriveMode::Failsafe && c.v == 0.0 && c.omega == 0.0));
    assert!(
        after.iter().all(|c| c.input_frame_number < first_old),
        "a command computed from an old frame"
    );

    // Young frames again: the failsafe ends and the law drives.
    feed_until(&mut probe, &mut publisher, &mut n, 0, WAIT, |c| {
        mode(c) == DriveMode::Run
    })
    .expect("the loop drives again on young frames");
    probe
        .event_until(WAIT, events_before, TrialEventKind::FailsafeLeft)
        .expect("failsafe left");
    let status = onav_loop.interrupt(WAIT);
    assert!(status.success(), "{status}");
}

#[test]
fn a_loop_started_after_its_source_stopped_does_not_start_on_the_history_frame() {
    let _stack = common::stack_lock();
    let prefix = Prefix::unique("history");
    let dir = tempfile::tempdir().expect("tempdir");
    let config = write_file(dir.path(), "loop.toml", &loop_toml(100.0, ""));
    let mut probe = Probe::open(prefix.as_str());
    let mut publisher = probe.bus.mocap_publisher().expect("publisher");
    // The source's last frame, received twice stale_after ago (as if the source had gone quiet
    // then: on a quiet machine the loop can start within stale_after, so the age is not left to
    // its start-up time); the service keeps it as history.
    publish_aged(&mut publisher, 1, 2 * STALE_AFTER_NS);
    let last_received = monotonic_ns() - 2 * STALE_AFTER_NS;
    let mut onav_loop = start_loop(&config, prefix.as_str());
    probe.connect();
    // The loop's subscriber is handed the history frame now; by its first tick it is older
    // than stale_after.
    publisher.update_connections().expect("connections");
    let first = probe.cmd_until(WAIT, |_| true).expect("the loop commands");
    let first_timing = probe.timing_of(first.tick);
    assert!(
        first_timing.input_received_ns - last_received > STALE_AFTER_NS,
        "the history frame was only {} ms old at the loop's first tick",
        (first_timing.input_received_ns - last_received) / 1_000_000
    );
    // Half a second of ticks: holding, zero, no trial start.
    let until = monotonic_ns() + 500_000_000;
    probe.pump_until_ns(until);
    assert!(probe.cmds.len() > 20, "{} commands", probe.cmds.len());
    assert!(
        probe
            .cmds
            .iter()
            .all(|c| mode(c) == DriveMode::Hold && c.v == 0.0 && c.omega == 0.0),
        "the loop left hold on the history frame"
    );
    assert!(
        probe.events_of(TrialEventKind::Start).is_empty(),
        "the trial started on the history frame"
    );
    // A young frame starts it.
    let mut n = 2;
    feed_until(&mut probe, &mut publisher, &mut n, 0, WAIT, |c| {
        mode(c) == DriveMode::Run
    })
    .expect("the loop drives on young frames");
    assert_eq!(probe.events_of(TrialEventKind::Start).len(), 1);
    let status = onav_loop.interrupt(WAIT);
    assert!(status.success(), "{status}");
}
