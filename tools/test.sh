#!/usr/bin/env bash
# Run every agvpm test: lint and type checks of the library packages, then pytest over the
# package unit tests and the system tests in test/. Exits non-zero on any failure, and also
# when pytest collected no test at all.
set -uo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
set +u
# shellcheck disable=SC1091
source env.sh
set -u
status=0
lib_pkgs=(agvpm_kinematics agvpm_dynamics agvpm_agv)
echo "== ruff"
ruff check . || status=1
echo "== mypy (library packages)"
args=()
for p in "${lib_pkgs[@]}"; do [ -f "src/$p/$p/__init__.py" ] && args+=(-p "$p"); done
if [ ${#args[@]} -gt 0 ]; then
  MYPYPATH=$(printf 'src/%s:' "${lib_pkgs[@]}") mypy --config-file mypy.ini "${args[@]}" || status=1
fi
[ "${1:-}" = "--lint-only" ] && exit $status
echo "== pytest"
python -m pytest "$@"
rc=$?
if [ $rc -eq 5 ]; then echo "pytest collected no tests: failing" >&2; rc=1; fi
[ $rc -ne 0 ] && status=$rc
exit $status
