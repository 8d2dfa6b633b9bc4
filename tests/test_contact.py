"""The Python API of contact augmentation and the opening trials: the same JSON as the CLI."""

from __future__ import annotations

import json
import shutil
import subprocess

import pytest

import ec_runtime

from conftest import EC


@pytest.fixture(scope="module")
def lock_demo(tmp_path_factory):
    path = tmp_path_factory.mktemp("demo") / "lock1.mcap"
    subprocess.run([str(EC), "demo", "record", "--scene", "lock1", "--seed", "1", "--out", str(path)], check=True, capture_output=True)
    return path


def test_augment_contact_and_run_trials_return_what_the_cli_prints(lock_demo, tmp_path):
    policy = tmp_path / "aug.json"
    summary = ec_runtime.augment_contact(str(lock_demo), str(policy))
    assert summary["kind"] == "augmented"
    assert summary["steps"] == 3 and summary["fallback_steps"] == 0
    data = json.loads(policy.read_text())
    assert data["version"] == 1 and len(data["provenance"]["tests"]) == summary["tests"]

    baseline = tmp_path / "baseline.json"
    b = ec_runtime.augment_contact(str(lock_demo), str(baseline), method="demonstration")
    assert b["kind"] == "demonstration" and b["sim_time_s"] == 0.0

    report = ec_runtime.run_trials([str(policy)], ["lock3"], n=1, seed=4, out=str(tmp_path / "trials"), record_every=0)
    cli = subprocess.run(
        [str(EC), "trials", "open", "--policy", str(policy), "--scene", "lock3", "--n", "1", "--seed", "4", "--out", str(tmp_path / "trials"), "--record-every", "0", "--json"],
        check=True,
        capture_output=True,
        text=True,
    )
    resumed = json.loads(cli.stdout)
    assert set(resumed) == set(report)
    assert resumed["cells"] == report["cells"], "the CLI resumed the same cell"
    assert resumed["skipped"] == 1 and report["ran"] == 1
    cell = report["cells"][0]
    assert cell["experiment"] == "open" and cell["method"] == "augmented" and cell["n"] == 1
    assert cell["successes"] == 1, cell
    # The Wilson 95 % interval of 1 of 1 (lower bound n / (n + z²), z = 1.96).
    assert cell["rate"] == 1.0 and cell["ci95"] == pytest.approx([0.2065, 1.0], abs=1e-4)


def test_the_wilson_interval_of_resumed_successes_is_the_readmes(lock_demo, tmp_path):
    """README: "With 50 of 50 the Wilson interval's lower bound is 92.9 %". A run resumes finished
    trials from their result files, so copies of one success stand for 10 and 50 of them."""
    policy, out = tmp_path / "aug.json", tmp_path / "trials"
    ec_runtime.augment_contact(str(lock_demo), str(policy))
    first = ec_runtime.run_trials([str(policy)], ["lock1"], n=1, seed=4, out=str(out), record_every=0)
    assert first["cells"][0]["successes"] == 1, first["cells"][0]
    (result,) = out.glob("results/*/lock1/trial-000.json")
    for i in range(1, 50):
        shutil.copy(result, result.with_name(f"trial-{i:03d}.json"))
    for n, lower in ((10, 0.7225), (50, 0.9287)):
        report = ec_runtime.run_trials([str(policy)], ["lock1"], n=n, seed=4, out=str(out), record_every=0)
        (cell,) = report["cells"]
        assert (report["ran"], report["skipped"], cell["n"], cell["successes"]) == (0, n, n, n), report
        assert cell["ci95"] == pytest.approx([lower, 1.0], abs=1e-4), cell


def test_bad_input_raises_specific_exceptions(lock_demo, tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"version": 3}')
    with pytest.raises(ec_runtime.PolicyError, match="version 3"):
        ec_runtime.run_trials([str(bad)], ["lock1"], n=1, out=str(tmp_path / "t"))
    with pytest.raises(ValueError, match="unknown scene 'nope'"):
        ec_runtime.run_trials([str(bad)], ["nope"], n=1, out=str(tmp_path / "t"))
    with pytest.raises(ValueError, match="method"):
        ec_runtime.augment_contact(str(lock_demo), str(tmp_path / "p.json"), method="magic")
    existing = tmp_path / "exists.json"
    existing.write_text("{}")
    with pytest.raises(FileExistsError):
        ec_runtime.augment_contact(str(lock_demo), str(existing), method="demonstration")
    with pytest.raises(ec_runtime.DemonstrationError):
        ec_runtime.augment_contact(str(tmp_path / "missing.mcap"), str(tmp_path / "p.json"), method="demonstration")
    assert issubclass(ec_runtime.PolicyError, ec_runtime.EcError)


def test_a_policy_above_the_runtimes_limits_is_refused_from_python_too(lock_demo, tmp_path):
    policy = tmp_path / "p.json"
    ec_runtime.augment_contact(str(lock_demo), str(policy), method="demonstration")
    edited = json.loads(policy.read_text())
    edited["steps"][0]["thresholds"]["force_limit_n"] = 1000.0
    raised = tmp_path / "raised.json"
    raised.write_text(json.dumps(edited))
    with pytest.raises(ec_runtime.PolicyError, match=r"raised.json: steps\[0\]\.thresholds\.force_limit_n: 1000 is outside the runtime's limit \(above 0 to 30 N\)"):
        ec_runtime.run_trials([str(raised)], ["lock1"], n=1, out=str(tmp_path / "t"))
    assert not (tmp_path / "t" / "results").exists()


def test_run_trials_on_ray_without_ray_says_how_to_install_it(lock_demo, tmp_path, monkeypatch):
    policy = tmp_path / "aug.json"
    ec_runtime.augment_contact(str(lock_demo), str(policy))
    # A Python without Ray (the system's) stands in for a machine set up without --with-ray.
    system_python = shutil.which("python3", path="/usr/bin:/usr/local/bin")
    assert system_python, "a system python3"
    monkeypatch.setenv("EC_PYTHON", system_python)
    with pytest.raises(RuntimeError, match="Ray is not installed.*setup.sh --with-ray"):
        ec_runtime.run_trials([str(policy)], ["lock1"], n=1, out=str(tmp_path / "t"), ray="auto")
