"""Process entry points of the hogwild pool: training workers and the validation process.

Both are started with ``torch.multiprocessing`` (spawn), get the shared model (and the shared Adam) by handle,
use one thread each, ignore SIGINT (the main process coordinates the stop) and die with the main process
(:func:`~colman.processes.die_with_parent`: a ``kill -9`` of the trainer takes its workers with it at once,
whatever they are doing, start-up and the middle of a rollout included).
"""

from __future__ import annotations

import signal
import time
import traceback
from dataclasses import asdict
from typing import Any

import torch

from colman.processes import die_with_parent
from colman.rl.adapters import copy_weights
from colman.rl.counters import Counters
from colman.rl.episode_loop import mean_metrics, run_episodes
from colman.rl.problems import Problem
from colman.rl.strategies.hogwild.worker import Worker


def _child_setup(parent_pid: int) -> None:
    die_with_parent(parent_pid)
    torch.set_num_threads(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # the main process starts workers with SIGINT blocked (a Ctrl-C during start-up must not print a traceback
    # from each half-started worker): it is ignored now, so unblocking it drops one that is pending
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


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
    """A training worker: rollouts until no episode is left or the stop event is set (it dies with its parent)."""
    _child_setup(parent_pid)
    train, dagger = problem.settings.train, problem.settings.dagger
    seed = problem.settings.run.seed
    torch.manual_seed(seed * 1000 + rank + 7 * generation)
    local = problem.policy(problem.build_model())
    env = problem.make_env("train", rank, size=getattr(local.model, "input_size", None))
    try:
        worker = Worker(
            rank, env, local, shared_model, optimizer, counters, train, dagger,
            run_seed=seed, total_episodes=train.episodes,
        )  # fmt: skip
        while not stop.is_set():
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
    _child_setup(parent_pid)
    train = problem.settings.train
    every, total = train.val_every, train.episodes
    local = problem.policy(problem.build_model())
    env = problem.make_env("val", 0, size=getattr(local.model, "input_size", None))
    try:
        keys = problem.eval_keys(env, "val", train.val_episodes)
        target = (start_episode // every + 1) * every
        while target <= total and not stop.is_set():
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
