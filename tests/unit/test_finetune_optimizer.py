"""CLIP fine-tuning's SGD uses the COLMAN code's momentum by default.

The COLMAN code (``clip_detection.py``) fine-tunes with ``optim.SGD(..., lr=0.01, momentum=0.2)``; colman used 0.9.
"""

from __future__ import annotations

import torch

from colman.config.finetune import FinetuneConfig
from colman.finetune.clip import make_optimizer


def test_sgd_momentum_defaults_to_the_colman_codes_0_2() -> None:
    params = [torch.nn.Parameter(torch.zeros(3))]
    sgd = make_optimizer(params, FinetuneConfig(optimizer="sgd", lr=0.01))
    assert isinstance(sgd, torch.optim.SGD) and sgd.defaults["momentum"] == 0.2
    assert make_optimizer(params, FinetuneConfig(optimizer="sgd", momentum=0.5)).defaults["momentum"] == 0.5
    assert isinstance(make_optimizer(params, FinetuneConfig()), torch.optim.AdamW)
