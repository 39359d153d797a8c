"""The EduBal firmware in portable C99, shipped with the package (``edubal_drake.firmware_c``).

Not Python: the sources the simulation builds and loads for software in the loop
(:mod:`edubal_drake.systems.c_firmware`) and that the robot's build cross-compiles; see
``docs/firmware.md``.
"""
