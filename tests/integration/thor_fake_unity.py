"""A stand-in for AI2-THOR's Unity process that speaks ai2thor 5.0.0's FIFO protocol (tests only).

It is NOT AI2-THOR: a 9 x 9 grid room with one Television, enough for the tests to drive the real
``ai2thor.controller.Controller`` (and with it ``fifo_server.py`` and ``server.py``) through colman's adapter.
The wire format is the one ``ai2thor/fifo_server.py`` reads: messages of ``(type: uint8, length: uint32 big-endian,
body)`` fields ending with END_OF_MESSAGE (255); metadata is msgpack, images raw bytes written bottom-up
(``server.py`` ``read_buffer_image`` flips them). Unity gets its pipe paths from ``AI2THOR_FIFO_SERVER_PIPE_PATH``
and ``AI2THOR_FIFO_CLIENT_PIPE_PATH`` (``controller.py`` ``_start_unity_thread``).

Optional actions are named in ``COLMAN_FAKE_THOR_ACTIONS`` (comma-separated), so tests can check both the
build's own action and colman's fallback; every name not handled answers ``InvalidAction`` as Unity does.

Behaviours copied from AI2-THOR 5's Unity code, so that colman's handling of them is tested:

- Initialize refuses ``snapToGrid`` (default True, as ``ServerAction.snapToGrid``) with a rotateStepDegrees other
  than 90/180/270/360k (``ValidRotateStepDegreesWithSnapToGrid``), answering a plain failure (ai2thor then raises
  RuntimeError); an Initialize parameter it does not know answers ``InvalidArgument`` (ai2thor: ValueError);
- the scene's own TV is not kinematic: a ``TeleportObject`` without ``forceKinematic`` lets it settle before the
  answer (``checkIfObjectHasStoppedMoving``), so it falls back to where it stood; with ``forceKinematic`` it
  stays, and stays kinematic until the next Reset;
- ``RandomlyCreateAndPlaceObjectOnFloor`` (when listed) also moves agent 0, as a real action may.

Test-only actions: ``ColmanFakeExit`` (``code``) makes the process exit without answering, ``ColmanFakeHang`` makes
it stop answering (it sleeps), both as a Unity crash or hang in the middle of a step would.
"""

from __future__ import annotations

import json
import math
import os
import struct
import sys
import time

import msgpack
import numpy as np

HEADER = "!BI"
METADATA, ACTION, RGB_IMAGE, IDS_IMAGE, EOM = 1, 2, 4, 9, 255
GRID = [round(-1.0 + 0.25 * i, 2) for i in range(9)]
AGENT_Y = 0.9
TV_ID = "Television|+00.00|+00.50|+01.50"
TV_COLOR = [200, 30, 40]
FLOOR_COLOR = [90, 90, 90]
ALWAYS = {
    "Initialize", "Reset", "GetScenesInBuild", "ChangeQuality", "ChangeResolution", "GetReachablePositions",
    "TeleportFull", "MoveAhead", "MoveBack", "MoveLeft", "MoveRight", "RotateLeft", "RotateRight", "Done",
    "TeleportObject", "DisableObject", "EnableObject", "RemoveFromScene", "ColmanFakeExit", "ColmanFakeHang",
}  # fmt: skip
#: Initialize parameters the fake knows (colman's and ai2thor's); any other answers InvalidArgument.
INITIALIZE_KEYS = {
    "action", "sequenceId", "agentId", "agentCount", "gridSize", "visibilityDistance", "fieldOfView",
    "rotateStepDegrees", "snapToGrid", "makeAgentsVisible", "renderInstanceSegmentation", "renderDepthImage",
    "renderImage", "renderSemanticSegmentation", "renderNormalsImage", "fastActionEmit", "quality",
}  # fmt: skip


