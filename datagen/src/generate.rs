//! The dataset run: the settings (a TOML file, flags on top), the parallel FE runs, shards and
//! merging.

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

use fe_plant::{AnyPlant, Backend, PlantConfig, SolidSettings};
use rayon::prelude::*;

use crate::checkpoint::Checkpoint;
use crate::dataset::{self, LostSequence, Meta, ShardInfo, Triplet};
use crate::plan::SamplingPlan;
use crate::DatagenError;

pub use crate::job::{
    GenerateConfig, SequenceResult, Shard, DEFAULT_SAMPLES, DEFAULT_SEED, MAX_THREADS,
};

/// Runs sequence `seq` of the plan with `bends` bends on a fresh virgin plant. Inputs are drawn
/// from the sequence's own stream (after the draw of its length), each from the measured angle.
/// A failed bend ends the sequence; its rows before the failure are kept.
pub fn run_planned_sequence(
    plant_cfg: &PlantConfig,
    plan: &SamplingPlan,
    seed: u64,
    seq: usize,
    bends: usize,
) -> SequenceResult {
    run_planned_sequence_on(
        plant_cfg,
        Backend::Beam,
        &SolidSettings::default(),
        plan,
        seed,
        seq,
        bends,
    )
}

/// [`run_planned_sequence`] on either backend (`solid` is used by the solid only).
pub fn run_planned_sequence_on(
    plant_cfg: &PlantConfig,
    backend: Backend,
    solid: &SolidSettings,
    plan: &SamplingPlan,
    seed: u64,
    seq: usize,
    bends: usize,
) -> SequenceResult {
    let mut rng = SamplingPlan::rng(seed, seq);
    let _ = plan.bends_of(&mut rng);
    let c = plant_cfg.gardiner_c();
    let mut plant = match AnyPlant::new(*plant_cfg, backend, solid) {
        Ok(p) => p,
        Err(e) => {
            return SequenceResult {
                rows: Vec::new(),
                lost: Some(LostSequence {
                    seq,
                    step: 0,
                    planned: bends,
                    error: e.to_string(),
                }),
            }
        }
    };
    let mut rows = Vec::with_capacity(bends);
    for step in 0..bends {
        let x = plant.angle();
        let u = plan.draw_input(&mut rng, x, c);
        match plant.bend(u) {
            Ok(o) => rows.push(Triplet {
                seq,
                step,
                x_k: o.x_before,
                u_k: o.u,
                x_next: o.x_after,
                loaded_max: None,
            }),
            Err(e) => {
                return SequenceResult {
                    rows,
                    lost: Some(LostSequence {
                        seq,
                        step,
                        planned: bends,
                        error: format!("u = {:.4} deg: {e}", u.to_degrees()),
                    }),
                }
            }
        }
    }
    SequenceResult { rows, lost: None }
}

/// How a run reports progress.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress {
    /// Nothing.
    Quiet,
    /// A progress bar on stderr (a terminal).
    Bar,
    /// A log line on stderr at every tenth of the work.
    Lines,
}

/// The rows and metadata of a finished run (not yet written).
#[derive(Debug, Clone)]
pub struct RunOutput {
    /// Rows, ordered by `(seq, step)`.
    pub rows: Vec<Triplet>,
    /// Metadata (checksum filled in when written).
    pub meta: Meta,
}

/// Most triplets one run (one shard) holds in memory, about 100 bytes each with the sampling
/// plan and the CSV text: 2 GB. A larger study runs as shards (`--shard K/N`).
pub const MAX_ROWS_PER_RUN: usize = 20_000_000;

/// Refuses a run that would hold more than [`MAX_ROWS_PER_RUN`] triplets, before any work.
pub fn check_size(cfg: &GenerateConfig, shard: Option<Shard>) -> Result<(), DatagenError> {
    let per_run = cfg.samples.div_ceil(shard.map_or(1, |s| s.count));
    if per_run > MAX_ROWS_PER_RUN {
        return Err(DatagenError::Flag {
            flag: "samples",
            reason: format!(
                "{} triplets{} would hold about {:.1} GB in memory in one run; at most {MAX_ROWS_PER_RUN} per run: split the study with --shard K/N (N >= {})",
                cfg.samples,
                shard.map_or(String::new(), |s| format!(" in {} shards", s.count)),
                per_run as f64 * 100.0 / 1e9,
                cfg.samples.div_ceil(MAX_ROWS_PER_RUN)
            ),
        });
    }
    Ok(())
}

