//! Per-sequence checkpoints: a run that is interrupted (pre-empted, killed, out of time)
//! resumes where it stopped.
//!
//! While a run works, every finished sequence is appended to `.datagen.checkpoint.jsonl` in
//! the output folder and flushed to disk: a first line with the run's fingerprint (the SHA-256
//! of every setting that changes a row: plant, backend, solid mesh and increments, plan,
//! samples, seed, shard), then one line per sequence `{"seq":3,"rows":[[x_k,u_k,x_next],...],
//! "lost":null}` with the angles in radians (shortest round-trip floats, so a resumed row has
//! the same bits). A run started with the same settings reads the finished sequences back and
//! runs only the others; the file is removed once the dataset is written. A checkpoint of
//! other settings is an error (remove it to start over), never mixed in. A last line cut short
//! by the interruption is dropped.

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use serde::{Deserialize, Serialize};

use crate::dataset::{sha256_hex, LostSequence, Triplet};
use crate::job::{GenerateConfig, SequenceResult, Shard};
use crate::DatagenError;

/// File name of the checkpoint inside the output folder.
pub const CHECKPOINT_FILE: &str = ".datagen.checkpoint.jsonl";

/// Environment variable (a test hook): abort the process, as a pre-emption would, right after
/// this many sequences have been checkpointed.
pub const FAULT_ABORT_AFTER: &str = "DATAGEN_FAULT_ABORT_AFTER";

#[derive(Serialize, Deserialize)]
struct Header {
    fingerprint: String,
}

#[derive(Serialize, Deserialize)]
struct Record {
    seq: usize,
    rows: Vec<[f64; 3]>,
    lost: Option<LostSequence>,
}

/// The settings that change a row, hashed: what a checkpoint must match to be resumed.
pub fn fingerprint(cfg: &GenerateConfig, shard: Option<Shard>) -> String {
    let mut c = cfg.clone();
    c.out = PathBuf::new();
    c.threads = 0;
    c.solid.threads = 1;
    c.solid.work_dir = None;
    c.solid.keep_files = false;
    c.solid.ccx = String::new();
    c.solid.timeout_s = 0.0;
    // The history column is computed from the rows when they are written.
    c.history_column = false;
    let text = format!(
        "{}\nshard {:?}",
        serde_json::to_string(&c).unwrap_or_default(),
        shard.map(|s| (s.index, s.count))
    );
    sha256_hex(text.as_bytes())
}

/// An open checkpoint: the sequences it already holds, and the file new ones are added to.
pub struct Checkpoint {
    path: PathBuf,
    file: Mutex<std::fs::File>,
    /// Sequences finished by an earlier, interrupted run.
    pub done: BTreeMap<usize, SequenceResult>,
    written: Mutex<usize>,
    abort_after: Option<usize>,
}

impl Checkpoint {
    /// Opens (or starts) the checkpoint of the run `fingerprint` in `dir`.
    pub fn open(dir: &Path, fingerprint: &str) -> Result<Self, DatagenError> {
        let path = dir.join(CHECKPOINT_FILE);
        let io = |e: std::io::Error| DatagenError::Io {
            path: path.clone(),
            reason: e.to_string(),
        };
        let mut done = BTreeMap::new();
        let mut keep = 0;
        if let Ok(text) = std::fs::read_to_string(&path) {
            let mut lines = text.split_inclusive('\n');
            let header = lines.next().unwrap_or_default();
            let h: Option<Header> = serde_json::from_str(header.trim()).ok();
            match &h {
                Some(h) if h.fingerprint == fingerprint => {}
                Some(_) => {
                    return Err(DatagenError::Io {
                        path: path.clone(),
                        reason: "a checkpoint of a run with other settings (plant, backend, \
                                 plan, samples, seed or shard); remove it to start over, or \
                                 resume with the settings that made it"
                            .into(),
                    })
                }
                None => {}
            }
            if header.ends_with('\n') && h.is_some() {
                keep = header.len();
                for (i, line) in lines.enumerate() {
                    // A line without its newline was cut short by the interruption.
                    if !line.ends_with('\n') {
                        break;
                    }
                    let r: Record =
                        serde_json::from_str(line.trim()).map_err(|e| DatagenError::Data {
                            path: path.clone(),
                            line: i + 2,
                            reason: e.to_string(),
                        })?;
                    let rows = r
                        .rows
                        .iter()
                        .enumerate()
                        .map(|(step, v)| Triplet {
                            seq: r.seq,
                            step,
                            x_k: v[0],
                            u_k: v[1],
                            x_next: v[2],
                            loaded_max: None,
                        })
                        .collect();
                    done.insert(r.seq, SequenceResult { rows, lost: r.lost });
                    keep += line.len();
                }
            }
        }
        let mut file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .read(true)
            .write(true)
            .open(&path)
            .map_err(io)?;
        // Drop a torn last line (or a torn header) before appending.
        file.set_len(keep as u64).map_err(io)?;
        if keep == 0 {
            let h = serde_json::to_string(&Header {
                fingerprint: fingerprint.to_string(),
            })
            .map_err(|e| io(std::io::Error::other(e)))?;
            file.write_all(format!("{h}\n").as_bytes()).map_err(io)?;
        }
        use std::io::Seek as _;
        file.seek(std::io::SeekFrom::End(0)).map_err(io)?;
        file.sync_data().map_err(io)?;
        let abort_after = std::env::var(FAULT_ABORT_AFTER)
            .ok()
            .and_then(|v| v.parse().ok());
        Ok(Self {
            path,
            file: Mutex::new(file),
            done,
            written: Mutex::new(0),
            abort_after,
        })
    }

    /// Appends a finished sequence and flushes it to disk.
    pub fn record(&self, seq: usize, r: &SequenceResult) -> Result<(), DatagenError> {
        let rec = Record {
            seq,
            rows: r.rows.iter().map(|t| [t.x_k, t.u_k, t.x_next]).collect(),
            lost: r.lost.clone(),
        };
        let line = serde_json::to_string(&rec).map_err(|e| DatagenError::Io {
            path: self.path.clone(),
            reason: e.to_string(),
        })? + "\n";
        let io = |e: std::io::Error| DatagenError::Io {
            path: self.path.clone(),
            reason: e.to_string(),
        };
        {
            let mut f = self.file.lock().unwrap_or_else(|p| p.into_inner());
            f.write_all(line.as_bytes()).map_err(io)?;
            f.sync_data().map_err(io)?;
        }
        let mut n = self.written.lock().unwrap_or_else(|p| p.into_inner());
        *n += 1;
        if self.abort_after.is_some_and(|k| *n >= k) {
            std::process::abort();
        }
        Ok(())
    }

    /// Removes the file (the dataset is written).
    pub fn finish(self) {
        let _ = std::fs::remove_file(&self.path);
    }
}
