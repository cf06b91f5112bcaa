"""Choosing the Taichi backend once, at an entry point (`--backend taichi-cpu | taichi-cuda`)."""

from __future__ import annotations

import contextlib
import os
import sys

#: Backend names accepted on every command line of this project.
BACKENDS: tuple[str, ...] = ("taichi-cpu", "taichi-cuda")

_current: str | None = None
_options: dict = {}  # the options of the running init, for restart()


def check_backend(name: str) -> str:
    """Return `name` if it is a known backend, else raise ValueError listing the valid names."""
    if name not in BACKENDS:
        raise ValueError(f"unknown backend {name!r}; choose one of {', '.join(BACKENDS)}")
    return name


def init_backend(name: str, *, debug: bool = False, random_seed: int = 0, quiet: bool = True,
                 kernel_profiler: bool = False) -> str:
    """Initialise Taichi for `name` ('taichi-cpu' or 'taichi-cuda'); idempotent for the same name.

    Raises ValueError for an unknown name, RuntimeError if CUDA is asked for but unavailable (Taichi
    would otherwise fall back to the CPU silently) or if a different backend is already running.
    Taichi's banner goes to stderr when `quiet`, so stdout stays machine-readable.
    """
    global _current
    check_backend(name)
    if _current is not None:
        if _current != name:
            raise RuntimeError(f"Taichi already initialised with {_current!r}; cannot switch to {name!r}")
        return name
    if sys.stdout is sys.__stdout__ and "taichi" not in sys.modules:
        # Taichi routes kernel prints through a Python buffer, emptied after every launch (a print call
        # each, ~10 us), when stdout is not the console at its import, as under the redirect below; in a
        # console it needs none. A notebook's stdout is not the console and keeps the buffer.
        os.environ.setdefault("TI_ENABLE_PYBUF", "0")
    redirect = contextlib.redirect_stdout(sys.stderr) if quiet else contextlib.nullcontext()
    with redirect:
        import taichi as ti

        from dexpour_ti import taichi_frontend

        taichi_frontend.install()  # kernels compile about a third faster (see the module)

        arch = ti.cpu if name == "taichi-cpu" else ti.cuda
        opts = dict(arch=arch, debug=debug, random_seed=random_seed, log_level=ti.WARN if quiet else ti.INFO,
                    kernel_profiler=kernel_profiler, **cpu_options(arch == ti.cpu))
        ti.init(**opts)
        actual = ti.lang.impl.current_cfg().arch
    if actual != arch:
        raise RuntimeError(f"backend {name!r} requested but Taichi started on {actual}; is a CUDA GPU available?")
    _current = name
    _options.clear()
    _options.update(opts)
    return name


def restart() -> None:
    """Release every field and compiled kernel and start Taichi again with the options it had.

    A kernel's offline-cache key holds the ids of the SNodes it touches, and those count up from the
    program's start: a second scene of the same size built in one program compiles again from nothing,
    while one built after a restart gets the ids a fresh process would and loads its kernels from the
    cache (a 2-env task env: about 11 s compiling, 3 s loading). Every object that holds a field (a
    World, an env, a renderer) is dead afterwards. A program that has declared no field yet is left as
    it is (a restart costs about 0.13 s)."""
    if _current is None:
        raise RuntimeError("restart(): no backend was initialised through dexpour_ti.backend.init_backend")
    import taichi as ti

    runtime = ti.lang.impl.get_runtime()
    if not runtime.global_vars and runtime.prog.get_snode_tree_size() == 0:
        return

    with contextlib.redirect_stdout(sys.stderr):
        ti.reset()  # (writes the kernels compiled so far to the offline cache)
        ti.init(**_options)


def cpu_options(cpu: bool) -> dict:
    """ti.init options for the CPU: a loop over a few hundred envs uses every core, a stage's numbers
    do not depend on its loops' layout, and a large kernel compiles in seconds.

    Taichi's CPU backend by default cuts each parallel range-for into one block per thread of at least
    512 iterations (its `make_cpu_multithreading_loop` pass), so every loop over <= 512 envs (the
    kinematics, the dynamics, the mug's pass, ...) runs on one core. Without the pass the thread pool
    hands out blocks of 32 iterations to whichever thread is free (`bench/thread_pool.py`, its `envs` loop).
    Taichi's offline-cache key does not include the option, so these kernels get a cache of their own:
    a kernel cached with the pass on would otherwise be loaded as it is. TI_OFFLINE_CACHE_FILE_PATH, if
    set, is used as given.

    Without fast math (LLVM's reassociation and contraction), a stage's numbers do not depend on how
    its loops are laid out or fused: the per-env and per-stage layouts (CouplerConfig.loops) agree
    bitwise. It costs no measurable speed (`bench/physics.py --scene robot`).

    Taichi's control-flow-graph optimisation (store forwarding and dead-store elimination over a whole
    offloaded task) grows faster than linearly with a task's size: the per-env substep, one task,
    compiled in about 120 s with it and 36 s without, at the same speed."""
    if not cpu:
        return {}
    import taichi as ti

    opts: dict = {"make_cpu_multithreading_loop": False, "fast_math": False, "cfg_optimization": False}
    if not os.environ.get("TI_OFFLINE_CACHE_FILE_PATH"):
        default = ti.lang.impl.default_cfg().offline_cache_file_path
        opts["offline_cache_file_path"] = os.path.join(default, "dexpour_ti-dynamic-loops")
    return opts


def ensure_backend() -> str:
    """The running backend; if none was chosen yet, the one `DEXPOUR_BACKEND` names (default taichi-cpu),
    for users who build an env first (`gym.make("DexPour-v0")`). A Taichi initialised directly with
    `ti.init` is left as it is."""
    if _current is not None:
        return _current
    import taichi as ti

    if ti.lang.impl.get_runtime().prog is not None:
        from dexpour_ti import taichi_frontend

        taichi_frontend.install()
        return "taichi (initialised outside dexpour_ti)"
    return init_backend(os.environ.get("DEXPOUR_BACKEND", "taichi-cpu"))


def current_backend() -> str | None:
    """The backend initialised in this process, or None."""
    return _current
