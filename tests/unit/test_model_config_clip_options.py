"""CLIP-only options given with the CNN encoder are refused (they used to be ignored, so a run meant to use a
fine-tuned CLIP trained a CNN without a word)."""

from __future__ import annotations

import pytest

from colman.config import ModelConfig
from colman.errors import ConfigError


@pytest.mark.parametrize(
    ("field", "value", "flag"),
    [("clip_checkpoint", "ft.pt", "--clip-checkpoint"), ("clip_pretrained", "openai", "--clip-pretrained")],
)
def test_clip_weights_options_need_the_clip_encoder(field: str, value: str, flag: str) -> None:
    with pytest.raises(ConfigError, match=f"needs the CLIP encoder.*{flag}") as info:
        ModelConfig(encoder="cnn", **{field: value})
    assert "\n" not in str(info.value)
    assert getattr(ModelConfig(encoder="clip", **{field: value}), field) == value  # fine with CLIP
    assert ModelConfig(encoder="cnn", clip_pretrained="none").clip_pretrained == "none"  # the default stays fine


def test_a_folder_given_as_checkpoint_is_named_a_folder(tmp_path) -> None:
    from colman.errors import CheckpointError
    from colman.policies import load_model_checkpoint

    with pytest.raises(CheckpointError, match="is a folder") as info:
        load_model_checkpoint(tmp_path)  # it said "does not exist; check the path"
    assert "\n" not in str(info.value)
