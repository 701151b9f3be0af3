//! The roadmap file: a small hand-written binary format, little-endian throughout.
//!
//! ```text
//! offset  size        field
//! 0       8           magic "VSRMAP\r\n"
//! 8       4   u32     format version (roadmap::FORMAT_VERSION)
//! 12      32          roadmap key (SHA-256, see RoadmapKey::compute)
//! 44      8   u64     N (nodes parameter)
//! 52      8   u64     k (neighbours parameter)
//! 60      8   f64     range
//! 68      40  5 x f64 joint weights
//! 108     8   u64     seed
//! 116     24  3 x f64 build times: sampling, kNN, edges (s)
//! 140     40  5 x u64 samples drawn, candidate edges, IK states, checked states, threads
//! 180     8   u64     number of nodes n
//! 188     8   u64     number of edges m
//! 196     40 n        nodes: 5 x f64 joint angles (rad) each
//! ...     8 m         edges: 2 x u32 node indices (a < b), sorted
//! end-32  32          SHA-256 of every byte before it
//! ```
//!
//! Loading checks, in this order: the length, the magic, the version, the checksum, the sizes,
//! the key against the key expected for the scenario, and then every node (finite, inside the
//! joint limits) and edge (indices in range, `a < b`, sorted, no duplicates). Any failure is a
//! [`RoadmapFileError`] that says what is wrong; never a panic, never a plan on the wrong map.

use crate::roadmap::{BuildStats, Roadmap, RoadmapKey, RoadmapParams, FORMAT_VERSION};
use model::{Robot, Scene, Vec5, N_JOINTS};
use sha2::{Digest, Sha256};
use std::path::Path;

/// The file's first 8 bytes.
pub const MAGIC: &[u8; 8] = b"VSRMAP\r\n";
const HEADER: usize = 196;
const CHECKSUM: usize = 32;

/// A roadmap file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum RoadmapFileError {
    #[error("{path}: cannot read the roadmap file: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: cannot write the roadmap file: {source}")]
    Write {
        path: String,
        source: std::io::Error,
    },
    #[error("not a vservo roadmap file (bad magic bytes)")]
    Magic,
    #[error(
        "roadmap file format version {found}; this vservo reads version {expected} (rebuild it)"
    )]
    Version { found: u32, expected: u32 },
    #[error("roadmap file is truncated: {len} bytes, expected {expected}")]
    Truncated { len: usize, expected: usize },
    #[error("roadmap file is corrupt: the checksum does not match its contents")]
    Checksum,
    #[error(
        "roadmap file was built for another robot, scene or parameters (key {found}, this \
         scenario needs {expected}); rebuild it with `vservo roadmap build`"
    )]
    KeyMismatch { found: String, expected: String },
    #[error("roadmap file is inconsistent: {0}")]
    Invalid(String),
}

fn put_u32(b: &mut Vec<u8>, v: u32) {
    b.extend_from_slice(&v.to_le_bytes());
}
fn put_u64(b: &mut Vec<u8>, v: u64) {
    b.extend_from_slice(&v.to_le_bytes());
}
fn put_f64(b: &mut Vec<u8>, v: f64) {
    b.extend_from_slice(&v.to_le_bytes());
}

struct Reader<'a> {
    b: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let out: [u8; N] = self.b[self.at..self.at + N]
            .try_into()
            .expect("length checked");
        self.at += N;
        out
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.take())
    }
}

