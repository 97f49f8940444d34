//! The stack's clocks: CLOCK_MONOTONIC in nanoseconds, the same in every process on the host
//! and the clock of every stamp inside the stack ([`monotonic_ns`]); and the wall clock for
//! what leaves the stack ([`WallClock`]: one offset from CLOCK_MONOTONIC to Unix time,
//! measured once at trial start and held for the trial, so a stamp never steps inside a trial
//! when NTP or PTP slews the system clock), with what the kernel says of the clock's
//! synchronisation ([`ClockSync`]). docs/bus.md, "Clocks".
//!
//! ```
//! use onav_rt::clock::{monotonic_ns, realtime_ns, WallClock};
//! let clock = WallClock::measure();
//! // A monotonic stamp taken now maps to about the Unix time now.
//! let mapped = clock.to_unix_ns(monotonic_ns());
//! assert!(mapped.abs_diff(realtime_ns()) < 1_000_000_000);
//! assert_eq!(clock.to_unix_ns(clock.monotonic_ns), clock.unix_ns);
//! ```

/// Nanoseconds of CLOCK_MONOTONIC.
///
/// # Panics
///
/// If `clock_gettime` fails, which it cannot for CLOCK_MONOTONIC on Linux: its only errors are
/// EINVAL (a clock the kernel lacks; CLOCK_MONOTONIC is in every Linux since 2.6) and EFAULT (a
/// bad pointer; the timespec is ours). Should it fail anyway every stamp, deadline and age the
/// stack takes would be wrong, so it stops loudly rather than return a zero (as `std::time::
/// Instant::now` does for the same call).
pub fn monotonic_ns() -> u64 {
    read_clock(libc::CLOCK_MONOTONIC)
}

/// Nanoseconds of CLOCK_REALTIME: Unix time (0 before 1970). The wall clock steps and slews;
/// stamps that leave the stack use [`WallClock::to_unix_ns`] instead, which does neither
/// within a trial.
///
/// # Panics
///
/// As [`monotonic_ns`] (CLOCK_REALTIME cannot fail either).
pub fn realtime_ns() -> u64 {
    read_clock(libc::CLOCK_REALTIME)
}

#[inline]
fn read_clock(clock: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec owned by this frame.
    let rc = unsafe { libc::clock_gettime(clock, &mut ts) };
    if rc != 0 {
        clock_failed(clock);
    }
    (ts.tv_sec.max(0) as u64) * 1_000_000_000 + ts.tv_nsec as u64
}

/// The failure [`monotonic_ns`] and [`realtime_ns`] cannot have, out of their inlined path.
#[cold]
#[inline(never)]
fn clock_failed(clock: libc::clockid_t) -> ! {
    panic!(
        "clock_gettime({}) failed: {}",
        if clock == libc::CLOCK_MONOTONIC {
            "CLOCK_MONOTONIC"
        } else {
            "CLOCK_REALTIME"
        },
        std::io::Error::last_os_error()
    )
}

/// One offset from CLOCK_MONOTONIC to Unix time, measured once (at trial start) and applied to
/// every stamp of the trial that leaves the stack: MCAP log and publish times, `/tf` and
/// `TwistStamped` header stamps.
///
/// [`WallClock::measure`] reads CLOCK_MONOTONIC, CLOCK_REALTIME, CLOCK_MONOTONIC back to back
/// [`WallClock::TRIES`] times and keeps the try whose two monotonic reads are closest (a try
/// the scheduler interrupted has a wide gap): the realtime read lies between them, so it is
/// paired with their midpoint, to within half the gap.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WallClock {
    /// The realtime read of the kept try, Unix ns.
    pub unix_ns: u64,
    /// The midpoint of the kept try's two monotonic reads, ns.
    pub monotonic_ns: u64,
    /// The kept try's gap between its two monotonic reads, ns: the offset is known to within
    /// half of it (0 for an offset not measured here, e.g. read back from a file).
    pub gap_ns: u64,
}

impl WallClock {
    /// Back-to-back reads [`WallClock::measure`] takes the best of.
    pub const TRIES: usize = 7;

    /// Measures the offset now (see the type's docs).
    pub fn measure() -> WallClock {
        let mut best: Option<WallClock> = None;
        for _ in 0..Self::TRIES {
            let before = monotonic_ns();
            let unix_ns = realtime_ns();
            let after = monotonic_ns();
            let gap_ns = after - before;
            if best.is_none_or(|b| gap_ns < b.gap_ns) {
                best = Some(WallClock {
                    unix_ns,
                    monotonic_ns: before + gap_ns / 2,
                    gap_ns,
                });
            }
        }
        // TRIES > 0: the loop ran.
        best.unwrap_or(WallClock {
            unix_ns: realtime_ns(),
            monotonic_ns: monotonic_ns(),
            gap_ns: u64::MAX,
        })
    }

    /// A wall clock from a known pair of reads (a trial's recorded start), gap unknown (0).
    pub fn from_pair(unix_ns: u64, monotonic_ns: u64) -> WallClock {
        WallClock {
            unix_ns,
            monotonic_ns,
            gap_ns: 0,
        }
    }

