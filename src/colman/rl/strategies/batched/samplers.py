"""Where the batched learner's environments step: in the learner process, or in sampler processes.

Both are an *environment bank* of N environments with the same four calls, so
:class:`~colman.rl.strategies.batched.learner.BatchedLearner` reads the same either way:

- ``reset(i, seed, want_expert)``: start environment i's episode (its frames land in ``frames[i]``);
- ``sync()``: wait for what the environments still compute for the next step (the samplers' expert);
- ``expert(i)``: the expert's joint action in environment i's current state (None where not wanted);
- ``step({i: actions}, want_expert)``: step those environments, each with its joint action -> ``{i: (rewards,
  done, info)}``; the frames of every one whose episode goes on land in ``frames[i]``;
- ``close()``.

:class:`LocalEnvs` (``--samplers 0``) steps them one after the other in this process. :class:`SamplerPool`
(``--samplers K``) spreads them over K processes (environment i in sampler ``i % K``), which write the frames
straight into one shared-memory tensor ``[N, A, H, W, 3]`` that the learner's forward reads, and send back only the
rewards and the episode ends, then the expert's actions for the next step in a second message (computed while the
learner runs its forward on the new frames: the expert's planning overlaps the model). Each
environment sees the same calls in the same order as in :class:`LocalEnvs` (reset, then expert and step per
joint step), so on the same seeds the learner's numbers are the same with or without samplers.

A sampler that dies (killed, out of memory) is replaced at once by a fresh process over the same environments;
:class:`SamplerDied` tells the learner which environments lost their state, and the learner runs their unfinished
episodes again from the start (:meth:`BatchedLearner._rerun`). A sampler that dies :data:`MAX_DEATHS` times in a row
without answering once stops the run with :class:`~colman.errors.TrainingError`.

Why not a library: gymnasium's ``AsyncVectorEnv(shared_memory=True)`` runs one process per environment (not N in K),
autoresets inside the worker with its own seeds (the learner claims each next episode from the ledger), gets the
expert's actions only through a second ``call`` round trip per step, and cannot replace a dead worker (it raises and
the whole vector env is closed). SuperSuit's ``concat_vec_envs_v1`` packs N in K but shares the autoreset and the
missing replacement, over a PettingZoo interface the two-agent env with expert actions would need wrapping into.
"""

from __future__ import annotations

import os
import signal
import traceback
from collections.abc import Callable, Mapping, Sequence
from functools import partial
from typing import Any

import numpy as np
import torch
import torch.multiprocessing as mp

from colman.errors import TrainingError
from colman.processes import die_with_parent
from colman.rl.adapters import Observation, frames_of, goal_of
from colman.threads import available_cpus

#: Joint action per environment, and what a step returns per environment: (rewards, done, info).
Step = tuple[list[float], bool, dict[str, float]]
#: Consecutive deaths of one sampler (without an answer in between) that stop the run.
MAX_DEATHS = 3


class SamplerDied(Exception):
    """Samplers died and were replaced: environments ``envs`` start over (their episodes run again); ``steps``:
    what the other environments of the same joint step returned (kept)."""

    def __init__(self, died: dict[int, int | None], envs: list[int], steps: dict[int, Step] | None = None) -> None:
        super().__init__(", ".join(f"sampler {k} died (exit code {c})" for k, c in died.items()))
        self.died, self.envs, self.steps = died, envs, steps or {}


class LocalEnvs:
    """The N environments in this process, stepped one after the other."""

    def __init__(self, envs: list[Any], *, pin: bool = False) -> None:
        self.envs = envs
        self.n = len(envs)
        self.n_agents = envs[0].n_agents
        self.pinned = pin  # frames in pinned host memory (CUDA: copied to the device without a staging copy)
        self.frames: np.ndarray | None = None
        self.goals: list[str | None] = [None] * self.n

    def _put(self, i: int, obs: Observation) -> None:
        obs = frames_of(obs)
        if self.frames is None:
            host = torch.zeros((self.n, *obs.shape), dtype=torch.uint8)
            self._host = host.pin_memory() if self.pinned else host
            self.frames = self._host.numpy()
        self.frames[i] = obs

    def reset(self, i: int, seed: int, want_expert: bool) -> None:
        obs = self.envs[i].reset(seed)
        self.goals[i] = goal_of(obs)  # the env's observation carries the episode's target (GoalObservation)
        self._put(i, obs)

    def sync(self) -> None:
        pass

    def expert(self, i: int) -> list[int] | None:
        return self.envs[i].expert_actions()

    def step(self, actions: Mapping[int, Sequence[int]], want_expert: Mapping[int, bool]) -> dict[int, Step]:
        out = {}
        for i, act in actions.items():
            obs, reward, done, info = self.envs[i].step(list(act))
            if not done:
                self._put(i, obs)
            out[i] = (list(reward), bool(done), info)
        return out

    def close(self) -> None:
        for env in self.envs:
            env.close()


