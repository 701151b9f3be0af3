//! `cargo bench -p sim-plant [-- SECTION...]`: the plant's figures.
//!
//! Sections (all by default): `step` (Plant::step compute time), `lockstep` (cycles/s and
//! one-way latency across two processes, event wake-up and spinning), `realtime` (one-way
//! latency plant -> subscriber with the plant on its own 1 kHz loop; 100 000 samples take 100 s,
//! `VSERVO_BENCH_RT_SAMPLES` changes the count).

use ipc_schema::clock::monotonic_ns;
use ipc_schema::lockstep::Commander;
use ipc_schema::{service, Ipc, JointState, Prefix};
use model::{Scenario, Vec5};
use sim_plant::wire::answer;
use sim_plant::{Command, Plant, PlantParams};
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

fn pct(v: &mut [u64], p: f64) -> u64 {
    v.sort_unstable();
    let i = ((v.len() as f64 - 1.0) * p).round() as usize;
    v[i]
}

fn summary(name: &str, mut v: Vec<u64>) {
    let n = v.len();
    let mean = v.iter().sum::<u64>() as f64 / n as f64;
    let p50 = pct(&mut v, 0.50);
    let p99 = pct(&mut v, 0.99);
    let p999 = pct(&mut v, 0.999);
    let max = *v.last().unwrap();
    println!(
        "{name:<46} n={n:<7} mean {:>8.2} us  p50 {:>8.2} us  p99 {:>8.2} us  p99.9 {:>8.2} us  max {:>9.2} us",
        mean / 1e3,
        p50 as f64 / 1e3,
        p99 as f64 / 1e3,
        p999 as f64 / 1e3,
        max as f64 / 1e3
    );
}

fn wiggle(q0: &Vec5, k: u64) -> Command {
    let t = k as f64 * 1e-3;
    let mut q = *q0;
    let mut qd = Vec5::zeros();
    q[0] += 0.05 * (2.0 * t).sin();
    qd[0] = 0.1 * (2.0 * t).cos();
    q[4] += 0.1 * (2.0 * t).sin();
    qd[4] = 0.2 * (2.0 * t).cos();
    Command::Track { q, qdot: qd }
}

fn bench_step() {
    for (name, rate, lat, noise) in [
        ("thesis-visibility", 1000.0, 0, 0.0),
        ("thesis-visibility", 1000.0, 0, 0.5),
        ("thesis-occlusion", 1000.0, 0, 0.5),
        ("thesis-occlusion", 15.0, 1, 0.5),
    ] {
        let sc = Scenario::resolve(name).unwrap();
        let mut p = PlantParams::from_scenario(&sc);
        p.camera_rate_hz = rate;
        p.camera_latency_frames = lat;
        p.camera_noise_px = noise;
        let mut plant = Plant::new(p).unwrap();
        let n = 100_000;
        let mut v = Vec::with_capacity(n);
        for k in 0..n as u64 {
            let c = wiggle(&sc.q_init, k + 1);
            let t0 = Instant::now();
            let o = plant.step(Some(&c), 1e-3);
            v.push(t0.elapsed().as_nanos() as u64);
            std::hint::black_box(o);
        }
        summary(&format!("Plant::step {name} {rate} Hz noise {noise}"), v);
    }
}

struct Proc(Child);
impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn spawn(prefix: &Prefix, args: &[&str]) -> Proc {
    Proc(
        std::process::Command::new(env!("CARGO_BIN_EXE_vservo-plant"))
            .arg("--prefix")
            .arg(prefix.as_str())
            .args(args)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .spawn()
            .expect("spawn vservo-plant"),
    )
}

fn bench_lockstep(spin_us: u64) {
    let sc = Scenario::resolve("thesis-visibility").unwrap();
    let p = Prefix::unique("bench-lockstep");
    let spin = spin_us.to_string();
    let _plant = spawn(&p, &["--clock", "lockstep", "--lockstep-spin-us", &spin]);
    let mut c = Commander::connect(&p, "bench").unwrap();
    c.set_spin(Duration::from_micros(spin_us));
    let n = 100_000u64;
    let mut lat = Vec::with_capacity(n as usize);
    let mut start = Instant::now();
    for k in 0..=n {
        let t = c
            .wait_tick(Duration::from_secs(10))
            .unwrap()
            .expect("plant tick");
        if k == 0 {
            start = Instant::now();
        } else {
            lat.push(t.received_ns.saturating_sub(t.state.header.sent_ns));
        }
        if k < n {
            answer(&mut c, k, Some(&wiggle(&sc.q_init, k + 1))).unwrap();
        }
    }
    let secs = start.elapsed().as_secs_f64();
    println!(
        "lockstep, spin {spin_us:>3} us: {n} cycles in {secs:.2} s = {:.0} cycles/s ({:.1} us per round trip)",
        n as f64 / secs,
        secs / n as f64 * 1e6
    );
    summary(
        &format!("one-way plant->sub, lockstep, spin {spin_us} us"),
        lat,
    );
}

fn bench_realtime() {
    let n: usize = std::env::var("VSERVO_BENCH_RT_SAMPLES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(100_000);
    let p = Prefix::unique("bench-rt");
    let ipc = Ipc::builder(&p, "bench")
        .cleanup_stale(false)
        .create()
        .unwrap();
    let js = ipc.subscriber::<JointState>().unwrap();
    let ev = ipc.listener(service::PLANT_TICK).unwrap();
    let max = (n + 2000).to_string();
    let _plant = spawn(&p, &["--clock", "realtime", "--max-ticks", &max]);
    let mut lat = Vec::with_capacity(n);
    let mut seqs = Vec::with_capacity(n);
    let start = Instant::now();
    while lat.len() < n && start.elapsed() < Duration::from_secs(n as u64 / 500 + 30) {
        let _ = ev.timed_wait(|_| {}, Duration::from_millis(100));
        while let Some(s) = js.receive().unwrap() {
            let now = monotonic_ns();
            lat.push(now.saturating_sub(s.header.sent_ns));
            seqs.push(s.header.tick);
        }
    }
    let skipped: u64 = seqs
        .windows(2)
        .map(|w| w[1].saturating_sub(w[0]).saturating_sub(1))
        .sum();
    println!(
        "realtime: {} samples, {} plant ticks skipped between published samples (late plant loop)",
        lat.len(),
        skipped
    );
    summary("one-way plant->sub, realtime, event wake-up", lat);
}

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with('-'))
        .collect();
    let want = |s: &str| args.is_empty() || args.iter().any(|a| a == s);
    Ipc::init_logging();
    if want("step") {
        bench_step();
    }
    if want("lockstep") {
        bench_lockstep(0);
        bench_lockstep(50);
    }
    if want("realtime") {
        bench_realtime();
    }
}
