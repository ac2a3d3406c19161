"""Learning per hour: validation success against wall-clock minutes and against episodes, trainers side by side.

What a user waits for is a policy that succeeds, not agent-steps: this bench trains two or more configurations in
the same seconds (two runs at a time, each pinned to its own core), each for the same wall-clock budget, keeps
their periodic checkpoints with the minute each was written (from the launch of ``colman train``: start-up counts),
then scores a time-spread subset of them with ``colman eval`` on the same fixed validation episodes (20 in each of
the 5 val living rooms by default, the trained task's options). Per configuration, over seeds:

- the validation success (mean over seeds, with the 95% interval over seeds; one seed: the episodes' interval) at
  each minute mark and at each episode mark;
- the minutes to reach the baseline's (hogwild's) success at the end of its budget, and the success at a fixed
  minute, each as a ratio to the baseline;
- the optimiser updates per training episode (from the last checkpoint's counters).

    python bench/learn.py                                   # hogwild vs batched, 3 seeds, 20 min each (~2 h)
    python bench/learn.py --minutes 3 --seeds 1 --configs hogwild,batched-e4r10
    python bench/learn.py --config 'mine=--trainer batched --envs 8 --rollout 10'
    python bench/learn.py --score-only                      # rescore the runs already in --out

The easy configuration (``COMMON``) is the heads study's: the 20 training living rooms, dynamic TV, starts within 6
joint steps of a goal pose pair, a 100 agent-step cap, lr 1e-3, a DAgger warm start over 1,500 episodes. The runs,
their evaluations, ``learn.json`` and ``learn.png`` go to ``--out``; the figures to bench/results/learn.json.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from _common import RESULTS, Bench
from _learn_report import aggregate, figure, interval_at, level_minutes, success_at
from _learn_runs import minutes_at, trained_minutes, tree_cpu_seconds

COMMON = ("--scenes living-train --scene-type dynamic --max-start-steps 6 --max-agent-steps 100 --lr 1e-3 "
          "--warm-episodes 1500 --val-every 0 --no-progress --no-emissions")  # fmt: skip
#: The full task (``--task full``): the paper's FurnLift as configs/paper/* set it (uniform starts, 500 agent-steps
#: per episode) with the learning rate and warm start of docs/results.md's full-task run, for hours.
FULL = "--scenes living-train --scene-type dynamic --lr 1e-3 --warm-episodes 1500 --val-every 0 --no-progress --no-emissions"
TASKS = {"easy": COMMON, "full": FULL}
#: Named configurations: the trainers as users run them on 2 cores (one core each here), and recipe candidates.
CONFIGS = {
    "hogwild": "--trainer hogwild --workers 1",
    # --trainer batched as it runs by default (now the PPO recipe ppo-e8r10-e2m4 below)
    "batched": "--trainer batched --threads 1",
    # the A3C update (the batched learner's default before the PPO recipe became it)
    "batched-a3c": "--trainer batched --threads 1 --algo a3c --rollout 50",
    "batched-e16": "--trainer batched --threads 1 --algo a3c --rollout 50 --envs 16",
    "batched-e4r10": "--trainer batched --threads 1 --algo a3c --envs 4 --rollout 10",
    "batched-e8r10": "--trainer batched --threads 1 --algo a3c --envs 8 --rollout 10",
    "batched-e2r5": "--trainer batched --threads 1 --algo a3c --envs 2 --rollout 5",
    "batched-e4r10-lr3e-3": "--trainer batched --threads 1 --algo a3c --envs 4 --rollout 10 --lr 3e-3",
    # --algo ppo: passes (e) x minibatches (m) optimiser steps per rollout
    "ppo-e4r10-m2": "--trainer batched --threads 1 --envs 4 --rollout 10 --algo ppo --ppo-epochs 1 --ppo-minibatches 2",
    "ppo-e4r10-e2m2": "--trainer batched --threads 1 --envs 4 --rollout 10 --algo ppo --ppo-epochs 2 --ppo-minibatches 2",
    "ppo-e4r10-e4m2": "--trainer batched --threads 1 --envs 4 --rollout 10 --algo ppo --ppo-epochs 4 --ppo-minibatches 2",
    # --trainer batched's default (colman.config.train.BATCHED_RECIPE), spelt out
    "ppo-e8r10-e2m4": "--trainer batched --threads 1 --envs 8 --rollout 10 --algo ppo --ppo-epochs 2 --ppo-minibatches 4",
}
VAL_SCENES = "living-val"
#: Below this share of its core a run is flagged: the machine's other load slowed it (a trainer with one thread on a
#: quiet core uses 0.97-1.0; a second process on the same core, even at nice 19 in another session when the kernel
#: groups scheduling by session, can take half).
SHARE_WARN = 0.9


def _cores() -> list[int]:
    try:
        return sorted(os.sched_getaffinity(0))
    except AttributeError:  # not Linux: no pinning
        return list(range(os.cpu_count() or 1))


def _pinned(cmd: list[str], core: int | None) -> list[str]:
    return ["taskset", "-c", str(core), *cmd] if core is not None and _has_taskset() else cmd


def _has_taskset() -> bool:
    return subprocess.call(["sh", "-c", "command -v taskset"], stdout=subprocess.DEVNULL) == 0


def _colman() -> list[str]:
    return [sys.executable, "-m", "colman.cli.app"]


def _env() -> dict[str, str]:
    return {**os.environ, "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1"}


def train_pair(jobs: list[tuple[str, str, int]], out: Path, minutes: float, every: int, common: str) -> None:
    """Train up to one job per core at once until each has trained ``minutes``. A job whose launch.json says
    ``done`` is skipped; one with a checkpoint and no ``done`` (stopped: by Ctrl-C, a SIGTERM, the machine going
    away) continues with ``colman train --resume`` for the minutes it has left, so a budget of hours can span
    several stops and restarts (both runs of a pair should be continued together); one without a checkpoint
    starts again."""
    cores = _cores()
    procs: list[tuple[subprocess.Popen, Path, float]] = []  # (process, launch.json, its deadline)
    for k, (name, args, seed) in enumerate(jobs):
        run = out / "runs" / f"{name}-s{seed}"
        meta = run.parent / f"{run.name}.launch.json"
        info = json.loads(meta.read_text()) if meta.is_file() else {}
        if info and (info.get("args"), info.get("common")) != (args, common):
            raise SystemExit(f"error: {run} was trained with other options ({info.get('args')!r}) than "
                             f"{name!r} has now ({args!r}); give another --out or remove that run")  # fmt: skip
        if _done(out, name, seed):
            continue
        resume = bool(info) and (run / "checkpoints" / "last.pt").is_file()
        if run.exists() and not resume:  # killed before its first checkpoint: train it again from scratch
            subprocess.call(["rm", "-rf", str(run)])
        tail = ["--episodes", "1000000", "--runs-dir", str(run.parent)]
        if resume:
            cmd = [*_colman(), "train", "--resume", run.name, *tail]
            left = minutes - trained_minutes(run, info["launched"])
        else:
            cmd = [*_colman(), "train", *shlex.split(common), *shlex.split(args), "--seed", str(seed),
                   "--checkpoint-every", str(every), "--name", run.name, *tail]  # fmt: skip
            info = {"config": name, "args": args, "seed": seed, "launched": time.time(), "cmd": cmd,
                    "minutes": minutes, "common": common}  # fmt: skip
            left = minutes
        core = cores[k % len(cores)] if len(cores) > 1 else None
        run.parent.mkdir(parents=True, exist_ok=True)
        log = open(run.parent / f"{run.name}.log", "a")  # noqa: SIM115 (closed with the process)
        started = time.time()
        p = subprocess.Popen(_pinned(cmd, core), stdout=log, stderr=subprocess.STDOUT, env=_env())
        jobs_so_far = info.setdefault("jobs", [])
        jobs_so_far.append({"started": started, "core": core, "cpu_seconds": 0.0})
        meta.write_text(json.dumps(info))
        procs.append((p, meta, started + max(0.0, left) * 60))
        print(f"{'continuing' if resume else 'training'} {run.name} on core {core} for {max(0.0, left):.1f} min",
              flush=True)  # fmt: skip
    cpu: dict[int, float] = {}  # the last CPU seconds seen per run's process tree (its workers exit with it)
    while any(p.poll() is None and time.time() < deadline for p, _, deadline in procs):
        for p, _, deadline in procs:
            if p.poll() is None and time.time() >= deadline:
                p.send_signal(signal.SIGTERM)  # the trainer writes its checkpoint and exits
            if (seconds := tree_cpu_seconds(p.pid)) is not None:
                cpu[p.pid] = max(cpu.get(p.pid, 0.0), seconds)
        left = max(deadline for _, _, deadline in procs) - time.time()
        print(f"  {max(0.0, left) / 60:.1f} min left", flush=True)
        live = [deadline for p, _, deadline in procs if p.poll() is None]
        time.sleep(min(60.0, max(0.5, min(live) - time.time())) if live else 0.5)
    for p, _, _ in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p, meta, deadline in procs:
        try:
            p.wait(timeout=300)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
        info = json.loads(meta.read_text())
        job = info["jobs"][-1]
        job.update(stopped=time.time(), returncode=p.returncode, cpu_seconds=cpu.get(p.pid, 0.0))
        # done when it trained its budget (a job stopped early by a signal or a kill continues next time)
        run = meta.parent / meta.name.removesuffix(".launch.json")
        info["done"] = trained_minutes(run, info["launched"]) >= minutes - 0.1
        measured = [j for j in info["jobs"] if "stopped" in j]  # a job the bench did not see end has no CPU figure
        info["cpu_share"] = sum(j["cpu_seconds"] for j in measured) / max(
            1e-9, sum(min(j["stopped"], deadline) - j["started"] for j in measured))  # fmt: skip
        note = "" if info["cpu_share"] >= SHARE_WARN else (
            ": other load took its core; its minutes do not compare with a quiet run's")  # fmt: skip
        print(f"  {meta.name.removesuffix('.launch.json')}: {info['cpu_share']:.2f} of a core{note}", flush=True)
        meta.write_text(json.dumps(info))


def _done(out: Path, name: str, seed: int) -> bool:
    """Whether the run of ``name`` and ``seed`` in ``out`` was trained to its budget (its launch.json says done)."""
    meta = out / "runs" / f"{name}-s{seed}.launch.json"
    return meta.is_file() and bool(json.loads(meta.read_text()).get("done"))


def checkpoints(run: Path, launched: float, points: int, marks: list[float] = ()) -> list[tuple[float, Path]]:
    """Up to ``points`` periodic checkpoints spread over the run's time, its last one, and the last one written by
    each minute of ``marks``: (minute, path)."""
    ck = sorted((run / "checkpoints").glob("ep*.pt"))
    minutes = minutes_at(run, launched)  # training minutes: a pause between two jobs does not count
    timed = [(minutes(p.stat().st_mtime), p) for p in ck]
    last = run / "checkpoints" / "last.pt"
    if last.is_file():
        timed.append((minutes(last.stat().st_mtime), last))
    if len(timed) <= points:
        return timed
    step = (len(timed) - 1) / (points - 1)
    chosen = {timed[round(i * step)][1]: timed[round(i * step)] for i in range(points)}
    for mark in marks:  # what a user stopping the run at that minute would have
        by_then = [t for t in timed if t[0] <= mark]
        if by_then:
            chosen.setdefault(by_then[-1][1], by_then[-1])
    return sorted(chosen.values(), key=lambda t: t[0])


def counters(path: Path) -> dict[str, int]:
    import torch

    ck = torch.load(path, map_location="cpu", weights_only=True)
    c = ck.get("counters") or {}
    return {"episodes": int(c.get("episodes", 0)), "updates": int(c.get("updates", 0))}


def score(ckpts: list[tuple[str, Path]], out: Path, episodes: int) -> dict[str, dict[str, Any]]:
    """``colman eval`` of each checkpoint on the fixed val episodes, one per core at a time: {key: result}."""
    cores = _cores()
    done: dict[str, dict[str, Any]] = {}
    todo = list(ckpts)
    running: list[tuple[subprocess.Popen, str, Path]] = []
    while todo or running:
        while todo and len(running) < len(cores):
            key, path = todo.pop(0)
            res = out / "evals" / key
            if (res / "episodes.jsonl").is_file() and (res / "summary.done").is_file():
                done[key] = _read_eval(res)
                continue
            if res.exists():
                subprocess.call(["rm", "-rf", str(res)])
            cmd = [*_colman(), "eval", "--checkpoint", str(path), "--scenes", VAL_SCENES, "--episodes", str(episodes),
                   "--runs-dir", str(res.parent), "--name", res.name, "--no-emissions"]  # fmt: skip
            core = cores[len(running) % len(cores)] if len(cores) > 1 else None
            p = subprocess.Popen(_pinned(cmd, core), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=_env())
            running.append((p, key, res))
        time.sleep(0.5)
        for item in list(running):
            p, key, res = item
            if p.poll() is None:
                continue
            running.remove(item)
            if p.returncode != 0:
                err = (p.stderr.read().decode(errors="replace") if p.stderr else "").strip().splitlines()
                raise SystemExit(f"bench learn: colman eval of {key} failed: {err[-1] if err else p.returncode}")
            (res / "summary.done").write_text("")
            done[key] = _read_eval(res)
            print(f"  scored {key}: success {done[key]['success']:.3f} over {done[key]['n']} episodes", flush=True)
    return done


def _read_eval(res: Path) -> dict[str, Any]:
    rows = [json.loads(line) for line in (res / "episodes.jsonl").read_text().splitlines() if line.strip()]
    wins = [float(r["success"]) for r in rows]
    return {"success": sum(wins) / len(wins) if wins else float("nan"), "n": len(wins), "wins": wins}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", default="hogwild,batched", help="names of CONFIGS (and --config) to compare")
    ap.add_argument(
        "--config", action="append", default=[], help="NAME=ARGS: another configuration (colman train args)"
    )
    ap.add_argument("--baseline", default="hogwild", help="the configuration the ratios are to")
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--minutes", type=float, default=20.0, help="wall-clock budget of each run")
    ap.add_argument("--checkpoint-every", type=int, default=250, help="episodes between checkpoints")
    ap.add_argument("--points", type=int, default=8, help="checkpoints scored per run (spread over its time)")
    ap.add_argument("--task", choices=sorted(TASKS), default="easy",
                    help="easy: the heads study's configuration (COMMON); full: the paper's task (FULL), for hours")  # fmt: skip
    ap.add_argument("--marks", default="", help="minutes at which to report each success beside the baseline's, "
                    "e.g. 60,120,240 (the last checkpoint written by each is scored)")  # fmt: skip
    ap.add_argument("--eval-episodes", type=int, default=0,
                    help="fixed val episodes per scene, 5 scenes (0: 20 for easy, 40 for full)")  # fmt: skip
    ap.add_argument("--at-minutes", type=float, default=0.0, help="the minute of the success ratio (0: half budget)")
    ap.add_argument("--out", type=Path, default=RESULTS / "learn")
    ap.add_argument("--score-only", action="store_true", help="score and report the runs already in --out")
    args = ap.parse_args()
    table = dict(CONFIGS)
    for item in args.config:
        name, sep, cli = item.partition("=")
        if not sep or not name:
            raise SystemExit(f"bench learn: --config {item!r} is not NAME=ARGS; e.g. 'mine=--trainer batched --envs 8'")
        table[name] = cli
    names = [n.strip() for n in args.configs.split(",") if n.strip()]
    unknown = [n for n in names if n not in table]
    if unknown:
        raise SystemExit(f"bench learn: unknown configuration {', '.join(unknown)}; known: {', '.join(table)}")
    if args.baseline not in names:
        names.insert(0, args.baseline)
    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    common = TASKS[args.task]
    marks = [float(m) for m in args.marks.split(",") if m.strip()]
    episodes = args.eval_episodes or (40 if args.task == "full" else 20)
    args.out.mkdir(parents=True, exist_ok=True)
    if not args.score_only:
        for seed in seeds:  # the configurations of one seed share the same seconds, one core each
            jobs = [(n, table[n], seed) for n in names if not _done(args.out, n, seed)]
            for k in range(0, len(jobs), max(1, len(_cores()))):
                train_pair(jobs[k : k + max(1, len(_cores()))], args.out, args.minutes, args.checkpoint_every, common)
    curves: dict[str, list[dict[str, Any]]] = {n: [] for n in names}
    wanted: list[tuple[str, Path]] = []
    plan: dict[str, tuple[str, int, float, Path]] = {}
    for n in names:
        for seed in seeds:
            run = args.out / "runs" / f"{n}-s{seed}"
            meta = run.parent / f"{run.name}.launch.json"
            if not meta.is_file():
                continue
            launched = json.loads(meta.read_text())["launched"]
            for minute, path in checkpoints(run, launched, args.points, marks):
                key = f"{run.name}-{path.stem}"
                wanted.append((key, path))
                plan[key] = (n, seed, minute, path)
    scored = score(wanted, args.out, episodes)
    for key, (n, seed, minute, path) in plan.items():
        curves[n].append({"seed": seed, "minutes": minute, **counters(path), **scored[key]})
    report = aggregate(curves, budget=args.minutes)
    (args.out / "learn.json").write_text(json.dumps({"common": common, "configs": {n: table[n] for n in names},
                                                     "report": report}, indent=1))  # fmt: skip
    png = figure(
        report, args.out / "learn.png", title=f"validation success, {len(seeds)} seed(s), {common.split('--val')[0]}"
    )
    bench = Bench("learn")
    base = report[args.baseline]
    level = base["final"]["mean"]
    at = args.at_minutes or args.minutes / 2
    base_min = level_minutes(base, level)
    base_at = success_at(base, at)
    for n in names:
        r = report[n]
        bench.report(f"{n}.updates_per_episode", r["updates_per_episode"], "updates")
        bench.report(f"{n}.final_success", r["final"]["mean"], "success", ci=r["final"]["ci"], seeds=r["seeds"])
        if n == args.baseline:
            continue
        bench.compare(f"{n}.success_at_{at:g}min", success_at(r, at), base_at, "success")
        for mark in marks:  # with their 95% intervals (over seeds; one seed: over its episodes)
            (mean, ci), (b_mean, b_ci) = interval_at(r, mark), interval_at(base, mark)
            bench.compare(f"{n}.success_at_{mark:g}min", mean, b_mean, "success", ci=ci, baseline_ci=b_ci)
        mins = level_minutes(r, level)
        # ratio: this one's minutes over the baseline's (below 1: reaches the level sooner); speedup: the inverse
        if mins is not None and base_min is not None:
            bench.compare(f"{n}.minutes_to_{level:.2f}", mins, base_min, "min")
            bench.report(f"{n}.minutes_to_{level:.2f}.speedup", base_min / mins, "x")
        else:
            print(f"bench learn.{n}.minutes_to_{level:.2f}: not reached in {args.minutes:g} min", flush=True)
    print(f"figure {png}; runs and evaluations in {args.out}; saved {bench.save()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