impl Roadmap {
    /// The file's bytes.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut b = Vec::with_capacity(HEADER + 40 * self.nodes.len() + 8 * self.edges.len() + 32);
        b.extend_from_slice(MAGIC);
        put_u32(&mut b, FORMAT_VERSION);
        b.extend_from_slice(&self.key.0);
        let p = &self.params;
        put_u64(&mut b, p.nodes as u64);
        put_u64(&mut b, p.neighbors as u64);
        put_f64(&mut b, p.range);
        for w in p.joint_weights {
            put_f64(&mut b, w);
        }
        put_u64(&mut b, p.seed);
        let s = &self.stats;
        for v in [s.sampling_s, s.knn_s, s.edges_s] {
            put_f64(&mut b, v);
        }
        for v in [
            s.samples_drawn,
            s.candidate_edges,
            s.ik_states,
            s.checked_states,
            s.threads,
        ] {
            put_u64(&mut b, v);
        }
        put_u64(&mut b, self.nodes.len() as u64);
        put_u64(&mut b, self.edges.len() as u64);
        debug_assert_eq!(b.len(), HEADER);
        for q in &self.nodes {
            for v in q.iter() {
                put_f64(&mut b, *v);
            }
        }
        for e in &self.edges {
            put_u32(&mut b, e[0]);
            put_u32(&mut b, e[1]);
        }
        let sum: [u8; 32] = Sha256::digest(&b).into();
        b.extend_from_slice(&sum);
        b
    }

    /// Writes the file (via a temporary file and a rename, so a reader never sees half a file).
    pub fn save(&self, path: &Path) -> Result<(), RoadmapFileError> {
        let err = |source| RoadmapFileError::Write {
            path: path.display().to_string(),
            source,
        };
        let tmp = path.with_extension(format!("tmp{}", std::process::id()));
        std::fs::write(&tmp, self.to_bytes()).map_err(err)?;
        std::fs::rename(&tmp, path).map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            err(e)
        })
    }

    /// Reads a roadmap file and checks it against the key of `robot`, `scene` and `params`.
    pub fn load(
        path: &Path,
        robot: &Robot,
        scene: &Scene,
        params: &RoadmapParams,
    ) -> Result<Roadmap, RoadmapFileError> {
        let bytes = std::fs::read(path).map_err(|source| RoadmapFileError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Roadmap::from_bytes(&bytes, robot, scene, params)
    }

    /// Parses and checks a roadmap file's bytes (see the module docs).
    pub fn from_bytes(
        bytes: &[u8],
        robot: &Robot,
        scene: &Scene,
        params: &RoadmapParams,
    ) -> Result<Roadmap, RoadmapFileError> {
        if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
            return Err(RoadmapFileError::Magic);
        }
        if bytes.len() < HEADER + CHECKSUM {
            return Err(RoadmapFileError::Truncated {
                len: bytes.len(),
                expected: HEADER + CHECKSUM,
            });
        }
        let mut r = Reader { b: bytes, at: 8 };
        let version = r.u32();
        if version != FORMAT_VERSION {
            return Err(RoadmapFileError::Version {
                found: version,
                expected: FORMAT_VERSION,
            });
        }
        // sizes first, so that a truncated file says so rather than "checksum"
        let (n, m) = {
            let mut rr = Reader {
                b: bytes,
                at: HEADER - 16,
            };
            (rr.u64(), rr.u64())
        };
        let expected = n
            .checked_mul(40)
            .and_then(|a| m.checked_mul(8).and_then(|b| a.checked_add(b)))
            .and_then(|a| a.checked_add((HEADER + CHECKSUM) as u64));
        match expected {
            Some(e) if e == bytes.len() as u64 => {}
            Some(e) if e > bytes.len() as u64 => {
                return Err(RoadmapFileError::Truncated {
                    len: bytes.len(),
                    expected: e as usize,
                })
            }
            _ => {
                // longer than announced, or absurd counts: the checksum decides what to say
                let (body, sum) = bytes.split_at(bytes.len() - CHECKSUM);
                let actual: [u8; 32] = Sha256::digest(body).into();
                if actual != sum {
                    return Err(RoadmapFileError::Checksum);
                }
                return Err(RoadmapFileError::Invalid(format!(
                    "{n} nodes and {m} edges do not fit a file of {} bytes",
                    bytes.len()
                )));
            }
        }
        let (body, sum) = bytes.split_at(bytes.len() - CHECKSUM);
        let actual: [u8; 32] = Sha256::digest(body).into();
        if actual != sum {
            return Err(RoadmapFileError::Checksum);
        }
        let key = RoadmapKey(r.take());
        let expected_key = RoadmapKey::compute(robot, scene, params);
        if key != expected_key {
            return Err(RoadmapFileError::KeyMismatch {
                found: key.hex(),
                expected: expected_key.hex(),
            });
        }
        let stored = RoadmapParams {
            nodes: r.u64() as usize,
            neighbors: r.u64() as usize,
            range: r.f64(),
            joint_weights: std::array::from_fn(|_| r.f64()),
            seed: r.u64(),
            // not stored: the key, checked above, covers them
            margins: params.margins,
        };
        if stored != *params {
            return Err(RoadmapFileError::Invalid(format!(
                "stored parameters {stored:?} differ from {params:?} under the same key"
            )));
        }
        let stats = BuildStats {
            sampling_s: r.f64(),
            knn_s: r.f64(),
            edges_s: r.f64(),
            samples_drawn: r.u64(),
            candidate_edges: r.u64(),
            ik_states: r.u64(),
            checked_states: r.u64(),
            threads: r.u64(),
        };
        r.at = HEADER;
        let n = n as usize;
        let m = m as usize;
        if n != params.nodes {
            return Err(RoadmapFileError::Invalid(format!(
                "{n} nodes stored for N = {}",
                params.nodes
            )));
        }
        let mut nodes = Vec::with_capacity(n);
        for i in 0..n {
            let q = Vec5::from_fn(|_, _| r.f64());
            if q.iter().any(|v| !v.is_finite()) || !robot.within_limits(&q) {
                return Err(RoadmapFileError::Invalid(format!(
                    "node {i} is not a configuration inside the joint limits"
                )));
            }
            nodes.push(q);
        }
        let mut edges = Vec::with_capacity(m);
        for k in 0..m {
            let e = [r.u32(), r.u32()];
            if !(e[0] < e[1] && (e[1] as usize) < n) {
                return Err(RoadmapFileError::Invalid(format!(
                    "edge {k} ({}, {}) is not a pair of node indices a < b < {n}",
                    e[0], e[1]
                )));
            }
            if edges.last().is_some_and(|p: &[u32; 2]| *p >= e) {
                return Err(RoadmapFileError::Invalid(format!(
                    "edge {k} is out of order or repeated"
                )));
            }
            edges.push(e);
        }
        debug_assert_eq!(r.at, bytes.len() - CHECKSUM);
        debug_assert_eq!(N_JOINTS, 5);
        Ok(Roadmap::from_parts(
            robot,
            params.clone(),
            key,
            nodes,
            edges,
            stats,
        ))
    }
}
