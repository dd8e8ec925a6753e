"""A simulated camera riding on a fake device's true flange: ``sim://?follow=HOST`` (the fake UR
controller at ``HOST``) or ``sim://?kind=ptu&follow=ptu://PORT`` (a :class:`hecal.fakes.ptu.FakePTU`
serving ``PORT`` in this process).

It renders the :class:`~hecal.fakes.cell.SimulatedCell`'s target with the cell's hand-eye transform
and image model from the device's *true* flange pose (not the one its driver reports), so a run
through a real driver and a fake device observes one consistent truth, as a dry-run does.
A fake UR controller started with a world file (``--world W.yaml``: its arm starts at the world's
``robot.start_gripper2base``) needs the camera to take the same world
(``sim://?follow=HOST&world=W.yaml``: the target pose, the true hand-eye transform, the camera
model); a camera whose world is not the controller's is refused when it opens, in one line.
Timestamps are wall-clock (``time.monotonic``), as the real drivers' are.
"""

from __future__ import annotations

import json
from collections.abc import Callable

import numpy as np

from hecal.acquisition.devices import Camera, Frame
from hecal.errors import DriverInitError


class FollowingCamera(Camera):
    """Frames of ``cell`` seen from ``flange_source()`` (``flange2base`` (4, 4), m) at grab time."""

    def __init__(self, cell, flange_source: Callable[[], np.ndarray], name: str, close=None, **camera_options):
        super().__init__(**camera_options)
        self.cell, self.flange_source, self.name = cell, flange_source, name
        self.world = cell.world
        self._close_source = close
        self.frames_rendered = 0

    def _intrinsics(self):
        return self.cell.intrinsics

    def _grab(self) -> Frame:
        exposed = self.clock.now()
        flange2base = self.flange_source()
        image = self.cell.render(self.frames_rendered, self.cell.target2cam_at(flange2base))
        self.frames_rendered += 1
        return Frame(image, exposed)

    def _close(self) -> None:
        if self._close_source is not None:
            self._close_source()


def following_camera(cell, follow: str, **camera_options) -> FollowingCamera:
    """The camera for ``follow``: a fake UR controller's host, or ``ptu://PORT`` of a fake unit."""
    if follow.startswith("ptu://"):
        from hecal.cell.pantilt import PanTiltKinematics, default_axes
        from hecal.fakes.ptu import RUNNING

        port = follow.removeprefix("ptu://").split("?")[0]
        unit = RUNNING.get(port)
        if unit is None:
            raise DriverInitError(f"sim://?follow={follow}: no fake pan-tilt unit serves {port} in this process")
        axes = default_axes()
        kinematics = PanTiltKinematics(axes)
        return FollowingCamera(cell, lambda: kinematics.gripper2base(*unit.joints_rad(axes)), follow,
                               **camera_options)
    from hecal.fakes.ur_controller import TruthLink

    link = TruthLink(follow)
    try:
        _check_same_world(cell, follow, link)
    except BaseException:
        link.close()
        raise
    return FollowingCamera(cell, link, follow, close=link.close, **camera_options)


def _plain(data) -> str:
    return json.dumps(data, sort_keys=True, default=lambda v: v.tolist() if hasattr(v, "tolist") else str(v))


def _check_same_world(cell, follow: str, link) -> None:
    """Refuse a camera whose world is not the one the fake controller at ``follow`` was started
    with (none: the shipped default world), so that the two never observe different truths."""
    from hecal.cell.world import DEFAULT_WORLD_SOURCE, load_world

    source, data = link.world()
    theirs = data if data is not None else load_world().to_dict()
    if _plain(cell.world.to_dict()) == _plain(theirs):
        return
    ours = "the shipped default world" if cell.world.source == DEFAULT_WORLD_SOURCE else cell.world.source
    if source is None:
        raise DriverInitError(f"sim://?follow={follow}: the camera's world ({ours}) is not the fake controller's (it "
                              "was started without one, at its home joints): start it with --world "
                              f"{cell.world.source} or drop world= from the camera")
    raise DriverInitError(f"sim://?follow={follow}: the camera's world ({ours}) is not the fake controller's "
                          f"({source}): give the camera world={source}")
