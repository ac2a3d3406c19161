"""The README's CPU-only install route pins the same torch and torchvision as constraints.txt (the CPU builds of
them), and says what the default install costs."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_the_cpu_route_installs_the_pinned_versions():
    pins = dict(re.findall(r"^(torch|torchvision)==(\S+)$", (ROOT / "constraints.txt").read_text(), flags=re.M))
    readme = (ROOT / "README.md").read_text()
    (line,) = [x for x in readme.splitlines() if "download.pytorch.org/whl/cpu" in x and "pip install" in x]
    assert set(re.findall(r"(torch|torchvision)==(\S+)\+cpu", line)) == set(pins.items()), (line, pins)
    assert "nvidia-*" in readme and "GB" in readme[: readme.index(line)]  # why: the size of the default install
