"""The colman wheel and the pinned constraints that go into the container.

The wheel is built from the checkout colman runs from (its working tree as it is now, uncommitted edits
included: the bundle records the git state next to it). We copy the files a wheel needs into a temporary
folder and call setuptools' PEP 517 hook there, so the build never writes ``build/`` or ``*.egg-info`` into a
checkout that other people are working in, and needs no network (no isolated build environment).
"""

from __future__ import annotations

import importlib.metadata
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import colman
from colman.errors import ConfigError, DataError

_MIN_SETUPTOOLS = (77,)
_COPIED = ("pyproject.toml", "README.md", "LICENSE", "LICENSE.txt", "constraints.txt")


def find_checkout() -> Path | None:
    """The source checkout colman is imported from (a folder with pyproject.toml above src/colman), if any."""
    root = Path(colman.__file__).resolve().parent.parent.parent
    return root if (root / "pyproject.toml").is_file() and (root / "src" / "colman").is_dir() else None


def _setuptools_version(python: str) -> tuple[int, ...] | None:
    probe = subprocess.run(
        [python, "-c", "import setuptools; print(setuptools.__version__)"], capture_output=True, text=True, timeout=60
    )
    if probe.returncode != 0:
        return None
    return tuple(int(x) for x in re.findall(r"\d+", probe.stdout)[:3])


def build_wheel(checkout: Path, dest: Path, *, python: str = sys.executable) -> Path:
    """Build ``colman-*.whl`` from ``checkout`` into ``dest`` with ``python``'s setuptools; return its path."""
    version = _setuptools_version(python)
    if version is None or version < _MIN_SETUPTOOLS:
        found = "no setuptools" if version is None else "setuptools " + ".".join(map(str, version))
        raise ConfigError(
            f"building the colman wheel needs setuptools>=77 in {python} (found {found}); install it "
            "with `pip install 'setuptools>=77'`, or pass --wheel FILE.whl; nothing was written"
        )
    dest.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="colman-wheel-") as tmp:
        src = Path(tmp) / "src"
        for name in _COPIED:
            if (checkout / name).is_file():
                shutil.copy2(checkout / name, src.parent / name)
        shutil.copytree(checkout / "src", src, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info"))
        out = Path(tmp) / "dist"
        proc = subprocess.run(
            [
                python,
                "-c",
                "import sys; from setuptools import build_meta as b; print(b.build_wheel(sys.argv[1]))",
                str(out),
            ],
            cwd=tmp,
            capture_output=True,
            text=True,
            timeout=600,
        )
        if proc.returncode != 0:
            last = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
            raise ConfigError(
                f"building the colman wheel from {checkout} failed: {last}; fix it or pass --wheel "
                "FILE.whl; nothing was written"
            )
        wheel = out / proc.stdout.strip().splitlines()[-1]
        target = dest / wheel.name
        shutil.copy2(wheel, target)
    return target


def check_wheel(path: Path) -> Path:
    """A prebuilt wheel given with --wheel: it must exist and be a colman wheel."""
    if not path.is_file() or not re.match(r"^colman-[^-]+-.*\.whl$", path.name):
        raise DataError(
            f"--wheel {path} is not a colman wheel file (colman-VERSION-...whl); build one with "
            "`pip wheel --no-deps .` in the checkout, or leave --wheel out; nothing was written"
        )
    return path


def pinned_constraints(checkout: Path | None) -> str:
    """constraints.txt of the checkout plus ``name==version`` of every package in this environment.

    The container then installs exactly the versions colman was run with here. Local version labels
    (``+cpu``, ``+cu130``) are dropped: they name builds from a local index, and the container installs from PyPI.
    """
    lines = ["# colman's pins (constraints.txt of the checkout)"]
    if checkout is not None and (checkout / "constraints.txt").is_file():
        lines += [
            ln
            for ln in (checkout / "constraints.txt").read_text(encoding="utf-8").splitlines()
            if ln.strip() and not ln.lstrip().startswith("#")
        ]
    pinned_here = {ln.split("==")[0].strip().lower() for ln in lines[1:] if "==" in ln}
    lines.append(f"# the environment hpc-pack ran in (Python {sys.version.split()[0]})")
    seen: set[str] = set()
    for dist in sorted(importlib.metadata.distributions(), key=lambda d: (d.metadata["Name"] or "").lower()):
        name = (dist.metadata["Name"] or "").strip()
        key = re.sub(r"[-_.]+", "-", name).lower()
        if not name or key in seen or key == "colman" or key in pinned_here:
            continue
        seen.add(key)
        lines.append(f"{name}=={dist.version.split('+')[0]}")
    return "\n".join(lines) + "\n"
