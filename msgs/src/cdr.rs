//! CDR (plain CDR / XCDR1, little-endian) as ROS 2 uses it, as a serde
//! [`Serializer`](serde::Serializer) and [`Deserializer`](serde::Deserializer).
//!
//! Layout rules:
//!
//! - every payload starts with the 4-byte encapsulation header `00 01 00 00`
//!   (representation `CDR_LE`, options zero);
//! - alignment is relative to the first byte after that header: a primitive of size
//!   `n` (1, 2, 4 or 8 bytes) starts at a multiple of `n`, padding bytes are zero;
//! - `bool` is one byte, `0` or `1`;
//! - a string is a `u32` length that counts the terminating NUL, the UTF-8 bytes and
//!   the NUL;
//! - a sequence (`Vec<T>`, ros2msg `T[]`) is a `u32` element count and the elements;
//!   a fixed array (`[T; N]`, ros2msg `T[N]`) and a struct are their elements in order,
//!   without a count;
//! - the encoder writes no padding after the last field (as rosbags and `rclpy` do).
//!
//! The decoder is strict; every failure is a [`DecodeError`] naming what failed and at
//! which byte offset (counted from the start of the payload, header included):
//! a wrong or missing encapsulation header, input that ends inside a field, a `bool`
//! that is neither 0 nor 1, a string that is not NUL-terminated, holds a NUL inside or
//! is not UTF-8, a length or count larger than the bytes left, and bytes left over
//! after the message beyond the padding to the next multiple of 4 (which DDS
//! middlewares may append). The values of padding bytes are not checked. No input
//! makes it panic.
//!
//! Serde's data model maps onto CDR only partly: `Option`, enums, maps, unit, `char`
//! and 128-bit integers have no ros2msg equivalent and are rejected with
//! [`EncodeError::Unsupported`] / [`DecodeError::Unsupported`]. The format is not
//! self-describing, so `deserialize_any` is unsupported too.

use serde::de::{self, DeserializeSeed, SeqAccess, Visitor};
use serde::ser::{self, Impossible, Serialize};
use std::fmt::Display;
use thiserror::Error;

/// The encapsulation header of a little-endian plain-CDR payload.
pub const ENCAPSULATION_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Length of the encapsulation header.
pub const HEADER_LEN: usize = 4;

/// Why a value could not be encoded.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[non_exhaustive]
pub enum EncodeError {
    /// The value uses a part of serde's data model that CDR / ros2msg cannot express.
    #[error("cannot encode {what} in CDR (no ros2msg equivalent)")]
    Unsupported {
        /// The serde construct.
        what: &'static str,
    },
    /// A string holds a NUL character, which a NUL-terminated CDR string cannot carry.
    #[error("string {value:?} contains a NUL character at byte {index}")]
    InteriorNul {
        /// The offending string.
        value: String,
        /// Byte index of the first NUL inside it.
        index: usize,
    },
    /// A string or sequence is longer than a `u32` length can say.
    #[error("{what} of length {len} does not fit a u32 length field")]
    TooLong {
        /// `"string"` or `"sequence"`.
        what: &'static str,
        /// Its length.
        len: usize,
    },
    /// A sequence was serialised without a known length.
    #[error("sequence without a known length (CDR needs the count first)")]
    UnknownLength,
    /// An error raised by a `Serialize` implementation.
    #[error("{0}")]
    Custom(String),
}

impl ser::Error for EncodeError {
    fn custom<T: Display>(msg: T) -> Self {
        EncodeError::Custom(msg.to_string())
    }
}

