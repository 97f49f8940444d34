//! The Vicon Tracker UDP object stream, both directions: [`parse`] (ingest) and [`encode`] (the sim's fake Vicon, tests).
//!
//! # Layout (little-endian, packed)
//!
//! ```text
//! offset  size  field
//! 0       4     u32  frame_number
//! 4       1     u8   items            (count of items that follow)
//! then, per item:
//! +0      1     u8   item_id          (0 = object; other ids are skipped by data_size)
//! +1      2     u16  data_size        (72 for an object)
//! +3      24    char name[24]         (NUL padded; exactly 24 bytes means no NUL)
//! +27     8     f64  trans_x          (millimetres)
//! +35     8     f64  trans_y
//! +43     8     f64  trans_z
//! +51     8     f64  rot_x            (radians, Euler XYZ, see below)
//! +59     8     f64  rot_y
//! +67     8     f64  rot_z
//! then zero padding up to the configured buffer size (Tracker's "UDP buffer size").
//! ```
//!
//! # What the parser trusts
//!
//! Nothing: every length comes from the datagram's real size. The item count
//! is checked against the bytes present (a count that claims more items than
//! there are is an error, whether the datagram ends or the "items" would be
//! read out of the padding); an object's `data_size` must be exactly 72; an
//! unknown item is skipped by its `data_size` only if those bytes are present;
//! bytes after the last item are padding and are ignored. Empty, non-UTF-8 or
//! repeated names are errors, so a malformed datagram is dropped whole and
//! counted, never half used. A number that is NaN or infinite, a translation
//! beyond [`MAX_TRANSLATION_MM`] or an angle beyond [`MAX_ANGLE_RAD`] spoils
//! only its own object: the object is kept with a [`PoseFault`]
//! ([`ViconObject::fault`]) and the rest of the datagram is good (ingest flags
//! that body not tracked and counts it, docs/mocap.md).
//! Parsing allocates nothing: the output is a fixed-capacity
//! [`ViconDatagram`] of at most [`MAX_OBJECTS`] objects, reused by the caller.
//!
//! # Rotation convention
//!
//! Vicon's "Euler XYZ" is XYZ *intrinsic*, i.e. ZYX extrinsic (Vicon's
//! Tracker help page "Access Vicon Tracker data from Simulink", as quoted by
//! public Tracker UDP clients; not yet checked against a live Tracker with a
//! tilted object): the sequence x, then the new y', then the new z'':
//!
//! ```text
//! R = Rx(rot_x) * Ry(rot_y) * Rz(rot_z)
//! ```
//!
//! equivalently rotations about the *fixed* axes z, then y, then x. This is
//! **not** nalgebra's `UnitQuaternion::from_euler_angles(roll, pitch, yaw)`,
//! which is `Rz(yaw) * Ry(pitch) * Rx(roll)` (fixed x, then y, then z). The
//! two agree when only one angle is non-zero (a robot on a flat floor has only
//! `rot_z`, its heading), and differ once the body tilts; the conversion is in
//! one place, [`euler_xyz_to_quaternion`], with its inverse
//! [`quaternion_to_euler_xyz`] for the encoder, and a test pins it.
//!
//! ```
//! use onav_wire::vicon::{self, ViconDatagram, ViconObject};
//! let jackal = ViconObject::new("jackal", [1500.0, -250.0, 80.0], [0.0, 0.0, 0.5]).unwrap();
//! let mut buf = [0u8; 1024];
//! let len = vicon::encode(42, &[jackal], 1024, &mut buf).unwrap();
//! assert_eq!(len, 1024);
//! let mut datagram = ViconDatagram::new();
//! vicon::parse(&buf[..len], &mut datagram).unwrap();
//! assert_eq!(datagram.frame_number, 42);
//! assert_eq!(datagram.objects()[0].name(), "jackal");
//! assert_eq!(datagram.objects()[0].position_m(), [1.5, -0.25, 0.08]);
//! ```

use nalgebra::{Rotation3, UnitQuaternion, Vector3};

/// Bytes of the datagram header (`u32 frame_number, u8 items`).
pub const HEADER_LEN: usize = 5;
/// Bytes of an item header (`u8 item_id, u16 data_size`).
pub const ITEM_HEADER_LEN: usize = 3;
/// `item_id` of an object item.
pub const OBJECT_ITEM_ID: u8 = 0;
/// `data_size` of an object item: name, three translations, three rotations.
pub const OBJECT_DATA_SIZE: u16 = 72;
/// Bytes of one object item, header included.
pub const OBJECT_ITEM_LEN: usize = ITEM_HEADER_LEN + OBJECT_DATA_SIZE as usize;
/// Bytes of an object name on the wire (NUL padded).
pub const NAME_LEN: usize = 24;
/// Most objects one parsed datagram holds (one mocap frame's capacity).
pub const MAX_OBJECTS: usize = onav_bus::MAX_BODIES;
/// Tracker's default UDP port.
pub const DEFAULT_PORT: u16 = 51001;
/// The default datagram (buffer) size.
pub const DEFAULT_BUFFER_SIZE: usize = 1024;
/// The largest datagram buffer size (a UDP length field's limit).
pub const MAX_BUFFER_SIZE: usize = 65535;
/// Largest accepted |translation| component, mm (1 km: nothing in a lab is farther; catches garbage).
pub const MAX_TRANSLATION_MM: f64 = 1.0e6;
/// Largest accepted |Euler angle|, radians (2 pi: Tracker reports angles in (-pi, pi]; catches degrees).
pub const MAX_ANGLE_RAD: f64 = std::f64::consts::TAU;

/// Bytes of a datagram carrying `objects` object items, before padding.
pub const fn encoded_len(objects: usize) -> usize {
    HEADER_LEN + objects * OBJECT_ITEM_LEN
}

