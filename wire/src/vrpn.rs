//! The VRPN wire protocol (the part a tracker client needs), both directions: [`decode`] for the
//! client, [`encode`] for test servers, so the two cannot drift.
//!
//! What follows is the protocol as the public VRPN source defines it (`vrpn_Connection.C`,
//! `vrpn_Connection.h`, `vrpn_Tracker.C`, VRPN 07.xx), which Vicon Tracker and OptiTrack Motive
//! serve on TCP port [`DEFAULT_PORT`] (3883).
//!
//! # Connection and cookie
//!
//! A server (`vrpn_Connection_IP`) listens on UDP *and* TCP on the same port. A client may lob a
//! UDP "call me back at host port" datagram, or (the `tcp://` style this module implements, which
//! also passes firewalls) connect to the TCP port directly; the server then marks the endpoint
//! TCP-only and sends everything, tracker reports included, over that TCP stream.
//!
//! Once connected, *each* side writes its magic cookie and reads the other's
//! (`setup_new_connection`, `finish_new_connection_setup`). The cookie is exactly
//! [`COOKIE_SIZE`] = 24 bytes (`vrpn_MAGICLEN` 16 + `vrpn_ALIGN` 8): `sprintf("%s  %c",
//! vrpn_MAGIC, '0' + log_mode)` into a zeroed buffer, i.e.
//!
//! ```text
//! offset  0..16  "vrpn: ver. 07.35"   (vrpn_MAGIC; the minor version after the last '.' may differ)
//! offset 16..18  "  "                 two spaces
//! offset     18  '0'..'3'             the log mode the peer asks of us (0 none, 1 incoming, 2 outgoing, 3 both)
//! offset 19..24  NUL                  padding
//! ```
//!
//! The check (`check_vrpn_cookie`) compares through the last `.` (major version, here `07.`); a
//! different minor version still connects. A log mode outside 0..=3 breaks the connection.
//!
//! # Message framing
//!
//! After the cookie both directions are a stream of messages (`marshall_message`,
//! `getOneTCPMessage`), every integer big-endian (network order), every double big-endian IEEE
//! 754 (`htond`):
//!
//! ```text
//! offset  0  u32 len        header length (24) + payload length, padding NOT included
//! offset  4  u32 tv_sec     sender's time stamp (gettimeofday), seconds
//! offset  8  u32 tv_usec    microseconds, 0..1_000_000
//! offset 12  i32 sender     sender id, in the SENDER's numbering
//! offset 16  i32 type       message type id, in the sender's numbering; negative = system message
//! offset 20  u32 sequence   per-channel sequence number (only for sniffers; the header is padded
//!                           from 20 to 24 bytes for alignment and this word fills the pad)
//! offset 24  payload        len - 24 bytes, then zero padding up to a multiple of 8
//! ```
//!
//! So a message occupies `24 + ceil8(len - 24)` bytes. Ids are the sender's own: each side
//! announces its senders and types by name and the receiver maps remote ids to names
//! (`vrpn_TranslationTable`, at most 2000 entries each, [`MAX_IDS`]).
//!
//! # System messages (negative type ids)
//!
//! | type | name | header `sender` field | payload |
//! |---|---|---|---|
//! | -1 | [`SENDER_DESCRIPTION`] | the id being described | `i32 n` (= strlen + 1), then the name and its NUL |
//! | -2 | [`TYPE_DESCRIPTION`] | the id being described | same layout |
//! | -3 | [`UDP_DESCRIPTION`] | UDP port to send to | NUL-terminated host name |
//! | -4 | [`LOG_DESCRIPTION`] | log mode | `i32 in_len, i32 out_len`, two NUL-terminated file names |
//! | -5 | [`DISCONNECT_MESSAGE`] | 0 | none (only in log files) |
//!
//! A description payload longer than `sizeof(cName)` = 100 bytes is refused by VRPN
//! ([`NAME_PAYLOAD_MAX`]), so names are at most [`MAX_NAME_LEN`] = 95 bytes.
//!
//! # Tracker position reports
//!
//! A `vrpn_Tracker` registers the type [`POS_QUAT_TYPE`] (`"vrpn_Tracker Pos_Quat"`) and sends it
//! from a sender named after the device (`Tracker0` for `Tracker0@host`; Motive and Vicon
//! Tracker name one tracker per rigid body / object, sensor 0). The payload
//! (`vrpn_Tracker::encode_to`) is exactly [`POS_QUAT_LEN`] = 64 bytes; the header time stamp is
//! the report's time:
//!
//! ```text
//! offset  0  i32 sensor
//! offset  4  i32 (sensor again; padding to 8-byte alignment)
//! offset  8  f64 pos[3]     metres, x y z
//! offset 32  f64 quat[4]    unit quaternion in x, y, z, w order (quat.h: Q_X=0 .. Q_W=3)
//! ```
//!
//! # Keep-alive: ping and pong
//!
//! Every VRPN device (`vrpn_BaseClass::init`) registers the types [`PING_TYPE`]
//! (`"vrpn_Base ping_message"`) and [`PONG_TYPE`] (`"vrpn_Base pong_message"`). A client device
//! (`client_mainloop`) sends a ping, zero-length, from its own sender (`Tracker0`), and the
//! server's device of that name answers each ping with a zero-length pong from *its* sender
//! (`handle_ping`, registered by `server_mainloop`): so a server that has nothing to report
//! still says it is there. The ids on the wire are each side's own, as for every message.
//!
//! # Never trusting a length
//!
//! [`frame_len`] reads only the length word and bounds it (`24 <= len <= 24 + MAX_PAYLOAD_LEN`);
//! [`decode`] checks that the whole padded message is present before reading any of it, and
//! every inner length (names, reports) against the payload. Nothing here allocates or panics; a
//! bad message is an error value. [`VrpnError::loses_framing`] says whether the stream can go on
//! after it (the length word was sane, so the next message starts `frame_len` bytes later) or
//! the connection must be dropped.
//!
//! ```
//! use onav_wire::vrpn::{self, Message, MessageBody, PosQuat, Timestamp};
//! let report = PosQuat { sensor: 1, pos: [1.0, 2.0, 0.5], quat_xyzw: [0.0, 0.0, 0.0, 1.0] };
//! let payload = report.encode();
//! let message = Message {
//!     time: Timestamp { sec: 1_700_000_000, usec: 250_000 },
//!     seq: 7,
//!     body: MessageBody::User { type_id: 3, sender: 2, payload: &payload },
//! };
//! let mut wire = [0u8; 128];
//! let len = vrpn::encode(&message, &mut wire).unwrap();
//! assert_eq!(len, 24 + 64);
//! let (decoded, used) = vrpn::decode(&wire[..len]).unwrap();
//! assert_eq!((decoded, used), (message, len));
//! let MessageBody::User { payload, .. } = decoded.body else { unreachable!() };
//! assert_eq!(PosQuat::decode(payload).unwrap().quaternion_wxyz(), [1.0, 0.0, 0.0, 0.0]);
//! ```

