//! The table of a run: cells of (experiment, method, scene) with Wilson 95 % intervals and
//! failure reasons, as Markdown laid out like the paper's Table I, and as CSV.

use std::collections::BTreeMap;
use std::path::Path;

use ec_augment::contact_forces::{ForceSpread, SETTLE_S};
use ec_augment::judge::Outcome;
use serde::Serialize;

use super::types::{write_atomic, PolicyEntry, TrialResult, TrialsOptions};

/// One cell of the table.
#[derive(Debug, Clone, Serialize)]
pub struct Cell {
    pub experiment: String,
    pub method: String,
    pub policy: String,
    pub scene: String,
    pub n: u32,
    pub successes: u32,
    pub rate: f64,
    pub ci95: [f64; 2],
    pub failures: BTreeMap<String, u32>,
    pub errored: u32,
    /// The policy's applied force over the cell's trials that ran one (`[worst, median]`, N).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub forces: Option<ForceSpread>,
}

/// The file names of a cell's policy (`a.pt + b.json` for the full task's pair).
fn file_names(policy: &str) -> String {
    policy.split(" + ").map(|p| Path::new(p).file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default()).collect::<Vec<_>>().join("` + `")
}

/// Wilson score interval at 95 %.
pub fn wilson(successes: u32, n: u32) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let (k, n) = (f64::from(successes), f64::from(n));
    let z = 1.959_963_984_540_054;
    let p = k / n;
    let denom = 1.0 + z * z / n;
    let center = (p + z * z / (2.0 * n)) / denom;
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / denom;
    [(center - half).max(0.0), (center + half).min(1.0)]
}

pub(crate) fn running_rates(cells: &[Cell]) -> String {
    cells.iter().filter(|c| c.n > 0).map(|c| format!("{}/{} {}/{}", c.method, c.scene, c.successes, c.n)).collect::<Vec<_>>().join("  ")
}

pub(crate) fn cells(options: &TrialsOptions, policies: &[PolicyEntry], results: &BTreeMap<(usize, String, u32), TrialResult>) -> Vec<Cell> {
    let mut out = Vec::new();
    for (p, entry) in policies.iter().enumerate() {
        for scene in &options.scenes {
            let mut cell = Cell {
                experiment: options.experiment.name().into(),
                method: entry.method.clone(),
                policy: entry.label(),
                scene: scene.clone(),
                n: 0,
                successes: 0,
                rate: 0.0,
                ci95: [0.0, 1.0],
                failures: BTreeMap::new(),
                errored: 0,
                forces: None,
            };
            let runs = results.range((p, scene.clone(), 0)..=(p, scene.clone(), u32::MAX)).map(|(_, r)| r);
            cell.forces = ForceSpread::of(runs.filter(|r| r.outcome != Outcome::Errored).filter_map(|r| r.forces.as_ref()));
            for r in results.range((p, scene.clone(), 0)..=(p, scene.clone(), u32::MAX)).map(|(_, r)| r) {
                match r.outcome {
                    Outcome::Errored => cell.errored += 1,
                    Outcome::Success => {
                        cell.n += 1;
                        cell.successes += 1;
                    }
                    Outcome::Failure => {
                        cell.n += 1;
                        *cell.failures.entry(r.reason.clone().unwrap_or_else(|| "unknown".into())).or_default() += 1;
                    }
                }
            }
            if cell.n > 0 {
                cell.rate = f64::from(cell.successes) / f64::from(cell.n);
                cell.ci95 = wilson(cell.successes, cell.n);
            }
            out.push(cell);
        }
    }
    out
}

/// The Markdown table, laid out like the paper's Table I (one row per method/policy).
pub fn markdown(cells: &[Cell], n_per_cell: u32) -> String {
    let mut scenes: Vec<&str> = Vec::new();
    let mut rows: Vec<(&str, &str)> = Vec::new();
    for c in cells {
        if !scenes.contains(&c.scene.as_str()) {
            scenes.push(&c.scene);
        }
        if !rows.contains(&(c.method.as_str(), c.policy.as_str())) {
            rows.push((&c.method, &c.policy));
        }
    }
    let experiment = cells.first().map_or("open", |c| c.experiment.as_str());
    let title = if experiment == "task" { "Full task".to_string() } else { capitalise(experiment) };
    let mut s = format!("### {title} (n = {n_per_cell} per cell; success rate [Wilson 95 % interval])\n\n");
    s += &format!("| Method | {} | Avg. |\n|---|{}---|\n", scenes.join(" | "), "---|".repeat(scenes.len()));
    for (method, policy) in &rows {
        let label = if *method == "augmented" { "w/ augmentation" } else { "w/o augmentation" };
        let name = file_names(policy);
        let mut line = format!("| {label} (`{name}`) |");
        let (mut k, mut n) = (0, 0);
        for scene in &scenes {
            match cells.iter().find(|c| c.method == *method && c.policy == *policy && c.scene == *scene) {
                Some(c) if c.n > 0 => {
                    k += c.successes;
                    n += c.n;
                    line += &format!(" {:.0} % [{:.0}–{:.0}] ({}/{}) |", 100.0 * c.rate, 100.0 * c.ci95[0], 100.0 * c.ci95[1], c.successes, c.n);
                }
                _ => line += " – |",
            }
        }
        line += &if n > 0 { format!(" {:.0} % ({k}/{n}) |\n", 100.0 * f64::from(k) / f64::from(n)) } else { " – |\n".into() };
        s += &line;
    }
    s += "\nFailure reasons (errored trials, where a process died, are not counted in n):\n\n| Method | Scene | Failures | Errored |\n|---|---|---|---|\n";
    for c in cells {
        let failures =
            if c.failures.is_empty() { "none".to_string() } else { c.failures.iter().map(|(r, k)| format!("{r} {k}")).collect::<Vec<_>>().join(", ") };
        let name = file_names(&c.policy);
        s += &format!("| {} (`{name}`) | {} | {failures} | {} |\n", c.method, c.scene, c.errored);
    }
    if cells.iter().any(|c| c.forces.is_some()) {
        s += &format!(
            "\nApplied force during the policy's steps, worst trial (median trial), N: the filtered force's 95th percentile in a step and its peak, the raw force's standard deviation in a step after its first {SETTLE_S} s:\n\n| Method | Scene | p95 | peak | raw std |\n|---|---|---|---|---|\n"
        );
        for c in cells {
            if let Some(f) = &c.forces {
                let fig = |v: [f64; 2]| format!("{:.1} ({:.1})", v[0], v[1]);
                s += &format!("| {} | {} | {} | {} | {} |\n", c.method, c.scene, fig(f.filtered_p95_n), fig(f.filtered_peak_n), fig(f.raw_std_n));
            }
        }
    }
    s
}

