//! Optuna's float and JSON forms: floats as Python's `repr` writes them, JSON as `json.dumps`
//! writes it, and the value/kind column pairs that hold infinities and NaN.

use serde_json::Value;

use super::db::Val;

/// A float as Python's `repr` writes it (json.dumps uses it): `1e-05`, `0.0003`, `1.0`.
pub fn py_float(x: f64) -> String {
    if !x.is_finite() {
        return if x.is_nan() {
            "NaN".into()
        } else if x > 0.0 {
            "Infinity".into()
        } else {
            "-Infinity".into()
        };
    }
    if x == 0.0 {
        return if x.is_sign_negative() { "-0.0" } else { "0.0" }.into();
    }
    let e = format!("{x:e}");
    let (mant, exp) = e.split_once('e').unwrap_or((&e, "0"));
    let exp: i32 = exp.parse().unwrap_or(0);
    if (-4..16).contains(&exp) {
        let s = format!("{x}");
        if s.contains('.') {
            s
        } else {
            format!("{s}.0")
        }
    } else {
        let sign = if exp < 0 { '-' } else { '+' };
        format!("{mant}e{sign}{:02}", exp.abs())
    }
}

/// A JSON value as Python's `json.dumps` writes it (", " and ": " separators).
pub fn py_json(v: &Value) -> String {
    match v {
        Value::Null => "null".into(),
        Value::Bool(b) => b.to_string(),
        Value::Number(n) => match (n.as_i64(), n.as_f64()) {
            (Some(i), _) if !n.is_f64() => i.to_string(),
            (_, Some(f)) => py_float(f),
            _ => n.to_string(),
        },
        Value::String(s) => Value::String(s.clone()).to_string(),
        Value::Array(a) => format!("[{}]", a.iter().map(py_json).collect::<Vec<_>>().join(", ")),
        Value::Object(o) => format!(
            "{{{}}}",
            o.iter()
                .map(|(k, v)| format!("{}: {}", Value::String(k.clone()), py_json(v)))
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// Whether two distribution JSON texts describe the same distribution.
pub fn same_distribution(a: &str, b: &str) -> bool {
    match (
        serde_json::from_str::<Value>(a),
        serde_json::from_str::<Value>(b),
    ) {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    }
}

pub fn stored_float(v: f64) -> (Val, &'static str) {
    if v.is_nan() {
        (Val::Null, "NAN")
    } else if v == f64::INFINITY {
        (Val::Null, "INF_POS")
    } else if v == f64::NEG_INFINITY {
        (Val::Null, "INF_NEG")
    } else {
        (Val::Float(v), "FINITE")
    }
}

pub fn loaded_float(v: &Val, kind: &Val) -> f64 {
    match kind.text() {
        Some("INF_POS") => f64::INFINITY,
        Some("INF_NEG") => f64::NEG_INFINITY,
        Some("NAN") => f64::NAN,
        _ => v.float().unwrap_or(f64::NAN),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floats_are_written_as_python_writes_them() {
        assert_eq!(py_float(0.0003), "0.0003");
        assert_eq!(py_float(1e-5), "1e-05");
        assert_eq!(py_float(1e16), "1e+16");
        assert_eq!(py_float(123.0), "123.0");
        assert_eq!(
            py_json(&serde_json::json!({"a": [1, 2.5, null]})),
            "{\"a\": [1, 2.5, null]}"
        );
    }
}
