"""MAGFit's right-angle orientation check of the magnetometer axes (moved out of ``fit``, unchanged), and the
orientation entry a firmware without custom angles takes for a fitted rotation (``EnumSnap``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..geometry.orientations import Orientation, nearest_orientation
from ..geometry.quaternions import QuaternionRotations
from ..geometry.rotations import signed_permutations
from .linear import features, moments, rms_from_moments


def right_angle_rotations() -> list[np.ndarray]:
    """The 24 proper rotations whose matrices are signed permutations (every autopilot right-angle mounting)."""
    return signed_permutations(1)


def right_angle_costs(phi: np.ndarray, b: np.ndarray, w: np.ndarray, structure: str
                      ) -> list[tuple[float, int, np.ndarray]]:
    """(least-squares RMS, index, R) of ``structure`` fitted to the raw field turned by each of the 24 right-angle
    rotations R (``right_angle_rotations``), best first. The features of the rotated raw field are phi P with
    P = diag(R^T, 1[, 1]), a signed permutation: their moments are P^T G P and P^T H, so one pass of moments serves
    all 24 rotations (the same entries, moved and negated)."""
    G, H, bb, ws = moments(phi, b, w, np.zeros(phi.shape[0], dtype=np.int64), 1)
    P = np.eye(phi.shape[1])
    costs = []
    for i, R in enumerate(right_angle_rotations()):
        P[:3, :3] = R.T
        costs.append((rms_from_moments(P.T @ G[0] @ P, P.T @ H[0], float(bb[0]), float(ws[0]), structure), i, R))
    costs.sort(key=lambda c: c[0])
    return costs


def check_orientation(raw, b, s, w) -> dict[str, Any]:
    """MAGFit's test: the right-angle rotation of the raw field whose offsets fit is best (``right_angle_costs``),
    kept only when its cost is under half the identity's (else the mounting is taken as logged)."""
    costs = right_angle_costs(features(raw, s), b, w, "offsets")
    identity = next(c for c in costs if np.allclose(c[2], np.eye(3)))
    best = costs[0]
    use = best if best[0] < 0.5 * identity[0] else identity
    return {"R0": use[2], "changed": use is not identity, "cost_ratio_vs_identity": identity[0] / best[0],
            "euler_zyx_deg": QuaternionRotations.from_matrix(use[2]).as_euler("ZYX", degrees=True).round(6).tolist()}


@dataclass(frozen=True)
class EnumSnap:
    """How a firmware that takes only the shared orientation enum writes a fitted rotation: the entry nearest the
    rotation of ``left W right`` (``core.firmware.orientation_frames``; export --rotation auto/enum), the rest
    dropped. ``limit_deg``: the most heading (RMS over the flight) the snap may drop for the snapped model to stay
    a candidate (flight's --max-heading-error)."""

    left: np.ndarray
    right: np.ndarray
    limit_deg: float

    def snap(self, rotation: np.ndarray) -> tuple[Orientation, np.ndarray]:
        """The entry for ``rotation`` (of W, in the log's axes) and that entry as a rotation in the log's axes."""
        entry, _ = nearest_orientation(self.left @ rotation @ self.right)
        return entry, self.left.T @ entry.matrix @ self.right.T


class EnumOnly(str):
    """Why a rotation model is no candidate (a value of ``workflow.not_expressible``) where the firmware carries a
    rotation only as the nearest enum entry, with that rule (``snap``): ``fit_flight`` then scores the rotation
    snapped to the entry as a candidate of its own (``choice.snapped_candidates``)."""

    snap: EnumSnap

    def __new__(cls, reason: str, snap: EnumSnap) -> "EnumOnly":
        out = super().__new__(cls, reason)
        out.snap = snap
        return out


class FirmwareFrame(str):
    """Why a rotation model is no candidate (a value of ``workflow.not_expressible``) where the firmware drops a
    fitted rotation and applies a fixed one of its own, ``frame`` (in the log's axes; a PX4 internal magnetometer:
    SENS_BOARD_ROT, ``core.firmware.dropped_frame``), to the symmetric part export writes: ``fit_flight`` fits the
    models in its axes (the orientation check starts from it), so the iron model is what the firmware applies."""

    frame: np.ndarray
    label: str

    def __new__(cls, reason: str, frame: np.ndarray, label: str) -> "FirmwareFrame":
        out = super().__new__(cls, reason)
        out.frame, out.label = frame, label
        return out


__all__ = ["right_angle_rotations", "right_angle_costs", "check_orientation", "EnumSnap", "EnumOnly",
           "FirmwareFrame"]
