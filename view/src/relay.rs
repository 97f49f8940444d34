//! The viewer's per-client queues: a relay in front of the Foxglove SDK's WebSocket server that
//! gives every client a bounded queue of its own, drops from it when the client falls behind,
//! and counts what each client lost.
//!
//! Why a relay: the SDK's server already never blocks the logging thread (`RawChannel::log`
//! try-sends into a bounded per-client queue, `message_backlog_size`, dropping the oldest
//! message when it is full), but it counts nothing and offers no hook to count with. So the SDK
//! listens on a loopback port of its own, and each client that connects to the viewer's address
//! is relayed to it over one local TCP connection per client, read as fast as the SDK writes (so
//! the SDK's queue does not fill). What the SDK sends to a client goes, whole WebSocket frame by
//! whole frame, into the client's queue ([`FrameQueue`]), bounded by `client_queue` frames;
//! one thread per client writes it to the client's socket and is the only one that ever waits
//! on a slow client. When the queue is full, the oldest *data* frame (binary: the messages) is
//! dropped and counted ([`ClientStats::dropped`]); control frames (text: the server info, the
//! channel advertisements, status) are never dropped, and a client whose queue holds twice its
//! bound in control frames is disconnected, as the SDK does. What the client sends goes to the
//! SDK unchanged. Frames from a server are never masked and tungstenite does not fragment them,
//! so a frame's length is in its first bytes.

use std::collections::VecDeque;
use std::io::{Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// One client of the viewer, as counted by the relay.
#[derive(Debug)]
pub struct ClientStats {
    /// The client's address.
    pub addr: SocketAddr,
    /// Data frames (messages) written to the client.
    pub sent: AtomicU64,
    /// Data frames dropped from the client's queue because it fell behind.
    pub dropped: AtomicU64,
    /// The client is still connected.
    pub connected: AtomicBool,
}

/// What one client got, for reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ClientReport {
    /// The client's address.
    pub addr: SocketAddr,
    /// Data frames written to it.
    pub sent: u64,
    /// Data frames dropped from its queue.
    pub dropped: u64,
    /// Still connected.
    pub connected: bool,
}

impl ClientStats {
    /// A snapshot.
    pub fn report(&self) -> ClientReport {
        ClientReport {
            addr: self.addr,
            sent: self.sent.load(Ordering::Relaxed),
            dropped: self.dropped.load(Ordering::Relaxed),
            connected: self.connected.load(Ordering::Relaxed),
        }
    }
}

/// A WebSocket frame on its way to a client.
struct Frame {
    /// A data frame (binary, whole): may be dropped.
    data: bool,
    bytes: Vec<u8>,
}

struct Queued {
    frames: VecDeque<Frame>,
    closed: bool,
}

/// A client's bounded queue of frames (see the module docs).
pub struct FrameQueue {
    queued: Mutex<Queued>,
    ready: Condvar,
    capacity: usize,
}

/// What [`FrameQueue::push`] did.
#[derive(Debug, PartialEq, Eq)]
pub enum Pushed {
    /// Queued, nothing lost.
    Queued,
    /// Queued after dropping one older data frame (or the frame itself was a data frame that
    /// found the queue full of control frames, and was dropped).
    DroppedOne,
    /// The queue is closed, or holds twice its capacity in control frames: the client must go.
    Overflow,
}

impl FrameQueue {
    /// A queue of at most `capacity` frames (at least 1).
    pub fn new(capacity: usize) -> FrameQueue {
        FrameQueue {
            queued: Mutex::new(Queued {
                frames: VecDeque::new(),
                closed: false,
            }),
            ready: Condvar::new(),
            capacity: capacity.max(1),
        }
    }

    fn lock(&self) -> MutexGuard<'_, Queued> {
        self.queued.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn push(&self, frame: Frame) -> Pushed {
        let mut q = self.lock();
        if q.closed {
            return Pushed::Overflow;
        }
        let mut outcome = Pushed::Queued;
        if q.frames.len() >= self.capacity {
            match q.frames.iter().position(|f| f.data) {
                Some(oldest) => {
                    q.frames.remove(oldest);
                    outcome = Pushed::DroppedOne;
                }
                None if frame.data => return Pushed::DroppedOne,
                None if q.frames.len() >= 2 * self.capacity => return Pushed::Overflow,
                None => {}
            }
        }
        q.frames.push_back(frame);
        drop(q);
        self.ready.notify_one();
        outcome
    }

