//! The machine a bench ran on, as the report states it: kernel, preemption model, CPUs, and
//! whether it is virtualised; and the interval of a figure across the bench's windows.
//!
//! Read, never guessed: the kernel from `/proc/sys/kernel/osrelease` and `uname -v`'s text
//! (`/proc/sys/kernel/version`); PREEMPT_RT from `/sys/kernel/realtime` (present and `1` on an
//! RT kernel) and the model from the version text (`PREEMPT_RT`, `PREEMPT_DYNAMIC`, `PREEMPT`,
//! else none) with the dynamic model's current choice from `/sys/kernel/debug/sched/preempt`
//! when debugfs is readable; the CPUs from `/proc/cpuinfo`; virtualisation from the CPU's
//! `hypervisor` flag (cpuid's hypervisor bit, as the kernel reports it), the DMI vendor and
//! product (`/sys/class/dmi/id`) and `systemd-detect-virt` when installed.

use serde::Serialize;

/// The machine, as read at the bench's start.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Machine {
    /// `uname -r`.
    pub kernel: String,
    /// `uname -v` (the build's flags: SMP, PREEMPT_DYNAMIC, PREEMPT_RT, ...).
    pub kernel_version: String,
    /// `/sys/kernel/realtime` is `1` (a PREEMPT_RT kernel).
    pub realtime: bool,
    /// The preemption model: `PREEMPT_RT`, `PREEMPT_DYNAMIC`, `PREEMPT` or `none`.
    pub preemption: String,
    /// The dynamic model's current mode (`/sys/kernel/debug/sched/preempt`, e.g. `full`),
    /// when readable.
    pub preempt_mode: Option<String>,
    /// Online CPUs.
    pub cpus: usize,
    /// The CPU model name.
    pub cpu_model: String,
    /// The CPU reports a hypervisor (cpuid's hypervisor bit: `hypervisor` in its flags).
    pub hypervisor_flag: bool,
    /// DMI vendor and product, when present.
    pub dmi: Option<String>,
    /// `systemd-detect-virt`'s answer, when installed (`none` on bare metal).
    pub detect_virt: Option<String>,
    /// Virtualised (or in a container) by any of the above.
    pub virtualised: bool,
}

fn read(path: &str) -> Option<String> {
    std::fs::read_to_string(path)
        .ok()
        .map(|s| s.trim().to_owned())
        .filter(|s| !s.is_empty())
}

impl Machine {
    /// Reads the machine (see the module doc); what cannot be read is left empty.
    pub fn read() -> Machine {
        let kernel_version = read("/proc/sys/kernel/version").unwrap_or_default();
        let realtime = read("/sys/kernel/realtime").as_deref() == Some("1");
        let preemption = if realtime || kernel_version.contains("PREEMPT_RT") {
            "PREEMPT_RT"
        } else if kernel_version.contains("PREEMPT_DYNAMIC") {
            "PREEMPT_DYNAMIC"
        } else if kernel_version.contains("PREEMPT") {
            "PREEMPT"
        } else {
            "none"
        };
        let cpuinfo = read("/proc/cpuinfo").unwrap_or_default();
        let field = |name: &str| {
            cpuinfo
                .lines()
                .find(|l| l.starts_with(name))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_owned())
        };
        let hypervisor_flag =
            field("flags").is_some_and(|flags| flags.split_whitespace().any(|f| f == "hypervisor"));
        let dmi = match (
            read("/sys/class/dmi/id/sys_vendor"),
            read("/sys/class/dmi/id/product_name"),
        ) {
            (None, None) => None,
            (v, p) => Some(format!(
                "{} {}",
                v.unwrap_or_default(),
                p.unwrap_or_default()
            )),
        };
        let detect_virt = std::process::Command::new("systemd-detect-virt")
            .output()
            .ok()
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
            .filter(|s| !s.is_empty());
        let virtualised = hypervisor_flag || detect_virt.as_deref().is_some_and(|v| v != "none");
        // SAFETY: sysconf takes a constant and touches no memory.
        let online = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
        Machine {
            kernel: read("/proc/sys/kernel/osrelease").unwrap_or_default(),
            kernel_version,
            realtime,
            preemption: preemption.to_owned(),
            preempt_mode: read("/sys/kernel/debug/sched/preempt"),
            cpus: usize::try_from(online).unwrap_or(0),
            cpu_model: field("model name").unwrap_or_default(),
            hypervisor_flag,
            dmi,
            detect_virt,
            virtualised,
        }
    }
}

impl std::fmt::Display for Machine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "machine: Linux {} ({}), preemption {}{}{}, {} CPUs ({}), {}",
            self.kernel,
            self.kernel_version,
            self.preemption,
            self.preempt_mode
                .as_ref()
                .map_or(String::new(), |m| format!(" ({m})")),
            if self.realtime { ", realtime" } else { "" },
            self.cpus,
            self.cpu_model,
            if self.virtualised {
                format!(
                    "virtualised (hypervisor flag {}, detect-virt {}, DMI {})",
                    self.hypervisor_flag,
                    self.detect_virt.as_deref().unwrap_or("n/a"),
                    self.dmi.as_deref().unwrap_or("n/a")
                )
            } else {
                "bare metal".to_owned()
            }
        )
    }
}

/// A figure across windows: the median and the 10 % and 90 % points of its per-window values.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Interval {
    /// Median of the per-window values.
    pub median: f64,
    /// 10th percentile (nearest rank).
    pub p10: f64,
    /// 90th percentile (nearest rank).
    pub p90: f64,
    /// Windows with a value.
    pub n: usize,
}

impl Interval {
    /// The interval of the finite values; `None` when there is none.
    pub fn of(values: impl IntoIterator<Item = Option<f64>>) -> Option<Interval> {
        let mut v: Vec<f64> = values
            .into_iter()
            .flatten()
            .filter(|x| x.is_finite())
            .collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let n = v.len();
        let rank = |q: f64| v[((q * n as f64).ceil() as usize).clamp(1, n) - 1];
        let median = if n % 2 == 1 {
            v[n / 2]
        } else {
            (v[n / 2 - 1] + v[n / 2]) / 2.0
        };
        Some(Interval {
            median,
            p10: rank(0.1),
            p90: rank(0.9),
            n,
        })
    }
}

impl std::fmt::Display for Interval {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{:.2} (10-90 %: {:.2}-{:.2}, {} windows)",
            self.median, self.p10, self.p90, self.n
        )
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn the_interval_is_the_median_and_the_10_and_90_percent_ranks() {
        let i = Interval::of((1..=10).map(|x| Some(f64::from(x)))).unwrap();
        assert_eq!((i.median, i.p10, i.p90, i.n), (5.5, 1.0, 9.0, 10));
        assert!(Interval::of([None, Some(f64::NAN)]).is_none());
    }

    #[test]
    fn this_machine_is_read() {
        let m = Machine::read();
        assert!(!m.kernel.is_empty() && m.cpus > 0, "{m}");
    }
}
