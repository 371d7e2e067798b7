"""The 3D-H law at its thresholds: contacts at, and within 1e-12 2 r_g of, zero overlap.

The rules tested (H3D-NOTES §4, the conventions; the band of the opening criterion is
the code's, documented in :mod:`h3d_fenicsx.law.h3d`):

* opening (buckling) — H3D-NOTES §4: "a meso-structure buckles, for good, as soon as one
  of its contacts opens (a normal force would become <= 0, i.e. d_i >= 2 r_g); from then
  on its forces are zero and it is not updated. Option: buckle hexagon A or B
  separately." The notes leave the point N = 0 itself open to two readings: read
  literally (N <= 0) the stress-free initial state, whose contacts all touch at exactly
  d = 2 r_g, would buckle at its first step, which the notes' own "a test starts from that
  state" and "no sliding or buckling at the end of isotropic compression" exclude. The
  code's rule (h3d.py): a contact opens when its overlap ``2 r_g - d`` falls strictly
  below ``-event_tol 2 r_g`` (``event_tol = 1e-12`` by default); a contact at exactly zero
  overlap, or within the band, is closed and carries its (linear) contact force. That is
  what is tested here, on the overlap at the end of the (only) sub-step;
* event mode (h3d.py): the buckled set of ``state0`` stays frozen, a hexagon that would
  open is only flagged and keeps following the contact law; otherwise it buckles in the
  step, carries no force and adds no stiffness;
* Coulomb (H3D-NOTES §1-2): ``|T1| <= tan(phi_g) N1``, else the contact slides on the
  cone with ``xi`` the sign of the elastic trial (so a contact in tension, N1 < 0, whose
  cone is empty, slides).

States are built by hand with one meso-structure (a one-orientation set, the helpers of
``test_law_hand_values``), so that each contact's overlap at the end of the step is
known exactly: for a zero step, the stored sin and cos of the opening angles are those
the kernel recomputes from eq. (8) (``s = l / (2 d)``, ``c = sqrt(1 - s^2)``) and l1 is
chosen so that ``d_n = l1 - 2 d c`` (eq. 8 along n) is exactly the designed ``2 r_g -
delta`` in floating point. The precondition checks below read the overlaps back from the
end state (eq. 8), so a design that missed its target fails loudly instead of testing
something else. Every case runs in both Numba kernels: the fast kernel of the normal
projection and the general one (normal projection and literal eq. 6).
"""

import math

import numpy as np
import pytest
from test_law_hand_values import (
    ALPHA0,
    CASES,
    FRAMES,
    KN,
    KT,
    MU,
    PAR,
    TR,
    d_for_l1,
    hand_stress,
    hexagon_step,
    localise,
    make_state,
    one_meso,
    read_state,
    run,
    to_mandel,
)

from h3d_fenicsx.law import layout as K

#: Overlaps 2 r_g - d are multiples of ulp(2 r_g) near 2 r_g (the subtraction is exact).
ULP = math.ulp(TR)
#: The default band of the opening criterion (H3DMaterial's event_tol).
TOL = 1e-12
#: A band of about 1e-12 whose edge -EDGE_TOL 2 r_g is itself an overlap the state can
#: hold exactly (5534 ulps), so that the strictness of the criterion can be tested; the
#: default band's edge (-6e-16, not a multiple of ulp(2 r_g) = 1.08e-19) cannot be hit.
EDGE_TOL = 5534 * ULP / TR
#: Opening angle of the loaded ("heavy") hexagon that shares l1 with the one tested: its
#: overlaps are then about 3e-3 2 r_g, far from every threshold.
ALPHA_HEAVY = math.radians(49.8)
#: Overlap of the loaded contact 1 (3) when contact 2 (4) is the one tested.
LOADED = 2e-4 * TR


def on_grid(x):
    """``x`` rounded to a multiple of ulp(2 r_g): an overlap a state can hold exactly."""
    return round(x / ULP) * ULP


def kernel_sin_cos(d, lt):
    """sin and cos of the opening angle as the kernel's sub-step recomputes them, eq. (8)."""
    s = 0.5 * lt * (1.0 / d)
    return s, math.sqrt(1.0 - s * s)


