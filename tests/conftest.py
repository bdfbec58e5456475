"""Shared test settings and helpers.

Compilation is most of the fast suite's time on CPU, so:

- Tests not marked ``slow`` compile with ``jax_disable_most_optimizations`` (XLA's backend
  optimisation level 0: LLVM's expensive passes off, HLO passes and fusion kept), which halves
  the compile time of the small programs they run. It changes no semantics; floats may differ
  in the last bits (no FMA contraction), as they do between machines, and every tolerance in the
  suite is derived for that. Tests marked ``slow`` (end-to-end runs and the recorded results
  they reproduce) compile as users do. ``REPAIR_JAX_TEST_OPTIMIZED=1`` compiles everything as
  users do.
- Eager ``module.init`` / ``module.apply`` compile every primitive on its own (about 100 for a
  PointNet), and each weight shape's random draw (threefry) once more: seconds per model on 2
  cores. Tests that only need a model's initial parameters ask ``init_params`` (one jitted
  init per setting and input shapes, for the session); tests that only need its outputs ask
  ``jit_apply``. Tests that compare jit with no jit keep calling the model eagerly.
- A run that selects no ``slow`` test (``pytest -m "not slow"``, or a file of fast tests) also
  compiles with XLA's CPU loop emitters instead of its newer fusion emitters
  (``--xla_cpu_use_fusion_emitters=false``) and without splitting a program's code generation
  over threads (``--xla_cpu_parallel_codegen_split_count=1``: the two test processes already use
  both cores), set before the backend starts: the compile of a small train step falls from
  2.4 s to 0.9 s (loop emitters) and 0.8 s (and one thread) on the 2-core machine, idle
  (``docs/benchmarks/compile_flags.py``). The same programs, lowered to LLVM another way; floats
  may differ in the last bits, as above. A run with any ``slow`` test (CI's ``pytest``) keeps
  XLA's defaults for every test, since the flags are process-wide.
- XLA's persistent compilation cache is on, in ``.pytest_cache/jax-compilation-cache`` (git
  ignored): a rerun of the suite loads the programs an earlier run compiled instead of
  compiling them again (the same executables, so the same floats). ``REPAIR_JAX_TEST_CACHE=0``
  turns it off, e.g. to time a cold run.
- ``pytest-xdist`` (the ``dev`` extra) runs the suite in ``-n 2`` processes by default
  (``pyproject.toml``), grouped by module (``--dist loadscope``) so module fixtures are built
  once; ``-n 0`` runs it in one process.
"""

import os
import warnings

import jax
import numpy as np
import pytest

_PARAMS: dict = {}
_APPLY: dict = {}
_OPTIMIZE_ALL = os.environ.get("REPAIR_JAX_TEST_OPTIMIZED", "") not in ("", "0")

if os.environ.get("REPAIR_JAX_TEST_CACHE", "1") != "0":
    _ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    jax.config.update(
        "jax_compilation_cache_dir",
        os.path.join(_ROOT, ".pytest_cache", "jax-compilation-cache"),
    )
    # Most of the suite's programs compile in 0.1-2 s: cache them all.
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


_FAST_COMPILE_FLAGS = (
    "--xla_cpu_use_fusion_emitters=false",
    "--xla_cpu_parallel_codegen_split_count=1",
)


def pytest_collection_finish(session):
    """Faster-compiling XLA flags for a run of fast tests only (see the module docstring). XLA reads
    ``XLA_FLAGS`` once, when the backend starts, so this is only done while it has not."""
    from jax._src import xla_bridge

    slow = any(item.get_closest_marker("slow") is not None for item in session.items)
    if _OPTIMIZE_ALL or slow or not session.items:
        return
    if xla_bridge.backends_are_initialized():
        warnings.warn(
            "a test module ran jax at import: the fast suite's compile flags are off", stacklevel=1
        )
        return
    flags = os.environ.get("XLA_FLAGS", "").split()
    os.environ["XLA_FLAGS"] = " ".join(flags + [f for f in _FAST_COMPILE_FLAGS if f not in flags])


@pytest.fixture(autouse=True)
def _compile_effort(request):
    """Backend optimisation off for tests not marked slow (see the module docstring)."""
    fast = not _OPTIMIZE_ALL and request.node.get_closest_marker("slow") is None
    jax.config.update("jax_disable_most_optimizations", fast)
    yield


def _signature(x):
    return None if x is None else (tuple(np.shape(x)), str(np.asarray(x).dtype))


@pytest.fixture(scope="session")
def init_params():
    """``init_params(module, *inputs, seed=0)``: ``module.init(PRNGKey(seed), *inputs)``, jitted
    and cached by (module setting, input shapes and dtypes, seed). Flax modules are frozen
    dataclasses that hash by their settings; the parameters only depend on the key and the
    input shapes, so equal keys give equal parameters."""

    def init(module, *inputs, seed=0):
        key = (module, seed, tuple(_signature(x) for x in inputs))
        if key not in _PARAMS:
            present = [x for x in inputs if x is not None]
            where = [x is not None for x in inputs]

            def call(rng, *xs):
                it = iter(xs)
                return module.init(rng, *(next(it) if w else None for w in where))

            _PARAMS[key] = jax.jit(call)(jax.random.PRNGKey(seed), *present)
        return _PARAMS[key]

    return init


@pytest.fixture(scope="session")
def jit_apply():
    """``jit_apply(module)``: ``jax.jit(module.apply)``, one per module setting for the session,
    so tests applying equal modules to equal shapes share one compilation."""

    def get(module):
        if module not in _APPLY:
            _APPLY[module] = jax.jit(module.apply)
        return _APPLY[module]

    return get
