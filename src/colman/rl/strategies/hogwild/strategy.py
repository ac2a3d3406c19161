"""The hogwild strategy (``--trainer hogwild``, the default): the paper's A3C, unchanged in its maths.

The main process owns the shared model and the shared Adam (both in shared memory) and the counters. It starts W
worker processes (:func:`~colman.rl.strategies.hogwild.pool.worker_main`, each running the learner of
:mod:`colman.rl.strategies.batched.learner` on one environment, :func:`~colman.rl.strategies.hogwild.pool.make_worker`:
episodic rollouts, a push of its gradient into the shared Adam after each) and one validation process, then reads
their reports from a queue and hands them to the loop. A worker that dies is replaced (logged): its episode goes
back to the ledger (:mod:`colman.rl.counters`) and runs again, and an episode that has lost its worker 3 times
stops the run (:class:`~colman.errors.TrainingError`). A stop (the end, Ctrl-C, SIGTERM, an error) gives the workers
a moment to finish their rollout, then terminates them: a run stops within seconds at any moment. Serial mode
(``--serial``) runs the same worker in this process, with validation inline.
"""

from __future__ import annotations

import os
import queue as queue_mod
import signal
import time
from typing import Any

import torch.multiprocessing as mp
from torch import nn

from colman.config.settings import TrainSettings
from colman.errors import TrainingError
from colman.rl.counters import Counters, EpisodeFailures, EpisodeLog
from colman.rl.strategies.batched.strategy import play
from colman.rl.strategies.hogwild.capacity import check_worker_count
from colman.rl.strategies.hogwild.pool import make_worker, validation_main, worker_main
from colman.rl.strategies.hogwild.shared_optim import SharedAdam, trainable_parameters
from colman.rl.strategy import StrategyBase
from colman.threads import available_cpus

#: Seconds the workers get to finish their rollout when a run stops, before they are terminated.
STOP_GRACE_S = 2.0


def resolve_workers(workers: int) -> int:
    """The worker count of a hogwild run: ``workers``, or (0) the CPUs this process may use."""
    return int(workers) if workers else available_cpus()


def stop_processes(procs: list[Any], grace: float = STOP_GRACE_S, drain: Any = None) -> None:
    """Wait for ``procs`` (told to stop) at most ``grace`` seconds in all, then terminate the rest, then kill.

    One deadline for all of them, not a timeout each: 64 workers busy in a rollout must not take 64 timeouts.
    ``drain`` (called while waiting) empties their report queue: a process that has put reports cannot exit
    before they are read (its queue's feeder flushes them at exit). A worker terminated mid-rollout loses that
    rollout only (its episode was not counted complete, and runs again after a resume).
    """
    deadline = time.monotonic() + grace
    while any(p.is_alive() for p in procs) and time.monotonic() < deadline:
        if drain is not None:
            drain()
        for p in procs:
            if p.is_alive():
                p.join(timeout=0.02)
    alive = [p for p in procs if p.is_alive()]
    for p in alive:
        p.terminate()
    deadline = time.monotonic() + 2.0
    for p in alive:
        p.join(timeout=max(deadline - time.monotonic(), 0.0))
    for p in alive:
        if p.is_alive():
            p.kill()
            p.join(timeout=1.0)


