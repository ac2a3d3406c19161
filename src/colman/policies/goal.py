"""The target class as a policy input (``--goal-embedding``): text through CLIP's frozen text tower, or learned.

A goal-conditioned policy reads, besides the frames, the index of the episode's target class in
:data:`colman.classes.CLASSES` (``[B]`` long). Both goal modules turn it into a ``GOAL_DIM`` vector that the
policy appends to each agent's visual features before the recurrent core:

- ``text``: the L2-normalised CLIP text embedding of the class's prompt (``target_prompt``, the prompts the CLIP
  encoder scores frames with), computed once by the frozen text tower and kept as a buffer (not trained, not in
  ``state_dict``: a checkpoint records how to rebuild it), then one trained Linear. A class never trained on still
  has a prompt embedding near those of related words, so this input can carry over to unseen classes.
- ``learned``: one trained vector per class (``nn.Embedding``, PyTorch's N(0, 1) init, as every embedding of the
  policy). A class never seen in training keeps its random initial vector: the baseline that cannot generalise.

The text tower is the CLIP encoder's own model for ``--encoder clip``, and for the CNN the CLIP model named by
``--clip-checkpoint`` (or ``--clip-model`` / ``--clip-pretrained``), loaded once for its text tower and dropped.
"""

from __future__ import annotations

import hashlib
from typing import Any

import torch
from torch import nn

from colman.classes import CLASS_INDEX, CLASSES, target_prompt

GOAL_DIM = 64  # width of the goal vector appended to each agent's features (colman's choice; no reference has one)


def text_goal_table(clip_model: nn.Module, model_name: str, template: str) -> torch.Tensor:
    """``[50, E]``: the normalised text embedding of every class's prompt, in class order (frozen tower)."""
    import open_clip  # start-up time: open_clip (and torch) load only for CLIP

    prompts = [target_prompt(c, template) for c in CLASSES]
    with torch.no_grad():
        tokens = open_clip.get_tokenizer(model_name)(prompts)
        dtype = next(clip_model.parameters()).dtype
        feats = clip_model.encode_text(tokens.to(next(clip_model.parameters()).device)).to(dtype).float().cpu()
    return nn.functional.normalize(feats, dim=-1)


class TextGoal(nn.Module):
    """Class index -> Linear(frozen CLIP text embedding of its prompt)."""

    kind = "text"

    def __init__(self, table: torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("table", table.float().clone(), persistent=False)
        self.proj = nn.Linear(table.shape[1], GOAL_DIM)
        self.output_dim = GOAL_DIM

    def forward(self, goal: torch.Tensor) -> torch.Tensor:
        return self.proj(self.table[goal.to(self.table.device).long()])

    def describe(self) -> dict[str, Any]:
        digest = hashlib.blake2b(self.table.cpu().numpy().tobytes(), digest_size=8).hexdigest()
        return {"kind": self.kind, "dim": GOAL_DIM, "text_dim": int(self.table.shape[1]), "text_digest": digest}


class LearnedGoal(nn.Module):
    """Class index -> a trained per-class vector."""

    kind = "learned"

    def __init__(self, n_classes: int = len(CLASSES)) -> None:
        super().__init__()
        self.embedding = nn.Embedding(n_classes, GOAL_DIM)
        self.output_dim = GOAL_DIM

    def forward(self, goal: torch.Tensor) -> torch.Tensor:
        return self.embedding(goal.to(self.embedding.weight.device).long())

    def describe(self) -> dict[str, Any]:
        return {"kind": self.kind, "dim": GOAL_DIM}


def goal_indices(goal: Any, batch: int) -> torch.Tensor:
    """``[B]`` long class indices from class names, indices or a tensor (one value is used for the whole batch)."""
    if isinstance(goal, str):
        goal = [goal]
    if isinstance(goal, torch.Tensor):
        t = goal.reshape(-1).long()
    else:
        t = torch.tensor([CLASS_INDEX[g] if isinstance(g, str) else int(g) for g in goal], dtype=torch.long)
    if t.numel() == 1 and batch != 1:
        t = t.expand(batch)
    if t.numel() != batch:
        raise ValueError(f"goal has {t.numel()} entries for a batch of {batch}")
    return t
