"""The four ways to calibrate a compass on a vehicle that cannot be tipped over.

``paper``         the paper's sec. 4.2 procedure: bench scale factors, Hz1 (bench, level), X/Y hard iron from a turn
                  on the ground, Hz2 (vehicle, level); Z hard iron = Hz2 - Hz1 (additive offsets, see the erratum).
``tilt-aware``    bench W and dip fixed; the vehicle's hard iron (3-vector) by weighted Gauss-Newton over every turn
                  and vehicle-level sample: |W (m - o)| = F and W (m - o) . g_hat = F sin(dip).
``turn-only``     no bench: the turn fixes the horizontal ellipse, the WMM inclination the Z offset, with W assumed
                  free of z-horizontal coupling and its z scale equal to the horizontal one (isotropic).
``known-heading`` one pose at a known (true) heading: offset = m - W^-1 R^T b_WMM (ArduPilot's large-vehicle
                  ``mag_cal_fixed_yaw``, which writes ``offsets = field - measurement`` with its additive sign).

One module each (``paper``, ``tilt_aware``, ``turn_only``, ``known_heading``; shared pieces in ``common``
and ``whitening``). Every method returns a ``MethodResult`` with the offset's covariance: measurement noise, the bench's own
uncertainty (propagated by central differences through the whole estimate) and the method's systematic terms
(tilt of "level" poses, WMM uncertainty, the isotropy assumption, the heading's uncertainty).
"""

from __future__ import annotations

from .common import MethodResult, Site, wmm
from .known_heading import known_heading
from .paper import paper
from .tilt_aware import tilt_aware
from .turn_only import turn_only

METHODS = ("paper", "tilt-aware", "turn-only", "known-heading")

__all__ = ["METHODS", "MethodResult", "Site", "wmm", "paper", "tilt_aware", "turn_only", "known_heading"]
