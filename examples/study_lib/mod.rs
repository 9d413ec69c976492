//! The study runner's experiments (shared by `examples/study.rs` and
//! `tests/study.rs`): the paper's simulated experiments on the library, each
//! a list of cells run for a number of seeds, in parallel over (cell, seed)
//! jobs, with a per-seed CSV, a summary CSV, an SVG plot and a Markdown table.
//!
//! Determinism: every job draws from a [`SplitMix64`] seeded from
//! `(seed, experiment, cell, seed index)`; the world and the true reward of
//! seed index `j` come from `(seed, j)` alone, so that every cell and every
//! experiment sees the same people in the same worlds (paired comparisons).
//! Nothing depends on which thread runs a job, so `--jobs` never changes a
//! number.

// The test uses the experiments but not every helper the CLI uses.
#![allow(dead_code)]

pub mod active_exp;
pub mod common;
pub mod experiments;
pub mod plot;
pub mod report;

use betafit::rand_core::RngCore;
use betafit::rng::SplitMix64;
use rayon::prelude::*;
use std::io;
use std::path::{Path, PathBuf};
use std::time::Instant;

pub use common::Ctx;
pub use report::{Row, Summary};

/// Sizes of a run.
#[derive(Clone, Debug, PartialEq)]
pub struct Scale {
    /// Seeds (people and worlds) per cell of the cheap experiments
    /// (beta-fit, single, infogain).
    pub seeds: usize,
    /// Seeds per cell of bias, default-beta and no-calibration (many
    /// demonstration updates per seed).
    pub heavy_seeds: usize,
    /// Reward hypotheses (the paper: 1000).
    pub hypotheses: usize,
    /// Active learning: queries per run.
    pub active_rounds: usize,
    /// Active learning: seeds (it is the costliest experiment).
    pub active_seeds: usize,
    /// Active learning: random start states offered for demonstrations per round.
    pub active_starts: usize,
    /// Active learning: trajectories generated per round (comparisons: all pairs).
    pub active_pool: usize,
    /// Info gain: start states offered for demonstrations (at most 99).
    pub infogain_starts: usize,
    /// Info gain: trajectories generated for comparisons and e-stops.
    pub infogain_pool: usize,
    /// Monte Carlo samples per start state of the demonstration EIG (§9).
    pub demo_samples: usize,
    /// Grid points of the marginalised beta (§7c); 61 is the §7b default.
    pub marginal_grid: usize,
    /// Active calibration: candidate designs per calibration reward.
    pub calibration_candidates: usize,
}

impl Scale {
    /// `--quick`: all experiments in about two minutes on two free cores.
    pub fn quick() -> Self {
        Scale {
            seeds: 20,
            heavy_seeds: 10,
            hypotheses: 1000,
            active_rounds: 10,
            active_seeds: 8,
            active_starts: 10,
            active_pool: 16,
            infogain_starts: 99,
            infogain_pool: 40,
            demo_samples: 8,
            marginal_grid: 21,
            calibration_candidates: 12,
        }
    }

    /// `--full`: the paper's scale (50 people and worlds per cell).
    pub fn full() -> Self {
        Scale {
            seeds: 50,
            heavy_seeds: 50,
            hypotheses: 1000,
            active_rounds: 20,
            active_seeds: 50,
            active_starts: 25,
            active_pool: 30,
            infogain_starts: 99,
            infogain_pool: 60,
            demo_samples: 8,
            marginal_grid: 61,
            calibration_candidates: 20,
        }
    }

    /// A tiny run for the smoke test.
    pub fn tiny() -> Self {
        Scale {
            seeds: 2,
            heavy_seeds: 2,
            hypotheses: 200,
            active_rounds: 3,
            active_seeds: 2,
            active_starts: 4,
            active_pool: 6,
            infogain_starts: 10,
            infogain_pool: 10,
            demo_samples: 4,
            marginal_grid: 7,
            calibration_candidates: 4,
        }
    }
}

