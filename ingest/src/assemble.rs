//! From datagrams to [`MocapFrame`]s: source filter, frame-number order, bodies by name, counters.
//!
//! [`Ingest::handle`] is the whole per-datagram path of `onav-ingest` short of the socket and the
//! bus, so it is tested without either:
//!
//! 1. a datagram from an address other than the configured `source` is dropped
//!    (`rejected_source`);
//! 2. one longer than `buffer_size` is malformed (the socket reads `buffer_size + 1` bytes so an
//!    oversize datagram cannot pass as a valid truncated one);
//! 3. [`vicon::parse`] errors are malformed;
//! 4. [`FrameOrder`]: a frame number equal to the last accepted is `repeated`, one behind it
//!    (by at most [`REORDER_WINDOW`]) is `reordered`, both dropped; a forward step of more than
//!    one counts a gap and the missed frames. Numbers are compared modulo 2^32, so the step
//!    from `u32::MAX` to 0 is the next frame, not a reorder. A backward jump larger than the
//!    window is Tracker restarting its counter: accepted, counted in `source_restarts`;
//! 5. [`Assembler`]: configured body `i` (the `bodies` list of the config) is `bodies[i]` of the
//!    frame with id `i`, every frame, whether seen or not: seen, it is [`Body::TRACKED`] with the
//!    new pose; absent, it is [`Body::OCCLUDED`] with its last pose (zero position and identity
//!    orientation if never seen). Objects not in the list are ignored, or with
//!    `pass_unconfigured` appended after the configured bodies with a stable id given at first
//!    sight (ids `bodies.len()..32`; once those run out, further new names are ignored and
//!    counted);
//! 6. one bad body does not drop the frame: an object whose pose is unusable (a NaN or
//!    infinite number, a translation beyond `position_limit_m` or an angle beyond 2 pi, see
//!    [`vicon::PoseFault`]) is flagged not tracked (flags 0: neither tracked nor occluded) at
//!    its last good pose (zero position, identity orientation if none), counted per body
//!    ([`Ingest::bad_poses_by_body`]; `bad_poses` in all), and the rest of the datagram is
//!    used.
//!
//! Stamps: `receive_time_ns` is CLOCK_MONOTONIC at the socket read (taken by the caller);
//! `publish_time_ns` and `seq` are set by the bus publisher; the Vicon stream carries no source
//! time, so `source_time_ns` is 0.
//!
//! ```
//! use onav_ingest::{assemble::{Handled, Ingest}, config::IngestConfig};
//! use onav_wire::vicon;
//! let mut ingest = Ingest::new(&IngestConfig::with_bodies(&["jackal", "human1"]));
//! let jackal = vicon::ViconObject::new("jackal", [1000.0, 2000.0, 0.0], [0.0, 0.0, 0.0]).unwrap();
//! let mut buf = [0u8; 1024];
//! let len = vicon::encode(1, &[jackal], 1024, &mut buf).unwrap();
//! let mut frame = onav_bus::MocapFrame::EMPTY;
//! let from = "10.0.0.5:49152".parse().unwrap();
//! assert_eq!(ingest.handle(&buf[..len], from, 123, &mut frame), Handled::Publish);
//! assert_eq!(frame.bodies()[0].pos, [1.0, 2.0, 0.0]);
//! assert!(frame.bodies()[0].is_tracked());
//! assert_eq!(frame.bodies()[1].flags, onav_bus::Body::OCCLUDED);
//! ```

use std::fmt;
use std::net::{IpAddr, SocketAddr};

use onav_bus::{Body, MocapFrame, MAX_BODIES};

use crate::config::IngestConfig;
use onav_wire::vicon::{self, PoseFault, ViconDatagram, ViconError, ViconObject, NAME_LEN};

/// A backward step in frame numbers up to this many frames is a late (reordered) datagram;
/// a larger one is the source restarting its counter.
pub const REORDER_WINDOW: u32 = 100;

