//! The dataset on disk: `triplets.csv` (header `seq,step,x_k_rad,u_k_rad,x_next_rad`, one row
//! per bend, ordered by `(seq, step)`; optionally a sixth column `loaded_max_k_rad`, the
//! webbing's plastic history) and `meta.json` (how it was made, and the SHA-256 of the CSV).
//! Reading validates everything; writing is atomic.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use fe_plant::{Backend, PlantConfig, SolidMesh};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::plan::SamplingPlan;
use crate::DatagenError;

/// The CSV header, exactly.
pub const CSV_HEADER: &str = "seq,step,x_k_rad,u_k_rad,x_next_rad";
/// The header of a dataset with the history column ([`Triplet::loaded_max`]), exactly.
pub const CSV_HEADER_HISTORY: &str = "seq,step,x_k_rad,u_k_rad,x_next_rad,loaded_max_k_rad";
/// File name of the triplets inside a dataset folder.
pub const CSV_FILE: &str = "triplets.csv";
/// File name of the metadata inside a dataset folder.
pub const META_FILE: &str = "meta.json";

/// One bend: `(x[k], u[k], x[k+1])` of step `step` of sequence `seq` \[rad\].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Triplet {
    /// Sequence index (one virgin webbing per sequence).
    pub seq: usize,
    /// Bend index within the sequence, from 0.
    pub step: usize,
    /// Pre-bending angle `x[k]` \[rad\].
    pub x_k: f64,
    /// Bending input `u[k]` \[rad\].
    pub u_k: f64,
    /// Post-springback angle `x[k+1]` \[rad\].
    pub x_next: f64,
    /// The webbing's plastic history before this bend, when the file records it (column
    /// `loaded_max_k_rad`): its largest loaded angle so far, `h[k] = max(0, max_{j<k} (x[j] +
    /// u[j]))` \[rad\], 0 for a virgin webbing (signed in the bending direction).
    pub loaded_max: Option<f64>,
}

/// Fills [`Triplet::loaded_max`] of every row by replaying its sequence from the flat, virgin
/// webbing, `h[0] = 0`, `h[k+1] = max(h[k], x[k] + u[k])`: what datagen's sequences (which
/// start flat at step 0) write as the history column.
pub fn add_history(rows: &mut [Triplet]) {
    let h = replayed(rows);
    for (r, h) in rows.iter_mut().zip(h) {
        r.loaded_max = Some(h);
    }
}

/// The largest loaded angle before each row, each sequence replayed from 0 at its step 0.
fn replayed(rows: &[Triplet]) -> Vec<f64> {
    let mut h = 0.0f64;
    rows.iter()
        .map(|r| {
            if r.step == 0 {
                h = 0.0;
            }
            let before = h;
            h = h.max(r.x_k + r.u_k);
            before
        })
        .collect()
}

/// A sequence that ended early because the FE plant failed on one of its bends.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LostSequence {
    /// Sequence index.
    pub seq: usize,
    /// The bend that failed (rows before it are kept).
    pub step: usize,
    /// Planned bends of the sequence.
    pub planned: usize,
    /// The plant's error.
    pub error: String,
}

/// Which part of the run a dataset folder holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ShardInfo {
    /// Shard number K, from 1.
    pub index: usize,
    /// Number of shards N.
    pub count: usize,
    /// First sequence of the shard.
    pub first_seq: usize,
    /// One past the last sequence of the shard.
    pub end_seq: usize,
}

/// How a solid dataset's plant was run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SolidMeta {
    /// Element divisions.
    pub mesh: SolidMesh,
    /// Largest-increment count of a loading step.
    pub loading_increments: usize,
    /// Increments of a release step.
    pub release_increments: usize,
    /// The CalculiX version that ran.
    pub ccx_version: String,
}

fn is_beam(b: &Backend) -> bool {
    *b == Backend::Beam
}