class World:
    def __init__(self, width: int, height: int, optional: set[str]) -> None:
        self.width, self.height, self.optional = width, height, optional
        self.agent_count, self.visibility, self.fov, self.rotate_step = 1, 1.5, 90.0, 90.0
        self.scene = "FloorPlan201_physics"
        self.reset_objects()
        self.agents = [self.pose(-1.0, -1.0, 0.0)]

    @staticmethod
    def pose(x: float, z: float, rot: float) -> dict:
        return {"x": x, "z": z, "rot": rot % 360, "horizon": 30.0}

    def reset_objects(self) -> None:
        # rest_y: where the TV comes to rest when physics settles it (on its stand)
        self.tv = {"x": 0.0, "y": 0.5, "z": 1.5, "rot": 180.0, "enabled": True, "exists": True, "kinematic": False,
                   "rest_y": 0.5}  # fmt: skip

    # ------------------------------------------------------------------ geometry

    def tv_blocks(self, x: float, z: float) -> bool:
        tv = self.tv
        return tv["enabled"] and tv["exists"] and abs(x - tv["x"]) < 0.6 and abs(z - tv["z"]) < 0.3

    def free(self, x: float, z: float, me: int) -> bool:
        on_grid = round(x, 2) in GRID and round(z, 2) in GRID
        others = any(abs(a["x"] - x) < 1e-6 and abs(a["z"] - z) < 1e-6 for i, a in enumerate(self.agents) if i != me)
        return on_grid and not others and not self.tv_blocks(x, z)

    def tv_visible(self, a: dict) -> bool:
        tv = self.tv
        if not (tv["enabled"] and tv["exists"]):
            return False
        dx, dz = tv["x"] - a["x"], tv["z"] - a["z"]
        if math.hypot(dx, dz) > self.visibility + 0.3:
            return False
        bearing = math.degrees(math.atan2(dx, dz)) % 360
        return abs((bearing - a["rot"] + 180) % 360 - 180) <= self.fov / 2

    # ------------------------------------------------------------------ actions

    def act(self, action: dict) -> tuple[bool, str, str, object, int]:
        name = action.get("action")
        me = int(action.get("agentId", 0))
        a = self.agents[me] if me < len(self.agents) else self.agents[0]
        if name not in ALWAYS and name not in self.optional:
            return False, f"Invalid action: {name}", "InvalidAction", None, me
        if name == "Initialize":
            unknown = sorted(set(action) - INITIALIZE_KEYS)
            if unknown:
                return False, f"unknown parameter {unknown[0]}", "InvalidArgument", None, 0
            step = float(action.get("rotateStepDegrees", 90))
            if action.get("snapToGrid", True) and not (step in (90.0, 180.0, 270.0) or step % 360.0 == 0.0):
                return False, (f"Invalid values 'rotateStepDegrees': ${step} and 'snapToGrid':${True}. 'snapToGrid': "
                               "'True' is not supported when 'rotateStepDegrees' is different from grid rotation "
                               "steps of 0, 90, 180, 270 or 360."), "", None, 0  # fmt: skip
            self.agent_count = int(action.get("agentCount", 1))
            self.visibility = float(action.get("visibilityDistance", 1.5))
            self.fov = float(action.get("fieldOfView", 90))
            self.rotate_step = float(action.get("rotateStepDegrees", 90))
            self.agents = [self.pose(-1.0 + 2.0 * i, -1.0, 0.0) for i in range(self.agent_count)]
            return True, "", "", None, 0
        if name == "Reset":
            self.scene = action["sceneName"]
            self.reset_objects()
            return True, "", "", None, 0
        if name == "GetScenesInBuild":
            return True, "", "", [f"FloorPlan{n}_physics" for n in range(201, 231)], me
        if name == "ChangeResolution":
            self.width, self.height = int(action["x"]), int(action["y"])
            return True, "", "", None, me
        if name in ("ChangeQuality", "Done", "Pass"):
            return True, "", "", None, me
        if name == "GetReachablePositions":
            ret = [{"x": x, "y": AGENT_Y, "z": z} for x in GRID for z in GRID if self.free(x, z, me)]
            return True, "", "", ret, me
        if name == "TeleportFull":
            p, rot = action["position"], action["rotation"]
            if not action.get("forceAction") and not self.free(p["x"], p["z"], me):
                return False, "agent collides at the target position", "", None, me
            a.update(x=p["x"], z=p["z"], rot=float(rot["y"]) % 360, horizon=float(action.get("horizon", 0)))
            return True, "", "", None, me
        if name in ("MoveAhead", "MoveBack", "MoveLeft", "MoveRight"):
            turn = {"MoveAhead": 0, "MoveRight": 90, "MoveBack": 180, "MoveLeft": 270}[name]
            rad = math.radians(a["rot"] + turn)
            x, z = round(a["x"] + 0.25 * math.sin(rad), 2), round(a["z"] + 0.25 * math.cos(rad), 2)
            if not self.free(x, z, me):
                return False, f"{name} blocked", "", None, me
            a.update(x=x, z=z)
            return True, "", "", None, me
        if name in ("RotateLeft", "RotateRight"):
            step = float(action.get("degrees", self.rotate_step))
            a["rot"] = (a["rot"] + (step if name == "RotateRight" else -step)) % 360
            return True, "", "", None, me
        if name in ("DisableObject", "EnableObject", "RemoveFromScene", "TeleportObject", "GetInteractablePoses"):
            if "objectId" not in action:
                return False, "missing objectId", "MissingArguments", None, me
            if action["objectId"] != TV_ID or not self.tv["exists"]:
                return False, f"object {action['objectId']} not found", "", None, me
        if name == "DisableObject":
            self.tv["enabled"] = False
            return True, "", "", None, me
        if name == "EnableObject":
            self.tv["enabled"] = True
            return True, "", "", None, me
        if name == "RemoveFromScene":
            self.tv["exists"] = False
            return True, "", "", None, me
        if name == "DisableAllObjectsOfType":
            if action.get("objectType") == "Television":
                self.tv["enabled"] = False
            return True, "", "", None, me
        if name == "TeleportObject":
            p, old = action["position"], dict(self.tv)
            self.tv.update(x=float(p["x"]), y=float(p["y"]), z=float(p["z"]))
            self.tv["rot"] = float((action.get("rotation") or {"y": old["rot"]})["y"])
            hit = any(self.tv_blocks(o["x"], o["z"]) for o in self.agents)
            if hit and not action.get("forceAction"):
                self.tv.update(old)
                return False, "object collides with an agent", "", None, me
            if action.get("forceKinematic"):
                self.tv.update(kinematic=True, rest_y=self.tv["y"])
            elif not self.tv["kinematic"]:
                self.tv["y"] = self.tv["rest_y"]  # settled by physics before the answer: it fell back
            return True, "", "", None, me
        if name == "RandomlyCreateAndPlaceObjectOnFloor":
            a.update(x=0.0, z=-1.0)  # a real action that moves agent 0 as a side effect
            if action.get("objectType") != "Television":
                return False, f"no prefab of type {action.get('objectType')}", "", None, me
            self.tv.update(x=0.5, y=0.31, z=0.0, enabled=True, exists=True, kinematic=True, rest_y=0.31)
            return True, "", "", TV_ID, me
        if name == "GetInteractablePoses":
            saved, poses = dict(a), []
            for x in GRID:
                for z in GRID:
                    if not self.free(x, z, me):
                        continue
                    for rot in action.get("rotations") or [0, 90, 180, 270]:
                        a.update(x=x, z=z, rot=float(rot))
                        if self.tv_visible(a):
                            poses.append({"x": x, "y": AGENT_Y, "z": z, "rotation": float(rot),
                                          "standing": True, "horizon": float((action.get("horizons") or [0])[0])})  # fmt: skip
            a.update(saved)
            return True, "", "", poses, me
        return False, f"Invalid action: {name}", "InvalidAction", None, me  # pragma: no cover

    # ------------------------------------------------------------------ metadata and images

    def objects(self, a: dict) -> list[dict]:
        floor = {"objectId": "Floor|+00.00|+00.00|+00.00", "objectType": "Floor", "name": "Floor",
                 "position": {"x": 0.0, "y": 0.0, "z": 0.0}, "rotation": {"x": 0.0, "y": 0.0, "z": 0.0},
                 "visible": True, "distance": 1.0, "axisAlignedBoundingBox": {
                     "center": {"x": 0.0, "y": -0.05, "z": 0.0}, "size": {"x": 3.0, "y": 0.1, "z": 3.5},
                     "cornerPoints": []}}  # fmt: skip
        out = [floor]
        tv = self.tv
        if tv["exists"] and tv["enabled"]:
            d = math.hypot(tv["x"] - a["x"], tv["z"] - a["z"])
            out.append({"objectId": TV_ID, "objectType": "Television", "name": "Television_1",
                        "position": {"x": tv["x"], "y": tv["y"], "z": tv["z"]},
                        "rotation": {"x": 0.0, "y": tv["rot"], "z": 0.0}, "visible": self.tv_visible(a),
                        "distance": d, "pickupable": False, "moveable": False, "receptacle": False,
                        "axisAlignedBoundingBox": {"center": {"x": tv["x"], "y": tv["y"], "z": tv["z"]},
                                                   "size": {"x": 1.0, "y": 0.6, "z": 0.2}, "cornerPoints": []}})  # fmt: skip
        return out

    def images(self, a: dict) -> tuple[bytes, bytes]:
        h, w = self.height, self.width
        rgb = np.zeros((h, w, 3), np.uint8)
        rgb[:] = [int(a["rot"]) % 256, 120, 60]
        ids = np.zeros((h, w, 3), np.uint8)
        ids[:] = FLOOR_COLOR
        if self.tv_visible(a):  # the TV fills rows 20%-50%, columns 30%-70% of the (top-down) view
            r0, r1, c0, c1 = int(0.2 * h), int(0.5 * h), int(0.3 * w), int(0.7 * w)
            rgb[r0:r1, c0:c1] = [10, 10, 10]
            ids[r0:r1, c0:c1] = TV_COLOR
        return np.flipud(rgb).tobytes(), np.flipud(ids).tobytes()

    def metadata(self, seq: int, active: int, ok: bool, msg: str, code: str, ret: object, name: str) -> dict:
        agents = []
        for i, a in enumerate(self.agents):
            mine = i == active
            agents.append({
                "agentId": i, "sceneName": self.scene, "screenWidth": self.width, "screenHeight": self.height,
                "lastAction": name, "lastActionSuccess": ok if mine else True, "errorMessage": msg if mine else "",
                "errorCode": code if mine else "", "actionReturn": ret if mine else None, "thirdPartyCameras": None,
                "colors": [{"name": TV_ID, "color": TV_COLOR}, {"name": "Television", "color": TV_COLOR},
                           {"name": "Floor|+00.00|+00.00|+00.00", "color": FLOOR_COLOR}],
                "agent": {"name": f"agent_{i}", "position": {"x": a["x"], "y": AGENT_Y, "z": a["z"]},
                          "rotation": {"x": 0.0, "y": a["rot"], "z": 0.0}, "cameraHorizon": a["horizon"],
                          "isStanding": True},
                "objects": self.objects(a), "fov": self.fov, "depthFormat": "Meters", "inventoryObjects": [],
            })  # fmt: skip
        return {"agents": agents, "sequenceId": seq, "activeAgentId": active, "thirdPartyCameras": None}


