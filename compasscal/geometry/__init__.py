"""Foundations: rotations, attitude angles and the numerical solvers, each written once.

Layer 0: imports numpy/scipy and ``compasscal.core.errors`` only. Conventions as in ``scipy.spatial.transform.Rotation``
and the rest of compasscal: body axes FRD, navigation frame NED, ``R_body_to_ned = Rz(yaw) Ry(pitch) Rx(roll)``,
``v_ned = R_body_to_ned @ v_body``; quaternions scalar first (w, x, y, z).
"""
