//! The safetensors header checked for what its parser lets through: a JSON object whose key
//! appears twice is accepted by `serde_json` (the last one wins), so a file could name one
//! tensor twice with different offsets and the loader would silently pick one.

use std::collections::HashSet;
use std::fmt;

use serde::de::{DeserializeSeed, Deserializer, MapAccess, SeqAccess, Visitor};

/// The first key that appears twice in one JSON object of the header of safetensors `bytes`,
/// at any depth (`None` when every key is unique, or when the header is too malformed to
/// read: the safetensors parser then reports that).
pub(super) fn duplicate_key(bytes: &[u8]) -> Option<String> {
    let len = u64::from_le_bytes(bytes.get(..8)?.try_into().ok()?);
    let end = 8usize.checked_add(usize::try_from(len).ok()?)?;
    let header = bytes.get(8..end)?;
    let mut de = serde_json::Deserializer::from_slice(header);
    match Unique.deserialize(&mut de) {
        Err(e) => e
            .to_string()
            .strip_prefix(DUPLICATE)
            .map(|k| k.split(" at line").next().unwrap_or(k).to_string()),
        Ok(()) => None,
    }
}

const DUPLICATE: &str = "duplicate key ";

/// Walks any JSON value, failing on the first object with a repeated key.
struct Unique;

impl<'de> DeserializeSeed<'de> for Unique {
    type Value = ();
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_any(self)
    }
}

impl<'de> Visitor<'de> for Unique {
    type Value = ();

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("any JSON value")
    }

    fn visit_bool<E>(self, _: bool) -> Result<(), E> {
        Ok(())
    }
    fn visit_i64<E>(self, _: i64) -> Result<(), E> {
        Ok(())
    }
    fn visit_u64<E>(self, _: u64) -> Result<(), E> {
        Ok(())
    }
    fn visit_f64<E>(self, _: f64) -> Result<(), E> {
        Ok(())
    }
    fn visit_str<E>(self, _: &str) -> Result<(), E> {
        Ok(())
    }
    fn visit_unit<E>(self) -> Result<(), E> {
        Ok(())
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        while seq.next_element_seed(Unique)?.is_some() {}
        Ok(())
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<(), A::Error> {
        let mut seen = HashSet::new();
        while let Some(key) = map.next_key::<String>()? {
            if !seen.insert(key.clone()) {
                return Err(serde::de::Error::custom(format!("{DUPLICATE}{key}")));
            }
            map.next_value_seed(Unique)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::duplicate_key;

    fn file(header: &str) -> Vec<u8> {
        let mut b = (header.len() as u64).to_le_bytes().to_vec();
        b.extend_from_slice(header.as_bytes());
        b
    }

    #[test]
    fn repeated_keys_are_found_at_any_depth() {
        let ok = r#"{"a":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},"__metadata__":{"x":"1"}}"#;
        assert_eq!(duplicate_key(&file(ok)), None);
        let top = r#"{"a":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},"a":{"dtype":"F32","shape":[1],"data_offsets":[0,4]}}"#;
        assert_eq!(duplicate_key(&file(top)).as_deref(), Some("a"));
        let inner = r#"{"a":{"dtype":"F32","dtype":"F16","shape":[1],"data_offsets":[0,4]}}"#;
        assert_eq!(duplicate_key(&file(inner)).as_deref(), Some("dtype"));
        let meta = r#"{"__metadata__":{"k":"1","k":"2"}}"#;
        assert_eq!(duplicate_key(&file(meta)).as_deref(), Some("k"));
        // Malformed headers are left to the parser.
        assert_eq!(duplicate_key(b"\x05\x00"), None);
        assert_eq!(duplicate_key(&file("{\"a\":")), None);
    }
}
