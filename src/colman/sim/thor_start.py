"""Finding an AI2-THOR build and starting ``ai2thor.controller.Controller`` so that it can never hang colman.

Why this module exists (facts read in, and measured with, ai2thor 5.0.0's Python source):

- Without a local build, ``Controller()`` sends a HEAD request to S3 (``build.py`` ``Build.exists``) and then fails;
  colman looks in the local cache itself and never lets ai2thor touch the network.
- ``fifo_server.py:140`` opens the server FIFO with a blocking ``open()``: a binary that never connects blocks
  ``Controller()`` forever (``server_start_timeout`` only starts counting after that open). colman therefore builds
  the controller in a worker thread with a deadline; on timeout it kills the Unity process, unblocks the FIFOs and
  removes them, and raises a :class:`~colman.errors.BackendError` saying what to check.
- ``Controller.prune_releases`` (``controller.py:841``) deletes all but the three newest builds under
  ``~/.ai2thor/releases`` on every start; colman turns that off (a shared cache must not lose builds).
- ai2thor's FIFO read spins until its timeout when Unity dies mid-answer; the controller uses
  :class:`colman.sim.thor_server.WatchfulFifoServer`, which reports the Unity process's exit at once.
"""

from __future__ import annotations

import ctypes.util
import json
import os
import re
import shutil
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from colman.config.sim import SimConfig
from colman.errors import BackendError
from colman.sim.thor_server import (
    cleanup,
    describe_exit,
    kill_unity,
    refusal,
    unblock_fifos,
    unity_exit,
    watchful_server_class,
)

#: ai2thor's platform class names, by colman's ``--thor-platform`` choice.
PLATFORM_NAMES = {"cloudrendering": "CloudRendering", "x11": "Linux64"}
_RELEASE_RE = re.compile(r"^thor-(?P<platform>CloudRendering|Linux64)-(?P<commit>[0-9a-f]{7,40})$")
#: Read timeout for each action once started (ai2thor's own default, ``controller.py:398``).
STEP_TIMEOUT_S = 100.0


@dataclass(frozen=True)
class ThorBuild:
    """A Unity build on disk: the executable, its ai2thor platform name and, when known, its commit."""

    executable: Path
    platform: str  # "CloudRendering" or "Linux64"
    commit: str | None = None

    @property
    def release_dir(self) -> Path:
        return self.executable.parent

    @property
    def server_types(self) -> list[str]:
        """From the release's metadata.json (as ai2thor reads it), else both, as ai2thor assumes for external builds."""
        meta = self.release_dir / "metadata.json"
        try:
            return list(json.loads(meta.read_text()).get("server_types", ["FIFO", "WSGI"]))
        except (OSError, ValueError):
            return ["FIFO", "WSGI"]


def thor_home() -> Path:
    """``~/.ai2thor``: ai2thor takes it from ``os.path.expanduser("~")`` only (``controller.py:1183``)."""
    return Path(os.path.expanduser("~")) / ".ai2thor"


def default_commit() -> str:
    """The build commit the installed ai2thor package is pinned to (``ai2thor/_builds.py``)."""
    try:
        import ai2thor.build  # start-up time: ai2thor loads only for the AI2-THOR backend
    except ImportError as e:  # pragma: no cover - ai2thor is a dependency of colman
        raise BackendError("the ai2thor package is not installed; run: pip install ai2thor==5.0.0") from e
    return str(ai2thor.build.COMMIT_ID)


def release_name(platform: str, commit: str) -> str:
    return f"thor-{platform}-{commit}"


def cached_build_path(cfg: SimConfig) -> Path:
    """Where ai2thor keeps the build for this config's platform and commit."""
    platform = PLATFORM_NAMES[cfg.thor_platform]
    name = release_name(platform, cfg.thor_commit or default_commit())
    return thor_home() / "releases" / name / name


