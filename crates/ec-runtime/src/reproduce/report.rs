//! The report of a reproduce run: `report.md` and a self-contained `report.html` (pictures inlined,
//! viewable offline), laid out like the paper's Table I (Grasp / Open / Full task × lock1 lock2
//! lock3 Avg, drawers beside), each cell with its rate, Wilson 95 % interval and k/n, the paper's
//! numbers beside ours, failure reasons, links to every failed trial's recording, pictures and
//! provenance.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::html::{html, relative, Report};
use super::plan::{trials_dir, ReproduceOptions};
use super::steps::{Ledger, Step};
use crate::trials::{read_results, wilson, TrialResult};

/// The paper's Table I (10 trials per lock); the drawer section reports 10/10 on both drawers.
const PAPER: &[(&str, &str, [Option<u32>; 3])] = &[
    ("grasp", "augmented", [Some(100), Some(100), Some(100)]),
    ("grasp", "demonstration", [Some(0), Some(0), Some(0)]),
    ("open", "augmented", [Some(100), Some(100), Some(100)]),
    ("open", "demonstration", [Some(0), Some(30), Some(20)]),
    ("task", "augmented", [Some(100), Some(100), Some(70)]),
    ("task", "demonstration", [None, None, None]),
];

/// Cells by (row, family), then by (method, scene).
type RowCells = BTreeMap<(String, String), BTreeMap<(String, String), CellTrials>>;

const ROWS: [(&str, &str); 3] = [("grasp", "Grasp"), ("open", "Open"), ("task", "Full task")];

/// One cell's trials, read from a run's results.
#[derive(Default)]
struct CellTrials {
    n: u32,
    successes: u32,
    errored: u32,
    failures: BTreeMap<String, u32>,
    /// (index, reason, recording) of each failed trial.
    failed: Vec<(u32, String, Option<String>)>,
    /// A recording of a success and of a failure.
    success_recording: Option<String>,
    peak_force: f64,
}