/// Why a name cannot be an object name.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum NameError {
    /// The name is empty.
    #[error("object name is empty")]
    Empty,
    /// The name has more bytes than the wire's 24.
    #[error("object name {name:?} is {len} bytes, more than the {NAME_LEN} of the Vicon stream")]
    TooLong {
        /// The name.
        name: String,
        /// Its length in bytes.
        len: usize,
    },
    /// The name contains a NUL byte (it would end the name on the wire).
    #[error("object name {0:?} contains a NUL byte")]
    ContainsNul(String),
}

/// Checks that `name` can be sent as a Vicon object name.
pub fn check_name(name: &str) -> Result<(), NameError> {
    if name.is_empty() {
        Err(NameError::Empty)
    } else if name.len() > NAME_LEN {
        Err(NameError::TooLong {
            name: name.to_owned(),
            len: name.len(),
        })
    } else if name.as_bytes().contains(&0) {
        Err(NameError::ContainsNul(name.to_owned()))
    } else {
        Ok(())
    }
}

/// Why an object's pose cannot be used: its number `field` (`trans_x` ... `rot_z`) is NaN or
/// infinite, or finite but out of range (wrong units or garbage). The datagram is kept; only
/// this object's pose is spoilt.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum PoseFault {
    /// A number is NaN or infinite.
    #[error("non-finite {field}")]
    NonFinite {
        /// Which number (`trans_x` ... `rot_z`).
        field: &'static str,
    },
    /// A number is finite but out of range (translation beyond 1 km, angle beyond 2 pi).
    #[error("{field} = {value} out of range")]
    OutOfRange {
        /// Which number.
        field: &'static str,
        /// Its value.
        value: f64,
    },
}

/// One object of a datagram, in the stream's own units (mm, Euler XYZ radians).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViconObject {
    /// The name's bytes, NUL padded; always valid UTF-8 up to `name_len`.
    name: [u8; NAME_LEN],
    /// Bytes of the name in use.
    name_len: u8,
    /// Translation in the Vicon world frame, millimetres.
    pub translation_mm: [f64; 3],
    /// Orientation, Euler XYZ radians (`R = Rx * Ry * Rz`, see the module doc).
    pub rotation_rad: [f64; 3],
    /// Why the parsed pose is unusable, if it is (the first bad number).
    fault: Option<PoseFault>,
}

impl ViconObject {
    /// A placeholder (empty name, zero pose) filling unused slots.
    pub const EMPTY: ViconObject = ViconObject {
        name: [0; NAME_LEN],
        name_len: 0,
        translation_mm: [0.0; 3],
        rotation_rad: [0.0; 3],
        fault: None,
    };

    /// Why the pose [`parse`] read is unusable (a NaN, infinite or out-of-range number), or
    /// `None`: then the pose is finite and in range. Objects made with [`ViconObject::new`]
    /// have none (their numbers are not checked).
    pub fn fault(&self) -> Option<PoseFault> {
        self.fault
    }

    /// An object from the stream's own units. The numbers are not checked, so a
    /// fake Vicon can send NaN on purpose; the name is.
    pub fn new(
        name: &str,
        translation_mm: [f64; 3],
        rotation_rad: [f64; 3],
    ) -> Result<ViconObject, NameError> {
        check_name(name)?;
        let mut object = ViconObject {
            translation_mm,
            rotation_rad,
            ..ViconObject::EMPTY
        };
        object.name[..name.len()].copy_from_slice(name.as_bytes());
        // check_name bounds the length to 24.
        object.name_len = name.len() as u8;
        Ok(object)
    }

    /// An object from a pose in the bus's units: position in metres, unit quaternion `[w, x, y, z]`
    /// (normalised here; a zero or non-finite quaternion gives NaN angles). The inverse of
    /// [`ViconObject::position_m`] and [`ViconObject::quaternion_wxyz`].
    pub fn from_pose(
        name: &str,
        position_m: [f64; 3],
        quat_wxyz: [f64; 4],
    ) -> Result<ViconObject, NameError> {
        let [w, x, y, z] = quat_wxyz;
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
        ViconObject::new(
            name,
            position_m.map(|v| v * 1000.0),
            quaternion_to_euler_xyz(&q),
        )
    }

    /// An object from a bus body (name, position m, quaternion `[w, x, y, z]`), as a fake Vicon
    /// sends it; the body's flags are not looked at.
    pub fn from_body(body: &onav_bus::Body) -> Result<ViconObject, NameError> {
        ViconObject::from_pose(body.name(), body.pos, body.quat)
    }

    /// The object's name.
    pub fn name(&self) -> &str {
        let len = usize::from(self.name_len).min(NAME_LEN);
        // Valid UTF-8 by construction (new and parse both check it).
        core::str::from_utf8(&self.name[..len]).unwrap_or("")
    }

    /// Position in metres.
    pub fn position_m(&self) -> [f64; 3] {
        self.translation_mm.map(|v| v / 1000.0)
    }

    /// Orientation as a unit quaternion (Vicon's Euler XYZ, see [`euler_xyz_to_quaternion`]).
    pub fn orientation(&self) -> UnitQuaternion<f64> {
        euler_xyz_to_quaternion(self.rotation_rad)
    }

    /// Orientation as `[w, x, y, z]`, the bus's order.
    pub fn quaternion_wxyz(&self) -> [f64; 4] {
        let q = self.orientation();
        [q.w, q.i, q.j, q.k]
    }
}

impl Default for ViconObject {
    fn default() -> Self {
        ViconObject::EMPTY
    }
}

/// Vicon's Euler XYZ (radians) as a unit quaternion: `R = Rx(rot[0]) * Ry(rot[1]) * Rz(rot[2])`,
/// the intrinsic x-y'-z'' sequence (fixed axes: z first, then y, then x).
pub fn euler_xyz_to_quaternion(rot: [f64; 3]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), rot[0])
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), rot[1])
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rot[2])
}