/// The counters of one ingest run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct IngestStats {
    /// Datagrams read from the socket.
    pub datagrams: u64,
    /// Frames sent on the bus.
    pub frames_published: u64,
    /// Datagrams dropped as malformed (parse errors and oversize).
    pub malformed: u64,
    /// Datagrams dropped because their frame number repeated the last one.
    pub repeated: u64,
    /// Datagrams dropped because their frame number was behind the last one.
    pub reordered: u64,
    /// Forward steps of more than one frame.
    pub gaps: u64,
    /// Frame numbers skipped over by those gaps.
    pub missed_frames: u64,
    /// Large backward jumps taken as the source restarting its counter.
    pub source_restarts: u64,
    /// Datagrams dropped because they came from an address other than the configured source.
    pub rejected_source: u64,
    /// Objects not in the configured bodies that were not published.
    pub unconfigured_ignored: u64,
    /// Bodies whose pose was unusable (flagged not tracked; the rest of the frame kept).
    pub bad_poses: u64,
    /// Publishes the bus refused.
    pub publish_errors: u64,
    /// Socket reads that failed (other than timeouts).
    pub receive_errors: u64,
    /// Datagrams the kernel dropped before ingest could read them (the socket's receive buffer
    /// full): the kernel's count, read at the end (`crate::socket::socket_drops`).
    pub socket_drops: u64,
}

impl IngestStats {
    /// Datagrams dropped for any reason.
    pub fn dropped(&self) -> u64 {
        self.malformed + self.repeated + self.reordered + self.rejected_source
    }
}

impl fmt::Display for IngestStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "datagrams={} frames_published={} malformed={} repeated={} reordered={} gaps={} \
             missed_frames={} source_restarts={} rejected_source={} unconfigured_ignored={} \
             bad_poses={} publish_errors={} receive_errors={} socket_drops={}",
            self.datagrams,
            self.frames_published,
            self.malformed,
            self.repeated,
            self.reordered,
            self.gaps,
            self.missed_frames,
            self.source_restarts,
            self.rejected_source,
            self.unconfigured_ignored,
            self.bad_poses,
            self.publish_errors,
            self.receive_errors,
            self.socket_drops
        )
    }
}

/// Where a frame number stands against the last accepted one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Order {
    /// The first frame seen.
    First,
    /// The next frame (last + 1, modulo 2^32).
    Next,
    /// Ahead by more than one: this many frames were missed.
    Gap(u32),
    /// The same number as the last accepted frame.
    Repeated,
    /// Behind the last accepted frame by at most [`REORDER_WINDOW`].
    Reordered,
    /// Far behind: the source restarted its counter.
    Restarted,
}

impl Order {
    /// The frame is used (not dropped).
    pub fn accepted(self) -> bool {
        !matches!(self, Order::Repeated | Order::Reordered)
    }
}

/// Checks frame numbers for repeats, reorders and gaps, modulo 2^32.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FrameOrder {
    last: Option<u32>,
}

impl FrameOrder {
    /// No frame seen yet.
    pub fn new() -> FrameOrder {
        FrameOrder { last: None }
    }

    /// The last accepted frame number.
    pub fn last(&self) -> Option<u32> {
        self.last
    }

    /// Classifies `frame_number`; an accepted one becomes the last.
    pub fn check(&mut self, frame_number: u32) -> Order {
        let order = match self.last {
            None => Order::First,
            Some(last) => {
                let ahead = frame_number.wrapping_sub(last);
                let behind = last.wrapping_sub(frame_number);
                if ahead == 0 {
                    Order::Repeated
                } else if ahead == 1 {
                    Order::Next
                } else if behind <= REORDER_WINDOW {
                    Order::Reordered
                } else if ahead < 1 << 31 {
                    Order::Gap(ahead - 1)
                } else {
                    Order::Restarted
                }
            }
        };
        if order.accepted() {
            self.last = Some(frame_number);
        }
        order
    }
}

