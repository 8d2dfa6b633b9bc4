//! Trials on Ray, end to end: a local Ray head with 2 CPUs (`ray start --head`), the same tables
//! (opening and full task) through it and through the local runner, and a worker killed mid-run.
//! Needs Ray in the venv (./test.sh installs it: ./scripts/setup.sh --with-ray).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

mod common;
use common::{dir, ec, ok, record_demo, s, walk};

fn ray_cli() -> PathBuf {
    ec_rig::env::project_root().join(".venv/bin/ray")
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// A Ray head of its own (own ports and temp dir), stopped when dropped: only its processes.
struct RayHead {
    temp: PathBuf,
    address: String,
}

impl RayHead {
    fn start() -> Self {
        let temp = PathBuf::from(format!("/tmp/ec-ray-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&temp);
        let port = free_port();
        let status = Command::new(ray_cli())
            .args(["start", "--head", "--num-cpus", "2", "--include-dashboard=false", "--disable-usage-stats"])
            .args(["--port", &port.to_string()])
            .args(["--dashboard-agent-listen-port", &free_port().to_string(), "--temp-dir", s(&temp)])
            .stdout(std::process::Stdio::null())
            .status()
            .expect("ray start runs");
        assert!(status.success(), "ray start --head failed");
        Self { temp, address: format!("127.0.0.1:{port}") }
    }
}

impl Drop for RayHead {
    fn drop(&mut self) {
        // `ray stop` would stop every cluster of this user: end only the processes of ours, the
        // ones naming our temp dir and their descendants (Ray's agents rename themselves).
        let ours = processes_of(&self.temp);
        for pid in &ours {
            let _ = Command::new("kill").args(["-TERM", &pid.to_string()]).status();
        }
        std::thread::sleep(Duration::from_millis(500));
        for pid in &ours {
            let _ = Command::new("kill").args(["-KILL", &pid.to_string()]).status();
        }
        let _ = std::fs::remove_dir_all(&self.temp);
    }
}

/// The processes whose command line names `dir`, and all their descendants.
fn processes_of(dir: &Path) -> Vec<u32> {
    let mut parent_of = Vec::new();
    let mut ours = Vec::new();
    for entry in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Some(pid) = entry.file_name().to_str().and_then(|n| n.parse::<u32>().ok()) else { continue };
        let cmdline = std::fs::read(entry.path().join("cmdline")).unwrap_or_default();
        if String::from_utf8_lossy(&cmdline).contains(s(dir)) {
            ours.push(pid);
        }
        let stat = std::fs::read_to_string(entry.path().join("stat")).unwrap_or_default();
        if let Some(ppid) = stat.rsplit(')').next().and_then(|rest| rest.split_whitespace().nth(1)).and_then(|p| p.parse::<u32>().ok()) {
            parent_of.push((pid, ppid));
        }
    }
    let mut grew = true;
    while grew {
        grew = false;
        for (pid, ppid) in &parent_of {
            if ours.contains(ppid) && !ours.contains(pid) {
                ours.push(*pid);
                grew = true;
            }
        }
    }
    ours
}

/// (policy id / scene / trial) → (outcome, state digest) of every result under `out`.
fn outcomes(out: &Path) -> BTreeMap<String, (String, String)> {
    walk(&out.join("results"))
        .into_iter()
        .map(|p| {
            let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
            let key = p.strip_prefix(out.join("results")).unwrap().display().to_string();
            (key, (r["outcome"].as_str().unwrap().to_string(), r["state_digest"].as_str().unwrap().to_string()))
        })
        .collect()
}

fn recordings(out: &Path) -> Vec<PathBuf> {
    walk(&out.join("recordings")).into_iter().map(|p| p.strip_prefix(out).unwrap().to_path_buf()).collect()
}

#[test]
fn ray_gives_the_local_runners_outcomes_and_a_killed_worker_loses_no_finished_trial() {
    let work = dir("ray", "table");
    let demo = record_demo(&work, "lock1", "demo.mcap");
    let policy = work.join("aug.json");
    ok(ec(&["augment", "contact", "--demo", s(&demo), "--out", s(&policy)]));
    let trials = |out: &Path, extra: &[&str]| {
        let mut args = vec!["trials", "open", "--policy", s(&policy), "--scene", "lock1,lock2", "--n", "3", "--seed", "5", "--out", s(out), "--json"];
        args.extend_from_slice(extra);
        ec(&args)
    };
    let local = work.join("local");
    ok(trials(&local, &["--workers", "2"]));
    let expected = outcomes(&local);
    assert_eq!(expected.len(), 6);

    let head = RayHead::start();
    let on_ray = work.join("ray");
    let report = common::json(&ok(trials(&on_ray, &["--ray", &head.address])));
    assert_eq!(report["ran"], 6);
    assert_eq!(outcomes(&on_ray), expected, "Ray and the local runner disagree");
    assert_eq!(recordings(&on_ray), recordings(&local), "the recordings come back where a local run writes them");
    assert_eq!(std::fs::read_to_string(on_ray.join("table.md")).unwrap(), std::fs::read_to_string(local.join("table.md")).unwrap());
    assert!(!on_ray.join(".ray-incoming").exists());

    // The full task (detector and PBVS, then the policy) through the same head: a tiny model's
    // trials, whatever they do, come back as the local runner's, state digests and all.
    let dataset = work.join("funnel.mcap");
    ok(ec(&["augment", "vision", "--demo", s(&demo), "--out", s(&dataset), "--images", "60"]));
    let model = work.join("tiny.pt");
    ok(ec(&["train", "detector", "--dataset", s(&dataset), "--config", "fast", "--out", s(&model), "--iterations", "2", "--minutes", "1"]));
    let task = |out: &Path, extra: &[&str]| {
        let mut args =
            vec!["trials", "task", "--model", s(&model), "--policy", s(&policy), "--scene", "lock1", "--n", "2", "--seed", "5", "--out", s(out), "--json"];
        args.extend_from_slice(extra);
        ok(ec(&args))
    };
    let (task_local, task_ray) = (work.join("task-local"), work.join("task-ray"));
    task(&task_local, &["--workers", "2"]);
    task(&task_ray, &["--ray", &head.address]);
    let expected_task = outcomes(&task_local);
    assert_eq!(expected_task.len(), 2);
    assert_eq!(outcomes(&task_ray), expected_task, "Ray and the local runner disagree on the full task");
    assert_eq!(std::fs::read_to_string(task_ray.join("table.md")).unwrap(), std::fs::read_to_string(task_local.join("table.md")).unwrap());

    // A worker killed after the first trial came back: the run says what is missing, keeps
    // what finished, and the rerun completes the same table.
    let faulty = work.join("faulty");
    let mut args: Vec<String> =
        ["trials", "open", "--policy", s(&policy), "--scene", "lock1,lock2", "--n", "3", "--seed", "5", "--out", s(&faulty)].map(String::from).to_vec();
    args.extend(["--ray".to_string(), head.address.clone()]);
    let mut run = Command::new(env!("CARGO_BIN_EXE_ec")).args(&args).stdout(std::process::Stdio::null()).stderr(std::process::Stdio::piped()).spawn().unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    while walk(&faulty.join("results")).is_empty() {
        assert!(Instant::now() < deadline, "no trial came back from Ray");
        std::thread::sleep(Duration::from_millis(100));
    }
    // Between two tasks no worker may be running for a moment: try for a while.
    let kill_deadline = Instant::now() + Duration::from_secs(20);
    while !Command::new("pkill").args(["-9", "-f", "ec trials worker"]).status().unwrap().success() {
        assert!(Instant::now() < kill_deadline && run.try_wait().unwrap().is_none(), "no worker to kill");
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = run.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    let finished = outcomes(&faulty);
    eprintln!("worker killed: {} of {} trials came back", finished.len(), expected.len());
    assert!(!finished.is_empty());
    for (key, value) in &finished {
        assert_eq!(Some(value), expected.get(key), "{key}");
    }
    if finished.len() < expected.len() {
        assert!(!out.status.success(), "a run with missing trials must fail: {stderr}");
        assert!(stderr.contains("did not come back from Ray") && stderr.contains("rerun"), "{stderr}");
    }
    let rerun = common::json(&ok(trials(&faulty, &["--ray", &head.address])));
    assert_eq!(rerun["skipped"].as_u64().unwrap() as usize, finished.len());
    assert_eq!(outcomes(&faulty), expected);
}

#[test]
fn ray_asked_for_without_ray_installed_is_a_clear_error() {
    let work = dir("ray", "missing");
    let policy = work.join("p.json");
    // A Python without Ray (the system's) stands in for a machine set up without --with-ray.
    let system_python = ["/usr/bin/python3", "/usr/local/bin/python3"].into_iter().find(|p| Path::new(p).exists()).expect("a system python3");
    let demo = record_demo(&work, "lock1", "demo.mcap");
    ok(ec(&["augment", "contact", "--demo", s(&demo), "--out", s(&policy)]));
    let out = common::ec_with_env(
        &["trials", "open", "--policy", s(&policy), "--scene", "lock1", "--n", "1", "--out", s(&work.join("t")), "--ray", "auto"],
        &[("EC_PYTHON", system_python)],
    );
    common::assert_error_last_line(&out, &["--ray", "Ray is not installed", "setup.sh --with-ray"]);
}
