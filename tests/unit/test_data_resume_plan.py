"""What a resumed collection must match (colman.data.resume.plan_differences)."""

from __future__ import annotations

from colman.config.collect import CollectConfig
from colman.config.sim import SimConfig
from colman.data.resume import collection_sim, make_plan, plan_differences

SCENES = ["FloorPlan201", "FloorPlan202", "FloorPlan203"]


def _plan(scenes=SCENES, **sim):
    cfg = CollectConfig(scenes=",".join(scenes))
    return make_plan(cfg, collection_sim(SimConfig(**sim), cfg), 1, list(scenes))


def test_scene_order_does_not_matter_but_the_set_does():
    # every scene's plan is a function of the scene alone: the order only decides which is collected first
    assert plan_differences(_plan(), _plan(list(reversed(SCENES)))) == []
    assert plan_differences(_plan(), _plan(SCENES[:2] + ["FloorPlan204"])) == ["scenes"]


def test_visible_agents_and_old_manifests():
    assert plan_differences(_plan(), _plan(visible_agents=False)) == ["sim"]
    old = _plan()
    del old["sim"]["visible_agents"]  # written before the setting was recorded: it was the default
    assert plan_differences(old, _plan()) == []
    assert plan_differences(old, _plan(visible_agents=False)) == ["sim"]
    assert plan_differences(_plan(), _plan(cache_mb=0)) == []  # a cache setting changes no frame
