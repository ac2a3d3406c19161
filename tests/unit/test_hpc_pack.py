"""The bundle hpc-pack writes: container definition, job scripts, prefetch/copy scripts, wheel, tarball."""

from __future__ import annotations

import json
import os
import re
import shutil
import stat
import subprocess
import tarfile
import zipfile
from pathlib import Path

import pytest

from colman.config.hpc import HpcConfig
from colman.hpc.pack import Bundle, ai2thor_commit, write_bundle

SCRIPTS = (
    "prefetch.sh",
    "copy.sh",
    "jobs/collect.sbatch",
    "jobs/finetune-clip.sbatch",
    "jobs/train.sbatch",
    "jobs/eval.sbatch",
    "jobs/train-multinode.sbatch",
)


@pytest.fixture(scope="module")
def bundle(tmp_path_factory: pytest.TempPathFactory) -> Bundle:
    out = tmp_path_factory.mktemp("pack") / "bundle"
    cfg = HpcConfig(
        out=str(out),
        partition="gpu",
        account="proj1",
        gpus=2,
        time="12:00:00",
        nodes=3,
        cpus=6,
        mem="48G",
        modules=["apptainer/1.3.4", "cuda/12.4"],
        binds=["/scratch/data:/data:ro"],
        collect_tasks=5,
        clip=["ViT-B-32:openai", "ViT-B-16:openai"],
        remote="me@hpc.example:/scratch/me",
    )
    return write_bundle(cfg)


def _sections(text: str) -> dict[str, str]:
    parts = re.split(r"^(%\w+)\s*$", text, flags=re.M)
    return {parts[i]: parts[i + 1] for i in range(1, len(parts) - 1, 2)}


def test_bundle_files(bundle: Bundle) -> None:
    assert bundle.dir.is_dir() and bundle.tarball.is_file()
    for rel in (*SCRIPTS, "colman.def", "README.md", "constraints.txt", "colman-bundle.json"):
        assert rel in bundle.files, rel
    for folder in ("logs", "runs", "cache"):
        assert (bundle.dir / folder).is_dir()
    for rel in SCRIPTS:
        assert os.stat(bundle.dir / rel).st_mode & stat.S_IXUSR, rel
    manifest = json.loads((bundle.dir / "colman-bundle.json").read_text())
    assert manifest["options"]["partition"] == "gpu" and manifest["ai2thor_commit"] == ai2thor_commit()


def test_tarball_matches_folder(bundle: Bundle) -> None:
    with tarfile.open(bundle.tarball) as tar:
        members = {m.name: m for m in tar.getmembers()}
    for rel in bundle.files:
        assert f"bundle/{rel}" in members, rel
    assert members["bundle/jobs/train.sbatch"].mode & 0o100
    # jobs/logs -> ../logs: SLURM's log lands in logs/ also when sbatch is run from inside jobs/
    assert members["bundle/jobs/logs"].issym() and members["bundle/jobs/logs"].linkname == "../logs"
    assert (bundle.dir / "jobs" / "logs").resolve() == (bundle.dir / "logs").resolve()


def test_def_file_structure(bundle: Bundle) -> None:
    text = (bundle.dir / "colman.def").read_text()
    header = text.split("%", 1)[0]
    assert re.search(r"^Bootstrap: docker$", header, re.M) and re.search(r"^From: debian:bookworm-slim$", header, re.M)
    sec = _sections(text)
    assert {"%labels", "%files", "%environment", "%post", "%runscript", "%test", "%help"} <= set(sec)
    wheel = next(f for f in bundle.files if f.startswith("wheels/"))
    whl_name = Path(wheel).name
    assert f"{wheel} /opt/colman/wheels/{whl_name}" in sec["%files"]
    assert "constraints.txt /opt/colman/constraints.txt" in sec["%files"]
    post = sec["%post"]
    assert f"pip install --no-cache-dir -c /opt/colman/constraints.txt /opt/colman/wheels/{whl_name}" in post
    assert "libvulkan1" in post and "nvidia_icd.json" in post
    assert re.search(r"exec \S*colman \"\$@\"", sec["%runscript"])
    assert "org.colman.ai2thor-commit " + ai2thor_commit() in sec["%labels"]