/// What to run and where to write.
#[derive(Clone, Debug)]
pub struct Config {
    /// Output directory.
    pub out: PathBuf,
    /// Base seed.
    pub seed: u64,
    /// Threads (0: all cores).
    pub jobs: usize,
    /// Sizes.
    pub scale: Scale,
    /// `(i, n)`: run only the jobs `j` with `j % n == i`, write a shard CSV.
    pub shard: Option<(usize, usize)>,
    /// Progress bars and printed tables.
    pub verbose: bool,
    /// `--bias-beta`: the biased people's beta* in bias, one set of cells each
    /// (default `[experiments::BIAS_BETA]`, i.e. 1).
    pub bias_betas: Vec<f32>,
}

/// One experiment of the runner.
pub struct Experiment {
    /// Subcommand and file name.
    pub name: &'static str,
    /// What it reproduces.
    pub title: &'static str,
    /// Runs its jobs (or one shard of them) and returns the per-seed rows.
    pub run: fn(&Config) -> Vec<Row>,
    /// Writes the plot(s) and returns the Markdown table.
    pub report: fn(&Summary, &Path) -> io::Result<String>,
}

/// Every experiment, in the order `all` runs them (the active-learning ones last).
pub fn experiments() -> Vec<Experiment> {
    let mut v = experiments::list();
    v.extend(active_exp::list());
    v
}

/// A 64-bit seed from parts, by chaining SplitMix64.
pub fn derive(parts: &[u64]) -> u64 {
    let mut x = 0x6a09_e667_f3bc_c909u64;
    for &p in parts {
        x = SplitMix64::new(x ^ p).next_u64();
    }
    x
}

