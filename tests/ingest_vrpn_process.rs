//! The real `onav-ingest` binary with `source_kind = "vrpn"` against VRPN test servers on
//! loopback (normal, disconnecting, malformed, slow), reading MocapFrames off a real iceoryx2 bus
//! in its own prefix.

#![allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).

mod common;
mod support;
mod vrpn_support;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;

use common::Prefix;
use onav_bus::ipc::Bus;
use onav_bus::{Body, MocapFrame};
use onav_wire::vrpn::{self, MessageBody};
use support::Ingest;
use vrpn_support::*;

/// Starts ingest on a config and opens a subscriber on its bus.
/// Starts ingest on a config and opens a bus on its prefix; the prefix (removed when dropped)
/// comes first, so a `let (prefix, ingest, bus)` drops it last.
fn start(test: &str, dir: &tempfile::TempDir, port: u16, extra: &str) -> (Prefix, Ingest, Bus) {
    let prefix = Prefix::unique(test);
    let config = write_config(dir.path(), port, extra);
    let ingest = Ingest::start(prefix.as_str(), &config, &[]);
    let bus = Bus::open_with_prefix("vrpn-test", prefix.as_str()).expect("bus");
    (prefix, ingest, bus)
}

#[test]
fn vrpn_reports_become_frames_with_positions_and_wxyz_quaternions() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::bind();
    let (_prefix, ingest, bus) = start("normal", &dir, server.port, "");
    let mut sub = bus.mocap_subscriber().unwrap();

    let stop = Arc::new(AtomicBool::new(false));
    let stop_server = Arc::clone(&stop);
    let (names_tx, names_rx) = mpsc::channel();
    let server_thread = std::thread::spawn(move || {
        let mut peer = server.accept();
        assert!(peer.describe());
        peer.stream_until(1, &|_| stop_server.load(Ordering::SeqCst));
        names_tx
            .send(peer.client_names.lock().unwrap().clone())
            .unwrap();
    });

    let mut seen = Vec::new();
    let first = frame_where(&mut sub, &mut seen, "both bodies tracked", all_tracked);
    assert_frame_is_what_was_sent(&first);
    let later = frame_where(&mut sub, &mut seen, "batch 20 or later, all tracked", |f| {
        all_tracked(f) && batch_of(f) >= 20
    });
    stop.store(true, Ordering::SeqCst);
    server_thread.join().unwrap();

    // Positions exactly as sent; quaternions reordered from x, y, z, w to w, x, y, z.
    let k = batch_of(&later);
    let jackal = later.body_by_name("jackal").unwrap();
    assert!(jackal.pos == jackal_pos(k) || jackal.pos == jackal_pos(k - 1));
    let h = std::f64::consts::FRAC_PI_4;
    for (got, want) in jackal.quat.iter().zip([h.cos(), 0.0, 0.0, h.sin()]) {
        assert!((got - want).abs() < 1e-12, "jackal quat {:?}", jackal.quat);
    }
    // The sender's time stamps are kept, frame numbers count batches, seq has no gaps.
    assert!(later.frame_number > first.frame_number);
    assert!(later.publish_time_ns >= later.receive_time_ns && later.receive_time_ns > 0);
    for pair in seen.windows(2) {
        assert_eq!(pair[1].seq, pair[0].seq + 1, "publisher seq");
    }
    for frame in &seen {
        assert_frame_is_what_was_sent(frame);
    }

    // The client registered what a vrpn_Tracker_Remote registers.
    let names = names_rx.recv_timeout(WAIT).unwrap();
    for want in ["s0:VRPN Control", "s1:Tracker0", "t4:vrpn_Tracker Pos_Quat"] {
        assert!(names.iter().any(|n| n == want), "{want} not in {names:?}");
    }

    let (code, stats) = ingest.stop(libc::SIGTERM);
    assert_eq!(code, 0, "{stats}");
    assert_eq!(stat(&stats, "malformed"), 0, "{stats}");
    assert_eq!(stat(&stats, "connects"), 1, "{stats}");
    assert!(
        stat(&stats, "unconfigured_ignored") > 0,
        "sensor 2 and the Wand: {stats}"
    );
    assert!(stat(&stats, "ignored") > 0, "velocity messages: {stats}");
    assert!(stat(&stats, "reports") >= 40, "{stats}");
}