def test_wheel_is_this_checkout(bundle: Bundle) -> None:
    wheel = bundle.dir / next(f for f in bundle.files if f.startswith("wheels/"))
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
    assert "colman/hpc/pack.py" in names and "colman/hpc/templates/train.sbatch" in names
    assert not any("__pycache__" in n for n in names)


def test_constraints_pin_torch(bundle: Bundle) -> None:
    lines = (bundle.dir / "constraints.txt").read_text().splitlines()
    assert "torch==2.14.1" in lines and "torchvision==0.29.1" in lines
    assert not any(ln.lower().startswith("colman==") for ln in lines)
    assert not any("+" in ln for ln in lines if not ln.startswith("#"))  # no local version labels


def test_scripts_parse(bundle: Bundle) -> None:
    for rel in SCRIPTS:
        proc = subprocess.run(["bash", "-n", str(bundle.dir / rel)], capture_output=True, text=True)
        assert proc.returncode == 0, f"{rel}: {proc.stderr}"


@pytest.mark.skipif(
    shutil.which("shellcheck") is None, reason="shellcheck is not installed (apt-get install shellcheck)"
)
def test_scripts_pass_shellcheck(bundle: Bundle) -> None:
    proc = subprocess.run(
        ["shellcheck", "-s", "bash", *(str(bundle.dir / r) for r in SCRIPTS)], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stdout


def test_job_scripts_carry_options(bundle: Bundle) -> None:
    train = (bundle.dir / "jobs/train.sbatch").read_text()
    for line in (
        "#SBATCH --partition=gpu",
        "#SBATCH --account=proj1",
        "#SBATCH --gres=gpu:2",
        "#SBATCH --mem=48G",
        "#SBATCH --time=12:00:00",
        "#SBATCH --requeue",
        "#SBATCH --signal=B:USR1@120",
        "#SBATCH --cpus-per-task=6",
        "MODULES=(apptainer/1.3.4 cuda/12.4)",
        "EXTRA_BINDS=(/scratch/data:/data:ro)",
        "USE_GPU=1",
        "HF_HUB_OFFLINE=1",
    ):
        assert line in train, line
    assert "trap 'on_signal USR1' USR1" in train and "--resume" in train
    collect = (bundle.dir / "jobs/collect.sbatch").read_text()
    assert "#SBATCH --array=0-4" in collect and 'collect "${RUN_ARGS[@]}" --seed "$SEED"' in collect
    multi = (bundle.dir / "jobs/train-multinode.sbatch").read_text()
    assert "#SBATCH --nodes=3" in multi and "#SBATCH --ntasks-per-node=2" in multi
    assert "scontrol show hostnames" in multi and "srun" in multi and "train --distributed" in multi
    assert "MASTER_PORT" in multi


def test_prefetch_and_copy(bundle: Bundle) -> None:
    prefetch = (bundle.dir / "prefetch.sh").read_text()
    assert f"--ai2thor-commit {ai2thor_commit()}" in prefetch
    assert "CLIP_ARGS=(--clip ViT-B-32:openai --clip ViT-B-16:openai)" in prefetch
    copy = (bundle.dir / "copy.sh").read_text()
    assert "DEST=${1:-me@hpc.example:/scratch/me}" in copy and "rsync" in copy
    readme = (bundle.dir / "README.md").read_text()
    assert "| partition | gpu |" in readme and "apptainer build colman.sif colman.def" in readme


def test_copy_refuses_option_like_destination(bundle: Bundle) -> None:
    proc = subprocess.run(["bash", str(bundle.dir / "copy.sh"), "-e sh x:y"], capture_output=True, text=True)
    assert proc.returncode == 2 and "looks like an option" in proc.stderr


def test_job_outside_bundle_fails_clearly(bundle: Bundle, tmp_path: Path) -> None:
    env = {**os.environ, "COLMAN_BUNDLE": str(tmp_path)}
    proc = subprocess.run(["bash", str(bundle.dir / "jobs/train.sbatch")], capture_output=True, text=True, env=env)
    assert proc.returncode == 2 and "not a colman bundle" in proc.stderr


def test_container_mode_without_apptainer_fails_clearly(bundle: Bundle, tmp_path: Path) -> None:
    """With the container (the default) on a machine without apptainer: one clear line, exit 2."""
    env = {k: v for k, v in os.environ.items() if k not in ("COLMAN_NO_CONTAINER",)}
    env.update(
        COLMAN_BUNDLE=str(bundle.dir),
        PATH="/usr/bin:/bin",
        COLMAN_RUNS_DIR=str(tmp_path / "runs"),
        COLMAN_CACHE=str(tmp_path / "cache"),
    )
    # Only meaningful where no container runtime is installed.
    if shutil.which("apptainer", path=env["PATH"]) or shutil.which("singularity", path=env["PATH"]):
        pytest.skip("a container runtime is installed here")
    script = bundle.dir / "jobs/eval.sbatch"
    text = script.read_text().replace("MODULES=(apptainer/1.3.4 cuda/12.4)", "MODULES=()")
    local = tmp_path / "eval.sbatch"
    local.write_text(text)
    proc = subprocess.run(["bash", str(local)], capture_output=True, text=True, env=env)
    assert proc.returncode == 2 and "neither apptainer nor singularity" in proc.stderr


@pytest.mark.parametrize(
    "job, args, needle",
    [
        ("train", ["--episodes", "5", "--name", "mine"], "COLMAN_RUN_NAME"),
        ("train", ["--name=mine"], "COLMAN_RUN_NAME"),
        ("train", ["--resume", "old"], "COLMAN_RUN_NAME"),
        ("eval", ["--runs-dir", "/elsewhere"], "COLMAN_RUNS_DIR"),
        ("collect", ["--seed", "5"], "COLMAN_SEED"),
        ("collect", ["--out", "data/x"], "COLMAN_DATA_DIR"),
        ("train-multinode", ["--name", "x"], "COLMAN_RUN_NAME"),
    ],
)
def test_job_refuses_options_it_sets_itself(
    bundle: Bundle, tmp_path: Path, job: str, args: list[str], needle: str
) -> None:
    """`sbatch jobs/train.sbatch --name mine` ran once and then failed on its requeue ("run mine exists"), and
    `collect.sbatch --seed 5` gave every array task the same seed (identical shards): both are refused at once."""
    env = {**os.environ, "COLMAN_BUNDLE": str(bundle.dir), "COLMAN_NO_CONTAINER": "1", "COLMAN_BIN": "/bin/true"}
    env.update(COLMAN_RUNS_DIR=str(tmp_path / "runs"), COLMAN_DATA_DIR=str(tmp_path / "data"))
    text = (bundle.dir / f"jobs/{job}.sbatch").read_text().replace("MODULES=(apptainer/1.3.4 cuda/12.4)", "MODULES=()")
    local = tmp_path / "job.sbatch"
    local.write_text(text)
    proc = subprocess.run(["bash", str(local), *args], capture_output=True, text=True, env=env, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert "colman-job: error:" in proc.stderr and needle in proc.stderr
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())


def test_an_interrupt_just_after_the_staging_folder_is_made_leaves_nothing(tmp_path, monkeypatch):
    """A SIGTERM (KeyboardInterrupt) that lands the moment the staging folder exists, before any cleanup could be
    armed: the folder must still go (the pack used to leave `.bundle.*.partial` behind)."""
    real_mkdir = os.mkdir

    def mkdir_then_interrupt(path, *args, **kwargs):  # noqa: ANN001, ANN002, ANN003
        real_mkdir(path, *args, **kwargs)
        if str(path).endswith(".partial"):
            raise KeyboardInterrupt

    monkeypatch.setattr(os, "mkdir", mkdir_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        write_bundle(HpcConfig(out=str(tmp_path / "bundle")))
    assert list(tmp_path.iterdir()) == []
