"""One command-line convention for every script (train/, viz/, bench/): the shared flags have the same
names, defaults (shown in --help) and checks everywhere, and a bad value is a usage error (exit 2)
raised while parsing, before anything is computed or written.

    p = cli.parser(__doc__, liquid="fluid", seed=0, json=True)
    p.add_argument("--num-envs", type=cli.positive_int, default=8)
    args = cli.parse(p, argv)
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from dexpour_ti.backend import BACKENDS

LIQUIDS = ("proxy", "fluid")
BACKEND_ENV = "DEXPOUR_BACKEND"


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Defaults in --help, the module docstring's layout kept."""


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose every option shows its default in --help (also those without a help text)."""

    def add_argument(self, *args, **kwargs):
        if kwargs.get("help") is None and kwargs.get("action") not in ("help", "version"):
            kwargs["help"] = "(default: %(default)s)"
        return super().add_argument(*args, **kwargs)


def parser(doc: str | None, *, backend: bool = True, liquid: str | None = None, seed: int | None = None,
           json: bool = False) -> argparse.ArgumentParser:
    """A parser whose description is the docstring's first paragraph and epilog the rest, with the shared
    flags asked for: --backend (default from DEXPOUR_BACKEND), --liquid (default `liquid`), --seed
    (default `seed`), --json."""
    head, _, rest = (doc or "").strip().partition("\n\n")
    p = Parser(description=head or None, epilog=rest or None, formatter_class=HelpFormatter)
    if backend:
        p.add_argument("--backend", choices=BACKENDS, default=os.environ.get(BACKEND_ENV, "taichi-cpu"),
                       help=f"Taichi backend (the default comes from {BACKEND_ENV} when it is set)")
    if liquid is not None:
        p.add_argument("--liquid", choices=LIQUIDS, default=liquid,
                       help="proxy spheres (the paper's APA) or PBF fluid, in the same solver")
    if seed is not None:
        p.add_argument("--seed", type=int, default=seed, help="random seed")
    if json:
        p.add_argument("--json", type=Path, default=None, help="also write the machine-readable result here")
    return p


def parse(p: argparse.ArgumentParser, argv: list[str] | None = None) -> argparse.Namespace:
    """Parse `argv` (default sys.argv); a DEXPOUR_BACKEND default that names no backend is a usage error too."""
    args = p.parse_args(argv)
    if getattr(args, "backend", BACKENDS[0]) not in BACKENDS:
        p.error(f"{BACKEND_ENV}={args.backend!r} names no backend; choose one of {', '.join(BACKENDS)}")
    return args


def _int_at_least(text: str, low: int) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if v < low:
        raise argparse.ArgumentTypeError(f"must be >= {low}, got {v}")
    return v


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    return _int_at_least(text, 1)


def nonnegative_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    return _int_at_least(text, 0)


def _float_above(text: str, low: float, inclusive: bool) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (v >= low if inclusive else v > low) or v == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number {'>=' if inclusive else '>'} {low:g}, got {text}")
    return v


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    return _float_above(text, 0.0, inclusive=False)


def nonnegative_float(text: str) -> float:
    """argparse type: a finite number >= 0."""
    return _float_above(text, 0.0, inclusive=True)


def fill_fraction(text: str) -> float:
    """argparse type: a fill level of the mug, in (0, 0.9]."""
    v = positive_float(text)
    if v > 0.9:
        raise argparse.ArgumentTypeError(f"a fill level is a fraction of the mug's capacity in (0, 0.9], got {v}")
    return v


def fill_range(text: str) -> tuple[float, float]:
    """argparse type: "LOW,HIGH", two fill levels in (0, 0.9] with LOW <= HIGH."""
    parts = text.split(",")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"a fill range is LOW,HIGH (e.g. 0.3,0.7), got {text!r}")
    low, high = (fill_fraction(x) for x in parts)
    if low > high:
        raise argparse.ArgumentTypeError(f"a fill range's LOW must not exceed its HIGH, got {text!r}")
    return (low, high)
