//! References with extreme but finite values (issue: hardening). Seven such references hung the
//! daemon's loop inside an uncapped SVD (`Controller::new` or `update`), and two panicked at load
//! ("Singular value was NaN"). Each must now be refused at load, or run to a fault, and return.

use control::{Controller, ControllerConfig};
use harness::{joint_line_reference, PlantModel, SimPlant};
use model::Scenario;
use std::sync::mpsc;
use std::time::Duration;

/// Loads `r` and runs 200 cycles against the plant; `Ok(final mode)` or the load error.
/// The reference's ranges (`model::reference`) refuse pixels, depth ratios and d* far outside
/// what a camera produces.
/// `wire`: through the control service's form (`to_wire`, then `from_wire`, as the daemon loads
/// a published reference), else as the file (`--reference`, SIGHUP).
fn load_and_run(sc: &Scenario, r: model::Reference, wire: bool) -> Result<String, String> {
    let rr = if wire {
        let w = daemon::reference::to_wire(&r).map_err(|e| e.to_string())?;
        daemon::reference::from_wire(&w).map_err(|e| e.to_string())?
    } else {
        daemon::reference::from_model(&r).map_err(|e| e.to_string())?
    };
    let ctrl = Controller::new(ControllerConfig::from_scenario(sc), sc.robot.clone(), rr);
    let mut plant = SimPlant::new(sc, vec![]);
    let mut inp = plant.observe();
    let mut st = ctrl.start(inp.joints.expect("joints").q);
    for _ in 0..200 {
        let out = ctrl.update(&inp, &mut st);
        assert!(
            out.command.qdot.iter().all(|v| v.is_finite()),
            "a non-finite command was sent"
        );
        plant.apply(&out.command);
        inp = plant.observe();
    }
    Ok(format!("{:?}", st.mode))
}

#[test]
fn extreme_reference_values_are_refused_or_fault_and_never_hang_or_panic() {
    let mut sc = Scenario::resolve("thesis-visibility").expect("scenario");
    harness::goal_on_start_branch(&mut sc);
    let good = joint_line_reference(&sc, 0.0).expect("reference");
    type Mutation = (&'static str, fn(&mut model::Reference));
    let cases: [Mutation; 8] = [
        ("d_star_m 1e-308", |r| r.d_star_m = 1e-308),
        ("d_star_m 1e308", |r| r.d_star_m = 1e308),
        ("fx 1e308", |r| r.estimated_intrinsics[0] = 1e308),
        ("cx -1e308", |r| r.estimated_intrinsics[2] = -1e308),
        ("s_desired 1e300", |r| r.s_desired_px[0] = [1e300, 1e300]),
        ("rho_desired 1e-300", |r| r.rho_desired[0] = 1e-300),
        ("rho_desired 1e308", |r| r.rho_desired[1] = 1e308),
        ("spline coefficients 1e300", |r| {
            for s in &mut r.segments {
                s.a.iter_mut().for_each(|a| *a = 1e300);
            }
        }),
    ];
    for ((name, mutate), wire) in cases.iter().flat_map(|c| [(c, false), (c, true)]) {
        let mut r = good.clone();
        mutate(&mut r);
        let name = format!("{name} ({})", if wire { "wire" } else { "file" });
        let (tx, rx) = mpsc::channel();
        let sc2 = sc.clone();
        std::thread::spawn(move || {
            let res = std::panic::catch_unwind(|| load_and_run(&sc2, r, wire));
            let _ = tx.send(res.map_err(|_| "panicked".to_string()));
            // Ok(Ok(mode)) ran, Ok(Err(e)) was refused at load, Err(_) panicked
        });
        match rx.recv_timeout(Duration::from_secs(60)) {
            // refused at load, or run to a fault
            Ok(Ok(Err(refused))) => eprintln!("{name}: refused: {refused}"),
            Ok(Ok(Ok(mode))) => assert_eq!(mode, "Fault", "{name}: ran on"),
            Ok(Err(p)) => panic!("{name}: {p}"),
            Err(_) => panic!("{name}: no answer in 60 s (a hang)"),
        }
    }
}
