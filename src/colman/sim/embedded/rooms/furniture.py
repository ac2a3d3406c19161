"""Furniture as unions of boxes, in the object's local frame.

Local frame: the object stands on y = 0, centred on x = z = 0, ``width`` along x, ``depth`` along z, and
its front faces +z (a sofa's seat, a TV's screen, a dresser's drawers). :func:`colman.sim.embedded.geometry.
local_to_world` turns and places it. Sizes are those of ordinary furniture (and close to AI2-THOR's assets),
drawn from ranges so that rooms differ.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from colman.sim.embedded.geometry import Box
from colman.sim.embedded.rng import StableRandom

Surface = tuple[float, float, float, float, float]  # local x0, z0, x1, z1, top y


@dataclass
class Recipe:
    """Geometry of one piece of furniture in its local frame."""

    width: float
    depth: float
    height: float
    parts: list[Box]
    surfaces: list[Surface] = field(default_factory=list)  # where small objects can stand


def _legs(w: float, d: float, h: float, t: float = 0.05, inset: float = 0.03) -> list[Box]:
    x0, x1 = -w / 2 + inset, w / 2 - inset - t
    z0, z1 = -d / 2 + inset, d / 2 - inset - t
    return [(x, 0.0, z, x + t, h, z + t) for x in (x0, x1) for z in (z0, z1)]


def _table(w: float, d: float, h: float, top: float = 0.05) -> Recipe:
    parts = [(-w / 2, h - top, -d / 2, w / 2, h, d / 2), *_legs(w, d, h - top)]
    return Recipe(w, d, h, parts, [(-w / 2 + 0.05, -d / 2 + 0.05, w / 2 - 0.05, d / 2 - 0.05, h)])


def _seat(w: float, d: float, h: float, seat_h: float, arm: float, back: float) -> Recipe:
    """Sofa / armchair: a seat block, a back rest and two arm rests."""
    parts: list[Box] = [
        (-w / 2 + arm, 0.0, -d / 2 + back, w / 2 - arm, seat_h, d / 2),
        (-w / 2, 0.0, -d / 2, w / 2, h, -d / 2 + back),
    ]
    if arm > 0:
        parts += [(-w / 2, 0.0, -d / 2 + back, -w / 2 + arm, seat_h + 0.17, d / 2),
                  (w / 2 - arm, 0.0, -d / 2 + back, w / 2, seat_h + 0.17, d / 2)]  # fmt: skip
    return Recipe(w, d, h, parts, [(-w / 2 + arm, -d / 2 + back, w / 2 - arm, d / 2, seat_h)])


def sofa(rng: StableRandom) -> Recipe:
    return _seat(rng.uniform(1.7, 2.4), rng.uniform(0.85, 0.95), rng.uniform(0.8, 0.92), 0.45, 0.16, 0.22)


def armchair(rng: StableRandom) -> Recipe:
    return _seat(rng.uniform(0.8, 0.95), rng.uniform(0.8, 0.9), rng.uniform(0.8, 0.95), 0.45, 0.15, 0.2)


def chair(rng: StableRandom) -> Recipe:
    w, d = rng.uniform(0.42, 0.5), rng.uniform(0.42, 0.5)
    seat = 0.46
    parts = [(-w / 2, seat - 0.04, -d / 2, w / 2, seat, d / 2), *_legs(w, d, seat - 0.04, 0.04, 0.0),
             (-w / 2, seat, -d / 2, w / 2, rng.uniform(0.85, 0.95), -d / 2 + 0.05)]  # fmt: skip
    return Recipe(w, d, parts[-1][4], parts, [])


def stool(rng: StableRandom) -> Recipe:
    s, h = rng.uniform(0.32, 0.4), rng.uniform(0.45, 0.7)
    parts = [(-s / 2, h - 0.05, -s / 2, s / 2, h, s / 2), (-0.04, 0.0, -0.04, 0.04, h - 0.05, 0.04),
             (-s / 2 + 0.03, 0.0, -s / 2 + 0.03, s / 2 - 0.03, 0.03, s / 2 - 0.03)]  # fmt: skip
    return Recipe(s, s, h, parts, [])


def coffee_table(rng: StableRandom) -> Recipe:
    return _table(rng.uniform(0.9, 1.3), rng.uniform(0.5, 0.7), rng.uniform(0.4, 0.48))


def dining_table(rng: StableRandom) -> Recipe:
    return _table(rng.uniform(1.2, 1.7), rng.uniform(0.8, 1.0), 0.76)


def desk(rng: StableRandom) -> Recipe:
    w, d, h = rng.uniform(1.0, 1.4), rng.uniform(0.55, 0.7), 0.76
    parts = [(-w / 2, h - 0.04, -d / 2, w / 2, h, d / 2), (-w / 2, 0.0, -d / 2, -w / 2 + 0.04, h - 0.04, d / 2),
             (w / 2 - 0.04, 0.0, -d / 2, w / 2, h - 0.04, d / 2),
             (-w / 2 + 0.04, 0.3, -d / 2, w / 2 - 0.04, h - 0.04, -d / 2 + 0.03)]  # fmt: skip
    return Recipe(w, d, h, parts, [(-w / 2 + 0.05, -d / 2 + 0.05, w / 2 - 0.05, d / 2 - 0.05, h)])


def block(w: float, d: float, h: float) -> Recipe:
    """A solid box (cabinet bodies, side tables, stands); its top is a surface."""
    return Recipe(w, d, h, [(-w / 2, 0.0, -d / 2, w / 2, h, d / 2)], [(-w / 2 + 0.03, -d / 2 + 0.03, w / 2 - 0.03,
                                                                      d / 2 - 0.03, h)])  # fmt: skip


def tv_stand(rng: StableRandom) -> Recipe:
    w, d, h = rng.uniform(1.3, 2.0), rng.uniform(0.4, 0.5), rng.uniform(0.45, 0.6)
    r = block(w, d, h - 0.08)
    r.parts.append((-w / 2 + 0.04, h - 0.08, -d / 2, w / 2 - 0.04, h, d / 2))  # a slightly inset top shelf
    r.parts[0] = (-w / 2, 0.08, -d / 2, w / 2, h - 0.08, d / 2)
    r.parts.append((-w / 2 + 0.05, 0.0, -d / 2 + 0.05, w / 2 - 0.05, 0.08, d / 2 - 0.05))  # plinth
    r.height = h
    r.surfaces = [(-w / 2 + 0.05, -d / 2 + 0.03, w / 2 - 0.05, d / 2 - 0.03, h)]
    return r


def television(width: float, screen_h: float) -> Recipe:
    """A flat TV on a small foot: foot, neck and screen panel (the screen faces +z)."""
    parts = [(-0.18, 0.0, -0.11, 0.18, 0.03, 0.11), (-0.04, 0.03, -0.03, 0.04, 0.1, 0.03),
             (-width / 2, 0.1, -0.035, width / 2, 0.1 + screen_h, 0.035)]  # fmt: skip
    return Recipe(width, 0.22, 0.1 + screen_h, parts, [])


def shelving_unit(rng: StableRandom) -> Recipe:
    w, d, h = rng.uniform(0.8, 1.2), rng.uniform(0.32, 0.4), rng.uniform(1.4, 1.9)
    t = 0.03
    parts: list[Box] = [(-w / 2, 0.0, -d / 2, -w / 2 + t, h, d / 2), (w / 2 - t, 0.0, -d / 2, w / 2, h, d / 2),
                        (-w / 2 + t, 0.0, -d / 2, w / 2 - t, h, -d / 2 + 0.015)]  # fmt: skip
    surfaces: list[Surface] = []
    levels = 4
    for k in range(levels + 1):
        y = 0.05 + k * (h - 0.05) / levels
        parts.append((-w / 2 + t, y - t, -d / 2, w / 2 - t, y, d / 2))
        surfaces.append((-w / 2 + t + 0.02, -d / 2 + 0.03, w / 2 - t - 0.02, d / 2 - 0.02, y))
    return Recipe(w, d, h, parts, surfaces)


def floor_lamp(rng: StableRandom) -> Recipe:
    h = rng.uniform(1.45, 1.8)
    parts = [(-0.15, 0.0, -0.15, 0.15, 0.03, 0.15), (-0.02, 0.03, -0.02, 0.02, h - 0.3, 0.02),
             (-0.2, h - 0.3, -0.2, 0.2, h, 0.2)]  # fmt: skip
    return Recipe(0.4, 0.4, h, parts, [])


def desk_lamp(rng: StableRandom) -> Recipe:
    h = rng.uniform(0.35, 0.5)
    parts = [(-0.07, 0.0, -0.07, 0.07, 0.02, 0.07), (-0.012, 0.02, -0.012, 0.012, h - 0.15, 0.012),
             (-0.11, h - 0.15, -0.11, 0.11, h, 0.11)]  # fmt: skip
    return Recipe(0.22, 0.22, h, parts, [])


def house_plant(rng: StableRandom, small: bool = False) -> Recipe:
    s = rng.uniform(0.12, 0.18) if small else rng.uniform(0.28, 0.4)
    pot = s * (0.9 if small else 1.1)
    h = rng.uniform(0.25, 0.4) if small else rng.uniform(0.7, 1.4)
    leaf = s * 1.3
    parts = [(-s / 2, 0.0, -s / 2, s / 2, pot, s / 2), (-leaf / 2, pot, -leaf / 2, leaf / 2, h, leaf / 2),
             (-leaf / 3, h, -leaf / 3, leaf / 3, h + leaf * 0.4, leaf / 3)]  # fmt: skip
    return Recipe(leaf, leaf, h + leaf * 0.4, parts, [])


def boots() -> Recipe:
    parts = [(-0.14, 0.0, -0.14, -0.03, 0.3, 0.14), (0.03, 0.0, -0.14, 0.14, 0.3, 0.14)]
    return Recipe(0.28, 0.28, 0.3, parts, [])


def laptop() -> Recipe:
    parts = [(-0.17, 0.0, -0.12, 0.17, 0.02, 0.12), (-0.17, 0.02, -0.12, 0.17, 0.24, -0.1)]
    return Recipe(0.34, 0.24, 0.24, parts, [])


def watering_can() -> Recipe:
    parts = [(-0.1, 0.0, -0.07, 0.1, 0.2, 0.07), (0.1, 0.1, -0.015, 0.22, 0.14, 0.015)]
    return Recipe(0.32, 0.14, 0.2, parts, [])


#: Small objects that stand on surfaces: (width, depth, height) in metres.
SMALL_SIZES: dict[str, tuple[float, float, float]] = {
    "Book": (0.16, 0.23, 0.04),
    "TissueBox": (0.23, 0.12, 0.11),
    "CreditCard": (0.086, 0.054, 0.006),
    "Plate": (0.26, 0.26, 0.025),
    "KeyChain": (0.06, 0.05, 0.02),
    "Vase": (0.13, 0.13, 0.28),
    "Pencil": (0.19, 0.012, 0.012),
    "Pen": (0.15, 0.014, 0.014),
    "Bowl": (0.19, 0.19, 0.08),
    "RemoteControl": (0.06, 0.19, 0.025),
    "Watch": (0.045, 0.045, 0.012),
    "Newspaper": (0.3, 0.4, 0.012),
    "CellPhone": (0.075, 0.15, 0.01),
    "Candle": (0.08, 0.08, 0.14),
    "Statue": (0.12, 0.12, 0.3),
    "RoomDecor": (0.16, 0.16, 0.2),
    "Box": (0.3, 0.24, 0.2),
    "Pillow": (0.45, 0.14, 0.42),
}


def small(object_type: str, rng: StableRandom) -> Recipe:
    """A small object: a box of its class size, varied by up to 15 percent."""
    if object_type == "Laptop":
        return laptop()
    w, d, h = SMALL_SIZES[object_type]
    k = rng.uniform(0.85, 1.15)
    w, d, h = w * k, d * k, h * k
    return Recipe(w, d, h, [(-w / 2, 0.0, -d / 2, w / 2, h, d / 2)], [])
