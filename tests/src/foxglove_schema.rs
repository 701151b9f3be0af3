//! A checker of JSON Schemas and JSON messages against what Foxglove's and Lichtblick's JSON
//! Schema parser accepts (`parseJsonSchema` in Lichtblick's `packages/mcap-support`), and the
//! rules of the vservo log that go with it:
//!
//! - an object schema has `"type": "object"` and a `properties` object;
//! - each property has exactly one `type` string (`boolean`, `string`, `number`, `integer`,
//!   `object`, `array`), never an array of types and never `null`; or a `oneOf` whose
//!   alternatives are all numeric `const`s (the parser's enumerations);
//! - a `string` has no `contentEncoding` other than `base64`;
//! - an `array` has `items`, a single schema (not a list), whose type is one of `boolean`,
//!   `string` (no `contentEncoding`), `number`, `integer` or `object`: no arrays of arrays;
//! - and a message: no `null` anywhere, every key is a declared property, every value has its
//!   property's type (an `integer` is a whole number), every `required` key is there.

use serde_json::{Map, Value};

const SCALARS: [&str; 4] = ["boolean", "string", "number", "integer"];

fn one_type<'a>(s: &'a Map<String, Value>, path: &str, errs: &mut Vec<String>) -> Option<&'a str> {
    match s.get("type") {
        Some(Value::String(t)) => Some(t.as_str()),
        Some(other) => {
            errs.push(format!("{path}: \"type\" must be one string, not {other}"));
            None
        }
        None => {
            errs.push(format!("{path}: no \"type\""));
            None
        }
    }
}

fn check_object(s: &Map<String, Value>, path: &str, errs: &mut Vec<String>) {
    if s.get("type") != Some(&Value::String("object".into())) {
        errs.push(format!(
            "{path}: expected \"type\": \"object\", got {:?}",
            s.get("type")
        ));
        return;
    }
    let Some(props) = s.get("properties").and_then(Value::as_object) else {
        errs.push(format!(
            "{path}: an object schema needs a \"properties\" object"
        ));
        return;
    };
    for (name, p) in props {
        let path = format!("{path}.{name}");
        let Some(p) = p.as_object() else {
            errs.push(format!("{path}: a property schema must be an object"));
            continue;
        };
        if let Some(alts) = p.get("oneOf") {
            let ok = alts.as_array().is_some_and(|a| {
                a.iter()
                    .all(|x| x.get("const").is_some_and(Value::is_number))
            });
            if !ok {
                errs.push(format!(
                    "{path}: oneOf alternatives must all be number consts"
                ));
            }
            continue;
        }
        check_field(p, &path, errs);
    }
}

fn check_field(p: &Map<String, Value>, path: &str, errs: &mut Vec<String>) {
    match one_type(p, path, errs) {
        Some("boolean" | "number" | "integer") => {}
        Some("string") => match p.get("contentEncoding") {
            None => {}
            Some(Value::String(e)) if e == "base64" => {}
            Some(e) => errs.push(format!("{path}: unsupported contentEncoding {e}")),
        },
        Some("object") => check_object(p, path, errs),
        Some("array") => {
            let Some(items) = p.get("items") else {
                errs.push(format!("{path}: an array needs \"items\""));
                return;
            };
            let Some(items) = items.as_object() else {
                errs.push(format!(
                    "{path}: \"items\" must be a single schema, not {items}"
                ));
                return;
            };
            let ipath = format!("{path}[]");
            match one_type(items, &ipath, errs) {
                Some("string") if items.contains_key("contentEncoding") => {
                    errs.push(format!("{ipath}: no contentEncoding for array items"))
                }
                Some(t) if SCALARS.contains(&t) => {}
                Some("object") => check_object(items, &ipath, errs),
                Some("array") => errs.push(format!("{ipath}: an array of arrays")),
                Some(t) => errs.push(format!("{ipath}: unsupported item type {t:?}")),
                None => {}
            }
        }
        Some(t) => errs.push(format!("{path}: unsupported type {t:?}")),
        None => {}
    }
}

/// What is wrong with a schema (empty: the parser accepts it and it keeps the rules).
pub fn check_schema(schema: &Value) -> Vec<String> {
    let mut errs = Vec::new();
    match schema.as_object() {
        Some(s) => check_object(s, "$", &mut errs),
        None => errs.push("$: the schema is not a JSON object".into()),
    }
    errs
}

