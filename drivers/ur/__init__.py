"""Universal Robots arms (``ur://HOST``), in three layers:

* :mod:`~hecal.drivers.ur.protocol`: the controller's wire protocols (ports, RTDE framing and message
  types, the dashboard's lines, state codes), shared with the fake controller in ``hecal.fakes``;
* :mod:`~hecal.drivers.ur.probe`: :func:`probe_controller`, the SDK-free check before connecting;
* :mod:`~hecal.drivers.ur.arm`: :class:`URArm`, the driver policy over ``ur_rtde``.

``URArm`` is imported on first use, so importing the protocol or the probe loads no driver.
"""

from hecal.drivers.ur.probe import ControllerStatus, probe_controller

__all__ = ["ControllerStatus", "URArm", "probe_controller"]


def __getattr__(name: str):
    if name == "URArm":
        from hecal.drivers.ur.arm import URArm

        return URArm
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
