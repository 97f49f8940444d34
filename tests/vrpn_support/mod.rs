//! Test helpers for the VRPN tests: a VRPN tracker server on 127.0.0.1 that speaks the protocol
//! byte for byte through `onav_wire::vrpn`'s encoder (the real `onav-ingest` is
//! tests/support's `Ingest`), and does what the reference `vrpn_server` does: it answers each
//! client ping (`vrpn_Base ping_message`, from a sender naming one of its devices) with a pong
//! from that device (`handle_ping`), and, as a server with one device per body, stamps each
//! device's report with its own clock reading ([`Peer::device_cycle`]).

#![allow(clippy::unwrap_used, dead_code)] // Tests may unwrap (shop rule); not every test uses all.

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use onav_bus::ipc::Subscriber;
use onav_bus::MocapFrame;
use onav_wire::vrpn::{self, Message, MessageBody, PosQuat, Timestamp};

/// How long the binary may take to print READY.
pub const STARTUP: Duration = Duration::from_secs(30);
/// Longest wait for something to show on the bus or a socket.
pub const WAIT: Duration = Duration::from_secs(15);

/// Seconds of the first report's time stamp.
pub const BASE_SEC: u32 = 1_700_000_000;
/// Report period of the test servers' clock, ns (100 Hz).
pub const PERIOD_NS: u64 = 10_000_000;

/// The time stamp of batch `k` (100 Hz from `BASE_SEC`).
pub fn time_of(k: u64) -> Timestamp {
    Timestamp {
        sec: BASE_SEC + (k / 100) as u32,
        usec: ((k % 100) * 10_000) as u32,
    }
}

/// The batch index of a frame's `source_time_ns`.
pub fn batch_of(frame: &MocapFrame) -> u64 {
    frame
        .source_time_ns
        .saturating_sub(u64::from(BASE_SEC) * 1_000_000_000)
        / PERIOD_NS
}

/// Where the jackal (Tracker0 sensor 0) is in batch `k`, metres.
pub fn jackal_pos(k: u64) -> [f64; 3] {
    [1.0 + 0.01 * k as f64, -0.5, 0.08]
}

/// Where h1 (Tracker0 sensor 1) is in batch `k`, metres.
pub fn h1_pos(k: u64) -> [f64; 3] {
    [4.0, 1.0 - 0.01 * k as f64, 0.0]
}

/// The jackal's orientation, VRPN order (x, y, z, w): yaw 90 degrees.
pub fn jackal_quat_xyzw() -> [f64; 4] {
    let h = std::f64::consts::FRAC_PI_4;
    [0.0, 0.0, h.sin(), h.cos()]
}

/// h1's orientation, VRPN order: 0.3 rad about (1, 1, 1) / sqrt(3).
pub fn h1_quat_xyzw() -> [f64; 4] {
    let (s, c) = (0.15f64.sin(), 0.15f64.cos());
    let a = s / 3f64.sqrt();
    [a, a, a, c]
}

/// `xyzw` reordered to the bus's `[w, x, y, z]`.
pub fn wxyz(q: [f64; 4]) -> [f64; 4] {
    [q[3], q[0], q[1], q[2]]
}

/// The server's ids (deliberately not the client's numbering).
pub mod ids {
    /// Sender "Wand": not configured.
    pub const WAND: i32 = 1;
    /// Sender "Tracker0".
    pub const TRACKER0: i32 = 2;
    /// Type "vrpn_Tracker Velocity".
    pub const VELOCITY: i32 = 4;
    /// Type "vrpn_Tracker Pos_Quat".
    pub const POS_QUAT: i32 = 5;
    /// Type "vrpn_Base ping_message".
    pub const PING: i32 = 6;
    /// Type "vrpn_Base pong_message".
    pub const PONG: i32 = 7;
    /// The first sender of a server with one device per body ([`super::Peer::describe_devices`]).
    pub const FIRST_DEVICE: i32 = 10;
}

