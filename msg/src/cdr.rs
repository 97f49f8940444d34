//! CDR (XCDR1, little-endian) encoding and decoding, as ROS 2 and the MCAP `cdr` message
//! encoding use it.
//!
//! A message is the 4-byte encapsulation header `00 01 00 00` (CDR_LE, no options) followed by
//! the fields in declaration order. Every primitive is aligned to its own size (`f64`, `u64` to
//! 8) *relative to the first byte after the header*; strings are a `u32` length that counts the
//! terminating NUL, the bytes, then the NUL; sequences are a `u32` element count followed by the
//! elements; fixed-size arrays are the elements alone.
//!
//! [`CdrWriter`] writes into a caller's `Vec<u8>`, which it clears first, so a reused buffer
//! stops allocating once it has grown to the largest message. The elements of the long
//! sequences (a frame's 32 bodies, `/tf`'s transforms) are written through a [`Block`]:
//! zeroed bytes at the end of the buffer that the fields go into with plain stores (no `Vec`
//! bookkeeping per field, no staging copy), cut to length after; the bytes are the same as
//! field by field, which the tests check against a field-by-field reference. The derived
//! [`Field`](crate::Field) encoders use a block for every message whose largest CDR size
//! ([`Field::MAX_CDR`](crate::Field::MAX_CDR)) fits in [`BLOCK_LEN`].
//! [`CdrReader`] reads a borrowed slice and never panics on bad input: every read returns a
//! [`CdrError`] instead.
//!
//! ```
//! use onav_msg::cdr::{CdrReader, CdrWriter};
//! let mut buf = Vec::new();
//! let mut w = CdrWriter::new(&mut buf);
//! w.u32(7);
//! w.f64(0.1 + 0.2);
//! w.string("jackal");
//! let mut r = CdrReader::new(&buf).unwrap();
//! assert_eq!(r.u32().unwrap(), 7);
//! assert_eq!(r.f64().unwrap().to_bits(), (0.1f64 + 0.2).to_bits());
//! assert_eq!(r.string().unwrap(), "jackal");
//! ```

/// The encapsulation header of little-endian plain CDR: representation id CDR_LE, no options.
pub const HEADER_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

use crate::field::Scalar;

/// Length of the encapsulation header; alignment counts from here.
pub const HEADER_LEN: usize = 4;

/// Why a CDR message could not be decoded.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CdrError {
    /// The data is shorter than the 4-byte encapsulation header.
    #[error("CDR data of {0} bytes has no 4-byte encapsulation header")]
    NoHeader(usize),
    /// The encapsulation is not little-endian plain CDR (`00 01`).
    #[error("unsupported CDR encapsulation {0:02x} {1:02x} (want 00 01, little-endian CDR)")]
    Encapsulation(u8, u8),
    /// A field runs past the end of the data.
    #[error("CDR data ends at byte {len}, a {what} needs {needed} bytes at offset {offset}")]
    Truncated {
        /// What was being read.
        what: &'static str,
        /// Offset of the field, from the start of the data (header included).
        offset: usize,
        /// Bytes the field needs.
        needed: usize,
        /// Length of the data.
        len: usize,
    },
    /// A string's bytes do not end with the NUL its length promises.
    #[error("CDR string at offset {0} is not NUL-terminated")]
    StringNotTerminated(usize),
    /// A string is not valid UTF-8.
    #[error("CDR string at offset {0} is not valid UTF-8")]
    StringNotUtf8(usize),
    /// A sequence count cannot fit in the bytes that remain.
    #[error("CDR sequence at offset {offset} claims {count} elements, more than the {remaining} bytes left can hold")]
    SequenceTooLong {
        /// Offset of the count.
        offset: usize,
        /// The claimed element count.
        count: u32,
        /// Bytes left after the count.
        remaining: usize,
    },
}

/// Writes one CDR message into a reused buffer (see the [module docs](self)).
#[derive(Debug)]
pub struct CdrWriter<'a> {
    buf: &'a mut Vec<u8>,
}