/// Runs the dataset (or one shard of it) in parallel on `cfg.thread_count()` threads. The rows
/// do not depend on the thread count: every sequence has its own plant and random stream, and
/// results are collected in sequence order.
pub fn run(
    cfg: &GenerateConfig,
    shard: Option<Shard>,
    progress: Progress,
) -> Result<RunOutput, DatagenError> {
    run_checkpointed(cfg, shard, progress, None).map(|(out, _)| out)
}

/// [`run`], taking the sequences an interrupted run finished from `checkpoint` and adding
/// every newly finished one to it (see [`crate::checkpoint`]); also returns how many
/// sequences were resumed. The rows are the same as an uninterrupted run's.
pub fn run_checkpointed(
    cfg: &GenerateConfig,
    shard: Option<Shard>,
    progress: Progress,
    checkpoint: Option<&Checkpoint>,
) -> Result<(RunOutput, usize), DatagenError> {
    cfg.validate()?;
    check_size(cfg, shard)?;
    // Before any work: a solid run needs a CalculiX that runs.
    let solid = solid_meta(cfg)?;
    let start = std::time::Instant::now();
    let lengths = cfg.plan.sequence_lengths(cfg.samples, cfg.seed);
    let range = shard.map_or(0..lengths.len(), |s| s.range(lengths.len()));
    let threads = cfg.thread_count();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| DatagenError::Flag {
            flag: "threads",
            reason: e.to_string(),
        })?;
    let total: usize = lengths[range.clone()].iter().sum();
    let bar = match progress {
        Progress::Bar => {
            let b = indicatif::ProgressBar::new(total as u64);
            b.set_style(
                indicatif::ProgressStyle::with_template(
                    "{elapsed_precise} [{bar:40}] {pos}/{len} bends ({eta} left)",
                )
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                .progress_chars("=> "),
            );
            Some(b)
        }
        _ => None,
    };
    let done = AtomicUsize::new(0);
    let resumed = AtomicUsize::new(0);
    let results: Vec<Result<SequenceResult, DatagenError>> = pool.install(|| {
        range
            .clone()
            .into_par_iter()
            .map(|seq| {
                let r = match checkpoint.and_then(|c| c.done.get(&seq)) {
                    Some(r) => {
                        resumed.fetch_add(1, Ordering::Relaxed);
                        r.clone()
                    }
                    None => {
                        let r = run_planned_sequence_on(
                            &cfg.plant,
                            cfg.backend,
                            &cfg.solid,
                            &cfg.plan,
                            cfg.seed,
                            seq,
                            lengths[seq],
                        );
                        if let Some(c) = checkpoint {
                            c.record(seq, &r)?;
                        }
                        r
                    }
                };
                let n = lengths[seq];
                let before = done.fetch_add(n, Ordering::Relaxed);
                if let Some(b) = &bar {
                    b.inc(n as u64);
                } else if progress == Progress::Lines && total > 0 {
                    let (d0, d1) = (10 * before / total, 10 * (before + n) / total);
                    if d1 > d0 {
                        eprintln!("datagen: {}/{} bends ({}0 %)", before + n, total, d1);
                    }
                }
                Ok(r)
            })
            .collect()
    });
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let mut rows = Vec::with_capacity(total);
    let mut lost = Vec::new();
    for r in results {
        let r = r?;
        rows.extend(r.rows);
        lost.extend(r.lost);
    }
    if cfg.history_column {
        dataset::add_history(&mut rows);
    }
    let meta = Meta {
        generator: "datagen".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        plant: cfg.plant.resolved(),
        backend: cfg.backend,
        solid,
        material: cfg.plant.grade().map(|g| g.id().to_string()),
        gardiner_c_rad: cfg.plant.gardiner_c(),
        plan: cfg.plan,
        samples: cfg.samples,
        seed: cfg.seed,
        sequences: lengths.len(),
        shard: shard.map(|s| ShardInfo {
            index: s.index,
            count: s.count,
            first_seq: range.start,
            end_seq: range.end,
        }),
        rows: rows.len(),
        lost,
        threads,
        wall_time_s: start.elapsed().as_secs_f64(),
        csv_sha256: String::new(),
        history_column: cfg.history_column,
    };
    Ok((RunOutput { rows, meta }, resumed.into_inner()))
}

