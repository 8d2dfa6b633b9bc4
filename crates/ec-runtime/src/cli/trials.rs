//! `ec trials`: the experiments of Table I, run in simulation.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args as ClapArgs, Subcommand};
use ec_runtime::trials::{self, Experiment, TrialsOptions};

#[derive(Debug, ClapArgs)]
pub struct OpenArgs {
    /// A policy file (`ec augment contact`); repeat for several methods.
    #[arg(long = "policy", value_name = "FILE.json", required = true)]
    policies: Vec<PathBuf>,
    #[command(flatten)]
    common: Common,
}

#[derive(Debug, ClapArgs)]
pub struct GraspArgs {
    /// A grasp detector (`ec train detector`, with its card <model>.json); repeat for several
    /// methods (e.g. the augmented and the demonstration-only model).
    #[arg(long = "model", value_name = "FILE.pt", required = true)]
    models: Vec<PathBuf>,
    /// A JSON file of grasp-loop parameters (`GraspParams` fields) replacing the defaults, e.g.
    /// {"min_range": 0.12, "yaw": {"source": "head", "jump_gate": 0.5}}; recorded in each result.
    #[arg(long, value_name = "FILE.json")]
    grasp_params: Option<PathBuf>,
    #[command(flatten)]
    common: Common,
}

#[derive(Debug, ClapArgs)]
pub struct TaskArgs {
    /// A grasp detector (`ec train detector`, with its card); repeat for several methods, each
    /// with its --policy (paired in order).
    #[arg(long = "model", value_name = "FILE.pt", required = true)]
    models: Vec<PathBuf>,
    /// The opening policy of the --model at the same place (`ec augment contact`; the same
    /// method: augmented with augmented, demonstration with demonstration).
    #[arg(long = "policy", value_name = "FILE.json", required = true)]
    policies: Vec<PathBuf>,
    /// Grasp-loop parameters replacing the defaults, as for `ec trials grasp`.
    #[arg(long, value_name = "FILE.json")]
    grasp_params: Option<PathBuf>,
    #[command(flatten)]
    common: Common,
}

/// The full task's scenes: a bare mechanism name is cluttered (`lock1` → `lock1:clutter`).
fn cluttered(scenes: Vec<String>) -> Vec<String> {
    scenes.into_iter().map(|s| if s.contains(':') { s } else { format!("{s}:clutter") }).collect()
}

#[derive(Debug, ClapArgs)]
pub struct Common {
    /// Comma-separated scenes (mechanism names; `:clutter` appends distractors, `:background` only the random appearance).
    #[arg(long, value_delimiter = ',', required = true)]
    scene: Vec<String>,
    /// Trials per cell (policy × scene).
    #[arg(long, default_value_t = 50, allow_negative_numbers = true, value_parser = super::args::positive_count)]
    n: u64,
    /// Seeds every trial's scene (the same scenes for every policy).
    #[arg(long, default_value_t = 0, allow_negative_numbers = true, value_parser = super::args::seed)]
    seed: u64,
    /// Parallel sidecars (default: the number of CPU cores, at most 4).
    #[arg(long, allow_negative_numbers = true, value_parser = super::args::positive_count)]
    workers: Option<u64>,
    /// Results, recordings and tables; rerunning with the same directory resumes.
    #[arg(long, default_value = "runs/trials")]
    out: PathBuf,
    /// Record every this many control ticks into each trial's MCAP (0: no recordings).
    #[arg(long, default_value_t = 10, allow_negative_numbers = true, value_parser = super::args::count)]
    record_every: u64,
    /// Grasp and full-task recordings: also a third-person view of the scene every this many
    /// control ticks (0: none; 200: 5 Hz), for clips (`python -m ec_perception.detector clip`).
    /// Each view is a render: a trial takes longer; the outcomes do not change.
    #[arg(long, value_name = "TICKS", default_value_t = 0, allow_negative_numbers = true, value_parser = super::args::count)]
    record_view: u64,
    /// Threads per detector (grasp and full-task trials). The default, 1 for any --workers, makes
    /// a seed's trial the same whatever the worker count; more threads speed a lone worker up,
    /// but its trials then differ in the last bits (and rarely in outcome) from other counts'.
    #[arg(long, value_name = "N", allow_negative_numbers = true, value_parser = super::args::positive_count)]
    inference_threads: Option<u64>,
    /// Run the trials as tasks on a Ray cluster (`auto`: the one this machine belongs to; or
    /// HOST:PORT), in batches, instead of local workers; results come back into --out as in a
    /// local run. Needs Ray: ./scripts/setup.sh --with-ray (README, "Scaling out").
    #[arg(long, value_name = "ADDRESS")]
    ray: Option<String>,
    /// Start a sidecar for every trial instead of rebuilding one worker's scene in place (the same
    /// outcomes, slower: for comparisons and debugging).
    #[arg(long)]
    fresh_sidecars: bool,
    /// Let the scheduler move the workers between cores (by default, with 2 or more workers,
    /// worker i and its sidecar stay on core i mod cores: 2 workers gave 1.58x one worker instead of 1.26x, medians).
    #[arg(long)]
    no_pin: bool,
    /// Print the result as one JSON object.
    #[arg(long)]
    json: bool,
}

