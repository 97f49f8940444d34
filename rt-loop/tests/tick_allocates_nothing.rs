//! The loop's per-tick path (receive, watchdog, observation, law, publish, events) allocates
//! nothing of its own. The loop runs on the in-process bus (the same ports and tick, nothing in
//! `/dev/shm`). iceoryx2 0.10 itself allocates one small `Arc` (48 bytes, its
//! `ChunkMutSharedState`) per sample loaned for sending, in every loan path; so the test counts
//! exactly one allocation per sample the tick published, and any other allocation fails it.
#![allow(clippy::unwrap_used)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

use onav_bus::ipc::Bus;
use onav_bus::{Body, DriveMode, MocapFrame};
use onav_rt_loop::live::{LiveLoop, LoopConfig};

/// Counts the allocations of the thread that has counting switched on.
struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

// SAFETY: every call is forwarded unchanged to the system allocator; counting touches only an
// atomic and a const-initialised thread-local, neither of which allocates.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn frame(n: u64, tracked: bool) -> MocapFrame {
    let mut frame = MocapFrame::EMPTY;
    frame.frame_number = n;
    let mut robot = Body::tracked(
        0,
        "jackal",
        [0.01 * n as f64, 0.0, 0.0],
        [1.0, 0.0, 0.0, 0.0],
    );
    if !tracked {
        robot.flags = Body::OCCLUDED;
    }
    frame.push(robot);
    frame.push(Body::tracked(
        1,
        "alice",
        [5.0, 0.3, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ));
    frame.push(Body::tracked(
        2,
        "bob",
        [7.0, -0.5, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ));
    frame
}

#[test]
fn a_tick_allocates_only_iceoryx2s_one_arc_per_published_sample() {
    // The test's own prefix (in-process: nothing in /dev/shm); removed when dropped.
    let prefix = onav_bus::prefix::OwnedPrefix::unique("alloc");
    let loop_bus = Bus::open_local("loop", &prefix).unwrap();
    let source_bus = Bus::open_local("source", &prefix).unwrap();
    let config = LoopConfig::from_toml_str(
        "rate_hz = 100.0\nrobot = \"jackal\"\nhumans = [\"alice\", \"bob\"]\ngoal = [20.0, 0.0]\n",
    )
    .unwrap();
    let mut live = LiveLoop::open(&config, &loop_bus).unwrap();
    // Subscribers of the loop's outputs, so its publishes really deliver.
    let mut cmd = source_bus.cmd_subscriber().unwrap();
    let mut events = source_bus.events_subscriber().unwrap();
    let mut frames = source_bus.mocap_publisher().unwrap();

    // Warm up: connections are made on first use.
    for n in 0..5 {
        frames.publish(&mut frame(n, true)).unwrap();
        live.tick(0, 0, 0).unwrap();
    }
    cmd.latest().unwrap();
    events.latest().unwrap();

    let mut modes = Vec::with_capacity(64);
    let mut counted: u64 = 0;
    for n in 5..45 {
        // Frames 20..23 have the robot occluded: failsafe, then recovery.
        frames
            .publish(&mut frame(n, !(20..23).contains(&n)))
            .unwrap();
        COUNTING.with(|c| c.set(true));
        let outcome = live.tick(n, n, 0);
        COUNTING.with(|c| c.set(false));
        counted += 1;
        modes.push(outcome.unwrap().mode);
    }
    assert!(modes.contains(&DriveMode::Run));
    assert!(modes.contains(&DriveMode::Failsafe));
    assert_eq!(modes.last(), Some(&DriveMode::Run));
    let mut trial_events = 0;
    while events.try_recv().unwrap().is_some() {
        trial_events += 1;
    }
    assert_eq!(trial_events, 2, "failsafe entered and left");
    // Per tick: DriveCommand, NavState, TickTiming; plus the trial events.
    let published = 3 * counted + trial_events;
    assert_eq!(
        ALLOCATIONS.load(Ordering::Relaxed),
        published,
        "allocations during {counted} ticks beyond iceoryx2's one per published sample"
    );
}
