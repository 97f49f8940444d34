//! The failsafe rule of the loop (docs/loop.md), pure: time comes in as ns.
//!
//! - No fresh frame for `stale_after` (default 50 ms, never less than 3 loop periods), the
//!   robot body not tracked, or a non-finite robot pose: failsafe (command zero, event logged).
//! - Fresh means new *and young*: a new frame whose receive stamp
//!   (`MocapFrame::receive_time_ns`, CLOCK_MONOTONIC at ingest's socket read) is more than
//!   `stale_after` old at the tick is not fresh. A late burst, the history sample a late
//!   subscriber is handed, or a stalled ingest that wakes up and flushes old frames is judged
//!   like no frame at all: it neither feeds the law's start nor ends a failsafe nor keeps the
//!   watchdog from tripping. A frame with no receive stamp (0, a test's hand-made frame; every
//!   source of the stack stamps its frames) is judged on its arrival alone.
//! - Failsafe is left only after `recover_frames` (default 3) consecutive fresh valid frames,
//!   none of them further than `stale_after` from the one before.
//! - Before the first valid frame the loop holds: that is not a failsafe.

/// Default `stale_after`, ns (50 ms).
pub const DEFAULT_STALE_AFTER_NS: u64 = 50_000_000;
/// Default number of consecutive fresh valid frames that end a failsafe.
pub const DEFAULT_RECOVER_FRAMES: u32 = 3;

/// Why the watchdog tripped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FailsafeCause {
    /// No fresh frame for `stale_after`.
    Stale,
    /// The robot body is missing from the frame or flagged not tracked.
    RobotNotTracked,
    /// The robot pose has a NaN or infinite value.
    NonFinitePose,
}

impl FailsafeCause {
    /// The reason text used in trial events.
    pub fn as_str(self) -> &'static str {
        match self {
            FailsafeCause::Stale => "stale input",
            FailsafeCause::RobotNotTracked => "robot not tracked",
            FailsafeCause::NonFinitePose => "non-finite pose",
        }
    }
}

/// What a fresh frame says about the robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameCheck {
    /// The robot body is tracked with a finite pose.
    Valid,
    /// The robot body is missing or not tracked.
    RobotNotTracked,
    /// The robot pose is not finite.
    NonFinitePose,
}

/// A frame that is new since the last tick: what it says about the robot, and when ingest
/// received it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NewFrame {
    /// What the frame says about the robot.
    pub check: FrameCheck,
    /// The frame's `receive_time_ns` (CLOCK_MONOTONIC; 0 = not stamped).
    pub received_ns: u64,
}

impl NewFrame {
    /// A new frame received at `received_ns`.
    pub fn new(check: FrameCheck, received_ns: u64) -> NewFrame {
        NewFrame { check, received_ns }
    }
}

/// The watchdog's verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Health {
    /// No valid frame yet: hold.
    WaitingForFirstFrame,
    /// Input is fresh and valid: run.
    Ok,
    /// Tripped: command zero.
    Failsafe(FailsafeCause),
}

/// A change of [`Health`] worth an event.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transition {
    /// Nothing changed.
    None,
    /// The first valid frame arrived.
    Started,
    /// Failsafe entered, and why.
    Entered(FailsafeCause),
    /// Failsafe left.
    Left,
}

/// Watchdog settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WatchdogConfig {
    /// No fresh frame for longer than this: failsafe, ns.
    pub stale_after_ns: u64,
    /// Consecutive fresh valid frames that end a failsafe.
    pub recover_frames: u32,
}

impl WatchdogConfig {
    /// `stale_after` (default 50 ms) raised to at least 3 loop periods.
    pub fn for_period(period_ns: u64, stale_after_ns: Option<u64>) -> WatchdogConfig {
        WatchdogConfig {
            stale_after_ns: stale_after_ns
                .unwrap_or(DEFAULT_STALE_AFTER_NS)
                .max(period_ns.saturating_mul(3)),
            recover_frames: DEFAULT_RECOVER_FRAMES,
        }
    }
}

