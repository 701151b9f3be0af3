//! The MCAP log: a writer thread fed through a bounded crossbeam channel, and a reader that also
//! reads what a killed daemon left.
//!
//! ## Files
//! One run writes `<dir>/<run_id>_000.mcap`; when a file passes the size cap (checked at every
//! flush, so a file may exceed it by what one flush interval writes) the writer finishes it and
//! goes on in `<run_id>_001.mcap`, and so on. Every file is self-contained: profile `vservo`,
//! the four channels of [`crate::record`] (the scene written once, at the file's start), the
//! attachments `scenario.toml` (the scenario text)
//! and `reference.json` (the reference file), and a metadata record `vservo` (run id, part,
//! scenario, image size, joint limits, speed limits, intrinsics, gains, clock, record version,
//! `start_unix_ns`: the run's start in UNIX time, the time base of every `log_time`).
//!
//! ## Durability
//! Messages go into zstd chunks. Every `flush_interval` (default 0.5 s, at most 1 s) the current
//! chunk is finished and the file is flushed (`mcap::Writer::flush`), so after a SIGKILL every
//! cycle older than one flush interval is readable with [`crate::reader::read_log`] (which ignores the missing
//! summary and end magic). [`LogWriter::finish`] writes the summary and footer: the file is then
//! complete.
//!
//! ## Back-pressure
//! In realtime the control loop never blocks: [`LogWriter::cycle`] uses `try_send` and counts a
//! drop when the channel is full; the writer records the count as a `log_dropped` event. In
//! lockstep the loop blocks until there is room, so nothing is dropped.

use crate::record::{
    log_time_ns, CycleRecord, EventKind, EventRecord, PoseInFrame, SceneUpdate, CHANNELS,
    MESSAGE_ENCODING, SCHEMA_ENCODING, TOPIC_CYCLE, TOPIC_EVENT, TOPIC_POSE, TOPIC_SCENE,
};
use crossbeam_channel::{bounded, Receiver, RecvTimeoutError, Sender, TrySendError};
use mcap::records::MessageHeader;
use mcap::{Attachment, Compression, WriteOptions, Writer};
use model::text::name;
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Where and how to log.
#[derive(Debug, Clone, PartialEq)]
pub struct LogConfig {
    /// Directory of the files (created if missing).
    pub dir: PathBuf,
    /// Size cap of one file (bytes).
    pub max_bytes: u64,
    /// Chunk finish + flush interval (at most 1 s).
    pub flush_interval: Duration,
    /// Capacity of the channel to the writer (messages).
    pub capacity: usize,
    /// zstd level.
    pub zstd_level: u32,
}

impl Default for LogConfig {
    fn default() -> Self {
        LogConfig {
            dir: PathBuf::from("."),
            max_bytes: 512 * 1024 * 1024,
            flush_interval: Duration::from_millis(500),
            capacity: 8192,
            zstd_level: 3,
        }
    }
}

/// What a run puts into every file besides the messages.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RunInfo {
    /// File-name stem and id of the run.
    pub run_id: String,
    /// The scenario's TOML text.
    pub scenario_toml: String,
    /// The reference file (JSON), shared: it can be megabytes.
    pub reference_json: Arc<str>,
    /// The `vservo` metadata record (the writer adds `run_id` and `part`).
    pub metadata: BTreeMap<String, String>,
    /// UNIX time of the run start (ns): message `log_time` = this + run time
    /// ([`crate::record::log_time_ns`]).
    pub start_unix_ns: u64,
    /// The scene (obstacles, target), written at the start of every file on
    /// [`crate::record::TOPIC_SCENE`]; its timestamps are set to `start_unix_ns` there.
    pub scene: Option<SceneUpdate>,
}

