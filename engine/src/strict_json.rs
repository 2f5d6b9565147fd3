//! Strict JSON for safetensors headers, configs and inputs: [`serde_json::Value`] silently
//! keeps the last of two equal keys in an object (`{"grid_size": 16, "grid_size": 64}` reads as
//! 64); [`from_str`] and [`from_slice`] refuse the document instead, naming the key with its
//! line and column ([`duplicate_key`] returns just the key). Everything else is
//! serde_json's own grammar and limits (nesting depth 128, numbers as `u64`, `i64` or `f64`).

use serde::de::{self, Deserialize, Deserializer, MapAccess, SeqAccess, Visitor};
use serde_json::{Map, Number, Value};

/// Parses `text` as one JSON value, refusing an object with a duplicate key.
pub fn from_str(text: &str) -> Result<Value, serde_json::Error> {
    serde_json::from_str::<Strict>(text).map(|s| s.0)
}

/// [`from_str`] on bytes.
pub fn from_slice(bytes: &[u8]) -> Result<Value, serde_json::Error> {
    serde_json::from_slice::<Strict>(bytes).map(|s| s.0)
}

const DUPLICATE: &str = "duplicate key ";

/// The first key that appears twice in one object of the JSON `bytes`, at any depth (`None`
/// when every key is unique or when the bytes are not JSON at all: the caller's parser reports
/// that).
pub fn duplicate_key(bytes: &[u8]) -> Option<String> {
    let message = from_slice(bytes).err()?.to_string();
    let quoted = message.strip_prefix(DUPLICATE)?.split(" at line").next()?;
    serde_json::from_str(quoted).ok()
}

/// A [`Value`] deserialised with duplicate keys refused.
struct Strict(Value);

impl<'de> Deserialize<'de> for Strict {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_any(StrictVisitor).map(Strict)
    }
}

struct StrictVisitor;

impl<'de> Visitor<'de> for StrictVisitor {
    type Value = Value;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("any JSON value")
    }

    fn visit_bool<E>(self, v: bool) -> Result<Value, E> {
        Ok(Value::Bool(v))
    }

    fn visit_i64<E>(self, v: i64) -> Result<Value, E> {
        Ok(Value::Number(v.into()))
    }

    fn visit_u64<E>(self, v: u64) -> Result<Value, E> {
        Ok(Value::Number(v.into()))
    }

    fn visit_f64<E: de::Error>(self, v: f64) -> Result<Value, E> {
        Number::from_f64(v)
            .map(Value::Number)
            .ok_or_else(|| E::custom(format!("non-finite number {v}")))
    }

    fn visit_str<E>(self, v: &str) -> Result<Value, E> {
        Ok(Value::String(v.to_string()))
    }

    fn visit_string<E>(self, v: String) -> Result<Value, E> {
        Ok(Value::String(v))
    }

    fn visit_unit<E>(self) -> Result<Value, E> {
        Ok(Value::Null)
    }

    fn visit_none<E>(self) -> Result<Value, E> {
        Ok(Value::Null)
    }

    fn visit_some<D: Deserializer<'de>>(self, d: D) -> Result<Value, D::Error> {
        Strict::deserialize(d).map(|s| s.0)
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Value, A::Error> {
        let mut out = Vec::new();
        while let Some(Strict(v)) = seq.next_element()? {
            out.push(v);
        }
        Ok(Value::Array(out))
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Value, A::Error> {
        let mut out = Map::new();
        while let Some(key) = map.next_key::<String>()? {
            if out.contains_key(&key) {
                // A JSON string literal, so duplicate_key can read it back.
                return Err(de::Error::custom(format!("{DUPLICATE}{}", Value::String(key))));
            }
            let Strict(v) = map.next_value()?;
            out.insert(key, v);
        }
        Ok(Value::Object(out))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn duplicate_keys_are_refused_at_any_depth() {
        let v = from_str(r#"{"a": [1, -2, 3.5, null, true, "x"], "b": {"c": {}}}"#).unwrap();
        assert_eq!(
            v,
            serde_json::json!({"a": [1, -2, 3.5, null, true, "x"], "b": {"c": {}}})
        );
        for text in [r#"{"a": 1, "a": 2}"#, r#"{"b": [{"c": 1, "c": 1}]}"#] {
            let e = from_str(text).unwrap_err().to_string();
            assert!(e.contains("duplicate key") && e.contains("line 1"), "{e}");
        }
        assert!(from_str("{} x").is_err());
    }
}