/// `meta.json`: everything that made the dataset, and its checksum.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Meta {
    /// Always `"datagen"`.
    pub generator: String,
    /// Version of the datagen crate.
    pub version: String,
    /// The plant: material, geometry, mesh, fibers, gripper kinematics, solver (SI units).
    pub plant: PlantConfig,
    /// Which model bent it (written only for `solid`: a beam dataset's file is unchanged).
    #[serde(default, skip_serializing_if = "is_beam")]
    pub backend: Backend,
    /// The solid's settings (solid datasets only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solid: Option<SolidMeta>,
    /// The named material grade whose constants the plant has (`fe_plant::Grade` id), or
    /// `null` for custom constants.
    #[serde(default)]
    pub material: Option<String>,
    /// Gardiner constant `c = S L/(E t)` of the plant \[rad\].
    pub gardiner_c_rad: f64,
    /// The sampling plan.
    pub plan: SamplingPlan,
    /// Triplets requested for the whole run.
    pub samples: usize,
    /// Master seed.
    pub seed: u64,
    /// Sequences of the whole run.
    pub sequences: usize,
    /// The part of the run in this folder (`null` for a whole run or a merge).
    pub shard: Option<ShardInfo>,
    /// Rows in the CSV.
    pub rows: usize,
    /// Sequences cut short by an FE failure.
    pub lost: Vec<LostSequence>,
    /// Worker threads the run used (for a merge: the largest of the shards). Not written to
    /// meta.json, like the wall time: a regenerated dataset is byte-identical, its metadata
    /// included; the run prints both. Read (and ignored) from files that have them.
    #[serde(default, skip_serializing)]
    pub threads: usize,
    /// Wall time of the run \[s\] (for a merge: the sum of the shards'); not written.
    #[serde(default, skip_serializing)]
    pub wall_time_s: f64,
    /// SHA-256 of `triplets.csv`, lower-case hex.
    pub csv_sha256: String,
    /// Whether the CSV has the history column `loaded_max_k_rad` (written only when it has).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub history_column: bool,
}

/// Lower-case hex SHA-256 of `bytes`.
pub fn sha256_hex(bytes: &[u8]) -> String {
    let digest = Sha256::digest(bytes);
    let mut s = String::with_capacity(64);
    for b in digest.iter() {
        let _ = write!(s, "{b:02x}");
    }
    s
}

/// Each row's plastic history [`Triplet::loaded_max`] \[rad\]: the file's column, or, without
/// it, each sequence replayed from the flat virgin webbing ([`add_history`]). `Err(i)`: row `i`
/// (0-based) has no known history, the column absent and its sequence not starting flat at
/// step 0 or not continuing bend by bend (data from elsewhere).
pub fn histories(rows: &[Triplet]) -> Result<Vec<f64>, usize> {
    if let Some(h) = rows
        .iter()
        .map(|r| r.loaded_max)
        .collect::<Option<Vec<_>>>()
    {
        return Ok(h);
    }
    for (i, r) in rows.iter().enumerate() {
        let known = match i.checked_sub(1).map(|j| &rows[j]) {
            Some(p) if p.seq == r.seq => r.step == p.step + 1 && r.x_k == p.x_next,
            _ => r.step == 0 && r.x_k == 0.0,
        };
        if !known {
            return Err(i);
        }
    }
    Ok(replayed(rows))
}

/// The CSV text of `rows` (Rust's shortest round-trip float format: reading it back gives the
/// same bits), with the history column `loaded_max_k_rad` when every row carries one.
pub fn csv_bytes(rows: &[Triplet]) -> Vec<u8> {
    let history = !rows.is_empty() && rows.iter().all(|r| r.loaded_max.is_some());
    let mut w = csv::Writer::from_writer(Vec::with_capacity(80 * (rows.len() + 1)));
    let header = if history {
        CSV_HEADER_HISTORY
    } else {
        CSV_HEADER
    };
    // Writing to a Vec cannot fail.
    let _ = w.write_record(header.split(','));
    for r in rows {
        let mut rec = vec![
            r.seq.to_string(),
            r.step.to_string(),
            r.x_k.to_string(),
            r.u_k.to_string(),
            r.x_next.to_string(),
        ];
        if let (true, Some(h)) = (history, r.loaded_max) {
            rec.push(h.to_string());
        }
        let _ = w.write_record(rec);
    }
    w.into_inner().unwrap_or_default()
}

