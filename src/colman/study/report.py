"""A study's report: ``report.md`` and ``report.json`` (atomically), ``figures/fig5-7.png``.

- Tables I/II-style: per run the last training means (Table I: train/*) and the fixed val / test episodes' means
  with 95% CIs (Table II-style), each beside the COLMAN paper's row for the experiment the spec names;
- Table III from the runs' emissions (colman's emissions report) beside the paper's Table III;
- Figures 5-7 from the training logs (colman's plots);
- which differences are significant: McNemar's exact test (success) and the sign test plus a paired bootstrap
  interval (MD-SPL) on the same fixed episodes, and whether the 95% CIs overlap (:mod:`colman.study.stats`).

The report is written whatever the state of the study; an unfinished study's report says what is missing.
"""

from __future__ import annotations

import datetime as _dt
import json
from itertools import combinations
from pathlib import Path
from typing import Any

from colman.errors import ColmanError
from colman.evaluation.compare import run_rows
from colman.evaluation.plots import plot_figures
from colman.study import paper, stats
from colman.study import report_coordination as coordination
from colman.study import report_seeds as seeds
from colman.study.report_targets import slot_key, target_split_comparisons, targets_markdown
from colman.study.spec import StudySpec
from colman.study.state import baseline_name, eval_name, final_checkpoint, plan, slot_label, target_splits
from colman.tasks.metrics import mean_ci
from colman.tracking.atomic import atomic_write_text
from colman.tracking.emissions_report import emissions_report, experiment_name
from colman.tracking.run import git_description, read_run_config


def _records(run_dir: Path) -> dict[tuple[str, int], dict[str, Any]]:
    path = run_dir / "episodes.jsonl"
    if not path.is_file():
        return {}
    rows = [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]
    return {(r["scene"], int(r["index"])): r for r in rows}


def _eval_summary(run_dir: Path) -> dict[str, Any] | None:
    path = run_dir / "results.json"
    if not path.is_file():
        return None
    res = json.loads(path.read_text(encoding="utf-8"))
    allbin = res.get("summary", {}).get("all", {})
    by_target = {t: {"success": (v.get("success") or {}).get("mean"), "n": v.get("n")}
                 for t, v in res.get("by_target", {}).items()}  # fmt: skip
    if not by_target and len(res.get("targets") or []) == 1:  # one class drawn: colman eval writes no breakdown
        by_target = {
            res["targets"][0]: {"success": (allbin.get("success") or {}).get("mean"), "n": res.get("episodes")}
        }
    return {k: allbin.get(k) for k, _ in (*paper.METRICS, *coordination.MEASURES)} | {
        "episodes": res.get("episodes"),
        "targets": res.get("targets"),
        "by_target": by_target,
    }


def _train_means(run_dir: Path) -> dict[str, Any] | None:
    if not (run_dir / "config.json").is_file():
        return None
    for row in run_rows(run_dir):
        if row["source"].startswith("train"):
            return {"source": row["source"]} | {k: (row[k][0] if row.get(k) else None) for k, _ in paper.METRICS}
    return None


def _experiment(run_dir: Path) -> str | None:
    try:
        return experiment_name(read_run_config(run_dir)["configs"]) or None
    except (ColmanError, KeyError):
        return None


def compare(name_a: str, a: dict[tuple[str, int], dict[str, Any]], name_b: str,
            b: dict[tuple[str, int], dict[str, Any]], split: str) -> dict[str, Any]:  # fmt: skip
    """The paired tests of two runs' episode records on their common episodes, and a sentence saying what they show."""
    keys = sorted(set(a) & set(b))
    out: dict[str, Any] = {"split": split, "a": name_a, "b": name_b, "paired_episodes": len(keys)}
    if not keys:
        out["statement"] = f"{name_a} vs {name_b} ({split}): no common episodes, nothing to compare"
        return out
    sa = [float(a[k]["success"]) for k in keys]
    sb = [float(b[k]["success"]) for k in keys]
    ma = [float(a[k]["md_spl"]) for k in keys]
    mb = [float(b[k]["md_spl"]) for k in keys]
    (msa, csa), (msb, csb) = mean_ci(sa), mean_ci(sb)
    (mma, cma), (mmb, cmb) = mean_ci(ma), mean_ci(mb)
    mc = stats.mcnemar_exact(sa, sb)
    sign = stats.sign_test(ma, mb)
    diff, lo, hi = stats.paired_bootstrap_ci(ma, mb)
    out["success"] = {"a": msa, "a_ci": csa, "b": msb, "b_ci": csb, "mcnemar": mc,
                      "ci_overlap": stats.intervals_overlap(msa, csa, msb, csb)}  # fmt: skip
    out["md_spl"] = {"a": mma, "a_ci": cma, "b": mmb, "b_ci": cmb, "sign_test": sign,
                     "bootstrap_mean_diff": diff, "bootstrap_ci": [lo, hi],
                     "ci_overlap": stats.intervals_overlap(mma, cma, mmb, cmb)}  # fmt: skip
    out["statement"] = _statement(name_a, name_b, split, len(keys), out["success"], out["md_spl"])
    return out