/// The inverse of [`euler_xyz_to_quaternion`]: rot_y in [-pi/2, pi/2], rot_x and rot_z in (-pi, pi];
/// at gimbal lock (|rot_y| = pi/2) rot_z is 0.
pub fn quaternion_to_euler_xyz(q: &UnitQuaternion<f64>) -> [f64; 3] {
    let m: Rotation3<f64> = q.to_rotation_matrix();
    let m = m.matrix();
    // R = Rx(a) Ry(b) Rz(c): R02 = sin b, R12 = -sin a cos b, R22 = cos a cos b,
    // R01 = -cos b sin c, R00 = cos b cos c. atan2 keeps b accurate near +-pi/2, where asin is not.
    let cb = m[(0, 0)].hypot(m[(0, 1)]);
    let b = m[(0, 2)].atan2(cb);
    if cb > 1e-9 {
        let a = (-m[(1, 2)]).atan2(m[(2, 2)]);
        let c = (-m[(0, 1)]).atan2(m[(0, 0)]);
        [a, b, c]
    } else {
        // Gimbal lock: only a +- c is defined; take c = 0, then R21 = sin a, R11 = cos a.
        let a = m[(2, 1)].atan2(m[(1, 1)]);
        [a, b, 0.0]
    }
}

/// One parsed datagram: the frame number and up to [`MAX_OBJECTS`] objects, reused between datagrams.
#[derive(Clone, Debug, PartialEq)]
pub struct ViconDatagram {
    /// Tracker's frame counter.
    pub frame_number: u32,
    /// Items with an id other than object that were skipped.
    pub skipped_items: u32,
    /// Bytes of the datagram holding items; the rest was padding.
    pub content_len: usize,
    /// The objects; entries at and after `count` are [`ViconObject::EMPTY`] or stale.
    objects: [ViconObject; MAX_OBJECTS],
    /// Objects in use.
    count: usize,
}

impl ViconDatagram {
    /// An empty datagram, ready for [`parse`].
    pub const fn new() -> ViconDatagram {
        ViconDatagram {
            frame_number: 0,
            skipped_items: 0,
            content_len: 0,
            objects: [ViconObject::EMPTY; MAX_OBJECTS],
            count: 0,
        }
    }

    /// The objects of the datagram, in wire order.
    pub fn objects(&self) -> &[ViconObject] {
        &self.objects[..self.count.min(MAX_OBJECTS)]
    }

    /// The object with this name.
    pub fn object_by_name(&self, name: &str) -> Option<&ViconObject> {
        self.objects().iter().find(|o| o.name() == name)
    }

    /// Forgets every object (frame number 0).
    pub fn clear(&mut self) {
        self.frame_number = 0;
        self.skipped_items = 0;
        self.content_len = 0;
        self.count = 0;
    }
}

impl Default for ViconDatagram {
    fn default() -> Self {
        ViconDatagram::new()
    }
}

/// Why a datagram is malformed (it is dropped whole). Carries no heap data, so a flood of bad
/// datagrams allocates nothing either.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ViconError {
    /// Shorter than the 5-byte header.
    #[error("datagram of {len} bytes is shorter than the {HEADER_LEN}-byte header")]
    Short {
        /// The datagram's length.
        len: usize,
    },
    /// An item's header or data runs past the end of the datagram (a truncated datagram, or a
    /// count claiming more items than were sent).
    #[error(
        "item {item} of {items} at byte {offset} needs {needed} bytes, the datagram has {len}"
    )]
    Truncated {
        /// Index of the item (from 0).
        item: u8,
        /// The item count the header claims.
        items: u8,
        /// Byte offset of the item.
        offset: usize,
        /// Bytes the item needs from its offset.
        needed: usize,
        /// The datagram's length.
        len: usize,
    },
    /// An object item whose `data_size` is not 72 (also what zero padding read as an item looks like).
    #[error("object item {item} has data_size {data_size}, expected {OBJECT_DATA_SIZE}")]
    BadDataSize {
        /// Index of the item.
        item: u8,
        /// The `data_size` found.
        data_size: u16,
    },
    /// More objects than one frame holds.
    #[error("datagram has more than {MAX_OBJECTS} objects")]
    TooManyObjects,
    /// An object's name is empty (first byte NUL).
    #[error("object item {item} has an empty name")]
    EmptyName {
        /// Index of the item.
        item: u8,
    },
    /// An object's name is not UTF-8.
    #[error("object item {item}'s name is not UTF-8")]
    NameNotUtf8 {
        /// Index of the item.
        item: u8,
    },
    /// Two objects of one datagram have the same name.
    #[error("object item {item}'s name repeats object item {first}'s")]
    DuplicateName {
        /// Index of the item.
        item: u8,
        /// Index of the earlier item with that name.
        first: u8,
    },
}

/// Names of the six numbers of an object, in wire order.
const FIELDS: [&str; 6] = ["trans_x", "trans_y", "trans_z", "rot_x", "rot_y", "rot_z"];

fn read_f64(bytes: &[u8], at: usize) -> f64 {
    let mut raw = [0u8; 8];
    raw.copy_from_slice(&bytes[at..at + 8]);
    f64::from_le_bytes(raw)
}

/// Parses one datagram into `out` (reused; no allocation). On error `out` holds no objects.
///
/// `bytes` is exactly what the socket returned; trailing padding is accepted.
pub fn parse(bytes: &[u8], out: &mut ViconDatagram) -> Result<(), ViconError> {
    out.clear();
    let result = parse_into(bytes, out);
    if result.is_err() {
        out.clear();
    }
    result
}

