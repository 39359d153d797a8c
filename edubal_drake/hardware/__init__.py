"""The link to a real or emulated EduBal: protocol, transports, interface, emulator.

* :mod:`.protocol`: frames, payloads, acceptance rules, COBS (docs/protocol.md).
* :mod:`.transport`: non-blocking UDP and serial transports.
* :mod:`.host_link`: the host's end of the link (sessions, statistics).
* :mod:`.interface`: ``HardwareInterface``, a LeafSystem with the station's ports (firmware
  on the host).
* :mod:`.remote_firmware`: ``RemoteFirmware``, a LeafSystem with the firmware's ports (the
  firmware on the robot; External mode).
* :mod:`.robot_params`: the robot's parameter table and its checked, atomic writes.
* :mod:`.emulator`: the station and the robot's firmware behind the protocol in real time
  (``edubal emulate``).
* :mod:`.run`: either loop against a robot (``edubal run``).
* ``firmware/edubal_protocol.h`` (shipped as ``edubal_drake/firmware_c/``): the header-only C
  codec, the robot side of the C firmware.
"""

from __future__ import annotations

import importlib

__all__ = ["HardwareInterface", "LinkConfig", "UdpTransport", "SerialTransport", "RobotConfig",
           "RobotLink", "EmulatedRobot", "run_emulator", "RemoteFirmware", "build_hardware_loop",
           "build_remote_loop", "run_hardware_loop", "Impairments"]

_LAZY = {"HardwareInterface": ".interface", "LinkConfig": ".interface",
         "UdpTransport": ".transport", "SerialTransport": ".transport",
         "RobotConfig": ".emulator", "RobotLink": ".emulator", "run_emulator": ".emulator",
         "EmulatedRobot": ".emulator", "RemoteFirmware": ".remote_firmware",
         "build_hardware_loop": ".run", "build_remote_loop": ".run", "run_hardware_loop": ".run",
         "Impairments": ".impairment"}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module 'edubal_drake.hardware' has no attribute {name!r}")
