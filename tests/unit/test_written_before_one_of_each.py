"""Written before the "one of each" change: checkpoints still load, and the one episode loop scores as
the two loops did.

tests/fixtures/before_one_of_each/ holds files written by colman at commit e59ab25 (``make.py`` beside them): a
toy run's ``last.pt`` (version 1: weights under ``model``, the fingerprint beside them) and its ``--export-policy``
copy. A FurnLift model's files are too large to keep, so the test writes them as the old code did, key for key,
and checks its reconstruction against the keys and weight digests the old writers produced (``old_payloads.json``).
``episode_loop.json`` holds what that seeded, untrained model scored before validation and ``colman eval`` shared
one loop: two validation episodes and, as a training checkpoint, two ``colman eval`` episodes.

Those scores were recorded on one CPU. What a seeded rollout does with its actions (lengths, failures, rewards,
distances) is the simulator's integer and fixed arithmetic and holds on every CPU; what the model computes
(``invalid_prob_mass``, ``dist_to_low_rank``) goes through the kernels PyTorch and oneDNN pick for the CPU, so it is
compared within float32 rounding, and two computations of this process (old and new file) are compared exactly.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from colman.cli.app import main
from colman.config import A3CConfig, DaggerConfig, EmissionsConfig, ModelConfig, RunConfig, SimConfig, TaskConfig
from colman.config.settings import TrainSettings
from colman.errors import CheckpointError
from colman.evaluation.checkpoint_agent import policy_of
from colman.policies import load_model_checkpoint
from colman.rl.checkpoint import (
    export_eval_checkpoint,
    load_checkpoint,
    rng_states,
    save_checkpoint,
    trainable_state_dict,
)
from colman.rl.episode_loop import run_episodes
from colman.rl.problems.furnlift_adapter import FurnLiftPolicy, FurnLiftTrainEnv, build_furnlift_model
from colman.rl.problems.toy import ToySyncModel
from weight_moments import assert_same_weights

# compares floats of a model, a loss or a rollout (.ci/run runs these under another kernel set too)
pytestmark = pytest.mark.numerics

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "before_one_of_each"
OLD = json.loads((FIXTURES / "old_payloads.json").read_text())


def _configs() -> dict:
    task = TaskConfig(scenes="FloorPlan201", scene_type="static", max_agent_steps=40)
    return {"run": RunConfig(), "sim": SimConfig(), "task": task, "model": ModelConfig(),
            "train": A3CConfig(val_scenes="FloorPlan201"), "dagger": DaggerConfig(), "emissions": EmissionsConfig()}  # fmt: skip


def _furnlift_model(cfgs: dict) -> torch.nn.Module:
    torch.manual_seed(0)
    return build_furnlift_model(cfgs["model"], cfgs["sim"], cfgs["task"])


def _old_train_checkpoint(path: Path, model: torch.nn.Module, cfgs: dict) -> None:
    """What rl/checkpoint.save_checkpoint wrote before (format version 1), for optimizer=None."""
    torch.save({"format": "colman-train-checkpoint", "version": 1, "architecture": 2, "problem": "furnlift",
                "model": trainable_state_dict(model), "optimizer": None, "counters": {"episodes": 0},
                "configs": {s: c.to_dict() for s, c in cfgs.items()}, "rng": rng_states(),
                "clip_fingerprint": None}, path)  # fmt: skip


def _old_policy_file(path: Path, model: torch.nn.Module) -> None:
    """What policies/checkpoint.save_model_checkpoint wrote before (format colman-policy, version 1)."""
    info = model.build_info
    torch.save({"format": "colman-policy", "version": 1, "architecture": 2, "model_config": dict(info["model_config"]),
                "n_agents": info["n_agents"], "n_actions": info["n_actions"], "cnn_channels": info["cnn_channels"],
                "encoder": dict(info["encoder"]), "clip_fingerprint": None,
                "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()}, "extra": {"note": 1}},
               path)  # fmt: skip


def test_the_reconstructions_are_what_the_old_writers_wrote(tmp_path) -> None:
    cfgs = _configs()
    model = _furnlift_model(cfgs)
    _old_train_checkpoint(tmp_path / "t.pt", model, cfgs)
    _old_policy_file(tmp_path / "p.pt", model)
    t, p = (torch.load(tmp_path / f, weights_only=True) for f in ("t.pt", "p.pt"))
    assert sorted(t) == OLD["train"]["keys"]
    assert_same_weights(t["model"], OLD["train"]["model_moments"])  # the sha1s beside them hold on one CPU only
    # fields added to the configs after the fixture was written (train.samplers: --samplers) are not in it
    old_cfgs = OLD["train"]["configs"]
    assert {s: {k: v for k, v in d.items() if k in old_cfgs.get(s, {})} for s, d in t["configs"].items()} == old_cfgs
    assert sorted(p) == OLD["policy"]["keys"]
    assert_same_weights(p["state_dict"], OLD["policy"]["state_dict_moments"])
    assert all(p[k] == OLD["policy"][k] for k in ("format", "version", "architecture", "n_agents", "n_actions",
                                                  "cnn_channels", "encoder", "clip_fingerprint"))  # fmt: skip
    old_model = OLD["policy"]["model_config"]  # fields added since (model.text_feature) are not in it
    assert {k: v for k, v in p["model_config"].items() if k in old_model} == old_model


def test_an_old_furnlift_training_checkpoint_loads_for_eval_and_as_a_policy(tmp_path) -> None:
    cfgs = _configs()
    model = _furnlift_model(cfgs)
    _old_train_checkpoint(tmp_path / "last.pt", model, cfgs)
    ck = load_checkpoint(tmp_path / "last.pt")
    policy, configs = policy_of(ck)
    want = model.state_dict()
    assert all(torch.equal(policy.model.state_dict()[k], v) for k, v in want.items())
    assert ck["version"] == 2 and ck["policy"]["architecture"] == 2 and configs["task"].max_agent_steps == 40
    # its --export-policy copy is written in today's layout and loads with colman.policies' loader too
    out = export_eval_checkpoint(tmp_path / "last.pt", tmp_path / "policy.pt")
    assert load_checkpoint(out)["eval_only"] and load_checkpoint(out)["optimizer"] is None
    old_policy = tmp_path / "p.pt"
    _old_policy_file(old_policy, model)
    rebuilt, cfg, extra = load_model_checkpoint(old_policy)
    assert extra == {"note": 1} and cfg.head == "sync"
    assert all(torch.equal(rebuilt.state_dict()[k], v) for k, v in want.items())


def test_todays_training_checkpoint_holds_the_policy_payload_loadable_as_a_policy(tmp_path) -> None:
    cfgs = _configs()
    model = _furnlift_model(cfgs)
    path = save_checkpoint(tmp_path / "last.pt", model=model, optimizer=None, counters={"episodes": 0},
                           configs=cfgs, problem="furnlift")  # fmt: skip
    rebuilt, cfg, _ = load_model_checkpoint(path)  # one model payload: the policy loader reads a training file
    assert cfg == cfgs["model"] and all(torch.equal(rebuilt.state_dict()[k], v) for k, v in model.state_dict().items())


def test_an_old_toy_run_resumes_and_its_old_export_evaluates(tmp_path) -> None:
    ck = load_checkpoint(FIXTURES / "toy_last.pt")
    assert ck["version"] == 2 and ck["problem"] == "toy" and ck["counters"]["episodes"] == 5
    model = ToySyncModel()
    from colman.rl.checkpoint import restore_model, set_rng_states

    restore_model(model, ck)
    raw = torch.load(FIXTURES / "toy_last.pt", weights_only=True)  # version 1: the weights under "model"
    assert raw["version"] == 1 and "policy" not in raw
    assert all(torch.equal(model.state_dict()[k], v) for k, v in raw["model"].items())
    assert ck["optimizer"] is not None and len(ck["optimizer"]["state"]) == len(list(model.parameters()))
    set_rng_states(ck["rng"])  # the RNG states of a version-1 file still restore
    assert torch.equal(torch.get_rng_state(), raw["rng"]["torch"])
    export = load_checkpoint(FIXTURES / "toy_export.pt")
    assert export["eval_only"] and export["rng"] is None
    assert all(torch.equal(export["policy"]["state_dict"][k], v) for k, v in ck["policy"]["state_dict"].items())
    with pytest.raises(CheckpointError, match="evaluation-only export"):
        set_rng_states(export["rng"])


def test_an_old_toy_run_continues_with_colman_train_resume(tmp_path) -> None:
    runs = tmp_path / "runs"
    cfg = tmp_path / "toy.toml"
    cfg.write_text('[train]\nproblem = "toy"\n')
    base = ["train", "--config", str(cfg), "--runs-dir", str(runs), "--name", "t", "--serial", "--val-every", "0",
            "--no-emissions", "--no-progress"]  # fmt: skip
    assert main([*base, "--episodes", "2"]) == 0
    last = runs / "t" / "checkpoints" / "last.pt"
    old = torch.load(FIXTURES / "toy_last.pt", weights_only=True)
    old["counters"] = torch.load(last, weights_only=True)["counters"]  # the run's own progress, in the old layout
    old["configs"] = torch.load(last, weights_only=True)["configs"]
    last.unlink()
    torch.save(old, last)
    assert main([*base, "--resume", "t", "--episodes", "4"]) == 0
    assert load_checkpoint(last)["counters"]["episodes"] == 4 and load_checkpoint(last)["version"] == 2


#: metrics computed from the model's float outputs: they differ across CPUs in the last bits of float32
MODEL_FLOATS = frozenset({"invalid_prob_mass", "dist_to_low_rank"})


#: Diagnostics recorded since the fixture was written (SYNC's mixture weights, the agreement with the expert): new
#: keys beside the recorded ones, which must all be there with the same values.
ADDED_SINCE = {"mixture_max_weight", "mixture_weight_sd", "expert_joint_agreement", "expert_agent_agreement"}


def _same_scores(got: list[dict], want: list[dict]) -> None:
    assert [sorted(k for k in r if k not in ADDED_SINCE or k in w) for r, w in zip(got, want, strict=True)] == [
        sorted(r) for r in want
    ]
    got = [{k: v for k, v in g.items() if k in w} for g, w in zip(got, want, strict=True)]
    for g, w in zip(got, want, strict=True):
        assert {k: v for k, v in g.items() if k not in MODEL_FLOATS} == {
            k: v for k, v in w.items() if k not in MODEL_FLOATS
        }
        assert {k: g[k] for k in MODEL_FLOATS} == pytest.approx({k: w[k] for k in MODEL_FLOATS}, rel=1e-5, abs=1e-7)


def test_validation_and_checkpoint_eval_score_as_before(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("COLMAN_CACHE_DIR", str(tmp_path / "cache"))
    before = json.loads((FIXTURES / "episode_loop.json").read_text())
    cfgs = _configs()
    model = _furnlift_model(cfgs)
    env = FurnLiftTrainEnv(TrainSettings.from_configs(cfgs), "val")
    try:
        rows = run_episodes(env, FurnLiftPolicy(model), env.eval_keys("val", 2), seed=7)
    finally:
        env.close()
    _same_scores(rows, before["validation"])  # every metric; the model's within float32 rounding
    old = tmp_path / "old.pt"
    _old_train_checkpoint(old, model, cfgs)
    new = save_checkpoint(tmp_path / "new.pt", model=model, optimizer=None, counters={"episodes": 0}, configs=cfgs,
                          problem="furnlift")  # fmt: skip
    scored = {}
    for name, ck in (("old", old), ("new", new)):  # the file the old code scored, and today's of the same model
        runs = tmp_path / "runs"
        assert main(["eval", "--checkpoint", str(ck), "--scenes", "FloorPlan201", "--episodes", "2", "--runs-dir",
                     str(runs), "--name", name, "--no-emissions"]) == 0  # fmt: skip
        scored[name] = [json.loads(line) for line in (runs / name / "episodes.jsonl").read_text().splitlines()]
        _same_scores(scored[name], before["eval"])
    assert scored["old"] == scored["new"]  # one process, one CPU: the two files score bit for bit alike
