"""Backend names are checked; Taichi is initialised once."""

from __future__ import annotations

import pytest

from dexpour_ti import backend


def test_unknown_backend_is_refused_with_the_valid_names():
    with pytest.raises(ValueError, match="unknown backend 'taichi-gpu'; choose one of taichi-cpu, taichi-cuda"):
        backend.init_backend("taichi-gpu")


def test_backend_is_initialised_once():
    assert backend.current_backend() == "taichi-cpu"
    assert backend.init_backend("taichi-cpu") == "taichi-cpu"  # idempotent
    with pytest.raises(RuntimeError, match="already initialised"):
        backend.init_backend("taichi-cuda")