/// A figure of trial recordings: one row (or curve) per recording.
#[derive(Debug, ClapArgs)]
pub struct Figure {
    #[arg(required = true)]
    recordings: Vec<PathBuf>,
    /// A label per recording (default: the file name).
    #[arg(long = "label")]
    labels: Vec<String>,
    #[arg(long, value_name = "FILE.png")]
    out: PathBuf,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Opening (Table I "Open"): the privileged planner grasps (the same for every method), the
    /// policy opens. Success: lock slid ≥ 90 % (drawer ≥ 80 %) of its travel, grasp kept, no
    /// force above the safety limit, within the time limit.
    #[command(
        after_help = "Examples:\n  ec trials open --policy aug.json --policy baseline.json --scene lock1,lock2,lock3 --n 50 --seed 0 --workers 2\n  ec trials open --policy drawer-aug.json --scene drawer1,drawer2 --n 10 --out runs/drawers --json\n\nOutput in --out: table.md (like the paper's Table I), table.csv, summary.json,\nresults/<policy>/<scene>/trial-NNN.json and recordings/<policy>/<scene>/trial-NNN.mcap.\nCtrl-C keeps every finished trial; rerun the same command to resume."
    )]
    Open(OpenArgs),
    /// Grasping (Table I "Grasp"): from the observation pose, the detector (in the sidecar, in
    /// lockstep) and PBVS grasp and lift the knob or handle while the mechanism is moved by a
    /// seeded (dx, dy, dyaw) during the approach; nothing in view starts the search. Success:
    /// both fingers on the knob/handle after the lift, a lock's knob lifted ≥ 5 mm. Failures:
    /// nothing_detected, lost_target, collision, timeout, position_error, wrong_yaw,
    /// not_grasped, not_lifted (judged from truth).
    #[command(
        after_help = "Examples:\n  ec trials grasp --model aug.pt --model baseline.pt --scene lock1,lock2,lock3 --n 50 --seed 0 --workers 2\n  ec trials grasp --model drawer-aug.pt --scene drawer1,drawer2 --n 10 --out runs/grasp-drawers --json\n  echo '{\"yaw\": {\"source\": \"head\"}}' > head.json; ec trials grasp --model aug.pt --grasp-params head.json --scene lock2 --n 10\n\nSame outputs and resuming as `ec trials open`; each trial's MCAP has the camera images with the detections drawn (/camera/image, /camera/annotations)."
    )]
    Grasp(GraspArgs),
    /// The full task (Table I "Full task"): the grasp of `trials grasp` (detector and PBVS, search
    /// if needed, the mechanism moved during the approach) in a cluttered scene, then the policy
    /// in the canonical frame of the grasp vision made. Nothing privileged reaches the robot; the
    /// truth judges. Failures name the phase: grasp:<grasp reason> or open:<open reason>.
    #[command(
        after_help = "Examples:\n  ec trials task --model lock1-aug.pt --policy lock1-augmented.json --model lock1-baseline.pt --policy lock1-baseline.json --scene lock1,lock2,lock3 --n 50 --seed 0 --out runs/task\n  ec trials task --model drawer1-aug.pt --policy drawer1-augmented.json --scene drawer1:background,drawer2:background --n 10\n\nA bare mechanism name is cluttered (lock1 = lock1:clutter); :background gives another table,\nbackground and lights without distractors. Same outputs and resuming as `ec trials open`; each\nrecording has the camera images of the grasp (detections drawn) and of the opening (5 Hz)."
    )]
    Task(TaskArgs),
    /// A figure of trial recordings, one row each: mechanism joints (truth) and applied force
    /// over time with the policy's steps.
    #[command(
        after_help = "Example:\n  ec trials plot runs/trials/recordings/aug-*/lock1/trial-000.mcap runs/trials/recordings/baseline-*/lock1/trial-000.mcap --label augmented --label baseline --out docs/images/open_trials.png"
    )]
    Plot(Figure),
    /// A strip of wrist-camera frames from grasp-trial recordings, one row each, with the
    /// detections drawn.
    #[command(
        after_help = "Example:\n  ec trials strip runs/grasp/recordings/aug-*/lock1/trial-000.mcap runs/grasp/recordings/baseline-*/lock1/trial-000.mcap --label augmented --label baseline --out docs/images/grasp_trials.png"
    )]
    Strip(Figure),
    /// Runs one batch of trials as a cluster task does (`--ray` starts these on its nodes): the
    /// batch file names the run's options and jobs; one JSON line per finished trial on stdout.
    #[command(after_help = "Example (what a Ray task runs):\n  ec trials worker /tmp/task-3/batch.json")]
    Worker {
        #[arg(value_name = "BATCH.json")]
        batch: PathBuf,
    },
}