impl RunInfo {
    /// The run's `vservo` metadata as the tools read it (scenario, image size, true and estimated
    /// intrinsics, d*, joint limits, control settings, clock), built the same way by the daemon and
    /// by in-process runs (`vservo eval`). Callers add their own keys to `metadata`.
    pub fn for_scenario(
        sc: &model::Scenario,
        estimated: &model::Intrinsics,
        d_star_m: f64,
        reference_json: Arc<str>,
        run_id: &str,
        clock: &str,
    ) -> RunInfo {
        let v = |x: &model::Vec5| serde_json::to_string(&x.as_slice()).unwrap_or_default();
        let (c, rb) = (&sc.control, &sc.robot);
        let k = sc.camera.intrinsics;
        let e = estimated;
        let metadata: BTreeMap<String, String> = [
            ("scenario", sc.name.clone()),
            ("scenario_origin", sc.origin.clone()),
            ("image_width_px", sc.camera.width_px.to_string()),
            ("image_height_px", sc.camera.height_px.to_string()),
            (
                "intrinsics_true_px",
                format!("[{},{},{},{}]", k.fx, k.fy, k.cx, k.cy),
            ),
            (
                "intrinsics_estimated_px",
                format!("[{},{},{},{}]", e.fx, e.fy, e.cx, e.cy),
            ),
            ("d_star_estimated_m", d_star_m.to_string()),
            ("joint_lower_rad", v(&rb.lower)),
            ("joint_upper_rad", v(&rb.upper)),
            ("max_velocity_rad_s", v(&rb.max_velocity)),
            ("max_acceleration_rad_s2", v(&rb.max_acceleration)),
            ("law", name(&c.law)),
            ("interaction", name(&c.interaction)),
            ("kinematics", name(&c.kinematics)),
            ("gain", c.gain.to_string()),
            ("terminal_gain", c.terminal_gain.to_string()),
            ("converge_px", c.converge_px.to_string()),
            ("rate_hz", c.rate_hz.to_string()),
            ("clock", clock.to_string()),
            ("pose_every", crate::record::POSE_EVERY.to_string()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        let start_unix_ns = unix_ns();
        RunInfo {
            run_id: run_id.to_string(),
            scenario_toml: sc.text.clone(),
            reference_json,
            metadata,
            start_unix_ns,
            scene: Some(SceneUpdate::of_scenario(sc, start_unix_ns)),
        }
    }
}

/// What the writer did.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LogStats {
    /// Files written, in order.
    pub files: Vec<PathBuf>,
    /// Cycle records written.
    pub cycles: u64,
    /// Messages written (all topics).
    pub messages: u64,
    /// Bytes of JSON of the cycle records (before compression).
    pub cycle_json_bytes: u64,
    /// Bytes on disk, all files.
    pub file_bytes: u64,
    /// Records dropped because the channel was full (realtime).
    pub dropped: u64,
    /// CPU time of the writer thread (ns).
    pub cpu_ns: u64,
    /// Flushes done.
    pub flushes: u64,
}

enum Msg {
    Cycle(Box<CycleRecord>),
    Pose(u64, Box<PoseInFrame>),
    Event(Box<EventRecord>),
    Finish,
}

/// The handle of the writer thread.
pub struct LogWriter {
    tx: Sender<Msg>,
    handle: Option<JoinHandle<std::io::Result<LogStats>>>,
    dropped: Arc<AtomicU64>,
    blocking: bool,
}

impl std::fmt::Debug for LogWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LogWriter")
            .field("blocking", &self.blocking)
            .field("dropped", &self.dropped())
            .finish()
    }
}

/// CPU time of the calling thread (ns).
pub fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: valid timespec; CLOCK_THREAD_CPUTIME_ID exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// UNIX time now (ns).
pub fn unix_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

impl LogWriter {
    /// Starts the writer thread, which opens the first file: the caller (the control loop)
    /// never waits for the disk. The directory is created here, so a missing or read-only
    /// directory is an error at once; a later failure of the thread makes every send a drop and
    /// [`LogWriter::finish`] return the error. `blocking`: lockstep (wait for room) rather than
    /// realtime (drop and count).
    pub fn start(cfg: &LogConfig, run: RunInfo, blocking: bool) -> std::io::Result<LogWriter> {
        std::fs::create_dir_all(&cfg.dir)?;
        let probe = cfg.dir.join(format!(".{}.probe", run.run_id));
        File::create(&probe)?;
        let _ = std::fs::remove_file(&probe);
        let mut cfg = cfg.clone();
        cfg.flush_interval = cfg.flush_interval.min(Duration::from_secs(1));
        let (tx, rx) = bounded(cfg.capacity.max(16));
        let dropped = Arc::new(AtomicU64::new(0));
        let d2 = dropped.clone();
        let handle = std::thread::Builder::new()
            .name("vservo-log".into())
            .spawn(move || {
                let file = McapFile::open(&cfg, &run, 0)?;
                writer_thread(cfg, run, file, rx, d2)
            })?;
        Ok(LogWriter {
            tx,
            handle: Some(handle),
            dropped,
            blocking,
        })
    }

