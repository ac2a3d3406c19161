"""What a user sees when CLIP weights cannot be loaded (one informative line, nothing else on stderr)."""

from __future__ import annotations

import logging

import pytest

from colman.encoders.clip_load import load_clip
from colman.errors import DataError

TINY = "colman-tiny-test"


def test_offline_tag_logs_nothing_besides_the_one_line_error(monkeypatch, tmp_path, caplog) -> None:
    import huggingface_hub.constants

    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_CACHE", str(tmp_path))
    with caplog.at_level(logging.DEBUG), pytest.raises(DataError, match="needs internet"):
        load_clip("ViT-B-32", "openai")
    assert [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING] == []  # open_clip's ERROR line


@pytest.mark.usefixtures("tiny_clip")  # registers TINY (tests/conftest.py)
def test_unreadable_weights_file_names_what_went_wrong(tmp_path) -> None:
    junk = tmp_path / "junk.pt"
    junk.write_text("junk\n")  # open_clip's pickle reader fails with a bare KeyError(174812789)
    with pytest.raises(DataError) as info:
        load_clip(TINY, str(junk))
    msg = str(info.value)
    assert "\n" not in msg and msg.endswith("junk.pt: KeyError: 174812789")  # the type says what the number is
