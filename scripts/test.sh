#!/usr/bin/env bash
# Set up the environment, then run the whole test suite. Extra arguments go to pytest.
#   bash scripts/test.sh            bash scripts/test.sh -k cli -x
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PY="$(bash "$ROOT/scripts/setup_env.sh")"
cd "$ROOT"

set +e
"$PY" -m pytest -q tests "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
    # pytest's "no tests collected" would otherwise pass as a green run that tested nothing.
    echo "test.sh: pytest collected no tests; treating that as a failure" >&2
    exit 1
fi
exit "$rc"
