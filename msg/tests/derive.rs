//! `#[derive(Message)]` and `#[derive(MsgEnum)]` on test-only structs: every kind of field,
//! the schema text it writes, the CDR both ways, bad input, and a field added by one edit.

#![allow(clippy::unwrap_used)]

use onav_msg::cdr::{CdrWriter, BLOCK_LEN};
use onav_msg::{DecodeError, Field, Message, MsgEnum, UnknownCode};

/// A lamp state.
#[derive(Clone, Copy, Debug, PartialEq, Eq, MsgEnum)]
#[msg(prefix = "STATE_")]
#[repr(u32)]
enum LampState {
    /// Off.
    Off = 0,
    /// Lit.
    On = 3,
    /// Waiting for a part.
    WaitingForPart = 7,
}

/// Not a lamp.
const NO_LAMP: i16 = -2;

/// A point from another package.
#[derive(Clone, Copy, Debug, Default, PartialEq, Message)]
#[msg(name = "geo_msgs/msg/Point")]
struct Point {
    /// Metres.
    xyz: [f64; 3],
}

/// A small record: fits a block.
#[derive(Clone, Copy, Debug, Default, PartialEq, Message)]
#[msg(name = "lab_msgs/msg/Tag", constant = Tag::FLAG)]
struct Tag {
    /// An id.
    id: u16,
    /// [`Tag::FLAG`] or not.
    flags: u8,
    /// Tag text.
    #[msg(string)]
    text: [u8; 12],
    /// Where.
    at: Point,
}

impl Tag {
    const FLAG: u8 = 4;
}

/// Every kind of field.
///
/// Second paragraph of the doc.
#[derive(Clone, Copy, Debug, PartialEq, Message)]
#[msg(name = "lab_msgs/msg/Everything", constants = LampState, constant = NO_LAMP)]
struct Everything {
    /// A bool.
    b: bool,
    /// A byte.
    u8_: u8,
    /// A signed byte.
    i8_: i8,
    u16_: u16,
    i16_: i16,
    u32_: u32,
    i32_: i32,
    /// A [`LampState`] code.
    state: u32,
    u64_: u64,
    i64_: i64,
    f32_: f32,
    f64_: f64,
    /// Three shorts, `[a, b, c]`.
    shorts: [i16; 3],
    /// How many tags are in use.
    tag_count: u8,
    /// The tags.
    #[msg(sequence(len = tag_count))]
    tags: [Tag; 4],
    /// A nested message from another package.
    origin: Point,
    /// Two fixed tags.
    pair: [Tag; 2],
    /// Name.
    #[msg(string)]
    name: [u8; 20],
    /// Samples in use.
    sample_count: u32,
    /// The samples.
    #[msg(sequence(len = sample_count))]
    samples: [f32; 5],
}

fn tag(id: u16, text: &str) -> Tag {
    Tag {
        id,
        flags: Tag::FLAG,
        text: onav_msg::text::stored(text),
        at: Point {
            xyz: [f64::from(id), 0.1 + 0.2, -0.0],
        },
    }
}

fn everything() -> Everything {
    Everything {
        b: true,
        u8_: 0xab,
        i8_: -3,
        u16_: 0xbeef,
        i16_: -300,
        u32_: 7,
        i32_: -70_000,
        state: LampState::On as u32,
        u64_: u64::MAX,
        i64_: i64::MIN,
        f32_: 0.25,
        f64_: f64::from_bits(0x7ff8_dead_beef_0001),
        shorts: [1, -2, 3],
        tag_count: 2,
        tags: [tag(1, "one"), tag(2, "двa"), Tag::default(), Tag::default()],
        origin: Point {
            xyz: [1.0, 2.0, 3.0],
        },
        pair: [tag(8, "eight"), tag(9, "nine nine nine")],
        name: onav_msg::text::stored("everything"),
        sample_count: 3,
        samples: [1.5, -2.5, 3.5, 0.0, 0.0],
    }
}

/// Same bits: a NaN payload compares equal to itself.
fn same(a: &Everything, b: &Everything) -> bool {
    format!("{a:?}") == format!("{b:?}") && a.f64_.to_bits() == b.f64_.to_bits()
}