    /// The next frame, waiting for one; `None` once closed and empty.
    fn pop(&self) -> Option<Frame> {
        let mut q = self.lock();
        loop {
            if let Some(f) = q.frames.pop_front() {
                return Some(f);
            }
            if q.closed {
                return None;
            }
            q = self.ready.wait(q).unwrap_or_else(|p| p.into_inner());
        }
    }

    /// No more frames will come; the writer ends once the queue is empty (or at once when
    /// `discard`).
    fn close(&self, discard: bool) {
        let mut q = self.lock();
        q.closed = true;
        if discard {
            q.frames.clear();
        }
        drop(q);
        self.ready.notify_all();
    }
}

/// The length of the whole WebSocket frame at the start of `buf`, once it is all there.
fn frame_len(buf: &[u8]) -> Option<usize> {
    let b1 = *buf.get(1)?;
    let (mut header, len) = match b1 & 0x7f {
        126 => (
            4,
            u64::from(u16::from_be_bytes([*buf.get(2)?, *buf.get(3)?])),
        ),
        127 => {
            let bytes: [u8; 8] = buf.get(2..10)?.try_into().ok()?;
            (10, u64::from_be_bytes(bytes))
        }
        n => (2, u64::from(n)),
    };
    if b1 & 0x80 != 0 {
        header += 4;
    }
    let total = usize::try_from(len).ok()?.checked_add(header)?;
    (buf.len() >= total).then_some(total)
}

/// A whole binary frame (FIN set, opcode 2): a data frame, which may be dropped.
fn is_data(frame: &[u8]) -> bool {
    frame
        .first()
        .is_some_and(|b0| b0 & 0x80 != 0 && b0 & 0x0f == 0x2)
}

/// The end of the HTTP head (the upgrade response) in `buf`, if it is all there.
fn head_len(buf: &[u8]) -> Option<usize> {
    buf.windows(4).position(|w| w == b"\r\n\r\n").map(|i| i + 4)
}

/// Every client so far, with a handle on its socket (to disconnect it at the stop).
type Clients = Arc<Mutex<Vec<(Arc<ClientStats>, TcpStream)>>>;

/// The relay (see the module docs): listening, with its clients.
pub struct Relay {
    addr: SocketAddr,
    stopping: Arc<AtomicBool>,
    clients: Clients,
    accept: Option<JoinHandle<()>>,
}

impl Relay {
    /// Listens on `bind` and relays each client to the SDK's server at `upstream`, with a queue
    /// of `capacity` frames per client; `on_client` is told of each client that connects.
    pub fn start(
        bind: SocketAddr,
        upstream: SocketAddr,
        capacity: usize,
        on_client: impl Fn(SocketAddr) + Send + 'static,
    ) -> std::io::Result<Relay> {
        let listener = TcpListener::bind(bind)?;
        let addr = listener.local_addr()?;
        let stopping = Arc::new(AtomicBool::new(false));
        let clients: Clients = Arc::default();
        let accept = {
            let (stopping, clients) = (stopping.clone(), clients.clone());
            std::thread::Builder::new()
                .name("view-accept".into())
                .spawn(move || {
                    for conn in listener.incoming() {
                        if stopping.load(Ordering::SeqCst) {
                            break;
                        }
                        let Ok(client) = conn else { continue };
                        let Ok(peer) = client.peer_addr() else {
                            continue;
                        };
                        let stats = Arc::new(ClientStats {
                            addr: peer,
                            sent: AtomicU64::new(0),
                            dropped: AtomicU64::new(0),
                            connected: AtomicBool::new(true),
                        });
                        if let Ok(handle) = client.try_clone() {
                            if let Ok(mut list) = clients.lock() {
                                list.push((stats.clone(), handle));
                            }
                        }
                        on_client(peer);
                        let _ = std::thread::Builder::new()
                            .name("view-client".into())
                            .spawn(move || serve(client, upstream, capacity, stats));
                    }
                })?
        };
        Ok(Relay {
            addr,
            stopping,
            clients,
            accept: Some(accept),
        })
    }

