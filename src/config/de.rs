//! A serde deserializer over a parsed TOML table that records the key path
//! of an error and what was expected there, so that job-file errors can name
//! the key (`part.pose.z`) rather than a byte offset.

use std::fmt;

use serde::de::{self, DeserializeSeed, IntoDeserializer, Visitor};
use toml::Value;

/// One step of a key path.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Step {
    Key(String),
    Index(usize),
}

/// `weights.dof_scale[2]`.
pub(super) fn dotted(path: &[Step]) -> String {
    let mut out = String::new();
    for step in path {
        match step {
            Step::Key(key) if out.is_empty() => out.push_str(key),
            Step::Key(key) => {
                out.push('.');
                out.push_str(key);
            }
            Step::Index(i) => out.push_str(&format!("[{i}]")),
        }
    }
    out
}

#[derive(Debug)]
pub(super) enum Problem {
    /// A key the table does not have; the keys it has.
    UnknownKey(&'static [&'static str]),
    /// "expected a number" and the like.
    Expected(String),
}

#[derive(Debug)]
pub(super) struct DeError {
    pub path: Vec<Step>,
    pub problem: Problem,
}

impl DeError {
    fn expected(what: String) -> Self {
        Self { path: Vec::new(), problem: Problem::Expected(what) }
    }

    /// The error one level up: `step` goes in front of the path.
    fn at(mut self, step: Step) -> Self {
        self.path.insert(0, step);
        self
    }
}

impl fmt::Display for DeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.problem {
            Problem::UnknownKey(allowed) => {
                write!(f, "unknown key {} (allowed: {})", dotted(&self.path), allowed.join(", "))
            }
            Problem::Expected(what) => write!(f, "{}: {what}", dotted(&self.path)),
        }
    }
}

impl std::error::Error for DeError {}

/// serde's names for what a type expects, in a job file's words.
fn describe(expected: &dyn de::Expected) -> String {
    let text = expected.to_string();
    let words = match text.as_str() {
        "f64" | "f32" => "a number",
        "u32" => "a whole number from 0 to 4294967295",
        "u8" | "u16" | "u64" | "usize" => "a whole number >= 0",
        "a sequence" => "an array",
        "path string" => "a path (a string)",
        t if t.starts_with("struct ") => "a table",
        t => return format!("expected {t}"),
    };
    format!("expected {words}")
}

impl de::Error for DeError {
    fn custom<T: fmt::Display>(message: T) -> Self {
        Self::expected(message.to_string())
    }

    fn invalid_type(_: de::Unexpected, expected: &dyn de::Expected) -> Self {
        Self::expected(describe(expected))
    }

    fn invalid_value(_: de::Unexpected, expected: &dyn de::Expected) -> Self {
        Self::expected(describe(expected))
    }

    fn invalid_length(_: usize, expected: &dyn de::Expected) -> Self {
        Self::expected(describe(expected))
    }

    fn unknown_variant(_: &str, expected: &'static [&'static str]) -> Self {
        Self::expected(format!("expected one of {}", expected.join(", ")))
    }

    fn unknown_field(_: &str, expected: &'static [&'static str]) -> Self {
        Self { path: Vec::new(), problem: Problem::UnknownKey(expected) }
    }

    fn missing_field(field: &'static str) -> Self {
        Self::expected(format!("missing key {field}"))
    }
}

/// Deserializes `T` from `table`.
pub(super) fn from_table<T: de::DeserializeOwned>(table: &toml::Table) -> Result<T, DeError> {
    T::deserialize(Map { entries: table.iter(), pending: None })
}

struct ValueDe<'a>(&'a Value);

impl<'de> de::Deserializer<'de> for ValueDe<'_> {
    type Error = DeError;

    fn deserialize_any<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, DeError> {
        match self.0 {
            Value::String(s) => visitor.visit_str(s),
            Value::Integer(i) => visitor.visit_i64(*i),
            Value::Float(x) => visitor.visit_f64(*x),
            Value::Boolean(b) => visitor.visit_bool(*b),
            Value::Datetime(d) => visitor.visit_string(d.to_string()),
            Value::Array(items) => visitor.visit_seq(Seq { items: items.iter().enumerate() }),
            Value::Table(table) => visitor.visit_map(Map { entries: table.iter(), pending: None }),
        }
    }

    // A key that is present is never "none": absent keys take their defaults.
    fn deserialize_option<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, DeError> {
        visitor.visit_some(self)
    }

    fn deserialize_enum<V: Visitor<'de>>(
        self,
        _name: &'static str,
        variants: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value, DeError> {
        match self.0 {
            Value::String(s) => visitor.visit_enum(IntoDeserializer::<DeError>::into_deserializer(s.as_str())),
            _ => Err(de::Error::unknown_variant("", variants)),
        }
    }

    fn deserialize_newtype_struct<V: Visitor<'de>>(self, _name: &'static str, visitor: V) -> Result<V::Value, DeError> {
        visitor.visit_newtype_struct(self)
    }

    serde::forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string bytes byte_buf unit
        unit_struct seq tuple tuple_struct map struct identifier ignored_any
    }
}

struct Map<'a> {
    entries: toml::map::Iter<'a, String, Value>,
    pending: Option<(&'a String, &'a Value)>,
}

// The top-level table, which is not inside a `Value`.
impl<'de> de::Deserializer<'de> for Map<'_> {
    type Error = DeError;

    fn deserialize_any<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, DeError> {
        visitor.visit_map(self)
    }

    serde::forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string bytes byte_buf option unit
        unit_struct newtype_struct seq tuple tuple_struct map struct enum identifier ignored_any
    }
}

impl<'de> de::MapAccess<'de> for Map<'_> {
    type Error = DeError;

    fn next_key_seed<K: DeserializeSeed<'de>>(&mut self, seed: K) -> Result<Option<K::Value>, DeError> {
        let Some((key, value)) = self.entries.next() else { return Ok(None) };
        self.pending = Some((key, value));
        let name = IntoDeserializer::<DeError>::into_deserializer(key.as_str());
        seed.deserialize(name).map(Some).map_err(|e| e.at(Step::Key(key.clone())))
    }

    fn next_value_seed<V: DeserializeSeed<'de>>(&mut self, seed: V) -> Result<V::Value, DeError> {
        let (key, value) = self.pending.take().expect("serde reads a key before its value");
        seed.deserialize(ValueDe(value)).map_err(|e| e.at(Step::Key(key.clone())))
    }
}

struct Seq<'a> {
    items: std::iter::Enumerate<std::slice::Iter<'a, Value>>,
}

impl<'de> de::SeqAccess<'de> for Seq<'_> {
    type Error = DeError;

    fn next_element_seed<T: DeserializeSeed<'de>>(&mut self, seed: T) -> Result<Option<T::Value>, DeError> {
        let Some((i, value)) = self.items.next() else { return Ok(None) };
        seed.deserialize(ValueDe(value)).map(Some).map_err(|e| e.at(Step::Index(i)))
    }
}
