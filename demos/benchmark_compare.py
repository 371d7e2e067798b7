"""Back-to-back comparison of a reference commit against the working tree (not a test).

Targets of the kernel and the demos are ratios measured on one machine in one sitting,
so both versions run here, alternating: a git worktree of ``--ref`` is made in a
temporary folder (removed at the end; ``--ref-tree DIR``: an existing checkout instead,
e.g. where git is missing), then ``ref, new, ref, new, ...``, ``--runs``
times each, and for every key the min / median / max of the per-run values of both are
printed with the ratio of the medians. Each run is a fresh process with that version's
tree first on ``PYTHONPATH``, its own ``NUMBA_CACHE_DIR`` (one per version, kept over
its runs) and one thread (``NUMBA_NUM_THREADS``, ``OMP_NUM_THREADS``, BLAS: 1):

* ``--what kernel`` (default): ``demos/benchmark_kernel.py --json --no-threads`` of the
  WORKING TREE (the same script times both packages; it uses their public interface
  only), with the arguments after ``--`` (e.g. ``-- --points 64 --repeat 5``, law
  options). Its keys are rates (M per second and core), the floors and the floor ratios,
  the state's size; the ratio is new over ref.
* ``--what command --command "..."``: any command, whose wall time (key ``wall_s``) and
  CPU time (``cpu_s``, all its processes: every rank) are measured, run in that
  version's tree (``cwd``) so that ``demos/...`` is that version's demo; e.g.
  ``--command "mpirun -n 2 python demos/triaxial.py --output /tmp/x-{version}"``. A word
  ``python`` is this interpreter; ``{version}`` becomes ``ref`` or ``new``. The first run
  of each version includes the JIT compilation into its fresh cache unless ``--warmup 1``
  (untimed runs first). For a time the ratio is ref over new (the speed-up).

Both versions also report the state's bytes per point and buffer, ``8 state_size`` of
``H3DMaterial`` with the default parameters (key ``state_bytes_per_point``, new over
ref; the buffers the FE operator holds are not counted). The machine and its load
average (1 minute, at the start and the end: quiet or not) are printed. ``--json`` prints
one JSON line: ``{"ref": ..., "what": ..., "runs": ..., "machine": ..., "load_average":
[start, end], "keys": {key: {"ref": [min, median, max], "new": [...], "ratio": r,
"ratio_is": "new/ref" | "ref/new"}}}``. A run that fails
(non-zero exit, no JSON line) stops the comparison with exit status 2 and one line.

Usage: python demos/benchmark_compare.py [--ref COMMIT | --ref-tree DIR] [--runs N]
       [--what kernel|command] [--command "..."] [--warmup N] [--json]
       [-- benchmark_kernel arguments]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shlex
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
KERNEL_SCRIPT = ROOT / "demos" / "benchmark_kernel.py"
DEFAULT_REF = "d58a5cb"
#: Printed by each version's interpreter: where the package comes from, its state size.
PROBE = ("import json, h3d_fenicsx\n"
         "from h3d_fenicsx.law.h3d import H3DMaterial\n"
         "from h3d_fenicsx.law.parameters import default_parameters\n"
         "m = H3DMaterial(default_parameters())\n"
         "print(json.dumps({'file': h3d_fenicsx.__file__, "
         "'state_bytes_per_point': 8 * m.state_size}))\n")
ONE_THREAD = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
              "MKL_NUM_THREADS")


class CompareError(Exception):
    """A failed step of the comparison (one line, exit status 2)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit status 2 (no usage block)
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def _count(text):
    """argparse type: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed: it must be an integer >= 1")
    return value


def _count0(text):
    """argparse type: an integer >= 0."""
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed: it must be an integer >= 0")
    return value


def build_parser():
    ap = _Parser(prog="benchmark_compare.py", description=__doc__.splitlines()[0])
    ap.add_argument("--ref", default=DEFAULT_REF, help=f"reference commit (default {DEFAULT_REF})")
    ap.add_argument("--ref-tree", type=Path, default=None, metavar="DIR",
                    help="an existing checkout of the reference instead of a worktree of --ref "
                         "(kept; e.g. where git is not available)")
    ap.add_argument("--runs", type=_count, default=3, help="runs of each version (default 3)")
    ap.add_argument("--what", choices=("kernel", "command"), default="kernel",
                    help="what to time (default kernel)")
    ap.add_argument("--command", help="the command of --what command (its wall time)")
    ap.add_argument("--warmup", type=_count0, default=0,
                    help="untimed runs of each version first (default 0)")
    ap.add_argument("--json", action="store_true", help="print only one JSON line")
    return ap


def parse_args(argv):
    """(options, arguments after ``--`` for the kernel benchmark)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    extra = []
    if "--" in argv:
        cut = argv.index("--")
        argv, extra = argv[:cut], argv[cut + 1:]
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.what == "command" and not (args.command and args.command.strip()):
        ap.error("--what command needs --command \"...\" (the command to time)")
    if args.what == "kernel" and args.command:
        ap.error("--command is for --what command (the kernel runs benchmark_kernel.py)")
    if args.what == "command" and extra:
        ap.error(f"arguments after '--' ({' '.join(extra)}) are for --what kernel")
    return args, extra


