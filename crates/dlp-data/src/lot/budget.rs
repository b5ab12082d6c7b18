//! A deserializer wrapper that counts the values it hands out and fails once a budget is spent.
//!
//! YAML anchors and aliases (`&a` / `*a`) let a few bytes stand for a huge document: the parser replays the
//! anchored events at every alias, so ten aliases of ten aliases of ... (a "billion laughs" file) cost
//! exponential time and memory. `serde_yaml` caps the number of alias replays but not their size, so the lot
//! loader counts what it is handed instead: every value (scalar, sequence, mapping, key), aliases expanded. Values
//! of unknown keys are walked through the same counter (`serde_yaml` would skip them without counting), so
//! nothing escapes the budget, and they are subject to the parser's nesting limit.

use std::cell::Cell;
use std::fmt;

use serde::de::{self, DeserializeSeed, Deserializer, EnumAccess, MapAccess, SeqAccess, VariantAccess, Visitor};

/// Deserializes a `T` from `de`, failing with a custom error naming `limit` once more than `max` values were read.
pub(crate) fn deserialize_bounded<'de, D, T>(de: D, max: usize, limit: &'static str) -> Result<T, D::Error>
where
    D: Deserializer<'de>,
    T: de::Deserialize<'de>,
{
    let budget = Budget {
        left: Cell::new(max),
        max,
        limit,
    };
    T::deserialize(Counted {
        inner: de,
        budget: &budget,
    })
}

/// The values still allowed, shared by every wrapper of one deserialization.
struct Budget {
    left: Cell<usize>,
    max: usize,
    limit: &'static str,
}

impl Budget {
    fn spend<E: de::Error>(&self) -> Result<(), E> {
        match self.left.get().checked_sub(1) {
            Some(n) => {
                self.left.set(n);
                Ok(())
            }
            None => Err(E::custom(format_args!(
                "more than {} YAML values (aliases expanded), the limit {}",
                self.max, self.limit
            ))),
        }
    }
}

/// A deserializer, visitor, seed or access object whose nested deserializers all spend from `budget`.
struct Counted<'b, X> {
    inner: X,
    budget: &'b Budget,
}

impl<'b, X> Counted<'b, X> {
    fn wrap<Y>(&self, inner: Y) -> Counted<'b, Y> {
        Counted {
            inner,
            budget: self.budget,
        }
    }
}

/// `Deserializer` methods that spend one value, then forward with the visitor wrapped; a method may take
/// arguments before the visitor (`deserialize_struct(name: &'static str, fields: &'static [&'static str])`).
macro_rules! forward_deserialize {
    ($($method:ident$(($($arg:ident: $ty:ty),*))?)*) => {$(
        fn $method<V: Visitor<'de>>(self, $($($arg: $ty,)*)? visitor: V) -> Result<V::Value, D::Error> {
            self.budget.spend()?;
            let visitor = self.wrap(visitor);
            self.inner.$method($($($arg,)*)? visitor)
        }
    )*};
}

impl<'de, D: Deserializer<'de>> Deserializer<'de> for Counted<'_, D> {
    type Error = D::Error;

    forward_deserialize! {
        deserialize_any deserialize_bool deserialize_i8 deserialize_i16 deserialize_i32 deserialize_i64
        deserialize_i128 deserialize_u8 deserialize_u16 deserialize_u32 deserialize_u64 deserialize_u128
        deserialize_f32 deserialize_f64 deserialize_char deserialize_str deserialize_string deserialize_bytes
        deserialize_byte_buf deserialize_option deserialize_unit deserialize_seq deserialize_map
        deserialize_identifier
    }

