#!/bin/bash
# Re-create the tables and figures of README.md (about 3 minutes on one core).
# From the repository root: bash prototypes/critical_state/run_all.sh
set -e
export PYTHONPATH=. NUMBA_CACHE_DIR=${NUMBA_CACHE_DIR:-/tmp/numba-cs}
C="nice -n 10 python3 prototypes/critical_state/criteria.py"
R=prototypes/critical_state/results
# (a) exploration: the published law's KFS fit (kn/r_g 8.23e8 Pa, kt/kn 0.77, phi_g 33.13)
for m in none,none,0,0 reform,reform,0.01,1 fabric,fabric,0.02,1 column,column,1.0,1.0 \
         turnover,turnover,0.01,1; do
  $C --out $R/published_base --mech $m
done
# (b) the turnover fit on the ten KFS tests (fit_lab.py), all mechanisms on that base
LAW='{"kn_over_r_g": 1.858e8, "kt_over_kn": 0.893, "phi_g": 29.11}'
for m in none,none,0,0 reform,reform,0.01,1 fabric,fabric,0.0367,1 column,column,1.0,1.0 \
         turnover,turnover,0.0367,1; do
  $C --out $R/fitted_base --law "$LAW" --mech $m
done
$C --out $R/fitted_base --law "$LAW" --set axisym:32x32+sym --mech turnover32,turnover,0.0367,1
$C --out $R/fitted_base --law "$LAW" --set axisym:48x48+sym --mech turnover48,turnover,0.0367,1
# increment check: 5e-4 instead of 1e-3 beyond 2 %
$C --out $R/fitted_base --law "$LAW" --da 5e-4 --mech turnover_da5e-4,turnover,0.0367,1
