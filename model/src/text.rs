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
