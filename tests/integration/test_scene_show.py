"""``colman scene show`` on the embedded rooms: the picture, the metadata-only map (the AI2-THOR path), bad input."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from colman.cli.app import main
from colman.config import SimConfig
from colman.evaluation.scene_show import facing, show_scene, view_poses


def test_facing_and_view_poses_hand_values():
    assert facing((0, 0), (0, 1)) == 0.0 and facing((0, 0), (1, 0.2)) == 90.0
    assert facing((0, 0), (0, -3)) == 180.0 and facing((0, 0), (-1, 0)) == 270.0
    cells = np.array([(x, z) for x in (0.0, 1.0, 2.0) for z in (0.0, 1.0, 2.0)])
    poses = view_poses(cells, 3, tv_view=(1.0, 1.0, 90.0))
    assert poses[0] == (1.0, 1.0, 90.0)
    assert poses[1][:2] == (0.0, 0.0) and poses[1][2] in (0.0, 90.0)  # the corner farthest from the centre first
    # then a cell farthest from both (three corners tie at sqrt(2) m: the first in cell order), facing the centre
    assert poses[2][:2] == (0.0, 2.0) and poses[2][2] in (90.0, 180.0)
    assert view_poses(cells, 0) == [] and len(view_poses(cells, 20)) == 9


def test_show_writes_map_and_views(tmp_path, capsys):
    out = tmp_path / "pics" / "room.png"
    assert main(["scene", "show", "floorplan227", "--out", str(out), "--views", "3", "--view-size", "96"]) == 0
    printed = capsys.readouterr().out
    assert "FloorPlan227 (embedded)" in printed and "reachable cells" in printed and str(out) in printed
    with Image.open(out) as im:
        assert im.format == "PNG"
        w, h = im.size
    assert w > 2 * 96 and h > 2 * 96  # map plus a 2-column grid of 3 views (2 rows)


def test_metadata_map_path_works_on_the_embedded_metadata(tmp_path):
    sim = SimConfig()
    a = show_scene("FloorPlan226", sim, out=tmp_path / "a.png", views=1, view_size=64)
    b = show_scene("FloorPlan226", sim, out=tmp_path / "b.png", views=1, view_size=64, map_source="metadata")
    assert a["map"] == "scene" and b["map"] == "metadata"
    assert a["reachable"] == b["reachable"] > 50 and a["views"] == b["views"]
    assert (tmp_path / "b.png").stat().st_size > 1000


@pytest.mark.parametrize(
    "args, words",
    [
        (["FloorPlan999"], "unknown embedded scene"),
        (["FloorPlan226", "--views", "13"], "--views 13"),
        (["FloorPlan226", "--view-size", "8"], "--view-size 8"),
        (["FloorPlan226", "--backend", "ai2thor", "--thor-start-timeout", "1"], "AI2-THOR"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, args, words):
    out = tmp_path / "x.png"
    assert main(["scene", "show", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and "Traceback" not in err
    if err.startswith("error:"):
        assert len(err.splitlines()) == 1
    assert not out.exists()


def test_out_that_is_a_folder_is_refused(tmp_path, capsys):
    keep = tmp_path / "keep.png"
    keep.write_bytes(b"old")
    assert main(["scene", "show", "FloorPlan226", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "is a folder" in err and len(err.splitlines()) == 1
    assert keep.read_bytes() == b"old"


@pytest.mark.parametrize("name", ["notes.txt", "view.jpg", "notes.txt/x.png"])
def test_out_must_be_a_png_name_that_can_be_written_and_never_replaces_other_data(tmp_path, capsys, name):
    (tmp_path / "notes.txt").write_text("mine")
    (tmp_path / "view.jpg").write_bytes(b"jpeg data")
    assert main(["scene", "show", "FloorPlan226", "--views", "0", "--out", str(tmp_path / name)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and len(err.splitlines()) == 1 and "Traceback" not in err
    assert (tmp_path / "notes.txt").read_text() == "mine" and (tmp_path / "view.jpg").read_bytes() == b"jpeg data"


def test_out_that_exists_and_is_not_a_png_is_refused(tmp_path, capsys):
    fake = tmp_path / "map.png"
    fake.write_text("not a picture")
    assert main(["scene", "show", "FloorPlan226", "--views", "0", "--out", str(fake)]) == 2
    assert "not a PNG" in capsys.readouterr().err and fake.read_text() == "not a picture"
    good = tmp_path / "good.png"
    assert main(["scene", "show", "FloorPlan226", "--views", "0", "--out", str(good)]) == 0
    assert main(["scene", "show", "FloorPlan226", "--views", "0", "--out", str(good)]) == 0  # a PNG is replaced
    assert Image.open(good).size[0] > 0
