"""The articulation's implicit system in numpy, the reference the kept factors are checked against."""

from __future__ import annotations

import numpy as np

from dexpour_ti.robot import constants


def implicit_system(M: np.ndarray, explicit: np.ndarray, h: float, locked: np.ndarray | None = None,
                    lock: float = 0.0) -> np.ndarray:
    """M + armature + h kd + h^2 kp per joint (B, 23, 23), the drives whose bit is set in `explicit`
    (B,) without kd and kp, plus `lock` on each joint whose bit is set in `locked`."""
    bits = np.arange(constants.DOF)
    ex = (np.asarray(explicit)[:, None] >> bits) & 1
    kd = constants.JOINT_DAMPING + (1 - ex) * constants.DAMPING
    kp = (1 - ex) * constants.STIFFNESS
    diag = constants.ARMATURE + h * kd + h * h * kp
    if locked is not None:
        diag = diag + lock * ((np.asarray(locked)[:, None] >> bits) & 1)
    return M + np.einsum("bi,ij->bij", diag, np.eye(constants.DOF))


def factor_error(L_field: np.ndarray, A: np.ndarray) -> float:
    """Largest |L L^T - A| relative to max |A|, L the lower triangle of a factored field's array."""
    L = np.tril(L_field)
    return float(np.abs(L @ np.transpose(L, (0, 2, 1)) - A).max() / np.abs(A).max())
