//! Motion-capture ingest: datagrams of the Vicon Tracker UDP object stream (the format itself
//! is `onav_wire::vicon`) turned into bus frames ([`assemble`]), configured ([`config`]) and
//! run as the `onav-ingest` process's body ([`run`]); or, with `source_kind = "vrpn"`, a VRPN
//! tracker client (the protocol Vicon Tracker and OptiTrack Motive serve on TCP 3883, whose
//! wire format is `onav_wire::vrpn` and protocol state `onav_wire::vrpn_client`) whose reports
//! become the same frames ([`vrpn_client`]: the TCP loop). A source that says nothing (no datagram,
//! no report, a configured body never seen) is reported by both loops ([`silence`]).
//!
//! ```
//! use onav_ingest::{assemble::{Handled, Ingest}, config::IngestConfig};
//! use onav_wire::vicon;
//!
//! // The fake Vicon side: one object, padded to the configured buffer size.
//! let human = vicon::ViconObject::new("human1", [4000.0, -500.0, 0.0], [0.0, 0.0, 3.0]).unwrap();
//! let mut datagram = [0u8; 1024];
//! let len = vicon::encode(17, &[human], 1024, &mut datagram).unwrap();
//!
//! // The ingest side: bodies mapped by name, mm -> m.
//! let mut ingest = Ingest::new(&IngestConfig::with_bodies(&["jackal", "human1"]));
//! let mut frame = onav_bus::MocapFrame::EMPTY;
//! let from = "192.168.10.1:50000".parse().unwrap();
//! assert_eq!(ingest.handle(&datagram[..len], from, 0, &mut frame), Handled::Publish);
//! let h = frame.body_by_name("human1").unwrap();
//! assert_eq!((h.id, h.pos), (1, [4.0, -0.5, 0.0]));
//! assert!(!frame.body_by_name("jackal").unwrap().is_tracked());
//! ```

pub mod assemble;
pub mod config;
pub mod run;
pub mod silence;
pub mod socket;
pub mod vrpn_client;
