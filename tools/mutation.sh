#!/usr/bin/env bash
# Mutation testing of the safety-critical modules with mutmut (config: [tool.mutmut] in pyproject.toml).
#
#   tools/mutation.sh                 # all configured modules; results in mutants/ (git-ignored)
#   tools/mutation.sh 'payload.geometry*'   # only the mutants of one module (mutmut name globs)
#   MUTMUT_CHILDREN=1 tools/mutation.sh     # fewer parallel workers on a busy machine
#
# Not run in CI (it takes tens of CPU minutes). It runs at nice 10 and prints the survivors at the end;
# `python -m mutmut show NAME` shows one mutant's diff. The last result is in docs/testing.md.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python}
CHILDREN=${MUTMUT_CHILDREN:-2}
nice -n 10 "$PY" -m mutmut run --max-children "$CHILDREN" "$@" || true
"$PY" -m mutmut results
