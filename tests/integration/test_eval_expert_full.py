"""The expert on every fixed val and test episode (2000): it always lifts, at the BFS optimum but for blocking.

Slow (minutes): ``pytest -m slow tests/integration/test_eval_expert_full.py``. Uses the default episode cache
(``$COLMAN_CACHE_DIR/episodes``) unless COLMAN_CACHE_DIR points elsewhere, so a second run skips generation.
"""

from __future__ import annotations

import json

import pytest

from colman.cli.app import main


@pytest.mark.slow
@pytest.mark.parametrize("split", ["val", "test"])
def test_expert_lifts_on_every_fixed_episode(tmp_path, split, capsys):
    assert main(["eval", "--agent", "expert", "--split", split, "--no-emissions", "--runs-dir", str(tmp_path),
                 "--name", split]) == 0  # fmt: skip
    res = json.loads((tmp_path / split / "results.json").read_text())
    assert res["episodes"] == 1000
    assert res["summary"]["all"]["success"]["mean"] == 1.0
    rows = [json.loads(x) for x in (tmp_path / split / "episodes.jsonl").read_text().splitlines()]
    excess = [(r["ep_length"] - r["optimal_agent_steps"]) // 2 for r in rows]
    assert min(excess) == 0 and max(excess) <= 2  # the BFS optimum is a lower bound
    assert sum(e == 0 for e in excess) >= 0.99 * len(rows)  # exactly optimal unless the agents obstruct each other
    print(f"{split}: {sum(e == 0 for e in excess)}/{len(rows)} at the BFS optimum, max excess {max(excess)} joint "
          f"steps, {res['seconds']:.0f} s")  # fmt: skip
