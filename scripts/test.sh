#!/usr/bin/env bash
# Set up (scripts/install.sh, idempotent) and run every check: ruff, mypy, then the test suite.
# Extra arguments go to pytest, e.g. `bash scripts/test.sh -m "not slow"`. The tests run on every
# core (pytest-xdist; LIOM_TEST_WORKERS overrides the count, 0 runs them in this process).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bash "$root/scripts/install.sh"
venv=${LIOM_VENV:-$root/.venv}
cd "$root"
echo "test: ruff"
"$venv/bin/ruff" check .
"$venv/bin/ruff" format --check .
echo "test: mypy"
"$venv/bin/mypy"
echo "test: pytest"
# By file: tests of one file share state in order (the documented commands use earlier ones' runs).
# (xdist 3.8's loadgroup does not group under pytest 9: it renames a node id pytest 9 ignores.)
# Files in collection order, which tests/conftest.py sets to the longest first (tests/suite_order.py).
exec "$venv/bin/python" -m pytest -n "${LIOM_TEST_WORKERS:-auto}" --dist loadfile --no-loadscope-reorder "$@"
