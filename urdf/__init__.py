"""EduBal robot description (URDF), shipped as package data ``edubal_drake.urdf``."""