# -- statistics ------------------------------------------------------------------------
def is_time(key):
    """Times (seconds) are better small: their ratio is ref over new (the speed-up)."""
    return key.endswith("_s")


def numeric(values):
    """The numeric entries of one run's ``{key: value}`` (null and text left out)."""
    return {k: float(v) for k, v in values.items()
            if isinstance(v, (int, float)) and not isinstance(v, bool)}


def summarise(ref_runs, new_runs):
    """``{key: {"ref": [min, median, max], "new": [...], "ratio", "ratio_is"}}`` over the
    keys every run of both versions has (one dict per run in each list)."""
    keys = [k for k in ref_runs[0] if all(k in r for r in ref_runs + new_runs)]
    out = {}
    for key in keys:
        stats = {}
        for label, runs in (("ref", ref_runs), ("new", new_runs)):
            vals = [r[key] for r in runs]
            stats[label] = [min(vals), statistics.median(vals), max(vals)]
        ref_med, new_med = stats["ref"][1], stats["new"][1]
        if is_time(key):
            ratio, kind = (ref_med / new_med if new_med else None), "ref/new"
        else:
            ratio, kind = (new_med / ref_med if ref_med else None), "new/ref"
        out[key] = {**stats, "ratio": ratio, "ratio_is": kind}
    return out


# -- the runs --------------------------------------------------------------------------
def _git(*args, cwd=ROOT):
    try:
        res = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True)
    except FileNotFoundError:
        raise CompareError("git is not on PATH: give the reference as a checkout with "
                           "--ref-tree DIR") from None
    if res.returncode != 0:
        last = (res.stderr.strip().splitlines() or ["(no message)"])[-1]
        raise CompareError(f"git {' '.join(args)} failed: {last}")
    return res.stdout.strip()


def version_env(tree, cache):
    """The environment of one version's runs: its tree first on PYTHONPATH (the other
    tree left out), its Numba cache, one thread."""
    env = dict(os.environ)
    others = {str(ROOT), str(Path(tree).resolve())}
    kept = [p for p in env.get("PYTHONPATH", "").split(os.pathsep)
            if p and str(Path(p).resolve()) not in others]
    env["PYTHONPATH"] = os.pathsep.join([str(tree), *kept])
    env["NUMBA_CACHE_DIR"] = str(cache)
    for name in ONE_THREAD:
        env[name] = "1"
    return env


def _last_line(text):
    lines = [ln for ln in text.strip().splitlines() if ln.strip()]
    return lines[-1].strip() if lines else "(no output)"


def _children_cpu():
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def run_once(cmd, env, cwd, label, what):
    """One run: ``(stdout, wall seconds, CPU seconds)``; a non-zero exit raises
    :class:`CompareError`. The CPU time is that of the process and all its descendants
    (every rank under ``mpirun``), which other jobs on the cores inflate less than the wall
    time."""
    c0, t0 = _children_cpu(), time.perf_counter()
    try:
        res = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True)
    except OSError as exc:  # e.g. the command's program is not on PATH
        raise CompareError(f"{what} of {label} could not start: {exc}") from None
    wall, cpu = time.perf_counter() - t0, _children_cpu() - c0
    if res.returncode != 0:
        raise CompareError(f"{what} of {label} failed (exit {res.returncode}): "
                           f"{_last_line(res.stderr or res.stdout)}")
    return res.stdout, wall, cpu


def parse_json_line(stdout, label):
    """The last line of a kernel benchmark's output, as a dict."""
    try:
        values = json.loads(_last_line(stdout))
    except json.JSONDecodeError:
        values = None
    if not isinstance(values, dict):
        raise CompareError(f"the kernel benchmark of {label} printed no JSON line: "
                           f"{_last_line(stdout)[:120]}")
    return values


def command_words(command, version):
    """The command's words, ``python`` as this interpreter, ``{version}`` substituted."""
    words = shlex.split(command.replace("{version}", version))
    return [sys.executable if w == "python" else w for w in words]