    fn send(&self, m: Msg) -> bool {
        if self.blocking {
            self.tx.send(m).is_ok()
        } else {
            match self.tx.try_send(m) {
                Ok(()) => true,
                Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                    self.dropped.fetch_add(1, Ordering::Relaxed);
                    false
                }
            }
        }
    }

    /// Hands a cycle record to the writer; `false` when it was dropped (realtime, full).
    pub fn cycle(&self, rec: CycleRecord) -> bool {
        self.send(Msg::Cycle(Box::new(rec)))
    }

    /// Hands a camera pose (at run time `t_ns`) to the writer, which stamps it with its log time
    /// (UNIX, [`crate::record::log_time_ns`]).
    pub fn pose(&self, t_ns: u64, pose: PoseInFrame) -> bool {
        self.send(Msg::Pose(t_ns, Box::new(pose)))
    }

    /// Hands an event to the writer.
    pub fn event(&self, ev: EventRecord) -> bool {
        self.send(Msg::Event(Box::new(ev)))
    }

    /// Records dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Writes what is queued, finishes the file (summary, footer) and joins the thread.
    pub fn finish(mut self) -> std::io::Result<LogStats> {
        let _ = self.tx.send(Msg::Finish);
        match self.handle.take() {
            Some(h) => h
                .join()
                .unwrap_or_else(|_| Err(std::io::Error::other("log writer thread panicked"))),
            None => Ok(LogStats::default()),
        }
    }
}

impl Drop for LogWriter {
    fn drop(&mut self) {
        if let Some(h) = self.handle.take() {
            let _ = self.tx.send(Msg::Finish);
            let _ = h.join();
        }
    }
}

/// One open MCAP file.
struct McapFile {
    path: PathBuf,
    w: Writer<BufWriter<File>>,
    cycle_ch: u16,
    pose_ch: u16,
    event_ch: u16,
}

impl McapFile {
    fn path_of(dir: &Path, run_id: &str, part: u32) -> PathBuf {
        dir.join(format!("{run_id}_{part:03}.mcap"))
    }

    fn open(cfg: &LogConfig, run: &RunInfo, part: u32) -> std::io::Result<McapFile> {
        let io = |e: mcap::McapError| std::io::Error::other(e.to_string());
        let path = Self::path_of(&cfg.dir, &run.run_id, part);
        let f = BufWriter::with_capacity(1 << 20, File::create(&path)?);
        let mut w = WriteOptions::new()
            .compression(Some(Compression::Zstd))
            .compression_level(cfg.zstd_level)
            .chunk_size(Some(8 << 20))
            .profile("vservo")
            .library(concat!("vservo-daemon ", env!("CARGO_PKG_VERSION")))
            .create(f)
            .map_err(io)?;
        let none = BTreeMap::new();
        let mut ids = [0u16; CHANNELS.len()];
        for (id, (topic, name, schema)) in ids.iter_mut().zip(CHANNELS) {
            let sch = w
                .add_schema(name, SCHEMA_ENCODING, schema.as_bytes())
                .map_err(io)?;
            *id = w
                .add_channel(sch, topic, MESSAGE_ENCODING, &none)
                .map_err(io)?;
        }
        let ch = |topic: &str| {
            CHANNELS
                .iter()
                .position(|c| c.0 == topic)
                .map_or(0, |i| ids[i])
        };
        let (cycle_ch, pose_ch, event_ch) = (ch(TOPIC_CYCLE), ch(TOPIC_POSE), ch(TOPIC_EVENT));
        let t = run.start_unix_ns;
        for (name, media, text) in [
            (
                "scenario.toml",
                "application/toml",
                run.scenario_toml.as_str(),
            ),
            ("reference.json", "application/json", &*run.reference_json),
        ] {
            w.attach(&Attachment {
                log_time: t,
                create_time: t,
                name: name.to_string(),
                media_type: media.to_string(),
                data: Cow::Borrowed(text.as_bytes()),
            })
            .map_err(io)?;
        }
        let mut md = run.metadata.clone();
        md.insert("run_id".into(), run.run_id.clone());
        md.insert("part".into(), part.to_string());
        md.insert(
            "record_version".into(),
            crate::record::RECORD_VERSION.to_string(),
        );
        md.insert("start_unix_ns".into(), run.start_unix_ns.to_string());
        w.write_metadata(&mcap::records::Metadata {
            name: "vservo".into(),
            metadata: md,
        })
        .map_err(io)?;
        if let Some(scene) = &run.scene {
            let scene = scene.clone().stamped(t);
            let data = serde_json::to_vec(&scene).map_err(std::io::Error::other)?;
            w.write_to_known_channel(
                &MessageHeader {
                    channel_id: ch(TOPIC_SCENE),
                    sequence: part,
                    log_time: t,
                    publish_time: t,
                },
                &data,
            )
            .map_err(io)?;
        }
        w.flush().map_err(io)?;
        Ok(McapFile {
            path,
            w,
            cycle_ch,
            pose_ch,
            event_ch,
        })
    }

