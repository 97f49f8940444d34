//! The stack's one clock: CLOCK_MONOTONIC in nanoseconds, the same in every process on the host.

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
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec owned by this frame.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    if rc != 0 {
        clock_failed();
    }
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// The failure [`monotonic_ns`] cannot have, out of its inlined path.
#[cold]
#[inline(never)]
fn clock_failed() -> ! {
    panic!(
        "clock_gettime(CLOCK_MONOTONIC) failed: {}",
        std::io::Error::last_os_error()
    )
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
}
