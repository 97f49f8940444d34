//! The logged payloads checked against their schema texts with no code of ours in the way:
//!
//! - the field names and order of every schema text are the payload struct's own, as Rust's
//!   `#[derive(Debug)]` (written independently of `#[derive(Message)]`) prints them;
//! - random payloads encoded by the derived codec are decoded by `cdr-encoding` (RustDDS's
//!   CDR, driven by a small ros2msg parser walking the schema text), every field compared
//!   with the payload (f64s by bits); and `cdr-encoding`'s bytes for the same values are our
//!   bytes, and decode with ours back to the payload.

#![allow(clippy::unwrap_used)]

use std::collections::HashMap;
use std::fmt;

use byteorder::LittleEndian;
use cdr_encoding::CdrDeserializer;
use onav_bus::{
    Body, DriveCommand, MocapFrame, NavState, TickTiming, TrialEvent, BODY_NAME_LEN, MAX_BODIES,
    REASON_LEN,
};
use onav_logger::schema::{DecodeError, Logged};
use proptest::prelude::*;
use serde::de::{self, DeserializeSeed, SeqAccess, Visitor};
use serde::ser::{self, Serialize, SerializeSeq, SerializeTuple};

/// The CDR_LE encapsulation header (not part of what `cdr-encoding` reads or writes).
const HEADER: [u8; 4] = [0, 1, 0, 0];

// ---- A ros2msg parser ----------------------------------------------------------------------

/// A primitive ROS type.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Prim {
    Bool,
    U8,
    I8,
    U16,
    I16,
    U32,
    I32,
    U64,
    I64,
    F32,
    F64,
    Str,
}

/// A field's element type.
#[derive(Clone, Debug, PartialEq)]
enum Elem {
    Prim(Prim),
    /// A message, `pkg/Name`.
    Msg(String),
}

/// Single, fixed array, or sequence.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Arr {
    One,
    Fixed(usize),
    Seq,
}

#[derive(Clone, Debug, PartialEq)]
struct FieldDef {
    name: String,
    elem: Elem,
    arr: Arr,
}

/// A parsed schema text: each message's fields, by `pkg/Name`.
#[derive(Debug)]
struct Schema {
    top: String,
    msgs: HashMap<String, Vec<FieldDef>>,
}

impl Schema {
    /// Parses the ROS 2 concatenated form of `type_name` (`pkg/msg/Name`).
    fn parse(type_name: &str, text: &str) -> Schema {
        let sep = format!("\n{}\n", "=".repeat(80));
        let mut parts = type_name.split('/');
        let (pkg, _, name) = (parts.next().unwrap(), parts.next(), parts.next().unwrap());
        let top = format!("{pkg}/{name}");
        let mut msgs = HashMap::new();
        for (i, section) in text.split(sep.as_str()).enumerate() {
            let (full, body) = if i == 0 {
                (top.clone(), section)
            } else {
                let (first, rest) = section.split_once('\n').unwrap();
                let full = first.strip_prefix("MSG: ").expect("a MSG: line");
                (full.to_owned(), rest)
            };
            let package = full.split('/').next().unwrap().to_owned();
            let mut fields = Vec::new();
            for line in body.lines() {
                let line = line.split('#').next().unwrap().trim();
                if line.is_empty() {
                    continue;
                }
                let mut tokens = line.split_whitespace();
                let ty = tokens.next().unwrap();
                let name = tokens.next().expect("a field or constant name");
                if name.contains('=') || ty.contains('=') {
                    continue; // a constant
                }
                let (base, arr) = match ty.split_once('[') {
                    None => (ty, Arr::One),
                    Some((base, rest)) => {
                        let inner = rest.strip_suffix(']').unwrap();
                        if inner.is_empty() || inner.starts_with("<=") {
                            (base, Arr::Seq)
                        } else {
                            (base, Arr::Fixed(inner.parse().unwrap()))
                        }
                    }
                };
                let elem = match base {
                    "bool" => Elem::Prim(Prim::Bool),
                    "uint8" | "byte" | "char" => Elem::Prim(Prim::U8),
                    "int8" => Elem::Prim(Prim::I8),
                    "uint16" => Elem::Prim(Prim::U16),
                    "int16" => Elem::Prim(Prim::I16),
                    "uint32" => Elem::Prim(Prim::U32),
                    "int32" => Elem::Prim(Prim::I32),
                    "uint64" => Elem::Prim(Prim::U64),
                    "int64" => Elem::Prim(Prim::I64),
                    "float32" => Elem::Prim(Prim::F32),
                    "float64" => Elem::Prim(Prim::F64),
                    "string" => Elem::Prim(Prim::Str),
                    other if other.contains('/') => Elem::Msg(other.to_owned()),
                    other => Elem::Msg(format!("{package}/{other}")),
                };
                fields.push(FieldDef {
                    name: name.to_owned(),
                    elem,
                    arr,
                });
            }
            msgs.insert(full, fields);
        }
        Schema { top, msgs }
    }

