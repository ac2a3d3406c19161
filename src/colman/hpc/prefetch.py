"""``colman hpc-prefetch``: cache what the cluster jobs would otherwise download (run where there is internet).

Layout of the cache folder (the bundle's ``cache/``), chosen so the jobs need no colman-specific lookup:

- ``ai2thor/releases/thor-<Platform>-<commit>/``: the AI2-THOR build exactly as ai2thor keeps it in
  ``~/.ai2thor``; the jobs bind (or link) ``cache/ai2thor`` there.
- ``hf/hub/``: Hugging Face hub files of the open_clip weights; the jobs set ``HF_HOME=cache/hf`` and
  ``HF_HUB_OFFLINE=1``, so open_clip finds them without the network.
- ``clip/``: weights open_clip fetches by URL (a few tags have no hub copy); the jobs put them in ~/.cache/clip.
- ``prefetch.json``: what was fetched, from where, and its size.
"""

from __future__ import annotations

import datetime as _dt
import difflib
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from colman.config.hpc_validate import clip_spec, commit_id
from colman.errors import BackendError, ConfigError
from colman.paths import folder_target
from colman.tracking.atomic import atomic_write_json

PLATFORMS = ("CloudRendering", "Linux64")


def _size(path: Path) -> int:
    if path.is_file():
        return path.stat().st_size
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file() and not p.is_symlink())


def ai2thor_build_dir(cache: Path, platform: str, commit: str) -> Path:
    """Where the build of ``platform``/``commit`` lives in the cache (ai2thor's own naming)."""
    return cache / "ai2thor" / "releases" / f"thor-{platform}-{commit}"


def fetch_ai2thor(cache: Path, platform: str, commit: str) -> dict[str, Any]:
    """Download and unpack the AI2-THOR build with ai2thor's own downloader (sha256-checked), unless cached."""
    from ai2thor import platform as thor_platform  # start-up time: ai2thor loads only for the AI2-THOR backend
    from ai2thor.build import Build  # start-up time: ai2thor loads only for the AI2-THOR backend

    if platform not in PLATFORMS:
        raise ConfigError(f"--ai2thor-platform {platform!r} is not one of {', '.join(PLATFORMS)}")
    build = Build(getattr(thor_platform, platform), commit, False, releases_dir=str(cache / "ai2thor" / "releases"))
    target = Path(build.base_dir)
    if Path(build.executable_path).is_file() and (target / "metadata.json").is_file():
        return {"path": str(target), "url": build.url, "cached": True, "bytes": _size(target)}
    try:
        build.download()
    except Exception as e:  # requests/zipfile/checksum errors all mean the same to the user
        raise BackendError(
            f"could not download the AI2-THOR build {build.url} ({type(e).__name__}: {e}); run "
            "prefetch where there is internet"
        ) from None
    return {"path": str(target), "url": build.url, "cached": False, "bytes": _size(target)}


def known_clip_weights(model: str, tag: str) -> dict[str, Any]:
    """open_clip's pretrained config of MODEL:TAG; a ConfigError when open_clip has no such weights."""
    import open_clip  # start-up time: open_clip (and torch) load only for CLIP

    cfg = open_clip.get_pretrained_cfg(model, tag)
    if not cfg:
        known = [f"{m}:{t}" for m, t in open_clip.list_pretrained()]
        close = difflib.get_close_matches(f"{model}:{tag}", known, n=3, cutoff=0.6)
        hint = f" (did you mean {', '.join(close)}?)" if close else ""
        raise ConfigError(
            f"--clip {model}:{tag}: open_clip has no such pretrained weights{hint}; pick one of "
            "`python -c 'import open_clip; print(open_clip.list_pretrained())'`"
        )
    return dict(cfg)


def fetch_clip(cache: Path, spec: str) -> dict[str, Any]:
    """Download open_clip weights MODEL:TAG into the cache, the way open_clip itself would."""
    from open_clip import pretrained as pt  # start-up time: open_clip (and torch) load only for CLIP

    model, tag = clip_spec(spec)
    cfg = known_clip_weights(model, tag)
    hub = bool(cfg.get("hf_hub")) and pt.has_hf_hub()
    cache_dir = cache / "hf" / "hub" if hub else cache / "clip"
    try:
        path = pt.download_pretrained(cfg, cache_dir=str(cache_dir))
    except Exception as e:
        offline = (
            " (HF_HUB_OFFLINE=1 is set: unset it)" if os.environ.get("HF_HUB_OFFLINE", "0") not in ("", "0") else ""
        )
        raise BackendError(
            f"could not download open_clip weights {model}:{tag} ({type(e).__name__}: "
            f"{str(e).splitlines()[0] if str(e) else ''}){offline}; run prefetch where there is "
            "internet"
        ) from None
    return {
        "model": model,
        "tag": tag,
        "path": str(path),
        "source": "hf_hub" if hub else "url",
        "bytes": _size(Path(path)),
    }


def prefetch(
    cache: Path,
    *,
    clip: Sequence[str],
    platform: str = "CloudRendering",
    commit: str | None = None,
    with_ai2thor: bool = True,
    say: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Fill ``cache`` and write ``cache/prefetch.json``; returns that record."""
    # Refuse every bad value before the cache folder is made and before the first (long) download.
    if with_ai2thor and platform not in PLATFORMS:
        raise ConfigError(f"--ai2thor-platform {platform!r} is not one of {', '.join(PLATFORMS)}")
    for spec in clip:
        known_clip_weights(*clip_spec(spec))
    if commit is None:
        from ai2thor import _builds  # start-up time: ai2thor loads only for the AI2-THOR backend

        commit = str(_builds.COMMIT_ID)
    commit_id(commit)
    folder_target(cache, "--cache")
    try:
        cache.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"cannot create --cache {cache} ({e.strerror or e}); choose another folder") from None
    record: dict[str, Any] = {"created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"), "clip": []}
    if with_ai2thor:
        say(f"prefetch: AI2-THOR {platform} build {commit} ...")
        record["ai2thor"] = fetch_ai2thor(cache, platform, commit)
        say(
            f"prefetch: AI2-THOR build in {record['ai2thor']['path']}"
            + (" (already cached)" if record["ai2thor"]["cached"] else "")
        )
    for spec in clip:
        say(f"prefetch: open_clip {spec} ...")
        record["clip"].append(fetch_clip(cache, spec))
        say(f"prefetch: {spec} in {record['clip'][-1]['path']}")
    atomic_write_json(cache / "prefetch.json", record)
    return record
