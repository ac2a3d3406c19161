"""A toy two-agent lifting task and a tiny SYNC policy: a test bed for the trainer's machinery.

Not FurnLift: no simulator, no rendering, solvable in seconds. It keeps the shape of FurnLift's rules (two
agents, the 5 code actions, +1 each on a joint Pickup at the goal, -0.01 per step, -0.02 for a failed move,
-0.1 extra for a failed Pickup, an expert for DAgger) so that the worker, the hogwild pool, checkpoints and
resume can be tested fast and deterministically. Each agent walks a line of ``length`` cells to its own goal
cell; its 8x8 frame shows its cell and its goal cell.
"""

from __future__ import annotations

import random
from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor, nn

from colman.policies.distributions import PolicyOutput
from colman.rl.adapters import OutputPolicy

AHEAD, BACK, TURN, PASS, PICKUP = range(5)  # toy meanings of the 5 code actions


class ToyLiftEnv:
    """Two agents on a line; both must stand on their goal cells and choose Pickup on the same step."""

    n_agents = 2
    n_actions = 5
    pickup_index = PICKUP

    def __init__(self, length: int = 6, max_joint_steps: int = 30) -> None:
        self.length, self.max_steps = length, max_joint_steps
        self.pos = [0, 0]
        self.goal = [0, 0]
        self.t = 0
        self.returns = [0.0, 0.0]
        self.start_dist = 0

    def _frames(self) -> np.ndarray:
        f = np.zeros((2, 8, 8, 3), dtype=np.uint8)
        for i in range(2):
            f[i, 0, self.pos[i], 0] = 255
            f[i, 1, self.goal[i], 1] = 255
        return f

    def reset(self, seed: int) -> np.ndarray:
        rng = random.Random(seed)
        self.pos = [rng.randrange(self.length) for _ in range(2)]
        self.goal = [rng.randrange(self.length) for _ in range(2)]
        self.t, self.returns = 0, [0.0, 0.0]
        self.start_dist = sum(abs(p - g) for p, g in zip(self.pos, self.goal, strict=True))
        return self._frames()

    def reset_eval(self, key: int) -> np.ndarray:
        return self.reset(key)

    def expert_actions(self) -> list[int]:
        at_goal = [p == g for p, g in zip(self.pos, self.goal, strict=True)]
        out = []
        for i in range(2):
            if not at_goal[i]:
                out.append(AHEAD if self.goal[i] > self.pos[i] else BACK)
            else:
                out.append(PICKUP if all(at_goal) else PASS)
        return out

    def step(self, actions: Sequence[int]) -> tuple[np.ndarray, list[float], bool, dict[str, float]]:
        self.t += 1
        at_goal = all(p == g for p, g in zip(self.pos, self.goal, strict=True))
        success = at_goal and all(a == PICKUP for a in actions)
        rewards = [1.0, 1.0] if success else [-0.01, -0.01]
        if not success:
            for i, a in enumerate(actions):
                if a in (AHEAD, BACK):
                    nxt = self.pos[i] + (1 if a == AHEAD else -1)
                    if 0 <= nxt < self.length:
                        self.pos[i] = nxt
                    else:
                        rewards[i] -= 0.02
                elif a == PICKUP:
                    rewards[i] -= 0.12  # a failed Pickup is a failed action too (-0.02 - 0.1)
        self.returns = [r + x for r, x in zip(self.returns, rewards, strict=True)]
        done = success or self.t >= self.max_steps
        info: dict[str, float] = {}
        if done:
            steps = 2 * self.t
            m = self.start_dist / 2
            info = {
                "success": float(success),
                "ep_length": float(steps),
                "reward": sum(self.returns),  # summed over the agents, as the FurnLift record
                "reward_per_agent": sum(self.returns) / 2,
                "final_distance": sum(abs(p - g) for p, g in zip(self.pos, self.goal, strict=True)) / 2,
                "md_spl": float(success) * (m + 1e-4) / (max(m, steps / 2) + 1e-4),
            }
        return self._frames(), rewards, done, info

    def close(self) -> None:
        pass


class ToySyncModel(nn.Module):
    """MLP encoder -> agent embedding -> LSTM cell -> SYNC head (m components) and a critic per agent."""

    def __init__(self, n_agents: int = 2, n_actions: int = 5, mixture: int = 2, hidden: int = 64) -> None:
        super().__init__()
        self.n_agents, self.n_actions, self.m, self.hidden = n_agents, n_actions, mixture, hidden
        self.encoder = nn.Sequential(nn.Linear(8 * 8 * 3, hidden), nn.ReLU())
        self.agent_embedding = nn.Parameter(torch.rand(n_agents, 8))
        self.lstm = nn.LSTMCell(hidden + 8, hidden)
        self.alpha = nn.Sequential(nn.Linear(hidden * n_agents, 32), nn.ReLU(), nn.Linear(32, mixture))
        self.actor = nn.Linear(hidden, mixture * n_actions)
        self.critic = nn.Linear(hidden, 1)

    def initial_state(self, batch: int = 1) -> tuple[Tensor, Tensor]:
        """``[batch, A, hidden]`` each."""
        shape = (batch, self.n_agents, self.hidden)
        return torch.zeros(shape), torch.zeros(shape)

    def forward(self, frames: Tensor, state: tuple[Tensor, Tensor]) -> PolicyOutput:
        """B environments: frames [B, A, 8, 8, 3], state [B, A, hidden] each (B = 1: the hogwild worker)."""
        b, a = frames.shape[:2]
        x = frames.reshape(b * a, -1).float() / 255.0
        x = torch.cat([self.encoder(x), self.agent_embedding.repeat(b, 1)], dim=1)
        h, c = self.lstm(x, (state[0].reshape(b * a, -1), state[1].reshape(b * a, -1)))
        log_alpha = torch.log_softmax(self.alpha(h.reshape(b, -1)), dim=-1)
        log_pi = torch.log_softmax(self.actor(h).view(b, a, self.m, self.n_actions), dim=-1)
        values = self.critic(h).view(b, a)
        new = (h.view(b, a, -1), c.view(b, a, -1))
        return PolicyOutput("sync", values, new, log_alpha=log_alpha, log_pi=log_pi)


class ToyPolicy(OutputPolicy):
    """:class:`~colman.rl.adapters.PolicyAdapter` over :class:`ToySyncModel`: the SYNC sampling of
    :mod:`colman.policies.distributions`, as for FurnLift's models."""
