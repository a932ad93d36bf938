//! Two helpers every quick-xml reader of this crate needs: an attribute by name, and the
//! 1-based line of a byte offset (for `file:line` errors).

use quick_xml::events::BytesStart;

/// The attribute `key` of `e`, if present; a malformed attribute is `(pos, message)`.
pub(crate) fn attr(e: &BytesStart, key: &str, pos: u64) -> Result<Option<String>, (u64, String)> {
    for a in e.attributes() {
        let a = a.map_err(|err| (pos, format!("bad attribute: {err}")))?;
        if a.key.as_ref() == key.as_bytes() {
            return Ok(Some(String::from_utf8_lossy(&a.value).into_owned()));
        }
    }
    Ok(None)
}

/// The 1-based line of byte offset `pos` in `bytes` (clamped to its end).
pub(crate) fn line_at(bytes: &[u8], pos: usize) -> usize {
    bytes[..pos.min(bytes.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}