    fn fields(&self, msg: &str) -> &[FieldDef] {
        self.msgs
            .get(msg)
            .unwrap_or_else(|| panic!("{msg} not in the schema"))
    }

    /// Decodes CDR (after the header) with `cdr-encoding`, field by field as the schema says.
    fn deserialize(&self, data: &[u8]) -> Result<(Value, usize), cdr_encoding::Error> {
        let mut de = CdrDeserializer::<LittleEndian>::new(data);
        let value = ElemSeed {
            schema: self,
            elem: &Elem::Msg(self.top.clone()),
        }
        .deserialize(&mut de)?;
        Ok((value, de.bytes_consumed()))
    }

    /// Encodes a value (without the header) with `cdr-encoding`, as the schema says.
    fn serialize(&self, value: &Value) -> Vec<u8> {
        cdr_encoding::to_vec::<_, LittleEndian>(&Typed {
            schema: self,
            elem: &Elem::Msg(self.top.clone()),
            arr: Arr::One,
            value,
        })
        .unwrap()
    }
}

// ---- Values, both ways through cdr-encoding -----------------------------------------------

/// A decoded field value; floats by their bits.
#[derive(Clone, Debug, PartialEq)]
enum Value {
    Bool(bool),
    U(u64),
    I(i64),
    F32(u32),
    F64(u64),
    Str(String),
    List(Vec<Value>),
    Msg(Vec<(String, Value)>),
}

struct ElemSeed<'a> {
    schema: &'a Schema,
    elem: &'a Elem,
}

impl<'de> DeserializeSeed<'de> for ElemSeed<'_> {
    type Value = Value;
    fn deserialize<D: de::Deserializer<'de>>(self, de: D) -> Result<Value, D::Error> {
        use serde::Deserialize;
        Ok(match self.elem {
            Elem::Prim(Prim::Bool) => Value::Bool(bool::deserialize(de)?),
            Elem::Prim(Prim::U8) => Value::U(u8::deserialize(de)?.into()),
            Elem::Prim(Prim::I8) => Value::I(i8::deserialize(de)?.into()),
            Elem::Prim(Prim::U16) => Value::U(u16::deserialize(de)?.into()),
            Elem::Prim(Prim::I16) => Value::I(i16::deserialize(de)?.into()),
            Elem::Prim(Prim::U32) => Value::U(u32::deserialize(de)?.into()),
            Elem::Prim(Prim::I32) => Value::I(i32::deserialize(de)?.into()),
            Elem::Prim(Prim::U64) => Value::U(u64::deserialize(de)?),
            Elem::Prim(Prim::I64) => Value::I(i64::deserialize(de)?),
            Elem::Prim(Prim::F32) => Value::F32(f32::deserialize(de)?.to_bits()),
            Elem::Prim(Prim::F64) => Value::F64(f64::deserialize(de)?.to_bits()),
            Elem::Prim(Prim::Str) => Value::Str(String::deserialize(de)?),
            Elem::Msg(name) => {
                let fields = self.schema.fields(name);
                de.deserialize_tuple(
                    fields.len(),
                    StructVisitor {
                        schema: self.schema,
                        fields,
                    },
                )?
            }
        })
    }
}