/// Why a payload could not be decoded. Offsets count bytes from the start of the
/// payload, encapsulation header included.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[non_exhaustive]
pub enum DecodeError {
    /// The payload is shorter than the encapsulation header.
    #[error("payload of {len} bytes is shorter than the 4-byte encapsulation header")]
    MissingHeader {
        /// Payload length.
        len: usize,
    },
    /// The encapsulation header is not little-endian plain CDR (`00 01 00 0x`, x < 4).
    #[error("encapsulation header {found:02x?} is not little-endian plain CDR (00 01 00 00)")]
    BadHeader {
        /// The four header bytes found.
        found: [u8; 4],
    },
    /// The input ends inside a field (or inside the padding before it).
    #[error("input truncated at byte {offset}: {what} needs {needed} bytes, {available} left")]
    Truncated {
        /// Where the field (with its padding) starts.
        offset: usize,
        /// The field being read (`"f64"`, `"string length"`, ...).
        what: &'static str,
        /// Bytes the field and its padding need.
        needed: usize,
        /// Bytes that were left.
        available: usize,
    },
    /// A `bool` byte other than 0 or 1.
    #[error("invalid bool value {value} at byte {offset} (must be 0 or 1)")]
    InvalidBool {
        /// Offset of the byte.
        offset: usize,
        /// Its value.
        value: u8,
    },
    /// A string length or sequence count that exceeds the bytes left.
    #[error("{what} {length} at byte {offset} exceeds the {remaining} bytes left")]
    LengthTooLarge {
        /// `"string length"`, `"sequence length"` or `"bytes length"`.
        what: &'static str,
        /// Offset of the length field.
        offset: usize,
        /// The length read.
        length: u32,
        /// Bytes left after the length field.
        remaining: usize,
    },
    /// A string whose last byte is not NUL (or whose length is 0).
    #[error("string at byte {offset} is not NUL-terminated")]
    MissingNul {
        /// Offset of the string's length field.
        offset: usize,
    },
    /// A string with a NUL before its terminator.
    #[error("string contains a NUL character at byte {offset}")]
    InteriorNul {
        /// Offset of the NUL.
        offset: usize,
    },
    /// A string that is not valid UTF-8.
    #[error("string is not valid UTF-8 at byte {offset}")]
    InvalidUtf8 {
        /// Offset of the first invalid byte.
        offset: usize,
    },
    /// Bytes left over after the message, beyond the padding to a multiple of 4.
    #[error("{count} trailing bytes after the message end at byte {offset}")]
    TrailingBytes {
        /// Where the message ended.
        offset: usize,
        /// How many bytes follow.
        count: usize,
    },
    /// The target type uses a part of serde's data model that CDR cannot express.
    #[error("cannot decode {what} from CDR")]
    Unsupported {
        /// The serde construct.
        what: &'static str,
    },
    /// An error raised by a `Deserialize` implementation.
    #[error("{0}")]
    Custom(String),
}

impl de::Error for DecodeError {
    fn custom<T: Display>(msg: T) -> Self {
        DecodeError::Custom(msg.to_string())
    }
}

/// Encodes `value` as a CDR payload (header included) into a new vector.
pub fn to_vec<T: Serialize + ?Sized>(value: &T) -> Result<Vec<u8>, EncodeError> {
    let mut out = Vec::with_capacity(128);
    to_vec_into(value, &mut out)?;
    Ok(out)
}

/// Encodes `value` into `out`, replacing its contents (reuses the allocation).
/// On error `out` is left empty.
pub fn to_vec_into<T: Serialize + ?Sized>(value: &T, out: &mut Vec<u8>) -> Result<(), EncodeError> {
    out.clear();
    out.extend_from_slice(&ENCAPSULATION_HEADER);
    let result = value.serialize(&mut Serializer { out: &mut *out });
    if result.is_err() {
        out.clear();
    }
    result
}

/// Decodes a CDR payload (header included), strictly: see the module docs.
pub fn from_slice<'de, T: de::Deserialize<'de>>(bytes: &'de [u8]) -> Result<T, DecodeError> {
    let header = bytes.get(..HEADER_LEN).ok_or(DecodeError::MissingHeader { len: bytes.len() })?;
    // Options: byte 2 zero; the low two bits of byte 3 may carry the count of end
    // padding bytes (DDSI-RTPS 10.2), which `finish` tolerates anyway.
    if header[0] != 0x00 || header[1] != 0x01 || header[2] != 0x00 || header[3] > 0x03 {
        let mut found = [0u8; 4];
        found.copy_from_slice(header);
        return Err(DecodeError::BadHeader { found });
    }
    let mut de = Deserializer { input: bytes, pos: HEADER_LEN };
    let value = T::deserialize(&mut de)?;
    de.finish()?;
    Ok(value)
}

