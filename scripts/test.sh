#!/usr/bin/env bash
# Set up the environment, then run the whole test suite. Extra arguments go to pytest.
#   bash scripts/test.sh            bash scripts/test.sh -k cli -x
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PY="$(bash "$ROOT/scripts/setup_env.sh")"
cd "$ROOT"

# The tests run under a new, empty HOME (the set-up above keeps the real one: pip's configuration lives
# there), without the variables that point the library or the Hugging Face hub elsewhere, so that nothing
# this machine remembers (a licence notice already shown, a download, an export) can pass a failing test.
# tests/_support/hermetic.py gives each test its own state inside it and fails the run if a test writes
# into the folders of the HOME it started with. Two pytest-xdist workers share the two cores, each test
# file in one worker (its module fixtures are built once): much of the suite is single-threaded Python
# (graph export, tracing, subprocesses). `-n 0` as an argument runs everything in this process.
TEST_HOME="$(mktemp -d "${TMPDIR:-/tmp}/monsterpp-test-home.XXXXXX")"
trap 'rm -rf "$TEST_HOME"' EXIT

set +e
env -u XDG_CACHE_HOME -u XDG_CONFIG_HOME -u XDG_DATA_HOME -u XDG_STATE_HOME -u HF_HOME -u HF_HUB_CACHE \
    -u MONSTERPP_CACHE -u TORCH_HOME -u MPLCONFIGDIR HOME="$TEST_HOME" \
    "$PY" -m pytest -q -n 2 --dist loadfile tests "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
    # pytest's "no tests collected" would otherwise pass as a green run that tested nothing.
    echo "test.sh: pytest collected no tests; treating that as a failure" >&2
    exit 1
fi
exit "$rc"