fn io_err(path: &Path, e: std::io::Error) -> DatagenError {
    DatagenError::Io {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

fn bad_data(path: &Path, line: usize, reason: String) -> DatagenError {
    DatagenError::Data {
        path: path.to_path_buf(),
        line,
        reason,
    }
}

/// How much of a dataset's structure to check.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Checks {
    /// The file format: the header (five columns, or six with `loaded_max_k_rad`), as many
    /// fields per row, integers and finite floats, rows strictly ordered by `(seq, step)`.
    /// What any triplet dataset (measured, from another code) satisfies.
    Format,
    /// The format, and the physics that holds without knowing the plant: a bend releases
    /// between its start and its loaded angle, `x_k - tol <= x_next <= x_k + u + tol`
    /// (mirrored for `u < 0`), where `tol = tol_rad + ANGLE_TOL_REL_PIVOT |u|` allows a
    /// measurement error of up to `tol_rad` and the pivot gripper's re-yield drift. What
    /// measured data, or data from another code, is held to when no `meta.json` names its
    /// plant.
    Measured {
        /// The measurement tolerance \[rad\].
        tol_rad: f64,
    },
    /// The format, and what datagen's sequences satisfy: steps count up from 0 in each
    /// sequence, each sequence starts at the flat webbing (`x_k = 0`), every `x_k` equals
    /// the previous row's `x_next`, and a history column equals the sequence's replay
    /// ([`add_history`]).
    Generated,
}

/// The physics of one generated row: the FE plant releases a forward bend between its start
/// and its loaded angle, `x_k - tol <= x_next <= x_k + u + tol` (mirrored for `u < 0`), with
/// the plant's own bound `tol = ANGLE_TOL_ABS + ANGLE_TOL_REL_PIVOT |u|` (the looser of its
/// two gripper modes). Measured data from elsewhere is held to the same range with its
/// measurement tolerance `tol_abs` in place of the plant's `ANGLE_TOL_ABS`
/// ([`Checks::Measured`]).
fn check_released_range(
    path: &Path,
    line: usize,
    t: &Triplet,
    tol_abs: f64,
) -> Result<(), DatagenError> {
    use fe_plant::plant::ANGLE_TOL_REL_PIVOT;
    let tol = tol_abs + ANGLE_TOL_REL_PIVOT * t.u_k.abs();
    let (lo, hi) = if t.u_k >= 0.0 {
        (t.x_k, t.x_k + t.u_k)
    } else {
        (t.x_k + t.u_k, t.x_k)
    };
    if t.x_next >= lo - tol && t.x_next <= hi + tol {
        return Ok(());
    }
    Err(bad_data(
        path,
        line,
        format!(
            "released-angle-range: x_next_rad = {} outside [x_k, x_k + u_k] = [{lo}, {hi}] \
             (tolerance {tol:e} rad): no bend of a webbing releases there",
            t.x_next
        ),
    ))
}

/// The plan's cap on every row of a dataset it generated: a draw whose loaded angle
/// `|x_k + u_k|` would pass `max_loaded_deg` is redrawn inside it, so no row can lie beyond it
/// by more than the plant's own release tolerance at the cap (a webbing that sprang back a
/// hair past the cap is bent by 0 there).
fn check_loaded_cap(
    path: &Path,
    rows: &[Triplet],
    plan: &crate::plan::SamplingPlan,
) -> Result<(), DatagenError> {
    use fe_plant::plant::{ANGLE_TOL_ABS, ANGLE_TOL_REL_PIVOT};
    let cap = plan.max_loaded_deg.to_radians();
    let tol = ANGLE_TOL_ABS + ANGLE_TOL_REL_PIVOT * cap;
    match rows.iter().position(|r| (r.x_k + r.u_k).abs() > cap + tol) {
        None => Ok(()),
        Some(i) => {
            let r = rows[i];
            Err(bad_data(
                path,
                i + 2,
                format!(
                    "loaded-angle-cap: x_k + u_k = {} rad, beyond the plan's max_loaded_deg = {} \
                     ({cap} rad): the plan that made these data never draws such a bend",
                    r.x_k + r.u_k,
                    plan.max_loaded_deg
                ),
            ))
        }
    }
}

/// Parses and validates CSV text written by datagen (see [`Checks::Generated`]). Errors carry
/// the line number (1 = header).
pub fn parse_csv(path: &Path, bytes: &[u8]) -> Result<Vec<Triplet>, DatagenError> {
    parse_csv_with(path, bytes, Checks::Generated)
}

/// Parses and validates triplet CSV text with the given [`Checks`]. Errors carry the line
/// number (1 = header).
pub fn parse_csv_with(
    path: &Path,
    bytes: &[u8],
    checks: Checks,
) -> Result<Vec<Triplet>, DatagenError> {
    let mut rdr = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .from_reader(bytes);
    let mut rows: Vec<Triplet> = Vec::new();
    let mut header_seen = false;
    let mut fields = 5;
    // The history a generated sequence's replay gives the next row.
    let mut replay = 0.0f64;
    for rec in rdr.records() {
        let rec = rec.map_err(|e| {
            let line = e.position().map_or(0, |p| p.line() as usize);
            bad_data(path, line, e.to_string())
        })?;
        let line = rec.position().map_or(0, |p| p.line() as usize);
        if !header_seen {
            let got: Vec<&str> = rec.iter().collect();
            let got = got.join(",");
            fields = match got.as_str() {
                CSV_HEADER => 5,
                CSV_HEADER_HISTORY => 6,
                _ => {
                    return Err(bad_data(
                        path,
                        line,
                        format!(
                            "header must be `{CSV_HEADER}` (or `{CSV_HEADER_HISTORY}`), got `{got}`"
                        ),
                    ))
                }
            };
            header_seen = true;
            continue;
        }
        if rec.len() != fields {
            return Err(bad_data(
                path,
                line,
                format!("expected {fields} fields, got {}", rec.len()),
            ));
        }
        let int = |i: usize, name: &str| -> Result<usize, DatagenError> {
            rec[i].trim().parse::<usize>().map_err(|_| {
                bad_data(
                    path,
                    line,
                    format!("{name} must be a non-negative integer, got `{}`", &rec[i]),
                )
            })
        };
        let float = |i: usize, name: &str| -> Result<f64, DatagenError> {
            let v: f64 = rec[i].trim().parse().map_err(|_| {
                bad_data(path, line, format!("{name} is not a number: `{}`", &rec[i]))
            })?;
            if !v.is_finite() {
                return Err(bad_data(path, line, format!("{name} is not finite: {v}")));
            }
            Ok(v)
        };
        let t = Triplet {
            seq: int(0, "seq")?,
            step: int(1, "step")?,
            x_k: float(2, "x_k_rad")?,
            u_k: float(3, "u_k_rad")?,
            x_next: float(4, "x_next_rad")?,
            loaded_max: if fields == 6 {
                Some(float(5, "loaded_max_k_rad")?)
            } else {
                None
            },
        };
        // A bend angle beyond half a turn is no webbing's: most likely degrees in a rad column.
        for (name, v) in [
            ("x_k_rad", t.x_k),
            ("u_k_rad", t.u_k),
            ("x_next_rad", t.x_next),
            ("loaded_max_k_rad", t.loaded_max.unwrap_or(0.0)),
        ] {
            if v.abs() > std::f64::consts::PI {
                return Err(bad_data(
                    path,
                    line,
                    format!("{name} = {v} is beyond +-pi rad (+-180 deg); angles are in radians"),
                ));
            }
        }
        let generated = checks == Checks::Generated;
        match rows.last() {
            Some(p) if (t.seq, t.step) <= (p.seq, p.step) => {
                return Err(bad_data(
                    path,
                    line,
                    format!(
                        "(seq, step) = ({}, {}) after ({}, {}): rows must be strictly ordered by (seq, step)",
                        t.seq, t.step, p.seq, p.step
                    ),
                ));
            }
            _ if !generated => {}
            Some(p) if t.seq == p.seq => {
                if t.step != p.step + 1 {
                    return Err(bad_data(
                        path,
                        line,
                        format!(
                            "sequence {}: step {} follows step {} (steps must count up by one)",
                            t.seq, t.step, p.step
                        ),
                    ));
                }
                if t.x_k != p.x_next {
                    return Err(bad_data(
                        path,
                        line,
                        format!(
                            "sequence {}: x_k_rad = {} differs from the previous row's x_next_rad = {}",
                            t.seq, t.x_k, p.x_next
                        ),
                    ));
                }
            }
            _ => {
                if t.step != 0 {
                    return Err(bad_data(
                        path,
                        line,
                        format!("sequence {} starts at step {}, not 0", t.seq, t.step),
                    ));
                }
                if t.x_k != 0.0 {
                    return Err(bad_data(
                        path,
                        line,
                        format!(
                            "sequence {} starts at x_k_rad = {}, not at the flat webbing (0)",
                            t.seq, t.x_k
                        ),
                    ));
                }
            }
        }
        if let Checks::Measured { tol_rad } = checks {
            check_released_range(path, line, &t, tol_rad)?;
        }
        if generated {
            check_released_range(path, line, &t, fe_plant::plant::ANGLE_TOL_ABS)?;
            if t.step == 0 {
                replay = 0.0;
            }
            if let Some(h) = t.loaded_max {
                if h != replay {
                    return Err(bad_data(
                        path,
                        line,
                        format!(
                            "loaded_max_k_rad = {h} differs from the sequence's largest loaded angle so far, {replay} (the maximum of 0 and every earlier x_k_rad + u_k_rad)"
                        ),
                    ));
                }
            }
            replay = replay.max(t.x_k + t.u_k);
        }
        rows.push(t);
    }
    if !header_seen {
        return Err(bad_data(
            path,
            1,
            format!("empty file: expected the header `{CSV_HEADER}`"),
        ));
    }
    Ok(rows)
}

/// Reads and validates a triplets CSV file written by datagen (see [`parse_csv`]).
pub fn read_csv(path: &Path) -> Result<Vec<Triplet>, DatagenError> {
    read_csv_with(path, Checks::Generated)
}

/// Reads and validates a triplets CSV file with the given [`Checks`] (use
/// [`Checks::Format`] for data from elsewhere).
pub fn read_csv_with(path: &Path, checks: Checks) -> Result<Vec<Triplet>, DatagenError> {
    let bytes = std::fs::read(path).map_err(|e| io_err(path, e))?;
    parse_csv_with(path, &bytes, checks)
}

/// A dataset read from its folder and checked against its metadata.
#[derive(Debug, Clone)]
pub struct Dataset {
    /// The rows, ordered by `(seq, step)`.
    pub rows: Vec<Triplet>,
    /// The metadata.
    pub meta: Meta,
    /// The folder.
    pub dir: PathBuf,
}

/// Reads `meta.json`.
pub fn read_meta(dir: &Path) -> Result<Meta, DatagenError> {
    let path = dir.join(META_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| io_err(&path, e))?;
    serde_json::from_str(&text).map_err(|e| DatagenError::Data {
        path: path.clone(),
        line: e.line(),
        reason: e.to_string(),
    })
}

/// Reads the dataset in `dir` and checks it: the CSV (see [`parse_csv`]), its SHA-256 and row
/// count against `meta.json`, and that every sequence lies in the run (or the shard).
pub fn load(dir: &Path) -> Result<Dataset, DatagenError> {
    let meta = read_meta(dir)?;
    let path = dir.join(CSV_FILE);
    let bytes = std::fs::read(&path).map_err(|e| io_err(&path, e))?;
    let rows = parse_csv(&path, &bytes)?;
    let sum = sha256_hex(&bytes);
    if sum != meta.csv_sha256 {
        return Err(DatagenError::Data {
            path: path.clone(),
            line: 0,
            reason: format!(
                "SHA-256 {sum} does not match csv_sha256 {} in {META_FILE}: the file was changed",
                meta.csv_sha256
            ),
        });
    }
    check_loaded_cap(&path, &rows, &meta.plan)?;
    let has_history = rows.first().is_some_and(|r| r.loaded_max.is_some());
    if !rows.is_empty() && has_history != meta.history_column {
        return Err(DatagenError::Data {
            path: path.clone(),
            line: 1,
            reason: format!(
                "the header {} the history column loaded_max_k_rad but {META_FILE} says history_column = {}",
                if has_history { "has" } else { "lacks" },
                meta.history_column
            ),
        });
    }
    let c = meta.plant.gardiner_c();
    let agrees = (meta.gardiner_c_rad - c).abs() <= 1e-9 * c.abs();
    if !agrees {
        return Err(DatagenError::Data {
            path: dir.join(META_FILE),
            line: 0,
            reason: format!(
                "gardiner_c_rad = {} contradicts its own plant, whose c = S L / (E t) = {c}",
                meta.gardiner_c_rad
            ),
        });
    }
    if rows.len() != meta.rows {
        return Err(DatagenError::Data {
            path: path.clone(),
            line: 0,
            reason: format!("{} rows, but {META_FILE} says {}", rows.len(), meta.rows),
        });
    }
    let (lo, hi) = meta
        .shard
        .map_or((0, meta.sequences), |s| (s.first_seq, s.end_seq));
    if let Some(r) = rows.iter().find(|r| r.seq < lo || r.seq >= hi) {
        return Err(DatagenError::Data {
            path: path.clone(),
            line: 0,
            reason: format!(
                "sequence {} lies outside the run's sequences {lo}..{hi}",
                r.seq
            ),
        });
    }
    Ok(Dataset {
        rows,
        meta,
        dir: dir.to_path_buf(),
    })
}

/// Writes `bytes` to a temporary file beside `path` (flushed) and returns its path; nothing is
/// renamed yet, so callers can commit several files together with [`commit`].
fn write_temp(path: &Path, bytes: &[u8]) -> Result<PathBuf, DatagenError> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("out");
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let res = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()
    })();
    if let Err(e) = res {
        let _ = std::fs::remove_file(&tmp);
        return Err(io_err(&tmp, e));
    }
    Ok(tmp)
}

