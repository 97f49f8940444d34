//! Bad input (docs/faults.md) at the real `onav-ingest` and `onav-loop` processes, as real
//! Vicon UDP datagrams from the test: a burst of 100,000 malformed datagrams, NaN, infinite and
//! out-of-range poses (one bad body flagged, the rest of its datagram kept), a robot lost for a
//! second, frame numbers going back, frame numbers wrapping, and datagrams from a host other
//! than the configured source. Each is counted by ingest (its `onav-ingest stats:` line), none
//! reaches the law (every frame on the bus is valid, every command and state finite), and the
//! loop fails safe exactly where the robot's own pose is in doubt.

mod common;
mod support;

use std::time::{Duration, Instant};

use onav_bus::{Body, DriveMode, MocapFrame, TrialEventKind};
use onav_wire::vicon::{self, ViconObject, HEADER_LEN, OBJECT_ITEM_LEN};
use support::*;

const PERIOD_NS: u64 = 10_000_000;
/// The loop's `stale_after` in these drills (`loop_toml`'s 0.05 s).
const STALE_AFTER_NS: u64 = 50_000_000;

/// A small deterministic generator (xorshift64*), so a failure reproduces.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
    fn fill(&mut self, bytes: &mut [u8]) {
        for b in bytes {
            *b = self.next() as u8;
        }
    }
}

/// A valid, unpadded datagram of the robot and one human.
fn valid_datagram(frame_number: u32) -> Vec<u8> {
    let objects = [
        ViconObject::new("jackal", [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]).expect("object"),
        ViconObject::new(
            "h1",
            [6000.0, 2000.0, 0.0],
            [0.0, 0.0, std::f64::consts::PI],
        )
        .expect("object"),
    ];
    let mut buf = vec![0u8; vicon::encoded_len(2)];
    let n = vicon::encode(frame_number, &objects, buf.len(), &mut buf).expect("encode");
    buf.truncate(n);
    buf
}

/// Offset of object `item`'s number `field` (0..6: trans x y z, rot x y z) in a datagram.
fn number_at(item: usize, field: usize) -> usize {
    HEADER_LEN + item * OBJECT_ITEM_LEN + 3 + vicon::NAME_LEN + 8 * field
}

/// One datagram that the parser must refuse, of kind `k % 11` (each certainly malformed; a bad
/// number is not among them: it spoils only its object, see the NaN drills).
fn bad_datagram(rng: &mut Rng, k: u64) -> Vec<u8> {
    let mut d = valid_datagram(rng.next() as u32);
    match k % 11 {
        // Shorter than the header.
        0 => {
            d.truncate(rng.below(HEADER_LEN as u64) as usize);
            rng.fill(&mut d);
        }
        // A valid datagram cut anywhere before its end (the count still says two items).
        1 => d.truncate(HEADER_LEN + rng.below((d.len() - HEADER_LEN) as u64) as usize),
        // Longer than the configured buffer size (1024).
        2 => {
            d = vec![0; 1025 + rng.below(500) as usize];
            rng.fill(&mut d);
        }
        // An item of another kind whose data size runs past the end of the datagram.
        3 => {
            let at = HEADER_LEN + OBJECT_ITEM_LEN * rng.below(2) as usize;
            d[at] = 1 + rng.below(255) as u8;
            d[at + 1..at + 3].copy_from_slice(&u16::MAX.to_le_bytes());
        }
        // An item header cut short: the datagram ends one or two bytes into the second item.
        4 => d.truncate(HEADER_LEN + OBJECT_ITEM_LEN + 1 + rng.below(2) as usize),
        // An item count larger than the items present.
        5 => d[4] = 3 + rng.below(253) as u8,
        // An object item whose data size is not 72.
        6 => {
            let size = loop {
                let s = rng.next() as u16;
                if s != vicon::OBJECT_DATA_SIZE {
                    break s;
                }
            };
            let at = HEADER_LEN + OBJECT_ITEM_LEN * rng.below(2) as usize + 1;
            d[at..at + 2].copy_from_slice(&size.to_le_bytes());
        }
        // Garbage claiming 255 items in fewer bytes than 255 item headers need.
        7 => {
            d = vec![0; HEADER_LEN + rng.below(3 * 255) as usize];
            rng.fill(&mut d);
            d[4] = 255;
        }
        // An empty name.
        8 => d[HEADER_LEN + 3] = 0,
        // The same name twice.
        9 => {
            let (a, b) = (HEADER_LEN + 3, HEADER_LEN + OBJECT_ITEM_LEN + 3);
            let name: Vec<u8> = d[a..a + vicon::NAME_LEN].to_vec();
            d[b..b + vicon::NAME_LEN].copy_from_slice(&name);
        }
        // A name that is not UTF-8.
        _ => d[HEADER_LEN + 3 + rng.below(6) as usize] = 0xFF,
    }
    d
}

