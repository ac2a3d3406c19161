"""Launch side of --distributed: ranks and rendezvous from torchrun / SLURM variables, backend, scene shards, episode
streams and their ledger, and the gradient all-reduce's bookkeeping (a gloo group of one)."""

from __future__ import annotations

import pytest
import torch

from colman.errors import ConfigError
from colman.rl.strategies.distributed.launch import choose_backend, detect_launch, first_host, scene_shard, slurm_port
from colman.rl.strategies.distributed.sync import GradientAllReduce, RankLedger


@pytest.mark.parametrize(
    ("nodelist", "host"),
    [
        ("localhost", "localhost"),
        ("node07", "node07"),
        ("gpu[03-05,9],cpu1", "gpu03"),
        ("a,b,c", "a"),
        ("rack[2-3]-n[010-012]", "rack2-n010"),
        ("big[7,1-4]", "big7"),
    ],
)
def test_first_host_of_slurm_nodelists(nodelist, host):
    assert first_host(nodelist) == host


def test_first_host_refuses_garbage():
    with pytest.raises(ConfigError, match="MASTER_ADDR"):
        first_host("[")


def test_slurm_port_follows_the_job_id_like_the_sbatch_script():
    assert slurm_port("123456") == 20000 + 123456 % 20000 == 23456
    assert slurm_port("40000") == 20000 and slurm_port(None) == 20000
    assert slurm_port("777_3") == 20777  # array job ids keep their numeric part


def test_torchrun_environment_wins():
    env = {"RANK": "1", "WORLD_SIZE": "4", "LOCAL_RANK": "1", "MASTER_ADDR": "h0", "MASTER_PORT": "29500",
           "SLURM_PROCID": "0", "SLURM_NTASKS": "2"}  # fmt: skip
    launch = detect_launch(env)
    assert (launch.rank, launch.world_size, launch.local_rank, launch.source) == (1, 4, 1, "torchrun")
    assert (launch.master_addr, launch.master_port) == ("h0", 29500)


def test_slurm_environment_derives_address_and_port():
    env = {"SLURM_PROCID": "3", "SLURM_NTASKS": "4", "SLURM_STEP_NUM_TASKS": "4", "SLURM_LOCALID": "1",
           "SLURM_JOB_NODELIST": "n[12-13]", "SLURM_JOB_ID": "20005"}  # fmt: skip
    launch = detect_launch(env)
    assert (launch.rank, launch.world_size, launch.local_rank, launch.source) == (3, 4, 1, "slurm")
    assert (launch.master_addr, launch.master_port) == ("n12", 20005)
    # inside an srun step the step's size counts; exported MASTER_ADDR / MASTER_PORT (the sbatch script's) win
    env.update(SLURM_STEP_NUM_TASKS="2", SLURM_PROCID="1", MASTER_ADDR="head", MASTER_PORT="31000")
    launch = detect_launch(env)
    assert (launch.rank, launch.world_size, launch.master_addr, launch.master_port) == (1, 2, "head", 31000)


def test_no_launcher_is_a_group_of_one():
    launch = detect_launch({})
    assert (launch.rank, launch.world_size, launch.source, launch.master_addr) == (0, 1, "single", "127.0.0.1")
    assert 0 < launch.master_port < 65536


@pytest.mark.parametrize(
    ("env", "words"),
    [
        ({"RANK": "2", "WORLD_SIZE": "2", "MASTER_ADDR": "h", "MASTER_PORT": "1"}, "rank 2 of a group of 2"),
        ({"RANK": "0", "WORLD_SIZE": "2"}, "MASTER_ADDR and MASTER_PORT"),
        ({"RANK": "x", "WORLD_SIZE": "2", "MASTER_ADDR": "h", "MASTER_PORT": "1"}, "RANK='x' is not an integer"),
        ({"SLURM_PROCID": "0", "SLURM_NTASKS": "1", "MASTER_PORT": "70000"}, "not a TCP port"),
        # the batch script of a 2-task job (no SLURM_STEP_* variables): not started by srun
        ({"SLURM_PROCID": "0", "SLURM_NTASKS": "2", "SLURM_JOB_NODELIST": "n1"}, "not under srun"),
    ],
)
def test_bad_launcher_environments_are_one_line_config_errors(env, words):
    with pytest.raises(ConfigError, match=words) as e:
        detect_launch(env)
    assert "\n" not in str(e.value)