/// Renames every `(temporary, final)` pair; on the first failure the remaining temporaries are
/// removed.
fn commit(pairs: &[(PathBuf, PathBuf)]) -> Result<(), DatagenError> {
    for (i, (tmp, dst)) in pairs.iter().enumerate() {
        if let Err(e) = std::fs::rename(tmp, dst) {
            for (t, _) in &pairs[i..] {
                let _ = std::fs::remove_file(t);
            }
            return Err(io_err(dst, e));
        }
    }
    Ok(())
}

/// Writes one file atomically: a temporary file in the same folder (created if missing),
/// flushed, then renamed over `path`. A failure leaves any previous `path` untouched.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), DatagenError> {
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    let tmp = write_temp(path, bytes)?;
    commit(&[(tmp, path.to_path_buf())])
}

/// Checks that `dir` exists (creating it) and that a file can be created in it, before any
/// work is done.
pub fn ensure_writable(dir: &Path) -> Result<(), DatagenError> {
    std::fs::create_dir_all(dir).map_err(|e| DatagenError::Io {
        path: dir.to_path_buf(),
        reason: format!("cannot create the output folder: {e}"),
    })?;
    let probe = dir.join(format!(".datagen-probe-{}", std::process::id()));
    std::fs::File::create(&probe).map_err(|e| DatagenError::Io {
        path: dir.to_path_buf(),
        reason: format!("output folder is not writable: {e}"),
    })?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// A run's hold on its output folder: an advisory lock (`.datagen.lock`, holding the
/// writer's process id) that a second writer cannot take, and, if the folder did not exist
/// before, its removal when the run fails (nothing is left that was not there before).
#[derive(Debug)]
pub struct OutputClaim {
    dir: PathBuf,
    lock_path: PathBuf,
    lock: Option<std::fs::File>,
    created: bool,
    done: bool,
}

/// Name of the lock file inside an output folder.
pub const LOCK_FILE: &str = ".datagen.lock";

impl OutputClaim {
    /// Creates `dir` if needed, checks that it is writable and takes its lock; a folder another
    /// run holds is an error naming that run's process id.
    pub fn take(dir: &Path) -> Result<Self, DatagenError> {
        let created = !dir.exists();
        if let Err(e) = ensure_writable(dir) {
            if created {
                let _ = std::fs::remove_dir(dir);
            }
            return Err(e);
        }
        let lock_path = dir.join(LOCK_FILE);
        let mut claim = Self {
            dir: dir.to_path_buf(),
            lock_path: lock_path.clone(),
            lock: None,
            created,
            done: false,
        };
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&lock_path)
            .map_err(|e| DatagenError::Io {
                path: lock_path.clone(),
                reason: format!("cannot create the lock file: {e}"),
            })?;
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                let holder = std::fs::read_to_string(&lock_path).unwrap_or_default();
                // Not ours: leave the file to its holder.
                claim.created = false;
                claim.lock_path = PathBuf::new();
                return Err(DatagenError::Io {
                    path: dir.to_path_buf(),
                    reason: format!(
                        "another datagen run (process {}) is writing to this folder; wait for it or choose another --out",
                        holder.trim().parse::<u32>().map_or("unknown".into(), |p| p.to_string())
                    ),
                });
            }
            Err(std::fs::TryLockError::Error(e)) => {
                return Err(DatagenError::Io {
                    path: lock_path,
                    reason: format!("cannot lock: {e}"),
                })
            }
        }
        use std::io::Write as _;
        let mut f = &file;
        let _ = f.set_len(0);
        let _ = write!(f, "{}", std::process::id());
        let _ = f.flush();
        claim.lock = Some(file);
        Ok(claim)
    }

    /// The run succeeded: the folder stays.
    pub fn commit(mut self) {
        self.done = true;
    }
}

