"""The study spec: parsing, config merging, the trainer pass-through, step outputs in arguments."""

from __future__ import annotations

from pathlib import Path

import pytest

from colman.errors import ConfigError
from colman.study.runner import eval_config, merge, run_config
from colman.study.spec import load_spec


def _spec(tmp_path: Path, extra: str = "") -> Path:
    (tmp_path / "study.toml").write_text(
        '[study]\nepisodes = 10\ncommon = "common.toml"\n' + extra + '[[run]]\nname = "a"\nconfig = "a.toml"\n'
    )
    (tmp_path / "common.toml").write_text('[task]\nscenes = "FloorPlan201"\nmax_start_steps = 6\n[train]\nlr = 0.001\n')
    (tmp_path / "a.toml").write_text('[train]\nlr = 0.002\n[model]\nhead = "central"\n')
    return tmp_path


def test_merge_is_table_by_table():
    assert merge({"t": {"a": 1, "b": 2}, "u": {"c": 3}}, {"t": {"b": 5}, "v": {"d": 4}}) == {
        "t": {"a": 1, "b": 5}, "u": {"c": 3}, "v": {"d": 4}}  # fmt: skip


def test_run_config_is_common_then_run_file_and_eval_keeps_the_task(tmp_path):
    spec = load_spec(_spec(tmp_path))
    assert spec.name == tmp_path.name and spec.trainer == "hogwild" and spec.eval.splits == ("val", "test")
    cfg = run_config(spec, "a")
    assert cfg["train"]["lr"] == 0.002 and cfg["model"]["head"] == "central" and cfg["task"]["max_start_steps"] == 6
    ev = eval_config(spec, "a", "test", Path("ck.pt"))
    assert ev["task"] == {"max_start_steps": 6}  # the same fixed episodes as training's options; not its scenes
    assert ev["eval"] == {"agent": "checkpoint", "split": "test", "episodes": 40, "workers": 1, "checkpoint": "ck.pt"}


def test_eval_targets_score_each_target_split_through_colman_evals_target_split(tmp_path):
    spec = load_spec(_spec(tmp_path, '[eval]\ntargets = ["seen", "unseen"]\n'))
    (tmp_path / "common.toml").write_text('[task]\ntarget = "Television,Safe"\nmax_start_steps = 6\n')
    assert spec.eval.targets == ("seen", "unseen")
    ev = eval_config(spec, "a", "val", Path("ck.pt"), targets="unseen")
    assert ev["task"] == {"max_start_steps": 6, "target_split": "unseen"}  # the split picks the classes, not --target
    from colman.config import TaskConfig

    assert TaskConfig.from_dict(ev["task"]).targets == ("SideTable", "HousePlant", "DogBed", "Stool")
    assert eval_config(spec, "a", "val", Path("ck.pt"))["task"]["target"] == "Television,Safe"  # no split: its own
    assert load_spec(_spec(tmp_path)).eval.targets == ()  # absent: the run's own targets, one evaluation per split


