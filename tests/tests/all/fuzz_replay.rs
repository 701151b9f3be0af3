//! The fuzz corpora and regression inputs (`fuzz/corpus/<target>/`, `fuzz/regressions/<target>/`)
//! replayed through the fuzz targets' own entry functions (`tests::fuzz`), so CI checks every
//! kept input without building a fuzzer (fuzz/README.md).

use super::support::tools::{plain_record, run_info, write_log};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// A target's name and entry.
type Target = (&'static str, fn(&[u8]));

const TARGETS: [Target; 4] = [
    ("scenario", tests::fuzz::scenario),
    ("roadmap", tests::fuzz::roadmap),
    ("reference", tests::fuzz::reference),
    ("mcap", tests::fuzz::mcap),
];

fn fuzz_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fuzz")
}

fn files(dir: &Path) -> Vec<PathBuf> {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut v: Vec<PathBuf> = rd
        .map(|e| e.expect("a directory entry").path())
        .filter(|p| p.is_file())
        .collect();
    v.sort();
    v
}

#[test]
fn every_fuzz_corpus_file_and_regression_input_passes_its_target() {
    let mut replayed = 0;
    for (target, entry) in TARGETS {
        let corpus = files(&fuzz_dir().join("corpus").join(target));
        assert!(!corpus.is_empty(), "fuzz/corpus/{target} is empty");
        let regressions = files(&fuzz_dir().join("regressions").join(target));
        for f in corpus.iter().chain(&regressions) {
            let data = std::fs::read(f).unwrap();
            if let Err(e) = std::panic::catch_unwind(|| entry(&data)) {
                let msg = e
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default();
                panic!("{}: the {target} entry panicked: {msg}", f.display());
            }
            replayed += 1;
        }
    }
    assert!(replayed >= 4);
}

#[test]
fn the_fuzz_seeds_are_accepted_by_their_readers() {
    // a seed the reader refuses would leave the fuzzer outside the code after the checks
    let (sc, p, _) = tests::fuzz::roadmap_context();
    let seed = std::fs::read(fuzz_dir().join("corpus/roadmap/thesis-visibility-16.prm")).unwrap();
    let map = planner::Roadmap::from_bytes(&seed, &sc.robot, &sc.scene, p).unwrap();
    assert_eq!(map.len(), tests::fuzz::ROADMAP_NODES);
    assert!(!map.edges.is_empty());
    for name in [
        "thesis-visibility-regulation.json",
        "thesis-visibility-3-segments.json",
    ] {
        let text = std::fs::read_to_string(fuzz_dir().join("corpus/reference").join(name)).unwrap();
        let r = model::Reference::from_json(&text).unwrap();
        daemon::reference::from_model(&r).unwrap();
    }
    let log = runlog::reader::read_log(
        &fuzz_dir().join("corpus/mcap/lockstep-20-cycles.mcap"),
        runlog::reader::Topics::ALL,
    )
    .unwrap();
    assert_eq!(log.cycles.len(), 20);
    assert!(log.complete);
    log.scenario().unwrap();
    log.reference().unwrap();
}

#[test]
fn a_zstd_chunk_claiming_more_than_2e63_bytes_is_read_as_damaged_without_allocating() {
    // found by the mcap target: the reader reserved the header's uncompressed size and panicked
    // with "capacity overflow"
    let f = fuzz_dir().join("regressions/mcap/zstd-chunk-claims-2e63-bytes.mcap");
    let log =
        runlog::reader::read_log_bytes(&std::fs::read(f).unwrap(), runlog::reader::Topics::ALL)
            .unwrap();
    let why = log.truncated.expect("flagged");
    assert!(
        why.contains("claims 10088063165309919618 bytes uncompressed"),
        "{why}"
    );
    assert!(!log.complete);
    assert!(!log.cycles.is_empty(), "the chunks before it are read");
}

#[test]
fn an_attachment_shorter_than_its_header_is_read_as_damaged() {
    // found by the mcap target: mcap 0.26's parse_record sliced past the record and panicked
    let f = fuzz_dir().join("regressions/mcap/attachment-shorter-than-its-header.mcap");
    let log =
        runlog::reader::read_log_bytes(&std::fs::read(f).unwrap(), runlog::reader::Topics::ALL)
            .unwrap();
    let why = log.truncated.expect("flagged");
    assert!(
        why.contains("the attachment is shorter than its header"),
        "{why}"
    );
    assert!(!log.complete);
}

/// Writes the MCAP seeds: 20 records in two chunks with the daemon's writer, the same file cut
/// inside its second chunk, and 3 records unchunked and uncompressed (mcap's writer).
/// `cargo test -p tests -- --ignored fuzz_replay::write_the_mcap_seeds`.
#[test]
#[ignore = "writes fuzz/corpus/mcap; run by hand when the log format changes"]
fn write_the_mcap_seeds() {
    let out = fuzz_dir().join("corpus/mcap");
    std::fs::create_dir_all(&out).unwrap();
    let sc = model::Scenario::resolve("thesis-visibility").unwrap();
    let r = harness::regulation_reference(&sc, &sc.q_goal).unwrap();
    let json = r.to_json();
    let dir = super::support::tmpdir("fuzz-seeds");
    let records: Vec<_> = (0..20).map(|c| plain_record(&sc, c)).collect();
    let events = [runlog::record::EventRecord {
        t_s: 0.0,
        cycle: 0,
        event: runlog::EventKind::Start,
        detail: "seed".into(),
    }];
    let path = write_log(
        &dir,
        run_info(&sc, &json, "lockstep"),
        &records,
        &events,
        10,
        Duration::from_millis(50),
    );
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(out.join("lockstep-20-cycles.mcap"), &bytes).unwrap();
    std::fs::write(out.join("lockstep-cut.mcap"), &bytes[..bytes.len() * 3 / 4]).unwrap();

    let mut buf = std::io::Cursor::new(Vec::new());
    let mut w = mcap::WriteOptions::new()
        .compression(None)
        .use_chunks(false)
        .create(&mut buf)
        .unwrap();
    let ch = w
        .add_channel(0, runlog::record::TOPIC_CYCLE, "json", &Default::default())
        .unwrap();
    for (i, rec) in records.iter().take(3).enumerate() {
        let data = serde_json::to_vec(rec).unwrap();
        let h = mcap::records::MessageHeader {
            channel_id: ch,
            sequence: i as u32,
            log_time: i as u64,
            publish_time: i as u64,
        };
        w.write_to_known_channel(&h, &data).unwrap();
    }
    w.finish().unwrap();
    drop(w);
    std::fs::write(out.join("unchunked-3-cycles.mcap"), buf.into_inner()).unwrap();
}
