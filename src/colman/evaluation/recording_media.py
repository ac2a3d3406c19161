"""Recording frames and files: one episode's captured steps -> side-by-side panels with a caption -> GIF or MP4.

A frame is ``[agent 0's view | agent 1's view | top-down map]`` above one caption line (step, both actions, both
rewards, whether each agent sees the target (the TV unless ``--target`` says otherwise), and whether it is lifted). Views are scaled to the panel height
(nearest-neighbour when the factor is whole, so policy-sized 84 px frames stay sharp).

GIF is written with Pillow (one adaptive palette per episode, unchanged pixels transparent). MP4 needs an encoder: imageio-ffmpeg
(H.264) when importable, else OpenCV's ``VideoWriter`` (MPEG-4 part 2, which ai2thor pulls in; VLC and most
players read it, browsers often do not); with neither, :func:`resolve_format` falls back to GIF and says so.
"""

from __future__ import annotations

import importlib.util
import io
import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from colman.evaluation.topdown import MapTransform, RoomMap, agent_colour, draw_room, draw_state
from colman.tracking.atomic import atomic_write_bytes

GAP = 4
BACKGROUND = (20, 20, 24)
TEXT = (235, 235, 235)
FINAL_HOLD_S = 1.5  # the last frame stays this long, so the outcome can be read


@dataclass(frozen=True)
class StepState:
    """What a recording keeps of one moment of an episode (step 0: just after reset, before any action)."""

    step: int  # joint steps taken so far
    views: tuple[np.ndarray, ...]  # each agent's egocentric RGB frame
    poses: tuple[tuple[float, float, float], ...]  # (x, z, rotation) per agent
    goals: tuple[tuple[float, float, float], ...] | None  # the goal pose pair the expert heads for now
    actions: tuple[str, ...] | None  # the joint action that led here (None at step 0)
    rewards: tuple[float, ...] | None
    tv_visible: tuple[bool, ...]
    lifted: bool
    target: str = "Television"  # the class the agents must lift


def font(size: int) -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    return ImageFont.load_default(size=size)


def caption(s: StepState, max_steps: int | None = None, *, done: bool = False) -> str:
    """The caption line of one frame, e.g. ``step 3/250 | a0 MoveAhead, a1 RotateLeft | r -0.01, -0.03 | ...``."""
    total = f"/{max_steps}" if max_steps else ""
    if s.actions is None:
        acts, rew = "start", ""
    else:
        acts = ", ".join(f"a{i} {a}" for i, a in enumerate(s.actions))
        rew = " | r " + ", ".join(f"{r:+.2f}" for r in (s.rewards or ()))
    seen = ", ".join(f"a{i} {'yes' if v else 'no'}" for i, v in enumerate(s.tv_visible))
    status = "LIFTED: success" if s.lifted else ("failed: not lifted" if done else "not lifted")
    return f"step {s.step}{total} | {acts}{rew} | {_short(s.target)} seen: {seen} | {status}"


def _short(target: str) -> str:
    return "TV" if target == "Television" else target


def _scaled(view: np.ndarray, size: int) -> Image.Image:
    img = Image.fromarray(np.ascontiguousarray(view[..., :3]))
    if img.size == (size, size):
        return img
    whole = size % img.size[0] == 0 and size % img.size[1] == 0
    return img.resize((size, size), Image.NEAREST if whole else Image.BILINEAR)


def _label(img: Image.Image, text: str, colour: tuple[int, int, int] | None, f: object) -> None:
    d = ImageDraw.Draw(img)
    box = d.textbbox((0, 0), text, font=f)
    w, h = box[2] - box[0], box[3] - box[1]
    d.rectangle((0, 0, w + 10 + (8 if colour else 0), h + 6), fill=(0, 0, 0))
    x = 3
    if colour is not None:
        d.rectangle((3, 3, 9, 3 + h), fill=colour)
        x = 12
    d.text((x, 3 - box[1]), text, fill=TEXT, font=f)


#: The widest caption an episode can have; it sets the number of caption lines of every frame.
LONGEST_CAPTION = (
    "step 250/250 | a0 RotateRight, a1 RotateRight | r -0.13, -0.13 | TV seen: a0 yes, a1 yes | failed: not lifted"
)


