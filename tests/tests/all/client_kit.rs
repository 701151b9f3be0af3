//! The client kit against Rust's wire layout: the C header `ipc-schema/include/vservo_ipc.h`
//! (cbindgen's output from the message sources, checked in, and compiled by the system C compiler)
//! and the Python module `clients/python/vservo_ipc.py` (ctypes) must have every struct's size,
//! alignment and field offsets of Rust's. The field list comes from one table ([`layouts`]) whose every entry is checked exhaustive
//! by the compiler (a destructuring pattern without `..`), so a field missing from the table does not
//! build, and a field missing from the header does not compile in C. The wire enums' values are
//! compared the same way. The Python examples run against real processes in `python_client`.
//!
//! Regenerate the header: `VSERVO_BLESS=1 cargo test -p tests -- client_kit::`.

use std::path::{Path, PathBuf};
use std::process::Command;

use ipc_schema::{
    CameraFeatures, ControlRequest, ControlResponse, ControllerStatus, CycleMessage, EventMessage,
    FaultInjection, Feature, Header, JointCommand, JointState, ObstacleBox, PlantControlRequest,
    PlantControlResponse, PlantCounters, PlantStatus, ReferenceHeader, ReferenceSegment,
    RunMessage,
};

/// The sources cbindgen reads: the constants (`lib.rs`) and the four message modules.
const SOURCES: [&str; 5] = [
    "src/lib.rs",
    "src/msg.rs",
    "src/live.rs",
    "src/control.rs",
    "src/reference.rs",
];