/// Results by (method, scene) of the current policies of a run (its summary names them).
fn cells_of(dir: &Path) -> BTreeMap<(String, String), CellTrials> {
    let current: Vec<String> = std::fs::read_to_string(dir.join("summary.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v["cells"].as_array().map(|cells| cells.iter().filter_map(|c| c["policy"].as_str().map(str::to_string)).collect()))
        .unwrap_or_default();
    let mut cells: BTreeMap<(String, String), CellTrials> = BTreeMap::new();
    for r in read_results(dir).into_iter().filter(|r| current.contains(&r.policy)) {
        let cell = cells.entry((r.method.clone(), r.scene.clone())).or_default();
        match r.outcome {
            ec_augment::judge::Outcome::Errored => cell.errored += 1,
            ec_augment::judge::Outcome::Success => {
                cell.n += 1;
                cell.successes += 1;
                cell.success_recording = cell.success_recording.take().or(r.recording.clone());
            }
            ec_augment::judge::Outcome::Failure => {
                cell.n += 1;
                let reason = r.reason.clone().unwrap_or_else(|| "unknown".into());
                *cell.failures.entry(reason.clone()).or_default() += 1;
                cell.failed.push((r.index, reason, r.recording.clone()));
            }
        }
        if r.method == "augmented" {
            cell.peak_force = cell.peak_force.max(r.peak_force_n);
        }
    }
    cells
}

fn rate_text(k: u32, n: u32) -> String {
    if n == 0 {
        return "–".into();
    }
    let ci = wilson(k, n);
    format!("{:.0} % [{:.0}–{:.0}] ({k}/{n})", 100.0 * f64::from(k) / f64::from(n), 100.0 * ci[0], 100.0 * ci[1])
}

fn method_label(method: &str) -> &'static str {
    if method == "augmented" {
        "w/ augmentation"
    } else {
        "w/o augmentation"
    }
}

/// Runs `ec` (this executable) quietly for a picture; a picture that cannot be made is left out.
fn ec_picture(args: &[String]) -> bool {
    let Ok(exe) = std::env::current_exe() else { return false };
    std::process::Command::new(exe).args(args).stdout(std::process::Stdio::null()).stderr(std::process::Stdio::null()).status().is_ok_and(|s| s.success())
}

/// Writes `report.md`, `report.html` and their pictures; returns the Markdown's path.
pub fn write_report(options: &ReproduceOptions, steps: &[Step], ledger: &Ledger) -> anyhow::Result<PathBuf> {
    let dir = &options.out;
    let pictures_dir = dir.join("report");
    std::fs::create_dir_all(&pictures_dir)?;
    let families = [("locks", vec!["lock1", "lock2", "lock3"]), ("drawers", vec!["drawer1", "drawer2"])];
    let mut report = Report { md: String::new(), pictures: Vec::new() };
    let md = &mut report.md;
    let z = options.sizes;
    writeln!(md, "# Table I, reproduced\n")?;
    writeln!(
        md,
        "`ec reproduce --n {} --seed {} --workers {}` (trainings: {} iterations, capped at {} min; {} funnel images; {} demonstrators × {} trials per lock). \
         Each cell: success rate [Wilson 95 % interval] (successes/n); *paper* beside it (10 trials per lock). Locks: one lock-1 demonstration; \
         drawers: one drawer-1 demonstration. Grasp: the mechanism moved during the approach; Full task: locks in clutter, drawers with another \
         background, moved likewise. Errored trials (a process died) are not in n.\n",
        z.n, options.seed, options.workers, z.iterations, z.minutes, z.images, z.demonstrators, z.demonstrator_n
    )?;
    let mut all_cells: RowCells = BTreeMap::new();
    for (row, _) in ROWS {
        for (family, _) in &families {
            all_cells.insert((row.to_string(), family.to_string()), cells_of(&trials_dir(dir, row, family)));
        }
    }
    for (family, mechanisms) in &families {
        writeln!(md, "## {}\n", if *family == "locks" { "Locks" } else { "Drawers" })?;
        write!(md, "| Row | Method |")?;
        for m in mechanisms {
            write!(md, " {m} |")?;
        }
        writeln!(md, " Avg. |\n|---|---|{}---|", "---|".repeat(mechanisms.len()))?;
        for (row, title) in ROWS {
            let cells = &all_cells[&(row.to_string(), family.to_string())];
            for method in ["augmented", "demonstration"] {
                write!(md, "| {title} | {} |", method_label(method))?;
                let (mut k, mut n) = (0, 0);
                for (i, m) in mechanisms.iter().enumerate() {
                    let cell = cells.iter().find(|((me, scene), _)| me == method && crate::trials::mechanism_of(scene) == *m).map(|(_, c)| c);
                    let ours = cell.map_or_else(|| "–".to_string(), |c| rate_text(c.successes, c.n));
                    k += cell.map_or(0, |c| c.successes);
                    n += cell.map_or(0, |c| c.n);
                    let paper = if *family == "locks" {
                        PAPER
                            .iter()
                            .find(|(r, me, _)| *r == row && *me == method)
                            .and_then(|(_, _, p)| p[i])
                            .map(|p| format!(" · *paper {p} %*"))
                            .unwrap_or_default()
                    } else if method == "augmented" && row == "task" {
                        " · *paper 100 %*".to_string()
                    } else {
                        String::new()
                    };
                    write!(md, " {ours}{paper} |")?;
                }
                writeln!(md, " {} |", if n > 0 { format!("{:.0} % ({k}/{n})", 100.0 * f64::from(k) / f64::from(n)) } else { "–".into() })?;
            }
        }
        writeln!(md)?;
    }
    writeln!(
        md,
        "## Failure reasons\n\nEvery failed trial links to its recording (MCAP: open it in Foxglove; `ec trials plot` / `ec trials strip` draw it).\n"
    )?;
    writeln!(md, "| Row | Method | Scene | Failures | Failed trials | Largest filtered force (augmented) |\n|---|---|---|---|---|---|")?;
    for ((row, _family), cells) in &all_cells {
        for ((method, scene), c) in cells {
            let failures =
                if c.failures.is_empty() { "none".to_string() } else { c.failures.iter().map(|(r, k)| format!("{r} {k}")).collect::<Vec<_>>().join(", ") };
            let links: Vec<String> =
                c.failed.iter().map(|(i, _, rec)| rec.as_ref().map_or_else(|| format!("{i}"), |p| format!("[{i}]({})", relative(dir, p)))).collect();
            let force = if method == "augmented" { format!("{:.1} N", c.peak_force) } else { String::new() };
            writeln!(md, "| {row} | {method} | {scene} | {failures} | {} | {force} |", if links.is_empty() { "–".into() } else { links.join(" ") })?;
        }
    }
    writeln!(md)?;
    search_section(md, dir)?;
    demonstrators_section(md, dir)?;
    pictures(&mut report, dir, &pictures_dir, &all_cells)?;
    provenance(&mut report.md, options, steps, ledger)?;
    let md_path = dir.join("report.md");
    crate::trials::write_file_atomic(&md_path, &report.md)?;
    let html_path = dir.join("report.html");
    crate::trials::write_file_atomic(&html_path, &html(&report, dir))?;
    Ok(md_path)
}

/// The search row: full-task trials with the lock outside the first view.
fn search_section(md: &mut String, dir: &Path) -> anyhow::Result<()> {
    let results = read_results(&trials_dir(dir, "search", "locks"));
    if results.is_empty() {
        return Ok(());
    }
    writeln!(md, "## Search

The full task (augmented) with the lock placed outside the first view (`:aside`: cluttered, |y| 0.36–0.44 m): the grasp must search. *searched*: trials whose first look found nothing.
")?;
    writeln!(
        md,
        "| Scene | Full task | searched | Failures |
|---|---|---|---|"
    )?;
    let mut scenes: BTreeMap<String, (u32, u32, u32, BTreeMap<String, u32>)> = BTreeMap::new();
    for r in results.iter().filter(|r| r.outcome != ec_augment::judge::Outcome::Errored) {
        let e = scenes.entry(r.scene.clone()).or_default();
        e.1 += 1;
        e.0 += u32::from(r.outcome == ec_augment::judge::Outcome::Success);
        e.2 += u32::from(r.grasp.as_ref().is_some_and(|g| g.searched));
        if let Some(reason) = &r.reason {
            *e.3.entry(reason.clone()).or_default() += 1;
        }
    }
    for (scene, (k, n, searched, failures)) in &scenes {
        let failures = if failures.is_empty() { "none".to_string() } else { failures.iter().map(|(r, c)| format!("{r} {c}")).collect::<Vec<_>>().join(", ") };
        writeln!(md, "| {scene} | {} | {searched}/{n} | {failures} |", rate_text(*k, *n))?;
    }
    writeln!(md)?;
    Ok(())
}

/// The Open row over demonstrators: per demonstration and pooled.
fn demonstrators_section(md: &mut String, dir: &Path) -> anyhow::Result<()> {
    let results = read_results(&dir.join("trials").join("open-demonstrators"));
    if results.is_empty() {
        return Ok(());
    }
    writeln!(md, "## Open over demonstrators\n\nOne lock-1 demonstration per demonstrator seed (the same placement), both policies from each, opening trials on locks 1–3. The paper: w/o augmentation 17 % pooled.\n")?;
    writeln!(md, "| Demonstrator | w/ augmentation | w/o augmentation |\n|---|---|---|")?;
    let mut per: BTreeMap<String, [(u32, u32); 2]> = BTreeMap::new();
    for r in &results {
        if r.outcome == ec_augment::judge::Outcome::Errored {
            continue;
        }
        let person = Path::new(&r.policy).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let person = person.trim_end_matches("-augmented").trim_end_matches("-baseline").to_string();
        let slot = &mut per.entry(person).or_default()[usize::from(r.method != "augmented")];
        slot.1 += 1;
        slot.0 += u32::from(r.outcome == ec_augment::judge::Outcome::Success);
    }
    let mut pooled = [(0, 0); 2];
    for (person, counts) in &per {
        writeln!(md, "| {person} | {} | {} |", rate_text(counts[0].0, counts[0].1), rate_text(counts[1].0, counts[1].1))?;
        for i in 0..2 {
            pooled[i].0 += counts[i].0;
            pooled[i].1 += counts[i].1;
        }
    }
    writeln!(md, "| **pooled** | {} | {} |\n", rate_text(pooled[0].0, pooled[0].1), rate_text(pooled[1].0, pooled[1].1))?;
    Ok(())
}

/// The force plots, camera strips and clips, made from the recordings.
fn pictures(report: &mut Report, dir: &Path, out: &Path, cells: &RowCells) -> anyhow::Result<()> {
    let s = |v: &str| v.to_string();
    let md = &mut report.md;
    writeln!(md, "## Pictures\n")?;
    let first = |row: &str, family: &str, method: &str, mechanism: &str| -> Option<String> {
        let c = cells.get(&(row.to_string(), family.to_string()))?;
        let (_, cell) = c.iter().find(|((m, scene), _)| m == method && crate::trials::mechanism_of(scene) == mechanism)?;
        cell.success_recording.clone().or_else(|| cell.failed.iter().find_map(|f| f.2.clone()))
    };
    let families = [("locks", ["lock1", "lock2", "lock3"].as_slice()), ("drawers", ["drawer1", "drawer2"].as_slice())];
    for (family, mechanisms) in families {
        let (clip_runs, task_runs) = (read_results(&trials_dir(dir, "clips", family)), read_results(&trials_dir(dir, "task", family)));
        for m in mechanisms {
            // Force and progress: one augmented and one baseline opening.
            if let (Some(a), Some(b)) = (first("open", family, "augmented", m), first("open", family, "demonstration", m)) {
                let file = out.join(format!("open-{m}.png"));
                if ec_picture(&[
                    s("trials"),
                    s("plot"),
                    a,
                    b,
                    s("--label"),
                    s("augmented"),
                    s("--label"),
                    s("baseline"),
                    s("--out"),
                    file.display().to_string(),
                ]) {
                    report.pictures.push((format!("Opening {m}: force and progress, augmented (top) and baseline (bottom)"), file));
                }
            }
            // Camera strips: a success and a failure of each grasp cell.
            for method in ["augmented", "demonstration"] {
                let Some(c) = cells.get(&("grasp".to_string(), family.to_string())) else { continue };
                let Some((_, cell)) = c.iter().find(|((me, scene), _)| me == method && crate::trials::mechanism_of(scene) == *m) else { continue };
                let mut args = vec![s("trials"), s("strip")];
                let mut labels = Vec::new();
                if let Some(r) = &cell.success_recording {
                    args.push(r.clone());
                    labels.push(s("success"));
                }
                if let Some((i, reason, Some(r))) = cell.failed.first() {
                    args.push(r.clone());
                    labels.push(format!("failure (trial {i}: {reason})"));
                }
                if labels.is_empty() {
                    continue;
                }
                for l in &labels {
                    args.extend([s("--label"), l.clone()]);
                }
                let file = out.join(format!("grasp-{m}-{method}.png"));
                args.extend([s("--out"), file.display().to_string()]);
                if ec_picture(&args) {
                    report.pictures.push((format!("Grasp {m}, {}: {}", method_label(method), labels.join(", ")), file));
                }
            }
            // A full-task clip: trial 0 again with the third-person view (the clips step), else
            // the table's first recording, its wrist view only.
            let file = out.join(format!("task-{m}.gif"));
            if let Some((recording, caption)) = task_clip(&clip_runs, &task_runs, m) {
                if clip(&recording, &file) {
                    report.pictures.push((caption, file));
                }
            } else if let Some(r) = first("task", family, "augmented", m) {
                if clip(&r, &file) {
                    report.pictures.push((format!("Full task {m} (augmented): the wrist camera, detections drawn"), file));
                }
            }
        }
    }
    for (caption, file) in &report.pictures {
        writeln!(md, "**{caption}**\n\n![{caption}]({})\n", relative(dir, &file.display().to_string()))?;
    }
    Ok(())
}

/// The clips step's rerun of `mechanism`'s augmented full-task trial 0 (recorded with the
/// third-person view): its recording and a caption that says whether the rerun matched the
/// table's trial 0 (outcome and state digest: the same seed must give the same trial).
fn task_clip(clip_runs: &[TrialResult], task_runs: &[TrialResult], mechanism: &str) -> Option<(String, String)> {
    let rerun = clip_runs.iter().find(|r| r.method == "augmented" && crate::trials::mechanism_of(&r.scene) == mechanism)?;
    let recording = rerun.recording.clone()?;
    let table = task_runs.iter().find(|r| r.policy == rerun.policy && r.scene == rerun.scene && r.index == rerun.index);
    let outcome =
        |r: &TrialResult| format!("{}{}", format!("{:?}", r.outcome).to_lowercase(), r.reason.as_ref().map(|x| format!(" ({x})")).unwrap_or_default());
    let check = match &table {
        Some(t) if t.outcome == rerun.outcome && t.state_digest == rerun.state_digest => {
            "the same outcome and state digest as the table's run of it".to_string()
        }
        Some(t) => format!("the table's run of it: {}, state digest {} (this rerun: {}): not reproduced", outcome(t), t.state_digest, rerun.state_digest),
        None => "not in the table".to_string(),
    };
    let caption = format!(
        "Full task {mechanism} (augmented), trial {}: {}; wrist camera with its detections (left) and the scene (right); {check}",
        rerun.index,
        outcome(rerun)
    );
    Some((recording, caption))
}

/// A GIF of a trial's camera frames (`python -m ec_perception.detector clip`).
fn clip(recording: &str, out: &Path) -> bool {
    let Ok(mut command) = ec_rig::env::perception_module("detector") else { return false };
    command.args(["clip", recording, "--out"]).arg(out).stdout(std::process::Stdio::null()).stderr(std::process::Stdio::null());
    command.status().is_ok_and(|s| s.success())
}

/// Commit, seeds, versions, machine and the time of every step.
fn provenance(md: &mut String, options: &ReproduceOptions, steps: &[Step], ledger: &Ledger) -> anyhow::Result<()> {
    writeln!(md, "## Provenance\n")?;
    let git = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .current_dir(ec_rig::env::project_root())
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    // The code that ran each step, from its stamp; the checkout only where it differs.
    let mut ran_at: BTreeMap<String, usize> = BTreeMap::new();
    for stamp in steps.iter().filter_map(|s| ledger.stamp(&s.name)) {
        *ran_at.entry(if stamp.commit.is_empty() { "unrecorded".into() } else { stamp.commit }).or_default() += 1;
    }
    let commits: Vec<String> = ran_at.iter().map(|(c, n)| format!("`{c}` ({n} steps)")).collect();
    writeln!(md, "- commit of the `ec` that ran the steps (`+changes`: built with uncommitted changes): {}", commits.join(", "))?;
    let checkout = git(&["rev-parse", "HEAD"]).unwrap_or_else(|| "unknown (not a git checkout)".into());
    let dirty = git(&["status", "--porcelain", "--untracked-files=no"]).is_some_and(|s| !s.is_empty());
    let checkout = format!("{checkout}{}", if dirty { "+changes" } else { "" });
    if ran_at.keys().any(|c| *c != checkout) {
        writeln!(md, "- the checkout when this report was written: `{checkout}`")?;
    }
    let people = match options.sizes.demonstrators {
        0 => "no demonstrators row".to_string(),
        k => format!("demonstrator seeds 0–{}", k - 1),
    };
    writeln!(md, "- `ec` {}; seeds: trials and scenes `--seed {}`, {people}", env!("CARGO_PKG_VERSION"), options.seed)?;
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| t.lines().find(|l| l.starts_with("model name")).map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string()));
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    writeln!(md, "- machine: {} cores, {}", cores, cpu.unwrap_or_else(|| "unknown CPU".into()))?;
    if let Some(out) = ec_rig::env::perception_module("versions").ok().and_then(|mut c| c.output().ok()) {
        let text = String::from_utf8_lossy(&out.stdout);
        if out.status.success() && !text.trim().is_empty() {
            writeln!(md, "- Python packages: {}", text.trim())?;
        }
    }
    writeln!(
        md,
        "- detector trainings: an iteration budget ({} iterations, deterministic torch), capped at {} min (a capped training says so in its model card)",
        options.sizes.iterations, options.sizes.minutes
    )?;
    writeln!(md, "\n| Step | Group | Wall time | Finished |\n|---|---|---|---|")?;
    let mut groups: BTreeMap<String, f64> = BTreeMap::new();
    for step in steps {
        if let Some(stamp) = ledger.stamp(&step.name) {
            *groups.entry(stamp.group.clone()).or_default() += stamp.wall_s;
            writeln!(md, "| {} | {} | {:.1} s | {} |", step.name, stamp.group, stamp.wall_s, stamp.finished)?;
        } else {
            writeln!(md, "| {} | {} | not run | |", step.name, step.group)?;
        }
    }
    let total: f64 = groups.values().sum();
    writeln!(
        md,
        "\nBy group: {} — total {:.1} min.",
        groups.iter().map(|(g, s)| format!("{g} {:.1} min", s / 60.0)).collect::<Vec<_>>().join(", "),
        total / 60.0
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_carry_their_interval() {
        assert_eq!(rate_text(50, 50), "100 % [93–100] (50/50)");
        assert_eq!(rate_text(0, 0), "–");
    }
}
