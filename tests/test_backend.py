"""Backend names are checked; Taichi is initialised once."""

from __future__ import annotations

import pytest

from dexpour_ti import backend


def test_unknown_backend_is_refused_with_the_valid_names():
    with pytest.raises(ValueError, match="unknown backend 'taichi-gpu'; choose one of taichi-cpu, taichi-cuda"):
        backend.init_backend("taichi-gpu")


def test_backend_is_initialised_once():
    from tests.conftest import TEST_BACKEND

    other = "taichi-cuda" if TEST_BACKEND == "taichi-cpu" else "taichi-cpu"
    assert backend.current_backend() == TEST_BACKEND
    assert backend.init_backend(TEST_BACKEND) == TEST_BACKEND  # idempotent
    with pytest.raises(RuntimeError, match="already initialised"):
        backend.init_backend(other)


@pytest.mark.parametrize("name,expect", [("taichi-cpu", "taichi-cpu"), ("taichi-gpu", "unknown backend 'taichi-gpu'")])
def test_an_env_built_first_initialises_the_backend_from_the_environment(name, expect):
    """`ensure_backend` (what DexPourVecEnv calls) starts the backend DEXPOUR_BACKEND names when nothing was
    initialised yet (a fresh process), and refuses a bad name."""
    import os
    import subprocess
    import sys

    code = "from dexpour_ti import backend\ntry:\n    print(backend.ensure_backend())\nexcept ValueError as e:\n    print(e)"
    out = subprocess.run([sys.executable, "-c", code], env={**os.environ, "DEXPOUR_BACKEND": name},
                         capture_output=True, text=True, timeout=120, check=False)
    assert out.stdout.strip().splitlines()[-1].startswith(expect), out.stderr[-500:]  # (after the import banner)
