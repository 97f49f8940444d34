//! VRPN as a lab's server behaves (docs/mocap.md): the real `onav-ingest` against the test
//! server doing what the reference `vrpn_server` does: one device per body, each stamping its
//! own reports and writing them on its own; answering pings with pongs; going away and coming
//! back. One frame per mocap cycle (and a frame-triggered `onav-loop` ticking once per cycle),
//! a quiet but live server kept, a server that comes back reconnected to within 0.5 s, the
//! server named in VRPN's own forms (`tcp://`, `x-vrpn://`).

#![allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).

mod common;
mod support;
mod vrpn_support;

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use common::Prefix;
use onav_bus::ipc::Bus;
use onav_bus::monotonic_ns;
use support::Ingest;
use vrpn_support::*;

const BODIES: [&str; 3] = ["jackal", "h1", "h2"];

/// Cycle `k`'s pose of device `i` (the jackal at the origin facing +x, the humans ahead).
fn device_pos(k: u64, i: usize) -> [f64; 3] {
    [
        if i == 0 { 0.0 } else { 6.0 },
        i as f64 + 0.001 * k as f64,
        0.0,
    ]
}

/// The cycle index of a frame (from its time stamp: the first device's is the cycle's).
fn cycle_of(frame: &onav_bus::MocapFrame) -> u64 {
    batch_of(frame)
}

/// Streams cycles `from..` at 100 Hz on absolute deadlines until `stop`; returns the next one.
fn stream_cycles(peer: &mut Peer, from: u64, stop: &AtomicBool, sent: &AtomicU64) -> u64 {
    let mut k = from;
    let mut next = monotonic_ns();
    while !stop.load(Ordering::SeqCst) {
        if !peer.device_cycle(k, BODIES.len(), device_pos) {
            break;
        }
        sent.store(k, Ordering::SeqCst);
        k += 1;
        next += PERIOD_NS;
        onav_rt::sched::sleep_until_ns(next);
    }
    k
}

