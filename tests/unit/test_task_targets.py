"""--target: the class to lift, on the embedded simulator (placement, rules, expert, fixed sets, default TV)."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from colman.classes import CLASSES, LIFTABLE, SEEN_TARGETS, UNSEEN_TARGETS
from colman.config import SimConfig, TaskConfig
from colman.errors import ConfigError, DataError
from colman.scenes import resolve_scenes
from colman.sim import make_backend
from colman.tasks.env import FurnLiftEnv
from colman.tasks.episode_sets import episode_key, fixed_episodes, generate
from colman.tasks.episodes import EpisodeSpec
from colman.tasks.furnlift import FurnLiftTask, TargetAbsentError

SIM = SimConfig(size=84)
TRAIN = resolve_scenes("living-train")


@pytest.fixture(scope="module")
def backend():
    be = make_backend(SIM)
    yield be
    be.stop()


def test_liftable_classes_and_the_default_split() -> None:
    assert set(LIFTABLE) <= set(CLASSES) and "Television" in LIFTABLE
    assert set(SEEN_TARGETS) | set(UNSEEN_TARGETS) == set(LIFTABLE)
    assert not set(SEEN_TARGETS) & set(UNSEEN_TARGETS) and "Television" in SEEN_TARGETS
    assert TaskConfig().targets == ("Television",)
    assert TaskConfig(target="safe, ArmChair,Safe").targets == ("Safe", "ArmChair")  # any case, duplicates once
    assert TaskConfig(target_split="seen").targets == SEEN_TARGETS
    assert TaskConfig(target_split="unseen").targets == UNSEEN_TARGETS


@pytest.mark.parametrize("text", ["Pen", "Television,Sofa", " , ", "tv"])
def test_a_target_that_is_not_liftable_is_one_line_listing_the_liftable(text: str) -> None:
    with pytest.raises(ConfigError) as e:
        TaskConfig(target=text)
    msg = str(e.value)
    assert "\n" not in msg and "not a liftable class" in msg
    assert all(c in msg for c in LIFTABLE)


def test_a_split_and_a_target_list_together_are_refused() -> None:
    with pytest.raises(ConfigError, match="drop --target"):
        TaskConfig(target="Safe", target_split="unseen")


def test_the_cli_refuses_a_bad_target_in_one_line(capsys) -> None:
    from colman.cli.app import main

    assert main(["eval", "--target", "Pen"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Pen" in err and "Television, ArmChair" in err


#: sha1 of the default task's episodes (fixed-set episodes 0-2 of FloorPlan201 and FloorPlan214, dynamic and
#: static, the fixed-set keys, and three training episodes of FurnLiftEnv(seed=7)), computed with colman before
#: --target existed (commit aab6f12). A change here means the paper's task draws other episodes than it did.
DEFAULT_EPISODES_SHA1 = "5d0ba468dfc68ae298b5db32bea6e16d902c9ad4"


def test_the_default_television_task_draws_the_same_episodes_as_before(backend) -> None:
    out = []
    for st in ("dynamic", "static"):
        task = FurnLiftTask(backend, SIM, TaskConfig(scene_type=st))
        for sc in ("FloorPlan201", "FloorPlan214"):
            out += [e.to_dict() for e in generate(task, sc, range(3))]
        out.append(episode_key(SIM, task.task))
    env = FurnLiftEnv(SIM, TaskConfig(), backend=backend, seed=7)
    for _ in range(3):
        env.reset()
        out.append(env.episode.to_dict())
    assert all("target" not in d for d in out[:-3])  # the files look as they did
    assert hashlib.sha1(json.dumps(out, sort_keys=True).encode()).hexdigest() == DEFAULT_EPISODES_SHA1
    # an episode written before targets existed replays as a Television episode
    old = {k: v for k, v in out[0].items() if k != "target"}
    assert EpisodeSpec.from_dict(old).target == "Television"


@pytest.mark.slow
@pytest.mark.parametrize("target", LIFTABLE)
def test_each_liftable_class_is_a_target_in_every_training_scene(backend, target: str) -> None:
    _each_scene(backend, target, TRAIN, min_static=3)


@pytest.mark.parametrize("target", LIFTABLE)
def test_each_liftable_class_is_a_target_in_training_scenes(backend, target: str) -> None:
    """The fast suite's share of the test above: every fifth training scene."""
    _each_scene(backend, target, TRAIN[::5], min_static=0)


def _each_scene(backend, target: str, scenes: list[str], min_static: int) -> None:
    """Dynamic: every training scene takes an object of the class, with a valid episode (a goal pair the expert
    reaches; the expert's lifts are checked on the fixed set below). Static: the scenes that have one; the others
    are left out with a reason that names the class."""
    dyn = FurnLiftTask(backend, SIM, TaskConfig(target=target))
    for scene in scenes:
        spec = dyn.sample(scene, np.random.default_rng([scene_seed(scene), 1]), tries=20)
        assert spec.target == target == dyn.target
        obj = dyn.tv_object()
        assert obj["objectType"] == target
        same = [o for o in backend.last_event.metadata["objects"] if o["objectType"] == target]
        assert [o["objectId"] for o in same] == [dyn.tv_id]  # the scene's own ones were removed
        assert dyn.optimal_joint_steps is not None
    sta = FurnLiftTask(backend, SIM, TaskConfig(target=target, scene_type="static"))
    kept = 0
    for scene in scenes:
        try:
            spec = sta.sample(scene, np.random.default_rng([scene_seed(scene), 2]), tries=20)
        except TargetAbsentError as e:
            assert f"has no {target}" in str(e) and "\n" not in str(e)
            continue
        except DataError as e:  # the class is there, but no two poses 8+ steps apart see any of its objects
            assert f"{target}-visible" in str(e)
            continue
        kept += 1
        assert backend.last_event.metadata["objects"] and sta.tv_object()["objectType"] == target
        assert spec.tv is None
    assert kept >= min_static, f"only {kept} static training scenes can lift a {target}"