/// A listening test server.
pub struct Server {
    listener: TcpListener,
    /// Its port on 127.0.0.1.
    pub port: u16,
}

impl Server {
    /// Listens on a free port of 127.0.0.1.
    pub fn bind() -> Server {
        let listener = TcpListener::bind("127.0.0.1:0").expect("bind test server");
        let port = listener.local_addr().unwrap().port();
        Server { listener, port }
    }

    /// Listens on `port` again (the server coming back), retrying for a bounded time.
    pub fn rebind(port: u16) -> Server {
        let deadline = Instant::now() + WAIT;
        loop {
            match TcpListener::bind(("127.0.0.1", port)) {
                Ok(listener) => return Server { listener, port },
                Err(e) if Instant::now() < deadline => {
                    eprintln!("rebind {port}: {e}; retrying");
                    std::thread::sleep(Duration::from_millis(20));
                }
                Err(e) => panic!("cannot listen on {port} again: {e}"),
            }
        }
    }

    /// The next client, within [`WAIT`]; does the server half of the handshake.
    pub fn accept(&self) -> Peer {
        self.accept_trickled(None)
    }

    /// [`Server::accept`], writing everything (the cookie included) `chunk` bytes at a time.
    pub fn accept_trickled(&self, trickle: Option<(usize, Duration)>) -> Peer {
        self.listener.set_nonblocking(true).unwrap();
        let deadline = Instant::now() + WAIT;
        let stream = loop {
            match self.listener.accept() {
                Ok((stream, _)) => break stream,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    assert!(Instant::now() < deadline, "no client within {WAIT:?}");
                    std::thread::sleep(Duration::from_millis(5));
                }
                Err(e) => panic!("accept: {e}"),
            }
        };
        stream.set_nonblocking(false).unwrap();
        Peer::handshake(stream, trickle)
    }
}

/// One client connection, server side.
pub struct Peer {
    /// The writing end, shared with the reader thread (which writes the pongs).
    stream: Arc<Mutex<TcpStream>>,
    seq: u32,
    /// Write this many bytes at a time, pausing this long between writes (the slow server).
    pub trickle: Option<(usize, Duration)>,
    /// Names the client described (`s<id>:<name>` and `t<id>:<name>`), filled by a reader.
    pub client_names: Arc<Mutex<Vec<String>>>,
    /// The server's devices by sender id, as described to the client (the pong's senders).
    devices: Arc<Mutex<Vec<(i32, String)>>>,
    /// Answer pings (the reference server does; a host that vanished does not).
    answer: Arc<AtomicBool>,
    /// Pings received.
    pub pings: Arc<AtomicU64>,
    /// Pongs written.
    pub pongs: Arc<AtomicU64>,
    /// The wall-clock time stamp of the client's first message (its hello, stamped as the
    /// client connected), ns since the Unix epoch; 0 until read.
    pub hello_stamp_ns: Arc<AtomicU64>,
}

