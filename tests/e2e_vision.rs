//! Vision augmentation, the detector in the loop and the grasp trials through the real loop (Rust
//! runtime + Python MuJoCo sidecar + torch), as a user runs them with `ec`. CI trains only a tiny
//! model here; the real training is `ec train detector`.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

mod common;
use common::*;

use ec_rig::recording;

struct Fixture {
    demo: PathBuf,
    dataset: PathBuf,
    summary: serde_json::Value,
}

/// One demonstration of lock 1 and a small augmented dataset from it, shared by the tests.
fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let d = dir("vision", "fixture");
        let demo = record_demo(&d, "lock1", "lock1-demo.mcap");
        let dataset = d.join("dataset.mcap");
        let out = ok(ec(&["augment", "vision", "--demo", s(&demo), "--out", s(&dataset), "--images", "120", "--json"]));
        Fixture { demo, dataset, summary: json(&out) }
    })
}

fn count(rec: &recording::Recording, topic: &str) -> usize {
    rec.messages.iter().filter(|m| m.topic() == topic).count()
}

#[test]
fn the_funnel_labels_every_frame_from_kinematics_and_touches_nothing() {
    let f = fixture();
    let summary = &f.summary;
    assert_eq!(summary["images"], 120, "{summary}");
    let positives = summary["positives"].as_u64().unwrap();
    assert!((60..=118).contains(&positives), "positives and negatives both present: {summary}");
    // Never touches anything: the wrist force stays at noise level (contact would read tens of N).
    assert!(summary["max_force_n"].as_f64().unwrap() < 5.0, "{summary}");
    assert!(summary["mb_per_1000_images"].as_f64().unwrap() <= 100.0, "{summary}");
    let below = summary["grasp_below_surface_m"].as_f64().unwrap();
    assert!((0.0..0.03).contains(&below), "the knob's grasp lies a little below its top: {below}");

    let rec = recording::read(&f.dataset).unwrap();
    for topic in ["/camera/image", "/camera/depth", "/camera/annotations", "/camera/pose", "/dataset/label"] {
        assert_eq!(count(&rec, topic), 120, "{topic}");
    }
    let meta = &rec.metadata["dataset"];
    assert_eq!(meta["format"], "ec-vision-dataset/1");
    assert_eq!(meta["kind"], "augmented");
    assert_eq!(meta["images"], "120");
    // Labels: visible boxes lie inside the image and are as big as the knob can look.
    let mut sizes = Vec::new();
    for m in rec.messages.iter().filter(|m| m.topic() == "/dataset/label") {
        let l = m.json().unwrap();
        if l["visible"] == true {
            let b: Vec<f64> = serde_json::from_value(l["box"].clone()).unwrap();
            assert!(b[0] >= 0.0 && b[1] >= 0.0 && b[2] <= 320.0 && b[3] <= 240.0, "{l}");
            sizes.push(b[2] - b[0]);
            let yaw = l["yaw"].as_f64().unwrap();
            assert!(yaw > -std::f64::consts::FRAC_PI_2 - 1e-9 && yaw <= std::f64::consts::FRAC_PI_2 + 1e-9);
        }
    }
    let (min, max) = sizes.iter().fold((f64::MAX, 0.0f64), |(a, b), &x| (a.min(x), b.max(x)));
    assert!(min < 30.0 && max > 60.0, "far and near views: box widths {min:.0}–{max:.0} px");
}

fn yaw_prior(rec: &recording::Recording) -> serde_json::Value {
    serde_json::from_str(&rec.metadata["dataset"]["yaw_prior"]).expect("the dataset has a yaw prior")
}

