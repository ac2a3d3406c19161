"""The training loop of ``colman train``, written once; the update strategy is its plug-in.

Start reading ``rl/`` here. :class:`Trainer` owns what every run has, whatever updates the model: the resume
(the checkpoint's weights, optimiser, counters, ledger and RNG states; the rows a killed job logged after it are
rewound; a validation round the stop cut short is run first), the checkpoints (every ``checkpoint_every`` episodes, on SIGINT/SIGTERM, on a stopping error and at the
end, each only when something was learned since the last one), the train/*, loss/*, perf/* rows every
``log_every`` episodes (every episode in exactly one row), val/* rows, the progress bar, and the final result.

The strategy (:mod:`colman.rl.strategies`) decides where the model lives, how it is stepped and which process
plays which episode; the loop hands it a reporter (:class:`colman.rl.strategy.Reporter`) for each finished episode,
each validation round, the validation requests and its notes:

- ``hogwild`` (the default, the paper's A3C): W worker processes share the model and one Adam, batch-1 updates;
- ``batched`` (``--trainer batched``): N environments in lockstep in this process, one update per rollout;
- ``distributed`` (``--distributed``): ``batched`` on every torch.distributed rank, gradients summed over the
  ranks before the one optimiser step; rank 0 alone has the run (``run`` is None on the other ranks).
"""

from __future__ import annotations

import sys
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

from colman.config.settings import TrainSettings
from colman.errors import TrainingError
from colman.rl.checkpoint import load_checkpoint, restore_model, save_checkpoint, set_rng_states
from colman.rl.counters import EpisodeLog
from colman.rl.episode_loop import Validation, mean_metrics
from colman.rl.problems import Problem
from colman.rl.progress import TrainProgress
from colman.rl.strategies import make_strategy
from colman.rl.strategy import Restore
from colman.tracking.logger import read_metrics
from colman.tracking.run import Run


@dataclass
class TrainResult:
    episodes: int
    agent_steps: int
    updates: int
    seconds: float
    checkpoint: Path | None
    workers_replaced: int = 0
    val: list[dict[str, Any]] = field(default_factory=list)


class _Window:
    """Means over the episodes since the last log line."""

    def __init__(self) -> None:
        self.rows: list[EpisodeLog] = []
        self.t0 = time.perf_counter()

    def flush(self) -> dict[str, float]:
        out = {f"train/{k}": v for k, v in mean_metrics([r.metrics for r in self.rows]).items()}
        # train/success counts the warm start's episodes, which the expert partly played: the policy's own success
        # is that of the episodes without an expert step (none in the window: no mean, and the count says so)
        alone = [r.metrics["success"] for r in self.rows if r.expert_steps == 0 and "success" in r.metrics]
        out["train/policy_alone_episodes"] = float(len(alone))
        if alone:
            out["train/success_policy_alone"] = sum(alone) / len(alone)
        out.update({f"loss/{k}": v for k, v in mean_metrics([r.losses for r in self.rows]).items()})
        dt = max(time.perf_counter() - self.t0, 1e-9)
        out["perf/agent_steps_per_s"] = sum(r.agent_steps for r in self.rows) / dt
        out["perf/episodes_per_s"] = len(self.rows) / dt
        self.rows, self.t0 = [], time.perf_counter()
        return out

    def episodes(self) -> list[int]:
        """The episode indices in the window (logged with its row: each index of a run appears in one row)."""
        return sorted(r.episode for r in self.rows)


def build_seeded_model(settings: TrainSettings, problem: str = "furnlift") -> nn.Module:
    """The run's initial model, seeded by the run seed (a bad encoder setting fails here, before any run exists)."""
    torch.manual_seed(settings.run.seed)
    return Problem(problem, settings).build_model()


def last_checkpoint_of(run: Run | None) -> dict[str, Any] | None:
    """The checkpoint a resumed run continues from (its ``checkpoints/last.pt``), None for a new run or none yet."""
    if run is None or not run.resumed:
        return None
    last = run.path("checkpoints", "last.pt")
    return load_checkpoint(last) if last.is_file() else None


