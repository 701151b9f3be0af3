//! Between the ipc-schema messages and the controller's types: the daemon's read and write steps.
//! The in-process closed-loop tests go through the same functions, so their records equal the
//! daemon's bit for bit.

use control::{
    CmdMode, Command, Fault, FeatState, FeatureFrame, Inputs, JointInput, Mode, Outputs,
    PlantInput, State, MAX_FEATURES,
};
use ipc_schema::{
    plant_flags, CameraFeatures, CommandMode, ControllerState, ControllerStatus, FaultCode,
    FeatureState, Header, JointCommand, JointState, PlantState, PlantStatus,
};

// The controller's feature capacity is the wire's.
const _: () = assert!(MAX_FEATURES == ipc_schema::MAX_FEATURES);

/// The wire code of a fault.
pub fn fault_code(f: Fault) -> FaultCode {
    use FaultCode as C;
    match f {
        Fault::NanFeatures => C::NanFeatures,
        Fault::StaleFeatures => C::StaleFeatures,
        Fault::LostFeatures => C::LostFeatures,
        Fault::FeatureOutside => C::FeatureOutside,
        Fault::FeatureOccluded => C::FeatureOccluded,
        Fault::NanJointState => C::NanJointState,
        Fault::StaleJointState | Fault::NoJointState => C::StaleJointState,
        Fault::JointLimit | Fault::IkFailure | Fault::WouldPassJointLimit => C::JointLimit,
        Fault::Collision => C::Collision,
        Fault::WouldCollide => C::WouldCollide,
        Fault::Numerical => C::Numerical,
        Fault::Timeout | Fault::Internal => C::Internal,
    }
}

/// The wire state of a mode.
pub fn controller_state(m: Mode) -> ControllerState {
    use ControllerState as S;
    match m {
        Mode::Ready => S::Ready,
        Mode::Tracking => S::Tracking,
        Mode::Regulating => S::Regulating,
        Mode::Converged => S::Converged,
        Mode::Fault => S::Fault,
        Mode::Stopped => S::Stopped,
    }
}

/// Seconds of `ns` on the run clock relative to `epoch_ns` (0 in lockstep).
pub fn rel_s(ns: u64, epoch_ns: u64) -> f64 {
    (i128::from(ns) - i128::from(epoch_ns)) as f64 * 1e-9
}

/// The latest message of each kind, kept across ticks: a feature message that does not come
/// leaves the last frame in place (its age then shows staleness or loss), as with a slow camera.
#[derive(Debug, Clone, Copy, Default)]
pub struct Latch {
    pub joints: Option<JointState>,
    pub features: Option<CameraFeatures>,
    /// Run clock (ns) when the latest feature message arrived.
    pub features_received_ns: u64,
    pub status: Option<PlantStatus>,
}

impl Latch {
    /// Takes the messages of this cycle (`None`: none arrived); `now_ns` is the run clock.
    pub fn update(
        &mut self,
        now_ns: u64,
        js: Option<&JointState>,
        feat: Option<&CameraFeatures>,
        status: Option<&PlantStatus>,
    ) {
        if let Some(j) = js {
            self.joints = Some(*j);
        }
        if let Some(f) = feat {
            self.features = Some(*f);
            self.features_received_ns = now_ns;
        }
        if let Some(s) = status {
            self.status = Some(*s);
        }
    }

    /// The controller's inputs.
    pub fn inputs(&self, now_ns: u64, epoch_ns: u64) -> Inputs {
        let mut inp = inputs_from_wire(
            now_ns,
            epoch_ns,
            self.joints.as_ref(),
            self.features.as_ref(),
            self.status.as_ref(),
        );
        if let Some(f) = inp.features.as_mut() {
            f.received_s = rel_s(self.features_received_ns, epoch_ns);
        }
        inp
    }
}

/// The controller's inputs from the latest messages (feature `received_s` = now). `now_ns` is the run clock now (lockstep:
/// the joint state's `time_ns`); `epoch_ns` is subtracted from every time (0 in lockstep).
pub fn inputs_from_wire(
    now_ns: u64,
    epoch_ns: u64,
    js: Option<&JointState>,
    feat: Option<&CameraFeatures>,
    status: Option<&PlantStatus>,
) -> Inputs {
    let joints = js.map(|j| JointInput {
        time_s: rel_s(j.header.time_ns, epoch_ns),
        q: j.q,
        qdot: j.qdot,
    });
    let features = feat.map(|f| {
        let mut fr = FeatureFrame {
            frame: f.frame,
            capture_s: rel_s(f.capture_ns, epoch_ns),
            received_s: rel_s(now_ns, epoch_ns),
            n: (f.n as usize).min(MAX_FEATURES),
            ..FeatureFrame::default()
        };
        for (j, x) in f.valid().iter().enumerate().take(MAX_FEATURES) {
            fr.px[j] = [x.u, x.v];
            fr.state[j] = match x.state() {
                FeatureState::Visible => FeatState::Visible,
                FeatureState::Outside => FeatState::Outside,
                FeatureState::Occluded => FeatState::Occluded,
                FeatureState::Behind => FeatState::Behind,
                FeatureState::Invalid => FeatState::Missing,
            };
        }
        fr
    });
    let flags = js.map_or(0, |j| j.flags) | status.map_or(0, |s| s.flags);
    let collision = flags & plant_flags::COLLISION != 0
        || status.is_some_and(|s| s.state() == PlantState::CollisionStop);
    Inputs {
        now_s: rel_s(now_ns, epoch_ns),
        joints,
        features,
        plant: PlantInput {
            collision,
            at_stop: js.map_or(0, |j| j.at_stop),
            state: status.map_or(0, |s| s.state),
            flags,
            tick: js.map_or(0, |j| j.header.tick),
        },
    }
}

/// The command message of a cycle (`seq` the daemon's counter, `tick` the plant tick answered).
pub fn command_to_wire(seq: u64, tick: u64, time_ns: u64, c: &Command) -> JointCommand {
    JointCommand {
        header: Header::new(seq, tick, time_ns),
        mode: match c.mode {
            CmdMode::Track => CommandMode::Track.as_u32(),
            CmdMode::Hold => CommandMode::Hold.as_u32(),
        },
        reserved: 0,
        q: c.q,
        qdot: c.qdot,
    }
}

/// A hold command (between runs).
pub fn hold_to_wire(seq: u64, tick: u64, time_ns: u64) -> JointCommand {
    JointCommand {
        header: Header::new(seq, tick, time_ns),
        mode: CommandMode::Hold.as_u32(),
        ..JointCommand::default()
    }
}

/// Fills the controller part of a status message.
pub fn fill_status(
    s: &mut ControllerStatus,
    mode: Mode,
    st: Option<&State>,
    out: Option<&Outputs>,
) {
    s.state = controller_state(mode).as_u32();
    s.fault = st
        .and_then(|st| st.fault)
        .map_or(FaultCode::None, fault_code)
        .as_u32();
    if let Some(st) = st {
        s.faults = st.faults;
        s.stale_features = st.stale_features;
        s.lost_features = st.lost_features;
        s.nan_inputs = st.nan_inputs;
        s.t_ref_s = st.t_ref_s;
    }
    if let Some(o) = out {
        s.error_norm_px = o.error_norm_px;
    }
}
