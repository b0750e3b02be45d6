"""The compiled batch path of platform_ik (numba) against the numpy path, bit for bit, and
when it is (not) taken."""

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agvpm_kinematics import Mechanism, compiled, ik, platform_ik, rotvec_to_matrix

compiled.use_cache_dir()   # before numba is imported (see compiled.cache_dir)
pytest.importorskip('numba')

FIELDS = ['p_abs', 'top', 'b', 'r', 'x_leg', 'y_leg', 'z_leg', 'gamma', 'elevation',
          'reachable', 'b_dot', 'gamma_dot', 'b_ddot', 'gamma_ddot', 'b_dddot', 'gamma_dddot']
PKG = Path(__file__).resolve().parents[1]


def with_heights(mech: Mechanism) -> Mechanism:
    """The same mechanism with the upper joints off the platform plane (p_z != 0)."""
    attach = np.array(mech.attach_platform)
    attach[:, 2] = [0.01, -0.005, 0.02]
    return dataclasses.replace(mech, attach_platform=attach)


def poses(rng: np.random.Generator, n: int):
    """Poses around the workspace with some unreachable, some singular-ish, some garbage."""
    q = np.c_[rng.uniform(-0.5, 0.5, (n, 2)), rng.uniform(-0.02, 0.3, n)]
    R = rotvec_to_matrix(rng.uniform(-0.8, 0.8, (n, 3)))
    rates = list(rng.normal(scale=[1.0, 2.0, 5.0, 10.0, 30.0, 50.0], size=(n, 3, 6)).T
                 .transpose(0, 2, 1))
    q[:5] = np.nan                                        # garbage in: NaN out, same places
    R[5:8] = np.inf
    rates[0][8:11] = np.nan
    return q, R, rates


def both(monkeypatch, fn):
    """fn() on the compiled path (also at the levels that normally run on numpy) and on
    the numpy path."""
    monkeypatch.setattr(compiled, 'MIN_BATCH', 2)
    monkeypatch.setattr(ik, '_COMPILED_LEVELS', (0, 1, 2, 3))
    monkeypatch.delenv('AGVPM_JIT', raising=False)
    assert compiled.use(2)
    fast = fn()
    monkeypatch.setenv('AGVPM_JIT', '0')
    assert not compiled.use(10 ** 9)
    return fast, fn()


@pytest.mark.parametrize('heights', [False, True])
@pytest.mark.parametrize('levels', [0, 1, 2, 3])
def test_compiled_ik_equals_numpy_bit_for_bit(mech, monkeypatch, heights, levels):
    mech = with_heights(mech) if heights else mech
    rng = np.random.default_rng(7 + levels)
    n = 5003
    q, R, rates = poses(rng, n)
    args = [q, R, *rates[:2 * levels]]
    fast, ref = both(monkeypatch, lambda: platform_ik(mech, *args))
    assert 0 < np.count_nonzero(~ref.reachable) < 3 * n   # both kinds present
    for name in FIELDS:
        a, b = getattr(fast, name), getattr(ref, name)
        if b is None:
            assert a is None, name
            continue
        assert a.shape == b.shape, name
        np.testing.assert_array_equal(a, b, err_msg=name)


def test_compiled_ik_broadcasts_like_numpy(mech, monkeypatch):
    rng = np.random.default_rng(3)
    q, R, rates = poses(rng, 60)
    fast, ref = both(monkeypatch, lambda: platform_ik(
        mech, q.reshape(3, 20, 3), R[7], rates[0][:20], rates[1][0]))  # R and omega shared
    for name in FIELDS[:12]:
        np.testing.assert_array_equal(getattr(fast, name), getattr(ref, name), err_msg=name)
    assert fast.b_dot.shape == (3, 20, 3, 3)


def test_which_batches_are_compiled(mech, monkeypatch):
    calls = []
    real = ik._compiled_loop
    monkeypatch.setattr(ik, '_compiled_loop', lambda *a: calls.append(1) or real(*a))
    monkeypatch.delenv('AGVPM_JIT', raising=False)
    n = compiled.MIN_BATCH
    q = np.tile([0.0, 0.0, 0.15], (n, 1))
    jerk = [np.zeros(3)] * 6
    platform_ik(mech, q[:-1], np.eye(3), *jerk)
    assert not calls
    platform_ik(mech, q, np.eye(3), *jerk[:4])     # acceleration level: numpy
    assert not calls
    platform_ik(mech, q, np.eye(3), *jerk)
    assert calls == [1]
    monkeypatch.setenv('AGVPM_JIT', '0')
    platform_ik(mech, q, np.eye(3), *jerk)
    assert calls == [1]


SCRIPT = r'''
import importlib.abc, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if {block} and name.split('.')[0] in ('numba', 'llvmlite'):
            raise ImportError('blocked: ' + name)
        return None
sys.meta_path.insert(0, Block())
import numpy as np
from agvpm_kinematics import Mechanism, compiled, platform_ik
mech = Mechanism.default('ball_bottom')
q = np.tile([0.0, 0.0, 0.15], ({n}, 1))
z = np.zeros(3)
ik = platform_ik(mech, q, np.eye(3), z, z, z, z, z, z)
assert ik.reachable.all() and np.isfinite(ik.b_dddot).all()
loaded = 'numba' in sys.modules   # before available(), which imports it
print(compiled.available(), loaded)
'''


@pytest.mark.parametrize(('block', 'n', 'expected'), [
    (False, 100, 'True False'),      # small batches never import numba (drivers, observer)
    (True, 5000, 'False False'),     # no numba: the numpy path, no error
    (False, 5000, 'True True'),
])
def test_numba_is_imported_only_for_large_batches(block, n, expected):
    out = subprocess.run([sys.executable, '-c', SCRIPT.format(block=block, n=n)],
                         capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == expected, out.stderr


def test_cache_dir_follows_every_source_file(tmp_path, monkeypatch):
    """Numba's own cache checks only the file of the compiled function; the directory it is
    pointed at changes with any source file of the compiled packages."""
    for name in ('agvpm_pkg_a', 'agvpm_pkg_b'):
        (tmp_path / name).mkdir()
        (tmp_path / name / '__init__.py').write_text('x = 1\n')
    (tmp_path / 'agvpm_pkg_b' / 'core.py').write_text('def f():\n    return 1\n')
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(compiled, 'PACKAGES', ('agvpm_pkg_a', 'agvpm_pkg_b'))
    first = compiled.cache_dir()
    assert first is not None and first.name.startswith('numba-')
    assert compiled.cache_dir() == first
    (tmp_path / 'agvpm_pkg_b' / 'core.py').write_text('def f():\n    return 2\n')
    second = compiled.cache_dir()
    assert second != first
    monkeypatch.setattr(compiled, 'PACKAGES', ('agvpm_pkg_a', 'agvpm_no_such_package'))
    assert compiled.cache_dir() is None
