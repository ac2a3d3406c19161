"""colman train's stop / resume edges and eval's checkpoint diagnostics.

- Ctrl-C mid-run: exit 130 and one line, a loadable checkpoint, and every episode in exactly one train/* row
  (the rows since the last log step were lost, so a resumed run's curves had holes);
- a resume that would not continue the run (nothing left to train; no checkpoint after logged training) is
  refused with one line and writes nothing; an explicit option equal to its default is honoured on resume;
- the end-of-run checkpoint is not written (and logged) twice when a periodic one just wrote it;
- ``eval --checkpoint`` reports the joint-policy diagnostics; ``--plot FILE`` is a one-line error.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from colman.cli.app import main
from colman.rl.checkpoint import load_checkpoint
from colman.tracking.logger import read_metrics


def _toy(tmp_path: Path) -> Path:
    cfg = tmp_path / "toy.toml"
    cfg.write_text('[train]\nproblem = "toy"\n')
    return cfg


def _train_rows(run: Path) -> list[int]:
    return [int(r["step"]) for r in read_metrics(run) if "train/success" in r]


def _one_line(args: list[str], capsys) -> tuple[int, list[str]]:
    capsys.readouterr()
    code = main(args)
    return code, capsys.readouterr().err.strip().splitlines()


@pytest.mark.parametrize("mode", ["hogwild", "batched"])
def test_sigint_mid_run_logs_every_episode_once_and_resume_continues(tmp_path, mode):
    runs = tmp_path / "runs"
    how = ["--trainer", "batched", "--envs", "3", "--rollout", "6", "--device", "cpu"] if mode == "batched" else []
    cmd = [sys.executable, "-m", "colman.cli.app", "train", "--config", str(_toy(tmp_path)), "--runs-dir", str(runs),
           "--name", "s", "--workers", "2", "--episodes", "100000", "--checkpoint-every", "10", "--log-every", "1000",
           "--val-every", "0", "--no-emissions", "--no-progress", *how]  # fmt: skip
    proc = subprocess.Popen(cmd, env={**os.environ, "OMP_NUM_THREADS": "1"}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # fmt: skip
    deadline = time.time() + 240
    while time.time() < deadline and not list((runs / "s" / "checkpoints").glob("ep*.pt")):
        assert proc.poll() is None, proc.communicate()[1]  # a trainer that died says why at once
        time.sleep(0.2)
    time.sleep(0.5)  # mid-run, between two log steps (every 1000 episodes)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130
    assert err.strip().splitlines()[-1].startswith("interrupted:") and "Traceback" not in err
    assert "colman train --resume s" in err.strip().splitlines()[-1]  # how this run continues: its name
    run = runs / "s"
    done = load_checkpoint(run / "checkpoints" / "last.pt")["counters"]["episodes"]
    assert done >= 10
    assert _train_rows(run) == [done]  # the episodes since the last log step are logged, at the checkpoint's count
    r = subprocess.run([*cmd[: cmd.index("--name")], "--resume", "s", "--serial", "--episodes", str(done + 15),
                        "--no-progress", "--no-emissions"], capture_output=True, text=True, timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert _train_rows(run) == [done, done + 15]  # the end of the run logs its last, partial window
    steps = [int(x["step"]) for x in read_metrics(run)]
    assert steps == sorted(steps)  # monotone steps: TensorBoard's curves never go back
    from colman.evaluation.compare import compare_runs

    # --compare says when the last train/* row is a partial window (Table I would otherwise look like 1000 episodes)
    assert compare_runs(["s"], runs)[0]["source"] == f"train @ {done + 15} ep (mean of last 15)"


def test_resume_refusals_write_nothing_and_explicit_defaults_count(tmp_path, capsys):
    runs = tmp_path / "runs"
    base = ["train", "--config", str(_toy(tmp_path)), "--runs-dir", str(runs), "--serial", "--no-emissions",
            "--no-progress", "--val-every", "0"]  # fmt: skip
    assert main([*base, "--name", "t", "--episodes", "3", "--checkpoint-every", "3", "--log-every", "1"]) == 0
    run = runs / "t"
    ckpts = sorted(p.name for p in (run / "checkpoints").iterdir())
    assert ckpts == ["ep0000003.pt", "last.pt"]  # the end-of-run checkpoint was not written a second time
    assert [r["step"] for r in read_metrics(run) if "checkpoint" in r] == [3]
    before = {p.name: p.read_bytes() for p in (run / "checkpoints").iterdir()}
    metrics = (run / "metrics.jsonl").read_bytes()
    # a toy checkpoint is no FurnLift policy: one line, no eval run (it was an internal error after creating one)
    code, err = _one_line(["eval", "--checkpoint", str(run), "--runs-dir", str(runs), "--name", "ev"], capsys)
    assert code == 2 and len(err) == 1 and "toy" in err[0] and not (runs / "ev").exists(), err
    for episodes in ("3", "2"):  # nothing left to train: refused, nothing rewritten
        code, err = _one_line([*base, "--resume", "t", "--episodes", episodes], capsys)
        assert code == 2 and len(err) == 1 and "trained 3 episodes already" in err[0], err
    assert {p.name: p.read_bytes() for p in (run / "checkpoints").iterdir()} == before
    assert (run / "metrics.jsonl").read_bytes() == metrics and not (run / "resumes.jsonl").exists()
    # --log-every 100 equals the default; the run was started with 1: the explicit option must win
    assert main([*base, "--resume", "t", "--episodes", "6", "--log-every", "100"]) == 0
    assert _train_rows(run) == [1, 2, 3, 6]

    # a run that logged training but lost its checkpoints (killed before the first one) is not restarted at 0
    shutil.rmtree(run / "checkpoints")
    metrics = (run / "metrics.jsonl").read_bytes()
    code, err = _one_line([*base, "--resume", "t", "--episodes", "9"], capsys)
    assert code == 2 and len(err) == 1 and "no checkpoint" in err[0], err
    assert (run / "metrics.jsonl").read_bytes() == metrics
    # one stopped before training anything (e.g. SIGTERM while the model was built) starts from episode 0
    (run / "metrics.jsonl").write_text(json.dumps({"step": 0, "event": "start"}) + "\n")
    assert main([*base, "--resume", "t", "--episodes", "2"]) == 0
    assert load_checkpoint(run / "checkpoints" / "last.pt")["counters"]["episodes"] == 2


def test_checkpoint_eval_reports_joint_diagnostics_and_plot_to_a_file_is_refused(tmp_path, capsys):
    runs = str(tmp_path / "runs")
    common = ["--runs-dir", runs, "--serial", "--scenes", "FloorPlan201", "--scene-type", "static",
              "--max-agent-steps", "12", "--no-emissions", "--no-progress"]  # fmt: skip
    assert main(["train", "--name", "f", "--episodes", "1", "--val-every", "1", "--val-episodes", "1",
                 "--val-scenes", "FloorPlan201", *common]) == 0  # fmt: skip
    val = [r for r in read_metrics(Path(runs) / "f") if "val/success" in r]
    assert 0.0 <= val[0]["val/invalid_prob_mass"] <= 1.0 and val[0]["val/dist_to_low_rank"] >= 0.0
    code = main(["eval", "--checkpoint", str(Path(runs) / "f" / "checkpoints" / "last.pt"), "--scenes", "FloorPlan221",
                 "--episodes", "1", "--runs-dir", runs, "--name", "ev", "--no-emissions"])  # fmt: skip
    assert code == 0
    rec = json.loads((Path(runs) / "ev" / "episodes.jsonl").read_text().splitlines()[0])
    assert 0.0 <= rec["invalid_prob_mass"] <= 1.0 and rec["dist_to_low_rank"] >= 0.0
    summary = json.loads((Path(runs) / "ev" / "results.json").read_text())["summary"]["all"]
    assert summary["invalid_prob_mass"]["mean"] == rec["invalid_prob_mass"]
    target = tmp_path / "figure.png"
    target.write_bytes(b"mine")
    code, err = _one_line(["eval", "--compare", "f", "--plot", str(target), "--runs-dir", runs], capsys)
    assert code == 2 and len(err) == 1 and "--plot" in err[0] and target.read_bytes() == b"mine"


def test_resume_after_a_kill_moves_the_rows_past_the_checkpoint_and_logs_each_step_once(tmp_path, capsys):
    """A job killed after its last checkpoint logged steps the resumed run does again: each step ends with one row."""
    runs = tmp_path / "runs"
    base = ["train", "--config", str(_toy(tmp_path)), "--runs-dir", str(runs), "--log-every", "2", "--val-every", "0",
            "--checkpoint-every", "4", "--serial", "--no-emissions", "--no-progress"]  # fmt: skip
    assert main([*base, "--name", "k", "--episodes", "4"]) == 0
    run = runs / "k"
    assert _train_rows(run) == [2, 4]
    with open(run / "metrics.jsonl", "a") as fh:  # what a job killed (kill -9) at episode 7 had logged since then
        for step in (6, 6):
            fh.write(json.dumps({"step": step, "time": 0.0, "train/success": 0.5, "window": 2}) + "\n")
        fh.write('{"step": 7, "train/succ')
    assert main([*base, "--resume", "k", "--episodes", "8"]) == 0
    assert _train_rows(run) == [2, 4, 6, 8]  # one row per log step, in order
    moved = (run / "metrics.rewound.jsonl").read_text().splitlines()
    assert len(moved) == 3 and moved[-1] == '{"step": 7, "train/succ'  # kept aside, nothing deleted


def test_compare_refuses_options_it_would_ignore(tmp_path, capsys):
    code, err = _one_line(["eval", "--compare", "x", "--record", "3", "--episodes", "5", "--runs-dir",
                           str(tmp_path / "runs"), "--no-emissions"], capsys)  # fmt: skip
    assert code == 2 and len(err) == 1 and "--record" in err[0] and "--episodes" in err[0], err
    assert not (tmp_path / "runs").exists()
