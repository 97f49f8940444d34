//! The per-datagram path (parse, order check, assemble, counters) allocates nothing, for good and
//! malformed datagrams alike (a counting global allocator proves it).

#![allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::net::SocketAddr;

use onav_bus::MocapFrame;
use onav_ingest::assemble::{Handled, Ingest};
use onav_ingest::config::IngestConfig;
use onav_wire::vicon::{self, ViconObject};

thread_local! {
    /// Allocations made by this thread (the test's), not the harness's other threads.
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

struct Counting;

// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

#[test]
fn handling_datagrams_allocates_nothing_good_or_bad() {
    let names: Vec<String> = (0..32).map(|i| format!("body{i:02}")).collect();
    let mut config = IngestConfig::with_bodies(&names[..16]);
    config.pass_unconfigured = true;
    config.source = Some("127.0.0.1".parse().unwrap());
    let objects: Vec<ViconObject> = names
        .iter()
        .enumerate()
        .map(|(i, n)| ViconObject::new(n, [i as f64 * 100.0, 0.0, 0.0], [0.0, 0.0, 0.1]).unwrap())
        .collect();
    let len = vicon::encoded_len(32);
    config.buffer_size = len;
    let datagrams: Vec<Vec<u8>> = (0..100u32)
        .map(|n| {
            let mut buf = vec![0u8; len];
            // Every fifth frame lacks half the bodies (occlusion); frame 50 repeats 49.
            let k = if n % 5 == 0 { 16 } else { 32 };
            vicon::encode(
                n.min(49).max(n.saturating_sub(1)),
                &objects[..k],
                len,
                &mut buf,
            )
            .unwrap();
            buf
        })
        .collect();
    // A NaN in body00's trans_y (frame 1000, after every other frame): the frame is kept,
    // that body flagged.
    let mut nan = vec![0u8; len];
    vicon::encode(1000, &objects, len, &mut nan).unwrap();
    nan[40..48].copy_from_slice(&f64::NAN.to_le_bytes());
    let bad: Vec<Vec<u8>> = vec![
        datagrams[1][..100].to_vec(),
        vec![0u8; 2],
        vec![0u8; len + 1],
    ];
    let from: SocketAddr = "127.0.0.1:40000".parse().unwrap();
    let stranger: SocketAddr = "127.0.0.9:40000".parse().unwrap();
    let mut ingest = Ingest::new(&config);
    let mut frame = MocapFrame::EMPTY;
    let mut published = 0;

    let probe = allocations();
    drop(std::hint::black_box(Vec::<u8>::with_capacity(16)));
    assert!(allocations() > probe, "the counting allocator counts");

    let before = allocations();
    for d in &datagrams {
        if ingest.handle(d, from, 1, &mut frame) == Handled::Publish {
            published += 1;
        }
        for b in &bad {
            assert!(ingest.handle(b, from, 1, &mut frame) != Handled::Publish);
        }
        assert!(ingest.handle(d, stranger, 1, &mut frame) != Handled::Publish);
    }
    assert_eq!(ingest.handle(&nan, from, 1, &mut frame), Handled::Publish);
    let after = allocations();

    assert_eq!(
        after - before,
        0,
        "allocations while handling {} datagrams",
        ingest.stats().datagrams
    );
    assert!(published > 90, "published {published}");
    assert_eq!(ingest.stats().malformed, 300);
    assert_eq!(ingest.stats().bad_poses, 1);
    assert_eq!(frame.body_count, 32);
    assert_eq!(frame.bodies()[0].flags, 0, "the NaN body flagged");
    assert!(frame.bodies()[1..].iter().all(|b| b.is_tracked()));
}
