"""What a figure was made with, for a run's config.json and every benchmark JSON: the code's commit, the
Taichi backend and the machine it ran on, the torch device, and the versions of the libraries whose
behaviour the numbers depend on."""

from __future__ import annotations

import os
import platform
import subprocess
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("taichi", "torch", "stable-baselines3", "gymnasium", "numpy", "pin")


def git_commit() -> str | None:
    """The checkout's commit (with "+dirty" if tracked files changed); outside a git checkout (a copy of
    the tree, an installed package) the DEXPOUR_COMMIT environment variable, else None."""
    if not (ROOT / ".git").exists():
        return os.environ.get("DEXPOUR_COMMIT") or None
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, timeout=10,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return head + ("+dirty" if dirty else "")


def device_name(backend: str | None) -> str:
    """The processor the backend computes on: the CPU's model name, or the CUDA device's."""
    if backend == "taichi-cuda":
        try:
            out = subprocess.run(["nvidia-smi", "--query-gpu=name", "--format=csv,noheader"], capture_output=True,
                                 text=True, timeout=10, check=True).stdout.strip()
            return out.splitlines()[0] if out else "CUDA device (unnamed)"
        except (OSError, subprocess.SubprocessError):
            return "CUDA device (nvidia-smi unavailable)"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def provenance(backend: str | None, device: str | None = None) -> dict:
    """The commit, backend, its device's name, the torch device (if torch ran) and the library versions."""
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {"commit": git_commit(), "backend": backend, "device_name": device_name(backend), "torch_device": device,
            "versions": versions}
