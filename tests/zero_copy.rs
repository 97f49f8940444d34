//! The copy count of a mocap frame, socket to law (issue 13, docs/bus.md "Zero copy"): ingest
//! parses a Vicon datagram straight into a sample loaned from the bus, the loop's law reads the
//! frame where ingest wrote it, and so does the logger's drain. Checked by the frames' addresses:
//! on the in-process bus (the same ports and the same zero-copy path as across processes, in one
//! address space, so addresses compare) the address the loop's tick read its frame at, and the
//! one the logger's subscriber is lent, are the address ingest's parser wrote: zero copies of
//! the 3 KiB frame between the socket buffer and the law.
#![allow(clippy::unwrap_used)]

use std::net::SocketAddr;

use onav_bus::ipc::Bus;
use onav_bus::{DriveMode, MocapFrame};
use onav_ingest::assemble::{Handled, Ingest};
use onav_ingest::config::IngestConfig;
use onav_ingest::run::ingest_datagram;
use onav_rt_loop::live::{LiveLoop, LoopConfig};
use onav_wire::vicon::{self, ViconObject};

fn datagram(n: u32, out: &mut [u8]) -> usize {
    let objects = [
        ViconObject::new("jackal", [10.0 * n as f64, 0.0, 0.0], [0.0, 0.0, 0.0]).unwrap(),
        ViconObject::new("alice", [5000.0, 300.0, 0.0], [0.0, 0.0, 3.1]).unwrap(),
        ViconObject::new("bob", [7000.0, -500.0, 0.0], [0.0, 0.0, 3.1]).unwrap(),
    ];
    vicon::encode(n, &objects, out.len(), out).unwrap()
}

#[test]
fn the_frame_ingest_parses_is_the_frame_the_law_and_the_logger_read_no_copy() {
    let prefix = onav_bus::prefix::OwnedPrefix::unique("zerocopy");
    let ingest_bus = Bus::open_local("ingest", &prefix).unwrap();
    let loop_bus = Bus::open_local("loop", &prefix).unwrap();
    let logger_bus = Bus::open_local("logger", &prefix).unwrap();
    let config = LoopConfig::from_toml_str(
        "rate_hz = 100.0\nrobot = \"jackal\"\nhumans = [\"alice\", \"bob\"]\ngoal = [20.0, 0.0]\n",
    )
    .unwrap();
    let mut live = LiveLoop::open(&config, &loop_bus).unwrap();
    let mut logged = logger_bus.mocap_subscriber().unwrap();
    let mut publisher = ingest_bus.mocap_publisher().unwrap();
    let mut ingest = Ingest::new(&IngestConfig::with_bodies(&["jackal", "alice", "bob"]));
    let mut unsent = MocapFrame::EMPTY;
    let vicon_host: SocketAddr = "192.168.10.1:50000".parse().unwrap();
    let mut buf = [0u8; 1024];

    let mut copies = 0u32;
    let mut modes = Vec::new();
    for n in 1..=20u32 {
        let len = datagram(n, &mut buf);
        let (handled, sent) = ingest_datagram(
            &mut ingest,
            &mut publisher,
            &buf[..len],
            vicon_host,
            onav_bus::monotonic_ns(),
            &mut unsent,
        );
        assert_eq!(handled, Handled::Publish);
        let sent = sent.expect("a frame").expect("sent");
        // Seq is the bus's: from 0, no gaps.
        assert_eq!(sent.seq, u64::from(n - 1));

        let outcome = live.tick(0, 0, 0).unwrap();
        modes.push(outcome.mode);
        let at_law = live.input_addr();
        let at_logger = logged
            .try_recv_ref()
            .unwrap()
            .expect("the logger is lent it");
        assert_eq!(at_logger.frame_number, u64::from(n));
        assert_eq!(at_logger.seq, sent.seq);
        assert_eq!(
            at_logger.bodies()[1].pos,
            [5.0, 0.3, 0.0],
            "parsed in place"
        );
        // Each stage that reads the frame somewhere other than where ingest wrote it copied it.
        copies += u32::from(at_law != sent.written_at as usize);
        copies += u32::from(!std::ptr::eq(&*at_logger, sent.written_at));
    }
    assert_eq!(
        copies, 0,
        "copies of the frame between ingest's parser and its readers"
    );
    assert_eq!(
        modes.last(),
        Some(&DriveMode::Run),
        "the law used the frames"
    );
    assert_eq!(
        ingest.stats().frames_published,
        0,
        "counted by the process loop, not here"
    );

    // A datagram that makes no frame hands its loan back unsent: no reader ever sees it.
    let len = datagram(20, &mut buf);
    let (handled, sent) = ingest_datagram(
        &mut ingest,
        &mut publisher,
        &buf[..len],
        vicon_host,
        5_000,
        &mut unsent,
    );
    assert_eq!(handled, Handled::Repeated(20));
    assert!(sent.is_none());
    assert!(logged.try_recv_ref().unwrap().is_none());
    assert_eq!(logged.gaps(), 0);
    assert_eq!(publisher.next_seq(), 20);
}
