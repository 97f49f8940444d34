//! The fixed-period timer on absolute CLOCK_MONOTONIC deadlines, and the opt-in real-time settings.
//!
//! [`PeriodicTimer`] sleeps with `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)` until each
//! deadline of a fixed grid (`start + k * period`), never `sleep(period)`, so the loop's period
//! does not drift with the work it does. A deadline already past when the loop asks for it is
//! an overrun: it is counted and skipped, and the next deadline stays on the grid.
//!
//! [`apply_rt_settings`] applies the requested [`RtSettings`] (SCHED_FIFO priority, `mlockall`,
//! CPU affinity; timer slack 1 ns always) and reports in an [`RtReport`] which took effect and
//! the OS error of each that did not, so an unprivileged loop still runs and says what it lacks.
//!
//! Config keys ([`RtSettings`], TOML): `fifo_priority` (1..=99, unset = normal scheduling),
//! `mlockall` (default false), `cpu` (unset = any CPU).

use std::fmt;
use std::time::Duration;

use crate::clock::monotonic_ns;
use serde::{Deserialize, Serialize};

/// Nanoseconds per second.
const NS_PER_S: u64 = 1_000_000_000;

/// Sleeps until CLOCK_MONOTONIC reaches `deadline_ns` (absolute), resuming after signals (EINTR).
/// Returns at once when the deadline is already past.
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / NS_PER_S) as libc::time_t,
        tv_nsec: (deadline_ns % NS_PER_S) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; with TIMER_ABSTIME the remainder pointer is unused
        // and may be null.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        // clock_nanosleep returns the error number itself; EINTR: a signal came, sleep on
        // (the deadline is absolute, so nothing drifts).
        if rc != libc::EINTR {
            return;
        }
    }
}

/// The first deadline on the grid `last + k * period` (k >= 1) that is still ahead of `now`,
/// and how many grid deadlines were skipped (already past) to get there.
pub fn next_on_grid(last_deadline_ns: u64, period_ns: u64, now_ns: u64) -> (u64, u64) {
    let next = last_deadline_ns + period_ns;
    if now_ns < next || period_ns == 0 {
        return (next, 0);
    }
    let skipped = (now_ns - next) / period_ns + 1;
    (next + skipped * period_ns, skipped)
}

/// A period the timer cannot run.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TimerError {
    /// The period is zero.
    #[error("timer period must be greater than zero")]
    ZeroPeriod,
}

/// One wake-up of the [`PeriodicTimer`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Wake {
    /// Tick number, from 0.
    pub tick: u64,
    /// The absolute deadline slept until, ns.
    pub deadline_ns: u64,
    /// When the thread woke, ns (`wake_ns - deadline_ns` is the lateness).
    pub wake_ns: u64,
    /// Deadlines skipped before this one because they were already past (overruns).
    pub skipped: u64,
}

impl Wake {
    /// How late the wake-up was, ns.
    pub fn lateness_ns(&self) -> u64 {
        self.wake_ns.saturating_sub(self.deadline_ns)
    }
}

/// A fixed-period timer on absolute deadlines.
#[derive(Debug, Clone)]
pub struct PeriodicTimer {
    period_ns: u64,
    next_deadline_ns: u64,
    tick: u64,
    overruns: u64,
}

impl PeriodicTimer {
    /// A timer whose first deadline is one period from now.
    pub fn new(period: Duration) -> Result<PeriodicTimer, TimerError> {
        let period_ns = u64::try_from(period.as_nanos()).unwrap_or(u64::MAX);
        PeriodicTimer::starting_at(monotonic_ns().saturating_add(period_ns), period)
    }

    /// A timer whose first deadline is `first_deadline_ns` (CLOCK_MONOTONIC).
    pub fn starting_at(
        first_deadline_ns: u64,
        period: Duration,
    ) -> Result<PeriodicTimer, TimerError> {
        let period_ns = u64::try_from(period.as_nanos()).unwrap_or(u64::MAX);
        if period_ns == 0 {
            return Err(TimerError::ZeroPeriod);
        }
        Ok(PeriodicTimer {
            period_ns,
            next_deadline_ns: first_deadline_ns,
            tick: 0,
            overruns: 0,
        })
    }