def exact_l1(delta_n, d, c):
    """l1 with ``2 r_g - (l1 - 2 d c) == delta_n`` in floating point, or None."""
    target = TR - delta_n
    y = 2.0 * d * c
    l1 = target + y
    for _ in range(4):
        got = l1 - y
        if got == target:
            return l1
        l1 = math.nextafter(l1, math.inf if got < target else -math.inf)
    return None


def test_band_edge_is_exact():
    # the design tools themselves: the edge band is hit exactly, the default one is not
    assert TR - (TR + EDGE_TOL * TR) == -EDGE_TOL * TR
    assert on_grid(EDGE_TOL * TR) == EDGE_TOL * TR
    assert on_grid(TOL * TR) != TOL * TR
    assert abs(EDGE_TOL / TOL - 1.0) < 1e-5


# -- design of one hexagon (A or B) in a zero step -------------------------------------------
def light_hexagon(role, delta):
    """A hexagon balanced in a zero step with one contact at the overlap ``delta``.

    ``role = "n"``: contact 2 (4), along n, at ``delta``; contact 1 (3) loaded (overlap
    2e-4 2 r_g), T = (N2 - N1 cos) / (1 + sin) from (9c), |T| = 0.36 N1: elastic.
    ``role = "x"``: contact 1 (3) at ``delta``; with ``delta >= 0`` T = 0 (elastic) and
    N2 = N1 cos; with ``delta < 0`` the cone is empty: the stored T is a trial force
    outside it (negative, so xi = -1) and the hexagon is balanced on the cone, T' = -tan
    (phi_g) N1 > 0, N2 = N1 (cos - tan(phi_g) (1 + sin)) > 0 (contact 2 closed).

    Returns ``(l1, lt, (d, s, c, t_stored), (delta_1, delta_2), slides)``, the overlaps
    exact in floating point.
    """
    d = TR - LOADED if role == "n" else TR - delta
    lt = 2.0 * d * math.sin(ALPHA0)
    for _ in range(16):  # nudge lt until an exact l1 exists (half the cases at once)
        s, c = kernel_sin_cos(d, lt)
        n1 = KN * (TR - d)
        slides = role == "x" and delta < 0.0
        if role == "n":
            delta_n, t = delta, (KN * delta - n1 * c) / (1.0 + s)
        elif not slides:
            delta_n, t = on_grid(delta * c), 0.0
        else:
            delta_n = on_grid((n1 * c - MU * KN * delta * (1.0 + s)) / KN)
            t = -1e-6 * MU * KN * TR
        l1 = exact_l1(delta_n, d, c)
        if l1 is not None:
            return l1, lt, (d, s, c, t), (TR - d, delta_n), slides
        lt = math.nextafter(lt, math.inf)
    raise AssertionError("no exact design")


def heavy_hexagon(l1):
    """The other hexagon of the meso-structure: balanced with T = 0 at 49.8 deg."""
    d = d_for_l1(l1, ALPHA_HEAVY)
    lt = 2.0 * d * math.sin(ALPHA_HEAVY)
    s, c = kernel_sin_cos(d, lt)
    return lt, (d, s, c, 0.0)


def state_of(l1, lt_a, hex_a, lt_b, hex_b, status=0):
    """One-meso state (``make_state``: the kernel derives sin, cos from it); and the hand
    model's start ``(br, (d, alpha, T) A, (d, alpha, T) B, eps_v)``."""
    br = np.array([l1, lt_a, lt_b])
    hand = []
    for d, s, c, t in (hex_a, hex_b):
        hand.append((d, math.atan2(s, c), t))
    s0 = make_state(br, hand[0], hand[1], status=status)
    return s0, (br, hand[0], hand[1], 0.0)


def band_case(contact, delta):
    """Zero-step state with contact ``contact`` (1-4) at the overlap ``delta`` (exact).

    Returns ``(state0, hand start, overlaps of contacts 1-4, light hexagon slides)``.
    """
    role = "x" if contact in (1, 3) else "n"
    l1, lt, light, ov_light, slides = light_hexagon(role, delta)
    lt_h, heavy = heavy_hexagon(l1)
    ov_heavy = (TR - heavy[0], TR - (l1 - 2.0 * heavy[0] * heavy[2]))
    if contact in (1, 2):
        s0, hand = state_of(l1, lt, light, lt_h, heavy)
        ov = ov_light + ov_heavy
    else:
        s0, hand = state_of(l1, lt_h, heavy, lt, light)
        ov = ov_heavy + ov_light
    return s0, hand, np.array(ov), slides