/// Joins shard folders into one dataset: every shard must come from the same run (plant, plan,
/// samples, seed) and shards `1..=N` must each be present once. Returns the rows and a fresh
/// metadata record.
pub fn merge(dirs: &[PathBuf]) -> Result<RunOutput, DatagenError> {
    if dirs.is_empty() {
        return Err(DatagenError::Flag {
            flag: "merge",
            reason: "needs at least one shard folder".into(),
        });
    }
    let mut parts = Vec::with_capacity(dirs.len());
    for d in dirs {
        parts.push(dataset::load(d)?);
    }
    let first = parts[0].meta.clone();
    let count = first.shard.map_or(1, |s| s.count);
    let mut seen = vec![None; count];
    for p in &parts {
        let m = &p.meta;
        let same = m.plant == first.plant
            && m.backend == first.backend
            && m.solid == first.solid
            && m.plan == first.plan
            && m.samples == first.samples
            && m.seed == first.seed
            && m.sequences == first.sequences
            && m.history_column == first.history_column;
        if !same {
            return Err(DatagenError::Merge(format!(
                "{} comes from a different run than {} (plant, backend, plan, samples, seed or history column differ)",
                p.dir.display(),
                parts[0].dir.display()
            )));
        }
        let s = m.shard.ok_or_else(|| {
            DatagenError::Merge(format!(
                "{} is not a shard (its meta.json has no shard)",
                p.dir.display()
            ))
        })?;
        if s.count != count {
            return Err(DatagenError::Merge(format!(
                "{} is shard {}/{}, others are out of {count}",
                p.dir.display(),
                s.index,
                s.count
            )));
        }
        if let Some(prev) = seen[s.index - 1].replace(p.dir.clone()) {
            return Err(DatagenError::Merge(format!(
                "shard {}/{count} given twice: {} and {}",
                s.index,
                prev.display(),
                p.dir.display()
            )));
        }
    }
    if let Some(k) = seen.iter().position(|s| s.is_none()) {
        return Err(DatagenError::Merge(format!(
            "shard {}/{count} is missing",
            k + 1
        )));
    }
    parts.sort_by_key(|p| p.meta.shard.map_or(0, |s| s.index));
    let mut rows = Vec::new();
    let mut lost = Vec::new();
    let mut wall = 0.0;
    let mut threads = 0;
    for p in parts {
        rows.extend(p.rows);
        lost.extend(p.meta.lost);
        wall += p.meta.wall_time_s;
        threads = threads.max(p.meta.threads);
    }
    let meta = Meta {
        shard: None,
        rows: rows.len(),
        lost,
        threads,
        wall_time_s: wall,
        csv_sha256: String::new(),
        version: env!("CARGO_PKG_VERSION").into(),
        ..first
    };
    Ok(RunOutput { rows, meta })
}

/// The solid's settings as `meta.json` records them (`None` for the beam), with the CalculiX
/// version that ran.
fn solid_meta(cfg: &GenerateConfig) -> Result<Option<dataset::SolidMeta>, DatagenError> {
    if cfg.backend != Backend::Solid {
        return Ok(None);
    }
    let version = fe_plant::solid::ccx_version(&cfg.solid.ccx).map_err(|e| DatagenError::Flag {
        flag: "ccx",
        reason: e.to_string(),
    })?;
    Ok(Some(dataset::SolidMeta {
        mesh: cfg.solid.mesh,
        loading_increments: cfg.solid.loading_increments,
        release_increments: cfg.solid.release_increments,
        ccx_version: version,
    }))
}