#[test]
fn three_devices_give_one_frame_per_cycle_and_a_frame_triggered_loop_ticks_once_per_cycle() {
    // The loop's ticks are counted against the cycles: one stack at a time.
    let _stack = common::stack_lock();
    let dir = tempfile::tempdir().unwrap();
    let prefix = Prefix::unique("cycles");
    let server = Server::bind();
    let config = write_devices_config(
        dir.path(),
        &format!("tcp://127.0.0.1:{}", server.port),
        &BODIES,
        &BODIES,
        "",
        "",
    );
    let loop_config = support::write_file(
        dir.path(),
        "loop.toml",
        &support::loop_toml(100.0, "mode = \"frame-triggered\"\n"),
    );
    let bus = Bus::open_with_prefix("cycles-test", prefix.as_str()).unwrap();
    let mut frames = bus.mocap_subscriber().unwrap();
    let mut timing = bus.timing_subscriber().unwrap();
    let onav_loop = support::start_loop(&loop_config, prefix.as_str());
    timing.has_samples().unwrap();
    let ingest = Ingest::start(prefix.as_str(), &config, &[]);
    frames.has_samples().unwrap();

    let stop = Arc::new(AtomicBool::new(false));
    let sent = Arc::new(AtomicU64::new(0));
    let (stop_server, sent_server) = (Arc::clone(&stop), Arc::clone(&sent));
    let server_thread = std::thread::spawn(move || {
        let mut peer = server.accept();
        assert!(peer.describe_devices(&BODIES));
        stream_cycles(&mut peer, 1, &stop_server, &sent_server);
    });

    // 200 cycles (2 s) as they come: frames per cycle, and the loop's ticks.
    let mut per_cycle: BTreeMap<u64, u32> = BTreeMap::new();
    let mut ticks = Vec::new();
    let end = monotonic_ns() + WAIT.as_nanos() as u64;
    while sent.load(Ordering::SeqCst) < 230 {
        assert!(monotonic_ns() < end, "the server did not stream 230 cycles");
        while let Some(f) = frames.try_recv().unwrap() {
            if f.source_time_ns > 0 {
                *per_cycle.entry(cycle_of(&f)).or_default() += 1;
                assert!(
                    f.bodies().iter().all(|b| b.is_tracked()),
                    "every device reported: {f:?}"
                );
            }
        }
        while let Some(t) = timing.try_recv().unwrap() {
            ticks.push(t);
        }
        frames.wait(Duration::from_millis(20)).unwrap();
    }
    stop.store(true, Ordering::SeqCst);
    server_thread.join().unwrap();

    // Cycles 20..220 (the connection well up): one frame each. A server thread stalled more
    // than cycle_wait between two devices' writes (a loaded machine) splits one cycle in two;
    // each such split is printed, and they are few: three trackers give three frames a cycle
    // when the client frames per time stamp.
    let window: Vec<(u64, u32)> = per_cycle.range(20..220).map(|(k, n)| (*k, *n)).collect();
    let frames_in_window: u32 = window.iter().map(|(_, n)| n).sum();
    let split: Vec<_> = window.iter().filter(|(_, n)| *n > 1).collect();
    eprintln!(
        "{} cycles, {frames_in_window} frames; split cycles: {split:?}",
        window.len()
    );
    assert!(window.len() >= 195, "cycles missing: {}", window.len());
    assert!(
        f64::from(frames_in_window) <= 1.1 * window.len() as f64,
        "{frames_in_window} frames for {} cycles",
        window.len()
    );
    // The frame-triggered loop ticked once per frame (or fewer: two frames before a wake
    // make one tick), never once per tracker.
    let first_frame_tick = ticks
        .iter()
        .find(|t| t.input_published_ns > 0)
        .unwrap()
        .tick;
    let loop_ticks = ticks.iter().filter(|t| t.tick > first_frame_tick).count() as f64;
    let cycles = per_cycle.len() as f64;
    assert!(
        loop_ticks <= 1.2 * cycles,
        "{loop_ticks} ticks for {cycles} cycles"
    );
    drop(onav_loop);
    let (code, stats) = ingest.stop(libc::SIGTERM);
    assert_eq!(code, 0, "{stats}");
    assert_eq!(stat(&stats, "bad_poses"), 0, "{stats}");
    let frames_published = stat(&stats, "frames_published");
    let cycles_counted = stat(&stats, "cycles");
    assert!(
        frames_published as f64 <= 1.1 * cycles_counted as f64 && cycles_counted >= 225,
        "{stats}"
    );
}

#[test]
fn a_quiet_but_live_server_is_kept_by_ping_and_pong() {
    let dir = tempfile::tempdir().unwrap();
    let prefix = Prefix::unique("pingpong");
    let server = Server::bind();
    // Dropped after 1 s without a byte: pinged every third of it.
    let config = write_devices_config(
        dir.path(),
        &format!("x-vrpn://127.0.0.1:{}", server.port),
        &BODIES,
        &BODIES,
        "",
        "silence_timeout_s = 1.0\n",
    );
    let ingest = Ingest::start(prefix.as_str(), &config, &[]);
    let bus = Bus::open_with_prefix("pingpong-test", prefix.as_str()).unwrap();
    let mut sub = bus.mocap_subscriber().unwrap();
    let (quiet_tx, quiet_rx) = mpsc::channel::<u64>();
    let (resume_tx, resume_rx) = mpsc::channel::<()>();
    let stop = Arc::new(AtomicBool::new(false));
    let stop_server = Arc::clone(&stop);
    let server_thread = std::thread::spawn(move || {
        let mut peer = server.accept();
        assert!(peer.describe_devices(&BODIES));
        for k in 1..=5 {
            assert!(peer.device_cycle(k, BODIES.len(), device_pos));
        }
        // Quiet for 3 s (three silence timeouts): nothing but the pongs.
        let pongs_before = peer.pongs.load(Ordering::SeqCst);
        std::thread::sleep(Duration::from_secs(3));
        quiet_tx
            .send(peer.pongs.load(Ordering::SeqCst) - pongs_before)
            .unwrap();
        resume_rx.recv_timeout(WAIT).unwrap();
        let sent = AtomicU64::new(0);
        stream_cycles(&mut peer, 500, &stop_server, &sent);
    });
    let mut seen = Vec::new();
    frame_where(&mut sub, &mut seen, "cycle 5", |f| cycle_of(f) == 5);
    let pongs = quiet_rx.recv_timeout(WAIT).unwrap();
    assert!(
        pongs >= 6,
        "{pongs} pongs in 3 s quiet (three trackers, a ping round every 1/3 s)"
    );
    resume_tx.send(()).unwrap();
    frame_where(
        &mut sub,
        &mut seen,
        "cycles again on the same connection",
        |f| cycle_of(f) >= 500 && f.bodies().iter().all(|b| b.is_tracked()),
    );
    // Ingest stops first: the server's leaving is no disconnect of the quiet stretch.
    let (code, stats) = ingest.stop(libc::SIGTERM);
    stop.store(true, Ordering::SeqCst);
    server_thread.join().unwrap();
    assert_eq!(code, 0, "{stats}");
    assert_eq!(
        stat(&stats, "connects"),
        1,
        "not dropped while quiet: {stats}"
    );
    assert_eq!(stat(&stats, "disconnects"), 0, "{stats}");
    assert!(stat(&stats, "pongs") >= 6, "{stats}");
}

