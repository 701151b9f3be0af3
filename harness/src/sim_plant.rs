//! sim-plant's `Plant` as a [`PlantModel`], through the same wire messages the processes
//! exchange (`sim_plant::wire` out, `daemon::wire::Latch` in), 1 ms per tick in lockstep. Used by
//! the tests and examples, `vservo eval` and the workspace tests.

use crate::plant::PlantModel;
use control::{CmdMode, Command, Inputs};
use ipc_schema::{ClockMode, PlantCounters};
use model::{Scenario, Vec5};
use sim_plant::wire::{camera_features, joint_state, plant_status, Stamp};
use sim_plant::{FaultSpec, Outputs, ParamsError, Plant, PlantParams};

/// The plant in lockstep, 1 ms per tick.
pub struct SimPlant {
    pub plant: Plant,
    pub out: Outputs,
    seq: u64,
    seed: u64,
    latch: daemon::wire::Latch,
}

impl SimPlant {
    /// The scenario's plant with the given faults; an error for parameters the plant refuses.
    pub fn try_new(sc: &Scenario, faults: Vec<FaultSpec>) -> Result<SimPlant, ParamsError> {
        let mut p = PlantParams::from_scenario(sc);
        p.faults = faults;
        let plant = Plant::new(p)?;
        let out = plant.outputs();
        Ok(SimPlant {
            plant,
            out,
            seq: 0,
            seed: sc.plant.seed,
            latch: daemon::wire::Latch::default(),
        })
    }

    /// [`SimPlant::try_new`] for tests; panics on parameters the plant refuses.
    pub fn new(sc: &Scenario, faults: Vec<FaultSpec>) -> SimPlant {
        SimPlant::try_new(sc, faults).expect("plant parameters")
    }
}

impl PlantModel for SimPlant {
    fn observe(&mut self) -> Inputs {
        let st = Stamp {
            seq: self.seq,
            epoch_ns: 0,
        };
        let js = joint_state(&self.out, st);
        let f = camera_features(&self.out, st);
        let s = plant_status(
            &self.out,
            st,
            ClockMode::Lockstep,
            self.seed,
            &PlantCounters::default(),
        );
        let now = js.header.time_ns;
        self.latch.update(now, Some(&js), f.as_ref(), Some(&s));
        self.latch.inputs(now, 0)
    }

    fn apply(&mut self, cmd: &Command) {
        let c = match cmd.mode {
            CmdMode::Track => sim_plant::Command::Track {
                q: Vec5::from(cmd.q),
                qdot: Vec5::from(cmd.qdot),
            },
            CmdMode::Hold => sim_plant::Command::Hold,
        };
        self.out = self.plant.step(Some(&c), 1e-3);
        self.seq += 1;
    }

    fn q_true(&self) -> Vec5 {
        self.out.q_true
    }
}