struct FieldSeed<'a> {
    schema: &'a Schema,
    field: &'a FieldDef,
}

impl<'de> DeserializeSeed<'de> for FieldSeed<'_> {
    type Value = Value;
    fn deserialize<D: de::Deserializer<'de>>(self, de: D) -> Result<Value, D::Error> {
        let elem = ElemSeed {
            schema: self.schema,
            elem: &self.field.elem,
        };
        let list = ListVisitor {
            schema: self.schema,
            elem: &self.field.elem,
        };
        match self.field.arr {
            Arr::One => elem.deserialize(de),
            Arr::Fixed(n) => de.deserialize_tuple(n, list),
            Arr::Seq => de.deserialize_seq(list),
        }
    }
}

struct StructVisitor<'a> {
    schema: &'a Schema,
    fields: &'a [FieldDef],
}

impl<'de> Visitor<'de> for StructVisitor<'_> {
    type Value = Value;
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a message")
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Value, A::Error> {
        let mut out = Vec::new();
        for field in self.fields {
            let value = seq
                .next_element_seed(FieldSeed {
                    schema: self.schema,
                    field,
                })?
                .ok_or_else(|| de::Error::custom("missing field"))?;
            out.push((field.name.clone(), value));
        }
        Ok(Value::Msg(out))
    }
}

struct ListVisitor<'a> {
    schema: &'a Schema,
    elem: &'a Elem,
}

impl<'de> Visitor<'de> for ListVisitor<'_> {
    type Value = Value;
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("an array")
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Value, A::Error> {
        let mut out = Vec::new();
        while let Some(v) = seq.next_element_seed(ElemSeed {
            schema: self.schema,
            elem: self.elem,
        })? {
            out.push(v);
        }
        Ok(Value::List(out))
    }
}

/// A value with its schema type, to serialize.
struct Typed<'a> {
    schema: &'a Schema,
    elem: &'a Elem,
    arr: Arr,
    value: &'a Value,
}

impl Serialize for Typed<'_> {
    fn serialize<S: ser::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let bad = || ser::Error::custom(format!("{:?} is not a {:?}", self.value, self.elem));
        let one = |value| Typed {
            schema: self.schema,
            elem: self.elem,
            arr: Arr::One,
            value,
        };
        match (self.arr, self.value) {
            (Arr::Fixed(n), Value::List(items)) => {
                if items.len() != n {
                    return Err(bad());
                }
                let mut t = s.serialize_tuple(n)?;
                for item in items {
                    t.serialize_element(&one(item))?;
                }
                t.end()
            }
            (Arr::Seq, Value::List(items)) => {
                let mut q = s.serialize_seq(Some(items.len()))?;
                for item in items {
                    q.serialize_element(&one(item))?;
                }
                q.end()
            }
            (Arr::One, value) => match (self.elem, value) {
                (Elem::Prim(Prim::Bool), Value::Bool(v)) => s.serialize_bool(*v),
                (Elem::Prim(Prim::U8), Value::U(v)) => s.serialize_u8(*v as u8),
                (Elem::Prim(Prim::I8), Value::I(v)) => s.serialize_i8(*v as i8),
                (Elem::Prim(Prim::U16), Value::U(v)) => s.serialize_u16(*v as u16),
                (Elem::Prim(Prim::I16), Value::I(v)) => s.serialize_i16(*v as i16),
                (Elem::Prim(Prim::U32), Value::U(v)) => s.serialize_u32(*v as u32),
                (Elem::Prim(Prim::I32), Value::I(v)) => s.serialize_i32(*v as i32),
                (Elem::Prim(Prim::U64), Value::U(v)) => s.serialize_u64(*v),
                (Elem::Prim(Prim::I64), Value::I(v)) => s.serialize_i64(*v),
                (Elem::Prim(Prim::F32), Value::F32(v)) => s.serialize_f32(f32::from_bits(*v)),
                (Elem::Prim(Prim::F64), Value::F64(v)) => s.serialize_f64(f64::from_bits(*v)),
                (Elem::Prim(Prim::Str), Value::Str(v)) => s.serialize_str(v),
                (Elem::Msg(name), Value::Msg(values)) => {
                    let fields = self.schema.fields(name);
                    if fields.len() != values.len() {
                        return Err(bad());
                    }
                    let mut t = s.serialize_tuple(fields.len())?;
                    for (field, (value_name, value)) in fields.iter().zip(values) {
                        if &field.name != value_name {
                            return Err(bad());
                        }
                        t.serialize_element(&Typed {
                            schema: self.schema,
                            elem: &field.elem,
                            arr: field.arr,
                            value,
                        })?;
                    }
                    t.end()
                }
                _ => Err(bad()),
            },
            _ => Err(bad()),
        }
    }
}

