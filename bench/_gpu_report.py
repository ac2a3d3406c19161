"""The last step of scripts/gpu_check.sh: the files bench/gpu_check.py's steps wrote in ``OUT/parts/`` and the
script's record of its steps (``plan.tsv``: each step's time limit; ``steps.tsv``: its exit status and seconds)
become ``OUT/gpu-check.json`` (everything) and ``OUT/gpu-check.md`` (a short table).

Its exit status is the check's: 0 only when the CUDA tests passed (with ``--device cpu``, the dry run, when
``pytest -m cuda`` passed with the CUDA tests skipping for want of a GPU).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

from colman.tracking.atomic import atomic_write_json, atomic_write_text

#: CNN-D on one H100 with 16 cores: 100k episodes of ~200 agent-steps in under half an hour (the paper: 37 hours).
GOAL = 20_000
#: The whole check within 8 minutes of wall-clock.
LIMIT_S = 480
TRAIN_STEPS = ("cnn", "cnn-amp", "clip")


def _json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _tsv(path: Path) -> list[list[str]]:
    try:
        return [ln.split("\t") for ln in path.read_text().splitlines() if ln.strip()]
    except OSError:
        return []


def steps(parts: Path) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Each planned step with its limit and outcome; the budget (the limits, the kill grace, their sum)."""
    done = {r[0]: r for r in _tsv(parts / "steps.tsv")}
    grace = 0
    out = []
    for name, limit, grace_s in _tsv(parts / "plan.tsv"):
        grace = int(grace_s)
        row: dict[str, Any] = {"name": name, "limit_s": int(limit)}
        if name in done:
            _, rc, seconds, note = (done[name] + [""])[:4]
            status = "ok" if rc == "0" else "timed out" if rc in ("124", "137") else f"failed (exit {rc})"
            row.update(rc=int(rc), seconds=round(float(seconds), 1), status="skipped" if note == "skipped" else status)
            if note and note != "skipped":
                row["note"] = note
        else:  # (the report step itself is still running while it writes this)
            row.update(rc=None, seconds=None, status="running" if name == "report" else "not run")
        out.append(row)
    total = sum(r["limit_s"] for r in out)
    worst = total + grace * len(out)
    budget = {
        "limits_s": total,
        "kill_grace_s": grace,
        "worst_case_s": worst,
        "limit_s": LIMIT_S,
        "within": worst < LIMIT_S,
    }
    return out, budget


def cuda_tests(xml: Path, device: str, step: dict[str, Any] | None) -> dict[str, Any]:
    """Each test's outcome from pytest's JUnit XML; ``ok``: what the check's exit status stands for."""
    out: dict[str, Any] = {"passed": 0, "failed": 0, "errors": 0, "skipped": 0, "tests": []}
    try:
        root = ET.parse(xml).getroot()
    except (OSError, ET.ParseError):
        out.update(
            ok=False,
            why=f"no test results ({xml.name} missing or unreadable): the tests step {step and step['status']}",
        )
        return out
    for case in root.iter("testcase"):
        kinds = {child.tag for child in case}
        outcome = (
            "failed"
            if "failure" in kinds
            else "error"
            if "error" in kinds
            else "skipped"
            if "skipped" in kinds
            else "passed"
        )
        out["passed" if outcome == "passed" else "errors" if outcome == "error" else outcome] += 1
        out["tests"].append({"test": f"{case.get('classname')}::{case.get('name')}", "outcome": outcome})
    bad = out["failed"] + out["errors"]
    if step is None or step["status"] != "ok" or bad:
        out.update(ok=False, why=f"the tests step {step and step['status']}, {bad} failed or errors")
    elif device == "cuda" and (out["skipped"] or not out["passed"]):
        out.update(ok=False, why=f"{out['skipped']} CUDA tests skipped on the GPU machine: torch did not see the GPU")
    else:
        out.update(ok=True, why="dry run: the CUDA tests skip without a GPU" if device == "cpu" else "all passed")
    return out


def _git(root: Path) -> str:
    try:
        rev = subprocess.run(["git", "-C", str(root), "rev-parse", "--short=12", "HEAD"], capture_output=True,
                             text=True, timeout=10).stdout.strip()  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        rev = ""
    return rev or "unknown (no git checkout)"


def _fmt(x: float | None, digits: int = 0) -> str:
    return "-" if x is None else f"{x:,.{digits}f}"