impl Peer {
    /// Writes the server cookie, reads and checks the client's (as `setup_new_connection` and
    /// `finish_new_connection_setup` do), and starts reading the client's messages.
    fn handshake(stream: TcpStream, trickle: Option<(usize, Duration)>) -> Peer {
        stream.set_nodelay(true).unwrap();
        stream.set_read_timeout(Some(WAIT)).unwrap();
        let mut reader = stream.try_clone().unwrap();
        let mut peer = Peer {
            stream: Arc::new(Mutex::new(stream)),
            seq: 0,
            trickle,
            client_names: Arc::new(Mutex::new(Vec::new())),
            devices: Arc::new(Mutex::new(vec![
                (ids::WAND, "Wand".to_owned()),
                (ids::TRACKER0, "Tracker0".to_owned()),
            ])),
            answer: Arc::new(AtomicBool::new(true)),
            pings: Arc::new(AtomicU64::new(0)),
            pongs: Arc::new(AtomicU64::new(0)),
            hello_stamp_ns: Arc::new(AtomicU64::new(0)),
        };
        assert!(peer.write(&vrpn::encode_cookie(0)), "server cookie");
        let mut cookie = [0u8; vrpn::COOKIE_SIZE];
        reader.read_exact(&mut cookie).expect("client cookie");
        let c = vrpn::check_cookie(&cookie).expect("the client's cookie is VRPN 07");
        assert_eq!(c.log_mode, 0, "the client asks for no logging");
        let names = Arc::clone(&peer.client_names);
        let writer = Arc::clone(&peer.stream);
        let devices = Arc::clone(&peer.devices);
        let answer = Arc::clone(&peer.answer);
        let (pings, pongs) = (Arc::clone(&peer.pings), Arc::clone(&peer.pongs));
        let hello_stamp = Arc::clone(&peer.hello_stamp_ns);
        std::thread::spawn(move || {
            // The client's own ids, as its descriptions name them (vrpn_TranslationTable).
            let mut senders = std::collections::HashMap::<i32, String>::new();
            let mut types = std::collections::HashMap::<i32, String>::new();
            let mut buf = Vec::new();
            let mut chunk = [0u8; 4096];
            while let Ok(n @ 1..) = reader.read(&mut chunk) {
                buf.extend_from_slice(&chunk[..n]);
                while let Ok((m, used)) = vrpn::decode(&buf) {
                    let _ = hello_stamp.compare_exchange(
                        0,
                        m.time.as_ns(),
                        Ordering::SeqCst,
                        Ordering::SeqCst,
                    );
                    let name = match m.body {
                        MessageBody::SenderDescription { id, name } => {
                            senders.insert(id, name.to_owned());
                            format!("s{id}:{name}")
                        }
                        MessageBody::TypeDescription { id, name } => {
                            types.insert(id, name.to_owned());
                            format!("t{id}:{name}")
                        }
                        MessageBody::User {
                            type_id, sender, ..
                        } if types.get(&type_id).map(String::as_str) == Some(vrpn::PING_TYPE) => {
                            pings.fetch_add(1, Ordering::SeqCst);
                            // handle_ping: the device of that name answers from its own sender.
                            let device = senders.get(&sender).and_then(|name| {
                                devices
                                    .lock()
                                    .unwrap()
                                    .iter()
                                    .find(|(_, d)| d == name)
                                    .map(|(id, _)| *id)
                            });
                            if let (Some(id), true) = (device, answer.load(Ordering::SeqCst)) {
                                let mut pong = [0u8; vrpn::HEADER_LEN];
                                let message = Message {
                                    time: Timestamp::now(),
                                    seq: 0,
                                    body: MessageBody::User {
                                        type_id: ids::PONG,
                                        sender: id,
                                        payload: &[],
                                    },
                                };
                                let n = vrpn::encode(&message, &mut pong).unwrap();
                                if writer.lock().unwrap().write_all(&pong[..n]).is_ok() {
                                    pongs.fetch_add(1, Ordering::SeqCst);
                                }
                            }
                            format!("ping from s{sender}")
                        }
                        other => format!("{other:?}"),
                    };
                    names.lock().unwrap().push(name);
                    buf.drain(..used);
                }
            }
        });
        peer
    }

    /// Whether pings are answered from now on (a host that vanished answers nothing).
    pub fn answer_pings(&self, answer: bool) {
        self.answer.store(answer, Ordering::SeqCst);
    }

    /// Writes bytes, trickled when asked to. Returns false once the client is gone.
    pub fn write(&mut self, bytes: &[u8]) -> bool {
        // One lock for the whole write: a pong never lands inside a message.
        let mut stream = self.stream.lock().unwrap();
        match self.trickle {
            None => stream.write_all(bytes).is_ok(),
            Some((chunk, pause)) => {
                for part in bytes.chunks(chunk.max(1)) {
                    if stream.write_all(part).is_err() {
                        return false;
                    }
                    std::thread::sleep(pause);
                }
                true
            }
        }
    }

