//! `vservo-daemon`: the process (iceoryx2 wiring, the realtime and lockstep loops, the control
//! service, signals, sd_notify and the log) in [`app`], over the `daemon` library's steps. See
//! `vservo-daemon --help`.

mod app;

fn main() {
    std::process::exit(app::main());
}
