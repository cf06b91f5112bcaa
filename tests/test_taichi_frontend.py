"""The memoised Taichi frontend (dexpour_ti.taichi_frontend) gives every node the source position Taichi's
own formatting gives, reuses it across a statically unrolled loop, and leaves compile errors reading as
they did (same message, pointing at the same line)."""

import numpy as np
import pytest
import taichi as ti

from dexpour_ti import taichi_frontend


def _kernels():
    """A fresh kernel (a new compile) with an unrolled loop over an inlined function, and one that fails
    to compile inside such a loop."""

    @ti.func
    def weight(i: ti.template(), x):
        return (i + 1) * x * x

    @ti.kernel
    def good(out: ti.types.ndarray(), x: ti.f32):
        for k in range(out.shape[0]):
            acc = 0.0
            for i in ti.static(range(6)):
                acc += weight(i, x + k)
            out[k] = acc

    @ti.func
    def broken(i: ti.template(), x):
        return x.no_such_member + i

    @ti.kernel
    def bad(x: ti.f32) -> ti.f32:
        acc = 0.0
        for i in ti.static(range(3)):
            acc += broken(i, x)
        return acc

    return good, bad


@pytest.fixture
def patched():
    was = taichi_frontend.installed()
    assert taichi_frontend.install(), "this Taichi version is not patched; update SUPPORTED or the patch"
    yield
    if not was:
        taichi_frontend.uninstall()


def test_positions_are_taichis_own_and_reused(patched):
    from taichi.lang.ast import ast_transformer_utils as atu

    memoised = atu.ASTTransformerContext.get_pos_info
    original = taichi_frontend._state["original"][0]
    calls, wrong = [0], []

    def checked(ctx, node):
        calls[0] += 1
        got, want = memoised(ctx, node), original(ctx, node)
        if got != want:
            wrong.append((got, want))
        return got

    positions = taichi_frontend._state["positions"]
    before = len(positions)
    atu.ASTTransformerContext.get_pos_info = checked
    try:
        good, _ = _kernels()
        out = np.zeros(3, np.float32)
        good(out, 2.0)
    finally:
        atu.ASTTransformerContext.get_pos_info = memoised
    assert not wrong, wrong[0]
    x = 2.0 + np.arange(3)
    assert np.allclose(out, sum((i + 1) for i in range(6)) * x * x)  # the kernel computes what it says
    added = len(positions) - before
    assert calls[0] > 2 * added > 0, f"{calls[0]} positions asked for, {added} formatted: nothing reused"


def test_compile_errors_read_as_before(patched):
    def message() -> str:
        _, bad = _kernels()
        with pytest.raises(ti.TaichiCompilationError) as e:
            bad(1.0)
        return str(e.value)

    with_cache = message()
    taichi_frontend.uninstall()
    try:
        without = message()
    finally:
        taichi_frontend.install()
    assert with_cache == without
    assert "no_such_member" in with_cache and __file__ in with_cache and "in broken" in with_cache


def test_switched_off_by_the_environment(monkeypatch):
    was = taichi_frontend.installed()
    taichi_frontend.uninstall()
    try:
        monkeypatch.setenv("DEXPOUR_TAICHI_FRONTEND_CACHE", "0")
        assert taichi_frontend.install() is False and not taichi_frontend.installed()
        monkeypatch.setenv("DEXPOUR_TAICHI_FRONTEND_CACHE", "1")
        assert taichi_frontend.install() is True and taichi_frontend.installed()
    finally:
        if not was:
            taichi_frontend.uninstall()