/// Wall-clock now, ns since the Unix epoch (the clock VRPN stamps with).
fn wall_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64
}

#[test]
fn a_server_that_comes_back_is_reconnected_to_within_half_a_second() {
    let dir = tempfile::tempdir().unwrap();
    let prefix = Prefix::unique("reconnect");
    let server = Server::bind();
    let port = server.port;
    // The defaults: reconnect_max_s 0.25.
    let config = write_devices_config(
        dir.path(),
        &format!("127.0.0.1:{port}"),
        &BODIES,
        &BODIES,
        "",
        "",
    );
    let ingest = Ingest::start(prefix.as_str(), &config, &[]);
    // Three times: the server goes away for a while (the client keeps trying), then comes back.
    let mut server = Some(server);
    let mut delays = Vec::new();
    for (round, away_ms) in [(0u64, 1200u64), (1, 700), (2, 2100)] {
        let (listening_at, peer) = match server.take() {
            Some(s) => (wall_ns(), s.accept()),
            None => {
                std::thread::sleep(Duration::from_millis(away_ms));
                let s = Server::rebind(port);
                let listening_at = wall_ns();
                (listening_at, s.accept())
            }
        };
        let mut peer = peer;
        assert!(peer.describe_devices(&BODIES));
        assert!(peer.device_cycle(round * 100 + 1, BODIES.len(), device_pos));
        // The client's hello is stamped by the client as it connected.
        let end = monotonic_ns() + WAIT.as_nanos() as u64;
        while peer.hello_stamp_ns.load(Ordering::SeqCst) == 0 {
            assert!(monotonic_ns() < end, "no hello");
            std::thread::sleep(Duration::from_millis(5));
        }
        let connected_at = peer.hello_stamp_ns.load(Ordering::SeqCst);
        if round > 0 {
            delays.push(connected_at.saturating_sub(listening_at));
        }
        // The server goes away: connection and listener closed.
        drop(peer);
    }
    eprintln!(
        "reconnected {:?} ms after the server came back",
        delays.iter().map(|d| d / 1_000_000).collect::<Vec<_>>()
    );
    for d in &delays {
        // The hello is stamped in microseconds: a millisecond of slack for that.
        assert!(
            *d <= 500_000_000,
            "reconnected {} ms after the server came back",
            d / 1_000_000
        );
    }
    let (code, stats) = ingest.stop(libc::SIGTERM);
    assert_eq!(code, 0, "{stats}");
    assert_eq!(stat(&stats, "connects"), 3, "{stats}");
}