def scene_seed(scene: str) -> int:
    return int(scene.removeprefix("FloorPlan"))


def test_the_expert_lifts_every_class_on_a_fixed_set(backend, tmp_path) -> None:
    """A fixed set per class (two validation scenes, two episodes each), and one that mixes all the classes (each
    episode draws its own): the expert lifts every one, at its optimum."""
    from colman.evaluation.evaluator import evaluate

    scenes = ["FloorPlan221", "FloorPlan224"]
    for target in [*LIFTABLE, ",".join(LIFTABLE)]:
        task = FurnLiftTask(backend, SIM, TaskConfig(target=target, scenes="living-val"))
        episodes, _ = fixed_episodes(task, scenes, 2, cache_dir=tmp_path)
        assert len(episodes) == 4 and all(e.target in task.task.targets for e in episodes)
        again, _ = fixed_episodes(task, scenes, 2, cache_dir=tmp_path)  # from the cache: the same episodes
        assert [e.to_dict() for e in again] == [e.to_dict() for e in episodes]
        env = FurnLiftEnv(SIM, task.task, backend=backend, frames=False)
        records = evaluate("expert", episodes, SIM, task.task, env=env)
        assert [r["target"] for r in records] == [e.target for e in episodes]
        assert all(r["success"] == 1.0 for r in records), target
        assert all(r["ep_length"] == r["optimal_agent_steps"] for r in records), target
    assert len({e.target for e in episodes}) > 1  # the mixed set draws several classes


def test_a_static_fixed_set_leaves_out_scenes_without_the_class(backend, tmp_path) -> None:
    task = FurnLiftTask(backend, SIM, TaskConfig(target="Safe", scene_type="static"))
    with_safe = [s for s in TRAIN[:6] if _has(backend, s, "Safe")]
    assert 0 < len(with_safe) < 6
    episodes, digests = fixed_episodes(task, TRAIN[:6], 2, cache_dir=tmp_path)
    assert sorted(digests) == sorted({e.scene for e in episodes}) and set(digests) <= set(with_safe)
    none = [s for s in TRAIN if not _has(backend, s, "Stool")][:2]
    stool = FurnLiftTask(backend, SIM, TaskConfig(target="Stool", scene_type="static"))
    with pytest.raises(DataError, match="has no Stool"):
        fixed_episodes(stool, none, 1, cache_dir=tmp_path)


def _has(backend, scene: str, cls: str) -> bool:
    backend.reset(scene)
    return any(o["objectType"] == cls for o in backend.last_event.metadata["objects"])


def test_a_target_episode_replays_exactly(backend) -> None:
    for st in ("dynamic", "static"):
        task = FurnLiftTask(backend, SIM, TaskConfig(target="FloorLamp,ArmChair,Box", scene_type=st))
        scene = "FloorPlan207" if st == "static" else "FloorPlan203"
        spec = task.sample(scene, np.random.default_rng(5))
        d = json.loads(json.dumps(spec.to_dict()))
        assert d["target"] == spec.target
        first = (task.tv_id, task.goal_poses, task.optimal_joint_steps)
        task.start(EpisodeSpec.from_dict(d))
        assert (task.tv_id, task.goal_poses, task.optimal_joint_steps) == first
        assert task.target == spec.target


def test_env_infos_and_records_name_the_target(backend) -> None:
    env = FurnLiftEnv(SIM, TaskConfig(target="Ottoman"), backend=backend, seed=3, frames=False)
    _, infos = env.reset()
    assert infos["agent_0"]["target"] == "Ottoman"
    while env.agents:
        _, _, _, _, infos = env.step(env.expert_actions())
    assert infos["agent_0"]["episode"]["target"] == "Ottoman" and infos["agent_0"]["episode"]["success"] == 1.0


def test_removing_a_class_takes_what_stands_on_it(backend) -> None:
    backend.reset("FloorPlan201")
    objs = backend.last_event.metadata["objects"]
    tables = {o["objectId"] for o in objs if o["objectType"] == "CoffeeTable"}
    on_them = {o["objectId"] for o in objs if set(o["parentReceptacles"]) & tables}
    assert tables and on_them  # the room's coffee table holds something
    backend.step(action="DisableAllObjectsOfType", objectType="CoffeeTable")
    left = {o["objectId"] for o in backend.last_event.metadata["objects"]}
    assert not left & (tables | on_them)
    assert left == {o["objectId"] for o in objs} - tables - on_them


def test_on_ai2thor_a_scene_without_the_class_says_so(backend) -> None:
    """AI2-THOR places a dynamic target by moving the scene's own object, so a scene without one is refused with
    one line (the task layer checks the scene's objects; the embedded backend stands in for AI2-THOR here)."""
    thor = SimConfig(backend="ai2thor", size=84)
    none = next(s for s in TRAIN if not _has(backend, s, "Stool"))
    task = FurnLiftTask(backend, thor, TaskConfig(target="Stool"))
    with pytest.raises(TargetAbsentError, match=f"scene {none} has no Stool and the ai2thor backend"):
        task.sample(none, np.random.default_rng(0))
    mixed = FurnLiftTask(backend, thor, TaskConfig(target="Stool,Television"))
    assert {mixed.sample(none, np.random.default_rng(k)).target for k in range(3)} == {"Television"}
    # the embedded simulator places one in any scene
    assert FurnLiftTask(backend, SIM, TaskConfig(target="Stool")).sample(none, np.random.default_rng(0))
