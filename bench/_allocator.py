"""Options shared by the library benchmarks: the allocator (see agvpm_kinematics.memory) and
the compiled batch path (see agvpm_kinematics.compiled)."""

from __future__ import annotations

import argparse

import os

from agvpm_kinematics import compiled, keep_freed_memory


def add_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--fresh-memory', action='store_true',
                        help='leave glibc\'s allocator as it is (every batch call then gets '
                             'fresh pages from the kernel); default: keep_freed_memory()')
    parser.add_argument('--numpy', action='store_true',
                        help='batches on the numpy path (AGVPM_JIT=0); default: compiled '
                             f'(numba) from {compiled.MIN_BATCH} samples on, where available')


def apply(args: argparse.Namespace) -> None:
    """Apply the choices and print them."""
    if args.numpy:
        os.environ['AGVPM_JIT'] = '0'
    print('batch path: ' + (f'compiled (numba) from {compiled.MIN_BATCH} samples on; --numpy '
                            'for the other figure' if compiled.available() else
                            'numpy (AGVPM_JIT=0 or numba not importable)'))
    if args.fresh_memory:
        print('allocator: as it is (fresh pages for every large result)')
    else:
        print('allocator: agvpm_kinematics.keep_freed_memory() '
              f'{"applied" if keep_freed_memory() else "not available"} (freed result blocks '
              'reused; --fresh-memory for the other figure)')
