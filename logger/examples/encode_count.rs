//! Encodes N mocap frames of 32 tracked bodies the way the logger's writer does (the frame's
//! `onav_msgs/msg/MocapFrame` CDR, from its `#[derive(Message)]`, then its `/tf` TFMessage,
//! into reused buffers), for instruction counts under callgrind:
//! `valgrind --tool=callgrind target/release/examples/encode_count 10000` minus the same with
//! 0, divided by 10000, is the instructions per frame. `encode_count N loop` encodes N loop
//! messages instead (a DriveCommand with its `/cmd_vel` Twist, or a NavState, alternating).

use std::hint::black_box;

use onav_bus::{Body, DriveCommand, DriveMode, MocapFrame, NavState, MAX_BODIES};
use onav_logger::schema::{encode_tf, Logged, Twist, DEFAULT_TF_FRAME};

/// Distinct frames cycled through (positions differ among them), as in `benches/mcap_write.rs`.
const RING: usize = 64;

/// A frame of 32 tracked bodies, slightly different for each `j`.
fn frame(j: usize) -> MocapFrame {
    let mut frame = MocapFrame::EMPTY;
    for i in 0..MAX_BODIES {
        let a = (i * 7 + j) as f64 * 0.013;
        let (s, c) = a.sin_cos();
        frame.push(Body::tracked(
            i as u32,
            &format!("body_{i:02}"),
            [3.0 * c + 0.001 * j as f64, 4.0 + 3.0 * s, 0.9],
            [(a * 0.5).cos(), 0.0, 0.0, (a * 0.5).sin()],
        ));
    }
    frame.frame_number = j as u64;
    frame
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let n: u64 = match args.next() {
        Some(a) => a.parse()?,
        None => 10_000,
    };
    let workload = args.next().unwrap_or_else(|| "mocap32".to_owned());
    let mut main_buf = Vec::with_capacity(8192);
    let mut derived = Vec::with_capacity(8192);
    let mut bytes = 0usize;
    match workload.as_str() {
        "mocap32" => {
            let mut frames: Vec<MocapFrame> = (0..RING).map(frame).collect();
            for i in 0..n {
                let frame = &mut frames[i as usize % RING];
                frame.seq = i;
                frame.publish_time_ns = 1_000_000_000_000 + i * 10_000;
                black_box(&*frame).encode_cdr(&mut main_buf);
                let stamp = frame.publish_time_ns;
                encode_tf(black_box(&*frame), stamp, DEFAULT_TF_FRAME, &mut derived);
                bytes += main_buf.len() + derived.len();
            }
        }
        "loop" => {
            let mut cmd = DriveCommand::zero(DriveMode::Run);
            let mut state = NavState::default();
            for i in 0..n {
                if i % 2 == 0 {
                    cmd.seq = i;
                    cmd.v = 0.5 + i as f64 * 1e-6;
                    black_box(&cmd).encode_cdr(&mut main_buf);
                    Twist::from_command(black_box(&cmd)).encode_cdr(&mut derived);
                    bytes += main_buf.len() + derived.len();
                } else {
                    state.seq = i;
                    state.z = i as f64 * 1e-6;
                    black_box(&state).encode_cdr(&mut main_buf);
                    bytes += main_buf.len();
                }
            }
        }
        other => return Err(format!("unknown workload {other:?} (mocap32 or loop)").into()),
    }
    println!("{n} messages, {bytes} bytes of CDR");
    Ok(())
}
