//! `ros2msg` definitions, built at compile time from each message's [`Definition`].
//!
//! A [`Definition`] is a message's own lines: comments (from its doc comments), constants
//! (`uint32 MODE_RUN=0`) and fields (`float64[3] pos`). Its schema text is the ROS 2
//! concatenated form that `mcap-ros2-support`, Foxglove and rosbag2 read: the definition,
//! then each message it uses, depth first, each once, after a line of 80 `=` and a
//! `MSG: pkg/Name` line. A nested type in the same package is written by its short name
//! (`Body[] bodies`), one in another package as `pkg/Name`.
//!
//! The text is a `&'static str` computed by `const fn`s ([`schema_text!`](crate::schema_text)):
//! no allocation, no lazy initialisation, and a definition too long or not UTF-8 is a
//! compile error.

use crate::field::Integer;

/// The separator line between concatenated definitions.
pub const SEPARATOR: &str =
    "\n================================================================================\n";

/// Most distinct nested messages one schema can name.
pub const MAX_DEPENDENCIES: usize = 64;

/// One message's own definition: its ROS type name and its lines.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Definition {
    /// The ROS 2 type name, `pkg/msg/Name`.
    pub name: &'static str,
    /// The lines, in order.
    pub lines: &'static [Line],
}

/// One piece of a definition.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Line {
    /// Literal text: comment lines (`# ...\n`) and blank lines.
    Text {
        /// The text, newlines included.
        text: &'static str,
    },
    /// Constant lines, `TYPE NAME=VALUE`, one each.
    Constants {
        /// The constants.
        constants: &'static [Constant],
    },
    /// A field line, `TYPE NAME`.
    Field {
        /// Its type.
        ty: FieldType,
        /// Its name.
        name: &'static str,
    },
}

/// A ROS constant: `uint32 MODE_RUN=0`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Constant {
    /// The ROS type (an integer type).
    pub ty: &'static str,
    /// The name.
    pub name: &'static str,
    /// The value.
    pub value: i128,
}

impl Constant {
    /// A constant of an integer value, its ROS type from the value's Rust type.
    pub const fn of<T: Integer>(name: &'static str, _value: &T, value: i128) -> Constant {
        Constant {
            ty: T::ROS_TYPE,
            name,
            value,
        }
    }
}

/// The type of a field line.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FieldType {
    /// The element.
    pub element: ElementType,
    /// Single, fixed array or sequence.
    pub array: Array,
}

/// The element type of a field.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ElementType {
    /// A primitive, by its ROS name (`uint32`).
    Primitive {
        /// The ROS name.
        name: &'static str,
    },
    /// A `string`.
    String,
    /// A nested message.
    Message {
        /// Its definition.
        definition: &'static Definition,
    },
}

/// How many elements a field holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Array {
    /// One.
    Single,
    /// Exactly `len` (`float64[3]`).
    Fixed {
        /// The length.
        len: usize,
    },
    /// Any number, counted in the CDR (`Body[]`).
    Sequence,
}

impl FieldType {
    /// A single primitive.
    pub const fn primitive(name: &'static str) -> FieldType {
        FieldType {
            element: ElementType::Primitive { name },
            array: Array::Single,
        }
    }

    /// The same element, `array` many.
    pub const fn with_array(self, array: Array) -> FieldType {
        FieldType {
            element: self.element,
            array,
        }
    }
}

/// The bytes of a schema text being built; with `N` = 0 it only counts them.
struct Out<const N: usize> {
    bytes: [u8; N],
    len: usize,
}

impl<const N: usize> Out<N> {
    const fn bytes(&mut self, bytes: &[u8]) {
        let mut i = 0;
        while i < bytes.len() {
            self.byte(bytes[i]);
            i += 1;
        }
    }

    const fn byte(&mut self, byte: u8) {
        if self.len < N {
            self.bytes[self.len] = byte;
        }
        self.len += 1;
    }

    const fn str(&mut self, text: &str) {
        self.bytes(text.as_bytes());
    }

    const fn number(&mut self, value: i128) {
        if value < 0 {
            self.byte(b'-');
        }
        let mut n = value.unsigned_abs();
        let mut digits = [0u8; 40];
        let mut k = 0;
        loop {
            digits[k] = b'0' + (n % 10) as u8;
            n /= 10;
            k += 1;
            if n == 0 {
                break;
            }
        }
        while k > 0 {
            k -= 1;
            self.byte(digits[k]);
        }
    }
}

