"""The 4-layer CNN of TBONE / Cordial Sync on 3x84x84 ImageNet-normalised frames.

Layers (Cordial Sync's ``rl_multi_agent/models.py``; docs/models.md), each conv followed by 2x2 max-pooling and then ReLU:

    conv 3->32 k5 s1 p2  84 -> pool 42
    conv 32->32 k5 p1    40 -> pool 20
    conv 32->64 k4 p1    19 -> pool 9
    conv 64->C  k3 p1     9 -> pool 4      C = final_channels (64; the marginal model widens it to match SYNC)

giving C * 4 * 4 = 1024 features for C = 64. Frames of another size are scaled on both sides to 84 first
(Cordial Sync's ``ScaleBothSides(84)``). Weights are initialised by the policy (colman.policies.init), as Cordial Sync does
for the whole model at once.
"""

from __future__ import annotations

import torch
from torch import nn

from colman.encoders.base import Encoder, resize_square

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
CNN_INPUT_SIZE = 84


class CNNEncoder(Encoder):
    """Trainable CNN: uint8 ``[N, 3, H, W]`` -> ``[N, final_channels * 16]``."""

    frozen = False

    def __init__(self, final_channels: int = 64) -> None:
        super().__init__()
        self.final_channels = final_channels
        self.input_size = CNN_INPUT_SIZE
        self.output_dim = final_channels * 4 * 4
        self.conv1 = nn.Conv2d(3, 32, 5, stride=1, padding=2)
        self.conv2 = nn.Conv2d(32, 32, 5, stride=1, padding=1)
        self.conv3 = nn.Conv2d(32, 64, 4, stride=1, padding=1)
        self.conv4 = nn.Conv2d(64, final_channels, 3, stride=1, padding=1)
        self.pool = nn.MaxPool2d(2, 2)
        # Not persistent: constants, so a checkpoint holds only learnt weights.
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def preprocess(self, frames: torch.Tensor) -> torch.Tensor:
        """uint8 RGB -> float, 84x84, ImageNet mean/std.

        The operations are those of ``(x / 255 - mean) / std``, in place on one new tensor, so the numbers are
        the same bit for bit. When the convolution weights are channels-last (the batched learner's
        ``prepare_model``) the frames are laid out channels-last first: the first convolution would otherwise
        convert its float input itself, at 4x the bytes.
        """
        x = frames.to(self.mean.device, non_blocking=True)
        if self.conv1.weight.is_contiguous(memory_format=torch.channels_last):
            x = x.contiguous(memory_format=torch.channels_last)
        x = resize_square(x.float().div_(255.0), self.input_size)
        return x.sub_(self.mean).div_(self.std)

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        x = self.preprocess(frames)
        for conv in (self.conv1, self.conv2, self.conv3, self.conv4):
            # in place: max-pooling's backward needs its input and indices, not its output, so the ReLU may
            # overwrite it (one tensor and one pass over it less per layer; the same numbers and gradients)
            x = torch.relu_(self.pool(conv(x)))
        return x.flatten(1)

    def describe(self) -> dict[str, int | bool]:
        return {**super().describe(), "final_channels": self.final_channels}
