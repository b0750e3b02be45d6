"""The library imports in a plain interpreter with rclpy, *_msgs and PyYAML unavailable."""

import ast
import subprocess
import sys
from pathlib import Path

PKG = Path(__file__).resolve().parents[1]
LIBRARY = ['params', 'kinematics', 'dynamics', 'sim']

BLOCKER = r'''
import importlib.abc, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        top = name.split('.')[0]
        if top in ('rclpy', 'yaml', 'rosidl_runtime_py') or top.endswith('_msgs'):
            raise ImportError('blocked: ' + name)
        return None
sys.meta_path.insert(0, Block())
sys.path.insert(0, sys.argv[1])
import agvpm_agv
for m in sys.argv[2:]:
    __import__('agvpm_agv.' + m)
import numpy as np
p = agvpm_agv.AgvParams()
m = agvpm_agv.agv_ik(p, np.ones((4, 3, 3)), np.zeros((4, 3, 3)), dt=0.1)
agvpm_agv.agv_inverse_dynamics(p, m, np.zeros((4, 3, 3)), np.zeros((4, 3, 3)))
agvpm_agv.SimulatedAgv(p).update(0.01)
bad = sorted(k for k in sys.modules
             if k.split('.')[0] in ('rclpy', 'yaml') or k.split('.')[0].endswith('_msgs'))
assert not bad, bad
print('ok')
'''


def test_library_imports_without_ros_or_yaml():
    out = subprocess.run([sys.executable, '-I', '-c', BLOCKER, str(PKG), *LIBRARY],
                         capture_output=True, text=True, timeout=60, check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == 'ok'


def test_library_sources_import_only_numpy_and_stdlib():
    allowed = {'numpy', 'yaml'} | set(sys.stdlib_module_names)
    for name in ['__init__'] + LIBRARY:
        tree = ast.parse((PKG / 'agvpm_agv' / f'{name}.py').read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                tops = [a.name.split('.')[0] for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                tops = [(node.module or '').split('.')[0]]
            else:
                continue
            assert set(tops) <= allowed, f'{name}.py imports {tops}'
            if 'yaml' in tops:  # only lazily, inside a function
                assert node.col_offset > 0, f'{name}.py imports yaml at module level'