/// Builds frames from parsed datagrams: configured bodies by name, occlusion, pass-through,
/// bad poses.
#[derive(Clone, Debug)]
pub struct Assembler {
    /// The last state of each configured body (id = index), name set.
    configured: [Body; MAX_BODIES],
    /// How many bodies are configured.
    configured_count: usize,
    /// Publish objects that are not configured.
    pass_unconfigured: bool,
    /// Names of passed-through objects, id = `configured_count + index`.
    extra_names: [[u8; NAME_LEN]; MAX_BODIES],
    /// How many passed-through names have an id.
    extra_count: usize,
    /// Largest |translation| component of a usable pose, mm.
    limit_mm: f64,
    /// Unusable poses per body id.
    bad_poses: [u64; MAX_BODIES],
    /// Each body id's fault in the last datagram, if it had one.
    faults: [Option<PoseFault>; MAX_BODIES],
    /// Configured bodies (bit = id) present in the last datagram, good pose or bad.
    seen: u64,
}

/// Why `object`'s pose cannot be used, if it cannot: the parser's fault, or a translation
/// beyond `limit_mm`.
fn fault_of(object: &ViconObject, limit_mm: f64) -> Option<PoseFault> {
    object.fault().or_else(|| {
        let fields = ["trans_x", "trans_y", "trans_z"];
        object
            .translation_mm
            .iter()
            .zip(fields)
            .find(|(v, _)| v.abs() > limit_mm)
            .map(|(&value, field)| PoseFault::OutOfRange { field, value })
    })
}

fn same_name(a: &[u8], b: &str) -> bool {
    let end = a.iter().position(|&c| c == 0).unwrap_or(a.len());
    &a[..end] == b.as_bytes()
}

impl Assembler {
    /// An assembler for these body names (a validated config's; names past 32 are ignored),
    /// poses within 1 km ([`Assembler::with_position_limit`] sets another bound).
    pub fn new<S: AsRef<str>>(bodies: &[S], pass_unconfigured: bool) -> Assembler {
        let mut configured = [Body::EMPTY; MAX_BODIES];
        let configured_count = bodies.len().min(MAX_BODIES);
        for (i, (body, name)) in configured.iter_mut().zip(bodies).enumerate() {
            body.id = i as u32;
            body.flags = Body::OCCLUDED;
            body.set_name(name.as_ref());
        }
        Assembler {
            configured,
            configured_count,
            pass_unconfigured,
            extra_names: [[0; NAME_LEN]; MAX_BODIES],
            extra_count: 0,
            limit_mm: vicon::MAX_TRANSLATION_MM,
            bad_poses: [0; MAX_BODIES],
            faults: [None; MAX_BODIES],
            seen: 0,
        }
    }

    /// Poses with a coordinate beyond `limit_m` (at most 1 km) are unusable.
    pub fn with_position_limit(mut self, limit_m: f64) -> Assembler {
        self.limit_mm = (limit_m * 1000.0).min(vicon::MAX_TRANSLATION_MM);
        self
    }

    /// The name of body `id` (configured or passed through), if it has one.
    fn name_of(&self, id: usize) -> Option<&str> {
        if id < self.configured_count {
            return Some(self.configured[id].name());
        }
        let raw = self
            .extra_names
            .get(id.checked_sub(self.configured_count)?)?;
        let end = raw.iter().position(|&c| c == 0).unwrap_or(raw.len());
        core::str::from_utf8(&raw[..end]).ok()
    }

