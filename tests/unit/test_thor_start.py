"""Finding builds, checking the platform, and starting AI2-THOR under a deadline, with fake Unity executables.

The fakes are shell scripts the tests write: one never opens ai2thor's FIFO (the hang of ``fifo_server.py:140``),
one exits at once. HOME points into tmp_path, so ai2thor's ``~/.ai2thor`` (``controller.py:1183``) is the test's.
"""

from __future__ import annotations

import os
import socket
import stat
import tempfile
from pathlib import Path

import pytest

from colman.config import SimConfig
from colman.errors import BackendError
from colman.sim.thor_start import (
    ThorBuild,
    cached_build_path,
    default_commit,
    missing_requirements,
    resolve_build,
    start_controller,
)


@pytest.fixture
def home(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    (tmp_path / "home").mkdir()
    return tmp_path / "home"


@pytest.fixture
def no_network(monkeypatch):
    """Any attempt to open a network connection fails the test (ai2thor's S3 HEAD request among them)."""

    def refuse(self, address, *args, **kwargs):
        if self.family in (socket.AF_INET, socket.AF_INET6):
            raise AssertionError(f"network access to {address}")
        return real_connect(self, address, *args, **kwargs)

    real_connect = socket.socket.connect
    monkeypatch.setattr(socket.socket, "connect", refuse)
    monkeypatch.setattr(socket, "getaddrinfo", lambda *a, **k: (_ for _ in ()).throw(AssertionError("DNS lookup")))


def write_exe(path: Path, body: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("#!/bin/sh\n" + body + "\n")
    path.chmod(path.stat().st_mode | stat.S_IXUSR)
    return path


def thor_cfg(**kw) -> SimConfig:
    return SimConfig(backend="ai2thor", **kw)


def test_cache_path_follows_ai2thor_layout(home):
    commit = default_commit()
    path = cached_build_path(thor_cfg())
    name = f"thor-CloudRendering-{commit}"
    assert path == home / ".ai2thor" / "releases" / name / name
    assert cached_build_path(thor_cfg(thor_platform="x11", thor_commit="abc1234")).name == "thor-Linux64-abc1234"


def test_release_folder_and_executable_paths_are_parsed(tmp_path):
    name = "thor-Linux64-0123456789abcdef0123456789abcdef01234567"
    exe = write_exe(tmp_path / name / name, "exit 0")
    for given in (exe.parent, exe):
        build = resolve_build(thor_cfg(thor_build=str(given)))
        assert build.executable == exe and build.platform == "Linux64" and build.commit == name.split("-")[-1]
    custom = write_exe(tmp_path / "mybuild" / "AI2-THOR.x86_64", "exit 0")
    build = resolve_build(thor_cfg(thor_build=str(custom.parent)))
    assert build.executable == custom and build.platform == "CloudRendering" and build.commit is None


def test_missing_everything_is_listed_in_one_message(home):
    cfg = thor_cfg()
    missing = missing_requirements(cfg, resolve_build(cfg), find_library=lambda name: None, environ={})
    assert len(missing) == 2
    assert str(home / ".ai2thor" / "releases") in missing[0] and default_commit() in missing[0]
    assert "libvulkan1" in missing[1]
    x11 = thor_cfg(thor_platform="x11")
    missing = missing_requirements(x11, resolve_build(x11), find_library=lambda name: "libvulkan.so.1", environ={})
    assert any("X display" in m and "--thor-x-display" in m for m in missing)
    assert not any("Vulkan" in m for m in missing)


def test_gpu_mapping_tools_are_required_with_cuda_visible_devices(home):
    cfg = thor_cfg()
    build = resolve_build(cfg)
    vulkan = lambda name: "libvulkan.so.1"  # noqa: E731
    env = {"CUDA_VISIBLE_DEVICES": "1"}
    missing = missing_requirements(cfg, build, find_library=vulkan, environ=env, which=lambda tool: None)
    assert any("vulkaninfo" in m and "vulkan-tools" in m for m in missing) and any("nvidia-smi" in m for m in missing)
    found = missing_requirements(cfg, build, find_library=vulkan, environ=env, which=lambda tool: "/usr/bin/" + tool)
    unset = missing_requirements(cfg, build, find_library=vulkan, environ={}, which=lambda tool: None)
    assert found == unset == missing[:1]  # only the build itself is missing then


def test_present_build_and_platform_pass_the_check(home, tmp_path):
    cfg = thor_cfg(thor_platform="x11", thor_x_display="remotehost:0")
    exe = write_exe(cached_build_path(cfg), "exit 0")
    assert missing_requirements(cfg, resolve_build(cfg), environ={}) == []
    exe.chmod(0o644)
    assert "not an executable" in missing_requirements(cfg, resolve_build(cfg), environ={})[0]
    bad = thor_cfg(thor_platform="x11", thor_x_display=":97")  # no socket /tmp/.X11-unix/X97 in the sandbox
    if not Path("/tmp/.X11-unix/X97").exists():
        write_exe(cached_build_path(bad), "exit 0")
        assert missing_requirements(bad, resolve_build(bad), environ={}) == [
            "the X display :97 (no X server socket for it; start one or pick another)"
        ]


@pytest.mark.timeout(60)  # it refuses before any download or Unity start could begin; a hang fails here
def test_backend_without_build_fails_fast_offline(home, no_network):
    from colman.sim.thor import ThorBackend

    with pytest.raises(BackendError) as err:
        ThorBackend(thor_cfg())
    message = str(err.value)
    assert "\n" not in message and "a Unity build for commit" in message and "--backend embedded" in message
    assert not (home / ".ai2thor" / "releases").exists()  # nothing written, nothing downloaded


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie still answers kill(0); it is dead for our purposes
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


@pytest.mark.parametrize("platform", ["CloudRendering", "Linux64"])
def test_binary_that_never_connects_is_killed_at_the_deadline(home, tmp_path, platform, no_network, monkeypatch):
    fifo_root = tmp_path / "fifos"  # ai2thor makes its FIFOs in a tempfile.TemporaryDirectory (fifo_server.py:63)
    fifo_root.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(fifo_root))
    pidfile = tmp_path / "pid"
    exe = write_exe(tmp_path / "never" / "unity", f"echo $$ > {pidfile}\nexec sleep 300")
    with pytest.raises(BackendError) as err:  # the message names the deadline path: it waited, then stopped it
        start_controller(ThorBuild(exe, platform), timeout=2.0, scene="FloorPlan201", x_display=":99", agentCount=2)
    assert "did not connect within 2 s and was stopped" in str(err.value) and str(exe) in str(err.value)
    assert not _alive(int(pidfile.read_text()))
    assert list(fifo_root.iterdir()) == []  # the FIFOs and their folder were removed


@pytest.mark.timeout(120)  # far below the 600 s connect deadline: waiting for the deadline fails the test
@pytest.mark.parametrize("platform", ["CloudRendering", "Linux64"])
def test_binary_that_exits_at_once_fails_fast(home, tmp_path, platform):
    exe = write_exe(tmp_path / "crash" / "unity", "exit 3")
    with pytest.raises(BackendError) as err:
        start_controller(ThorBuild(exe, platform), timeout=600.0, scene="FloorPlan201", x_display=":99")
    assert "exited with code 3" in str(err.value)


def test_prune_releases_is_disabled(home, tmp_path):
    """ai2thor deletes all but the newest three builds in ~/.ai2thor/releases on every start; colman must not."""
    releases = home / ".ai2thor" / "releases"
    for i in range(5):
        (releases / f"thor-CloudRendering-{i:07d}").mkdir(parents=True)
    exe = write_exe(tmp_path / "crash" / "unity", "exit 3")
    with pytest.raises(BackendError):
        start_controller(ThorBuild(exe, "Linux64"), timeout=10.0, scene="FloorPlan201", x_display=":99")
    assert len(list(releases.iterdir())) == 5


def test_gpu_mapping_tools_are_required_on_x11_too(home):
    """ai2thor runs vulkaninfo and nvidia-smi whenever CUDA_VISIBLE_DEVICES is set, whatever the platform."""
    cfg = thor_cfg(thor_platform="x11", thor_x_display="remotehost:0")
    write_exe(cached_build_path(cfg), "exit 0")
    env = {"CUDA_VISIBLE_DEVICES": "0"}
    missing = missing_requirements(cfg, resolve_build(cfg), environ=env, which=lambda tool: None)
    assert [m.split(",")[0] for m in missing] == ["vulkaninfo", "nvidia-smi"]
    assert all("unset CUDA_VISIBLE_DEVICES" in m for m in missing)
    assert missing_requirements(cfg, resolve_build(cfg), environ={}, which=lambda tool: None) == []


def test_exit_status_in_words():
    from colman.sim.thor_server import describe_exit

    assert describe_exit(3) == "exited with code 3"
    assert describe_exit(0) == "exited with code 0"
    assert describe_exit(-9).startswith("was killed by SIGKILL (-9) (someone killed it")
    assert describe_exit(-11) == "was killed by SIGSEGV (-11) (Unity crashed)"
    assert describe_exit(-15) == "was killed by SIGTERM (-15)"
    assert describe_exit(None) == "closed its connection to colman"


def test_snap_to_grid_follows_unitys_rule():
    from colman.sim.thor import snap_to_grid

    assert [s for s in (15, 30, 45, 90, 180, 270, 360, 720, 135) if snap_to_grid(s)] == [90, 180, 270, 360, 720]
