//! Reading a daemon MCAP log fast, complete or cut short.
//!
//! The records are `daemon::record`'s types, parsed with serde from the JSON messages. The file is
//! scanned once, record by record (the MCAP framing: opcode, length, body; each body parsed by
//! the mcap crate's `parse_record`, borrowing from the file, so the compressed chunks are never
//! copied). The chunks are then decompressed (zstd in one call; other compressions through the mcap
//! crate's `ChunkReader`), their records framed and parsed by `parse_record`, and their messages
//! handed to a parser in parallel with rayon, in batches so memory stays bounded, and the results
//! come back in file order.
//!
//! A file cut short (the daemon killed with SIGKILL) has no data-end record, summary, footer or
//! end magic and may end inside a record: the scan stops at the last whole record (chunks are
//! written whole, so at the last whole chunk), and [`Scan::truncated`] says why.

use crate::record::{CycleRecord, EventRecord, PoseInFrame, TOPIC_CYCLE, TOPIC_EVENT, TOPIC_POSE};
use mcap::read::ChunkReader;
use mcap::records::{op, ChunkHeader, Record};
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The topic of a channel, as the tools know it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Cycle,
    Pose,
    Event,
    Other,
}

fn kind_of(topic: &str) -> Kind {
    match topic {
        TOPIC_CYCLE => Kind::Cycle,
        TOPIC_POSE => Kind::Pose,
        TOPIC_EVENT => Kind::Event,
        _ => Kind::Other,
    }
}

/// A message whose JSON is not the record its topic carries (a wrong record layout, or a
/// record over its schema's limits, `record::MAX_FEATURES` and `record::MAX_TEXT_BYTES`; not a
/// damaged file).
#[derive(Debug, thiserror::Error)]
#[error(
    "the {topic} message at log time {}.{:09} s: {error}",
    log_time_ns / 1_000_000_000,
    log_time_ns % 1_000_000_000
)]
pub struct MessageError {
    /// The message's topic (channel: [`TOPIC_CYCLE`], [`TOPIC_POSE`], [`TOPIC_EVENT`]).
    pub topic: &'static str,
    /// The message's `log_time` (UNIX ns).
    pub log_time_ns: u64,
    /// Why its JSON does not parse as the topic's record (the field and the limit when it is
    /// over one).
    pub error: serde_json::Error,
}

/// Why a log cannot be read (the file, its framing, a message, or what the tools need of its
/// metadata and attachments). A file cut short is not an error: it is read to its last whole
/// chunk and flagged in [`Scan::truncated`] / [`LogFile::truncated`].
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file cannot be read.
    #[error("cannot read {}: {error}", path.display())]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    /// The bytes do not start with the MCAP magic.
    #[error("not an MCAP file (no MCAP magic at the start)")]
    NotMcap,
    /// A message whose JSON is not its topic's record.
    #[error(transparent)]
    Message(#[from] MessageError),
    /// The log has no attachment of this name (`scenario.toml`, `reference.json`).
    #[error("the log holds no {name} attachment")]
    NoAttachment { name: &'static str },
    /// The `scenario.toml` attachment does not parse as a scenario.
    #[error("the scenario stored in the log: {0}")]
    StoredScenario(model::scenario::ScenarioError),
    /// The `reference.json` attachment does not parse as a reference.
    #[error("the reference stored in the log: {0}")]
    StoredReference(model::reference::ReferenceError),
    /// Neither the metadata nor a stored scenario give the image size and the joint limits
    /// ([`crate::summary::RunContext`]).
    #[error("the log has neither the image size and joint limits in its metadata nor a scenario")]
    NoRunContext,
    /// One of the errors above, in the file `path`.
    #[error("{}: {error}", path.display())]
    File {
        path: PathBuf,
        error: Box<ReadError>,
    },
}

impl ReadError {
    /// `self` in the file `path`.
    pub fn in_file(self, path: &Path) -> ReadError {
        ReadError::File {
            path: path.to_path_buf(),
            error: Box::new(self),
        }
    }

    /// The error without the file it happened in.
    pub fn kind(&self) -> &ReadError {
        match self {
            ReadError::File { error, .. } => error.kind(),
            e => e,
        }
    }
}

/// A `topic` message's JSON, logged at `log_time_ns`, parsed as its record `T` (the records'
/// deserialisers refuse what is over the schema's limits).
pub fn parse_message<'a, T: serde::Deserialize<'a>>(
    topic: &'static str,
    log_time_ns: u64,
    data: &'a [u8],
) -> Result<T, MessageError> {
    serde_json::from_slice(data).map_err(|error| MessageError {
        topic,
        log_time_ns,
        error,
    })
}

/// A message outside any chunk (unchunked files).
struct Loose<'a> {
    channel: u16,
    log_time: u64,
    data: &'a [u8],
}