def end_overlaps(s1):
    """Overlaps 2 r_g - d_i of contacts 1-4 in a one-meso state, eqs. (8), (A2)."""
    m = s1[0, K.NX:K.NX + K.NFIELDS]
    ca = kernel_sin_cos(m[K.D1], m[K.L2])[1]
    cb = kernel_sin_cos(m[K.D3], m[K.L3])[1]
    return np.array([TR - m[K.D1], TR - (m[K.L1] - 2.0 * m[K.D1] * ca),
                     TR - m[K.D3], TR - (m[K.L1] - 2.0 * m[K.D3] * cb)])


# -- expected regime (the rule) and the hand tangent ----------------------------------------
def opens(delta, event_tol):
    """The code's opening rule: overlap strictly below ``-event_tol 2 r_g``."""
    return delta < -event_tol * TR


def hexagons_opened(contact, is_open, buckling):
    """(A, B) opened by an opening of ``contact``: the meso-structure or its hexagon."""
    if not is_open:
        return False, False
    if buckling == "meso":
        return True, True
    return contact in (1, 2), contact in (3, 4)


def hand_tangent(frame, start, deps, literal, alive, h=3e-7):
    """Central differences of the hand stress (eqs. 6, 8, 9c, A2, 16, 17) at ``deps``.

    Only the ``alive`` hexagons carry stress (a buckled one is not integrated). Asserts
    that every perturbed step is elastic for them (xi = 0): the branch is smooth there.
    """
    br, ha, hb, eps_v = start

    def stress(e):
        ln = localise(br, frame, e, literal)
        hexes = []
        for live, hx, lt in ((alive[0], ha, ln[1]), (alive[1], hb, ln[2])):
            if live:
                x, a, t, xi = hexagon_step(ln[0], lt, *hx)
                assert xi == 0.0
                hexes.append((x, a, t))
            else:
                hexes.append(hx)
        return hand_stress(frame, ln[0], hexes[0], hexes[1], eps_v - e[:3].sum(), alive)

    fd = np.zeros((6, 6))
    for q in range(6):
        dp, dm = deps.copy(), deps.copy()
        dp[q] += h
        dm[q] -= h
        fd[:, q] = (stress(dp) - stress(dm)) / (2.0 * h)
    return fd


def check_regime(mat, s1, opened, event_mode, slide_ab):
    """Status bits, fractions and pending events of a one-meso end state ``s1``."""
    st = read_state(s1)[3]
    bits = (K.FLAG_A, K.FLAG_B) if event_mode else (K.BUCKLED_A, K.BUCKLED_B)
    want = (bits[0] if opened[0] else 0) | (bits[1] if opened[1] else 0)
    other = (K.BUCKLED_A | K.BUCKLED_B) if event_mode else (K.FLAG_A | K.FLAG_B)
    assert st & (bits[0] | bits[1]) == want
    assert st & other == 0
    alive = (True, True) if event_mode else (not opened[0], not opened[1])
    sliding = (slide_ab[0] and alive[0], slide_ab[1] and alive[1])
    assert bool(st & K.SLIDE_A) == sliding[0] and bool(st & K.SLIDE_B) == sliding[1]
    q = mat.quantities(s1)
    n_open = int(opened[0]) + int(opened[1])
    # one meso-structure of weight 1: fractions are 0, 1/2 (one hexagon) or 1
    assert q["flagged_fraction"][0] == (1.0 if event_mode and n_open else 0.0)
    assert q["buckled_fraction"][0] == (0.0 if event_mode else 0.5 * n_open)
    assert q["sliding_fraction"][0] == (1.0 if any(sliding) else 0.0)
    assert mat.pending_events(s1)[0] == (1 if event_mode and n_open else 0)
    return alive