/// Loop and ingest of one drill, with the probe connected to both.
struct Drill {
    probe: Probe,
    onav_loop: Proc,
    ingest: Proc,
    port: u16,
    _dir: tempfile::TempDir,
    _prefix: Prefix,
    _stack: common::StackLock,
}

impl Drill {
    fn start(test: &str, ingest_extra: &str) -> Drill {
        // The drills time the loop's watchdog against frames the test sends: one at a time.
        let stack = common::stack_lock();
        let prefix = Prefix::unique(test);
        let dir = tempfile::tempdir().expect("tempdir");
        let port = common::free_udp_port();
        let loop_cfg = write_file(dir.path(), "loop.toml", &loop_toml(100.0, ""));
        let ingest_cfg = write_file(
            dir.path(),
            "ingest.toml",
            &ingest_toml(port, &["jackal", "h1"], ingest_extra),
        );
        let mut probe = Probe::open(prefix.as_str());
        probe.keep_frames = true;
        let onav_loop = start_loop(&loop_cfg, prefix.as_str());
        probe.connect();
        let ingest = Proc::spawn(
            "ingest",
            &bin("onav-ingest"),
            &["--config", &ingest_cfg],
            prefix.as_str(),
        );
        probe.connect();
        Drill {
            probe,
            onav_loop,
            ingest,
            port,
            _dir: dir,
            _prefix: prefix,
            _stack: stack,
        }
    }

    /// Sends each datagram one loop period apart (absolute deadlines), reading the bus in
    /// between.
    fn feed(&mut self, vicon: &Vicon, datagrams: impl IntoIterator<Item = Vec<u8>>) {
        let mut next = monotonic_now();
        for d in datagrams {
            vicon.send_raw(&d);
            next += PERIOD_NS;
            self.probe.pump_until_ns(next);
        }
        self.probe.pump();
    }

    /// Feeds valid frames from `first` until the loop drives; returns the next frame number.
    fn drive(&mut self, vicon: &Vicon, mut first: u32) -> u32 {
        let end = Instant::now() + WAIT;
        while Instant::now() < end {
            self.feed(vicon, [valid_datagram(first)]);
            first = first.wrapping_add(1);
            if self
                .probe
                .cmds
                .last()
                .is_some_and(|c| mode(c) == DriveMode::Run)
            {
                return first;
            }
        }
        panic!("the loop did not drive\n{}", self.onav_loop.stderr().text());
    }

    /// Stops ingest (SIGINT) and returns its counters line.
    fn ingest_stats(&mut self) -> String {
        let status = self.ingest.interrupt(WAIT);
        assert!(
            status.success(),
            "ingest: {status}\n{}",
            self.ingest.stderr().text()
        );
        self.ingest.first_line("onav-ingest stats:")
    }

    /// Nothing bad reached the bus or came out of the law.
    fn assert_clean(&mut self) {
        self.probe.pump();
        assert_eq!(
            self.probe.bad_frames, 0,
            "a frame with a non-finite pose reached the bus"
        );
        assert_eq!(
            self.probe.non_finite_outputs, 0,
            "a non-finite command or state"
        );
        assert!(self.probe.states.iter().all(|s| s.robot_x.is_finite()));
    }

    /// The longest stretch between two frames ingest published (their publish stamps), over
    /// the frames recorded from index `from` on.
    fn longest_frame_gap_ns(&self, from: usize) -> u64 {
        self.probe.frames[from.min(self.probe.frames.len())..]
            .windows(2)
            .map(|w| w[1].publish_time_ns.saturating_sub(w[0].publish_time_ns))
            .max()
            .unwrap_or(0)
    }