/// TCP (and UDP) port of a VRPN server (`vrpn_DEFAULT_LISTEN_PORT_NO`).
pub const DEFAULT_PORT: u16 = 3883;
/// The version string this side sends (`vrpn_MAGIC`).
pub const MAGIC: &[u8; MAGIC_LEN] = b"vrpn: ver. 07.35";
/// Bytes of [`MAGIC`] (`vrpn_MAGICLEN`).
pub const MAGIC_LEN: usize = 16;
/// The part of the magic a peer must match exactly: through the last `.` (major version 07).
pub const MAGIC_MAJOR: &[u8] = b"vrpn: ver. 07.";
/// Alignment of headers and payloads (`vrpn_ALIGN`).
pub const ALIGN: usize = 8;
/// Bytes of the cookie each side sends first (`vrpn_COOKIE_SIZE`).
pub const COOKIE_SIZE: usize = MAGIC_LEN + ALIGN;
/// Offset of the log-mode character in the cookie (`vrpn_MAGICLEN + 2`).
pub const COOKIE_LOG_MODE_AT: usize = MAGIC_LEN + 2;
/// Highest log mode (`vrpn_LOG_INCOMING | vrpn_LOG_OUTGOING`).
pub const MAX_LOG_MODE: u8 = 3;
/// Bytes of a message header: five words, padded to 24 with the sequence number.
pub const HEADER_LEN: usize = 24;
/// Longest payload accepted (`vrpn_CONNECTION_TCP_BUFLEN`, the sender's whole output buffer).
pub const MAX_PAYLOAD_LEN: usize = 64_000;
/// Longest message on the wire, header and padding included.
pub const MAX_MESSAGE_LEN: usize = HEADER_LEN + MAX_PAYLOAD_LEN;
/// Sender and type ids are below this (`vrpn_CONNECTION_MAX_SENDERS`, `..._MAX_TYPES`).
pub const MAX_IDS: usize = 2000;
/// Longest sender or type description payload VRPN accepts (`sizeof(cName)`).
pub const NAME_PAYLOAD_MAX: usize = 100;
/// Longest sender or type name: the payload less the length word and the NUL.
pub const MAX_NAME_LEN: usize = NAME_PAYLOAD_MAX - 4 - 1;

/// System type: a sender id and its name.
pub const SENDER_DESCRIPTION: i32 = -1;
/// System type: a message type id and its name.
pub const TYPE_DESCRIPTION: i32 = -2;
/// System type: the UDP port (in the sender field) and host to send unreliable messages to.
pub const UDP_DESCRIPTION: i32 = -3;
/// System type: the peer asks this side to log (mode in the sender field, file names in the body).
pub const LOG_DESCRIPTION: i32 = -4;
/// System type: a disconnect marker (log files only).
pub const DISCONNECT_MESSAGE: i32 = -5;

/// The tracker position and orientation report type.
pub const POS_QUAT_TYPE: &str = "vrpn_Tracker Pos_Quat";
/// Bytes of a [`POS_QUAT_TYPE`] payload.
pub const POS_QUAT_LEN: usize = 64;
/// The keep-alive request a client device sends (`vrpn_BaseClass`: zero-length payload, from the
/// device's sender); the server's device of that name answers with a [`PONG_TYPE`].
pub const PING_TYPE: &str = "vrpn_Base ping_message";
/// The answer to a [`PING_TYPE`] (zero-length payload, from the server device's sender).
pub const PONG_TYPE: &str = "vrpn_Base pong_message";
/// The sender every connection registers first (`vrpn_CONTROL`).
pub const CONTROL_SENDER: &str = "VRPN Control";
/// The four local notification types every connection registers first, in order.
pub const CONTROL_TYPES: [&str; 4] = [
    "VRPN_Connection_Got_First_Connection",
    "VRPN_Connection_Got_Connection",
    "VRPN_Connection_Dropped_Connection",
    "VRPN_Connection_Dropped_Last_Connection",
];
/// Largest |coordinate| of a report accepted, metres (1 km; anything larger is garbage).
pub const MAX_POSITION_M: f64 = 1000.0;
/// A report quaternion is near unit when its norm is within this of 1 (Vicon Tracker and Motive
/// send unit quaternions; 10 % off is garbage, not rounding).
pub const MAX_QUAT_NORM_ERROR: f64 = 0.1;

/// `len` rounded up to the alignment.
pub const fn padded(len: usize) -> usize {
    len.div_ceil(ALIGN) * ALIGN
}

