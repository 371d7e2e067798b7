"""Parameters of the 3D-H law (Xiong, Nicot & Yin 2017), validated, from TOML or the command line.

The model has four material parameters (paper section 4): the contact stiffnesses
``kn`` and ``kt``, the inter-granular friction angle ``phi_g`` and the initial void
ratio ``e0``, which fixes the initial opening angle ``alpha0`` of the hexagons by
eq. (20). The grain radius ``r_g`` only sets the length scale: the response depends
on ``kn / r_g`` (a stress), ``kt / kn``, ``phi_g`` and ``alpha0`` (H3D-NOTES §4).
Three options select the conventions of H3D-NOTES: the orientation set, the
kinematic localisation (``normal`` projection, default, or ``literal`` eq. 6) and the
buckling rule (whole ``meso``-structure, default, or ``hexagon``-wise).

The shipped default set is ``data/default.toml``; it was calibrated to the features
the paper reports (H3D-NOTES §5), because the paper's Table I is not available.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import tomllib
from importlib import resources
from pathlib import Path

#: Allowed values of the string options.
LOCALISATIONS = ("normal", "literal")
BUCKLINGS = ("meso", "hexagon")
#: Renewal mechanisms: ``none`` is the published law.
RENEWALS = ("none", "turnover")
#: Parameters of the renewal, with their defaults; ``to_dict`` leaves them out while
#: ``renewal = "none"``, so that the published law's parameter dict (and every key
#: derived from it: restart keys, calibration reports) is unchanged.
RENEWAL_FIELDS = {"renewal": "none", "renewal_strain": 0.04, "renewal_load": 1.0}
#: Volumetric mechanisms (with ``turnover``): ``none`` is ``turnover`` alone.
VOLUMETRICS = ("none", "rearrangement")
#: Parameters of the volumetric mechanism, left out of ``to_dict`` while it is ``none``.
VOLUMETRIC_FIELDS = {"volumetric": "none", "rearrangement_strain": 3.5,
                     "critical_state_slope": 0.0}

#: Opening-angle domain on which eq. (20) is a bijection (H3D-NOTES §3). The lower
#: limit is the no-overlap limit of grain 2 against grains 7 and 10; the upper one
#: is the maximum of eq. (20), where d e0 / d cos(alpha0) = 0, i.e.
#: cos(alpha0) = (sqrt(7/3) - 1) / 2.
ALPHA0_MIN_DEG = 45.0
ALPHA0_MAX_DEG = math.degrees(math.acos((math.sqrt(7.0 / 3.0) - 1.0) / 2.0))

#: Upper limit of phi_g: the hexagon system (11) stays regular only below ~56 deg.
PHI_G_MAX_DEG = 55.0


def alpha0_to_e0(alpha0_deg: float) -> float:
    """Initial void ratio of the meso-structure for an opening angle, eq. (20).

    ``e0 = -(4/pi) c^3 - (6/pi) c^2 + (4/pi) c + 6/pi - 1`` with ``c = cos(alpha0)``.

    Args:
        alpha0_deg: Initial opening angle (deg), in [45, 74.71].

    Raises:
        ValueError: ``alpha0_deg`` outside the bijection domain or not finite.
    """
    a = float(alpha0_deg)
    if not (math.isfinite(a) and ALPHA0_MIN_DEG <= a <= ALPHA0_MAX_DEG):
        raise ValueError(
            f"alpha0 = {alpha0_deg!r} deg is not allowed: it must be in "
            f"[{ALPHA0_MIN_DEG:.4f}, {ALPHA0_MAX_DEG:.4f}] deg (eq. 20 is a bijection there)"
        )
    return _e0_of_alpha(math.radians(a))


def _e0_of_alpha(alpha: float) -> float:
    c = math.cos(alpha)
    return (-4.0 * c**3 - 6.0 * c**2 + 4.0 * c + 6.0) / math.pi - 1.0


#: Void-ratio domain, the image of the opening-angle domain by eq. (20):
#: [0.40509, 1.08944] (the paper rounds to 0.4 and 1.09).
E0_MIN = _e0_of_alpha(math.radians(ALPHA0_MIN_DEG))
E0_MAX = _e0_of_alpha(math.radians(ALPHA0_MAX_DEG))


def meso_volume(r_g: float, alpha0_deg: float) -> float:
    """Volume V_d12(alpha) of one meso-structure of grains of radius ``r_g`` (m^3), eq. (18)."""
    a = math.radians(alpha0_deg)
    return 32.0 * r_g**3 * math.sin(a) ** 2 * (math.cos(a) / 3.0 + 0.5)


def e0_to_alpha0(e0: float) -> float:
    """Initial opening angle (deg) for an initial void ratio, by inverting eq. (20).

    eq. (20) increases strictly with alpha0 on [45, 74.71] deg, so the inverse is
    found by bisection (to round-off) followed by one Newton correction.

    Args:
        e0: Initial void ratio, in [E0_MIN, E0_MAX] = [0.40509, 1.08944].

    Raises:
        ValueError: ``e0`` outside the domain or not finite (never clamped silently,
            H3D-NOTES §3).
    """
    e = float(e0)
    if not (math.isfinite(e) and E0_MIN <= e <= E0_MAX):
        raise ValueError(
            f"e0 = {e0!r} is not allowed: it must be in [{E0_MIN:.5f}, {E0_MAX:.5f}] "
            f"(the range where eq. 20 is a bijection, alpha0 in [45, {ALPHA0_MAX_DEG:.2f}] deg)"
        )
    lo, hi = math.radians(ALPHA0_MIN_DEG), math.radians(ALPHA0_MAX_DEG)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        if _e0_of_alpha(mid) < e:
            lo = mid
        else:
            hi = mid
    a = 0.5 * (lo + hi)
    # One Newton step removes the last bisection ulps where the slope is not small.
    c, s = math.cos(a), math.sin(a)
    slope = -s * (-12.0 * c**2 - 12.0 * c + 4.0) / math.pi
    if abs(slope) > 1e-3:
        a_new = a - (_e0_of_alpha(a) - e) / slope
        if math.radians(ALPHA0_MIN_DEG) <= a_new <= math.radians(ALPHA0_MAX_DEG):
            a = a_new
    return math.degrees(a)


def _check_finite(name: str, value, unit: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r} is not a number") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} = {value!r}{unit} is not allowed: it must be a finite number")
    return v


@dataclasses.dataclass(frozen=True)
class H3DParameters:
    """Validated parameters of the 3D-H law.

    Exactly one of ``kt`` and ``kt_over_kn`` may be given (the other is derived);
    if neither is, ``kt_over_kn = 0.5``. ``alpha0`` is derived from ``e0`` by
    inverting eq. (20).

    Attributes:
        kn: Normal contact stiffness (N/m), > 0.
        kt: Tangential contact stiffness (N/m), >= 0.
        kt_over_kn: kt / kn, >= 0.
        phi_g: Inter-granular friction angle (deg), in (0, 55].
        e0: Initial void ratio, in [0.40509, 1.08944] (eq. 20).
        r_g: Grain radius (m), > 0.
        orientations: Name of the orientation set (see
            :func:`h3d_fenicsx.law.orientations.orientation_set`), e.g. ``"default"`` or
            ``"product:8x8x8"``.
        localisation: ``"normal"`` (default, ``dl_i = (P deps P^T)_ii l_i``) or
            ``"literal"`` (eq. 6 as printed).
        buckling: ``"meso"`` (default: the whole meso-structure buckles when one of
            its contacts opens) or ``"hexagon"`` (hexagons A and B separately).
        substeps: Equal sub-steps of the kernel per load step (>= 1). Each sub-step
            is implicit (the balance row (9c) holds exactly), so 1 is converged up to
            1e-3 axial increments (``demos/report/README.md``, section 3); more only
            refine the path of the tangential forces within a step.
        renewal: ``"none"`` (default: the published law, meso-structures are only
            lost) or ``"turnover"``: the material point regains load-carrying
            meso-structures as it is sheared (``demos/report/critical_state.md``):
            the weight of the buckled ones is regained along the orientations the
            deviatoric strain increment compresses, and every living population is
            renewed at the rate ``d eps_q / renewal_strain``, by fresh meso-structures at
            the opening angle of the current void ratio (eq. 20 read at e).
        renewal_strain: gamma_t, the deviatoric strain over which a meso-structure is
            renewed (its mean life in shear; the rate of regain of the lost weight), in
            (0, 1]; used by ``turnover`` only.
        renewal_load: chi, the contact load of a reborn meso-structure (in an
            orientation whose population had buckled) as a fraction of the mean overlap
            of the living contacts, in [0, 1]; used by ``turnover`` only.
        volumetric: ``"none"`` (default) or ``"rearrangement"`` (needs ``turnover``,
            the normal projection and one sub-step): compression rearranges the
            meso-structures (they are renewed by the compressive volumetric strain as
            well, by unloaded newcomers, the more the looser the packing), the
            newcomers of every renewal are born looser the higher the force level, and
            a meso-structure's weight is removed over a range of its weakest contact's
            overlap instead of at once (``demos/report/volumetric.md``).
        rearrangement_strain: gamma_v, the compression over which a force chain
            rearranges, in units of the network's elastic strain (mean overlap / 2 r_g),
            in [0.1, 100]; used by ``rearrangement`` only.
        critical_state_slope: lambda_r, the change of the newcomers' void ratio per unit
            of ln(mean overlap / its value at 100 kPa), in [0, 0.2]: how much the
            critical state line falls with ln p; used by ``rearrangement`` only.
        alpha0: Initial opening angle (deg), derived.
    """

    kn: float
    e0: float
    phi_g: float
    r_g: float
    kt: float | None = None
    kt_over_kn: float | None = None
    orientations: str = "default"
    localisation: str = "normal"
    buckling: str = "meso"
    substeps: int = 1
    renewal: str = "none"
    renewal_strain: float = 0.04
    renewal_load: float = 1.0
    volumetric: str = "none"
    rearrangement_strain: float = 3.5
    critical_state_slope: float = 0.0
    alpha0: float = dataclasses.field(init=False)

    def __post_init__(self):
        kn = _check_finite("kn", self.kn, " N/m")
        if kn <= 0.0:
            raise ValueError(f"kn = {self.kn!r} N/m is not allowed: it must be > 0")
        if self.kt is not None and self.kt_over_kn is not None:
            kt = _check_finite("kt", self.kt, " N/m")
            ratio = _check_finite("kt_over_kn", self.kt_over_kn, "")
            if not math.isclose(kt, ratio * kn, rel_tol=1e-12, abs_tol=0.0):
                raise ValueError(
                    f"kt = {self.kt!r} N/m and kt_over_kn = {self.kt_over_kn!r} disagree "
                    f"(kn = {kn!r} N/m): give only one of them"
                )
        elif self.kt is not None:
            kt = _check_finite("kt", self.kt, " N/m")
            ratio = kt / kn
        else:
            ratio = 0.5 if self.kt_over_kn is None else self.kt_over_kn
            ratio = _check_finite("kt_over_kn", ratio, "")
            kt = ratio * kn
        if kt < 0.0 or ratio < 0.0:
            raise ValueError(
                f"kt = {kt!r} N/m (kt_over_kn = {ratio!r}) is not allowed: it must be >= 0"
            )
        phi = _check_finite("phi_g", self.phi_g, " deg")
        if not (0.0 < phi <= PHI_G_MAX_DEG):
            raise ValueError(
                f"phi_g = {self.phi_g!r} deg is not allowed: it must be in (0, {PHI_G_MAX_DEG:g}] "
                "deg (the hexagon system (11) is regular only below about 56 deg)"
            )
        r_g = _check_finite("r_g", self.r_g, " m")
        if r_g <= 0.0:
            raise ValueError(f"r_g = {self.r_g!r} m is not allowed: it must be > 0")
        e0 = _check_finite("e0", self.e0, "")
        alpha0 = e0_to_alpha0(e0)  # raises with the allowed range
        if not isinstance(self.orientations, str) or not self.orientations:
            raise ValueError(
                f"orientations = {self.orientations!r} is not allowed: it must be a set name"
            )
        from h3d_fenicsx.law.orientations import check_orientation_name

        check_orientation_name(self.orientations)  # raises listing the valid names
        if self.localisation not in LOCALISATIONS:
            raise ValueError(
                f"localisation = {self.localisation!r} is not allowed: it must be one of "
                f"{', '.join(LOCALISATIONS)}"
            )
        if self.buckling not in BUCKLINGS:
            raise ValueError(
                f"buckling = {self.buckling!r} is not allowed: it must be one of "
                f"{', '.join(BUCKLINGS)}"
            )
        if isinstance(self.substeps, bool) or not (
            isinstance(self.substeps, int) and self.substeps >= 1
        ):
            raise ValueError(
                f"substeps = {self.substeps!r} is not allowed: it must be an integer >= 1"
            )
        if self.renewal not in RENEWALS:
            raise ValueError(
                f"renewal = {self.renewal!r} is not allowed: it must be one of "
                f"{', '.join(RENEWALS)}"
            )
        gamma = _check_finite("renewal_strain", self.renewal_strain, "")
        if not (0.0 < gamma <= 1.0):
            raise ValueError(f"renewal_strain = {self.renewal_strain!r} is not allowed: it must "
                             "be in (0, 1] (a deviatoric strain)")
        chi = _check_finite("renewal_load", self.renewal_load, "")
        if not (0.0 <= chi <= 1.0):
            raise ValueError(f"renewal_load = {self.renewal_load!r} is not allowed: it must be "
                             "in [0, 1] (a fraction of the mean contact overlap)")
        if self.renewal != "none" and self.buckling != "meso":
            raise ValueError(f"renewal = {self.renewal!r} needs buckling = 'meso' (what is "
                             "regained is a whole meso-structure), not "
                             f"{self.buckling!r}")
        gam_v, lam = self._check_volumetric()
        for name, value in (("kn", kn), ("kt", kt), ("kt_over_kn", ratio), ("phi_g", phi),
                            ("r_g", r_g), ("e0", e0), ("alpha0", alpha0),
                            ("renewal_strain", gamma), ("renewal_load", chi),
                            ("rearrangement_strain", gam_v), ("critical_state_slope", lam)):
            object.__setattr__(self, name, value)

    def _check_volumetric(self) -> tuple[float, float]:
        if self.volumetric not in VOLUMETRICS:
            raise ValueError(f"volumetric = {self.volumetric!r} is not allowed: it must be one "
                             f"of {', '.join(VOLUMETRICS)}")
        gam_v = _check_finite("rearrangement_strain", self.rearrangement_strain, "")
        if not (0.1 <= gam_v <= 100.0):
            raise ValueError(f"rearrangement_strain = {self.rearrangement_strain!r} is not "
                             "allowed: it must be in [0.1, 100] (units of the network's "
                             "elastic strain)")
        lam = _check_finite("critical_state_slope", self.critical_state_slope, "")
        if not (0.0 <= lam <= 0.2):
            raise ValueError(f"critical_state_slope = {self.critical_state_slope!r} is not "
                             "allowed: it must be in [0, 0.2] (a change of void ratio per "
                             "unit of ln p)")
        if self.volumetric != "none":
            needs = (("renewal", "turnover"), ("localisation", "normal"), ("substeps", 1))
            for name, value in needs:
                if getattr(self, name) != value:
                    raise ValueError(f"volumetric = {self.volumetric!r} needs {name} = "
                                     f"{value!r}, not {getattr(self, name)!r}")
        return gam_v, lam

    # -- derived quantities ------------------------------------------------------------
    @property
    def tan_phi_g(self) -> float:
        """Friction coefficient tan(phi_g)."""
        return math.tan(math.radians(self.phi_g))

    @property
    def kn_over_r_g(self) -> float:
        """kn / r_g (Pa), the stress scale of the model."""
        return self.kn / self.r_g

    @property
    def meso_volume0(self) -> float:
        """Initial volume V_d12(alpha0) of one meso-structure (m^3), eq. (18)."""
        return meso_volume(self.r_g, self.alpha0)

    # -- construction ------------------------------------------------------------------
    @classmethod
    def from_dict(cls, data: dict, source: str = "parameters") -> H3DParameters:
        """Build from a plain dict; unknown keys are an error naming them."""
        allowed = _input_fields()
        unknown = sorted(set(data) - set(allowed))
        if unknown:
            raise ValueError(
                f"unknown key(s) in {source}: {', '.join(unknown)}; "
                f"allowed keys: {', '.join(allowed)}"
            )
        missing = [k for k in ("kn", "e0", "phi_g", "r_g") if k not in data]
        if missing:
            raise ValueError(f"missing key(s) in {source}: {', '.join(missing)}")
        return cls(**data)

    @classmethod
    def from_toml(cls, path) -> H3DParameters:
        """Load from a flat TOML file (keys as the constructor's arguments).

        A path that does not exist but names a shipped file (:func:`shipped_parameters_path`)
        loads that file.
        """
        path = shipped_parameters_path(path) or Path(path)
        if path.is_dir():
            raise ValueError(f"parameter file {str(path)!r} is a folder, not a TOML file")
        if not path.is_file():
            raise FileNotFoundError(f"parameter file {str(path)!r} does not exist")
        try:
            with path.open("rb") as f:
                data = tomllib.load(f)
        except OSError as exc:
            raise ValueError(f"parameter file {str(path)!r} cannot be read: "
                             f"{exc.strerror or exc}") from None
        except UnicodeDecodeError as exc:
            raise ValueError(f"parameter file {str(path)!r} is not valid TOML: it is not "
                             f"UTF-8 text ({exc.reason})") from None
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"parameter file {str(path)!r} is not valid TOML: {exc}") from None
        return cls.from_dict(data, source=f"parameter file {str(path)!r}")

    def with_overrides(self, **kw) -> H3DParameters:
        """A copy with some inputs changed (validated again).

        Overriding ``kt`` drops the stored ratio and vice versa; overriding ``kn``
        alone keeps ``kt_over_kn``.
        """
        unknown = sorted(set(kw) - set(_input_fields()))
        if unknown:
            raise ValueError(f"unknown parameter(s): {', '.join(unknown)}")
        data = self.to_dict()
        if "kt" in kw and "kt_over_kn" not in kw:
            data["kt_over_kn"] = None
        elif "kt" not in kw:
            data["kt"] = None
        data.update(kw)
        return type(self)(**data)

    def to_dict(self) -> dict:
        """The inputs as a plain dict (``alpha0`` excluded: it is derived; the renewal
        and volumetric parameters only when switched on, see :data:`RENEWAL_FIELDS` and
        :data:`VOLUMETRIC_FIELDS`)."""
        keys = _input_fields()
        if self.renewal == "none":
            keys = tuple(k for k in keys if k not in RENEWAL_FIELDS)
        if self.volumetric == "none":
            keys = tuple(k for k in keys if k not in VOLUMETRIC_FIELDS)
        return {k: getattr(self, k) for k in keys}


def _input_fields() -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(H3DParameters) if f.init)


def default_parameters_path() -> Path:
    """Path of the shipped default set, ``h3d_fenicsx/data/default.toml``."""
    return Path(str(resources.files("h3d_fenicsx").joinpath("data/default.toml")))


def shipped_parameters_path(path) -> Path | None:
    """The shipped parameter file that ``path`` names, when ``path`` itself does not exist.

    A bare name (``karlsruhe-fine-sand`` or ``karlsruhe-fine-sand.toml``) or a path ending
    in ``h3d_fenicsx/data/<name>.toml`` (the README's commands, run where the package is
    installed rather than in a source tree, e.g. in the image) gives the file of that name
    in the installed ``h3d_fenicsx/data/``; anything else, or a name that is not shipped,
    gives None.
    """
    p = Path(path)
    if p.exists() or not p.name:
        return None
    if len(p.parts) > 1 and tuple(p.parts[-3:-1]) != ("h3d_fenicsx", "data"):
        return None
    name = p.name if p.suffix == ".toml" else f"{p.name}.toml"
    shipped = Path(str(resources.files("h3d_fenicsx").joinpath("data", name)))
    return shipped if shipped.is_file() else None


def default_parameters() -> H3DParameters:
    """The shipped default parameter set (calibrated, see the TOML file)."""
    return H3DParameters.from_toml(default_parameters_path())


# -- command line ------------------------------------------------------------------------
_CLI = (
    # (flag, field, type, help)
    ("--kn", "kn", float, "normal contact stiffness kn (N/m)"),
    ("--kt", "kt", float, "tangential contact stiffness kt (N/m)"),
    ("--kt-over-kn", "kt_over_kn", float, "kt / kn (alternative to --kt)"),
    ("--phi-g", "phi_g", float, "inter-granular friction angle (deg)"),
    ("--e0", "e0", float, "initial void ratio (sets alpha0 by eq. 20)"),
    ("--r-g", "r_g", float, "grain radius (m)"),
    ("--orientations", "orientations", str, "orientation set name, e.g. default, product:8x8x8"),
    ("--localisation", "localisation", str, "kinematic localisation: normal | literal"),
    ("--buckling", "buckling", str, "buckling rule: meso | hexagon"),
    ("--substeps", "substeps", int, "implicit kernel sub-steps per load step"),
    ("--renewal", "renewal", str, "renewal of meso-structures: none | turnover"),
    ("--renewal-strain", "renewal_strain", float,
     "turnover: deviatoric strain over which meso-structures are renewed (gamma_t)"),
    ("--renewal-load", "renewal_load", float,
     "turnover: load of a reborn meso-structure, fraction of the mean overlap (chi)"),
    ("--volumetric", "volumetric", str, "volumetric mechanism (with turnover): none | "
     "rearrangement"),
    ("--rearrangement-strain", "rearrangement_strain", float,
     "rearrangement: compression over which a chain rearranges, in elastic strains (gamma_v)"),
    ("--critical-state-slope", "critical_state_slope", float,
     "rearrangement: newcomers' void ratio change per unit ln(force level) (lambda_r)"),
)


def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the parameter options (one spelling for every driver and demo).

    ``--params FILE`` loads a TOML file (default: the shipped set); the other
    options override single values.
    """
    g = parser.add_argument_group("3D-H parameters")
    g.add_argument("--params", metavar="FILE", default=None,
                   help="TOML parameter file (default: the shipped default set)")
    for flag, dest, typ, help_ in _CLI:
        g.add_argument(flag, dest=f"h3d_{dest}", type=typ, default=None, help=help_)
    return parser


def from_args(args: argparse.Namespace) -> H3DParameters:
    """Parameters from parsed options of :func:`add_arguments`."""
    base = H3DParameters.from_toml(args.params) if args.params else default_parameters()
    overrides = {}
    for _flag, dest, _typ, _help in _CLI:
        v = getattr(args, f"h3d_{dest}", None)
        if v is not None:
            overrides[dest] = v
    return base.with_overrides(**overrides) if overrides else base
