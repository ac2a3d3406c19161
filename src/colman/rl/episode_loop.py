"""The one episode loop: a policy (or any actor) plays fixed episodes without learning.

Validation during training (:class:`Validation`, in the training process or the hogwild validation process,
through :func:`run_episodes`) and ``colman eval`` (the evaluator runs every agent, the expert,
random and a checkpoint, through :func:`play_episode`) share it. A policy acts through :class:`PolicyActor`: it
samples from its joint policy with a generator seeded per episode (deterministic, so two runs of the same
checkpoint give the same numbers), or greedily, and adds the joint-policy diagnostics (invalid probability mass,
distance to rank one), SYNC's mixture weights (how far from uniform, how much they move over the steps) and, where
it is told the expert's joint action, how often it took it, as step means to each episode's metrics.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol

import torch

from colman.policies.distributions import dist_to_low_rank, invalid_prob_mass
from colman.rl.adapters import Observation, PolicyAdapter, TrainEnv, copy_weights


class EpisodeEnv(Protocol):
    """What the loop needs from an environment (a :class:`~colman.rl.adapters.TrainEnv` is one)."""

    def reset_eval(self, key: Any) -> Any:
        """Start fixed episode ``key``; returns the first observation."""
        ...

    def step(self, actions: Any) -> tuple[Any, Any, bool, dict[str, Any]]:
        """One joint step -> (observation, rewards, episode over, the episode's record when over else {})."""
        ...


class Actor(Protocol):
    """Who acts in the loop: told when an episode starts, maps each observation to a joint action."""

    def begin(self, key: Any, seed: int) -> None: ...

    def act(self, obs: Any) -> Any: ...

    def metrics(self) -> dict[str, Any]:
        """What the actor adds to the episode's record when it ends (a policy: its diagnostics)."""
        ...


def play_episode(env: EpisodeEnv, actor: Actor, key: Any, *, seed: int = 0) -> dict[str, Any]:
    """Play episode ``key`` to its end: the environment's record plus the actor's metrics."""
    obs = env.reset_eval(key)
    actor.begin(key, seed)
    while True:
        obs, _, done, info = env.step(actor.act(obs))
        if done:
            return {**info, **actor.metrics()}


class JointDiagnostics:
    """The joint-policy diagnostics over one episode: the means over its joint steps of the invalid probability
    mass (exactly one agent picks up) and of the L1 distance to the product of the marginals; with SYNC's mixture
    weights, the mean of their largest (1/K while the reply channel says nothing, towards 1 as it picks one
    component per step) and their spread over the episode's steps (the sd over steps of each component's weight,
    averaged over components); with the expert's joint actions, the share of steps whose joint action was the
    expert's and the share of agent-actions that were."""

    def __init__(self, pickup_index: int) -> None:
        self.pickup = pickup_index
        self.invalid = 0.0
        self.low_rank = 0.0
        self.steps = 0
        self.weights: list[list[float]] = []
        self.expert_steps = self.joint_agree = 0
        self.agent_agree = 0.0

    def add_mixture(self, log_alpha: torch.Tensor) -> None:
        """One step's mixture weights, log space, ``[1, K]`` or ``[K]``."""
        self.weights.append(log_alpha.detach().double().exp().reshape(-1).tolist())

    def add_expert(self, expert: Sequence[int], taken: Sequence[int]) -> None:
        """One step's expert joint action beside the joint action taken."""
        same = [int(e) == int(t) for e, t in zip(expert, taken, strict=True)]
        self.expert_steps += 1
        self.joint_agree += all(same)
        self.agent_agree += sum(same) / len(same)

    def add(self, joint_log_probs: torch.Tensor) -> None:
        """One step's joint policy, log space, ``[n, n]``."""
        p = joint_log_probs.detach().double().exp().cpu().numpy()
        self.invalid += invalid_prob_mass(p, self.pickup)
        self.low_rank += dist_to_low_rank(p)
        self.steps += 1

    def metrics(self) -> dict[str, float]:
        out: dict[str, float] = {}
        if self.steps:
            out |= {"invalid_prob_mass": self.invalid / self.steps, "dist_to_low_rank": self.low_rank / self.steps}
        if self.weights:
            w = torch.tensor(self.weights, dtype=torch.float64)  # [steps, K]
            spread = w.std(dim=0, unbiased=False).mean() if len(self.weights) > 1 else torch.zeros(())
            out |= {"mixture_max_weight": float(w.max(dim=1).values.mean()), "mixture_weight_sd": float(spread)}
        if self.expert_steps:
            out |= {"expert_joint_agreement": self.joint_agree / self.expert_steps,
                    "expert_agent_agreement": self.agent_agree / self.expert_steps}  # fmt: skip
        return out


class PolicyActor:
    """A policy acting alone: its recurrent state, a generator seeded per episode, sampling (or the most probable
    joint action) and, where ``pickup_index`` is known and the policy has a two-agent joint, the diagnostics."""

    def __init__(self, policy: PolicyAdapter, pickup_index: int | None = None, *, greedy: bool = False) -> None:
        self.policy = policy
        self.pickup = pickup_index if hasattr(policy, "joint_log_probs") else None
        self.greedy = greedy
        self.gen = torch.Generator()
        self.state: Any = None
        self.diag: JointDiagnostics | None = None

    def begin(self, key: Any, seed: int) -> None:
        self.gen.manual_seed(seed)
        self.state = self.policy.initial_state()
        self.policy.model.eval()
        self.diag = JointDiagnostics(self.pickup) if self.pickup is not None else None

    def act(self, obs: Observation, expert: Sequence[int] | None = None) -> list[int]:
        """The joint action for ``obs``; ``expert``: the expert's joint action here, counted in the diagnostics."""
        with torch.no_grad():
            out, self.state = self.policy.forward(obs, self.state)
            if self.diag is not None:
                self.diag.add(self.policy.joint_log_probs(out))
                log_alpha = getattr(out, "log_alpha", None)  # SYNC's mixture (a marginal head's is one weight of 1)
                if log_alpha is not None and log_alpha.shape[-1] > 1:
                    self.diag.add_mixture(log_alpha)
            taken = self.policy.greedy(out) if self.greedy else self.policy.sample(out, self.gen)[0]
            if self.diag is not None and expert is not None:
                self.diag.add_expert(expert, taken)
            return taken

    def metrics(self) -> dict[str, float]:
        return self.diag.metrics() if self.diag is not None else {}


def pickup_index(env: Any) -> int | None:
    """The index of Pickup where the diagnostics are defined: a two-agent env that says which action it is."""
    pickup = getattr(env, "pickup_index", None)
    return None if pickup is None or getattr(env, "n_agents", 2) != 2 else int(pickup)


def run_episodes(
    env: TrainEnv,
    policy: PolicyAdapter,
    keys: Sequence[Any],
    *,
    greedy: bool = False,
    seed: int = 0,
    on_episode: Callable[[int, dict[str, float]], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> list[dict[str, float]]:
    """Validation: the policy on every key in order; ``on_episode(i, metrics)`` after each (progress bars)."""
    actor = PolicyActor(policy, pickup_index(env), greedy=greedy)
    rows: list[dict[str, float]] = []
    for i, key in enumerate(keys):
        if should_stop is not None and should_stop():
            break
        m = play_episode(env, actor, key, seed=seed * 100_003 + i)
        rows.append(m)
        if on_episode is not None:
            on_episode(i, m)
    return rows


def mean_metrics(rows: Sequence[dict[str, float]]) -> dict[str, float]:
    """Mean of every numeric key over episodes (keys missing from some rows average over the rest)."""
    sums: dict[str, float] = {}
    counts: dict[str, int] = {}
    for r in rows:
        for k, v in r.items():
            if isinstance(v, bool | int | float):
                sums[k] = sums.get(k, 0.0) + float(v)
                counts[k] = counts.get(k, 0) + 1
    return {k: sums[k] / counts[k] for k in sums}


class Validation:
    """A training run's validation: the ``val_episodes`` fixed val episodes of ``problem`` (a
    :class:`~colman.rl.problems.Problem`) and a policy of its own, which plays them with the weights of the model a
    round is given (on the CPU at batch 1, whatever device trains)."""

    def __init__(self, problem: Any, size: int | None) -> None:
        self.env = problem.make_env("val", 0, size=size)
        self.keys = problem.eval_keys(self.env, "val", problem.settings.train.val_episodes)
        self.policy = problem.policy(problem.build_model())

    def round(self, model: torch.nn.Module, at: int, should_stop: Callable[[], bool] | None = None) -> dict[str, Any]:
        """The round of episode ``at`` on ``model``'s weights: ``{"episode", "metrics" (the means), "n"}`` (n below
        the number of keys: stopped by ``should_stop``)."""
        copy_weights(self.policy.model, model, trainable_only=False)
        rows = run_episodes(self.env, self.policy, self.keys, seed=at, should_stop=should_stop)
        return {"episode": at, "metrics": mean_metrics(rows), "n": len(rows)}

    def close(self) -> None:
        self.env.close()