    /// Sleeps until the next deadline and returns the wake-up. A deadline already past when
    /// this is called is skipped and counted as an overrun (the grid is kept).
    pub fn wait(&mut self) -> Wake {
        let now = monotonic_ns();
        let mut skipped = 0;
        if now > self.next_deadline_ns {
            // Missed: keep the grid, take the first deadline still ahead. The missed deadline
            // itself is one overrun, plus every grid deadline passed after it.
            let (next, n) = next_on_grid(self.next_deadline_ns, self.period_ns, now);
            skipped = n + 1;
            self.next_deadline_ns = next;
            self.overruns += skipped;
        }
        let deadline_ns = self.next_deadline_ns;
        sleep_until_ns(deadline_ns);
        let wake_ns = monotonic_ns();
        let wake = Wake {
            tick: self.tick,
            deadline_ns,
            wake_ns,
            skipped,
        };
        self.tick += 1;
        self.next_deadline_ns = deadline_ns + self.period_ns;
        wake
    }

    /// The period, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// The deadline the next [`PeriodicTimer::wait`] sleeps until (unless it is missed).
    pub fn next_deadline_ns(&self) -> u64 {
        self.next_deadline_ns
    }

    /// Deadlines skipped so far.
    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    /// Wake-ups so far.
    pub fn ticks(&self) -> u64 {
        self.tick
    }
}

/// The bare baseline: the same timer with no work, `samples` wake-ups at `period`; returns the
/// lateness of each wake-up, ns (the cyclictest equivalent the benchmarks compare against).
pub fn baseline(period: Duration, samples: usize) -> Result<Vec<u64>, TimerError> {
    let mut timer = PeriodicTimer::new(period)?;
    let mut lateness = Vec::with_capacity(samples);
    for _ in 0..samples {
        lateness.push(timer.wait().lateness_ns());
    }
    Ok(lateness)
}

/// The real-time settings a process asks for (all opt-in; timer slack 1 ns is always applied).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RtSettings {
    /// SCHED_FIFO with this priority (1..=99); unset: normal scheduling.
    #[serde(default)]
    pub fifo_priority: Option<i32>,
    /// Lock all current and future memory (`mlockall`), so no page fault stalls the loop.
    #[serde(default)]
    pub mlockall: bool,
    /// Pin the thread to this CPU; unset: any CPU.
    #[serde(default)]
    pub cpu: Option<usize>,
    /// Hold a PM QoS request for at most this CPU wake-up latency, us (`/dev/cpu_dma_latency`,
    /// as `cyclictest` does by default): 0 keeps idle CPUs polling rather than halting, which
    /// on a VM saves the hypervisor exit a halted vCPU costs to wake (tens of us). Held until
    /// the process exits; the request is system-wide while held. Unset: no request.
    #[serde(default)]
    pub cpu_dma_latency_us: Option<u32>,
}

/// A refused [`RtSettings`] value.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RtSettingsError {
    /// `fifo_priority` outside 1..=99.
    #[error("rt.fifo_priority must be within 1..=99, got {0}")]
    FifoPriority(i32),
    /// `cpu` is not a CPU this machine has.
    #[error("rt.cpu must be below the number of CPUs ({available}), got {cpu}")]
    Cpu {
        /// The requested CPU.
        cpu: usize,
        /// CPUs on this machine.
        available: usize,
    },
}

impl RtSettings {
    /// Checks the values, naming the bad field.
    pub fn validate(&self) -> Result<(), RtSettingsError> {
        if let Some(p) = self.fifo_priority {
            if !(1..=99).contains(&p) {
                return Err(RtSettingsError::FifoPriority(p));
            }
        }
        if let Some(cpu) = self.cpu {
            // SAFETY: sysconf takes a constant and touches no memory.
            let configured = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_CONF) };
            let available = usize::try_from(configured).unwrap_or(1).max(1);
            if cpu >= available || cpu >= libc::CPU_SETSIZE as usize {
                return Err(RtSettingsError::Cpu { cpu, available });
            }
        }
        Ok(())
    }
}

/// What became of one requested setting.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SettingOutcome {
    /// Not asked for.
    NotRequested,
    /// Took effect.
    Applied,
    /// Refused by the OS, with its error.
    Refused(String),
}

impl SettingOutcome {
    /// Whether the setting took effect.
    pub fn applied(&self) -> bool {
        matches!(self, SettingOutcome::Applied)
    }

