//! The safetensors header checked for what its parser lets through: a JSON object whose key
//! appears twice is accepted by `serde_json` (the last one wins), so a file could name one
//! tensor twice with different offsets and the loader would silently pick one.

/// The first key that appears twice in one JSON object of the header of safetensors `bytes`,
/// at any depth (`None` when every key is unique, or when the header is too malformed to
/// read: the safetensors parser then reports that).
pub(super) fn duplicate_key(bytes: &[u8]) -> Option<String> {
    let len = u64::from_le_bytes(bytes.get(..8)?.try_into().ok()?);
    let end = 8usize.checked_add(usize::try_from(len).ok()?)?;
    crate::strict_json::duplicate_key(bytes.get(8..end)?)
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
