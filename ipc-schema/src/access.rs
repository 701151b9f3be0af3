//! Who may share iceoryx2's files: one user per machine's iceoryx2 root.
//!
//! iceoryx2 0.10 creates its root folder's `nodes/` and `services/` and every file in them, and
//! its `/dev/shm` segments, readable by their owner only (0600, folders 0750); only its
//! `dev_permissions` feature widens that, and then to world-writable, which vservo does not
//! build. So every process that shares vservo's services runs as one user: the units' `vservo`
//! user, or `runuser -u vservo -- <command>` for a tool beside them (deploy/README.md). Two
//! mistakes break that, and [`check`] refuses both before anything is created, naming the cause:
//! - a process of another user than the owner of the root folder, `nodes/` or `services/`: it
//!   could not open the owner's files (iceoryx2 would report a bare permission error);
//! - root beside them: root can open every file, but what it creates there is root's 0600, which
//!   the owner's processes cannot open; a root `vservo demo` before the units broke them.
//!
//! A root folder that does not exist yet, or is the process's own, passes.

use crate::IpcError;
use iceoryx2::config::Config;
use std::os::unix::fs::MetadataExt;
use std::path::PathBuf;

/// The folders of `cfg` whose owner must be this process's effective user: the root folder
/// (first), `nodes/` and `services/`.
fn folders(cfg: &Config) -> Vec<PathBuf> {
    [
        cfg.global.root_path().to_string(),
        cfg.global.node_dir().to_string(),
        cfg.global.service_dir().to_string(),
    ]
    .into_iter()
    .map(|p| PathBuf::from(trimmed(&p)))
    .collect()
}

/// `p` without the trailing `/` iceoryx2's folder paths carry (`/` stays).
fn trimmed(p: &str) -> &str {
    match p.trim_end_matches('/') {
        "" => "/",
        t => t,
    }
}

/// The user name of `uid` from the password database, or `uid N`.
pub fn user_name(uid: u32) -> String {
    let mut buf = vec![0 as libc::c_char; 4096];
    let mut pw: libc::passwd = unsafe { std::mem::zeroed() };
    let mut out: *mut libc::passwd = std::ptr::null_mut();
    // SAFETY: getpwuid_r writes at most buf.len() bytes into buf and the record into pw.
    let rc = unsafe { libc::getpwuid_r(uid, &mut pw, buf.as_mut_ptr(), buf.len(), &mut out) };
    if rc != 0 || out.is_null() {
        return format!("uid {uid}");
    }
    // SAFETY: on success pw_name points to a NUL-terminated string inside buf.
    unsafe { std::ffi::CStr::from_ptr(pw.pw_name) }
        .to_string_lossy()
        .into_owned()
}

/// Refuses a process whose effective user does not own iceoryx2's folders of `cfg` (module docs).
pub fn check(cfg: &Config) -> Result<(), IpcError> {
    // SAFETY: geteuid cannot fail.
    let me = unsafe { libc::geteuid() };
    check_as(cfg, me)
}

pub(crate) fn check_as(cfg: &Config, me: u32) -> Result<(), IpcError> {
    let dirs = folders(cfg);
    let root = &dirs[0];
    for dir in &dirs {
        let Ok(m) = std::fs::metadata(dir) else {
            continue;
        };
        if m.uid() != me {
            return Err(IpcError::Access {
                path: dir.display().to_string(),
                owner: user_name(m.uid()),
                owner_uid: m.uid(),
                mode: m.mode() & 0o7777,
                me: user_name(me),
                me_uid: me,
                root: root.display().to_string(),
            });
        }
    }
    Ok(())
}

/// The text of [`IpcError::Access`].
pub(crate) fn message(
    path: &str,
    owner: &str,
    owner_uid: u32,
    mode: u32,
    me: &str,
    me_uid: u32,
    root: &str,
) -> String {
    let why = if me_uid == 0 {
        format!(
            "this process runs as root, beside the vservo processes of user {owner}: what root \
             creates there (nodes, services, /dev/shm segments) is root's with mode 0600, which \
             {owner}'s processes cannot open, so it would break them"
        )
    } else {
        format!(
            "this process runs as user {me} (uid {me_uid}), and iceoryx2 0.10 makes its files \
             readable by their owner only, so it could not open {owner}'s services"
        )
    };
    let fix = if owner_uid == 0 {
        format!(
            "run this one as root too, or, with none of root's iceoryx2 processes running, \
             remove {root} (the next process makes it afresh as its own)"
        )
    } else {
        format!(
            "run this one as {owner} (as root: `runuser -u {owner} -- <command>`), or, with none \
             of {owner}'s iceoryx2 processes running, remove {root} to start afresh"
        )
    };
    format!(
        "{path} belongs to user {owner} (uid {owner_uid}, mode {mode:o}): {why}. Every process \
         sharing vservo's services runs as one user: {fix} (deploy/README.md, \"Access\")"
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use iceoryx2::prelude::*;

    fn config_at(root: &std::path::Path) -> Config {
        let mut cfg = Config::default();
        let p = format!("{}/", root.display());
        cfg.global.set_root_path(&Path::new(p.as_bytes()).unwrap());
        cfg
    }

    #[test]
    fn a_missing_or_own_root_folder_passes_and_another_users_is_refused_naming_both_users() {
        let dir = std::env::temp_dir().join(format!("vservo-access-{}", std::process::id()));
        let cfg = config_at(&dir.join("iox2"));
        // SAFETY: geteuid cannot fail.
        let me = unsafe { libc::geteuid() };
        assert!(check_as(&cfg, me).is_ok(), "a missing root folder");
        std::fs::create_dir_all(dir.join("iox2/nodes")).unwrap();
        assert!(check_as(&cfg, me).is_ok(), "our own root folder");
        // the folders are ours; a process of another uid is refused, naming the folder's owner
        let other = if me == 0 { 65534 } else { 0 };
        let e = check_as(&cfg, other).unwrap_err().to_string();
        assert!(
            e.contains(&format!("belongs to user {}", user_name(me))),
            "{e}"
        );
        assert!(
            e.contains("Every process sharing vservo's services runs as one user: run this one as"),
            "{e}"
        );
        if other == 0 {
            assert!(e.contains("runs as root, beside"), "{e}");
        } else {
            assert!(
                e.contains(&format!("runs as user {}", user_name(other))),
                "{e}"
            );
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