    /// One message, encoded with the crate's encoder.
    pub fn encode(&mut self, time: Timestamp, body: MessageBody<'_>) -> Vec<u8> {
        let mut out = vec![0u8; vrpn::MAX_MESSAGE_LEN];
        let n = vrpn::encode(
            &Message {
                time,
                seq: self.seq,
                body,
            },
            &mut out,
        )
        .unwrap();
        self.seq += 1;
        out.truncate(n);
        out
    }

    /// The server's names, as a VRPN server with a `Wand` and a `Tracker0` sends them.
    pub fn describe(&mut self) -> bool {
        let t = time_of(0);
        let mut wire = Vec::new();
        let senders = [
            (0, vrpn::CONTROL_SENDER),
            (ids::WAND, "Wand"),
            (ids::TRACKER0, "Tracker0"),
        ];
        for (id, name) in senders {
            wire.extend(self.encode(t, MessageBody::SenderDescription { id, name }));
        }
        let types = vrpn::CONTROL_TYPES
            .iter()
            .enumerate()
            .map(|(i, n)| (i as i32, *n));
        let types: Vec<_> = types
            .chain([
                (ids::VELOCITY, "vrpn_Tracker Velocity"),
                (ids::POS_QUAT, vrpn::POS_QUAT_TYPE),
                (ids::PING, vrpn::PING_TYPE),
                (ids::PONG, vrpn::PONG_TYPE),
            ])
            .collect();
        for (id, name) in types {
            wire.extend(self.encode(t, MessageBody::TypeDescription { id, name }));
        }
        self.write(&wire)
    }

    /// The names of a server with one device per body (`vrpn_server` with a tracker per body,
    /// or Vicon Tracker and Motive, which serve each object as a tracker of its own), sender
    /// ids from [`ids::FIRST_DEVICE`], then the types as [`Peer::describe`] sends them.
    pub fn describe_devices(&mut self, devices: &[&str]) -> bool {
        let t = time_of(0);
        let mut wire = Vec::new();
        wire.extend(self.encode(
            t,
            MessageBody::SenderDescription {
                id: 0,
                name: vrpn::CONTROL_SENDER,
            },
        ));
        let mut table = self.devices.lock().unwrap().clone();
        for (i, name) in devices.iter().enumerate() {
            let id = ids::FIRST_DEVICE + i as i32;
            table.push((id, (*name).to_owned()));
            wire.extend(self.encode(t, MessageBody::SenderDescription { id, name }));
        }
        *self.devices.lock().unwrap() = table;
        for (id, name) in [
            (ids::POS_QUAT, vrpn::POS_QUAT_TYPE),
            (ids::PING, vrpn::PING_TYPE),
            (ids::PONG, vrpn::PONG_TYPE),
        ] {
            wire.extend(self.encode(t, MessageBody::TypeDescription { id, name }));
        }
        self.write(&wire)
    }

    /// Cycle `k` as the reference server sends it with one device per body: each device
    /// (sender [`ids::FIRST_DEVICE`] + i, sensor 0) stamps its report with its own clock
    /// reading (`i` microseconds after the cycle's), and each goes out in a write of its own
    /// (a device's mainloop, then the connection's). Device `i` is at `pos(k, i)`.
    pub fn device_cycle(
        &mut self,
        k: u64,
        devices: usize,
        pos: fn(u64, usize) -> [f64; 3],
    ) -> bool {
        for i in 0..devices {
            let base = time_of(k);
            let time = Timestamp {
                sec: base.sec,
                usec: base.usec + i as u32,
            };
            let payload = PosQuat {
                sensor: 0,
                pos: pos(k, i),
                quat_xyzw: [0.0, 0.0, 0.0, 1.0],
            }
            .encode();
            let bytes = self.encode(
                time,
                MessageBody::User {
                    type_id: ids::POS_QUAT,
                    sender: ids::FIRST_DEVICE + i as i32,
                    payload: &payload,
                },
            );
            if !self.write(&bytes) {
                return false;
            }
        }
        true
    }

