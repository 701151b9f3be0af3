//! Enums as text, one way for all: through serde, so a value reads as the scenario file and the
//! logs spell it (`joint_space`, `resolved_rate`, `feature_outside`).

use serde::Serialize;

/// The serde name of a unit variant (`Kinematics::JointSpace` → `"joint_space"`); any other
/// value as its compact JSON.
pub fn name<T: Serialize + ?Sized>(v: &T) -> String {
    match serde_json::to_value(v) {
        Ok(serde_json::Value::String(s)) => s,
        Ok(other) => other.to_string(),
        Err(_) => String::new(),
    }
}

/// A number for an error message: extreme values in exponent form (`1e-308`), not 300 digits.
pub fn number(v: f64) -> String {
    if v != 0.0 && !(1e-4..1e6).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// A command-line count in `[lo, hi]`, else a message with the value and the range.
pub fn count_in(s: &str, (lo, hi): (usize, usize)) -> Result<usize, String> {
    let v: usize = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a count"))?;
    if !(lo..=hi).contains(&v) {
        return Err(format!("{v} is outside [{lo}, {hi}]"));
    }
    Ok(v)
}

/// A command-line number: finite and in `[lo, hi]`, else a message with the value and the range
/// (for clap's `value_parser`, e.g. `value_parser = |s: &str| number_in(s, (0.0, 100.0))`).
pub fn number_in(s: &str, (lo, hi): (f64, f64)) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a number"))?;
    if !(v.is_finite() && (lo..=hi).contains(&v)) {
        return Err(format!("{v} is outside [{lo}, {hi}]"));
    }
    Ok(v)
}
