"""One A3C worker: its own environment and local model copy; rollout -> losses -> push gradients -> shared step.

The same :class:`Worker` runs in a worker process (hogwild pool) and in the main process (serial mode).
One rollout reads top to bottom:

1. pull the shared weights into the local model; detach the recurrent state (truncated BPTT);
2. run up to ``rollout`` joint steps (or to the end of the episode): policy sample, DAgger coin flip, env step;
3. losses: imitation on every step that has an expert pair, A3C only if no expert action was taken;
4. backward, clip the gradient's inf-norm, point the shared grads at the local ones, step the shared Adam.
"""

from __future__ import annotations

import random
from typing import Any

import torch
from torch import nn

from colman.config import A3CConfig, DaggerConfig
from colman.rl.adapters import PolicyAdapter, TrainEnv, copy_weights, rollout_terms
from colman.rl.counters import Counters, EpisodeLog, episode_seed
from colman.rl.maths.dagger import combine, expert_probability, imitation_active, take_expert
from colman.rl.maths.gradients import clip_grad_inf_norm_
from colman.rl.maths.losses import a3c_loss, imitation_loss
from colman.rl.strategies.hogwild.shared_optim import push_gradients


class Worker:
    """A3C + DAgger worker over a :class:`TrainEnv` and a :class:`PolicyAdapter`."""

    def __init__(
        self,
        rank: int,
        env: TrainEnv,
        local: PolicyAdapter,
        shared_model: nn.Module,
        optimizer: torch.optim.Optimizer,
        counters: Counters,
        train: A3CConfig,
        dagger: DaggerConfig,
        *,
        run_seed: int,
        total_episodes: int,
    ) -> None:
        self.rank, self.env, self.local, self.shared = rank, env, local, shared_model
        self.optimizer, self.counters, self.cfg, self.dagger = optimizer, counters, train, dagger
        self.run_seed, self.total = run_seed, total_episodes
        self.episode: int | None = None
        self._frames: Any = None
        self._state: Any = None
        self._steps = 0
        self._expert_steps = 0
        self._loss_sums: dict[str, float] = {}
        self._loss_n: dict[str, int] = {}  # per loss: the rollouts it was applied to
        self.gen = torch.Generator()
        self.rng = random.Random()
        self.on_start: Any = None  # called with the episode index once it is claimed (test hooks)
        copy_weights(self.local.model, self.shared, trainable_only=False)  # frozen parts once, here

    # ---- episode boundaries -----------------------------------------------------------------------
    def _start_episode(self) -> bool:
        e = self.counters.claim(self.total, self.rank)
        if e is None:
            return False
        if self.on_start is not None:
            self.on_start(e)
        seed = episode_seed(self.run_seed, e)
        self.gen.manual_seed(seed)
        self.rng.seed(seed)
        self._frames = self.env.reset(seed)
        self._state = self.local.initial_state()
        self.episode, self._steps, self._expert_steps = e, 0, 0
        self._loss_sums, self._loss_n = {}, {}
        return True

    def _end_episode(self, info: dict[str, float]) -> EpisodeLog:
        assert self.episode is not None
        # each loss's mean over the rollouts it was applied to (A3C skips rollouts with expert steps: dividing by
        # every rollout would shrink loss/policy by the warm start's expert share)
        losses = {k: v / self._loss_n[k] for k, v in self._loss_sums.items()}
        log = EpisodeLog(
            episode=self.episode,
            metrics=dict(info),
            agent_steps=self._steps * self.env.n_agents,
            expert_steps=self._expert_steps,
            losses=losses,
            worker=self.rank,
        )
        log.metrics["expert_prob"] = expert_probability(self.episode, self.dagger)
        log.metrics["expert_step_share"] = self._expert_steps / max(self._steps, 1)
        self.counters.complete(log.agent_steps, self.rank)
        self.episode = None
        return log

    # ---- one rollout ------------------------------------------------------------------------------
    def rollout(self) -> tuple[bool, EpisodeLog | None]:
        """Run one rollout and one update. Returns (more work left, the episode's log if one ended)."""
        if self.episode is None and not self._start_episode():
            return False, None
        assert self.episode is not None
        copy_weights(self.local.model, self.shared)
        self.local.model.train()
        state = self.local.detach_state(self._state)
        p_expert = expert_probability(self.episode, self.dagger)
        use_imitation = imitation_active(self.episode, self.dagger)

        outs, taken, components, rewards, experts, has_expert = [], [], [], [], [], []
        took_expert, done, info = False, False, {}
        need_expert = p_expert > 0.0 or use_imitation  # the expert plans only when its action is used
        frames = self._frames
        for _ in range(self.cfg.rollout):
            out, state = self.local.forward(frames, state)
            actions, component = self.local.sample(out, self.gen)
            expert = self.env.expert_actions() if need_expert else None
            if expert is not None and take_expert(p_expert, self.rng):
                actions, took_expert = list(expert), True
                self._expert_steps += 1
            outs.append(out)
            taken.append(list(actions))
            components.append(component)
            if use_imitation:
                experts.append(list(expert) if expert is not None else [0] * self.env.n_agents)
                has_expert.append(expert is not None)
            frames, reward, done, info = self.env.step(actions)
            rewards.append(self.local.agent_rewards(reward))
            self._steps += 1
            if done:
                break
        self._frames, self._state = frames, state
        # the per-step quantities of the losses, over the whole rollout at once (one set of small ops, not T)
        log_probs, entropies, values, joint = rollout_terms(self.local, outs, taken, components, use_imitation)

        # ---- losses ----
        def bootstrap() -> torch.Tensor:
            if done:
                return torch.zeros_like(values[-1]).detach()
            with torch.no_grad():
                nxt, _ = self.local.forward(frames, state)
                return self.local.values(nxt)

        loss = rollout_loss(
            log_probs, entropies, values, joint, rewards, experts, has_expert, took_expert, bootstrap,
            train=self.cfg, dagger=self.dagger,
        )  # fmt: skip

        # ---- update ----
        if loss.total is not None and loss.total.requires_grad:
            self.local.model.zero_grad(set_to_none=True)
            loss.total.backward()
            params = [p for p in self.local.model.parameters() if p.requires_grad]
            if self.cfg.grad_clip > 0:
                clip_grad_inf_norm_(params, self.cfg.grad_clip)
            push_gradients(self.local.model, self.shared)
            self.optimizer.step()
            self.counters.add_update()
        for k, v in loss.parts.items():
            self._loss_sums[k] = self._loss_sums.get(k, 0.0) + v
            self._loss_n[k] = self._loss_n.get(k, 0) + 1
        if done:
            return True, self._end_episode(info)
        return True, None

    def run_episode(self) -> EpisodeLog | None:
        """Rollouts until the current (or next) episode ends; None when no episode is left."""
        while True:
            more, log = self.rollout()
            if not more:
                return None
            if log is not None:
                return log


