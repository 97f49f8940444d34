//! Fuzz target: any bytes through the Vicon UDP parser and the whole per-datagram path of
//! ingest ([`onav_ingest::assemble::Ingest::handle`]): never a panic, never an out-of-bounds
//! read, an object's pose is finite unless it is flagged with a fault, and whatever is accepted
//! is a valid frame (finite poses, at most 32 bodies).
#![no_main]

use libfuzzer_sys::fuzz_target;
use onav_bus::MocapFrame;
use onav_ingest::assemble::{Handled, Ingest};
use onav_ingest::config::IngestConfig;
use onav_wire::vicon::{self, ViconDatagram, MAX_OBJECTS};

fuzz_target!(|data: &[u8]| {
    let mut datagram = ViconDatagram::new();
    match vicon::parse(data, &mut datagram) {
        Ok(()) => {
            assert!(datagram.objects().len() <= MAX_OBJECTS);
            for object in datagram.objects() {
                assert!(!object.name().is_empty());
                if object.fault().is_some() {
                    // A bad number spoils only its object: kept, flagged, never used.
                    continue;
                }
                assert!(object.position_m().iter().all(|v| v.is_finite()));
                assert!(object.quaternion_wxyz().iter().all(|v| v.is_finite()));
            }
        }
        Err(_) => assert!(datagram.objects().is_empty()),
    }

    // The same bytes through ingest's pipeline (source filter off, 2 configured bodies, pass-through on).
    let mut config = IngestConfig::with_bodies(&["jackal", "h1"]);
    config.pass_unconfigured = true;
    config.buffer_size = vicon::MAX_BUFFER_SIZE;
    let mut ingest = Ingest::new(&config);
    let mut frame = MocapFrame::EMPTY;
    let from = std::net::SocketAddr::from(([127, 0, 0, 1], 51001));
    if ingest.handle(data, from, 1, &mut frame) == Handled::Publish {
        assert!(frame.bodies().len() <= onav_bus::MAX_BODIES);
        for body in frame.bodies() {
            assert!(body.pos.iter().chain(&body.quat).all(|v| v.is_finite()));
        }
    }
    assert_eq!(ingest.stats().datagrams, 1);
});