def resume_from(
    ck: dict[str, Any] | None, model: nn.Module, optimizer: torch.optim.Optimizer, run: Run | None
) -> Restore:
    """The resume of a run from its checkpoint ``ck`` (None: a new run), for the strategy to call where the
    checkpoint is loaded (distributed: on rank 0): the model, the optimiser and the RNG states become the
    checkpoint's, the rows a killed job logged after it are rewound; returns (the counters, ``ck``)."""

    def restore() -> tuple[dict[str, Any], dict[str, Any] | None]:
        start: dict[str, Any] = {"episodes": 0, "agent_steps": 0, "updates": 0}
        if ck is None or run is None:
            return start, None
        restore_model(model, ck)
        if ck.get("optimizer") is not None:
            optimizer.load_state_dict(ck["optimizer"])
        start = {k: int(ck["counters"].get(k, 0)) for k in start}
        for k in ("next_episode", "pending_episodes"):  # the ledger (checkpoints written before it: none)
            if k in ck["counters"]:
                start[k] = ck["counters"][k]
        set_rng_states(ck["rng"])
        run.rewind(start["episodes"])  # rows a killed job logged after this checkpoint are logged again now
        return start, ck

    return restore


class _Report:
    """The loop's :class:`~colman.rl.strategy.Reporter`: what its strategy may tell it."""

    def __init__(self, trainer: Trainer) -> None:
        self._t = trainer

    @property
    def done(self) -> int:
        return self._t.done

    @staticmethod
    def note(message: str) -> None:
        print(message, file=sys.stderr)

    def alert(self, message: str) -> None:
        self._t.progress.note(message)

    def log(self, metrics: dict[str, float], **fields: Any) -> None:
        if self._t.run is not None:
            self._t.run.log(self._t.done, metrics, **fields)

    def episode(self, log: EpisodeLog) -> None:
        self._t.on_episode(log)

    def val(self, report: dict[str, Any]) -> None:
        self._t.on_val(report)

    def validate(self, at: int | None = None) -> None:
        self._t.validate_inline(at)

    def replaced(self, message: str) -> None:
        t = self._t
        t.replaced += 1
        t.progress.note(message)
        self.log({"perf/workers_replaced": float(t.replaced)}, event=message)

    def stopping(self) -> None:
        self._t.stopping = True


