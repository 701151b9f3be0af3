//! The install kit in `deploy/` (deploy/README.md): the units pass `systemd-analyze verify`, rate
//! under 5 in `systemd-analyze security --offline=yes`, and fail once on a missing input file; the
//! sysusers.d and tmpfiles.d files make the user, the group and the directories in a temporary
//! root (`--root DIR`), never on this machine. The systemd tools (Debian package `systemd`,
//! which `.ci/run` installs when they are missing) are required under CI (`CI=true`); elsewhere a
//! test without them is skipped, saying why.

use crate::support::tools::root;
use crate::support::{bin, tmpdir};
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::PathBuf;
use std::process::{Command, Output};

const UNITS: [&str; 2] = ["vservo-daemon.service", "vservo-plant.service"];

/// Whether `tool` runs here; without it, fails under CI and is skipped elsewhere.
fn have(test: &str, tool: &str) -> bool {
    if Command::new(tool)
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
    {
        return true;
    }
    let why = format!("{tool} does not run here (Debian package `systemd`, as .ci/run installs)");
    assert!(
        std::env::var("CI").map_or(true, |v| v != "true"),
        "{test}: {why}; CI=true requires it"
    );
    eprintln!("{test}: skipped: {why}");
    false
}

fn deploy(rel: &str) -> PathBuf {
    root().join("deploy").join(rel)
}

