//! `ec reproduce`: Table I from nothing, in one resumable command.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args as ClapArgs;
use ec_runtime::reproduce::{self, ReproduceOptions, Sizes, StepError};

/// Table I from nothing: demonstrations (lock 1, drawer 1), both contact and both vision
/// augmentations, the four detector trainings, then the Grasp, Open and Full-task rows on locks
/// 1–3 and drawers 1–2 for both methods, the Open row over several demonstrators, and the report
/// (DIR/report.md, DIR/report.html). Rerunning resumes: finished steps whose inputs did not
/// change are skipped; a changed input reruns what depends on it.
#[derive(Debug, ClapArgs)]
#[command(
    after_help = "Examples:\n  ec reproduce --n 50 --out runs/table1                 # the README's table (see its time per step)\n  ec reproduce --quick --out runs/quick                 # a small run: 2 trials per cell, short trainings\n  ec reproduce --n 10 --iterations 800 --workers 2 --out runs/t10\n\nDIR holds demos/, policies/, datasets/, models/, trials/<row>-<locks|drawers>/ (each an\n`ec trials` --out), steps/ (one stamp per finished step), logs/ (each step's output),\nreport.md, report.html (self-contained) and report/ (its pictures). Ctrl-C or kill -9 at\nany point: rerun the same command; no finished step is lost."
)]
pub struct Args {
    /// Trials per cell of the Grasp, Open and Full-task rows.
    #[arg(long, allow_negative_numbers = true, value_parser = super::args::positive_count)]
    n: Option<u64>,
    /// Seeds the demonstrations' scenes, the funnels, the trainings and every trial's scene.
    #[arg(long, default_value_t = 0, allow_negative_numbers = true, value_parser = super::args::seed)]
    seed: u64,
    /// Parallel sidecars of the trial steps (default: the number of CPU cores, at most 4).
    #[arg(long, allow_negative_numbers = true, value_parser = super::args::positive_count)]
    workers: Option<u64>,
    #[arg(long, default_value = "runs/reproduce")]
    out: PathBuf,
    /// Each detector training's iteration budget (reproducible with torch's deterministic
    /// settings; recorded in the model card).
    #[arg(long, allow_negative_numbers = true, value_parser = super::args::positive_count)]
    iterations: Option<u64>,
    /// A wall-clock cap on each training (minutes); a training it ends says so.
    #[arg(long)]
    minutes: Option<f64>,
    /// Images of each funnel (vision augmentation).
    #[arg(long, allow_negative_numbers = true, value_parser = super::args::positive_count)]
    images: Option<u64>,
    /// Demonstrators of the Open row over people (0: leave that row out).
    #[arg(long, allow_negative_numbers = true, value_parser = super::args::count)]
    demonstrators: Option<u64>,
    /// The small run of `./run.sh`: 2 trials per cell, 150-iteration trainings on 600-image
    /// funnels, 3 demonstrators × 2 trials per lock (each option above still overrides it).
    #[arg(long)]
    quick: bool,
    /// The rows to make, comma-separated (the steps they need come with them).
    #[arg(long, value_delimiter = ',', default_value = "grasp,open,task,search,demonstrators", value_parser = clap::builder::PossibleValuesParser::new(reproduce::ROW_NAMES))]
    rows: Vec<String>,
    /// Run the trial steps as Ray tasks (`auto` or HOST:PORT); see `ec trials open --help`.
    #[arg(long, value_name = "ADDRESS")]
    ray: Option<String>,
    /// Print the summary as one JSON object.
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let base = if a.quick { Sizes { n: 2, iterations: 150, minutes: 5.0, images: 600, demonstrators: 3, demonstrator_n: 2 } } else { Sizes::full(50) };
    let to_u32 = |v: u64, name: &str| u32::try_from(v).map_err(|_| anyhow::anyhow!("--{name}: {v} is too large"));
    let mut sizes = base;
    if let Some(n) = a.n {
        sizes.n = to_u32(n, "n")?;
    }
    if let Some(i) = a.iterations {
        sizes.iterations = to_u32(i, "iterations")?;
    }
    if let Some(m) = a.minutes {
        if !(m.is_finite() && m > 0.0) {
            anyhow::bail!("--minutes: must be a positive number of minutes, got {m}");
        }
        sizes.minutes = m;
    }
    if let Some(i) = a.images {
        sizes.images = to_u32(i, "images")?;
    }
    if let Some(d) = a.demonstrators {
        sizes.demonstrators = to_u32(d, "demonstrators")?;
    }
    let options = ReproduceOptions {
        out: a.out,
        sizes,
        seed: a.seed,
        workers: match a.workers {
            Some(w) => usize::try_from(w).unwrap_or(usize::MAX),
            None => std::thread::available_parallelism().map_or(1, |n| n.get().min(4)),
        },
        ray: a.ray,
        rows: a.rows,
        progress: !a.json,
    };
    let _defer = ec_rig::interrupt::defer();
    match reproduce::reproduce(&options) {
        Ok(summary) => {
            if a.json {
                println!("{}", serde_json::to_string_pretty(&summary)?);
            } else {
                println!(
                    "{} steps run, {} already done, {:.1} min; the report: {} (and report.html beside it)",
                    summary.steps_run,
                    summary.steps_skipped,
                    summary.wall_s / 60.0,
                    summary.report.display()
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Err(e) if matches!(e.downcast_ref::<StepError>(), Some(StepError::Interrupted { .. })) => {
            eprintln!("{e}");
            Ok(ExitCode::from(ec_rig::interrupt::exit_code().unwrap_or(130)))
        }
        Err(e) => Err(e),
    }
}
