"""The prepared GPU check (bench/gpu_check.sh) runs end to end on its CPU path at small sizes: every
step succeeds and leaves its JSON, each with the provenance of the backend it ran on."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # (make test-fast leaves these out)

ROOT = Path(__file__).resolve().parents[1]


def test_gpu_check_cpu_path(tmp_path):
    env = {**os.environ, "BACKEND": "taichi-cpu", "DEVICE": "cpu", "SMALL": "1", "OUT": str(tmp_path),
           "PY": sys.executable, "TESTS": "tests/test_backend.py"}
    proc = subprocess.run(["bash", str(ROOT / "bench" / "gpu_check.sh")], env=env, capture_output=True, text=True,
                          timeout=900, check=False)
    steps = (tmp_path / "steps.txt").read_text().splitlines()
    assert proc.returncode == 0, steps + [proc.stdout[-2000:], proc.stderr[-2000:]]
    assert [s.split()[:2] for s in steps] == [[n, "ok"] for n in ("init", "tests", "bench_r32", "bench_rf", "train_cost")]
    for name in ("init", "bench_r32", "bench_rf", "train_cost"):
        d = json.loads((tmp_path / f"{name}.json").read_text())
        prov = d if name == "init" else d["provenance"]
        assert prov["backend"] == "taichi-cpu" and prov["versions"]["taichi"]
    assert json.loads((tmp_path / "bench_r32.json").read_text())["env_steps_per_s"] > 0
    assert "error" not in json.loads((tmp_path / "train_cost.json").read_text())["results"][0]
