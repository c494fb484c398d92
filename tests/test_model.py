"""Tests of the forward model, bayes_tactile.physics.model (eqs. 1-14 of Kalayeh & Charalambides 2018).

Known answers come from the paper (section 3.1 geometry, Table 1, eq. 18) and from
docs/paper.md; every tolerance carries a comment saying where it comes from.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy import integrate

from bayes_tactile.physics import model
from bayes_tactile.physics.design import PAPER, U_OVER_H_MAX

EPS = np.finfo(float).eps
H = PAPER.H

# Table 1 of the paper: U [um], F [N], |dC| [fF].
TABLE1_U = np.array([30.0, 60.0, 90.0, 120.0, 150.0]) * 1e-6
TABLE1_F = np.array([0.9021, 1.7351, 1.5792, 3.4213, 4.2637])
TABLE1_DC = np.array([1.3710, 2.5004, 3.0618, 3.8438, 4.6920]) * 1e-15

# Eq. 18 (inverse FE analysis): C10, C01; eq. 15: mu0 = C1 - C2 = 2 (C10 + C01).
C10, C01 = 70.25e3, 39.53e3
MU0_PAPER = 2.0 * (C10 + C01)
# Section 5.2: q, gamma; eps_r = 2.48 (docs/paper.md §5, the design's value).
Q_PAPER, GAMMA_PAPER = 0.2469, -0.2720

# U/H values spanning the domain, up to a hair below its edge U/H < 0.8893.
RATIOS = [
    1e-6,
    1e-3,
    0.03,
    0.1,
    0.3,
    0.6,
    0.8,
    0.88,
    0.889,
    U_OVER_H_MAX * (1 - 1e-6),
    U_OVER_H_MAX * (1 - 1e-9),
]


def _alpha(ratio: float) -> float:
    return float(model.alpha(ratio * H, H))


# ---------------------------------------------------------------------------
# Kinematics, eqs. 1-4
# ---------------------------------------------------------------------------


def test_domain_edge_constant():
    # alpha H = 1.6718 (U/H)^0.5313 = pi/2 at the edge of the domain (docs/paper.md §10):
    # the constant must reproduce pi/2 to rounding (a few ulps of the pow) and 0.8893.
    assert 1.6718 * U_OVER_H_MAX**0.5313 == pytest.approx(math.pi / 2, rel=4 * EPS)
    assert round(U_OVER_H_MAX, 4) == 0.8893


@pytest.mark.parametrize("ratio", RATIOS)
@pytest.mark.parametrize("x_over_h", [1e-3, 0.1, 0.6, 0.7, 1.0])
def test_g_equals_quadrature_of_inverse_f(ratio, x_over_h):
    """Eq. 3: g(x2) is the integral of 1/f from 0 to x2 (docs/paper.md §1)."""
    a = _alpha(ratio)
    x2 = x_over_h * H
    # quad must beat 50 eps relative; ask for 1e-13. 1/f is analytic on [0, H] (f >= 1
    # there), so adaptive Gauss-Kronrod meets the request, and we check that it says so.
    # The closed form is a handful of ulp-accurate operations (~1e-15). Tolerance 1e-12:
    # the quadrature's 1e-13 with a factor-10 margin, still 7 orders below the ~1e-5
    # error the printed form 1 - sin(alpha H) had at U/H = 0.8893 (1 - 1e-6).
    ref, abserr = integrate.quad(
        lambda z: 1.0 / model.f(z, a, H), 0.0, x2, epsabs=0.0, epsrel=1e-13, limit=500
    )
    assert abserr <= 1e-13 * ref
    assert float(model.g(x2, a, H)) == pytest.approx(ref, rel=1e-12, abs=0.0)


@pytest.mark.parametrize("ratio", RATIOS)
def test_f_is_one_at_the_bonded_base_and_g_vanishes(ratio):
    a = _alpha(ratio)
    # cos(0) = 1 and sin(0) = 0 are exact in IEEE arithmetic, so f(0) = 1 exactly.
    assert float(model.f(0.0, a, H)) == 1.0
    assert float(model.g(0.0, a, H)) == 0.0
    assert float(model.u1(0.3e-3, 0.0, a, H)) == 0.0


@pytest.mark.parametrize("ratio", RATIOS)
def test_f_prime_vanishes_at_free_surface(ratio):
    """Traction-free top: f'(H) = alpha (tan(aH) cos(aH) - sin(aH)) = 0."""
    a = _alpha(ratio)
    # tan, cos, sin are each within ~1 ulp, so the difference of two O(1) terms is a
    # few ulps: |f'(H)| <= 8 eps alpha (factor 2 margin over 4 ulps).
    assert abs(float(model.f_prime(H, a, H))) <= 8 * EPS * a


