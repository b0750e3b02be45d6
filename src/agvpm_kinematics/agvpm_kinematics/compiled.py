"""Compiled execution of the batched paths (numba), optional and verified against numpy.

The layout cores of :mod:`agvpm_kinematics.ik` and the leg-force core of
:mod:`agvpm_dynamics.platform` are written once, on scalar components, and run three ways:
on Python floats (one sample), on numpy arrays (a batch, chunk by chunk) and, for large
batches, compiled by `numba <https://numba.pydata.org>`_ in a loop over samples. The
compiled form is the *same code*: :func:`compile_functions` compiles the functions of a
module as they are, with their calls to each other resolved to the compiled versions, so no
second copy of the physics exists to drift from the first. What it gains: a batch runs the
arithmetic once per sample instead of once per numpy call with a temporary array per
operation. Measured on 100,000 samples (``bench/bench_chain.py``): the platform inverse
dynamics in about half the time, the jerk-level platform IK in about three quarters (the
compiled loop is scalar code; for the shorter lower-level IK numpy's vectorised loops are
faster, so those stay on numpy, see ``ik._COMPILED_LEVELS``). Results are identical to the
numpy path bit for bit: the operations are IEEE and in the same order (numba contracts
nothing into fused multiply-adds without ``fastmath``, which is not used: it would also
break the NaN marking of unreachable legs), and the angles (``asin``/``atan2``) are taken by
numpy afterwards.

Why numba and not a C extension: it compiles the existing Python components unchanged
(one source of truth, readable next to the paper), it is a well-kept, widely used package
with wheels for this interpreter, and the numpy path stays the reference the tests compare
it with.

When: batches of at least :data:`MIN_BATCH` samples (platform IK: at the jerk level), when
numba can be imported and the environment variable ``AGVPM_JIT`` is not ``0``. Numba is
imported only then, so a node that runs one sample at a time never loads it, unless it asks
for the compiled one-sample chain (``agvpm_dynamics.chain.ChainStepper(compiled=True)``: the
same cores, plus the AGV steer and drive cores, in three compiled calls per sample, with the
angles again taken by numpy in between). The first
call in a fresh checkout compiles (a few seconds per function); the machine code is cached
(:func:`cache_dir`: one directory per state of the sources, since numba itself would miss a
change in a file it inlined) and loaded in later processes. ``AGVPM_JIT=0`` forces
the numpy path everywhere (for comparison, or where compiling is not wanted).
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import shutil
import sys
import types
from collections.abc import Iterable
from pathlib import Path
from typing import Any

__all__ = ['MIN_BATCH', 'OPTIONS', 'PACKAGES', 'available', 'cache_dir', 'compile_functions',
           'use_cache_dir',
           'use']

#: Smallest batch run compiled; smaller ones take the numpy path (no import, no compile).
MIN_BATCH = 2048

#: numba options of every compiled function: cached machine code, numpy's float error
#: model (1 / 0 -> inf, sqrt(-1) -> NaN, as the numpy path does), no fastmath.
OPTIONS: dict[str, Any] = {'cache': True, 'error_model': 'numpy', 'nogil': True}

_available: bool | None = None


#: the packages whose code is compiled (the key of the machine-code cache hashes them)
PACKAGES = ('agvpm_kinematics', 'agvpm_dynamics', 'agvpm_agv')


def cache_dir() -> Path | None:
    """Where numba's cache goes: ``__pycache__/numba-<hash>`` of this package, the hash
    over every source file of :data:`PACKAGES`; None if a package cannot be found.

    Numba checks only the file of the function it compiles: a compiled loop that inlines a
    core from another file (all of them do) would load stale machine code after that other
    file changed. A directory per state of the sources cannot.
    """
    digest = hashlib.sha256()
    for name in PACKAGES:
        spec = importlib.util.find_spec(name)   # top-level: found, not imported
        if spec is None or not spec.submodule_search_locations:
            return None
        for path in sorted(Path(next(iter(spec.submodule_search_locations))).glob('*.py')):
            digest.update(path.name.encode())
            digest.update(path.read_bytes())
    return Path(__file__).resolve().parent / '__pycache__' / f'numba-{digest.hexdigest()[:16]}'


def use_cache_dir() -> None:
    """Point numba at :func:`cache_dir` (before numba is imported; a ``NUMBA_CACHE_DIR``
    given by the user wins) and remove the caches of earlier sources."""
    if 'numba' in sys.modules or 'NUMBA_CACHE_DIR' in os.environ:
        return
    path = cache_dir()
    if path is None:
        return
    os.environ['NUMBA_CACHE_DIR'] = str(path)
    for old in path.parent.glob('numba-*'):
        if old != path:
            shutil.rmtree(old, ignore_errors=True)


def available() -> bool:
    """Whether the compiled paths may be used: numba importable and ``AGVPM_JIT`` != 0."""
    global _available
    if os.environ.get('AGVPM_JIT', '1').strip() == '0':
        return False
    if _available is None:
        use_cache_dir()
        try:
            import numba  # noqa: F401
        except ImportError:
            _available = False
        else:
            _available = True
    return _available


def use(n_samples: int) -> bool:
    """Whether a batch of ``n_samples`` takes the compiled path."""
    return n_samples >= MIN_BATCH and available()


def compile_functions(module: types.ModuleType, names: Iterable[str], **options: Any
                      ) -> dict[str, Any]:
    """Compile the named functions of ``module`` as they are (numba ``njit``).

    Each is compiled from its own code object with a copy of the module's globals in which
    the other named functions are replaced by their compiled versions, so that compiled code
    calls compiled code; the module itself is not changed. Returns name -> dispatcher.
    """
    from numba import njit

    namespace = dict(vars(module))
    out: dict[str, Any] = {}
    for name in names:
        fn = getattr(module, name)
        clone = types.FunctionType(fn.__code__, namespace, fn.__name__, fn.__defaults__,
                                   fn.__closure__)
        clone.__qualname__ = fn.__qualname__
        clone.__module__ = fn.__module__
        namespace[name] = out[name] = njit(**{**OPTIONS, **options})(clone)
    return out
