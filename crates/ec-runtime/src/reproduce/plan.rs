//! The steps of Table I, in the order they depend on each other: demonstrations (lock 1, drawer
//! 1), the contact augmentation and its baseline, the vision augmentation and its baseline, the
//! four trainings, the Grasp, Open and Full-task rows on locks 1–3 and drawers 1–2 for both
//! methods, and the Open row over several demonstrators.

use std::path::{Path, PathBuf};

use serde::Serialize;

use super::steps::Step;

/// What `ec reproduce` was asked for.
#[derive(Debug, Clone, Serialize)]
pub struct ReproduceOptions {
    pub out: PathBuf,
    pub sizes: Sizes,
    pub seed: u64,
    pub workers: usize,
    /// The rows to make (of [`plan::ROW_NAMES`]); the steps they need come with them.
    pub rows: Vec<String>,
    /// Run the trial steps on this Ray cluster.
    pub ray: Option<String>,
    pub progress: bool,
}

/// How big the run is.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Sizes {
    /// Trials per cell of the Grasp, Open and Full-task rows.
    pub n: u32,
    /// Each detector training's iteration budget (reproducible), capped by `minutes`.
    pub iterations: u32,
    pub minutes: f64,
    /// Images of each vision augmentation (the funnel).
    pub images: u32,
    /// Demonstrators of the Open row over people (demonstrator seeds 0 … k−1), and its trials
    /// per cell.
    pub demonstrators: u32,
    pub demonstrator_n: u32,
}

impl Sizes {
    /// `ec reproduce --n 50`: the README's table. 600 iterations (6.5–7.5 min per training here)
    /// measured 97 % on the locks' full task at n = 10; a 319-iteration model read 73 %.
    pub fn full(n: u32) -> Self {
        Self { n, iterations: 600, minutes: 12.0, images: crate::augment::vision::DEFAULT_IMAGES as u32, demonstrators: 10, demonstrator_n: 10 }
    }
}

/// The mechanism families: the demonstrated one, the trial scenes of each row.
struct Family {
    /// `lock1` or `drawer1`: the demonstrated mechanism.
    demo: &'static str,
    /// `locks` or `drawers`.
    name: &'static str,
    /// Grasp and Open rows' scenes.
    scenes: &'static [&'static str],
    /// The full task's: cluttered locks; drawers with another background (the paper's).
    task_scenes: &'static [&'static str],
    /// Seconds per training iteration on these 2 cores (for the ETA).
    s_per_iteration: f64,
}

const FAMILIES: [Family; 2] = [
    Family {
        demo: "lock1",
        name: "locks",
        scenes: &["lock1", "lock2", "lock3"],
        task_scenes: &["lock1:clutter", "lock2:clutter", "lock3:clutter"],
        s_per_iteration: 0.35,
    },
    Family {
        demo: "drawer1",
        name: "drawers",
        scenes: &["drawer1:background", "drawer2:background"],
        task_scenes: &["drawer1:background", "drawer2:background"],
        s_per_iteration: 0.62,
    },
];

fn s(v: impl ToString) -> String {
    v.to_string()
}

fn path(p: &Path) -> String {
    p.display().to_string()
}

/// The report's clips record the third-person view every this many control ticks (5 Hz).
pub const CLIP_VIEW_EVERY: u64 = 200;

/// The rows `ec reproduce --rows` can choose.
pub const ROW_NAMES: [&str; 5] = ["grasp", "open", "task", "search", "demonstrators"];

/// The pipeline for `options`: the trial steps of its rows and every step they need (a step is
/// needed when it writes a file a needed step reads).
pub fn plan(options: &ReproduceOptions) -> Vec<Step> {
    let all = all_steps(options);
    let row_of = |step: &Step| ROW_NAMES.iter().find(|r| step.name.starts_with(&format!("trials-{r}-")) || step.name == format!("trials-open-{r}")).copied();
    let mut needed: Vec<bool> = all.iter().map(|s| s.name.starts_with("trials-") && row_of(s).is_some_and(|r| options.rows.iter().any(|x| x == r))).collect();
    // The demonstrators' row is `trials-open-demonstrators`, not the Open row's; the clips come
    // with the Full-task row.
    for (i, s) in all.iter().enumerate() {
        if s.name == "trials-open-demonstrators" {
            needed[i] = options.rows.iter().any(|r| r == "demonstrators");
        }
        if s.name.starts_with("clips-") {
            needed[i] = options.rows.iter().any(|r| r == "task");
        }
    }
    for i in (0..all.len()).rev() {
        if needed[i] {
            for j in 0..i {
                if all[j].outputs.iter().any(|o| all[i].inputs.contains(o)) {
                    needed[j] = true;
                }
            }
        }
    }
    all.into_iter().zip(needed).filter_map(|(s, keep)| keep.then_some(s)).collect()
}