def _five_point_derivative(fun, x, h):
    """Central 5-point stencil; truncation error h^4/30 |fun^(5)|."""
    return (fun(x - 2 * h) - 8 * fun(x - h) + 8 * fun(x + h) - fun(x + 2 * h)) / (12 * h)


@pytest.mark.parametrize("ratio", [1e-3, 0.03, 0.1, 0.3, 0.6])
@pytest.mark.parametrize("x_over_h", [0.05, 0.3, 0.6, 0.7, 0.95])
def test_incompressibility_f_times_g_prime_is_one(ratio, x_over_h):
    """Plane strain, incompressible: det F = f g' = 1 (docs/paper.md §1).

    Complex step is not available: the model casts its inputs to float. A 5-point
    stencil is used instead, with a tolerance derived from its error terms.
    """
    a = _alpha(ratio)
    x2 = x_over_h * H
    h = 1e-3 * H
    gp = _five_point_derivative(lambda z: model.g(z, a, H), x2, h)
    fx = float(model.f(x2, a, H))
    # Truncation: h^4/30 max|g^(5)|. 1/f = cos(aH) sec(a (H - x2)) and
    # sec'''' = sec (24 tan^4 + 28 tan^2 + 5), increasing on [0, pi/2), so
    # |g^(5)| <= a^4 (24 T^4 + 28 T^2 + 5) with T = tan(aH).
    T = math.tan(a * H)
    truncation = h**4 / 30 * a**4 * (24 * T**4 + 28 * T**2 + 5)
    # Rounding: each g value within 4 ulps (the quadrature test finds ~2), stencil
    # weights sum to 18, divided by 12 h.
    rounding = 18 * 4 * EPS * float(model.g(x2 + 2 * h, a, H)) / (12 * h)
    assert abs(fx * gp - 1.0) <= 2 * fx * (truncation + rounding)


@pytest.mark.parametrize("ratio", [1e-3, 0.03, 0.3, 0.6])
def test_f_prime_is_derivative_of_f(ratio):
    a = _alpha(ratio)
    x2 = np.linspace(0.05, 0.95, 7) * H
    h = 1e-3 * H
    fd = _five_point_derivative(lambda z: model.f(z, a, H), x2, h)
    # f = cos(a (H - x2)) / cos(aH): |f^(5)| <= a^5 / cos(aH); rounding: 18 * 2 ulps of
    # f (<= sec(aH)) over 12 h. Factor 2 margin.
    sec = 1.0 / math.cos(a * H)
    tol = 2 * (h**4 / 30 * a**5 * sec + 18 * 2 * EPS * sec / (12 * h))
    np.testing.assert_allclose(model.f_prime(x2, a, H), fd, rtol=0, atol=tol)


def test_top_surface_is_not_at_H_minus_U():
    """docs/paper.md §9: g(H)/H = 0.9776 at U/H = 0.03, not 0.97 (model discrepancy)."""
    a = _alpha(0.03)
    top = float(model.g(H, a, H)) / H
    # 0.9776 is printed to 4 decimals: half a unit of the last digit.
    assert abs(top - 0.9776) <= 0.5e-4
    assert top - (1 - 0.03) > 0.007
    assert float(model.u2(H, a, H)) < 0.0  # the top still moves down


def test_stretch_and_effective_length():
    a = _alpha(0.03)
    # lambda = f(H) = 1/cos(aH) and L_eff = cos(aH) L_p: algebraic identities, to rounding.
    assert float(model.stretch(a, H)) == pytest.approx(float(model.f(H, a, H)), rel=4 * EPS)
    assert float(model.L_eff(a, H, PAPER.L_p) * model.stretch(a, H)) == pytest.approx(
        PAPER.L_p, rel=4 * EPS
    )


# ---------------------------------------------------------------------------
# Electrode geometry, eqs. 13-14
# ---------------------------------------------------------------------------


