#!/usr/bin/env bash
# Run the test suite; pytest's exit code 5 (no tests collected) is reported, not hidden.
set -uo pipefail
cd "$(dirname "$0")/.."
# A fresh cache per run: tests must not depend on references or tables a previous run left.
if [ -n "${PM_TEST_CACHE:-}" ]; then
  export PM_CACHE="$PM_TEST_CACHE"
else
  PM_CACHE="$(mktemp -d -t pm-test-cache.XXXXXX)"
  export PM_CACHE
  trap 'rm -rf "$PM_CACHE"' EXIT
fi
.venv/bin/python -m pytest "$@"
rc=$?
if [ "$rc" -eq 5 ]; then
  echo "run_tests: pytest collected no tests" >&2
  exit 1
fi
exit "$rc"