fn all_steps(options: &ReproduceOptions) -> Vec<Step> {
    let (dir, z, seed) = (&options.out, options.sizes, options.seed);
    let workers = options.workers.max(1) as f64;
    let mut steps = Vec::new();
    let trial_common = |n: u32, out: &Path| {
        let mut a = vec![s("--n"), s(n), s("--seed"), s(seed), s("--workers"), s(options.workers), s("--out"), path(out)];
        if let Some(r) = &options.ray {
            a.extend([s("--ray"), r.clone()]);
        }
        a
    };
    for f in &FAMILIES {
        let demo = dir.join("demos").join(format!("{}-demo.mcap", f.demo));
        steps.push(Step {
            name: format!("demo-{}", f.demo),
            group: "demonstrations",
            args: vec![s("demo"), s("record"), s("--scene"), s(f.demo), s("--seed"), s(seed), s("--out"), path(&demo), s("--force")],
            inputs: vec![],
            outputs: vec![demo.clone()],
            expected_s: 25.0,
        });
        let policy = |method: &str| dir.join("policies").join(format!("{}-{method}.json", f.demo));
        for (method, file) in [("augmented", policy("augmented")), ("demonstration", policy("baseline"))] {
            steps.push(policy_step(format!("policy-{}-{method}", f.demo), "contact augmentation", &demo, method, &file));
        }
        let dataset = |kind: &str| dir.join("datasets").join(format!("{}-{kind}.mcap", f.demo));
        for (method, file) in [("augmented", dataset("funnel")), ("demonstration", dataset("demo-frames"))] {
            steps.push(Step {
                name: format!("dataset-{}-{method}", f.demo),
                group: "vision augmentation",
                args: vec![
                    s("augment"),
                    s("vision"),
                    s("--demo"),
                    path(&demo),
                    s("--method"),
                    s(method),
                    s("--images"),
                    s(z.images),
                    s("--seed"),
                    s(seed),
                    s("--out"),
                    path(&file),
                    s("--force"),
                ],
                inputs: vec![demo.clone()],
                outputs: vec![file],
                expected_s: if method == "augmented" { f64::from(z.images) / 50.0 } else { 5.0 },
            });
        }
        let model = |kind: &str| dir.join("models").join(format!("{}-{kind}.pt", f.demo));
        for (kind, data) in [("aug", dataset("funnel")), ("baseline", dataset("demo-frames"))] {
            let out = model(kind);
            steps.push(Step {
                name: format!("train-{}-{kind}", f.demo),
                group: "training",
                args: vec![
                    s("train"),
                    s("detector"),
                    s("--dataset"),
                    path(&data),
                    s("--iterations"),
                    s(z.iterations),
                    s("--minutes"),
                    s(z.minutes),
                    s("--seed"),
                    s(seed),
                    s("--out"),
                    path(&out),
                    s("--force"),
                ],
                inputs: vec![data],
                outputs: vec![out.clone(), crate::model_card::ModelCard::path_for(&out)],
                expected_s: (f64::from(z.iterations) * f.s_per_iteration).min(z.minutes * 60.0) + 20.0,
            });
        }
        let (aug_pt, base_pt, aug_json, base_json) = (model("aug"), model("baseline"), policy("augmented"), policy("baseline"));
        let scenes = f.scenes.join(",");
        let cells = |k: usize| (k * 2) as f64 * f64::from(z.n) / workers;
        let grasp_out = dir.join("trials").join(format!("grasp-{}", f.name));
        let mut args = vec![s("trials"), s("grasp"), s("--model"), path(&aug_pt), s("--model"), path(&base_pt), s("--scene"), scenes.clone()];
        args.extend(trial_common(z.n, &grasp_out));
        steps.push(trials_step(
            format!("trials-grasp-{}", f.name),
            "trials",
            args,
            vec![aug_pt.clone(), base_pt.clone()],
            &grasp_out,
            cells(f.scenes.len()) * 7.0 + 15.0,
        ));
        let open_out = dir.join("trials").join(format!("open-{}", f.name));
        let mut args = vec![s("trials"), s("open"), s("--policy"), path(&aug_json), s("--policy"), path(&base_json), s("--scene"), scenes];
        args.extend(trial_common(z.n, &open_out));
        steps.push(trials_step(
            format!("trials-open-{}", f.name),
            "trials",
            args,
            vec![aug_json.clone(), base_json.clone()],
            &open_out,
            cells(f.scenes.len()) * 1.5 + 5.0,
        ));
        let task_out = dir.join("trials").join(format!("task-{}", f.name));
        let mut args = vec![
            s("trials"),
            s("task"),
            s("--model"),
            path(&aug_pt),
            s("--policy"),
            path(&aug_json),
            s("--model"),
            path(&base_pt),
            s("--policy"),
            path(&base_json),
            s("--scene"),
            f.task_scenes.join(","),
        ];
        args.extend(trial_common(z.n, &task_out));
        steps.push(trials_step(
            format!("trials-task-{}", f.name),
            "trials",
            args,
            vec![aug_pt.clone(), base_pt, aug_json.clone(), base_json],
            &task_out,
            cells(f.task_scenes.len()) * 10.0 + 15.0,
        ));
        // The report's clips: trial 0 of each augmented full-task cell again, with the
        // third-person view recorded (the report checks it against the table's trial 0).
        let clips_out = trials_dir(dir, "clips", f.name);
        let mut args = vec![s("trials"), s("task"), s("--model"), path(&aug_pt), s("--policy"), path(&aug_json), s("--scene"), f.task_scenes.join(",")];
        args.extend([s("--record-view"), s(CLIP_VIEW_EVERY)]);
        args.extend(trial_common(1, &clips_out));
        steps.push(trials_step(
            format!("clips-{}", f.name),
            "report clips",
            args,
            vec![aug_pt.clone(), aug_json.clone()],
            &clips_out,
            (f.task_scenes.len() as f64 / workers).ceil() * 25.0 + 5.0,
        ));
        // The search row: the full task with the lock outside the first view (augmented only).
        if f.name == "locks" {
            let search_out = trials_dir(dir, "search", f.name);
            let aside: Vec<String> = f.scenes.iter().map(|m| format!("{m}:aside")).collect();
            let mut args = vec![s("trials"), s("task"), s("--model"), path(&aug_pt), s("--policy"), path(&aug_json), s("--scene"), aside.join(",")];
            args.extend(trial_common(z.n, &search_out));
            steps.push(trials_step(
                format!("trials-search-{}", f.name),
                "trials",
                args,
                vec![aug_pt, aug_json],
                &search_out,
                f64::from(z.n) * f.scenes.len() as f64 / workers * 25.0 + 15.0,
            ));
        }
    }
    steps.extend(demonstrators(options));
    steps
}

