//! `vservo-daemon`: see `daemon::app` and `vservo-daemon --help`.
fn main() {
    std::process::exit(daemon::app::main());
}