class Hogwild(StrategyBase):
    name = "hogwild"
    unused = (("envs", "samplers", "threads", "ppo_epochs", "ppo_minibatches", "ppo_clip"), "--trainer batched",
              "the hogwild workers: --workers")  # fmt: skip

    @staticmethod
    def check_capacity(settings: TrainSettings, model: nn.Module) -> None:
        """A worker count the machine cannot run is refused (the serial mode runs none)."""
        train = settings.train
        if not train.serial:
            check_worker_count(resolve_workers(train.workers), model, extra=1 if train.val_every else 0)

    def setup(self, model: nn.Module) -> tuple[nn.Module, Any]:
        model.share_memory()
        self.workers = 1 if self.cfg.serial else resolve_workers(self.cfg.workers)
        self.ctx = mp.get_context("spawn")
        self.failures = EpisodeFailures()
        self.model, self.optimizer = model, SharedAdam(trainable_parameters(model), lr=self.cfg.lr)
        return self.model, self.optimizer

    def make_counters(self, start: dict[str, Any]) -> Counters:
        self.counters = Counters(self.ctx, n_slots=self.workers, start=start)
        return self.counters

    def run(self) -> None:
        if self.cfg.serial:
            self._run_serial()
        else:
            self._run_pool()

    # ---- serial mode -------------------------------------------------------------------------------------------
    def _run_serial(self) -> None:
        play(make_worker(0, self.problem, self.model, self.optimizer, self.counters), self.report)

    # ---- the pool ----------------------------------------------------------------------------------------------
    def _start_process(self, target: Any, args: tuple[Any, ...], name: str) -> Any:
        """Start a child with SIGINT blocked (it inherits the mask, and ignores SIGINT once it runs: a Ctrl-C while
        it imports torch must not print its traceback); a Ctrl-C here is delivered when the mask is restored."""
        p = self.ctx.Process(target=target, args=args, name=name, daemon=True)
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            p.start()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
        return p

    def _spawn_worker(self, rank: int, generation: int, q: Any, stop: Any) -> Any:
        args = (rank, generation, self.problem, self.model, self.optimizer, self.counters, q, stop, os.getpid())
        return self._start_process(worker_main, args, f"colman-worker-{rank}")

    def _on_worker_exit(self, rank: int, exitcode: int, start_failures: dict[int, int]) -> None:
        """A worker died: take its episode back (it runs again), or stop the run when that cannot help."""
        report = self.report
        lost = self.counters.release(rank)
        if lost is None:
            start_failures[rank] = start_failures.get(rank, 0) + 1
            if start_failures[rank] >= 3:  # it dies before its first episode: replacing it again will not help
                raise TrainingError(
                    f"worker {rank} failed to start 3 times (exit code {exitcode}); see the error above"
                )
            where = "before its first episode"
        else:
            start_failures[rank] = 0
            n = self.failures.record(lost)
            report.log({"perf/episode_failures": float(n)}, failed_episode=lost, exit_code=exitcode)
            if self.failures.exhausted(lost):
                raise TrainingError(
                    f"episode {lost} made its worker die {n} times (last exit code {exitcode}); the run stops (its "
                    f"progress so far is checkpointed): see the errors above, fix the cause and --resume"
                )
            where = f"in episode {lost} (it runs again)"
        report.replaced(f"worker {rank} died (exit code {exitcode}) {where}; replaced it")

    def _run_pool(self) -> None:
        report = self.report
        q = self.ctx.Queue()
        stop = self.ctx.Event()
        procs: dict[int, Any] = {}
        generation: dict[int, int] = {}
        start_failures: dict[int, int] = {}
        val = None
        try:  # from the first start on: a Ctrl-C while the workers start stops those already started
            for r in range(self.workers):
                procs[r], generation[r] = self._spawn_worker(r, 0, q, stop), 0
            if self.cfg.val_every:
                val = self._start_process(
                    validation_main,
                    (self.problem, self.model, self.counters, q, stop, os.getpid(), report.done),
                    "colman-validation",
                )
            while True:
                try:
                    kind, payload = q.get(timeout=0.25)
                except queue_mod.Empty:
                    kind, payload = None, None
                if kind == "episode":
                    report.episode(EpisodeLog(**payload))
                elif kind == "val":
                    report.val(payload)
                elif kind == "error":
                    report.alert(f"worker {payload['worker']} failed:\n{payload['traceback']}")
                    report.log({"perf/worker_errors": 1.0}, error=payload["traceback"][-2000:])
                for rank, p in list(procs.items()):
                    if p.exitcode is None or p.exitcode == 0:
                        continue
                    self._on_worker_exit(rank, p.exitcode, start_failures)
                    generation[rank] += 1
                    procs[rank] = self._spawn_worker(rank, generation[rank], q, stop)
                if kind is None and all(p.exitcode == 0 for p in procs.values()):
                    break  # every worker found no episode left to claim, and the queue is drained
            if val is not None:  # let a validation round that is due finish
                deadline = time.time() + 600
                while val.is_alive() and time.time() < deadline:
                    try:
                        kind, payload = q.get(timeout=0.25)
                    except queue_mod.Empty:
                        continue
                    if kind == "val":
                        report.val(payload)
        finally:
            stop.set()
            report.stopping()
            stop_processes([*procs.values(), *([val] if val is not None else [])], drain=lambda: self._drain(q, 0.0))
            self._drain(q)
            q.close()

    def _drain(self, q: Any, wait: float = 0.05) -> None:
        """Take the reports still queued after the workers stopped (Ctrl-C / SIGTERM): their episodes are counted
        complete in the checkpoint, so they are logged too, not lost."""
        while True:
            try:
                kind, payload = q.get(timeout=wait) if wait > 0 else q.get_nowait()
            except queue_mod.Empty:
                return
            except Exception:  # a report torn by a terminated process: nothing more can be read
                return
            if kind == "episode":
                self.report.episode(EpisodeLog(**payload))
            elif kind == "val":
                self.report.val(payload)
