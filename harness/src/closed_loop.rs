//! The in-process closed loop: `plant.observe → Run::step → plant.apply`, one 1 ms tick per
//! cycle, through the daemon's own per-cycle step ([`runlog::Run::step`]), so it emits exactly
//! the daemon's records and events and ends a run on the same cycle as `vservo-daemon
//! --exit-after-run`. The tests, the examples and `vservo eval` all run this loop.

use crate::plant::PlantModel;
use control::{Command, Controller, FeatState, LawUsed, Mode, Outputs};
use model::Vec5;
use nalgebra::Point2;
use runlog::{CycleRecord, EndReason, EventRecord, Run, Step};

/// How long a loop runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopOptions {
    /// At most this many cycles.
    pub max_cycles: u64,
    /// End the run as `vservo-daemon --exit-after-run --settle-s S` does: after `S` seconds
    /// converged or in a fault that does not clear by itself. `None`: run `max_cycles`.
    pub settle_s: Option<f64>,
}

impl LoopOptions {
    /// A run of the scenario's length: it ends after `settle_s`, and at the latest one second
    /// after `[control] max_duration_s` (the controller times out at `max_duration_s`).
    pub fn for_run(cfg: &control::ControllerConfig, settle_s: f64) -> LoopOptions {
        let period = cfg.period_s();
        LoopOptions {
            max_cycles: ((cfg.control.max_duration_s + 1.0) / period).ceil() as u64,
            settle_s: Some(settle_s),
        }
    }
}

/// What the loop reports as it goes; every method has a default that does nothing.
pub trait Observer {
    /// An event of the run (`start`, `fault`, ..., `end`), in order.
    fn event(&mut self, _event: &EventRecord) {}
    /// One cycle, after its events. `q_true` is the plant's true configuration before the
    /// command is applied.
    fn step(&mut self, _step: &Step, _q_true: &Vec5) {}
}

/// An observer that keeps every record.
#[derive(Debug, Default)]
pub struct Records(pub Vec<CycleRecord>);

impl Observer for Records {
    fn step(&mut self, step: &Step, _q_true: &Vec5) {
        self.0.push(step.record.clone());
    }
}

/// How a closed-loop run ended.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSummary {
    /// Final mode.
    pub mode: Mode,
    /// Cycles run.
    pub cycles: u64,
    /// Largest tracking error while tracking (px).
    pub max_tracking_error_px: f64,
    /// Largest error overall (px).
    pub max_error_px: f64,
    /// Final error (px).
    pub final_error_px: f64,
    /// Smallest distance of a visible feature to the image border over the run (px).
    pub min_fov_margin_px: f64,
    /// Run time at convergence (s).
    pub converged_at_s: Option<f64>,
    /// Final true joints.
    pub q_final: Vec5,
    /// Why the run ended (`Exit` when `max_cycles` ran out).
    pub end: EndReason,
    /// Why the run did not start ([`Controller::check_start`]); no cycle ran.
    pub start_refused: Option<control::controller::StartRefusal>,
}

/// Runs `ctrl` against `plant` (see the module docs), reporting to `obs`.
pub fn closed_loop<P: PlantModel + ?Sized>(
    ctrl: Controller,
    plant: &mut P,
    opts: LoopOptions,
    obs: &mut dyn Observer,
) -> RunSummary {
    let mut inp = plant.observe();
    let q0 = inp.joints.map(|j| j.q).unwrap_or([0.0; 5]);
    // the daemon's start check, on the first observation
    let start_refused = ctrl.check_start(&inp).err();
    let (mut run, start) = Run::start(ctrl, q0, opts.settle_s.unwrap_or(f64::INFINITY));
    let mut sum = RunSummary {
        mode: run.st.mode,
        cycles: 0,
        max_tracking_error_px: 0.0,
        max_error_px: 0.0,
        final_error_px: f64::NAN,
        min_fov_margin_px: f64::INFINITY,
        converged_at_s: None,
        q_final: plant.q_true(),
        end: EndReason::Exit,
        start_refused,
    };
    if sum.start_refused.is_some() {
        return sum;
    }
    obs.event(&start);
    let mut last: Command = Outputs::default().command;
    let mut cycle = 0u64;
    for _tick in 0..opts.max_cycles {
        if cycle > 0 {
            if plant.controller_stalled() {
                plant.apply(&last); // a stalled daemon: no cycle, the plant keeps the command
                continue;
            }
            inp = plant.observe();
        }
        if let Some(f) = &inp.features {
            for j in 0..f.n {
                let m = if f.state[j] == FeatState::Visible {
                    run.ctrl.border_margin(&Point2::new(f.px[j][0], f.px[j][1]))
                } else {
                    -1.0
                };
                sum.min_fov_margin_px = sum.min_fov_margin_px.min(m);
            }
        }
        let step = run.step(&inp, || None);
        for e in &step.events {
            obs.event(e);
        }
        obs.step(&step, &plant.q_true());
        let out = &step.out;
        if out.max_error_px.is_finite() {
            sum.final_error_px = out.max_error_px;
            sum.max_error_px = sum.max_error_px.max(out.max_error_px);
            if out.law == LawUsed::Tracking {
                sum.max_tracking_error_px = sum.max_tracking_error_px.max(out.max_error_px);
            }
        }
        plant.apply(&out.command);
        last = out.command;
        cycle += 1;
        sum.cycles = cycle;
        sum.mode = run.st.mode;
        if let Some(why) = step.ended {
            sum.end = why;
            break;
        }
    }
    obs.event(&run.end_event(sum.end));
    sum.converged_at_s = run.st.converged_at_s;
    sum.q_final = plant.q_true();
    sum
}

/// [`closed_loop`] keeping every record: `settle_s` as in [`LoopOptions`].
pub fn run_closed_loop<P: PlantModel + ?Sized>(
    ctrl: &Controller,
    plant: &mut P,
    max_cycles: u64,
    settle_s: Option<f64>,
) -> (RunSummary, Vec<CycleRecord>) {
    let mut recs = Records::default();
    let opts = LoopOptions {
        max_cycles,
        settle_s,
    };
    let s = closed_loop(ctrl.clone(), plant, opts, &mut recs);
    (s, recs.0)
}
