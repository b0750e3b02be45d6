"""The allocator option shared by the library benchmarks (see agvpm_kinematics.memory)."""

from __future__ import annotations

import argparse

from agvpm_kinematics import keep_freed_memory


def add_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--fresh-memory', action='store_true',
                        help='leave glibc\'s allocator as it is (every batch call then gets '
                             'fresh pages from the kernel); default: keep_freed_memory()')


def apply(args: argparse.Namespace) -> None:
    """Apply the choice and print it."""
    if args.fresh_memory:
        print('allocator: as it is (fresh pages for every large result)')
    else:
        print('allocator: agvpm_kinematics.keep_freed_memory() '
              f'{"applied" if keep_freed_memory() else "not available"} (freed result blocks '
              'reused; --fresh-memory for the other figure)')
