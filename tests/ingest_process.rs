//! The real `onav-ingest` binary over real UDP on loopback and a real iceoryx2 bus in its own prefix.

#![allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use common::{free_udp_port, Prefix};
use onav_bus::ipc::{Bus, Subscriber, PREFIX_ENV};
use onav_bus::{Body, MocapFrame};
use onav_wire::vicon::{self, ViconObject};
use support::{field, Ingest};

mod common;
mod support;

const BUFFER_SIZE: usize = 512;
const FRAME_WAIT: Duration = Duration::from_secs(10);

fn datagram(frame_number: u32, objects: &[ViconObject]) -> Vec<u8> {
    let mut buf = vec![0u8; BUFFER_SIZE];
    let len = vicon::encode(frame_number, objects, BUFFER_SIZE, &mut buf).expect("encode");
    buf.truncate(len);
    buf
}

/// The next frame on the bus within a bounded wait.
fn next_frame(sub: &mut Subscriber<MocapFrame>) -> MocapFrame {
    let deadline = Instant::now() + FRAME_WAIT;
    loop {
        if let Some(frame) = sub.try_recv().expect("receive") {
            return frame;
        }
        let left = deadline.saturating_duration_since(Instant::now());
        assert!(!left.is_zero(), "no mocap frame within {FRAME_WAIT:?}");
        sub.wait(left).expect("wait");
    }
}

#[test]
fn ingest_publishes_vicon_datagrams_as_frames_and_drops_the_bad_ones() {
    let prefix = Prefix::unique("udp");
    let dir = tempfile::tempdir().expect("tempdir");
    let config = dir.path().join("stack.toml");
    std::fs::write(
        &config,
        format!(
            "[loop]\nrate_hz = 100\n\n[ingest]\nbind = \"127.0.0.1\"\nsource = \"127.0.0.1\"\n\
             buffer_size = {BUFFER_SIZE}\nbodies = [\"jackal\", \"human1\"]\n"
        ),
    )
    .expect("write config");
    let port = free_udp_port();
    let port_text = port.to_string();
    let ingest = Ingest::start(prefix.as_str(), &config, &["--port", &port_text]);

    let bus = Bus::open_with_prefix("ingest-test", prefix.as_str()).expect("bus");
    let mut sub = bus.mocap_subscriber().expect("subscriber");
    let vicon = UdpSocket::bind("127.0.0.1:0").expect("sender socket");
    let to: SocketAddr = ([127, 0, 0, 1], port).into();
    let send = |bytes: &[u8]| {
        vicon.send_to(bytes, to).expect("send");
    };

    // Two tracked bodies, human first on the wire; heading 90 degrees for the jackal.
    let yaw = std::f64::consts::FRAC_PI_2;
    let jackal = ViconObject::new("jackal", [1500.0, -250.0, 80.0], [0.0, 0.0, yaw]).unwrap();
    let human = ViconObject::new("human1", [4000.0, 1000.0, 0.0], [0.0, 0.0, 0.0]).unwrap();
    send(&datagram(100, &[human, jackal]));
    let f = next_frame(&mut sub);
    assert_eq!(f.frame_number, 100);
    assert_eq!(f.body_count, 2);
    let (j, h) = (f.bodies()[0], f.bodies()[1]);
    assert_eq!((j.id, j.name(), h.id, h.name()), (0, "jackal", 1, "human1"));
    assert_eq!(j.pos, [1.5, -0.25, 0.08]);
    assert_eq!(h.pos, [4.0, 1.0, 0.0]);
    let c = (yaw / 2.0).cos();
    for (got, want) in j.quat.iter().zip([c, 0.0, 0.0, c]) {
        assert!((got - want).abs() < 1e-12, "quat {:?}", j.quat);
    }
    assert_eq!(h.quat, [1.0, 0.0, 0.0, 0.0]);
    assert!(j.is_tracked() && h.is_tracked());
    assert!(f.receive_time_ns > 0 && f.publish_time_ns >= f.receive_time_ns);
    let first_seq = f.seq;

    // The human leaves the stream: still in the frame, occluded, at its last pose.
    send(&datagram(101, &[jackal]));
    let f = next_frame(&mut sub);
    assert_eq!(f.frame_number, 101);
    assert_eq!(f.seq, first_seq + 1);
    let h = f.bodies()[1];
    assert_eq!(
        (h.name(), h.flags, h.pos),
        ("human1", Body::OCCLUDED, [4.0, 1.0, 0.0])
    );
    assert!(!h.is_tracked());

    // A malformed burst, a repeat and a reorder: none may become a frame.
    let good = datagram(103, &[jackal, human]);
    let mut lying = datagram(102, &[jackal]);
    lying[4] = 3;
    let mut bad_size = good.clone();
    bad_size[6] = 71;
    let burst: Vec<Vec<u8>> = vec![
        good[..100].to_vec(),       // truncated mid-object
        lying,                      // claims 3 items, carries 1 (then padding)
        bad_size,                   // data_size 71
        vec![0u8; 3],               // shorter than the header
        vec![0u8; BUFFER_SIZE + 1], // longer than buffer_size
        datagram(101, &[jackal]),   // repeated frame number
        datagram(99, &[jackal]),    // reordered
    ];
    for bytes in &burst {
        send(bytes);
    }
    // From an address other than the configured source, if this host lets us bind one.
    let stranger = UdpSocket::bind("127.0.0.2:0").ok();
    if let Some(s) = &stranger {
        s.send_to(&datagram(102, &[jackal]), to)
            .expect("send from 127.0.0.2");
    } else {
        eprintln!("cannot bind 127.0.0.2: source filtering not exercised over UDP");
    }
    // A NaN in the jackal's trans_x spoils the jackal only: frame 102 is the next frame (so
    // nothing before it was published), the jackal flagged not tracked at its last pose, the
    // human tracked.
    let mut nan = datagram(102, &[jackal, human]);
    nan[5 + 3 + 24..5 + 3 + 24 + 8].copy_from_slice(&f64::NAN.to_le_bytes());
    send(&nan);
    let f = next_frame(&mut sub);
    assert_eq!(f.frame_number, 102);
    assert_eq!(f.seq, first_seq + 2);
    let (robot, h) = (f.bodies()[0], f.bodies()[1]);
    assert_eq!((robot.name(), robot.flags), ("jackal", 0));
    assert!(robot.pos.iter().all(|v| v.is_finite()));
    assert!(h.is_tracked());
    send(&good);
    let f = next_frame(&mut sub);
    assert_eq!(f.frame_number, 103);
    assert_eq!(f.seq, first_seq + 3);
    assert!(f.bodies().iter().all(Body::is_tracked));
    // Across a gap.
    send(&datagram(110, &[jackal, human]));
    assert_eq!(next_frame(&mut sub).frame_number, 110);
    assert_eq!(sub.try_recv().expect("receive"), None);

    let (code, stats) = ingest.stop(libc::SIGTERM);
    assert_eq!(code, 0, "exit code; stats {stats}");
    assert_eq!(field(&stats, "frames_published").unwrap(), 5, "{stats}");
    assert_eq!(field(&stats, "malformed").unwrap(), 5, "{stats}");
    assert_eq!(field(&stats, "bad_poses[jackal]").unwrap(), 1, "{stats}");
    assert_eq!(field(&stats, "bad_poses[human1]").unwrap(), 0, "{stats}");
    assert_eq!(field(&stats, "repeated").unwrap(), 1, "{stats}");
    assert_eq!(field(&stats, "reordered").unwrap(), 1, "{stats}");
    assert_eq!(field(&stats, "gaps").unwrap(), 1, "{stats}");
    assert_eq!(field(&stats, "missed_frames").unwrap(), 6, "{stats}");
    let rejected = u64::from(stranger.is_some());
    assert_eq!(
        field(&stats, "rejected_source").unwrap(),
        rejected,
        "{stats}"
    );
    assert_eq!(
        field(&stats, "datagrams").unwrap(),
        12 + rejected,
        "{stats}"
    );
}

