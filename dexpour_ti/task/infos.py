"""Gymnasium 1.x's layout of a vector env's info: beside every entry (nested dicts' too) its `_key` mask
of the envs it holds. Numpy only: the scripts read episodes before the solver starts."""

from __future__ import annotations

from typing import Any

import numpy as np


def with_masks(info: dict[str, Any], mask: np.ndarray) -> dict[str, Any]:
    """`info` (arrays over the envs, nested dicts) in Gymnasium's vector layout: beside every key its
    `_key` mask, a copy of `mask`; the values of envs outside the mask set to zero (False)."""
    out: dict[str, Any] = {}
    for key, value in info.items():
        if isinstance(value, dict):
            out[key] = with_masks(value, mask)
        else:
            value = np.asarray(value)
            out[key] = value if mask.all() else np.where(mask.reshape(-1, *[1] * (value.ndim - 1)), value,
                                                         np.zeros((), value.dtype))
        out[f"_{key}"] = mask.copy()
    return out


def episode_of(final_info: dict[str, Any], i: int) -> dict[str, Any]:
    """Env i's ended episode from a step's `info["final_info"]`: {name: Python number}, masks left out."""
    return {k: np.asarray(v)[i].item() for k, v in final_info.items() if not k.startswith("_")}


def one_env(info: dict[str, Any], i: int) -> dict[str, Any]:
    """Env i's part of a vector env's info: the entries its masks mark, numbers instead of arrays."""
    out = {}
    for key, value in info.items():
        if key.startswith("_") or not info[f"_{key}"][i]:
            continue
        if isinstance(value, dict):
            out[key] = one_env(value, i)
        else:
            item = value[i]
            out[key] = item.item() if isinstance(item, np.generic) else item
    return out