impl Drop for OutputClaim {
    fn drop(&mut self) {
        if self.lock_path.as_os_str().is_empty() {
            return;
        }
        let _ = std::fs::remove_file(&self.lock_path);
        self.lock = None;
        if self.created && !self.done {
            // Only an empty folder: whatever else is in it is not ours to delete.
            let _ = std::fs::remove_dir(&self.dir);
        }
    }
}

/// Writes `rows` and `meta` (its `rows` and `csv_sha256` filled in here) into `dir`, both
/// through temporary files that are renamed only once both are written: a failure leaves the
/// previous dataset untouched.
pub fn write(dir: &Path, rows: &[Triplet], mut meta: Meta) -> Result<Meta, DatagenError> {
    ensure_writable(dir)?;
    let bytes = csv_bytes(rows);
    meta.rows = rows.len();
    meta.csv_sha256 = sha256_hex(&bytes);
    let json = serde_json::to_string_pretty(&meta).map_err(|e| DatagenError::Io {
        path: dir.join(META_FILE),
        reason: e.to_string(),
    })? + "\n";
    let csv_path = dir.join(CSV_FILE);
    let meta_path = dir.join(META_FILE);
    let csv_tmp = write_temp(&csv_path, &bytes)?;
    let meta_tmp = match write_temp(&meta_path, json.as_bytes()) {
        Ok(t) => t,
        Err(e) => {
            let _ = std::fs::remove_file(&csv_tmp);
            return Err(e);
        }
    };
    if meta_path.is_dir() || csv_path.is_dir() {
        let _ = std::fs::remove_file(&csv_tmp);
        let _ = std::fs::remove_file(&meta_tmp);
        let which = if csv_path.is_dir() {
            csv_path
        } else {
            meta_path
        };
        return Err(DatagenError::Io {
            path: which,
            reason: "is a folder; cannot replace it with the dataset file".into(),
        });
    }
    commit(&[(csv_tmp, csv_path), (meta_tmp, meta_path)])?;
    Ok(meta)
}

