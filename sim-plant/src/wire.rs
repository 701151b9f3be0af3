//! Between [`crate::Plant`]'s types and the ipc-schema messages.

use crate::plant::{contact_codes, Command, Outputs};
use ipc_schema::{
    CameraFeatures, ClockMode, CommandMode, Header, JointCommand, JointState, PlantCounters,
    PlantStatus, SCHEMA_VERSION,
};
use model::Vec5;

/// What a received [`JointCommand`] means for the plant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WireCommand {
    /// A command for [`crate::Plant::step`] (still to be validated there).
    Apply(Command),
    /// [`CommandMode::Tick`]: advance without a new command.
    Tick,
    /// Unknown mode or another schema version: rejected and counted.
    Invalid,
}

/// Decodes a command message.
pub fn command_from_wire(c: &JointCommand) -> WireCommand {
    if c.header.schema_version != SCHEMA_VERSION {
        return WireCommand::Invalid;
    }
    match c.mode() {
        CommandMode::Track => WireCommand::Apply(Command::Track {
            q: Vec5::from(c.q),
            qdot: Vec5::from(c.qdot),
        }),
        CommandMode::Hold => WireCommand::Apply(Command::Hold),
        CommandMode::Tick => WireCommand::Tick,
        CommandMode::Invalid => WireCommand::Invalid,
    }
}

/// Answers lockstep tick `tick` with `c` (`None` = a Tick command): the plant's [`Command`] on
/// the one commander of [`ipc_schema::lockstep`] (tests and benchmarks).
pub fn answer(
    commander: &mut ipc_schema::lockstep::Commander,
    tick: u64,
    c: Option<&Command>,
) -> Result<(), ipc_schema::IpcError> {
    let m = command_to_wire(commander.next_seq(), tick, tick * ipc_schema::TICK_NS, c);
    commander.send(m, true)
}

/// Encodes a command (for commanders and tests).
pub fn command_to_wire(seq: u64, tick: u64, time_ns: u64, c: Option<&Command>) -> JointCommand {
    let mut m = JointCommand {
        header: Header::new(seq, tick, time_ns),
        ..JointCommand::default()
    };
    match c {
        Some(Command::Track { q, qdot }) => {
            m.mode = CommandMode::Track.as_u32();
            m.q.copy_from_slice(q.as_slice());
            m.qdot.copy_from_slice(qdot.as_slice());
        }
        Some(Command::Hold) => m.mode = CommandMode::Hold.as_u32(),
        None => m.mode = CommandMode::Tick.as_u32(),
    }
    m
}

/// Sequence numbers and the clock base of the messages of one tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stamp {
    /// Message sequence number.
    pub seq: u64,
    /// Added to plant time to get the run clock (0 in lockstep, the start's CLOCK_MONOTONIC in
    /// realtime).
    pub epoch_ns: u64,
}

/// The joint-state message of `o`.
pub fn joint_state(o: &Outputs, st: Stamp) -> JointState {
    let mut m = JointState {
        header: Header::new(st.seq, o.tick, st.epoch_ns + o.time_ns),
        flags: o.flags,
        at_stop: o.at_stop,
        ..JointState::default()
    };
    m.q.copy_from_slice(o.q.as_slice());
    m.qdot.copy_from_slice(o.qdot.as_slice());
    m
}

/// The features message of `o` (`None` while features are dropped).
pub fn camera_features(o: &Outputs, st: Stamp) -> Option<CameraFeatures> {
    let f = o.frame.as_ref()?;
    Some(CameraFeatures {
        header: Header::new(st.seq, o.tick, st.epoch_ns + o.time_ns),
        frame: f.frame,
        capture_ns: st.epoch_ns + f.capture_ns,
        n: f.n as u32,
        reserved: 0,
        features: f.features,
    })
}

/// The status message of `o`; `transport` holds the process's counters (received, stale, gaps,
/// late ticks, retransmits), merged with the plant's.
pub fn plant_status(
    o: &Outputs,
    st: Stamp,
    clock: ClockMode,
    seed: u64,
    transport: &PlantCounters,
) -> PlantStatus {
    let (link, obstacle) = contact_codes(o.contact.as_ref());
    let mut c = o.counters;
    c.commands_received = transport.commands_received;
    c.stale_commands = transport.stale_commands;
    c.seq_gaps = transport.seq_gaps;
    c.late_ticks = transport.late_ticks;
    c.retransmits = transport.retransmits;
    PlantStatus {
        header: Header::new(st.seq, o.tick, st.epoch_ns + o.time_ns),
        state: o.state.as_u32(),
        fault: o.fault.as_u32(),
        clock: clock.as_u32(),
        flags: o.flags,
        active_faults: o.active_faults,
        contact_link: link,
        contact_obstacle: obstacle,
        reserved: 0,
        seed,
        counters: c,
    }
}

/// The messages of a tick as the lockstep plant process publishes them (`seq = tick`, epoch 0),
/// for in-process loops that must see exactly what the process would send. Differences: `sent_ns`
/// is 0, and the status's transport counters (commands received, stale, gaps, retransmits) are
/// 0 since no transport is involved.
pub fn lockstep_messages(
    o: &Outputs,
    seed: u64,
) -> (PlantStatus, Option<CameraFeatures>, JointState) {
    let st = Stamp {
        seq: o.tick,
        epoch_ns: 0,
    };
    (
        plant_status(o, st, ClockMode::Lockstep, seed, &PlantCounters::default()),
        camera_features(o, st),
        joint_state(o, st),
    )
}