/// Everything but the chunks' contents: what one pass over the file finds.
pub struct Scan<'a> {
    /// Size of the file (bytes).
    pub bytes: u64,
    /// The `vservo` metadata record.
    pub metadata: BTreeMap<String, String>,
    /// Attachments by name (`scenario.toml`, `reference.json`).
    pub attachments: BTreeMap<String, Vec<u8>>,
    /// The file ends with its data-end record, footer and end magic (a clean finish).
    pub complete: bool,
    /// Why reading stopped before the end of a complete file, if it did.
    pub truncated: Option<String>,
    chunks: Vec<(ChunkHeader, &'a [u8])>,
    loose: Vec<Loose<'a>>,
    /// Channels declared outside chunks.
    kinds: BTreeMap<u16, Kind>,
}

impl Scan<'_> {
    /// Chunks found.
    pub fn chunks(&self) -> usize {
        self.chunks.len()
    }
}

/// Whether an attachment record's body holds its header, data length and CRC. The mcap crate's
/// `parse_record` (0.26) slices `body[header_len..body.len() - 4]` unchecked and panics when it
/// does not (found by the mcap fuzz target).
fn attachment_fits(body: &[u8]) -> bool {
    // a string's length, a u32 at `at`
    let len_at = |at: usize| -> Option<usize> {
        let b: [u8; 4] = body.get(at..at.checked_add(4)?)?.try_into().ok()?;
        usize::try_from(u32::from_le_bytes(b)).ok()
    };
    // log_time and create_time (u64), name and media_type (u32 length + bytes), data_len (u64)
    let header_len = len_at(16)
        .and_then(|n| n.checked_add(20))
        .and_then(|at| len_at(at)?.checked_add(at + 4))
        .and_then(|at| at.checked_add(8));
    header_len
        .and_then(|h| h.checked_add(4))
        .is_some_and(|need| need <= body.len())
}

/// Scans an MCAP file in memory (see the module docs).
pub fn scan(buf: &[u8]) -> Result<Scan<'_>, ReadError> {
    if !buf.starts_with(mcap::MAGIC) {
        return Err(ReadError::NotMcap);
    }
    let mut s = Scan {
        bytes: buf.len() as u64,
        metadata: BTreeMap::new(),
        attachments: BTreeMap::new(),
        complete: false,
        truncated: None,
        chunks: Vec::new(),
        loose: Vec::new(),
        kinds: BTreeMap::new(),
    };
    let mut pos = mcap::MAGIC.len();
    let mut saw_end = false;
    loop {
        if pos == buf.len() {
            break;
        }
        if pos + 9 > buf.len() {
            s.truncated = Some(format!(
                "the file ends inside a record header at byte {pos}"
            ));
            break;
        }
        let opcode = buf[pos];
        let len = u64::from_le_bytes(buf[pos + 1..pos + 9].try_into().expect("8 bytes"));
        let start = pos + 9;
        let Some(end) = usize::try_from(len)
            .ok()
            .and_then(|l| start.checked_add(l))
            .filter(|e| *e <= buf.len())
        else {
            s.truncated = Some(format!(
                "the file ends inside a record (opcode {opcode:#04x}, {len} bytes) at byte {pos}"
            ));
            break;
        };
        let body = &buf[start..end];
        pos = end;
        if opcode == op::DATA_END {
            saw_end = true;
            break; // the summary section holds nothing the tools need
        }
        match opcode {
            op::CHANNEL | op::MESSAGE | op::CHUNK | op::ATTACHMENT | op::METADATA => {}
            _ => continue, // headers, schemas, indexes: skipped unparsed
        }
        if opcode == op::ATTACHMENT && !attachment_fits(body) {
            s.truncated = Some(format!(
                "a damaged record (opcode {opcode:#04x}): the attachment is shorter than its \
                 header, data length and CRC"
            ));
            break;
        }
        match mcap::parse_record(opcode, body) {
            Ok(Record::Channel(c)) => {
                s.kinds.insert(c.id, kind_of(&c.topic));
            }
            Ok(Record::Chunk { header, data }) => {
                let std::borrow::Cow::Borrowed(d) = data else {
                    unreachable!("parse_record borrows")
                };
                s.chunks.push((header, d));
            }
            Ok(Record::Message { header, data }) => {
                let std::borrow::Cow::Borrowed(d) = data else {
                    unreachable!("parse_record borrows")
                };
                s.loose.push(Loose {
                    channel: header.channel_id,
                    log_time: header.log_time,
                    data: d,
                });
            }
            Ok(Record::Attachment { header, data, .. }) => {
                s.attachments.insert(header.name, data.into_owned());
            }
            Ok(Record::Metadata(m)) if m.name == "vservo" => s.metadata = m.metadata,
            Ok(_) => {}
            Err(e) => {
                s.truncated = Some(format!("a damaged record (opcode {opcode:#04x}): {e}"));
                break;
            }
        }
    }
    if s.truncated.is_none() && !saw_end {
        s.truncated = Some("the file ends before its data-end record (cut short)".into());
    }
    s.complete = saw_end && s.truncated.is_none() && buf.len() >= 16 && buf.ends_with(mcap::MAGIC);
    if saw_end && !s.complete && s.truncated.is_none() {
        s.truncated = Some("the summary, footer or end magic is missing (cut short)".into());
    }
    Ok(s)
}

