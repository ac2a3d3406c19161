"""Colours, procedural textures and light for the embedded renderer.

Every class has its own base colour and surface pattern (wood grain, fabric weave, leaves, a screen ...), so
an encoder has real evidence to tell the 50 classes apart; instances vary only in brightness (``tint``).
Light is a fixed sky light from above plus per-face factors and a gentle fall-off with depth. All functions
work on flat arrays of pixels, so the renderer shades a whole frame or only the pixels that changed.
"""

from __future__ import annotations

import numpy as np

# pattern codes
PLAIN, WOOD, GRAIN, FABRIC, LEAVES, METAL, SCREEN, STRIPES, DOTS, PAINTING, GLASS, TILES, PLANKS, CARPET, WALL, \
    SLATS, STONE, PAPER, PANEL = range(19)  # fmt: skip

#: Base colour (linear 0-1 RGB) and pattern of each class.
CLASS_STYLE: dict[str, tuple[tuple[float, float, float], int]] = {
    "Floor": ((0.6, 0.45, 0.3), PLANKS),
    "Painting": ((0.75, 0.6, 0.45), PAINTING),
    "Book": ((0.6, 0.14, 0.14), STRIPES),
    "Box": ((0.74, 0.57, 0.36), GRAIN),
    "Curtains": ((0.6, 0.5, 0.75), STRIPES),
    "Statue": ((0.86, 0.85, 0.8), STONE),
    "Laptop": ((0.3, 0.32, 0.36), METAL),
    "Television": ((0.06, 0.07, 0.1), SCREEN),
    "HousePlant": ((0.2, 0.52, 0.18), LEAVES),
    "TissueBox": ((0.3, 0.55, 0.85), DOTS),
    "CreditCard": ((0.9, 0.72, 0.15), PLAIN),
    "Plate": ((0.96, 0.96, 0.98), PLAIN),
    "KeyChain": ((0.72, 0.72, 0.78), METAL),
    "GarbageCan": ((0.38, 0.42, 0.38), METAL),
    "FloorLamp": ((0.97, 0.88, 0.62), FABRIC),
    "Vase": ((0.22, 0.45, 0.62), STONE),
    "DeskLamp": ((0.92, 0.7, 0.4), METAL),
    "Pencil": ((0.97, 0.82, 0.1), PLAIN),
    "Pillow": ((0.88, 0.45, 0.3), FABRIC),
    "Bowl": ((0.82, 0.6, 0.42), STONE),
    "RemoteControl": ((0.12, 0.12, 0.14), DOTS),
    "Watch": ((0.78, 0.66, 0.32), METAL),
    "Pen": ((0.12, 0.22, 0.65), PLAIN),
    "Newspaper": ((0.87, 0.86, 0.8), PAPER),
    "Window": ((0.68, 0.83, 0.97), GLASS),
    "LightSwitch": ((0.97, 0.97, 0.93), PLAIN),
    "SideTable": ((0.62, 0.4, 0.24), WOOD),
    "Drawer": ((0.5, 0.32, 0.2), PANEL),
    "ArmChair": ((0.58, 0.17, 0.22), FABRIC),
    "DiningTable": ((0.52, 0.33, 0.18), WOOD),
    "CoffeeTable": ((0.4, 0.26, 0.15), WOOD),
    "Shelf": ((0.78, 0.72, 0.62), GRAIN),
    "TVStand": ((0.2, 0.2, 0.23), GRAIN),
    "Sofa": ((0.22, 0.3, 0.52), FABRIC),
    "Chair": ((0.64, 0.5, 0.3), WOOD),
    "WateringCan": ((0.3, 0.66, 0.36), METAL),
    "Boots": ((0.32, 0.2, 0.12), PLAIN),
    "CellPhone": ((0.16, 0.16, 0.22), SCREEN),
    "Ottoman": ((0.72, 0.6, 0.34), FABRIC),
    "Desk": ((0.74, 0.63, 0.5), GRAIN),
    "Safe": ((0.26, 0.28, 0.32), METAL),
    "Dresser": ((0.8, 0.74, 0.65), GRAIN),
    "Cabinet": ((0.46, 0.52, 0.43), PANEL),
    "ShelvingUnit": ((0.56, 0.45, 0.34), WOOD),
    "Mirror": ((0.82, 0.87, 0.9), GLASS),
    "DogBed": ((0.62, 0.36, 0.52), CARPET),
    "Candle": ((0.97, 0.93, 0.8), PLAIN),
    "RoomDecor": ((0.82, 0.3, 0.62), DOTS),
    "Stool": ((0.36, 0.3, 0.28), WOOD),
    "Blinds": ((0.92, 0.9, 0.82), SLATS),
}

AGENT_COLOURS = [(0.95, 0.5, 0.1), (0.1, 0.72, 0.74), (0.6, 0.3, 0.85), (0.7, 0.85, 0.15)]
FLOOR_PATTERNS = {"planks": PLANKS, "tiles": TILES, "carpet": CARPET}

