"""A real single-node SLURM cluster on localhost for the hpc-pack tests.

``start_cluster(base)`` installs Debian's slurm-wlm and munge when they are missing and we are root (apt-get),
writes a slurm.conf into a private folder, starts its own munged (own key and socket, so a system munged is
never touched), slurmctld and slurmd (``-N localhost``), and waits until the node is idle. ``stop()`` ends the
three daemons by the PIDs in their pid files, nothing else. Ports are picked free, so two clusters (or a
system SLURM) do not collide. The recipe was tried by hand on Debian 12
(slurm-wlm 22.05 and munge from apt, no systemd): the daemons are up and the node idle within a second.

When SLURM cannot start (not installable, daemons refuse to run), :class:`SlurmUnavailable` carries the
reason and the ``slurm`` fixture skips with it.
"""

from __future__ import annotations

import os
import pwd
import re
import secrets
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pytest

SBIN = Path("/usr/sbin")
FINISHED = {
    "COMPLETED",
    "FAILED",
    "CANCELLED",
    "TIMEOUT",
    "NODE_FAIL",
    "OUT_OF_MEMORY",
    "PREEMPTED",
    "BOOT_FAIL",
    "DEADLINE",
}


class SlurmUnavailable(RuntimeError):
    """SLURM cannot run here; the message says why."""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _have_binaries() -> bool:
    return all((SBIN / b).exists() for b in ("slurmctld", "slurmd", "munged")) and shutil.which("sbatch") is not None


def ensure_installed() -> None:
    """apt-get install slurm-wlm and munge when missing (root only)."""
    if _have_binaries():
        return
    if os.geteuid() != 0 or shutil.which("apt-get") is None:
        raise SlurmUnavailable(
            "slurm-wlm/munge are not installed and we are not root with apt-get to install them "
            "(apt-get install slurm-wlm munge)"
        )
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    try:
        subprocess.run(["apt-get", "update", "-qq"], env=env, capture_output=True, timeout=300, check=True)
        subprocess.run(
            ["apt-get", "install", "-y", "-qq", "--no-install-recommends", "slurm-wlm", "munge"],
            env=env,
            capture_output=True,
            timeout=600,
            check=True,
        )
    except (subprocess.SubprocessError, OSError) as e:
        raise SlurmUnavailable(f"apt-get install slurm-wlm munge failed: {e}") from None
    if not _have_binaries():
        raise SlurmUnavailable("apt-get installed slurm-wlm/munge but slurmctld/slurmd/munged are still missing")


def _mem_mb() -> int:
    with open("/proc/meminfo", encoding="ascii") as fh:
        total_kb = int(re.search(r"MemTotal:\s+(\d+)", fh.read()).group(1))  # type: ignore[union-attr]
    return max(1000, int(total_kb / 1024 * 0.8))


