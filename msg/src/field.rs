//! The field types of a message and their CDR, both ways: primitives ([`Scalar`]), fixed
//! arrays `[T; N]`, nested messages (their [`Field`] is derived with their [`Message`]
//! impl), NUL-padded texts ([`Text`]) and arrays whose first `count` elements are in use
//! ([`Sequence`]).
//!
//! Every field type knows its ROS type ([`Field::TYPE`]), its smallest CDR size (a lying
//! sequence count is refused before any element is read) and its largest (a message that
//! fits in a [`Block`] is written with plain stores, and the buffer is reserved once).
//!
//! [`Message`]: crate::Message

use crate::cdr::{Block, CdrError, CdrReader, CdrWriter};
use crate::schema::{Array, ElementType, FieldType};
use crate::text;
use crate::DecodeError;

mod sealed {
    /// Only the CDR primitives are [`super::Scalar`]s.
    pub trait Sealed {}
}

/// A CDR primitive: fixed size, aligned to its size, stored little-endian.
pub trait Scalar: sealed::Sealed + Copy + Default + PartialEq + core::fmt::Debug + 'static {
    /// The ROS 2 type name (`uint32`, `float64`, ...).
    const ROS_TYPE: &'static str;
    /// Bytes, and alignment.
    const SIZE: usize;
    /// Stores the value in `dst`, exactly [`Scalar::SIZE`] bytes.
    fn put_le(self, dst: &mut [u8]);
    /// Appends the value's bytes (no alignment).
    fn extend_le(self, buf: &mut Vec<u8>);
    /// Writes the value, aligned.
    fn write(self, w: &mut CdrWriter<'_>);
    /// Reads the value, aligned.
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError>;
}

/// An integer [`Scalar`]: the type of a ROS constant (`uint32 MODE_RUN=0`).
pub trait Integer: Scalar {}

/// A field of a message: its ROS type, its CDR size bounds, its encoding both ways.
///
/// Implemented for the [`Scalar`]s, for `[T; N]` of any [`Element`], and by
/// `#[derive(Message)]` for each message.
pub trait Field: Sized {
    /// The ROS type of the field line.
    const TYPE: FieldType;
    /// Smallest CDR size (no padding counted): a lower bound for any encoding of the type.
    const MIN_CDR: usize;
    /// Largest CDR size, padding before every primitive included, wherever it starts.
    const MAX_CDR: usize;

    /// An upper bound of this value's CDR size (less than [`Field::MAX_CDR`] for a sequence
    /// not full).
    #[inline]
    fn size_hint(&self) -> usize {
        Self::MAX_CDR
    }

