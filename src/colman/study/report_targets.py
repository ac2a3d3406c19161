"""The report's target-class part (``[eval] targets``): seen and unseen classes side by side, per class, and
whether a run's success differs between the two.

Each scene split is scored on one fixed episode set per target-class split (docs/study.md), so two runs on the
same target split are compared with the paired tests of :mod:`colman.study.report`, while one run's seen and
unseen scores come from different episodes: those are compared with Fisher's exact test (unpaired) and the
overlap of their 95% CIs.
"""

from __future__ import annotations

import math
from typing import Any

from colman.classes import SEEN_TARGETS, UNSEEN_TARGETS
from colman.study import stats


def slot_key(split: str, targets: str) -> str:
    """The key of one evaluation slot in report.json: ``val``, or ``val-seen`` with a target-class split."""
    return f"{split}-{targets}" if targets else split


def _metric(summary: dict[str, Any] | None, key: str) -> tuple[float, float] | None:
    """(mean, 95% CI half-width) of ``key``; the CI is NaN where the summary has none (a single episode): it is
    not known, not zero."""
    v = (summary or {}).get(key)
    if not isinstance(v, dict) or v.get("mean") is None:
        return None
    ci = v.get("ci")
    return float(v["mean"]), math.nan if ci is None else float(ci)


def _pm(ci: float) -> str:
    """`` ± 0.05``, or nothing where the CI is not known."""
    return "" if math.isnan(ci) else f" ± {ci:.2g}"


def target_split_comparisons(data: dict[str, Any]) -> list[dict[str, Any]]:
    """Per run and baseline and scene split: success on the first target split vs each later one (Fisher's exact
    test on the two episode sets, CI overlap)."""
    out = []
    targets = list(dict.fromkeys(s["targets"] for s in data["slots"] if s["targets"]))
    for entry in [*data["runs"], *data["baselines"]]:
        for split in data["splits"]:
            for i, ta in enumerate(targets):
                for tb in targets[i + 1 :]:
                    a = entry["eval"].get(slot_key(split, ta))
                    b = entry["eval"].get(slot_key(split, tb))
                    ma, mb = _metric(a, "success"), _metric(b, "success")
                    if a is None or b is None or ma is None or mb is None:
                        continue
                    na, nb = int(a["episodes"]), int(b["episodes"])
                    ka, kb = round(ma[0] * na), round(mb[0] * nb)  # success is 0/1 per episode: exact counts
                    p = stats.fisher_exact(ka, na, kb, nb)
                    overlap = stats.intervals_overlap(ma[0], ma[1], mb[0], mb[1])
                    cis = {True: "overlap", False: "do not overlap", None: "not known (a single episode)"}[overlap]
                    verdict = (f"**significant** (p = {p:.3g} < {stats.ALPHA})" if p < stats.ALPHA
                               else f"not significant (p = {p:.3g})")  # fmt: skip
                    out.append({
                        "name": entry["name"], "split": split, "a": ta, "b": tb, "a_success": [ka, na],
                        "b_success": [kb, nb], "fisher_p": p, "ci_overlap": overlap,
                        "statement": (
                            f"{entry['name']}, {split}: success on {ta} classes {ma[0]:.3f}{_pm(ma[1])} ({ka} of "
                            f"{na}) vs {tb} classes {mb[0]:.3f}{_pm(mb[1])} ({kb} of {nb}), Fisher's exact test "
                            f"{verdict}; 95% CIs {cis}."
                        ),
                    })  # fmt: skip
    return out


def _cell(m: tuple[float, float] | None) -> str:
    return "-" if m is None else f"{m[0]:.3f}{_pm(m[1])}"


def targets_markdown(d: dict[str, Any]) -> list[str]:
    """The report's section on target-class splits (nothing when the study scores the runs' own targets)."""
    targets = list(dict.fromkeys(s["targets"] for s in d["slots"] if s["targets"]))
    if not targets:
        return []
    entries = [(r["name"], r) for r in d["runs"]] + [(f"*{b['name']} agent (reference)*", b) for b in d["baselines"]]
    lines = ["## Seen vs unseen target classes: mean ± 95% CI", ""]
    which = "; ".join(f"{t}: " + ", ".join(_classes(t)) for t in targets)
    lines += [f"Each target split is scored on its own fixed episode set, the same episodes for every row ({which}).",
              ""]  # fmt: skip
    cols = [(metric, t) for metric in ("success", "md_spl") for t in targets]
    names = {"success": "Success", "md_spl": "MD-SPL"}
    for split in d["splits"]:
        lines += [f"**{split}**", "", "| Run | " + " | ".join(f"{names[m]}, {t}" for m, t in cols) + " |",
                  "|---|" + "---:|" * len(cols)]  # fmt: skip
        for label, e in entries:
            cells = [_cell(_metric(e["eval"].get(slot_key(split, t)), m)) for m, t in cols]
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
        lines.append("")
    classes = [c for t in targets for c in _classes(t)]
    lines += ["## Success per target class (share of the class's episodes, episodes in brackets)", ""]
    for split in d["splits"]:
        lines += [f"**{split}**", "", "| Run | " + " | ".join(classes) + " |", "|---|" + "---:|" * len(classes)]
        for label, e in entries:
            per: dict[str, Any] = {}
            for t in targets:
                per |= ((e["eval"].get(slot_key(split, t)) or {}).get("by_target")) or {}
            cells = [f"{per[c]['success']:.2f} ({per[c]['n']})" if per.get(c, {}).get("success") is not None
                     else "-" for c in classes]  # fmt: skip
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += ["## Seen vs unseen classes within a run (different episodes: Fisher's exact test)", ""]
    lines += [f"- {c['statement']}" for c in d.get("target_splits", [])] or ["- nothing to compare yet"]
    lines.append("")
    return lines


def _classes(targets: str) -> tuple[str, ...]:
    return {"seen": SEEN_TARGETS, "unseen": UNSEEN_TARGETS}[targets]