#[test]
fn the_depth_geometry_reads_the_yaw_on_rendered_frames_and_its_prior_transfers_across_locks() {
    // On every labelled frame the dataset compares the dominant edge direction of the part
    // around the grasp (depth only) with the finger axis from kinematics: on lock 1 they agree.
    let f = fixture();
    let prior = yaw_prior(&recording::read(&f.dataset).unwrap());
    let tried: f64 = recording::read(&f.dataset).unwrap().metadata["dataset"]["yaw_prior_tried"].parse().unwrap();
    let frames = prior["frames"].as_f64().unwrap();
    assert!(frames >= 0.8 * tried, "believable on most labelled frames: {prior} of {tried}");
    assert!(prior["agreement"].as_f64().unwrap() >= 0.9, "within 10° of the learned offset: {prior}");
    // Lock 3 (brass, a ball knob with no axis) in clutter, another placement: the same offset.
    let d = dir("vision", "transfer");
    let demo = d.join("lock3-demo.mcap");
    ok(ec(&["demo", "record", "--scene", "lock3:clutter", "--seed", "5", "--out", s(&demo)]));
    let dataset = d.join("lock3.mcap");
    ok(ec(&["augment", "vision", "--demo", s(&demo), "--out", s(&dataset), "--images", "80", "--seed", "9", "--json"]));
    let other = yaw_prior(&recording::read(&dataset).unwrap());
    let gap = (other["offset"].as_f64().unwrap() - prior["offset"].as_f64().unwrap()).abs().to_degrees();
    assert!(gap.min(180.0 - gap) < 5.0, "lock 1's finger-to-edge offset holds on lock 3: {prior} vs {other}");
    assert!(other["agreement"].as_f64().unwrap() >= 0.9, "{other}");
}

#[test]
fn the_baseline_dataset_is_the_demonstrations_own_frames() {
    let f = fixture();
    let d = dir("vision", "baseline");
    let out = d.join("baseline.mcap");
    let summary = json(&ok(ec(&["augment", "vision", "--demo", s(&f.demo), "--method", "demonstration", "--out", s(&out), "--json"])));
    assert_eq!(summary["kind"], "demonstration");
    let images = summary["images"].as_u64().unwrap();
    assert!((10..=60).contains(&images), "{summary}");
    assert!(summary["positives"].as_u64().unwrap() > 0, "{summary}");
    let rec = recording::read(&out).unwrap();
    assert_eq!(rec.metadata["dataset"]["kind"], "demonstration");
}

#[test]
fn the_detector_answers_detect_requests_in_the_loop_and_trials_record_them() {
    let f = fixture();
    let d = dir("vision", "grasp");
    let model = d.join("tiny.pt");
    ok(ec(&["train", "detector", "--dataset", s(&f.dataset), "--config", "fast", "--out", s(&model), "--iterations", "2", "--minutes", "1"]));
    let card: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(d.join("tiny.pt.json")).unwrap()).unwrap();
    assert_eq!(card["method"], "augmented");
    assert!(card["yaw_prior"]["offset"].is_f64(), "the card carries the dataset's yaw prior: {card}");
    let below_top = card["knob_prior"]["below_top"].as_f64().unwrap_or(f64::NAN);
    assert!((0.005..0.02).contains(&below_top), "lock 1's grasp lies about half its 25 mm knob below the top: {card}");
    assert_eq!(card["config"], "fast");
    // The output is checked before any training: an existing model needs --force, a directory or
    // a folder that cannot be written is refused at once, and nothing is left behind.
    let train = |out: &Path, extra: &[&str]| {
        let mut args = vec!["train", "detector", "--dataset", s(&f.dataset), "--out", s(out), "--iterations", "1", "--minutes", "1"];
        args.extend_from_slice(extra);
        ec(&args)
    };
    let before = std::fs::read(&model).unwrap();
    assert_error_last_line(&train(&model, &[]), &["--out", "tiny.pt", "exists", "--force"]);
    assert_eq!(std::fs::read(&model).unwrap(), before, "the model is untouched");
    assert_error_last_line(&train(&d, &[]), &["--out", "is a directory"]);
    assert_error_last_line(&train(Path::new("/proc/ec-nowhere/m.pt"), &[]), &["--out", "/proc/ec-nowhere"]);
    assert!(!walk(&d).iter().any(|p| p.to_string_lossy().ends_with(".partial")), "no partial left");
    let trials = d.join("trials");
    let report = json(&ok(ec(&["trials", "grasp", "--model", s(&model), "--scene", "lock1", "--n", "1", "--workers", "1", "--out", s(&trials), "--json"])));
    let cell = &report["cells"][0];
    assert_eq!(cell["experiment"], "grasp");
    assert_eq!(cell["errored"], 0, "{report}");
    assert_eq!(cell["n"], 1, "{report}");
    // The trial looked (detect requests answered by the sidecar's model) and recorded each look.
    let result_dir = trials.join("results");
    let result_file = walk(&result_dir).into_iter().find(|p| p.extension().is_some_and(|e| e == "json")).expect("a result");
    let result: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(result_file).unwrap()).unwrap();
    let looks = result["grasp"]["looks"].as_u64().unwrap();
    assert!(looks >= 1, "{result}");
    assert_eq!(result["grasp"]["detector_failures"], 0, "{result}");
    assert_eq!(result["grasp"]["params"]["yaw"]["prior"], card["yaw_prior"], "the result records the loop's parameters: {result}");
    let rec = recording::read(Path::new(result["recording"].as_str().unwrap())).unwrap();
    let images = count(&rec, "/camera/image");
    assert!(images >= 1 && images == count(&rec, "/camera/annotations"), "one annotation per image: {images}");
    // The same seed with another worker count is the same trial, to the last bit of every state.
    let again = d.join("trials-2");
    ok(ec(&["trials", "grasp", "--model", s(&model), "--scene", "lock1", "--n", "1", "--workers", "2", "--out", s(&again), "--json"]));
    let other = walk(&again.join("results")).into_iter().find(|p| p.extension().is_some_and(|e| e == "json")).expect("a result");
    let other: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(other).unwrap()).unwrap();
    assert_eq!((&other["outcome"], &other["state_digest"]), (&result["outcome"], &result["state_digest"]), "--workers 2 gave another trial");
}