/// Padding needed before a field of alignment `align` at absolute offset `pos`.
fn padding(pos: usize, align: usize) -> usize {
    let rel = pos.saturating_sub(HEADER_LEN);
    (align - rel % align) % align
}

// ------------------------------------------------------------------------------------
// Serializer

/// The CDR serializer; use [`to_vec`] / [`to_vec_into`].
#[derive(Debug)]
pub struct Serializer<'a> {
    out: &'a mut Vec<u8>,
}

impl Serializer<'_> {
    fn put<const N: usize>(&mut self, bytes: [u8; N]) {
        let pad = padding(self.out.len(), N);
        self.out.resize(self.out.len() + pad, 0);
        self.out.extend_from_slice(&bytes);
    }

    fn put_len(&mut self, len: usize, what: &'static str) -> Result<(), EncodeError> {
        let n = u32::try_from(len).map_err(|_| EncodeError::TooLong { what, len })?;
        self.put(n.to_le_bytes());
        Ok(())
    }
}

fn unsupported<T>(what: &'static str) -> Result<T, EncodeError> {
    Err(EncodeError::Unsupported { what })
}

impl ser::Serializer for &mut Serializer<'_> {
    type Ok = ();
    type Error = EncodeError;
    type SerializeSeq = Self;
    type SerializeTuple = Self;
    type SerializeTupleStruct = Self;
    type SerializeTupleVariant = Impossible<(), EncodeError>;
    type SerializeMap = Impossible<(), EncodeError>;
    type SerializeStruct = Self;
    type SerializeStructVariant = Impossible<(), EncodeError>;

    fn is_human_readable(&self) -> bool {
        false
    }

    fn serialize_bool(self, v: bool) -> Result<(), EncodeError> {
        self.put([u8::from(v)]);
        Ok(())
    }
    fn serialize_i8(self, v: i8) -> Result<(), EncodeError> {
        self.put(v.to_le_bytes());
        Ok(())
    }
    fn serialize_i16(self, v: i16) -> Result<(), EncodeError> {
        self.put(v.to_le_bytes());
        Ok(())
    }
    fn serialize_i32(self, v: i32) -> Result<(), EncodeError> {
        self.put(v.to_le_bytes());
        Ok(())
    }
    fn serialize_i64(self, v: i64) -> Result<(), EncodeError> {
        self.put(v.to_le_bytes());
        Ok(())
    }
    fn serialize_u8(self, v: u8) -> Result<(), EncodeError> {
        self.put([v]);
        Ok(())
    }
    fn serialize_u16(self, v: u16) -> Result<(), EncodeError> {
        self.put(v.to_le_bytes());
        Ok(())
    }
    fn serialize_u32(self, v: u32) -> Result<(), EncodeError> {
        self.put(v.to_le_bytes());
        Ok(())
    }
    fn serialize_u64(self, v: u64) -> Result<(), EncodeError> {
        self.put(v.to_le_bytes());
        Ok(())
    }
    fn serialize_f32(self, v: f32) -> Result<(), EncodeError> {
        self.put(v.to_le_bytes());
        Ok(())
    }
    fn serialize_f64(self, v: f64) -> Result<(), EncodeError> {
        self.put(v.to_le_bytes());
        Ok(())
    }
    fn serialize_char(self, _v: char) -> Result<(), EncodeError> {
        unsupported("char")
    }
    fn serialize_str(self, v: &str) -> Result<(), EncodeError> {
        if let Some(index) = v.bytes().position(|b| b == 0) {
            return Err(EncodeError::InteriorNul { value: v.to_owned(), index });
        }
        let len = v.len().checked_add(1).ok_or(EncodeError::TooLong { what: "string", len: v.len() })?;
        self.put_len(len, "string")?;
        self.out.extend_from_slice(v.as_bytes());
        self.out.push(0);
        Ok(())
    }
    fn serialize_bytes(self, v: &[u8]) -> Result<(), EncodeError> {
        self.put_len(v.len(), "sequence")?;
        self.out.extend_from_slice(v);
        Ok(())
    }
    fn serialize_none(self) -> Result<(), EncodeError> {
        unsupported("Option")
    }
    fn serialize_some<T: Serialize + ?Sized>(self, _value: &T) -> Result<(), EncodeError> {
        unsupported("Option")
    }
    fn serialize_unit(self) -> Result<(), EncodeError> {
        unsupported("unit")
    }
    fn serialize_unit_struct(self, _name: &'static str) -> Result<(), EncodeError> {
        unsupported("unit struct")
    }
    fn serialize_unit_variant(
        self,
        _name: &'static str,
        _variant_index: u32,
        _variant: &'static str,
    ) -> Result<(), EncodeError> {
        unsupported("enum")
    }
    fn serialize_newtype_struct<T: Serialize + ?Sized>(
        self,
        _name: &'static str,
        value: &T,
    ) -> Result<(), EncodeError> {
        value.serialize(self)
    }
    fn serialize_newtype_variant<T: Serialize + ?Sized>(
        self,
        _name: &'static str,
        _variant_index: u32,
        _variant: &'static str,
        _value: &T,
    ) -> Result<(), EncodeError> {
        unsupported("enum")
    }
    fn serialize_seq(self, len: Option<usize>) -> Result<Self, EncodeError> {
        let len = len.ok_or(EncodeError::UnknownLength)?;
        self.put_len(len, "sequence")?;
        Ok(self)
    }
    fn serialize_tuple(self, _len: usize) -> Result<Self, EncodeError> {
        Ok(self)
    }
    fn serialize_tuple_struct(self, _name: &'static str, _len: usize) -> Result<Self, EncodeError> {
        Ok(self)
    }
    fn serialize_tuple_variant(
        self,
        _name: &'static str,
        _variant_index: u32,
        _variant: &'static str,
        _len: usize,
    ) -> Result<Self::SerializeTupleVariant, EncodeError> {
        unsupported("enum")
    }
    fn serialize_map(self, _len: Option<usize>) -> Result<Self::SerializeMap, EncodeError> {
        unsupported("map")
    }
    fn serialize_struct(self, _name: &'static str, _len: usize) -> Result<Self, EncodeError> {
        Ok(self)
    }
    fn serialize_struct_variant(
        self,
        _name: &'static str,
        _variant_index: u32,
        _variant: &'static str,
        _len: usize,
    ) -> Result<Self::SerializeStructVariant, EncodeError> {
        unsupported("enum")
    }
}