// ---- What each payload's message must hold, written out by hand ----------------------------

/// The text a NUL-padded field is carried as: up to the first NUL, cut at its last valid
/// UTF-8 character.
fn text_of(field: &[u8]) -> String {
    let end = field.iter().position(|&b| b == 0).unwrap_or(field.len());
    match std::str::from_utf8(&field[..end]) {
        Ok(text) => text.to_owned(),
        Err(e) => std::str::from_utf8(&field[..e.valid_up_to()])
            .unwrap()
            .to_owned(),
    }
}

fn msg(fields: Vec<(&str, Value)>) -> Value {
    Value::Msg(fields.into_iter().map(|(n, v)| (n.to_owned(), v)).collect())
}

fn u(v: impl Into<u64>) -> Value {
    Value::U(v.into())
}

fn f(v: f64) -> Value {
    Value::F64(v.to_bits())
}

fn floats(values: &[f64]) -> Value {
    Value::List(values.iter().map(|&v| f(v)).collect())
}

fn body_value(b: &Body) -> Value {
    msg(vec![
        ("id", u(b.id)),
        ("flags", u(b.flags)),
        ("name", Value::Str(text_of(&b.name))),
        ("pos", floats(&b.pos)),
        ("quat", floats(&b.quat)),
    ])
}

fn frame_value(m: &MocapFrame) -> Value {
    let in_use = (m.body_count as usize).min(MAX_BODIES);
    msg(vec![
        ("seq", u(m.seq)),
        ("frame_number", u(m.frame_number)),
        ("source_time_ns", u(m.source_time_ns)),
        ("receive_time_ns", u(m.receive_time_ns)),
        ("publish_time_ns", u(m.publish_time_ns)),
        ("body_count", u(m.body_count)),
        ("reserved", u(m.reserved)),
        (
            "bodies",
            Value::List(m.bodies[..in_use].iter().map(body_value).collect()),
        ),
    ])
}

fn cmd_value(m: &DriveCommand) -> Value {
    msg(vec![
        ("seq", u(m.seq)),
        ("tick", u(m.tick)),
        ("stamp_ns", u(m.stamp_ns)),
        ("v", f(m.v)),
        ("omega", f(m.omega)),
        ("mode", u(m.mode)),
        ("reserved", u(m.reserved)),
        ("input_frame_number", u(m.input_frame_number)),
        ("input_seq", u(m.input_seq)),
    ])
}

fn state_value(m: &NavState) -> Value {
    msg(vec![
        ("seq", u(m.seq)),
        ("tick", u(m.tick)),
        ("stamp_ns", u(m.stamp_ns)),
        ("z", f(m.z)),
        ("u", f(m.u)),
        ("focal_id", Value::I(m.focal_id)),
        ("eta_h", f(m.eta_h)),
        ("chi", f(m.chi)),
        ("kappa", f(m.kappa)),
        ("phi", f(m.phi)),
        ("robot_x", f(m.robot_x)),
        ("robot_y", f(m.robot_y)),
        ("robot_theta", f(m.robot_theta)),
        ("mode", u(m.mode)),
        ("candidates", u(m.candidates)),
        ("tanh_z", f(m.tanh_z)),
        ("u_star", f(m.u_star)),
        ("goal_x", f(m.goal_x)),
        ("goal_y", f(m.goal_y)),
        ("speed_scale", f(m.speed_scale)),
        ("ttc", f(m.ttc)),
        ("ttc_id", Value::I(m.ttc_id)),
    ])
}

