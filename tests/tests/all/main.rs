//! The end-to-end tests of vservo, one test binary: each module tests one process or tool
//! through the real binaries (`.ci/run` builds them first; [`support::bin`] finds them).
//! Every test uses its own iceoryx2 prefix (`Prefix::unique`) and its own temporary directory,
//! so the tests run in parallel.

mod support;

mod client_kit;
mod daemon_hardening;
mod daemon_live;
mod daemon_lockstep;
mod daemon_process;
mod deploy;
mod foxglove_log;
mod fuzz_replay;
mod kin_cli;
mod planner_cli;
mod plant_e2e;
mod python_client;
mod supervision;
mod tools_bounds;
mod tools_demo;
mod tools_eval;
mod tools_inspect;
mod tools_plot;
mod tools_random;
mod tools_v2_log;
mod view_live;