    /// A Pos_Quat report message.
    pub fn report(
        &mut self,
        k: u64,
        sender: i32,
        sensor: i32,
        pos: [f64; 3],
        quat_xyzw: [f64; 4],
    ) -> Vec<u8> {
        let payload = PosQuat {
            sensor,
            pos,
            quat_xyzw,
        }
        .encode();
        self.encode(
            time_of(k),
            MessageBody::User {
                type_id: ids::POS_QUAT,
                sender,
                payload: &payload,
            },
        )
    }

    /// Batch `k` as one write: h1, the jackal, an unconfigured sensor 2 of Tracker0, a Wand
    /// report, and a velocity message.
    pub fn batch_bytes(&mut self, k: u64) -> Vec<u8> {
        let mut wire = self.report(k, ids::TRACKER0, 1, h1_pos(k), h1_quat_xyzw());
        wire.extend(self.report(k, ids::TRACKER0, 0, jackal_pos(k), jackal_quat_xyzw()));
        wire.extend(self.report(k, ids::TRACKER0, 2, [0.0; 3], [0.0, 0.0, 0.0, 1.0]));
        wire.extend(self.report(k, ids::WAND, 0, [0.5; 3], [0.0, 0.0, 0.0, 1.0]));
        let velocity = [0u8; 72];
        wire.extend(self.encode(
            time_of(k),
            MessageBody::User {
                type_id: ids::VELOCITY,
                sender: ids::TRACKER0,
                payload: &velocity,
            },
        ));
        wire
    }

    /// Sends batch `k`.
    pub fn batch(&mut self, k: u64) -> bool {
        let wire = self.batch_bytes(k);
        self.write(&wire)
    }

    /// Streams batches `from..` at about 100 Hz until `stop` says so or the client leaves;
    /// returns the next batch index.
    pub fn stream_until(&mut self, from: u64, stop: &dyn Fn(u64) -> bool) -> u64 {
        let mut k = from;
        while !stop(k) {
            if !self.batch(k) {
                break;
            }
            k += 1;
            std::thread::sleep(Duration::from_millis(10));
        }
        k
    }
}

impl Drop for Peer {
    /// Closes the connection for both directions (the reader thread holds a clone of the socket,
    /// so dropping alone would not).
    fn drop(&mut self) {
        if let Ok(stream) = self.stream.lock() {
            let _ = stream.shutdown(std::net::Shutdown::Both);
        }
    }
}

/// A bare ingest config for a VRPN server on `port`, Tracker0 sensors 0 and 1 as jackal and h1,
/// with `extra` lines added to the `[vrpn]` table.
pub fn write_config(dir: &Path, port: u16, extra: &str) -> PathBuf {
    let path = dir.join("ingest.toml");
    std::fs::write(
        &path,
        format!(
            "source_kind = \"vrpn\"\nbodies = [\"jackal\", \"h1\"]\nstats_interval_s = 0\n\n\
             [vrpn]\nserver = \"127.0.0.1:{port}\"\n\
             sensors = [\n  {{ tracker = \"Tracker0\", sensor = 0, body = \"jackal\" }},\n  \
             {{ tracker = \"Tracker0@127.0.0.1\", sensor = 1, body = \"h1\" }},\n]\n{extra}\n"
        ),
    )
    .expect("write config");
    path
}

