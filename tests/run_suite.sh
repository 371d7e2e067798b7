#!/bin/bash
# The whole test suite, serially and on 2 MPI ranks (inside the image, or on a
# Debian sid machine with the stack installed). Exit status: non-zero if any
# of the two runs failed.
#
#   bash tests/run_suite.sh            # both runs
#   SUITE_TIMEOUT=1200 bash tests/run_suite.sh
set -u
cd "$(dirname "$0")/.."
limit=${SUITE_TIMEOUT:-2400}
status=0
# The FE stack is required here: a test that would be skipped for want of it fails
# instead, and so does a test_fe_* module that collects nothing (tests/conftest.py).
export H3D_REQUIRE_FEM=1

echo "== serial: pytest tests"
start=$(date +%s)
timeout "$limit" python -m pytest -q -p no:cacheprovider -m "not study" tests || status=1
echo "== serial run took $(( $(date +%s) - start )) s"

echo "== parallel: mpirun -n 2 pytest tests -m 'not serial and not study'"
start=$(date +%s)
# Only rank 0 reports; both ranks run every test collectively.
timeout "$limit" mpirun -n 2 bash -c \
  'if [ "${OMPI_COMM_WORLD_RANK:-0}" = 0 ]; then exec python -m pytest -q -p no:cacheprovider -m "not serial and not study" tests;
   else exec python -m pytest -q -p no:cacheprovider -m "not serial and not study" tests >/dev/null 2>&1; fi' || status=1
echo "== parallel run took $(( $(date +%s) - start )) s"
exit $status