#[test]
fn the_full_task_pairs_a_model_with_a_policy_and_names_the_phase_that_failed() {
    let f = fixture();
    let d = dir("vision", "task");
    let model = d.join("tiny.pt");
    ok(ec(&["train", "detector", "--dataset", s(&f.dataset), "--config", "fast", "--out", s(&model), "--iterations", "2", "--minutes", "1"]));
    let (aug, base) = (d.join("aug.json"), d.join("base.json"));
    ok(ec(&["augment", "contact", "--demo", s(&f.demo), "--out", s(&aug)]));
    ok(ec(&["augment", "contact", "--demo", s(&f.demo), "--method", "demonstration", "--out", s(&base)]));
    // The pairs: a detector and a policy of the same method, as many policies as models.
    let out = d.join("trials");
    let mixed = ec(&["trials", "task", "--model", s(&model), "--policy", s(&base), "--scene", "lock1", "--n", "1", "--out", s(&out)]);
    assert_error_last_line(&mixed, &["--model", "tiny.pt", "augmented", "base.json", "demonstration", "same augmentation"]);
    let unpaired = ec(&["trials", "task", "--model", s(&model), "--model", s(&model), "--policy", s(&aug), "--scene", "lock1", "--n", "1", "--out", s(&out)]);
    assert_error_last_line(&unpaired, &["pairs each --model with one --policy", "2 models and 1 policies"]);
    // A card beside other weights (the card of another training copied next to them).
    let other = d.join("other.pt");
    let mut weights = std::fs::read(&model).unwrap();
    weights.push(0);
    std::fs::write(&other, weights).unwrap();
    std::fs::copy(d.join("tiny.pt.json"), d.join("other.pt.json")).unwrap();
    let foreign = ec(&["trials", "task", "--model", s(&other), "--policy", s(&aug), "--scene", "lock1", "--n", "1", "--out", s(&out)]);
    assert_error_last_line(&foreign, &["other.pt.json", "written for other weights", "other.pt"]);
    assert!(!out.join("results").exists(), "no trial ran");

    let report = json(&ok(ec(&[
        "trials",
        "task",
        "--model",
        s(&model),
        "--policy",
        s(&aug),
        "--scene",
        "lock1",
        "--n",
        "1",
        "--workers",
        "1",
        "--record-view",
        "200",
        "--out",
        s(&out),
        "--json",
    ])));
    let cell = &report["cells"][0];
    assert_eq!(cell["experiment"], "task");
    assert_eq!(cell["scene"], "lock1:clutter", "a bare mechanism is cluttered: {report}");
    assert_eq!((cell["errored"].as_u64(), cell["n"].as_u64()), (Some(0), Some(1)), "{report}");
    assert!(cell["policy"].as_str().unwrap().contains("tiny.pt + "), "the cell names the pair: {report}");
    let result_file = walk(&out.join("results")).into_iter().find(|p| p.extension().is_some_and(|e| e == "json")).expect("a result");
    let result: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(result_file).unwrap()).unwrap();
    // A 2-iteration model rarely grasps; whatever happened is named by its phase.
    match result["outcome"].as_str().unwrap() {
        "success" => assert!(result["reason"].is_null(), "{result}"),
        "failure" => {
            let reason = result["reason"].as_str().unwrap();
            assert!(reason.starts_with("grasp:") || reason.starts_with("open:"), "{reason}");
        }
        other => panic!("unexpected outcome {other}: {result}"),
    }
    assert!(result["grasp"]["looks"].as_u64().unwrap() >= 1, "the grasp looked: {result}");
    // The opening ran only after a grasp the loop itself reported as made.
    if result["reason"].as_str().is_some_and(|r| r.starts_with("open:")) || result["outcome"] == "success" {
        assert!(!result["steps"].as_array().unwrap().is_empty(), "{result}");
    }
    let rec = recording::read(Path::new(result["recording"].as_str().unwrap())).unwrap();
    assert!(count(&rec, "/camera/image") >= 1 && count(&rec, "/trial/truth") >= 1, "images and truth recorded");
    assert_eq!(rec.metadata["ec.session"]["kind"], "trial_task");
    // The third-person view at 5 Hz of simulated time, and the clip that sets it beside the wrist.
    let views = count(&rec, "/camera/view");
    let sim_time = result["sim_time_s"].as_f64().unwrap();
    assert!(views as f64 >= 5.0 * sim_time - 2.0 && views as f64 <= 5.0 * sim_time + 2.0, "{views} views in {sim_time} s");
    let gif = d.join("clip.gif");
    let clip = ec_rig::env::perception_module("detector").unwrap().args(["clip", result["recording"].as_str().unwrap(), "--out", s(&gif)]).output().unwrap();
    assert!(clip.status.success(), "{}", String::from_utf8_lossy(&clip.stderr));
    let bytes = std::fs::read(&gif).unwrap();
    assert_eq!(&bytes[..6], b"GIF89a");
    let width = u16::from_le_bytes([bytes[6], bytes[7]]);
    assert_eq!(width, 2 * ec_rig::messages::IMAGE_WIDTH as u16, "the wrist camera beside the view");
}

