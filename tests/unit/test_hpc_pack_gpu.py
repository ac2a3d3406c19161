"""A bundle packed with GPUs trains on them: its train jobs run the batched learner on CUDA, one rank per GPU in
train-multinode.sbatch; a CPU-only bundle keeps colman train's default (the hogwild workers).

The job scripts run here with COLMAN_NO_CONTAINER=1 and a stand-in colman that writes down the arguments it got
(and stand-ins for srun and scontrol), so what is checked is the command line the job really starts.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from colman.cli.app import main
from colman.config.hpc import HpcConfig
from colman.errors import ConfigError
from colman.hpc.pack import Bundle, write_bundle

STAND_INS = {
    # the arguments, one per line
    "colman": '#!/bin/bash\nprintf "%s\\n" "$@" > "$ARGS_FILE"\n',
    # srun [--options] CMD...: run CMD
    "srun": '#!/bin/bash\nwhile [ "${1#--}" != "$1" ]; do shift; done\nexec "$@"\n',
    # scontrol show hostnames: this host; show job: nothing (no log to copy)
    "scontrol": '#!/bin/bash\n[ "$2" = hostnames ] && echo localhost\nexit 0\n',
}


@pytest.fixture(scope="module")
def gpu_bundle(tmp_path_factory: pytest.TempPathFactory) -> Bundle:
    out = tmp_path_factory.mktemp("gpu") / "bundle"
    return write_bundle(HpcConfig(out=str(out), partition="gpu", gpus=2, nodes=1, time="01:00:00"))


@pytest.fixture(scope="module")
def cpu_bundle(tmp_path_factory: pytest.TempPathFactory, gpu_bundle: Bundle) -> Bundle:
    wheel = next(gpu_bundle.dir.glob("wheels/colman-*.whl"))  # the same colman: no second wheel build
    out = tmp_path_factory.mktemp("cpu") / "bundle"
    return write_bundle(HpcConfig(out=str(out), gpus=0, nodes=1, time="01:00:00", wheel=str(wheel)))


def job_argv(bundle: Bundle, job: str, args: list[str], tmp_path: Path) -> list[str]:
    """The arguments the job script hands to colman."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir(exist_ok=True)
    for name, text in STAND_INS.items():
        (bin_dir / name).write_text(text)
        (bin_dir / name).chmod(0o755)
    args_file = tmp_path / "args.txt"
    env = {k: v for k, v in os.environ.items() if not k.startswith("SLURM_")}
    env.update(
        PATH=f"{bin_dir}:{env['PATH']}", ARGS_FILE=str(args_file), COLMAN_BUNDLE=str(bundle.dir),
        COLMAN_NO_CONTAINER="1", COLMAN_BIN=str(bin_dir / "colman"), COLMAN_RUNS_DIR=str(tmp_path / "runs"),
        COLMAN_CACHE=str(tmp_path / "cache"), COLMAN_DATA_DIR=str(tmp_path / "data"),
    )  # fmt: skip
    proc = subprocess.run(["bash", str(bundle.dir / f"jobs/{job}.sbatch"), *args], capture_output=True, text=True,
                          env=env, timeout=60)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return args_file.read_text().splitlines()


def test_gpu_bundle_trains_with_the_batched_learner_on_cuda(gpu_bundle: Bundle, tmp_path: Path) -> None:
    argv = job_argv(gpu_bundle, "train", ["--episodes", "5"], tmp_path)
    runs = str(tmp_path / "runs")
    assert argv == ["train", "--runs-dir", runs, "--name", "train-local", "--trainer", "batched", "--device", "cuda",
                    "--no-progress", "--episodes", "5"]  # fmt: skip


def test_the_users_options_come_last_and_win(gpu_bundle: Bundle, tmp_path: Path) -> None:
    argv = job_argv(gpu_bundle, "train", ["--trainer", "hogwild", "--device", "cpu"], tmp_path)
    assert argv[-4:] == ["--trainer", "hogwild", "--device", "cpu"] and argv.index("batched") < argv.index("hogwild")
    # and colman takes the last of a repeated option: the hogwild trainer on the CPU
    cmd = ["train", "--trainer", "batched", "--device", "cuda", "--trainer", "hogwild", "--device", "cpu"]
    assert main([*cmd, "--print-config"]) == 0


def test_gpu_multinode_runs_one_rank_per_gpu_on_cuda(gpu_bundle: Bundle, tmp_path: Path) -> None:
    script = (gpu_bundle.dir / "jobs/train-multinode.sbatch").read_text()
    assert "#SBATCH --ntasks-per-node=2" in script and "#SBATCH --gres=gpu:2" in script
    argv = job_argv(gpu_bundle, "train-multinode", ["--episodes", "5"], tmp_path)
    assert argv[:2] == ["train", "--distributed"]
    assert argv[-5:] == ["--device", "cuda", "--no-progress", "--episodes", "5"] and "--trainer" not in argv


def test_cpu_bundle_keeps_the_hogwild_trainer(cpu_bundle: Bundle, tmp_path: Path) -> None:
    argv = job_argv(cpu_bundle, "train", ["--episodes", "5"], tmp_path)
    assert "--trainer" not in argv and "--device" not in argv and argv[-3:] == ["--no-progress", "--episodes", "5"]
    argv = job_argv(cpu_bundle, "train-multinode", [], tmp_path)
    assert argv[:2] == ["train", "--distributed"] and "--device" not in argv


def test_readme_says_how_the_train_jobs_train(gpu_bundle: Bundle, cpu_bundle: Bundle) -> None:
    gpu = (gpu_bundle.dir / "README.md").read_text()
    assert "runs the batched learner on the GPU" in gpu and "`colman train --trainer batched --device cuda`" in gpu
    assert "one rank per GPU (2 per node)" in gpu and "--trainer hogwild --device cpu" in gpu
    cpu = (cpu_bundle.dir / "README.md").read_text()
    assert "hogwild A3C" in cpu and "--trainer batched" not in cpu and "--device cuda" not in cpu


@pytest.mark.parametrize(("gpus", "tasks", "ok"), [(2, 3, False), (2, 1, False), (2, 2, True), (2, 0, True),
                                                   (0, 3, True)])  # fmt: skip
def test_gpu_bundles_run_one_rank_per_gpu(gpus: int, tasks: int, ok: bool) -> None:
    if ok:
        assert HpcConfig(gpus=gpus, tasks_per_node=tasks).ranks_per_node == (tasks or max(gpus, 1))
        return
    with pytest.raises(ConfigError, match=f"one rank per GPU; drop --tasks-per-node or pass --tasks-per-node {gpus}"):
        HpcConfig(gpus=gpus, tasks_per_node=tasks)


def test_cli_refuses_more_ranks_than_gpus_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["hpc-pack", "--out", str(tmp_path / "b"), "--gpus", "1", "--tasks-per-node", "4"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "one rank per GPU" in err[0]
    assert not (tmp_path / "b").exists()