def check_tangent(tg, stress, frame, start, deps, literal, alive, smooth):
    """The tangent tells the branch: zero once buckled, else the live hexagons' one.

    ``smooth``: the live hexagons are elastic near ``deps`` (their stress is smooth), so
    the tangent equals central differences of the hand stress; otherwise (a live hexagon
    at N ~ 0, on the edge of its Coulomb cone) it must at least differ from the tangent
    of the loaded hexagon alone by that hexagon's stiffness.
    """
    if not any(alive):
        assert np.all(tg == 0.0) and np.all(stress == 0.0)
        return
    scale = np.abs(tg).max()
    heavy_only = (alive[0] and start[1][0] < TR - 1e-3 * TR,
                  alive[1] and start[2][0] < TR - 1e-3 * TR)
    if smooth or heavy_only == alive:
        fd = hand_tangent(frame, start, deps, literal, alive)
        # h = 3e-7 against overlaps >= 2e-4: truncation ~1e-9 of C, rounding of the
        # bisection (1 ulp of d) over 2h ~1e-10; 1e-7 leaves room, while a missing or
        # extra hexagon changes C by O(1) of max|C|
        assert np.abs(tg - fd).max() < 1e-7 * scale
    else:
        fd = hand_tangent(frame, start, deps, literal, heavy_only)
        assert np.abs(tg - fd).max() > 0.1 * scale


# -- a contact at, and within 1e-12 2 r_g of, zero overlap ------------------------------------
#: Designed overlaps, in units of 2 r_g: closed on the tension side inside the band
#: ("inside", -0.5e-12), exactly touching, compressed by 0.5e-12, open beyond the band
#: ("outside", -1.5e-12).
BAND = {"compressed": 0.5e-12, "zero": 0.0, "inside": -0.5e-12, "outside": -1.5e-12}


@pytest.mark.parametrize("where", list(BAND))
@pytest.mark.parametrize("contact", [1, 2, 3, 4])
@pytest.mark.parametrize("buckling", ["meso", "hexagon"])
@pytest.mark.parametrize("event_mode", [True, False])
@pytest.mark.parametrize("localisation, general", CASES)
def test_contact_near_zero_overlap(where, contact, buckling, event_mode, localisation,
                                   general):
    """Zero step, one contact at ``BAND[where] 2 r_g``: open iff below ``-1e-12 2 r_g``.

    Rule (h3d.py, reading H3D-NOTES §4 "a normal force would become <= 0" with the band
    ``event_tol = 1e-12``): the contact opens iff ``2 r_g - d < -event_tol 2 r_g``, so an
    exactly touching contact, one compressed by 0.5e-12 and one stretched by 0.5e-12 (of
    2 r_g) are closed, one stretched by 1.5e-12 is open; once open "its forces are zero
    and it is not updated" (whole meso-structure, or its hexagon with ``hexagon``
    buckling), unless in event mode (flagged only, following the contact law).
    Coulomb: a contact 1 (3) in tension slides (the cone |T| <= tan(phi_g) N is empty).
    """
    delta = on_grid(BAND[where] * TR)
    mat = one_meso("identity", PAR.with_overrides(localisation=localisation,
                                                  buckling=buckling), event_mode=event_mode)
    mat._general_kernel = general
    s0, start, ov, slides = band_case(contact, delta)
    deps = np.zeros(6)
    stress, tg, s1 = run(mat, s0, deps, tangent=True)
    is_open = opens(delta, TOL)
    opened = hexagons_opened(contact, is_open, buckling)
    alive = (True, True) if event_mode else (not opened[0], not opened[1])
    # precondition: the live hexagons end where designed, bit for bit
    got = end_overlaps(s1)
    for h in (0, 1):
        if alive[h]:
            np.testing.assert_array_equal(got[2 * h:2 * h + 2], ov[2 * h:2 * h + 2])
    assert ov[contact - 1] == delta
    # the other contacts are closed (the other contact of a stress-free hexagon, too, at 0)
    assert np.all(np.delete(ov, contact - 1) >= 0.25 * abs(delta))
    light_a = contact in (1, 2)
    alive = check_regime(mat, s1, opened, event_mode, (slides and light_a,
                                                       slides and not light_a))
    check_tangent(tg, stress, "identity", start, deps, localisation == "literal", alive,
                  smooth=contact in (2, 4))
    # the normal forces of the end state (meso_state, eq. A2) are those of the design
    ms = mat.meso_state(s1)
    for i in range(4):
        live = alive[0] if i < 2 else alive[1]
        assert ms[f"n{i + 1}"][0, 0] == (KN * ov[i] if live else 0.0)


