"""Test-wide settings: offline, one thread per process, no user state touched."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")
# fixed evaluation episodes are cached per test session, never in the user's ~/.cache/colman
if "COLMAN_CACHE_DIR" not in os.environ:
    _cache = tempfile.mkdtemp(prefix="colman-test-cache-")
    os.environ["COLMAN_CACHE_DIR"] = _cache
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)

import json  # noqa: E402

import pytest  # noqa: E402

#: A tiny open_clip architecture (3.4M parameters) registered for the tests: fast, and no weights to download.
TINY_CLIP = "colman-tiny-test"
TINY_CLIP_CONFIG = {
    "embed_dim": 64,
    "vision_cfg": {"image_size": 64, "layers": 2, "width": 64, "patch_size": 16, "head_width": 32},
    "text_cfg": {"context_length": 77, "vocab_size": 49408, "width": 64, "heads": 2, "layers": 2},
}


@pytest.fixture(scope="session")
def tiny_clip(tmp_path_factory: pytest.TempPathFactory) -> str:
    """Register :data:`TINY_CLIP` with open_clip (``open_clip.add_model_config``) and return its name."""
    import open_clip

    d = tmp_path_factory.mktemp("open_clip_cfg")
    (d / f"{TINY_CLIP}.json").write_text(json.dumps(TINY_CLIP_CONFIG))
    open_clip.add_model_config(d)
    return TINY_CLIP