    /// Unusable poses so far per body: every configured body (id order), then the passed-through
    /// ones that had one.
    pub fn bad_poses_by_body(&self) -> impl Iterator<Item = (&str, u64)> + '_ {
        (0..self.configured_count + self.extra_count)
            .filter(|&id| id < self.configured_count || self.bad_poses[id] > 0)
            .filter_map(|id| Some((self.name_of(id)?, self.bad_poses[id])))
    }

    /// The bodies (id, name) whose pose in the last datagram was unusable, and why.
    pub fn faults(&self) -> impl Iterator<Item = (usize, &str, PoseFault)> + '_ {
        self.faults
            .iter()
            .enumerate()
            .filter_map(|(id, f)| Some((id, self.name_of(id)?, (*f)?)))
    }

    /// Which configured bodies (bit = id) were in the last datagram, good pose or bad.
    pub fn seen(&self) -> u64 {
        self.seen
    }

    /// The configured bodies' last state (id order).
    pub fn bodies(&self) -> &[Body] {
        &self.configured[..self.configured_count]
    }

    /// Fills `frame` from `datagram`: every configured body, then the passed-through ones.
    /// Returns how many unconfigured objects were left out (bad poses are counted in
    /// [`Assembler::bad_poses_by_body`]).
    pub fn assemble(
        &mut self,
        datagram: &ViconDatagram,
        receive_time_ns: u64,
        frame: &mut MocapFrame,
    ) -> u64 {
        frame.clear();
        frame.frame_number = u64::from(datagram.frame_number);
        frame.source_time_ns = 0;
        frame.receive_time_ns = receive_time_ns;
        frame.publish_time_ns = 0;
        self.faults = [None; MAX_BODIES];
        self.seen = 0;
        for (id, body) in self.configured[..self.configured_count]
            .iter_mut()
            .enumerate()
        {
            match datagram.object_by_name(body.name()) {
                Some(object) => {
                    self.seen |= 1 << id;
                    match fault_of(object, self.limit_mm) {
                        None => {
                            body.pos = object.position_m();
                            body.quat = object.quaternion_wxyz();
                            body.flags = Body::TRACKED;
                        }
                        Some(fault) => {
                            // Not tracked, last good pose kept: the rest of the frame is used.
                            body.flags = 0;
                            self.faults[id] = Some(fault);
                            self.bad_poses[id] += 1;
                        }
                    }
                }
                None => body.flags = Body::OCCLUDED,
            }
            frame.push(*body);
        }
        let mut ignored = 0;
        for object in datagram.objects() {
            let name = object.name();
            if self.bodies().iter().any(|b| b.name() == name) {
                continue;
            }
            if !self.pass_unconfigured {
                ignored += 1;
                continue;
            }
            let Some(id) = self.extra_id(name) else {
                ignored += 1;
                continue;
            };
            let body = match fault_of(object, self.limit_mm) {
                None => Body::tracked(id, name, object.position_m(), object.quaternion_wxyz()),
                Some(fault) => {
                    self.faults[id as usize] = Some(fault);
                    self.bad_poses[id as usize] += 1;
                    let mut body = Body { id, ..Body::EMPTY };
                    body.set_name(name);
                    body
                }
            };
            if !frame.push(body) {
                ignored += 1;
            }
        }
        ignored
    }

    /// The stable id of a passed-through object, given at first sight while ids remain.
    fn extra_id(&mut self, name: &str) -> Option<u32> {
        let known = self.extra_names[..self.extra_count]
            .iter()
            .position(|n| same_name(n, name));
        let index = match known {
            Some(index) => index,
            None if self.configured_count + self.extra_count < MAX_BODIES => {
                let slot = &mut self.extra_names[self.extra_count];
                *slot = [0; NAME_LEN];
                // Parsed names are at most NAME_LEN bytes.
                let len = name.len().min(NAME_LEN);
                slot[..len].copy_from_slice(&name.as_bytes()[..len]);
                self.extra_count += 1;
                self.extra_count - 1
            }
            None => return None,
        };
        Some((self.configured_count + index) as u32)
    }
}

/// What [`Ingest::handle`] did with one datagram.
#[derive(Clone, Debug, PartialEq)]
pub enum Handled {
    /// `frame` holds a new frame to publish.
    Publish,
    /// From an address other than the configured source; dropped.
    RejectedSource(IpAddr),
    /// Longer than the configured buffer size; dropped.
    Oversize(usize),
    /// Malformed; dropped.
    Malformed(ViconError),
    /// Frame number repeated; dropped.
    Repeated(u32),
    /// Frame number behind the last; dropped.
    Reordered(u32),
}

/// The per-datagram pipeline of `onav-ingest`, without socket or bus (see the module doc).
#[derive(Clone, Debug)]
pub struct Ingest {
    source: Option<IpAddr>,
    buffer_size: usize,
    datagram: ViconDatagram,
    order: FrameOrder,
    assembler: Assembler,
    stats: IngestStats,
}