#[test]
fn the_struct_writes_its_schema_text() {
    let want = concat!(
        "# Every kind of field.\n#\n# Second paragraph of the doc.\n\n",
        "uint32 STATE_OFF=0\nuint32 STATE_ON=3\nuint32 STATE_WAITING_FOR_PART=7\n",
        "int16 NO_LAMP=-2\n\n",
        "# A bool.\nbool b\n",
        "# A byte.\nuint8 u8_\n",
        "# A signed byte.\nint8 i8_\n",
        "uint16 u16_\nint16 i16_\nuint32 u32_\nint32 i32_\n",
        "# A LampState code.\nuint32 state\n",
        "uint64 u64_\nint64 i64_\nfloat32 f32_\nfloat64 f64_\n",
        "# Three shorts, [a, b, c].\nint16[3] shorts\n",
        "# How many tags are in use.\nuint8 tag_count\n",
        "# The tags.\nTag[] tags\n",
        "# A nested message from another package.\ngeo_msgs/Point origin\n",
        "# Two fixed tags.\nTag[2] pair\n",
        "# Name.\nstring name\n",
        "# Samples in use.\nuint32 sample_count\n",
        "# The samples.\nfloat32[] samples\n",
        "\n================================================================================\n",
        "MSG: lab_msgs/Tag\n",
        "# A small record: fits a block.\n\n",
        "uint8 FLAG=4\n\n",
        "# An id.\nuint16 id\n",
        "# Tag::FLAG or not.\nuint8 flags\n",
        "# Tag text.\nstring text\n",
        "# Where.\ngeo_msgs/Point at\n",
        "\n================================================================================\n",
        "MSG: geo_msgs/Point\n",
        "# A point from another package.\n\n",
        "# Metres.\nfloat64[3] xyz\n",
    );
    assert_eq!(Everything::SCHEMA_TEXT, want);
    assert_eq!(Everything::TYPE_NAME, "lab_msgs/msg/Everything");
    assert_eq!(Tag::TYPE_NAME, "lab_msgs/msg/Tag");
}

#[test]
fn every_kind_of_field_round_trips_bit_exact() {
    let value = everything();
    let mut buf = Vec::new();
    value.encode(&mut buf);
    let back = Everything::decode(&buf).unwrap();
    assert!(same(&back, &value), "{back:?}");
    assert_eq!(back.f64_.to_bits(), 0x7ff8_dead_beef_0001);
    assert_eq!(onav_msg::text::text(&back.tags[1].text), "двa");
}

#[test]
fn unused_sequence_slots_come_back_as_default_and_texts_nul_padded() {
    let mut value = everything();
    // Garbage in the unused slots and after a text's NUL: not carried.
    value.tags[3] = tag(77, "junk");
    value.samples[4] = 9.0;
    value.name[15] = b'x';
    let mut buf = Vec::new();
    value.encode(&mut buf);
    let back = Everything::decode(&buf).unwrap();
    assert_eq!(back.tags[3], Tag::default());
    assert_eq!(back.samples[4], 0.0);
    assert_eq!(back.name, onav_msg::text::stored::<20>("everything"));
}

#[test]
fn a_count_above_capacity_writes_the_capacity_and_is_refused_back() {
    let mut value = everything();
    value.tag_count = 200;
    let mut buf = Vec::new();
    value.encode(&mut buf);
    assert_eq!(
        Everything::decode(&buf),
        Err(DecodeError::SequenceLength {
            schema: "lab_msgs/msg/Everything",
            field: "tags",
            count_field: "tag_count",
            count: 200,
            len: 4,
            capacity: 4,
        })
    );
}

#[test]
fn bad_input_is_an_error_never_a_panic() {
    let mut buf = Vec::new();
    everything().encode(&mut buf);
    for len in 0..buf.len() {
        assert!(Everything::decode(&buf[..len]).is_err(), "cut at {len}");
    }
    // Every byte set to each of a few values: decodes or refuses, never panics.
    for i in 0..buf.len() {
        for v in [0u8, 1, 0x7f, 0x80, 0xff] {
            let mut bad = buf.clone();
            bad[i] = v;
            let _ = Everything::decode(&bad);
        }
    }
    // A huge count with no bytes behind it is refused before anything is allocated.
    let mut bad = vec![0, 1, 0, 0];
    bad.extend_from_slice(&u32::MAX.to_le_bytes());
    assert!(matches!(
        <[Tag; 4] as Field>::read(
            &mut onav_msg::CdrReader::new(&bad).unwrap(),
            "lab_msgs/msg/Tag"
        ),
        Err(DecodeError::Cdr { .. })
    ));
}

#[test]
fn a_small_message_written_as_a_block_writes_what_field_by_field_does() {
    const { assert!(<Tag as Field>::MAX_CDR <= BLOCK_LEN) };
    const { assert!(<Everything as Field>::MAX_CDR > BLOCK_LEN) };
    for lead in 0..8 {
        for text in ["", "a", "twelve bytes", "thirteen byte", "é-é"] {
            let value = tag(lead as u16, text);
            let (mut block, mut fields) = (Vec::new(), Vec::new());
            let mut w = CdrWriter::new(&mut block);
            for _ in 0..lead {
                w.u8(1);
            }
            Field::write(&value, &mut w);
            w.u8(2);
            let mut w = CdrWriter::new(&mut fields);
            for _ in 0..lead {
                w.u8(1);
            }
            value.write_fields(&mut w);
            w.u8(2);
            assert_eq!(block, fields, "lead {lead}, text {text:?}");
            let size = block.len() - 4 - lead - 1;
            assert!((<Tag as Field>::MIN_CDR..=<Tag as Field>::MAX_CDR).contains(&size));
        }
    }
}

