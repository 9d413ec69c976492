//! The study runner: the paper's simulated experiments on the library, with
//! per-seed and summary CSVs, SVG plots and Markdown tables.
//!
//! ```sh
//! cargo run --release --example study -- all                # quick (default), ~2 min
//! cargo run --release --example study -- single --full      # the paper's scale
//! cargo run --release --example study -- bias --shard 0/8   # one job of an array
//! cargo run --release --example study -- bias --bias-beta 1,3,10   # biased people's beta*
//! cargo run --release --example study -- merge              # combine the shards
//! ```
//!
//! Outputs go to `--out` (default `study-out/`): `<name>.csv` (one row per
//! cell, method and seed), `<name>-summary.csv` (mean, standard error and
//! median per cell and method), `<name>.svg` and `<name>.md` (the table
//! printed at the end). Results depend on `--seed` and the scale only, never
//! on `--jobs` or on how a run is split into shards.

#[path = "study_lib/mod.rs"]
mod study_lib;

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;
use study_lib::{experiments, merge, run_experiment, Config, Scale};

#[derive(Parser, Debug)]
#[command(about = "Reproduce the paper's experiments with betafit")]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// Output directory.
    #[arg(long, global = true, default_value = "study-out")]
    out: PathBuf,
    /// Seeds (people and worlds) per cell, for every experiment [quick: 20, or 10 for
    /// bias, default-beta and no-calibration, 8 for active; full: 50].
    #[arg(long, global = true)]
    seeds: Option<usize>,
    /// Base seed.
    #[arg(long, global = true, default_value_t = 2023)]
    seed: u64,
    /// Threads (0: all cores). Results do not depend on it.
    #[arg(long, global = true, default_value_t = 0)]
    jobs: usize,
    /// Quick sizes (the default): every experiment in a few minutes.
    #[arg(long, global = true, conflicts_with = "full")]
    quick: bool,
    /// The paper's sizes.
    #[arg(long, global = true)]
    full: bool,
    /// Run only shard i of n (jobs j with j % n == i) and write a shard CSV; see `merge`.
    #[arg(long, global = true, value_parser = parse_shard)]
    shard: Option<(usize, usize)>,
    /// bias: the biased people's beta* (every type), a comma-separated list; each
    /// gets its own cells, on the same worlds and random numbers.
    #[arg(long, global = true, value_delimiter = ',', default_values_t = [1.0f32],
          value_parser = parse_beta)]
    bias_beta: Vec<f32>,
}

#[derive(Subcommand, Debug, Clone, PartialEq)]
enum Command {
    /// Table 2: beta estimation error (MLE, Bayesian median, active calibration).
    BetaFit,
    /// Fig. 2: regret and MSE after 5 observations of one type.
    Single,
    /// Fig. 3 / App. D: myopic, extremal, optimistic people.
    Bias,
    /// Fig. 4a: best expected information gain per type against beta.
    Infogain,
    /// Fig. 4b / App. I: active learning with correct or default beta.
    Active,
    /// §7c: beta marginalised without calibration.
    NoCalibration,
    /// App. H: the default beta's value on myopic demonstrations.
    DefaultBeta,
    /// Every experiment.
    All,
    /// Combine the shard CSVs in --out into per-seed CSVs, summaries, plots and tables.
    Merge,
}

fn parse_shard(s: &str) -> Result<(usize, usize), String> {
    let (i, n) = s.split_once('/').ok_or("expected i/n, e.g. 0/8")?;
    let i: usize = i.parse().map_err(|e| format!("{e}"))?;
    let n: usize = n.parse().map_err(|e| format!("{e}"))?;
    if n == 0 || i >= n {
        return Err(format!("shard {i}/{n}: need 0 <= i < n"));
    }
    Ok((i, n))
}

fn parse_beta(s: &str) -> Result<f32, String> {
    let b: f32 = s.trim().parse().map_err(|e| format!("{s}: {e}"))?;
    if !(b.is_finite() && b > 0.0) {
        return Err(format!("beta {b}: need a finite beta > 0"));
    }
    Ok(b)
}

fn name_of(c: &Command) -> &'static str {
    match c {
        Command::BetaFit => "beta-fit",
        Command::Single => "single",
        Command::Bias => "bias",
        Command::Infogain => "infogain",
        Command::Active => "active",
        Command::NoCalibration => "no-calibration",
        Command::DefaultBeta => "default-beta",
        Command::All => "all",
        Command::Merge => "merge",
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let mut scale = if cli.full {
        Scale::full()
    } else {
        Scale::quick()
    };
    let _ = cli.quick;
    if let Some(n) = cli.seeds {
        scale.seeds = n;
        scale.heavy_seeds = n;
        scale.active_seeds = n;
    }
    // The library's own threads (feature `std`) would compete with ours.
    #[cfg(feature = "std")]
    betafit::parallel::set_threads(1);
    let cfg = Config {
        out: cli.out.clone(),
        seed: cli.seed,
        jobs: cli.jobs,
        scale,
        shard: cli.shard,
        verbose: true,
        bias_betas: cli.bias_beta.clone(),
    };
    if let Some((i, b)) = cfg
        .bias_betas
        .iter()
        .enumerate()
        .find(|(i, b)| cfg.bias_betas[..*i].contains(b))
    {
        eprintln!("--bias-beta: {b} given twice (position {i})");
        return ExitCode::FAILURE;
    }
    let start = Instant::now();
    let result = match cli.command {
        Command::Merge => merge(&cfg).map(|names| {
            if names.is_empty() {
                eprintln!("no shard CSVs in {}", cfg.out.display());
            }
        }),
        ref c => {
            let name = name_of(c);
            let chosen: Vec<_> = experiments()
                .into_iter()
                .filter(|e| name == "all" || e.name == name)
                .collect();
            if chosen.is_empty() {
                eprintln!("{name}: not available in this build");
                return ExitCode::FAILURE;
            }
            chosen
                .iter()
                .try_for_each(|e| run_experiment(&cfg, e).map(|_| ()))
        }
    };
    match result {
        Ok(()) => {
            eprintln!(
                "done in {:.1} s; outputs in {}",
                start.elapsed().as_secs_f64(),
                cfg.out.display()
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
