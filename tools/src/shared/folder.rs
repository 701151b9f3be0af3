//! The folder name a scenario's name becomes (`vservo demo`'s `runs/<name>-<UTC time>`, `vservo eval
//! --out DIR`'s `DIR/<name>`): a scenario's `name` is free text, and must never reach outside
//! the chosen folder (`../../etc/passwd`).

/// The longest folder name made from a scenario name, in bytes.
pub const MAX_FOLDER_NAME: usize = 100;

/// `name` as one path component: ASCII letters, digits, `-`, `_` and `.` are kept, anything else
/// (`/`, `\`, spaces, control and non-ASCII characters) becomes `_`, leading dots become `_` (no
/// `.`, `..` or hidden folder), at most [`MAX_FOLDER_NAME`] bytes, and `scenario` when nothing is
/// left.
pub fn folder_name(name: &str) -> String {
    let mut s: String = name
        .chars()
        .take(MAX_FOLDER_NAME)
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.') {
                c
            } else {
                '_'
            }
        })
        .collect();
    let dots = s.len() - s.trim_start_matches('.').len();
    s.replace_range(..dots, &"_".repeat(dots));
    if s.is_empty() {
        s = "scenario".to_string();
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::{Component, Path};

    #[test]
    fn a_scenario_name_becomes_one_plain_path_component() {
        assert_eq!(folder_name("thesis-visibility"), "thesis-visibility");
        assert_eq!(folder_name("case_1.2"), "case_1.2");
        assert_eq!(folder_name("../../etc/passwd"), "___.._etc_passwd");
        assert_eq!(folder_name(".."), "__");
        assert_eq!(folder_name("."), "_");
        assert_eq!(folder_name(""), "scenario");
        assert_eq!(folder_name("/abs"), "_abs");
        assert_eq!(folder_name("a b\\c\0d\u{e9}"), "a_b_c_d_");
        assert_eq!(folder_name(&"x".repeat(500)).len(), MAX_FOLDER_NAME);
        for bad in [
            "../../x",
            "/etc/passwd",
            "..",
            "a/../../b",
            "~/x",
            "..\\..\\x",
        ] {
            let f = folder_name(bad);
            let comps: Vec<Component> = Path::new(&f).components().collect();
            assert!(
                matches!(comps.as_slice(), [Component::Normal(_)]),
                "{bad:?} -> {f:?}"
            );
        }
    }
}