/// The Open row over people: one lock-1 demonstration per demonstrator seed (the same lock
/// placement), both policies from each, opening trials on locks 1–3.
fn demonstrators(options: &ReproduceOptions) -> Vec<Step> {
    let (dir, z, seed) = (&options.out, options.sizes, options.seed);
    if z.demonstrators == 0 {
        return Vec::new();
    }
    let people = dir.join("demonstrators");
    let mut steps = Vec::new();
    let mut policies = Vec::new();
    for person in 0..z.demonstrators {
        let demo = people.join(format!("lock1-person{person}.mcap"));
        steps.push(Step {
            name: format!("demo-lock1-person{person}"),
            group: "demonstrators",
            args: vec![
                s("demo"),
                s("record"),
                s("--scene"),
                s("lock1"),
                s("--seed"),
                s(seed),
                s("--demonstrator-seed"),
                s(person),
                s("--out"),
                path(&demo),
                s("--force"),
            ],
            inputs: vec![],
            outputs: vec![demo.clone()],
            expected_s: 25.0,
        });
        for (method, kind) in [("augmented", "augmented"), ("demonstration", "baseline")] {
            let file = people.join(format!("lock1-person{person}-{kind}.json"));
            steps.push(policy_step(format!("policy-lock1-person{person}-{method}"), "demonstrators", &demo, method, &file));
            policies.push(file);
        }
    }
    let out = dir.join("trials").join("open-demonstrators");
    let mut args = vec![s("trials"), s("open")];
    for p in &policies {
        args.extend([s("--policy"), path(p)]);
    }
    args.extend([s("--scene"), s("lock1,lock2,lock3"), s("--n"), s(z.demonstrator_n), s("--seed"), s(seed), s("--workers"), s(options.workers)]);
    args.extend([s("--out"), path(&out)]);
    if let Some(r) = &options.ray {
        args.extend([s("--ray"), r.clone()]);
    }
    let trials = policies.len() as f64 * 3.0 * f64::from(z.demonstrator_n);
    steps.push(trials_step("trials-open-demonstrators".into(), "demonstrators", args, policies, &out, trials * 1.5 / options.workers.max(1) as f64 + 5.0));
    steps
}

