"""AI2-THOR events -> colman's protocol shape, on events built by ai2thor 5.0.0's own classes.

The metadata dictionaries below carry the fields AI2-THOR 5 sends, with their names from:
- ``ai2thor/server.py:427-468`` ``Event.__init__``: ``screenWidth``, ``screenHeight``, ``colors`` (``process_colors``,
  ``server.py:517``), ``objects`` with ``visible``/``objectId`` (``process_visible_bounds2D``, ``server.py:510``);
- ``ai2thor/server.py:769-825`` ``Server.create_event``: top-level ``agents``, ``sequenceId``, ``activeAgentId``,
  per agent ``thirdPartyCameras``; ``MultiAgentEvent`` (``server.py:331``) keeps the acting agent's metadata;
- ``ai2thor/controller.py:1002-1009``: ``lastActionSuccess``, ``errorCode``, ``errorMessage``;
- ``ai2thor/server.py:390`` (``MetadataWrapper``): ``lastAction``, ``actionReturn``;
- the per-object and per-agent schema (``ObjectMetadata``/``AgentMetadata`` of upstream
  ``unity/Assets/Scripts/AgentManager.cs`` in the allenai/ai2thor repository, at the commit ai2thor 5.0.0's
  ``ai2thor/_builds.py`` names as ``COMMIT_ID``),
  and the ai2thor documentation's metadata page (``agent.position/rotation/cameraHorizon/isStanding``).
"""

from __future__ import annotations

import numpy as np
import pytest
from ai2thor.server import Event, MultiAgentEvent

from colman.sim.protocol import Event as EventProtocol
from colman.sim.protocol import MultiAgentEvent as MultiAgentEventProtocol
from colman.sim.thor_events import (
    InstanceMasks,
    convert_event,
    mask_box,
    nearest_indices,
    resize_frame,
    resize_nearest,
    with_result,
)

TV = "Television|+01.25|+00.54|-02.10"
SOFA = "Sofa|-00.75|+00.00|+01.00"
TV_COLOR = [181, 12, 77]
SOFA_COLOR = [10, 200, 30]


def thor5_object(object_id: str, object_type: str, visible: bool, x: float) -> dict:
    """One entry of metadata["objects"], every key of AI2-THOR 5's ObjectMetadata."""
    return {
        "name": f"{object_type}_1", "position": {"x": x, "y": 0.54, "z": -2.1}, "rotation": {"x": 0.0, "y": 180.0,
        "z": 0.0}, "visible": visible, "isInteractable": visible, "obstructed": False, "receptacle": False,
        "toggleable": True, "isToggled": False, "breakable": True, "isBroken": False, "canFillWithLiquid": False,
        "isFilledWithLiquid": False, "fillLiquid": None, "dirtyable": False, "isDirty": False, "canBeUsedUp": False,
        "isUsedUp": False, "cookable": False, "isCooked": False, "temperature": "RoomTemp", "isHeatSource": False,
        "isColdSource": False, "sliceable": False, "isSliced": False, "openable": False, "isOpen": False,
        "openness": 0.0, "pickupable": False, "isPickedUp": False, "moveable": False, "mass": 0.0,
        "salientMaterials": ["Plastic"], "receptacleObjectIds": None, "distance": 1.3, "objectType": object_type,
        "objectId": object_id, "assetId": "", "parentReceptacles": ["TVStand|+01.25|+00.00|-02.20"],
        "controlledObjects": None, "isMoving": False,
        "axisAlignedBoundingBox": {"cornerPoints": [[x + 0.5, 0.84, -2.0]] * 8,
                                   "center": {"x": x, "y": 0.54, "z": -2.1}, "size": {"x": 1.0, "y": 0.6, "z": 0.2}},
        "objectOrientedBoundingBox": None,
    }  # fmt: skip