    /// The loop did not fail safe (events from `events_before`) on frames that kept coming
    /// (frames from `frames_before`), on ingest's own publish stamps: the watchdog measures at
    /// its ticks, so only a stretch of more than `stale_after` less one period between two
    /// published frames may trip it (the test, on a loaded machine, fed that late: then the
    /// failsafe is right, and said so).
    fn assert_no_stale_failsafe(&self, events_before: usize, frames_before: usize, what: &str) {
        let entered: Vec<_> = self.probe.event_log[events_before..]
            .iter()
            .filter(|e| e.event_kind() == Ok(TrialEventKind::FailsafeEntered))
            .collect();
        let gap = self.longest_frame_gap_ns(frames_before);
        if gap > STALE_AFTER_NS - PERIOD_NS {
            eprintln!(
                "{what}: the test fed {:.1} ms between two frames; a failsafe was allowed ({} came)",
                gap as f64 / 1e6,
                entered.len()
            );
            return;
        }
        assert!(
            entered.is_empty(),
            "{what} tripped the watchdog though no two frames were more than {:.1} ms apart: {entered:?}",
            gap as f64 / 1e6
        );
    }

    /// Frame numbers of the frames ingest published, in bus order.
    fn bus_frame_numbers(&self) -> Vec<u64> {
        self.probe.frames.iter().map(|f| f.frame_number).collect()
    }
}

fn with_robot_pose(frame_number: u32, pos_mm: [f64; 3]) -> Vec<u8> {
    let mut d = valid_datagram(frame_number);
    for (i, v) in pos_mm.iter().enumerate() {
        let at = number_at(0, i);
        d[at..at + 8].copy_from_slice(&v.to_le_bytes());
    }
    d
}

#[test]
fn a_burst_of_100000_bad_datagrams_is_counted_and_none_reaches_the_loop() {
    const BAD: u64 = 100_000;
    const BATCH: u64 = 32; // fits the socket's receive buffer, so the kernel drops none
    let mut drill = Drill::start("burst", "");
    let vicon = Vicon::new(drill.port, 1024);
    let mut next = drill.drive(&vicon, 1);
    let first_valid = 1;
    let mut rng = Rng(0x0DDB_A11C_AFE5_EED5);
    let started = Instant::now();
    let mut sent_bad = 0;
    while sent_bad < BAD {
        for _ in 0..BATCH.min(BAD - sent_bad) {
            vicon.send_raw(&bad_datagram(&mut rng, sent_bad));
            sent_bad += 1;
        }
        // A valid frame after each batch; wait until ingest published it (ingest is alive and
        // has read the whole batch, which came first on the same socket).
        vicon.send_raw(&valid_datagram(next));
        let want = u64::from(next);
        next += 1;
        let end = Instant::now() + WAIT;
        while drill
            .probe
            .frames
            .last()
            .is_none_or(|f| f.frame_number != want)
        {
            assert!(
                Instant::now() < end,
                "ingest stopped publishing after {sent_bad} bad datagrams"
            );
            drill
                .probe
                .mocap
                .wait(Duration::from_millis(10))
                .expect("wait");
            drill.probe.pump();
        }
    }
    let burst_s = started.elapsed().as_secs_f64();
    let valid = u64::from(next - first_valid);
    drill.assert_clean();
    // Ingest published exactly the valid frames, in order.
    let numbers = drill.bus_frame_numbers();
    assert_eq!(
        numbers,
        (u64::from(first_valid)..u64::from(next)).collect::<Vec<_>>()
    );
    let stats = drill.ingest_stats();
    assert_eq!(field(&stats, "datagrams"), Some(BAD + valid), "{stats}");
    assert_eq!(field(&stats, "malformed"), Some(BAD), "{stats}");
    assert_eq!(field(&stats, "frames_published"), Some(valid), "{stats}");
    for k in [
        "repeated",
        "reordered",
        "source_restarts",
        "publish_errors",
        "receive_errors",
    ] {
        assert_eq!(field(&stats, k), Some(0), "{k}: {stats}");
    }
    // The loop never held a frame it could not use: every command came from a valid frame.
    assert!(drill
        .probe
        .cmds
        .iter()
        .all(|c| c.input_frame_number < u64::from(next)));
    eprintln!("burst: {BAD} bad datagrams in {burst_s:.1} s, {valid} valid frames between; ingest: {stats}");
}

/// Frames on the bus with frame numbers in `from..to`.
fn frames_numbered(drill: &Drill, from: u32, to: u32) -> Vec<MocapFrame> {
    drill
        .probe
        .frames
        .iter()
        .filter(|f| (u64::from(from)..u64::from(to)).contains(&f.frame_number))
        .copied()
        .collect()
}