/// `pkg` of `pkg/msg/Name`.
const fn package(name: &str) -> &[u8] {
    let bytes = name.as_bytes();
    let mut i = 0;
    while i < bytes.len() && bytes[i] != b'/' {
        i += 1;
    }
    bytes.split_at(i).0
}

/// `Name` of `pkg/msg/Name`.
const fn short(name: &str) -> &[u8] {
    let bytes = name.as_bytes();
    let mut i = bytes.len();
    while i > 0 && bytes[i - 1] != b'/' {
        i -= 1;
    }
    bytes.split_at(i).1
}

const fn same(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    let mut i = 0;
    while i < a.len() {
        if a[i] != b[i] {
            return false;
        }
        i += 1;
    }
    true
}

/// The nested messages of a definition, depth first, each once.
struct Dependencies {
    list: [Option<&'static Definition>; MAX_DEPENDENCIES],
    len: usize,
}

impl Dependencies {
    const fn contains(&self, name: &str) -> bool {
        let mut i = 0;
        while i < self.len {
            if let Some(d) = self.list[i] {
                if same(d.name.as_bytes(), name.as_bytes()) {
                    return true;
                }
            }
            i += 1;
        }
        false
    }

    const fn collect(&mut self, def: &'static Definition) {
        let mut i = 0;
        while i < def.lines.len() {
            if let Line::Field {
                ty:
                    FieldType {
                        element: ElementType::Message { definition },
                        ..
                    },
                ..
            } = def.lines[i]
            {
                if !self.contains(definition.name) {
                    assert!(
                        self.len < MAX_DEPENDENCIES,
                        "a schema names more than MAX_DEPENDENCIES messages"
                    );
                    self.list[self.len] = Some(definition);
                    self.len += 1;
                    self.collect(definition);
                }
            }
            i += 1;
        }
    }
}

/// A field type as written in a definition of the package of `parent`.
const fn field_type<const N: usize>(ty: &FieldType, parent: &str, out: &mut Out<N>) {
    match ty.element {
        ElementType::Primitive { name } => out.str(name),
        ElementType::String => out.str("string"),
        ElementType::Message { definition } => {
            if !same(package(definition.name), package(parent)) {
                out.bytes(package(definition.name));
                out.byte(b'/');
            }
            out.bytes(short(definition.name));
        }
    }
    match ty.array {
        Array::Single => {}
        Array::Fixed { len } => {
            out.byte(b'[');
            out.number(len as i128);
            out.byte(b']');
        }
        Array::Sequence => out.str("[]"),
    }
}

/// One definition's own lines.
const fn definition<const N: usize>(def: &Definition, out: &mut Out<N>) {
    let mut i = 0;
    while i < def.lines.len() {
        match &def.lines[i] {
            Line::Text { text } => out.str(text),
            Line::Constants { constants } => {
                let mut k = 0;
                while k < constants.len() {
                    let c = &constants[k];
                    out.str(c.ty);
                    out.byte(b' ');
                    out.str(c.name);
                    out.byte(b'=');
                    out.number(c.value);
                    out.byte(b'\n');
                    k += 1;
                }
            }
            Line::Field { ty, name } => {
                field_type(ty, def.name, out);
                out.byte(b' ');
                out.str(name);
                out.byte(b'\n');
            }
        }
        i += 1;
    }
}

/// The full schema text of `def` into `N` bytes (counting them when `N` is too small).
const fn render<const N: usize>(def: &'static Definition) -> Out<N> {
    let mut out = Out {
        bytes: [0; N],
        len: 0,
    };
    definition(def, &mut out);
    let mut deps = Dependencies {
        list: [None; MAX_DEPENDENCIES],
        len: 0,
    };
    deps.collect(def);
    let mut i = 0;
    while i < deps.len {
        if let Some(dep) = deps.list[i] {
            out.str(SEPARATOR);
            out.str("MSG: ");
            out.bytes(package(dep.name));
            out.byte(b'/');
            out.bytes(short(dep.name));
            out.byte(b'\n');
            definition(dep, &mut out);
        }
        i += 1;
    }
    out
}

/// Bytes of the schema text of `def`.
pub const fn text_len(def: &'static Definition) -> usize {
    render::<0>(def).len
}

/// The schema text of `def`, in exactly `N` = [`text_len`] bytes.
pub const fn text_bytes<const N: usize>(def: &'static Definition) -> [u8; N] {
    let out = render::<N>(def);
    assert!(out.len == N, "text_bytes needs N = text_len(def)");
    out.bytes
}

/// The bytes of a schema text as a `&str` (a compile error if they are not UTF-8).
pub const fn utf8(bytes: &'static [u8]) -> &'static str {
    match core::str::from_utf8(bytes) {
        Ok(text) => text,
        Err(_) => panic!("a schema text is not UTF-8"),
    }
}

/// The schema text of a [`Message`](crate::Message) type, as a `&'static str` constant
/// (what `#[derive(Message)]` sets as [`Message::SCHEMA_TEXT`](crate::Message::SCHEMA_TEXT)).
#[macro_export]
macro_rules! schema_text {
    ($ty:ty) => {{
        const DEFINITION: &'static $crate::schema::Definition =
            &<$ty as $crate::Message>::DEFINITION;
        const LEN: usize = $crate::schema::text_len(DEFINITION);
        const BYTES: [u8; LEN] = $crate::schema::text_bytes::<LEN>(DEFINITION);
        const TEXT: &'static [u8] = &BYTES;
        $crate::schema::utf8(TEXT)
    }};
}

#[cfg(test)]
mod tests {
    use super::*;

    const TIME: Definition = Definition {
        name: "builtin_interfaces/msg/Time",
        lines: &[
            Line::Field {
                ty: FieldType::primitive("int32"),
                name: "sec",
            },
            Line::Field {
                ty: FieldType::primitive("uint32"),
                name: "nanosec",
            },
        ],
    };

    const POINT: Definition = Definition {
        name: "lab_msgs/msg/Point",
        lines: &[
            Line::Text {
                text: "# A point.\n\n",
            },
            Line::Constants {
                constants: &[Constant {
                    ty: "int64",
                    name: "FAR",
                    value: -170141183460469231731687303715884105728,
                }],
            },
            Line::Field {
                ty: FieldType {
                    element: ElementType::Primitive { name: "float64" },
                    array: Array::Fixed { len: 3 },
                },
                name: "xyz",
            },
            Line::Field {
                ty: FieldType {
                    element: ElementType::Message { definition: &TIME },
                    array: Array::Single,
                },
                name: "stamp",
            },
        ],
    };

    const PATH: Definition = Definition {
        name: "lab_msgs/msg/Path",
        lines: &[
            Line::Field {
                ty: FieldType {
                    element: ElementType::Message { definition: &POINT },
                    array: Array::Sequence,
                },
                name: "points",
            },
            Line::Field {
                ty: FieldType {
                    element: ElementType::Message { definition: &TIME },
                    array: Array::Fixed { len: 2 },
                },
                name: "window",
            },
            Line::Field {
                ty: FieldType {
                    element: ElementType::String,
                    array: Array::Single,
                },
                name: "frame_id",
            },
        ],
    };

    #[test]
    fn dependencies_are_listed_depth_first_once_with_package_relative_names() {
        const LEN: usize = text_len(&PATH);
        const BYTES: [u8; LEN] = text_bytes::<LEN>(&PATH);
        let text = utf8(&BYTES);
        let want = concat!(
            "Point[] points\n",
            "builtin_interfaces/Time[2] window\n",
            "string frame_id\n",
            "\n================================================================================\n",
            "MSG: lab_msgs/Point\n",
            "# A point.\n\n",
            "int64 FAR=-170141183460469231731687303715884105728\n",
            "float64[3] xyz\n",
            "builtin_interfaces/Time stamp\n",
            "\n================================================================================\n",
            "MSG: builtin_interfaces/Time\n",
            "int32 sec\n",
            "uint32 nanosec\n",
        );
        assert_eq!(text, want);
    }

    #[test]
    fn names_split_into_package_and_short_name() {
        assert_eq!(package("onav_msgs/msg/Body"), b"onav_msgs");
        assert_eq!(short("onav_msgs/msg/Body"), b"Body");
        assert_eq!(short("Body"), b"Body");
    }
}
