"""The episode ledger (rl/counters.py), the failure count, parent death and the worker-count check."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
import torch

from colman.errors import ConfigError
from colman.rl.counters import Counters, EpisodeFailures
from colman.rl.strategies.hogwild.capacity import check_worker_count, worker_memory


def test_a_lost_episode_is_handed_out_again_and_no_index_twice():
    c = Counters(n_slots=3)
    assert [c.claim(6, s) for s in range(3)] == [0, 1, 2]
    c.complete(10, 0)
    assert c.release(1) == 1  # worker 1 died in episode 1, while 2 still runs in slot 2
    assert c.claim(6, 1) == 1  # its replacement gets the lost episode back, not one running elsewhere
    assert c.release(1) == 1 and c.release(1) is None  # it dies too (once per death); a slot with no episode: None
    got = [c.claim(6, 0), c.claim(6, 1)]
    assert got == [1, 3]  # the taken-back episode first, then new indices
    for s in (0, 1, 2):
        c.complete(1, s)
    rest = []
    while (e := c.claim(6, 0)) is not None:
        rest.append(e)
        c.complete(1, 0)
    assert rest == [4, 5] and c.completed == 6  # 0..5 each trained exactly once


def test_the_checkpointed_ledger_resumes_the_in_flight_episodes_first():
    c = Counters(n_slots=2)
    c.claim(10, 0), c.claim(10, 1), c.complete(3, 1)  # episode 0 in flight, 1 done
    c.claim(10, 1)  # episode 2 in flight
    state = c.checkpoint_state()
    assert state == {"episodes": 1, "agent_steps": 3, "updates": 0, "next_episode": 3, "pending_episodes": [0, 2]}
    resumed = Counters(n_slots=1, start=state)
    order = []
    while (e := resumed.claim(5, 0)) is not None:
        order.append(e)
        resumed.complete(1, 0)
    assert order == [0, 2, 3, 4] and resumed.completed == 5  # 1 is not repeated; 0 and 2 run again, once
    old = Counters(start={"episodes": 7})  # a checkpoint from before the ledger continues at its episode count
    assert old.claim(9) == 7


def test_episode_failures_count_each_episode():
    f = EpisodeFailures(limit=3)
    assert [f.record(5), f.record(2), f.record(5)] == [1, 1, 2] and not f.exhausted(5)
    assert f.record(5) == 3 and f.exhausted(5) and not f.exhausted(2)


def test_worker_count_far_above_cpus_or_memory_is_refused():
    model = torch.nn.Linear(1000, 1000)  # 4 MB of parameters
    per = worker_memory(model)
    check_worker_count(8, model, cpus=2, available=100 * per)  # 4 per CPU is fine
    with pytest.raises(ConfigError, match=r"--workers 64 is too many .*2 usable CPU.*pass --workers 8 or fewer"):
        check_worker_count(64, model, cpus=2, available=100 * per)
    with pytest.raises(ConfigError, match=r"of memory \(9 x .* MiB\).*pass --workers 4 or fewer"):
        check_worker_count(8, model, extra=1, cpus=16, available=5 * per + 1)


def test_the_worker_count_check_is_the_hogwild_runs_own(tmp_path):
    """A batched run ignores --workers (it notes the option as unused): a count no machine could run does not refuse
    it, while the same count refuses a hogwild run before its run directory is made."""
    from colman.config import A3CConfig, DaggerConfig, EmissionsConfig, ModelConfig, RunConfig
    from colman.config.settings import TrainSettings
    from colman.rl.session import run_training

    def settings(name: str, trainer: str) -> TrainSettings:
        return TrainSettings.from_configs({
            "run": RunConfig(name=name, runs_dir=str(tmp_path), seed=1),
            "model": ModelConfig(),
            "train": A3CConfig(problem="toy", trainer=trainer, workers=512, envs=2, samplers=0, episodes=4, rollout=6,
                               checkpoint_every=4, log_every=2, val_every=0),
            "dagger": DaggerConfig(warm_episodes=2),
            "emissions": EmissionsConfig(emissions=False),
        })  # fmt: skip

    result, _ = run_training(settings("b", "batched"), progress=False)
    assert result.episodes == 4
    with pytest.raises(ConfigError, match="--workers 512 is too many"):
        run_training(settings("h", "hogwild"), progress=False)
    assert not (tmp_path / "h").exists()


_PARENT = """
import multiprocessing as mp, sys, time
from colman.processes import die_with_parent

def child(ppid):
    die_with_parent(ppid)
    time.sleep(120)  # busy elsewhere: it never looks for its parent itself

if __name__ == "__main__":
    import os
    p = mp.get_context("spawn").Process(target=child, args=(os.getpid(),))
    p.start()
    print(p.pid, flush=True)
    time.sleep(3)  # time for the child to set up
    print("ready", flush=True)
    time.sleep(120)
"""


def test_a_worker_dies_at_once_with_its_killed_parent(tmp_path):
    script = tmp_path / "parent.py"
    script.write_text(_PARENT)
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        child = int(parent.stdout.readline())
        assert parent.stdout.readline().strip() == "ready"
        os.kill(child, 0)  # alive
        parent.send_signal(signal.SIGKILL)
        parent.wait(10)
        for _ in range(100):  # (a poll, not a timed assert: PDEATHSIG acts at once, 10 s is the hang limit)
            try:
                with open(f"/proc/{child}/stat") as fh:
                    if fh.read().rsplit(")", 1)[-1].split()[0] == "Z":
                        break  # a zombie: dead, waiting for init to reap it
            except FileNotFoundError:
                break
            time.sleep(0.1)
        else:
            os.kill(child, signal.SIGKILL)
            pytest.fail("the worker outlived its killed parent by 10 s")
    finally:
        if parent.poll() is None:
            parent.kill()