fn unit_text(name: &str) -> String {
    let p = deploy(&format!("systemd/{name}"));
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn run(cmd: &mut Command) -> Output {
    cmd.output()
        .unwrap_or_else(|e| panic!("{cmd:?} does not start: {e}"))
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn the_unit_files_pass_systemd_analyze_verify() {
    if !have(
        "the_unit_files_pass_systemd_analyze_verify",
        "systemd-analyze",
    ) {
        return;
    }
    let dir = tmpdir("units");
    let mut paths = Vec::new();
    for name in UNITS {
        // verify needs the executables to exist: point at the built ones
        let mut text = unit_text(name);
        for b in ["vservo-daemon", "vservo-plant"] {
            text = text.replace(
                &format!("/usr/local/bin/{b}"),
                &bin(b).display().to_string(),
            );
        }
        for required in ["Type=notify", "WatchdogSec=", "User=vservo", "RemoveIPC=no"] {
            assert!(text.contains(required), "{name} lacks {required}");
        }
        for forbidden in ["DynamicUser=yes", "PrivateTmp=yes"] {
            assert!(!text.contains(forbidden), "{name} has {forbidden}");
        }
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        paths.push(p);
    }
    let out = run(Command::new("systemd-analyze").arg("verify").args(&paths));
    assert!(
        out.status.success() && out.stderr.is_empty(),
        "systemd-analyze verify: {}",
        stderr(&out)
    );
}

/// The overall exposure in `systemd-analyze security` output: "→ Overall exposure level for
/// NAME: 0.8 SAFE 😀".
fn exposure(out: &str) -> Option<f64> {
    let line = out.lines().find(|l| l.contains("Overall exposure level"))?;
    line.rsplit_once(": ")?
        .1
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

#[test]
fn each_unit_rates_under_5_in_the_offline_security_check() {
    if !have(
        "each_unit_rates_under_5_in_the_offline_security_check",
        "systemd-analyze",
    ) {
        return;
    }
    for name in UNITS {
        let p = deploy(&format!("systemd/{name}"));
        let out = run(Command::new("systemd-analyze")
            .args(["security", "--offline=yes", "--no-pager"])
            .arg(&p));
        let text = String::from_utf8_lossy(&out.stdout);
        let score = exposure(&text).unwrap_or_else(|| {
            panic!(
                "{name}: no overall exposure in systemd-analyze security: {text}{}",
                stderr(&out)
            )
        });
        assert!(
            score < 5.0,
            "{name}: exposure {score} (not under 5):\n{text}"
        );
        // what iceoryx2 and the loop need is still there
        let unit = unit_text(name);
        for kept in [
            "ReadWritePaths=/tmp/iceoryx2",
            "RestrictAddressFamilies=AF_UNIX",
        ] {
            assert!(unit.contains(kept), "{name} lacks {kept}");
        }
        let realtime = name == "vservo-daemon.service";
        assert_eq!(
            !unit.contains("RestrictRealtime=yes"),
            realtime,
            "{name}: only the daemon may use SCHED_FIFO"
        );
    }
}

/// The files an ExecStart= line passes after `--scenario` and `--reference`.
fn input_files(unit: &str) -> Vec<String> {
    let exec = unit
        .lines()
        .find_map(|l| l.strip_prefix("ExecStart="))
        .expect("an ExecStart= line");
    let words: Vec<&str> = exec.split_whitespace().collect();
    words
        .windows(2)
        .filter(|w| w[0] == "--scenario" || w[0] == "--reference")
        .map(|w| w[1].to_string())
        .collect()
}

#[test]
fn each_unit_asserts_its_input_files_and_does_not_restart_on_a_start_up_error() {
    for name in UNITS {
        let unit = unit_text(name);
        let inputs = input_files(&unit);
        assert!(!inputs.is_empty(), "{name}: no --scenario in ExecStart=");
        for f in inputs {
            assert!(
                unit.lines().any(|l| l == format!("AssertPathExists={f}")),
                "{name} reads {f} but has no AssertPathExists={f}"
            );
        }
        // exit 1 is the start-up error of both processes (daemon/README.md, sim-plant/README.md)
        assert!(
            unit.lines().any(|l| l == "RestartPreventExitStatus=1"),
            "{name} restarts on exit 1"
        );
        assert!(
            unit.contains("AssertPathIsDirectory=/tmp/iceoryx2"),
            "{name}"
        );
    }
}

fn line_of<'a>(file: &'a str, name: &str) -> Option<Vec<&'a str>> {
    file.lines()
        .map(|l| l.split(':').collect::<Vec<_>>())
        .find(|f| f[0] == name)
}

#[test]
fn sysusers_and_tmpfiles_make_the_user_group_and_directories_in_a_temporary_root() {
    let test = "sysusers_and_tmpfiles_make_the_user_group_and_directories_in_a_temporary_root";
    if !have(test, "systemd-sysusers") || !have(test, "systemd-tmpfiles") {
        return;
    }
    let host_passwd = std::fs::read("/etc/passwd").unwrap_or_default();
    let r = tmpdir("deployroot");
    std::fs::create_dir_all(r.join("etc")).unwrap();
    let out = run(Command::new("systemd-sysusers")
        .arg("--root")
        .arg(&r)
        .arg(deploy("sysusers.d/vservo.conf")));
    assert!(out.status.success(), "systemd-sysusers: {}", stderr(&out));
    // tmpfiles resolves "vservo" in the root's /etc/passwd
    let out = run(Command::new("systemd-tmpfiles")
        .args(["--create", "--root"])
        .arg(&r)
        .arg(deploy("tmpfiles.d/vservo.conf")));
    assert!(out.status.success(), "systemd-tmpfiles: {}", stderr(&out));

    let passwd = std::fs::read_to_string(r.join("etc/passwd")).unwrap();
    let group = std::fs::read_to_string(r.join("etc/group")).unwrap();
    let user = line_of(&passwd, "vservo").unwrap_or_else(|| panic!("no vservo in {passwd}"));
    let grp = line_of(&group, "vservo").unwrap_or_else(|| panic!("no vservo in {group}"));
    let uid: u32 = user[2].parse().unwrap();
    let gid: u32 = grp[2].parse().unwrap();
    assert_eq!(user[3], grp[2], "vservo's primary group is vservo");
    assert!(uid != 0 && gid != 0, "{user:?} {grp:?}");
    assert_eq!(user[5], "/var/lib/vservo");
    assert_eq!(user[6], "/usr/sbin/nologin");
    for (path, owner, mode) in [
        ("etc/vservo", (0, 0), 0o755),
        ("var/lib/vservo", (uid, gid), 0o750),
        ("var/lib/vservo/logs", (uid, gid), 0o750),
        ("tmp/iceoryx2", (uid, gid), 0o750),
    ] {
        let m = std::fs::metadata(r.join(path)).unwrap_or_else(|e| panic!("{path}: {e}"));
        assert!(m.is_dir(), "{path}");
        assert_eq!((m.uid(), m.gid()), owner, "{path}'s owner");
        assert_eq!(m.permissions().mode() & 0o7777, mode, "{path}'s mode");
    }
    // nothing happened on this machine
    assert_eq!(
        std::fs::read("/etc/passwd").unwrap_or_default(),
        host_passwd
    );
}

#[test]
fn the_install_steps_name_every_deploy_file() {
    let readme = std::fs::read_to_string(deploy("README.md")).unwrap();
    for f in [
        "sysusers.d/vservo.conf",
        "tmpfiles.d/vservo.conf",
        "systemd/vservo-daemon.service",
        "systemd/vservo-plant.service",
        "systemd-sysusers",
        "systemd-tmpfiles --create",
        "/etc/vservo/scenario.toml",
        "/var/lib/vservo/reference.json",
    ] {
        assert!(readme.contains(f), "deploy/README.md does not name {f}");
    }
}

/// Root, or skipped (saying why): the access tests make files of another uid, or run a process
/// as one, without creating a user (uid 65534 is `nobody`).
fn as_root(test: &str) -> bool {
    // SAFETY: geteuid cannot fail.
    if unsafe { libc::geteuid() } == 0 {
        return true;
    }
    eprintln!("{test}: skipped: needs root to chown a folder to uid 65534 or run as it");
    false
}

/// An iceoryx2 config whose root folder is `dir/iox2` (made with owner `uid`), and its path.
fn iceoryx2_root_owned_by(dir: &std::path::Path, uid: u32) -> (PathBuf, PathBuf) {
    let root = dir.join("iox2");
    std::fs::create_dir_all(&root).unwrap();
    std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o750)).unwrap();
    std::os::unix::fs::chown(&root, Some(uid), Some(uid)).unwrap();
    let cfg = dir.join("iceoryx2.toml");
    std::fs::write(
        &cfg,
        format!("[global]\nroot-path = \"{}/\"\n", root.display()),
    )
    .unwrap();
    (root, cfg)
}