impl Ingest {
    /// A pipeline for a (validated) config.
    pub fn new(config: &IngestConfig) -> Ingest {
        Ingest {
            source: config.source,
            buffer_size: config.buffer_size,
            datagram: ViconDatagram::new(),
            order: FrameOrder::new(),
            assembler: Assembler::new(&config.bodies, config.pass_unconfigured)
                .with_position_limit(config.position_limit_m),
            stats: IngestStats::default(),
        }
    }

    /// Bytes the socket read must offer: one more than the buffer size, to see oversize datagrams.
    pub fn receive_len(&self) -> usize {
        self.buffer_size + 1
    }

    /// Handles one datagram as read from the socket at `receive_time_ns` (CLOCK_MONOTONIC);
    /// on [`Handled::Publish`] `frame` holds the frame (seq and publish stamp still to set).
    pub fn handle(
        &mut self,
        bytes: &[u8],
        from: SocketAddr,
        receive_time_ns: u64,
        frame: &mut MocapFrame,
    ) -> Handled {
        self.stats.datagrams += 1;
        if let Some(source) = self.source {
            if !same_ip(source, from.ip()) {
                self.stats.rejected_source += 1;
                return Handled::RejectedSource(from.ip());
            }
        }
        if bytes.len() > self.buffer_size {
            self.stats.malformed += 1;
            return Handled::Oversize(bytes.len());
        }
        if let Err(e) = vicon::parse(bytes, &mut self.datagram) {
            self.stats.malformed += 1;
            return Handled::Malformed(e);
        }
        let frame_number = self.datagram.frame_number;
        match self.order.check(frame_number) {
            Order::Repeated => {
                self.stats.repeated += 1;
                return Handled::Repeated(frame_number);
            }
            Order::Reordered => {
                self.stats.reordered += 1;
                return Handled::Reordered(frame_number);
            }
            Order::Gap(missed) => {
                self.stats.gaps += 1;
                self.stats.missed_frames += u64::from(missed);
            }
            Order::Restarted => self.stats.source_restarts += 1,
            Order::First | Order::Next => {}
        }
        self.stats.unconfigured_ignored +=
            self.assembler
                .assemble(&self.datagram, receive_time_ns, frame);
        self.stats.bad_poses += self.assembler.faults().count() as u64;
        Handled::Publish
    }

    /// Counts a frame the bus took.
    pub fn note_published(&mut self) {
        self.stats.frames_published += 1;
    }

    /// Counts a frame the bus refused.
    pub fn note_publish_error(&mut self) {
        self.stats.publish_errors += 1;
    }

    /// Records the kernel's count of datagrams dropped on the socket.
    pub fn note_socket_drops(&mut self, drops: u64) {
        self.stats.socket_drops = drops;
    }

    /// Counts a failed socket read.
    pub fn note_receive_error(&mut self) {
        self.stats.receive_errors += 1;
    }

    /// The counters so far.
    pub fn stats(&self) -> &IngestStats {
        &self.stats
    }

    /// The configured bodies' last state.
    pub fn bodies(&self) -> &[Body] {
        self.assembler.bodies()
    }

    /// Unusable poses so far per body (every configured body, then passed-through ones that
    /// had one).
    pub fn bad_poses_by_body(&self) -> impl Iterator<Item = (&str, u64)> + '_ {
        self.assembler.bad_poses_by_body()
    }

    /// The bodies (id, name) whose pose in the last published frame was unusable, and why.
    pub fn faults(&self) -> impl Iterator<Item = (usize, &str, PoseFault)> + '_ {
        self.assembler.faults()
    }

    /// Which configured bodies (bit = id) were in the last published frame's datagram.
    pub fn seen(&self) -> u64 {
        self.assembler.seen()
    }

    /// The last datagram parsed (the names Tracker sends, for a warning about a body it does
    /// not).
    pub fn last_datagram(&self) -> &ViconDatagram {
        &self.datagram
    }
}

