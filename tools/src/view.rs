//! `vservo view [--prefix P] [--host H] [--port N] [--rate-hz R]`: a running daemon's signals,
//! live, for Foxglove (`docs/foxglove.md`, "Connect live").
//!
//! It subscribes to the daemon's `daemon/cycle`, `daemon/event` and `daemon/run` on the prefix
//! and serves them with the Foxglove WebSocket protocol (the `foxglove` SDK crate's server) on
//! the log's channels: the topics, schemas and JSON of the MCAP file the daemon writes
//! (`runlog::record::CHANNELS`), the messages turned back into the log's records by
//! `runlog::live` and encoded by the records' own serialisers.
//!
//! - `/vservo/cycle` and `/vservo/camera_pose`: at most one message per `1 / --rate-hz` of run
//!   time each (on the run clock, so a lockstep run looks as a realtime one);
//! - `/vservo/event`: every event that arrives;
//! - `/vservo/scene`: when a run starts and again every second (wall time), stamped with the
//!   latest log time of the run, so a client that connects later sees it.
//!
//! The loop polls iceoryx2 every millisecond (absolute deadlines, never catching up back to
//! back), takes at most [`MAX_PER_POLL`] samples of each subscriber per poll, and counts what it
//! could not keep up with: samples lost (gaps in the daemon's sequence numbers), messages that do
//! not make a record, polls that overran their millisecond. It prints them when it stops
//! (SIGINT, SIGTERM). The daemon never waits for it: its publishers overwrite the oldest sample
//! of a subscriber that falls behind.

use anyhow::Context;
use foxglove::{ChannelBuilder, PartialMetadata, RawChannel, Schema, WebSocketServer};
use ipc_schema::conn::Sub;
use ipc_schema::msg::read_text;
use ipc_schema::{CycleMessage, EventMessage, Ipc, Prefix, RunMessage};
use runlog::live::{cycle_record, event_record, run_scene};
use runlog::record::{
    CHANNELS, MESSAGE_ENCODING, SCHEMA_ENCODING, TOPIC_CYCLE, TOPIC_EVENT, TOPIC_POSE, TOPIC_SCENE,
};
use std::io::Write;
use std::net::{IpAddr, SocketAddr};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The poll period of iceoryx2.
const POLL: Duration = Duration::from_millis(1);
/// The scene is re-sent this often (wall time).
const SCENE_EVERY: Duration = Duration::from_secs(1);
/// Samples taken from one subscriber in one poll (its queue holds 16: this bounds the work of a
/// poll, never the daemon).
pub const MAX_PER_POLL: usize = 64;
/// The largest `--rate-hz` (Hz).
const MAX_RATE_HZ: f64 = 10_000.0;

/// Arguments of `vservo view`.
#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    iceoryx2: crate::shared::flags::Iceoryx2Flags,
    /// The daemon's iceoryx2 prefix [env: VSERVO_PREFIX; default: vservo].
    #[arg(long, value_name = "P")]
    prefix: Option<String>,
    /// The address to listen on: an IP address. 127.0.0.1 serves this machine only; 0.0.0.0
    /// every interface (only on a trusted network: the protocol has no authentication).
    #[arg(long, value_name = "H", default_value = "127.0.0.1")]
    host: IpAddr,
    /// The TCP port, 0 to 65535 (0: any free port; the bound one is printed).
    #[arg(long, value_name = "N", default_value_t = 8765)]
    port: u16,
    /// At most this many /vservo/cycle and /vservo/camera_pose messages per second of run time
    /// (Hz, above 0 and at most 10000). Events are all passed.
    #[arg(long, value_name = "R", default_value_t = 100.0, value_parser = |v: &str| model::text::number_in(v, (1e-3, 10_000.0)))]
    rate_hz: f64,
}

/// At most one pass per slot of `1 / rate` s of run time.
struct Decimator {
    rate_hz: f64,
    last_slot: Option<i64>,
}

impl Decimator {
    fn new(rate_hz: f64) -> Decimator {
        Decimator {
            rate_hz,
            last_slot: None,
        }
    }

    /// Whether a message at run time `t_s` passes (the first of its slot).
    fn pass(&mut self, t_s: f64) -> bool {
        // the records' times are on a 1 us grid: the margin keeps a slot's first cycle in it
        let slot = (t_s * self.rate_hz + 1e-6).floor() as i64;
        if self.last_slot.is_some_and(|l| slot <= l) {
            return false;
        }
        self.last_slot = Some(slot);
        true
    }

    fn reset(&mut self) {
        self.last_slot = None;
    }
}

/// The Foxglove channels, the log's.
struct Channels {
    cycle: Arc<RawChannel>,
    pose: Arc<RawChannel>,
    event: Arc<RawChannel>,
    scene: Arc<RawChannel>,
}