@dataclass
class SlurmCluster:
    dir: Path
    conf: Path
    cpus: int
    env: dict[str, str] = field(default_factory=dict)
    pid_files: list[Path] = field(default_factory=list)

    # ---- using it ----------------------------------------------------------------------------------------
    def run(
        self, *args: str, timeout: float = 60, env: Mapping[str, str] | None = None, cwd: Path | None = None
    ) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            list(args),
            capture_output=True,
            text=True,
            timeout=timeout,
            cwd=cwd,
            env={**os.environ, **self.env, **(env or {})},
        )

    def sbatch(
        self,
        script: Path | str,
        *args: str,
        cwd: Path,
        env: Mapping[str, str] | None = None,
        options: Sequence[str] = (),
    ) -> str:
        """Submit a job script from ``cwd``; returns the job id. ``env`` is exported to the job."""
        export = "ALL" + "".join(f",{k}" for k in (env or {}))
        proc = self.run("sbatch", "--parsable", f"--export={export}", *options, str(script), *args, cwd=cwd, env=env)
        if proc.returncode != 0:
            raise AssertionError(f"sbatch failed ({proc.returncode}): {proc.stderr.strip()}")
        return proc.stdout.strip().split(";")[0]

    def job(self, job_id: str) -> list[dict[str, str]]:
        """``scontrol show job`` records of a job (one per array task), as dicts."""
        proc = self.run("scontrol", "-o", "show", "job", job_id)
        if proc.returncode != 0:
            return []
        out = []
        for line in proc.stdout.strip().splitlines():
            out.append(dict(m.groups() for m in re.finditer(r"(\w+)=(\S*)", line)))
        return out

    def wait(self, job_id: str, timeout: float = 120, *, until: set[str] | None = None) -> list[dict[str, str]]:
        """Poll until every task of the job is in a finished state (or one of ``until``); return the records."""
        done = until or FINISHED
        deadline = time.monotonic() + timeout
        records: list[dict[str, str]] = []
        while time.monotonic() < deadline:
            records = self.job(job_id)
            if records and all(r.get("JobState") in done for r in records):
                return records
            time.sleep(0.5)
        raise AssertionError(
            f"job {job_id} did not finish in {timeout} s: "
            f"{[(r.get('JobId'), r.get('JobState')) for r in records]}\n{self.logs()}"
        )

    def logs(self, job_id: str | None = None) -> str:
        """The daemons' log tails (or, with ``job_id``, their lines that mention the job), for failure messages."""
        parts = []
        for name in ("slurmctld.log", "slurmd.log"):
            p = self.dir / "log" / name
            if p.is_file():
                lines = p.read_text(errors="replace").splitlines()
                if job_id is not None:
                    lines = [ln for ln in lines if re.search(rf"\b{job_id}\b", ln)]
                parts.append(f"--- {name}\n" + "\n".join(lines[-30:]))
        return "\n".join(parts)

    # ---- stopping it -----------------------------------------------------------------------------------
    def stop(self) -> None:
        """TERM each daemon by the PID in its pid file (slurmd, slurmctld, munged), KILL after 15 s."""
        for pid_file in self.pid_files:
            try:
                pid = int(pid_file.read_text().strip())
            except (OSError, ValueError):
                continue
            try:
                os.kill(pid, signal.SIGTERM)
            except ProcessLookupError:
                continue
            deadline = time.monotonic() + 15
            while time.monotonic() < deadline:
                try:
                    os.kill(pid, 0)
                except ProcessLookupError:
                    break
                time.sleep(0.1)
            else:
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass


def _write_conf(base: Path, user: str, cpus: int, socket_path: Path) -> Path:
    conf = base / "slurm.conf"
    lines = {
        "ClusterName": "colmantest",
        "SlurmctldHost": "localhost",
        "SlurmctldPort": str(_free_port()),
        "SlurmdPort": str(_free_port()),
        "SlurmUser": user,
        "SlurmdUser": user,
        "AuthType": "auth/munge",
        "CredType": "cred/munge",
        "AuthInfo": f"socket={socket_path}",
        "MpiDefault": "none",
        "ProctrackType": "proctrack/linuxproc",
        "TaskPlugin": "task/none",
        "SelectType": "select/cons_tres",
        "SelectTypeParameters": "CR_Core_Memory",
        "SchedulerType": "sched/backfill",
        "SchedulerParameters": "sched_interval=2",
        "ReturnToService": "2",
        "MailProg": "/bin/true",
        "MinJobAge": "600",
        "KillWait": "10",
        "StateSaveLocation": str(base / "state"),
        "SlurmdSpoolDir": str(base / "spool"),
        "SlurmctldPidFile": str(base / "slurmctld.pid"),
        "SlurmdPidFile": str(base / "slurmd.pid"),
        "SlurmctldLogFile": str(base / "log" / "slurmctld.log"),
        "SlurmdLogFile": str(base / "log" / "slurmd.log"),
        "JobAcctGatherType": "jobacct_gather/none",
        "AccountingStorageType": "accounting_storage/none",
        "JobCompType": "jobcomp/none",
    }
    text = "\n".join(f"{k}={v}" for k, v in lines.items())
    text += (
        f"\nNodeName=localhost NodeAddr=127.0.0.1 CPUs={cpus} RealMemory={_mem_mb()} State=UNKNOWN\n"
        "PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE DefMemPerCPU=1000 State=UP\n"
    )
    conf.write_text(text)
    return conf