/// Why bytes are not a valid cookie or message.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum VrpnError {
    /// More bytes are needed (not an error of the stream: wait for them).
    #[error("incomplete: {needed} bytes needed, {have} present")]
    Truncated {
        /// Bytes the item needs in all.
        needed: usize,
        /// Bytes present.
        have: usize,
    },
    /// The cookie does not start with the VRPN 07 magic.
    #[error("not a VRPN 07.xx cookie")]
    BadCookie,
    /// The cookie's log mode is not '0'..'3'.
    #[error("cookie log mode byte {0:#04x} is not '0'..'3'")]
    BadLogMode(u8),
    /// The length word is shorter than the header.
    #[error("message length {0} is shorter than the 24-byte header")]
    BadLength(u32),
    /// The length word claims more than the largest payload.
    #[error("message length {0} exceeds the {MAX_MESSAGE_LEN}-byte limit")]
    TooLong(u32),
    /// The microseconds of the time stamp are 1e6 or more.
    #[error("time stamp microseconds {0} out of range")]
    BadTime(u32),
    /// A described sender or type id is negative or not below 2000.
    #[error("described id {0} out of range 0..2000")]
    BadId(i32),
    /// A sender or type description is malformed.
    #[error("bad name description: {0}")]
    BadName(&'static str),
    /// A tracker report payload is not 64 bytes.
    #[error("tracker report payload is {0} bytes, not 64")]
    BadReportLength(usize),
    /// A tracker report's sensor id is negative.
    #[error("tracker report sensor {0} is negative")]
    BadSensor(i32),
    /// A tracker report has a NaN or infinite number.
    #[error("tracker report has a non-finite number")]
    NotFinite,
    /// A tracker report position is beyond 1 km (or the configured bound).
    #[error("tracker report position out of range")]
    OutOfRange,
    /// A tracker report quaternion is far from unit norm.
    #[error("tracker report quaternion norm {0} is not near 1")]
    BadQuaternion(f64),
}

impl VrpnError {
    /// The bytes are fine so far, only incomplete.
    pub fn is_truncated(&self) -> bool {
        matches!(self, VrpnError::Truncated { .. })
    }

    /// After this error the stream cannot be read on (the message boundary is unknown, or the
    /// peer is not speaking VRPN): drop the connection.
    pub fn loses_framing(&self) -> bool {
        matches!(
            self,
            VrpnError::BadCookie
                | VrpnError::BadLogMode(_)
                | VrpnError::BadLength(_)
                | VrpnError::TooLong(_)
        )
    }
}

/// Why a message could not be encoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// The output buffer is too small.
    #[error("output buffer holds {have} bytes, the message needs {needed}")]
    BufferTooSmall {
        /// Bytes the message needs.
        needed: usize,
        /// Bytes the buffer has.
        have: usize,
    },
    /// The payload exceeds [`MAX_PAYLOAD_LEN`].
    #[error("payload of {0} bytes exceeds {MAX_PAYLOAD_LEN}")]
    PayloadTooLong(usize),
    /// A name exceeds [`MAX_NAME_LEN`] bytes or contains a NUL.
    #[error("name of {0} bytes is longer than {MAX_NAME_LEN} or contains a NUL")]
    BadName(usize),
    /// A described id is outside `0..2000`.
    #[error("described id {0} out of range 0..2000")]
    BadId(i32),
    /// The microseconds are 1e6 or more.
    #[error("time stamp microseconds {0} out of range")]
    BadTime(u32),
}

/// A sender's time stamp (`struct timeval` on the wire).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Timestamp {
    /// Seconds (of the sender's clock, normally the Unix epoch).
    pub sec: u32,
    /// Microseconds, below 1_000_000.
    pub usec: u32,
}

impl Timestamp {
    /// The time stamp in nanoseconds.
    pub fn as_ns(&self) -> u64 {
        u64::from(self.sec) * 1_000_000_000 + u64::from(self.usec) * 1_000
    }

    /// The current wall-clock time (what a VRPN sender stamps with).
    pub fn now() -> Timestamp {
        let since = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default();
        Timestamp {
            // Wraps in 2106, as VRPN's 32-bit field does.
            sec: since.as_secs() as u32,
            usec: since.subsec_micros(),
        }
    }
}

/// What a message says.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MessageBody<'a> {
    /// The sender's id `id` is named `name`.
    SenderDescription {
        /// The described id.
        id: i32,
        /// Its name.
        name: &'a str,
    },
    /// The sender's message type `id` is named `name`.
    TypeDescription {
        /// The described id.
        id: i32,
        /// Its name.
        name: &'a str,
    },
    /// Send unreliable messages to UDP `host:port`.
    UdpDescription {
        /// The UDP port.
        port: i32,
        /// The host (text up to the first NUL).
        host: &'a [u8],
    },
    /// The peer asks for logging.
    LogDescription {
        /// Log mode bits.
        mode: i32,
        /// The raw payload (lengths and file names).
        payload: &'a [u8],
    },
    /// A disconnect marker.
    Disconnect,
    /// A system message of a type this module does not know (ignored by VRPN too).
    System {
        /// The (negative) type id.
        type_id: i32,
        /// The header's sender field.
        sender: i32,
        /// The payload.
        payload: &'a [u8],
    },
    /// A user message (tracker report, button, ...), in the sender's id numbering.
    User {
        /// The sender's type id.
        type_id: i32,
        /// The sender's sender id.
        sender: i32,
        /// The payload (padding excluded).
        payload: &'a [u8],
    },
}

/// One decoded message; borrows the input bytes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Message<'a> {
    /// The sender's time stamp.
    pub time: Timestamp,
    /// The header's sequence number.
    pub seq: u32,
    /// What it says.
    pub body: MessageBody<'a>,
}

/// A decoded cookie.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Cookie {
    /// The peer's minor version (the two digits after `07.`; 0 if not digits).
    pub minor: u8,
    /// The log mode the peer asks for (0..=3).
    pub log_mode: u8,
}

