"""colman chooses its own native thread counts, whatever OMP_NUM_THREADS says (colman.threads)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from colman import threads


def _python(code: str, **env: str) -> str:
    full = {**os.environ, **env}
    r = subprocess.run([sys.executable, "-c", code], env=full, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip()


def test_the_console_script_pins_every_thread_variable_before_torch_loads():
    code = (
        "import os, sys\n"
        "sys.argv = ['colman', '--version']\n"
        "from colman.cli.app import main\n"
        "try:\n    main()\nexcept SystemExit:\n    pass\n"
        "import torch\n"
        "print(os.environ['OMP_NUM_THREADS'], os.environ['OPENBLAS_NUM_THREADS'], torch.get_num_threads())\n"
    )
    out = _python(code, OMP_NUM_THREADS="2", OPENBLAS_NUM_THREADS="2").splitlines()[-1]
    assert out == "1 1 1"


def test_evaluation_sets_one_torch_thread_even_where_torch_was_loaded_with_more():
    code = (
        "import torch\n"
        "torch.set_num_threads(2)\n"
        "from colman.config import SimConfig, TaskConfig\n"
        "from colman.evaluation.evaluator import evaluate\n"
        "from colman.tasks.env import FurnLiftEnv\n"
        "from colman.tasks.episode_sets import fixed_episodes\n"
        "import tempfile\n"
        "task = TaskConfig(scenes='FloorPlan221', max_agent_steps=4)\n"
        "env = FurnLiftEnv(SimConfig(), task, frames=False)\n"
        "eps, _ = fixed_episodes(env.task, ['FloorPlan221'], 1, cache_dir=tempfile.mkdtemp())\n"
        "evaluate('random', eps, SimConfig(), task, env=env)\n"
        "print(torch.get_num_threads())\n"
    )
    assert _python(code, OMP_NUM_THREADS="2").splitlines()[-1] == "1"


@pytest.mark.parametrize(
    ("env", "cpus", "want"),
    [({}, 8, 8), ({"LOCAL_WORLD_SIZE": "4"}, 8, 2), ({"LOCAL_WORLD_SIZE": "16"}, 8, 1),
     ({"SLURM_CPUS_PER_TASK": "3"}, 8, 3), ({"SLURM_CPUS_PER_TASK": "12"}, 8, 8)],
)  # fmt: skip
def test_a_distributed_rank_gets_its_share_of_the_cpus(monkeypatch, env, cpus, want):
    for name in ("LOCAL_WORLD_SIZE", "SLURM_CPUS_PER_TASK"):
        monkeypatch.delenv(name, raising=False)
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    monkeypatch.setattr(threads, "available_cpus", lambda: cpus)
    assert threads.threads_for("rank") == want


def test_single_threaded_roles():
    assert {threads.threads_for(r) for r in ("eval", "worker", "validation", "collect", "train")} == {1}