def _verdict(p: float, a: float, b: float, name_a: str, name_b: str) -> str:
    if p < stats.ALPHA:
        better = name_a if a > b else name_b
        return f"**significant** (p = {p:.3g} < {stats.ALPHA}): {better} is higher"
    return f"not significant (p = {p:.3g})"


def _statement(name_a: str, name_b: str, split: str, n: int, s: dict[str, Any], m: dict[str, Any]) -> str:
    ov = {True: "95% CIs overlap", False: "95% CIs do not overlap", None: "95% CIs not known (a single episode)"}
    lo, hi = m["bootstrap_ci"]
    return (
        f"{name_a} vs {name_b}, {split} ({n} paired episodes): success {s['a']:.3f} vs {s['b']:.3f}, McNemar's exact "
        f"test {_verdict(s['mcnemar']['p'], s['a'], s['b'], name_a, name_b)} ({s['mcnemar']['a_only']} episodes "
        f"only {name_a} solved, {s['mcnemar']['b_only']} only {name_b}; {ov[s['ci_overlap']]}); MD-SPL "
        f"{m['a']:.3f} vs {m['b']:.3f}, sign test {_verdict(m['sign_test']['p'], m['a'], m['b'], name_a, name_b)} "
        f"(paired difference {m['bootstrap_mean_diff']:+.3f}, bootstrap 95% interval [{lo:+.3f}, {hi:+.3f}]; "
        f"{ov[m['ci_overlap']]})."
    )


def _clip_notes(spec: StudySpec, out: Path) -> list[str]:
    """What the study's own CLIP is: trained from which start on how many frames (not the paper's CLIP)."""
    import torch  # start-up time: torch loads only to write or read a checkpoint

    notes = []
    for step in spec.steps:
        ckpt = out / "runs" / step.name / "clip_best.pt"
        if step.command != "finetune-clip" or not ckpt.is_file():
            continue
        try:
            meta = torch.load(ckpt, map_location="cpu", weights_only=True, mmap=True)
        except Exception:  # the note is worth less than the report
            continue
        frames = meta.get("data", {}).get("frames", {})
        start = meta.get("start_weights", "?")
        total = sum(int(v) for v in frames.values()) if isinstance(frames, dict) else frames
        split = ", ".join(f"{v} {k}" for k, v in frames.items()) if isinstance(frames, dict) else "?"
        start_text = "random initialisation" if str(start) in ("none", "random") else f"start weights {start}"
        notes.append(
            f"The CLIP of this study ({step.name}: open_clip {meta.get('open_clip_model')}) was fine-tuned by "
            f"`colman finetune-clip` from {start_text} on {total} frames collected by `colman collect` on the "
            f"embedded simulator ({split}); it is **not the paper's CLIP** (OpenAI's pretrained ViT-B-32 "
            f"fine-tuned on AI2-THOR frames), which cannot be fetched on this machine."
        )
    return notes


def _cell(v: Any, ci: Any = None) -> str:
    if v is None or (isinstance(v, float) and v != v):
        return "-"
    text = f"{v:.4g}"
    return text if ci is None or ci != ci else f"{text} ± {ci:.2g}"


def _eval_cell(summary: dict[str, Any] | None, key: str) -> str:
    v = (summary or {}).get(key)
    return _cell(v.get("mean"), v.get("ci")) if isinstance(v, dict) else "-"