/// A one-screen summary of a dataset.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// Rows.
    pub rows: usize,
    /// Distinct sequences.
    pub sequences: usize,
    /// Range of `x[k]` \[rad\].
    pub x_range: (f64, f64),
    /// Range of `u[k]` \[rad\].
    pub u_range: (f64, f64),
    /// Fraction of inputs inside Gardiner's elastic range `|u| < 2c`.
    pub elastic_input_fraction: f64,
    /// Fraction of bends with no permanent set, `|x[k+1] - x[k]| <= 1e-6 rad`.
    pub no_set_fraction: f64,
    /// Fraction of reverse bends (`u < 0`).
    pub reverse_fraction: f64,
    /// RMS of the residual `x[k+1] - (x[k] + g(u[k]))` against Gardiner \[rad\].
    pub gardiner_rms_rad: f64,
}

/// Summarises `rows` with the Gardiner constant `c` \[rad\].
pub fn summarize(rows: &[Triplet], c: f64) -> Summary {
    let n = rows.len().max(1) as f64;
    let range = |f: &dyn Fn(&Triplet) -> f64| {
        rows.iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), r| {
                (lo.min(f(r)), hi.max(f(r)))
            })
    };
    let mut seqs: Vec<usize> = rows.iter().map(|r| r.seq).collect();
    seqs.dedup();
    let count = |p: &dyn Fn(&Triplet) -> bool| rows.iter().filter(|r| p(r)).count() as f64 / n;
    let ss: f64 = rows
        .iter()
        .map(|r| {
            let e = r.x_next - (r.x_k + fe_plant::analytic::gardiner(r.u_k, c));
            e * e
        })
        .sum();
    Summary {
        rows: rows.len(),
        sequences: seqs.len(),
        x_range: range(&|r| r.x_k),
        u_range: range(&|r| r.u_k),
        elastic_input_fraction: count(&|r| r.u_k.abs() < 2.0 * c),
        no_set_fraction: count(&|r| (r.x_next - r.x_k).abs() <= 1e-6),
        reverse_fraction: count(&|r| r.u_k < 0.0),
        gardiner_rms_rad: (ss / n).sqrt(),
    }
}
