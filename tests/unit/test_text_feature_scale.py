"""--text-feature: the CLIP + text policy's 50 features reach its LSTM at a scale it can learn from.

The softmax over 50 prompts (the paper's text, colman's default before) is 50 numbers near 1/50 that barely move
from frame to frame: its share of the LSTM's gate pre-activations varied ~70x less than the same CLIP's image
embedding did. The default, the COLMAN code's raw image-text dot products, moves them more than the image embedding.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from colman.config import ModelConfig
from colman.errors import ConfigError
from colman.policies import build_model
from colman.policies.input_scale import input_scales
from colman.tasks.env import make_env

TINY = "colman-tiny-test"
pytestmark = [pytest.mark.usefixtures("tiny_clip"), pytest.mark.numerics]


@pytest.fixture(scope="module")
def frames() -> torch.Tensor:
    """32 distinct frame pairs of the embedded living rooms at the tiny CLIP's 64 px, from a random walk."""
    env = make_env(scenes="living-train", size=64, seed=0)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    out, seen = [], set()
    try:
        while len(out) < 32:
            pair = np.stack([obs[a]["rgb"] for a in env.possible_agents])
            if pair.tobytes() not in seen:  # a failed move shows the same frames again
                seen.add(pair.tobytes())
                out.append(pair)
            obs, _, term, trunc, _ = env.step({a: int(rng.integers(0, 5)) for a in env.agents})
            if any(term.values()) or any(trunc.values()) or rng.random() < 0.15:
                obs, _ = env.reset()
    finally:
        env.close()
    return torch.from_numpy(np.stack(out))  # [32, 2, 64, 64, 3]


def _scale(frames: torch.Tensor, **model) -> float:
    torch.manual_seed(0)
    return input_scales(build_model(ModelConfig(encoder="clip", clip_model=TINY, **model)), frames)["visual"]


def test_the_default_text_feature_moves_the_lstm_like_the_image_embedding_does(frames) -> None:
    image = _scale(frames, text=False)
    assert ModelConfig(encoder="clip", text=True).text_feature == "similarity"
    assert _scale(frames, text=True) >= 0.1 * image
    assert _scale(frames, text=True, text_feature="logits") >= 0.1 * image
    assert _scale(frames, text=True, text_feature="softmax") < 0.1 * image  # why softmax is not the default


def test_input_scales_is_the_std_of_the_blocks_share_of_the_first_layer(frames) -> None:
    torch.manual_seed(0)
    model = build_model(ModelConfig(encoder="clip", clip_model=TINY, text=True, goal_embedding="learned"))
    f = frames[:8]
    goal = ["Television", "Safe", "Stool", "Box", "Television", "Safe", "Stool", "Box"]
    got = input_scales(model, f, goal=goal)
    with torch.no_grad():  # by hand: features of both agents' frames, the LSTM's input weights split by block
        x = model.encode(f, goal).reshape(16, -1)
        w = model.core.lstm.weight_ih
        for name, cols in (("visual", slice(0, 50)), ("goal", slice(50, 50 + model.goal.output_dim))):
            want = (x[:, cols] @ w[:, cols].T).std(0, correction=0).mean()
            assert got[name] == pytest.approx(float(want), rel=1e-4)
    central = build_model(ModelConfig(encoder="clip", clip_model=TINY, text=True, head="central"))
    assert input_scales(central, f)["visual"] > 0  # the central model's first layer is its fusing Linear


def test_text_feature_options_are_checked_and_old_runs_keep_their_softmax() -> None:
    with pytest.raises(ConfigError, match="pass --text with it"):
        ModelConfig(encoder="clip", text_feature="logits")
    with pytest.raises(ConfigError, match="--clip-checkpoint"):
        ModelConfig(encoder="clip", text=True, text_feature="standardised")
    recorded = {k: v for k, v in ModelConfig(encoder="clip", text=True).to_dict().items() if k != "text_feature"}
    assert ModelConfig.from_recorded(recorded).text_feature == "softmax"  # what a run from before fed
    assert ModelConfig.from_dict(recorded).text_feature == "similarity"  # a config file's missing key: the default
    cnn = {k: v for k, v in ModelConfig().to_dict().items() if k != "text_feature"}
    assert ModelConfig.from_recorded(cnn) == ModelConfig()
