//! Drawers by vision through the real loop (Rust runtime + Python MuJoCo sidecar + torch): the
//! funnel for a level approach toward a drawer's front, the yaw cue learned from the handle bar's
//! own axis, and grasp trials that start from the level observation pose.

use std::path::PathBuf;
use std::sync::OnceLock;

mod common;
use common::*;

use ec_rig::recording;

struct Funnel {
    dataset: PathBuf,
    summary: serde_json::Value,
}

/// A small augmented dataset from a drawer demonstration (`scene`, scene `seed`).
fn funnel_of(scene: &str, seed: &str) -> Funnel {
    let d = dir("drawer_vision", &format!("{scene}-{seed}"));
    let demo = d.join("demo.mcap");
    ok(ec(&["demo", "record", "--scene", scene, "--seed", seed, "--out", s(&demo)]));
    let dataset = d.join("dataset.mcap");
    let out = ok(ec(&["augment", "vision", "--demo", s(&demo), "--out", s(&dataset), "--images", "150", "--json"]));
    Funnel { dataset, summary: json(&out) }
}

fn drawer1() -> &'static Funnel {
    static FUNNEL: OnceLock<Funnel> = OnceLock::new();
    FUNNEL.get_or_init(|| funnel_of("drawer1", "0"))
}

fn dataset_meta(f: &Funnel, field: &str) -> serde_json::Value {
    let rec = recording::read(&f.dataset).unwrap();
    serde_json::from_str(&rec.metadata["dataset"][field]).unwrap_or(serde_json::Value::Null)
}

#[test]
fn the_level_funnel_touches_neither_the_table_nor_the_drawer() {
    // Two scenes: drawer 1 as demonstrated, drawer 2 (another cabinet, its bar tilted 30°) at
    // another placement. The hand's 0.2 m body rolls about a level approach 0.26 m above the
    // table: a sweep that ignored the table or the wrist's range read 10–89 N here. (Both
    // demonstrations hold the bar square. Drawer 2 at scene seed 3 holds it turned about the
    // fingers, 40° oblique to the front: its 2500-frame funnel read 55 N, 3.7 N with the front
    // kept clear, but a 150-frame one still meets the cabinet at 37 N: issue 13's note.)
    for f in [drawer1(), &funnel_of("drawer2", "2")] {
        let summary = &f.summary;
        assert_eq!(summary["images"], 150, "{summary}");
        assert!(summary["max_force_n"].as_f64().unwrap() < 5.0, "the funnel touches nothing: {summary}");
        let positives = summary["positives"].as_u64().unwrap();
        assert!((75..=148).contains(&positives), "positives and negatives both present: {summary}");
    }
    // Drawer 1's grasp lies half its 22 mm bar behind the bar's face.
    let below = drawer1().summary["grasp_below_surface_m"].as_f64().unwrap();
    assert!((0.008..0.014).contains(&below), "{}", drawer1().summary);
}

#[test]
fn the_yaw_cue_of_a_bar_handle_is_its_own_axis_and_the_offset_holds_on_a_tilted_bar() {
    let prior = dataset_meta(drawer1(), "yaw_prior");
    assert_eq!(prior["cue"], "part_axis", "a bar is longer than wide: {prior}");
    assert!(prior["agreement"].as_f64().unwrap() >= 0.9, "{prior}");
    // Fingers across the bar: 90° from its axis.
    let offset = prior["offset"].as_f64().unwrap().to_degrees().abs();
    assert!((offset - 90.0).abs() < 5.0, "{prior}");
    // Drawer 2's bar is turned 30° on a level front: the same offset from the bar (the front's
    // edges would be 30° off).
    let other = dataset_meta(&funnel_of("drawer2", "1"), "yaw_prior");
    assert_eq!(other["cue"], "part_axis", "{other}");
    let gap = (other["offset"].as_f64().unwrap() - prior["offset"].as_f64().unwrap()).abs().to_degrees();
    assert!(gap.min(180.0 - gap) < 5.0, "drawer 1's finger-to-bar offset holds on drawer 2: {prior} vs {other}");
}

#[test]
fn drawer_grasp_trials_start_from_the_level_observation_pose_and_judge_by_truth() {
    let f = drawer1();
    let d = dir("drawer_vision", "trials");
    let model = d.join("tiny.pt");
    ok(ec(&["train", "detector", "--dataset", s(&f.dataset), "--config", "fast", "--out", s(&model), "--iterations", "2", "--minutes", "1"]));
    let card: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(d.join("tiny.pt.json")).unwrap()).unwrap();
    let pose: Vec<f64> = serde_json::from_value(card["grasp_pose"].clone()).expect("the card carries the demonstrated grasp pose");
    assert_eq!(pose.len(), 7, "{card}");
    let trials = d.join("trials");
    let report =
        json(&ok(ec(&["trials", "grasp", "--model", s(&model), "--scene", "drawer2:background", "--n", "1", "--workers", "1", "--out", s(&trials), "--json"])));
    let cell = &report["cells"][0];
    assert_eq!(cell["errored"], 0, "the level observation pose is reachable: {report}");
    assert_eq!(cell["n"], 1, "{report}");
    let result_file = walk(&trials.join("results")).into_iter().find(|p| p.extension().is_some_and(|e| e == "json")).expect("a result");
    let result: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(result_file).unwrap()).unwrap();
    assert!(result["grasp"]["looks"].as_u64().unwrap() >= 1, "{result}");
    let approach: Vec<f64> = serde_json::from_value(result["grasp"]["params"]["approach"].clone()).unwrap();
    assert!(approach[2].abs() < 0.2, "the loop approaches level, as demonstrated: {approach:?}");
    // A drawer's cabinet turns by at most 0.2 rad.
    assert!(result["grasp"]["moved"][2].as_f64().unwrap().abs() <= 0.2 + 1e-9, "{result}");
}
