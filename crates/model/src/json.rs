//! Duplicate keys in JSON input: serde_json keeps the last of two equal keys without a word,
//! so a fit or drivers file with `"B"` given twice would be read as the second. Readers call
//! [`check_unique_keys`] first and refuse such a file with the line of the second key.

use serde::de::{DeserializeSeed, Deserializer, MapAccess, SeqAccess, Visitor};
use std::fmt;

/// Fails with `(line, message)` when an object of `text` has a key twice.
pub fn check_unique_keys(text: &str) -> Result<(), (usize, String)> {
    let mut de = serde_json::Deserializer::from_str(text);
    match Walk.deserialize(&mut de) {
        Ok(()) => Ok(()),
        // Syntax errors are the caller's parser's to report.
        Err(e) if e.is_syntax() || e.is_eof() => Ok(()),
        Err(e) => Err((
            e.line(),
            e.to_string()
                .split(" at line ")
                .next()
                .unwrap_or("")
                .to_string(),
        )),
    }
}

/// Visits every value, checking the keys of each object.
struct Walk;

impl<'de> DeserializeSeed<'de> for Walk {
    type Value = ();
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_any(self)
    }
}

impl<'de> Visitor<'de> for Walk {
    type Value = ();
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a JSON value")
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
    fn visit_seq<A: SeqAccess<'de>>(self, mut a: A) -> Result<(), A::Error> {
        while a.next_element_seed(Walk)?.is_some() {}
        Ok(())
    }
    fn visit_map<A: MapAccess<'de>>(self, mut a: A) -> Result<(), A::Error> {
        let mut seen = std::collections::HashSet::new();
        while let Some(key) = a.next_key::<String>()? {
            if !seen.insert(key.clone()) {
                let shown: String = key.chars().take(40).collect();
                return Err(serde::de::Error::custom(format!(
                    "key {shown:?} appears twice in one object"
                )));
            }
            a.next_value_seed(Walk)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::check_unique_keys;

    #[test]
    fn a_key_given_twice_is_found_with_its_line() {
        assert_eq!(
            check_unique_keys(r#"{"a": 1, "b": [{"c": 2}, {"c": 3}]}"#),
            Ok(())
        );
        let (line, m) =
            check_unique_keys("{\n\"a\": 1,\n\"b\": {\"x\": 1,\n \"x\": 2}}").unwrap_err();
        assert_eq!(line, 4, "{m}");
        assert!(m.contains("\"x\" appears twice"), "{m}");
        // Malformed JSON is left to the caller's parser.
        assert_eq!(check_unique_keys("{\"a\": "), Ok(()));
    }
}