/// Equal addresses, an IPv4 address also matching its IPv4-mapped IPv6 form.
fn same_ip(a: IpAddr, b: IpAddr) -> bool {
    a.to_canonical() == b.to_canonical()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).
mod tests {
    use super::*;
    use onav_wire::vicon::{encode, ViconObject};

    fn object(name: &str, pos_mm: [f64; 3], yaw: f64) -> ViconObject {
        ViconObject::new(name, pos_mm, [0.0, 0.0, yaw]).unwrap()
    }

    fn datagram(frame_number: u32, objects: &[ViconObject]) -> Vec<u8> {
        let mut buf = vec![0u8; 1024];
        let len = encode(frame_number, objects, 1024, &mut buf).unwrap();
        buf.truncate(len);
        buf
    }

    fn from() -> SocketAddr {
        "127.0.0.1:40000".parse().unwrap()
    }

    #[test]
    fn frame_order_drops_repeats_and_reorders_and_counts_gaps() {
        let mut order = FrameOrder::new();
        assert_eq!(order.check(10), Order::First);
        assert_eq!(order.check(11), Order::Next);
        assert_eq!(order.check(11), Order::Repeated);
        assert_eq!(order.check(9), Order::Reordered);
        assert_eq!(order.last(), Some(11));
        assert_eq!(order.check(15), Order::Gap(3));
        assert_eq!(order.check(16), Order::Next);
    }

    #[test]
    fn frame_numbers_wrap_around_2_pow_32() {
        let mut order = FrameOrder::new();
        order.check(u32::MAX - 1);
        assert_eq!(order.check(u32::MAX), Order::Next);
        assert_eq!(order.check(0), Order::Next);
        assert_eq!(order.check(u32::MAX), Order::Reordered);
        assert_eq!(order.check(3), Order::Gap(2));
        let mut order = FrameOrder::new();
        order.check(u32::MAX - 2);
        assert_eq!(order.check(2), Order::Gap(4));
    }

    #[test]
    fn a_source_restart_is_accepted_not_dropped_forever() {
        let mut order = FrameOrder::new();
        order.check(1_000_000);
        assert_eq!(order.check(1_000_000 - REORDER_WINDOW), Order::Reordered);
        assert_eq!(order.check(1), Order::Restarted);
        assert_eq!(order.check(2), Order::Next);
    }

    #[test]
    fn configured_bodies_keep_their_ids_and_an_absent_one_keeps_its_last_pose_occluded() {
        let mut ingest = Ingest::new(&IngestConfig::with_bodies(&["jackal", "human1"]));
        let mut frame = MocapFrame::EMPTY;
        // human1 first on the wire: ids still follow the config.
        let d = datagram(
            1,
            &[
                object("human1", [3000.0, 0.0, 0.0], 0.0),
                object("jackal", [500.0, 250.0, 0.0], 0.0),
            ],
        );
        assert_eq!(
            ingest.handle(&d, from(), 1000, &mut frame),
            Handled::Publish
        );
        assert_eq!(frame.frame_number, 1);
        assert_eq!(frame.receive_time_ns, 1000);
        let names: Vec<_> = frame.bodies().iter().map(|b| (b.id, b.name())).collect();
        assert_eq!(names, [(0, "jackal"), (1, "human1")]);
        assert_eq!(frame.bodies()[0].pos, [0.5, 0.25, 0.0]);
        assert!(frame.bodies().iter().all(Body::is_tracked));

        let d = datagram(2, &[object("jackal", [600.0, 250.0, 0.0], 0.0)]);
        assert_eq!(
            ingest.handle(&d, from(), 2000, &mut frame),
            Handled::Publish
        );
        assert_eq!(frame.bodies().len(), 2, "never removed");
        let human = frame.bodies()[1];
        assert_eq!(human.flags, Body::OCCLUDED);
        assert!(!human.is_tracked());
        assert_eq!(human.pos, [3.0, 0.0, 0.0], "last pose kept");
        assert_eq!(frame.bodies()[0].pos, [0.6, 0.25, 0.0]);
    }

