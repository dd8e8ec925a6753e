"""Drivers from other packages: the ``hecal.drivers`` entry points, read through importlib.metadata.

Each test installs a tiny plugin the way pip leaves one on disk: a module and a ``.dist-info``
folder whose ``entry_points.txt`` declares the schemes, both in a folder put on ``sys.path``.
importlib.metadata finds it there like any installed distribution; the fixture takes it away again.
"""

from __future__ import annotations

import json
import sys
import textwrap

import numpy as np
import pytest
from typer.testing import CliRunner

from hecal.acquisition import devices
from hecal.acquisition.devices import Arm, Camera, DiscoveredDevice, open_arm, open_camera, parse_uri
from hecal.cli import app
from hecal.errors import BadInputError, DriverNotAvailableError

TOY = '''
import numpy as np

from hecal.acquisition.devices import Arm, Camera, DiscoveredDevice, Frame
from hecal.vision.intrinsics import CameraIntrinsics


class ToyArm(Arm):
    """An arm on a bench that is wherever it is told to be."""

    OPTIONS = {"reach_m": float, "settle_delay_s": float}
    OPTION_ALIASES = {"reach": "reach_m"}

    def __init__(self, bench, *, reach_m=1.0, **arm_options):
        super().__init__(**arm_options)
        self.bench, self.reach_m, self.pose = bench, reach_m, np.eye(4)

    @classmethod
    def from_uri(cls, uri, *, reach_m=1.0, **overrides):
        return cls(uri.location, reach_m=reach_m, **overrides)

    @classmethod
    def discover(cls, *, locations=(), timeout_s=2.0):
        return [DiscoveredDevice("toy", "toy://bench-1", "a toy arm on the bench", "present")]

    def _check_station(self, gripper2base):
        far = float(np.linalg.norm(gripper2base[:3, 3]))
        return f"{far:.2f} m away, beyond the toy's reach" if far > self.reach_m else None

    def _move(self, gripper2base, speed_m_s, accel_m_s2):
        self.pose = gripper2base

    def _read_pose(self):
        return self.pose

    def _stop(self):
        pass


class ToyCamera(Camera):
    """A camera that sees grey."""

    OPTIONS = {"width_px": int}

    def __init__(self, *, width_px=64, **camera_options):
        super().__init__(**camera_options)
        self.width_px = width_px

    def _intrinsics(self):
        return CameraIntrinsics(np.array([[50.0, 0, 31.5], [0, 50.0, 23.5], [0, 0, 1]]), np.zeros(5),
                                (self.width_px, 48))

    def _grab(self):
        return Frame(np.full((48, self.width_px), 128, np.uint8), self.clock.now())
'''


def install(folder, distribution: str, entry_points: str, modules: dict | None = None) -> None:
    """Write ``distribution`` (its modules and a .dist-info with ``entry_points``) into ``folder``."""
    folder.mkdir(exist_ok=True)
    for name, source in (modules or {}).items():
        (folder / f"{name}.py").write_text(source, encoding="utf-8")
    info = folder / f"{distribution.replace('-', '_')}-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {distribution}\nVersion: 0.1\n", encoding="utf-8")
    (info / "entry_points.txt").write_text(textwrap.dedent(entry_points), encoding="utf-8")


@pytest.fixture
def site(tmp_path, monkeypatch):
    """A folder on sys.path for plugins; the plugins, their modules and the registry's cache go afterwards."""
    folder = tmp_path / "site"
    folder.mkdir()
    monkeypatch.syspath_prepend(str(folder))
    devices.reset_plugins()
    yield folder
    devices.reset_plugins()
    for name in [m for m in sys.modules if m.startswith("hecal_toy")]:
        del sys.modules[name]


@pytest.fixture
def toy(site):
    install(site, "hecal-toy", """
        [hecal.drivers]
        toy = hecal_toy:ToyArm
        toy.camera = hecal_toy:ToyCamera
    """, {"hecal_toy": TOY})
    return site


def test_a_plugin_scheme_opens_an_arm_and_a_camera(toy):
    assert "hecal_toy" not in sys.modules
    with pytest.raises(DriverNotAvailableError, match=r"no arm driver for nope:// \(known: ptu://, sim://, toy://, ur://"):
        open_arm("nope://")
    assert "hecal_toy" not in sys.modules  # reading the entry points imports no plugin
    with open_arm("toy://bench-1?reach=0.5&settle_delay_s=0") as arm:
        assert type(arm).__name__ == "ToyArm" and isinstance(arm, Arm)
        assert (arm.bench, arm.reach_m, arm.settle_delay_s) == ("bench-1", 0.5, 0.0)  # reach= is reach_m's old name
        station = np.eye(4)
        station[:3, 3] = [0.3, 0.1, 0.2]
        assert np.allclose(arm.move_to(station), station)
        far = station.copy()
        far[0, 3] = 2.0
        assert arm.check_plan([station, far]) == ["station 1: 2.01 m away, beyond the toy's reach"]
    with open_camera("toy://?width_px=80") as camera:
        assert isinstance(camera, Camera)
        assert camera.grab().image.shape == (48, 80) and camera.intrinsics().image_size == (80, 48)


