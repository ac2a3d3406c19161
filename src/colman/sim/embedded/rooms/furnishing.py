"""Furnishing rules for the embedded living rooms.

The order is the order in which a person furnishes a living room: the TV stand with the TV against a wall,
the sofa facing it across the room, the coffee table between them, armchairs beside the coffee table, side
tables with lamps at the sofa's ends; then, as space allows, storage and other furniture along the walls,
lamps and plants in corners, a dining or desk corner in big rooms; small objects on every surface; and
paintings, a mirror and wall shelves. Every placement goes through :class:`RoomBuilder`, which rejects
anything that would overlap, block the door or the space in front of the TV, or cut the free floor apart.
"""

from __future__ import annotations

import math

from colman.sim.embedded.geometry import Rect, local_to_world, rects_overlap
from colman.sim.embedded.rooms import furniture as F
from colman.sim.embedded.rooms.layout import RoomBuilder, Wall
from colman.sim.embedded.rooms.scene import SceneObject

TURNS = (0.0, 90.0, 180.0, 270.0)


def _yaw_of(vx: float, vz: float) -> float:
    return round(math.degrees(math.atan2(vx, vz)) % 360.0, 6)


def _extent(b: RoomBuilder, wall: Wall, s: float) -> float:
    """How far the room reaches from ``wall`` (at ``s`` along it) straight into the room."""
    t = 0.05
    while t < 12.0:
        x, z = wall.point(s, t + 0.05)
        if not any(r[0] < x < r[2] and r[1] < z < r[3] for r in b.floor_rects):
            break
        t += 0.05
    return t