def test_electrode_geometry_at_30um_matches_notes():
    """docs/paper.md §2, §3: t_e = 97.06 um, d_e = 20.58 um at U = 30 um."""
    t_e, d_e = model.electrode_geometry(30e-6, PAPER)
    # Printed to 0.01 um: half a unit of the last digit.
    assert abs(float(t_e) * 1e6 - 97.06) <= 0.005
    assert abs(float(d_e) * 1e6 - 20.58) <= 0.005
    # Eq. 13 as printed (wrong sign) gives T_e - (t_e - T_e) = 102.9 um (docs/paper.md §2).
    assert abs((2 * PAPER.T_e - float(t_e)) * 1e6 - 102.9) <= 0.05


@settings(max_examples=50)
@given(ratio=st.floats(1e-6, 0.88))
def test_electrode_thins_and_gap_widens(ratio):
    t_e, d_e = model.electrode_geometry(ratio * H, PAPER)
    assert 0 < float(t_e) < PAPER.T_e
    assert float(d_e) > PAPER.D_e


# ---------------------------------------------------------------------------
# Force, eqs. 7-10, against Table 1
# ---------------------------------------------------------------------------


def test_mu0_from_paper_constants():
    # docs/paper.md §7: 2 (C10 + C01) = 219.56 kPa (the paper states 224.02).
    assert MU0_PAPER == pytest.approx(219.56e3, abs=0.005e3)


def test_contact_force_reproduces_table1():
    """Eq. 10 with the paper's C10, C01 against Table 1's forces.

    C10 and C01 came from a finite-element inverse analysis (eq. 18), not from a fit
    of eq. 10, so eq. 10's relative residuals against Table 1 are up to ~9% (8.7% at
    120 um). Tolerance 10%: that spread plus a small margin. The 90 um point
    (1.5792 N, below the 60 um force, docs/paper.md §8) is 50% off and must fail it.
    """
    F = model.contact_force(TABLE1_U, MU0_PAPER, PAPER)
    rel = F / TABLE1_F - 1.0
    good = np.array([True, True, False, True, True])
    assert np.all(np.abs(rel[good]) <= 0.10), rel
    assert abs(rel[2]) > 0.10, rel
    # 2.5792 N would sit on the trend (docs/paper.md §8).
    assert abs(float(F[2]) / 2.5792 - 1.0) <= 0.10


def test_force_per_mu0_is_linear_factor():
    K = model.force_per_mu0(TABLE1_U, PAPER)
    # contact_force = mu0 * K: one multiplication, exact to 1 ulp.
    np.testing.assert_allclose(
        model.contact_force(TABLE1_U, MU0_PAPER, PAPER), MU0_PAPER * K, rtol=2 * EPS, atol=0
    )


@settings(max_examples=60)
@given(
    r1=st.floats(1e-6, 0.8, exclude_max=True),
    r2=st.floats(1e-6, 0.8, exclude_max=True),
)
def test_force_grows_with_indentation(r1, r2):
    lo, hi = sorted((r1, r2))
    # Resolve only differences the arithmetic can see: F is computed to ~1e-15
    # relative and dF/dU U/F is O(1), so U steps below 1e-9 relative are noise.
    if hi - lo <= 1e-9 * hi:
        return
    F = model.contact_force(np.array([lo, hi]) * H, MU0_PAPER, PAPER)
    assert F[1] > F[0] > 0


# ---------------------------------------------------------------------------
# Capacitance, eq. 12, against Table 1
# ---------------------------------------------------------------------------


def test_capacitance_change_is_negative_and_matches_table1():
    """docs/paper.md §4, §5: C - C0 < 0; |dC| matches Table 1 with q = 0.2469, eps_r = 2.48.

    The paper's q, gamma are a two-parameter least-squares fit to these five points;
    the residuals of that fit are 'a few per cent' (docs/paper.md §5), the largest 6.2%
    at 60 um. Tolerance 7%: the largest residual plus the effect of the 4-digit
    rounding of q, gamma and the 3-digit eps_r (< 0.5%).
    """
    assert PAPER.eps_r == 2.48
    dC = model.capacitance_change(TABLE1_U, Q_PAPER, GAMMA_PAPER, PAPER)
    assert np.all(dC < 0)
    rel = -dC / TABLE1_DC - 1.0
    assert np.all(np.abs(rel) <= 0.07), rel
    # The tolerance can fail: with eps_r = 1 instead of 2.48 nothing matches.
    import dataclasses

    vacuum = dataclasses.replace(PAPER, eps_r=1.0)
    rel_vac = -model.capacitance_change(TABLE1_U, Q_PAPER, GAMMA_PAPER, vacuum) / TABLE1_DC - 1
    assert np.all(np.abs(rel_vac) > 0.07)