fn capitalise(s: &str) -> String {
    let mut c = s.chars();
    c.next().map(|f| f.to_uppercase().collect::<String>() + c.as_str()).unwrap_or_default()
}

pub fn csv(cells: &[Cell]) -> String {
    let mut s = String::from("experiment,method,policy,scene,n,successes,rate,ci95_lo,ci95_hi,errored,failures\n");
    for c in cells {
        let failures = c.failures.iter().map(|(r, k)| format!("{r}={k}")).collect::<Vec<_>>().join(";");
        s += &format!(
            "{},{},{},{},{},{},{:.4},{:.4},{:.4},{},{}\n",
            c.experiment, c.method, c.policy, c.scene, c.n, c.successes, c.rate, c.ci95[0], c.ci95[1], c.errored, failures
        );
    }
    s
}

pub(crate) fn write_tables(out: &Path, cells: &[Cell], n: u32) -> anyhow::Result<()> {
    write_atomic(&out.join("table.md"), &markdown(cells, n))?;
    write_atomic(&out.join("table.csv"), &csv(cells))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cell(method: &str, scene: &str, successes: u32, n: u32, failures: &[(&str, u32)]) -> Cell {
        Cell {
            experiment: "open".into(),
            method: method.into(),
            policy: format!("runs/{method}.json"),
            scene: scene.into(),
            n,
            successes,
            rate: f64::from(successes) / f64::from(n),
            ci95: wilson(successes, n),
            failures: failures.iter().map(|(r, k)| (r.to_string(), *k)).collect(),
            errored: 0,
            forces: None,
        }
    }

    #[test]
    fn wilson_matches_known_intervals() {
        let close = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).abs() < 5e-5 && (a[1] - b[1]).abs() < 5e-5;
        assert!(close(wilson(10, 10), [0.7225, 1.0]), "{:?}", wilson(10, 10));
        assert!(close(wilson(5, 10), [0.2366, 0.7634]), "{:?}", wilson(5, 10));
        assert!(close(wilson(50, 50), [0.9287, 1.0]), "{:?}", wilson(50, 50));
        assert!(close(wilson(0, 20), [0.0, 0.1611]), "{:?}", wilson(0, 20));
        assert_eq!(wilson(0, 0), [0.0, 1.0]);
    }

    #[test]
    fn markdown_has_a_row_per_method_and_the_failure_reasons() {
        let cells = [
            cell("augmented", "lock1", 10, 10, &[]),
            cell("augmented", "lock2", 9, 10, &[("stalled_in_channel", 1)]),
            cell("demonstration", "lock1", 0, 10, &[("overshoot_above_channel", 7), ("timeout", 3)]),
        ];
        let md = markdown(&cells, 10);
        assert!(md.starts_with("### Open (n = 10 per cell;"), "{md}");
        assert!(md.contains("| Method | lock1 | lock2 | Avg. |"), "{md}");
        assert!(md.contains("| w/ augmentation (`augmented.json`) | 100 % [72–100] (10/10) | 90 % [60–98] (9/10) | 95 % (19/20) |"), "{md}");
        assert!(md.contains("| w/o augmentation (`demonstration.json`) | 0 % [0–28] (0/10) | – | 0 % (0/10) |"), "{md}");
        assert!(md.contains("| demonstration (`demonstration.json`) | lock1 | overshoot_above_channel 7, timeout 3 | 0 |"), "{md}");
        assert!(md.contains("| augmented (`augmented.json`) | lock1 | none | 0 |"), "{md}");
    }

    #[test]
    fn csv_has_one_line_per_cell() {
        let text = csv(&[cell("augmented", "lock2", 9, 10, &[("stalled_in_channel", 1)])]);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], "experiment,method,policy,scene,n,successes,rate,ci95_lo,ci95_hi,errored,failures");
        assert_eq!(lines[1], "open,augmented,runs/augmented.json,lock2,10,9,0.9000,0.5958,0.9821,0,stalled_in_channel=1");
        assert_eq!(lines.len(), 2);
    }
}
