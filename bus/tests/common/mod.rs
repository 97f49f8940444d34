//! What the bus tests share: a unique prefix per test, a frame, the bounded wait.
#![allow(dead_code)] // Each test file uses its own part.

use std::time::Duration;

use onav_bus::{Body, MocapFrame};

/// A prefix no other test (or run) uses.
pub fn unique_prefix() -> onav_bus::prefix::OwnedPrefix {
    onav_bus::prefix::OwnedPrefix::unique("bus")
}

/// The longest any test waits for something that should come at once.
pub const WAIT: Duration = Duration::from_secs(10);

/// A frame numbered `n` with two tracked bodies.
pub fn frame(n: u64) -> MocapFrame {
    let mut frame = MocapFrame::EMPTY;
    frame.frame_number = n;
    frame.source_time_ns = 1_000 * n;
    frame.receive_time_ns = 7;
    frame.push(Body::tracked(
        0,
        "jackal",
        [1.0, 2.0, 0.1],
        [1.0, 0.0, 0.0, 0.0],
    ));
    frame.push(Body::tracked(
        1,
        "human1",
        [n as f64, -1.5, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ));
    frame
}
