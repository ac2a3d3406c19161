"""The batched learner (``--trainer batched``): N environments in lockstep, one forward per joint step, one update
per rollout.

One :meth:`BatchedLearner.rollout` reads top to bottom:

1. detach the recurrent state (truncated BPTT between rollouts); every environment without an episode claims one
   (seeded by its index); the applier's ``pull`` (hogwild: the shared weights into the worker's copy);
2. T joint steps (``--rollout``): one forward for all N environments, one sample per environment, the DAgger coin
   flip per environment with its episode's expert probability, each environment steps; an environment whose
   episode ends starts the next one at once (its state row zeroed) and goes on in the same rollout;
3. the loss (:mod:`colman.rl.strategies.batched.loss`): each environment's rollout cut at episode ends into
   segments, each segment's loss the paper's A3C + DAgger rollout loss, the batch's loss their sum;
4. one backward, the inf-norm clip of the summed gradient (``--grad-clip``), one optimiser step by the learner's
   applier (:mod:`colman.rl.strategies.batched.appliers`: its own Adam, the hogwild push into the shared Adam, or
   the ranks' all-reduce first); or, with ``--algo ppo`` (colman's option), ``--ppo-epochs`` passes of
   ``--ppo-minibatches`` clipped steps over the rollout (:mod:`colman.rl.strategies.batched.ppo`).

An *episodic* learner (the hogwild worker: one environment) runs the paper's A3C rollout: it ends with its
episode (the next one starts with the next rollout), and its sampling stream is its episode's (seeded by the
episode's index, as the coin flips are), not the rollout's.

Episode accounting, checkpoints, ``--resume``, validation and metrics are the training loop's
(:class:`colman.rl.loop.Trainer`); this class only turns episodes into updates.
"""

from __future__ import annotations

import random
import signal
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field
from typing import Any

import torch

from colman.config import A3CConfig, DaggerConfig
from colman.rl.counters import EpisodeLog, episode_seed
from colman.rl.maths.dagger import expert_probability, imitation_active, take_expert
from colman.rl.maths.gradients import clip_grad_inf_norm_
from colman.rl.strategies.batched.appliers import Applier
from colman.rl.strategies.batched.loss import Batch, Records, batch_loss
from colman.rl.strategies.batched.policy import BatchedPolicy, FrameBuffer
from colman.rl.strategies.batched.ppo import Replay, ppo_update, steps_per_rollout
from colman.rl.strategies.batched.samplers import LocalEnvs, SamplerDied

#: An episode that ended in a rollout, not yet counted: (ledger slot, episode, info, agent-steps, expert steps).
Ended = tuple[int, int, dict[str, float], int, int]


@contextmanager
def signals_held() -> Iterator[None]:
    """Hold SIGINT and SIGTERM for the block, then deliver the first that came (to the handlers as they were).

    A Python-level hold, not a signal mask: another thread of the process (TensorBoard's writer) may take a
    process-directed signal and trip the main thread's handler anyway."""
    got: list[int] = []
    held = (signal.SIGINT, signal.SIGTERM)
    old = {s: signal.signal(s, lambda signum, _frame: got.append(signum)) for s in held}
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
        if got:
            signal.raise_signal(got[0])


def ledger_slots(envs: int, rollout: int) -> int:
    """Counter slots the batched learner needs: each environment can hold T ended episodes and one running."""
    return envs * (rollout + 1)


@dataclass
class _Slot:
    """One environment's current episode."""

    episode: int | None = None
    ledger_slot: int = -1  # the counters' slot holding this episode until it is counted complete
    steps: int = 0
    expert_steps: int = 0
    rng: random.Random = field(default_factory=random.Random)


