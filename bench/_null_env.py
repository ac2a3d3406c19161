"""The trainer's own cost without the simulator (bench/train.py, full mode): one hogwild worker's loop in this
process over a null environment (fixed frames, episodes of ``cap // 2`` joint steps)."""

from __future__ import annotations

import time

import numpy as np
import torch

from colman.config import A3CConfig, DaggerConfig, ModelConfig
from colman.policies.registry import build_model
from colman.rl.counters import Counters
from colman.rl.strategies.batched.learner import BatchedLearner
from colman.rl.strategies.batched.policy import BatchedPolicy
from colman.rl.strategies.hogwild.shared_optim import SharedAdam, SharedPush, trainable_parameters


class NullEnv:
    """Fixed frames, no simulator: isolates the trainer's own cost."""

    n_agents, n_actions = 2, 5

    def __init__(self, cap: int) -> None:
        self.cap = cap  # agent-steps per episode
        self.frames = np.random.default_rng(1).integers(0, 256, (2, 84, 84, 3), dtype=np.uint8)
        self.t = 0

    def reset(self, seed: int) -> np.ndarray:
        self.t = 0
        return self.frames

    def step(self, actions):  # type: ignore[no-untyped-def]
        self.t += 1
        done = self.t >= self.cap // 2
        return self.frames, [-0.01, -0.01], done, ({"success": 0.0} if done else {})

    def expert_actions(self) -> None:
        return None

    def close(self) -> None:
        pass


def null_env_rate(cap: int) -> float:
    """agent-steps/s of two episodes of ``cap`` agent-steps after a first one, on one thread."""
    torch.set_num_threads(1)
    torch.manual_seed(0)
    shared = build_model(ModelConfig())
    opt = SharedAdam(trainable_parameters(shared))
    local = build_model(ModelConfig())
    w = BatchedLearner(
        [NullEnv(cap)],
        BatchedPolicy(local, torch.device("cpu")),
        opt,
        Counters(n_slots=1),
        A3CConfig(),
        DaggerConfig(warm_episodes=0),
        run_seed=1,
        total_episodes=3,
        applier=SharedPush(local, shared),
        episodic=True,
        slots=[0],
    )  # fmt: skip (the hogwild worker, on the null environment)

    def episode() -> None:
        while not w.rollout()[1]:
            pass

    episode()
    t0 = time.perf_counter()
    episode()
    episode()
    return 2 * cap / (time.perf_counter() - t0)
