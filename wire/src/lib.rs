//! The motion-capture wire formats, each in one module that both reads and writes it, so the
//! sim's fake Vicon, the test servers and ingest cannot drift: the Vicon Tracker UDP object
//! stream ([`vicon::parse`], [`vicon::encode`]) and the VRPN tracker protocol ([`vrpn::decode`],
//! fuzzable on any `&[u8]`, and [`vrpn::encode`]); and the VRPN client's protocol state
//! ([`vrpn_client::VrpnClient`]: handshake, ids, reports into bodies, occlusion), pure, which
//! ingest runs on a TCP socket.
//!
//! ```
//! use onav_wire::vicon;
//! let human = vicon::ViconObject::new("human1", [4000.0, -500.0, 0.0], [0.0, 0.0, 3.0]).unwrap();
//! let mut datagram = [0u8; 1024];
//! let len = vicon::encode(17, &[human], 1024, &mut datagram).unwrap();
//! let mut parsed = vicon::ViconDatagram::new();
//! vicon::parse(&datagram[..len], &mut parsed).unwrap();
//! assert_eq!(parsed.frame_number, 17);
//! ```

pub mod vicon;
pub mod vrpn;
pub mod vrpn_client;
