"""Shared by the benchmarks: print one JSON object and optionally write it to a file."""

from __future__ import annotations

import json
from pathlib import Path


def emit(out: dict, path: Path | None) -> None:
    """Print `out` as one JSON line (machine-readable) and write it to `path` if given."""
    text = json.dumps(out)
    print(text)
    if path:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text + "\n")
