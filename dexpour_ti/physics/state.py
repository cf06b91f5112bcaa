"""The state / model split of a batched simulation object: each class names, in `STATE`, the fields a
control step carries over to the next (positions, velocities, contact memory, the last step's
records) and, in `PARAMS`, the per-env parameters a reset may change (masses, tilts, positions of
static shapes, friction). Every other field is the model (built once, no env axis) or scratch
(recomputed within a step before it is read). `snapshot` copies the named fields out, `restore` writes
them back: a restored scene continues exactly as the original did (tests/physics/test_state.py)."""

from __future__ import annotations

import numpy as np


def snapshot(obj) -> dict[str, np.ndarray]:
    """Copies of `obj`'s STATE and PARAMS fields (numpy) and of its plain-number STATE attributes."""
    out = {}
    for name in (*obj.STATE, *obj.PARAMS):
        value = getattr(obj, name)
        out[name] = value.to_numpy() if hasattr(value, "to_numpy") else value
    return out


def restore(obj, values: dict[str, np.ndarray]) -> None:
    """Write a `snapshot(obj)` back into `obj` (of the same class and sizes)."""
    names = (*obj.STATE, *obj.PARAMS)
    missing = [n for n in names if n not in values]
    if missing:
        raise ValueError(f"the snapshot lacks {missing}: it was not taken from a {type(obj).__name__}")
    for name in names:
        field = getattr(obj, name)
        if hasattr(field, "from_numpy"):
            if tuple(field.shape) != tuple(values[name].shape[: len(field.shape)]):
                raise ValueError(f"{name}: snapshot shape {values[name].shape} does not fit the field's {field.shape}")
            field.from_numpy(values[name])
        else:
            setattr(obj, name, values[name])