    fn from_rc(rc: libc::c_int) -> SettingOutcome {
        if rc == 0 {
            SettingOutcome::Applied
        } else {
            SettingOutcome::Refused(std::io::Error::last_os_error().to_string())
        }
    }
}

impl fmt::Display for SettingOutcome {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SettingOutcome::NotRequested => write!(f, "off"),
            SettingOutcome::Applied => write!(f, "ok"),
            SettingOutcome::Refused(e) => write!(f, "refused ({e})"),
        }
    }
}

/// Which real-time settings took effect (printed by the loop at start).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RtReport {
    /// SCHED_FIFO at the requested priority.
    pub fifo: SettingOutcome,
    /// The priority asked for, if any.
    pub fifo_priority: Option<i32>,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)`.
    pub mlockall: SettingOutcome,
    /// CPU affinity.
    pub affinity: SettingOutcome,
    /// The CPU asked for, if any.
    pub cpu: Option<usize>,
    /// `PR_SET_TIMERSLACK` 1 ns (always requested).
    pub timer_slack: SettingOutcome,
    /// The PM QoS wake-up latency request (`/dev/cpu_dma_latency`).
    pub cpu_dma_latency: SettingOutcome,
    /// The latency asked for, us, if any.
    pub cpu_dma_latency_us: Option<u32>,
}

impl fmt::Display for RtReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.fifo_priority {
            Some(p) => write!(f, "rt: SCHED_FIFO {p} {}", self.fifo)?,
            None => write!(f, "rt: SCHED_FIFO off")?,
        }
        write!(f, ", mlockall {}", self.mlockall)?;
        match self.cpu {
            Some(c) => write!(f, ", cpu {c} {}", self.affinity)?,
            None => write!(f, ", cpu any")?,
        }
        write!(f, ", timer slack 1 ns {}", self.timer_slack)?;
        match self.cpu_dma_latency_us {
            Some(us) => write!(f, ", dma latency {us} us {}", self.cpu_dma_latency),
            None => Ok(()),
        }
    }
}

/// The process's PM QoS request, held open (the request lasts while the file is open).
static PM_QOS: std::sync::Mutex<Option<std::fs::File>> = std::sync::Mutex::new(None);

/// Holds `/dev/cpu_dma_latency` at `us` for the rest of the process (a later call replaces the
/// request).
fn hold_cpu_dma_latency(us: u32) -> SettingOutcome {
    use std::io::Write as _;
    let value = i32::try_from(us).unwrap_or(i32::MAX).to_ne_bytes();
    let opened = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/cpu_dma_latency")
        .and_then(|mut file| file.write_all(&value).map(|()| file));
    match opened {
        Ok(file) => {
            if let Ok(mut held) = PM_QOS.lock() {
                *held = Some(file);
            }
            SettingOutcome::Applied
        }
        Err(e) => SettingOutcome::Refused(e.to_string()),
    }
}

/// Applies `settings` to the calling thread (and process, for `mlockall`); never fails: each
/// setting's outcome is in the report.
pub fn apply_rt_settings(settings: &RtSettings) -> RtReport {
    // SAFETY: prctl(PR_SET_TIMERSLACK, 1) takes an integer argument and touches no memory.
    let timer_slack = SettingOutcome::from_rc(unsafe {
        libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong, 0, 0, 0)
    });

    let mlockall = if settings.mlockall {
        // SAFETY: mlockall takes flags only.
        SettingOutcome::from_rc(unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) })
    } else {
        SettingOutcome::NotRequested
    };

    let affinity = match settings.cpu {
        Some(cpu) if cpu < libc::CPU_SETSIZE as usize => {
            // SAFETY: cpu_set_t is plain data, zeroed is the empty set; CPU_SET is given an
            // index below CPU_SETSIZE; sched_setaffinity reads `size_of::<cpu_set_t>()` bytes.
            unsafe {
                let mut set: libc::cpu_set_t = std::mem::zeroed();
                libc::CPU_SET(cpu, &mut set);
                SettingOutcome::from_rc(libc::sched_setaffinity(
                    0,
                    std::mem::size_of::<libc::cpu_set_t>(),
                    &set,
                ))
            }
        }
        Some(cpu) => SettingOutcome::Refused(format!("cpu {cpu} is beyond CPU_SETSIZE")),
        None => SettingOutcome::NotRequested,
    };

    let fifo = match settings.fifo_priority {
        Some(priority) => {
            let param = libc::sched_param {
                sched_priority: priority,
            };
            // SAFETY: `param` is a valid sched_param for the duration of the call; pid 0 is
            // the calling thread.
            SettingOutcome::from_rc(unsafe {
                libc::sched_setscheduler(0, libc::SCHED_FIFO, &param)
            })
        }
        None => SettingOutcome::NotRequested,
    };

    let cpu_dma_latency = match settings.cpu_dma_latency_us {
        Some(us) => hold_cpu_dma_latency(us),
        None => SettingOutcome::NotRequested,
    };

    RtReport {
        fifo,
        fifo_priority: settings.fifo_priority,
        mlockall,
        affinity,
        cpu: settings.cpu,
        timer_slack,
        cpu_dma_latency,
        cpu_dma_latency_us: settings.cpu_dma_latency_us,
    }
}

/// The CPUs the calling thread may run on (its `sched_getaffinity` mask), lowest first: where
/// a `cpu` setting can take effect here.
pub fn allowed_cpus() -> std::io::Result<Vec<usize>> {
    // SAFETY: cpu_set_t is plain data (zeroed is the empty set); sched_getaffinity writes at
    // most `size_of::<cpu_set_t>()` bytes into it; CPU_ISSET reads it with indices below
    // CPU_SETSIZE.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return Err(std::io::Error::last_os_error());
        }
        Ok((0..libc::CPU_SETSIZE as usize)
            .filter(|&cpu| libc::CPU_ISSET(cpu, &set))
            .collect())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).
mod tests {
    use super::*;

    #[test]
    fn next_deadline_stays_on_the_grid_and_counts_skipped_slots() {
        // On time: the next slot.
        assert_eq!(next_on_grid(1_000, 100, 1_050), (1_100, 0));
        // Exactly at the next deadline: it is past, skip it.
        assert_eq!(next_on_grid(1_000, 100, 1_100), (1_200, 1));
        // 3.5 periods after the last deadline: 1100..1400 are past, 1500 is next.
        assert_eq!(next_on_grid(1_000, 100, 1_450), (1_500, 4));
    }

    #[test]
    fn timer_wakes_at_or_after_each_deadline_on_a_fixed_grid() {
        let period = Duration::from_millis(2);
        let mut timer = PeriodicTimer::new(period).unwrap();
        let first = timer.wait();
        let mut last = first;
        for _ in 0..10 {
            let wake = timer.wait();
            assert!(wake.wake_ns >= wake.deadline_ns);
            assert_eq!(
                (wake.deadline_ns - first.deadline_ns) % timer.period_ns(),
                0
            );
            assert_eq!(wake.tick, last.tick + 1);
            last = wake;
        }
    }

    #[test]
    fn a_long_tick_is_an_overrun_and_the_grid_is_kept() {
        let period = Duration::from_millis(2);
        let mut timer = PeriodicTimer::new(period).unwrap();
        let first = timer.wait();
        // Work for longer than two periods (busy, so no sleep is involved).
        while monotonic_ns() < first.deadline_ns + 5 * timer.period_ns() {}
        let late = timer.wait();
        assert!(late.skipped >= 2, "skipped {}", late.skipped);
        assert_eq!(timer.overruns(), late.skipped);
        assert_eq!(
            (late.deadline_ns - first.deadline_ns) % timer.period_ns(),
            0
        );
        assert!(late.deadline_ns > first.deadline_ns + 5 * timer.period_ns());
        // Every grid deadline between the two wake-ups was missed, and each is counted.
        assert_eq!(
            late.deadline_ns,
            first.deadline_ns + (late.skipped + 1) * timer.period_ns()
        );
    }

    #[test]
    fn a_tick_that_misses_a_single_deadline_counts_one_overrun() {
        let period = Duration::from_millis(20);
        let mut timer = PeriodicTimer::new(period).unwrap();
        let first = timer.wait();
        // Busy past the next deadline but (unless preempted for 10 ms) not the one after.
        while monotonic_ns() < first.deadline_ns + 3 * timer.period_ns() / 2 {}
        let late = timer.wait();
        assert!(late.skipped >= 1, "the missed deadline was not counted");
        assert_eq!(timer.overruns(), late.skipped);
        assert_eq!(
            late.deadline_ns,
            first.deadline_ns + (late.skipped + 1) * timer.period_ns()
        );
    }

    #[test]
    fn zero_period_is_refused() {
        assert_eq!(
            PeriodicTimer::new(Duration::ZERO).unwrap_err(),
            TimerError::ZeroPeriod
        );
    }

    #[test]
    fn baseline_returns_one_lateness_per_wake() {
        let samples = baseline(Duration::from_millis(1), 5).unwrap();
        assert_eq!(samples.len(), 5);
    }

    #[test]
    fn timer_slack_is_always_applied_and_unrequested_settings_are_off() {
        let report = apply_rt_settings(&RtSettings::default());
        assert!(report.timer_slack.applied(), "{report}");
        assert_eq!(report.fifo, SettingOutcome::NotRequested);
        assert_eq!(report.mlockall, SettingOutcome::NotRequested);
        assert_eq!(report.affinity, SettingOutcome::NotRequested);
        assert!(report.to_string().contains("timer slack 1 ns ok"));
    }

    #[test]
    fn requested_settings_are_each_reported_applied_or_refused_with_the_os_error() {
        // A CPU this thread may run on (not CPU 0: a container may not have it), asked for in a
        // thread of its own so the test runner's thread keeps its affinity.
        let cpu = *allowed_cpus().unwrap().last().unwrap();
        let report = std::thread::spawn(move || {
            apply_rt_settings(&RtSettings {
                cpu: Some(cpu),
                ..RtSettings::default()
            })
        })
        .join()
        .unwrap();
        assert_eq!(report.affinity, SettingOutcome::Applied, "{report}");
        assert!(report.to_string().contains(&format!("cpu {cpu} ok")));
        // A CPU beyond the mask is refused, with the OS error (EINVAL: no allowed CPU in it).
        let beyond = allowed_cpus().unwrap().last().unwrap() + 1;
        if beyond < libc::CPU_SETSIZE as usize && !allowed_cpus().unwrap().contains(&beyond) {
            let report = std::thread::spawn(move || {
                apply_rt_settings(&RtSettings {
                    cpu: Some(beyond),
                    ..RtSettings::default()
                })
            })
            .join()
            .unwrap();
            let einval = std::io::Error::from_raw_os_error(libc::EINVAL).to_string();
            assert_eq!(report.affinity, SettingOutcome::Refused(einval), "{report}");
        }
    }

    #[test]
    fn the_wake_up_latency_request_is_reported_held_or_refused() {
        let report = apply_rt_settings(&RtSettings {
            cpu_dma_latency_us: Some(0),
            ..RtSettings::default()
        });
        let line = report.to_string();
        assert!(line.contains("dma latency 0 us"), "{line}");
        // Root may hold it; anyone else is refused by the device's permissions, and says so.
        match &report.cpu_dma_latency {
            SettingOutcome::Applied => {
                assert!(
                    PM_QOS.lock().unwrap().is_some(),
                    "held while the process runs"
                )
            }
            SettingOutcome::Refused(e) => assert!(line.contains(e.as_str()), "{line}"),
            SettingOutcome::NotRequested => panic!("asked for: {line}"),
        }
        let none = apply_rt_settings(&RtSettings::default());
        assert!(!none.to_string().contains("dma latency"));
    }

    #[test]
    fn the_allowed_cpus_hold_the_one_this_thread_runs_on() {
        // SAFETY: sched_getcpu takes nothing and touches no memory.
        let now = unsafe { libc::sched_getcpu() };
        let allowed = allowed_cpus().unwrap();
        assert!(!allowed.is_empty());
        assert!(
            allowed.contains(&usize::try_from(now).unwrap()),
            "{now} not in {allowed:?}"
        );
    }

    #[test]
    fn bad_settings_name_the_field() {
        let err = RtSettings {
            fifo_priority: Some(120),
            ..RtSettings::default()
        }
        .validate()
        .unwrap_err();
        assert!(err.to_string().contains("rt.fifo_priority"));
        let err = RtSettings {
            cpu: Some(100_000),
            ..RtSettings::default()
        }
        .validate()
        .unwrap_err();
        assert!(err.to_string().contains("rt.cpu"));
        let parsed: RtSettings = toml::from_str("fifo_priority = 80\nmlockall = true").unwrap();
        assert_eq!(parsed.fifo_priority, Some(80));
        assert!(toml::from_str::<RtSettings>("priority = 80").is_err());
    }
}