#[test]
fn the_client_reconnects_after_the_server_goes_and_flags_the_bodies_meanwhile() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::bind();
    let port = server.port;
    let extra = "occluded_after_s = 0.1\nreconnect_min_s = 0.05\nreconnect_max_s = 0.2\n";
    let (_prefix, ingest, bus) = start("reconnect", &dir, port, extra);
    let mut sub = bus.mocap_subscriber().unwrap();

    let (back_tx, back_rx) = mpsc::channel::<()>();
    let stop = Arc::new(AtomicBool::new(false));
    let stop_server = Arc::clone(&stop);
    let server_thread = std::thread::spawn(move || {
        let mut peer = server.accept();
        assert!(peer.describe());
        let next = peer.stream_until(1, &|k| k > 30);
        // The server goes away: connection and listener closed.
        drop(peer);
        drop(server);
        back_rx.recv_timeout(WAIT).expect("told to come back");
        let server = Server::rebind(port);
        let mut peer = server.accept();
        assert!(peer.describe());
        peer.stream_until(next + 100, &|_| stop_server.load(Ordering::SeqCst));
    });

    let mut seen = Vec::new();
    frame_where(&mut sub, &mut seen, "tracked before the drop", all_tracked);
    // While the server is gone: frames keep coming, every body flagged, none removed, last pose kept.
    let gone = frame_where(&mut sub, &mut seen, "nothing tracked", none_tracked);
    assert_eq!(gone.body_by_name("jackal").unwrap().flags, Body::OCCLUDED);
    assert_eq!(gone.body_by_name("jackal").unwrap().pos, jackal_pos(30));
    // Two more of them, a heartbeat apart, so the client has had to retry.
    let gone_seq = gone.seq;
    frame_where(&mut sub, &mut seen, "still nothing tracked, later", |f| {
        none_tracked(f) && f.seq >= gone_seq + 2
    });
    back_tx.send(()).unwrap();
    let back = frame_where(
        &mut sub,
        &mut seen,
        "tracked again after the reconnect",
        |f| all_tracked(f) && batch_of(f) > 100,
    );
    assert_frame_is_what_was_sent(&back);
    stop.store(true, Ordering::SeqCst);
    server_thread.join().unwrap();
    for frame in &seen {
        assert_frame_is_what_was_sent(frame);
    }

    let (code, stats) = ingest.stop(libc::SIGTERM);
    assert_eq!(code, 0, "{stats}");
    assert_eq!(stat(&stats, "connects"), 2, "{stats}");
    assert!(stat(&stats, "disconnects") >= 1, "{stats}");
    assert!(stat(&stats, "connect_failures") >= 1, "{stats}");
    assert!(stat(&stats, "occlusions") >= 2, "{stats}");
    assert!(stat(&stats, "stale_frames") >= 3, "{stats}");
    assert_eq!(stat(&stats, "malformed"), 0, "{stats}");
}