fn check_value(s: &Map<String, Value>, v: &Value, path: &str, errs: &mut Vec<String>) {
    if v.is_null() {
        errs.push(format!(
            "{path}: null (an absent value must be an omitted key)"
        ));
        return;
    }
    let ok = match s.get("type").and_then(Value::as_str) {
        Some("boolean") => v.is_boolean(),
        Some("string") => v.is_string(),
        Some("number") => v.is_number(),
        Some("integer") => v.is_i64() || v.is_u64(),
        Some("object") => {
            let Some(o) = v.as_object() else {
                errs.push(format!("{path}: not an object: {v}"));
                return;
            };
            check_message_object(s, o, path, errs);
            true
        }
        Some("array") => {
            let Some(a) = v.as_array() else {
                errs.push(format!("{path}: not an array: {v}"));
                return;
            };
            if let Some(items) = s.get("items").and_then(Value::as_object) {
                for (i, x) in a.iter().enumerate() {
                    check_value(items, x, &format!("{path}[{i}]"), errs);
                }
            }
            for (k, cmp) in [("minItems", 0), ("maxItems", 1)] {
                if let Some(n) = s.get(k).and_then(Value::as_u64) {
                    let bad = if cmp == 0 {
                        (a.len() as u64) < n
                    } else {
                        (a.len() as u64) > n
                    };
                    if bad {
                        errs.push(format!("{path}: {} items, {k} {n}", a.len()));
                    }
                }
            }
            true
        }
        // oneOf (numeric enumerations) or a schema error reported by check_schema
        _ => v.is_number() || s.contains_key("oneOf"),
    };
    if !ok {
        errs.push(format!("{path}: {v} is not of type {:?}", s.get("type")));
    }
}

fn check_message_object(
    s: &Map<String, Value>,
    o: &Map<String, Value>,
    path: &str,
    errs: &mut Vec<String>,
) {
    let empty = Map::new();
    let props = s
        .get("properties")
        .and_then(Value::as_object)
        .unwrap_or(&empty);
    for (k, v) in o {
        match props.get(k).and_then(Value::as_object) {
            Some(p) => check_value(p, v, &format!("{path}.{k}"), errs),
            None => errs.push(format!("{path}.{k}: not declared in the schema")),
        }
    }
    if let Some(req) = s.get("required").and_then(Value::as_array) {
        for k in req.iter().filter_map(Value::as_str) {
            if !o.contains_key(k) {
                errs.push(format!("{path}.{k}: required, missing"));
            }
        }
    }
}

/// What is wrong with a message under its schema (empty: it conforms).
pub fn check_message(schema: &Value, msg: &Value) -> Vec<String> {
    let mut errs = Vec::new();
    match (schema.as_object(), msg.as_object()) {
        (Some(s), Some(o)) => check_message_object(s, o, "$", &mut errs),
        _ => errs.push("$: schema or message is not a JSON object".into()),
    }
    errs
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn the_checker_refuses_what_the_parser_drops() {
        let ok = json!({"type": "object", "properties": {
            "a": {"type": "number"},
            "p": {"type": "array", "items": {"type": "object", "properties": {"u": {"type": "number"}}}},
            "e": {"oneOf": [{"const": 1, "title": "X"}]},
            "b": {"type": "string", "contentEncoding": "base64"}
        }});
        assert_eq!(check_schema(&ok), Vec::<String>::new());
        for (bad, why) in [
            (
                json!({"type": "object", "properties": {"f": {"type": ["string", "null"]}}}),
                "one string",
            ),
            (
                json!({"type": "object", "properties": {"f": {"type": "null"}}}),
                "unsupported type",
            ),
            (
                json!({"type": "object", "properties": {"f": {"description": "x"}}}),
                "no \"type\"",
            ),
            (
                json!({"type": "object", "properties": {"f": {"type": "array", "items": {"type": "array", "items": {"type": "number"}}}}}),
                "an array of arrays",
            ),
            (
                json!({"type": "object", "properties": {"f": {"type": "array", "items": [{"type": "number"}]}}}),
                "single schema",
            ),
            (
                json!({"type": "object", "properties": {"f": {"type": "array"}}}),
                "needs \"items\"",
            ),
            (
                json!({"type": "object", "properties": {"f": {"type": "object"}}}),
                "\"properties\"",
            ),
            (
                json!({"type": ["object", "null"], "properties": {}}),
                "expected",
            ),
            (
                json!({"type": "object", "properties": {"f": {"oneOf": [{"const": "a"}]}}}),
                "oneOf",
            ),
        ] {
            let e = check_schema(&bad);
            assert!(e.iter().any(|m| m.contains(why)), "{bad}: {e:?}");
        }
    }

    #[test]
    fn the_checker_refuses_null_undeclared_and_mistyped_values() {
        let s = json!({"type": "object", "properties": {
            "n": {"type": "integer"},
            "p": {"type": "array", "minItems": 2, "items": {"type": "object", "properties": {"u": {"type": "number"}}}}
        }, "required": ["n"]});
        assert!(check_message(&s, &json!({"n": 3, "p": [{"u": 1.5}, {}]})).is_empty());
        for (m, why) in [
            (json!({"n": null}), "null"),
            (json!({"n": 1, "x": 2}), "not declared"),
            (json!({"n": 1.5}), "not of type"),
            (json!({"p": [{}, {}]}), "required"),
            (json!({"n": 1, "p": [{"u": null}, {}]}), "null"),
            (json!({"n": 1, "p": [[1, 2], {}]}), "not an object"),
            (json!({"n": 1, "p": [{}]}), "minItems"),
        ] {
            let e = check_message(&s, &m);
            assert!(e.iter().any(|x| x.contains(why)), "{m}: {e:?}");
        }
    }
}
