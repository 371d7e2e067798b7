"""Laboratory test files for the calibration: reading, units, test types, the envelope.

Three formats are read:

``kfs``
    The file format of the drained triaxial tests of the Karlsruhe fine sand database
    (Wichtmann & Triantafyllidis): whitespace (tab or space) separated, two header lines
    (names, units), a blank line, then one reading per row with the columns
    ``eps1 [%]``, ``epsv [%]``, ``eps3 [%]``, ``epsq [%]``, ``void ratio [-]``,
    ``q [kPa]``, ``p [kPa]``, ``q/p [-]`` (any line ending). The first row is the state
    at the start of shearing: its void ratio is ``e0`` and it gives the confining
    pressure.
``kfs-oedometer``
    The oedometric tests of the same database: the same layout with the columns
    ``sigma1 [kPa]`` (vertical effective stress), ``eps1 [%]`` (vertical strain),
    ``Void ratio [-]``; loading, unloading and reloading branches follow each other in
    the rows (:func:`oedometer_branches`). The test type is ``oedometric``.
``csv``
    Plain delimited text (comma, semicolon, tab or whitespace, detected from the first
    data row), any number of header lines before the first all-numeric row; the columns
    are named by a mapping ``quantity -> column`` (1-based number, or a name of the last
    header line), the units by ``(strain unit, stress unit)``.

Everything is converted to the package's laboratory convention: compression positive,
strains as fractions (``eps_a`` axial, ``eps_v`` volumetric, contraction positive),
stresses in Pa (``q = sigma_a - sigma_r``, ``p = (sigma_a + 2 sigma_r)/3``).

A test's type (``drained``, ``undrained``, ``oedometric``, ``isotropic``), its starting
pressure ``p0`` and void ratio ``e0`` come from the file where it gives them (the first
reading), otherwise from the caller. An oedometric test is controlled and compared by the
vertical stress ``sigma_v`` (a ``kfs-oedometer`` file, or a csv column mapped to
``sigma_v``), not by p: its ``p0`` is the vertical stress of the start of the comparison,
:data:`~h3d_fenicsx.point.oedometer.SIGMA_START` (25 kPa; the readings below it include
the seating), and its ``e0`` the void ratio there on the first loading branch
(interpolated linearly), where the model starts (command-line options or a TOML manifest, see
:func:`read_manifest`). Every problem with a file raises :class:`LabDataError` with a
one-line message naming the file and the value.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

#: Test types and, for each, the quantities it must provide (one of a tuple suffices).
TEST_TYPES = ("drained", "undrained", "oedometric", "isotropic")
REQUIRED = {
    "drained": ("eps_a", "q", "eps_v"),
    "undrained": ("eps_a", "q", "p"),
    "oedometric": ("sigma_v", ("e", "eps_a", "eps_v")),
    "isotropic": ("p", ("eps_v", "e")),
}
#: Quantities a column can be mapped to.
QUANTITIES = ("eps_a", "eps_v", "q", "p", "e", "sigma_v")
FORMATS = ("kfs", "csv", "kfs-oedometer")
#: Columns of the kfs format (1-based) for each quantity, and its units.
KFS_COLUMNS = {"eps_a": 1, "eps_v": 2, "e": 5, "q": 6, "p": 7}
KFS_UNITS = ("percent", "kPa")
#: Columns of the kfs-oedometer format (1-based): sigma1, eps1, void ratio.
KFS_OEDOMETER_COLUMNS = {"sigma_v": 1, "eps_a": 2, "e": 3}
#: Unit names -> factor to the package's units (strain: fraction; stress: Pa).
STRAIN_UNITS = {"percent": 1e-2, "%": 1e-2, "fraction": 1.0, "-": 1.0, "permille": 1e-3}
STRESS_UNITS = {"pa": 1.0, "kpa": 1e3, "mpa": 1e6}


class LabDataError(ValueError):
    """A laboratory file or its description cannot be used (the message names it)."""


@dataclass
class LabTest:
    """One laboratory test in the package's convention (compression positive, Pa).

    Attributes:
        name: Short name (the file stem unless given).
        kind: One of :data:`TEST_TYPES`.
        path: The file it was read from.
        eps_a: Axial strain (fraction) per reading, or None.
        q: Deviator stress (Pa), or None.
        p: Mean effective stress (Pa), or None.
        eps_v: Volumetric strain from the first reading (fraction, contraction +), or None.
        e: Void ratio, or None.
        p0: Starting pressure (Pa): for the triaxial tests the confining pressure
            ``sigma_r = p - q/3`` of the first reading, else its ``p``.
        e0: Void ratio at the start of the test (after consolidation).
        meta: Where p0 and e0 came from, the format and units.
        sigma_v: Vertical stress (Pa) per reading (oedometric tests), or None.
        branch: Branch of each reading (oedometric tests: 1 first loading, 2 unloading,
            3 reloading, ...), or None.
    """

    name: str
    kind: str
    path: str
    eps_a: np.ndarray | None
    q: np.ndarray | None
    p: np.ndarray | None
    eps_v: np.ndarray | None
    e: np.ndarray | None
    p0: float
    e0: float
    meta: dict = field(default_factory=dict)
    sigma_v: np.ndarray | None = None
    branch: np.ndarray | None = None

    @property
    def n_readings(self) -> int:
        for v in (self.eps_a, self.p, self.q, self.eps_v, self.e, self.sigma_v):
            if v is not None:
                return len(v)
        return 0


# --------------------------------------------------------------------------------------
# Parsing helpers
# --------------------------------------------------------------------------------------


def parse_units(spec: str | Sequence[str] | None) -> tuple[str, str]:
    """``"percent,kPa"`` -> ``("percent", "kPa")``; the two may come in either order.

    Strain units: percent (or %), permille, fraction (or -). Stress units: Pa, kPa, MPa.
    A missing one defaults to percent / kPa.
    """
    if spec is None:
        return KFS_UNITS
    tokens = [t.strip() for t in (spec.split(",") if isinstance(spec, str) else spec)]
    strain, stress = None, None
    for t in tokens:
        if not t:
            continue
        if t.lower() in STRAIN_UNITS or t in STRAIN_UNITS:
            if strain is not None:
                raise LabDataError(f"--units {spec!r}: two strain units ({strain}, {t})")
            strain = t.lower() if t.lower() in STRAIN_UNITS else t
        elif t.lower() in STRESS_UNITS:
            if stress is not None:
                raise LabDataError(f"--units {spec!r}: two stress units ({stress}, {t})")
            stress = t
        else:
            raise LabDataError(
                f"unknown unit {t!r} in --units {spec!r}: strain units "
                f"{', '.join(STRAIN_UNITS)}; stress units Pa, kPa, MPa")
    return (strain or KFS_UNITS[0], stress or KFS_UNITS[1])


def parse_columns(spec: str | Mapping | None) -> dict[str, int | str] | None:
    """``"eps_a=1,eps_v=2,q=6"`` -> ``{"eps_a": 1, "eps_v": 2, "q": 6}``.

    A value is a 1-based column number or a column name of the header.
    """
    if spec is None:
        return None
    items = spec.items() if isinstance(spec, Mapping) else (
        tuple(part.split("=", 1)) if "=" in part else (part, None)
        for part in (s.strip() for s in spec.split(",")) if part)
    out: dict[str, int | str] = {}
    for key, value in items:
        key = str(key).strip()
        if key not in QUANTITIES:
            raise LabDataError(
                f"unknown quantity {key!r} in the column mapping: use {', '.join(QUANTITIES)}")
        if value is None or str(value).strip() == "":
            raise LabDataError(f"column mapping {key!r} has no column (use {key}=NUMBER|NAME)")
        v = str(value).strip()
        if re.fullmatch(r"\d+", v):
            if int(v) < 1:
                raise LabDataError(f"column {key}={v}: column numbers start at 1")
            out[key] = int(v)
        else:
            out[key] = v
    return out


def _read_lines(path: Path) -> list[str]:
    if not path.exists():
        raise LabDataError(f"test file {str(path)!r} does not exist")
    if not path.is_file():
        raise LabDataError(f"test file {str(path)!r} is not a file")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise LabDataError(f"test file {str(path)!r} cannot be read: {exc.strerror}") from None
    if b"\x00" in raw[:4096]:
        raise LabDataError(f"test file {str(path)!r} is not a text file")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    return text.splitlines()  # CRLF, CR and LF alike


_SPLITTERS = {",": re.compile(r"\s*,\s*"), ";": re.compile(r"\s*;\s*"),
              "\t": re.compile(r"\s*\t\s*"), " ": re.compile(r"\s+")}


def _split(line: str, delim: str) -> list[str]:
    return _SPLITTERS[delim].split(line.strip())


def _is_number(tok: str) -> bool:
    try:
        float(tok)
    except ValueError:
        return False
    return True


def _detect_delimiter(line: str) -> str:
    for d in (",", ";", "\t"):
        if d in line and all(_is_number(t) for t in _split(line, d)):
            return d
    return " "


def _table(path: Path, lines: list[str], fmt: str):
    """Header lines, delimiter and the numeric table (NaN for empty cells) of a file."""
    first = None
    for i, line in enumerate(lines):
        s = line.strip()
        if not s:
            continue
        d = _detect_delimiter(s)
        if all(_is_number(t) for t in _split(s, d)):
            first, delim = i, d
            break
    if first is None:
        raise LabDataError(f"test file {str(path)!r} has no numeric readings")
    header = [ln for ln in lines[:first] if ln.strip()]
    if fmt in ("kfs", "kfs-oedometer") and len(header) < 1:
        raise LabDataError(f"test file {str(path)!r} is not in the {fmt} format: no header lines "
                           "(expected two header lines and a blank line before the readings)")
    rows, ncol = [], None
    for i in range(first, len(lines)):
        s = lines[i].strip()
        if not s:
            continue
        toks = _split(s, delim)
        vals = []
        for t in toks:
            if t == "" and delim != " ":
                vals.append(math.nan)
                continue
            try:
                v = float(t)
            except ValueError:
                raise LabDataError(f"test file {str(path)!r}, line {i + 1}: {t!r} is not a "
                                   "number") from None
            vals.append(v)
        if ncol is None:
            ncol = len(vals)
        elif len(vals) != ncol:
            raise LabDataError(f"test file {str(path)!r}, line {i + 1}: {len(vals)} columns, "
                               f"the first reading has {ncol}")
        rows.append(vals)
    return header, delim, np.array(rows, dtype=np.float64)


def _column(path: Path, table: np.ndarray, names: list[str] | None, key: str, col) -> np.ndarray:
    ncol = table.shape[1]
    if isinstance(col, int):
        if col > ncol:
            raise LabDataError(f"test file {str(path)!r}: column {key}={col} is missing (the file "
                               f"has {ncol} columns)")
        j = col - 1
    else:
        low = [n.strip().lower() for n in (names or [])]
        if col.strip().lower() not in low:
            raise LabDataError(f"test file {str(path)!r}: column {key}={col!r} is missing (header "
                               f"columns: {', '.join(names or []) or 'none'})")
        j = low.index(col.strip().lower())
        if j >= ncol:
            raise LabDataError(f"test file {str(path)!r}: column {key}={col!r} has no data")
    v = table[:, j].copy()
    if not np.all(np.isfinite(v)):
        i = int(np.flatnonzero(~np.isfinite(v))[0])
        raise LabDataError(f"test file {str(path)!r}: column {key} ({col}) has an empty or "
                           f"non-finite value in reading {i + 1}")
    return v


# --------------------------------------------------------------------------------------
# Reading one test
# --------------------------------------------------------------------------------------


def read_test(path, fmt: str | None = None, kind: str | None = None,
              columns: str | Mapping | None = None, units: str | Sequence[str] | None = None,
              p0: float | None = None, e0: float | None = None,
              name: str | None = None) -> LabTest:
    """Read one laboratory test.

    Args:
        path: The file.
        fmt: ``"kfs"``, ``"kfs-oedometer"`` or ``"csv"``; default from the suffix
            (``.csv`` -> csv, else kfs).
        kind: Test type, one of :data:`TEST_TYPES` (default drained; oedometric for
            kfs-oedometer, the only type of that format).
        columns: Column mapping (``"eps_a=1,q=6"`` or a dict); csv only (kfs has fixed
            columns). Default for csv: header names equal to the quantity names.
        units: ``"percent,kPa"`` (strain unit, stress unit); default percent and kPa.
        p0: Starting pressure in Pa if the file does not give it (no ``p`` column).
        e0: Starting void ratio if the file does not give it (no ``e`` column).
        name: Name of the test (default: the file stem).

    Returns:
        The :class:`LabTest`.

    Raises:
        LabDataError: missing or unreadable file, malformed numbers, missing columns,
            unknown type, units or format, p0 or e0 neither in the file nor given.
    """
    path = Path(path)
    if fmt is None:
        fmt = "csv" if path.suffix.lower() == ".csv" else "kfs"
    if fmt not in FORMATS:
        raise LabDataError(f"unknown format {fmt!r} for {str(path)!r}: use "
                           f"{', '.join(FORMATS)}")
    if kind is None:
        kind = "oedometric" if fmt == "kfs-oedometer" else "drained"
    if kind not in TEST_TYPES:
        raise LabDataError(f"unknown test type {kind!r} for {str(path)!r}: use "
                           f"{', '.join(TEST_TYPES)}")
    if fmt == "kfs-oedometer" and kind != "oedometric":
        raise LabDataError(f"test type {kind!r} is not allowed for the kfs-oedometer file "
                           f"{str(path)!r}: its type is oedometric")
    lines = _read_lines(path)
    header, delim, table = _table(path, lines, fmt)
    if fmt == "kfs-oedometer":
        if columns is not None:
            raise LabDataError(f"--columns does not apply to the kfs-oedometer file "
                               f"{str(path)!r} (fixed columns); use --format csv for another "
                               "layout")
        if table.shape[1] != 3:
            raise LabDataError(f"test file {str(path)!r} is not in the kfs-oedometer format: "
                               f"{table.shape[1]} columns, expected 3 (sigma1 [kPa], eps1 [%], "
                               "void ratio)")
        mapping = dict(KFS_OEDOMETER_COLUMNS)
        strain_u, stress_u = parse_units(units) if units is not None else KFS_UNITS
        names = None
    elif fmt == "kfs":
        if columns is not None:
            raise LabDataError(f"--columns does not apply to the kfs file {str(path)!r} (fixed "
                               "columns); use --format csv for another layout")
        if table.shape[1] < 7:
            raise LabDataError(f"test file {str(path)!r} is not in the kfs format: "
                               f"{table.shape[1]} columns, expected 8 (eps1 epsv eps3 epsq e q p "
                               "q/p)")
        mapping: dict = dict(KFS_COLUMNS)
        strain_u, stress_u = parse_units(units) if units is not None else KFS_UNITS
        names = None
    else:
        names = _split(header[-1], delim) if header else None
        mapping = parse_columns(columns)
        if mapping is None:
            low = [n.strip().lower() for n in (names or [])]
            mapping = {k: k for k in QUANTITIES if k in low}
            if not mapping:
                raise LabDataError(f"test file {str(path)!r}: no column mapping given and no "
                                   f"header names among {', '.join(QUANTITIES)} (use --columns)")
        strain_u, stress_u = parse_units(units)
    fs, fp = STRAIN_UNITS[strain_u], STRESS_UNITS[stress_u.lower()]
    data = {}
    for key, col in mapping.items():
        v = _column(path, table, names, key, col)
        data[key] = v * (fs if key in ("eps_a", "eps_v") else
                         fp if key in ("q", "p", "sigma_v") else 1.0)
    if kind == "oedometric" and "sigma_v" not in data:
        raise LabDataError(f"test file {str(path)!r} (oedometric): oedometric tests are now "
                           "controlled and compared by the vertical stress, not by p: use "
                           "--format kfs-oedometer or map a sigma_v column (--columns "
                           "sigma_v=N,e=M)")
    for req in REQUIRED[kind]:
        alts = req if isinstance(req, tuple) else (req,)
        if not any(a in data for a in alts):
            raise LabDataError(f"test file {str(path)!r} ({kind}): column "
                               f"{' or '.join(alts)} is missing")
    if kind == "oedometric" and "eps_v" not in data and "eps_a" in data:
        data["eps_v"] = data["eps_a"].copy()  # no lateral strain
    meta = {"format": fmt, "units": (strain_u, stress_u), "columns": dict(mapping)}
    if kind == "oedometric":
        return _oedometric_test(path, data, e0, name, meta)
    # e0: the file's first void ratio, else the caller's
    if "e" in data:
        e_first = float(data["e"][0])
        if e0 is not None and not math.isclose(e0, e_first, rel_tol=0, abs_tol=5e-4):
            raise LabDataError(f"test file {str(path)!r}: e0 = {e0!r} given, but its first void "
                               f"ratio is {e_first:.4f}")
        e0_val, meta["e0_from"] = e_first, "file"
    elif e0 is not None:
        e0_val, meta["e0_from"] = float(e0), "given"
    else:
        raise LabDataError(f"test file {str(path)!r}: e0 is not given (no void-ratio column; "
                           "give --e0 or e0 in a manifest)")
    if not (math.isfinite(e0_val) and e0_val > 0.0):
        raise LabDataError(f"test file {str(path)!r}: e0 = {e0_val!r} is not a void ratio (> 0)")
    # p0: the confining pressure of the first reading, else the caller's
    if "p" in data:
        pf = float(data["p"][0])
        qf = float(data["q"][0]) if "q" in data and kind in ("drained", "undrained") else 0.0
        p0_val, meta["p0_from"] = pf - qf / 3.0, "file"
    elif p0 is not None:
        p0_val, meta["p0_from"] = float(p0), "given"
    else:
        raise LabDataError(f"test file {str(path)!r}: p0 is not given (no p column; give --p0 "
                           "or p0_kPa in a manifest)")
    if not (math.isfinite(p0_val) and p0_val > 0.0):
        raise LabDataError(f"test file {str(path)!r}: p0 = {p0_val!r} Pa is not allowed: it "
                           "must be > 0")
    # strains from the first reading (the start of shearing / of the test)
    for key in ("eps_a", "eps_v"):
        if key in data:
            data[key] = data[key] - data[key][0]
    if "e" not in data and "eps_v" in data:
        data["e"] = e0_val - (1.0 + e0_val) * data["eps_v"]
    if "eps_v" not in data and "e" in data:
        data["eps_v"] = (e0_val - data["e"]) / (1.0 + e0_val)
    return LabTest(name=name or path.stem, kind=kind, path=str(path),
                   eps_a=data.get("eps_a"), q=data.get("q"), p=data.get("p"),
                   eps_v=data.get("eps_v"), e=data.get("e"), p0=p0_val, e0=e0_val, meta=meta)


def oedometer_branches(sigma_v: np.ndarray) -> np.ndarray:
    """The branch of each reading of an oedometric record: 1 (first loading), 2
    (unloading), 3 (reloading), ...; a new branch starts where sigma_v turns (repeated
    readings stay on the branch they end)."""
    sv = np.asarray(sigma_v, dtype=np.float64)
    branch = np.ones(len(sv), dtype=np.int64)
    k, sign = 1, 1.0
    for i in range(1, len(sv)):
        d = sv[i] - sv[i - 1]
        if d != 0.0 and np.sign(d) != sign:
            k, sign = k + 1, float(np.sign(d))
        branch[i] = k
    return branch


def _oedometric_test(path: Path, data: dict, e0: float | None, name: str | None,
                     meta: dict) -> LabTest:
    """An oedometric test: branches, the start at SIGMA_START, e there (the model's e0)."""
    from h3d_fenicsx.point.oedometer import SIGMA_START

    sv = data["sigma_v"]
    if np.any(sv < 0.0):
        i = int(np.flatnonzero(sv < 0.0)[0])
        raise LabDataError(f"test file {str(path)!r}: sigma_v = {sv[i]:g} Pa in reading {i + 1} "
                           "is not allowed: vertical stresses are >= 0 (compression positive)")
    for key in ("eps_a", "eps_v"):
        if key in data:
            data[key] = data[key] - data[key][0]
    if "eps_a" in data and "eps_v" not in data:
        data["eps_v"] = data["eps_a"]  # the ring: no lateral strain
    if "e" not in data:
        if e0 is None:
            raise LabDataError(f"test file {str(path)!r}: e0 is not given (no void-ratio column; "
                               "give --e0 or e0 in a manifest)")
        data["e"] = e0 - (1.0 + e0) * data["eps_v"]
    e = data["e"]
    if not np.all(e > 0.0):
        raise LabDataError(f"test file {str(path)!r}: a void ratio <= 0 in the readings")
    branch = oedometer_branches(sv)
    first = branch == 1
    if not (sv[first].min() <= SIGMA_START <= sv[first].max()):
        raise LabDataError(f"test file {str(path)!r}: its first loading branch "
                           f"({sv[first].min() / 1e3:g}-{sv[first].max() / 1e3:g} kPa) does not "
                           f"pass sigma_v = {SIGMA_START / 1e3:g} kPa, the start of the comparison")
    order = np.argsort(sv[first], kind="stable")
    e_start = float(np.interp(SIGMA_START, sv[first][order], e[first][order]))
    meta.update(e0_from="file" if "e" in meta["columns"] else "given", p0_from="start",
                e_first=float(e[0]))
    return LabTest(name=name or path.stem, kind="oedometric", path=str(path),
                   eps_a=data.get("eps_a"), q=None, p=None, eps_v=data.get("eps_v"), e=e,
                   p0=SIGMA_START, e0=e_start, meta=meta, sigma_v=sv, branch=branch)


# --------------------------------------------------------------------------------------
# The manifest
# --------------------------------------------------------------------------------------

_MANIFEST_KEYS = ("file", "type", "format", "columns", "units", "p0_kPa", "e0", "name")


def read_manifest(path, defaults: Mapping | None = None) -> list[LabTest]:
    """Read the tests listed in a TOML manifest.

    Format (paths relative to the manifest; every key but ``file`` optional, the
    defaults being the command line's)::

        [[test]]
        file = "TMD2.dat"
        type = "drained"          # drained | undrained | oedometric | isotropic
        format = "kfs"            # kfs | kfs-oedometer | csv (default from the suffix)
        columns = "eps_a=1,eps_v=2,q=6,p=7"   # csv only
        units = "percent,kPa"
        p0_kPa = 100.0            # if the file has no p column
        e0 = 0.975                # if the file has no void-ratio column
        name = "TMD2"

    Args:
        path: The manifest.
        defaults: Values of the keys above used where an entry does not give them.
    """
    path = Path(path)
    if not path.is_file():
        raise LabDataError(f"manifest {str(path)!r} does not exist")
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise LabDataError(f"manifest {str(path)!r} is not valid TOML: {exc}") from None
    except OSError as exc:
        raise LabDataError(f"manifest {str(path)!r} cannot be read: {exc.strerror}") from None
    entries = data.get("test")
    if set(data) - {"test"} or not isinstance(entries, list) or not entries:
        raise LabDataError(f"manifest {str(path)!r}: expected a list of [[test]] tables (keys "
                           f"{', '.join(_MANIFEST_KEYS)})")
    out = []
    for k, ent in enumerate(entries):
        if not isinstance(ent, dict) or "file" not in ent:
            raise LabDataError(f"manifest {str(path)!r}: test {k + 1} has no 'file'")
        unknown = sorted(set(ent) - set(_MANIFEST_KEYS))
        if unknown:
            raise LabDataError(f"manifest {str(path)!r}: test {k + 1} has unknown key(s) "
                               f"{', '.join(unknown)} (allowed: {', '.join(_MANIFEST_KEYS)})")
        opts = dict(defaults or {})
        opts.update({key: ent[key] for key in ent if key != "file"})
        for key in ("p0_kPa", "e0"):
            if key in ent and not isinstance(ent[key], int | float):
                raise LabDataError(f"manifest {str(path)!r}: test {k + 1}: {key} = "
                                   f"{ent[key]!r} is not a number")
        p0 = opts.get("p0_kPa")
        out.append(read_test(path.parent / str(ent["file"]), fmt=opts.get("format"),
                             kind=opts.get("type"), columns=opts.get("columns"),
                             units=opts.get("units"),
                             p0=None if p0 is None else 1e3 * float(p0), e0=opts.get("e0"),
                             name=opts.get("name")))
    return out


# --------------------------------------------------------------------------------------
# Cleaning a record
# --------------------------------------------------------------------------------------


def monotonic_envelope(x: np.ndarray) -> np.ndarray:
    """Indices of the readings on the monotonic loading envelope of ``x``.

    A reading is kept when ``x`` exceeds every earlier reading: the readings of an
    unload-reload loop (until the reload passes the largest earlier ``x``), of a pause
    (``x`` not increasing) and repeated readings are dropped, so that a loop or a
    pause does not enter the comparison with a monotonic model run.
    """
    x = np.asarray(x, dtype=np.float64)
    if len(x) == 0:
        return np.zeros(0, dtype=np.int64)
    runmax = np.maximum.accumulate(x)
    keep = np.ones(len(x), dtype=bool)
    keep[1:] = x[1:] > runmax[:-1]
    return np.flatnonzero(keep)