/// The 24-byte cookie this side sends, asking the peer for `log_mode` (clamped to 0..=3).
pub fn encode_cookie(log_mode: u8) -> [u8; COOKIE_SIZE] {
    let mut cookie = [0u8; COOKIE_SIZE];
    cookie[..MAGIC_LEN].copy_from_slice(MAGIC);
    cookie[MAGIC_LEN] = b' ';
    cookie[MAGIC_LEN + 1] = b' ';
    cookie[COOKIE_LOG_MODE_AT] = b'0' + log_mode.min(MAX_LOG_MODE);
    cookie
}

/// Checks a peer's cookie (the first [`COOKIE_SIZE`] bytes of `bytes`).
pub fn check_cookie(bytes: &[u8]) -> Result<Cookie, VrpnError> {
    let Some(cookie) = bytes.get(..COOKIE_SIZE) else {
        return Err(VrpnError::Truncated {
            needed: COOKIE_SIZE,
            have: bytes.len(),
        });
    };
    if !cookie.starts_with(MAGIC_MAJOR) {
        return Err(VrpnError::BadCookie);
    }
    let minor_digits = &cookie[MAGIC_MAJOR.len()..MAGIC_LEN];
    let minor = if minor_digits.iter().all(u8::is_ascii_digit) {
        minor_digits
            .iter()
            .fold(0u8, |n, d| n.saturating_mul(10).saturating_add(d - b'0'))
    } else {
        0
    };
    let mode = cookie[COOKIE_LOG_MODE_AT];
    if !(b'0'..=b'0' + MAX_LOG_MODE).contains(&mode) {
        return Err(VrpnError::BadLogMode(mode));
    }
    Ok(Cookie {
        minor,
        log_mode: mode - b'0',
    })
}

fn be_u32(bytes: &[u8], at: usize) -> u32 {
    let mut word = [0u8; 4];
    // Callers check lengths first; a short slice reads as zeros rather than panicking.
    if let Some(src) = bytes.get(at..at + 4) {
        word.copy_from_slice(src);
    }
    u32::from_be_bytes(word)
}

fn be_i32(bytes: &[u8], at: usize) -> i32 {
    be_u32(bytes, at) as i32
}

fn be_f64(bytes: &[u8], at: usize) -> f64 {
    let mut word = [0u8; 8];
    if let Some(src) = bytes.get(at..at + 8) {
        word.copy_from_slice(src);
    }
    f64::from_be_bytes(word)
}

/// Bytes the message starting at `bytes` occupies on the wire (header, payload, padding), from
/// its length word alone. [`VrpnError::Truncated`] while fewer than 4 bytes are present.
pub fn frame_len(bytes: &[u8]) -> Result<usize, VrpnError> {
    if bytes.len() < 4 {
        return Err(VrpnError::Truncated {
            needed: 4,
            have: bytes.len(),
        });
    }
    let len = be_u32(bytes, 0);
    let total = len as usize;
    if total < HEADER_LEN {
        return Err(VrpnError::BadLength(len));
    }
    if total > MAX_MESSAGE_LEN {
        return Err(VrpnError::TooLong(len));
    }
    Ok(HEADER_LEN + padded(total - HEADER_LEN))
}

/// Decodes the message at the start of `bytes`; returns it and the bytes it used (padding
/// included), so the next message starts there. Never reads past `bytes`, never allocates.
pub fn decode(bytes: &[u8]) -> Result<(Message<'_>, usize), VrpnError> {
    let used = frame_len(bytes)?;
    if bytes.len() < used {
        return Err(VrpnError::Truncated {
            needed: used,
            have: bytes.len(),
        });
    }
    let payload_len = be_u32(bytes, 0) as usize - HEADER_LEN;
    let time = Timestamp {
        sec: be_u32(bytes, 4),
        usec: be_u32(bytes, 8),
    };
    if time.usec >= 1_000_000 {
        return Err(VrpnError::BadTime(time.usec));
    }
    let sender = be_i32(bytes, 12);
    let type_id = be_i32(bytes, 16);
    let seq = be_u32(bytes, 20);
    let payload = &bytes[HEADER_LEN..HEADER_LEN + payload_len];
    let body = match type_id {
        SENDER_DESCRIPTION => MessageBody::SenderDescription {
            id: described_id(sender)?,
            name: decode_name(payload)?,
        },
        TYPE_DESCRIPTION => MessageBody::TypeDescription {
            id: described_id(sender)?,
            name: decode_name(payload)?,
        },
        UDP_DESCRIPTION => {
            let end = payload
                .iter()
                .position(|&b| b == 0)
                .unwrap_or(payload.len());
            MessageBody::UdpDescription {
                port: sender,
                host: &payload[..end],
            }
        }
        LOG_DESCRIPTION => MessageBody::LogDescription {
            mode: sender,
            payload,
        },
        DISCONNECT_MESSAGE => MessageBody::Disconnect,
        t if t < 0 => MessageBody::System {
            type_id: t,
            sender,
            payload,
        },
        t => MessageBody::User {
            type_id: t,
            sender,
            payload,
        },
    };
    Ok((Message { time, seq, body }, used))
}

fn described_id(id: i32) -> Result<i32, VrpnError> {
    if (0..MAX_IDS as i32).contains(&id) {
        Ok(id)
    } else {
        Err(VrpnError::BadId(id))
    }
}

/// The name of a sender or type description payload: `i32 n`, then `n` bytes holding the name
/// and its NUL (as `handle_sender_message` reads it, bounded).
fn decode_name(payload: &[u8]) -> Result<&str, VrpnError> {
    if payload.len() < 4 {
        return Err(VrpnError::BadName("payload shorter than its length word"));
    }
    if payload.len() > NAME_PAYLOAD_MAX {
        return Err(VrpnError::BadName("payload longer than 100 bytes"));
    }
    let n = be_i32(payload, 0);
    if n < 1 || n as usize > payload.len() - 4 {
        return Err(VrpnError::BadName("length word disagrees with the payload"));
    }
    let text = &payload[4..4 + n as usize];
    let end = text.iter().position(|&b| b == 0).unwrap_or(text.len());
    core::str::from_utf8(&text[..end]).map_err(|_| VrpnError::BadName("name is not UTF-8"))
}