/// A step that augments `demo`'s contact with `method` into the policy `file`.
fn policy_step(name: String, group: &'static str, demo: &Path, method: &str, file: &Path) -> Step {
    let args = vec![s("augment"), s("contact"), s("--demo"), path(demo), s("--method"), s(method), s("--out"), path(file), s("--force")];
    Step { name, group, args, inputs: vec![demo.to_path_buf()], outputs: vec![file.to_path_buf()], expected_s: 5.0 }
}

/// A step that runs trials into `out` (done once its `summary.json` is there).
fn trials_step(name: String, group: &'static str, args: Vec<String>, inputs: Vec<PathBuf>, out: &Path, expected_s: f64) -> Step {
    Step { name, group, args, inputs, outputs: vec![out.join("summary.json")], expected_s }
}

/// Where a family's trial run of `row` (`grasp`, `open`, `task`) writes.
pub fn trials_dir(dir: &Path, row: &str, family: &str) -> PathBuf {
    dir.join("trials").join(format!("{row}-{family}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn options(rows: &[&str]) -> ReproduceOptions {
        ReproduceOptions {
            out: PathBuf::from("/r"),
            sizes: Sizes::full(50),
            seed: 0,
            workers: 2,
            rows: rows.iter().map(|r| r.to_string()).collect(),
            ray: None,
            progress: false,
        }
    }

    #[test]
    fn every_step_reads_only_what_an_earlier_step_wrote() {
        let steps = plan(&options(&ROW_NAMES));
        let names: Vec<&str> = steps.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names.len(), names.iter().collect::<std::collections::BTreeSet<_>>().len(), "unique names: {names:?}");
        for (i, step) in steps.iter().enumerate() {
            for input in &step.inputs {
                assert!(steps[..i].iter().any(|s| s.outputs.contains(input)), "{}: {} is made by no earlier step", step.name, input.display());
            }
        }
        // The whole table: 3 rows × 2 families, the demonstrators' row, 4 trainings.
        for row in ["grasp", "open", "task"] {
            for family in ["locks", "drawers"] {
                assert!(names.contains(&format!("trials-{row}-{family}").as_str()), "{names:?}");
            }
        }
        assert!(names.contains(&"trials-search-locks"), "{names:?}");
        assert!(names.contains(&"clips-locks") && names.contains(&"clips-drawers"), "{names:?}");
        assert!(names.contains(&"trials-open-demonstrators"));
        assert_eq!(names.iter().filter(|n| n.starts_with("train-")).count(), 4);
        assert_eq!(names.iter().filter(|n| n.starts_with("demo-lock1-person")).count(), 10);
    }

    #[test]
    fn a_row_brings_only_the_steps_it_needs() {
        let steps = plan(&options(&["open"]));
        let names: Vec<&str> = steps.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "demo-lock1",
                "policy-lock1-augmented",
                "policy-lock1-demonstration",
                "trials-open-locks",
                "demo-drawer1",
                "policy-drawer1-augmented",
                "policy-drawer1-demonstration",
                "trials-open-drawers"
            ]
        );
        let grasp = plan(&options(&["grasp"]));
        assert!(grasp.iter().all(|s| !s.name.starts_with("policy-")), "the grasp row needs no policy");
        assert_eq!(grasp.iter().filter(|s| s.name.starts_with("train-")).count(), 4);
        let people = plan(&options(&["demonstrators"]));
        assert!(people.iter().all(|s| s.group == "demonstrators"), "{:?}", people.iter().map(|s| &s.name).collect::<Vec<_>>());
    }
}