/// One chunk's result: what the parser built, or the chunk needs the channels of the chunks
/// before it (reprocessed in order).
enum ChunkResult<T> {
    Done(T, Vec<(u16, Kind)>),
    NeedsChannels,
    Damaged(String),
    /// A message the parser refused (not a damaged file: a wrong record layout).
    Parse(MessageError),
}

fn run_chunk<T: Default, F>(
    h: &ChunkHeader,
    data: &[u8],
    global: &BTreeMap<u16, Kind>,
    strict: bool,
    f: &F,
) -> ChunkResult<T>
where
    F: Fn(&mut T, Kind, u64, &[u8]) -> Result<(), MessageError>,
{
    let mut out = T::default();
    let mut local: Vec<(u16, Kind)> = Vec::new();
    let mut on_record = |r: Record<'_>| -> Option<ChunkResult<T>> {
        match r {
            Record::Channel(c) => local.push((c.id, kind_of(&c.topic))),
            Record::Message { header, data } => {
                let id = header.channel_id;
                let k = local
                    .iter()
                    .rev()
                    .find(|(i, _)| *i == id)
                    .map(|(_, k)| *k)
                    .or_else(|| global.get(&id).copied());
                let k = match k {
                    Some(k) => k,
                    None if strict => Kind::Other,
                    None => return Some(ChunkResult::NeedsChannels),
                };
                if let Err(e) = f(&mut out, k, header.log_time, &data) {
                    return Some(ChunkResult::Parse(e));
                }
            }
            _ => {}
        }
        None
    };
    let mut guard = None;
    let records: &[u8] = match h.compression.as_str() {
        "" => data,
        "zstd" => {
            // into a buffer reused per thread, no CRC (the framing below checks every length)
            let g = guard.insert(ZSTD.with(|z| z.take()));
            let (dec, buf) = g;
            // the header's size is only a claim: refused past what the bytes can expand to,
            // before anything is allocated (a fuzzed header asked for more than 2^63 bytes)
            let Some(want) = usize::try_from(h.uncompressed_size)
                .ok()
                .filter(|w| *w <= data.len().saturating_mul(ZSTD_MAX_RATIO))
            else {
                return ChunkResult::Damaged(format!(
                    "the chunk header claims {} bytes uncompressed from {} bytes of zstd data \
                     (at most {ZSTD_MAX_RATIO} times as many)",
                    h.uncompressed_size,
                    data.len()
                ));
            };
            buf.clear();
            buf.reserve(want);
            let dec = match dec {
                Some(d) => d,
                None => match zstd::bulk::Decompressor::new() {
                    Ok(d) => dec.insert(d),
                    Err(e) => return ChunkResult::Damaged(format!("zstd: {e}")),
                },
            };
            match dec.decompress_to_buffer(data, buf) {
                Ok(n) if n == want => &buf[..],
                Ok(n) => {
                    return ChunkResult::Damaged(format!("{n} bytes decompressed, {want} expected"))
                }
                Err(e) => return ChunkResult::Damaged(format!("zstd: {e}")),
            }
        }
        _ => {
            // other compressions (lz4): the mcap crate's chunk reader
            let rd = match ChunkReader::new(h.clone(), data) {
                Ok(r) => r,
                Err(e) => return ChunkResult::Damaged(e.to_string()),
            };
            for r in rd {
                match r {
                    Ok(r) => {
                        if let Some(x) = on_record(r) {
                            return x;
                        }
                    }
                    Err(e) => return ChunkResult::Damaged(e.to_string()),
                }
            }
            return ChunkResult::Done(out, local);
        }
    };
    let mut pos = 0usize;
    while pos < records.len() {
        if pos + 9 > records.len() {
            return ChunkResult::Damaged("a record header is cut".into());
        }
        let opcode = records[pos];
        let len = u64::from_le_bytes(records[pos + 1..pos + 9].try_into().expect("8 bytes"));
        let Some(end) = usize::try_from(len)
            .ok()
            .and_then(|l| (pos + 9).checked_add(l))
            .filter(|e| *e <= records.len())
        else {
            return ChunkResult::Damaged("a record is cut".into());
        };
        let body = &records[pos + 9..end];
        pos = end;
        if opcode != op::MESSAGE && opcode != op::CHANNEL {
            continue;
        }
        match mcap::parse_record(opcode, body) {
            Ok(r) => {
                if let Some(x) = on_record(r) {
                    return x;
                }
            }
            Err(e) => return ChunkResult::Damaged(e.to_string()),
        }
    }
    if let Some(g) = guard {
        ZSTD.with(|z| z.replace(g));
    }
    ChunkResult::Done(out, local)
}

