//! The write path allocates nothing per message once warmed up (docs/logging.md): CDR is
//! encoded into a reused buffer. What allocates is the `mcap` crate at chunk boundaries (its
//! per-chunk message indexes, about 60 allocations per chunk here) and the amortised growth of
//! the open chunk's indexes; this test keeps one chunk open to see the per-message cost alone.

#![allow(clippy::unwrap_used)]

mod common;

use common::*;
use onav_logger::{TrialMeta, TrialWriter, WriterOptions};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

/// Counts every allocation and reallocation of the process.
struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: every method forwards to the system allocator with the caller's arguments.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded as received.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded as received.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded as received.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn writing_messages_does_not_allocate_per_message() {
    let dir = tempfile::tempdir().unwrap();
    let mut w = TrialWriter::create(
        dir.path(),
        &TrialMeta::new("alloc"),
        &WriterOptions {
            chunk_size: 16 * 1024 * 1024,
            ..WriterOptions::default()
        },
    )
    .unwrap();
    let tick = |w: &mut TrialWriter, k: u64| {
        w.write(&frame(k)).unwrap();
        w.write(&state(k)).unwrap();
        w.write(&cmd(k)).unwrap();
        w.write(&timing(k)).unwrap();
    };
    for k in 0..2_000 {
        tick(&mut w, k);
    }
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    let ticks = 10_000;
    for k in 2_000..2_000 + ticks {
        tick(&mut w, k);
    }
    let allocations = ALLOCATIONS.load(Ordering::Relaxed) - before;
    // 6 messages per tick (with /tf and /cmd_vel): only the indexes' doubling may allocate.
    let messages = ticks * 6;
    assert!(
        allocations < 100,
        "{allocations} allocations for {messages} messages"
    );
    w.finish().unwrap();
}
