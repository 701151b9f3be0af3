//! How `IdealPlant` differs from sim-plant's `Plant`, measured: the same servo law and integrator
//! wherever the position error is small, and exactly three differences (the braking-curve cap on
//! large errors, where a hold ends, encoder quantisation). The camera differences (no noise,
//! latency, occlusion or obstacles) are by construction and stated on the type.

use harness::{closed_loop, IdealPlant, LoopOptions, Observer, PlantModel};
use model::{Scenario, Vec5};
use sim_plant::{Command as PlantCommand, Plant, PlantParams};

fn scenario() -> Scenario {
    let mut sc = Scenario::resolve("thesis-visibility").unwrap();
    harness::goal_on_start_branch(&mut sc);
    sc
}

/// sim-plant's plant for `sc` without encoder quantisation.
fn plant(sc: &Scenario) -> Plant {
    let mut p = PlantParams::from_scenario(sc);
    p.encoder_counts_per_rev = 0.0;
    Plant::new(p).unwrap()
}

fn track(q: [f64; 5], qdot: [f64; 5]) -> control::Command {
    control::Command {
        mode: control::CmdMode::Track,
        q,
        qdot,
    }
}

fn apply(p: &mut Plant, c: &control::Command) -> Vec5 {
    let cmd = match c.mode {
        control::CmdMode::Track => PlantCommand::Track {
            q: Vec5::from(c.q),
            qdot: Vec5::from(c.qdot),
        },
        control::CmdMode::Hold => PlantCommand::Hold,
    };
    p.step(Some(&cmd), 1e-3).q_true
}

/// The commands of a closed-loop run on the ideal plant.
struct Commands(Vec<control::Command>);
impl Observer for Commands {
    fn step(&mut self, s: &runlog::Step, _q: &Vec5) {
        self.0.push(s.out.command);
    }
}

#[test]
fn the_ideal_plant_follows_a_tracking_run_as_the_plant_does() {
    let sc = scenario();
    let r = harness::joint_line_reference(&sc, 0.0).unwrap();
    let ctrl = control::Controller::new(
        control::ControllerConfig::from_scenario(&sc),
        sc.robot.clone(),
        control::RunReference::from_file(&r, 0).unwrap(),
    );
    let mut ideal = IdealPlant::new(&sc);
    let mut cmds = Commands(Vec::new());
    let opts = LoopOptions {
        max_cycles: 9000,
        settle_s: Some(0.2),
    };
    closed_loop(ctrl, &mut ideal, opts, &mut cmds);
    assert!(cmds.0.len() > 8000, "{} cycles", cmds.0.len());
    // replay the same commands into both plants
    let mut a = IdealPlant::new(&sc);
    let mut b = plant(&sc);
    let mut worst: f64 = 0.0;
    for c in &cmds.0 {
        a.apply(c);
        let qb = apply(&mut b, c);
        worst = worst.max((a.q_true() - qb).amax());
    }
    // the same second-order servo and semi-implicit Euler at 0.1 ms: equal to rounding
    assert!(worst < 1e-9, "largest joint difference {worst:e} rad");
}

#[test]
fn a_large_step_differs_by_the_plants_braking_curve() {
    let sc = scenario();
    let q0 = sc.q_init;
    let mut goal = [q0[0], q0[1], q0[2], q0[3], q0[4]];
    goal[0] += 0.3; // 0.3 rad on the waist: far above the 3.5 mrad where the curve caps
    let mut a = IdealPlant::new(&sc);
    let mut b = plant(&sc);
    let c = track(goal, [0.0; 5]);
    let (mut over_a, mut over_b): (f64, f64) = (0.0, 0.0);
    for _ in 0..2000 {
        a.apply(&c);
        let qb = apply(&mut b, &c);
        over_a = over_a.max(a.q_true()[0] - goal[0]);
        over_b = over_b.max(qb[0] - goal[0]);
    }
    // the ideal plant is a saturated PD: it overshoots the step by far more than the plant, whose
    // braking curve lands within about 0.1 % of it
    assert!(over_b < 0.3 * 2e-3, "plant overshoot {over_b} rad");
    assert!(
        over_a > 10.0 * over_b.max(1e-6),
        "ideal {over_a}, plant {over_b}"
    );
}

#[test]
fn a_hold_ends_where_the_plant_brakes_but_where_the_ideal_plant_was() {
    let sc = scenario();
    let q0 = sc.q_init;
    let v = 1.0; // rad/s on the waist
    let mut a = IdealPlant::new(&sc);
    let mut b = plant(&sc);
    let mut q = [q0[0], q0[1], q0[2], q0[3], q0[4]];
    // ramp to v, then cruise, then hold
    for k in 0..400 {
        let vk = v * (f64::from(k) / 200.0).min(1.0);
        q[0] += vk * 1e-3;
        let mut qd = [0.0; 5];
        qd[0] = vk;
        let c = track(q, qd);
        a.apply(&c);
        apply(&mut b, &c);
    }
    let at_hold_a = a.q_true()[0];
    let hold = control::Command {
        mode: control::CmdMode::Hold,
        q: [0.0; 5],
        qdot: [0.0; 5],
    };
    let mut qb = Vec5::zeros();
    for _ in 0..3000 {
        a.apply(&hold);
        qb = apply(&mut b, &hold);
    }
    // the plant stops at its braking point q + v |v| / (2 * 0.8 a_max)
    let amax = sc.robot.max_acceleration[0];
    let brake = v * v / (2.0 * 0.8 * amax);
    assert!(
        (qb[0] - (at_hold_a + brake)).abs() < 0.01,
        "plant held at {}",
        qb[0]
    );
    // the ideal plant returns to where the hold began
    assert!(
        (a.q_true()[0] - at_hold_a).abs() < 1e-3,
        "ideal held at {}",
        a.q_true()[0]
    );
}
