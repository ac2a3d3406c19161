"""Fill the bundle's templates (src/colman/hpc/templates/) with validated, shell-quoted values.

Placeholders are ``@@NAME@@`` (so they never collide with shell ``$`` syntax). Every placeholder of a template
must be given and every value is a string the caller has already validated (colman.config.hpc_validate) and, where
it lands in shell code, quoted with :func:`shlex.quote`. ``#SBATCH`` lines are built here from validated values
only: sbatch reads them itself, not the shell, and the patterns admit no quotes or spaces.
"""

from __future__ import annotations

import re
import shlex
from collections.abc import Iterable, Mapping
from importlib import resources

from colman.config.hpc import HpcConfig

_PLACEHOLDER = re.compile(r"@@([A-Z0-9_]+)@@")


def template(name: str) -> str:
    return (resources.files("colman.hpc") / "templates" / name).read_text(encoding="utf-8")


def fill(text: str, values: Mapping[str, str]) -> str:
    """Replace each ``@@KEY@@``; a placeholder with no value is a programming error."""

    def sub(m: re.Match[str]) -> str:
        key = m.group(1)
        if key not in values:
            raise KeyError(f"template placeholder @@{key}@@ has no value")
        return values[key]

    return _PLACEHOLDER.sub(sub, text)


def quote_words(words: Iterable[str]) -> str:
    """Words for a bash array literal ``(...)``, each shell-quoted."""
    return " ".join(shlex.quote(w) for w in words)


def sbatch_header(cfg: HpcConfig, job: str, *, nodes: int = 1, tasks_per_node: int = 1, array: int = 0) -> str:
    """The ``#SBATCH`` block of one job script."""
    lines = [f"--job-name={cfg.job_prefix}-{job}"]
    if cfg.partition:
        lines.append(f"--partition={cfg.partition}")
    if cfg.account:
        lines.append(f"--account={cfg.account}")
    lines += [f"--nodes={nodes}", f"--ntasks-per-node={tasks_per_node}", f"--cpus-per-task={cfg.cpus}"]
    if cfg.gpus > 0:
        lines.append(f"--gres=gpu:{cfg.gpus}")
    if cfg.mem:
        lines.append(f"--mem={cfg.mem}")
    lines += [
        f"--time={cfg.time}",
        "--requeue",
        f"--signal=B:USR1@{cfg.signal_secs}",
        "--open-mode=append",
        "--output=logs/%x-%A_%a.out" if array else "--output=logs/%x-%j.out",
    ]
    if array:
        lines.append(f"--array=0-{array - 1}")
    return "\n".join("#SBATCH " + ln for ln in lines)


def job_script(cfg: HpcConfig, job: str, template_name: str, values: Mapping[str, str], **header: int) -> str:
    """One job script: its template with the SBATCH block and the shared job preamble filled in."""
    common = fill(
        template("job-common.sh"),
        {
            "MODULES": quote_words(cfg.modules),
            "BINDS": quote_words(cfg.binds),
            "USE_GPU": "1" if cfg.gpus > 0 else "0",
        },
    ).rstrip("\n")
    return fill(template(template_name), {**values, "SBATCH": sbatch_header(cfg, job, **header), "COMMON": common})