    /// Writes the value.
    fn write(&self, w: &mut CdrWriter<'_>);

    /// Writes the value into a block; only called when [`Field::MAX_CDR`] fits in what is
    /// left of it (a write past the block panics).
    fn write_block(&self, b: &mut Block<'_>);

    /// Reads a value; errors name `schema`, the message being decoded.
    fn read(r: &mut CdrReader<'_>, schema: &'static str) -> Result<Self, DecodeError>;
}

/// A [`Field`] that can be the element of an array or a sequence: a primitive or a message.
pub trait Element: Field {
    /// Most padding before the first element of an array (its elements add none between
    /// them when they are primitives).
    const PAD: usize = 0;
    /// Most bytes each element adds to an array.
    const STRIDE: usize = Self::MAX_CDR;

    /// Writes the elements of an array, one after the other.
    #[inline]
    fn write_array(values: &[Self], w: &mut CdrWriter<'_>) {
        for v in values {
            v.write(w);
        }
    }

    /// Writes the elements of an array into a block.
    #[inline]
    fn write_array_block(values: &[Self], b: &mut Block<'_>) {
        for v in values {
            v.write_block(b);
        }
    }
}

/// Largest CDR size of an array of `n` elements of `T`.
pub const fn array_max_cdr<T: Element>(n: usize) -> usize {
    if n == 0 {
        0
    } else {
        T::PAD + n * T::STRIDE
    }
}

macro_rules! scalar {
    ($t:ty, $ros:literal, $write:ident, $read:ident) => {
        impl sealed::Sealed for $t {}

        impl Scalar for $t {
            const ROS_TYPE: &'static str = $ros;
            const SIZE: usize = core::mem::size_of::<$t>();
            #[inline(always)]
            fn put_le(self, dst: &mut [u8]) {
                dst.copy_from_slice(&self.to_le_bytes());
            }
            #[inline(always)]
            fn extend_le(self, buf: &mut Vec<u8>) {
                buf.extend_from_slice(&self.to_le_bytes());
            }
            #[inline(always)]
            fn write(self, w: &mut CdrWriter<'_>) {
                w.$write(self);
            }
            #[inline]
            fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
                r.$read()
            }
        }

        scalar_field!($t);
    };
}

macro_rules! scalar_field {
    ($t:ty) => {
        impl Field for $t {
            const TYPE: FieldType = FieldType::primitive(<$t as Scalar>::ROS_TYPE);
            const MIN_CDR: usize = <$t as Scalar>::SIZE;
            const MAX_CDR: usize = 2 * <$t as Scalar>::SIZE - 1;
            #[inline(always)]
            fn write(&self, w: &mut CdrWriter<'_>) {
                Scalar::write(*self, w);
            }
            #[inline(always)]
            fn write_block(&self, b: &mut Block<'_>) {
                b.scalar(*self);
            }
            #[inline]
            fn read(r: &mut CdrReader<'_>, schema: &'static str) -> Result<Self, DecodeError> {
                <$t as Scalar>::read(r).map_err(DecodeError::cdr(schema))
            }
        }

        impl Element for $t {
            const PAD: usize = <$t as Scalar>::SIZE - 1;
            const STRIDE: usize = <$t as Scalar>::SIZE;
            #[inline(always)]
            fn write_array(values: &[Self], w: &mut CdrWriter<'_>) {
                w.scalars(values);
            }
            #[inline(always)]
            fn write_array_block(values: &[Self], b: &mut Block<'_>) {
                b.scalars(values);
            }
        }
    };
}

scalar!(u8, "uint8", u8, u8);
scalar!(i8, "int8", i8, i8);
scalar!(u16, "uint16", u16, u16);
scalar!(i16, "int16", i16, i16);
scalar!(u32, "uint32", u32, u32);
scalar!(i32, "int32", i32, i32);
scalar!(u64, "uint64", u64, u64);
scalar!(i64, "int64", i64, i64);
scalar!(f32, "float32", f32, f32);
scalar!(f64, "float64", f64, f64);

impl sealed::Sealed for bool {}

/// `bool`: one byte, 0 or 1 (any non-zero byte reads as true).
impl Scalar for bool {
    const ROS_TYPE: &'static str = "bool";
    const SIZE: usize = 1;
    #[inline(always)]
    fn put_le(self, dst: &mut [u8]) {
        dst.copy_from_slice(&[u8::from(self)]);
    }
    #[inline(always)]
    fn extend_le(self, buf: &mut Vec<u8>) {
        buf.push(u8::from(self));
    }
    #[inline(always)]
    fn write(self, w: &mut CdrWriter<'_>) {
        w.bool(self);
    }
    #[inline]
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        r.bool()
    }
}

scalar_field!(bool);

impl Integer for u8 {}
impl Integer for i8 {}
impl Integer for u16 {}
impl Integer for i16 {}
impl Integer for u32 {}
impl Integer for i32 {}
impl Integer for u64 {}
impl Integer for i64 {}

