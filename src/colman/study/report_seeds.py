"""The report's across-seed part (``[study] seeds``): each configuration's mean over its seeds with a 95% interval
over seeds beside the per-seed values, and which configurations differ across seeds.

Every seed of every configuration is scored on the same fixed episodes, so two configurations can be compared two
ways: across seeds (Welch's t-test on the per-seed means: what a second seed would show, the question a reviewer
asks) and per episode (the paired tests of :mod:`colman.study.report` with the seeds' episode records pooled, each
seed of one configuration paired with the same seed of the other: what these fixed episodes show). The first is
the answer; the second is kept as a second line, since it measures episode noise, not seed noise.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from itertools import combinations
from typing import Any

from colman.study import paper, stats

#: The metrics compared across seeds in the significance list (all of Table II's are summarised).
COMPARED = (("success", "success"), ("md_spl", "MD-SPL"))

Records = dict[tuple[Any, ...], dict[str, Any]]


def _metric_mean(summary: dict[str, Any] | None, key: str) -> float | None:
    v = (summary or {}).get(key)
    return float(v["mean"]) if isinstance(v, dict) and v.get("mean") is not None else None


def configurations(spec: Any, units: list[dict[str, Any]], slots: list[str]) -> list[dict[str, Any]]:
    """Per ``[[run]]`` entry: its seeds' units, and per evaluation slot and metric the per-seed means
    ({"seed", "value"}), their mean and the 95% interval over seeds (:func:`colman.study.stats.seed_interval`)."""
    out = []
    for run in spec.runs:
        mine = [u for u in units if u["config"] == run.name]
        conf: dict[str, Any] = {"name": run.name, "paper": paper.paper_name(run.paper), "seeds": [u["seed"] for u in mine],
                                "experiment": next((u["experiment"] for u in mine if u["experiment"]), None),
                                "eval": {}}  # fmt: skip
        for slot in slots:
            metrics = {}
            for key, _ in paper.METRICS:
                per_seed = [{"seed": u["seed"], "value": v} for u in mine
                            if (v := _metric_mean(u["eval"].get(slot), key)) is not None]  # fmt: skip
                mean, ci = stats.seed_interval([p["value"] for p in per_seed])
                metrics[key] = {"mean": mean, "ci": ci, "per_seed": per_seed}
            conf["eval"][slot] = metrics
        out.append(conf)
    return out


def _verdict(p: float, diff: float, a: str, b: str) -> str:
    if math.isnan(p):
        return "not tested (fewer than 2 seeds)"
    if p < stats.ALPHA:
        return f"**significant** (p = {p:.3g} < {stats.ALPHA}): {a if diff > 0 else b} is higher"
    return f"not significant (p = {p:.3g})"


def _pm(ci: float) -> str:
    return "" if math.isnan(ci) else f" ± {ci:.3f}"


def seed_comparisons(confs: list[dict[str, Any]], slot: str, label: str) -> list[dict[str, Any]]:
    """Welch's t-test of every pair of configurations' per-seed means (success, MD-SPL) on one slot, and a
    sentence saying what it shows."""
    out = []
    for a, b in combinations(confs, 2):
        ma, mb = a["eval"][slot], b["eval"][slot]
        if not ma["success"]["per_seed"] or not mb["success"]["per_seed"]:
            continue
        entry: dict[str, Any] = {"split": label, "a": a["name"], "b": b["name"],
                                 "seeds": [len(ma["success"]["per_seed"]), len(mb["success"]["per_seed"])]}  # fmt: skip
        parts = []
        for key, title in COMPARED:
            va = [p["value"] for p in ma[key]["per_seed"]]
            vb = [p["value"] for p in mb[key]["per_seed"]]
            test = stats.welch_t_test(va, vb)
            entry[key] = {"a": ma[key]["mean"], "a_ci": ma[key]["ci"], "b": mb[key]["mean"], "b_ci": mb[key]["ci"],
                          "welch": test}  # fmt: skip
            lo, hi = test["ci"]
            interval = (
                "" if math.isnan(lo) else f", difference {test['diff']:+.3f}, 95% interval [{lo:+.3f}, {hi:+.3f}]"
            )
            parts.append(f"{title} {ma[key]['mean']:.3f}{_pm(ma[key]['ci'])} vs {mb[key]['mean']:.3f}"
                         f"{_pm(mb[key]['ci'])}, Welch's t-test {_verdict(test['p'], test['diff'], a['name'], b['name'])}"
                         f"{interval}")  # fmt: skip
        n_a, n_b = entry["seeds"]
        seeds = f"{n_a} seeds each" if n_a == n_b else f"{n_a} and {n_b} seeds"
        entry["statement"] = (
            f"{a['name']} vs {b['name']}, {label} ({seeds}, mean ± 95% CI over seeds): " + "; ".join(parts) + "."
        )
        out.append(entry)
    return out


def pooled_records(units: list[dict[str, Any]], records: dict[str, Records], config: str) -> Records:
    """A configuration's episode records over its seeds, keyed (seed, scene, index): each seed pairs with the same
    seed of another configuration on the same fixed episodes."""
    out: Records = {}
    for u in units:
        if u["config"] == config and u["name"] in records:
            out.update({(u["seed"], *key): rec for key, rec in records[u["name"]].items()})
    return out


def pooled_comparisons(confs: list[dict[str, Any]], units: list[dict[str, Any]], records: dict[str, Records],
                       label: str, compare: Callable[..., dict[str, Any]]) -> list[dict[str, Any]]:  # fmt: skip
    """The paired per-episode tests (``compare``: :func:`colman.study.report.compare`) of every pair of
    configurations, the seeds' episodes pooled."""
    pooled = {c["name"]: pooled_records(units, records, c["name"]) for c in confs}
    return [compare(a, pooled[a], b, pooled[b], f"{label}, seeds pooled")
            for a, b in combinations([c["name"] for c in confs if pooled[c["name"]]], 2)]  # fmt: skip


