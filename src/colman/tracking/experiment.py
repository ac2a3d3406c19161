"""An optional experiment tracker beside TensorBoard: Weights & Biases, offline by default.

``--tracker wandb`` (the ``colman[wandb]`` extra) sends the run's configuration (every ``section.field``) and each
logged metric row to a wandb run kept in the run directory (``RUN_DIR/wandb/``). It runs in wandb's offline mode
unless ``WANDB_MODE`` says otherwise, so it needs no account or network; ``wandb sync RUN_DIR/wandb/offline-run-*``
uploads it later. metrics.jsonl and TensorBoard stay the record of the run: a tracker that fails to start is an
error before the job does any work, and one that fails later loses only its own copy.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from colman.errors import ConfigError

TRACKERS = ("none", "wandb")


class WandbTracker:
    """One wandb run mirroring a colman run's config and metric rows."""

    def __init__(self, run_dir: Path, kind: str, hparams: Mapping[str, Any], *, resumed: bool = False) -> None:
        try:
            import wandb  # optional dependency: the wandb extra (--tracker wandb)
        except ImportError:
            raise ConfigError(
                "--tracker wandb needs the wandb package: pip install -c constraints.txt 'colman[wandb]'"
            ) from None
        os.environ.setdefault("WANDB_SILENT", "true")
        mode = os.environ.get("WANDB_MODE") or "offline"
        self._run = wandb.init(
            project=os.environ.get("WANDB_PROJECT") or "colman",
            name=run_dir.name,
            dir=str(run_dir),
            job_type=kind,
            config={k: v for k, v in hparams.items() if v is not None},
            mode=mode,  # type: ignore[arg-type]
            resume="allow" if resumed else None,
            id=_run_id(run_dir) if resumed else None,
        )
        self._last_step = -1

    def log(self, step: int, metrics: Mapping[str, float]) -> None:
        step = max(int(step), self._last_step)  # wandb drops rows whose step goes back (a resumed run's rewind)
        self._run.log(dict(metrics), step=step)
        self._last_step = step

    def close(self) -> None:
        import wandb  # optional dependency: the wandb extra (--tracker wandb)

        self._run.finish()
        wandb.teardown()  # stop wandb's service process: its record file is complete when the job ends


def _run_id(run_dir: Path) -> str | None:
    """The id of the wandb run a resumed colman run started (its offline folder's suffix), to continue it."""
    found = sorted((run_dir / "wandb").glob("offline-run-*-*")) + sorted((run_dir / "wandb").glob("run-*-*"))
    return found[-1].name.rsplit("-", 1)[-1] if found else None


def make_tracker(name: str, run_dir: Path, kind: str, hparams: Mapping[str, Any], *, resumed: bool = False) -> Any:
    """The tracker ``name`` (None for "none")."""
    if name == "none":
        return None
    if name == "wandb":
        return WandbTracker(run_dir, kind, hparams, resumed=resumed)
    raise ConfigError(f"unknown tracker {name!r}; use one of {', '.join(TRACKERS)}")
