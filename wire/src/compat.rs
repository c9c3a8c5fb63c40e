//! For tests that hold today's output to bytes recorded earlier (tests/data/wire): today's text with
//! the values added to the list since the recording taken out, so that adding a value keeps those tests
//! as they are (its own tests say what it adds) while any other change to a name, an order or a number's
//! formatting still fails them.

use crate::telemetry::VALUES;

/// Values of the list that `before` (JSON or schema text) does not name.
fn added_since(before: &str) -> impl Iterator<Item = &'static str> {
    VALUES
        .iter()
        .filter(|v| v.added && !before.contains(&format!("\"{}\"", v.name)))
        .map(|v| v.name)
}

/// `now` (a JSON object, or a JSON Schema: compact, or one property a line) without the keys of the
/// values added since `before` was written.
pub fn json_as_of(before: &str, now: &str) -> String {
    let mut out = now.to_string();
    for name in added_since(before) {
        let key = format!("\"{name}\":");
        while let Some(start) = out.find(&key) {
            let rest = &out[start + key.len()..];
            // The value: an object (a schema's property, no nesting) or a scalar.
            let len = if rest.starts_with('{') {
                rest.find('}').map_or(rest.len(), |i| i + 1)
            } else {
                rest.find([',', '}']).unwrap_or(rest.len())
            };
            let end = start + key.len() + len;
            // With the comma before it (and what separates them), or else the one after it.
            let before_key = out[..start].trim_end();
            if before_key.ends_with(',') {
                out.replace_range(before_key.len() - 1..end, "");
            } else {
                let after = out[end..].strip_prefix(',').map_or(0, |_| 1);
                let ws = out[end + after..].len() - out[end + after..].trim_start().len();
                out.replace_range(start..end + after + ws, "");
            }
        }
    }
    out
}

/// A CSV header or row of today cut to the columns of `before_header` (added values come last).
pub fn csv_as_of(before_header: &str, now: &str) -> String {
    let n = before_header.split(',').count();
    now.split(',').take(n).collect::<Vec<_>>().join(",")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_added_value_is_taken_out_wherever_it_stands() {
        // As if `force_rate_hat` were added after `before` was written.
        let before = r#"{"alpha_hat":1.0,"state":"x"}"#;
        assert_eq!(
            json_as_of(
                before,
                r#"{"alpha_hat":1.0,"force_rate_hat":null,"state":"x"}"#
            ),
            before
        );
        assert_eq!(
            json_as_of(
                r#"{"properties":{"state":{}}}"#,
                r#"{"properties":{"force_rate_hat":{"type":"number"},"state":{}}}"#
            ),
            r#"{"properties":{"state":{}}}"#
        );
        assert_eq!(
            json_as_of(
                "{\n\"a\":{},\n\"b\":{}}",
                "{\n\"a\":{},\n\"force_rate_hat\":{\"d\":1},\n\"b\":{}}"
            ),
            "{\n\"a\":{},\n\"b\":{}}"
        );
        // Named in `before`: kept.
        let both = r#"{"force_rate_hat":1.0}"#;
        assert_eq!(json_as_of(both, both), both);
        assert_eq!(csv_as_of("a,b", "1,2,3"), "1,2");
    }
}