@pytest.mark.parametrize("contact", [1, 2, 3, 4])
@pytest.mark.parametrize("event_mode", [True, False])
@pytest.mark.parametrize("localisation, general", CASES)
def test_contact_at_the_band_edge(contact, event_mode, localisation, general):
    """The criterion is strict: at exactly ``-event_tol 2 r_g`` the contact is closed.

    Rule (h3d.py): open iff ``2 r_g - d < -event_tol 2 r_g``. With a band of 5534 ulps of
    2 r_g (``EDGE_TOL``, 1e-12 to within 4.2e-6) the edge is an overlap the state holds exactly:
    at the edge and one ulp inside it (1.8e-16 of 2 r_g) the contact is closed, one ulp
    beyond it open.
    """
    for ulps, want in ((-1, False), (0, False), (1, True)):
        delta = -EDGE_TOL * TR - ulps * ULP
        mat = one_meso("identity", PAR.with_overrides(localisation=localisation,
                                                      buckling="hexagon"),
                       event_mode=event_mode, event_tol=EDGE_TOL)
        mat._general_kernel = general
        s0, _, ov, slides = band_case(contact, delta)
        _, _, s1 = run(mat, s0, np.zeros(6))
        assert ov[contact - 1] == delta
        if not want or event_mode:
            assert end_overlaps(s1)[contact - 1] == delta  # precondition
        opened = hexagons_opened(contact, want, "hexagon")
        light_a = contact in (1, 2)
        check_regime(mat, s1, opened, event_mode, (slides and light_a, slides and not light_a))


@pytest.mark.parametrize("contact", [1, 2, 3, 4])
@pytest.mark.parametrize("localisation, general", CASES)
def test_without_band_zero_overlap_is_contact(contact, localisation, general):
    """``event_tol = 0``: exactly zero overlap is still contact, one ulp of tension opens.

    Rule (h3d.py): open iff ``2 r_g - d < -event_tol 2 r_g`` = -0: strict, so d = 2 r_g
    (N = 0) is closed. This is where the code departs from the literal "N <= 0" of
    H3D-NOTES §4 (see the module docstring).
    """
    for delta, want in ((0.0, False), (-ULP, True), (ULP, False)):
        mat = one_meso("identity", PAR.with_overrides(localisation=localisation,
                                                      buckling="hexagon"),
                       event_mode=False, event_tol=0.0)
        mat._general_kernel = general
        s0, _, ov, slides = band_case(contact, delta)
        _, _, s1 = run(mat, s0, np.zeros(6))
        assert ov[contact - 1] == delta
        if not want:
            assert end_overlaps(s1)[contact - 1] == delta
        light_a = contact in (1, 2)
        check_regime(mat, s1, hexagons_opened(contact, want, "hexagon"), False,
                     (slides and light_a, slides and not light_a))


# -- a zero step from the stress-free state ---------------------------------------------------
def stress_free():
    """The stress-free meso-structure (H3D-NOTES §4: d = 2 r_g, alpha = alpha0, T = 0)
    with all four overlaps exactly zero (d2 = d4 = l1 - 2 d cos = 2 r_g bit for bit)."""
    lt = 2.0 * TR * math.sin(ALPHA0)
    for _ in range(16):
        s, c = kernel_sin_cos(TR, lt)
        l1 = exact_l1(0.0, TR, c)
        if l1 is not None:
            hexagon = (TR, s, c, 0.0)
            return state_of(l1, lt, hexagon, lt, hexagon)
        lt = math.nextafter(lt, math.inf)
    raise AssertionError("no exact design")


#: Compressive directions (tension positive, Mandel) along which the stress-free state
#: loads elastically in the hand model (checked): isotropic, and a turned triaxial one.
DIRECTIONS = [np.array([-1.0, -1.0, -1.0, 0.0, 0.0, 0.0]),
              np.array([-1.0, -0.6, -0.8, 0.1, -0.05, 0.08])]