#[test]
fn malformed_messages_are_counted_and_dropped_and_no_bad_frame_reaches_the_bus() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::bind();
    let (_prefix, ingest, bus) = start("malformed", &dir, server.port, "reconnect_min_s = 0.05\n");
    let mut sub = bus.mocap_subscriber().unwrap();

    let stop = Arc::new(AtomicBool::new(false));
    let stop_server = Arc::clone(&stop);
    let server_thread = std::thread::spawn(move || {
        let mut peer = server.accept();
        assert!(peer.describe());
        assert!(peer.batch(1));
        // Inside sane lengths: a report of 56 bytes, a NaN (the jackal's: a bad pose of that
        // body), a negative sensor, a lying name.
        let short = [0u8; 56];
        let mut bad = peer.encode(
            time_of(2),
            MessageBody::User {
                type_id: ids::POS_QUAT,
                sender: ids::TRACKER0,
                payload: &short,
            },
        );
        let mut nan = peer.report(
            2,
            ids::TRACKER0,
            0,
            [f64::NAN, 0.0, 0.0],
            jackal_quat_xyzw(),
        );
        bad.append(&mut nan);
        let mut negative = peer.report(2, ids::TRACKER0, 0, jackal_pos(2), jackal_quat_xyzw());
        negative[24..28].copy_from_slice(&(-1i32).to_be_bytes());
        bad.append(&mut negative);
        let mut lying = peer.encode(
            time_of(2),
            MessageBody::SenderDescription { id: 7, name: "x" },
        );
        lying[24..28].copy_from_slice(&90i32.to_be_bytes());
        bad.append(&mut lying);
        assert!(peer.write(&bad));
        // The stream carries on.
        assert!(peer.batch(3));
        // Then a length word that breaks the framing: the client must drop and reconnect.
        let mut broken = peer.batch_bytes(4);
        broken[..4].copy_from_slice(&8u32.to_be_bytes());
        assert!(peer.write(&broken));
        let mut peer = server.accept();
        assert!(peer.describe());
        peer.stream_until(10, &|_| stop_server.load(Ordering::SeqCst));
    });

    let mut seen = Vec::new();
    frame_where(&mut sub, &mut seen, "batch 3 (after the bad ones)", |f| {
        all_tracked(f) && batch_of(f) == 3
    });
    frame_where(
        &mut sub,
        &mut seen,
        "batch 10+ (after the reconnect)",
        |f| all_tracked(f) && batch_of(f) >= 10,
    );
    stop.store(true, Ordering::SeqCst);
    server_thread.join().unwrap();
    for frame in &seen {
        assert_frame_is_what_was_sent(frame);
        if batch_of(frame) == 2 {
            // The bad batch's only usable report was the jackal's NaN: its body flagged not
            // tracked, the rest of the frame kept.
            let jackal = frame.body_by_name("jackal").unwrap();
            assert_eq!(jackal.flags, 0, "{frame:?}");
            assert_eq!(jackal.pos, jackal_pos(1), "last good pose: {frame:?}");
        }
        assert_ne!(
            batch_of(frame),
            4,
            "nothing after the broken length was published"
        );
    }
    assert!(
        seen.iter().any(|f| batch_of(f) == 2),
        "the bad batch's frame, with the jackal flagged"
    );

    let (code, stats) = ingest.stop(libc::SIGTERM);
    assert_eq!(code, 0, "{stats}");
    assert_eq!(
        stat(&stats, "malformed"),
        4,
        "three inside sane lengths, one framing: {stats}"
    );
    assert_eq!(stat(&stats, "bad_poses"), 1, "the NaN: {stats}");
    assert_eq!(stat(&stats, "bad_poses[jackal]"), 1, "{stats}");
    assert_eq!(stat(&stats, "bad_poses[h1]"), 0, "{stats}");
    assert_eq!(stat(&stats, "connects"), 2, "{stats}");
    // The framing loss, and maybe already the server's leaving at the end of the test.
    assert!(stat(&stats, "disconnects") >= 1, "{stats}");
}

#[test]
fn a_slow_server_trickling_bytes_and_pausing_is_followed() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::bind();
    let extra = "occluded_after_s = 0.5\nsilence_timeout_s = 10\n";
    let (_prefix, ingest, bus) = start("slow", &dir, server.port, extra);
    let mut sub = bus.mocap_subscriber().unwrap();

    let (resume_tx, resume_rx) = mpsc::channel::<()>();
    let (read_tx, read_rx) = mpsc::channel::<()>();
    let server_thread = std::thread::spawn(move || {
        // Every byte on its own, the cookie included.
        let mut peer = server.accept_trickled(Some((1, Duration::from_micros(200))));
        assert!(peer.describe());
        for k in 1..=3 {
            assert!(peer.batch(k));
        }
        // A long pause, well past occluded_after_s but short of the silence timeout.
        resume_rx.recv_timeout(WAIT).expect("told to resume");
        // Odd chunk sizes now, a message split anywhere.
        peer.trickle = Some((7, Duration::from_micros(300)));
        for k in 4..=6 {
            assert!(peer.batch(k));
        }
        // Keep the connection until the test has read the last frame.
        read_rx
            .recv_timeout(WAIT)
            .expect("told the last frame was read");
    });

    let mut seen = Vec::new();
    // The jackal's report is the second of a batch: once it is in, the whole batch is.
    frame_where(&mut sub, &mut seen, "batch 3 tracked", |f| {
        all_tracked(f) && f.bodies()[0].pos == jackal_pos(3)
    });
    let stale = frame_where(
        &mut sub,
        &mut seen,
        "bodies flagged during the pause",
        none_tracked,
    );
    assert_eq!(batch_of(&stale), 3, "a heartbeat frame, nothing new");
    resume_tx.send(()).unwrap();
    frame_where(&mut sub, &mut seen, "batch 6 tracked", |f| {
        all_tracked(f) && f.bodies()[0].pos == jackal_pos(6)
    });
    read_tx.send(()).unwrap();
    server_thread.join().unwrap();
    for frame in &seen {
        assert_frame_is_what_was_sent(frame);
    }

    let (code, stats) = ingest.stop(libc::SIGTERM);
    assert_eq!(code, 0, "{stats}");
    assert_eq!(
        stat(&stats, "connects"),
        1,
        "the pause is not a disconnect: {stats}"
    );
    assert_eq!(stat(&stats, "malformed"), 0, "{stats}");
    assert_eq!(
        stat(&stats, "reports"),
        12,
        "two configured sensors x six batches: {stats}"
    );
}

