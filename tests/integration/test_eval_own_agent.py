"""``colman eval --agent module:factory``: your own policy from the command line, with clear errors."""

from __future__ import annotations

import json
import sys

import pytest

from colman.cli.app import main

AGENT = '''
class Passer:
    """Always Pass; counts the episodes it was reset for."""

    needs_frames = False

    def __init__(self, configs):
        self.episodes = 0

    def reset(self, env, episode):
        self.env = env
        self.episodes += 1

    def act(self, observations, infos):
        p = self.env.action_names.index("Pass")
        return {a: p for a in self.env.possible_agents}


def make(configs):
    return Passer(configs)


def broken(configs):
    return object()
'''


@pytest.fixture
def own_agent(tmp_path, monkeypatch):
    (tmp_path / "my_agents.py").write_text(AGENT)
    monkeypatch.syspath_prepend(str(tmp_path))
    yield "my_agents"
    sys.modules.pop("my_agents", None)


def _eval(tmp_path, agent: str, *extra: str) -> int:
    return main(["eval", "--agent", agent, "--scenes", "FloorPlan221", "--episodes", "2", "--max-agent-steps", "10",
                 "--runs-dir", str(tmp_path / "runs"), "--episodes-dir", str(tmp_path / "cache"), "--no-emissions",
                 *extra])  # fmt: skip


def test_a_factory_from_the_command_line_is_scored(tmp_path, own_agent):
    assert _eval(tmp_path, "my_agents:make") == 0
    (run,) = (tmp_path / "runs").iterdir()
    assert run.name == "eval-my_agents-make-val"
    res = json.loads((run / "results.json").read_text())
    assert res["agent"] == "my_agents:make" and res["episodes"] == 2
    assert res["summary"]["all"]["success"]["mean"] == 0.0  # it only ever passes
    assert res["summary"]["all"]["ep_length"]["mean"] == 10.0


@pytest.mark.parametrize(
    ("agent", "words"),
    [("no_such_module_x:make", "cannot import no_such_module_x"), ("my_agents:nothing", "has no 'nothing'"),
     ("my_agents:broken", "without reset and act"), ("expret", "did you mean expert")],
)  # fmt: skip
def test_bad_factories_are_one_line_errors_that_write_nothing(tmp_path, own_agent, capsys, agent, words):
    capsys.readouterr()
    assert _eval(tmp_path, agent) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())