    #[test]
    fn a_body_never_seen_is_occluded_at_the_origin() {
        let mut ingest = Ingest::new(&IngestConfig::with_bodies(&["jackal", "human1"]));
        let mut frame = MocapFrame::EMPTY;
        assert_eq!(
            ingest.handle(&datagram(1, &[]), from(), 5, &mut frame),
            Handled::Publish
        );
        for body in frame.bodies() {
            assert_eq!(body.flags, Body::OCCLUDED);
            assert_eq!(body.pos, [0.0; 3]);
            assert_eq!(body.quat, [1.0, 0.0, 0.0, 0.0]);
        }
    }

    #[test]
    fn unconfigured_objects_are_ignored_or_passed_through_with_stable_ids() {
        let objects = [
            object("wand", [1.0, 0.0, 0.0], 0.0),
            object("jackal", [0.0; 3], 0.0),
            object("chair", [2.0, 0.0, 0.0], 0.0),
        ];
        let mut ingest = Ingest::new(&IngestConfig::with_bodies(&["jackal"]));
        let mut frame = MocapFrame::EMPTY;
        ingest.handle(&datagram(1, &objects), from(), 0, &mut frame);
        assert_eq!(frame.bodies().len(), 1);
        assert_eq!(ingest.stats().unconfigured_ignored, 2);

        let mut config = IngestConfig::with_bodies(&["jackal"]);
        config.pass_unconfigured = true;
        let mut ingest = Ingest::new(&config);
        ingest.handle(&datagram(1, &objects), from(), 0, &mut frame);
        let ids: Vec<_> = frame.bodies().iter().map(|b| (b.id, b.name())).collect();
        assert_eq!(ids, [(0, "jackal"), (1, "wand"), (2, "chair")]);
        // Order on the wire changes, ids do not.
        ingest.handle(
            &datagram(2, &[objects[2], objects[0]]),
            from(),
            0,
            &mut frame,
        );
        let ids: Vec<_> = frame.bodies().iter().map(|b| (b.id, b.name())).collect();
        assert_eq!(ids, [(0, "jackal"), (2, "chair"), (1, "wand")]);
    }

    #[test]
    fn every_kind_of_drop_is_counted_and_publishes_nothing() {
        let mut config = IngestConfig::with_bodies(&["jackal"]);
        config.source = Some("127.0.0.1".parse().unwrap());
        config.buffer_size = 256;
        let mut ingest = Ingest::new(&config);
        let mut frame = MocapFrame::EMPTY;
        let good = |n| {
            let mut buf = vec![0u8; 256];
            encode(n, &[object("jackal", [0.0; 3], 0.0)], 256, &mut buf).unwrap();
            buf
        };
        assert_eq!(
            ingest.handle(&good(10), from(), 0, &mut frame),
            Handled::Publish
        );
        let stranger: SocketAddr = "127.0.0.2:40000".parse().unwrap();
        assert_eq!(
            ingest.handle(&good(11), stranger, 0, &mut frame),
            Handled::RejectedSource(stranger.ip())
        );
        let mapped: SocketAddr = "[::ffff:127.0.0.1]:40000".parse().unwrap();
        assert_eq!(
            ingest.handle(&good(11), mapped, 0, &mut frame),
            Handled::Publish
        );
        assert_eq!(
            ingest.handle(&good(11), from(), 0, &mut frame),
            Handled::Repeated(11)
        );
        assert_eq!(
            ingest.handle(&good(9), from(), 0, &mut frame),
            Handled::Reordered(9)
        );
        assert_eq!(
            ingest.handle(&[0u8; 257], from(), 0, &mut frame),
            Handled::Oversize(257)
        );
        assert!(matches!(
            ingest.handle(&good(12)[..20], from(), 0, &mut frame),
            Handled::Malformed(ViconError::Truncated { .. })
        ));
        assert_eq!(
            ingest.handle(&good(14), from(), 0, &mut frame),
            Handled::Publish
        );
        let s = *ingest.stats();
        assert_eq!(
            (
                s.datagrams,
                s.rejected_source,
                s.repeated,
                s.reordered,
                s.malformed
            ),
            (8, 1, 1, 1, 2)
        );
        assert_eq!((s.gaps, s.missed_frames), (1, 2));
        assert_eq!(s.dropped(), 5);
        assert!(s.to_string().contains("malformed=2"), "{s}");
    }