fn check_name(name: &str) -> Result<(), EncodeError> {
    if name.len() > MAX_NAME_LEN || name.as_bytes().contains(&0) {
        Err(EncodeError::BadName(name.len()))
    } else {
        Ok(())
    }
}

/// Encodes `message` into `out`; returns the bytes written (header, payload, zero padding).
pub fn encode(message: &Message<'_>, out: &mut [u8]) -> Result<usize, EncodeError> {
    if message.time.usec >= 1_000_000 {
        return Err(EncodeError::BadTime(message.time.usec));
    }
    let (type_id, sender, payload_len) = match message.body {
        MessageBody::SenderDescription { id, name } | MessageBody::TypeDescription { id, name } => {
            check_name(name)?;
            if !(0..MAX_IDS as i32).contains(&id) {
                return Err(EncodeError::BadId(id));
            }
            let type_id = if matches!(message.body, MessageBody::SenderDescription { .. }) {
                SENDER_DESCRIPTION
            } else {
                TYPE_DESCRIPTION
            };
            (type_id, id, 4 + name.len() + 1)
        }
        MessageBody::UdpDescription { port, host } => (UDP_DESCRIPTION, port, host.len() + 1),
        MessageBody::LogDescription { mode, payload } => (LOG_DESCRIPTION, mode, payload.len()),
        MessageBody::Disconnect => (DISCONNECT_MESSAGE, 0, 0),
        MessageBody::System {
            type_id,
            sender,
            payload,
        }
        | MessageBody::User {
            type_id,
            sender,
            payload,
        } => (type_id, sender, payload.len()),
    };
    if payload_len > MAX_PAYLOAD_LEN {
        return Err(EncodeError::PayloadTooLong(payload_len));
    }
    let total = HEADER_LEN + padded(payload_len);
    let Some(out) = out.get_mut(..total) else {
        return Err(EncodeError::BufferTooSmall {
            needed: total,
            have: out.len(),
        });
    };
    out.fill(0);
    out[0..4].copy_from_slice(&((HEADER_LEN + payload_len) as u32).to_be_bytes());
    out[4..8].copy_from_slice(&message.time.sec.to_be_bytes());
    out[8..12].copy_from_slice(&message.time.usec.to_be_bytes());
    out[12..16].copy_from_slice(&sender.to_be_bytes());
    out[16..20].copy_from_slice(&type_id.to_be_bytes());
    out[20..24].copy_from_slice(&message.seq.to_be_bytes());
    let payload = &mut out[HEADER_LEN..HEADER_LEN + payload_len];
    match message.body {
        MessageBody::SenderDescription { name, .. } | MessageBody::TypeDescription { name, .. } => {
            payload[..4].copy_from_slice(&((name.len() + 1) as i32).to_be_bytes());
            payload[4..4 + name.len()].copy_from_slice(name.as_bytes());
            // The NUL is already there (out was zeroed).
        }
        MessageBody::UdpDescription { host, .. } => payload[..host.len()].copy_from_slice(host),
        MessageBody::LogDescription { payload: p, .. }
        | MessageBody::System { payload: p, .. }
        | MessageBody::User { payload: p, .. } => payload.copy_from_slice(p),
        MessageBody::Disconnect => {}
    }
    Ok(total)
}

/// A `vrpn_Tracker Pos_Quat` report: one sensor's position and orientation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PosQuat {
    /// The sensor (rigid body index within the tracker; 0 for Motive and Vicon Tracker).
    pub sensor: i32,
    /// Position, metres.
    pub pos: [f64; 3],
    /// Orientation quaternion in VRPN's `x, y, z, w` order.
    pub quat_xyzw: [f64; 4],
}

impl PosQuat {
    /// Decodes a report payload (exactly 64 bytes), refusing a negative sensor, non-finite
    /// numbers, positions beyond [`MAX_POSITION_M`] and quaternions far from unit norm
    /// ([`PosQuat::read`] then [`PosQuat::check`]).
    pub fn decode(payload: &[u8]) -> Result<PosQuat, VrpnError> {
        let report = PosQuat::read(payload)?;
        report.check(MAX_POSITION_M)?;
        Ok(report)
    }

    /// Reads a report payload (exactly 64 bytes, a sensor that is not negative) without judging
    /// its numbers: a client that knows the sensor can flag that one body when they are bad
    /// ([`PosQuat::check`]) instead of losing track of which body the report was.
    pub fn read(payload: &[u8]) -> Result<PosQuat, VrpnError> {
        if payload.len() != POS_QUAT_LEN {
            return Err(VrpnError::BadReportLength(payload.len()));
        }
        let sensor = be_i32(payload, 0);
        if sensor < 0 {
            return Err(VrpnError::BadSensor(sensor));
        }
        let pos = [be_f64(payload, 8), be_f64(payload, 16), be_f64(payload, 24)];
        let quat_xyzw = [
            be_f64(payload, 32),
            be_f64(payload, 40),
            be_f64(payload, 48),
            be_f64(payload, 56),
        ];
        Ok(PosQuat {
            sensor,
            pos,
            quat_xyzw,
        })
    }

