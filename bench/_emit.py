"""Shared by the benchmarks: print one JSON object and optionally write it to a file."""

from __future__ import annotations

import json
from pathlib import Path


def emit(out: dict, path: Path | None, *, backend: str | None = None, device: str | None = None) -> None:
    """Print `out` as one JSON line (machine-readable), with what it was measured on (`provenance`: commit,
    backend, the device's name, library versions), and write it to `path` if given. `backend` defaults
    to this process's (a bench whose workers run the physics names theirs)."""
    from dexpour_ti.backend import current_backend
    from dexpour_ti.provenance import provenance

    text = json.dumps({**out, "provenance": provenance(backend or current_backend(), device)})
    print(text)
    if path:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text + "\n")