    fn write(&mut self, ch: u16, seq: u64, t_ns: u64, data: &[u8]) -> std::io::Result<()> {
        self.w
            .write_to_known_channel(
                &MessageHeader {
                    channel_id: ch,
                    sequence: seq as u32,
                    log_time: t_ns,
                    publish_time: t_ns,
                },
                data,
            )
            .map_err(|e| std::io::Error::other(e.to_string()))
    }

    fn flush(&mut self) -> std::io::Result<u64> {
        self.w
            .flush()
            .map_err(|e| std::io::Error::other(e.to_string()))?;
        Ok(std::fs::metadata(&self.path)?.len())
    }

    fn finish(mut self) -> std::io::Result<(PathBuf, u64)> {
        self.w
            .finish()
            .map_err(|e| std::io::Error::other(e.to_string()))?;
        let f = self.w.into_inner();
        let file = f.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        let len = std::fs::metadata(&self.path)?.len();
        Ok((self.path, len))
    }
}

fn writer_thread(
    cfg: LogConfig,
    run: RunInfo,
    first: McapFile,
    rx: Receiver<Msg>,
    dropped: Arc<AtomicU64>,
) -> std::io::Result<LogStats> {
    let mut stats = LogStats::default();
    let mut file = first;
    let mut part = 0;
    let mut next_flush = Instant::now() + cfg.flush_interval;
    let mut dropped_logged = 0;
    let mut last_cycle = 0;
    let mut last_t_s = 0.0;
    let mut buf = Vec::with_capacity(4096);
    let t0 = run.start_unix_ns;
    loop {
        let wait = next_flush.saturating_duration_since(Instant::now());
        let msg = match rx.recv_timeout(wait) {
            Ok(m) => Some(m),
            Err(RecvTimeoutError::Timeout) => None,
            Err(RecvTimeoutError::Disconnected) => Some(Msg::Finish),
        };
        let mut finish = false;
        if let Some(m) = msg {
            buf.clear();
            match m {
                Msg::Cycle(r) => {
                    serde_json::to_writer(&mut buf, &*r).map_err(std::io::Error::other)?;
                    let t = log_time_ns(t0, r.t_s);
                    file.write(file.cycle_ch, r.cycle, t, &buf)?;
                    stats.cycles += 1;
                    stats.cycle_json_bytes += buf.len() as u64;
                    last_cycle = r.cycle;
                    last_t_s = r.t_s;
                }
                Msg::Pose(t_ns, p) => {
                    let t = t0.saturating_add(t_ns);
                    let p = p.stamped(t);
                    serde_json::to_writer(&mut buf, &p).map_err(std::io::Error::other)?;
                    file.write(file.pose_ch, t_ns / 1_000_000, t, &buf)?;
                }
                Msg::Event(e) => {
                    serde_json::to_writer(&mut buf, &*e).map_err(std::io::Error::other)?;
                    let t = log_time_ns(t0, e.t_s);
                    file.write(file.event_ch, e.cycle, t, &buf)?;
                }
                Msg::Finish => finish = true,
            }
            if !finish {
                stats.messages += 1;
            }
        }
        let d = dropped.load(Ordering::Relaxed);
        if d != dropped_logged && (finish || Instant::now() >= next_flush) {
            let ev = EventRecord {
                t_s: last_t_s,
                cycle: last_cycle,
                event: EventKind::LogDropped,
                detail: format!("{d} records dropped so far (writer too slow)"),
            };
            buf.clear();
            serde_json::to_writer(&mut buf, &ev).map_err(std::io::Error::other)?;
            file.write(file.event_ch, last_cycle, log_time_ns(t0, last_t_s), &buf)?;
            dropped_logged = d;
        }
        if finish {
            break;
        }
        if Instant::now() >= next_flush {
            let size = file.flush()?;
            stats.flushes += 1;
            next_flush = Instant::now() + cfg.flush_interval;
            if size >= cfg.max_bytes {
                let (p, len) = file.finish()?;
                stats.files.push(p);
                stats.file_bytes += len;
                part += 1;
                file = McapFile::open(&cfg, &run, part)?;
            }
        }
    }
    let (p, len) = file.finish()?;
    stats.files.push(p);
    stats.file_bytes += len;
    stats.dropped = dropped.load(Ordering::Relaxed);
    stats.cpu_ns = thread_cpu_ns();
    Ok(stats)
}