def _from_path(path: Path, platform: str) -> ThorBuild:
    """A build from --thor-build: an executable, or a release folder named thor-<Platform>-<commit>."""
    if path.is_dir():
        m = _RELEASE_RE.match(path.name)
        exe = path / path.name
        if not exe.exists():
            candidates = sorted(p for p in path.iterdir() if p.is_file() and os.access(p, os.X_OK))
            if len(candidates) != 1:
                raise BackendError(
                    f"--thor-build {path} is a folder without a single executable (expected {exe.name}); "
                    "pass the Unity executable itself"
                )
            exe = candidates[0]
        return ThorBuild(exe, m["platform"] if m else platform, m["commit"] if m else None)
    m = _RELEASE_RE.match(path.name)
    return ThorBuild(path, m["platform"] if m else platform, m["commit"] if m else None)


def resolve_build(cfg: SimConfig) -> ThorBuild:
    """The build colman would start, from --thor-build or the ai2thor cache, without touching the network.

    The executable need not exist: :func:`missing_requirements` reports that together with the rest.
    """
    platform = PLATFORM_NAMES[cfg.thor_platform]
    if cfg.thor_build:
        return _from_path(Path(cfg.thor_build).expanduser(), platform)
    return ThorBuild(cached_build_path(cfg), platform, cfg.thor_commit or default_commit())


def _x_display_ok(display: str) -> bool:
    """A local display ``:N`` is usable when its socket exists; ``host:N`` is trusted as given."""
    m = re.match(r"^(?P<host>[^:]*):(?P<num>\d+)(\.\d+)?$", display)
    if not m:
        return False
    if m["host"] not in ("", "unix", "localhost"):
        return True
    return Path(f"/tmp/.X11-unix/X{m['num']}").exists()


def missing_requirements(
    cfg: SimConfig,
    build: ThorBuild,
    *,
    environ: Mapping[str, str] | None = None,
    find_library: Callable[[str], str | None] = ctypes.util.find_library,
    which: Callable[[str], str | None] = shutil.which,
) -> list[str]:
    """Everything that keeps AI2-THOR from starting here, each as a short phrase with its fix."""
    env = os.environ if environ is None else environ
    missing: list[str] = []
    try:
        import ai2thor.controller  # noqa: F401
    except ImportError:
        missing.append("the ai2thor package (pip install ai2thor==5.0.0)")
    exe = build.executable
    if not exe.exists():
        if cfg.thor_build:
            missing.append(f"the build given by --thor-build ({exe} does not exist)")
        else:
            missing.append(
                f"a Unity build for commit {build.commit} at {exe.parent}/ (fetch it where there is internet with "
                "`colman hpc-prefetch --cache DIR` and copy DIR/ai2thor/releases/ there, or pass --thor-build PATH)"
            )
    elif not exe.is_file() or not os.access(exe, os.X_OK):
        missing.append(f"an executable build ({exe} is not an executable file; chmod +x it)")
    if build.platform == "CloudRendering" and find_library("vulkan") is None:
        missing.append(
            "the Vulkan loader for CloudRendering (apt-get install libvulkan1, plus the GPU's Vulkan driver)"
        )
    cuda = [d for d in env.get("CUDA_VISIBLE_DEVICES", "").split(",") if d.strip().isdigit()]
    if cuda:
        # With CUDA_VISIBLE_DEVICES set, ai2thor sets gpu_device (controller.py __init__) and unity_command then maps
        # the CUDA device to a Vulkan device by running vulkaninfo and nvidia-smi, on every platform (the comment
        # there says it only applies to CloudRendering, the code does not check), and fails without them.
        for tool, package in (("vulkaninfo", "vulkan-tools"), ("nvidia-smi", "the NVIDIA driver utilities")):
            if which(tool) is None:
                missing.append(
                    f"{tool}, which ai2thor runs whenever CUDA_VISIBLE_DEVICES is set (install {package}"
                    + (", or unset CUDA_VISIBLE_DEVICES for an x11 run)" if build.platform == "Linux64" else ")")
                )
    if build.platform == "Linux64":
        display = cfg.thor_x_display or env.get("DISPLAY")
        if not display:
            missing.append("an X display for --thor-platform x11 (pass --thor-x-display :0 or set DISPLAY)")
        elif not _x_display_ok(display):
            missing.append(f"the X display {display} (no X server socket for it; start one or pick another)")
    return missing