/// `vservo-plant` on the iceoryx2 config `cfg`, optionally as uid `uid`: its exit code and stderr.
/// As another uid it runs from a link in `cfg`'s folder: the workspace may lie in a folder only
/// root can enter (a fresh clone in `mktemp -d`, mode 0700).
fn plant_start(cfg: &std::path::Path, uid: Option<u32>) -> (Option<i32>, String) {
    use std::os::unix::process::CommandExt;
    let mut exe = bin("vservo-plant");
    if uid.is_some() {
        let link = cfg.with_file_name("vservo-plant");
        if std::fs::hard_link(&exe, &link).is_err() {
            std::fs::copy(&exe, &link).unwrap();
        }
        exe = link;
    }
    let mut cmd = Command::new(&exe);
    cmd.args([
        "--clock",
        "lockstep",
        "--prefix",
        "access",
        "--iceoryx2-config",
    ])
    .arg(cfg);
    if let Some(u) = uid {
        cmd.uid(u).gid(u);
    }
    ipc_schema::supervise::die_with_parent(&mut cmd, libc::SIGKILL);
    let o = run(&mut cmd);
    (o.status.code(), stderr(&o))
}

#[test]
fn a_root_run_beside_the_units_is_refused_naming_the_service_user() {
    let test = "a_root_run_beside_the_units_is_refused_naming_the_service_user";
    if !as_root(test) {
        return;
    }
    // the units' folder, as tmpfiles.d makes it, owned by the service user
    let dir = tmpdir("access-root");
    let (root, cfg) = iceoryx2_root_owned_by(&dir, 65534);
    let (code, err) = plant_start(&cfg, None);
    assert_eq!(code, Some(1), "{err}");
    let nobody = ipc_schema::access::user_name(65534);
    for part in [
        format!(
            "{} belongs to user {nobody} (uid 65534, mode 750)",
            root.display()
        ),
        format!("runs as root, beside the vservo processes of user {nobody}"),
        format!("runuser -u {nobody} -- <command>"),
    ] {
        assert!(err.contains(&part), "no {part:?} in:\n{err}");
    }
    // nothing was created in it: the units' files stay theirs
    assert_eq!(std::fs::read_dir(&root).unwrap().count(), 0);
}

#[test]
fn a_process_of_another_user_is_refused_naming_the_owner_of_the_iceoryx2_files() {
    let test = "a_process_of_another_user_is_refused_naming_the_owner_of_the_iceoryx2_files";
    if !as_root(test) {
        return;
    }
    // root's folder (root ran vservo here first); the service user's process is refused clearly
    let dir = tmpdir("access-user");
    let (root, cfg) = iceoryx2_root_owned_by(&dir, 0);
    let (code, err) = plant_start(&cfg, Some(65534));
    assert_eq!(code, Some(1), "{err}");
    let nobody = ipc_schema::access::user_name(65534);
    for part in [
        format!("{} belongs to user root (uid 0, mode 750)", root.display()),
        format!("runs as user {nobody} (uid 65534)"),
        "could not open root's services".to_string(),
    ] {
        assert!(err.contains(&part), "no {part:?} in:\n{err}");
    }
}