fn parse_into(bytes: &[u8], out: &mut ViconDatagram) -> Result<(), ViconError> {
    let len = bytes.len();
    if len < HEADER_LEN {
        return Err(ViconError::Short { len });
    }
    out.frame_number = u32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]);
    let items = bytes[4];
    let mut offset = HEADER_LEN;
    for item in 0..items {
        let truncated = |needed: usize| ViconError::Truncated {
            item,
            items,
            offset,
            needed,
            len,
        };
        if len - offset < ITEM_HEADER_LEN {
            return Err(truncated(ITEM_HEADER_LEN));
        }
        let item_id = bytes[offset];
        let data_size = u16::from_le_bytes([bytes[offset + 1], bytes[offset + 2]]);
        let item_len = ITEM_HEADER_LEN + usize::from(data_size);
        if item_id != OBJECT_ITEM_ID {
            if len - offset < item_len {
                return Err(truncated(item_len));
            }
            out.skipped_items += 1;
            offset += item_len;
            continue;
        }
        if data_size != OBJECT_DATA_SIZE {
            return Err(ViconError::BadDataSize { item, data_size });
        }
        if len - offset < OBJECT_ITEM_LEN {
            return Err(truncated(OBJECT_ITEM_LEN));
        }
        if out.count >= MAX_OBJECTS {
            return Err(ViconError::TooManyObjects);
        }
        let data = &bytes[offset + ITEM_HEADER_LEN..offset + OBJECT_ITEM_LEN];
        let object = parse_object(item, data)?;
        if let Some(first) = out.objects().iter().position(|o| o.name() == object.name()) {
            return Err(ViconError::DuplicateName {
                item,
                // At most MAX_OBJECTS (32) objects precede.
                first: first as u8,
            });
        }
        out.objects[out.count] = object;
        out.count += 1;
        offset += OBJECT_ITEM_LEN;
    }
    out.content_len = offset;
    Ok(())
}

/// One object's 72 data bytes.
fn parse_object(item: u8, data: &[u8]) -> Result<ViconObject, ViconError> {
    let raw_name = &data[..NAME_LEN];
    let name_len = raw_name.iter().position(|&b| b == 0).unwrap_or(NAME_LEN);
    if name_len == 0 {
        return Err(ViconError::EmptyName { item });
    }
    core::str::from_utf8(&raw_name[..name_len]).map_err(|_| ViconError::NameNotUtf8 { item })?;
    let mut values = [0.0f64; 6];
    let mut fault = None;
    for (i, value) in values.iter_mut().enumerate() {
        *value = read_f64(data, NAME_LEN + 8 * i);
        let limit = if i < 3 {
            MAX_TRANSLATION_MM
        } else {
            MAX_ANGLE_RAD
        };
        let field = FIELDS[i];
        if fault.is_none() && !value.is_finite() {
            fault = Some(PoseFault::NonFinite { field });
        } else if fault.is_none() && value.abs() > limit {
            fault = Some(PoseFault::OutOfRange {
                field,
                value: *value,
            });
        }
    }
    let mut object = ViconObject {
        translation_mm: [values[0], values[1], values[2]],
        rotation_rad: [values[3], values[4], values[5]],
        fault,
        ..ViconObject::EMPTY
    };
    object.name[..name_len].copy_from_slice(&raw_name[..name_len]);
    // name_len <= NAME_LEN = 24.
    object.name_len = name_len as u8;
    Ok(object)
}

/// Why a datagram could not be built.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// A body's name cannot be sent as a Vicon object name (empty, over 24 bytes, NUL inside).
    #[error("body {index}: {source}")]
    BadName {
        /// Index of the body in the frame.
        index: usize,
        /// What is wrong with the name.
        source: NameError,
    },
    /// More objects than the one-byte item count can say.
    #[error("{0} objects do not fit the one-byte item count (255 at most)")]
    TooManyObjects(usize),
    /// The objects need more bytes than the configured buffer size.
    #[error("{objects} objects need {needed} bytes, more than the buffer size {buffer_size}")]
    DoesNotFit {
        /// How many objects.
        objects: usize,
        /// Bytes they need.
        needed: usize,
        /// The buffer size asked for.
        buffer_size: usize,
    },
    /// The output slice is shorter than the datagram.
    #[error("output of {len} bytes is shorter than the {needed}-byte datagram")]
    OutputTooSmall {
        /// The output's length.
        len: usize,
        /// Bytes needed.
        needed: usize,
    },
}

/// Builds one datagram into `out`: header, one object item per object, then zero padding up to
/// `buffer_size` (pass [`encoded_len`]`(objects.len())` for no padding). Returns the datagram's length,
/// `buffer_size`. No allocation. The numbers are written as given (NaN included, for fault tests).
pub fn encode(
    frame_number: u32,
    objects: &[ViconObject],
    buffer_size: usize,
    out: &mut [u8],
) -> Result<usize, EncodeError> {
    let items =
        u8::try_from(objects.len()).map_err(|_| EncodeError::TooManyObjects(objects.len()))?;
    let needed = encoded_len(objects.len());
    if needed > buffer_size {
        return Err(EncodeError::DoesNotFit {
            objects: objects.len(),
            needed,
            buffer_size,
        });
    }
    if out.len() < buffer_size {
        return Err(EncodeError::OutputTooSmall {
            len: out.len(),
            needed: buffer_size,
        });
    }
    out[..4].copy_from_slice(&frame_number.to_le_bytes());
    out[4] = items;
    let mut offset = HEADER_LEN;
    for object in objects {
        let item = &mut out[offset..offset + OBJECT_ITEM_LEN];
        item[0] = OBJECT_ITEM_ID;
        item[1..3].copy_from_slice(&OBJECT_DATA_SIZE.to_le_bytes());
        item[3..3 + NAME_LEN].copy_from_slice(&object.name);
        let values = object.translation_mm.iter().chain(&object.rotation_rad);
        for (i, value) in values.enumerate() {
            let at = ITEM_HEADER_LEN + NAME_LEN + 8 * i;
            item[at..at + 8].copy_from_slice(&value.to_le_bytes());
        }
        offset += OBJECT_ITEM_LEN;
    }
    out[offset..buffer_size].fill(0);
    Ok(buffer_size)
}