def test_a_trainer_colman_does_not_have_is_refused(tmp_path):
    spec = load_spec(_spec(tmp_path, 'trainer = "batched"\n'))
    from dataclasses import fields

    from colman.config import A3CConfig

    if any(f.name == "trainer" for f in fields(A3CConfig)):  # the batched learner has landed: passed through
        assert run_config(spec, "a")["train"]["trainer"] == "batched"
    else:
        with pytest.raises(ConfigError, match="only the hogwild trainer"):
            run_config(spec, "a")


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        ('[[step]]\nname = "a"\ncommand = "collect"\n', "used twice"),
        ('[[step]]\nname = "s"\ncommand = "train"\n', "not one of"),
        ('[[step]]\nname = "s"\ncommand = "collect"\nargs = ["--x", "{nope}"]\n', "names no step"),
        ('[eval]\nsplits = ["train"]\n', "'val' and/or 'test'"),
        ('[eval]\nbaselines = ["oracle"]\n', "random, expert"),
        ('[eval]\nscenes = { test = "FloorPlan226" }\nsplits = ["val"]\n', "[eval].scenes"),
        ('[eval]\ntargets = ["all"]\n', "[eval].targets must be a list of 'seen' and/or 'unseen'"),
        ('[eval]\ntargets = ["seen", "seen"]\n', "each once"),
        ("[eval]\ntargets = []\n", "or left out"),
        ('[eval]\ntargets = "seen"\n', "[eval].targets"),
        ("seeds = []\n", "[study].seeds must be a list of distinct seeds"),
        ("seeds = [1, 1]\n", "distinct"),
        ("seeds = [-1]\n", "integers >= 0"),
        ('seeds = "1"\n', "[study].seeds"),
        ('seeds = [1]\n[[run]]\nname = "a-s1"\n', "trains in runs/a-s1, the name of another step or run"),
    ],
)
def test_bad_specs_name_the_problem(tmp_path, extra, words):
    _spec(tmp_path)
    text = (tmp_path / "study.toml").read_text()
    head, runs = text.split("[[run]]", 1)
    (tmp_path / "study.toml").write_text(head + extra + "[[run]]" + runs)
    with pytest.raises(ConfigError, match=None) as e:
        load_spec(tmp_path)
    assert words in str(e.value) and str(tmp_path / "study.toml") in str(e.value)  # the file and the problem


ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("name", ["heads", "encoders", "targets"])
def test_shipped_studies_load_and_every_run_checks_with_its_arguments(tmp_path, name):
    from colman.study.runner import _substitute, check_run_config, step_outputs

    spec = load_spec(ROOT / "configs" / "study" / name)
    outputs = step_outputs(spec, tmp_path)
    for run in spec.runs:
        check_run_config(run.name, run_config(spec, run.name), _substitute(run.args, outputs))
    if name == "targets":  # CNN + SYNC on the seen classes, text vs learned goal, scored on seen and unseen
        assert spec.eval.targets == ("seen", "unseen") and [r.name for r in spec.runs] == ["text", "learned"]
        assert {run_config(spec, r.name)["task"]["target_split"] for r in spec.runs} == {"seen"}
        assert [s.command for s in spec.steps] == ["collect", "finetune-clip"]


def test_a_runs_clip_checkpoint_argument_counts_in_the_config_check(tmp_path):
    """A CNN with a text goal needs CLIP weights for its text tower: the run's --clip-checkpoint argument gives them."""
    from colman.study.runner import check_run_config

    data = {"model": {"encoder": "cnn", "goal_embedding": "text"}, "task": {"target_split": "seen"}}
    check_run_config("text", data, ["--clip-checkpoint", str(tmp_path / "clip_best.pt")])
    check_run_config("text", data, [f"--clip-checkpoint={tmp_path / 'clip_best.pt'}"])
    with pytest.raises(ConfigError, match="needs CLIP weights for its text tower"):
        check_run_config("text", data, [])


def test_seeds_make_one_training_run_per_run_and_seed(tmp_path):
    _spec(tmp_path, "seeds = [1, 2]\n")
    text = (tmp_path / "study.toml").read_text() + '[[run]]\nname = "b"\n'
    (tmp_path / "study.toml").write_text(text)
    spec = load_spec(tmp_path)
    assert spec.seeds == (1, 2)
    assert [(u.name, u.run.name, u.seed) for u in spec.units()] == [
        ("a-s1", "a", 1), ("a-s2", "a", 2), ("b-s1", "b", 1), ("b-s2", "b", 2)]  # fmt: skip
    assert [u.name for u in spec.units("a")] == ["a-s1", "a-s2"]  # --only a run: all its seeds
    assert [u.name for u in spec.units("b-s2")] == ["b-s2"]  # --only one seed's run
    assert spec.units("c") == []
    assert run_config(spec, "a", 2)["run"]["seed"] == 2 and run_config(spec, "a", 2)["train"]["lr"] == 0.002
    assert "run" not in run_config(spec, "a")  # no seed given: the config's own


def test_a_study_without_seeds_keeps_one_run_per_entry_under_its_name(tmp_path):
    spec = load_spec(_spec(tmp_path))
    assert spec.seeds == () and [(u.name, u.seed) for u in spec.units()] == [("a", None)]
