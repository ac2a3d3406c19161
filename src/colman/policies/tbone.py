"""TBONE: per-agent LSTM plus a talk round and a reply round of soft 2-symbol messages (Jain et al., 2019).

One step for A agents (sizes as read in the Cordial Sync code):

    x_i      = [features_i, e_i]                 e_i: a learnt 8-d agent embedding
    h_i, c_i = LSTM(x_i, (h_i, c_i))             LSTM(features + 8 -> 512); the agents are the batch
    talk:    p_i = softmax(Linear(512 -> 2)(h_i)), message m_i = p_i @ E_talk   (E_talk: Embedding(2, 8))
             b_i = h_i + MLP([h_i, heard_i])     MLP: 512 + 8(A-1) -> 520 -> 512, each Linear followed by ReLU,
                                                 so the residual update is never negative (as in both references)
    reply:   the same on b_i, with its own Linear, Embedding and MLP -> belief_i
    state    (belief_i, c_i)                     the LSTM hidden state is replaced by the post-reply belief

heard_i is the other agents' messages (in agent order). Without communication (``comm=False``) an agent hears its
own message instead, as Cordial Sync's no-comm variant does: the layers and parameter count are unchanged, but no
information crosses between agents. Initialisation: see colman.policies.init (the symbol classifiers are the
norm-column layers).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from colman.policies.init import init_norm_col_

HIDDEN = 512
AGENT_EMBED = 8
SYMBOLS = 2
SYMBOL_DIM = 8


def heard_index(n_agents: int, comm: bool) -> torch.Tensor:
    """``[A, A-1]`` indices of whose message each agent hears: the others in order, or itself without comm."""
    rows = [[j for j in range(n_agents) if j != i] if comm else [i] * (n_agents - 1) for i in range(n_agents)]
    return torch.tensor(rows, dtype=torch.long)


class CommRound(nn.Module):
    """One round (talk or reply): speak a soft symbol, hear the others, update the belief residually."""

    def __init__(self, n_agents: int, comm: bool, hidden: int = HIDDEN) -> None:
        super().__init__()
        heard = SYMBOL_DIM * (n_agents - 1)
        self.speak = nn.Linear(hidden, SYMBOLS)
        self.symbols = nn.Embedding(SYMBOLS, SYMBOL_DIM)
        self.mlp = nn.Sequential(
            nn.Linear(hidden + heard, hidden + heard), nn.ReLU(), nn.Linear(hidden + heard, hidden), nn.ReLU()
        )
        self.register_buffer("heard_from", heard_index(n_agents, comm), persistent=False)

    def reset_head_parameters(self) -> None:
        init_norm_col_(self.speak)  # Cordial Sync: norm_col_init(0.01) after weights_init

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """x ``[B, A, H]`` -> (updated belief ``[B, A, H]``, symbol probs ``[B, A, 2]``, messages ``[B, A, 8]``)."""
        probs = torch.softmax(self.speak(x), dim=-1)
        message = probs @ self.symbols.weight
        b, a, _ = message.shape
        heard = message[:, self.heard_from].reshape(b, a, -1)
        return x + self.mlp(torch.cat([x, heard], dim=-1)), probs, message


@dataclass
class CoreOutput:
    belief: torch.Tensor  # [B, A, 512] post-reply belief: what the heads read
    talk_probs: torch.Tensor  # [B, A, 2]
    reply_probs: torch.Tensor  # [B, A, 2]
    reply_messages: torch.Tensor  # [B, A, 8]: each agent's own reply (the SYNC mixture weights read these)
    state: tuple[torch.Tensor, torch.Tensor]  # (belief, c), each [B, A, 512]


class TBONECore(nn.Module):
    """Agent embedding + LSTM + talk + reply; ``forward(features [B, A, D], state) -> CoreOutput``."""

    def __init__(self, feature_dim: int, n_agents: int = 2, comm: bool = True, hidden: int = HIDDEN) -> None:
        super().__init__()
        self.n_agents = n_agents
        self.hidden = hidden
        self.comm = comm
        self.agent_embedding = nn.Parameter(torch.rand(n_agents, AGENT_EMBED))  # as Cordial Sync: torch.rand, learnt
        self.lstm = nn.LSTMCell(feature_dim + AGENT_EMBED, hidden)
        self.talk = CommRound(n_agents, comm, hidden)
        self.reply = CommRound(n_agents, comm, hidden)

    def initial_state(self, batch: int, device: torch.device | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        z = torch.zeros(batch, self.n_agents, self.hidden, device=device or self.agent_embedding.device)
        return z, z.clone()

    def forward(self, features: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor]) -> CoreOutput:
        b, a, _ = features.shape
        emb = self.agent_embedding.unsqueeze(0).expand(b, a, -1)
        x = torch.cat([features, emb], dim=-1).reshape(b * a, -1)
        h, c = state
        h, c = self.lstm(x, (h.reshape(b * a, -1), c.reshape(b * a, -1)))
        h, c = h.view(b, a, -1), c.view(b, a, -1)
        talked, talk_probs, _ = self.talk(h)
        belief, reply_probs, reply_messages = self.reply(talked)
        return CoreOutput(belief, talk_probs, reply_probs, reply_messages, (belief, c))
