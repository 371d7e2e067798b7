"""The measuring tools of the kernel: the floor of the hardware and the back-to-back comparison.

* ``demos/benchmark_kernel.py``: its floor loops must do exactly the divisions and square
  roots they claim per lane (14 and 2 for an elastic update, 44 and 8 for a sliding one),
  counted three ways: in the source (the lane run as plain Python with counting
  operations), in the optimised LLVM IR Numba compiles (the scalar loop and the vector
  body), and in the machine code (vdivpd / vsqrtpd on 256-bit registers, where the CPU
  has AVX2). The compiled loop must give the plain-Python result bit for bit: no
  reciprocal, no reassociation (fastmath off).
* ``demos/benchmark_compare.py``: min / median / max and the ratio of the medians from
  runs with known values (a stub in place of the kernel benchmark, which tells the
  versions apart by the tree first on its ``PYTHONPATH``), the alternation, the state's
  bytes per point of each version, and the refusals (exit 2, one line).
"""

from __future__ import annotations

import importlib.util
import json
import math
import re
import shutil
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
DEMOS = REPO / "demos"
REF = "d58a5cb"
#: d58a5cb's state per point with the default parameters: 9 doubles of the point and
#: 12 per meso-structure of the 8000 of the default set.
REF_STATE_BYTES = 8 * (9 + 12 * 8000)


