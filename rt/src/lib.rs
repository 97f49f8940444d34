//! The platform layer of onav: the one clock every process stamps with (CLOCK_MONOTONIC ns,
//! [`clock`]) and the wall-clock offset for the stamps that leave the stack ([`WallClock`]),
//! sleeping to absolute deadlines and the fixed-period timer, and the opt-in real-time
//! settings (SCHED_FIFO, `mlockall`, CPU affinity, timer slack) with a report of which took
//! effect ([`sched`]). Everything that touches the kernel's clocks and scheduler lives here,
//! once.
//!
//! ```
//! use onav_rt::{monotonic_ns, sched::sleep_until_ns};
//! let start = monotonic_ns();
//! sleep_until_ns(start + 1_000_000);
//! assert!(monotonic_ns() >= start + 1_000_000);
//! ```

pub mod clock;
pub mod sched;

pub use clock::{monotonic_ns, realtime_ns, ClockSync, WallClock};