    forward_deserialize! {
        deserialize_unit_struct(name: &'static str)
        deserialize_newtype_struct(name: &'static str)
        deserialize_tuple(len: usize)
        deserialize_tuple_struct(name: &'static str, len: usize)
        deserialize_struct(name: &'static str, fields: &'static [&'static str])
        deserialize_enum(name: &'static str, variants: &'static [&'static str])
    }

    /// Walks the ignored value value by value (through the counter), instead of letting the inner deserializer
    /// skip it uncounted.
    fn deserialize_ignored_any<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, D::Error> {
        self.budget.spend()?;
        let visitor = self.wrap(visitor);
        self.inner.deserialize_any(visitor)
    }

    fn is_human_readable(&self) -> bool {
        self.inner.is_human_readable()
    }
}

macro_rules! forward_visit {
    ($($method:ident($ty:ty))*) => {$(
        fn $method<E: de::Error>(self, v: $ty) -> Result<V::Value, E> {
            self.inner.$method(v)
        }
    )*};
}

impl<'de, V: Visitor<'de>> Visitor<'de> for Counted<'_, V> {
    type Value = V::Value;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.inner.expecting(f)
    }

    forward_visit! {
        visit_bool(bool) visit_i8(i8) visit_i16(i16) visit_i32(i32) visit_i64(i64) visit_i128(i128)
        visit_u8(u8) visit_u16(u16) visit_u32(u32) visit_u64(u64) visit_u128(u128) visit_f32(f32) visit_f64(f64)
        visit_char(char) visit_str(&str) visit_borrowed_str(&'de str) visit_string(String) visit_bytes(&[u8])
        visit_borrowed_bytes(&'de [u8]) visit_byte_buf(Vec<u8>)
    }

    fn visit_none<E: de::Error>(self) -> Result<V::Value, E> {
        self.inner.visit_none()
    }

    fn visit_unit<E: de::Error>(self) -> Result<V::Value, E> {
        self.inner.visit_unit()
    }

    fn visit_some<D: Deserializer<'de>>(self, deserializer: D) -> Result<V::Value, D::Error> {
        let deserializer = self.wrap(deserializer);
        self.inner.visit_some(deserializer)
    }

    fn visit_newtype_struct<D: Deserializer<'de>>(self, deserializer: D) -> Result<V::Value, D::Error> {
        let deserializer = self.wrap(deserializer);
        self.inner.visit_newtype_struct(deserializer)
    }

    fn visit_seq<A: SeqAccess<'de>>(self, seq: A) -> Result<V::Value, A::Error> {
        let seq = self.wrap(seq);
        self.inner.visit_seq(seq)
    }

    fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<V::Value, A::Error> {
        let map = self.wrap(map);
        self.inner.visit_map(map)
    }

    fn visit_enum<A: EnumAccess<'de>>(self, data: A) -> Result<V::Value, A::Error> {
        let data = self.wrap(data);
        self.inner.visit_enum(data)
    }
}

impl<'de, S: DeserializeSeed<'de>> DeserializeSeed<'de> for Counted<'_, S> {
    type Value = S::Value;

    fn deserialize<D: Deserializer<'de>>(self, deserializer: D) -> Result<S::Value, D::Error> {
        let deserializer = self.wrap(deserializer);
        self.inner.deserialize(deserializer)
    }
}

impl<'de, A: SeqAccess<'de>> SeqAccess<'de> for Counted<'_, A> {
    type Error = A::Error;

    fn next_element_seed<T: DeserializeSeed<'de>>(&mut self, seed: T) -> Result<Option<T::Value>, A::Error> {
        let seed = self.wrap(seed);
        self.inner.next_element_seed(seed)
    }

    fn size_hint(&self) -> Option<usize> {
        self.inner.size_hint()
    }
}

impl<'de, A: MapAccess<'de>> MapAccess<'de> for Counted<'_, A> {
    type Error = A::Error;

    fn next_key_seed<K: DeserializeSeed<'de>>(&mut self, seed: K) -> Result<Option<K::Value>, A::Error> {
        let seed = self.wrap(seed);
        self.inner.next_key_seed(seed)
    }

    fn next_value_seed<T: DeserializeSeed<'de>>(&mut self, seed: T) -> Result<T::Value, A::Error> {
        let seed = self.wrap(seed);
        self.inner.next_value_seed(seed)
    }

    fn size_hint(&self) -> Option<usize> {
        self.inner.size_hint()
    }
}

impl<'b, 'de, A: EnumAccess<'de>> EnumAccess<'de> for Counted<'b, A> {
    type Error = A::Error;
    type Variant = Counted<'b, A::Variant>;

    fn variant_seed<T: DeserializeSeed<'de>>(self, seed: T) -> Result<(T::Value, Self::Variant), A::Error> {
        let budget = self.budget;
        let seed = self.wrap(seed);
        let (value, variant) = self.inner.variant_seed(seed)?;
        Ok((value, Counted { inner: variant, budget }))
    }
}

impl<'de, A: VariantAccess<'de>> VariantAccess<'de> for Counted<'_, A> {
    type Error = A::Error;

    fn unit_variant(self) -> Result<(), A::Error> {
        self.inner.unit_variant()
    }

    fn newtype_variant_seed<T: DeserializeSeed<'de>>(self, seed: T) -> Result<T::Value, A::Error> {
        let seed = self.wrap(seed);
        self.inner.newtype_variant_seed(seed)
    }

    fn tuple_variant<V: Visitor<'de>>(self, len: usize, visitor: V) -> Result<V::Value, A::Error> {
        let visitor = self.wrap(visitor);
        self.inner.tuple_variant(len, visitor)
    }

    fn struct_variant<V: Visitor<'de>>(
        self,
        fields: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value, A::Error> {
        let visitor = self.wrap(visitor);
        self.inner.struct_variant(fields, visitor)
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::*;

    fn read<T: de::DeserializeOwned>(text: &str, max: usize) -> Result<T, serde_yaml::Error> {
        deserialize_bounded(serde_yaml::Deserializer::from_str(text), max, "TEST_LIMIT")
    }

    #[test]
    fn counts_every_value() {
        // The mapping, its two keys, the sequence and its three numbers, and `x`: 8 values.
        let text = "a: [1, 2, 3]\nb: x\n";
        let ok: BTreeMap<String, serde_yaml::Value> = read(text, 8).expect("within budget");
        assert_eq!(ok.len(), 2);
        let err = read::<BTreeMap<String, serde_yaml::Value>>(text, 7).expect_err("over budget");
        assert!(err.to_string().contains("TEST_LIMIT"), "{err}");
    }

    #[test]
    fn aliases_count_once_per_expansion() {
        #[derive(serde::Deserialize)]
        struct Doc {
            b: Vec<Vec<u32>>,
        }
        // The mapping, keys `a` and `b`, `a`'s 4 values, `b`'s sequence and `a` expanded four times: 24 values.
        let text = "a: &a [1, 2, 3]\nb: [*a, *a, *a, *a]\n";
        let doc: Doc = read(text, 24).expect("within budget");
        assert_eq!(doc.b.len(), 4);
        assert!(read::<Doc>(text, 23).is_err());
    }

    #[test]
    fn ignored_values_are_counted() {
        #[derive(serde::Deserialize)]
        struct Doc {
            #[serde(default)]
            _keep: Option<u32>,
        }
        let text = "junk: &a [1, 2, 3, 4, 5, 6, 7, 8]\nmore: [*a, *a, *a, *a, *a, *a, *a, *a]\n";
        assert!(read::<Doc>(text, 1000).is_ok());
        let err = read::<Doc>(text, 50).err().map(|e| e.to_string()).unwrap_or_default();
        assert!(err.contains("TEST_LIMIT"), "{err}");
    }
}
