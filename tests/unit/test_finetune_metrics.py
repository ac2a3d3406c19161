"""Loss and metrics against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from colman.finetune.metrics import average_precision, mean_average_precision, soft_cross_entropy, topk_dominant


def test_soft_cross_entropy_hand_value():
    logits = torch.tensor([[0.0, math.log(3.0)]])  # softmax = (1/4, 3/4)
    target = torch.tensor([[0.5, 0.5]])
    want = -(0.5 * math.log(0.25) + 0.5 * math.log(0.75))
    assert float(soft_cross_entropy(logits, target)) == pytest.approx(want, rel=1e-6)


def test_average_precision_hand_values():
    # ranking: pos, neg, pos, neg -> precisions at the positives 1/1 and 2/3 -> AP = (1 + 2/3) / 2
    assert average_precision(np.array([0.9, 0.8, 0.7, 0.1]), np.array([1, 0, 1, 0])) == pytest.approx(5 / 6)
    assert average_precision(np.array([0.9, 0.1]), np.array([1, 0])) == 1.0
    # a tie between a positive and a negative counts as one threshold: precision 1/2 at recall 1
    assert average_precision(np.array([0.5, 0.5]), np.array([1, 0])) == pytest.approx(0.5)
    assert math.isnan(average_precision(np.array([0.3]), np.array([0])))


def test_map_over_present_classes_only():
    probs = np.array([[0.9, 0.1, 0.0], [0.2, 0.8, 0.0]])
    targets = np.array([[1.0, 0.0, 0.0], [0.3, 0.7, 0.0]])  # class 2 never present: left out
    m, n = mean_average_precision(probs, targets)
    assert n == 2 and m == pytest.approx(1.0)  # class 0: both positive -> 1; class 1: ranked first -> 1


def test_topk_dominant():
    probs = np.array([[0.5, 0.3, 0.2], [0.1, 0.2, 0.7]])
    targets = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    assert topk_dominant(probs, targets, 1) == 0.5
    assert topk_dominant(probs, targets, 2) == 1.0


def test_group_maps_score_each_group_over_its_own_present_classes():
    from colman.classes import CLASS_INDEX
    from colman.finetune.metrics import group_maps

    t = np.zeros((4, 50))
    p = np.zeros((4, 50))
    tv, floor = CLASS_INDEX["Television"], CLASS_INDEX["Floor"]
    t[[0, 1], tv] = 0.5  # TV in view in frames 0 and 1; the model ranks frame 2 above frame 1
    p[:, tv] = [0.9, 0.2, 0.5, 0.1]
    t[:, floor] = [1, 1, 1, 1]  # always in view: AP 1 whatever the scores
    p[:, floor] = [0.1, 0.2, 0.3, 0.4]
    g = group_maps(p, t)
    assert g["television"] == pytest.approx((1 / 2) * 1 + (1 / 2) * (2 / 3))  # P at recall 1/2 = 1, at 1 = 2/3
    assert g["liftable"] == g["television"]  # the TV is the only liftable class present
    assert g["surfaces"] == 1.0