def sampler_main(
    k: int, make_env: Callable[[int], Any], ranks: list[int], frames: torch.Tensor, conn: Any, parent: int
) -> None:
    """A sampler process: environments ``ranks`` (their indices in the learner), frames written into ``frames``."""
    die_with_parent(parent)
    torch.set_num_threads(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the learner coordinates the stop
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    view = frames.numpy()
    envs: dict[int, Any] = {}
    try:
        envs = {i: make_env(i) for i in ranks}
        conn.send(("ready", None))
        while True:
            msg = conn.recv()
            if msg[0] == "close":
                break
            if msg[0] == "reset":
                _, i, seed, want = msg
                obs = envs[i].reset(seed)
                view[i] = frames_of(obs)
                conn.send(("ok", (goal_of(obs), envs[i].expert_actions() if want else None)))
            else:  # ("step", [(i, actions, want_expert), ...])
                out, later = [], []
                for i, act, want in msg[1]:
                    obs, reward, done, info = envs[i].step(list(act))
                    if not done:
                        view[i] = frames_of(obs)
                        if want:
                            later.append(i)
                    out.append((i, list(reward), bool(done), info))
                conn.send(("ok", out))
                # the expert plans while the learner runs its forward on these frames: sent as a second answer
                conn.send(("ok", {i: envs[i].expert_actions() for i in later}))
    except (EOFError, BrokenPipeError, KeyboardInterrupt):
        pass
    except Exception:  # an environment failed: the learner reports it and stops the run
        try:
            conn.send(("error", traceback.format_exc()))
        except (BrokenPipeError, OSError):
            pass
    finally:
        for env in envs.values():
            env.close()


class SamplerPool:
    """N environments in K sampler processes, frames in shared memory (see the module docstring)."""

    def __init__(
        self,
        make_env: Callable[[int], Any],
        n: int,
        k: int,
        frame_shape: tuple[int, ...],
        *,
        ctx: Any = None,
        note: Callable[[str], None] | None = None,
    ) -> None:
        self.make_env, self.n, self.k = make_env, n, min(k, n)
        self.ctx = ctx if ctx is not None else mp.get_context("spawn")
        self.shared = torch.zeros((n, *frame_shape), dtype=torch.uint8).share_memory_()
        self.frames = self.shared.numpy()
        self.pinned = False  # shared memory: CUDA stages it through a pinned copy
        self.n_agents = frame_shape[0]
        self.note = note
        self.goals: list[str | None] = [None] * n
        self.experts: list[list[int] | None] = [None] * n
        self.ranks = [list(range(j, n, self.k)) for j in range(self.k)]
        self.owner = [i % self.k for i in range(n)]
        self.procs: list[Any] = [None] * self.k
        self.conns: list[Any] = [None] * self.k
        self.deaths = [0] * self.k
        self.pending = [False] * self.k  # the sampler's experts for the next step are still to be read
        self.replaced = 0
        for j in range(self.k):
            self._spawn(j)
        for j in range(self.k):
            self._recv(j)  # "ready": every sampler built its environments

    # ---- processes -----------------------------------------------------------------------------------------------
    def _spawn(self, j: int) -> None:
        ours, theirs = self.ctx.Pipe()
        args = (j, self.make_env, self.ranks[j], self.shared, theirs, os.getpid())
        p = self.ctx.Process(target=sampler_main, args=args, name=f"colman-sampler-{j}", daemon=True)
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})  # see Trainer._start_process
        try:
            p.start()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
        theirs.close()  # only the child holds its end now: its death is an EOF here
        self.procs[j], self.conns[j] = p, ours

    @property
    def pids(self) -> list[int]:
        return [p.pid for p in self.procs]

    def _died(self, j: int) -> SamplerDied:
        p = self.procs[j]
        p.join(timeout=5)
        code = p.exitcode
        self.conns[j].close()
        self.deaths[j] += 1
        if self.deaths[j] >= MAX_DEATHS:
            raise TrainingError(
                f"sampler {j} died {self.deaths[j]} times in a row (last exit code {code}); the run stops (its "
                "progress so far is checkpointed): see the errors above, fix the cause and --resume"
            )
        self._spawn(j)
        self.pending[j] = False
        for i in self.ranks[j]:
            self.experts[i] = None
        self.replaced += 1
        if self.note is not None:
            self.note(f"sampler {j} died (exit code {code}); replaced it, its unfinished episodes run again")
        self._recv(j)  # the replacement is ready (or dies too: then this raises for it)
        return SamplerDied({j: code}, list(self.ranks[j]))

    def _recv(self, j: int) -> Any:
        try:
            tag, payload = self.conns[j].recv()
        except (EOFError, ConnectionResetError, OSError):
            raise self._died(j) from None
        if tag == "error":
            raise TrainingError(f"an environment of sampler {j} failed:\n{payload.rstrip()}")
        self.deaths[j] = 0
        return payload

    def _send(self, j: int, msg: Any) -> None:
        try:
            self.conns[j].send(msg)
        except (BrokenPipeError, ConnectionResetError, OSError):
            raise self._died(j) from None

    def _drain(self, j: int) -> None:
        if self.pending[j]:
            experts = self._recv(j)
            self.pending[j] = False
            for i, expert in experts.items():
                self.experts[i] = expert

    # ---- the bank ------------------------------------------------------------------------------------------------
    def sync(self) -> None:
        """Read every sampler's experts for the next step (a sampler that died: :class:`SamplerDied`)."""
        dead = []
        for j in range(self.k):
            try:
                self._drain(j)
            except SamplerDied as e:
                dead.append(e)
        if dead:
            raise SamplerDied({k: c for e in dead for k, c in e.died.items()}, sorted(i for e in dead for i in e.envs))

    def reset(self, i: int, seed: int, want_expert: bool) -> None:
        j = self.owner[i]
        self._drain(j)
        self._send(j, ("reset", i, seed, want_expert))
        self.goals[i], self.experts[i] = self._recv(j)

    def expert(self, i: int) -> list[int] | None:
        return self.experts[i]

    def step(self, actions: Mapping[int, Sequence[int]], want_expert: Mapping[int, bool]) -> dict[int, Step]:
        """One joint step of the given environments, all samplers at once. A sampler that died is replaced and
        :class:`SamplerDied` raised after the others answered (their steps are kept: returned in ``.steps``)."""
        work: list[list[tuple[int, list[int], bool]]] = [[] for _ in range(self.k)]
        for i, act in actions.items():
            work[self.owner[i]].append((i, [int(a) for a in act], bool(want_expert.get(i, False))))
            self.experts[i] = None
        busy, dead = [], []
        for j in range(self.k):
            if work[j]:
                try:
                    self._drain(j)
                    self._send(j, ("step", work[j]))
                    busy.append(j)
                except SamplerDied as e:
                    dead.append(e)
        out: dict[int, Step] = {}
        for j in busy:
            try:
                rows = self._recv(j)
            except SamplerDied as e:
                dead.append(e)
                continue
            self.pending[j] = True
            for i, reward, done, info in rows:
                out[i] = (reward, done, info)
        if dead:
            died = {k: c for e in dead for k, c in e.died.items()}
            raise SamplerDied(died, sorted(i for e in dead for i in e.envs), out)
        return out

    def close(self) -> None:
        for j in range(self.k):
            try:
                self.conns[j].send(("close",))
            except (BrokenPipeError, OSError):
                pass
        for p in self.procs:
            p.join(timeout=10)
            if p.is_alive():
                p.kill()
                p.join()