    /// The address the relay listens on (the port, when 0 was asked for).
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Every client so far, in order of arrival.
    pub fn clients(&self) -> Vec<ClientReport> {
        self.clients
            .lock()
            .map(|list| list.iter().map(|(s, _)| s.report()).collect())
            .unwrap_or_default()
    }

    /// Stops listening, gives the clients up to `grace` to take what their queues hold (after
    /// the SDK's server closed), then disconnects them; returns every client's counts.
    pub fn stop(mut self, grace: Duration) -> Vec<ClientReport> {
        self.stopping.store(true, Ordering::SeqCst);
        // Wake the blocking accept with one connection of our own.
        let _ = TcpStream::connect(self.addr);
        if let Some(accept) = self.accept.take() {
            let _ = accept.join();
        }
        // Shutdown only: no event says when the last client's writer ended, so look every
        // 10 ms, bounded by `grace`.
        let end = Instant::now() + grace;
        while Instant::now() < end && self.clients().iter().any(|c| c.connected) {
            std::thread::sleep(Duration::from_millis(10));
        }
        if let Ok(list) = self.clients.lock() {
            for (_, stream) in list.iter() {
                let _ = stream.shutdown(Shutdown::Both);
            }
        }
        self.clients()
    }
}

/// The kernel send buffer of a client's socket: small, so that what a stalled client cannot
/// take piles up (and is dropped, counted) in its queue within a second or so, instead of
/// megabytes of kernel buffer delaying the view by as much; ample for a viewer's rate over
/// Wi-Fi (Linux doubles the value for its own bookkeeping).
const CLIENT_SEND_BUFFER: libc::c_int = 64 * 1024;

