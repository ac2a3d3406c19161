"""Checks for every value that ends up in a generated script.

A value that reaches a job script or the container definition is first matched against a narrow pattern
here (names, times, paths, image references), and then shell-quoted where it is used. The patterns are the
first line of defence: a value such as ``gpu; rm -rf ~`` is refused with a one-line error before anything is
written, so quoting never has to make something dangerous harmless.
"""

from __future__ import annotations

import re

from colman.errors import ConfigError

# SLURM partition/account/QOS names: letters, digits, _ . + -, comma-separated lists allowed for partitions.
_SLURM_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]{0,63}$")
# Environment-module names such as cuda/12.4, Apptainer/1.3.4, GCCcore-13.2.0.
_MODULE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+/-]{0,127}$")
# An absolute path with no characters that mean something to the shell or to apptainer's --bind syntax.
_PATH = re.compile(r"^/[A-Za-z0-9_./+@%=-]{0,4095}$")
_TIME = re.compile(r"^(?:(\d{1,3})-)?(\d{1,4}):(\d{2}):(\d{2})$")
_MEM = re.compile(r"^[1-9][0-9]{0,8}[KMGT]?$")
_IMAGE = re.compile(
    r"^(?:docker|library|oras|docker-daemon)://[A-Za-z0-9][A-Za-z0-9._/:@-]{0,255}$|^/[A-Za-z0-9_./+-]{1,4095}\.sif$"
)
_CLIP_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,127}$")
_REMOTE = re.compile(
    r"^(?:[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}@)?[A-Za-z0-9][A-Za-z0-9.-]{0,252}:[A-Za-z0-9_./+~-]{0,4095}$"
)
_JOB_PREFIX = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,31}$")
_COMMIT = re.compile(r"^[0-9a-f]{7,64}$")


def _refuse(flag: str, value: str, what: str) -> ConfigError:
    return ConfigError(f"{flag} {value!r} is not {what}; nothing was written")


def slurm_name(value: str, flag: str, *, allow_list: bool = False) -> str:
    """A partition or account name (``allow_list``: a comma-separated list, as ``--partition a,b``)."""
    parts = value.split(",") if allow_list else [value]
    if not all(_SLURM_NAME.match(p) for p in parts):
        raise _refuse(
            flag, value, "a SLURM name (letters, digits and _ . + -" + (", comma-separated" if allow_list else "") + ")"
        )
    return value


def module_name(value: str) -> str:
    if not _MODULE.match(value) or ".." in value:
        raise _refuse("--module", value, "an environment-module name such as cuda/12.4 (letters, digits, _ . + - /)")
    return value


def abs_path(value: str, flag: str) -> str:
    if not _PATH.match(value) or "/../" in value + "/":
        raise _refuse(
            flag,
            value,
            "an absolute path made of letters, digits and _ . / + @ % = - (no spaces, colons, commas or ..)",
        )
    return value


def bind_spec(value: str) -> str:
    """``SRC:DST`` or ``SRC:DST:ro|rw`` with absolute paths (apptainer's --bind syntax)."""
    parts = value.split(":")
    if len(parts) == 3 and parts[2] not in ("ro", "rw") or len(parts) not in (2, 3):
        raise _refuse("--bind", value, "SRC:DST or SRC:DST:ro with absolute paths")
    abs_path(parts[0], "--bind source")
    abs_path(parts[1], "--bind destination")
    return value


def time_limit(value: str) -> int:
    """Seconds of a SLURM time limit written HH:MM:SS or D-HH:MM:SS."""
    m = _TIME.match(value)
    if not m:
        raise _refuse("--time", value, "a time limit written HH:MM:SS or D-HH:MM:SS (e.g. 24:00:00 or 2-00:00:00)")
    days, hours, minutes, seconds = (int(g) if g else 0 for g in m.groups())
    if minutes > 59 or seconds > 59:
        raise _refuse("--time", value, "a valid time (minutes and seconds must be 00-59)")
    total = ((days * 24 + hours) * 60 + minutes) * 60 + seconds
    if total <= 0:
        raise _refuse("--time", value, "a positive time limit")
    return total


def memory(value: str) -> str:
    if not _MEM.match(value):
        raise _refuse("--mem", value, "a SLURM memory size such as 32G, 500M or 16000")
    return value


def image_ref(value: str) -> str:
    if not _IMAGE.match(value):
        raise _refuse(
            "--base-image", value, "an image reference such as docker://debian:bookworm-slim or /abs/path/base.sif"
        )
    return value


def clip_spec(value: str) -> tuple[str, str]:
    """``MODEL:TAG`` (an open_clip model name and pretrained tag) -> (model, tag)."""
    model, sep, tag = value.partition(":")
    if not sep or not _CLIP_NAME.match(model) or not _CLIP_NAME.match(tag):
        raise _refuse("--clip", value, "MODEL:TAG naming open_clip weights, such as ViT-B-32:openai")
    return model, tag


def remote(value: str) -> str:
    if not _REMOTE.match(value) or value.startswith("-"):
        raise _refuse("--remote", value, "an rsync destination user@host:path (letters, digits and _ . / + ~ -)")
    return value


def job_prefix(value: str) -> str:
    if not _JOB_PREFIX.match(value):
        raise _refuse("--job-prefix", value, "a job-name prefix (a letter, then letters, digits, _ -; at most 32)")
    return value


def commit_id(value: str) -> str:
    if not _COMMIT.match(value):
        raise _refuse("--ai2thor-commit", value, "a hexadecimal git commit id")
    return value