def _start_munge(base: Path, root: bool) -> tuple[Path, Path]:
    """Our own munged: own key, socket, pid and log files under ``base/munge``."""
    mdir = base / "munge"
    mdir.mkdir(mode=0o755)
    key = mdir / "munge.key"
    key.write_bytes(secrets.token_bytes(1024))
    key.chmod(0o400)
    sock, pid = mdir / "munge.socket", mdir / "munged.pid"
    cmd = [
        str(SBIN / "munged"),
        f"--socket={sock}",
        f"--key-file={key}",
        f"--pid-file={pid}",
        f"--log-file={mdir / 'munged.log'}",
        f"--seed-file={mdir / 'munged.seed'}",
    ]
    if root:
        try:
            munge_user = pwd.getpwnam("munge")
        except KeyError:
            munge_user = None
        if munge_user is not None:
            for p in (mdir, key):
                os.chown(p, munge_user.pw_uid, munge_user.pw_gid)
            cmd = ["runuser", "-u", "munge", "--", *cmd]
        else:
            cmd.append("--force")
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=30)
    if proc.returncode != 0:
        raise SlurmUnavailable(f"munged would not start: {(proc.stderr or proc.stdout).strip()}")
    check = subprocess.run(
        f"munge -n -S {sock} | unmunge -S {sock}", shell=True, capture_output=True, text=True, timeout=30
    )
    if "Success" not in check.stdout:
        raise SlurmUnavailable(f"munge does not work: {check.stdout.strip()} {check.stderr.strip()}")
    return sock, pid


def start_cluster(base: Path | None = None) -> SlurmCluster:
    """Install (if needed) and start a single-node cluster; raise SlurmUnavailable with the reason if it can't."""
    ensure_installed()
    base = base or Path(tempfile.mkdtemp(prefix="colman-slurm-"))
    base.chmod(0o755)  # munged runs as the munge user and must reach its files
    for d in ("state", "spool", "log"):
        (base / d).mkdir()
    root = os.geteuid() == 0
    user = pwd.getpwuid(os.getuid()).pw_name
    cpus = os.cpu_count() or 1
    sock, munge_pid = _start_munge(base, root)
    conf = _write_conf(base, user, cpus, sock)
    cluster = SlurmCluster(
        dir=base,
        conf=conf,
        cpus=cpus,
        env={"SLURM_CONF": str(conf)},
        pid_files=[base / "slurmd.pid", base / "slurmctld.pid", munge_pid],
    )
    try:
        for daemon in (["slurmctld", "-f", str(conf)], ["slurmd", "-f", str(conf), "-N", "localhost"]):
            proc = cluster.run(str(SBIN / daemon[0]), *daemon[1:], timeout=60)
            if proc.returncode != 0:
                raise SlurmUnavailable(f"{daemon[0]} would not start: {proc.stderr.strip()}\n{cluster.logs()}")
        deadline = time.monotonic() + 60
        state = ""
        while time.monotonic() < deadline:
            state = cluster.run("sinfo", "-h", "-N", "-o", "%T").stdout.strip()
            if state in ("idle", "mixed", "allocated"):
                return cluster
            time.sleep(0.3)
        raise SlurmUnavailable(f"the node did not come up (sinfo says {state!r})\n{cluster.logs()}")
    except BaseException:
        cluster.stop()
        raise


@pytest.fixture(scope="session")
def slurm() -> Iterator[SlurmCluster]:
    """A running single-node SLURM for the session, stopped by PID at the end; skips with the reason if none."""
    try:
        cluster = start_cluster()
    except SlurmUnavailable as e:
        pytest.skip(f"SLURM cannot start here: {e}")
    try:
        yield cluster
    finally:
        cluster.stop()
        shutil.rmtree(cluster.dir, ignore_errors=True)