/// The watchdog state machine.
#[derive(Debug, Clone)]
pub struct Watchdog {
    config: WatchdogConfig,
    health: Health,
    last_fresh_ns: Option<u64>,
    valid_streak: u32,
}

impl Watchdog {
    /// A watchdog waiting for its first valid frame.
    pub fn new(config: WatchdogConfig) -> Watchdog {
        Watchdog {
            config,
            health: Health::WaitingForFirstFrame,
            last_fresh_ns: None,
            valid_streak: 0,
        }
    }

    /// The current verdict.
    pub fn health(&self) -> Health {
        self.health
    }

    /// The settings.
    pub fn config(&self) -> WatchdogConfig {
        self.config
    }

    /// Whether a new frame received at `received_ns` is young enough at `now_ns` to be fresh
    /// (no older than `stale_after`; an unstamped frame, 0, always is).
    pub fn is_young(&self, now_ns: u64, received_ns: u64) -> bool {
        received_ns == 0 || now_ns.saturating_sub(received_ns) <= self.config.stale_after_ns
    }

    /// One loop tick at `now_ns`: `new` is the frame that arrived since the last tick, or
    /// `None` when no new frame came. A new frame older than `stale_after` at `now_ns` counts
    /// as no frame (see the module doc). Returns the change, if any.
    pub fn update(&mut self, now_ns: u64, new: Option<NewFrame>) -> Transition {
        let stale_after = self.config.stale_after_ns;
        let gap_ok =
            |last: Option<u64>| last.is_some_and(|t| now_ns.saturating_sub(t) <= stale_after);
        let fresh = new
            .filter(|f| self.is_young(now_ns, f.received_ns))
            .map(|f| f.check);
        match fresh {
            Some(check) => {
                let continuous = gap_ok(self.last_fresh_ns);
                self.last_fresh_ns = Some(now_ns);
                match check {
                    FrameCheck::Valid => {
                        self.valid_streak = if continuous || self.valid_streak == 0 {
                            self.valid_streak.saturating_add(1)
                        } else {
                            1
                        };
                        match self.health {
                            Health::WaitingForFirstFrame => {
                                self.health = Health::Ok;
                                Transition::Started
                            }
                            Health::Failsafe(_)
                                if self.valid_streak >= self.config.recover_frames =>
                            {
                                self.health = Health::Ok;
                                Transition::Left
                            }
                            _ => Transition::None,
                        }
                    }
                    invalid => {
                        self.valid_streak = 0;
                        let cause = match invalid {
                            FrameCheck::NonFinitePose => FailsafeCause::NonFinitePose,
                            _ => FailsafeCause::RobotNotTracked,
                        };
                        self.trip(cause)
                    }
                }
            }
            None => {
                if self.health == Health::Ok && !gap_ok(self.last_fresh_ns) {
                    self.valid_streak = 0;
                    return self.trip(FailsafeCause::Stale);
                }
                if !gap_ok(self.last_fresh_ns) {
                    self.valid_streak = 0;
                }
                Transition::None
            }
        }
    }