#[test]
fn a_bad_config_is_refused_naming_the_field() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = dir.path().join("bad.toml");
    std::fs::write(&config, "[ingest]\nbodies = [\"jackal\", \"jackal\"]\n").expect("write");
    let prefix = Prefix::unique("badcfg");
    let out = common::run_bounded(
        &common::bin("onav-ingest"),
        &["--config", config.to_str().unwrap()],
        &[(PREFIX_ENV, prefix.as_str())],
        FRAME_WAIT,
    );
    assert!(!out.status.success());
    assert!(out.stderr.contains("bodies[1]"), "{}", out.stderr);
    assert!(!out.stdout.contains("READY"));
}

#[test]
fn sigint_stops_ingest_with_exit_0_and_its_counters() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = dir.path().join("ingest.toml");
    // A bare ingest config (what the launcher writes from the stack's [ingest] table).
    std::fs::write(&config, "bind = \"127.0.0.1\"\nbodies = [\"jackal\"]\n").expect("write");
    let prefix = Prefix::unique("sigint");
    let port = free_udp_port().to_string();
    let ingest = Ingest::start(prefix.as_str(), &config, &["--port", &port]);
    let (code, stats) = ingest.stop(libc::SIGINT);
    assert_eq!(code, 0, "{stats}");
    assert_eq!(field(&stats, "datagrams").unwrap(), 0, "{stats}");
}