class Trainer:
    """One training run inside an open :class:`~colman.tracking.run.Run` (None: a distributed rank other than 0)."""

    def __init__(
        self,
        settings: TrainSettings,
        run: Run | None,
        *,
        problem: str = "furnlift",
        progress: bool = True,
        model: nn.Module | None = None,
        checkpoint: dict[str, Any] | None = None,
        group: Any = None,
        on_update: Any = None,
        record: bool = False,
    ) -> None:
        """``model``: the run's model from :func:`build_seeded_model` (built before the run directory was made);
        ``checkpoint``: the resumed run's last checkpoint, read once by the run's preparation (None: a new run);
        ``group``: the torch.distributed group of a ``--distributed`` run; ``on_update(update, model, batch)``
        and ``record`` (keep each rollout's batch): test hooks of the distributed strategy."""
        self.settings, self.run = settings, run
        self.cfg: Any = settings.train
        self.problem = Problem(problem, settings)
        model = model if model is not None else build_seeded_model(settings, problem)
        self.done, self.replaced, self.stopping = 0, 0, False
        self.strategy = make_strategy(settings, self.problem, _Report(self), group=group, on_update=on_update,
                                      record=record)  # fmt: skip
        self.model, self.optimizer = self.strategy.setup(model)
        self.last_checkpoint: Path | None = self.last_path if checkpoint is not None and run is not None else None
        # distributed: rank 0's state on every rank
        self.start = start = self.strategy.start(resume_from(checkpoint, self.model, self.optimizer, run))
        self.counters = self.strategy.make_counters(start)
        self.n_workers = self.strategy.workers
        self.done = int(start["episodes"])
        self.window = _Window()
        self.recent: deque[float] = deque(maxlen=100)
        self.recent_alone: deque[float] = deque(maxlen=100)  # the last 100 episodes without an expert step
        self.next_ckpt = (self.done // self.cfg.checkpoint_every + 1) * self.cfg.checkpoint_every
        self.progress = TrainProgress(self.cfg.episodes, self.done, enabled=progress and run is not None)
        self.val_rounds: list[dict[str, Any]] = []
        self._val: Validation | None = None
        # what the run holds already: a checkpoint of the same counters would hold nothing new
        self._last_snap: dict[str, int] = {k: int(start[k]) for k in ("episodes", "agent_steps", "updates")}

    @property
    def last_path(self) -> Path:
        assert self.run is not None
        return self.run.path("checkpoints", "last.pt")

    # ---- reports -----------------------------------------------------------------------------------------------
    def on_episode(self, log: EpisodeLog) -> None:
        """One training episode finished and is counted complete: log it, draw it, checkpoint at the boundary."""
        self.done += 1
        if self.run is None:
            return
        self.window.rows.append(log)
        self.recent.append(float(log.metrics.get("success", 0.0)))
        if log.expert_steps == 0:
            self.recent_alone.append(self.recent[-1])
        if self.done % self.cfg.log_every == 0:
            self._log_window()
        alone = sum(self.recent_alone) / len(self.recent_alone) if self.recent_alone else None
        self.progress.update(self.done, self.counters.agent_steps, sum(self.recent) / len(self.recent), alone)
        if self.done >= self.next_ckpt and not self.stopping:  # (stopping: the final checkpoint holds it all)
            self.checkpoint()
            self.next_ckpt = (self.done // self.cfg.checkpoint_every + 1) * self.cfg.checkpoint_every

    def _log_window(self) -> None:
        """Log the means over the episodes since the last train/* row (none: nothing to log).

        Called every ``log_every`` episodes, and when the run ends or is interrupted between two of those, so
        that every training episode is in exactly one row (a resumed run starts a new window after the
        checkpoint's episode count, which is the step of that last row).
        """
        n = len(self.window.rows)
        if n == 0 or self.run is None:
            return
        indices = self.window.episodes()
        metrics = self.window.flush()
        metrics["perf/workers"] = float(self.n_workers)
        metrics["perf/agent_steps_total"] = float(self.counters.agent_steps)
        metrics.update(self.strategy.perf())
        # window: how many episodes the means are over; episodes: their indices (jsonl only)
        self.run.log(self.done, metrics, window=n, episodes=indices)

    def on_val(self, report: dict[str, Any]) -> None:
        assert self.run is not None
        metrics = {f"val/{k}": v for k, v in report["metrics"].items()}
        self.run.log(report["episode"], metrics, val_episodes=report.get("n", 0))
        self.val_rounds.append(report)

    def validate_inline(self, at: int | None = None) -> None:
        """Score the model on the val episodes in this process when ``done`` is a multiple of ``val_every`` (or now,
        as the round of episode ``at``).

        On the CPU at batch 1 (the evaluator's adapter), whatever device trains; rank 0 alone in a group."""
        every = self.cfg.val_every
        if at is None:
            if self.run is None or not every or self.done % every != 0:
                return
            at = self.done
        if self._val is None:
            self._val = Validation(self.problem, getattr(self.model, "input_size", None))
        self.on_val(self._val.round(self.model, at))

    def lost_round(self) -> int | None:
        """The validation round a stopped job lost, which the resumed run plays first: the last multiple of
        ``val_every`` at or below the episodes it resumes at, when the log has no val/* row there (the job was
        stopped during that round, or between its checkpoint and it). Scored on the checkpoint's model, the one
        that round would have scored (the hogwild validation process takes the live model a little after it)."""
        every, run = self.cfg.val_every, self.run
        if run is None or not run.resumed or not every or self.done < every:
            return None
        due = self.done // every * every
        logged = {int(r.get("step", -1)) for r in read_metrics(run.dir) if "val_episodes" in r}
        return None if due in logged else due

    def checkpoint(self) -> Path | None:
        """Write ep<N>.pt and last.pt (atomically) with the current model, optimiser, counters, ledger and RNG states.

        Nothing is written when the run's last checkpoint (or, before any, its start) already holds these counters:
        no episode ended and no update happened since (the periodic checkpoint of the final episode is the
        end-of-run one; a Ctrl-C during start-up has nothing to save). Returns the run's last checkpoint.
        """
        if self.run is None:
            return None
        state, extra = self.strategy.checkpoint_state()
        snap = {k: state[k] for k in ("episodes", "agent_steps", "updates")}
        if snap == self._last_snap:
            return self.last_checkpoint
        ep = self.run.path("checkpoints", f"ep{snap['episodes']:07d}.pt")
        save_checkpoint(
            [ep, self.last_path], model=self.model, optimizer=self.optimizer, counters=state,
            configs=self.settings, problem=self.problem.name, extra=extra,
        )  # fmt: skip
        self.run.log(snap["episodes"], {"perf/checkpoint": 1.0}, checkpoint=str(ep.name))
        self.last_checkpoint, self._last_snap = ep, snap
        return ep

    # ---- entry -------------------------------------------------------------------------------------------------
    def train(self) -> TrainResult:
        t0, steps0 = time.perf_counter(), self.counters.agent_steps
        if self.run is not None:
            event = "start" if not self.run.resumed else "resume"
            self.run.log(self.done, {"perf/workers": float(self.n_workers), **self.strategy.perf()}, event=event)
        try:
            try:
                with self.progress:
                    lost = self.lost_round()
                    if lost is not None:
                        self.progress.note(f"validation round at episode {lost} was cut short by the stop: run first")
                        self.validate_inline(lost)
                    if self.done < self.cfg.episodes:
                        self.strategy.run()
            finally:
                self.stopping = True
                if self._val is not None:
                    self._val.close()
        except (KeyboardInterrupt, TrainingError):  # SIGINT, SIGTERM through open_run: keep what was learned
            self._log_window()
            ckpt = self.checkpoint()
            self.strategy.finish(ckpt, interrupted=True)
            raise
        except Exception:
            if self.strategy.checkpoint_on_error and self.run is not None:  # the group's last applied update
                try:
                    self.checkpoint()
                    self.progress.note(
                        f"training failed at episode {self.done} (on this rank or another: see every rank's log); "
                        f"checkpoint written, continue with --resume {self.run.name}"
                    )
                except Exception:  # pragma: no cover - do not hide the first error
                    pass
            raise
        self._log_window()
        seconds = time.perf_counter() - t0
        if self.run is not None and self.strategy.name == "distributed":
            steps = self.counters.agent_steps - steps0
            self.run.log(self.done, {"perf/run_seconds": seconds, "perf/run_agent_steps_per_s": steps / seconds})
        ckpt = self.checkpoint()
        self.strategy.finish(ckpt, interrupted=False)
        snap = self.counters.snapshot()
        return TrainResult(
            episodes=snap["episodes"],
            agent_steps=snap["agent_steps"],
            updates=snap["updates"],
            seconds=time.perf_counter() - t0,
            checkpoint=ckpt,
            workers_replaced=self.replaced,
            val=self.val_rounds,
        )


def train(settings: TrainSettings, run: Run, *, problem: str = "furnlift", progress: bool = True) -> TrainResult:
    """Train (or resume, when ``run.resumed``: from its last checkpoint) and return the final counters and
    checkpoint."""
    return Trainer(settings, run, problem=problem, progress=progress, checkpoint=last_checkpoint_of(run)).train()