impl ser::SerializeSeq for &mut Serializer<'_> {
    type Ok = ();
    type Error = EncodeError;
    fn serialize_element<T: Serialize + ?Sized>(&mut self, value: &T) -> Result<(), EncodeError> {
        value.serialize(&mut **self)
    }
    fn end(self) -> Result<(), EncodeError> {
        Ok(())
    }
}

impl ser::SerializeTuple for &mut Serializer<'_> {
    type Ok = ();
    type Error = EncodeError;
    fn serialize_element<T: Serialize + ?Sized>(&mut self, value: &T) -> Result<(), EncodeError> {
        value.serialize(&mut **self)
    }
    fn end(self) -> Result<(), EncodeError> {
        Ok(())
    }
}

impl ser::SerializeTupleStruct for &mut Serializer<'_> {
    type Ok = ();
    type Error = EncodeError;
    fn serialize_field<T: Serialize + ?Sized>(&mut self, value: &T) -> Result<(), EncodeError> {
        value.serialize(&mut **self)
    }
    fn end(self) -> Result<(), EncodeError> {
        Ok(())
    }
}

impl ser::SerializeStruct for &mut Serializer<'_> {
    type Ok = ();
    type Error = EncodeError;
    fn serialize_field<T: Serialize + ?Sized>(&mut self, _key: &'static str, value: &T) -> Result<(), EncodeError> {
        value.serialize(&mut **self)
    }
    fn end(self) -> Result<(), EncodeError> {
        Ok(())
    }
}

// ------------------------------------------------------------------------------------
// Deserializer

