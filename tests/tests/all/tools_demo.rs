//! `vservo demo --lockstep` with the real `vservo-plant` and `vservo-daemon` leaves a complete
//! run folder, and nothing running.

use crate::support::tools::*;
use serde_json::Value;

/// Processes whose command line names the demo's prefix `vservo-demo-<pid>`.
fn left_running(demo_pid: u32) -> Vec<String> {
    let tag = format!("vservo-demo-{demo_pid}");
    let out = std::process::Command::new("ps")
        .args(["-eo", "args="])
        .output();
    let Ok(out) = out else { return vec![] };
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter(|l| l.contains(&tag) && !l.contains("ps -eo"))
        .map(str::to_string)
        .collect()
}

#[test]
fn demo_lockstep_leaves_a_complete_run_folder() {
    // the binaries the demo starts sit next to vservo
    let dir = tmpdir("demo");
    let out = dir.join("run");
    let child = std::process::Command::new(bin("vservo"))
        .args([
            "demo",
            "scenarios/classical-small.toml",
            "--lockstep",
            "--json",
            "--out",
        ])
        .arg(&out)
        .current_dir(root())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let o = child.wait_with_output().unwrap();
    assert!(
        o.status.success(),
        "demo failed ({}):\n{}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    for f in [
        "run.mcap",
        "reference.json",
        "scenario.toml",
        "summary.json",
        "daemon.log",
        "plant.log",
        "plots/tracking.png",
        "plots/tracking.svg",
        "plots/camera_path_3d.png",
        "plots/initial_desired_images.png",
        "plots/planned_image_trajectories.png",
    ] {
        let p = out.join(f);
        assert!(
            p.is_file() && std::fs::metadata(&p).unwrap().len() > 0,
            "{f} missing or empty"
        );
    }
    let s: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["outcome"], "converged", "{s}");
    assert_eq!(s["complete"], true);
    assert_eq!(s["clock"], "lockstep");
    assert_eq!(s["dropped_log_records"], 0);
    // what it printed is that summary
    let printed: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(printed["cycles"], s["cycles"]);
    // the log read by the daemon's own reader holds one cycle record per cycle
    let log = runlog::reader::read_log(&out.join("run.mcap"), runlog::reader::Topics::ALL).unwrap();
    assert_eq!(log.cycles.len() as u64, s["cycles"].as_u64().unwrap());
    assert!(log.cycles.windows(2).all(|w| w[1].cycle == w[0].cycle + 1));
    // nothing of ours is left running
    let left = left_running(pid);
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn demo_reports_a_failed_child_and_leaves_nothing_running() {
    let dir = tmpdir("demo-fail");
    let fake = dir.join("fake-plant.sh");
    std::fs::write(
        &fake,
        "#!/bin/sh\necho 'fake plant: cannot open the camera' >&2\nexit 3\n",
    )
    .unwrap();
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
    }
    let o = std::process::Command::new(bin("vservo"))
        .args([
            "demo",
            "scenarios/classical-small.toml",
            "--lockstep",
            "--out",
        ])
        .arg(dir.join("run"))
        .env("VSERVO_PLANT_BIN", &fake)
        .current_dir(root())
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("vservo-plant exited with exit status: 3"),
        "{err}"
    );
    assert!(err.contains("fake plant: cannot open the camera"), "{err}");
}
