"""Faster kernel compilation: memoised source positions in Taichi's Python frontend.

Taichi (1.7) turns a kernel's Python AST into its IR in Python, and for every node it visits it formats
the node's source position (file, line, the line itself with a ``^^^`` marker, wrapped by textwrap) for
error messages, and reads the function's source again for every `ti.func` call it inlines. A statically
unrolled loop visits the same nodes many times: the robot scene's kernels format about 117,000
positions, fewer than 10,000 of them distinct, and this formatting is about a third of the time the
scene takes to build. `install()` memoises both on what determines them; the strings and the compiled
kernels stay exactly what they were. `DEXPOUR_TAICHI_FRONTEND_CACHE=0` leaves Taichi as it is.

Only the Taichi versions in `SUPPORTED` are patched: the patch touches private functions, and another
version is left alone rather than risk a wrong error message.
"""

from __future__ import annotations

import functools
import os
from typing import Any

SUPPORTED: tuple[tuple[int, int], ...] = ((1, 7),)
"""Taichi (major, minor) versions whose frontend `install` patches."""

_state: dict[str, Any] = {"installed": False}


def _pos_key(ctx, node) -> tuple:
    """What `ASTTransformerContext.get_pos_info(node)` depends on: the function (its file, source and
    position in the file) and the node's span and type (a multi-line For/While/If/def is shown up to
    its body's first line)."""
    body = getattr(node, "body", None)
    first_body_line = body[0].lineno if isinstance(body, list) and body else None
    return (ctx.func.func, ctx.file, ctx.lineno_offset, ctx.indent, type(node).__name__, node.lineno,
            node.end_lineno, node.col_offset, node.end_col_offset, first_body_line)


def install() -> bool:
    """Memoise Taichi's source-position formatting and source reading; True if the frontend is patched
    (now or before), False if this Taichi version or `DEXPOUR_TAICHI_FRONTEND_CACHE=0` leaves it alone."""
    if _state["installed"]:
        return True
    if os.environ.get("DEXPOUR_TAICHI_FRONTEND_CACHE", "1") == "0":
        return False
    import taichi as ti
    from taichi.lang import kernel_impl
    from taichi.lang.ast import ast_transformer_utils as atu

    if tuple(ti.__version__[:2]) not in SUPPORTED:
        return False
    context = atu.ASTTransformerContext
    original_pos_info = context.get_pos_info
    original_lines, original_file = kernel_impl.getsourcelines, kernel_impl.getsourcefile
    positions: dict[tuple, str] = {}

    @functools.cache
    def sources(obj) -> tuple[tuple[str, ...], int]:
        lines, start = original_lines(obj)
        return tuple(lines), start

    def get_pos_info(self, node) -> str:
        key = _pos_key(self, node)
        info = positions.get(key)
        if info is None:
            info = positions[key] = original_pos_info(self, node)
        return info

    def getsourcelines(obj):
        lines, start = sources(obj)
        return list(lines), start  # a fresh list each time, as inspect gives

    context.get_pos_info = get_pos_info
    kernel_impl.getsourcelines, kernel_impl.getsourcefile = getsourcelines, functools.cache(original_file)
    _state.update(installed=True, original=(original_pos_info, original_lines, original_file),
                  positions=positions)
    return True


def installed() -> bool:
    """Whether Taichi's frontend is patched in this process."""
    return bool(_state["installed"])


def uninstall() -> None:
    """Give Taichi its own functions back (for comparisons)."""
    if not _state["installed"]:
        return
    from taichi.lang import kernel_impl
    from taichi.lang.ast import ast_transformer_utils as atu

    pos_info, lines, file = _state["original"]
    atu.ASTTransformerContext.get_pos_info = pos_info
    kernel_impl.getsourcelines, kernel_impl.getsourcefile = lines, file
    _state.update(installed=False)
