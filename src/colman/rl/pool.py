"""Process entry points of the hogwild pool: training workers and the validation process.

Both are started with ``torch.multiprocessing`` (spawn), get the shared model (and the shared Adam) by handle,
use one thread each, ignore SIGINT (the main process coordinates the stop) and exit on their own when the main
process goes away (a ``kill -9`` of the trainer leaves no orphans running).
"""

from __future__ import annotations

import os
import signal
import time
import traceback
from dataclasses import asdict
from typing import Any

import torch

from colman.rl.adapters import copy_weights
from colman.rl.counters import Counters
from colman.rl.evaluate import mean_metrics, run_episodes
from colman.rl.problems import Problem
from colman.rl.worker import Worker

#: Test hook: a first-generation worker that claims this episode index exits abruptly (crash replacement test).
CRASH_ENV = "COLMAN_TEST_CRASH_EPISODE"


def _child_setup() -> None:
    torch.set_num_threads(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def worker_main(
    rank: int,
    generation: int,
    problem: Problem,
    shared_model: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    counters: Counters,
    queue: Any,
    stop: Any,
    parent_pid: int,
) -> None:
    """A training worker: rollouts until no episode is left, the stop event is set, or the parent is gone."""
    _child_setup()
    train, dagger = problem.configs["train"], problem.configs["dagger"]
    seed = problem.configs["run"].seed  # type: ignore[attr-defined]
    torch.manual_seed(seed * 1000 + rank + 7 * generation)
    crash_at = int(os.environ.get(CRASH_ENV, "-1")) if generation == 0 else -1
    local = problem.policy(problem.build_model())
    env = problem.make_env("train", rank, size=getattr(local.model, "input_size", None))
    try:
        worker = Worker(
            rank, env, local, shared_model, optimizer, counters, train, dagger,  # type: ignore[arg-type]
            run_seed=seed, total_episodes=train.episodes,  # type: ignore[attr-defined]
        )  # fmt: skip
        if crash_at >= 0:
            worker.on_start = lambda e: os._exit(3) if e == crash_at else None
        while not stop.is_set() and os.getppid() == parent_pid:
            more, log = worker.rollout()
            if not more:
                break
            if log is not None:
                queue.put(("episode", asdict(log)))
    except Exception:
        queue.put(("error", {"worker": rank, "traceback": traceback.format_exc()}))
        raise
    finally:
        env.close()


def validation_main(
    problem: Problem,
    shared_model: torch.nn.Module,
    counters: Counters,
    queue: Any,
    stop: Any,
    parent_pid: int,
    start_episode: int,
) -> None:
    """Score the live model on the fixed val episodes each time another ``val_every`` episodes are done."""
    _child_setup()
    train = problem.configs["train"]
    every, total = train.val_every, train.episodes  # type: ignore[attr-defined]
    local = problem.policy(problem.build_model())
    env = problem.make_env("val", 0, size=getattr(local.model, "input_size", None))
    try:
        keys = problem.eval_keys(env, "val", train.val_episodes)  # type: ignore[attr-defined]
        target = (start_episode // every + 1) * every
        while target <= total and not stop.is_set() and os.getppid() == parent_pid:
            if counters.completed < target:
                time.sleep(0.2)
                continue
            copy_weights(local.model, shared_model, trainable_only=False)
            rows = run_episodes(env, local, keys, seed=target, should_stop=stop.is_set)
            if len(rows) == len(keys):
                queue.put(("val", {"episode": target, "metrics": mean_metrics(rows), "n": len(rows)}))
            target += every
    except Exception:
        queue.put(("error", {"worker": "validation", "traceback": traceback.format_exc()}))
        raise
    finally:
        env.close()
