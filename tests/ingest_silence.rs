//! Sources that say nothing are reported (docs/mocap.md), by the real `onav-ingest` on a real
//! iceoryx2 bus: a Vicon stream that never comes (the port and the accepted source named), a
//! subject Tracker does not send (a misspelled name: named, with what Tracker does send), a
//! VRPN tracker the server does not have, and a VRPN server gone quiet; each as a warning in
//! ingest's log and a trial event (`Note`, origin ingest) a second after the silence began,
//! and once more when data comes back.

#![allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).

mod common;
mod support;
mod vrpn_support;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use onav_bus::ipc::{Bus, Subscriber};
use onav_bus::{monotonic_ns, Body, MocapFrame, Origin, TrialEvent, TrialEventKind};
use support::{Ingest, ViconStream, WAIT};
use vrpn_support::{Server, PERIOD_NS};

/// The silence the reports wait for.
const SECOND_NS: u64 = 1_000_000_000;

/// The events and frames a test watches.
struct Watch {
    events: Subscriber<TrialEvent>,
    frames: Subscriber<MocapFrame>,
    notes: Vec<TrialEvent>,
    /// The newest frame seen.
    last_frame: Option<MocapFrame>,
    _bus: Bus,
}

impl Watch {
    fn open(prefix: &str) -> Watch {
        let bus = Bus::open_with_prefix("silence-test", prefix).unwrap();
        Watch {
            events: bus.events_subscriber().unwrap(),
            frames: bus.mocap_subscriber().unwrap(),
            notes: Vec::new(),
            last_frame: None,
            _bus: bus,
        }
    }

    /// Connects to the publishers of a process that printed READY.
    fn connect(&mut self) {
        self.events.has_samples().unwrap();
        self.frames.has_samples().unwrap();
    }

    fn pump(&mut self) {
        while let Some(e) = self.events.try_recv().unwrap() {
            if e.event_kind() == Ok(TrialEventKind::Note) {
                assert_eq!(e.origin, Origin::Ingest as u32, "{e:?}");
                self.notes.push(e);
            }
        }
        while let Some(f) = self.frames.try_recv().unwrap() {
            self.last_frame = Some(f);
        }
    }

    /// The first note from index `from` on whose reason contains `text`, within [`WAIT`].
    fn note(&mut self, from: usize, text: &str) -> TrialEvent {
        let end = monotonic_ns() + WAIT.as_nanos() as u64;
        loop {
            self.pump();
            if let Some(e) = self.notes[from.min(self.notes.len())..]
                .iter()
                .find(|e| e.reason().contains(text))
            {
                return *e;
            }
            assert!(
                monotonic_ns() < end,
                "no note with {text:?} within {WAIT:?}; notes: {:?}",
                self.notes
                    .iter()
                    .map(TrialEvent::reason)
                    .collect::<Vec<_>>()
            );
            self.events.wait(Duration::from_millis(50)).unwrap();
        }
    }

    /// Waits (bounded) until a frame satisfies `pred`.
    fn frame_where(&mut self, what: &str, pred: impl Fn(&MocapFrame) -> bool) -> MocapFrame {
        let end = monotonic_ns() + WAIT.as_nanos() as u64;
        loop {
            while let Some(f) = self.frames.try_recv().unwrap() {
                self.last_frame = Some(f);
                if pred(&f) {
                    return f;
                }
            }
            assert!(
                monotonic_ns() < end,
                "no frame where {what} within {WAIT:?}"
            );
            self.frames.wait(Duration::from_millis(50)).unwrap();
        }
    }
}

/// The lab frame Tracker sends: the robot and one subject named `human`.
fn tracker_frame(human: &str) -> MocapFrame {
    let mut f = MocapFrame::EMPTY;
    f.push(Body::tracked(0, "jackal", [0.0; 3], [1.0, 0.0, 0.0, 0.0]));
    f.push(Body::tracked(
        1,
        human,
        [6.0, 2.0, 0.0],
        [1.0, 0.0, 0.0, 0.0],
    ));
    f
}