def test_capacitance_basis_factorisation():
    plate, log_ratio = model.capacitance_basis(TABLE1_U, PAPER)
    t_e, d_e = model.electrode_geometry(TABLE1_U, PAPER)
    # Eq. 12 written out by hand; a few operations, each 1 ulp: rtol 1e-13.
    expected = (
        Q_PAPER
        * PAPER.eps_r
        * model.EPS_0
        * PAPER.w_e
        * (t_e / d_e - PAPER.T_e / PAPER.D_e)
        * (TABLE1_U / PAPER.D_e) ** GAMMA_PAPER
    )
    np.testing.assert_allclose(
        model.capacitance_change(TABLE1_U, Q_PAPER, GAMMA_PAPER, PAPER), expected, rtol=1e-13
    )
    assert np.all(plate < 0)
    np.testing.assert_allclose(log_ratio, np.log(TABLE1_U / PAPER.D_e), rtol=0, atol=0)


# ---------------------------------------------------------------------------
# Vectorisation, broadcasting, domain
# ---------------------------------------------------------------------------

_valid_ratio = st.floats(1e-9, U_OVER_H_MAX, exclude_max=True)


@settings(max_examples=40)
@given(ratios=st.lists(_valid_ratio, min_size=1, max_size=8))
def test_vectorised_equals_elementwise(ratios):
    U = np.array(ratios) * H
    F = model.contact_force(U, MU0_PAPER, PAPER)
    dC = model.capacitance_change(U, Q_PAPER, GAMMA_PAPER, PAPER)
    t_e, d_e = model.electrode_geometry(U, PAPER)
    assert F.shape == dC.shape == t_e.shape == d_e.shape == U.shape
    for i, u in enumerate(U):
        # numpy's SIMD array loops for sin/cos/tan/log may differ from the scalar
        # path by an ulp or two; amplified by a few operations: rtol 1e-13.
        np.testing.assert_allclose(F[i], model.contact_force(u, MU0_PAPER, PAPER), rtol=1e-13)
        te_i, de_i = model.electrode_geometry(u, PAPER)
        # Eq. 12's t_e/d_e - T_e/D_e cancels at small U: an ulp of either ratio is a
        # relative error of dC larger by their ratio to the difference (its condition).
        plate = PAPER.T_e / PAPER.D_e
        condition = max(1.0, plate / abs(te_i / de_i - plate))
        np.testing.assert_allclose(
            dC[i],
            model.capacitance_change(u, Q_PAPER, GAMMA_PAPER, PAPER),
            rtol=1e-13 * condition,
        )
        np.testing.assert_allclose(t_e[i], te_i, rtol=1e-13)
        np.testing.assert_allclose(d_e[i], de_i, rtol=1e-13)


@settings(max_examples=30)
@given(
    walkers=st.integers(1, 5),
    ratios=st.lists(_valid_ratio, min_size=1, max_size=6),
    seed=st.integers(0, 2**32 - 1),
)
def test_broadcasting_walkers_against_data(walkers, ratios, seed):
    rng = np.random.default_rng(seed)
    U = np.array(ratios) * H
    n = U.size
    mu0 = rng.uniform(1e4, 1e6, size=(walkers, 1))
    q = rng.uniform(0.01, 5.0, size=(walkers, 1))
    gamma = rng.uniform(-1.0, 1.0, size=(walkers, 1))
    F = model.contact_force(U, mu0, PAPER)
    dC = model.capacitance_change(U, q, gamma, PAPER)
    assert F.shape == (walkers, n)
    assert dC.shape == (walkers, n)
    for w in range(walkers):
        # Same arithmetic on the same values, only the loop layout differs: rtol 1e-13.
        np.testing.assert_allclose(F[w], model.contact_force(U, mu0[w, 0], PAPER), rtol=1e-13)
        np.testing.assert_allclose(
            dC[w], model.capacitance_change(U, q[w, 0], gamma[w, 0], PAPER), rtol=1e-13
        )


