//! Messages described once: a `#[repr(C)]` payload struct with `#[derive(Message)]` is the
//! one description of its ROS 2 type name, its `ros2msg` schema text and its CDR encoding
//! both ways.
//!
//! - [`cdr`]: the CDR (XCDR1 little-endian) writer and reader.
//! - [`Message`]: a type name, a schema text ([`schema`]: built at compile time, dependencies
//!   concatenated in the ROS 2 form), [`Message::encode`] into a reused buffer (no allocation
//!   once it has grown) and [`Message::decode`], which never panics on bad input.
//! - [`field`]: what a field can be: primitives, `[T; N]`, nested messages, NUL-padded texts
//!   (`#[msg(string)]`) and arrays whose first `count` elements are in use
//!   (`#[msg(sequence(len = count))]`).
//! - [`MsgEnum`]: a `#[repr(u32)]` enum stored as a `u32` code: `#[derive(MsgEnum)]` writes
//!   its `TryFrom<u32>`, its `as_str` and its ROS constants (`uint32 MODE_RUN=0`), which a
//!   message lists with `#[msg(constants = Enum)]`.
//!
//! What the derive reads: the field order and names, each field's ROS type from its Rust type
//! (`u32` is `uint32`, `[f64; 3]` is `float64[3]`, a message is its type name), the comments
//! from the doc comments (markdown links and code marks dropped), and `#[msg(...)]` only
//! where the Rust type cannot say it:
//!
//! | attribute | on | meaning |
//! |---|---|---|
//! | `name = "pkg/msg/Name"` | struct | the ROS 2 type name (required) |
//! | `constants = Enum` | struct | the [`MsgEnum`]'s codes as constant lines |
//! | `constant = PATH` | struct | one integer constant (`int64 NO_FOCAL=-1`), named as the path's last segment |
//! | `string` | `[u8; N]` field | a CDR `string` of the NUL-padded text ([`field::Text`]) |
//! | `sequence(len = field)` | `[T; N]` field | a CDR sequence of the first `field` elements ([`field::Sequence`]) |
//! | `default_if_absent` | a last field | added after data was written: data that ends before the field (an older file) reads as the struct's `Default` value of it; the fields after it must be `default_if_absent` too; data cut inside it is still an error |
//! | `prefix = "MODE_"` | enum | the prefix of its constants' names |
//!
//! ```
//! use onav_msg::{Message, MsgEnum};
//!
//! /// How the lamp is lit.
//! #[derive(Clone, Copy, Debug, PartialEq, MsgEnum)]
//! #[msg(prefix = "LIGHT_")]
//! #[repr(u32)]
//! pub enum Light {
//!     /// Off.
//!     Off = 0,
//!     /// Steady.
//!     Steady = 1,
//!     /// Blinking.
//!     SlowBlink = 2,
//! }
//!
//! /// A lamp of the lab.
//! #[derive(Clone, Copy, Debug, Default, PartialEq, Message)]
//! #[msg(name = "lab_msgs/msg/Lamp", constants = Light)]
//! pub struct Lamp {
//!     /// Lamp name, NUL padded.
//!     #[msg(string)]
//!     pub name: [u8; 16],
//!     /// A [`Light`] code.
//!     pub light: u32,
//!     /// Colour, `[r, g, b]`.
//!     pub rgb: [f64; 3],
//! }
//!
//! assert_eq!(Lamp::TYPE_NAME, "lab_msgs/msg/Lamp");
//! assert_eq!(
//!     Lamp::SCHEMA_TEXT,
//!     concat!(
//!         "# A lamp of the lab.\n\n",
//!         "uint32 LIGHT_OFF=0\nuint32 LIGHT_STEADY=1\nuint32 LIGHT_SLOW_BLINK=2\n\n",
//!         "# Lamp name, NUL padded.\nstring name\n",
//!         "# A Light code.\nuint32 light\n",
//!         "# Colour, [r, g, b].\nfloat64[3] rgb\n",
//!     )
//! );
//! assert_eq!(Light::try_from(2), Ok(Light::SlowBlink));
//! assert_eq!(Light::SlowBlink.as_str(), "slow_blink");
//!
//! let mut lamp = Lamp { light: Light::Steady as u32, rgb: [1.0, 0.1 + 0.2, 0.0], ..Lamp::default() };
//! onav_msg::text::store(&mut lamp.name, "desk");
//! let mut buf = Vec::new();
//! lamp.encode(&mut buf);
//! assert_eq!(Lamp::decode(&buf), Ok(lamp));
//! assert!(Lamp::decode(&buf[..buf.len() - 1]).is_err());
//! ```