/// Builds the datagram a Vicon Tracker would send for `frame`: one object per *tracked* body
/// (Tracker leaves out what it cannot see), in frame order, padded to `buffer_size`. No allocation.
pub fn encode_frame(
    frame_number: u32,
    frame: &onav_bus::MocapFrame,
    buffer_size: usize,
    out: &mut [u8],
) -> Result<usize, EncodeError> {
    let mut objects = [ViconObject::EMPTY; MAX_OBJECTS];
    let mut count = 0;
    for (index, body) in frame.bodies().iter().enumerate() {
        if body.flags & onav_bus::Body::TRACKED == 0 {
            continue;
        }
        objects[count] = ViconObject::from_body(body)
            .map_err(|source| EncodeError::BadName { index, source })?;
        count += 1;
    }
    encode(frame_number, &objects[..count], buffer_size, out)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    /// A datagram built byte by byte from the documented layout, independent of `encode`.
    struct Builder(Vec<u8>);

    impl Builder {
        fn new(frame_number: u32, items: u8) -> Builder {
            let mut bytes = frame_number.to_le_bytes().to_vec();
            bytes.push(items);
            Builder(bytes)
        }
        fn item_header(mut self, item_id: u8, data_size: u16) -> Builder {
            self.0.push(item_id);
            self.0.extend_from_slice(&data_size.to_le_bytes());
            self
        }
        fn name(mut self, name: &[u8]) -> Builder {
            let mut field = [0u8; 24];
            field[..name.len()].copy_from_slice(name);
            self.0.extend_from_slice(&field);
            self
        }
        fn numbers(mut self, values: [f64; 6]) -> Builder {
            for v in values {
                self.0.extend_from_slice(&v.to_le_bytes());
            }
            self
        }
        fn object(self, name: &str, values: [f64; 6]) -> Builder {
            self.item_header(0, 72)
                .name(name.as_bytes())
                .numbers(values)
        }
        fn pad_to(mut self, size: usize) -> Builder {
            self.0.resize(size, 0);
            self
        }
        fn bytes(self) -> Vec<u8> {
            self.0
        }
    }

    fn parsed(bytes: &[u8]) -> Result<ViconDatagram, ViconError> {
        let mut d = ViconDatagram::new();
        parse(bytes, &mut d).map(|()| d)
    }

    fn assert_quat_close(a: UnitQuaternion<f64>, b: UnitQuaternion<f64>) {
        assert!(a.angle_to(&b) < 1e-9, "{a:?} vs {b:?}");
    }

    #[test]
    fn one_object_padded_to_the_buffer_size_is_read_in_metres() {
        let bytes = Builder::new(7, 1)
            .object("jackal", [1234.5, -500.0, 75.0, 0.0, 0.0, FRAC_PI_2])
            .pad_to(1024)
            .bytes();
        assert_eq!(bytes.len(), 1024);
        let d = parsed(&bytes).unwrap();
        assert_eq!(d.frame_number, 7);
        assert_eq!(d.content_len, HEADER_LEN + OBJECT_ITEM_LEN);
        let [o] = d.objects() else {
            panic!("one object expected")
        };
        assert_eq!(o.name(), "jackal");
        assert_eq!(o.position_m(), [1.2345, -0.5, 0.075]);
        let [w, x, y, z] = o.quaternion_wxyz();
        let h = (FRAC_PI_2 / 2.0).cos();
        assert!((w - h).abs() < 1e-12 && x.abs() < 1e-12 && y.abs() < 1e-12);
        assert!((z - h).abs() < 1e-12);
    }

    #[test]
    fn several_objects_keep_wire_order_and_their_own_poses() {
        let bytes = Builder::new(100, 3)
            .object("jackal", [0.0, 0.0, 0.0, 0.0, 0.0, 0.1])
            .object("human1", [3000.0, 1000.0, 0.0, 0.0, 0.0, PI])
            .object(
                "human_with_24_byte_name_",
                [-1.0, -2.0, -3.0, 0.0, 0.0, -0.2],
            )
            .pad_to(512)
            .bytes();
        let d = parsed(&bytes).unwrap();
        let names: Vec<_> = d.objects().iter().map(|o| o.name()).collect();
        assert_eq!(names, ["jackal", "human1", "human_with_24_byte_name_"]);
        assert_eq!(
            d.object_by_name("human1").unwrap().position_m(),
            [3.0, 1.0, 0.0]
        );
        assert_eq!(d.objects()[2].position_m(), [-0.001, -0.002, -0.003]);
    }

    #[test]
    fn zero_items_is_a_valid_empty_datagram() {
        let d = parsed(&Builder::new(5, 0).pad_to(1024).bytes()).unwrap();
        assert_eq!(d.frame_number, 5);
        assert!(d.objects().is_empty());
        let d = parsed(&Builder::new(6, 0).bytes()).unwrap();
        assert!(d.objects().is_empty());
    }

    #[test]
    fn shorter_than_the_header_is_an_error() {
        for len in 0..HEADER_LEN {
            assert_eq!(
                parsed(&vec![0u8; len]).unwrap_err(),
                ViconError::Short { len }
            );
        }
    }

    #[test]
    fn a_truncated_object_is_an_error() {
        let full = Builder::new(1, 2)
            .object("a", [0.0; 6])
            .object("b", [0.0; 6])
            .bytes();
        for cut in [
            HEADER_LEN + 1,
            HEADER_LEN + 40,
            full.len() - 1,
            full.len() - 30,
        ] {
            let err = parsed(&full[..cut]).unwrap_err();
            assert!(
                matches!(err, ViconError::Truncated { .. }),
                "cut {cut}: {err}"
            );
        }
    }

    #[test]
    fn a_lying_item_count_is_an_error_not_a_read_past_the_end() {
        // Claims 5 objects, carries 2, unpadded: the third runs past the end.
        let bytes = Builder::new(1, 5)
            .object("a", [0.0; 6])
            .object("b", [0.0; 6])
            .bytes();
        assert!(matches!(
            parsed(&bytes).unwrap_err(),
            ViconError::Truncated {
                item: 2,
                items: 5,
                ..
            }
        ));
        // Same, padded: the "third item" read from the zero padding has data_size 0.
        let padded = Builder::new(1, 5)
            .object("a", [0.0; 6])
            .object("b", [0.0; 6])
            .pad_to(1024)
            .bytes();
        assert_eq!(
            parsed(&padded).unwrap_err(),
            ViconError::BadDataSize {
                item: 2,
                data_size: 0
            }
        );
        // 255 items claimed in a bare header.
        assert!(matches!(
            parsed(&Builder::new(1, 255).bytes()).unwrap_err(),
            ViconError::Truncated { item: 0, .. }
        ));
    }

    #[test]
    fn an_object_data_size_other_than_72_is_an_error() {
        for data_size in [0u16, 71, 73, 65535] {
            let bytes = Builder::new(1, 1)
                .item_header(0, data_size)
                .name(b"a")
                .numbers([0.0; 6])
                .pad_to(1024)
                .bytes();
            assert_eq!(
                parsed(&bytes).unwrap_err(),
                ViconError::BadDataSize { item: 0, data_size }
            );
        }
    }

    #[test]
    fn unknown_items_are_skipped_by_their_data_size_when_it_is_bounded() {
        let mut bytes = Builder::new(9, 3).item_header(7, 10).bytes();
        bytes.extend_from_slice(&[0xAB; 10]);
        let bytes = Builder(bytes)
            .object("jackal", [1000.0, 0.0, 0.0, 0.0, 0.0, 0.0])
            .item_header(200, 0)
            .pad_to(256)
            .bytes();
        let d = parsed(&bytes).unwrap();
        assert_eq!(d.skipped_items, 2);
        assert_eq!(d.objects().len(), 1);
        assert_eq!(d.objects()[0].position_m(), [1.0, 0.0, 0.0]);
        // An unknown item claiming more bytes than the datagram has.
        let bytes = Builder::new(9, 1).item_header(7, 1000).pad_to(256).bytes();
        assert!(matches!(
            parsed(&bytes).unwrap_err(),
            ViconError::Truncated { needed: 1003, .. }
        ));
    }

    #[test]
    fn a_64_kib_datagram_parses_and_skips_a_huge_unknown_item() {
        let mut bytes = Builder::new(77, 3)
            .object("jackal", [1.0, 2.0, 3.0, 0.0, 0.0, 0.0])
            .item_header(9, 60_000)
            .bytes();
        bytes.resize(bytes.len() + 60_000, 0x5A);
        let bytes = Builder(bytes)
            .object("human1", [4000.0, 5000.0, 6000.0, 0.0, 0.0, 0.0])
            .pad_to(65_536)
            .bytes();
        assert_eq!(bytes.len(), 64 * 1024);
        let d = parsed(&bytes).unwrap();
        assert_eq!(d.frame_number, 77);
        assert_eq!(d.skipped_items, 1);
        assert_eq!(
            d.object_by_name("human1").unwrap().position_m(),
            [4.0, 5.0, 6.0]
        );
        // The largest UDP datagram, all padding after one object.
        let big = Builder::new(78, 1)
            .object("jackal", [0.0; 6])
            .pad_to(MAX_BUFFER_SIZE)
            .bytes();
        assert_eq!(parsed(&big).unwrap().objects().len(), 1);
    }

    #[test]
    fn nan_and_infinity_spoil_only_their_object_naming_the_field() {
        for (i, field) in FIELDS.iter().enumerate() {
            for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                let mut values = [0.0; 6];
                values[i] = bad;
                let bytes = Builder::new(1, 3)
                    .object("ok", [1000.0, 0.0, 0.0, 0.0, 0.0, 0.0])
                    .object("robot", values)
                    .object("also_ok", [0.0; 6])
                    .pad_to(256)
                    .bytes();
                let d = parsed(&bytes).unwrap();
                assert_eq!(d.objects().len(), 3);
                assert_eq!(
                    d.object_by_name("robot").unwrap().fault(),
                    Some(PoseFault::NonFinite { field })
                );
                let ok = d.object_by_name("ok").unwrap();
                assert_eq!((ok.fault(), ok.position_m()), (None, [1.0, 0.0, 0.0]));
                assert_eq!(d.object_by_name("also_ok").unwrap().fault(), None);
            }
        }
    }

    #[test]
    fn out_of_range_numbers_spoil_only_their_object() {
        let bytes = Builder::new(1, 2)
            .object("robot", [2.0e6, 0.0, 0.0, 0.0, 0.0, 0.0])
            .object("h1", [0.0; 6])
            .bytes();
        let d = parsed(&bytes).unwrap();
        assert_eq!(
            d.object_by_name("robot").unwrap().fault(),
            Some(PoseFault::OutOfRange {
                field: "trans_x",
                value: 2.0e6
            })
        );
        assert_eq!(d.object_by_name("h1").unwrap().fault(), None);
        // 90 degrees sent as degrees, not radians.
        let bytes = Builder::new(1, 1)
            .object("robot", [0.0, 0.0, 0.0, 0.0, 0.0, 90.0])
            .bytes();
        let fault = parsed(&bytes).unwrap().objects()[0].fault();
        assert!(
            matches!(fault, Some(PoseFault::OutOfRange { field: "rot_z", .. })),
            "{fault:?}"
        );
        assert_eq!(fault.unwrap().to_string(), "rot_z = 90 out of range");
    }

    #[test]
    fn names_must_be_non_empty_utf8_and_unique() {
        let bytes = Builder::new(1, 1)
            .item_header(0, 72)
            .name(&[0xFF, 0xFE, b'a'])
            .numbers([0.0; 6])
            .bytes();
        assert_eq!(
            parsed(&bytes).unwrap_err(),
            ViconError::NameNotUtf8 { item: 0 }
        );
        let bytes = Builder::new(1, 1).object("", [0.0; 6]).bytes();
        assert_eq!(
            parsed(&bytes).unwrap_err(),
            ViconError::EmptyName { item: 0 }
        );
        let bytes = Builder::new(1, 2)
            .object("h", [0.0; 6])
            .object("h", [0.0; 6])
            .bytes();
        assert!(matches!(
            parsed(&bytes).unwrap_err(),
            ViconError::DuplicateName { item: 1, first: 0 }
        ));
        // Bytes after the first NUL are not part of the name.
        let bytes = Builder::new(1, 1)
            .item_header(0, 72)
            .name(b"jackal\0junk")
            .numbers([0.0; 6])
            .bytes();
        assert_eq!(parsed(&bytes).unwrap().objects()[0].name(), "jackal");
    }

    #[test]
    fn more_than_32_objects_is_an_error() {
        let objects: Vec<_> = (0..33)
            .map(|i| ViconObject::new(&format!("h{i}"), [0.0; 3], [0.0; 3]).unwrap())
            .collect();
        let mut buf = vec![0u8; encoded_len(33)];
        let len = encode(1, &objects, buf.len(), &mut buf).unwrap();
        assert_eq!(parsed(&buf[..len]).unwrap_err(), ViconError::TooManyObjects);
        let len = encode(1, &objects[..32], encoded_len(32), &mut buf).unwrap();
        assert_eq!(parsed(&buf[..len]).unwrap().objects().len(), 32);
    }

    #[test]
    fn a_failed_parse_leaves_no_objects_behind() {
        let mut d = ViconDatagram::new();
        let good = Builder::new(1, 1).object("a", [0.0; 6]).bytes();
        parse(&good, &mut d).unwrap();
        let bad = Builder::new(2, 2)
            .object("a", [0.0; 6])
            .object("", [0.0; 6])
            .bytes();
        assert!(parse(&bad, &mut d).is_err());
        assert!(d.objects().is_empty());
    }

    #[test]
    fn mutated_and_random_datagrams_never_panic_and_never_yield_bad_numbers_unflagged() {
        // xorshift64*: deterministic, no dependency.
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = move || {
            state ^= state >> 12;
            state ^= state << 25;
            state ^= state >> 27;
            state.wrapping_mul(0x2545_F491_4F6C_DD1D)
        };
        let seed = Builder::new(1, 3)
            .object("jackal", [1.0, 2.0, 3.0, 0.1, 0.2, 0.3])
            .item_header(5, 4)
            .numbers([0.0; 6])
            .object("human1", [4.0, 5.0, 6.0, 0.0, 0.0, 1.0])
            .pad_to(300)
            .bytes();
        let mut d = ViconDatagram::new();
        let mut accepted = 0;
        for round in 0..50_000 {
            let mut bytes = seed.clone();
            let len = if round % 2 == 0 {
                for _ in 0..1 + next() % 4 {
                    let at = (next() % bytes.len() as u64) as usize;
                    bytes[at] = next() as u8;
                }
                (next() % (bytes.len() as u64 + 1)) as usize
            } else {
                bytes.iter_mut().for_each(|b| *b = next() as u8);
                bytes.len()
            };
            if parse(&bytes[..len], &mut d).is_ok() {
                accepted += 1;
                for o in d.objects() {
                    assert!(!o.name().is_empty());
                    if o.fault().is_some() {
                        // Kept with its fault: ingest flags that body and never uses the pose.
                        continue;
                    }
                    assert!(o
                        .translation_mm
                        .iter()
                        .all(|v| v.abs() <= MAX_TRANSLATION_MM));
                    assert!(o.rotation_rad.iter().all(|v| v.abs() <= MAX_ANGLE_RAD));
                    let q = o.quaternion_wxyz();
                    let norm = q.iter().map(|v| v * v).sum::<f64>();
                    assert!((norm - 1.0).abs() < 1e-9);
                }
            } else {
                assert!(d.objects().is_empty());
            }
        }
        assert!(accepted > 0, "some mutations stay valid");
    }

    #[test]
    fn encode_writes_the_documented_layout_byte_for_byte() {
        let o = ViconObject::new("human1", [1.0, 2.0, 3.0], [0.1, 0.2, 0.3]).unwrap();
        let mut buf = [0xEEu8; 300];
        let len = encode(0x0102_0304, &[o], 256, &mut buf).unwrap();
        assert_eq!(len, 256);
        let expected = Builder::new(0x0102_0304, 1)
            .object("human1", [1.0, 2.0, 3.0, 0.1, 0.2, 0.3])
            .pad_to(256)
            .bytes();
        assert_eq!(&buf[..len], &expected[..]);
        assert_eq!(buf[256], 0xEE, "nothing written past the buffer size");
    }

    #[test]
    fn encode_then_parse_round_trips_exactly() {
        let objects = [
            ViconObject::new("jackal", [1.5, -2.25, 0.125], [0.01, -0.02, 3.0]).unwrap(),
            ViconObject::new("human1", [-4000.0, 0.0, 1700.0], [0.0, 0.0, -PI]).unwrap(),
            ViconObject::new("é_unicode", [0.0; 3], [0.0; 3]).unwrap(),
        ];
        let mut buf = [0u8; 1024];
        let len = encode(u32::MAX, &objects, 1024, &mut buf).unwrap();
        let d = parsed(&buf[..len]).unwrap();
        assert_eq!(d.frame_number, u32::MAX);
        assert_eq!(d.objects(), &objects[..]);
        // Unpadded.
        let len = encode(3, &objects, encoded_len(3), &mut buf).unwrap();
        assert_eq!(len, 5 + 3 * 75);
        assert_eq!(parsed(&buf[..len]).unwrap().objects(), &objects[..]);
    }

    #[test]
    fn encode_refuses_what_does_not_fit() {
        let o = ViconObject::new("a", [0.0; 3], [0.0; 3]).unwrap();
        let mut buf = [0u8; 64];
        assert!(matches!(
            encode(1, &[o], 64, &mut buf),
            Err(EncodeError::DoesNotFit { needed: 80, .. })
        ));
        assert!(matches!(
            encode(1, &[o], 128, &mut buf),
            Err(EncodeError::OutputTooSmall {
                len: 64,
                needed: 128
            })
        ));
        let many = vec![o; 256];
        assert_eq!(
            encode(1, &many, 65535, &mut vec![0u8; 65535]),
            Err(EncodeError::TooManyObjects(256))
        );
    }

    #[test]
    fn names_are_checked_when_building() {
        assert_eq!(check_name(""), Err(NameError::Empty));
        assert!(matches!(
            check_name(&"x".repeat(25)),
            Err(NameError::TooLong { len: 25, .. })
        ));
        assert!(matches!(check_name("a\0b"), Err(NameError::ContainsNul(_))));
        assert!(check_name(&"x".repeat(24)).is_ok());
    }

    #[test]
    fn euler_xyz_is_intrinsic_x_then_y_then_z() {
        // R = Rx(90) * Rz(90): body x -> Rz -> lab y -> Rx -> lab z.
        let q = euler_xyz_to_quaternion([FRAC_PI_2, 0.0, FRAC_PI_2]);
        let body_x = q * Vector3::x();
        assert!((body_x - Vector3::z()).norm() < 1e-12, "{body_x:?}");
        // nalgebra's from_euler_angles is the other order: Rz(90) * Rx(90) sends body x to lab y.
        let other = UnitQuaternion::from_euler_angles(FRAC_PI_2, 0.0, FRAC_PI_2);
        assert!((other * Vector3::x() - Vector3::y()).norm() < 1e-12);
        // With a single angle the two agree (a robot on a flat floor).
        for yaw in [-3.0, -0.5, 0.0, 0.7, PI] {
            assert_quat_close(
                euler_xyz_to_quaternion([0.0, 0.0, yaw]),
                UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
            );
        }
    }

    #[test]
    fn quaternion_to_euler_xyz_inverts_the_conversion() {
        let mut angles = Vec::new();
        for a in [-3.0, -1.2, 0.0, 0.4, 2.9] {
            for b in [-1.5, -0.3, 0.0, 0.8, 1.5] {
                for c in [-3.1, -0.7, 0.0, 1.1, 3.1] {
                    angles.push([a, b, c]);
                }
            }
        }
        angles.push([0.3, FRAC_PI_2, 0.0]);
        angles.push([0.3, -FRAC_PI_2, 0.0]);
        for rot in angles {
            let q = euler_xyz_to_quaternion(rot);
            let back = quaternion_to_euler_xyz(&q);
            assert_quat_close(euler_xyz_to_quaternion(back), q);
            if rot[1].abs() < 1.5 {
                for k in 0..3 {
                    assert!((back[k] - rot[k]).abs() < 1e-9, "{rot:?} -> {back:?}");
                }
            }
        }
    }

    #[test]
    fn encode_frame_sends_the_tracked_bodies_of_a_bus_frame() {
        let mut frame = onav_bus::MocapFrame::EMPTY;
        let q = euler_xyz_to_quaternion([0.0, 0.0, 1.0]);
        frame.push(onav_bus::Body::tracked(
            0,
            "jackal",
            [1.0, 2.0, 0.0],
            [q.w, q.i, q.j, q.k],
        ));
        let mut hidden = onav_bus::Body::tracked(1, "h1", [5.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]);
        hidden.flags = onav_bus::Body::OCCLUDED;
        frame.push(hidden);
        frame.push(onav_bus::Body::tracked(
            2,
            "h2",
            [-3.0, 4.0, 1.7],
            [1.0, 0.0, 0.0, 0.0],
        ));
        let mut buf = [0u8; 1024];
        let len = encode_frame(9, &frame, 1024, &mut buf).unwrap();
        let d = parsed(&buf[..len]).unwrap();
        let names: Vec<_> = d.objects().iter().map(|o| o.name()).collect();
        assert_eq!(names, ["jackal", "h2"]);
        assert_eq!(d.objects()[1].position_m(), [-3.0, 4.0, 1.7]);
        assert!((d.objects()[0].rotation_rad[2] - 1.0).abs() < 1e-12);
        let mut long = frame;
        long.bodies[0].set_name("a_bus_name_longer_than_24_bytes");
        assert!(matches!(
            encode_frame(9, &long, 1024, &mut buf),
            Err(EncodeError::BadName { index: 0, .. })
        ));
    }

    #[test]
    fn from_pose_round_trips_through_the_wire() {
        let q = euler_xyz_to_quaternion([0.1, -0.2, 2.5]);
        let quat = [q.w, q.i, q.j, q.k];
        let o = ViconObject::from_pose("jackal", [1.25, -3.5, 0.2], quat).unwrap();
        let mut buf = [0u8; 128];
        let len = encode(1, &[o], 128, &mut buf).unwrap();
        let d = parsed(&buf[..len]).unwrap();
        let p = d.objects()[0];
        for (a, b) in p.position_m().iter().zip([1.25, -3.5, 0.2]) {
            assert!((a - b).abs() < 1e-12);
        }
        assert_quat_close(p.orientation(), q);
    }
}