/// The CDR deserializer; use [`from_slice`].
#[derive(Debug)]
pub struct Deserializer<'de> {
    input: &'de [u8],
    pos: usize,
}

fn unsupported_de<T>(what: &'static str) -> Result<T, DecodeError> {
    Err(DecodeError::Unsupported { what })
}

impl<'de> Deserializer<'de> {
    fn remaining(&self) -> usize {
        self.input.len().saturating_sub(self.pos)
    }

    /// Skips the padding for alignment `align`, then takes `size` bytes.
    fn take_aligned(&mut self, align: usize, size: usize, what: &'static str) -> Result<&'de [u8], DecodeError> {
        let pad = padding(self.pos, align);
        let truncated = DecodeError::Truncated {
            offset: self.pos,
            what,
            needed: pad.saturating_add(size),
            available: self.remaining(),
        };
        let start = self.pos.checked_add(pad).ok_or_else(|| truncated.clone())?;
        let end = start.checked_add(size).ok_or_else(|| truncated.clone())?;
        let bytes = self.input.get(start..end).ok_or(truncated)?;
        self.pos = end;
        Ok(bytes)
    }

    fn read<const N: usize>(&mut self, what: &'static str) -> Result<[u8; N], DecodeError> {
        let offset = self.pos;
        let available = self.remaining();
        let bytes = self.take_aligned(N, N, what)?;
        <[u8; N]>::try_from(bytes).map_err(|_| DecodeError::Truncated { offset, what, needed: N, available })
    }

    /// Reads a `u32` length and checks it against the bytes left: `(offset, length)`.
    fn read_len(&mut self, what: &'static str) -> Result<(usize, usize), DecodeError> {
        let offset = self.pos + padding(self.pos, 4);
        let length = u32::from_le_bytes(self.read::<4>(what)?);
        let remaining = self.remaining();
        match usize::try_from(length) {
            Ok(n) if n <= remaining => Ok((offset, n)),
            _ => Err(DecodeError::LengthTooLarge { what, offset, length, remaining }),
        }
    }

    fn read_str(&mut self) -> Result<&'de str, DecodeError> {
        let (offset, len) = self.read_len("string length")?;
        let body_start = self.pos;
        let bytes = self.take_aligned(1, len, "string")?;
        let Some((&last, body)) = bytes.split_last() else {
            return Err(DecodeError::MissingNul { offset });
        };
        if last != 0 {
            return Err(DecodeError::MissingNul { offset });
        }
        if let Some(i) = body.iter().position(|&b| b == 0) {
            return Err(DecodeError::InteriorNul { offset: body_start + i });
        }
        std::str::from_utf8(body).map_err(|e| DecodeError::InvalidUtf8 { offset: body_start + e.valid_up_to() })
    }

    /// Checks that only alignment padding (to a multiple of 4) follows the message.
    fn finish(&self) -> Result<(), DecodeError> {
        let count = self.remaining();
        if count <= padding(self.pos, 4) { Ok(()) } else { Err(DecodeError::TrailingBytes { offset: self.pos, count }) }
    }
}

/// Elements of a sequence, tuple or struct: a known count of values in a row.
struct Elements<'a, 'de> {
    de: &'a mut Deserializer<'de>,
    left: usize,
}

impl<'de> SeqAccess<'de> for Elements<'_, 'de> {
    type Error = DecodeError;

    fn next_element_seed<T: DeserializeSeed<'de>>(&mut self, seed: T) -> Result<Option<T::Value>, DecodeError> {
        if self.left == 0 {
            return Ok(None);
        }
        self.left -= 1;
        seed.deserialize(&mut *self.de).map(Some)
    }

    fn size_hint(&self) -> Option<usize> {
        Some(self.left)
    }
}

macro_rules! de_primitive {
    ($method:ident, $visit:ident, $ty:ty) => {
        fn $method<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, DecodeError> {
            let v = <$ty>::from_le_bytes(self.read(stringify!($ty))?);
            visitor.$visit(v)
        }
    };
}