/// FNV-1a of a name (the experiment's part of a seed).
pub fn name_hash(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// One (cell, seed) job.
#[derive(Clone, Copy, Debug)]
pub struct Job {
    /// Cell index.
    pub cell: usize,
    /// Seed index `0..seeds`.
    pub seed: usize,
    /// Seed of this job's random numbers.
    pub rng_seed: u64,
}

impl Job {
    /// Job `(cell, seed)` of experiment `name`, seeded as [`execute`] seeds it.
    pub fn new(cfg: &Config, name: &str, cell: usize, seed: usize) -> Self {
        Job {
            cell,
            seed,
            rng_seed: derive(&[cfg.seed, name_hash(name), cell as u64, seed as u64]),
        }
    }
}

/// A progress bar on stderr that appears once a run has taken a second.
struct Progress {
    bar: indicatif::ProgressBar,
    start: Instant,
    shown: std::sync::atomic::AtomicBool,
    verbose: bool,
}

impl Progress {
    fn new(name: &str, len: usize, verbose: bool) -> Self {
        let bar = indicatif::ProgressBar::with_draw_target(
            Some(len as u64),
            indicatif::ProgressDrawTarget::hidden(),
        );
        if let Ok(style) = indicatif::ProgressStyle::with_template(
            "{prefix:>14} [{elapsed_precise}] {wide_bar} {pos}/{len} jobs, eta {eta}",
        ) {
            bar.set_style(style);
        }
        bar.set_prefix(name.to_string());
        Progress {
            bar,
            start: Instant::now(),
            shown: std::sync::atomic::AtomicBool::new(false),
            verbose,
        }
    }

    fn inc(&self) {
        use std::sync::atomic::Ordering;
        if self.verbose
            && self.start.elapsed().as_secs_f64() > 1.0
            && !self.shown.swap(true, Ordering::Relaxed)
        {
            self.bar
                .set_draw_target(indicatif::ProgressDrawTarget::stderr());
        }
        self.bar.inc(1);
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        self.bar.finish_and_clear();
    }
}

/// Run `cells x seeds` jobs (or this shard's part) in parallel, each with a
/// thread-local [`Ctx`], and return their rows in job order.
pub fn execute<C: Sync>(
    cfg: &Config,
    name: &str,
    cells: &[C],
    seeds: usize,
    run: impl Fn(&mut Ctx, &C, &Job) -> Vec<Row> + Sync,
) -> Vec<Row> {
    let jobs: Vec<Job> = (0..cells.len())
        .flat_map(|cell| (0..seeds).map(move |seed| (cell, seed)))
        .enumerate()
        .filter(|(j, _)| cfg.shard.is_none_or(|(i, n)| j % n == i))
        .map(|(_, (cell, seed))| Job::new(cfg, name, cell, seed))
        .collect();
    let progress = Progress::new(name, jobs.len(), cfg.verbose);
    let work = || {
        jobs.par_iter()
            .map_init(
                || Ctx::new(cfg),
                |ctx, job| {
                    let mut rows = run(ctx, &cells[job.cell], job);
                    for r in &mut rows {
                        r.cell = job.cell;
                        r.seed = job.seed;
                    }
                    progress.inc();
                    rows
                },
            )
            .collect::<Vec<_>>()
    };
    let out = match rayon::ThreadPoolBuilder::new()
        .num_threads(cfg.jobs)
        .build()
    {
        Ok(pool) => pool.install(work),
        Err(_) => work(),
    };
    out.into_iter().flatten().collect()
}

/// Paths of an experiment's outputs.
pub fn csv_path(out: &Path, name: &str) -> PathBuf {
    out.join(format!("{name}.csv"))
}

/// The shard CSV of `(i, n)`.
pub fn shard_path(out: &Path, name: &str, (i, n): (usize, usize)) -> PathBuf {
    out.join(format!("{name}.shard-{i}-of-{n}.csv"))
}

/// Run one experiment: its rows go to the per-seed CSV (or the shard CSV);
/// unless sharded, the summary CSV, the plot and the table follow. Returns
/// the Markdown table (empty for a shard).
pub fn run_experiment(cfg: &Config, exp: &Experiment) -> io::Result<String> {
    std::fs::create_dir_all(&cfg.out)?;
    let start = Instant::now();
    let rows = (exp.run)(cfg);
    if let Some(shard) = cfg.shard {
        report::write_rows(&shard_path(&cfg.out, exp.name, shard), &rows)?;
        if cfg.verbose {
            eprintln!(
                "{}: shard {}/{} ({} rows) in {:.1} s",
                exp.name,
                shard.0,
                shard.1,
                rows.len(),
                start.elapsed().as_secs_f64()
            );
        }
        return Ok(String::new());
    }
    let table = finish(cfg, exp, rows)?;
    if cfg.verbose {
        println!(
            "## {} — {}\n\n{}\n({:.1} s)\n",
            exp.name,
            exp.title,
            table,
            start.elapsed().as_secs_f64()
        );
    }
    Ok(table)
}

/// Write the per-seed CSV, the summary CSV, the plot and the table of `rows`.
pub fn finish(cfg: &Config, exp: &Experiment, mut rows: Vec<Row>) -> io::Result<String> {
    report::sort_rows(&mut rows);
    report::write_rows(&csv_path(&cfg.out, exp.name), &rows)?;
    let summary = Summary::of(&rows);
    summary.write(&cfg.out.join(format!("{}-summary.csv", exp.name)))?;
    let table = (exp.report)(&summary, &cfg.out)?;
    std::fs::write(cfg.out.join(format!("{}.md", exp.name)), &table)?;
    Ok(table)
}

/// `merge`: combine every experiment's shard CSVs in `cfg.out` into its
/// per-seed CSV, summary, plot and table. Returns the experiments merged.
pub fn merge(cfg: &Config) -> io::Result<Vec<&'static str>> {
    let mut merged = Vec::new();
    for exp in experiments() {
        let prefix = format!("{}.shard-", exp.name);
        let mut files: Vec<PathBuf> = std::fs::read_dir(&cfg.out)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.file_name()
                    .and_then(|f| f.to_str())
                    .is_some_and(|f| f.starts_with(&prefix) && f.ends_with(".csv"))
            })
            .collect();
        if files.is_empty() {
            continue;
        }
        files.sort();
        let mut rows = Vec::new();
        for f in &files {
            rows.extend(report::read_rows(f)?);
        }
        let table = finish(cfg, &exp, rows)?;
        if cfg.verbose {
            println!(
                "## {} — {} (merged from {} shards)\n\n{}\n",
                exp.name,
                exp.title,
                files.len(),
                table
            );
        }
        merged.push(exp.name);
    }
    Ok(merged)
}
