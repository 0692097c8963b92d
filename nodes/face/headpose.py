"""Head rotation: yaw / pitch / roll angles (a capture's columns) to and from joint quaternions.

Convention (Y up, right-handed, as kagura's stages): yaw about +Y, pitch about +X, roll
about +Z, applied intrinsically in that order, ``R = Ry(yaw) Rx(pitch) Rz(roll)``. The
quaternion math is kagura.nodes.core.quat's.
"""
from __future__ import annotations

import numpy as np

from kagura.nodes.core import quat

__all__ = ["yaw_pitch_roll_to_quat", "quat_to_yaw_pitch_roll", "ORDER"]

ORDER = "YXZ"


def yaw_pitch_roll_to_quat(angles_deg: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z) [shape=(T, 4)] from head angles in degrees [shape=(T, 3)]."""
    return quat.from_euler(np.asarray(angles_deg, dtype=np.float64), ORDER, degrees=True)


def quat_to_yaw_pitch_roll(q: np.ndarray) -> np.ndarray:
    """Head angles in degrees [shape=(T, 3)] (yaw, pitch, roll) from unit quaternions [shape=(T, 4)]."""
    return quat.to_euler(np.asarray(q, dtype=np.float64), ORDER, degrees=True)