fn timing_value(m: &TickTiming) -> Value {
    msg(vec![
        ("seq", u(m.seq)),
        ("tick", u(m.tick)),
        ("deadline_ns", u(m.deadline_ns)),
        ("wake_ns", u(m.wake_ns)),
        ("input_received_ns", u(m.input_received_ns)),
        ("input_published_ns", u(m.input_published_ns)),
        ("compute_done_ns", u(m.compute_done_ns)),
        ("publish_ns", u(m.publish_ns)),
        ("overruns", u(m.overruns)),
        ("input_gaps", u(m.input_gaps)),
        ("lateness_ns", u(m.lateness_ns)),
    ])
}

fn event_value(m: &TrialEvent) -> Value {
    msg(vec![
        ("seq", u(m.seq)),
        ("stamp_ns", u(m.stamp_ns)),
        ("tick", u(m.tick)),
        ("kind", u(m.kind)),
        ("origin", u(m.origin)),
        ("reason", Value::Str(text_of(&m.reason))),
    ])
}

/// Ours to `cdr-encoding` and back: returns our decode of `cdr-encoding`'s bytes.
fn both_ways<M: Logged>(
    payload: &M,
    want: &Value,
) -> Result<Result<M, DecodeError>, TestCaseError> {
    let schema = Schema::parse(M::CHANNEL.schema_name(), M::CHANNEL.schema_text());
    let mut ours = Vec::new();
    payload.encode_cdr(&mut ours);
    prop_assert_eq!(&ours[..4], &HEADER);
    let (got, used) = schema
        .deserialize(&ours[4..])
        .map_err(|e| TestCaseError::fail(format!("cdr-encoding refused our bytes: {e}")))?;
    prop_assert_eq!(&got, want);
    prop_assert_eq!(used, ours.len() - 4, "cdr-encoding read every byte");

    let theirs = schema.serialize(want);
    prop_assert_eq!(&theirs[..], &ours[4..], "cdr-encoding writes our bytes");
    let mut data = HEADER.to_vec();
    data.extend_from_slice(&theirs);
    Ok(M::decode_cdr(&data))
}

// ---- Strategies ----------------------------------------------------------------------------

/// Any f64, NaN payloads, infinities, subnormals and -0.0 included.
fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => any::<u64>().prop_map(f64::from_bits),
        1 => Just(-0.0),
        1 => Just(f64::NAN),
        1 => any::<f64>(),
    ]
}

/// A NUL-padded field as shared memory may hold it: ASCII, multi-byte, cut or invalid text,
/// a NUL or none, garbage after.
fn text_field<const N: usize>() -> impl Strategy<Value = [u8; N]> {
    let byte = prop_oneof![
        6 => b'a'..=b'z',
        1 => Just(0u8),
        1 => Just(0xc3u8),
        1 => Just(0xa9u8),
        1 => Just(0xe2u8),
        1 => any::<u8>(),
    ];
    (prop::collection::vec(byte, N), 0..=N).prop_map(|(bytes, nul)| {
        let mut out = [0u8; N];
        out.copy_from_slice(&bytes);
        if let Some(b) = out.get_mut(nul) {
            *b = 0;
        }
        out
    })
}

fn any_body() -> impl Strategy<Value = Body> {
    (
        any::<u32>(),
        0u32..4,
        text_field::<BODY_NAME_LEN>(),
        [any_f64(), any_f64(), any_f64()],
        [any_f64(), any_f64(), any_f64(), any_f64()],
    )
        .prop_map(|(id, flags, name, pos, quat)| Body {
            id,
            flags,
            name,
            pos,
            quat,
        })
}

