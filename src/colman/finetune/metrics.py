"""Fine-tuning loss and metrics as pure functions (tested against hand-computed values).

- loss: cross-entropy of the softmax over the 50 classes against the soft target, as the paper describes;
- top-1 / top-5: whether the frame's dominant class (the largest share of the target) is among the k most
  probable classes;
- mAP: the mean over classes present in the split of the average precision of the class's probability as a
  score for "the class is in view" (target share > 0). AP is the area under the step precision-recall curve,
  sum_n (R_n - R_{n-1}) P_n over distinct score thresholds (scikit-learn's definition; ties count together);
- the same mAP over groups of classes (:data:`CLASS_GROUPS`): the TV, the liftable targets, the large surfaces.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from colman.classes import CLASS_INDEX, LIFTABLE

#: Groups of classes whose mAP a fine-tuning run reports beside the mean over all 50: what a FurnLift policy looks
#: for (the TV, every liftable target) and the large surfaces that take most of the labelled pixels.
CLASS_GROUPS: dict[str, tuple[str, ...]] = {
    "television": ("Television",),
    "liftable": LIFTABLE,
    "surfaces": ("Floor", "Window", "Curtains", "Blinds", "Painting", "Mirror"),
}


def soft_cross_entropy(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean over the batch of -sum_c target_c log softmax(logits)_c."""
    return -(target * torch.log_softmax(logits, dim=-1)).sum(dim=-1).mean()


def topk_dominant(probs: np.ndarray, targets: np.ndarray, k: int) -> float:
    """Share of frames whose dominant target class is among the k highest-probability classes."""
    if len(probs) == 0:
        return float("nan")
    dominant = targets.argmax(axis=1)
    top = np.argsort(-probs, axis=1, kind="stable")[:, :k]
    return float((top == dominant[:, None]).any(axis=1).mean())


def average_precision(scores: np.ndarray, labels: np.ndarray) -> float:
    """AP of ``scores`` for binary ``labels``; NaN when there is no positive."""
    labels = np.asarray(labels).astype(bool)
    n_pos = int(labels.sum())
    if n_pos == 0:
        return float("nan")
    order = np.argsort(-np.asarray(scores, dtype=np.float64), kind="stable")
    s, y = np.asarray(scores, dtype=np.float64)[order], labels[order]
    tp = np.cumsum(y)
    fp = np.cumsum(~y)
    last = np.r_[np.flatnonzero(np.diff(s) != 0), len(s) - 1]  # last index of each group of equal scores
    tp, fp = tp[last], fp[last]
    precision = tp / (tp + fp)
    recall = tp / n_pos
    return float(np.sum(np.diff(np.r_[0.0, recall]) * precision))


def mean_average_precision(probs: np.ndarray, targets: np.ndarray) -> tuple[float, int]:
    """(mAP over the classes present at least once, number of such classes)."""
    present = np.flatnonzero((targets > 0).any(axis=0))
    if len(present) == 0:
        return float("nan"), 0
    aps = [average_precision(probs[:, c], targets[:, c] > 0) for c in present]
    return float(np.mean(aps)), len(present)


def group_maps(probs: np.ndarray, targets: np.ndarray) -> dict[str, float]:
    """mAP over the classes of each :data:`CLASS_GROUPS` group present in the split (NaN: none present)."""
    out = {}
    for name, classes in CLASS_GROUPS.items():
        cols = [CLASS_INDEX[c] for c in classes]
        out[name] = mean_average_precision(probs[:, cols], targets[:, cols])[0]
    return out


def split_metrics(logits: torch.Tensor, targets: torch.Tensor) -> dict[str, Any]:
    """loss, top1, top5, map, the mAP per class group and the number of frames/classes for one split's logits
    and soft targets."""
    loss = float(soft_cross_entropy(logits, targets)) if len(logits) else float("nan")
    probs = torch.softmax(logits, dim=-1).cpu().numpy()
    t = targets.cpu().numpy()
    m, n_classes = mean_average_precision(probs, t)
    return {
        "loss": loss,
        "top1": topk_dominant(probs, t, 1),
        "top5": topk_dominant(probs, t, 5),
        "map": m,
        "map_groups": group_maps(probs, t),
        "frames": float(len(t)),
        "classes": float(n_classes),
    }