    #[test]
    fn a_bad_body_is_flagged_and_counted_and_the_rest_of_the_datagram_is_used() {
        let mut config = IngestConfig::with_bodies(&["jackal", "h1", "h2"]);
        config.pass_unconfigured = true;
        config.position_limit_m = 20.0;
        let mut ingest = Ingest::new(&config);
        let mut frame = MocapFrame::EMPTY;
        let good = datagram(
            1,
            &[
                object("jackal", [1000.0, 0.0, 0.0], 0.0),
                object("h1", [3000.0, 0.0, 0.0], 0.0),
                object("h2", [5000.0, 0.0, 0.0], 0.0),
            ],
        );
        assert_eq!(
            ingest.handle(&good, from(), 10, &mut frame),
            Handled::Publish
        );
        // Frame 2: h1 NaN, h2 25 m away (beyond position_limit_m), the jackal moved, a wand
        // (passed through) at 2 km, an angle in degrees on the jackal's neighbour... the jackal
        // itself fine.
        let d = datagram(
            2,
            &[
                object("jackal", [1100.0, 0.0, 0.0], 0.0),
                object("h1", [f64::NAN, 0.0, 0.0], 0.0),
                object("h2", [25_000.0, 0.0, 0.0], 0.0),
                object("wand", [2.0e6, 0.0, 0.0], 0.0),
            ],
        );
        assert_eq!(ingest.handle(&d, from(), 20, &mut frame), Handled::Publish);
        let b = frame.bodies();
        assert!(b[0].is_tracked());
        assert_eq!(b[0].pos, [1.1, 0.0, 0.0]);
        assert_eq!(
            (b[1].name(), b[1].flags, b[1].pos),
            ("h1", 0, [3.0, 0.0, 0.0])
        );
        assert_eq!(
            (b[2].name(), b[2].flags, b[2].pos),
            ("h2", 0, [5.0, 0.0, 0.0])
        );
        assert_eq!((b[3].name(), b[3].flags, b[3].pos), ("wand", 0, [0.0; 3]));
        assert!(b.iter().all(|b| b.pos.iter().all(|v| v.is_finite())));
        let faults: Vec<_> = ingest
            .faults()
            .map(|(id, n, f)| (id, n, f.to_string()))
            .collect();
        assert_eq!(
            faults,
            [
                (1, "h1", "non-finite trans_x".to_owned()),
                (2, "h2", "trans_x = 25000 out of range".to_owned()),
                (3, "wand", "trans_x = 2000000 out of range".to_owned()),
            ]
        );
        assert_eq!(
            ingest.seen(),
            0b111,
            "all three configured bodies were in it"
        );
        // An angle in degrees spoils that body only.
        let d = datagram(
            3,
            &[
                object("jackal", [1200.0, 0.0, 0.0], 90.0),
                object("h1", [3000.0, 0.0, 0.0], 0.0),
            ],
        );
        assert_eq!(ingest.handle(&d, from(), 30, &mut frame), Handled::Publish);
        assert_eq!(frame.bodies()[0].flags, 0);
        assert_eq!(frame.bodies()[0].pos, [1.1, 0.0, 0.0], "last good pose");
        assert!(frame.bodies()[1].is_tracked(), "h1 good again");
        assert_eq!(frame.bodies()[2].flags, Body::OCCLUDED, "h2 absent now");
        assert_eq!(ingest.seen(), 0b011);
        let counts: Vec<_> = ingest.bad_poses_by_body().collect();
        assert_eq!(counts, [("jackal", 1), ("h1", 1), ("h2", 1), ("wand", 1)]);
        let s = *ingest.stats();
        assert_eq!((s.bad_poses, s.malformed, s.frames_published), (4, 0, 0));
        assert!(s.to_string().contains("bad_poses=4"), "{s}");
    }
}