    /// Unix ns minus CLOCK_MONOTONIC ns: what is added to a monotonic stamp.
    pub fn offset_ns(&self) -> i64 {
        self.unix_ns as i64 - self.monotonic_ns as i64
    }

    /// The Unix time of a CLOCK_MONOTONIC stamp under this offset (saturating at 0 and
    /// `u64::MAX`).
    #[inline]
    pub fn to_unix_ns(&self, monotonic_ns: u64) -> u64 {
        monotonic_ns.saturating_add_signed(self.offset_ns())
    }
}

/// What the kernel says of the system clock's synchronisation (`adjtimex(2)` with no change
/// asked, which needs no privilege), and which time daemon seems to run.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ClockSync {
    /// `synchronised` (the kernel's clock state is `TIME_OK`/`TIME_INS`/`TIME_DEL`/`TIME_OOP`/
    /// `TIME_WAIT` and `STA_UNSYNC` is clear), `unsynchronised` (`TIME_ERROR` or `STA_UNSYNC`),
    /// or `unknown` (the call failed).
    pub state: &'static str,
    /// The kernel's `status` bits (`STA_*`), if read.
    pub status: Option<i32>,
    /// Estimated error, µs (`esterror`), if read.
    pub est_error_us: Option<i64>,
    /// Maximum error, µs (`maxerror`), if read.
    pub max_error_us: Option<i64>,
    /// The time daemons whose run files exist (`chrony`, `ntpd`, `systemd-timesyncd`, `ptp4l`,
    /// `phc2sys`), comma separated, or `unknown` when none is seen.
    pub daemon: String,
}

impl ClockSync {
    /// Reads the kernel's clock state now (cheap: one system call and a few `stat`s).
    pub fn read() -> ClockSync {
        // SAFETY: timex is plain old data; all zeros (modes = 0) asks for no change.
        let mut tx: libc::timex = unsafe { std::mem::zeroed() };
        // SAFETY: `tx` is a valid, writable timex owned by this frame; modes = 0 only reads.
        let rc = unsafe { libc::adjtimex(&mut tx) };
        let daemon = Self::daemons();
        if rc < 0 {
            return ClockSync {
                state: "unknown",
                status: None,
                est_error_us: None,
                max_error_us: None,
                daemon,
            };
        }
        let unsync = rc == libc::TIME_ERROR || tx.status & libc::STA_UNSYNC != 0;
        ClockSync {
            state: if unsync {
                "unsynchronised"
            } else {
                "synchronised"
            },
            status: Some(tx.status),
            est_error_us: Some(tx.esterror as i64),
            max_error_us: Some(tx.maxerror as i64),
            daemon,
        }
    }

    /// The time daemons that seem to run, by their run files.
    fn daemons() -> String {
        let found: Vec<&str> = [
            ("chrony", "/run/chrony/chronyd.pid"),
            ("chrony", "/var/run/chrony/chronyd.pid"),
            ("ntpd", "/run/ntpd.pid"),
            ("systemd-timesyncd", "/run/systemd/timesync/synchronized"),
            ("ptp4l", "/run/ptp4l.pid"),
            ("ptp4l", "/var/run/ptp4l"),
            ("phc2sys", "/run/phc2sys.pid"),
        ]
        .iter()
        .filter(|(_, path)| std::path::Path::new(path).exists())
        .map(|(name, _)| *name)
        .fold(Vec::new(), |mut v, n| {
            if !v.contains(&n) {
                v.push(n);
            }
            v
        });
        if found.is_empty() {
            "unknown".to_owned()
        } else {
            found.join(",")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_never_goes_back() {
        let a = monotonic_ns();
        let b = monotonic_ns();
        assert!(b >= a);
    }

    #[test]
    fn the_offset_maps_monotonic_to_unix_time() {
        let clock = WallClock::measure();
        assert!(clock.gap_ns < 1_000_000, "gap {} ns", clock.gap_ns);
        let now = realtime_ns();
        let mapped = clock.to_unix_ns(monotonic_ns());
        assert!(mapped.abs_diff(now) < 1_000_000_000, "{mapped} vs {now}");
        // After 2020.
        assert!(clock.unix_ns > 1_577_836_800_000_000_000);
        let back = WallClock::from_pair(clock.unix_ns, clock.monotonic_ns);
        assert_eq!(back.offset_ns(), clock.offset_ns());
        assert_eq!(back.to_unix_ns(0), clock.unix_ns - clock.monotonic_ns);
        assert_eq!(
            WallClock::from_pair(5, 10).to_unix_ns(3),
            0,
            "saturates at 0"
        );
    }

    #[test]
    fn the_sync_state_is_read_or_unknown() {
        let sync = ClockSync::read();
        assert!(
            ["synchronised", "unsynchronised", "unknown"].contains(&sync.state),
            "{sync:?}"
        );
        assert!(!sync.daemon.is_empty());
    }
}