def compare(args, extra, trees, caches, say=print):
    """Alternate the versions; ``(ref runs, new runs)``, each a list of ``{key: value}``."""
    envs = {v: version_env(trees[v], caches[v]) for v in trees}
    runs = {v: [] for v in trees}
    probes = {}
    for v in trees:
        out, _, _ = run_once([sys.executable, "-c", PROBE], envs[v], trees[v], v, "the probe")
        probe = json.loads(_last_line(out))
        # the package must come from the version's own tree, not from an installed copy
        if not Path(probe["file"]).resolve().is_relative_to(Path(trees[v]).resolve()):
            raise CompareError(f"{v} imports h3d_fenicsx from {probe['file']}, not from its "
                               f"tree {trees[v]}")
        probes[v] = probe
    for v in trees:
        for _ in range(args.warmup):
            run_once(_cmd(args, extra, v), envs[v], trees[v], v, "the warm-up run")
    for i in range(args.runs):
        for v in trees:
            out, wall, cpu = run_once(_cmd(args, extra, v), envs[v], trees[v], v,
                                      f"run {i + 1}")
            values = (parse_json_line(out, v) if args.what == "kernel"
                      else {"wall_s": wall, "cpu_s": cpu})
            values["state_bytes_per_point"] = probes[v]["state_bytes_per_point"]
            runs[v].append(numeric(values))
            say(f"  run {i + 1} {v}: " + ", ".join(
                f"{k} {x:.6g}" for k, x in runs[v][-1].items()), flush=True)
    return runs["ref"], runs["new"]


def machine():
    """The CPU's model name and the number of cores (Linux; the platform's name otherwise)."""
    name = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                name = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{name}, {os.cpu_count()} cores"


def _cmd(args, extra, version):
    if args.what == "kernel":
        return [sys.executable, str(KERNEL_SCRIPT), "--json", "--no-threads", *extra]
    return command_words(args.command, version)


def format_table(summary):
    """The human table: one line per key."""
    lines = [f"{'key':24s} {'ref min / median / max':>32s} {'new min / median / max':>32s}"
             f" {'ratio':>8s}"]
    for key, s in summary.items():
        cells = ["{:.6g} / {:.6g} / {:.6g}".format(*s[v]) for v in ("ref", "new")]
        ratio = "n/a" if s["ratio"] is None else f"{s['ratio']:.3f}"
        lines.append(f"{key:24s} {cells[0]:>32s} {cells[1]:>32s} {ratio:>8s} ({s['ratio_is']})")
    return "\n".join(lines)


def main(argv=None):
    args, extra = parse_args(argv)
    say = (lambda *a, **k: None) if args.json else print
    tmp = Path(tempfile.mkdtemp(prefix="h3d-compare-"))
    ref_tree = tmp / "ref"
    added = False
    try:
        if args.ref_tree is not None:
            ref_tree = args.ref_tree.resolve()
            if not (ref_tree / "h3d_fenicsx" / "__init__.py").is_file():
                raise CompareError(f"--ref-tree {str(args.ref_tree)!r} is not allowed: it must "
                                   "be a checkout of the package (h3d_fenicsx/ in it)")
            commit = f"the tree {ref_tree}"
            where = f"the checkout {ref_tree}"
        else:
            try:
                commit = _git("rev-parse", "--verify", "--quiet", f"{args.ref}^{{commit}}")
            except CompareError as exc:
                if "PATH" in str(exc):
                    raise
                raise CompareError(f"--ref {args.ref!r} is not allowed: it must name a commit "
                                   f"of the repository at {ROOT}") from None
            _git("worktree", "add", "--detach", str(ref_tree), commit)
            added = True
            where = f"{args.ref} = {commit[:10]} (worktree {ref_tree})"
        trees = {"ref": ref_tree, "new": ROOT}
        caches = {v: tmp / f"numba-cache-{v}" for v in trees}
        try:
            head = _git("rev-parse", "--short", "HEAD")
            dirty = " (uncommitted changes)" if _git(
                "status", "--porcelain", "--untracked-files=no") else ""
        except CompareError:
            head, dirty = "?", ""
        say(f"ref: {where}; new: the working tree {ROOT} at {head}{dirty}")
        load0 = os.getloadavg()[0]
        say(f"machine: {machine()}; load average {load0:.2f} at the start")
        say(f"what: {args.what}; {args.runs} runs each, alternating, one thread"
            + (f"; {args.warmup} warm-up runs each" if args.warmup else ""), flush=True)
        ref_runs, new_runs = compare(args, extra, trees, caches, say)
    except CompareError as exc:
        print(f"benchmark_compare.py: {exc}", file=sys.stderr)
        return 2
    finally:
        if added:
            subprocess.run(["git", "worktree", "remove", "--force", str(ref_tree)], cwd=ROOT,
                           capture_output=True)
            subprocess.run(["git", "worktree", "prune"], cwd=ROOT, capture_output=True)
        shutil.rmtree(tmp, ignore_errors=True)
    summary = summarise(ref_runs, new_runs)
    load1 = os.getloadavg()[0]
    if args.json:
        ref = args.ref if args.ref_tree is None else str(ref_tree)
        print(json.dumps({"ref": ref, "commit": commit, "what": args.what, "runs": args.runs,
                          "machine": machine(), "load_average": [load0, load1],
                          "keys": summary}))
    else:
        print("\n" + format_table(summary))
        print(f"load average {load0:.2f} at the start, {load1:.2f} at the end (1 minute; "
              f"{os.cpu_count()} cores)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