    /// Whether the report's pose is usable: every number finite, every coordinate within
    /// `max_position_m` (at most [`MAX_POSITION_M`]), the quaternion's norm within
    /// [`MAX_QUAT_NORM_ERROR`] of 1.
    pub fn check(&self, max_position_m: f64) -> Result<(), VrpnError> {
        if !self
            .pos
            .iter()
            .chain(&self.quat_xyzw)
            .all(|v| v.is_finite())
        {
            return Err(VrpnError::NotFinite);
        }
        if self
            .pos
            .iter()
            .any(|v| v.abs() > max_position_m.min(MAX_POSITION_M))
        {
            return Err(VrpnError::OutOfRange);
        }
        let norm = self.quat_xyzw.iter().map(|v| v * v).sum::<f64>().sqrt();
        if (norm - 1.0).abs() > MAX_QUAT_NORM_ERROR {
            return Err(VrpnError::BadQuaternion(norm));
        }
        Ok(())
    }

    /// The 64-byte payload, as `vrpn_Tracker::encode_to` writes it (the pad word repeats the
    /// sensor).
    pub fn encode(&self) -> [u8; POS_QUAT_LEN] {
        let mut out = [0u8; POS_QUAT_LEN];
        out[0..4].copy_from_slice(&self.sensor.to_be_bytes());
        out[4..8].copy_from_slice(&self.sensor.to_be_bytes());
        for (i, v) in self.pos.iter().chain(&self.quat_xyzw).enumerate() {
            out[8 + 8 * i..16 + 8 * i].copy_from_slice(&v.to_be_bytes());
        }
        out
    }

