"""Recording frames and files without a simulator: frame count and size of a GIF (and an MP4 where OpenCV can
write one), the caption line, the GIF fallback when no MP4 encoder is importable."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from colman.evaluation.recording_media import (
    FINAL_HOLD_S,
    FrameComposer,
    StepState,
    caption,
    resolve_format,
    write_animation,
)
from colman.evaluation.topdown import RoomMap, agent_colour


def small_room() -> RoomMap:
    cells = np.array([(x * 0.25, z * 0.25) for x in range(8) for z in range(6)])
    walls = np.array([(-0.125, -0.125, 1.875, -0.125), (1.875, -0.125, 1.875, 1.375), (1.875, 1.375, -0.125, 1.375),
                      (-0.125, 1.375, -0.125, -0.125)])  # fmt: skip
    return RoomMap("Toy", 0.25, cells, walls, (), (), (), None, "metadata")


def states(n: int) -> list[StepState]:
    out = []
    for k in range(n):
        views = tuple(np.full((84, 84, 3), 40 * (i + 1) + k, np.uint8) for i in range(2))
        out.append(StepState(step=k, views=views, poses=((0.25 * (k % 8), 0.0, 90.0), (1.75, 1.25, 180.0)),
                             goals=((1.0, 0.5, 0.0), (0.0, 1.25, 90.0)),
                             actions=None if k == 0 else ("MoveAhead", "Pass"),
                             rewards=None if k == 0 else (-0.01, -0.01), tv_visible=(k > 2, False),
                             lifted=False))  # fmt: skip
    return out


def test_caption_says_step_actions_rewards_visibility_and_outcome():
    s = states(3)
    assert caption(s[0], 250) == "step 0/250 | start | TV seen: a0 no, a1 no | not lifted"
    assert caption(s[2], 250) == (
        "step 2/250 | a0 MoveAhead, a1 Pass | r -0.01, -0.01 | TV seen: a0 no, a1 no | not lifted"
    )
    assert caption(s[2], None, done=True).endswith("| failed: not lifted")
    lifted = StepState(3, s[2].views, s[2].poses, None, ("Pickup", "Pickup"), (1.0, 1.0), (True, True), True)
    assert (
        caption(lifted, 250)
        == "step 3/250 | a0 Pickup, a1 Pickup | r +1.00, +1.00 | TV seen: a0 yes, a1 yes | LIFTED: success"
    )


def test_gif_has_one_frame_per_step_and_the_composer_size(tmp_path):
    comp = FrameComposer(small_room(), 96, title="Toy #000", max_steps=250)
    frames = comp.frames(states(7))
    assert len(frames) == 7 and all(f.size == comp.frame_size for f in frames)
    w, h = comp.frame_size
    assert w % 2 == 0 and h % 2 == 0 and h > 96 and w >= 2 * 96 + comp.transform.width
    path = write_animation(tmp_path / "ep", frames, fps=4.0)
    assert path == tmp_path / "ep.gif"
    with Image.open(path) as im:
        assert im.n_frames == 7 and im.size == (w, h)
        im.seek(0)
        assert im.info["duration"] == 250
        im.seek(6)
        assert im.info["duration"] == int(FINAL_HOLD_S * 1000)
        # agent 0's view panel is on the left, scaled 84 -> 96: its colour survives the shared palette (near greys
        # may share an entry) and the transparent unchanged pixels compose back to the frame
        rgb = im.convert("RGB")
        assert all(abs(c - (40 + 6)) <= 6 for c in rgb.getpixel((60, 60)))
        assert all(abs(c - (80 + 6)) <= 6 for c in rgb.getpixel((96 + 4 + 60, 60)))
        err = np.abs(np.asarray(rgb, dtype=int) - np.asarray(frames[6], dtype=int))
        assert err.mean() < 4 and np.percentile(err, 99) <= 16
    assert not list(tmp_path.glob(".*.tmp"))  # written atomically, nothing left over


def test_map_panel_shows_agent_0_where_its_pose_is():
    comp = FrameComposer(small_room(), 96)
    s = states(4)[3]
    frame = comp.frame(s, [[(0.0, 0.0), (0.75, 0.0)], [(1.75, 1.25)]])
    u, v = comp.transform.to_pixel(s.poses[0][0], s.poses[0][1])
    x0 = 2 * 96 + 2 * 4  # the map panel starts after both views and their gaps
    assert frame.getpixel((x0 + int(u), int(v))) == agent_colour(0)


def test_mp4_falls_back_to_gif_with_a_note_when_no_encoder():
    assert resolve_format("gif") == ("gif", None)
    fmt, note = resolve_format("mp4", encoder=None)
    assert fmt == "gif" and "imageio-ffmpeg" in note
    assert resolve_format("mp4", encoder="opencv") == ("mp4", None)


def test_mp4_through_opencv_has_every_frame_plus_the_final_hold(tmp_path):
    cv2 = pytest.importorskip("cv2")
    comp = FrameComposer(small_room(), 64)
    frames = comp.frames(states(5))
    path = write_animation(tmp_path / "ep", frames, fps=4.0, fmt="mp4", encoder="opencv")
    cap = cv2.VideoCapture(str(path))
    try:
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        size = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
    finally:
        cap.release()
    assert n == 5 + round(FINAL_HOLD_S * 4) - 1 and size == comp.frame_size


def test_caption_wraps_only_when_the_frame_is_too_narrow():
    narrow, wide = FrameComposer(small_room(), 64), FrameComposer(small_room(), 320)
    assert narrow.lines >= 2 and wide.lines == 1
    assert narrow.frame_size[1] == 64 + narrow.lines * narrow.line_h + 6 + (narrow.lines * narrow.line_h + 6) % 2
    assert wide.frame_size[1] == 320 + wide.line_h + 6 + (wide.line_h + 6) % 2
    lines = narrow.wrap(caption(states(3)[2], 250))
    assert " | ".join(lines) == caption(states(3)[2], 250) and 1 < len(lines) <= narrow.lines


def test_the_caption_names_the_target_class():
    from dataclasses import replace

    from colman.evaluation.recording_media import LONGEST_CAPTION, longest_caption

    s = replace(states(1)[0], target="CoffeeTable")
    assert caption(s, 250) == "step 0/250 | start | CoffeeTable seen: a0 no, a1 no | not lifted"
    assert longest_caption() == LONGEST_CAPTION and "CoffeeTable seen" in longest_caption("CoffeeTable")
    comp = FrameComposer(small_room(), 96, max_steps=250, target="CoffeeTable")
    assert comp.lines == len(comp.wrap(longest_caption("CoffeeTable")))
    assert all(f.size == comp.frame_size for f in comp.frames([s, replace(s, step=1)]))