def longest_caption(target: str = "Television") -> str:
    """:data:`LONGEST_CAPTION` for an episode whose target is ``target``."""
    return LONGEST_CAPTION.replace("TV seen", f"{_short(target)} seen")


class FrameComposer:
    """Draws the frames of one episode: the room's static map is drawn once, then each step over a copy."""

    def __init__(self, room: RoomMap, size: int, *, title: str = "", max_steps: int | None = None,
                 target: str = "Television") -> None:  # fmt: skip
        self.room, self.size, self.title, self.max_steps = room, int(size), title, max_steps
        self.transform = MapTransform.fit(room.bounds, self.size, max_width=2 * self.size)
        self.background = draw_room(room, self.transform)
        self.font = font(max(10, self.size // 16))
        self.line_h = max(14, self.size // 12)
        # as many caption lines as the longest possible caption needs at this width (wrapped at " | ")
        self.text_w = 2 * self.size + self.transform.width + 2 * GAP - 8
        self.lines = len(self.wrap(longest_caption(target)))
        self.caption_h = self.lines * self.line_h + 6

    def wrap(self, text: str) -> list[str]:
        """The caption split greedily at " | " into lines that fit the frame (a part wider than a line stays whole)."""
        measure = ImageDraw.Draw(Image.new("RGB", (1, 1)))
        lines: list[str] = []
        for part in text.split(" | "):
            if lines and measure.textlength(lines[-1] + " | " + part, font=self.font) <= self.text_w:
                lines[-1] += " | " + part
            else:
                lines.append(part)
        return lines

    @property
    def frame_size(self) -> tuple[int, int]:
        """(width, height) of every frame."""
        w = 2 * self.size + self.transform.width + 2 * GAP
        return (w + (w % 2), self.size + self.caption_h + ((self.size + self.caption_h) % 2))  # even: MP4-safe

    def frame(
        self, s: StepState, trails: Sequence[Sequence[tuple[float, float]]], *, done: bool = False
    ) -> Image.Image:
        w, h = self.frame_size
        img = Image.new("RGB", (w, h), BACKGROUND)
        x = 0
        for i, view in enumerate(s.views):
            panel = _scaled(view, self.size)
            _label(panel, f"agent {i}", agent_colour(i), self.font)
            img.paste(panel, (x, 0))
            x += self.size + GAP
        m = draw_state(self.background, self.room, self.transform, s.poses, trails=trails, goals=s.goals,
                       lifted=s.lifted)  # fmt: skip
        if self.title:
            _label(m, self.title, None, self.font)
        img.paste(m, (x, 0))
        d = ImageDraw.Draw(img)
        lines = self.wrap(caption(s, self.max_steps, done=done))
        text = "\n".join(lines[: self.lines - 1] + [" | ".join(lines[self.lines - 1 :])])
        d.multiline_text((4, self.size + 3), text, fill=TEXT, font=self.font, spacing=self.line_h - self.font.size)
        return img

    def frames(self, states: Sequence[StepState], *, done: bool = True) -> list[Image.Image]:
        """Every frame of an episode; trails are the positions up to each step."""
        out = []
        trails: list[list[tuple[float, float]]] = [[] for _ in states[0].poses] if states else []
        for k, s in enumerate(states):
            for i, p in enumerate(s.poses):
                if not trails[i] or trails[i][-1] != (p[0], p[1]):
                    trails[i].append((p[0], p[1]))
            out.append(self.frame(s, trails, done=done and k == len(states) - 1))
        return out


# ---- files ------------------------------------------------------------------------------------------------------
def mp4_encoder() -> str | None:
    """The MP4 encoder that can be used here: "imageio-ffmpeg", "opencv" or None."""
    if importlib.util.find_spec("imageio_ffmpeg") is not None:
        return "imageio-ffmpeg"
    try:
        import cv2  # noqa: F401  (ai2thor depends on opencv-python)
    except Exception:
        return None
    return "opencv"


def resolve_format(requested: str, *, encoder: str | None = "auto") -> tuple[str, str | None]:
    """(format to write, note for the user or None). ``encoder="auto"`` looks for one (see :func:`mp4_encoder`)."""
    if requested != "mp4":
        return "gif", None
    found = mp4_encoder() if encoder == "auto" else encoder
    if found is None:
        return "gif", "no MP4 encoder is importable (pip install imageio-ffmpeg); writing GIF recordings instead"
    return "mp4", None


PALETTE_SAMPLES = 8
TRANSPARENT = 255


def episode_palette(frames: Sequence[Image.Image]) -> Image.Image:
    """One 255-colour palette for a whole episode, from up to :data:`PALETTE_SAMPLES` evenly spaced frames.

    A shared palette maps unchanged content to the same indices in every frame, which is what lets
    :func:`gif_bytes` leave unchanged pixels transparent (the 256th index).
    """
    ks = np.unique(np.linspace(0, len(frames) - 1, min(PALETTE_SAMPLES, len(frames))).astype(int))
    w, h = frames[0].size
    sheet = Image.new("RGB", (w, h * len(ks)))
    for i, k in enumerate(ks):
        sheet.paste(frames[int(k)].convert("RGB"), (0, i * h))
    return sheet.quantize(colors=TRANSPARENT, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)


def gif_bytes(frames: Sequence[Image.Image], fps: float) -> bytes:
    """An animated GIF (loops forever; the last frame is held :data:`FINAL_HOLD_S` seconds).

    All frames share :func:`episode_palette`; a pixel equal to the one shown before it is written as the
    transparent index (frames are drawn over the previous one), which keeps the file about 15% smaller than
    a palette per frame and encodes faster. The map panel and still views are mostly such pixels.
    """
    step_ms = max(20, int(round(1000 / fps)))
    durations = [step_ms] * len(frames)
    durations[-1] = max(step_ms, int(FINAL_HOLD_S * 1000))
    palette = episode_palette(frames)
    colours = (palette.getpalette() or [])[: 3 * TRANSPARENT]
    colours += [0, 0, 0] * (256 - len(colours) // 3)
    out, prev = [], None
    for f in frames:
        idx = np.asarray(f.convert("RGB").quantize(palette=palette, dither=Image.Dither.NONE), dtype=np.uint8)
        shown = idx if prev is None else np.where(idx == prev, np.uint8(TRANSPARENT), idx)
        img = Image.fromarray(shown, "P")
        img.putpalette(colours)
        out.append(img)
        prev = idx
    buf = io.BytesIO()
    out[0].save(buf, format="GIF", save_all=True, append_images=out[1:], duration=durations, loop=0,
                transparency=TRANSPARENT, disposal=1, optimize=False)  # fmt: skip
    return buf.getvalue()


def _mp4_file(frames: Sequence[Image.Image], fps: float, path: str, encoder: str) -> None:
    hold = max(1, int(round(FINAL_HOLD_S * fps)))
    seq = list(frames) + [frames[-1]] * (hold - 1)
    w, h = frames[0].size
    if encoder == "imageio-ffmpeg":
        import imageio_ffmpeg  # start-up time: loads only to encode MP4

        gen = imageio_ffmpeg.write_frames(path, (w, h), fps=fps, codec="libx264", pix_fmt_out="yuv420p",
                                          macro_block_size=2)  # fmt: skip
        gen.send(None)
        for f in seq:
            gen.send(np.ascontiguousarray(np.asarray(f.convert("RGB"))))
        gen.close()
        return
    import cv2  # start-up time: OpenCV loads only to encode a video

    writer = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (w, h))
    if not writer.isOpened():
        raise RuntimeError("OpenCV could not open an MP4 writer")
    try:
        for f in seq:
            writer.write(np.asarray(f.convert("RGB"))[:, :, ::-1].copy())
    finally:
        writer.release()


def write_animation(path: str | Path, frames: Sequence[Image.Image], fps: float, fmt: str = "gif",
                    encoder: str | None = None) -> Path:  # fmt: skip
    """Write ``frames`` to ``path`` (its suffix is set to the format), atomically; returns the path written."""
    if not frames:
        raise ValueError("no frames to write")
    target = Path(path).with_suffix(f".{fmt}")
    if fmt == "gif":
        atomic_write_bytes(target, gif_bytes(frames, fps))
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.stem}.", suffix=".mp4", dir=target.parent)
    os.close(fd)
    try:
        _mp4_file(frames, fps, tmp, encoder or mp4_encoder() or "opencv")
        atomic_write_bytes(target, Path(tmp).read_bytes())
    finally:
        Path(tmp).unlink(missing_ok=True)
    return target