def table(result: dict[str, Any]) -> str:
    env, tests, budget = result["env"] or {}, result["cuda_tests"], result["budget"]
    gpu = env.get("gpu") or "no GPU"
    lines = [
        f"# colman GPU check ({result['device']}, {result['created']})",
        "",
        f"torch {env.get('torch')} (CUDA {env.get('torch_cuda')}), {gpu}, {env.get('cpus_usable')} CPUs; "
        f"git {result['git']}",
        "",
        f"CUDA tests: {tests['passed']} passed, {tests['failed']} failed, {tests['errors']} errors, "
        f"{tests['skipped']} skipped: {'ok' if tests['ok'] else 'NOT OK'} ({tests['why']})",
        "",
        "| run | envs | samplers | precision | agent-steps/s | ceiling | ratio | GPU util | h per 100k episodes (200 / 500 steps) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result["train"]:
        util = r.get("gpu_utilisation_pct")
        lines.append(
            f"| {r['experiment']} | {r['envs']} | {r.get('samplers', '-')} | {r.get('precision', '-')} | "
            f"{_fmt(r.get('agent_steps_per_s'))} | {_fmt(r.get('ceiling_agent_steps_per_s'))} | "
            f"{_fmt(r.get('ratio_to_ceiling'), 2)} | {'-' if util is None else f'{util:.0f}%'} | "
            f"{_fmt(r.get('hours_100k_episodes_at_200_agent_steps'), 1)} / "
            f"{_fmt(r.get('hours_100k_episodes_at_500_agent_steps'), 1)} |"
            + (f" {r['error']}" if r.get("error") else "")
        )
    goal = result["goal"]
    lines += ["", f"Goal, CNN-D >= {GOAL:,} agent-steps/s: {goal['verdict']}", ""]
    lines.append(
        "Steps: "
        + ", ".join(f"{s['name']} {s['status']} {_fmt(s['seconds'])}/{s['limit_s']} s" for s in result["steps"])
    )
    lines.append(f"Time limits: {budget['limits_s']} s, {budget['worst_case_s']} s with the kill grace, of {LIMIT_S} s")
    return "\n".join(lines) + "\n"


def report(out: Path, device: str) -> int:
    parts = out / "parts"
    step_rows, budget = steps(parts)
    by_name = {s["name"]: s for s in step_rows}
    ceilings = {(c["experiment"], c["envs"], c["amp"]): c.get("agent_steps_per_s")
                for c in (_json(parts / "ceilings.json") or {}).get("rows", [])}  # fmt: skip
    train = []
    for name in TRAIN_STEPS:
        for r in (_json(parts / f"{name}.json") or {}).get("rows", []):
            ceiling = ceilings.get((r["experiment"], r["envs"], r["amp"]))
            rate = r.get("agent_steps_per_s")
            train.append({**r, "step": name, "ceiling_agent_steps_per_s": ceiling,
                          "ratio_to_ceiling": rate / ceiling if rate and ceiling else None})  # fmt: skip
    cnn = [r for r in train if r["experiment"] == "CNN-D" and r.get("agent_steps_per_s")]
    best = max(cnn, key=lambda r: r["agent_steps_per_s"], default=None)
    if device == "cpu":
        verdict, met = "not measured: a dry run on the CPU says nothing about a GPU", None
    elif best is None:
        verdict, met = "not measured: no CNN-D run finished", None
    else:
        met = best["agent_steps_per_s"] >= GOAL
        verdict = (f"best {best['agent_steps_per_s']:,.0f} (--envs {best['envs']}, {best['samplers']} samplers, "
                   f"{best['precision']}): {'met' if met else 'not met'}")  # fmt: skip
    result = {
        "device": device,
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "git": _git(Path(__file__).resolve().parent.parent),
        "budget": budget,
        "steps": step_rows,
        "env": _json(parts / "env.json"),
        "cuda_tests": cuda_tests(parts / "cuda-tests.xml", device, by_name.get("tests")),
        "ceilings": (_json(parts / "ceilings.json") or {}).get("rows", []),
        "train": train,
        "goal": {"agent_steps_per_s": GOAL, "best_cnn_d": best, "met": met, "verdict": verdict},
    }
    atomic_write_json(out / "gpu-check.json", result)
    text = table(result)
    atomic_write_text(out / "gpu-check.md", text)
    print(text, end="")
    return 0 if result["cuda_tests"]["ok"] else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="the report of scripts/gpu_check.sh")
    parser.add_argument("--device", choices=("cuda", "cpu"), required=True)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    return report(args.out, args.device)


if __name__ == "__main__":  # (no torch here: the report reads what the other steps wrote)
    sys.exit(main())