@pytest.mark.parametrize("event_tol", [TOL, 0.0])
@pytest.mark.parametrize("buckling", ["meso", "hexagon"])
@pytest.mark.parametrize("event_mode", [True, False])
@pytest.mark.parametrize("localisation, general", CASES)
def test_zero_step_from_the_stress_free_state(event_tol, buckling, event_mode, localisation,
                                              general):
    """A zero step from the stress-free state changes nothing and flags nothing.

    Rules: H3D-NOTES §4 "Initial state: stress-free meso-structures at d = 2 r_g, alpha =
    alpha0 [...] A test starts from that state", and the opening rule of the code (open
    iff ``2 r_g - d < -event_tol 2 r_g``, so the four exactly touching contacts stay
    closed, even with ``event_tol = 0``); Coulomb ``|T| <= tan(phi_g) N`` holds with T = N
    = 0, so nothing slides. The stress is exactly zero, the state is returned unchanged,
    and the tangent is the elastic one of all four contacts: along compressive directions
    (elastic in the hand model) it equals one-sided differences of the hand stress,
    which is homogeneous of degree one there.
    """
    mat = one_meso("turned", PAR.with_overrides(localisation=localisation, buckling=buckling),
                   event_mode=event_mode, event_tol=event_tol)
    mat._general_kernel = general
    s0, start = stress_free()
    assert np.all(end_overlaps(s0) == 0.0)
    stress, tg, s1 = run(mat, s0, np.zeros(6), tangent=True)
    assert np.all(stress == 0.0)
    np.testing.assert_array_equal(s1, s0)  # nothing moved, status 0: no flag, no slide
    check_regime(mat, s1, (False, False), event_mode, (False, False))
    literal = localisation == "literal"
    scale = np.abs(tg).max()
    br, ha, hb, _ = start
    h = 1e-9
    for v in DIRECTIONS:
        e = h * v
        ln = localise(br, "turned", e, literal)
        a1, b1 = hexagon_step(ln[0], ln[1], *ha), hexagon_step(ln[0], ln[2], *hb)
        assert a1[3] == 0.0 and b1[3] == 0.0  # elastic in the hand model
        one_sided = hand_stress("turned", ln[0], a1[:3], b1[:3], -e[:3].sum()) / h
        # second-order terms ~h of the first; the bisection's last ulp of d over h 1e-7
        assert np.abs(tg @ v - one_sided).max() < 1e-6 * scale


@pytest.mark.parametrize("e0", [0.43, 0.53, 0.63])
def test_zero_step_from_the_material_initial_state_opens_nothing(e0):
    """The package's own initial state (``initial_state``): its contacts 2 and 4 touch to
    round-off of eq. (8) (at e0 = 0.43 both at -1 ulp of 2 r_g, in tension by 1.8e-16
    2 r_g; at 0.63 at +2 ulps), well inside the band of the opening rule (open iff
    ``2 r_g - d < -1e-12 2 r_g``), so a zero step flags and buckles nothing, in both
    kernels, and leaves a stress of round-off only. (With ``event_tol = 0`` the
    e0 = 0.43 state would open at once: the reason for the band.)
    """
    for localisation, general in CASES:
        mat = one_meso("turned", PAR.with_overrides(localisation=localisation, e0=e0))
        mat._general_kernel = general
        s0 = mat.initial_state(1)
        assert np.abs(end_overlaps(s0)).max() <= 4 * ULP
        stress, _, s1 = run(mat, s0, np.zeros(6))
        bits = K.FLAG_A | K.FLAG_B | K.BUCKLED_A | K.BUCKLED_B
        assert read_state(s1)[3] & bits == 0
        # forces of kn 4 ulps over V0 ~ (2 r_g)^3: stress ~1e-15 kn / (2 r_g)
        assert np.abs(stress).max() < 1e-13 * KN / TR


@pytest.mark.parametrize("e0", [0.43, 0.53, 0.63, 0.75, 0.95])
def test_zero_step_from_the_material_initial_state_slides_nothing(e0):
    """Coulomb (H3D-NOTES §1-2, ``|T1| <= tan(phi_g) N1``) holds with T = N = 0: a zero
    step from the stress-free initial state must stay on the elastic branch (no sliding
    bit, sliding fraction 0). The state stores no angle: the kernel derives sin and cos
    from the branch and the distance (eq. 8) the same way at the start and at the end of
    a step, so a zero step reproduces them to the bit (with stored angles, e0 = 0.43 and
    0.63 failed here, 1 ulp apart, and the tangent was the sliding one)."""
    for localisation, general in CASES:
        mat = one_meso("turned", PAR.with_overrides(localisation=localisation, e0=e0))
        mat._general_kernel = general
        _, _, s1 = run(mat, mat.initial_state(1), np.zeros(6))
        assert read_state(s1)[3] == 0
        assert mat.quantities(s1)["sliding_fraction"][0] == 0.0