impl<'a> CdrWriter<'a> {
    /// Clears `buf` and writes the encapsulation header into it.
    #[inline]
    pub fn new(buf: &'a mut Vec<u8>) -> CdrWriter<'a> {
        buf.clear();
        buf.extend_from_slice(&HEADER_LE);
        CdrWriter { buf }
    }

    /// Makes room for `additional` more bytes at once (a message whose size is roughly known
    /// then grows the buffer at most once).
    #[inline]
    pub fn reserve(&mut self, additional: usize) {
        self.buf.reserve(additional);
    }

    /// Pads with zeros so the next byte is aligned to `size` (1, 2, 4 or 8) after the header.
    #[inline(always)]
    fn align(&mut self, size: usize) {
        debug_assert!(size.is_power_of_two() && size <= 8);
        // (HEADER_LEN - len) mod size: the bytes missing to the next multiple of `size`.
        let pad = HEADER_LEN.wrapping_sub(self.buf.len()) & (size - 1);
        if pad != 0 {
            self.buf.resize(self.buf.len() + pad, 0);
        }
    }

    /// Appends `N` bytes aligned to `N` (a primitive of size `N`).
    #[inline(always)]
    fn put_aligned<const N: usize>(&mut self, bytes: [u8; N]) {
        self.align(N);
        self.buf.extend_from_slice(&bytes);
    }

    /// Bytes written so far, header included.
    pub fn len(&self) -> usize {
        self.buf.len()
    }

    /// True when only the header is written (never, in practice: the header is always there).
    pub fn is_empty(&self) -> bool {
        self.buf.len() <= HEADER_LEN
    }

    /// A `bool` (one byte, 0 or 1).
    #[inline]
    pub fn bool(&mut self, value: bool) {
        self.buf.push(u8::from(value));
    }

    /// A `uint8`.
    #[inline]
    pub fn u8(&mut self, value: u8) {
        self.buf.push(value);
    }

    /// An `int8`.
    #[inline]
    pub fn i8(&mut self, value: i8) {
        self.buf.extend_from_slice(&value.to_le_bytes());
    }

    /// A `uint16`, aligned to 2.
    #[inline]
    pub fn u16(&mut self, value: u16) {
        self.put_aligned(value.to_le_bytes());
    }

    /// An `int16`, aligned to 2.
    #[inline]
    pub fn i16(&mut self, value: i16) {
        self.put_aligned(value.to_le_bytes());
    }

    /// A `uint32`, aligned to 4.
    #[inline]
    pub fn u32(&mut self, value: u32) {
        self.put_aligned(value.to_le_bytes());
    }

    /// An `int32`, aligned to 4.
    #[inline]
    pub fn i32(&mut self, value: i32) {
        self.put_aligned(value.to_le_bytes());
    }

    /// A `uint64`, aligned to 8.
    #[inline]
    pub fn u64(&mut self, value: u64) {
        self.put_aligned(value.to_le_bytes());
    }

    /// An `int64`, aligned to 8.
    #[inline]
    pub fn i64(&mut self, value: i64) {
        self.put_aligned(value.to_le_bytes());
    }

    /// A `float32`, aligned to 4.
    #[inline]
    pub fn f32(&mut self, value: f32) {
        self.put_aligned(value.to_le_bytes());
    }

    /// A `float64`, aligned to 8; the bits are stored as they are (NaN payloads included).
    #[inline]
    pub fn f64(&mut self, value: f64) {
        self.put_aligned(value.to_le_bytes());
    }

    /// A fixed-size `float64[N]` array: the elements, no count (aligned once: the elements
    /// follow each other with no padding). An empty array writes nothing.
    #[inline]
    pub fn f64_array(&mut self, values: &[f64]) {
        self.scalars(values);
    }

    /// A primitive of any [`Scalar`] type, aligned to its size.
    #[inline]
    pub fn scalar<T: Scalar>(&mut self, value: T) {
        value.write(self);
    }

    /// A fixed-size array of primitives: the elements, no count, aligned once (primitives
    /// follow each other with no padding). An empty array writes nothing.
    #[inline]
    pub fn scalars<T: Scalar>(&mut self, values: &[T]) {
        if values.is_empty() {
            return;
        }
        self.align(T::SIZE);
        self.buf.reserve(values.len() * T::SIZE);
        for v in values {
            v.extend_le(self.buf);
        }
    }

    /// A `string`: `u32` length including the NUL, the bytes, the NUL.
    ///
    /// The empty string is written as length 1 and a lone NUL, as ROS 2 does.
    #[inline]
    pub fn string(&mut self, value: &str) {
        // A string longer than u32::MAX bytes cannot come from a fixed-size payload; saturate
        // rather than panic, the reader then reports the mismatch.
        let len = u32::try_from(value.len() + 1).unwrap_or(u32::MAX);
        self.u32(len);
        self.buf.extend_from_slice(value.as_bytes());
        self.buf.push(0);
    }

    /// A `string` from bytes the caller has checked are UTF-8 (`string` without going back
    /// to a `&str`: the check is done once, where the bytes come from, e.g.
    /// [`text_len`](crate::text::text_len)).
    #[inline]
    pub fn text(&mut self, utf8: &[u8]) {
        let len = u32::try_from(utf8.len() + 1).unwrap_or(u32::MAX);
        self.u32(len);
        self.buf.extend_from_slice(utf8);
        self.buf.push(0);
    }

    /// A sequence's element count (`u32`); the caller writes the elements after it.
    #[inline]
    pub fn sequence_len(&mut self, count: u32) {
        self.u32(count);
    }

    /// A sequence count not known yet: writes 0 and returns where, for
    /// [`CdrWriter::set_sequence_len`] once the elements are written.
    #[inline]
    pub fn sequence_len_later(&mut self) -> SequenceLenSlot {
        self.u32(0);
        SequenceLenSlot(self.buf.len() - 4)
    }

    /// Fills in a count written by [`CdrWriter::sequence_len_later`] (the bytes are those
    /// [`CdrWriter::sequence_len`] would have written there).
    #[inline]
    pub fn set_sequence_len(&mut self, slot: SequenceLenSlot, count: u32) {
        if let Some(bytes) = self.buf.get_mut(slot.0..slot.0 + 4) {
            bytes.copy_from_slice(&count.to_le_bytes());
        }
    }

    /// Writes the next bytes through a [`Block`]: `fill` writes fields into [`BLOCK_LEN`]
    /// zeroed bytes at the end of the buffer (aligned as if written one by one here), which
    /// are then cut to what it wrote. Fields go straight into the buffer, with no `Vec`
    /// capacity check each.
    #[inline(always)]
    pub fn block(&mut self, fill: impl FnOnce(&mut Block<'_>)) {
        let start = self.buf.len();
        self.buf.extend_from_slice(&[0; BLOCK_LEN]);
        let offset = start - HEADER_LEN;
        let len = match self.buf.get_mut(start..) {
            Some(bytes) => match <&mut [u8; BLOCK_LEN]>::try_from(bytes) {
                Ok(bytes) => {
                    let mut block = Block::over(bytes, offset);
                    fill(&mut block);
                    block.len
                }
                // Never: exactly BLOCK_LEN bytes were just added.
                Err(_) => 0,
            },
            None => 0,
        };
        self.buf.truncate(start + len);
    }
}

/// Bytes a [`Block`] holds: one `onav_msgs/Body` (at most 108 bytes) or one
/// `TransformStamped` (a [`PREFIX_LEN`] prefix and at most 100 bytes more). Small enough to
/// be zeroed with a few vector stores, no `memset` call.
pub const BLOCK_LEN: usize = 128;

/// `KEEP_LOW_BYTES[n]`: a little-endian word mask keeping its lowest `n` bytes.
pub const KEEP_LOW_BYTES: [u64; 9] = [
    0,
    0xff,
    0xffff,
    0x00ff_ffff,
    0xffff_ffff,
    0x00ff_ffff_ffff,
    0xffff_ffff_ffff,
    0x00ff_ffff_ffff_ffff,
    u64::MAX,
];

/// Most bytes [`Block::prefix`] copies: a block this long or shorter can start others (a
/// `/tf` stamp and a frame_id of up to 11 bytes, e.g. `world`).
pub const PREFIX_LEN: usize = 24;

/// Up to [`BLOCK_LEN`] zeroed bytes that CDR fields are written into with plain stores: for
/// the elements of a sequence (a frame's bodies, `/tf`'s transforms), where a `Vec` write per
/// field would cost more than the field. Its fields follow the rules of [`CdrWriter`], with
/// alignment counted from where the block sits in the message; it starts zeroed, so padding
/// is a skip.
///
/// A write past [`BLOCK_LEN`] panics: the callers write bounded fields only, whose largest
/// size they know fits (the derived encoders check [`Field::MAX_CDR`](crate::Field::MAX_CDR)
/// at compile time).
#[derive(Debug)]
pub struct Block<'a> {
    bytes: &'a mut [u8; BLOCK_LEN],
    len: usize,
    /// Offset (after the header) of the block's first byte in the message.
    offset: usize,
}

impl<'a> Block<'a> {
    /// An empty block over `bytes` (zeroed), whose first byte sits at `offset` (after the
    /// header) in the message: [`CdrWriter::block`], or a prefix built on its own.
    #[inline(always)]
    pub fn over(bytes: &'a mut [u8; BLOCK_LEN], offset: usize) -> Block<'a> {
        Block {
            bytes,
            len: 0,
            offset,
        }
    }

    /// Bytes written.
    #[inline(always)]
    pub fn len(&self) -> usize {
        self.len
    }

    /// Nothing written yet.
    #[inline(always)]
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Skips padding (already zero) so the next byte is aligned to `size` (1, 2, 4 or 8) in
    /// the message.
    #[inline(always)]
    pub fn align(&mut self, size: usize) {
        self.len += (self.offset + self.len).wrapping_neg() & (size - 1);
    }

    /// An `int32`, aligned to 4.
    #[inline(always)]
    pub fn i32(&mut self, value: i32) {
        self.put_aligned(value.to_le_bytes());
    }

    /// A `string` of any length; returns false (and writes nothing) when it does not fit in
    /// the first [`PREFIX_LEN`] bytes of the block.
    #[inline]
    pub fn string_in_prefix(&mut self, text: &str) -> bool {
        let bytes = text.as_bytes();
        let start = self.len + ((self.offset + self.len).wrapping_neg() & 3);
        let Some(dst) = self.bytes.get_mut(start + 4..start + 4 + bytes.len()) else {
            return false;
        };
        if start + 4 + bytes.len() + 1 > PREFIX_LEN {
            return false;
        }
        dst.copy_from_slice(bytes);
        let len = u32::try_from(bytes.len() + 1).unwrap_or(u32::MAX);
        self.bytes[start..start + 4].copy_from_slice(&len.to_le_bytes());
        // The NUL is already there: the block starts zeroed.
        self.len = start + 4 + bytes.len() + 1;
        true
    }

    /// Copies `prefix` (at most [`PREFIX_LEN`] bytes, built for an offset with the same
    /// alignment as this one) to the start of this block, in one fixed-size copy.
    #[inline(always)]
    pub fn prefix(&mut self, prefix: &Block<'_>) {
        debug_assert!(self.len == 0 && prefix.len <= PREFIX_LEN);
        // Past its length, `prefix` holds zeros, so the copy leaves clean padding.
        self.bytes[..PREFIX_LEN].copy_from_slice(&prefix.bytes[..PREFIX_LEN]);
        self.len = prefix.len.min(PREFIX_LEN);
    }

    /// A primitive of size `N`, aligned to `N`.
    #[inline(always)]
    fn put_aligned<const N: usize>(&mut self, bytes: [u8; N]) {
        self.align(N);
        self.bytes[self.len..self.len + N].copy_from_slice(&bytes);
        self.len += N;
    }

    /// A `uint32`, aligned to 4.
    #[inline(always)]
    pub fn u32(&mut self, value: u32) {
        self.put_aligned(value.to_le_bytes());
    }

    /// A `string` of a fixed-size text field whose first `len` bytes are its text, already
    /// checked to be UTF-8 (the length, the bytes, the NUL).
    #[inline(always)]
    pub fn fixed_text<const N: usize>(&mut self, field: &[u8; N], len: usize) {
        let len = len.min(N);
        self.u32(len as u32 + 1);
        // The whole field in one fixed-size pass, zeros from `len` on: the NUL, and clean
        // padding after it (the field's bytes past its text may be anything).
        let dst = &mut self.bytes[self.len..self.len + N];
        let mut dst_words = dst.chunks_exact_mut(8);
        let mut field_words = field.chunks_exact(8);
        for (k, (d, f)) in (&mut dst_words).zip(&mut field_words).enumerate() {
            // Eight bytes at a time, the bytes past the text masked off.
            let mask = KEEP_LOW_BYTES[len.saturating_sub(8 * k).min(8)];
            let mut word = [0u8; 8];
            word.copy_from_slice(f);
            d.copy_from_slice(&(u64::from_le_bytes(word) & mask).to_le_bytes());
        }
        let tail = N - N % 8;
        for (i, (d, &b)) in dst_words
            .into_remainder()
            .iter_mut()
            .zip(field_words.remainder())
            .enumerate()
        {
            *d = if tail + i < len { b } else { 0 };
        }
        self.len += len + 1;
    }

    /// `float64` values, aligned once to 8.
    #[inline(always)]
    pub fn f64_array<const N: usize>(&mut self, values: &[f64; N]) {
        self.scalars(values);
    }

    /// A primitive of any [`Scalar`] type, aligned to its size.
    #[inline(always)]
    pub fn scalar<T: Scalar>(&mut self, value: T) {
        self.align(T::SIZE);
        value.put_le(&mut self.bytes[self.len..self.len + T::SIZE]);
        self.len += T::SIZE;
    }

    /// Primitives of one [`Scalar`] type, aligned once (they follow each other with no
    /// padding).
    #[inline(always)]
    pub fn scalars<T: Scalar>(&mut self, values: &[T]) {
        if values.is_empty() {
            return;
        }
        self.align(T::SIZE);
        let end = self.len + T::SIZE * values.len();
        for (dst, v) in self.bytes[self.len..end]
            .chunks_exact_mut(T::SIZE)
            .zip(values)
        {
            v.put_le(dst);
        }
        self.len = end;
    }
}

/// Where [`CdrWriter::sequence_len_later`] left a sequence count to fill in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SequenceLenSlot(usize);

/// Reads one CDR message from a borrowed slice (see the [module docs](self)).
#[derive(Clone, Debug)]
pub struct CdrReader<'a> {
    data: &'a [u8],
    offset: usize,
}

impl<'a> CdrReader<'a> {
    /// Checks the encapsulation header (little-endian plain CDR) and starts after it.
    pub fn new(data: &'a [u8]) -> Result<CdrReader<'a>, CdrError> {
        if data.len() < HEADER_LEN {
            return Err(CdrError::NoHeader(data.len()));
        }
        if data[0] != HEADER_LE[0] || data[1] != HEADER_LE[1] {
            return Err(CdrError::Encapsulation(data[0], data[1]));
        }
        Ok(CdrReader {
            data,
            offset: HEADER_LEN,
        })
    }

    /// Offset of the next byte, from the start of the data (header included).
    pub fn offset(&self) -> usize {
        self.offset
    }

    /// Bytes not read yet.
    pub fn remaining(&self) -> usize {
        self.data.len().saturating_sub(self.offset)
    }

    /// Skips the padding before a field aligned to `size` (padding may be missing at the end).
    fn align(&mut self, size: usize) {
        let misalignment = (self.offset - HEADER_LEN) % size;
        if misalignment != 0 {
            self.offset += size - misalignment;
        }
    }

    /// The next `N` bytes after aligning to `align`.
    fn take<const N: usize>(
        &mut self,
        align: usize,
        what: &'static str,
    ) -> Result<[u8; N], CdrError> {
        if align > 1 {
            self.align(align);
        }
        let bytes = self
            .data
            .get(self.offset..self.offset + N)
            .ok_or(CdrError::Truncated {
                what,
                offset: self.offset,
                needed: N,
                len: self.data.len(),
            })?;
        let mut out = [0u8; N];
        out.copy_from_slice(bytes);
        self.offset += N;
        Ok(out)
    }

    /// A `bool` (any non-zero byte is true).
    pub fn bool(&mut self) -> Result<bool, CdrError> {
        Ok(self.take::<1>(1, "bool")?[0] != 0)
    }

    /// A `uint8`.
    pub fn u8(&mut self) -> Result<u8, CdrError> {
        Ok(self.take::<1>(1, "uint8")?[0])
    }

    /// An `int8`.
    pub fn i8(&mut self) -> Result<i8, CdrError> {
        self.take(1, "int8").map(i8::from_le_bytes)
    }

    /// A `uint16`.
    pub fn u16(&mut self) -> Result<u16, CdrError> {
        self.take(2, "uint16").map(u16::from_le_bytes)
    }

    /// An `int16`.
    pub fn i16(&mut self) -> Result<i16, CdrError> {
        self.take(2, "int16").map(i16::from_le_bytes)
    }

    /// A `uint32`.
    pub fn u32(&mut self) -> Result<u32, CdrError> {
        self.take(4, "uint32").map(u32::from_le_bytes)
    }

    /// An `int32`.
    pub fn i32(&mut self) -> Result<i32, CdrError> {
        self.take(4, "int32").map(i32::from_le_bytes)
    }

    /// A `uint64`.
    pub fn u64(&mut self) -> Result<u64, CdrError> {
        self.take(8, "uint64").map(u64::from_le_bytes)
    }

    /// An `int64`.
    pub fn i64(&mut self) -> Result<i64, CdrError> {
        self.take(8, "int64").map(i64::from_le_bytes)
    }

    /// A `float32`.
    pub fn f32(&mut self) -> Result<f32, CdrError> {
        self.take(4, "float32").map(f32::from_le_bytes)
    }

    /// A `float64`, bit for bit.
    pub fn f64(&mut self) -> Result<f64, CdrError> {
        self.take(8, "float64").map(f64::from_le_bytes)
    }

    /// A fixed-size `float64[N]` array.
    pub fn f64_array<const N: usize>(&mut self) -> Result<[f64; N], CdrError> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64()?;
        }
        Ok(out)
    }

