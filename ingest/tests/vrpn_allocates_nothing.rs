//! The VRPN per-message path (framing, decode, id mapping, report, frame assembly) allocates
//! nothing, for good and malformed messages alike, whole or trickled (a counting global allocator
//! proves it).

#![allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use onav_bus::MocapFrame;
use onav_ingest::config::{VrpnConfig, VrpnSensor};
use onav_ingest::vrpn_client::VrpnSource;
use onav_wire::vrpn::{self, Message, MessageBody, PosQuat, Timestamp};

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

fn push(wire: &mut Vec<u8>, time: Timestamp, body: MessageBody<'_>) {
    let mut out = [0u8; 256];
    let n = vrpn::encode(&Message { time, seq: 0, body }, &mut out).unwrap();
    wire.extend_from_slice(&out[..n]);
}

#[test]
fn handling_vrpn_messages_allocates_nothing_good_or_bad() {
    let names: Vec<String> = (0..32).map(|i| format!("body{i:02}")).collect();
    let sensors = names
        .iter()
        .enumerate()
        .map(|(i, n)| VrpnSensor::new(if i % 2 == 0 { "Tracker0" } else { n }, i as u32, n))
        .collect();
    let config = VrpnConfig::new("127.0.0.1", sensors);
    let mut source = VrpnSource::new(&names, &config);

    let mut wire = vrpn::encode_cookie(0).to_vec();
    let t0 = Timestamp { sec: 1, usec: 0 };
    push(
        &mut wire,
        t0,
        MessageBody::SenderDescription {
            id: 0,
            name: "Tracker0",
        },
    );
    for (i, n) in names.iter().enumerate().filter(|(i, _)| i % 2 == 1) {
        push(
            &mut wire,
            t0,
            MessageBody::SenderDescription {
                id: i as i32,
                name: n,
            },
        );
    }
    push(
        &mut wire,
        t0,
        MessageBody::TypeDescription {
            id: 3,
            name: vrpn::POS_QUAT_TYPE,
        },
    );
    for k in 0..100u32 {
        let time = Timestamp {
            sec: 1,
            usec: k * 1000,
        };
        for i in 0..32 {
            // Every fifth batch lacks half the bodies; every seventh has a NaN and a short report.
            if k % 5 == 0 && i >= 16 {
                continue;
            }
            let sender = if i % 2 == 0 { 0 } else { i };
            let nan = k % 7 == 0 && i == 3;
            let payload = PosQuat {
                sensor: i,
                pos: [f64::from(i), if nan { f64::NAN } else { 0.0 }, 0.0],
                quat_xyzw: [0.0, 0.0, 0.1, 1.0],
            }
            .encode();
            let payload: &[u8] = if k % 7 == 0 && i == 5 {
                &payload[..56]
            } else {
                &payload
            };
            push(
                &mut wire,
                time,
                MessageBody::User {
                    type_id: 3,
                    sender,
                    payload,
                },
            );
        }
        push(
            &mut wire,
            time,
            MessageBody::User {
                type_id: 9,
                sender: 0,
                payload: &[0u8; 72],
            },
        );
    }

    let mut frame = MocapFrame::EMPTY;
    let mut frames = 0usize;
    // Warm up: one connection's worth, then a fresh connection measured, whole then trickled.
    source.connection_opened();
    source.feed(&wire, 1, &mut frame, &mut |_| true).unwrap();
    source.connection_closed();
    source.connection_opened();
    let before = allocations();
    source
        .feed(&wire, 2, &mut frame, &mut |_| {
            frames += 1;
            true
        })
        .unwrap();
    source.connection_closed();
    source.connection_opened();
    for chunk in wire.chunks(13) {
        source.feed(chunk, 3, &mut frame, &mut |_| true).unwrap();
    }
    source.fill_frame(4, &mut frame);
    let after = allocations();
    assert_eq!(after - before, 0, "allocations on the per-message path");
    assert!(frames >= 100, "a frame per cycle, got {frames}");
    // The short reports are malformed; the NaN ones are bad poses of their body.
    assert!(source.stats().malformed >= 3 * 15);
    assert!(source.stats().bad_poses >= 3 * 15);
    assert_eq!(frame.body_count, 32);
}