/// A bare ingest config for a server with one device per body: `server` (any of VRPN's forms),
/// bodies `bodies`, tracker `trackers[i]` sensor 0 as `bodies[i]`, with `extra` lines added to
/// the `[vrpn]` table (and `top` lines to the ingest table).
pub fn write_devices_config(
    dir: &Path,
    server: &str,
    bodies: &[&str],
    trackers: &[&str],
    top: &str,
    extra: &str,
) -> PathBuf {
    let path = dir.join("ingest.toml");
    let names: Vec<String> = bodies.iter().map(|b| format!("{b:?}")).collect();
    let sensors: Vec<String> = bodies
        .iter()
        .zip(trackers)
        .map(|(b, t)| format!("  {{ tracker = {t:?}, sensor = 0, body = {b:?} }},"))
        .collect();
    std::fs::write(
        &path,
        format!(
            "source_kind = \"vrpn\"\nbodies = [{}]\nstats_interval_s = 0\n{top}\n\n\
             [vrpn]\nserver = {server:?}\nsensors = [\n{}\n]\n{extra}\n",
            names.join(", "),
            sensors.join("\n")
        ),
    )
    .expect("write config");
    path
}

/// Reads frames off the bus until one satisfies `pred` (returned), within [`WAIT`]; every frame
/// read goes to `seen`.
pub fn frame_where(
    sub: &mut Subscriber<MocapFrame>,
    seen: &mut Vec<MocapFrame>,
    what: &str,
    pred: impl Fn(&MocapFrame) -> bool,
) -> MocapFrame {
    let deadline = Instant::now() + WAIT;
    loop {
        while let Some(frame) = sub.try_recv().expect("receive") {
            seen.push(frame);
            if pred(&frame) {
                return frame;
            }
        }
        let left = deadline.saturating_duration_since(Instant::now());
        assert!(!left.is_zero(), "no frame where {what} within {WAIT:?}");
        sub.wait(left.min(Duration::from_millis(200)))
            .expect("wait");
    }
}

/// Both bodies tracked.
pub fn all_tracked(frame: &MocapFrame) -> bool {
    frame.body_count == 2 && frame.bodies().iter().all(|b| b.is_tracked())
}

/// No body tracked.
pub fn none_tracked(frame: &MocapFrame) -> bool {
    frame.body_count == 2 && frame.bodies().iter().all(|b| !b.is_tracked())
}

/// A body's position as a function of the batch index.
type PoseOf = fn(u64) -> [f64; 3];

/// Checks a frame against what the test servers send: bodies in config order, every tracked
/// body at the pose of batch `k` or `k - 1` (a batch split over two reads) of the frame's
/// time stamp, quaternions in `[w, x, y, z]`.
pub fn assert_frame_is_what_was_sent(frame: &MocapFrame) {
    let names: Vec<_> = frame.bodies().iter().map(|b| (b.id, b.name())).collect();
    assert_eq!(names, [(0, "jackal"), (1, "h1")], "{frame:?}");
    if frame.source_time_ns == 0 {
        assert!(frame.bodies().iter().all(|b| !b.is_tracked()), "{frame:?}");
        return;
    }
    let k = batch_of(frame);
    let expected: [(PoseOf, [f64; 4]); 2] = [
        (jackal_pos, wxyz(jackal_quat_xyzw())),
        (h1_pos, wxyz(h1_quat_xyzw())),
    ];
    for (body, (pos_of, quat)) in frame.bodies().iter().zip(expected) {
        assert!(
            body.pos.iter().chain(&body.quat).all(|v| v.is_finite()),
            "{body:?}"
        );
        if !body.is_tracked() {
            continue;
        }
        assert!(
            body.pos == pos_of(k) || (k > 0 && body.pos == pos_of(k - 1)),
            "{} at {:?}, batch {k} sent {:?}",
            body.name(),
            body.pos,
            pos_of(k)
        );
        for (got, want) in body.quat.iter().zip(quat) {
            assert!(
                (got - want).abs() < 1e-12,
                "{} quat {:?} want {quat:?}",
                body.name(),
                body.quat
            );
        }
    }
}

/// The value of `key=` in a stats line.
pub fn stat(line: &str, key: &str) -> u64 {
    super::support::field(line, key).unwrap_or_else(|| panic!("no {key} in {line:?}"))
}
