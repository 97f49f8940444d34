//! The failsafe rule of the loop (docs/loop.md), pure: time comes in as ns.
//!
//! - No fresh frame for `stale_after` (default 50 ms, never less than 3 loop periods), the
//!   robot body not tracked, or a non-finite robot pose: failsafe (command zero, event logged).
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

    /// One loop tick at `now_ns`: `fresh` is the check of the frame that arrived since the last
    /// tick, or `None` when no new frame came. Returns the change, if any.
    pub fn update(&mut self, now_ns: u64, fresh: Option<FrameCheck>) -> Transition {
        let stale_after = self.config.stale_after_ns;
        let gap_ok =
            |last: Option<u64>| last.is_some_and(|t| now_ns.saturating_sub(t) <= stale_after);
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

    fn running() -> Watchdog {
        let mut w = Watchdog::new(WatchdogConfig::for_period(10 * MS, None));
        assert_eq!(w.update(0, Some(FrameCheck::Valid)), Transition::Started);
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
            w.update(510 * MS, Some(FrameCheck::RobotNotTracked)),
            Transition::None
        );
        assert_eq!(w.health(), Health::WaitingForFirstFrame);
        assert_eq!(
            w.update(520 * MS, Some(FrameCheck::Valid)),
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
            w.update(10 * MS, Some(FrameCheck::RobotNotTracked)),
            Transition::Entered(FailsafeCause::RobotNotTracked)
        );
        let mut w = running();
        assert_eq!(
            w.update(10 * MS, Some(FrameCheck::NonFinitePose)),
            Transition::Entered(FailsafeCause::NonFinitePose)
        );
    }

    #[test]
    fn failsafe_ends_only_after_three_consecutive_fresh_valid_frames() {
        let mut w = running();
        w.update(100 * MS, None);
        assert_eq!(w.health(), Health::Failsafe(FailsafeCause::Stale));
        assert_eq!(
            w.update(110 * MS, Some(FrameCheck::Valid)),
            Transition::None
        );
        assert_eq!(
            w.update(120 * MS, Some(FrameCheck::Valid)),
            Transition::None
        );
        // A bad frame restarts the count.
        assert_eq!(
            w.update(130 * MS, Some(FrameCheck::RobotNotTracked)),
            Transition::None
        );
        assert_eq!(w.health(), Health::Failsafe(FailsafeCause::RobotNotTracked));
        assert_eq!(
            w.update(140 * MS, Some(FrameCheck::Valid)),
            Transition::None
        );
        assert_eq!(
            w.update(150 * MS, Some(FrameCheck::Valid)),
            Transition::None
        );
        assert_eq!(
            w.update(160 * MS, Some(FrameCheck::Valid)),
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
            assert_eq!(w.update(t, Some(FrameCheck::Valid)), Transition::None);
        }
        assert!(matches!(w.health(), Health::Failsafe(_)));
    }
}
