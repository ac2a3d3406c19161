"""The report's coordination part: whether the two agents' joint policy coordinates, per run on the fixed val
episodes and, for SYNC, over its training.

A SYNC policy starts as a fixed, nearly 50/50 mixture of two independent policies (the reply classifiers start
small, so every step's mixture weights are about equal): it coordinates only once its reply channel learns to
pick a component per step. What shows it (each a mean over an episode's steps, then over episodes; colman eval
records them per episode, :class:`colman.rl.episode_loop.JointDiagnostics`):

- the distance of the joint policy from the product of its marginals (L1; 0 for independent agents) and its
  invalid probability mass (exactly one agent picks up);
- SYNC's mixture weights: the largest (1/K while uninformative) and their spread over the steps;
- how often the sampled joint action was the expert's, and how often each agent's action was.

The figure draws the SYNC runs' validation rounds of the first three (and the mixture weights) against training
episodes, from their ``metrics.jsonl``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from colman.errors import ColmanError
from colman.evaluation.plots import COORDINATION, plot_panels
from colman.tracking.run import read_run_config

#: The measures summarised per run: (key in colman eval's summary, column title).
MEASURES = (
    ("dist_to_low_rank", "Dist rank-1"),
    ("invalid_prob_mass", "Invalid mass"),
    ("mixture_max_weight", "Max mix weight"),
    ("mixture_weight_sd", "Mix weight sd"),
    ("expert_joint_agreement", "Expert joint"),
    ("expert_agent_agreement", "Expert agent"),
)


def _head(run_dir: Path) -> str | None:
    try:
        return str(read_run_config(run_dir)["configs"]["model"]["head"])
    except (ColmanError, KeyError):
        return None


def figure(out: Path, runs: list[Path]) -> str | None:
    """figures/coordination.png for the SYNC runs with validation rounds in their logs (their path relative to
    ``out``), None when there are none."""
    sync = [r for r in runs if (r / "metrics.jsonl").is_file() and _head(r) == "sync"]
    if not any('"val/dist_to_low_rank"' in (r / "metrics.jsonl").read_text(encoding="utf-8") for r in sync):
        return None
    path = plot_panels(sync, COORDINATION, "SYNC's coordination over training", out / "figures" / "coordination.png")
    return str(path.relative_to(out))


def _cell(summary: dict[str, Any] | None, key: str) -> str:
    v = (summary or {}).get(key)
    if not isinstance(v, dict) or v.get("mean") is None:
        return "-"
    ci = v.get("ci")
    return f"{v['mean']:.3g}" + ("" if ci is None or ci != ci else f" ± {ci:.2g}")


def markdown(d: dict[str, Any]) -> list[str]:
    """The section: per run its coordination measures on each split's fixed episodes (mean ± 95% CI over
    episodes), and the SYNC figure; nothing when no run was scored with them."""
    slots = [s["key"] for s in d["slots"]]
    rows = [(r, key) for key in slots for r in d["runs"]
            if any(((r["eval"].get(key) or {}).get(m) or {}).get("mean") is not None for m, _ in MEASURES)]  # fmt: skip
    if not rows:
        return []
    lines = ["## Coordination: the joint policy on the fixed episodes", "",
             "| Run | Episodes | " + " | ".join(t for _, t in MEASURES) + " |",
             "|---|---|" + "---:|" * len(MEASURES)]  # fmt: skip
    lines += [f"| {r['name']} | {key} | " + " | ".join(_cell(r["eval"].get(key), m) for m, _ in MEASURES) + " |"
              for r, key in rows]  # fmt: skip
    lines += ["", "Means over each episode's steps, then over episodes (± 95% CI). Dist rank-1: the L1 distance of "
              "the joint policy from the product of its marginals (0: the agents act independently); invalid mass: "
              "its probability that exactly one agent picks up; max mix weight and its sd over steps: SYNC's "
              "mixture (1/2 and 0 for a mixture of 2 that has not learned to choose); expert joint / agent: the "
              "share of steps whose sampled joint action was the expert's, and of agent-actions that were.", ""]  # fmt: skip
    if d.get("coordination_figure"):
        lines += [f"![SYNC's coordination over training]({d['coordination_figure']})", ""]
    return lines
