"""colman: collaborative multi-agent visual navigation (the FurnLift task of the COLMAN paper).

For researchers with their own trainer: ``colman.make_env(scenes="living-train", backend="embedded", dynamic=True,
size=84)`` returns a PettingZoo ParallelEnv (see docs/library.md). It is imported on first use, so ``import colman``
stays cheap.
"""

from __future__ import annotations

from typing import Any

__version__ = "0.2.0"

__all__ = ["__version__", "make_env"]


def make_env(*args: Any, **kwargs: Any) -> Any:
    """A FurnLift PettingZoo ParallelEnv in one line; see :func:`colman.tasks.env.make_env` for the arguments."""
    from colman.tasks.env import make_env as _make_env  # start-up time: import colman stays cheap

    return _make_env(*args, **kwargs)
