"""Markdown table of criteria.csv files (mechanism x criterion), for README.md.

Usage: python3 prototypes/critical_state/table.py results/published_base/criteria.csv ...
"""

import csv
import sys

COLS = [
    ("tag", "mechanism (p1, p2)"),
    ("drained_failed", "drained runs collapsed (of 12)"),
    ("max_range_eta_30_40", "max range q/p 30-40 % (<= 0.02)"),
    ("max_range_eta_30_40_median11", "same, running median of 11 increments"),
    ("max_range_e_30_40", "max range e 30-40 % (<= 0.005)"),
    ("n_stationary_e", "runs with e stationary (of 12)"),
    ("n_stationary", "runs with q/p and e stationary (of 12)"),
    ("max_unique_de", "max abs(e(0.70) - e(1.00)) at 40 % (<= 0.01)"),
    ("max_unique_deta", "max abs(q/p difference) at 40 % (<= 0.03)"),
    ("loose_ok", "loose: contract, no peak (of 4)"),
    ("max_loose_peak", "loose: max q/p - end q/p"),
    ("dense_ok", "dense: peak, dilate (of 4)"),
    ("csl_max_resid", "e-ln p line: max residual (<= 0.01)"),
    ("csl_lambda", "lambda"),
    ("undrained_liquefied", "undrained liquefied (of 4)"),
]


def fmt(k, v, row):
    if k == "tag":
        oset = row["orientations"].split(":")[1]
        return f"{v} ({float(row['p1']):g}, {float(row['p2']):g}) {oset}"
    try:
        x = float(v)
    except ValueError:
        return v
    if x != x:
        return "n/a"
    return f"{x:.3g}" if not x.is_integer() else f"{int(x)}"


for path in sys.argv[1:]:
    rows = list(csv.DictReader(open(path)))
    print(f"\n`{path}`\n")
    print("| " + " | ".join(c[1] for c in COLS) + " |")
    print("|" + "---|" * len(COLS))
    for r in rows:
        print("| " + " | ".join(fmt(k, r[k], r) for k, _ in COLS) + " |")
