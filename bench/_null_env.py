"""The trainer's own cost without the simulator (bench/train.py, full mode): one hogwild worker's loop in this
process over a null environment (fixed frames, episodes of ``cap // 2`` joint steps)."""

from __future__ import annotations

import time

import numpy as np
import torch

from colman.config import A3CConfig, DaggerConfig, ModelConfig
from colman.policies.registry import build_model
from colman.rl.counters import Counters
from colman.rl.problems.furnlift_adapter import FurnLiftPolicy
from colman.rl.strategies.hogwild.shared_optim import SharedAdam, trainable_parameters
from colman.rl.strategies.hogwild.worker import Worker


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
    w = Worker(0, NullEnv(cap), FurnLiftPolicy(build_model(ModelConfig())), shared, opt, Counters(n_slots=1),
               A3CConfig(), DaggerConfig(warm_episodes=0), run_seed=1, total_episodes=3)  # fmt: skip
    w.run_episode()
    t0 = time.perf_counter()
    w.run_episode()
    w.run_episode()
    return 2 * cap / (time.perf_counter() - t0)
