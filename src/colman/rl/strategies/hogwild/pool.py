"""The hogwild worker (:func:`make_worker`) and the process entry points of the pool: training workers and the
validation process.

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
from colman.rl.counters import Counters
from colman.rl.episode_loop import Validation
from colman.rl.problems import Problem
from colman.rl.strategies.batched.learner import BatchedLearner
from colman.rl.strategies.batched.policy import BatchedPolicy
from colman.rl.strategies.hogwild.shared_optim import SharedPush


def make_worker(
    rank: int, problem: Problem, shared_model: torch.nn.Module, optimizer: torch.optim.Optimizer, counters: Counters
) -> BatchedLearner:
    """Worker ``rank`` of a hogwild run (A3C as Cordial Sync runs it): the learner on one environment of its own
    and a local copy of the model, episodic rollouts (each ends with its episode, the sampling stream is the
    episode's), its gradient pushed into the shared model and stepped by the shared Adam after each
    (:class:`~colman.rl.strategies.hogwild.shared_optim.SharedPush`); its episodes are claimed in slot ``rank``."""
    settings = problem.settings
    local = problem.build_model()
    env = problem.make_env("train", rank, size=getattr(local, "input_size", None))
    return BatchedLearner(
        [env], BatchedPolicy(local, torch.device("cpu")), optimizer, counters, settings.train, settings.dagger,
        run_seed=settings.run.seed, total_episodes=settings.train.episodes, applier=SharedPush(local, shared_model),
        episodic=True, slots=[rank],
    )  # fmt: skip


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
    torch.manual_seed(problem.settings.run.seed * 1000 + rank + 7 * generation)
    worker = make_worker(rank, problem, shared_model, optimizer, counters)
    try:
        while not stop.is_set():
            more, logs = worker.rollout()
            if not more:
                break
            for log in logs:
                queue.put(("episode", asdict(log)))
    except Exception:
        queue.put(("error", {"worker": rank, "traceback": traceback.format_exc()}))
        raise
    finally:
        worker.close()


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
    val = None
    try:
        val = Validation(problem, getattr(shared_model, "input_size", None))
        target = (start_episode // every + 1) * every
        while target <= total and not stop.is_set():
            if counters.completed < target:
                time.sleep(0.2)
                continue
            report = val.round(shared_model, target, should_stop=stop.is_set)
            if report["n"] == len(val.keys):
                queue.put(("val", report))
            target += every
    except Exception:
        queue.put(("error", {"worker": "validation", "traceback": traceback.format_exc()}))
        raise
    finally:
        if val is not None:
            val.close()