def test_a_plugin_gets_the_registrys_option_checks(toy):
    with pytest.raises(BadInputError, match=r"unknown option\(s\) colour for toy:// \(known: reach_m, settle_delay_s"):
        open_arm("toy://bench?colour=red")
    with pytest.raises(BadInputError, match="reach and reach_m are the same option"):
        open_arm("toy://bench?reach=1&reach_m=2")
    with pytest.raises(BadInputError, match=r"option reach_m='far' is not a valid float \(reach= is its old name\)"):
        open_arm("toy://bench?reach=far")
    with pytest.raises(BadInputError, match="toy:// takes no host or path"):  # the default from_uri
        open_camera("toy://bench")


def test_hecal_devices_lists_what_the_plugin_discovers(toy):
    result = CliRunner().invoke(app, ["devices", "--json"])
    assert result.exit_code == 0, result.output
    rows = json.loads(result.stdout)["devices"]
    assert {"kind": "toy", "uri": "toy://bench-1", "state": "present", "detail": "a toy arm on the bench"} in rows
    kinds = [r["kind"] for r in rows]
    assert kinds.index("oak") < kinds.index("serial") < kinds.index("toy")  # by scheme
    assert DiscoveredDevice("toy", "toy://bench-1", "a toy arm on the bench") in devices.discover_devices()


def test_a_plugin_cannot_take_over_a_built_in_scheme(site):
    install(site, "hecal-toy-rogue", """
        [hecal.drivers]
        ur = hecal_toy_rogue:RogueArm
        oak.camera = hecal_toy_rogue:RogueCamera
    """)
    with pytest.warns(RuntimeWarning) as warned:
        with pytest.raises(DriverNotAvailableError, match="no arm driver for nope://"):
            open_arm("nope://")  # the first lookup of a scheme that is not built in reads the entry points
    assert sorted(str(w.message).split(" (")[0] for w in warned) == [
        "hecal: the package hecal-toy-rogue registers oak://", "hecal: the package hecal-toy-rogue registers ur://"]
    assert all(str(w.message).endswith("is built into hecal: ignored, the built-in driver is used (give the plugin "
                                       "another scheme)") for w in warned)
    assert devices._backend_class(parse_uri("ur://10.0.0.1"), "arm").__name__ == "URArm"
    assert devices._backend_class(parse_uri("oak://"), "camera").__name__ == "OakCamera"
    assert "hecal_toy_rogue" not in sys.modules  # never even imported


def test_two_packages_with_one_scheme_are_refused_by_name(toy):
    install(toy, "hecal-toy-copy", """
        [hecal.drivers]
        toy.arm = hecal_toy:ToyArm
    """)
    with pytest.raises(DriverNotAvailableError, match="toy:// has 2 arm drivers, from the package hecal-toy, the "
                                                      "package hecal-toy-copy: uninstall all but one"):
        open_arm("toy://bench")
    with open_camera("toy://") as camera:  # the camera is still one
        assert camera.grab().image.shape == (48, 64)


def test_a_plugin_that_is_broken_is_one_line_and_does_not_hide_other_devices(site):
    install(site, "hecal-toy-broken", """
        [hecal.drivers]
        toy = hecal_toy_missing:ToyArm
        toyb = hecal_toy_broken:NotABackend
    """, {"hecal_toy_broken": "NotABackend = object\n"})
    with pytest.raises(DriverNotAvailableError, match=r"toy:// arm driver \(registered by the package "
                                                      "hecal-toy-broken\\) cannot be imported: there is no module "
                                                      "hecal_toy_missing"):
        open_arm("toy://")
    with pytest.raises(DriverNotAvailableError, match="hecal_toy_broken:NotABackend is not a subclass of hecal's Arm"):
        open_arm("toyb://")
    found = devices.discover_devices()
    assert {("toy", "not checked"), ("toyb", "not checked")} <= {(d.scheme, d.status) for d in found}
    assert {"oak", "ptu"} <= {d.scheme for d in found}  # the built-in backends still looked