/// Most bytes one byte of zstd data decompresses to: a block holds at most 128 KiB and takes at
/// least 4 bytes (an RLE block, a 3-byte header and the repeated byte).
const ZSTD_MAX_RATIO: usize = 32 * 1024;

type ZstdState = (Option<zstd::bulk::Decompressor<'static>>, Vec<u8>);

thread_local! {
    /// A zstd context and output buffer per thread, reused across chunks.
    static ZSTD: std::cell::RefCell<ZstdState> = const { std::cell::RefCell::new((None, Vec::new())) };
}

/// Chunks decompressed and parsed at once (per batch, in parallel).
const BATCH: usize = 16;

/// Hands every message to `f` (kind, log time in ns, JSON bytes), one `T` per chunk built in
/// parallel, and gives the `T`s to `sink` in file order. Messages outside chunks come last.
/// A damaged chunk ends the reading there: the reason goes into `truncated`.
pub fn process<T, F, S>(s: &mut Scan<'_>, f: F, mut sink: S) -> Result<(), MessageError>
where
    T: Default + Send,
    F: Fn(&mut T, Kind, u64, &[u8]) -> Result<(), MessageError> + Sync,
    S: FnMut(T),
{
    let mut global = s.kinds.clone();
    let chunks = std::mem::take(&mut s.chunks);
    let mut done = 0usize;
    'outer: for batch in chunks.chunks(BATCH) {
        let results: Vec<ChunkResult<T>> = batch
            .par_iter()
            .map(|(h, d)| run_chunk(h, d, &global, false, &f))
            .collect();
        for (i, r) in results.into_iter().enumerate() {
            let r = match r {
                ChunkResult::NeedsChannels => {
                    // the chunks before it are in `global` now: redo it in order
                    let (h, d) = &batch[i];
                    run_chunk(h, d, &global, true, &f)
                }
                r => r,
            };
            match r {
                ChunkResult::Done(t, chans) => {
                    global.extend(chans);
                    sink(t);
                    done += 1;
                }
                ChunkResult::Damaged(e) => {
                    s.truncated = Some(format!("chunk {} is damaged: {e}", done));
                    s.complete = false;
                    break 'outer;
                }
                ChunkResult::Parse(e) => return Err(e),
                ChunkResult::NeedsChannels => unreachable!("strict mode"),
            }
        }
    }
    s.chunks = chunks;
    let mut t = T::default();
    for m in &s.loose {
        let k = global.get(&m.channel).copied().unwrap_or(Kind::Other);
        f(&mut t, k, m.log_time, m.data)?;
    }
    sink(t);
    Ok(())
}

/// Which topics [`read_log`] parses (the others are skipped without parsing their JSON).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Topics {
    pub cycles: bool,
    pub poses: bool,
    pub events: bool,
}

impl Topics {
    /// Every topic.
    pub const ALL: Topics = Topics {
        cycles: true,
        poses: true,
        events: true,
    };
}