#![cfg_attr(test, allow(clippy::unwrap_used))]

// The derive's code names `::onav_msg`, in this crate's own tests too.
extern crate self as onav_msg;

pub mod cdr;
pub mod field;
pub mod schema;
pub mod text;

pub use cdr::{CdrError, CdrReader, CdrWriter};
pub use field::{Element, Field, Scalar};
pub use onav_msg_derive::{Message, MsgEnum};
pub use schema::{Constant, Definition};

/// A message: a ROS 2 type with a schema text and a CDR encoding, described once by
/// `#[derive(Message)]` (see the [crate docs](crate)).
pub trait Message: Field {
    /// Its own definition: its lines, and through its fields the messages it uses.
    const DEFINITION: Definition;
    /// The ROS 2 type name (`onav_msgs/msg/MocapFrame`), the MCAP schema name.
    const TYPE_NAME: &'static str = Self::DEFINITION.name;
    /// The full `ros2msg` schema text, dependencies concatenated ([`schema`]).
    const SCHEMA_TEXT: &'static str;

    /// Writes the fields one after the other (the top level of [`Message::encode`]).
    fn write_fields(&self, w: &mut CdrWriter<'_>);

    /// Writes the CDR message into `buf` (cleared first; reuse it: once it has grown to the
    /// largest message, encoding allocates nothing).
    #[inline]
    fn encode(&self, buf: &mut Vec<u8>) {
        let mut w = CdrWriter::new(buf);
        // Once, for the whole message, with room for the last block's slack.
        w.reserve(self.size_hint() + cdr::BLOCK_LEN);
        self.write_fields(&mut w);
    }

    /// Reads a CDR message, bit for bit; bad input is an error, never a panic.
    #[inline]
    fn decode(data: &[u8]) -> Result<Self, DecodeError> {
        let mut r = CdrReader::new(data).map_err(DecodeError::cdr(Self::TYPE_NAME))?;
        <Self as Field>::read(&mut r, Self::TYPE_NAME)
    }
}

/// A `#[repr(u32)]` enum carried as a `u32` code (payloads store the code, so shared memory
/// never holds an invalid enum); `#[derive(MsgEnum)]` writes it with `TryFrom<u32>` and an
/// inherent `as_str` (the snake_case name of the variant).
pub trait MsgEnum: Copy + TryFrom<u32, Error = UnknownCode> + 'static {
    /// One ROS constant per variant: `uint32 PREFIX_VARIANT=code`.
    const CONSTANTS: &'static [Constant];
    /// The code.
    fn code(self) -> u32;
}

/// A `u32` code that names no variant of the enum it was read as.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown code {0}")]
pub struct UnknownCode(pub u32);

/// Why a CDR message could not be decoded into its type.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The CDR itself is malformed or too short.
    #[error("{schema}: {source}")]
    Cdr {
        /// The message being decoded.
        schema: &'static str,
        /// What was wrong.
        source: CdrError,
    },
    /// A sequence's length is not its count field, or exceeds the array's capacity.
    #[error("{schema}: {count_field} {count} with {len} {field} (at most {capacity})")]
    SequenceLength {
        /// The message being decoded.
        schema: &'static str,
        /// The sequence field.
        field: &'static str,
        /// The field that counts it.
        count_field: &'static str,
        /// The count field's value.
        count: u64,
        /// The sequence's length.
        len: u32,
        /// The array's capacity.
        capacity: usize,
    },
}

impl DecodeError {
    /// Wraps a [`CdrError`] with the name of the message being decoded.
    pub fn cdr(schema: &'static str) -> impl Fn(CdrError) -> DecodeError {
        move |source| DecodeError::Cdr { schema, source }
    }
}
