"""The link to a real or emulated EduBal: protocol, transports, interface, emulator.

* :mod:`.protocol`: frames, payloads, acceptance rules, COBS (docs/protocol.md).
* :mod:`.transport`: non-blocking UDP and serial transports.
* :mod:`.interface`: ``HardwareInterface``, a LeafSystem with the station's ports.
* :mod:`.emulator`: the station behind the protocol in real time (``edubal emulate``).
* :mod:`.run`: the firmware diagram against a robot (``edubal run``).
* ``c/edubal_protocol.h``: the header-only C codec for the robot's firmware.
"""

from __future__ import annotations

import importlib

__all__ = ["HardwareInterface", "LinkConfig", "UdpTransport", "SerialTransport", "RobotConfig",
           "RobotLink", "run_emulator", "build_hardware_loop", "run_hardware_loop",
           "Impairments"]

_LAZY = {"HardwareInterface": ".interface", "LinkConfig": ".interface",
         "UdpTransport": ".transport", "SerialTransport": ".transport",
         "RobotConfig": ".emulator", "RobotLink": ".emulator", "run_emulator": ".emulator",
         "build_hardware_loop": ".run", "run_hardware_loop": ".run",
         "Impairments": ".impairment"}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module 'edubal_drake.hardware' has no attribute {name!r}")
