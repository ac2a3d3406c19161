"""``colman train --distributed`` as a 2-task SLURM job: hpc-pack's train-multinode.sbatch on the local cluster
(tests/slurm_cluster.py), colman from PATH (COLMAN_NO_CONTAINER=1), the toy problem, gloo."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from colman.config.hpc import HpcConfig
from colman.hpc.pack import write_bundle
from colman.rl.checkpoint import load_checkpoint
from colman.tracking.logger import read_metrics
from slurm_cluster import SlurmCluster, slurm  # noqa: F401  (the fixture)

pytestmark = pytest.mark.slurm

COLMAN = str(Path(sys.executable).with_name("colman"))


def test_multinode_job_trains_two_ranks_and_rank_0_writes_the_run(slurm: SlurmCluster, tmp_path: Path) -> None:  # noqa: F811
    if slurm.cpus < 2:
        pytest.skip(f"the local cluster has {slurm.cpus} CPU; two tasks need two")
    bundle = write_bundle(HpcConfig(out=str(tmp_path / "bundle"), gpus=0, cpus=1, time="00:10:00", nodes=1,
                                    tasks_per_node=2))  # fmt: skip
    toy = tmp_path / "toy.toml"
    toy.write_text('[train]\nproblem = "toy"\nlr = 0.001\n')
    args = ["--config", str(toy), "--episodes", "8", "--serial", "--checkpoint-every", "4", "--log-every", "2",
            "--val-every", "0", "--no-emissions"]  # fmt: skip
    env = {"COLMAN_NO_CONTAINER": "1", "COLMAN_BIN": COLMAN, "HF_HUB_OFFLINE": "1", "COLMAN_DIST_BACKEND": "gloo"}
    job = slurm.sbatch("jobs/train-multinode.sbatch", *args, cwd=bundle.dir, env=env)
    (rec,) = slurm.wait(job, timeout=400)
    out = bundle.dir / "logs" / f"colman-train-mn-{job}.out"
    log = out.read_text(errors="replace") if out.is_file() else "(no log)"
    assert rec["JobState"] == "COMPLETED", log
    flat = "".join(log.split())
    assert flat.count("trainingrun") == 1 and "on2rank(s)(slurm,gloo" in flat, log  # rank 0 alone speaks
    run = bundle.dir / "runs" / f"train-{job}"
    ck = load_checkpoint(run)
    assert ck["counters"]["episodes"] == 8
    ranks = ck["distributed"]
    assert (ranks["world_size"], ranks["base"], ranks["rank_episodes"]) == (2, 0, [4, 4])
    described = json.loads((run / "config.json").read_text())["distributed"]
    assert described == {"world_size": 2, "backend": "gloo", "launcher": "slurm"}
    assert [r["step"] for r in read_metrics(run) if "train/success" in r] == [2, 4, 6, 8]
