"""Where torch runs (`--device {auto,cpu,cuda}` on every training script): the PPO update, the rollout's
forward pass, behaviour cloning and evaluation. Policy files are written from CPU tensors and load on
any device."""

from __future__ import annotations

DEVICES = ("auto", "cpu", "cuda")


def resolve_device(name: str) -> str:
    """"cpu" or "cuda" for `name`; auto: CUDA when torch sees a device. Asking for CUDA that torch cannot
    use is a ValueError naming what torch has."""
    import torch

    if name not in DEVICES:
        raise ValueError(f"unknown device {name!r}; choose one of {', '.join(DEVICES)}")
    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        build = f"built for CUDA {torch.version.cuda}" if torch.version.cuda else "a CPU-only build"
        raise ValueError(f"--device cuda, but torch {torch.__version__} ({build}) sees no CUDA device")
    return name


def device_or_usage_error(parser, name: str) -> str:
    """`resolve_device(name)`, or the parser's usage error (exit 2) naming what torch lacks."""
    try:
        return resolve_device(name)
    except ValueError as e:
        parser.error(str(e))
