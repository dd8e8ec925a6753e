"""Serial pan-tilt units (``ptu://PORT``), in two layers:

* :mod:`~hecal.drivers.ptu.protocol`: the ASCII command set (grammar, answers, limit-hit reports,
  constants), shared with the fake unit in ``hecal.fakes``; pure text, no pyserial;
* :mod:`~hecal.drivers.ptu.arm`: :class:`PanTiltArm`, the driver policy over pyserial.

``PanTiltArm`` is imported on first use, so importing the protocol needs no pyserial.
"""

__all__ = ["PanTiltArm"]


def __getattr__(name: str):
    if name == "PanTiltArm":
        from hecal.drivers.ptu.arm import PanTiltArm

        return PanTiltArm
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