    fn trip(&mut self, cause: FailsafeCause) -> Transition {
        match self.health {
            // Before the first valid frame the loop holds; bad frames keep it holding.
            Health::WaitingForFirstFrame => Transition::None,
            Health::Ok => {
                self.health = Health::Failsafe(cause);
                Transition::Entered(cause)
            }
            Health::Failsafe(_) => {
                self.health = Health::Failsafe(cause);
                Transition::None
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    /// A new frame received at `t` (by a tick at `t`: young).
    fn now_frame(t: u64, check: FrameCheck) -> Option<NewFrame> {
        Some(NewFrame::new(check, t))
    }

    /// A new frame received at `received` (a tick later judges its age).
    fn received_at(received: u64) -> Option<NewFrame> {
        Some(NewFrame::new(FrameCheck::Valid, received))
    }

    fn running() -> Watchdog {
        let mut w = Watchdog::new(WatchdogConfig::for_period(10 * MS, None));
        assert_eq!(
            w.update(0, now_frame(0, FrameCheck::Valid)),
            Transition::Started
        );
        w
    }

    #[test]
    fn stale_after_defaults_to_50_ms_and_is_never_below_three_periods() {
        assert_eq!(
            WatchdogConfig::for_period(10 * MS, None).stale_after_ns,
            50 * MS
        );
        assert_eq!(
            WatchdogConfig::for_period(20 * MS, None).stale_after_ns,
            60 * MS
        );
        assert_eq!(
            WatchdogConfig::for_period(MS, Some(2 * MS)).stale_after_ns,
            3 * MS
        );
        assert_eq!(
            WatchdogConfig::for_period(MS, Some(80 * MS)).stale_after_ns,
            80 * MS
        );
    }

    #[test]
    fn holds_until_the_first_valid_frame() {
        let mut w = Watchdog::new(WatchdogConfig::for_period(10 * MS, None));
        assert_eq!(w.update(0, None), Transition::None);
        assert_eq!(w.update(500 * MS, None), Transition::None);
        assert_eq!(
            w.update(510 * MS, now_frame(510 * MS, FrameCheck::RobotNotTracked)),
            Transition::None
        );
        assert_eq!(w.health(), Health::WaitingForFirstFrame);
        assert_eq!(
            w.update(520 * MS, now_frame(520 * MS, FrameCheck::Valid)),
            Transition::Started
        );
        assert_eq!(w.health(), Health::Ok);
    }

    #[test]
    fn no_fresh_frame_for_stale_after_trips_the_failsafe() {
        let mut w = running();
        assert_eq!(w.update(50 * MS, None), Transition::None);
        assert_eq!(
            w.update(51 * MS, None),
            Transition::Entered(FailsafeCause::Stale)
        );
        assert_eq!(w.health(), Health::Failsafe(FailsafeCause::Stale));
        assert_eq!(w.update(60 * MS, None), Transition::None);
    }

    #[test]
    fn untracked_robot_or_non_finite_pose_trip_at_once() {
        let mut w = running();
        assert_eq!(
            w.update(10 * MS, now_frame(10 * MS, FrameCheck::RobotNotTracked)),
            Transition::Entered(FailsafeCause::RobotNotTracked)
        );
        let mut w = running();
        assert_eq!(
            w.update(10 * MS, now_frame(10 * MS, FrameCheck::NonFinitePose)),
            Transition::Entered(FailsafeCause::NonFinitePose)
        );
    }

    #[test]
    fn failsafe_ends_only_after_three_consecutive_fresh_valid_frames() {
        let mut w = running();
        w.update(100 * MS, None);
        assert_eq!(w.health(), Health::Failsafe(FailsafeCause::Stale));
        assert_eq!(
            w.update(110 * MS, now_frame(110 * MS, FrameCheck::Valid)),
            Transition::None
        );
        assert_eq!(
            w.update(120 * MS, now_frame(120 * MS, FrameCheck::Valid)),
            Transition::None
        );
        // A bad frame restarts the count.
        assert_eq!(
            w.update(130 * MS, now_frame(130 * MS, FrameCheck::RobotNotTracked)),
            Transition::None
        );
        assert_eq!(w.health(), Health::Failsafe(FailsafeCause::RobotNotTracked));
        assert_eq!(
            w.update(140 * MS, now_frame(140 * MS, FrameCheck::Valid)),
            Transition::None
        );
        assert_eq!(
            w.update(150 * MS, now_frame(150 * MS, FrameCheck::Valid)),
            Transition::None
        );
        assert_eq!(
            w.update(160 * MS, now_frame(160 * MS, FrameCheck::Valid)),
            Transition::Left
        );
        assert_eq!(w.health(), Health::Ok);
    }

    #[test]
    fn sparse_valid_frames_do_not_end_a_failsafe() {
        let mut w = running();
        w.update(100 * MS, None);
        for k in 0..5 {
            let t = 200 * MS + k * 100 * MS; // one frame every 100 ms > stale_after
            w.update(t - MS, None);
            assert_eq!(
                w.update(t, now_frame(t, FrameCheck::Valid)),
                Transition::None
            );
        }
        assert!(matches!(w.health(), Health::Failsafe(_)));
    }

    #[test]
    fn a_new_frame_older_than_stale_after_is_not_fresh_and_trips_the_watchdog() {
        // A stalled ingest wakes up and flushes frames received long ago: new to the loop, old
        // data. The watchdog trips as if nothing had come.
        let mut w = running();
        assert_eq!(w.update(10 * MS, received_at(10 * MS)), Transition::None);
        // At 70 ms the newest frame was received at 10 ms: 60 ms old.
        assert_eq!(
            w.update(70 * MS, received_at(10 * MS)),
            Transition::Entered(FailsafeCause::Stale)
        );
        // Exactly stale_after old is still fresh; one nanosecond more is not.
        let mut w = running();
        assert_eq!(w.update(40 * MS, received_at(0)), Transition::None);
        assert_eq!(w.update(50 * MS, received_at(0)), Transition::None);
        assert_eq!(
            w.update(50 * MS + 1, received_at(1)),
            Transition::None,
            "received at 1 ns: 50 ms old"
        );
        assert_eq!(
            w.update(100 * MS + 2, received_at(50 * MS + 1)),
            Transition::Entered(FailsafeCause::Stale)
        );
    }

    #[test]
    fn old_frames_keep_a_failsafe_however_many_arrive() {
        // A late burst after an outage: each frame new, every one received long before the tick.
        let mut w = running();
        w.update(100 * MS, None);
        assert_eq!(w.health(), Health::Failsafe(FailsafeCause::Stale));
        for k in 0..20 {
            let t = 110 * MS + k * 10 * MS;
            assert_eq!(w.update(t, received_at(t - 60 * MS)), Transition::None);
            assert_eq!(w.health(), Health::Failsafe(FailsafeCause::Stale));
        }
        // Young frames again: three of them end the failsafe.
        for k in 0..3 {
            let t = 400 * MS + k * 10 * MS;
            let expected = if k == 2 {
                Transition::Left
            } else {
                Transition::None
            };
            assert_eq!(w.update(t, received_at(t - MS)), expected);
        }
    }

    #[test]
    fn an_old_bad_frame_does_not_trip_more_than_staleness_does() {
        // An old frame with the robot untracked is judged as no frame: no RobotNotTracked trip
        // from data that old, but the staleness trip all the same.
        let mut w = running();
        assert_eq!(
            w.update(
                70 * MS,
                Some(NewFrame::new(FrameCheck::RobotNotTracked, 5 * MS))
            ),
            Transition::Entered(FailsafeCause::Stale)
        );
    }

    #[test]
    fn a_history_sample_handed_to_a_late_subscriber_does_not_start_the_trial() {
        // The loop starts after the source stopped: the bus hands it the last frame, received
        // a second ago. The loop holds.
        let mut w = Watchdog::new(WatchdogConfig::for_period(10 * MS, None));
        assert_eq!(w.update(1_000 * MS, received_at(MS)), Transition::None);
        assert_eq!(w.health(), Health::WaitingForFirstFrame);
        assert_eq!(
            w.update(1_010 * MS, received_at(1_005 * MS)),
            Transition::Started
        );
    }

    #[test]
    fn an_unstamped_frame_is_judged_on_its_arrival() {
        let mut w = Watchdog::new(WatchdogConfig::for_period(10 * MS, None));
        assert_eq!(w.update(5_000 * MS, received_at(0)), Transition::Started);
        assert_eq!(w.update(5_040 * MS, received_at(0)), Transition::None);
        assert_eq!(w.health(), Health::Ok);
        // A stamp from the future (another clock's) is not older than now: fresh.
        assert!(w.is_young(10 * MS, 20 * MS));
    }
}
