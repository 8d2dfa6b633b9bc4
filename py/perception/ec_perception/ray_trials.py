"""The Ray driver of ``ec trials … --ray ADDRESS``: ``python -m ec_perception.ray_trials --manifest M``.

The runtime writes the manifest (the run's options and the jobs still to do, the policy and model
files, where recordings come back to) and reads this driver's stdout. The driver splits the jobs
into batches so that each task pays its start-up (``ec`` and a sidecar, a detector to load) for
many trials, and runs every batch as one Ray task: the task copies the files into a folder of its
own on its node, runs ``ec trials worker`` there (the local workers' code) and streams back each
finished trial with its recording. Each trial is printed as one JSON line the moment it arrives,
so a task that dies loses only its unfinished trials; ``failed: REASON`` says that happened.

A worker node needs the project installed (``./run.sh --setup-only --with-ray``) at the head's
path, or at ``EC_WORKER_ROOT`` in the environment its Ray node was started with.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import logging
import math
import os
import queue
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import uuid

#: Most trials per task: enough to pay a task's start-up many times over, few enough to spread
#: the work over the cluster's CPUs.
MAX_BATCH = 25


def batches(jobs: list, cpus: int) -> list[list]:
    """Contiguous batches (neighbouring jobs share a policy and scene: the sidecar stays), about
    four per CPU so that uneven trials even out, at most ``MAX_BATCH`` trials each."""
    if not jobs:
        return []
    size = max(1, min(MAX_BATCH, math.ceil(len(jobs) / (4 * max(1, cpus)))))
    return [jobs[i : i + size] for i in range(0, len(jobs), size)]


def _die_with_parent() -> None:
    # The worker `ec` gets SIGTERM when its Ray task's process goes (killed or cancelled).
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM, 0, 0, 0)
    except OSError:
        pass


def run_batch(batch: dict, files: list[list[tuple[str, bytes]]], root: str):
    """The body of one Ray task: a generator of (trial line, recording bytes or None)."""
    root = os.environ.get("EC_WORKER_ROOT") or root
    ec = os.path.join(root, "target", "release", "ec")
    if not os.path.exists(ec):
        raise RuntimeError(f"{ec} not found on this node: install the project there (./run.sh --setup-only --with-ray) or set EC_WORKER_ROOT")
    scratch = tempfile.mkdtemp(prefix="ec-ray-task-")
    try:
        policies, task_policies = [], []
        pairs = bool(batch["options"].get("task_policies"))
        for i, group in enumerate(files):
            folder = os.path.join(scratch, f"policy-{i}")
            os.makedirs(folder)
            for name, data in group:
                with open(os.path.join(folder, name), "wb") as f:
                    f.write(data)
            policies.append(os.path.join(folder, group[0][0]))
            if pairs:  # the full task: the model's opening policy is shipped last
                task_policies.append(os.path.join(folder, group[-1][0]))
        # One CPU per task: one thread for its detector.
        options = dict(batch["options"], policies=policies, task_policies=task_policies, out=os.path.join(scratch, "out"), workers=1, inference_threads=1)
        batch_file = os.path.join(scratch, "batch.json")
        with open(batch_file, "w") as f:
            json.dump({"options": options, "jobs": batch["jobs"]}, f)
        with open(os.path.join(scratch, "stderr.log"), "w+") as stderr:
            proc = subprocess.Popen([ec, "trials", "worker", batch_file], stdout=subprocess.PIPE, stderr=stderr, text=True, preexec_fn=_die_with_parent)
            for line in proc.stdout:
                report = json.loads(line)
                recording = (report.get("result") or {}).get("recording")
                data = None
                if recording and os.path.exists(recording):
                    with open(recording, "rb") as f:
                        data = f.read()
                    os.remove(recording)
                yield line.strip(), data
            code = proc.wait()
            if code != 0:
                stderr.seek(0)
                tail = [line.strip() for line in stderr.read().splitlines() if line.strip()][-1:]
                raise RuntimeError(f"ec trials worker exited with {code}" + (f": {tail[0]}" if tail else ""))
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ec_perception.ray_trials", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--manifest", required=True, help="written by ec trials --ray")
    args = parser.parse_args(argv)
    with open(args.manifest) as f:
        manifest = json.load(f)
    # A head started where a Ray token exists requires it (Ray >= 2.5x); a client connecting
    # without RAY_AUTH_MODE does not send it unless told to.
    if "RAY_AUTH_MODE" not in os.environ and (os.environ.get("RAY_AUTH_TOKEN") or os.path.exists(os.path.expanduser("~/.ray/auth_token"))):
        os.environ["RAY_AUTH_MODE"] = "token"
    try:
        import ray
    except ImportError as e:
        print(f"fatal: Ray is not installed ({e}); install the pinned version with ./scripts/setup.sh --with-ray", flush=True)
        return 2
    address = manifest["address"]
    try:
        ray.init(address=address, logging_level=logging.ERROR, log_to_driver=False)
    except (ConnectionError, RuntimeError, ValueError) as e:
        print(f"fatal: --ray {address}: cannot connect to a Ray cluster ({e}); start one with `ray start --head` (README, Scaling out)", flush=True)
        return 2
    cpus = int(ray.cluster_resources().get("CPU", 1))
    files = []
    for group in manifest["ship"]:
        entries = []
        for path in group:
            with open(path, "rb") as f:
                entries.append((os.path.basename(path), f.read()))
        files.append(entries)
    files_ref = ray.put(files)
    task = ray.remote(num_cpus=1, max_retries=0)(run_batch)
    jobs = manifest["batch"]["jobs"]
    parts = batches(jobs, cpus)
    print(f"ray: {len(jobs)} trials in {len(parts)} tasks on {cpus} CPUs", file=sys.stderr, flush=True)
    arrivals: queue.Queue = queue.Queue()
    generators = []

    def drain(generator) -> None:
        try:
            for ref in generator:
                arrivals.put(("trial", ray.get(ref)))
        except Exception as e:  # a dead worker, a failed task: its finished trials are in already
            arrivals.put(("failed", f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"))
        finally:
            arrivals.put(("done", None))

    for part in parts:
        generator = task.remote({"options": manifest["batch"]["options"], "jobs": part}, files_ref, manifest["root"])
        generators.append(generator)
        threading.Thread(target=drain, args=(generator,), daemon=True).start()
    incoming = manifest["incoming"]
    running, failures = len(generators), 0
    try:
        while running:
            kind, value = arrivals.get()
            if kind == "done":
                running -= 1
            elif kind == "failed":
                failures += 1
                print(f"failed: {value}", flush=True)
            else:
                line, data = value
                report = json.loads(line)
                if data is not None:
                    path = os.path.join(incoming, f"{uuid.uuid4().hex}.mcap")
                    with open(path, "wb") as f:
                        f.write(data)
                    report["recording_file"] = path
                print(json.dumps(report), flush=True)
    except KeyboardInterrupt:
        for generator in generators:
            try:
                ray.cancel(generator, force=True)
            except Exception:
                pass
        return 130
    return 3 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