def build(spec: StudySpec, out: Path) -> dict[str, Any]:
    """Everything the report says, as JSON-able data."""
    runs_dir = out / "runs"
    items = plan(spec, out)
    git = git_description() or ""
    rev = next((line.split(": ", 1)[1] for line in git.splitlines() if line.startswith("revision: ")), "unknown")
    state = next((line.split(": ", 1)[1] for line in git.splitlines() if line.startswith("state: ")), "")
    data: dict[str, Any] = {
        "format": "colman-study-report", "version": 1, "study": spec.name, "title": spec.title,
        "about": spec.about, "trainer": spec.trainer, "episodes": spec.episodes, "splits": list(spec.eval.splits),
        "targets": list(spec.eval.targets),
        "eval_episodes_per_scene": spec.eval.episodes, "commit": rev, "tree": state,
        "generated": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "complete": all(i.state == "done" for i in items),
        "missing": [f"{i.kind} {i.name}: {i.detail}" for i in items if i.state != "done"],
        "clip_notes": _clip_notes(spec, out), "runs": [], "baselines": [], "comparisons": [],
    }  # fmt: skip
    slots = [(split, t) for split in spec.eval.splits for t in target_splits(spec)]
    data["slots"] = [{"key": slot_key(*sl), "split": sl[0], "targets": sl[1]} for sl in slots]
    records: dict[str, dict[str, dict]] = {slot_key(*sl): {} for sl in slots}
    for unit in spec.units():
        episodes, _ = final_checkpoint(out, unit.name)
        entry: dict[str, Any] = {"name": unit.name, "config": unit.run.name, "seed": unit.seed,
                                 "paper": paper.paper_name(unit.run.paper), "episodes": episodes,
                                 "experiment": _experiment(runs_dir / unit.name),
                                 "train": _train_means(runs_dir / unit.name), "eval": {}}  # fmt: skip
        for split, targets in slots:
            key = slot_key(split, targets)
            ev_dir = runs_dir / eval_name(unit.name, split, targets, episodes)
            entry["eval"][key] = _eval_summary(ev_dir) if episodes >= spec.episodes else None
            if entry["eval"][key] is not None:
                records[key][unit.name] = _records(ev_dir)
        data["runs"].append(entry)
    for agent in spec.eval.baselines:
        data["baselines"].append({"name": agent, "eval": {slot_key(*sl): _eval_summary(runs_dir / baseline_name(agent, *sl))
                                                          for sl in slots}})  # fmt: skip
    data["seeds"] = list(spec.seeds)
    data["configurations"] = seeds.configurations(spec, data["runs"], list(records)) if spec.seeds else []
    data["seed_comparisons"] = []
    for split, targets in slots:
        key, label = slot_key(split, targets), slot_label(split, targets)
        where = {"scene_split": split, "targets": targets}
        if spec.seeds:
            data["seed_comparisons"] += [c | where for c in seeds.seed_comparisons(data["configurations"], key, label)]
            pooled = seeds.pooled_comparisons(data["configurations"], data["runs"], records[key], label, compare)
            data["comparisons"] += [c | where for c in pooled]
            continue
        for a, b in combinations([r.name for r in spec.runs if r.name in records[key]], 2):
            data["comparisons"].append(compare(a, records[key][a], b, records[key][b], label) | where)
    data["target_splits"] = target_split_comparisons(data) if spec.eval.targets else []
    data["figures"] = _figures(spec, out)
    data["coordination_figure"] = coordination.figure(out, [out / "runs" / u.name for u in spec.units()])
    data["emissions_markdown"], data["emissions_note"] = _emissions(out)
    log = out / "commands.jsonl"
    data["commands"] = _commands(log)
    return data


def _commands(log: Path) -> list[dict[str, Any]]:
    """The commands the study ran (a line cut short by a kill -9 is left out)."""
    out = []
    for line in log.read_text(encoding="utf-8").splitlines() if log.is_file() else []:
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


def _figures(spec: StudySpec, out: Path) -> list[str]:
    dirs = [out / "runs" / u.name for u in spec.units() if (out / "runs" / u.name / "metrics.jsonl").is_file()]
    if not dirs:
        return []
    return [str(p.relative_to(out)) for p in plot_figures(dirs, out / "figures")]


def _emissions(out: Path) -> tuple[str, str]:
    try:
        text, notes = emissions_report([out / "runs"], fmt="markdown")
    except ColmanError as e:
        return "", f"no emissions table: {e}"
    return text, f"{len(notes)} run folder(s) without emissions data" if notes else ""


