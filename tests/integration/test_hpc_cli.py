"""``colman hpc-pack`` / ``colman hpc-prefetch`` through the CLI: good runs, refused options, offline prefetch."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from colman.cli.app import main
from colman.config.hpc import HpcConfig
from colman.errors import ConfigError
from colman.hpc.pack import ai2thor_commit, write_bundle
from colman.hpc.prefetch import ai2thor_build_dir, fetch_ai2thor


def _one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("error: ") and "Traceback" not in err[0]
    return err[0]


def test_pack_writes_bundle(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "b"
    code = main(
        [
            "hpc-pack",
            "--out",
            str(out),
            "--gpus",
            "0",
            "--time",
            "01:00:00",
            "--module",
            "cuda/12.4",
            "--module",
            "apptainer",
            "--bind",
            "/data:/data",
        ]
    )
    assert code == 0
    assert f"wrote {out}" in capsys.readouterr().out
    manifest = json.loads((out / "colman-bundle.json").read_text())
    assert manifest["options"]["modules"] == ["cuda/12.4", "apptainer"] and manifest["options"]["gpus"] == 0
    assert (tmp_path / "b.tar.gz").is_file()
    assert "USE_GPU=0" in (out / "jobs/train.sbatch").read_text()
    assert not list(tmp_path.glob(".b.*"))  # no staging folder left


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--partition", "gpu; rm -rf ~"], "--partition"),
        (["--account", "$(id)"], "--account"),
        (["--time", "25:99:00"], "--time"),
        (["--time", "1 day"], "--time"),
        (["--gpus", "-1"], "--gpus"),
        (["--nodes", "0"], "--nodes"),
        (["--module", "cuda;id"], "--module"),
        (["--bind", "/a b:/c"], "--bind"),
        (["--mem", "lots"], "--mem"),
        (["--clip", "ViT-B-32"], "--clip"),
        (["--remote", "-oProxyCommand=x:y"], "--remote"),
    ],
)
def test_bad_options_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], needle: str) -> None:
    out = tmp_path / "b"
    assert main(["hpc-pack", "--out", str(out), *args]) == 2
    assert needle in _one_error_line(capsys)
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_misspelt_clip_weights_are_refused_before_packing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A MODEL:TAG open_clip does not know would only fail in prefetch.sh on the cluster: refused here, with a hint."""
    out = tmp_path / "b"
    assert main(["hpc-pack", "--out", str(out), "--clip", "ViT-B-32:openia"]) == 2
    line = _one_error_line(capsys)
    assert "--clip ViT-B-32:openia" in line and "did you mean ViT-B-32:openai" in line
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_existing_bundle_not_overwritten(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "b"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert main(["hpc-pack", "--out", str(out)]) == 2
    assert "already exists" in _one_error_line(capsys)
    assert (out / "keep.txt").read_text() == "mine" and sorted(p.name for p in tmp_path.iterdir()) == ["b"]


def test_config_file_section(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    conf = tmp_path / "hpc.toml"
    conf.write_text('[hpc]\npartition = "gpu; reboot"\n')
    assert main(["hpc-pack", "--config", str(conf), "--out", str(tmp_path / "b")]) == 2
    assert "--partition" in _one_error_line(capsys)


def test_missing_build_tools_is_a_clear_error(tmp_path: Path) -> None:
    """A Python without setuptools cannot build the wheel: one ConfigError naming the fix, nothing written."""
    bare = tmp_path / "bare"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(bare)], check=True, timeout=120)
    out = tmp_path / "b"
    with pytest.raises(ConfigError, match=r"needs setuptools>=77 .*--wheel"):
        write_bundle(HpcConfig(out=str(out)), python=str(bare / "bin" / "python"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bare"]


def test_prebuilt_wheel(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    fake = tmp_path / "notawheel.zip"
    fake.write_text("x")
    assert main(["hpc-pack", "--out", str(tmp_path / "b"), "--wheel", str(fake)]) == 2
    assert "not a colman wheel" in _one_error_line(capsys)


def test_prefetch_offline_fails_clearly(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    code = main(["hpc-prefetch", "--cache", str(tmp_path / "c"), "--no-ai2thor", "--clip", "ViT-B-32:openai"])
    assert code == 2
    line = _one_error_line(capsys)
    assert "could not download open_clip weights ViT-B-32:openai" in line and "HF_HUB_OFFLINE" in line
    assert not (tmp_path / "c" / "prefetch.json").exists()


def test_prefetch_refuses_unknown_weights(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["hpc-prefetch", "--cache", str(tmp_path), "--no-ai2thor", "--clip", "ViT-B-32:nosuchtag"]) == 2
    assert "ViT-B-32:nosuchtag: open_clip has no such pretrained weights" in _one_error_line(capsys)
    assert main(["hpc-prefetch", "--cache", str(tmp_path), "--clip", "x;y"]) == 2
    assert "--clip" in _one_error_line(capsys)


def test_prefetch_finds_cached_ai2thor_build(tmp_path: Path) -> None:
    """A build already in the cache (ai2thor's own layout) is recognised and not downloaded again."""
    commit = ai2thor_commit()
    build = ai2thor_build_dir(tmp_path, "CloudRendering", commit)
    build.mkdir(parents=True)
    (build / build.name).write_bytes(b"\x7fELF")
    (build / "metadata.json").write_text('{"server_types": ["FIFO"]}')
    record = fetch_ai2thor(tmp_path, "CloudRendering", commit)
    assert record["cached"] is True and record["path"] == str(build) and record["bytes"] > 0


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--ai2thor-platform", "X"], "--ai2thor-platform 'X'"),
        (["--no-ai2thor", "--clip", "ViT-B-32:openai", "--clip", "ViT-B-32:nosuchtag"], "ViT-B-32:nosuchtag"),
        (["--clip", "NoSuchModel:openai"], "NoSuchModel:openai"),
    ],
)
def test_prefetch_refuses_bad_values_before_it_writes_or_downloads(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], needle: str
) -> None:
    """Every value is checked before the cache folder is made and before the (long) AI2-THOR download starts."""
    cache = tmp_path / "c"
    assert main(["hpc-prefetch", "--cache", str(cache), *args]) == 2
    assert needle in _one_error_line(capsys)
    assert not cache.exists()


@pytest.mark.parametrize("where", ["afile", "afile/sub"])
def test_prefetch_cache_under_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str], where: str) -> None:
    (tmp_path / "afile").write_text("keep")
    assert main(["hpc-prefetch", "--cache", str(tmp_path / where), "--no-ai2thor"]) == 2
    assert "is a file" in _one_error_line(capsys)
    assert (tmp_path / "afile").read_text() == "keep"


def test_pack_out_under_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "afile").write_text("keep")
    assert main(["hpc-pack", "--out", str(tmp_path / "afile" / "bundle")]) == 2
    assert "is a file" in _one_error_line(capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]
    assert (tmp_path / "afile").read_text() == "keep"


def test_sigterm_during_pack_leaves_nothing(tmp_path: Path) -> None:
    """SIGTERM (kill, scancel) in the middle of a pack used to leave the hidden staging folder behind."""
    import signal
    import time

    proc = subprocess.Popen(
        [sys.executable, "-m", "colman.cli.app", "hpc-pack", "--out", str(tmp_path / "b")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while not list(tmp_path.glob(".b.*.partial")):
        assert proc.poll() is None and time.monotonic() < deadline, "the pack ended before its staging folder appeared"
        time.sleep(0.01)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    if proc.returncode == 0:
        pytest.skip("the pack finished before the signal arrived")
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "nothing was written" in err.strip().splitlines()[-1]
    assert list(tmp_path.iterdir()) == []