def check_requirements(cfg: SimConfig, build: ThorBuild) -> None:
    """Raise one BackendError listing everything missing, before any process is started."""
    missing = missing_requirements(cfg, build)
    if missing:
        raise BackendError(
            "AI2-THOR cannot start here; missing: "
            + "; ".join(missing)
            + " (see docs/ai2thor.md, or use --backend embedded)"
        )


# ----------------------------------------------------------------------------------------------- guarded start


class _LocalBuild:
    """The build object ai2thor's Controller expects (duck-typed like ``ai2thor.build.ExternalBuild``).

    Unlike ExternalBuild it keeps the real platform (ExternalBuild always says Linux64, ``build.py:73``), so a
    CloudRendering build gets CloudRendering's launch environment and quality step; it never downloads anything.
    """

    def __init__(self, build: ThorBuild) -> None:
        import ai2thor.platform  # start-up time: ai2thor loads only for the AI2-THOR backend

        self.executable_path = str(build.executable)
        self.platform = ai2thor.platform.STR_PLATFORM_MAP[build.platform]
        self.server_types = build.server_types
        self.commit_id = build.commit
        self.url = None
        self._release_dir = build.release_dir
        self._lock: Any = None

    def download(self) -> None:
        """Nothing to download: colman only starts builds already on disk."""

    def lock_sh(self) -> None:
        """Take ai2thor's shared lock on a release folder (keeps other ai2thor processes from pruning it)."""
        from ai2thor.util.lock import LockSh  # start-up time: ai2thor loads only for the AI2-THOR backend

        try:
            self._lock = LockSh(str(self._release_dir))
            self._lock.lock()
        except OSError:  # a read-only shared cache: nobody can prune it either
            self._lock = None

    def unlock(self) -> None:
        if self._lock is not None:
            try:
                self._lock.unlock()
            except OSError:
                pass
            self._lock = None


_CONTROLLER_CLASS: type | None = None


def _controller_class() -> type:
    """A Controller subclass that uses colman's build object, never prunes releases and exposes itself early."""
    global _CONTROLLER_CLASS
    if _CONTROLLER_CLASS is None:
        from ai2thor.controller import Controller  # start-up time: ai2thor loads only for the AI2-THOR backend

        class ColmanThorController(Controller):  # type: ignore[misc]
            def __init__(self, colman_build: _LocalBuild, colman_holder: dict[str, Any], **kwargs: Any) -> None:
                self._colman_build = colman_build
                colman_holder["controller"] = self  # so a timed-out start can be cleaned up from outside
                super().__init__(**kwargs)

            def find_build(self, *args: Any, **kwargs: Any) -> _LocalBuild:
                return self._colman_build

            def prune_releases(self) -> None:
                """Keep every cached build (ai2thor deletes all but the newest three)."""

            def _build_server(self, host: str, port: int, width: int, height: int) -> None:
                """ai2thor's FIFO server, with the read that notices a dead Unity process (``thor_server``)."""
                from ai2thor.fifo_server import FifoServer  # start-up time: ai2thor loads only for the AI2-THOR backend

                if self.server is None and self.server_class is FifoServer and "FIFO" in self._build.server_types:
                    self.server = watchful_server_class()(
                        width=width,
                        height=height,
                        timeout=self.server_timeout,
                        depth_format=self.depth_format,
                        add_depth_noise=self.add_depth_noise,
                    )
                    return
                super()._build_server(host, port, width, height)

        _CONTROLLER_CLASS = ColmanThorController
    return _CONTROLLER_CLASS


def logs_hint() -> str:
    return (
        f"see {thor_home() / 'log' / 'unity.log'} and "
        "~/.config/unity3d/Allen Institute for Artificial Intelligence/AI2-THOR/Player.log"
    )