def thor5_agent_metadata(agent_id: int, rotation: float, success: bool = True, scene: str = "FloorPlan201_physics"):
    """One element of metadata["agents"] as the FIFO server hands it to ``Event(...)``."""
    return {
        "objects": [thor5_object(TV, "Television", True, 1.25), thor5_object(SOFA, "Sofa", False, -0.75)],
        "isSceneAtRest": True, "agent": {"name": f"agent{agent_id}", "position": {"x": -1.5 + agent_id, "y": 0.9009992,
        "z": 0.25}, "rotation": {"x": -0.0, "y": rotation, "z": 0.0}, "cameraHorizon": 0.0, "isStanding": True,
        "inHighFrictionArea": False}, "heldObjectPose": None, "arm": None, "fov": 90.0,
        "cameraPosition": {"x": -1.5, "y": 1.576, "z": 0.25}, "cameraOrthSize": 3.0,
        "thirdPartyCameras": [], "collided": False, "collidedObjects": [], "inventoryObjects": [],
        "sceneName": scene, "lastAction": "RotateRight", "errorMessage": "" if success else "blocked",
        "errorCode": "", "lastActionSuccess": success, "screenWidth": 300, "screenHeight": 300, "agentId": agent_id,
        "colors": [{"color": TV_COLOR, "name": TV}, {"color": TV_COLOR, "name": "Television"},
                   {"color": SOFA_COLOR, "name": SOFA}, {"color": [1, 2, 3], "name": "Sofa"}],
        "colorBounds": [], "flatSurfacesOnGrid": [[]], "distances": [[]], "normals": [[]], "isOpenableGrid": [[]],
        "segmentedObjectIds": [], "objectIdsInBox": [], "actionIntReturn": 0, "actionFloatReturn": 0.0,
        "actionStringsReturn": [], "actionFloatsReturn": [], "actionVector3sReturn": [], "visibleRange": [],
        "currentTime": 0.0, "sceneBounds": {"center": {"x": 0.0, "y": 1.4, "z": 0.0}, "size": {"x": 6.0, "y": 3.0,
        "z": 6.0}, "cornerPoints": []}, "actionReturn": None, "depthFormat": "Meters",
    }  # fmt: skip