fn any_frame() -> impl Strategy<Value = MocapFrame> {
    (
        [
            any::<u64>(),
            any::<u64>(),
            any::<u64>(),
            any::<u64>(),
            any::<u64>(),
        ],
        prop_oneof![8 => 0..=MAX_BODIES as u32, 1 => any::<u32>()],
        any::<u32>(),
        prop::collection::vec(any_body(), MAX_BODIES),
    )
        .prop_map(
            |([seq, number, source, receive, publish], count, reserved, bodies)| {
                let mut frame = MocapFrame {
                    seq,
                    frame_number: number,
                    source_time_ns: source,
                    receive_time_ns: receive,
                    publish_time_ns: publish,
                    body_count: count,
                    reserved,
                    ..MocapFrame::EMPTY
                };
                frame.bodies.copy_from_slice(&bodies);
                frame
            },
        )
}

fn any_cmd() -> impl Strategy<Value = DriveCommand> {
    (
        [
            any::<u64>(),
            any::<u64>(),
            any::<u64>(),
            any::<u64>(),
            any::<u64>(),
        ],
        any_f64(),
        any_f64(),
        any::<u32>(),
        any::<u32>(),
    )
        .prop_map(
            |([seq, tick, stamp_ns, input_frame_number, input_seq], v, omega, mode, reserved)| {
                DriveCommand {
                    seq,
                    tick,
                    stamp_ns,
                    v,
                    omega,
                    mode,
                    reserved,
                    input_frame_number,
                    input_seq,
                }
            },
        )
}

fn any_state() -> impl Strategy<Value = NavState> {
    (
        [any::<u64>(), any::<u64>(), any::<u64>()],
        prop::array::uniform9(any_f64()),
        prop::array::uniform7(any_f64()),
        any::<i64>(),
        any::<u32>(),
        any::<u32>(),
    )
        .prop_map(
            |([seq, tick, stamp_ns], a, b, focal_id, mode, candidates)| NavState {
                seq,
                tick,
                stamp_ns,
                z: a[0],
                u: a[1],
                focal_id,
                eta_h: a[2],
                chi: a[3],
                kappa: a[4],
                phi: a[5],
                robot_x: a[6],
                robot_y: a[7],
                robot_theta: a[8],
                mode,
                candidates: candidates ^ b[0].to_bits() as u32,
                tanh_z: b[1],
                u_star: b[2],
                goal_x: b[3],
                goal_y: b[4],
                speed_scale: b[1],
                ttc: b[2],
                ttc_id: focal_id ^ b[0].to_bits() as i64,
            },
        )
}

fn any_timing() -> impl Strategy<Value = TickTiming> {
    prop::array::uniform11(any::<u64>()).prop_map(|t| TickTiming {
        seq: t[0],
        tick: t[1],
        deadline_ns: t[2],
        wake_ns: t[3],
        input_received_ns: t[4],
        input_published_ns: t[5],
        compute_done_ns: t[6],
        publish_ns: t[7],
        overruns: t[8],
        input_gaps: t[9],
        lateness_ns: t[10],
    })
}

fn any_event() -> impl Strategy<Value = TrialEvent> {
    (
        [any::<u64>(), any::<u64>(), any::<u64>()],
        any::<u32>(),
        any::<u32>(),
        text_field::<REASON_LEN>(),
    )
        .prop_map(|([seq, stamp_ns, tick], kind, origin, reason)| TrialEvent {
            seq,
            stamp_ns,
            tick,
            kind,
            origin,
            reason,
        })
}