# -- the threshold approached by a strain step, from both sides -------------------------------
def approach_case(contact, start_delta, end_delta, frame):
    """A start state with contact 2 (4) at ``start_delta`` and an elastic step that takes
    it to ``end_delta`` (inverse design, as ``design_step`` of test_law_hand_values).

    End state: the tested hexagon turns by +1e-5 rad with d' from (9c), ``N2' = N1' cos'
    + T' (1 + sin') = kn end_delta``, T' = T + kt d sin(alpha' - alpha) (elastic); the
    other turns by -1e-5 at the same l1' (:func:`d_for_l1`). The local strain is
    ``E_ii = l_i'/l_i - 1`` (no local shear, so both localisations agree) and
    ``deps = P^T E P``. Returns ``(state0, hand start, deps)``.
    """
    s0, start, _, _ = band_case(contact, on_grid(start_delta))
    br, ha, hb, _ = start
    light, heavy = (ha, hb) if contact == 2 else (hb, ha)
    d, a, t = light
    a_n = a + 1e-5
    t_n = t + KT * d * math.sin(a_n - a)
    n1 = (KN * end_delta - t_n * (1.0 + math.sin(a_n))) / math.cos(a_n)
    d_n = TR - n1 / KN
    l1 = TR - end_delta + 2.0 * d_n * math.cos(a_n)
    lt = 2.0 * d_n * math.sin(a_n)
    dh, ah, th = heavy
    ah_n = ah - 1e-5
    th_n = th + KT * dh * math.sin(ah_n - ah)
    lh = 2.0 * d_for_l1(l1, ah_n, t=th_n) * math.sin(ah_n)
    ln = np.array([l1, lt, lh]) if contact == 2 else np.array([l1, lh, lt])
    p = FRAMES[frame]
    deps = to_mandel(p.T @ np.diag(ln / br - 1.0) @ p)
    return s0, start, deps


@pytest.mark.parametrize("side", ["above", "below"])
@pytest.mark.parametrize("where", ["inside", "outside"])
@pytest.mark.parametrize("contact", [2, 4])
@pytest.mark.parametrize("event_mode", [True, False])
@pytest.mark.parametrize("localisation, general", CASES)
def test_threshold_approached_by_a_step(side, where, contact, event_mode, localisation,
                                        general):
    """A step ends with contact 2 (4) at -0.5e-12 or -1.5e-12 2 r_g, from +-1e-6 2 r_g.

    Rule (H3D-NOTES §4 with the band of h3d.py): the opening criterion ``2 r_g - d <
    -event_tol 2 r_g`` is evaluated on the overlap at the end of the sub-step, whatever
    the side it comes from (the start state, from below, is a hand-built unflagged state
    in tension): -0.5e-12 is closed, -1.5e-12 open (the hexagon buckles, carries no force
    and adds no stiffness; in event mode it is flagged and keeps following the contact
    law). The tangent tells the branch: central differences of the hand stress of the
    hexagons still alive (the step is elastic and the contact law linear through zero,
    so the hand stress is smooth there).
    """
    start_delta = 1e-6 * TR if side == "above" else -1e-6 * TR
    end_delta = BAND[where] * TR
    mat = one_meso("turned", PAR.with_overrides(localisation=localisation,
                                                buckling="hexagon"), event_mode=event_mode)
    mat._general_kernel = general
    s0, start, deps = approach_case(contact, start_delta, end_delta, "turned")
    stress, tg, s1 = run(mat, s0, deps, tangent=True)
    opened = hexagons_opened(contact, opens(end_delta, TOL), "hexagon")
    alive = (True, True) if event_mode else (not opened[0], not opened[1])
    got = end_overlaps(s1)
    if alive[0 if contact == 2 else 1]:
        # precondition: Newton stops within 1e-14 2 r_g (BALANCE_TOL) of the designed
        # end; the rounding of l' is ~1e-16 2 r_g: the end is 1e-13 close, 5e-13 from the
        # band edge
        assert abs(got[contact - 1] - end_delta) < 1e-13 * TR
    others = [i for i in range(4) if i != contact - 1 and alive[i // 2]]
    assert np.all(got[others] > 1e-4 * TR)
    alive = check_regime(mat, s1, opened, event_mode, (False, False))
    check_tangent(tg, stress, "turned", start, deps, localisation == "literal", alive,
                  smooth=True)
