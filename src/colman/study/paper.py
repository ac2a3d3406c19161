"""The COLMAN paper's numbers that a study sets beside its own (100k-episode rows).

Table I (training) and Table II (validation): MD-SPL, episode length, final distance, accuracy (success), reward,
as printed in the COLMAN paper, Tables I and II. Table III: hours, kg CO2eq and km of ICE drive per experiment, the
COLMAN paper, Table III (rows in the order of its Tables I/II; the text pins CNN-D at 37 h / 4 kg, CLIP-D-WT at
31 h / 3.35 kg and CLIP-D-WOT as the slowest). The paper did not run CLIP-S-WT and reports no test split and no
confidence intervals.
"""

from __future__ import annotations

#: The metrics of Tables I/II, in the paper's column order: (key in colman's results, column title).
METRICS = (
    ("md_spl", "MD-SPL ↑"),
    ("ep_length", "Ep len ↓"),
    ("final_distance", "Final dist ↓"),
    ("success", "Success ↑"),
    ("reward", "Reward ↑"),
)


def _row(md_spl: float, ep_length: float, final_distance: float, success: float, reward: float) -> dict[str, float]:
    return {"md_spl": md_spl, "ep_length": ep_length, "final_distance": final_distance, "success": success,
            "reward": reward}  # fmt: skip


#: The COLMAN paper, Table I: quantitative results for training (100K episodes).
TABLE_I = {
    "CNN-S": _row(0.1390, 176.9, 2.228, 0.59, 0.6749),
    "CLIP-S-WOT": _row(0.7489, 67.85, 1.876, 0.96, 0.844),
    "CNN-D": _row(0.3057, 165.4, 1.570, 0.91, -0.3592),
    "CLIP-D-WOT": _row(0.4064, 103.4, 1.529, 0.96, 0.4692),
    "CLIP-D-WT": _row(0.3235, 149.6, 1.535, 0.93, -0.1106),
}

#: The COLMAN paper, Table II: quantitative results for validation (100K episodes).
TABLE_II = {
    "CNN-S": _row(1.158e-27, 500, 3.61, 4.0018e-3, -8.938),
    "CLIP-S-WOT": _row(1.8807e-4, 499.7, 3.088, 0.02211, -7.851),
    "CNN-D": _row(0.1641, 321.8, 2.286, 0.3603, -2.539),
    "CLIP-D-WOT": _row(6.1424e-7, 500, 2.977, 0.09728, -7.143),
    "CLIP-D-WT": _row(0.1582, 290.1, 1.798, 0.4195, -3.334),
}

#: The COLMAN paper, Table III: (hours, kg CO2eq, km of ICE drive) of the 100k-episode runs on a TITAN X.
TABLE_III = {
    "CNN-S": (15.0, 1.62, 6.55),
    "CLIP-S-WOT": (10.0, 1.08, 4.36),
    "CNN-D": (37.0, 4.0, 16.1),
    "CLIP-D-WOT": (43.0, 4.64, 18.7),
    "CLIP-D-WT": (31.0, 3.35, 13.5),
}

#: Names a spec may use for the paper's rows (the paper writes CLIP-D-W(O)T).
ALIASES = {"CLIP-D-W(O)T": "CLIP-D-WOT", "CLIP-S-W(O)T": "CLIP-S-WOT"}


def paper_name(name: str | None) -> str | None:
    """The canonical key of a paper experiment, or None for a name the paper's tables do not have."""
    if name is None:
        return None
    name = ALIASES.get(name, name)
    return name if name in TABLE_II else None