/// One struct's layout on the Rust side.
#[derive(Clone)]
pub struct Layout {
    pub name: &'static str,
    pub size: usize,
    pub align: usize,
    pub fields: Vec<(&'static str, usize)>,
}

/// `layout!(A { a, b, c })`: the layout of `A`; `layout!([A, B] { a, b, c })`: of `A` and `B`, with
/// the same field names. The pattern `A { a: _, b: _, c: _ }` makes the compiler refuse a list that
/// misses a field.
macro_rules! layout {
    ([$($t:ident),+] $fields:tt) => {
        [$(layout!($t $fields)),+].concat()
    };
    ($t:ident { $($f:ident),+ $(,)? }) => {{
        #[allow(dead_code)]
        fn exhaustive(v: &$t) {
            let $t { $($f: _),+ } = v;
        }
        vec![Layout {
            name: stringify!($t),
            size: core::mem::size_of::<$t>(),
            align: core::mem::align_of::<$t>(),
            fields: vec![$((stringify!($f), core::mem::offset_of!($t, $f))),+],
        }]
    }};
}

/// Every `#[repr(C)]` wire struct, with every field; the C names are the Rust names (the two
/// responses are cbindgen's typedefs of `Response_ControllerStatus` and `Response_PlantStatus`).
pub fn layouts() -> Vec<Layout> {
    [
        layout!(Header {
            schema_version,
            reserved,
            seq,
            tick,
            time_ns,
            sent_ns
        }),
        layout!(JointState {
            header,
            q,
            qdot,
            flags,
            at_stop
        }),
        layout!(Feature {
            u,
            v,
            state,
            reserved
        }),
        layout!(CameraFeatures {
            header,
            frame,
            capture_ns,
            n,
            reserved,
            features
        }),
        layout!(JointCommand {
            header,
            mode,
            reserved,
            q,
            qdot
        }),
        layout!(PlantCounters {
            ticks,
            commands_received,
            commands_applied,
            rejected_nan,
            rejected_limits,
            rejected_invalid,
            stale_commands,
            seq_gaps,
            watchdog_trips,
            collisions,
            frames,
            late_ticks,
            retransmits,
        }),
        layout!(PlantStatus {
            header,
            state,
            fault,
            clock,
            flags,
            active_faults,
            contact_link,
            contact_obstacle,
            reserved,
            seed,
            counters,
        }),
        layout!(ControllerStatus {
            header,
            state,
            fault,
            reference_id,
            runs,
            cycles,
            deadline_misses,
            faults,
            stale_features,
            lost_features,
            nan_inputs,
            log_dropped,
            t_ref_s,
            error_norm_px,
            last_compute_ns,
            max_lateness_ns,
        }),
        layout!(ControlRequest {
            schema_version,
            kind,
            request_id,
            reference
        }),
        layout!(FaultInjection {
            kind,
            reserved,
            at_s,
            ticks,
            box_center_m,
            box_half_extents_m,
            box_rpy_rad,
        }),
        layout!(PlantControlRequest {
            schema_version,
            kind,
            request_id,
            fault
        }),
        layout!([ControlResponse, PlantControlResponse] {
                    schema_version,
                    result,
                    error,
                    reserved,
                    request_id,
                    message,
                    status,
                }
        ),
        layout!(ReferenceHeader {
            reference_id,
            n_features,
            n_segments,
            flags,
            reserved,
            duration_s,
            intrinsics_px,
            d_star_m,
            s_initial_px,
            s_desired_px,
            rho_desired,
            scenario,
        }),
        layout!(ReferenceSegment {
            t0_s,
            t1_s,
            s,
            rho,
            q
        }),
        layout!(CycleMessage {
            header,
            log_time_ns,
            run,
            frame,
            t_s,
            t_ref_s,
            dt_s,
            age_s,
            mode,
            fault,
            law,
            cmd,
            limited,
            plant_state,
            plant_flags,
            n,
            fs,
            s_px,
            s_star_px,
            s_star_dot_px_s,
            e_px,
            err_max_px,
            err_norm_px,
            twist,
            twist_unrealised,
            q,
            q_rel,
            q_cmd,
            qdot_cmd,
            clearance_m,
            timing_valid,
            miss,
            late_ns,
            period_ns,
            compute_ns,
            pose_valid,
            reserved,
            position,
            orientation,
        }),
        layout!(EventMessage {
            header,
            log_time_ns,
            run,
            cycle,
            t_s,
            kind,
            reserved,
            detail
        }),
        layout!(ObstacleBox {
            center,
            orientation,
            half_extents
        }),
        layout!(RunMessage {
            header,
            start_unix_ns,
            reference_id,
            rate_hz,
            joint_lower_rad,
            joint_upper_rad,
            n_obstacles,
            n_obstacles_total,
            obstacles,
            n_target,
            reserved,
            target_m,
            run_id,
            scenario,
        }),
    ]
    .into_iter()
    .flatten()
    .collect()
}

/// `ipc-schema/`, whose sources cbindgen reads.
fn crate_dir() -> PathBuf {
    super::support::tools::root().join("ipc-schema")
}

fn header_path() -> PathBuf {
    crate_dir().join("include/vservo_ipc.h")
}

/// `src` with every `u32_enum! { Name { A = 1, .. } unknown U }` written as the `#[repr(u32)] pub
/// enum Name { A = 1, .. }` it expands to, without the unknown variant (never sent, and `u32::MAX`
/// is no C11 enumerator): cbindgen does not expand macros.
fn expand_u32_enums(src: &str) -> String {
    let mut out = String::new();
    let mut inside = false;
    for line in src.lines() {
        let trimmed = line.trim_end();
        if trimmed == "u32_enum! {" {
            inside = true;
            continue;
        }
        if inside {
            if trimmed == "}" {
                inside = false;
                continue;
            }
            if let Some(name) = trimmed
                .strip_prefix("    ")
                .and_then(|l| l.strip_suffix(" {"))
                .filter(|n| n.chars().all(|c| c.is_ascii_alphanumeric()))
            {
                out += &format!("    #[repr(u32)]\n    pub enum {name} {{\n");
                continue;
            }
            if trimmed.starts_with("    }") && !trimmed.starts_with("     ") {
                out += "    }\n";
                continue;
            }
        }
        out += line;
        out += "\n";
    }
    out
}

/// cbindgen's header of the current sources, with `cbindgen.toml`.
fn generate() -> String {
    let dir = crate_dir();
    let config = cbindgen::Config::from_file(dir.join("cbindgen.toml"))
        .unwrap_or_else(|e| panic!("{}: {e}", dir.join("cbindgen.toml").display()));
    let expanded = scratch("expanded-src");
    std::fs::create_dir_all(&expanded).unwrap();
    let mut builder = cbindgen::Builder::new().with_config(config);
    for src in SOURCES {
        let text = std::fs::read_to_string(dir.join(src))
            .unwrap_or_else(|e| panic!("{}: {e}", dir.join(src).display()));
        let path = expanded.join(src.replace('/', "_"));
        std::fs::write(&path, expand_u32_enums(&text)).unwrap();
        builder = builder.with_src(path);
    }
    let mut out = Vec::new();
    builder
        .generate()
        .unwrap_or_else(|e| panic!("cbindgen on {SOURCES:?}: {e}"))
        .write(&mut out);
    String::from_utf8(out).expect("cbindgen writes UTF-8")
}

/// Every wire enum: its name and its `from_u32(v).name()` (`None` for the unknown variant).
type EnumNames = (&'static str, fn(u32) -> Option<&'static str>);

macro_rules! enums {
    ($($t:ident),+ $(,)?) => {
        vec![$((stringify!($t), (|v| {
            let e = ipc_schema::$t::from_u32(v);
            (e.as_u32() == v).then(|| e.name())
        }) as fn(u32) -> Option<&'static str>)),+]
    };
}

fn enums() -> Vec<EnumNames> {
    enums!(
        FeatureState,
        CommandMode,
        ClockMode,
        PlantState,
        ControllerState,
        FaultCode,
        ControlKind,
        ControlResult,
        ControlError,
        FaultKind,
        PlantControlKind,
    )
}

/// Every known value of every wire enum, `(Enum_Variant, value)`: the values 0..=1023 whose
/// `from_u32` is not the unknown variant.
pub fn enumerators() -> Vec<(String, u32)> {
    let mut all = Vec::new();
    for (name, of) in enums() {
        for v in 0..1024 {
            if let Some(var) = of(v) {
                all.push((format!("{name}_{var}"), v));
            }
        }
    }
    all
}

/// The C program that prints `name size align` for every struct and `name.field offset` for every
/// field of [`layouts`].
fn c_program(header: &Path) -> String {
    let mut c = format!(
        "#include <stdio.h>\n#include <stddef.h>\n#include \"{}\"\nint main(void) {{\n",
        header.display()
    );
    for l in layouts() {
        c += &format!(
            "  printf(\"{0} %zu %zu\\n\", sizeof({0}), (size_t)_Alignof({0}));\n",
            l.name
        );
        for (f, _) in &l.fields {
            c += &format!(
                "  printf(\"{0}.{1} %zu\\n\", offsetof({0}, {1}));\n",
                l.name, f
            );
        }
    }
    for (e, _) in enumerators() {
        c += &format!("  printf(\"{e} %u\\n\", (unsigned){e});\n");
    }
    c + "  return 0;\n}\n"
}

/// Compiles [`c_program`] against `header` with `cc -std=c11` in `dir` and returns every
/// difference from Rust's layout, one line each (`Err` when the program does not compile or run).
fn compare_with_c(header: &Path, dir: &Path) -> Result<Vec<String>, String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let src = dir.join("layout.c");
    let exe = dir.join("layout");
    std::fs::write(&src, c_program(header)).map_err(|e| format!("{}: {e}", src.display()))?;
    let cc = Command::new("cc")
        .args(["-std=c11", "-Wall", "-Werror", "-o"])
        .arg(&exe)
        .arg(&src)
        .output()
        .map_err(|e| format!("running cc: {e}"))?;
    if !cc.status.success() {
        return Err(format!(
            "cc {} failed:\n{}",
            src.display(),
            String::from_utf8_lossy(&cc.stderr)
        ));
    }
    let run = Command::new(&exe)
        .output()
        .map_err(|e| format!("{}: {e}", exe.display()))?;
    let out = String::from_utf8_lossy(&run.stdout);
    let mut c: std::collections::HashMap<&str, Vec<usize>> = Default::default();
    for line in out.lines() {
        let mut words = line.split(' ');
        let key = words.next().unwrap_or_default();
        c.insert(key, words.filter_map(|w| w.parse().ok()).collect());
    }
    let mut diffs = Vec::new();
    for l in layouts() {
        let rust = vec![l.size, l.align];
        if c.get(l.name) != Some(&rust) {
            diffs.push(format!(
                "{}: size, align in C {:?}, in Rust {rust:?}",
                l.name,
                c.get(l.name)
            ));
        }
        for (f, off) in &l.fields {
            let key = format!("{}.{f}", l.name);
            if c.get(key.as_str()) != Some(&vec![*off]) {
                diffs.push(format!(
                    "{key}: offset in C {:?}, in Rust {off}",
                    c.get(key.as_str())
                ));
            }
        }
    }
    for (e, v) in enumerators() {
        if c.get(e.as_str())
            .map(|x| x.iter().map(|&x| x as u32).collect())
            != Some(vec![v])
        {
            diffs.push(format!("{e}: in C {:?}, in Rust {v}", c.get(e.as_str())));
        }
    }
    Ok(diffs)
}

fn scratch(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("client_kit-{name}"))
}

#[test]
fn the_checked_in_header_is_what_cbindgen_generates() {
    let generated = generate();
    let path = header_path();
    if std::env::var_os("VSERVO_BLESS").is_some() {
        std::fs::write(&path, &generated).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    }
    let checked_in =
        std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        checked_in == generated,
        "{} is not what cbindgen generates from {SOURCES:?}; regenerate it with \
         `VSERVO_BLESS=1 cargo test -p tests -- client_kit::` and commit it",
        path.display()
    );
}

#[test]
fn every_struct_of_the_header_has_rusts_size_alignment_and_field_offsets_in_c() {
    let diffs = compare_with_c(&header_path(), &scratch("checked-in")).unwrap();
    assert!(
        diffs.is_empty(),
        "C and Rust layouts differ:\n{}",
        diffs.join("\n")
    );
}

/// [`compare_with_c`] on the checked-in header with `edits` made in turn, each to the first
/// occurrence of its `from` after `anchor`.
fn compare_altered(
    name: &str,
    anchor: &str,
    edits: &[(&str, &str)],
) -> Result<Vec<String>, String> {
    let mut header = std::fs::read_to_string(header_path()).unwrap();
    for (from, to) in edits {
        let start = header
            .find(anchor)
            .unwrap_or_else(|| panic!("no {anchor:?} in the header"));
        let at = start + header[start..].find(from).expect("the text to alter");
        header = format!("{}{to}{}", &header[..at], &header[at + from.len()..]);
    }
    let dir = scratch(name);
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("vservo_ipc.h");
    std::fs::write(&path, header).unwrap();
    compare_with_c(&path, &dir)
}

#[test]
fn a_header_that_drops_a_trailing_u32_hidden_by_padding_is_refused() {
    // Feature { f64 u, f64 v, u32 state, u32 reserved }: without `reserved` C still pads it to 24.
    let feature = "typedef struct Feature {";
    let err = compare_altered("dropped", feature, &[("uint32_t reserved;", "")])
        .expect_err("a header without Feature.reserved compiled");
    assert!(err.contains("reserved"), "{err}");
}

#[test]
fn a_header_with_two_fields_swapped_fails_the_offset_comparison() {
    // Same size, same alignment, same field names: only the offsets tell.
    let feature = "typedef struct Feature {";
    let swap = [
        ("uint32_t state;", "uint32_t tmp_;"),
        ("uint32_t reserved;", "uint32_t state;"),
        ("uint32_t tmp_;", "uint32_t reserved;"),
    ];
    assert_eq!(
        compare_altered("swapped", feature, &swap).unwrap(),
        [
            "Feature.state: offset in C Some([20]), in Rust 16",
            "Feature.reserved: offset in C Some([16]), in Rust 20",
        ]
    );
}

#[test]
fn a_header_with_a_wrong_enum_value_fails_the_comparison() {
    let edit = [("FeatureState_Behind = 4", "FeatureState_Behind = 5")];
    assert_eq!(
        compare_altered("enum", "enum FeatureState", &edit).unwrap(),
        ["FeatureState_Behind: in C Some([5]), in Rust 4"]
    );
}

/// What `clients/python/vservo_ipc.py` says of its ctypes structs and enums, as JSON:
/// `{"structs": {name: {size, align, fields: {field: offset}}}, "enums": {Enum_Variant: value},
/// "constants": {NAME: value}, "services": {Message or control: suffix}, "nodes": {n: nodes(n)}}`.
fn python_layouts(py: &Path) -> serde_json::Value {
    let code = "import json, sys; sys.path.insert(0, sys.argv[1]); import vservo_ipc as v; \
                print(json.dumps({'structs': v.layouts(), 'enums': {f'{n}_{v.enum_name(x)}': \
                int(x) for n, e in v.ENUMS.items() for x in e}, 'constants': v.CONSTANTS, 'services': \
                {**{m.__name__: s for m, s in v.TOPICS.items()}, 'DaemonControl': \
                v.DAEMON_CONTROL, 'PlantControl': v.PLANT_CONTROL}, 'nodes': {str(n): v.nodes(n) for n \
                in (1, 16, 17, 32, 256)}}))";
    let o = Command::new(py)
        .args(["-c", code])
        .arg(super::support::python::script(""))
        .output()
        .expect("run python");
    assert!(
        o.status.success(),
        "vservo_ipc.py: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).expect("one JSON line")
}

/// Every difference between the Python module's layouts and enums (`python_layouts`) and Rust's.
fn compare_with_python(p: &serde_json::Value) -> Vec<String> {
    let mut diffs = Vec::new();
    let structs = p["structs"].as_object().cloned().unwrap_or_default();
    for l in layouts() {
        let s = &structs.get(l.name).cloned().unwrap_or_default();
        let sa = (s["size"].as_u64(), s["align"].as_u64());
        if sa != (Some(l.size as u64), Some(l.align as u64)) {
            diffs.push(format!(
                "{}: size, align in Python {sa:?}, in Rust {}, {}",
                l.name, l.size, l.align
            ));
        }
        let fields = s["fields"].as_object().cloned().unwrap_or_default();
        for (f, off) in &l.fields {
            let theirs = fields.get(*f).and_then(|x| x.as_u64());
            if theirs != Some(*off as u64) {
                diffs.push(format!(
                    "{}.{f}: offset in Python {theirs:?}, in Rust {off}",
                    l.name
                ));
            }
        }
        for f in fields.keys() {
            if !l.fields.iter().any(|(r, _)| r == f) {
                diffs.push(format!("{}.{f}: in Python only", l.name));
            }
        }
    }
    for name in structs.keys() {
        if !layouts().iter().any(|l| l.name == name) {
            diffs.push(format!("{name}: a struct in Python only"));
        }
    }
    let enums = p["enums"].as_object().cloned().unwrap_or_default();
    let rust = enumerators();
    for (e, v) in &rust {
        let theirs = enums.get(e).and_then(|x| x.as_u64());
        if theirs != Some(u64::from(*v)) {
            diffs.push(format!("{e}: in Python {theirs:?}, in Rust {v}"));
        }
    }
    for e in enums.keys() {
        if !rust.iter().any(|(r, _)| r == e) {
            diffs.push(format!("{e}: in Python only"));
        }
    }
    for (name, rust) in constants() {
        let theirs = p["constants"][name].as_u64();
        if theirs != Some(rust) {
            diffs.push(format!("{name}: in Python {theirs:?}, in Rust {rust}"));
        }
    }
    for n in [1, 16, 17, 32, 256] {
        let theirs = p["nodes"][n.to_string()].as_u64();
        let rust = ipc_schema::conn::qos::nodes(n) as u64;
        if theirs != Some(rust) {
            diffs.push(format!("nodes({n}): in Python {theirs:?}, in Rust {rust}"));
        }
    }
    for (name, rust) in services() {
        let theirs = p["services"][name].as_str();
        if theirs != Some(rust) {
            diffs.push(format!(
                "service of {name}: in Python {theirs:?}, in Rust {rust:?}"
            ));
        }
    }
    diffs
}

/// The constants a client needs: sizes and the quality of service every process opens with.
fn constants() -> Vec<(&'static str, u64)> {
    use ipc_schema::conn::qos;
    let c = [
        ("SCHEMA_VERSION", ipc_schema::SCHEMA_VERSION as usize),
        ("N_JOINTS", ipc_schema::N_JOINTS),
        ("MAX_FEATURES", ipc_schema::MAX_FEATURES),
        ("MAX_S_CHANNELS", ipc_schema::reference::MAX_S_CHANNELS),
        ("MAX_OBSTACLES", ipc_schema::MAX_OBSTACLES),
        ("EVENT_DETAIL_LEN", ipc_schema::live::EVENT_DETAIL_LEN),
        ("RUN_TEXT_LEN", ipc_schema::live::RUN_TEXT_LEN),
        ("MAX_SEGMENTS", ipc_schema::reference::MAX_SEGMENTS),
        ("TICK_NS", ipc_schema::TICK_NS as usize),
        ("HISTORY", qos::HISTORY),
        ("SUBSCRIBER_BUFFER", qos::SUBSCRIBER_BUFFER),
        ("MAX_PUBLISHERS", qos::MAX_PUBLISHERS),
        ("MAX_SUBSCRIBERS", qos::MAX_SUBSCRIBERS),
        ("SUBSCRIBERS_LIMIT", qos::SUBSCRIBERS_LIMIT),
        ("MAX_NODES", qos::MAX_NODES),
        ("MAX_CLIENTS", qos::MAX_CLIENTS),
        ("MAX_SERVERS", qos::MAX_SERVERS),
        ("INITIAL_SEGMENTS", qos::INITIAL_SEGMENTS),
    ];
    c.map(|(n, v)| (n, v as u64)).to_vec()
}

/// Every service a client opens: the message (or control service) and its suffix.
fn services() -> Vec<(&'static str, &'static str)> {
    use ipc_schema::request_response::ControlService;
    use ipc_schema::Topic;
    vec![
        ("JointState", JointState::SERVICE),
        ("CameraFeatures", CameraFeatures::SERVICE),
        ("PlantStatus", PlantStatus::SERVICE),
        ("JointCommand", JointCommand::SERVICE),
        ("ControllerStatus", ControllerStatus::SERVICE),
        ("CycleMessage", CycleMessage::SERVICE),
        ("EventMessage", EventMessage::SERVICE),
        ("RunMessage", RunMessage::SERVICE),
        ("DaemonControl", ipc_schema::DaemonControl::SERVICE),
        ("PlantControl", ipc_schema::PlantControl::SERVICE),
    ]
}

#[test]
fn every_struct_and_enum_of_the_python_module_has_rusts_layout_and_values() {
    let test = "every_struct_and_enum_of_the_python_module_has_rusts_layout_and_values";
    let Some(py) = super::support::python::python(test) else {
        return;
    };
    let diffs = compare_with_python(&python_layouts(&py));
    assert!(
        diffs.is_empty(),
        "Python and Rust layouts differ:\n{}",
        diffs.join("\n")
    );
}

#[test]
fn a_python_struct_with_a_dropped_field_or_a_wrong_enum_value_fails_the_comparison() {
    let test = "a_python_struct_with_a_dropped_field_or_a_wrong_enum_value_fails_the_comparison";
    let Some(py) = super::support::python::python(test) else {
        return;
    };
    // ctypes pads Feature without `reserved` to 24 bytes too: only the field list tells
    let mut p = python_layouts(&py);
    p["structs"]["Feature"]["fields"]
        .as_object_mut()
        .unwrap()
        .remove("reserved");
    p["enums"]["FaultCode_Numerical"] = 18.into();
    assert_eq!(
        compare_with_python(&p),
        [
            "Feature.reserved: offset in Python None, in Rust 20",
            "FaultCode_Numerical: in Python Some(18), in Rust 17",
        ]
    );
}