def thor5_event(agent_id: int, rotation: float, seg: np.ndarray | None = None, success: bool = True) -> Event:
    """A real ai2thor Event, with the RGB and instance-id images fed in as the FIFO server feeds them."""
    e = Event(thor5_agent_metadata(agent_id, rotation, success))
    rgb = np.zeros((300, 300, 4), np.uint8)  # CloudRendering sends 4 channels (server.py add_image)
    rgb[..., 0] = (np.arange(300) // 2).astype(np.uint8)[:, None]  # brighter downwards (top-down view)
    e.add_image(np.flipud(rgb).tobytes())  # Unity sends bottom-up; read_buffer_image flips
    if seg is not None:
        e.add_image_ids(np.flipud(seg).tobytes())  # Unity sends bottom-up; read_buffer_image flips
    return e


def test_nearest_indices_by_hand():
    # 300 -> 84: output centre i+0.5 maps to (i+0.5)*300/84: i=0 -> 1.79 -> 1, i=83 -> 298.2 -> 298
    idx = nearest_indices(300, 84)
    assert idx[0] == 1 and idx[1] == 5 and idx[83] == 298
    assert list(nearest_indices(4, 2)) == [1, 3] and list(nearest_indices(2, 4)) == [0, 0, 1, 1]


def test_resize_nearest_keeps_labels_and_identity():
    labels = np.arange(16, dtype=np.int32).reshape(4, 4)
    assert resize_nearest(labels, 4, 4) is labels
    assert resize_nearest(labels, 2, 2).tolist() == [[5, 7], [13, 15]]


def test_resize_frame_area_average():
    frame = np.zeros((4, 4, 3), np.uint8)
    frame[:2, :2] = 200  # top-left block averages to 200, the rest to 0
    out = resize_frame(frame, 2, 2)
    assert out.dtype == np.uint8 and out.shape == (2, 2, 3)
    assert out[0, 0].tolist() == [200] * 3 and out[1, 1].tolist() == [0] * 3


def test_mask_box_matches_ai2thor_order():
    mask = np.zeros((10, 10), bool)
    mask[2:5, 6:9] = True  # rows 2-4, columns 6-8 -> (cmin, rmin, cmax, rmax)
    assert mask_box(mask) == (6, 2, 8, 4)
    assert mask_box(np.zeros((3, 3), bool)) is None


def _segmentation() -> np.ndarray:
    seg = np.zeros((300, 300, 4), np.uint8)
    seg[..., 3] = 255
    seg[60:150, 90:210, :3] = TV_COLOR  # rows 60-149, columns 90-209
    return seg


def test_multi_agent_event_converted_with_resized_frames_and_masks():
    events = [thor5_event(0, 90.0, _segmentation()), thor5_event(1, 270.0, _segmentation(), success=False)]
    raw = MultiAgentEvent(1, events)
    event = convert_event(raw, 84)
    assert isinstance(event, MultiAgentEventProtocol) and all(isinstance(e, EventProtocol) for e in event.events)
    assert len(event.events) == 2 and event.active == 1
    # the multi-agent metadata is the acting agent's, as in ai2thor's MultiAgentEvent
    assert event.metadata["agentId"] == 1 and event.metadata["lastActionSuccess"] is False
    assert event.metadata["sceneName"] == "FloorPlan201"
    assert event.events[0].metadata["agent"]["rotation"]["y"] == 90.0
    frame = event.events[0].frame
    assert frame.shape == (84, 84, 3) and frame.dtype == np.uint8
    assert frame[0, 0, 0] < frame[83, 0, 0]  # the row gradient survives the resize, top stays top
    masks = event.events[0].instance_masks
    assert list(masks) == [TV] and TV in masks and SOFA not in masks
    m = masks[TV]
    assert m.shape == (84, 84) and m.dtype == bool
    # nearest sampling: output row r is inside the TV iff 60 <= nearest_indices(300, 84)[r] < 150
    rows = nearest_indices(300, 84)
    expect_rows = np.flatnonzero((rows >= 60) & (rows < 150))
    cols = np.flatnonzero((rows >= 90) & (rows < 210))
    assert event.events[0].instance_detections2D[TV] == (cols[0], expect_rows[0], cols[-1], expect_rows[-1])
    assert dict(event.events[0].instance_detections2D) == {TV: mask_box(m)}
    with pytest.raises(KeyError):
        masks[SOFA]


def test_masks_at_render_size_equal_ai2thors_own():
    raw = thor5_event(0, 0.0, _segmentation())
    ours = convert_event(raw, 300).events[0]
    assert np.array_equal(ours.instance_masks[TV], raw.instance_masks[TV])
    assert ours.instance_detections2D[TV] == raw.instance_detections2D[TV]


def test_single_event_and_missing_segmentation():
    raw = thor5_event(0, 0.0)  # renderInstanceSegmentation off: ai2thor has no masks
    event = convert_event(raw, 32)
    assert len(event.events) == 1 and event.metadata is event.events[0].metadata
    assert len(event.events[0].instance_masks) == 0 and event.events[0].depth_frame is None


def test_hidden_objects_are_left_out_everywhere():
    raw = thor5_event(0, 0.0, _segmentation())
    event = convert_event(raw, 84, hidden={TV})
    assert [o["objectId"] for o in event.metadata["objects"]] == [SOFA]
    assert TV not in event.events[0].instance_masks
    assert len(raw.metadata["objects"]) == 2  # ai2thor's own event is not modified


def test_with_result_reports_the_emulated_action():
    event = convert_event(MultiAgentEvent(0, [thor5_event(0, 0.0), thor5_event(1, 0.0)]), 16)
    out = with_result(event, "CreateObjectOnFloor", True, "", TV)
    assert out.metadata["lastAction"] == "CreateObjectOnFloor" and out.metadata["actionReturn"] == TV
    assert out.events[0].metadata is out.metadata and out.metadata["lastActionSuccess"] is True
    failed = with_result(event, "GetPositionsObjectVisibleFrom", False, "no such object", [])
    assert failed.metadata["errorMessage"] == "no such object" and failed.metadata["errorCode"]


def test_instance_masks_skip_class_colours():
    seg = np.zeros((4, 4, 3), np.uint8)
    seg[:2] = [1, 2, 3]  # the "Sofa" class colour, not an instance
    masks = InstanceMasks(seg, [{"name": "Sofa", "color": [1, 2, 3]}], set())
    assert len(masks) == 0