/// A text field holds `text` and zeros after it.
fn nul_padded(field: &[u8], text: &str) -> bool {
    field.starts_with(text.as_bytes()) && field[text.len()..].iter().all(|&b| b == 0)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn frames_agree_with_cdr_encoding_both_ways(frame in any_frame()) {
        let want = frame_value(&frame);
        let back = both_ways(&frame, &want)?;
        if frame.body_count as usize > MAX_BODIES {
            let refused = matches!(back, Err(DecodeError::SequenceLength { .. }));
            prop_assert!(refused, "a count above capacity is refused");
        } else {
            let back = back.unwrap();
            prop_assert_eq!(frame_value(&back), want);
            for (i, body) in back.bodies.iter().enumerate() {
                if i < frame.body_count as usize {
                    prop_assert!(nul_padded(&body.name, &text_of(&frame.bodies[i].name)));
                } else {
                    prop_assert_eq!(body, &Body::EMPTY, "unused slot {} restored", i);
                }
            }
        }
    }

    #[test]
    fn commands_agree_with_cdr_encoding_both_ways(cmd in any_cmd()) {
        let want = cmd_value(&cmd);
        prop_assert_eq!(cmd_value(&both_ways(&cmd, &want)?.unwrap()), want);
    }

    #[test]
    fn states_agree_with_cdr_encoding_both_ways(state in any_state()) {
        let want = state_value(&state);
        prop_assert_eq!(state_value(&both_ways(&state, &want)?.unwrap()), want);
    }

    #[test]
    fn timings_agree_with_cdr_encoding_both_ways(timing in any_timing()) {
        let want = timing_value(&timing);
        prop_assert_eq!(timing_value(&both_ways(&timing, &want)?.unwrap()), want);
    }

    #[test]
    fn events_agree_with_cdr_encoding_both_ways(event in any_event()) {
        let want = event_value(&event);
        let back = both_ways(&event, &want)?.unwrap();
        prop_assert_eq!(event_value(&back), want);
        prop_assert!(nul_padded(&back.reason, &text_of(&event.reason)));
    }
}

// ---- Field names and order: the schema's are the struct's -----------------------------------

/// The top-level field names of a `#[derive(Debug)]` struct's output, in order.
fn debug_field_names(debug: &str) -> Vec<String> {
    let mut names = Vec::new();
    let mut depth = 0;
    let mut token = String::new();
    let mut in_string = false;
    for c in debug.chars() {
        if in_string {
            in_string = c != '"';
            continue;
        }
        match c {
            '"' => in_string = true,
            '{' | '[' | '(' => {
                depth += 1;
                token.clear();
            }
            '}' | ']' | ')' => depth -= 1,
            ':' if depth == 1 && !token.is_empty() => {
                names.push(token.trim().to_owned());
                token.clear();
            }
            ',' => token.clear(),
            c if depth == 1 && (c.is_alphanumeric() || c == '_' || c == ' ') => token.push(c),
            _ => token.clear(),
        }
    }
    names
}

fn schema_field_names(schema: &Schema, msg: &str) -> Vec<String> {
    schema.fields(msg).iter().map(|f| f.name.clone()).collect()
}

#[test]
fn every_schema_names_the_struct_fields_in_the_struct_order() {
    let check = |name: &str, text: &str, debug: String, nested: Option<(&str, String)>| {
        let schema = Schema::parse(name, text);
        assert_eq!(
            schema_field_names(&schema, &schema.top),
            debug_field_names(&debug),
            "{name}: {debug}"
        );
        if let Some((msg, debug)) = nested {
            assert_eq!(
                schema_field_names(&schema, msg),
                debug_field_names(&debug),
                "{msg}"
            );
        }
    };
    fn texts<M: Logged>() -> (&'static str, &'static str) {
        (M::CHANNEL.schema_name(), M::CHANNEL.schema_text())
    }
    let (n, t) = texts::<MocapFrame>();
    let body = format!("{:?}", Body::EMPTY);
    check(
        n,
        t,
        format!("{:?}", MocapFrame::EMPTY),
        Some(("onav_msgs/Body", body)),
    );
    let (n, t) = texts::<DriveCommand>();
    check(n, t, format!("{:?}", DriveCommand::default()), None);
    let (n, t) = texts::<NavState>();
    check(n, t, format!("{:?}", NavState::default()), None);
    let (n, t) = texts::<TickTiming>();
    check(n, t, format!("{:?}", TickTiming::default()), None);
    let (n, t) = texts::<TrialEvent>();
    check(n, t, format!("{:?}", TrialEvent::default()), None);
}

#[test]
fn the_debug_parser_reads_nested_structs_and_strings() {
    assert_eq!(
        debug_field_names(r#"A { x: [B { y: 1 }], s: "a: b, c", z: (1, 2) }"#),
        ["x", "s", "z"]
    );
}