#[test]
fn a_non_finite_body_is_flagged_the_rest_kept_and_a_robot_without_a_pose_fails_safe() {
    let mut drill = Drill::start("nan", "");
    let vicon = Vicon::new(drill.port, 1024);
    let mut n = drill.drive(&vicon, 1);

    // A NaN or infinite human now and then (every other frame): that body flagged not tracked
    // and counted, the frame kept; the robot's pose comes in every frame, so the loop drives.
    let events_before = drill.probe.event_log.len();
    let frames_before = drill.probe.frames.len();
    let first_human_bad = n;
    let mut human_bad = Vec::new();
    for i in 0..20u32 {
        let mut d = valid_datagram(n + i);
        if i % 2 == 0 {
            let bad = if i % 4 == 0 { f64::NAN } else { f64::INFINITY };
            let at = number_at(1, (i as usize / 2) % 6);
            d[at..at + 8].copy_from_slice(&bad.to_le_bytes());
        }
        human_bad.push(d);
    }
    n += 20;
    drill.feed(&vicon, human_bad);
    drill.assert_no_stale_failsafe(events_before, frames_before, "one bad body in two frames");
    // Every one of the 20 frames is on the bus; in the bad ones h1 is flagged (flags 0, its
    // last good pose), and the robot in all of them is tracked where it was sent.
    let frames = frames_numbered(&drill, first_human_bad, n);
    assert_eq!(frames.len(), 20, "no frame dropped for one bad body");
    for f in &frames {
        let k = (f.frame_number - u64::from(first_human_bad)) as u32;
        let h1 = f.body_by_name("h1").expect("h1");
        if k.is_multiple_of(2) {
            assert_eq!(
                (h1.flags, h1.pos),
                (0, [6.0, 2.0, 0.0]),
                "frame {k}: {h1:?}"
            );
        } else {
            assert!(h1.is_tracked(), "frame {k}");
        }
        let robot = f.body_by_name("jackal").expect("jackal");
        assert!(
            robot.is_tracked() && robot.pos == [0.0; 3],
            "frame {k}: {robot:?}"
        );
    }
    assert!(drill
        .probe
        .cmds
        .last()
        .is_some_and(|c| mode(c) == DriveMode::Run));

    // The robot's own pose NaN or infinite for 200 ms: the robot flagged not tracked in each
    // frame, failsafe at once, zero; h1 in those frames still tracked.
    let first_robot_bad = n;
    let robot_bad: Vec<Vec<u8>> = (0..20)
        .map(|i| {
            let v = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY][i % 3];
            with_robot_pose(n + i as u32, [v, 0.0, 0.0])
        })
        .collect();
    n += 20;
    drill.feed(&vicon, robot_bad);
    let entered = drill
        .probe
        .event_until(WAIT, events_before, TrialEventKind::FailsafeEntered)
        .expect("failsafe while the robot has no finite pose");
    assert_eq!(entered.reason(), "robot not tracked");
    let frames = frames_numbered(&drill, first_robot_bad, n);
    assert_eq!(frames.len(), 20);
    assert!(frames.iter().all(|f| {
        f.body_by_name("jackal").is_some_and(|b| b.flags == 0)
            && f.body_by_name("h1").is_some_and(|b| b.is_tracked())
    }));
    let failsafe = drill
        .probe
        .cmds
        .iter()
        .rev()
        .find(|c| mode(c) == DriveMode::Failsafe)
        .copied();
    assert_eq!(failsafe.map(|c| (c.v, c.omega)), Some((0.0, 0.0)));
    drill.drive(&vicon, n);
    drill
        .probe
        .event_until(WAIT, events_before, TrialEventKind::FailsafeLeft)
        .expect("left");
    drill.assert_clean();
    let stats = drill.ingest_stats();
    assert_eq!(field(&stats, "malformed"), Some(0), "{stats}");
    assert_eq!(
        field(&stats, "bad_poses"),
        Some(30),
        "10 human + 20 robot bodies: {stats}"
    );
    assert_eq!(field(&stats, "bad_poses[h1]"), Some(10), "{stats}");
    assert_eq!(field(&stats, "bad_poses[jackal]"), Some(20), "{stats}");

    // The same on the bus itself (a sim or replay publishing a bad frame): a NaN human is left
    // out of the law, a NaN robot trips the failsafe at once, naming the cause.
    let mut publisher = drill.probe.bus.mocap_publisher().expect("publisher");
    let frame = |robot: [f64; 3], human: [f64; 3]| {
        let mut f = MocapFrame::EMPTY;
        f.push(Body::tracked(0, "jackal", robot, [1.0, 0.0, 0.0, 0.0]));
        f.push(Body::tracked(1, "h1", human, [0.0, 0.0, 0.0, 1.0]));
        f
    };
    // Ingest is stopped: the loop fails safe first; then it drives on the bus frames.
    let stale = drill
        .probe
        .cmd_until(WAIT, |c| mode(c) == DriveMode::Failsafe)
        .expect("failsafe once ingest stopped");
    let end = Instant::now() + WAIT;
    while !drill
        .probe
        .cmds
        .last()
        .is_some_and(|c| c.tick > stale.tick && mode(c) == DriveMode::Run)
    {
        assert!(Instant::now() < end, "the loop did not drive on bus frames");
        publisher
            .publish(&mut frame([0.0; 3], [f64::NAN, 2.0, 0.0]))
            .expect("publish");
        drill
            .probe
            .cmd
            .wait(Duration::from_millis(10))
            .expect("wait");
        drill.probe.pump();
    }
    let events_before = drill.probe.event_log.len();
    let last_state = *drill.probe.states.last().expect("state");
    assert_eq!(last_state.candidates, 0, "the NaN human was a candidate");
    publisher
        .publish(&mut frame([f64::INFINITY, 0.0, 0.0], [6.0, 2.0, 0.0]))
        .expect("publish");
    let entered = drill
        .probe
        .event_until(WAIT, events_before, TrialEventKind::FailsafeEntered)
        .expect("failsafe on a non-finite robot pose");
    assert_eq!(entered.reason(), "non-finite pose");
    // The bad frames on the bus are the test's own; what the loop published stayed finite.
    drill.probe.pump();
    assert_eq!(
        drill.probe.non_finite_outputs, 0,
        "a non-finite command or state"
    );
}