#: Light factor per face normal code: +x, -x, +y (tops, floor), -y (undersides, ceiling), +z, -z.
FACE_LIGHT = np.array([0.8, 0.7, 1.0, 0.8, 0.9, 0.66], dtype=np.float32)


def _hash(i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """A cheap integer hash of two integer arrays -> floats in [0, 1)."""
    h = (i.astype(np.int64) * 73856093) ^ (j.astype(np.int64) * 19349663)
    h = (h ^ (h >> 13)) * 1274126177
    return ((h >> 7) & 1023).astype(np.float32) / 1024.0


def pattern(code: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Brightness of procedural patterns at texture coordinates (u, v) in metres (flat arrays)."""
    out = np.ones(u.shape, dtype=np.float32)
    for c in np.unique(code):
        m = code == c
        if c == PLAIN or not m.any():
            continue
        a, b = u[m], v[m]
        if c == WOOD:
            val = 0.88 + 0.12 * np.sin(38 * a + 3 * np.sin(6 * b))
        elif c == GRAIN:
            val = 0.92 + 0.08 * np.sin(55 * b + 2 * np.sin(5 * a))
        elif c == FABRIC:
            val = 0.9 + 0.1 * ((np.floor(a * 70) + np.floor(b * 70)) % 2)
        elif c == LEAVES:
            val = 0.6 + 0.7 * _hash(np.floor(a * 14), np.floor(b * 14))
        elif c == METAL:
            val = 0.85 + 0.3 * ((b * 2.5) % 1.0)
        elif c == SCREEN:
            val = 0.8 + 1.6 * ((a * 0.9 + b * 1.1) % 1.0 < 0.12)
        elif c == STRIPES:
            val = 0.8 + 0.2 * (np.floor(a * 14) % 2)
        elif c == DOTS:
            val = np.where(((a * 12) % 1 - 0.5) ** 2 + ((b * 12) % 1 - 0.5) ** 2 < 0.07, 0.55, 1.0)
        elif c == PAINTING:
            val = 0.55 + 0.9 * _hash(np.floor(a * 5), np.floor(b * 4))
        elif c == GLASS:
            frame = ((a * 2.2) % 1 < 0.06) | ((b * 1.6) % 1 < 0.06)
            val = np.where(frame, 0.45, 1.05 + 0.1 * b)
        elif c == TILES:
            line = ((a * 2) % 1 < 0.035) | ((b * 2) % 1 < 0.035)
            val = np.where(line, 0.7, 0.93 + 0.1 * _hash(np.floor(a * 2), np.floor(b * 2)))
        elif c == PLANKS:
            k = np.floor(a * 6)
            val = 0.82 + 0.25 * _hash(k, np.floor(b * 0.7 + _hash(k, k) * 3)) + 0.04 * np.sin(40 * b + k)
            val = np.where((a * 6) % 1 < 0.05, 0.65, val)
        elif c == CARPET:
            val = 0.88 + 0.14 * _hash(np.floor(a * 90), np.floor(b * 90))
        elif c == WALL:
            val = 0.97 + 0.03 * np.sin(a * 30)
        elif c == SLATS:
            val = np.where((b * 25) % 1 < 0.18, 0.72, 1.0)
        elif c == STONE:
            val = 0.85 + 0.2 * _hash(np.floor(a * 30), np.floor(b * 30))
        elif c == PAPER:
            val = np.where(((b * 40) % 1 < 0.35) & ((a * 3) % 1 < 0.9), 0.72, 1.0)
        elif c == PANEL:
            edge = ((a * 4) % 1 < 0.06) | ((b * 4) % 1 < 0.06)
            val = np.where(edge, 0.7, 1.0)
        else:  # pragma: no cover - every code is handled above
            val = np.ones(a.shape)
        out[m] = val
    return out


#: Side in metres of the square tile each pattern is baked into (the texture repeats beyond it).
TILE_METRES = 1.0
TEX_RES = 128


def _bake() -> np.ndarray:
    """All patterns baked into (n_patterns, TEX_RES, TEX_RES) brightness tiles, indexed [pattern, v, u]."""
    n = 19
    g = (np.arange(TEX_RES, dtype=np.float32) + 0.5) / TEX_RES * TILE_METRES
    uu, vv = np.meshgrid(g, g)
    out = np.empty((n, TEX_RES, TEX_RES), dtype=np.float32)
    for c in range(n):
        out[c] = pattern(np.full(uu.size, c), uu.ravel(), vv.ravel()).reshape(TEX_RES, TEX_RES)
    return out


TEXTURES = _bake().ravel()
_K = TEX_RES / TILE_METRES


def shade(
    columns: np.ndarray,
    ids: np.ndarray,
    pattern_code: np.ndarray | None,
    normal: np.ndarray,
    px: np.ndarray | None,
    py: np.ndarray,
    pz: np.ndarray | None,
    depth: np.ndarray,
    plain: bool = False,
    work: Work | None = None,
) -> np.ndarray:
    """RGB uint8 (..., 3) of pixels with buffer ids, patterns, face normals and world hit points.

    ``columns`` (3, N) are the palette's base colours by channel (``Palette.columns``). Works on any shape (a
    flat list of pixels or a whole frame). Patterns are looked up in baked tiles (one gather per pixel)
    rather than evaluated, which keeps a 224 x 224 frame near a millisecond. ``plain=True`` says every pixel's
    pattern is PLAIN (the agents' bodies): its tile is 1 everywhere, so the lookup is skipped (1 * x is x: the
    same colours) and ``pattern_code``, ``px`` and ``pz`` are not used. Colours are made one channel at a time
    (the same float32 products as ``base * light[..., None]``, without numpy's slow 3-long inner loops).
    ``work`` (a :class:`Work` of this shape) holds the temporaries between calls: freeing a frame's worth of
    them every frame makes the C allocator hand the memory back and fault it in again (hundreds of page
    faults per 224 x 224 frame). The two paths are the same operations (``out=`` changes no value); the
    tests check that a sprite's pixels equal the frame's.
    """
    ids = ids.astype(np.intp, copy=False)  # np.take would convert the indices on every call
    if work is None:  # a few pixels (a sprite): plain expressions, fewer calls than filling scratch arrays
        if plain:
            light = FACE_LIGHT.take(normal)  # the method: np.take's Python wrapper costs as much as the gather
        else:
            face = normal >> 1
            ui = (np.where(face == 0, pz, px) * _K).astype(np.int32)  # type: ignore[operator]
            ui &= TEX_RES - 1
            vi = (np.where(face == 1, pz, py) * _K).astype(np.int32)
            vi &= TEX_RES - 1
            vi += pattern_code * TEX_RES  # type: ignore[operator]
            vi *= TEX_RES
            vi += ui
            light = TEXTURES.take(vi)
            light *= FACE_LIGHT.take(normal)
        light *= (0.82 + 0.18 * np.minimum(py, 1.0)) / (1.0 + 0.035 * depth)
        light *= 255.0
        # the three channels in one (3, ...) product: the same float32 products as the frame path's loop
        rgb = columns.take(ids, axis=1)
        rgb *= light
        np.minimum(rgb, 255.0, out=rgb)
        out = np.empty((*light.shape, 3), dtype=np.uint8)
        np.copyto(np.moveaxis(out, -1, 0) if out.ndim > 2 else out.T, rgb, casting="unsafe")  # truncates, as astype
        return out
    w = work
    if plain:
        light = np.take(FACE_LIGHT, normal, out=w.f32("light"), mode="clip")
    else:
        face = np.right_shift(normal, 1, out=w.get("face", normal.dtype))  # 0: x face, 1: y face, 2: z face
        u = w.f32("u")
        np.copyto(u, px)
        np.copyto(u, pz, where=np.equal(face, 0, out=w.get("m", bool)))
        v = w.f32("v")
        np.copyto(v, py)
        np.copyto(v, pz, where=np.equal(face, 1, out=w.get("m", bool)))
        ui, vi = w.get("ui", np.int32), w.get("vi", np.int32)
        np.copyto(ui, np.multiply(u, _K, out=u), casting="unsafe")  # truncation, as astype(np.int32)
        ui &= TEX_RES - 1
        np.copyto(vi, np.multiply(v, _K, out=v), casting="unsafe")
        vi &= TEX_RES - 1
        vi += np.multiply(pattern_code, TEX_RES, out=w.get("pat", np.int32))
        vi *= TEX_RES
        vi += ui
        light = np.take(TEXTURES, vi, out=w.f32("light"), mode="clip")  # indices are in range: "clip" = "raise"
        light *= np.take(FACE_LIGHT, normal, out=w.f32("fl"), mode="clip")
    # light falls off with depth, and is a little darker low down (a cheap ambient occlusion):
    # light *= (0.82 + 0.18 * min(py, 1)) / (1 + 0.035 * depth), in float32 as that expression is evaluated
    low = np.minimum(py, 1.0, out=w.f32("low"))
    np.multiply(0.18, low, out=low)
    low += 0.82
    far = np.multiply(0.035, depth, out=w.f32("far"))
    far += 1.0
    light *= np.divide(low, far, out=low)
    light *= 255.0
    out = np.empty((*light.shape, 3), dtype=np.uint8)
    channel = w.f32("channel")
    for k in range(3):
        np.take(columns[k], ids, out=channel, mode="clip")
        channel *= light
        np.minimum(channel, 255.0, out=channel)
        out[..., k] = channel  # truncates to uint8 as astype does
    return out


class Work:
    """Scratch arrays of one shape, reused between frames (see :func:`shade`)."""

    def __init__(self, shape: tuple[int, ...]) -> None:
        self.shape = tuple(shape)
        self.arrays: dict[tuple[str, np.dtype], np.ndarray] = {}

    def get(self, name: str, dtype: type | np.dtype) -> np.ndarray:
        key = (name, np.dtype(dtype))
        a = self.arrays.get(key)
        if a is None:
            a = self.arrays[key] = np.empty(self.shape, dtype=dtype)
        return a

    def f32(self, name: str) -> np.ndarray:
        return self.get(name, np.float32)