def _cell(m: dict[str, Any]) -> str:
    if m["mean"] is None or (isinstance(m["mean"], float) and math.isnan(m["mean"])):
        return "-"
    return f"{m['mean']:.4g}" + ("" if m["ci"] is None or math.isnan(m["ci"]) else f" ± {m['ci']:.2g}")


def table_rows(d: dict[str, Any], slot: str, unit_cell: Callable[[dict[str, Any] | None, str], str]) -> list[str]:
    """The Table II-style rows of one slot: per configuration its mean ± 95% CI over seeds, then one row per seed
    (the seed's mean ± 95% CI over its episodes)."""
    lines = []
    for c in d["configurations"]:
        m = c["eval"][slot]
        seeds = ", ".join(str(p["seed"]) for p in m["success"]["per_seed"]) or "none scored yet"
        lines.append(f"| **{c['name']}** (over seeds {seeds}) | {c['experiment'] or '-'} | "
                     + " | ".join(_cell(m[k]) for k, _ in paper.METRICS) + " |")  # fmt: skip
        for u in (u for u in d["runs"] if u["config"] == c["name"]):
            s = u["eval"].get(slot)
            n = f", {s['episodes']} ep" if s else ""
            lines.append(f"| {c['name']}, seed {u['seed']} ({u['episodes']} training ep{n}) | | "
                         + " | ".join(unit_cell(s, k) for k, _ in paper.METRICS) + " |")  # fmt: skip
    return lines


def significance_lines(d: dict[str, Any]) -> list[str]:
    """The significance list of a seeded study: across seeds first, then the pooled per-episode tests."""
    lines = ["### Across seeds (Welch's t-test on the per-seed means)", ""]
    lines += [f"- {c['statement']}" for c in d["seed_comparisons"]] or ["- nothing to compare yet"]
    lines += ["", "### Per episode, seeds pooled (the paired tests: episode noise, not seed noise)", ""]
    lines += [f"- {c['statement']}" for c in d["comparisons"]] or ["- nothing to compare yet"]
    lines += ["", f"Across seeds: each seed's mean over the fixed episodes is one sample; the interval is Student's "
              f"t with n - 1 degrees of freedom times the sample sd over sqrt(n), and Welch's t-test compares two "
              f"configurations without assuming equal variances (two-sided, at {stats.ALPHA}). With 3 seeds only "
              "large, consistent differences are significant; read the per-seed values beside them. Per episode: "
              "McNemar's exact test on success and the exact sign test on MD-SPL (ties left out) with a paired "
              "bootstrap interval (2000 resamples, seed 0), each seed paired with the same seed of the other "
              "configuration on the same episodes.", ""]  # fmt: skip
    return lines