#[test]
fn a_reused_buffer_stops_growing() {
    let value = everything();
    let mut buf = Vec::new();
    value.encode(&mut buf);
    let (cap, ptr) = (buf.capacity(), buf.as_ptr());
    assert!(value.size_hint() + BLOCK_LEN <= cap);
    for _ in 0..100 {
        value.encode(&mut buf);
    }
    assert_eq!((buf.capacity(), buf.as_ptr()), (cap, ptr));
}

#[test]
fn enum_codes_convert_both_ways_and_name_themselves() {
    for state in [LampState::Off, LampState::On, LampState::WaitingForPart] {
        assert_eq!(LampState::try_from(state.code()), Ok(state));
    }
    assert_eq!(LampState::try_from(1), Err(UnknownCode(1)));
    assert_eq!(LampState::WaitingForPart.as_str(), "waiting_for_part");
    assert_eq!(
        LampState::CONSTANTS
            .iter()
            .map(|c| c.name)
            .collect::<Vec<_>>(),
        ["STATE_OFF", "STATE_ON", "STATE_WAITING_FOR_PART"]
    );
}

/// One edit: the same probe with one more field.
mod one_edit {
    use super::*;

    /// A probe.
    #[derive(Clone, Copy, Debug, PartialEq, Message)]
    #[msg(name = "lab_msgs/msg/Probe")]
    pub struct Probe {
        /// Seq.
        pub seq: u64,
        /// Reading.
        pub value: f64,
    }

    /// A probe.
    #[derive(Clone, Copy, Debug, PartialEq, Message)]
    #[msg(name = "lab_msgs/msg/Probe")]
    pub struct ProbeWithTemperature {
        /// Seq.
        pub seq: u64,
        /// Temperature, degrees C.
        pub temperature: f32,
        /// Reading.
        pub value: f64,
    }

    #[test]
    fn a_field_added_to_the_struct_is_in_the_schema_and_round_trips() {
        let before = Probe::SCHEMA_TEXT;
        let after = ProbeWithTemperature::SCHEMA_TEXT;
        let added = "# Temperature, degrees C.\nfloat32 temperature\n";
        assert!(!before.contains(added));
        assert_eq!(after.replacen(added, "", 1), before);

        let probe = ProbeWithTemperature {
            seq: 9,
            temperature: 21.5,
            value: 0.1 + 0.2,
        };
        let mut buf = Vec::new();
        probe.encode(&mut buf);
        assert_eq!(ProbeWithTemperature::decode(&buf), Ok(probe));
        // seq 8, temperature 4, padding 4, value 8.
        assert_eq!(buf.len(), 4 + 8 + 4 + 4 + 8);
    }
}

/// A message that gained two fields at its end: data written before they existed still decodes.
mod added_at_the_end {
    use onav_msg::Message;

    /// A reading, as first written.
    #[derive(Clone, Copy, Debug, Default, PartialEq, Message)]
    #[msg(name = "lab_msgs/msg/Reading")]
    pub struct Reading {
        /// Seq.
        pub seq: u64,
        /// Value.
        pub value: f64,
        /// A code.
        pub code: u32,
    }

    /// The same reading with a gain and a flag added later.
    #[derive(Clone, Copy, Debug, PartialEq, Message)]
    #[msg(name = "lab_msgs/msg/Reading")]
    pub struct ReadingWithGain {
        /// Seq.
        pub seq: u64,
        /// Value.
        pub value: f64,
        /// A code.
        pub code: u32,
        /// Gain (1 in data written before it existed).
        #[msg(default_if_absent)]
        pub gain: f64,
        /// A flag.
        #[msg(default_if_absent)]
        pub flag: u8,
    }

    impl Default for ReadingWithGain {
        fn default() -> Self {
            ReadingWithGain {
                seq: 0,
                value: 0.0,
                code: 0,
                gain: 1.0,
                flag: 7,
            }
        }
    }

    #[test]
    fn old_data_reads_the_added_fields_as_their_defaults_and_cut_data_is_still_refused() {
        let old = Reading {
            seq: 3,
            value: 0.5,
            code: 9,
        };
        let mut buf = Vec::new();
        old.encode(&mut buf);
        let read = ReadingWithGain::decode(&buf).expect("old data decodes");
        assert_eq!(
            (read.seq, read.value, read.code, read.gain, read.flag),
            (3, 0.5, 9, 1.0, 7)
        );
        // Cut inside the old fields: an error as before.
        assert!(ReadingWithGain::decode(&buf[..buf.len() - 1]).is_err());

        let new = ReadingWithGain {
            gain: 0.25,
            flag: 1,
            ..read
        };
        new.encode(&mut buf);
        assert_eq!(ReadingWithGain::decode(&buf), Ok(new));
        // Only the gain written (a version between the two): the flag is its default.
        let gain_only = ReadingWithGain::decode(&buf[..buf.len() - 1]).expect("decodes");
        assert_eq!((gain_only.gain, gain_only.flag), (0.25, 7));
        // Cut inside an added field: an error, not a default.
        assert!(ReadingWithGain::decode(&buf[..buf.len() - 1 - 4]).is_err());
    }
}