impl Channels {
    fn new(ctx: &Arc<foxglove::Context>) -> anyhow::Result<Channels> {
        let ch = |topic: &str| -> anyhow::Result<Arc<RawChannel>> {
            let (t, name, schema) = CHANNELS
                .iter()
                .find(|c| c.0 == topic)
                .with_context(|| format!("no schema for {topic}"))?;
            ChannelBuilder::new(*t)
                .message_encoding(MESSAGE_ENCODING)
                .schema(Schema::new(*name, SCHEMA_ENCODING, schema.as_bytes()))
                .context(ctx)
                .build_raw()
                .with_context(|| format!("cannot create the channel {topic}"))
        };
        Ok(Channels {
            cycle: ch(TOPIC_CYCLE)?,
            pose: ch(TOPIC_POSE)?,
            event: ch(TOPIC_EVENT)?,
            scene: ch(TOPIC_SCENE)?,
        })
    }
}

/// Sends `value` as JSON on `ch` at log time `t_ns` (nothing when no client subscribed).
fn send(ch: &RawChannel, value: &impl serde::Serialize, t_ns: u64, buf: &mut Vec<u8>) {
    if !ch.has_sinks() {
        return;
    }
    buf.clear();
    if serde_json::to_writer(&mut *buf, value).is_ok() {
        ch.log_with_meta(buf, PartialMetadata::with_log_time(t_ns));
    }
}

/// What the viewer did, printed when it stops.
#[derive(Default)]
struct Counts {
    cycles_in: u64,
    cycles_lost: u64,
    cycles_out: u64,
    poses_out: u64,
    events: u64,
    runs: u64,
    scenes: u64,
    bad: u64,
    polls: u64,
    late_polls: u64,
}

/// The live state: the run, the decimators, the buffer.
struct Live {
    ch: Channels,
    counts: Counts,
    run: Option<RunMessage>,
    /// The latest log time of the current run (UNIX ns).
    last_log_ns: u64,
    next_scene: Instant,
    /// Run number and sequence number of the last cycle.
    last_cycle: Option<(u64, u64)>,
    cycles: Decimator,
    poses: Decimator,
    buf: Vec<u8>,
}

impl Live {
    fn run(&mut self, m: &RunMessage) {
        if self
            .run
            .is_some_and(|r| r.header.seq == m.header.seq && r.start_unix_ns == m.start_unix_ns)
        {
            return;
        }
        self.counts.runs += 1;
        eprintln!(
            "vservo view: run {} ({}, scenario {})",
            m.header.seq,
            read_text(&m.run_id),
            read_text(&m.scenario)
        );
        self.run = Some(*m);
        self.last_log_ns = m.start_unix_ns;
        self.cycles.reset();
        self.poses.reset();
        self.scene(Instant::now());
    }

    /// Sends the scene of the current run (if any) and schedules the next.
    fn scene(&mut self, now: Instant) {
        self.next_scene = now + SCENE_EVERY;
        let Some(run) = &self.run else { return };
        let scene = run_scene(run).stamped(self.last_log_ns);
        send(&self.ch.scene, &scene, self.last_log_ns, &mut self.buf);
        self.counts.scenes += 1;
    }

    fn cycle(&mut self, m: &CycleMessage) {
        self.counts.cycles_in += 1;
        match self.last_cycle {
            Some((run, seq)) if run == m.run => {
                self.counts.cycles_lost += m.header.seq.saturating_sub(seq + 1);
            }
            Some(_) => {
                self.cycles.reset();
                self.poses.reset();
            }
            None => {}
        }
        self.last_cycle = Some((m.run, m.header.seq));
        if self.run.is_some_and(|r| r.header.seq == m.run) {
            self.last_log_ns = self.last_log_ns.max(m.log_time_ns);
        }
        let to_cycle = self.cycles.pass(m.t_s) && self.ch.cycle.has_sinks();
        let to_pose = m.pose_valid != 0 && self.poses.pass(m.t_s) && self.ch.pose.has_sinks();
        if !to_cycle && !to_pose {
            return;
        }
        let (rec, pose) = match cycle_record(m) {
            Ok(r) => r,
            Err(e) => {
                self.bad(&e);
                return;
            }
        };
        if to_cycle {
            send(&self.ch.cycle, &rec, m.log_time_ns, &mut self.buf);
            self.counts.cycles_out += 1;
        }
        if let (true, Some(p)) = (to_pose, pose) {
            send(&self.ch.pose, &p, m.log_time_ns, &mut self.buf);
            self.counts.poses_out += 1;
        }
    }

    fn event(&mut self, m: &EventMessage) {
        self.counts.events += 1;
        send(
            &self.ch.event,
            &event_record(m),
            m.log_time_ns,
            &mut self.buf,
        );
    }

    fn bad(&mut self, e: &runlog::live::LiveError) {
        if self.counts.bad == 0 {
            eprintln!("vservo view: a cycle message makes no record ({e}); skipping such");
        }
        self.counts.bad += 1;
    }
}