#[test]
fn an_out_of_range_body_is_flagged_and_counted_and_the_rest_of_the_frame_kept() {
    // The lab is 20 m across: a body 25 m away is garbage.
    let mut drill = Drill::start("range", "position_limit_m = 20\n");
    let vicon = Vicon::new(drill.port, 1024);
    let mut n = drill.drive(&vicon, 1);
    let events_before = drill.probe.event_log.len();
    let frames_before = drill.probe.frames.len();
    let first = n;
    // h1 25 m away (beyond position_limit_m), 2 km away (beyond 1 km, any config), its heading
    // in degrees: one in two frames, each flagging h1 only.
    let bad_values: [(usize, f64); 3] = [(0, 25_000.0), (1, 2.0e6), (5, 180.0)];
    let datagrams: Vec<Vec<u8>> = (0..30u32)
        .map(|i| {
            let mut d = valid_datagram(n + i);
            if i.is_multiple_of(2) {
                let (field, value) = bad_values[(i as usize / 2) % 3];
                let at = number_at(1, field);
                d[at..at + 8].copy_from_slice(&value.to_le_bytes());
            }
            d
        })
        .collect();
    n += 30;
    drill.feed(&vicon, datagrams);
    drill.assert_no_stale_failsafe(events_before, frames_before, "an out-of-range human");
    let frames = frames_numbered(&drill, first, n);
    assert_eq!(frames.len(), 30);
    for f in &frames {
        let bad = (f.frame_number - u64::from(first)).is_multiple_of(2);
        let h1 = f.body_by_name("h1").expect("h1");
        assert_eq!(h1.is_tracked(), !bad, "{h1:?}");
        if bad {
            assert_eq!(h1.pos, [6.0, 2.0, 0.0], "last good pose");
        }
        assert!(f.body_by_name("jackal").is_some_and(|b| b.is_tracked()));
    }
    // The robot 25 m away: flagged, failsafe, the human still tracked.
    drill.feed(
        &vicon,
        (0..10).map(|i| with_robot_pose(n + i, [25_000.0, 0.0, 0.0])),
    );
    let entered = drill
        .probe
        .event_until(WAIT, events_before, TrialEventKind::FailsafeEntered)
        .expect("failsafe on a robot out of range");
    assert_eq!(entered.reason(), "robot not tracked");
    drill.assert_clean();
    let stats = drill.ingest_stats();
    assert_eq!(field(&stats, "malformed"), Some(0), "{stats}");
    assert_eq!(field(&stats, "bad_poses[h1]"), Some(15), "{stats}");
    assert_eq!(field(&stats, "bad_poses[jackal]"), Some(10), "{stats}");
    assert!(
        drill
            .ingest
            .stderr()
            .all()
            .iter()
            .any(|l| l.contains("WARN") && l.contains("\"h1\"") && l.contains("out of range")),
        "no warning naming h1: {}",
        drill.ingest.stderr().text()
    );
}

