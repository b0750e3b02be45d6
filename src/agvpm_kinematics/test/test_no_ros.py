"""The library imports and runs in a plain interpreter where rclpy, *_msgs and PyYAML cannot
be imported (they exist in the venv, so they are blocked on purpose)."""

import ast
import subprocess
import sys
from pathlib import Path

PKG = Path(__file__).resolve().parents[1]
MODULES = ['mechanism', 'rotation', 'ik', 'fk', 'maneuvers', 'workspace']

SCRIPT = r'''
import importlib.abc, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        top = name.split('.')[0]
        if top in ('rclpy', 'yaml', 'rosidl_runtime_py', 'launch') or top.endswith('_msgs'):
            raise ImportError('blocked: ' + name)
        return None
sys.meta_path.insert(0, Block())
sys.path.insert(0, sys.argv[1])
import numpy as np
import agvpm_kinematics as k
for m in sys.argv[2:]:
    __import__('agvpm_kinematics.' + m)
mech = k.Mechanism.default('ball_top')
tr = k.paper_maneuver_2(mech, rate_hz=10.0)
ik = k.platform_ik(mech, tr.q, tr.R, tr.q_dot, tr.omega, tr.q_ddot, tr.omega_dot)
fk = k.forward_kinematics(mech, ik.b, tr.q, tr.R)
assert bool(np.all(fk.converged)) and k.workspace_check(mech, ik).ok.all()
try:
    k.Mechanism.from_yaml(sys.argv[1] + '/config/mechanism.yaml')
except ImportError:
    pass
else:
    raise AssertionError('yaml should be blocked')
bad = sorted(n for n in sys.modules
             if n.split('.')[0] in ('rclpy', 'yaml') or n.split('.')[0].endswith('_msgs'))
assert not bad, bad
print('ok')
'''


def test_library_imports_without_ros_or_yaml():
    out = subprocess.run([sys.executable, '-I', '-c', SCRIPT, str(PKG), *MODULES],
                         capture_output=True, text=True, timeout=120, check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == 'ok'


def test_library_sources_import_only_numpy_and_stdlib():
    allowed = {'numpy', 'yaml'} | set(sys.stdlib_module_names)
    for name in ['__init__'] + MODULES:
        tree = ast.parse((PKG / 'agvpm_kinematics' / f'{name}.py').read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                tops = [a.name.split('.')[0] for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                tops = [(node.module or '').split('.')[0]]
            else:
                continue
            assert set(tops) <= allowed, f'{name}.py imports {tops}'
            if 'yaml' in tops:        # only lazily, inside the loader
                assert node.col_offset > 0, f'{name}.py imports yaml at module level'