#[test]
fn a_silent_vicon_stream_and_a_misspelled_subject_are_reported_and_so_is_their_return() {
    let prefix = common::Prefix::unique("silence");
    let dir = tempfile::tempdir().unwrap();
    let port = common::free_udp_port();
    let config = support::write_file(
        dir.path(),
        "ingest.toml",
        &support::ingest_toml(port, &["jackal", "h1"], "source = \"127.0.0.1\"\n"),
    );
    let mut watch = Watch::open(prefix.as_str());
    let ingest = Ingest::start(prefix.as_str(), std::path::Path::new(&config), &[]);
    watch.connect();

    // Nothing comes: a note naming the port and the accepted source.
    let silent = watch.note(0, &format!("on UDP {port} from 127.0.0.1"));
    assert!(
        silent.reason().starts_with("no datagram for 1 s"),
        "{silent:?}"
    );
    let log = ingest.0.wait_stderr(
        |l| l.contains("WARN") && l.contains("no Vicon datagram") && l.contains(&port.to_string()),
        WAIT,
    );
    assert!(
        log.as_deref().is_some_and(|l| l.contains("127.0.0.1")),
        "{}",
        ingest.log()
    );

    // Tracker streams, but the subject is "hat1", not the configured "h1".
    let stream = ViconStream::start(port, 1024, 100.0, tracker_frame("hat1"));
    let back = watch.note(0, "datagrams again on UDP");
    assert!(back.reason().contains(&port.to_string()), "{back:?}");
    let missing = watch.note(0, "body \"h1\" not seen for 1 s");
    // The body's silence counts from the stream's return, a second at least.
    assert!(missing.stamp_ns >= back.stamp_ns + SECOND_NS - 20_000_000);
    let warned = ingest
        .0
        .wait_stderr(
            |l| l.contains("WARN") && l.contains("\"h1\" not in the Vicon stream"),
            WAIT,
        )
        .unwrap_or_else(|| panic!("{}", ingest.log()));
    assert!(
        warned.contains("hat1"),
        "what Tracker sends is named: {warned}"
    );
    drop(stream);

    // The subject renamed in Tracker: h1 is back, said once.
    let notes_before = watch.notes.len();
    let stream = ViconStream::start(port, 1024, 100.0, tracker_frame("h1"));
    watch.note(notes_before, "body \"h1\" seen again");
    // The stream stops: reported a second after its last datagram, on ingest's own stamps.
    let notes_before = watch.notes.len();
    stream.stop();
    let silent = watch.note(notes_before, "no datagram for 1 s");
    watch.pump();
    let last = watch.last_frame.expect("frames came");
    assert!(
        silent.stamp_ns >= last.receive_time_ns + SECOND_NS,
        "reported {} ms after the last datagram",
        (silent.stamp_ns - last.receive_time_ns) / 1_000_000
    );
    let (code, _) = ingest.stop(libc::SIGINT);
    assert_eq!(code, 0);
}

/// Cycle `k`'s pose of device `i`.
fn device_pos(k: u64, i: usize) -> [f64; 3] {
    [i as f64, 0.01 * k as f64, 0.0]
}

#[test]
fn a_vrpn_tracker_the_server_does_not_have_and_a_quiet_server_are_reported() {
    let prefix = common::Prefix::unique("vrpnsilence");
    let dir = tempfile::tempdir().unwrap();
    let server = Server::bind();
    // The server has "jackal", "h1" and "h2"; the config asks for "hat2" as h2.
    let config = vrpn_support::write_devices_config(
        dir.path(),
        &format!("tcp://127.0.0.1:{}", server.port),
        &["jackal", "h1", "h2"],
        &["jackal", "h1", "hat2"],
        "",
        "",
    );
    let mut watch = Watch::open(prefix.as_str());
    let ingest = Ingest::start(prefix.as_str(), &config, &[]);
    watch.connect();
    let stop = Arc::new(AtomicBool::new(false));
    let quiet = Arc::new(AtomicBool::new(false));
    let (stop_server, quiet_server) = (Arc::clone(&stop), Arc::clone(&quiet));
    let server_thread = std::thread::spawn(move || {
        let mut peer = server.accept();
        assert!(peer.describe_devices(&["jackal", "h1", "h2"]));
        let mut k = 1;
        let mut next = monotonic_ns();
        while !stop_server.load(Ordering::SeqCst) {
            if !quiet_server.load(Ordering::SeqCst) && !peer.device_cycle(k, 3, device_pos) {
                break;
            }
            k += 1;
            next += PERIOD_NS;
            onav_rt::sched::sleep_until_ns(next);
        }
    });

    // The misspelled tracker: named with its body, a second after the others came.
    watch.frame_where("the jackal tracked", |f| {
        f.bodies()[0].is_tracked() && f.bodies()[1].is_tracked()
    });
    let missing = watch.note(0, "body \"h2\" (tracker \"hat2\") not reported for 1 s");
    let warned = ingest
        .0
        .wait_stderr(|l| l.contains("WARN") && l.contains("\"hat2\""), WAIT)
        .unwrap();
    assert!(
        warned.contains("server_senders") && warned.contains("\"h2\"]"),
        "the server's own senders are named: {warned}"
    );
    // Frames still come, one per cycle, h2 never tracked.
    let f = watch.frame_where("a later frame", |f| f.publish_time_ns > missing.stamp_ns);
    assert!(!f.bodies()[2].is_tracked());

    // The server goes quiet (alive: it answers pings): a note naming it a second later.
    let notes_before = watch.notes.len();
    quiet.store(true, Ordering::SeqCst);
    let silent = watch.note(notes_before, "no VRPN report for 1 s from tcp://127.0.0.1");
    watch.pump();
    let last = watch.last_frame.expect("frames");
    assert!(silent.stamp_ns >= last.receive_time_ns + SECOND_NS);
    quiet.store(false, Ordering::SeqCst);
    watch.note(notes_before, "VRPN reports again");
    stop.store(true, Ordering::SeqCst);
    server_thread.join().unwrap();
    let (code, stats) = ingest.stop(libc::SIGTERM);
    assert_eq!(code, 0, "{stats}");
    assert_eq!(
        vrpn_support::stat(&stats, "connects"),
        1,
        "the quiet second is not a drop: {stats}"
    );
}
