#!/bin/sh
# The rough fits of the exploration table (about 15 min in all, one process at a time).
# Run from the repository root.
set -e
export PYTHONPATH=. NUMBA_CACHE_DIR=.numba-cache
F="nice -n 15 python3 prototypes/volumetric/fit_vol.py"
$F --mech rearr --fit kn_over_r_g,phi_g,gamma_t,gam_v,den_m \
   --start '{"gam_v": 3, "den_m": 4, "kn_over_r_g": 3e8}' --maxfev 90 --tag rearr
$F --mech hertz --fit kn_over_r_g,phi_g,gamma_t,hz_ref,hz_exp \
   --start '{"hz_ref": 1e-3, "hz_exp": 0.5}' --maxfev 70 --tag hertz
$F --mech gradual --fit kn_over_r_g,phi_g,gamma_t,rho --start '{"rho": 0.3}' --maxfev 40 --tag gradual
$F --mech pren --fit kn_over_r_g,phi_g,gamma_t,cs_lam --start '{"cs_lam": 0.02}' --maxfev 40 \
   --csl --tag pren
# the candidate: rearr (den_m fixed at 2/3) + pren (reference at 100 kPa) + gradual (rho 0.3)
$F --mech rearr+pren+gradual --fit kn_over_r_g,phi_g,gamma_t,gam_v,cs_lam \
   --start '{"gam_v": 3.5, "den_m": 0.6667, "rho": 0.3, "cs_lam": 0.02, "kn_over_r_g": 2.76e8, "phi_g": 28.0, "gamma_t": 0.058}' \
   --maxfev 60 --csl --tag candidate
# ... continued from its result with den_m and kt/kn free as well (the table's "candidate")
$F --mech rearr+pren+gradual --fit kn_over_r_g,phi_g,gamma_t,gam_v,cs_lam,den_m,kt_over_kn \
   --start '{"gam_v": 3.8, "den_m": 0.6667, "rho": 0.3, "cs_lam": 0.0133, "kn_over_r_g": 2.29e8, "phi_g": 28.2, "gamma_t": 0.0857}' \
   --maxfev 110 --csl --tag candidate2