def rollout_loss(
    log_probs: torch.Tensor,
    entropies: torch.Tensor,
    values: torch.Tensor,
    joint: torch.Tensor | None,
    rewards: list[torch.Tensor],
    experts: list[list[int]],
    has_expert: list[bool],
    took_expert: bool,
    bootstrap: Any,
    *,
    train: A3CConfig,
    dagger: DaggerConfig,
) -> Any:
    """One rollout's loss, as the hogwild worker applies it: A3C (unless an expert step was taken) + imitation.

    ``log_probs, entropies, values [T, K]`` and ``joint [T, n, n]`` (None: no imitation) from
    :func:`~colman.rl.adapters.rollout_terms`; ``rewards``: T tensors [K]; ``experts``, ``has_expert``: the expert
    pair per step and whether there was one; ``bootstrap()``: V after the last step (0 if the episode ended),
    called only when the A3C term applies. The batched learner's loss is the sum of this over its segments
    (tested, tests/unit/test_rl_batched.py).
    """
    a3c_total, a3c_parts = None, None
    if not took_expert or dagger.a3c_on_expert_rollouts:
        parts = a3c_loss(
            log_probs,
            entropies,
            values,
            torch.stack(rewards),
            bootstrap(),
            gamma=train.gamma,
            gae_lambda=train.gae_lambda,
            entropy_coef=train.entropy_coef,
            value_coef=train.value_coef,
        )
        a3c_total = parts.total
        a3c_parts = {"policy": parts.policy, "value": parts.value, "entropy": parts.entropy}
    imitation = None
    if joint is not None and any(has_expert):
        imitation = imitation_loss(joint, torch.as_tensor(experts, dtype=torch.long), torch.as_tensor(has_expert))
    return combine(a3c_total, a3c_parts, imitation, took_expert, dagger)
