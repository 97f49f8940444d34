//! Fixed-size NUL-padded texts, as payloads store names and reasons in shared memory, and
//! their CDR `string`: the bytes up to the first NUL, cut to their longest valid UTF-8 prefix
//! (the bytes come from shared memory, so they are checked here, not trusted).
//!
//! ```
//! use onav_msg::text;
//! let mut name = [0u8; 8];
//! text::store(&mut name, "jackal_robot");
//! assert_eq!(&name, b"jackal_r");
//! assert_eq!(text::text(&name), "jackal_r");
//! assert_eq!(text::text_len(&[b'a', 0xc3, 0]), 1, "cut before an unfinished character");
//! ```

use crate::cdr::KEEP_LOW_BYTES;

/// The length of a fixed-size NUL-padded field's text: its bytes up to the first NUL, cut to
/// their longest valid UTF-8 prefix. One pass eight bytes at a time finds the NUL and
/// whether the text is ASCII (the usual case); only other text goes through the full UTF-8
/// check.
#[inline]
pub fn text_len(field: &[u8]) -> usize {
    const LOW: u64 = 0x0101_0101_0101_0101;
    const HIGH: u64 = 0x8080_8080_8080_8080;
    let mut words = field.chunks_exact(8);
    let mut offset = 0;
    // The high bits of the text's bytes so far: zero while it is ASCII.
    let mut high = 0u64;
    let mut end = None;
    for chunk in &mut words {
        let mut bytes = [0u8; 8];
        bytes.copy_from_slice(chunk);
        let w = u64::from_le_bytes(bytes);
        // The high bit of each zero byte's lane; a lane above a zero byte may be set too, so
        // only the lowest set lane counts, and it is exact.
        let zero = w.wrapping_sub(LOW) & !w & HIGH;
        if zero != 0 {
            let n = (zero.trailing_zeros() / 8) as usize;
            high |= w & KEEP_LOW_BYTES[n] & HIGH;
            end = Some(offset + n);
            break;
        }
        high |= w & HIGH;
        offset += 8;
    }
    let end = end.unwrap_or_else(|| {
        let rest = words.remainder();
        let n = rest.iter().position(|&b| b == 0).unwrap_or(rest.len());
        if !rest[..n].is_ascii() {
            high |= HIGH;
        }
        offset + n
    });
    if high == 0 {
        return end;
    }
    match core::str::from_utf8(&field[..end]) {
        Ok(_) => end,
        Err(e) => e.valid_up_to(),
    }
}

/// The text a field is carried as in CDR ([`text_len`] bytes of it).
pub fn text(field: &[u8]) -> &str {
    // Valid by construction of text_len; "" is never reached.
    core::str::from_utf8(&field[..text_len(field)]).unwrap_or("")
}

/// Stores `text` in a NUL-padded field, truncated on a character boundary so the stored text
/// stays valid UTF-8.
pub fn store<const N: usize>(dst: &mut [u8; N], text: &str) {
    *dst = [0u8; N];
    let bytes = text.as_bytes();
    let mut len = bytes.len().min(N);
    while len > 0 && !text.is_char_boundary(len) {
        len -= 1;
    }
    dst[..len].copy_from_slice(&bytes[..len]);
}

/// A NUL-padded field holding `text` ([`store`]).
pub fn stored<const N: usize>(text: &str) -> [u8; N] {
    let mut out = [0u8; N];
    store(&mut out, text);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_fields_stop_at_the_first_nul_and_the_last_valid_character() {
        let cases: [(&[u8], usize); 7] = [
            (b"", 0),
            (b"jackal\0\0", 6),
            (b"abcdefghijklmnop", 16),
            (b"abcdefgh\0zzzzzzz", 8),
            ("é".as_bytes(), 2),
            (&[b'a', 0xc3], 1),
            (&[0xff, b'a', 0], 0),
        ];
        for (field, len) in cases {
            assert_eq!(text_len(field), len, "{field:?}");
        }
    }

    #[test]
    fn stored_text_is_cut_on_a_character_boundary() {
        let field: [u8; 5] = stored("ééé");
        assert_eq!(&field, &[0xc3, 0xa9, 0xc3, 0xa9, 0]);
        assert_eq!(text(&field), "éé");
    }
}
