"""rl/maths/ stays maths: none of its modules imports a process pool or torch.distributed.

``make lint``'s import-linter contract forbids the loop, the strategies, the problems, the simulator and
``multiprocessing`` in rl/maths/; it cannot name a subpackage of an external package (``torch.multiprocessing``),
so this test reads the imports of rl/maths/ itself.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import colman.rl.maths as maths

FORBIDDEN = ("torch.multiprocessing", "torch.distributed", "multiprocessing")


def imported(source: str) -> Iterator[str]:
    """Every module an import statement of ``source`` names (``from torch import multiprocessing`` included)."""
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module
            yield from (f"{node.module}.{a.name}" for a in node.names)


def forbidden(source: str) -> list[str]:
    return [m for m in imported(source) if any(m == f or m.startswith(f + ".") for f in FORBIDDEN)]


def test_the_check_sees_each_way_of_importing_a_process_pool():
    assert forbidden("import torch.multiprocessing as mp") == ["torch.multiprocessing"]
    assert forbidden("from torch import multiprocessing") == ["torch.multiprocessing"]
    assert forbidden("def f():\n    from torch.distributed import all_reduce\n") == [
        "torch.distributed",
        "torch.distributed.all_reduce",
    ]
    assert forbidden("import torch\nfrom torch import Tensor\nimport multiprocessingx") == []


def test_rl_maths_imports_no_process_pool():
    files = sorted(Path(maths.__file__).parent.glob("*.py"))
    assert {f.name for f in files} >= {"returns.py", "losses.py", "dagger.py", "gradients.py"}
    assert [(f.name, forbidden(f.read_text())) for f in files if forbidden(f.read_text())] == []