class BatchedLearner:
    """N environments and one model; :meth:`rollout` runs T joint steps and one update."""

    def __init__(
        self,
        envs: list[Any] | Any,
        policy: BatchedPolicy,
        optimizer: torch.optim.Optimizer,
        counters: Any,
        train: A3CConfig,
        dagger: DaggerConfig,
        *,
        run_seed: int,
        total_episodes: int,
        record: bool = False,
        applier: Applier | None = None,
        stream: int = 0,
        episodic: bool = False,
        slots: Sequence[int] | None = None,
    ) -> None:
        """``applier``: what the gradient of each rollout does (:mod:`~colman.rl.strategies.batched.appliers`; by
        default the learner's ``optimizer`` steps ``policy``'s model); ``stream`` (the rank) gives each rank its own
        sampling stream; ``episodic``: the hogwild worker's rollouts (see above); ``slots``: the counters' slots the
        episodes are claimed in (default: ``ledger_slots`` of them from 0; the hogwild worker: its rank)."""
        self.applier, self.stream, self.episodic = applier if applier is not None else Applier(), stream, episodic
        # the environments: a list (stepped in this process) or an environment bank (rl/strategies/batched/samplers.py)
        self.bank = (
            envs
            if hasattr(envs, "step") and hasattr(envs, "expert")
            else LocalEnvs(list(envs), pin=policy.device.type == "cuda")
        )
        self.policy, self.optimizer, self.counters = policy, optimizer, counters
        # an episode holds a ledger slot from its claim until it is counted complete after the update, and an
        # environment can end up to T episodes in one rollout: N * (T + 1) slots (see ledger_slots)
        self.n = self.bank.n
        if episodic and self.n != 1:
            raise ValueError("an episodic learner (the hogwild worker) has one environment")
        self.free = list(slots if slots is not None else range(ledger_slots(self.n, train.rollout)))[::-1]
        self.cfg, self.dagger, self.run_seed, self.total = train, dagger, run_seed, total_episodes
        self.n_agents = self.bank.n_agents
        self.slots = [_Slot() for _ in range(self.n)]
        self.frames = FrameBuffer(self.bank, policy.device)
        self.goals = self.bank.goals  # each environment's target class (goal-conditioned models)
        self._fresh: set[int] = set()  # environments whose episode started over: their state row is zeroed
        self._roll: Records | None = None  # the rollout in progress (what a re-run episode's steps are struck from)
        self.state = policy.initial_state(self.n)
        self.gen = torch.Generator()
        self.params = [p for p in policy.model.parameters() if p.requires_grad]
        self.record = record
        self.last: Batch | None = None
        self._loss_sums: dict[int, dict[str, float]] = {}
        self._loss_n: dict[int, dict[str, int]] = {}
        self._ended: list[Ended] = []
        self.reruns = 0  # episodes started over after their sampler died
        self.ppo = train.algo == "ppo"
        # the collection's forwards keep their graph unless every PPO step replays its share of the rollout
        self.graph = not self.ppo or min(train.ppo_minibatches, self.n) == 1
        self.last_replay: Replay | None = None  # (record=True, --algo ppo) what the passes replayed

    # ---- episodes ------------------------------------------------------------------------------------------------
    def _start(self, i: int) -> bool:
        ledger = self.free.pop()
        e = self.counters.claim(self.total, ledger)
        slot = self.slots[i]
        if e is None:
            self.free.append(ledger)
            slot.episode = None
            return False
        slot.ledger_slot = ledger
        seed = episode_seed(self.run_seed, e)
        slot.rng.seed(seed)
        if self.episodic:  # the episode's sampling stream (the hogwild worker's)
            self.gen.manual_seed(seed)
        slot.episode, slot.steps, slot.expert_steps = e, 0, 0
        self._loss_sums[e], self._loss_n[e] = {}, {}
        self._reset_env(i)
        return True

    def _wants_expert(self, e: int) -> bool:
        return expert_probability(e, self.dagger) > 0.0 or imitation_active(e, self.dagger)

    def _reset_env(self, i: int) -> None:
        slot = self.slots[i]
        assert slot.episode is not None
        try:
            self.bank.reset(i, episode_seed(self.run_seed, slot.episode), self._wants_expert(slot.episode))
        except SamplerDied as died:
            self._rerun(died.envs)

    def _rerun(self, envs: list[int]) -> None:
        """The environments' sampler died: each unfinished episode runs again from its start (same index, seed and
        coin flips; its steps in this rollout are struck from the loss; updates already applied stay, as when a
        hogwild worker dies)."""
        r = self._roll
        for i in envs:
            slot = self.slots[i]
            if slot.episode is None:
                continue
            if r is not None and r.seg_of[i] >= 0:
                gone = r.segment[:, i] == r.seg_of[i]
                r.segment[gone, i] = -1
                r.took[gone, i] = False
                r.has_expert[gone, i] = False
                r.dones[gone, i] = False
                r.seg_of[i] = -1
            slot.rng.seed(episode_seed(self.run_seed, slot.episode))
            slot.steps, slot.expert_steps = 0, 0
            self._loss_sums[slot.episode], self._loss_n[slot.episode] = {}, {}
            self._fresh.add(i)
            self.reruns += 1
        for i in envs:
            if self.slots[i].episode is not None:
                self._reset_env(i)

    def _end(self, i: int, info: dict[str, float]) -> None:
        slot = self.slots[i]
        assert slot.episode is not None
        agent_steps = slot.steps * self.n_agents
        # counted complete once the update holding its last steps is applied (in _log): a checkpoint written on
        # Ctrl-C in the middle of a rollout then counts exactly the episodes that were logged
        self._ended.append((slot.ledger_slot, slot.episode, dict(info), agent_steps, slot.expert_steps))
        slot.episode = None

    def _log(self, ledger: int, e: int, info: dict[str, float], agent_steps: int, expert_steps: int) -> EpisodeLog:
        self.counters.complete(agent_steps, ledger)
        self.free.append(ledger)
        sums, n = self._loss_sums.pop(e), self._loss_n.pop(e)
        log = EpisodeLog(
            episode=e, metrics=info, agent_steps=agent_steps, expert_steps=expert_steps,
            losses={k: v / n[k] for k, v in sums.items()}, worker=ledger,
        )  # fmt: skip
        steps = agent_steps // self.n_agents
        log.metrics["expert_prob"] = expert_probability(e, self.dagger)
        log.metrics["expert_step_share"] = expert_steps / max(steps, 1)
        return log

    def complete(self, ended: Ended, on_episode: Callable[[EpisodeLog], None]) -> None:
        """Count an ended episode complete and hand its log to ``on_episode``, with Ctrl-C and SIGTERM held until
        both are done: a checkpoint written on the interrupt then counts exactly the logged episodes."""
        with signals_held():
            on_episode(self._log(*ended))

    # ---- one rollout ---------------------------------------------------------------------------------------------
    def rollout(self, count: bool = True) -> tuple[bool, list[Any]]:
        """T joint steps of every environment with an episode, and one update.

        Returns (work left, the episodes that ended in this rollout): their logs, counted complete after the update;
        with ``count=False`` the ended episodes uncounted, for :meth:`complete` (what the trainer does).
        """
        for i, slot in enumerate(self.slots):
            if slot.episode is None:
                self._start(i)
        if all(s.episode is None for s in self.slots):
            return False, []
        self.applier.pull()
        if not self.episodic:  # each rollout's sampling stream, by its index (A3C: the update count; PPO: several)
            index = self.counters.updates // steps_per_rollout(self.cfg, self.n)
            self.gen.manual_seed(episode_seed(self.run_seed, 1_000_000_007 + index) + (self.stream << 32))
        self.policy.model.train()
        n, a, t_max = self.n, self.n_agents, self.cfg.rollout
        state = self._zero_fresh(self.policy.detach_state(self.state))
        start_state = state
        outs, frames_seen = [], []
        r = self._roll = Records(t_max, n, a)
        replay = Replay([], [], r.zeroed) if self.ppo else None
        for t in range(t_max):
            x = self.frames.tensor()
            if self.record:
                frames_seen.append(self.frames.view.copy())  # type: ignore[union-attr]
            if replay is not None:  # the passes replay these forwards with their own graph
                replay.frames.append(x)
                replay.goals.append(None if self.goals is None else list(self.goals))
            with nullcontext() if self.graph else torch.no_grad():
                out, state = self.policy.forward(x, state, self.goals)
            act, comp = self.policy.sample(out, self.gen)
            outs.append(out)
            try:
                self.bank.sync()  # the samplers' expert actions for this step
            except SamplerDied as died:
                self._rerun(died.envs)
            todo: dict[int, list[int]] = {}
            for i, slot in enumerate(self.slots):
                e = slot.episode
                if e is None or i in self._fresh:  # started over after this forward: it steps from the next one
                    continue
                if r.seg_of[i] < 0:
                    r.seg_of[i] = len(r.seg_episode)
                    r.seg_episode.append(e)
                r.segment[t, i] = r.seg_of[i]
                p = expert_probability(e, self.dagger)
                imitation = imitation_active(e, self.dagger)
                expert = self.bank.expert(i) if p > 0.0 or imitation else None
                if expert is not None and take_expert(p, slot.rng):
                    act[i] = torch.as_tensor(list(expert))
                    r.took[t, i] = True
                    slot.expert_steps += 1
                if imitation and expert is not None:
                    r.experts[t, i] = torch.as_tensor(list(expert))
                    r.has_expert[t, i] = True
                todo[i] = [int(v) for v in act[i]]
                slot.steps += 1
            want = {i: self._wants_expert(e) for i in todo if (e := self.slots[i].episode) is not None}
            try:
                results = self.bank.step(todo, want)
            except SamplerDied as died:
                results = died.steps
                self._rerun(died.envs)
            for i in sorted(results):
                reward, done, info = results[i]
                r.raw_rewards[t, i] = reward
                if done:
                    r.dones[t, i] = True
                    self._end(i, info)
                    r.seg_of[i] = -1
                    if not self.episodic:  # (episodic: the next episode starts with the next rollout)
                        self._start(i)
            r.actions[t], r.components[t] = act, comp
            if bool(r.dones[t].any()):
                state = self.policy.reset_state(state, r.dones[t])
            r.zeroed[t] = r.dones[t]
            state = self._zero_fresh(state, r.zeroed[t])
            if self.episodic and bool(r.dones[t].any()):
                r.trim(t + 1)
                break
        self.state, self._roll = state, None
        steps = len(outs)
        with torch.no_grad():
            if all(s.episode is None for s in self.slots):  # no episode goes on: nothing bootstraps
                bootstrap = torch.zeros_like(self.policy.values(outs[-1]), device="cpu").float()
            else:
                nxt, _ = self.policy.forward(self.frames.tensor(), state, self.goals)
                bootstrap = self.policy.values(nxt).float().cpu()
        rewards = torch.stack([self.policy.agent_rewards(r.raw_rewards[t]) for t in range(steps)])
        batch = Batch(
            frames_seen, start_state, r.actions, r.components, rewards, r.dones, r.experts, r.has_expert, r.took,
            r.segment, r.seg_episode, bootstrap,
        )  # fmt: skip
        if replay is not None:
            ppo_update(self, outs, batch, replay)
        else:
            self._update(outs, batch)
        if self.record:
            self.last, self.last_replay = batch, replay
        ended, self._ended = self._ended, []
        return True, [self._log(*e) for e in ended] if count else ended

    def _zero_fresh(
        self, state: tuple[torch.Tensor, ...], into: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, ...]:
        """Zero the state rows of the environments whose episode started over (see :meth:`_rerun`); ``into`` (a
        [N] bool row) gets them marked."""
        if not self._fresh:
            return state
        mask = torch.zeros(self.n, dtype=torch.bool)
        mask[sorted(self._fresh)] = True
        if into is not None:
            into |= mask
        self._fresh.clear()
        return self.policy.reset_state(state, mask)

    # ---- loss and update -----------------------------------------------------------------------------------------
    def loss(self, outs: list[Any], b: Batch) -> tuple[torch.Tensor | None, dict[int, dict[str, float]]]:
        """The batch's loss (the sum of its segments' hogwild rollout losses) and each segment's logged parts."""
        return batch_loss(self.policy, outs, b, self.cfg, self.dagger, leave_out_a3c=self.episodic)

    def _update(self, outs: list[Any], b: Batch) -> None:
        total, seg_parts = self.loss(outs, b)
        self.log_parts(b, seg_parts)
        self.apply(total, b)

    def log_parts(self, b: Batch, seg_parts: dict[int, dict[str, float]]) -> None:
        """Add each segment's logged loss parts to its episode's sums."""
        for s, row in seg_parts.items():
            e = b.episodes[s]
            sums, n = self._loss_sums.setdefault(e, {}), self._loss_n.setdefault(e, {})
            for k, v in row.items():
                sums[k] = sums.get(k, 0.0) + v
                n[k] = n.get(k, 0) + 1

    def apply(self, total: torch.Tensor | None, b: Batch) -> None:
        """One optimiser step on ``total``: backward, the applier's reduce (distributed: the ranks' sum), the clip,
        the applier's step."""
        has_gradient = total is not None and total.requires_grad
        if has_gradient or self.applier.collective:
            self.policy.model.zero_grad(set_to_none=True)
        if has_gradient:
            assert total is not None
            b.loss = float(total.detach())
            total.backward()
        has_gradient = self.applier.reduce(self.params, has_gradient)  # every rank, with a gradient or not
        if not has_gradient:
            return
        if self.cfg.grad_clip > 0:
            clip_grad_inf_norm_(self.params, self.cfg.grad_clip)
        self.applier.step(self.optimizer)
        self.counters.add_update()

    def close(self) -> None:
        self.bank.close()
