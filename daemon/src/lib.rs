//! # daemon
//!
//! The steps of the `vservo-daemon` process: the timing and realtime setup ([`rt`]), the read and
//! write steps between the ipc-schema messages and the controller's types ([`wire`]), and the
//! conversions of the reference's two travelling forms ([`reference`]), and the hang monitor
//! ([`monitor`]). The process itself (the
//! iceoryx2 wiring, the realtime and lockstep loops, the control service, signals, the log) is
//! the binary's `app` module, the one place of the crate that uses `anyhow`.
//!
//! Must not: hold control-law code (that is `control`) or log-format code (that is `runlog`);
//! link the plant simulator or the test harness.

pub mod monitor;
pub mod reference;
pub mod rt;
pub mod wire;
