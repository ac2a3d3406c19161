"""Process entry points of the hogwild pool: training workers and the validation process.

Both are started with ``torch.multiprocessing`` (spawn), get the shared model (and the shared Adam) by handle,
use one thread each, ignore SIGINT (the main process coordinates the stop) and die with the main process
(:func:`~colman.rl.processes.die_with_parent`: a ``kill -9`` of the trainer takes its workers with it at once,
whatever they are doing, start-up and the middle of a rollout included).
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
from colman.rl.episode_loop import mean_metrics, run_episodes
from colman.rl.problems import Problem
from colman.rl.processes import die_with_parent
from colman.rl.strategies.hogwild.worker import Worker

#: Test hook: a worker that is running this episode index exits abruptly (exit code 3) at its first env step.
CRASH_ENV = "COLMAN_TEST_CRASH_EPISODE"
#: Test hook, with CRASH_ENV: only the first worker to create this file crashes (a one-off crash, not every time).
CRASH_ONCE_ENV = "COLMAN_TEST_CRASH_ONCE"
#: Test hook: seconds a worker sleeps at start-up, before it builds anything (a slow start, for signal tests).
SLOW_START_ENV = "COLMAN_TEST_SLOW_START"


def _child_setup(parent_pid: int) -> None:
    die_with_parent(parent_pid)
    torch.set_num_threads(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # the main process starts workers with SIGINT blocked (a Ctrl-C during start-up must not print a traceback
    # from each half-started worker): it is ignored now, so unblocking it drops one that is pending
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    slow = float(os.environ.get(SLOW_START_ENV, "0") or 0)
    if slow > 0:
        time.sleep(slow)


def _crash_hook(worker: Worker, env: Any, queue: Any) -> None:
    """Install the CRASH_ENV test hook: exit abruptly in the middle of episode k (after its first env step).

    The reports already put are flushed first (as they would be by a worker that had run for a moment): a report
    still in the buffer of a worker that crashes is lost from the log, though its episode counts as trained."""
    crash_at = int(os.environ.get(CRASH_ENV, "-1"))
    if crash_at < 0:
        return
    once = os.environ.get(CRASH_ONCE_ENV)
    step = env.step

    def crashing_step(actions: Any) -> Any:
        out = step(actions)
        if worker.episode == crash_at:
            if once:
                try:
                    os.close(os.open(once, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
                except FileExistsError:
                    return out
            queue.close()
            queue.join_thread()
            os._exit(3)
        return out

    env.step = crashing_step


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
        _crash_hook(worker, env, queue)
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
