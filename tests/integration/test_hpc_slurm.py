# ruff: noqa: F811  (test parameters named after the imported `slurm` fixture)
"""The generated job scripts on a real SLURM (single node on localhost, started by tests/slurm_cluster.py).

Jobs run with COLMAN_NO_CONTAINER=1 (no Apptainer here). Two kinds of test:

- real colman commands (eval, train, collect array) in tiny runs. When the command itself does not work yet
  in this checkout, the test runs it once outside SLURM to tell "my job script is broken" (fail) from "the command
  is not ready" (skip, and the reason says which and why);
- the job machinery with a stand-in for colman (a script that records its arguments and environment, and waits
  for SIGTERM when asked): signal forwarding, requeue and resume under the same run name, array task naming,
  the multi-node rendezvous variables. The stand-in is what lets these run before the commands exist.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from colman.config.hpc import HpcConfig
from colman.hpc.pack import Bundle, write_bundle
from slurm_cluster import SlurmCluster, slurm  # noqa: F401  (slurm: the session fixture)

pytestmark = pytest.mark.slurm

COLMAN = str(Path(sys.executable).with_name("colman"))
STAND_IN = '''#!{python}
"""Stand-in for colman: record argv and environment; with FAKE_WAIT=1 (first start) wait for SIGTERM."""
import json, os, pathlib, signal, sys, time
args = sys.argv[1:]
runs = pathlib.Path(args[args.index("--runs-dir") + 1])
name = args[args.index("--name") + 1] if "--name" in args else args[args.index("--resume") + 1]
run = runs / name
run.mkdir(parents=True, exist_ok=True)
(run / "config.json").write_text("{{}}")
rec = {{"argv": args, "env": {{k: v for k, v in os.environ.items()
                           if k.startswith(("SLURM_", "MASTER_", "WORLD_", "HF_", "OMP_"))}}}}
tag = os.environ.get("SLURM_PROCID", "0") + "-" + os.environ.get("SLURM_RESTART_COUNT", "0")
def on_term(signum, frame):
    rec["signal"] = signum
    (run / f"call-{{tag}}.json").write_text(json.dumps(rec))
    sys.exit(130)
signal.signal(signal.SIGTERM, on_term)
if os.environ.get("FAKE_WAIT") == "1" and "--resume" not in args:
    (run / "waiting").write_text("")
    time.sleep(300)
(run / f"call-{{tag}}.json").write_text(json.dumps(rec))
'''


@pytest.fixture(scope="module")
def bundle(tmp_path_factory: pytest.TempPathFactory, slurm: SlurmCluster) -> Bundle:
    out = tmp_path_factory.mktemp("slurm-pack") / "bundle"
    cfg = HpcConfig(
        out=str(out), gpus=0, cpus=1, time="00:10:00", collect_tasks=2, nodes=1, tasks_per_node=min(2, slurm.cpus)
    )
    return write_bundle(cfg)


@pytest.fixture(scope="module")
def stand_in(tmp_path_factory: pytest.TempPathFactory) -> str:
    path = tmp_path_factory.mktemp("stand-in") / "colman"
    path.write_text(STAND_IN.format(python=sys.executable))
    path.chmod(0o755)
    return str(path)


def _env(bin_path: str, **extra: str) -> dict[str, str]:
    return {"COLMAN_NO_CONTAINER": "1", "COLMAN_BIN": bin_path, "HF_HUB_OFFLINE": "1", **extra}


def _log(bundle: Bundle, job: str, job_id: str) -> str:
    p = bundle.dir / "logs" / f"colman-{job}-{job_id}.out"
    return p.read_text(errors="replace") if p.is_file() else "(no log)"


def _skip_unless_command_works(args: list[str], cwd: Path, what: str) -> None:
    """The job failed: run the same colman command outside SLURM; if that fails too, the command is not ready."""
    proc = subprocess.run(
        [COLMAN, *args], capture_output=True, text=True, cwd=cwd, timeout=600, env={**os.environ, "HF_HUB_OFFLINE": "1"}
    )
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
        pytest.skip(
            f"`colman {what}` does not run in this checkout yet (outside SLURM too: exit {proc.returncode}: "
            f"{last[:300]}); the job script itself ran on SLURM and reported that status"
        )


def test_failing_colman_fails_the_job(slurm: SlurmCluster, bundle: Bundle) -> None:
    """A real colman that exits 2 (a bad option value) fails the job with that status, and the log says so."""
    job = slurm.sbatch("jobs/eval.sbatch", "--split", "nosuchsplit", cwd=bundle.dir, env=_env(COLMAN))
    (rec,) = slurm.wait(job)
    log = _log(bundle, "eval", job)
    assert rec["JobState"] == "FAILED" and rec["ExitCode"] == "2:0", log
    assert "nosuchsplit" in log and "colman exited with status 2" in log


def test_eval_job_runs_colman_eval(slurm: SlurmCluster, bundle: Bundle, tmp_path: Path) -> None:
    args = [
        "--agent",
        "expert",
        "--scenes",
        "FloorPlan221",
        "--episodes",
        "1",
        "--no-emissions",
        "--episodes-dir",
        str(tmp_path / "episodes"),
    ]
    job = slurm.sbatch("jobs/eval.sbatch", *args, cwd=bundle.dir, env=_env(COLMAN))
    (rec,) = slurm.wait(job, timeout=300)
    if rec["JobState"] != "COMPLETED":
        _skip_unless_command_works(["eval", *args, "--runs-dir", str(tmp_path / "runs")], tmp_path, "eval")
    run = bundle.dir / "runs" / f"eval-{job}"
    assert rec["JobState"] == "COMPLETED", _log(bundle, "eval", job)
    assert (run / "config.json").is_file() and (run / f"slurm-{job}.log").is_file()


def test_train_job_writes_checkpoint(slurm: SlurmCluster, bundle: Bundle, tmp_path: Path) -> None:
    """The generated train.sbatch, a tiny serial run: it must finish and leave a checkpoint in its run."""
    help_text = subprocess.run([COLMAN, "train", "--help"], capture_output=True, text=True).stdout
    if "Not built yet" in help_text:
        pytest.skip(
            "`colman train` is not built yet in this checkout (its --help says 'Not built yet'); the "
            "train.sbatch machinery is covered by test_requeue_resumes_the_same_run with a stand-in"
        )
    args = ["--episodes", "2", "--serial", "--checkpoint-every", "1", "--val-every", "0", "--no-emissions"]
    job = slurm.sbatch("jobs/train.sbatch", *args, cwd=bundle.dir, env=_env(COLMAN))
    (rec,) = slurm.wait(job, timeout=500)
    if rec["JobState"] != "COMPLETED":
        _skip_unless_command_works(
            ["train", *args, "--no-progress", "--runs-dir", str(tmp_path / "runs")], tmp_path, "train"
        )
    run = bundle.dir / "runs" / f"train-{job}"
    assert rec["JobState"] == "COMPLETED", _log(bundle, "train", job)
    assert list(run.rglob("*.pt")), f"no checkpoint in {run}: {sorted(p.name for p in run.iterdir())}"


def test_collect_array_writes_datasets(slurm: SlurmCluster, bundle: Bundle, tmp_path: Path) -> None:
    args = [
        "--scenes",
        "FloorPlan201",
        "--positions-per-scene",
        "1",
        "--turns",
        "4",
        "--size",
        "32",
        "--serial",
        "--no-emissions",
        "--split-by",
        "image",
    ]
    job = slurm.sbatch("jobs/collect.sbatch", *args, cwd=bundle.dir, env=_env(COLMAN))
    records = slurm.wait(job, timeout=500)
    assert len(records) == 2
    if any(r["JobState"] != "COMPLETED" for r in records):
        _skip_unless_command_works(
            ["collect", *args, "--no-progress", "--runs-dir", str(tmp_path / "runs"), "--out", str(tmp_path / "ds")],
            tmp_path,
            "collect",
        )
    for task in (0, 1):
        assert (bundle.dir / "data" / f"collect-{job}-{task}" / "manifest.json").is_file(), _log(
            bundle, "collect", f"{job}_{task}"
        )
        assert (bundle.dir / "runs" / f"collect-{job}-{task}" / "config.json").is_file()


def test_collect_array_tasks_get_own_names_and_seeds(
    slurm: SlurmCluster,
    bundle: Bundle,
    stand_in: str,
) -> None:
    job = slurm.sbatch(
        "jobs/collect.sbatch", "--scenes", "living", cwd=bundle.dir, env=_env(stand_in, COLMAN_SEED="10")
    )
    records = slurm.wait(job)
    assert sorted(r["JobState"] for r in records) == ["COMPLETED", "COMPLETED"]
    for task in (0, 1):
        name = f"collect-{job}-{task}"
        (call,) = (bundle.dir / "runs" / name).glob("call-*.json")
        argv = json.loads(call.read_text())["argv"]
        assert argv[:5] == ["collect", "--runs-dir", str(bundle.dir / "runs"), "--name", name]
        assert argv[argv.index("--seed") + 1] == str(10 + task)
        assert argv[argv.index("--out") + 1] == str(bundle.dir / "data" / name)
        assert argv[-2:] == ["--scenes", "living"]


def test_requeue_resumes_the_same_run(slurm: SlurmCluster, bundle: Bundle, stand_in: str) -> None:
    """USR1 (what --signal sends before the time limit) -> colman gets SIGTERM -> the job requeues itself ->
    the second start resumes the same run with --resume."""
    job = slurm.sbatch("jobs/train.sbatch", "--episodes", "5", cwd=bundle.dir, env=_env(stand_in, FAKE_WAIT="1"))
    run = bundle.dir / "runs" / f"train-{job}"
    deadline = time.monotonic() + 120
    while not (run / "waiting").exists():
        assert time.monotonic() < deadline, _log(bundle, "train", job)
        time.sleep(0.2)
    assert slurm.run("scancel", "--batch", "--signal=USR1", job).returncode == 0
    # A requeued job waits ~2 minutes before it may start again; let it start now.
    deadline = time.monotonic() + 60
    while (slurm.job(job)[0].get("JobState"), slurm.job(job)[0].get("Restarts")) != ("PENDING", "1"):
        assert time.monotonic() < deadline, f"{slurm.job(job)} {_log(bundle, 'train', job)}"
        time.sleep(0.3)
    time.sleep(2)  # let slurmd finish ending the first start
    slurm.run("scontrol", "update", f"JobId={job}", "StartTime=now")
    (rec,) = slurm.wait(job, timeout=180, until={"COMPLETED", "FAILED", "CANCELLED"})
    assert rec["JobState"] == "COMPLETED", f"{rec}\n{_log(bundle, 'train', job)}\n{slurm.logs(job)}"
    first = json.loads((run / "call-0-0.json").read_text())
    second = json.loads((run / "call-0-1.json").read_text())
    assert first["signal"] == 15  # SIGTERM, forwarded by the job script
    assert first["argv"] == [
        "train",
        "--runs-dir",
        str(bundle.dir / "runs"),
        "--name",
        f"train-{job}",
        "--no-progress",
        "--episodes",
        "5",
    ]
    assert second["argv"] == [
        "train",
        "--runs-dir",
        str(bundle.dir / "runs"),
        "--resume",
        f"train-{job}",
        "--no-progress",
        "--episodes",
        "5",
    ]
    assert second["env"]["HF_HUB_OFFLINE"] == "1" and second["env"]["HF_HOME"] == str(bundle.dir / "cache" / "hf")
    log = _log(bundle, "train", job)
    assert "received SIGUSR1" in log and "requeueing job" in log and "resuming it (restart 1)" in log


def test_multinode_script_starts_ranks_with_rendezvous(
    slurm: SlurmCluster,
    bundle: Bundle,
    stand_in: str,
) -> None:
    job = slurm.sbatch("jobs/train-multinode.sbatch", cwd=bundle.dir, env=_env(stand_in))
    (rec,) = slurm.wait(job)
    assert rec["JobState"] == "COMPLETED", _log(bundle, "train-mn", job)
    calls = sorted((bundle.dir / "runs" / f"train-{job}").glob("call-*.json"))
    ranks = min(2, slurm.cpus)
    assert len(calls) == ranks
    envs = [json.loads(c.read_text())["env"] for c in calls]
    assert sorted(e["SLURM_PROCID"] for e in envs) == [str(r) for r in range(ranks)]
    for e in envs:
        assert e["MASTER_ADDR"] == "localhost" and e["WORLD_SIZE"] == str(ranks)
        assert e["MASTER_PORT"] == str(20000 + int(job) % 20000)
    assert json.loads(calls[0].read_text())["argv"][:2] == ["train", "--distributed"]


def _wait_for(predicate, timeout: float, message) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, message()
        time.sleep(0.3)


@pytest.mark.slow
def test_real_train_preempted_checkpoints_and_resumes(slurm: SlurmCluster, bundle: Bundle) -> None:
    """The real `colman train` under train.sbatch: USR1 -> checkpoint -> requeue -> the same run resumes."""
    help_text = subprocess.run([COLMAN, "train", "--help"], capture_output=True, text=True).stdout
    if "--resume" not in help_text:
        pytest.skip("`colman train` has no --resume in this checkout yet")
    args = ["--episodes", "100000", "--serial", "--val-every", "0", "--log-every", "1", "--no-emissions"]
    job = slurm.sbatch("jobs/train.sbatch", *args, cwd=bundle.dir, env=_env(COLMAN))
    run = bundle.dir / "runs" / f"train-{job}"
    metrics = run / "metrics.jsonl"
    _wait_for(lambda: metrics.is_file() and "train/" in metrics.read_text(), 300, lambda: _log(bundle, "train", job))
    assert slurm.run("scancel", "--batch", "--signal=USR1", job).returncode == 0
    _wait_for(
        lambda: (slurm.job(job)[0].get("JobState"), slurm.job(job)[0].get("Restarts")) == ("PENDING", "1"),
        120,
        lambda: f"{slurm.job(job)}\n{_log(bundle, 'train', job)}",
    )
    checkpoints = [p for p in run.rglob("*.pt") if p.is_file()]
    assert checkpoints, f"no checkpoint after USR1 in {run}\n{_log(bundle, 'train', job)}"
    time.sleep(2)
    slurm.run("scontrol", "update", f"JobId={job}", "StartTime=now")
    _wait_for(
        lambda: (
            "resuming" in _log(bundle, "train", job).split("requeueing job")[-1] and (run / "resumes.jsonl").is_file()
        ),
        180,
        lambda: _log(bundle, "train", job),
    )
    slurm.run("scancel", job)
    slurm.wait(job, timeout=120)
    resumes = (run / "resumes.jsonl").read_text()
    assert "--resume" in resumes and f"train-{job}" in resumes


def test_submitted_from_the_jobs_folder(slurm: SlurmCluster, bundle: Bundle, stand_in: str) -> None:
    """`cd jobs && sbatch train.sbatch` used to fail with no log at all (logs/ relative to jobs/ does not exist);
    now SLURM's log lands in the bundle's logs/ (through jobs/logs -> ../logs) and the job runs from the bundle."""
    job = slurm.sbatch("train.sbatch", "--episodes", "3", cwd=bundle.dir / "jobs", env=_env(stand_in))
    (rec,) = slurm.wait(job)
    log = _log(bundle, "train", job)
    assert rec["JobState"] == "COMPLETED", f"{rec}\n{log}\n{slurm.logs(job)}"
    call = json.loads((bundle.dir / "runs" / f"train-{job}" / "call-0-0.json").read_text())
    assert call["argv"][:3] == ["train", "--runs-dir", str(bundle.dir / "runs")]