/// What a log file holds, every record parsed.
#[derive(Debug, Clone, Default)]
pub struct LogFile {
    pub path: PathBuf,
    /// The `vservo` metadata record.
    pub metadata: BTreeMap<String, String>,
    /// Attachments by name (`scenario.toml`, `reference.json`).
    pub attachments: BTreeMap<String, Vec<u8>>,
    /// Cycle records in file order.
    pub cycles: Vec<CycleRecord>,
    /// Camera poses with their log time (ns).
    pub poses: Vec<(u64, PoseInFrame)>,
    /// Events in file order.
    pub events: Vec<EventRecord>,
    /// The file ends with its footer and end magic (written by a clean finish).
    pub complete: bool,
    /// Why reading stopped before the end of a complete file, if it did.
    pub truncated: Option<String>,
}

/// The attachment `name` as text.
pub fn attachment_text(att: &BTreeMap<String, Vec<u8>>, name: &str) -> Option<String> {
    att.get(name)
        .map(|b| String::from_utf8_lossy(b).into_owned())
}

/// The scenario stored in a log's attachments, if there is one and it parses.
pub fn stored_scenario(
    att: &BTreeMap<String, Vec<u8>>,
    md: &BTreeMap<String, String>,
) -> Result<model::Scenario, ReadError> {
    let text = attachment_text(att, "scenario.toml").ok_or(ReadError::NoAttachment {
        name: "scenario.toml",
    })?;
    let origin = md
        .get("scenario_origin")
        .cloned()
        .unwrap_or_else(|| "scenario.toml (log attachment)".into());
    model::Scenario::from_toml_str(&text, &origin).map_err(ReadError::StoredScenario)
}

/// A metadata value parsed as JSON (numbers, arrays).
pub fn meta<T: serde::de::DeserializeOwned>(md: &BTreeMap<String, String>, key: &str) -> Option<T> {
    md.get(key).and_then(|v| serde_json::from_str(v).ok())
}

impl LogFile {
    /// The scenario stored in the log.
    pub fn scenario(&self) -> Result<model::Scenario, ReadError> {
        stored_scenario(&self.attachments, &self.metadata)
    }

    /// The reference stored in the log, if there is one and it parses.
    pub fn reference(&self) -> Result<model::Reference, ReadError> {
        let text = attachment_text(&self.attachments, "reference.json").ok_or(
            ReadError::NoAttachment {
                name: "reference.json",
            },
        )?;
        model::Reference::from_json(&text).map_err(ReadError::StoredReference)
    }
}

#[derive(Default)]
struct ChunkOut {
    cycles: Vec<CycleRecord>,
    poses: Vec<(u64, PoseInFrame)>,
    events: Vec<EventRecord>,
}

/// Reads the whole file into memory.
pub fn read_bytes(path: &Path) -> Result<Vec<u8>, ReadError> {
    std::fs::read(path).map_err(|error| ReadError::Io {
        path: path.to_path_buf(),
        error,
    })
}

/// Reads a log file with every record parsed (see the module docs). A file that is not MCAP at
/// all is an error, and so is a record over its schema's limits (more than
/// [`crate::record::MAX_FEATURES`] features, a text over [`crate::record::MAX_TEXT_BYTES`]):
/// the error names the topic, the log time, the field and the limit. A file cut short is read
/// to its last whole chunk and flagged in [`LogFile::truncated`].
pub fn read_log(path: &Path, topics: Topics) -> Result<LogFile, ReadError> {
    let buf = read_bytes(path)?;
    let mut log = read_log_bytes(&buf, topics).map_err(|e| e.in_file(path))?;
    log.path = path.to_path_buf();
    Ok(log)
}

/// [`read_log`] of a file's bytes in memory (`LogFile::path` left empty).
pub fn read_log_bytes(buf: &[u8], topics: Topics) -> Result<LogFile, ReadError> {
    let mut s = scan(buf)?;
    let mut log = LogFile::default();
    let parse = |out: &mut ChunkOut, k: Kind, t: u64, data: &[u8]| -> Result<(), MessageError> {
        match k {
            Kind::Cycle if topics.cycles => out.cycles.push(parse_message(TOPIC_CYCLE, t, data)?),
            Kind::Pose if topics.poses => out.poses.push((t, parse_message(TOPIC_POSE, t, data)?)),
            Kind::Event if topics.events => out.events.push(parse_message(TOPIC_EVENT, t, data)?),
            _ => {}
        }
        Ok(())
    };
    process(&mut s, parse, |c: ChunkOut| {
        log.cycles.extend(c.cycles);
        log.poses.extend(c.poses);
        log.events.extend(c.events);
    })?;
    log.metadata = std::mem::take(&mut s.metadata);
    log.attachments = std::mem::take(&mut s.attachments);
    log.complete = s.complete;
    log.truncated = s.truncated.take();
    Ok(log)
}
