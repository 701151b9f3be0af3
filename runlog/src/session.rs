//! The one per-cycle step of a run: `update` of the controller, then what the cycle leaves for
//! the log and the caller (the record, the events, the camera pose, whether the run is over).
//!
//! ```text
//! read (the caller's: ports or an in-process plant) → Run::step(inputs) → write (the caller's)
//! ```
//!
//! The daemon's realtime and lockstep loops and the in-process loop of the tests and
//! `vservo eval` (the `harness` crate) all call [`Run::step`], so they emit the same records and
//! events, and end a run on the same cycle. It does no I/O and reads no clock: the caller hands
//! the realtime [`Timing`] in, measured after `update`.

use crate::record::{CycleRecord, EventKind, EventRecord, PoseInFrame, Timing, POSE_EVERY};
use control::{Controller, Fault, Inputs, Mode, Outputs};
use model::text::name;

/// Why a run ended, the first half of the `end` event's detail.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EndReason {
    /// Converged, and stayed so for the settle time.
    Converged,
    /// A fault that does not clear by itself held for the settle time.
    Fault,
    /// Stopped by request.
    Stop,
    /// The process exited (signal, time limit).
    Exit,
}

/// What one cycle produced.
#[derive(Debug, Clone)]
pub struct Step {
    /// The controller's outputs (the command to write).
    pub out: Outputs,
    /// The cycle's record.
    pub record: CycleRecord,
    /// The events of this cycle, in order (at most two).
    pub events: Vec<EventRecord>,
    /// The camera pose from the measured joints, every [`POSE_EVERY`] cycles: `(t_ns, pose)`
    /// on the run clock (the log writer and the live view stamp the pose with the log time).
    pub pose: Option<(u64, PoseInFrame)>,
    /// The run is over ([`Run::settle_cycles`] converged, or in a lasting fault).
    pub ended: Option<EndReason>,
}

/// A run in progress: the controller, its state, and the bookkeeping of the log.
#[derive(Debug, Clone)]
pub struct Run {
    pub ctrl: Controller,
    pub st: control::State,
    /// Cycles stepped (the next record's number).
    pub cycle: u64,
    /// A run ends after this many cycles converged or in a lasting fault.
    pub settle_cycles: u64,
    last_mode: Mode,
    last_fault: Option<Fault>,
    ending_for: u64,
}

impl Run {
    /// A run from the measured joints `q_meas`, ending after `settle_s` converged or in a lasting
    /// fault; returns it with its `start` event.
    pub fn start(ctrl: Controller, q_meas: [f64; 5], settle_s: f64) -> (Run, EventRecord) {
        let st = ctrl.start(q_meas);
        let reference_id = ctrl.reference.id;
        let settle_cycles = ((settle_s * ctrl.cfg.control.rate_hz).ceil() as u64).max(1);
        let run = Run {
            last_mode: st.mode,
            last_fault: None,
            ending_for: 0,
            cycle: 0,
            settle_cycles,
            ctrl,
            st,
        };
        let ev = run.event(EventKind::Start, format!("reference {reference_id:#018x}"));
        (run, ev)
    }

    fn event(&self, event: EventKind, detail: String) -> EventRecord {
        EventRecord {
            t_s: self.st.t_run_s,
            cycle: self.cycle,
            event,
            detail,
        }
    }

    /// One cycle: `update`, then the record, the events, the pose and the end check.
    /// `timing` is called after `update` (the realtime loop measures its compute time there).
    pub fn step(&mut self, inp: &Inputs, timing: impl FnOnce() -> Option<Timing>) -> Step {
        let out = self.ctrl.update(inp, &mut self.st);
        let mut events = Vec::new();
        if out.fault_now || (out.mode == Mode::Fault && out.fault != self.last_fault) {
            // The guard's reason names the bodies and the clearance.
            let detail = match out.guard {
                Some(v) => v.to_string(),
                None => out.fault.map_or("?".into(), |f| name(&f)),
            };
            events.push(self.event(EventKind::Fault, detail));
        } else if self.last_mode == Mode::Fault && out.mode != Mode::Fault {
            events.push(self.event(EventKind::Recovered, name(&out.mode)));
        }
        if out.converged_now {
            let detail = format!("error {:.4} px", out.max_error_px);
            events.push(self.event(EventKind::Converged, detail));
        }
        self.last_mode = out.mode;
        self.last_fault = out.fault;
        let lasting_fault = out.mode == Mode::Fault
            && out
                .fault
                .is_some_and(|f| !f.recoverable() || !self.ctrl.cfg.control.recover);
        if out.mode == Mode::Converged || lasting_fault {
            self.ending_for += 1;
        } else {
            self.ending_for = 0;
        }
        let record = CycleRecord::new(self.cycle, inp, &out, &self.ctrl.robot, timing());
        let pose = self
            .cycle
            .is_multiple_of(POSE_EVERY)
            .then_some(record.q)
            .flatten()
            .map(|q| {
                let t_ns = (record.t_s * 1e9).round() as u64;
                let b_t_c = self.ctrl.robot.fk(&model::Vec5::from(q));
                (t_ns, PoseInFrame::from_isometry(t_ns, &b_t_c))
            });
        self.cycle += 1;
        let ended =
            (self.ending_for > self.settle_cycles).then_some(if out.mode == Mode::Converged {
                EndReason::Converged
            } else {
                EndReason::Fault
            });
        Step {
            out,
            record,
            events,
            pose,
            ended,
        }
    }

    /// The outcome word of the run as it stands: `converged`, the fault, or the mode.
    pub fn outcome(&self) -> String {
        match (self.st.mode, self.st.fault) {
            (Mode::Converged, _) => name(&Mode::Converged),
            (Mode::Fault, Some(f)) => name(&f),
            (m, _) => name(&m),
        }
    }

    /// The `end` event of the run.
    pub fn end_event(&self, why: EndReason) -> EventRecord {
        let detail = format!("{}; outcome {}", name(&why), self.outcome());
        self.event(EventKind::End, detail)
    }
}
