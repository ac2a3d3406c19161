"""Validation of every value hpc-pack puts into a script, and the quoting behind it."""

from __future__ import annotations

import subprocess

import pytest

from colman.config import hpc_validate as v
from colman.config.hpc import HpcConfig
from colman.errors import ConfigError
from colman.hpc.render import fill, quote_words, sbatch_header


@pytest.mark.parametrize(
    ("text", "seconds"), [("24:00:00", 86400), ("00:10:00", 600), ("1-02:03:04", 93784), ("100:00:00", 360000)]
)
def test_time_limit_seconds(text: str, seconds: int) -> None:
    assert v.time_limit(text) == seconds


@pytest.mark.parametrize("text", ["24:00", "1:60:00", "00:00:61", "-1:00:00", "00:00:00", "1h", "10:00:00; id", ""])
def test_time_limit_refused(text: str) -> None:
    with pytest.raises(ConfigError, match="--time"):
        v.time_limit(text)


@pytest.mark.parametrize("value", ["gpu; rm -rf ~", "gpu rm", "$(id)", "gpu`id`", "-p", "a'b", ""])
def test_partition_injection_refused(value: str) -> None:
    with pytest.raises(ConfigError, match="--partition"):
        HpcConfig(partition=value)


def test_partition_lists_and_names_accepted() -> None:
    cfg = HpcConfig(partition="gpu,a100-80g", account="proj_ab.1")
    assert cfg.partition == "gpu,a100-80g" and cfg.account == "proj_ab.1"
    with pytest.raises(ConfigError, match="--account"):
        HpcConfig(account="a,b")


def test_negative_gpus_and_short_time_refused() -> None:
    with pytest.raises(ConfigError, match="--gpus >= 0"):
        HpcConfig(gpus=-1)
    with pytest.raises(ConfigError, match="--signal-secs"):
        HpcConfig(time="00:01:00", signal_secs=120)


@pytest.mark.parametrize("spec", ["/data:/data", "/scratch/me:/mnt/s:ro", "/a/b_c.d:/e+f:rw"])
def test_bind_accepted(spec: str) -> None:
    assert v.bind_spec(spec) == spec


@pytest.mark.parametrize(
    "spec", ["data:/data", "/data", "/a:/b:rx", "/a b:/c", "/a:/b:ro:x", "/$(id):/x", "/a,/b:/c", "/a/../etc:/x"]
)
def test_bind_refused(spec: str) -> None:
    with pytest.raises(ConfigError, match="--bind"):
        v.bind_spec(spec)


def test_module_clip_remote_image() -> None:
    assert v.module_name("cuda/12.4") == "cuda/12.4"
    for bad in ("cuda 12", "x;y", "../x", "$X"):
        with pytest.raises(ConfigError, match="--module"):
            v.module_name(bad)
    assert v.clip_spec("ViT-B-32:openai") == ("ViT-B-32", "openai")
    for bad in ("ViT-B-32", "a:b:c", ":openai", "x;y:z"):
        with pytest.raises(ConfigError, match="--clip"):
            v.clip_spec(bad)
    assert v.remote("me@login.hpc.example.org:/scratch/me/colman").startswith("me@")
    for bad in ("host", "-e sh:x", "me@host:/a b", "me@host:$(id)"):
        with pytest.raises(ConfigError, match="--remote"):
            v.remote(bad)
    assert v.image_ref("docker://nvidia/vulkan:1.3-470")
    with pytest.raises(ConfigError, match="--base-image"):
        v.image_ref("docker://x; id")


def test_quoted_words_are_inert_in_bash(tmp_path) -> None:
    """Even a value that got past validation could not run: the array literal keeps it as one word."""
    marker = tmp_path / "pwned"
    words = ["a; touch " + str(marker), f"$(touch {marker})", "`touch " + str(marker) + "`", "it's"]
    script = f"A=({quote_words(words)}); printf '%s\\n' \"${{A[@]}}\""
    out = subprocess.run(["bash", "-c", script], capture_output=True, text=True, check=True).stdout
    assert out.splitlines() == words
    assert not marker.exists()


def test_sbatch_header_from_options() -> None:
    cfg = HpcConfig(partition="gpu", account="acc", gpus=2, time="2-00:00:00", mem="64G", cpus=16, signal_secs=300)
    header = sbatch_header(cfg, "train").splitlines()
    assert "#SBATCH --partition=gpu" in header and "#SBATCH --account=acc" in header
    assert "#SBATCH --gres=gpu:2" in header and "#SBATCH --mem=64G" in header
    assert "#SBATCH --time=2-00:00:00" in header and "#SBATCH --cpus-per-task=16" in header
    assert "#SBATCH --requeue" in header and "#SBATCH --signal=B:USR1@300" in header
    cpu = sbatch_header(HpcConfig(gpus=0), "collect", array=8).splitlines()
    assert not any("gres" in ln or "partition" in ln for ln in cpu)
    assert "#SBATCH --array=0-7" in cpu and "#SBATCH --output=logs/%x-%A_%a.out" in cpu


def test_fill_needs_every_placeholder() -> None:
    assert fill("a @@X@@ b @@Y_1@@", {"X": "1", "Y_1": "2"}) == "a 1 b 2"
    with pytest.raises(KeyError):
        fill("@@MISSING@@", {})