#[test]
fn a_server_silent_past_the_timeout_is_dropped_and_reconnected() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::bind();
    let extra = "silence_timeout_s = 0.3\nreconnect_min_s = 0.05\n";
    let (_prefix, ingest, bus) = start("silent", &dir, server.port, extra);
    let mut sub = bus.mocap_subscriber().unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let stop_server = Arc::clone(&stop);
    let server_thread = std::thread::spawn(move || {
        let mut first = server.accept();
        // The connection stays open but nothing more comes, not even a pong (a host that
        // vanished).
        first.answer_pings(false);
        assert!(first.describe());
        assert!(first.batch(1));
        let mut second = server.accept();
        assert!(second.describe());
        second.stream_until(2, &|_| stop_server.load(Ordering::SeqCst));
        drop(first);
    });
    let mut seen = Vec::new();
    frame_where(&mut sub, &mut seen, "batch 1 tracked", |f| {
        all_tracked(f) && batch_of(f) == 1
    });
    frame_where(&mut sub, &mut seen, "flagged while silent", none_tracked);
    frame_where(&mut sub, &mut seen, "tracked on the new connection", |f| {
        all_tracked(f) && batch_of(f) >= 3
    });
    stop.store(true, Ordering::SeqCst);
    server_thread.join().unwrap();
    for frame in &seen {
        assert_frame_is_what_was_sent(frame);
    }
    let (code, stats) = ingest.stop(libc::SIGTERM);
    assert_eq!(code, 0, "{stats}");
    assert_eq!(stat(&stats, "connects"), 2, "{stats}");
    assert!(stat(&stats, "disconnects") >= 1, "{stats}");
}

#[test]
fn a_server_that_is_not_vrpn_is_refused_and_retried() {
    let dir = tempfile::tempdir().unwrap();
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    let (_prefix, ingest, bus) = start("notvrpn", &dir, port, "reconnect_min_s = 0.05\n");
    let mut sub = bus.mocap_subscriber().unwrap();
    let server_thread = std::thread::spawn(move || {
        use std::io::{Read, Write};
        for _ in 0..2 {
            let (mut s, _) = listener.accept().unwrap();
            s.set_read_timeout(Some(WAIT)).unwrap();
            let mut hello = [0u8; 4096];
            let _ = s.read(&mut hello);
            let _ = s.write_all(b"HTTP/1.1 400 Bad Request\r\n\r\n");
            // Read until the client hangs up, so closing sends no RST over unread bytes.
            let _ = s.read_to_end(&mut Vec::new());
        }
    });
    server_thread.join().unwrap();
    // Ingest lives on and publishes frames with nothing tracked.
    let mut seen = Vec::new();
    frame_where(
        &mut sub,
        &mut seen,
        "a frame, nothing tracked",
        none_tracked,
    );
    let (code, stats) = ingest.stop(libc::SIGTERM);
    assert_eq!(code, 0, "{stats}");
    assert!(stat(&stats, "handshake_failures") >= 1, "{stats}");
    assert_eq!(stat(&stats, "connects"), 0, "{stats}");
    assert_eq!(stat(&stats, "reports"), 0, "{stats}");
}

#[test]
fn a_bad_vrpn_config_is_refused_naming_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_config(dir.path(), 3883, "");
    let text = std::fs::read_to_string(&path)
        .unwrap()
        .replace("body = \"h1\"", "body = \"h9\"");
    std::fs::write(&path, text).unwrap();
    let prefix = Prefix::unique("badcfg");
    let out = common::run_bounded(
        &common::bin("onav-ingest"),
        &["--config", path.to_str().unwrap()],
        &[(onav_bus::ipc::PREFIX_ENV, prefix.as_str())],
        WAIT,
    );
    assert!(!out.status.success());
    assert!(
        out.stderr.contains("vrpn.sensors[1].body"),
        "{}",
        out.stderr
    );
    assert!(!out.stdout.contains("READY"));
}

/// Checks the helpers' wire format is the protocol's (a guard on the test server itself).
#[test]
fn the_test_server_speaks_the_documented_layout() {
    let q = jackal_quat_xyzw();
    let payload = vrpn::PosQuat {
        sensor: 0,
        pos: jackal_pos(1),
        quat_xyzw: q,
    }
    .encode();
    assert_eq!(&payload[0..8], &[0, 0, 0, 0, 0, 0, 0, 0]);
    assert_eq!(&payload[56..64], &q[3].to_be_bytes());
    let frame = MocapFrame::EMPTY;
    assert_eq!(frame.body_count, 0);
}