@settings(max_examples=60)
@given(ratio=_valid_ratio)
@example(ratio=float(np.nextafter(U_OVER_H_MAX, 0.0)))
@example(ratio=U_OVER_H_MAX * (1 - 1e-12))
def test_outputs_finite_everywhere_in_domain(ratio):
    """A sampler must never see NaN inside the domain (docs/paper.md §10)."""
    U = ratio * H
    if not model.in_domain(U, H):  # ratio*H/H may round across the edge
        return
    values = [
        model.contact_force(U, MU0_PAPER, PAPER),
        model.capacitance_change(U, Q_PAPER, GAMMA_PAPER, PAPER),
        *model.electrode_geometry(U, PAPER),
        *model.capacitance_basis(U, PAPER),
    ]
    assert all(np.isfinite(v) for v in values)


_CHECKED = {
    "force_per_mu0": lambda U: model.force_per_mu0(U, PAPER),
    "contact_force": lambda U: model.contact_force(U, MU0_PAPER, PAPER),
    "electrode_geometry": lambda U: model.electrode_geometry(U, PAPER),
    "capacitance_basis": lambda U: model.capacitance_basis(U, PAPER),
    "capacitance_change": lambda U: model.capacitance_change(U, Q_PAPER, GAMMA_PAPER, PAPER),
}

_invalid_ratio = st.one_of(
    st.floats(max_value=0.0, allow_nan=False),
    st.floats(min_value=U_OVER_H_MAX, allow_nan=False),
    st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -0.0, U_OVER_H_MAX]),
)


def _assert_domain_message(err: ValueError, bad: float) -> None:
    message = str(err)
    assert message.startswith(f"U = {bad!r} m ")  # names the input and its value ...
    assert "0 < U < 0.8893 H" in message  # ... and the valid range
    assert f"{U_OVER_H_MAX * H:.6g} m" in message


@pytest.mark.parametrize("name", sorted(_CHECKED))
@settings(max_examples=25)
@given(bad=_invalid_ratio, good=st.lists(_valid_ratio, max_size=3))
def test_invalid_displacements_raise(name, bad, good):
    fun = _CHECKED[name]
    with pytest.raises(ValueError) as info:
        fun(bad * H)
    _assert_domain_message(info.value, bad * H)
    # One bad value among good ones is refused too, whatever its position.
    with pytest.raises(ValueError) as info:
        fun(np.array([*good, bad, *good]) * H)
    _assert_domain_message(info.value, bad * H)


@settings(max_examples=60)
@given(ratios=st.lists(st.one_of(_valid_ratio, _invalid_ratio), min_size=1, max_size=6))
def test_in_domain_mask_agrees_with_refusal(ratios):
    U = np.array(ratios) * H
    mask = model.in_domain(U, H)
    assert mask.shape == U.shape
    for u, ok in zip(U, mask, strict=True):
        if ok:
            assert np.isfinite(model.contact_force(u, MU0_PAPER, PAPER))
        else:
            with pytest.raises(ValueError):
                model.contact_force(u, MU0_PAPER, PAPER)
    if mask.all():
        model.check_displacement(U, H)
    else:
        with pytest.raises(ValueError):
            model.check_displacement(U, H)


def test_check_displacement_names_custom_input():
    with pytest.raises(ValueError, match=r"^U_obs = -1e-05 m .*0 < U_obs < 0\.8893 H"):
        model.check_displacement(-1e-5, H, name="U_obs")


# ---------------------------------------------------------------------------
# Imports: the numerical core must not need plotting or HDF5
# ---------------------------------------------------------------------------


def test_core_imports_without_matplotlib_and_h5py(tmp_path):
    repo = Path(__file__).resolve().parents[1]
    script = textwrap.dedent(
        """
        import sys

        BLOCKED = {"matplotlib", "h5py"}

        class Blocker:
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in BLOCKED:
                    raise ImportError(f"blocked for this test: {name}")
                return None

        sys.meta_path.insert(0, Blocker())
        for name in BLOCKED:
            try:
                __import__(name)
            except ImportError:
                pass
            else:
                raise SystemExit(f"the blocker let {name} through")

        import bayes_tactile.physics.model
        import bayes_tactile.physics.design
        import bayes_tactile.data.csv_reader
        import bayes_tactile.data.design_checks
        import bayes_tactile.inference.baseline

        leaked = sorted(m for m in sys.modules if m.split(".")[0] in BLOCKED)
        assert not leaked, leaked
        print(bayes_tactile.physics.model.__file__)
        """
    )
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1", "PYTHONPATH": str(repo)}
    proc = subprocess.run(
        [sys.executable, "-c", script],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert Path(proc.stdout.strip()) == repo / "bayes_tactile" / "physics" / "model.py"