/// A fixed-size array: the elements, no count (`float64[3] pos`).
impl<T: Element + Copy + Default, const N: usize> Field for [T; N] {
    const TYPE: FieldType = T::TYPE.with_array(Array::Fixed { len: N });
    const MIN_CDR: usize = N * T::MIN_CDR;
    const MAX_CDR: usize = array_max_cdr::<T>(N);
    #[inline(always)]
    fn write(&self, w: &mut CdrWriter<'_>) {
        T::write_array(self, w);
    }
    #[inline(always)]
    fn write_block(&self, b: &mut Block<'_>) {
        T::write_array_block(self, b);
    }
    #[inline]
    fn read(r: &mut CdrReader<'_>, schema: &'static str) -> Result<Self, DecodeError> {
        let mut out = [T::default(); N];
        for v in &mut out {
            *v = T::read(r, schema)?;
        }
        Ok(out)
    }
}

/// How a field of Rust type `T` is carried: [`Plain`] (as its [`Field`] says) or [`Text`].
pub trait Codec<T> {
    /// The ROS type of the field line.
    const TYPE: FieldType;
    /// Smallest CDR size.
    const MIN_CDR: usize;
    /// Largest CDR size.
    const MAX_CDR: usize;
    /// An upper bound of this value's CDR size.
    fn size_hint(value: &T) -> usize;
    /// Writes the value.
    fn write(value: &T, w: &mut CdrWriter<'_>);
    /// Writes the value into a block ([`Field::write_block`]).
    fn write_block(value: &T, b: &mut Block<'_>);
    /// Reads a value.
    fn read(r: &mut CdrReader<'_>, schema: &'static str) -> Result<T, DecodeError>;
}

/// A field carried as its [`Field`] impl says (no attribute).
#[derive(Clone, Copy, Debug)]
pub struct Plain;

impl<T: Field> Codec<T> for Plain {
    const TYPE: FieldType = T::TYPE;
    const MIN_CDR: usize = T::MIN_CDR;
    const MAX_CDR: usize = T::MAX_CDR;
    #[inline(always)]
    fn size_hint(value: &T) -> usize {
        value.size_hint()
    }
    #[inline(always)]
    fn write(value: &T, w: &mut CdrWriter<'_>) {
        value.write(w);
    }
    #[inline(always)]
    fn write_block(value: &T, b: &mut Block<'_>) {
        value.write_block(b);
    }
    #[inline(always)]
    fn read(r: &mut CdrReader<'_>, schema: &'static str) -> Result<T, DecodeError> {
        T::read(r, schema)
    }
}

/// `#[msg(string)]`: a NUL-padded `[u8; N]` carried as a CDR `string` of its text (up to the
/// first NUL, cut at the last valid UTF-8 character: [`text::text_len`]); read back NUL
/// padded, a longer string cut on a character boundary.
#[derive(Clone, Copy, Debug)]
pub struct Text;

impl<const N: usize> Codec<[u8; N]> for Text {
    const TYPE: FieldType = FieldType {
        element: ElementType::String,
        array: Array::Single,
    };
    /// The length and the NUL of the empty string, as ROS 2 writes it.
    const MIN_CDR: usize = 4 + 1;
    const MAX_CDR: usize = 3 + 4 + N + 1;
    #[inline(always)]
    fn size_hint(_: &[u8; N]) -> usize {
        <Self as Codec<[u8; N]>>::MAX_CDR
    }
    #[inline(always)]
    fn write(value: &[u8; N], w: &mut CdrWriter<'_>) {
        w.text(&value[..text::text_len(value)]);
    }
    #[inline(always)]
    fn write_block(value: &[u8; N], b: &mut Block<'_>) {
        b.fixed_text(value, text::text_len(value));
    }
    #[inline]
    fn read(r: &mut CdrReader<'_>, schema: &'static str) -> Result<[u8; N], DecodeError> {
        Ok(text::stored(r.string().map_err(DecodeError::cdr(schema))?))
    }
}

/// The integer type of a sequence's count field.
pub trait Count: Copy {
    /// The count, widened.
    fn count(self) -> u64;
}

macro_rules! count {
    ($($t:ty),*) => {$(
        impl Count for $t {
            #[inline(always)]
            fn count(self) -> u64 {
                self as u64
            }
        }
    )*};
}

count!(u8, u16, u32, u64, usize);

/// `#[msg(sequence(len = count_field))]`: a `[T; N]` whose first `count_field` elements are
/// in use, carried as a CDR sequence of those elements (`Body[] bodies`).
///
/// Encoding writes the first `min(count, N)` elements (the count field itself is written as
/// it is, where it stands); decoding refuses a sequence whose length is not the count field
/// or exceeds `N`, and leaves the unused elements at their `Default` (the payload's empty
/// value).
#[derive(Clone, Copy, Debug)]
pub struct Sequence;

/// The codec of a field whose length is given by another field ([`Sequence`]).
pub trait CountedCodec<T> {
    /// The ROS type of the field line.
    const TYPE: FieldType;
    /// Smallest CDR size.
    const MIN_CDR: usize;
    /// Largest CDR size.
    const MAX_CDR: usize;
    /// An upper bound of this value's CDR size with `count` elements in use.
    fn size_hint(value: &T, count: u64) -> usize;
    /// Writes the elements in use.
    fn write(value: &T, count: u64, w: &mut CdrWriter<'_>);
    /// Writes the elements in use into a block.
    fn write_block(value: &T, count: u64, b: &mut Block<'_>);
    /// Reads the elements, checked against `count` (the count field, already read).
    fn read(
        r: &mut CdrReader<'_>,
        schema: &'static str,
        count: u64,
        field: &'static str,
        count_field: &'static str,
    ) -> Result<T, DecodeError>;
}

impl Sequence {
    /// The elements in use: the first `min(count, N)`.
    #[inline(always)]
    pub fn in_use<T, const N: usize>(values: &[T; N], count: u64) -> &[T] {
        let n = usize::try_from(count).map_or(N, |c| c.min(N));
        &values[..n]
    }
}

impl<T: Element + Copy + Default, const N: usize> CountedCodec<[T; N]> for Sequence {
    const TYPE: FieldType = T::TYPE.with_array(Array::Sequence);
    const MIN_CDR: usize = 4;
    const MAX_CDR: usize = 3 + 4 + array_max_cdr::<T>(N);
    #[inline(always)]
    fn size_hint(value: &[T; N], count: u64) -> usize {
        3 + 4 + array_max_cdr::<T>(Sequence::in_use(value, count).len())
    }
    #[inline(always)]
    fn write(value: &[T; N], count: u64, w: &mut CdrWriter<'_>) {
        let values = Sequence::in_use(value, count);
        // At most N elements: a payload's array, far below u32::MAX.
        w.sequence_len(u32::try_from(values.len()).unwrap_or(u32::MAX));
        T::write_array(values, w);
    }
    #[inline(always)]
    fn write_block(value: &[T; N], count: u64, b: &mut Block<'_>) {
        let values = Sequence::in_use(value, count);
        b.u32(u32::try_from(values.len()).unwrap_or(u32::MAX));
        T::write_array_block(values, b);
    }
    fn read(
        r: &mut CdrReader<'_>,
        schema: &'static str,
        count: u64,
        field: &'static str,
        count_field: &'static str,
    ) -> Result<[T; N], DecodeError> {
        let len = r
            .sequence_len(T::MIN_CDR)
            .map_err(DecodeError::cdr(schema))?;
        if u64::from(len) != count || count > N as u64 {
            return Err(DecodeError::SequenceLength {
                schema,
                field,
                count_field,
                count,
                len,
                capacity: N,
            });
        }
        let mut out = [T::default(); N];
        for slot in out.iter_mut().take(len as usize) {
            *slot = T::read(r, schema)?;
        }
        Ok(out)
    }
}