pub fn run(command: Command) -> anyhow::Result<ExitCode> {
    let mut grasp_params = None;
    let mut task_policies = Vec::new();
    let (experiment, policies, c) = match command {
        Command::Strip(Figure { recordings, labels, out }) => {
            let mut command = ec_rig::env::perception_module("detector")?;
            command.arg("strip").args(&recordings);
            for l in &labels {
                command.args(["--label", l]);
            }
            let status = command.arg("--out").arg(&out).status()?;
            return Ok(if status.success() { ExitCode::SUCCESS } else { ExitCode::from(status.code().unwrap_or(1).clamp(1, 255) as u8) });
        }
        Command::Worker { batch } => {
            let interrupted = trials::run_worker(&batch)?;
            return Ok(if interrupted { ExitCode::from(ec_rig::interrupt::exit_code().unwrap_or(130)) } else { ExitCode::SUCCESS });
        }
        Command::Open(a) => (Experiment::Open, a.policies, a.common),
        Command::Grasp(a) => {
            grasp_params = a.grasp_params;
            (Experiment::Grasp, a.models, a.common)
        }
        Command::Task(mut a) => {
            grasp_params = a.grasp_params;
            task_policies = a.policies;
            a.common.scene = cluttered(a.common.scene);
            (Experiment::Task, a.models, a.common)
        }
        Command::Plot(Figure { recordings, labels, out }) => {
            let trials: Vec<(String, PathBuf)> = recordings
                .iter()
                .enumerate()
                .map(|(i, p)| {
                    (labels.get(i).cloned().unwrap_or_else(|| p.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default()), p.clone())
                })
                .collect();
            ec_runtime::plot::trial_figure(&trials, &out)?;
            println!("{}", out.display());
            return Ok(ExitCode::SUCCESS);
        }
    };
    let options = TrialsOptions {
        reuse_sidecars: !c.fresh_sidecars,
        pin_workers: !c.no_pin,
        ray: c.ray,
        inference_threads: c.inference_threads.map(|n| usize::try_from(n).unwrap_or(usize::MAX)),
        experiment,
        policies,
        task_policies,
        scenes: c.scene,
        n: u32::try_from(c.n).map_err(|_| anyhow::anyhow!("--n: {} is too large", c.n))?,
        seed: c.seed,
        workers: match c.workers {
            Some(w) => usize::try_from(w).unwrap_or(usize::MAX),
            None => std::thread::available_parallelism().map_or(1, |n| n.get().min(4)),
        },
        out: c.out,
        record_every: c.record_every,
        view_every: c.record_view,
        time_limit_s: experiment.time_limit_s(),
        urdf: ec_rig::env::default_urdf(),
        progress: !c.json && std::io::IsTerminal::is_terminal(&std::io::stderr()),
        grasp_params,
    };
    let report = trials::run_trials(&options)?;
    if c.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", trials::markdown(&report.cells, options.n));
        println!("\n{} trials run, {} already done, {:.1} s; tables in {}", report.ran, report.skipped, report.wall_s, report.out.display());
    }
    if report.interrupted {
        eprintln!("interrupted: the finished trials and the table are in {}; rerun to resume", report.out.display());
        return Ok(ExitCode::from(ec_rig::interrupt::exit_code().unwrap_or(130)));
    }
    Ok(ExitCode::SUCCESS)
}