@pytest.mark.cuda  # NCCL where torch sees a GPU, gloo elsewhere
def test_backend_choice_and_override():
    expected = "nccl" if torch.cuda.is_available() else "gloo"
    assert choose_backend({}) == expected and choose_backend({"COLMAN_DIST_BACKEND": "gloo"}) == "gloo"
    with pytest.raises(ConfigError, match="not a backend"):
        choose_backend({"COLMAN_DIST_BACKEND": "mpi"})
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="needs CUDA"):
            choose_backend({"COLMAN_DIST_BACKEND": "nccl"})


def test_scene_shards_cover_the_scenes_once():
    scenes = [f"FloorPlan{i}" for i in range(201, 221)]
    shards = [scene_shard(scenes, r, 3) for r in range(3)]
    assert shards[0][:3] == ["FloorPlan201", "FloorPlan204", "FloorPlan207"]
    assert sorted(s for sh in shards for s in sh) == sorted(scenes)
    assert [scene_shard(scenes[:2], r, 5) for r in range(5)] == [[scenes[0]], [scenes[1]], [scenes[0]], [scenes[1]],
                                                                   [scenes[0]]]  # fmt: skip


def test_rank_ledgers_interleave_and_resume_their_unfinished_episodes_first():
    a, b = RankLedger(0, 2, n_slots=2), RankLedger(1, 2, n_slots=2)
    got = [a.claim(7, 0), b.claim(7, 0), a.claim(7, 1), b.claim(7, 1)]
    assert got == [0, 1, 2, 3]
    a.complete(5, 1)  # rank 0's second episode (2) ends first; episode 0 is still running
    assert a.state() == {"completed": 1, "next_episode": 4, "pending_episodes": [0]}
    assert [a.claim(7, 1), a.claim(7, 1), b.claim(7, 1), b.claim(7, 1)] == [4, 6, 5, None]
    assert a.claim(7, 0) is None
    # a resume from rank 0's state: its unfinished episode 0 runs first, then the stream goes on after 4
    resumed = RankLedger(0, 2, completed=1, state={"next_episode": 4, "pending_episodes": [0]}, n_slots=2)
    assert [resumed.claim(100, 0), resumed.claim(100, 1)] == [0, 4]
    assert resumed.complete(9, 0) == 2
    # a checkpoint without a per-rank ledger (written by the batch-1 distributed mode): on after its count
    old = RankLedger(1, 2, base=10, completed=3)
    assert old.claim(100) == 10 + 1 + 2 * 3


@pytest.fixture
def group_of_one():  # type: ignore[no-untyped-def]
    import socket

    import torch.distributed as dist

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=0, world_size=1)
    yield
    dist.destroy_process_group()


def test_gradient_all_reduce_keeps_sums_missing_gradients_and_the_control_numbers(group_of_one):
    a, b = torch.nn.Parameter(torch.zeros(2, 2)), torch.nn.Parameter(torch.zeros(3))
    sync = GradientAllReduce([a, b], device=torch.device("cpu"))
    a.grad, b.grad = torch.full((2, 2), 3.0), None
    assert sync.reduce([a, b], True) is True
    assert torch.equal(a.grad, torch.full((2, 2), 3.0)) and b.grad is None  # a group of one: its own gradient
    assert (sync.last.gradients, sync.last.working, sync.last.stop) == (1, 1, False)
    a.grad = None
    sync.working, sync.flag = False, {"stop": True}
    assert sync.reduce([a, b], False) is False  # nobody had a gradient: nobody steps
    assert a.grad is None and (sync.last.working, sync.last.stop) == (0, True)