/// Takes at most [`MAX_PER_POLL`] samples of `sub`.
fn drain<T: ipc_schema::Topic>(
    sub: &Sub<T>,
    live: &mut Live,
    mut f: impl FnMut(&mut Live, &T),
) -> anyhow::Result<()> {
    for _ in 0..MAX_PER_POLL {
        let sample = sub
            .receive()
            .map_err(|e| anyhow::anyhow!("iceoryx2: cannot receive on {}: {e:?}", T::SERVICE))?;
        match sample {
            Some(s) => f(live, &s),
            None => break,
        }
    }
    Ok(())
}

pub fn run(args: Args) -> anyhow::Result<()> {
    args.iceoryx2.init()?;
    anyhow::ensure!(
        args.rate_hz.is_finite() && args.rate_hz > 0.0 && args.rate_hz <= MAX_RATE_HZ,
        "--rate-hz must be above 0 and at most {MAX_RATE_HZ} Hz, got {}",
        args.rate_hz
    );
    let prefix = Prefix::resolve(args.prefix.as_deref())?;
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone())
            .context("cannot install the signal handlers")?;
    }

    Ipc::init_logging();
    let ipc = Ipc::builder(&prefix, "vservo-view")
        .create()
        .with_context(|| format!("cannot open iceoryx2 on prefix {prefix}"))?;
    let runs = ipc.subscriber::<RunMessage>()?;
    let events = ipc.subscriber::<EventMessage>()?;
    let cycles = ipc.subscriber::<CycleMessage>()?;

    let ctx = foxglove::Context::new();
    let ch = Channels::new(&ctx)?;
    // the server formats "{host}:{port}": an IPv6 address needs its brackets
    let host = match args.host {
        IpAddr::V4(a) => a.to_string(),
        IpAddr::V6(a) => format!("[{a}]"),
    };
    let server = WebSocketServer::new()
        .name(format!("vservo view ({prefix})"))
        .bind(host, args.port)
        .context(&ctx)
        .start_blocking()
        .with_context(|| format!("cannot listen on {}", SocketAddr::new(args.host, args.port)))?;
    let addr = SocketAddr::new(args.host, server.port());
    {
        let mut out = std::io::stdout().lock();
        writeln!(out, "vservo view: listening on ws://{addr}")?;
        out.flush()?;
    }
    eprintln!(
        "vservo view: prefix {prefix}, cycles and poses at most {} Hz of run time",
        args.rate_hz
    );

    let mut live = Live {
        ch,
        counts: Counts::default(),
        run: None,
        last_log_ns: 0,
        next_scene: Instant::now() + SCENE_EVERY,
        last_cycle: None,
        cycles: Decimator::new(args.rate_hz),
        poses: Decimator::new(args.rate_hz),
        buf: Vec::with_capacity(8192),
    };
    let mut next = Instant::now();
    let mut result = Ok(());
    while !stop.load(Ordering::Relaxed) {
        let polled = drain(&runs, &mut live, |l, m| l.run(m))
            .and_then(|()| drain(&events, &mut live, |l, m| l.event(m)))
            .and_then(|()| drain(&cycles, &mut live, |l, m| l.cycle(m)));
        if let Err(e) = polled {
            result = Err(e);
            break;
        }
        let now = Instant::now();
        if now >= live.next_scene {
            live.scene(now);
        }
        live.counts.polls += 1;
        // the next deadline; after an overrun, one period from now (never back to back)
        next += POLL;
        let now = Instant::now();
        if next <= now {
            live.counts.late_polls += 1;
            next = now + POLL;
        }
        std::thread::sleep(next - now);
    }

    server.stop().wait_blocking();
    let c = &live.counts;
    eprintln!(
        "vservo view: stopped; {} cycle messages received ({} lost to the queue), {} cycles and \
         {} poses sent, {} events, {} runs, {} scenes, {} messages without a record; {} of {} \
         polls overran {} ms",
        c.cycles_in,
        c.cycles_lost,
        c.cycles_out,
        c.poses_out,
        c.events,
        c.runs,
        c.scenes,
        c.bad,
        c.late_polls,
        c.polls,
        POLL.as_millis()
    );
    result
}

#[cfg(test)]
mod tests {
    use super::Decimator;

    #[test]
    fn the_decimator_passes_the_first_cycle_of_each_slot_of_run_time() {
        let mut d = Decimator::new(100.0);
        // 1 kHz cycles, times on the records' 1 us grid
        let passed: Vec<u64> = (0..100u64).filter(|c| d.pass(*c as f64 * 1e-3)).collect();
        assert_eq!(passed, (0..100).step_by(10).collect::<Vec<_>>());
        // a slot is passed once, even when the time goes back
        assert!(!d.pass(0.095));
        d.reset();
        assert!(d.pass(0.0));
        // slower messages than the rate all pass
        let mut d = Decimator::new(1000.0);
        assert!((0..50).all(|c| d.pass(c as f64 * 0.01)));
    }
}