def place_tv(b: RoomBuilder) -> tuple[Wall, float, SceneObject]:
    """The TV stand against a long wall, the TV on it, and a keep-out zone in front so it can be seen."""
    walls = sorted(b.walls, key=lambda w: -w.length)
    for attempt in range(60):
        wall = walls[min(attempt // 20, len(walls) - 1)] if attempt < 40 else b.rng.choice(walls)
        rec = F.tv_stand(b.rng)
        if wall.length < rec.width + 0.6:
            continue
        s = b.rng.uniform(rec.width / 2 + 0.3, wall.length - rec.width / 2 - 0.3)
        if _extent(b, wall, s) < 3.5:
            continue
        stand = b.place_against("TVStand", rec, wall, s)
        if stand is None:
            continue
        width = min(rec.width - 0.15, b.rng.uniform(0.9, 1.35))
        tv_rec = F.television(width, round(width * 0.56, 3))
        cx, cz = wall.point(s, 0.02 + rec.depth / 2 - 0.04)
        b.place("Television", tv_rec, cx, cz, wall.yaw, base_y=rec.height, parent=stand, obstacle=True, check=False)
        b.add_keepout(wall, s - rec.width / 2 - 0.35, s + rec.width / 2 + 0.35, rec.depth + 1.1)
        wall.busy.append((s - rec.width / 2, s + rec.width / 2, 0.0, b.wall_height))
        return wall, s, stand
    raise AssertionError(f"{b.name}: no wall takes a TV stand")  # pragma: no cover - rooms are >= 4 m


def place_seating(b: RoomBuilder, wall: Wall, s_tv: float) -> None:
    """Sofa facing the TV, coffee table between, armchairs at its sides, side tables at the sofa's ends."""
    rec = F.sofa(b.rng)
    extent = _extent(b, wall, s_tv)
    yaw = (wall.yaw + 180.0) % 360.0
    dists = [extent - rec.depth / 2 - 0.03] if extent < 4.8 else [b.rng.uniform(3.0, 3.6) + rec.depth / 2]
    dists += [extent - rec.depth / 2 - 0.03, 3.2 + rec.depth / 2]
    sofa = None
    for dist in dists:
        for lateral in (0.0, 0.25, -0.25, 0.5, -0.5, 0.8, -0.8, 1.1, -1.1):
            x, z = wall.point(s_tv + lateral, dist)
            sofa = b.place("Sofa", rec, x, z, yaw)
            if sofa is not None:
                break
        if sofa is not None:
            break
    if sofa is None:
        return
    d = wall.dir
    front = dist - rec.depth / 2
    ct = F.coffee_table(b.rng)
    ct_dist = front - b.rng.uniform(0.38, 0.5) - ct.depth / 2
    x, z = wall.point(s_tv + lateral, ct_dist)
    table = b.place("CoffeeTable", ct, x, z, yaw)
    n_arm = b.rng.weighted([0, 1, 2], [0.25, 0.4, 0.35])
    for side in b.rng.shuffled([1.0, -1.0])[:n_arm]:
        ac = F.armchair(b.rng)
        off = (ct.width / 2 if table else 0.6) + 0.45 + ac.depth / 2
        x, z = wall.point(s_tv + lateral + side * off, ct_dist if table else front - 0.8)
        b.place("ArmChair", ac, x, z, _yaw_of(-side * d[0], -side * d[1]))
    for side in (1.0, -1.0):
        if not b.rng.chance(0.6):
            continue
        size, h = b.rng.uniform(0.4, 0.55), b.rng.uniform(0.5, 0.62)
        st = F.block(size, size, h)
        x, z = wall.point(s_tv + lateral + side * (rec.width / 2 + 0.05 + size / 2), dist + (rec.depth - size) / 2)
        obj = b.place("SideTable", st, x, z, yaw)
        if obj is not None and b.rng.chance(0.7):
            dr = F.Recipe(size - 0.08, 0.02, 0.12, [(-size / 2 + 0.04, h - 0.16, size / 2, size / 2 - 0.04, h - 0.04,
                                                     size / 2 + 0.02)])  # fmt: skip
            b.place("Drawer", dr, x, z, yaw, parent=obj, obstacle=True, check=False)


def _dresser(b: RoomBuilder, wall: Wall, s: float, kind: str) -> SceneObject | None:
    w, d = b.rng.uniform(0.8, 1.4), b.rng.uniform(0.42, 0.52)
    h = b.rng.uniform(0.75, 1.1) if kind == "Dresser" else b.rng.uniform(0.8, 1.9)
    rec = F.block(w, d, h)
    obj = b.place_against(kind, rec, wall, s)
    if obj is None or kind != "Dresser":
        return obj
    _, cx, cz, yaw, _ = b.placement[obj.object_id]
    rows, cols = b.rng.randint(2, 3), b.rng.randint(1, 2)
    for r in range(rows):
        y1 = h - 0.05 - r * (h - 0.1) / rows
        y0 = y1 - (h - 0.1) / rows + 0.03
        for c in range(cols):
            x0 = -w / 2 + 0.04 + c * (w - 0.08) / cols
            x1 = x0 + (w - 0.08) / cols - 0.02
            dr = F.Recipe(x1 - x0, 0.02, y1 - y0, [(x0, y0, d / 2, x1, y1, d / 2 + 0.02)])
            b.place("Drawer", dr, cx, cz, yaw, parent=obj, obstacle=True, check=False)
    return obj


def _on_wall(b: RoomBuilder, kind: str, tries: int = 25, corner: bool = False, wall: Wall | None = None,
             near: float | None = None) -> SceneObject | None:  # fmt: skip
    """Place one piece of furniture of ``kind`` against some wall (near a corner if asked)."""
    for _ in range(tries):
        w = wall or b.rng.weighted(b.walls, [x.length for x in b.walls])
        rec = _recipe(b, kind)
        if rec is None:
            return _dresser(b, w, b.rng.uniform(0.6, max(0.61, w.length - 0.6)), kind) if kind in (
                "Dresser", "Cabinet") else None  # fmt: skip
        if near is not None:
            s = near + b.rng.choice([-1.0, 1.0]) * b.rng.uniform(0.75, 1.1)
        elif corner:
            s = b.rng.choice([rec.width / 2 + 0.05, w.length - rec.width / 2 - 0.05])
        else:
            s = b.rng.uniform(rec.width / 2 + 0.05, max(rec.width / 2 + 0.06, w.length - rec.width / 2 - 0.05))
        base_y = b.rng.uniform(1.0, 1.5) if kind == "Shelf" else 0.0
        obj = b.place_against(kind, rec, w, s, base_y=base_y, obstacle=True)
        if obj is not None:
            return obj
    return None


def _recipe(b: RoomBuilder, kind: str) -> F.Recipe | None:
    r = b.rng
    table = {
        "ShelvingUnit": lambda: F.shelving_unit(r),
        "FloorLamp": lambda: F.floor_lamp(r),
        "HousePlant": lambda: F.house_plant(r),
        "GarbageCan": lambda: F.block(r.uniform(0.26, 0.34), r.uniform(0.26, 0.34), r.uniform(0.32, 0.45)),
        "Safe": lambda: F.block(r.uniform(0.38, 0.5), r.uniform(0.38, 0.5), r.uniform(0.4, 0.6)),
        "DogBed": lambda: F.block(r.uniform(0.6, 0.9), r.uniform(0.5, 0.7), r.uniform(0.16, 0.24)),
        "Box": lambda: F.block(r.uniform(0.35, 0.55), r.uniform(0.3, 0.45), r.uniform(0.25, 0.45)),
        "Statue": lambda: F.block(r.uniform(0.25, 0.35), r.uniform(0.25, 0.35), r.uniform(0.6, 1.1)),
        "WateringCan": F.watering_can,
        "Boots": F.boots,
        "Stool": lambda: F.stool(r),
        "Ottoman": lambda: F.block(r.uniform(0.5, 0.75), r.uniform(0.5, 0.75), r.uniform(0.36, 0.45)),
        "Shelf": lambda: F.Recipe(
            w := r.uniform(0.6, 1.2),
            0.26,
            0.03,
            [(-w / 2, 0.0, -0.13, w / 2, 0.03, 0.13)],
            [(-w / 2 + 0.03, -0.1, w / 2 - 0.03, 0.11, 0.03)],
        ),  # fmt: skip
    }
    return table[kind]() if kind in table else None


def _free(b: RoomBuilder, kind: str, rec: F.Recipe, tries: int = 30) -> tuple[SceneObject, float, float, float] | None:
    x0, z0, x1, z1 = (min(r[0] for r in b.floor_rects), min(r[1] for r in b.floor_rects),
                      max(r[2] for r in b.floor_rects), max(r[3] for r in b.floor_rects))  # fmt: skip
    for _ in range(tries):
        x, z, yaw = b.rng.uniform(x0 + 0.8, x1 - 0.8), b.rng.uniform(z0 + 0.8, z1 - 0.8), b.rng.choice(TURNS)
        obj = b.place(kind, rec, x, z, yaw)
        if obj is not None:
            return obj, x, z, yaw
    return None


def place_dining(b: RoomBuilder) -> None:
    rec = F.dining_table(b.rng)
    got = _free(b, "DiningTable", rec, tries=40)
    if got is None:
        return
    _, x, z, yaw = got
    (fx, fz), (rx, rz) = (math.sin(math.radians(yaw)), math.cos(math.radians(yaw))), (
        math.cos(math.radians(yaw)), -math.sin(math.radians(yaw)))  # fmt: skip
    seats = [(fx, fz, rec.depth), (-fx, -fz, rec.depth), (rx, rz, rec.width), (-rx, -rz, rec.width)]
    for vx, vz, size in seats[: b.rng.randint(2, 4)]:
        ch = F.chair(b.rng)
        off = size / 2 + 0.05 + ch.depth / 2
        b.place("Chair", ch, x + vx * off, z + vz * off, _yaw_of(-vx, -vz))


def place_desk(b: RoomBuilder) -> None:
    for _ in range(25):
        w = b.rng.weighted(b.walls, [x.length for x in b.walls])
        rec = F.desk(b.rng)
        s = b.rng.uniform(rec.width / 2 + 0.05, max(rec.width / 2 + 0.06, w.length - rec.width / 2 - 0.05))
        desk = b.place_against("Desk", rec, w, s)
        if desk is not None:
            ch = F.chair(b.rng)
            x, z = w.point(s, 0.02 + rec.depth + 0.02 + ch.depth / 2)
            b.place("Chair", ch, x, z, (w.yaw + 180.0) % 360.0)
            return


#: Extra furniture: (type, probability, how many at most, placement).
EXTRAS = [
    ("ShelvingUnit", 0.55, 1, "wall"),
    ("Dresser", 0.45, 1, "wall"),
    ("Cabinet", 0.4, 1, "wall"),
    ("FloorLamp", 0.8, 2, "corner"),
    ("HousePlant", 0.85, 3, "corner"),
    ("GarbageCan", 0.5, 1, "wall"),
    ("Safe", 0.25, 1, "corner"),
    ("DogBed", 0.3, 1, "wall"),
    ("Box", 0.35, 1, "corner"),
    ("Statue", 0.25, 1, "corner"),
    ("WateringCan", 0.3, 1, "wall"),
    ("Boots", 0.4, 1, "door"),
    ("Shelf", 0.5, 2, "wall"),
    ("Stool", 0.3, 1, "free"),
    ("Ottoman", 0.35, 1, "free"),
]


def furnish(b: RoomBuilder) -> Wall:
    wall, s_tv, _ = place_tv(b)
    place_seating(b, wall, s_tv)
    area = sum((r[2] - r[0]) * (r[3] - r[1]) for r in b.floor_rects)
    if area > 28 and b.rng.chance(0.55):
        place_dining(b)
    if b.rng.chance(0.4):
        place_desk(b)
    for kind, p, most, how in EXTRAS:
        for _ in range(b.rng.randint(1, most)):
            if not b.rng.chance(p):
                continue
            if how == "free":
                rec = _recipe(b, kind)
                if rec is not None:
                    _free(b, kind, rec)
            elif how == "door":
                _on_wall(b, kind, wall=b.door_wall, near=b.door_s)
            else:
                _on_wall(b, kind, corner=how == "corner")
    place_small_objects(b)
    return wall


#: What stands on each kind of surface.
ON_SURFACE = {
    "CoffeeTable": ["RemoteControl", "Book", "Newspaper", "Laptop", "Bowl", "Vase", "Candle", "TissueBox", "CellPhone",
                    "KeyChain", "Watch", "CreditCard", "Pen", "Pencil", "Plate", "Statue", "RoomDecor"],
    "TVStand": ["RemoteControl", "Vase", "Statue", "Book", "HousePlant", "Box", "Candle", "RoomDecor"],
    "SideTable": ["DeskLamp", "Vase", "Candle", "Book", "Watch", "KeyChain", "CellPhone", "TissueBox", "HousePlant"],
    "Dresser": ["Vase", "Statue", "Box", "Book", "HousePlant", "TissueBox", "Candle", "KeyChain", "Watch", "RoomDecor",
                "DeskLamp"],
    "Cabinet": ["Vase", "Statue", "Box", "Book", "HousePlant", "Candle", "RoomDecor"],
    "ShelvingUnit": ["Book", "Book", "Vase", "Statue", "Box", "Candle", "RoomDecor", "HousePlant"],
    "Shelf": ["Book", "Vase", "Statue", "Candle", "RoomDecor"],
    "Desk": ["Laptop", "DeskLamp", "Pen", "Pencil", "Book", "CellPhone", "Newspaper", "CreditCard"],
    "DiningTable": ["Plate", "Plate", "Bowl", "Vase", "Candle", "Newspaper"],
    "Sofa": ["RemoteControl", "Newspaper", "Book", "CellPhone"],
    "ArmChair": ["Book", "Newspaper"],
    "Ottoman": ["Book", "Newspaper"],
    "Stool": ["Book"],
    "Safe": ["Box"],
}  # fmt: skip


def _small_recipe(b: RoomBuilder, kind: str) -> F.Recipe:
    if kind == "DeskLamp":
        return F.desk_lamp(b.rng)
    if kind == "HousePlant":
        return F.house_plant(b.rng, small=True)
    return F.small(kind, b.rng)


def place_small_objects(b: RoomBuilder) -> None:
    """Pillows on seats, then a few small objects on every surface, never overlapping and under the next shelf."""
    for o in list(b.objects):
        if o.object_type in ("Sofa", "ArmChair"):
            rec, cx, cz, yaw, _ = b.placement[o.object_id]
            n = b.rng.randint(1, 3) if o.object_type == "Sofa" else b.rng.randint(0, 1)
            seat_w = rec.width - 0.32
            for k in range(n):
                p = F.small("Pillow", b.rng)
                lx = -seat_w / 2 + seat_w * (k + 0.5) / n if o.object_type == "Sofa" else 0.0
                lz = -rec.depth / 2 + 0.22 + p.depth / 2
                (fx, fz), (rx, rz) = ((math.sin(math.radians(yaw)), math.cos(math.radians(yaw))),
                                      (math.cos(math.radians(yaw)), -math.sin(math.radians(yaw))))  # fmt: skip
                b.place("Pillow", p, cx + lx * rx + lz * fx, cz + lx * rz + lz * fz, yaw, base_y=0.45, parent=o,
                        check=False)  # fmt: skip
    for owner, rect, y, headroom in list(b.surfaces):
        pool = ON_SURFACE.get(owner.object_type)
        if not pool:
            continue
        area = (rect[2] - rect[0]) * (rect[3] - rect[1])
        n = b.rng.randint(0, max(1, min(4, int(area / 0.12))))
        taken: list[Rect] = [o.footprint for o in b.objects if o.parent == owner.object_id]
        for _ in range(n):
            kind = b.rng.choice(pool)
            for _try in range(12):
                rec = _small_recipe(b, kind)
                if rec.height > headroom:
                    break
                yaw = b.rng.choice(TURNS)
                half = (rec.width / 2, rec.depth / 2) if yaw in (0.0, 180.0) else (rec.depth / 2, rec.width / 2)
                if rect[2] - rect[0] < 2 * half[0] or rect[3] - rect[1] < 2 * half[1]:
                    break
                x = b.rng.uniform(rect[0] + half[0], rect[2] - half[0])
                z = b.rng.uniform(rect[1] + half[1], rect[3] - half[1])
                parts = [local_to_world(p, x, z, yaw, y) for p in rec.parts]
                fp = (min(p[0] for p in parts), min(p[2] for p in parts), max(p[3] for p in parts),
                      max(p[5] for p in parts))  # fmt: skip
                if any(rects_overlap(fp, t, 0.02) for t in taken):
                    continue
                b.place(kind, rec, x, z, yaw, base_y=y, parent=owner, check=False)
                taken.append(fp)
                break


def decorate(b: RoomBuilder) -> None:
    """Paintings and perhaps a mirror on free wall spans, above whatever stands below them."""
    for kind, n in (("Painting", b.rng.randint(1, 3)), ("Mirror", b.rng.weighted([0, 1], [0.55, 0.45]))):
        for _ in range(n):
            for _try in range(30):
                w = b.rng.weighted(b.walls, [x.length for x in b.walls])
                width = b.rng.uniform(0.5, 1.2) if kind == "Painting" else b.rng.uniform(0.45, 0.8)
                height = b.rng.uniform(0.4, 0.9) if kind == "Painting" else b.rng.uniform(0.7, 1.1)
                y0 = b.rng.uniform(1.25, 1.55) if kind == "Painting" else b.rng.uniform(0.95, 1.2)
                if y0 + height > b.wall_height - 0.12 or w.length < width + 0.4:
                    continue
                s0 = b.rng.uniform(0.2, w.length - 0.2 - width)
                if b.place_on_wall(kind, w, s0, s0 + width, y0, y0 + height, depth=0.03) is not None:
                    break