#[test]
fn a_robot_lost_for_one_second_fails_safe_at_once_and_recovers_when_it_is_seen_again() {
    let mut drill = Drill::start("lost", "");
    let vicon = Vicon::new(drill.port, 1024);
    let mut n = drill.drive(&vicon, 1);
    let events_before = drill.probe.event_log.len();
    // One second of frames without the robot (Tracker leaves out what it cannot see).
    let human_only = |k: u32| {
        let h1 = ViconObject::new(
            "h1",
            [6000.0, 2000.0, 0.0],
            [0.0, 0.0, std::f64::consts::PI],
        )
        .expect("object");
        let mut buf = vec![0u8; 1024];
        let len = vicon::encode(k, &[h1], 1024, &mut buf).expect("encode");
        buf.truncate(len);
        buf
    };
    let first_lost = n;
    drill.feed(&vicon, (0..100).map(|i| human_only(n + i)));
    n += 100;
    let entered = drill
        .probe
        .event_until(WAIT, events_before, TrialEventKind::FailsafeEntered)
        .expect("failsafe when the robot is lost");
    assert_eq!(entered.reason(), "robot not tracked");
    // At once, on the processes' own stamps: the failsafe tick is the first tick of the loop
    // after ingest published the first frame without the robot (or the one after it, when the
    // frame was still on its way as that tick looked).
    let lost_published = drill
        .probe
        .frames
        .iter()
        .find(|f| f.frame_number == u64::from(first_lost))
        .expect("the first frame without the robot on the bus")
        .publish_time_ns;
    drill.probe.timing_of(entered.tick);
    let first_after = drill
        .probe
        .timings
        .values()
        .find(|t| t.input_received_ns >= lost_published)
        .expect("a tick after the robot was lost")
        .tick;
    assert!(
        entered.tick <= first_after + 1,
        "the failsafe came {} ticks after the robot was lost",
        entered.tick.saturating_sub(first_after)
    );
    // From there until ingest published the robot again: zero, failsafe, on every tick.
    let last_lost_published = drill
        .probe
        .frames
        .iter()
        .find(|f| f.frame_number == u64::from(first_lost + 99))
        .expect("the last frame without the robot on the bus")
        .publish_time_ns;
    let lost: Vec<_> = drill
        .probe
        .cmds
        .iter()
        .filter(|c| c.tick >= entered.tick && c.stamp_ns <= last_lost_published)
        .collect();
    assert!(
        lost.len() > 1,
        "{} failsafe ticks while the robot was lost",
        lost.len()
    );
    assert!(lost
        .iter()
        .all(|c| mode(c) == DriveMode::Failsafe && c.v == 0.0 && c.omega == 0.0));
    assert!(
        lost.windows(2).all(|w| w[1].tick == w[0].tick + 1),
        "ticks missing while the robot was lost"
    );
    // The robot comes back.
    drill.drive(&vicon, n);
    drill
        .probe
        .event_until(WAIT, events_before, TrialEventKind::FailsafeLeft)
        .expect("failsafe left");
    drill.assert_clean();
    // The frames stayed on the bus, the robot flagged occluded (not removed).
    let occluded = drill
        .probe
        .frames
        .iter()
        .filter(|f| f.body_by_name("jackal").is_some_and(|b| !b.is_tracked()))
        .count();
    assert_eq!(occluded, 100);
    let stats = drill.ingest_stats();
    assert_eq!(field(&stats, "malformed"), Some(0), "{stats}");
}