/// Sets the socket's kernel send buffer (best effort: a refusal leaves the OS default).
fn set_send_buffer(stream: &TcpStream, bytes: libc::c_int) {
    use std::os::fd::AsRawFd;
    // SAFETY: setsockopt(2) on a descriptor `stream` owns and keeps open, reading an int that
    // lives for the call.
    unsafe {
        libc::setsockopt(
            stream.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_SNDBUF,
            (&bytes as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        );
    }
}

/// One client: connect it to the SDK, relay both ways, the SDK's frames through its queue.
fn serve(client: TcpStream, upstream: SocketAddr, capacity: usize, stats: Arc<ClientStats>) {
    let _ = client.set_nodelay(true);
    set_send_buffer(&client, CLIENT_SEND_BUFFER);
    let Ok(sdk) = TcpStream::connect(upstream) else {
        let _ = client.shutdown(Shutdown::Both);
        stats.connected.store(false, Ordering::Relaxed);
        return;
    };
    let _ = sdk.set_nodelay(true);
    let queue = Arc::new(FrameQueue::new(capacity));
    let (Ok(mut from_client), Ok(mut to_sdk), Ok(mut from_sdk)) =
        (client.try_clone(), sdk.try_clone(), sdk.try_clone())
    else {
        let _ = client.shutdown(Shutdown::Both);
        let _ = sdk.shutdown(Shutdown::Both);
        stats.connected.store(false, Ordering::Relaxed);
        return;
    };
    // Client -> SDK, unchanged; the client leaving closes the SDK's side.
    let upward = std::thread::Builder::new()
        .name("view-up".into())
        .spawn(move || {
            let _ = std::io::copy(&mut from_client, &mut to_sdk);
            let _ = to_sdk.shutdown(Shutdown::Both);
        });
    // SDK -> queue: the HTTP head, then whole frames.
    let downward = {
        let (queue, stats) = (queue.clone(), stats.clone());
        std::thread::Builder::new()
            .name("view-down".into())
            .spawn(move || {
                read_frames(&mut from_sdk, &queue, &stats.dropped);
                queue.close(false);
            })
    };
    // Queue -> client: the only place that waits on the client.
    let mut to_client = client;
    while let Some(frame) = queue.pop() {
        if to_client.write_all(&frame.bytes).is_err() {
            break;
        }
        if frame.data {
            stats.sent.fetch_add(1, Ordering::Relaxed);
        }
    }
    queue.close(true);
    let _ = to_client.shutdown(Shutdown::Both);
    let _ = sdk.shutdown(Shutdown::Both);
    if let Ok(h) = downward {
        let _ = h.join();
    }
    if let Ok(h) = upward {
        let _ = h.join();
    }
    stats.connected.store(false, Ordering::Relaxed);
}

/// Reads the SDK's side into the queue until it closes (or the client must go).
fn read_frames(from_sdk: &mut TcpStream, queue: &FrameQueue, dropped: &AtomicU64) {
    let mut buf: Vec<u8> = Vec::with_capacity(64 * 1024);
    let mut chunk = vec![0u8; 64 * 1024];
    let mut in_head = true;
    loop {
        let n = match from_sdk.read(&mut chunk) {
            Ok(0) | Err(_) => return,
            Ok(n) => n,
        };
        buf.extend_from_slice(&chunk[..n]);
        let mut start = 0;
        loop {
            let rest = &buf[start..];
            let (len, data) = if in_head {
                match head_len(rest) {
                    Some(len) => (len, false),
                    None => break,
                }
            } else {
                match frame_len(rest) {
                    Some(len) => (len, is_data(&rest[..len])),
                    None => break,
                }
            };
            in_head = false;
            let frame = Frame {
                data,
                bytes: rest[..len].to_vec(),
            };
            start += len;
            match queue.push(frame) {
                Pushed::Queued => {}
                Pushed::DroppedOne => {
                    dropped.fetch_add(1, Ordering::Relaxed);
                }
                Pushed::Overflow => {
                    let _ = from_sdk.shutdown(Shutdown::Both);
                    return;
                }
            }
        }
        buf.drain(..start);
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).
mod tests {
    use super::*;

    fn data(n: u8) -> Frame {
        Frame {
            data: true,
            bytes: vec![0x82, 1, n],
        }
    }

    fn control() -> Frame {
        Frame {
            data: false,
            bytes: vec![0x81, 1, b'x'],
        }
    }

    #[test]
    fn a_full_queue_drops_the_oldest_data_frame_and_keeps_control_frames() {
        let q = FrameQueue::new(2);
        assert_eq!(q.push(control()), Pushed::Queued);
        assert_eq!(q.push(data(1)), Pushed::Queued);
        assert_eq!(q.push(data(2)), Pushed::DroppedOne);
        let first = q.pop().unwrap();
        assert!(!first.data);
        assert_eq!(q.pop().unwrap().bytes[2], 2);
        // Full of control frames: a data frame is dropped, control frames pile up to twice the
        // bound, then the client must go.
        for _ in 0..2 {
            assert_eq!(q.push(control()), Pushed::Queued);
        }
        assert_eq!(q.push(data(3)), Pushed::DroppedOne);
        assert_eq!(q.push(control()), Pushed::Queued);
        assert_eq!(q.push(control()), Pushed::Queued);
        assert_eq!(q.push(control()), Pushed::Overflow);
    }

    #[test]
    fn frame_lengths_come_from_the_header() {
        assert_eq!(frame_len(&[0x82]), None);
        assert_eq!(frame_len(&[0x82, 2, 0]), None);
        assert_eq!(frame_len(&[0x82, 2, 0, 0, 9]), Some(4));
        let mut long = vec![0x82, 126, 1, 0];
        long.resize(4 + 256, 0);
        assert_eq!(frame_len(&long), Some(260));
        let mut huge = vec![0x82, 127, 0, 0, 0, 0, 0, 1, 0, 0];
        assert_eq!(frame_len(&huge), None);
        huge.resize(10 + 65536, 0);
        assert_eq!(frame_len(&huge), Some(10 + 65536));
        // A masked frame (from a client) has 4 more header bytes.
        assert_eq!(frame_len(&[0x82, 0x81, 1, 2, 3, 4, 0]), Some(7));
        assert!(is_data(&[0x82, 0]));
        assert!(!is_data(&[0x81, 0]));
        assert!(!is_data(&[0x02, 0]), "a fragment is not dropped alone");
        assert_eq!(head_len(b"HTTP/1.1 101\r\nA: b\r\n\r\n\x82"), Some(22));
    }
}