def start_controller(build: ThorBuild, *, timeout: float, **controller_kwargs: Any) -> Any:
    """Construct the ai2thor Controller for ``build`` within ``timeout`` seconds, or raise BackendError.

    ``controller_kwargs`` go to ``Controller(...)`` (width, height, scene, platform settings and the Unity
    Initialize parameters such as agentCount). Start-up covers launching Unity, its first message, loading the
    scene and Initialize; a process that exits early is reported at once instead of at the deadline.
    """
    holder: dict[str, Any] = {}
    result: dict[str, Any] = {}
    kwargs = dict(controller_kwargs)
    kwargs.setdefault("server_start_timeout", timeout)
    kwargs.setdefault("server_timeout", timeout)

    def target() -> None:
        try:
            result["controller"] = _controller_class()(_LocalBuild(build), holder, **kwargs)
        except BaseException as e:  # noqa: BLE001 - handed to the caller's thread
            result["error"] = e

    thread = threading.Thread(target=target, name="colman-ai2thor-start", daemon=True)
    deadline = time.monotonic() + timeout
    thread.start()
    exited: int | None = None
    while thread.is_alive() and time.monotonic() < deadline:
        thread.join(0.05)
        proc = getattr(getattr(holder.get("controller"), "server", None), "unity_proc", None)
        if thread.is_alive() and proc is not None and proc.poll() is not None:
            exited = proc.returncode
            break
    if thread.is_alive():
        controller = holder.get("controller")
        kill_unity(controller)
        for _ in range(100):  # the worker may be blocked in a FIFO open: wake it until it gives up
            unblock_fifos(controller)
            thread.join(0.05)
            if not thread.is_alive():
                break
        cleanup(controller)
        if exited is not None:
            raise BackendError(
                f"AI2-THOR's Unity process ({build.executable}) exited with code {exited} before connecting; "
                f"{logs_hint()}"
            )
        raise BackendError(
            f"AI2-THOR's Unity process ({build.executable}) did not connect within {timeout:g} s and was stopped; "
            f"{logs_hint()} (a slow machine may need a larger --thor-start-timeout)"
        )
    if "error" in result:
        controller = holder.get("controller")
        proc = getattr(getattr(controller, "server", None), "unity_proc", None)
        gone, code = unity_exit(result["error"], proc)
        refused = refusal(controller) if not gone and not isinstance(result["error"], TimeoutError) else None
        cleanup(controller)
        raise _start_error(build, result["error"], timeout, refused, code if gone else False) from result["error"]
    controller = result["controller"]
    controller.server_timeout = STEP_TIMEOUT_S
    if getattr(controller, "server", None) is not None:
        controller.server.timeout = STEP_TIMEOUT_S
    return controller


def _start_error(
    build: ThorBuild, err: BaseException, timeout: float, refused: str | None, exit_code: int | None | bool
) -> BackendError:
    """One line for a start-up that failed: its Unity process ended, Unity refused a setting, or it was too slow.

    ``exit_code`` is False while the process runs, else its exit status (None: unknown).
    """
    vulkan = (
        "; for CloudRendering check the Vulkan driver with vulkaninfo" if build.platform == "CloudRendering" else ""
    )
    text = " ".join(str(err).split())
    if exit_code is False and "Unity process has exited" in text:  # ai2thor's own check (CloudRendering, 1 s)
        exit_code = int(text.rsplit("returncode=", 1)[-1]) if re.search(r"returncode=-?\d+$", text) else None
    if exit_code is not False:
        how = describe_exit(exit_code) if isinstance(exit_code, int) else "exited"
        return BackendError(
            f"AI2-THOR's Unity process ({build.executable}) {how} during start-up; {logs_hint()}{vulkan}"
        )
    if refused is not None:
        return BackendError(
            f"AI2-THOR refused colman's start-up settings ({refused}); check the [sim] options or the Initialize "
            "parameters passed to the backend"
        )
    if isinstance(err, TimeoutError):
        return BackendError(
            f"AI2-THOR did not finish starting within {timeout:g} s ({build.executable}); {logs_hint()}"
        )
    return BackendError(f"AI2-THOR failed to start ({type(err).__name__}: {text[:300]}); {logs_hint()}")
