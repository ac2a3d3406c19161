"""One error family for everything a user can get wrong.

The CLI prints a ColmanError as one line (what is wrong and how to fix it) and exits with status 2;
a traceback appears only with ``--debug``. Library users can catch ``ColmanError`` as a whole.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from typing import Any


class ColmanError(Exception):
    """Base class: a problem the user can fix. The message names the problem and the fix."""

    exit_code = 2


class ConfigError(ColmanError):
    """A configuration value or file is invalid (unknown key, wrong type, out of range)."""


class RunExistsError(ColmanError):
    """A run directory already exists and would be overwritten."""


class NotBuiltError(ColmanError):
    """A capability that colman does not provide yet."""


class DataError(ColmanError):
    """An input file or dataset is missing, corrupt or of the wrong kind."""


class BackendError(ColmanError):
    """A simulator backend could not start or failed."""


class CheckpointError(ColmanError):
    """A checkpoint is missing, corrupt or does not match the requested model."""


class TrainingError(ColmanError):
    """Training cannot go on: an episode kills its worker every time, a worker never starts."""


class StoppedError(ColmanError):
    """A job stopped by Ctrl-C or SIGTERM after keeping what it had written; the message says how to continue it
    (the CLI prints it after its "interrupted" line, exit status 130 as for any interrupt)."""

    exit_code = 130


class DiskFullError(ColmanError):
    """A write found its filesystem full (or over quota): the user's disk, not colman's bug. The message names the
    folder and how many bytes the write needed; the previous version of the file is intact, no partial file left."""


def did_you_mean(word: Any, candidates: Iterable[Any]) -> str:
    """' (did you mean X?)' for the candidates close to ``word`` (case aside), else ''."""
    by_lower = {str(c).lower(): str(c) for c in candidates}
    close = difflib.get_close_matches(str(word).lower(), list(by_lower), n=3, cutoff=0.6)
    return f" (did you mean {' or '.join(by_lower[c] for c in close)}?)" if close else ""