impl<'de> de::Deserializer<'de> for &mut Deserializer<'de> {
    type Error = DecodeError;

    fn is_human_readable(&self) -> bool {
        false
    }

    fn deserialize_any<V: Visitor<'de>>(self, _visitor: V) -> Result<V::Value, DecodeError> {
        unsupported_de("a self-describing value (deserialize_any)")
    }

    fn deserialize_bool<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, DecodeError> {
        let offset = self.pos;
        let [b] = self.read::<1>("bool")?;
        match b {
            0 => visitor.visit_bool(false),
            1 => visitor.visit_bool(true),
            value => Err(DecodeError::InvalidBool { offset, value }),
        }
    }

    de_primitive!(deserialize_i8, visit_i8, i8);
    de_primitive!(deserialize_i16, visit_i16, i16);
    de_primitive!(deserialize_i32, visit_i32, i32);
    de_primitive!(deserialize_i64, visit_i64, i64);
    de_primitive!(deserialize_u8, visit_u8, u8);
    de_primitive!(deserialize_u16, visit_u16, u16);
    de_primitive!(deserialize_u32, visit_u32, u32);
    de_primitive!(deserialize_u64, visit_u64, u64);
    de_primitive!(deserialize_f32, visit_f32, f32);
    de_primitive!(deserialize_f64, visit_f64, f64);

    fn deserialize_char<V: Visitor<'de>>(self, _visitor: V) -> Result<V::Value, DecodeError> {
        unsupported_de("char")
    }

    fn deserialize_str<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, DecodeError> {
        visitor.visit_borrowed_str(self.read_str()?)
    }

    fn deserialize_string<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, DecodeError> {
        self.deserialize_str(visitor)
    }

    fn deserialize_bytes<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, DecodeError> {
        let (_, len) = self.read_len("bytes length")?;
        visitor.visit_borrowed_bytes(self.take_aligned(1, len, "bytes")?)
    }

    fn deserialize_byte_buf<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, DecodeError> {
        self.deserialize_bytes(visitor)
    }

    fn deserialize_option<V: Visitor<'de>>(self, _visitor: V) -> Result<V::Value, DecodeError> {
        unsupported_de("Option")
    }

    fn deserialize_unit<V: Visitor<'de>>(self, _visitor: V) -> Result<V::Value, DecodeError> {
        unsupported_de("unit")
    }

    fn deserialize_unit_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        _visitor: V,
    ) -> Result<V::Value, DecodeError> {
        unsupported_de("unit struct")
    }

    fn deserialize_newtype_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        visitor: V,
    ) -> Result<V::Value, DecodeError> {
        visitor.visit_newtype_struct(self)
    }

    fn deserialize_seq<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, DecodeError> {
        let (_, left) = self.read_len("sequence length")?;
        visitor.visit_seq(Elements { de: self, left })
    }

    fn deserialize_tuple<V: Visitor<'de>>(self, len: usize, visitor: V) -> Result<V::Value, DecodeError> {
        visitor.visit_seq(Elements { de: self, left: len })
    }

    fn deserialize_tuple_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        len: usize,
        visitor: V,
    ) -> Result<V::Value, DecodeError> {
        visitor.visit_seq(Elements { de: self, left: len })
    }

    fn deserialize_map<V: Visitor<'de>>(self, _visitor: V) -> Result<V::Value, DecodeError> {
        unsupported_de("map")
    }

    fn deserialize_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        fields: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value, DecodeError> {
        visitor.visit_seq(Elements { de: self, left: fields.len() })
    }

    fn deserialize_enum<V: Visitor<'de>>(
        self,
        _name: &'static str,
        _variants: &'static [&'static str],
        _visitor: V,
    ) -> Result<V::Value, DecodeError> {
        unsupported_de("enum")
    }

    fn deserialize_identifier<V: Visitor<'de>>(self, _visitor: V) -> Result<V::Value, DecodeError> {
        unsupported_de("identifier")
    }

    fn deserialize_ignored_any<V: Visitor<'de>>(self, _visitor: V) -> Result<V::Value, DecodeError> {
        unsupported_de("an ignored value")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::{Deserialize, Serialize};

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Mixed {
        a: u8,
        b: f64,
        c: bool,
        d: u16,
        s: String,
        v: Vec<u32>,
        arr: [f64; 2],
        t: i8,
    }

    fn mixed() -> Mixed {
        Mixed { a: 7, b: 1.5, c: true, d: 0x0102, s: "ab".into(), v: vec![1, 2], arr: [0.5, -0.5], t: -1 }
    }

    #[test]
    fn alignment_is_relative_to_the_end_of_the_header() {
        let bytes = to_vec(&mixed()).unwrap();
        let mut expected = vec![0x00, 0x01, 0x00, 0x00];
        expected.push(7); // a at 0
        expected.extend([0; 7]); // pad to 8
        expected.extend(1.5f64.to_le_bytes()); // b at 8
        expected.push(1); // c at 16
        expected.push(0); // pad to 18
        expected.extend(0x0102u16.to_le_bytes()); // d at 18
        expected.extend(3u32.to_le_bytes()); // s length at 20
        expected.extend(b"ab\0"); // 24..27
        expected.push(0); // pad to 28
        expected.extend(2u32.to_le_bytes()); // v count at 28
        expected.extend(1u32.to_le_bytes());
        expected.extend(2u32.to_le_bytes()); // ends at 40
        expected.extend(0.5f64.to_le_bytes()); // arr at 40, no count
        expected.extend((-0.5f64).to_le_bytes());
        expected.push(0xff); // t
        assert_eq!(bytes, expected);
        assert_eq!(from_slice::<Mixed>(&bytes).unwrap(), mixed());
    }

    #[test]
    fn empty_string_is_length_one_and_nul() {
        let bytes = to_vec(&String::new()).unwrap();
        assert_eq!(bytes, [0, 1, 0, 0, 1, 0, 0, 0, 0]);
        assert_eq!(from_slice::<String>(&bytes).unwrap(), "");
    }

    #[test]
    fn nan_payloads_survive_bit_exactly() {
        let v = [f64::from_bits(0x7ff8_0000_dead_beef), f64::INFINITY];
        let back: [f64; 2] = from_slice(&to_vec(&v).unwrap()).unwrap();
        assert_eq!(back[0].to_bits(), v[0].to_bits());
        assert_eq!(back[1], f64::INFINITY);
        let f = vec![f32::from_bits(0x7fc0_0001), f32::NEG_INFINITY];
        let back: Vec<f32> = from_slice(&to_vec(&f).unwrap()).unwrap();
        assert_eq!(back[0].to_bits(), f[0].to_bits());
        assert_eq!(back[1], f32::NEG_INFINITY);
    }

    #[test]
    fn header_is_checked() {
        assert_eq!(from_slice::<u8>(&[0, 1, 0]), Err(DecodeError::MissingHeader { len: 3 }));
        assert_eq!(from_slice::<u8>(&[0, 0, 0, 0, 1]), Err(DecodeError::BadHeader { found: [0, 0, 0, 0] }));
        assert_eq!(from_slice::<u8>(&[0, 7, 0, 0, 1]), Err(DecodeError::BadHeader { found: [0, 7, 0, 0] }));
        assert_eq!(from_slice::<u8>(&[0, 1, 1, 0, 1]), Err(DecodeError::BadHeader { found: [0, 1, 1, 0] }));
        // Options announcing end padding are accepted.
        assert_eq!(from_slice::<u8>(&[0, 1, 0, 3, 9, 0, 0, 0]), Ok(9));
    }

    #[test]
    fn bool_must_be_zero_or_one() {
        assert_eq!(from_slice::<bool>(&[0, 1, 0, 0, 1]), Ok(true));
        assert_eq!(from_slice::<bool>(&[0, 1, 0, 0, 2]), Err(DecodeError::InvalidBool { offset: 4, value: 2 }));
    }

    #[test]
    fn truncation_names_the_field_and_offset() {
        let err = from_slice::<(u8, f64)>(&[0, 1, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 1, 2]).unwrap_err();
        assert_eq!(err, DecodeError::Truncated { offset: 5, what: "f64", needed: 15, available: 9 });
        assert!(err.to_string().contains("f64"), "{err}");
    }

    #[test]
    fn strings_are_checked() {
        let mut ok = vec![0, 1, 0, 0, 3, 0, 0, 0, b'a', b'b', 0];
        assert_eq!(from_slice::<String>(&ok).unwrap(), "ab");
        ok[10] = b'c';
        assert_eq!(from_slice::<String>(&ok), Err(DecodeError::MissingNul { offset: 4 }));
        let interior = [0, 1, 0, 0, 3, 0, 0, 0, b'a', 0, 0];
        assert_eq!(from_slice::<String>(&interior), Err(DecodeError::InteriorNul { offset: 9 }));
        let zero_len = [0, 1, 0, 0, 0, 0, 0, 0];
        assert_eq!(from_slice::<String>(&zero_len), Err(DecodeError::MissingNul { offset: 4 }));
        let bad_utf8 = [0, 1, 0, 0, 3, 0, 0, 0, b'a', 0xff, 0];
        assert_eq!(from_slice::<String>(&bad_utf8), Err(DecodeError::InvalidUtf8 { offset: 9 }));
        let huge = [0, 1, 0, 0, 0xff, 0xff, 0xff, 0xff, 0];
        assert_eq!(
            from_slice::<String>(&huge),
            Err(DecodeError::LengthTooLarge { what: "string length", offset: 4, length: u32::MAX, remaining: 1 })
        );
        assert!(matches!(to_vec("a\0b"), Err(EncodeError::InteriorNul { index: 1, .. })));
    }

    #[test]
    fn absurd_sequence_counts_are_rejected_before_allocating() {
        let bytes = [0, 1, 0, 0, 0xff, 0xff, 0xff, 0x7f, 1, 2, 3, 4];
        assert_eq!(
            from_slice::<Vec<f64>>(&bytes),
            Err(DecodeError::LengthTooLarge { what: "sequence length", offset: 4, length: 0x7fff_ffff, remaining: 4 })
        );
    }

    #[test]
    fn trailing_bytes_beyond_padding_are_rejected() {
        // A u8 at offset 0 may be followed by up to 3 padding bytes, not 4.
        assert_eq!(from_slice::<u8>(&[0, 1, 0, 0, 5, 0, 0, 0]), Ok(5));
        assert_eq!(
            from_slice::<u8>(&[0, 1, 0, 0, 5, 0, 0, 0, 0]),
            Err(DecodeError::TrailingBytes { offset: 5, count: 4 })
        );
        assert_eq!(
            from_slice::<u32>(&[0, 1, 0, 0, 5, 0, 0, 0, 0]),
            Err(DecodeError::TrailingBytes { offset: 8, count: 1 })
        );
    }

    #[test]
    fn unsupported_constructs_are_errors() {
        assert!(matches!(to_vec(&Some(1u8)), Err(EncodeError::Unsupported { what: "Option" })));
        assert!(matches!(to_vec(&'x'), Err(EncodeError::Unsupported { what: "char" })));
        assert!(matches!(from_slice::<Option<u8>>(&[0, 1, 0, 0, 1]), Err(DecodeError::Unsupported { .. })));
        assert!(matches!(from_slice::<serde_json::Value>(&[0, 1, 0, 0, 1]), Err(DecodeError::Unsupported { .. })));
    }

    #[test]
    fn byte_buffers_are_u8_sequences() {
        struct Raw<'a>(&'a [u8]);
        impl Serialize for Raw<'_> {
            fn serialize<S: ser::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                s.serialize_bytes(self.0)
            }
        }
        let as_bytes = to_vec(&Raw(&[1, 2, 3])).unwrap();
        assert_eq!(as_bytes, to_vec(&vec![1u8, 2, 3]).unwrap());
        let back: Vec<u8> = from_slice(&as_bytes).unwrap();
        assert_eq!(back, [1, 2, 3]);
    }

    #[test]
    fn to_vec_into_reuses_and_clears_on_error() {
        let mut buf = vec![9; 100];
        to_vec_into(&1u8, &mut buf).unwrap();
        assert_eq!(buf, [0, 1, 0, 0, 1]);
        assert!(to_vec_into("a\0", &mut buf).is_err());
        assert!(buf.is_empty());
    }
}
