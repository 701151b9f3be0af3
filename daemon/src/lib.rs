//! # daemon
//!
//! The `vservo-daemon` process as a library: the iceoryx2 wiring and the realtime and lockstep
//! loops ([`app`]), the timing and realtime setup ([`rt`]), the read and write steps between the
//! ipc-schema messages and the controller's types ([`wire`]), and the conversions of the
//! reference's two travelling forms ([`reference`]).
//!
//! Must not: hold control-law code (that is `control`) or log-format code (that is `runlog`);
//! link the plant simulator or the test harness.

pub mod app;
pub mod reference;
pub mod rt;
pub mod wire;