def resolve_samplers(want: int, envs: int, cpus: int) -> int:
    """``--samplers``: -1 (auto) -> 0 below 8 usable CPUs (the learner's own core does the stepping faster than a
    process hop), else one sampler per CPU left after two for the learner, at most one per environment."""
    if want >= 0:
        return min(want, envs)
    return 0 if cpus < 8 else max(1, min(envs, cpus - 2))


def frame_shape(problem: Any, size: int | None) -> tuple[int, ...]:
    """``[A, H, W, 3]``: the frames one environment of ``problem`` renders at ``size`` (the model's input size)."""
    if problem.name == "toy":
        return (2, 8, 8, 3)
    sim = problem.settings.sim
    side = size if size is not None else sim.size
    return (sim.agents, side, side, 3)


def make_bank(
    problem: Any, n: int, samplers: int, size: int | None, ctx: Any = None, note: Callable[[str], None] | None = None
) -> LocalEnvs | SamplerPool | list[Any]:
    """The batched learner's N environments: a list (``--samplers`` resolving to 0) or a :class:`SamplerPool`."""
    k = resolve_samplers(samplers, n, available_cpus())
    if k == 0:
        return [problem.make_env("train", i, size=size) for i in range(n)]
    make = partial(_make_train_env, problem, size)
    return SamplerPool(make, n, k, frame_shape(problem, size), ctx=ctx, note=note)


def _make_train_env(problem: Any, size: int | None, rank: int) -> Any:
    return problem.make_env("train", rank, size=size)