def to_markdown(d: dict[str, Any]) -> str:
    lines = [f"# Study: {d['title']}", ""]
    lines += [f"Made by `colman study run` (study `{d['study']}`) at commit `{d['commit']}` ({d['tree']} tree), "
              f"{d['generated']}. Trainer: `{d['trainer']}`; budget {d['episodes']} training episodes per run; "
              f"evaluation: {d['eval_episodes_per_scene']} fixed episodes per scene of "
              f"{' and '.join(d['splits'])}"
              + (f", each on the {' and '.join(d['targets'])} target classes" if d["targets"] else "") + ".", ""]  # fmt: skip
    if not d["complete"]:
        lines += ["**Unfinished study**: not done yet: " + "; ".join(d["missing"]) + ".", ""]
    if d["about"]:
        lines += ["## The configuration and why", "", d["about"], ""]
    lines += [*(f"{n}\n" for n in d["clip_notes"])]
    head = "| Run | Experiment | " + " | ".join(t for _, t in paper.METRICS) + " |"
    rule = "|---|---|" + "---:|" * len(paper.METRICS)
    lines += ["## Table I-style: training (last logged train/* means)", "", head, rule]
    for r in d["runs"]:
        t = r["train"] or {}
        lines.append(f"| {r['name']} ({t.get('source', 'not trained')}) | {r['experiment'] or '-'} | "
                     + " | ".join(_cell(t.get(k)) for k, _ in paper.METRICS) + " |")  # fmt: skip
    for name in dict.fromkeys(r["paper"] for r in d["runs"] if r["paper"]):
        lines.append(f"| *paper, Table I (100k episodes)* | {name} | "
                     + " | ".join(_cell(paper.TABLE_I[name][k]) for k, _ in paper.METRICS) + " |")  # fmt: skip
    for sl in d["slots"]:
        split, key = sl["split"], sl["key"]
        title = "Table II-style: validation" if split == "val" else "Test split (the paper reports none)"
        which = f" of the {sl['targets']} target classes" if sl["targets"] else ""
        over = " (a configuration: over its seeds; a seed: over its episodes)" if d["seeds"] else ""
        lines += ["", f"## {title}: fixed {split} episodes{which}, mean ± 95% CI{over}", "", head, rule]
        for r in d["runs"] if not d["seeds"] else ():
            s = r["eval"].get(key)
            n = f", {s['episodes']} ep" if s else ""
            lines.append(f"| {r['name']} ({r['episodes']} training ep{n}) | {r['experiment'] or '-'} | "
                         + " | ".join(_eval_cell(s, k) for k, _ in paper.METRICS) + " |")  # fmt: skip
        lines += seeds.table_rows(d, key, _eval_cell) if d["seeds"] else []
        for b in d["baselines"]:
            s = b["eval"].get(key)
            lines.append(f"| *{b['name']} agent (reference)* | - | " + " | ".join(_eval_cell(s, k) for k, _ in paper.METRICS) + " |")  # fmt: skip
        if split == "val":
            for name in dict.fromkeys(r["paper"] for r in d["runs"] if r["paper"]):
                lines.append(f"| *paper, Table II (100k episodes)* | {name} | "
                             + " | ".join(_cell(paper.TABLE_II[name][k]) for k, _ in paper.METRICS) + " |")  # fmt: skip
    lines += ["", *targets_markdown(d)[:-1]] if d["targets"] else []  # its own blank line ends it: not two
    lines += ["", "## Which differences are significant", ""]
    if d["seeds"]:
        lines += seeds.significance_lines(d)
    else:
        lines += [f"- {c['statement']}" for c in d["comparisons"]] or ["- nothing to compare yet"]
    lines += [] if d["seeds"] else ["", f"Tests on the same fixed episodes, two-sided, at {stats.ALPHA}: McNemar's exact test on success, "
              "the exact sign test on MD-SPL (ties left out) with a paired bootstrap interval of its mean difference "
              "(2000 resamples, seed 0); CIs are 1.96 sd / sqrt(n), as in the tables. Several pairs are tested: read "
              "a p-value near 0.05 with care.", ""]  # fmt: skip
    lines += coordination.markdown(d)
    lines += ["## Table III-style: time and emissions (measured by CodeCarbon)", ""]
    lines += [d["emissions_markdown"].rstrip() or d["emissions_note"], ""]
    if d["emissions_note"] and d["emissions_markdown"]:
        lines += [d["emissions_note"], ""]
    named = list(dict.fromkeys(r["paper"] for r in d["runs"] if r["paper"]))
    if named:
        lines += ["The COLMAN paper, Table III (100k episodes, NVIDIA TITAN X, estimated with an online calculator):", "",
                  "| Experiment | Hours | kg CO2eq | ICE drive km |", "|---|---:|---:|---:|"]  # fmt: skip
        lines += [f"| {n} | {paper.TABLE_III[n][0]:g} | {paper.TABLE_III[n][1]:g} | {paper.TABLE_III[n][2]:g} |"
                  for n in named]  # fmt: skip
        lines.append("")
    if d["figures"]:
        lines += ["## Figures 5-7 (from the training logs)", ""]
        lines += [f"![{Path(f).stem}]({f})" for f in d["figures"]] + [""]
    if d["commands"]:
        lines += ["## Commands run", "", "```"]
        lines += [f"colman {' '.join(c['args'])}  # exit {c['rc']}, {c['seconds']} s" for c in d["commands"]]
        lines += ["```", ""]
    return "\n".join(lines)


def write_report(spec: StudySpec, out: Path) -> Path:
    """Write ``report.json`` and ``report.md`` in ``out``; returns the Markdown file."""
    data = build(spec, out)
    atomic_write_text(out / "report.json", json.dumps(_clean(data), indent=2, allow_nan=False) + "\n")
    path = out / "report.md"
    atomic_write_text(path, to_markdown(data))
    return path


def _clean(obj: Any) -> Any:
    """NaN -> None (strict JSON, as every colman JSON file)."""
    if isinstance(obj, float) and obj != obj:
        return None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    return obj
