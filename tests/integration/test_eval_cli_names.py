"""``colman eval``: runs named after what they scored, ``--checkpoint RUN``, episode counts that say what they count."""

from __future__ import annotations

import json

from colman.cli.app import main


def test_checkpoint_by_run_name_names_the_eval_after_the_training_run(tmp_path, capsys):
    runs = str(tmp_path / "runs")
    tiny = ["--serial", "--scenes", "FloorPlan201", "--scene-type", "static", "--max-agent-steps", "24",
            "--no-emissions", "--no-progress", "--val-every", "0", "--runs-dir", runs]  # fmt: skip
    assert main(["train", "--name", "tr", "--episodes", "2", *tiny]) == 0
    capsys.readouterr()
    code = main(["eval", "--checkpoint", "tr", "--scenes", "FloorPlan221,FloorPlan222", "--episodes", "1",
                 "--runs-dir", runs, "--no-emissions", "--episodes-dir", str(tmp_path / "cache")])  # fmt: skip
    assert code == 0
    out = " ".join(capsys.readouterr().out.split())
    (ev,) = [p for p in (tmp_path / "runs").iterdir() if p.name.startswith("eval-")]
    assert ev.name == "eval-tr-ep0000002-val"  # the training run and its episode count
    res = json.loads((ev / "results.json").read_text())
    assert res["agent"].endswith("tr/checkpoints/last.pt") and res["episodes"] == 2
    assert "2 episodes (1 per scene x 2 scenes)" in out


def test_the_summary_says_episodes_are_per_scene(tmp_path, capsys):
    code = main(["eval", "--agent", "expert", "--scenes", "FloorPlan221,FloorPlan222", "--episodes", "2",
                 "--runs-dir", str(tmp_path / "runs"), "--no-emissions", "--episodes-dir", str(tmp_path / "c")])  # fmt: skip
    assert code == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "scoring expert on 4 episodes (2 per scene x 2 scenes)" in out
    assert "4 episodes (2 per scene x 2 scenes) in" in out
    assert [p.name for p in (tmp_path / "runs").iterdir()] == ["eval-expert-val"]


def test_export_policy_writes_an_eval_only_checkpoint_once(tmp_path, capsys):
    runs = str(tmp_path / "runs")
    tiny = ["--serial", "--scenes", "FloorPlan201", "--max-agent-steps", "24", "--no-emissions", "--no-progress",
            "--val-every", "0", "--runs-dir", runs]  # fmt: skip
    assert main(["train", "--name", "tr", "--episodes", "1", *tiny]) == 0
    out = tmp_path / "policy.pt"
    assert main(["eval", "--checkpoint", "tr", "--export-policy", str(out), "--runs-dir", runs]) == 0
    from colman.rl.checkpoint import load_checkpoint

    assert load_checkpoint(out)["optimizer"] is None
    assert out.stat().st_size < (tmp_path / "runs" / "tr" / "checkpoints" / "last.pt").stat().st_size / 2
    capsys.readouterr()
    assert main(["eval", "--checkpoint", "tr", "--export-policy", str(out), "--runs-dir", runs]) == 2
    assert "exists" in capsys.readouterr().err
    assert main(["eval", "--checkpoint", str(out), "--scenes", "FloorPlan221", "--episodes", "1", "--runs-dir", runs,
                 "--no-emissions", "--episodes-dir", str(tmp_path / "c")]) == 0  # fmt: skip


def test_a_second_evaluation_of_the_same_agent_gets_a_numbered_name(tmp_path):
    args = ["eval", "--agent", "random", "--scenes", "FloorPlan221", "--episodes", "1", "--max-agent-steps", "4",
            "--runs-dir", str(tmp_path / "runs"), "--no-emissions", "--episodes-dir", str(tmp_path / "c")]  # fmt: skip
    assert main(args) == 0 and main(args) == 0
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == ["eval-random-val", "eval-random-val-2"]