    /// A `string`, borrowed from the data. Length 0 (no NUL) is accepted as the empty string,
    /// since some writers emit it.
    pub fn string(&mut self) -> Result<&'a str, CdrError> {
        let len = self.u32()? as usize;
        let start = self.offset;
        if len == 0 {
            return Ok("");
        }
        let bytes = self
            .data
            .get(start..start.saturating_add(len))
            .ok_or(CdrError::Truncated {
                what: "string",
                offset: start,
                needed: len,
                len: self.data.len(),
            })?;
        let (text, nul) = bytes.split_at(len - 1);
        if nul != [0] {
            return Err(CdrError::StringNotTerminated(start));
        }
        let text = core::str::from_utf8(text).map_err(|_| CdrError::StringNotUtf8(start))?;
        self.offset += len;
        Ok(text)
    }

    /// A sequence's element count, checked against the bytes left (each element of a sequence
    /// takes at least `min_element_size` bytes, so a lying count is an error, not an allocation).
    pub fn sequence_len(&mut self, min_element_size: usize) -> Result<u32, CdrError> {
        let offset = self.offset;
        let count = self.u32()?;
        let remaining = self.remaining();
        if (count as usize).saturating_mul(min_element_size.max(1)) > remaining {
            return Err(CdrError::SequenceTooLong {
                offset,
                count,
                remaining,
            });
        }
        Ok(count)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_is_little_endian_cdr_and_alignment_counts_after_it() {
        let mut buf = Vec::new();
        let mut w = CdrWriter::new(&mut buf);
        w.u8(1);
        w.f64(1.5);
        w.u32(2);
        w.u64(3);
        // header, u8 at 4, pad to 8 after header => f64 at 4+8=12, u32 at 20, pad, u64 at 28.
        assert_eq!(&buf[..4], &[0, 1, 0, 0]);
        assert_eq!(buf[4], 1);
        assert_eq!(&buf[5..12], &[0; 7]);
        assert_eq!(&buf[12..20], &1.5f64.to_le_bytes());
        assert_eq!(&buf[20..24], &2u32.to_le_bytes());
        assert_eq!(&buf[24..28], &[0; 4]);
        assert_eq!(&buf[28..36], &3u64.to_le_bytes());
        assert_eq!(buf.len(), 36);
    }

    #[test]
    fn strings_count_their_nul() {
        let mut buf = Vec::new();
        let mut w = CdrWriter::new(&mut buf);
        w.string("ab");
        w.string("");
        assert_eq!(&buf[4..8], &3u32.to_le_bytes());
        assert_eq!(&buf[8..11], b"ab\0");
        assert_eq!(&buf[12..16], &1u32.to_le_bytes());
        assert_eq!(buf[16], 0);
        let mut r = CdrReader::new(&buf).unwrap();
        assert_eq!(r.string().unwrap(), "ab");
        assert_eq!(r.string().unwrap(), "");
        assert_eq!(r.remaining(), 0);
    }

    #[test]
    fn every_primitive_round_trips_bit_exact() {
        let specials = [
            0.1 + 0.2,
            -0.0,
            f64::MIN_POSITIVE / 2.0,
            f64::MAX,
            f64::INFINITY,
            f64::from_bits(0x7ff8_dead_beef_0001),
        ];
        let mut buf = Vec::new();
        let mut w = CdrWriter::new(&mut buf);
        w.bool(true);
        w.u16(0xbeef);
        w.i32(-5);
        w.i64(i64::MIN);
        w.u64(u64::MAX);
        w.f32(0.25);
        w.string("é-name");
        w.sequence_len(specials.len() as u32);
        w.f64_array(&specials);
        let mut r = CdrReader::new(&buf).unwrap();
        assert!(r.bool().unwrap());
        assert_eq!(r.u16().unwrap(), 0xbeef);
        assert_eq!(r.i32().unwrap(), -5);
        assert_eq!(r.i64().unwrap(), i64::MIN);
        assert_eq!(r.u64().unwrap(), u64::MAX);
        assert_eq!(r.f32().unwrap(), 0.25);
        assert_eq!(r.string().unwrap(), "é-name");
        assert_eq!(r.sequence_len(8).unwrap(), specials.len() as u32);
        let back: [f64; 6] = r.f64_array().unwrap();
        for (a, b) in specials.iter().zip(back.iter()) {
            assert_eq!(a.to_bits(), b.to_bits());
        }
    }

    #[test]
    fn a_count_written_later_reads_as_if_written_first() {
        let mut buf = Vec::new();
        let mut w = CdrWriter::new(&mut buf);
        w.u8(9);
        let slot = w.sequence_len_later();
        w.f64_array(&[1.5, -2.0]);
        w.set_sequence_len(slot, 2);
        let mut r = CdrReader::new(&buf).unwrap();
        assert_eq!(r.u8().unwrap(), 9);
        assert_eq!(r.sequence_len(8).unwrap(), 2);
        assert_eq!(r.f64_array::<2>().unwrap(), [1.5, -2.0]);
    }

    #[test]
    fn a_block_writes_what_the_writer_would() {
        // Each start offset mod 8, a short and a full-length text, with garbage after it.
        for lead in 0..8 {
            for text_len in [0, 3, 7, 8, 31, 32] {
                let mut field = [0xaau8; 32];
                field[..text_len].fill(b'n');
                if text_len < 32 {
                    field[text_len] = 0;
                }
                let text = core::str::from_utf8(&field[..text_len]).unwrap();
                let values = [0.1 + 0.2, -0.0, f64::MAX, 1e-300, 2.0, 3.0, f64::MIN];
                let (mut want, mut got) = (Vec::new(), Vec::new());
                let mut w = CdrWriter::new(&mut want);
                for _ in 0..lead {
                    w.u8(1);
                }
                w.u32(7);
                w.string(text);
                w.f64_array(&values);
                w.u32(8);
                let mut w = CdrWriter::new(&mut got);
                for _ in 0..lead {
                    w.u8(1);
                }
                w.block(|b| {
                    b.u32(7);
                    b.fixed_text(&field, text_len);
                    b.f64_array(&values);
                });
                w.u32(8);
                assert_eq!(got, want, "lead {lead}, text of {text_len}");
            }
        }
    }

    #[test]
    fn a_prefix_block_is_copied_and_a_long_string_refused() {
        let mut storage = [0; BLOCK_LEN];
        let mut prefix = Block::over(&mut storage, 0);
        prefix.i32(-1);
        assert!(prefix.string_in_prefix("world"));
        prefix.align(4);
        assert_eq!(prefix.len(), 4 + 4 + 6 + 2);
        let mut long_storage = [0; BLOCK_LEN];
        let mut long = Block::over(&mut long_storage, 0);
        assert!(!long.string_in_prefix(&"x".repeat(PREFIX_LEN)));
        assert_eq!(long.len(), 0);

        let (mut want, mut got) = (Vec::new(), Vec::new());
        let mut w = CdrWriter::new(&mut want);
        w.i32(-1);
        w.string("world");
        w.u32(5);
        let mut w = CdrWriter::new(&mut got);
        w.block(|b| {
            b.prefix(&prefix);
            b.u32(5);
        });
        assert_eq!(got, want);
    }

    #[test]
    fn reused_buffer_stops_growing() {
        let mut buf = Vec::new();
        for _ in 0..3 {
            let mut w = CdrWriter::new(&mut buf);
            w.f64_array(&[1.0; 16]);
        }
        let cap = buf.capacity();
        let ptr = buf.as_ptr();
        for _ in 0..100 {
            let mut w = CdrWriter::new(&mut buf);
            w.f64_array(&[2.0; 16]);
        }
        assert_eq!(buf.capacity(), cap);
        assert_eq!(buf.as_ptr(), ptr);
    }

    #[test]
    fn bad_input_is_an_error_not_a_panic() {
        assert_eq!(CdrReader::new(&[0, 1]).unwrap_err(), CdrError::NoHeader(2));
        assert_eq!(
            CdrReader::new(&[0, 0, 0, 0]).unwrap_err(),
            CdrError::Encapsulation(0, 0)
        );
        let mut buf = Vec::new();
        let mut w = CdrWriter::new(&mut buf);
        w.u32(5);
        let mut r = CdrReader::new(&buf).unwrap();
        assert!(matches!(r.u64(), Err(CdrError::Truncated { .. })));

        // A string whose length runs past the end.
        let mut r = CdrReader::new(&buf).unwrap();
        assert!(matches!(r.string(), Err(CdrError::Truncated { .. })));

        // A string with no NUL where its length says.
        let mut bad = HEADER_LE.to_vec();
        bad.extend_from_slice(&2u32.to_le_bytes());
        bad.extend_from_slice(b"ab");
        let mut r = CdrReader::new(&bad).unwrap();
        assert_eq!(r.string(), Err(CdrError::StringNotTerminated(8)));

        // A sequence claiming far more elements than bytes.
        let mut bad = HEADER_LE.to_vec();
        bad.extend_from_slice(&u32::MAX.to_le_bytes());
        let mut r = CdrReader::new(&bad).unwrap();
        assert!(matches!(
            r.sequence_len(8),
            Err(CdrError::SequenceTooLong { .. })
        ));
    }
}