#[test]
fn bad_input_gets_one_clear_line() {
    let d = dir("vision", "bad");
    let out = d.join("x.mcap");
    assert_error_last_line(&ec(&["augment", "vision", "--demo", "nowhere.mcap", "--out", s(&out), "--images", "0"]), &["--images", "0"]);
    // A recording without a grasp: `ec run` records no markers.
    let run = d.join("run.mcap");
    ok(ec(&["run", "--scene", "empty", "--duration", "0.05", "--record", s(&run)]));
    assert_error_last_line(&ec(&["augment", "vision", "--demo", s(&run), "--out", s(&out)]), &["run.mcap", "marker", "ec demo record"]);
    assert!(!out.exists(), "nothing written");
    // A model without its card.
    let model = d.join("m.pt");
    std::fs::write(&model, b"not a model").unwrap();
    assert_error_last_line(&ec(&["trials", "grasp", "--model", s(&model), "--scene", "lock1", "--n", "1", "--out", s(&d.join("t"))]), &["model card"]);
    // Grasp parameters: a misspelt field, a value the loop cannot work with, a missing file.
    let card = r#"{"model": "m.pt", "config": "fast", "method": "augmented", "dataset": "d.mcap", "scene": "lock1", "grasp_width": 0.03, "grasp_below_surface": 0.01}"#;
    std::fs::write(d.join("m.pt.json"), card).unwrap();
    let trial =
        |params: &Path| ec(&["trials", "grasp", "--model", s(&model), "--grasp-params", s(params), "--scene", "lock1", "--n", "1", "--out", s(&d.join("t"))]);
    let typo = d.join("typo.json");
    std::fs::write(&typo, r#"{"yaw": {"jump_gat": 0.5}}"#).unwrap();
    assert_error_last_line(&trial(&typo), &["--grasp-params", "typo.json", "jump_gat"]);
    let negative = d.join("negative.json");
    std::fs::write(&negative, r#"{"refresh_period": -1}"#).unwrap();
    assert_error_last_line(&trial(&negative), &["--grasp-params", "refresh_period", "-1"]);
    assert_error_last_line(&trial(&d.join("none.json")), &["--grasp-params", "none.json"]);
    // A model file the sidecar would refuse (pickled code, here): refused before the first trial.
    std::fs::write(&model, b"cos\nsystem\n(S'echo owned'\ntR.").unwrap();
    let out = ec(&["trials", "grasp", "--model", s(&model), "--scene", "lock1", "--n", "1", "--out", s(&d.join("t"))]);
    assert_error_last_line(&out, &["--model", "m.pt", "unpickling of code"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(!d.join("t").join("results").exists(), "no trial ran");
}