def _load(name):
    spec = importlib.util.spec_from_file_location(name, DEMOS / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def bk():
    return _load("benchmark_kernel")


@pytest.fixture(scope="module")
def bc():
    return _load("benchmark_compare")


def _has_ref():
    """Whether git is there and knows the reference commit (the image has no git)."""
    if shutil.which("git") is None:
        return False
    return subprocess.run(["git", "rev-parse", "--verify", "--quiet", f"{REF}^{{commit}}"],
                          cwd=REPO, capture_output=True).returncode == 0


# -- the floor -----------------------------------------------------------------------------
def _plain_lane(bk, label, counts=None):
    """The lane of ``label`` as plain Python (IEEE doubles, the source's order), counting
    its divisions and roots into ``counts``."""
    def div(a, c):
        if counts is not None:
            counts["div"] += 1
        return (a + c) / (a + 1.0)

    def root(a):
        if counts is not None:
            counts["sqrt"] += 1
        return math.sqrt(a + 0.5)

    lane = getattr(bk, f"_{label}_lane").py_func
    return types.FunctionType(lane.__code__, {**vars(bk), "_div": div, "_root": root})


@pytest.mark.parametrize("label", ["elastic", "sliding"])
def test_floor_source_counts_and_bitwise_result(bk, label):
    counts = {"div": 0, "sqrt": 0}
    _plain_lane(bk, label, counts)(0.7, 1.3)
    assert (counts["div"], counts["sqrt"]) == bk.FLOOR_COUNTS[label]
    # the compiled loop: the plain-Python values bit for bit, on lanes of every remainder
    # of the vector width (the vector body and the scalar loop)
    rng = np.random.default_rng(3)
    x, y = rng.uniform(0.5, 1.5, 23), rng.uniform(0.5, 1.5, 23)
    out = np.empty(23)
    bk.FLOORS[label](x, y, out)
    plain = _plain_lane(bk, label)
    expected = np.array([plain(a, b) for a, b in zip(x, y, strict=True)])
    assert np.array_equal(out, expected)
    assert np.all((out > 2.0) & (out < 12.0))  # four chains, each in [0.5, 3]


def _fresh(bk, label):
    """The floor loop compiled again, not from the cache (whose code Numba cannot print)."""
    import numba

    fun = numba.njit(**dict(bk.FLOOR_JIT, cache=False))(bk.FLOORS[label].py_func)
    x = np.ones(8)
    fun(x, x, np.empty(8))
    return fun, fun.signatures[0]


@pytest.mark.parametrize("label", ["elastic", "sliding"])
def test_floor_llvm_ir_counts(bk, label):
    n_div, n_sqrt = bk.FLOOR_COUNTS[label]
    assert bk.FLOOR_JIT["fastmath"] is False
    fun, sig = _fresh(bk, label)
    ir = fun.inspect_llvm(sig)
    scalar_div = len(re.findall(r"= fdiv double ", ir))
    vector_div = len(re.findall(r"= fdiv <(\d+) x double> ", ir))
    calls = [ln for ln in ir.splitlines() if " call " in ln]
    scalar_sqrt = sum(bool(re.search(r"@(llvm\.sqrt\.f64|sqrt)\(double ", ln)) for ln in calls)
    vector_sqrt = sum(bool(re.search(r"@llvm\.sqrt\.v\d+f64\(", ln)) for ln in calls)
    # the scalar loop (the lanes left over by the vector width) does exactly the counts
    assert (scalar_div, scalar_sqrt) == (n_div, n_sqrt)
    # the vector body: the same counts, times LLVM's interleave factor
    assert vector_div > 0 and vector_div % n_div == 0
    assert vector_sqrt > 0 and vector_sqrt // n_sqrt == vector_div // n_div
    assert vector_sqrt % n_sqrt == 0


@pytest.mark.parametrize("label", ["elastic", "sliding"])
def test_floor_machine_code_is_vector(bk, label):
    flags = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""
    if not re.search(r"\bavx2\b", flags):
        pytest.skip("no AVX2 on this CPU: 256-bit division not expected")
    n_div, n_sqrt = bk.FLOOR_COUNTS[label]
    fun, sig = _fresh(bk, label)
    asm = fun.inspect_asm(sig)
    ymm_div = len(re.findall(r"\bvdivpd\b[^\n]*ymm", asm))
    ymm_sqrt = len(re.findall(r"\bvsqrtpd\b[^\n]*ymm", asm))
    assert ymm_div > 0 and ymm_div % n_div == 0
    assert ymm_sqrt > 0 and ymm_sqrt % n_sqrt == 0
    # the scalar loop: one scalar division per division of the lane
    assert len(re.findall(r"\bvdivsd\b", asm)) == n_div


# -- the comparison: arithmetic ----------------------------------------------------------------
def test_summarise_min_median_max_and_ratios(bc):
    ref = [{"sliding_stress": 3.0, "wall_s": 30.0, "bytes_per_point": 800.0},
           {"sliding_stress": 1.0, "wall_s": 10.0, "bytes_per_point": 800.0},
           {"sliding_stress": 2.0, "wall_s": 20.0, "bytes_per_point": 800.0}]
    new = [{"sliding_stress": 9.0, "wall_s": 4.0, "bytes_per_point": 400.0},
           {"sliding_stress": 5.0, "wall_s": 5.0, "bytes_per_point": 400.0},
           {"sliding_stress": 6.0, "wall_s": 100.0, "bytes_per_point": 400.0}]
    s = bc.summarise(ref, new)
    assert s["sliding_stress"]["ref"] == [1.0, 2.0, 3.0]
    assert s["sliding_stress"]["new"] == [5.0, 6.0, 9.0]
    assert s["sliding_stress"]["ratio"] == pytest.approx(3.0)  # 6 / 2: a rate, new / ref
    assert s["sliding_stress"]["ratio_is"] == "new/ref"
    assert s["wall_s"]["new"] == [4.0, 5.0, 100.0]
    assert s["wall_s"]["ratio"] == pytest.approx(4.0)  # 20 / 5: a time, ref / new
    assert s["wall_s"]["ratio_is"] == "ref/new"
    assert s["bytes_per_point"]["ratio"] == pytest.approx(0.5)


def test_numeric_leaves_out_null_text_and_flags(bc):
    assert bc.numeric({"a": 1, "b": 2.5, "c": None, "d": "x", "e": True}) == {"a": 1.0, "b": 2.5}
    # a key missing from one run is left out of the summary, not compared with a hole
    s = bc.summarise([{"a": 1.0, "b": 1.0}], [{"a": 2.0}])
    assert list(s) == ["a"]


# -- the comparison: end to end, with stub runs ------------------------------------------------
STUB = r'''
import json, os, sys
from pathlib import Path
first = Path(os.environ["PYTHONPATH"].split(os.pathsep)[0]).resolve()
version = "new" if first == Path(os.environ["STUB_NEW_TREE"]).resolve() else "ref"
assert os.environ["NUMBA_NUM_THREADS"] == "1"
log = Path(os.environ["STUB_LOG"])
order = log.read_text().split() if log.exists() else []
i = order.count(version)
log.write_text(" ".join(order + [version]))
values = {"ref": [4.0, 2.0, 3.0], "new": [12.0, 6.0, 7.0]}[version]
print("human output first")
print(json.dumps({"sliding_stress": values[i], "numpy_stress": None, "args": sys.argv[1:]}))
'''


@pytest.mark.skipif(not _has_ref(), reason=f"git: commit {REF} not in this checkout")
def test_compare_kernel_mode_with_a_stub(bc, tmp_path, monkeypatch, capsys):
    stub = tmp_path / "stub.py"
    stub.write_text(STUB)
    monkeypatch.setattr(bc, "KERNEL_SCRIPT", stub)
    monkeypatch.setenv("STUB_NEW_TREE", str(bc.ROOT))
    monkeypatch.setenv("STUB_LOG", str(tmp_path / "order"))
    rc = bc.main(["--runs", "3", "--json", "--", "--points", "4"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    k = out["keys"]
    assert (tmp_path / "order").read_text().split() == ["ref", "new"] * 3  # alternating
    assert k["sliding_stress"]["ref"] == [2.0, 3.0, 4.0]
    assert k["sliding_stress"]["new"] == [6.0, 7.0, 12.0]
    assert k["sliding_stress"]["ratio"] == pytest.approx(7.0 / 3.0)
    assert "numpy_stress" not in k  # null in the runs
    # the state of each version with the default parameters, one buffer
    from h3d_fenicsx.law.h3d import H3DMaterial
    from h3d_fenicsx.law.parameters import default_parameters

    assert k["state_bytes_per_point"]["ref"] == [REF_STATE_BYTES] * 3
    assert k["state_bytes_per_point"]["new"] == [8 * H3DMaterial(default_parameters())
                                                 .state_size] * 3
    # the temporary worktree is gone
    listing = subprocess.run(["git", "worktree", "list"], cwd=REPO, capture_output=True,
                             text=True).stdout
    assert "h3d-compare-" not in listing


def _run_compare(*args):
    return subprocess.run([sys.executable, str(DEMOS / "benchmark_compare.py"), *args],
                          cwd=REPO, capture_output=True, text=True)


@pytest.mark.skipif(not _has_ref(), reason=f"git: commit {REF} not in this checkout")
def test_compare_command_mode_runs_each_version_in_its_tree():
    # the command prints which package it imported; a failing check stops with exit 2
    check = ("python -c \"import h3d_fenicsx, os, sys; from pathlib import Path; "
             "p = Path(h3d_fenicsx.__file__).resolve(); "
             "sys.exit(0 if p.is_relative_to(Path.cwd().resolve()) else 5)\"")
    res = _run_compare("--what", "command", "--command", check, "--runs", "2", "--json")
    assert res.returncode == 0, res.stderr
    k = json.loads(res.stdout.strip().splitlines()[-1])["keys"]
    for v in ("ref", "new"):
        lo, med, hi = k["wall_s"][v]
        assert 0.0 < lo <= med <= hi
    assert k["wall_s"]["ratio"] == pytest.approx(k["wall_s"]["ref"][1] / k["wall_s"]["new"][1])


@pytest.fixture(scope="module")
def ref_copy(tmp_path_factory):
    """A copy of the package as a reference checkout (no git needed)."""
    import h3d_fenicsx

    # the package as imported (in the image it is installed, not in the checkout)
    ref = tmp_path_factory.mktemp("compare") / "ref"
    shutil.copytree(Path(h3d_fenicsx.__file__).resolve().parent, ref / "h3d_fenicsx",
                    ignore=shutil.ignore_patterns("__pycache__"))
    return ref


@pytest.mark.skipif(not (REPO / "h3d_fenicsx").is_dir(), reason=(
    "git: the new version is a source checkout, and this one holds no package (the image "
    "installs it apart)"))
def test_compare_ref_tree_is_used_as_given(ref_copy):
    ref = ref_copy  # kept after the run: it is not the comparison's to remove
    check = ("python -c \"import h3d_fenicsx, sys; from pathlib import Path; "
             "p = Path(h3d_fenicsx.__file__).resolve(); "
             "sys.exit(0 if p.is_relative_to(Path.cwd().resolve()) else 5)\"")
    res = _run_compare("--ref-tree", str(ref), "--what", "command", "--command", check,
                       "--runs", "1", "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["ref"] == str(ref.resolve())
    bytes_ = out["keys"]["state_bytes_per_point"]
    assert bytes_["ref"] == bytes_["new"] and bytes_["ratio"] == 1.0
    assert (ref / "h3d_fenicsx" / "__init__.py").is_file()


@pytest.mark.skipif(not (REPO / "h3d_fenicsx").is_dir(), reason=(
    "git: the new version is a source checkout, and this one holds no package (the image "
    "installs it apart)"))
def test_compare_command_wall_and_cpu_times(ref_copy):
    # 0.4 s asleep, then 0.3 s of CPU: the wall time holds both, the CPU time (the
    # command's process) the busy part and the interpreter's start only
    cmd = ("python -c \"import time; time.sleep(0.4); t = time.process_time(); "
           "exec('while time.process_time() - t < 0.3: pass')\"")
    res = _run_compare("--ref-tree", str(ref_copy), "--what", "command", "--command", cmd,
                       "--runs", "1", "--json")
    assert res.returncode == 0, res.stderr
    k = json.loads(res.stdout.strip().splitlines()[-1])["keys"]
    for v in ("ref", "new"):
        wall, cpu = k["wall_s"][v][1], k["cpu_s"][v][1]
        assert wall >= 0.7
        assert 0.3 <= cpu <= wall - 0.35
    assert k["cpu_s"]["ratio_is"] == "ref/new"


@pytest.mark.parametrize("args, text", [
    (["--runs", "0"], "'0' is not allowed: it must be an integer >= 1"),
    (["--runs", "two"], "'two' is not allowed: it must be an integer >= 1"),
    (["--warmup", "-1"], "'-1' is not allowed: it must be an integer >= 0"),
    (["--what", "command"], "--what command needs --command"),
    (["--ref", "no-such-commit"], "--ref 'no-such-commit' is not allowed"),
    (["--ref-tree", "/no/such/tree"], "--ref-tree '/no/such/tree' is not allowed"),
    (["--what", "command", "--command", "no-such-program-h3d", "--runs", "1"],
     "could not start"),
    (["--what", "command", "--command", "python -c 'import sys; sys.exit(3)'", "--runs", "1"],
     "failed (exit 3)"),
])
def test_compare_refuses_in_one_line(args, text):
    if "--ref" in args or "--command" in args:
        if not _has_ref():
            pytest.skip(f"git: commit {REF} not in this checkout")
    res = _run_compare(*args)
    assert res.returncode == 2
    assert res.stdout.strip() == "" or "--command" in args  # the header may precede a failure
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and text in lines[0], res.stderr
    assert "Traceback" not in res.stderr


# -- the kernel benchmark, end to end ------------------------------------------------------------
@pytest.mark.slow
def test_benchmark_kernel_json_keys_and_ratios():
    # a small orientation set keeps it to seconds; the floor ratio is the floor's rate
    # over the kernel's (same lanes as active meso-structures)
    res = subprocess.run([sys.executable, str(DEMOS / "benchmark_kernel.py"), "--json",
                          "--no-threads", "--points", "16", "--repeat", "3",
                          "--orientations", "product:4x4x4"],
                         cwd=REPO, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    for key in ("elastic_stress", "elastic_tangent", "sliding_stress", "sliding_tangent",
                "numpy_stress", "doubles_per_meso", "bytes_per_point", "threads"):
        assert key in out
    assert out["threads_speedup"] is None
    for label in ("elastic", "sliding"):
        ratio = out[f"{label}_floor"] / out[f"{label}_stress"]
        assert out[f"{label}_floor_ratio"] == pytest.approx(ratio, rel=2e-3)
        assert out[f"{label}_floor_ratio"] > 1.0  # the kernel does more than its divisions


def test_volumetric_benchmark_prints_both_laws_and_their_ratio(capsys):
    """The cost of the volumetric mechanism against turnover alone, on the same states:
    every figure positive and each ratio the quotient of its two times."""
    bench = _load("benchmark_volumetric")
    assert bench.main(["--points", "2", "--repeat", "1", "--json",
                       "--orientations", "axisym:4x4"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for name in ("isotropic_stress", "loose_tangent", "dense_renewal"):
        ns = out[f"{name}_ns"]
        assert ns["rearrangement"] > 0 and ns["turnover"] > 0
        assert out[f"{name}_ratio"] == pytest.approx(ns["rearrangement"] / ns["turnover"],
                                                     rel=2e-2)


def test_volumetric_benchmark_refuses_a_law_without_the_mechanism(capsys):
    bench = _load("benchmark_volumetric")
    assert bench.main(["--volumetric", "none"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["benchmark_volumetric: volumetric = 'none' is not allowed here: this "
                   "benchmark needs 'rearrangement'"]
