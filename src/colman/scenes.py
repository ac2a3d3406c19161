"""Scene sets of the FurnLift task: the 30 living rooms FloorPlan201-230 and their train / val / test split.

The split is Cordial Sync's (``TRAIN_SCENE_NAMES[20:40]`` in its ``constants.py``) and the COLMAN code's (``src/core/utils/constants.py``): FloorPlan201-220
train, 221-225 validation, 226-230 test. A scene spec is one of the set names or a comma-separated list of scene
names (``FloorPlan201,FloorPlan202``); sets and names can be mixed (``living-val,FloorPlan201``).
"""

from __future__ import annotations

import re

from colman.errors import ConfigError, did_you_mean

#: All FurnLift living rooms, in order.
LIVING_ROOMS: tuple[str, ...] = tuple(f"FloorPlan{i}" for i in range(201, 231))

#: Named scene sets.
SCENE_SETS: dict[str, tuple[str, ...]] = {
    "living": LIVING_ROOMS,
    "living-train": LIVING_ROOMS[0:20],
    "living-val": LIVING_ROOMS[20:25],
    "living-test": LIVING_ROOMS[25:30],
}

#: Scene set of each evaluation split.
SPLIT_SETS: dict[str, str] = {"train": "living-train", "val": "living-val", "test": "living-test"}

_NAME_RE = re.compile(r"^floorplan(\d+)(?:_physics)?$", flags=re.IGNORECASE)


def _canonical(name: str) -> str | None:
    """``FloorPlan221`` for ``FloorPlan221`` / ``floorplan221`` / ``FloorPlan221_physics``; None if not a living room."""
    m = _NAME_RE.match(name)
    if m is None:
        return None
    canon = f"FloorPlan{int(m.group(1))}"
    return canon if canon in LIVING_ROOMS else None


#: Letters typed for the digits they look like (``FloorPlan2O1``: a capital O for the zero).
_DIGIT_LOOKALIKES = str.maketrans("oOlIi", "00111")


def _look_alike(name: str) -> str | None:
    """The living room a name means when some of its digits were typed as look-alike letters, else None."""
    if name[:9].lower() != "floorplan":
        return None
    return _canonical(name[:9] + name[9:].translate(_DIGIT_LOOKALIKES))


def resolve_scenes(spec: str | list[str] | tuple[str, ...]) -> list[str]:
    """The scene names a spec stands for, in order, without duplicates.

    Raises ConfigError (one line, the fix included) for an empty spec or an unknown name.
    """
    parts = spec if isinstance(spec, list | tuple) else str(spec).split(",")
    out: list[str] = []
    for raw in parts:
        item = str(raw).strip()
        if not item:
            continue
        names = SCENE_SETS.get(item.lower())
        if names is None:
            canon = _canonical(item)
            if canon is None:
                meant = _look_alike(item)  # difflib would rank FloorPlan221 above FloorPlan201 for FloorPlan2O1
                hint = f" (did you mean {meant}?)" if meant else did_you_mean(item, [*SCENE_SETS, *LIVING_ROOMS])
                raise ConfigError(
                    f"unknown scene {item!r}{hint}; use a set ({', '.join(SCENE_SETS)}) or living-room names "
                    f"FloorPlan201 ... FloorPlan230, comma-separated"
                )
            names = (canon,)
        for n in names:
            if n not in out:
                out.append(n)
    if not out:
        raise ConfigError(f"no scenes in {spec!r}; pass --scenes with a set such as living-train or scene names")
    return out


def split_scenes(split: str) -> list[str]:
    """The scenes of an evaluation split (``train``, ``val`` or ``test``)."""
    if split not in SPLIT_SETS:
        raise ConfigError(f"unknown split {split!r}; use one of {', '.join(SPLIT_SETS)}")
    return list(SCENE_SETS[SPLIT_SETS[split]])


def scene_number(name: str) -> int:
    """201 for FloorPlan201 (used to seed per-scene episode generation)."""
    canon = _canonical(name)
    if canon is None:
        raise ConfigError(f"unknown scene {name!r}; living rooms are FloorPlan201 ... FloorPlan230")
    return int(canon[len("FloorPlan") :])