    /// The orientation as a unit quaternion in the bus's `[w, x, y, z]` order.
    pub fn quaternion_wxyz(&self) -> [f64; 4] {
        let [x, y, z, w] = self.quat_xyzw;
        let norm = (x * x + y * y + z * z + w * w).sqrt();
        if norm > 0.0 && norm.is_finite() {
            [w / norm, x / norm, y / norm, z / norm]
        } else {
            [1.0, 0.0, 0.0, 0.0]
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).
mod tests {
    use super::*;

    /// A big-endian byte builder, to write the documented layouts by hand.
    #[derive(Default)]
    struct Wire(Vec<u8>);
    impl Wire {
        fn u32(mut self, v: u32) -> Self {
            self.0.extend_from_slice(&v.to_be_bytes());
            self
        }
        fn i32(self, v: i32) -> Self {
            self.u32(v as u32)
        }
        fn f64(mut self, v: f64) -> Self {
            self.0.extend_from_slice(&v.to_be_bytes());
            self
        }
        fn bytes(mut self, b: &[u8]) -> Self {
            self.0.extend_from_slice(b);
            self
        }
        fn zeros(mut self, n: usize) -> Self {
            self.0.resize(self.0.len() + n, 0);
            self
        }
    }

    #[test]
    fn the_cookie_is_24_bytes_magic_two_spaces_log_mode_and_nuls() {
        let cookie = encode_cookie(0);
        let mut want = b"vrpn: ver. 07.35  0".to_vec();
        want.resize(24, 0);
        assert_eq!(cookie.to_vec(), want);
        assert_eq!(
            check_cookie(&cookie),
            Ok(Cookie {
                minor: 35,
                log_mode: 0
            })
        );
        assert_eq!(encode_cookie(9)[18], b'3');
    }

    #[test]
    fn another_minor_version_connects_another_major_does_not() {
        let mut other_minor = b"vrpn: ver. 07.31  2".to_vec();
        other_minor.resize(24, 0);
        assert_eq!(
            check_cookie(&other_minor),
            Ok(Cookie {
                minor: 31,
                log_mode: 2
            })
        );
        let mut old = b"vrpn: ver. 06.01  0".to_vec();
        old.resize(24, 0);
        assert_eq!(check_cookie(&old), Err(VrpnError::BadCookie));
        let mut bad_mode = b"vrpn: ver. 07.35  7".to_vec();
        bad_mode.resize(24, 0);
        assert_eq!(check_cookie(&bad_mode), Err(VrpnError::BadLogMode(b'7')));
        assert!(check_cookie(&other_minor[..23]).unwrap_err().is_truncated());
        assert!(check_cookie(b"HTTP/1.1 200 OK\r\n\r\n.....")
            .unwrap_err()
            .loses_framing());
    }

    #[test]
    fn a_sender_description_is_decoded_from_hand_built_bytes() {
        // "Tracker0": strlen 8, n = 9 (with NUL), payload 4 + 9 = 13, len = 24 + 13 = 37,
        // padded payload 16, so 40 bytes on the wire.
        let wire = Wire::default()
            .u32(37)
            .u32(1_700_000_000)
            .u32(123_456)
            .i32(2) // the id being described
            .i32(-1) // SENDER_DESCRIPTION
            .u32(5) // sequence
            .i32(9)
            .bytes(b"Tracker0\0")
            .zeros(3)
            .0;
        assert_eq!(wire.len(), 40);
        assert_eq!(frame_len(&wire), Ok(40));
        let (message, used) = decode(&wire).unwrap();
        assert_eq!(used, 40);
        assert_eq!(
            message,
            Message {
                time: Timestamp {
                    sec: 1_700_000_000,
                    usec: 123_456
                },
                seq: 5,
                body: MessageBody::SenderDescription {
                    id: 2,
                    name: "Tracker0"
                },
            }
        );
        // And the encoder writes exactly these bytes.
        let mut out = [0xAAu8; 64];
        assert_eq!(encode(&message, &mut out), Ok(40));
        assert_eq!(&out[..40], &wire[..]);
    }

    #[test]
    fn a_pos_quat_report_is_decoded_from_hand_built_bytes_in_xyzw_order() {
        let yaw = std::f64::consts::FRAC_PI_2;
        let (s, c) = ((yaw / 2.0).sin(), (yaw / 2.0).cos());
        let wire = Wire::default()
            .u32(24 + 64)
            .u32(1_700_000_001)
            .u32(999_999)
            .i32(3) // sender id (server's numbering)
            .i32(7) // type id (server's numbering)
            .u32(42)
            .i32(1) // sensor
            .i32(1) // pad (VRPN repeats the sensor)
            .f64(1.5)
            .f64(-0.25)
            .f64(0.08)
            .f64(0.0) // x
            .f64(0.0) // y
            .f64(s) // z
            .f64(c) // w
            .0;
        assert_eq!(wire.len(), 88);
        let (message, used) = decode(&wire).unwrap();
        assert_eq!(used, 88);
        assert_eq!(message.time.as_ns(), 1_700_000_001_999_999_000);
        let MessageBody::User {
            type_id,
            sender,
            payload,
        } = message.body
        else {
            panic!("not a user message: {message:?}");
        };
        assert_eq!((type_id, sender, message.seq), (7, 3, 42));
        let report = PosQuat::decode(payload).unwrap();
        assert_eq!(report.sensor, 1);
        assert_eq!(report.pos, [1.5, -0.25, 0.08]);
        assert_eq!(report.quat_xyzw, [0.0, 0.0, s, c]);
        let wxyz = report.quaternion_wxyz();
        for (got, want) in wxyz.iter().zip([c, 0.0, 0.0, s]) {
            assert!((got - want).abs() < 1e-15, "{wxyz:?}");
        }
        assert_eq!(&report.encode()[..], payload);
    }

    #[test]
    fn every_body_kind_round_trips() {
        let time = Timestamp { sec: 9, usec: 8 };
        let report = PosQuat {
            sensor: 4,
            pos: [0.1, 0.2, 0.3],
            quat_xyzw: [0.0, 0.0, 0.0, 1.0],
        }
        .encode();
        let bodies = [
            MessageBody::SenderDescription {
                id: 0,
                name: CONTROL_SENDER,
            },
            MessageBody::TypeDescription {
                id: 1999,
                name: POS_QUAT_TYPE,
            },
            MessageBody::UdpDescription {
                port: 40000,
                host: b"192.168.10.1",
            },
            MessageBody::LogDescription {
                mode: 1,
                payload: &[0, 0, 0, 1, 0, 0, 0, 0, b'a', 0, 0],
            },
            MessageBody::Disconnect,
            MessageBody::System {
                type_id: -9,
                sender: 1,
                payload: b"xyz",
            },
            MessageBody::User {
                type_id: 5,
                sender: 1,
                payload: &report,
            },
            MessageBody::User {
                type_id: 0,
                sender: 0,
                payload: &[],
            },
        ];
        let mut stream = Vec::new();
        for (seq, body) in bodies.iter().enumerate() {
            let message = Message {
                time,
                seq: seq as u32,
                body: *body,
            };
            let mut out = [0u8; 256];
            let len = encode(&message, &mut out).unwrap();
            assert_eq!(len % ALIGN, 0);
            let (back, used) = decode(&out[..len]).unwrap();
            assert_eq!((back, used), (message, len));
            stream.extend_from_slice(&out[..len]);
        }
        // Back to back in one buffer, as on a TCP stream.
        let mut at = 0;
        let mut n = 0;
        while at < stream.len() {
            let (message, used) = decode(&stream[at..]).unwrap();
            assert_eq!(message.body, bodies[n]);
            at += used;
            n += 1;
        }
        assert_eq!(n, bodies.len());
    }

    #[test]
    fn lengths_are_never_trusted() {
        let header = |len: u32| Wire::default().u32(len).u32(0).u32(0).i32(0).i32(0).u32(0);
        assert_eq!(frame_len(&header(23).0), Err(VrpnError::BadLength(23)));
        assert_eq!(frame_len(&header(0).0), Err(VrpnError::BadLength(0)));
        assert_eq!(
            frame_len(&header(u32::MAX).0),
            Err(VrpnError::TooLong(u32::MAX))
        );
        assert_eq!(
            frame_len(&header(MAX_MESSAGE_LEN as u32 + 1).0),
            Err(VrpnError::TooLong(MAX_MESSAGE_LEN as u32 + 1))
        );
        assert!(VrpnError::TooLong(0).loses_framing());
        // A length that claims more than is present is only incomplete.
        assert_eq!(
            decode(&header(24 + 64).0),
            Err(VrpnError::Truncated {
                needed: 88,
                have: 24
            })
        );
        // Name length words that lie.
        let name = |n: i32, text: &[u8]| {
            let payload = Wire::default().i32(n).bytes(text).0;
            let len = 24 + payload.len() as u32;
            let mut w = Wire::default()
                .u32(len)
                .u32(0)
                .u32(0)
                .i32(1)
                .i32(SENDER_DESCRIPTION)
                .u32(0)
                .bytes(&payload);
            let pad = padded(payload.len()) - payload.len();
            w = w.zeros(pad);
            decode(&w.0).map(|(m, _)| match m.body {
                MessageBody::SenderDescription { id, name } => (id, name.to_owned()),
                other => panic!("not a sender description: {other:?}"),
            })
        };
        assert!(matches!(name(50, b"ab\0"), Err(VrpnError::BadName(_))));
        assert!(matches!(name(0, b"ab\0"), Err(VrpnError::BadName(_))));
        assert!(matches!(name(-3, b"ab\0"), Err(VrpnError::BadName(_))));
        assert!(matches!(name(2, &[0xff, 0]), Err(VrpnError::BadName(_))));
        assert!(matches!(name(97, &[b'a'; 97]), Err(VrpnError::BadName(_))));
        assert_eq!(name(3, b"ab\0"), Ok((1, "ab".to_owned())));
        // Content errors keep the framing.
        assert!(!VrpnError::BadName("x").loses_framing());
        // A bad id and a bad time.
        let bad_id = Wire::default()
            .u32(24 + 7)
            .u32(0)
            .u32(0)
            .i32(2000)
            .i32(TYPE_DESCRIPTION)
            .u32(0)
            .i32(3)
            .bytes(b"ab\0")
            .zeros(1)
            .0;
        assert_eq!(decode(&bad_id), Err(VrpnError::BadId(2000)));
        let bad_time = Wire::default()
            .u32(24)
            .u32(0)
            .u32(1_000_000)
            .i32(0)
            .i32(0)
            .u32(0)
            .0;
        assert_eq!(decode(&bad_time), Err(VrpnError::BadTime(1_000_000)));
    }

    #[test]
    fn bad_reports_are_errors() {
        let good = PosQuat {
            sensor: 0,
            pos: [1.0, 2.0, 3.0],
            quat_xyzw: [0.0, 0.0, 0.0, 1.0],
        };
        assert_eq!(PosQuat::decode(&good.encode()), Ok(good));
        assert_eq!(
            PosQuat::decode(&good.encode()[..56]),
            Err(VrpnError::BadReportLength(56))
        );
        let with = |f: &dyn Fn(&mut PosQuat)| {
            let mut r = good;
            f(&mut r);
            PosQuat::decode(&r.encode())
        };
        assert_eq!(with(&|r| r.sensor = -1), Err(VrpnError::BadSensor(-1)));
        assert_eq!(with(&|r| r.pos[1] = f64::NAN), Err(VrpnError::NotFinite));
        assert_eq!(
            with(&|r| r.quat_xyzw[3] = f64::INFINITY),
            Err(VrpnError::NotFinite)
        );
        assert_eq!(with(&|r| r.pos[2] = 1e4), Err(VrpnError::OutOfRange));
        assert_eq!(
            with(&|r| r.quat_xyzw = [0.0; 4]),
            Err(VrpnError::BadQuaternion(0.0))
        );
        assert_eq!(
            with(&|r| r.quat_xyzw = [0.0, 0.0, 0.0, 2.0]),
            Err(VrpnError::BadQuaternion(2.0))
        );
        // Read without judging the numbers, then checked against a bound of the caller's.
        let far = PosQuat {
            pos: [50.0, 0.0, 0.0],
            ..good
        };
        assert_eq!(PosQuat::read(&far.encode()), Ok(far));
        assert_eq!(far.check(MAX_POSITION_M), Ok(()));
        assert_eq!(far.check(20.0), Err(VrpnError::OutOfRange));
        let nan = PosQuat {
            pos: [f64::NAN, 0.0, 0.0],
            ..good
        };
        assert!(PosQuat::read(&nan.encode()).is_ok());
        assert_eq!(
            PosQuat::read(&good.encode()[..8]),
            Err(VrpnError::BadReportLength(8))
        );
        // Slightly off unit norm is normalised.
        let q = with(&|r| r.quat_xyzw = [0.0, 0.0, 0.0, 1.01])
            .unwrap()
            .quaternion_wxyz();
        assert_eq!(q, [1.0, 0.0, 0.0, 0.0]);
    }

    #[test]
    fn the_encoder_refuses_what_vrpn_would() {
        let time = Timestamp::default();
        let long = "x".repeat(MAX_NAME_LEN + 1);
        let mut out = [0u8; 256];
        let desc = |id, name| Message {
            time,
            seq: 0,
            body: MessageBody::SenderDescription { id, name },
        };
        assert_eq!(
            encode(&desc(0, &long), &mut out),
            Err(EncodeError::BadName(96))
        );
        assert_eq!(
            encode(&desc(0, &long[..MAX_NAME_LEN]), &mut out),
            Ok(HEADER_LEN + padded(NAME_PAYLOAD_MAX))
        );
        assert_eq!(
            encode(&desc(-1, "a"), &mut out),
            Err(EncodeError::BadId(-1))
        );
        assert_eq!(
            encode(&desc(0, "a"), &mut out[..20]),
            Err(EncodeError::BufferTooSmall {
                needed: 32,
                have: 20
            })
        );
        let bad_time = Message {
            time: Timestamp {
                sec: 0,
                usec: 2_000_000,
            },
            ..desc(0, "a")
        };
        assert_eq!(
            encode(&bad_time, &mut out),
            Err(EncodeError::BadTime(2_000_000))
        );
    }

    #[test]
    fn no_prefix_and_no_garbage_makes_the_decoder_panic() {
        let mut stream = Vec::new();
        let mut out = [0u8; 128];
        for (seq, body) in [
            MessageBody::TypeDescription {
                id: 3,
                name: POS_QUAT_TYPE,
            },
            MessageBody::User {
                type_id: 3,
                sender: 0,
                payload: &PosQuat {
                    sensor: 0,
                    pos: [0.0; 3],
                    quat_xyzw: [0.0, 0.0, 0.0, 1.0],
                }
                .encode(),
            },
        ]
        .into_iter()
        .enumerate()
        {
            let len = encode(
                &Message {
                    time: Timestamp::default(),
                    seq: seq as u32,
                    body,
                },
                &mut out,
            )
            .unwrap();
            stream.extend_from_slice(&out[..len]);
        }
        for end in 0..stream.len() {
            let _ = decode(&stream[..end]);
            let _ = decode(&stream[end..]);
            let _ = check_cookie(&stream[end..]);
        }
        // Deterministic pseudo-random garbage (xorshift), including mutated valid messages.
        let mut x = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        for _ in 0..20_000 {
            let mut bytes = stream.clone();
            let flips = (next() % 8) as usize;
            for _ in 0..flips {
                let i = (next() as usize) % bytes.len();
                bytes[i] = next() as u8;
            }
            let cut = (next() as usize) % (bytes.len() + 1);
            let mut at = 0;
            while let Ok((m, used)) = decode(&bytes[at..cut]) {
                if let MessageBody::User { payload, .. } = m.body {
                    let _ = PosQuat::decode(payload);
                }
                at += used;
            }
        }
    }
}