def _send(out, seq: int, world: World, result: tuple, name: str, segmentation: bool) -> None:
    ok, msg, code, ret, active = result
    body = msgpack.dumps(world.metadata(seq, active, ok, msg, code, ret, name))
    out.write(struct.pack(HEADER, METADATA, len(body)) + body)
    for a in world.agents:
        rgb, ids = world.images(a)
        out.write(struct.pack(HEADER, RGB_IMAGE, len(rgb)) + rgb)
        if segmentation:
            out.write(struct.pack(HEADER, IDS_IMAGE, len(ids)) + ids)
    out.write(struct.pack(HEADER, EOM, 0))
    out.flush()


def _read_exact(f, n: int) -> bytes:
    data = b""
    while len(data) < n:
        part = f.read(n - len(data))
        if not part:
            raise EOFError
        data += part
    return data


def main(argv: list[str]) -> None:
    width = int(argv[argv.index("-screen-width") + 1]) if "-screen-width" in argv else 300
    height = int(argv[argv.index("-screen-height") + 1]) if "-screen-height" in argv else 300
    optional = {s for s in os.environ.get("COLMAN_FAKE_THOR_ACTIONS", "").split(",") if s}
    world = World(width, height, optional)
    segmentation = False
    out = open(os.environ["AI2THOR_FIFO_SERVER_PIPE_PATH"], "wb")
    _send(out, 0, world, (True, "", "", None, 0), "", segmentation)
    inp = open(os.environ["AI2THOR_FIFO_CLIENT_PIPE_PATH"], "rb")
    while True:
        try:
            kind, length = struct.unpack(HEADER, _read_exact(inp, 5))
            body = _read_exact(inp, length)
            _read_exact(inp, 5)  # END_OF_MESSAGE
        except EOFError:
            return
        assert kind == ACTION
        action = json.loads(body)
        if action.get("action") == "ColmanFakeExit":
            os._exit(int(action.get("code", 1)))  # no answer, as a crash mid-step
        if action.get("action") == "ColmanFakeHang":
            time.sleep(3600)  # alive but silent, as a hang (the tests kill it)
        if action.get("action") == "Initialize":
            segmentation = bool(action.get("renderInstanceSegmentation"))
        _send(out, int(action["sequenceId"]), world, world.act(action), str(action.get("action")), segmentation)


if __name__ == "__main__":
    main(sys.argv[1:])
