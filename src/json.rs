//! JSON numbers that keep the non-finite values apart. serde_json writes −∞, +∞ and NaN all as
//! `null`, so a reader cannot tell a density of zero (ln = −∞) from a failed computation (NaN);
//! crane-rl writes them as the strings `"-inf"`, `"inf"` and `"nan"` and reads them back.
//! Finite numbers stay JSON numbers, and read back bit for bit (serde_json's `float_roundtrip`).
//!
//! ```
//! use crane_rl::json;
//! assert_eq!(json::number(f64::NEG_INFINITY), serde_json::json!("-inf"));
//! assert_eq!(json::to_f64(&json::number(0.1)), Some(0.1));
//! assert!(json::to_f64(&serde_json::json!("nan")).is_some_and(f64::is_nan));
//! ```

use serde_json::Value;

/// `v` as a JSON number, or as `"-inf"`, `"inf"` or `"nan"`.
pub fn number(v: f64) -> Value {
    match serde_json::Number::from_f64(v) {
        Some(n) => Value::Number(n),
        None if v.is_nan() => Value::String("nan".into()),
        None if v > 0.0 => Value::String("inf".into()),
        None => Value::String("-inf".into()),
    }
}

/// What [`number`] wrote; `None` for anything else (null, other strings, arrays, ...).
pub fn to_f64(v: &Value) -> Option<f64> {
    match v {
        Value::Number(n) => n.as_f64(),
        Value::String(s) => match s.as_str() {
            "inf" => Some(f64::INFINITY),
            "-inf" => Some(f64::NEG_INFINITY),
            "nan" => Some(f64::NAN),
            _ => None,
        },
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn non_finite_values_are_told_apart_and_everything_reads_back() {
        let text = serde_json::to_string(&[
            number(f64::NEG_INFINITY),
            number(f64::INFINITY),
            number(f64::NAN),
            number(-0.0),
            number(1.0 / 3.0),
            number(f64::MIN_POSITIVE),
        ])
        .unwrap();
        assert_eq!(
            &text[..22],
            r#"["-inf","inf","nan",-0"#,
            "the three non-finite values are distinct strings: {text}"
        );
        let back: Vec<Value> = serde_json::from_str(&text).unwrap();
        let v: Vec<f64> = back.iter().map(|x| to_f64(x).unwrap()).collect();
        assert_eq!(v[0], f64::NEG_INFINITY);
        assert_eq!(v[1], f64::INFINITY);
        assert!(v[2].is_nan());
        for (got, want) in v[3..].iter().zip([-0.0, 1.0 / 3.0, f64::MIN_POSITIVE]) {
            assert_eq!(got.to_bits(), want.to_bits());
        }
        assert_eq!(to_f64(&Value::Null), None);
        assert_eq!(to_f64(&Value::String("infinity".into())), None);
    }
}