#[test]
fn frame_numbers_going_back_are_dropped_and_counted_and_the_law_never_sees_them() {
    let mut drill = Drill::start("backwards", "");
    let vicon = Vicon::new(drill.port, 1024);
    let mut n = drill.drive(&vicon, 1000);
    let events_before = drill.probe.event_log.len();
    let frames_before = drill.probe.frames.len();
    // Late and repeated datagrams among the live ones: 10 late (3 behind), 10 repeats.
    let mut datagrams = Vec::new();
    for i in 0..30u32 {
        datagrams.push(valid_datagram(n + i));
        if i % 3 == 0 {
            datagrams.push(valid_datagram(n + i - 3));
        } else if i % 3 == 1 {
            datagrams.push(valid_datagram(n + i));
        }
    }
    n += 30;
    drill.feed(&vicon, datagrams);
    // Tracker restarting its counter (far behind): accepted, counted.
    let restart_at = drill.probe.frames.len();
    drill.feed(&vicon, (0..10).map(valid_datagram));
    drill.assert_clean();
    drill.assert_no_stale_failsafe(events_before, frames_before, "late or repeated frames");
    assert!(drill
        .probe
        .cmds
        .last()
        .is_some_and(|c| mode(c) == DriveMode::Run));
    let numbers = drill.bus_frame_numbers();
    let (before, after) = numbers.split_at(restart_at);
    assert!(
        before.windows(2).all(|w| w[1] == w[0] + 1),
        "out-of-order frames on the bus: {before:?}"
    );
    assert_eq!(before.last(), Some(&u64::from(n - 1)));
    assert_eq!(after, (0..10).collect::<Vec<u64>>());
    let stats = drill.ingest_stats();
    assert_eq!(field(&stats, "reordered"), Some(10), "{stats}");
    assert_eq!(field(&stats, "repeated"), Some(10), "{stats}");
    assert_eq!(field(&stats, "source_restarts"), Some(1), "{stats}");
    assert_eq!(field(&stats, "malformed"), Some(0), "{stats}");
}

#[test]
fn frame_numbers_wrapping_past_u32_max_are_the_next_frames_not_a_fault() {
    let mut drill = Drill::start("wrap", "");
    let vicon = Vicon::new(drill.port, 1024);
    let start = u32::MAX - 29;
    let n = drill.drive(&vicon, start);
    let events_before = drill.probe.event_log.len();
    let frames_before = drill.probe.frames.len();
    drill.feed(&vicon, (0..40).map(|i| valid_datagram(n.wrapping_add(i))));
    drill.assert_clean();
    drill.assert_no_stale_failsafe(events_before, frames_before, "the wrap");
    let numbers = drill.bus_frame_numbers();
    let wraps = numbers
        .windows(2)
        .filter(|w| w[1] != w[0] + 1)
        .collect::<Vec<_>>();
    assert_eq!(wraps, vec![&[u64::from(u32::MAX), 0][..]], "{numbers:?}");
    let stats = drill.ingest_stats();
    for k in [
        "malformed",
        "repeated",
        "reordered",
        "gaps",
        "source_restarts",
    ] {
        assert_eq!(field(&stats, k), Some(0), "{k}: {stats}");
    }
}

#[test]
fn ingest_accepts_datagrams_only_from_the_configured_source() {
    // The lab's Vicon is 127.0.0.2 here; anyone else on the network (127.0.0.1) is refused.
    let mut drill = Drill::start("source", "source = \"127.0.0.2\"\n");
    let vicon = std::net::UdpSocket::bind("127.0.0.2:0").expect("bind 127.0.0.2");
    let target = std::net::SocketAddr::from(([127, 0, 0, 1], drill.port));
    let intruder = Vicon::new(drill.port, 1024);
    let mut next = monotonic_now();
    let mut genuine = 0u64;
    let end = Instant::now() + WAIT;
    for k in 1..=60u32 {
        // The intruder claims the robot is 5 m away, with newer frame numbers.
        intruder.send_raw(&with_robot_pose(k + 1_000, [5000.0, 0.0, 0.0]));
        vicon.send_to(&valid_datagram(k), target).expect("send");
        genuine += 1;
        next += PERIOD_NS;
        while monotonic_now() < next {
            drill.probe.pump();
            drill
                .probe
                .cmd
                .wait(Duration::from_millis(2))
                .expect("wait");
        }
        assert!(Instant::now() < end);
    }
    drill.probe.pump();
    drill.assert_clean();
    assert!(drill.probe.cmds.iter().any(|c| mode(c) == DriveMode::Run));
    assert!(
        drill
            .probe
            .frames
            .iter()
            .all(|f| f.frame_number <= 60
                && f.body_by_name("jackal").is_some_and(|b| b.pos[0] == 0.0))
    );
    let stats = drill.ingest_stats();
    assert_eq!(field(&stats, "rejected_source"), Some(60), "{stats}");
    assert_eq!(field(&stats, "frames_published"), Some(genuine), "{stats}");
}
