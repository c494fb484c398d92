"""Tests of the finite-element reference, bayes_tactile.physics.fe (the ``fe`` extra).

Every check is against something known exactly: the second derivative of the strain
energy (finite differences), scikit-fem's own assembly, homogeneous deformations
with closed forms (the patch test), the thin-layer limit of a flat punch on a bonded
incompressible layer, and the plane-strain reduction of Mooney-Rivlin to mu0 alone.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

fe = pytest.importorskip(
    "bayes_tactile.physics.fe",
    reason="the finite-element tests need the fe extra (pip install 'bayes_tactile[fe]')",
    exc_type=ImportError,
)

from bayes_tactile.physics import paper  # noqa: E402
from bayes_tactile.physics.design import PAPER  # noqa: E402

MATERIAL = fe.Material(paper.VALUES["C1"], paper.VALUES["C2"])


def _thin_layer_ratios(contact: str, lp_over_h: tuple[float, ...], coefficient: float):
    """FE force over the lubrication limit ``coefficient mu0 U L_p^3 / H^3`` (times w_p)."""
    ratios = []
    for ratio in lp_over_h:
        design = dataclasses.replace(PAPER, L_p=ratio * PAPER.H)
        U = 1e-5 * PAPER.H
        curve = fe.solve_indentation(
            design,
            MATERIAL,
            [U],
            contact=contact,
            level=1,
            corner_radius=0.0,
            length=design.L_p + 6 * PAPER.H,
        )
        ratios.append(curve.force[0] / (coefficient * MATERIAL.mu0 * U * ratio**3 * design.w_p))
    return ratios


def test_tangent_is_the_derivative_of_the_stress():
    rng = np.random.default_rng(3)
    F = np.eye(2)[:, :, None, None] + 0.2 * rng.normal(size=(2, 2, 3, 1))
    p = rng.normal(size=(3, 1)) * MATERIAL.mu0
    _, A = fe.stress_and_tangent(F, p, MATERIAL)
    h = 1e-6
    for k in range(2):
        for l in range(2):
            step = np.zeros_like(F)
            step[k, l] = h
            up = fe.stress_and_tangent(F + step, p, MATERIAL)[0]
            down = fe.stress_and_tangent(F - step, p, MATERIAL)[0]
            # Central differences: truncation O(h^2 |A'''|) ~ 1e-12 relative, round-off
            # eps |P| / h ~ 1e-10 relative; 1e-7 leaves three orders for either.
            np.testing.assert_allclose(
                (up - down) / (2 * h), A[:, :, k, l], rtol=0, atol=1e-7 * np.abs(A).max()
            )


def test_reference_configuration_is_stress_free():
    P, _ = fe.stress_and_tangent(np.eye(2)[:, :, None], np.zeros(1), MATERIAL)
    assert np.abs(P).max() < 1e-10 * MATERIAL.mu0


def test_vectorised_tangent_equals_scikit_fem_assembly():
    from skfem import asm

    fem = fe.build_mesh(PAPER, level=1)
    problem = fe._Problem(fem, MATERIAL)
    rng = np.random.default_rng(0)
    x = 1e-2 * rng.normal(size=problem.nu + problem.np)
    _, _, A, _ = problem.fields(x)
    ours = problem.tangent_uu(A)
    theirs = asm(fe._k_uu, fem.basis_u, A=A)
    # The same sums in another order: round-off only.
    assert abs(ours - theirs).max() <= 1e-12 * abs(theirs).max()


@pytest.mark.parametrize("C2", [paper.VALUES["C2"], 0.0, -0.5 * paper.VALUES["C1"]])
def test_patch_test_large_strain_uniaxial_compression(C2):
    # Plane-strain uniaxial compression of an incompressible Mooney-Rivlin block:
    # lambda1 = 1 / lambda, and W = (C10 + C01)(I1 - 3) = mu0 / 2 (I1 - 3) in plane
    # strain, so P22 = mu0 (lambda - lambda^-3) whatever the split of mu0 into C1, C2.
    mu0 = MATERIAL.mu0
    material = fe.Material(mu0 + C2, C2)
    lam = np.array([0.95, 0.8, 0.6])
    P22 = fe.solve_homogeneous(material, lam)
    # The homogeneous field is in the element space: exact to Newton's tolerance.
    np.testing.assert_allclose(P22, mu0 * (lam - lam**-3), rtol=1e-9)


def test_confined_compression_small_strain_is_the_p_wave_modulus():
    # Uniaxial strain eps of a compressible solid: sigma = (kappa + 4 mu / 3) eps.
    material = fe.Material(MATERIAL.C1, MATERIAL.C2, bulk=50.0 * MATERIAL.mu0)
    eps = 1e-5
    P22 = fe.solve_homogeneous(material, [1.0 - eps], confined=True)
    # Geometric and material nonlinearity enter at O(eps) relative: 1e-4 is 10 eps.
    np.testing.assert_allclose(P22, -(material.bulk + 4 * material.mu0 / 3) * eps, rtol=1e-4)


def test_thin_layer_limit_of_the_bonded_punch():
    # A rigid punch bonded to a thin incompressible layer bonded to its base (the
    # lubrication limit, L_p >> H): the pressure is parabolic, p'' = -12 mu U / H^3,
    # so F / w_p = 8 mu0 U L_p^3 / H^3. The layer's free edges add O(H / L_p):
    # extrapolated linearly in H / L_p from L_p / H = 10 and 20, the ratio must be 1.
    ratios = _thin_layer_ratios("bonded", (10.0, 20.0), 8.0)
    limit = 2 * ratios[1] - ratios[0]
    assert ratios[0] > ratios[1] > 1.0
    # The O((H / L_p)^2) remainder at L_p / H = 10-20 and the level-1 mesh: 2 %.
    assert abs(limit - 1.0) < 0.02, ratios


def test_force_depends_on_mu0_alone_in_the_incompressible_limit():
    # Plane strain and J = 1 make I1 = I2: the force, like eq. 10, sees C1 - C2 only.
    # The mixed elements hold J = 1 in the mean over each element's pressure space,
    # not pointwise, so a shift of C1 and C2 by the same amount changes the force by
    # the discrete incompressibility error alone, which falls under refinement.
    U = [60e-6]
    split = fe.Material(MATERIAL.C1 + 50e3, MATERIAL.C2 + 50e3)
    change = []
    for level in (1, 2):
        a = fe.solve_indentation(PAPER, MATERIAL, U, contact="bonded", level=level)
        b = fe.solve_indentation(PAPER, split, U, contact="bonded", level=level)
        change.append(abs(b.force[0] / a.force[0] - 1.0))
    assert change[1] < change[0] < 2e-3, change


DEPTHS = np.arange(30.0, 151.0, 30.0) * 1e-6


@pytest.fixture(scope="module")
def frictionless():
    """The frictionless punch on the paper's sensor, level 1, with its contact states."""
    return fe._solve(
        PAPER,
        MATERIAL,
        DEPTHS,
        contact="frictionless",
        level=1,
        corner_radius=None,
        length_over_H=10.0,
        length=None,
        max_step_over_H=0.03,
        tol=1e-9,
        max_iter=25,
        fem=None,
        base="bonded",
    )


def test_frictionless_force_lies_below_the_bonded_force(frictionless):
    # The two bounding interfaces: a punch that lets the layer slide carries less.
    curve = frictionless[0]
    bonded = fe.solve_indentation(PAPER, MATERIAL, DEPTHS, contact="bonded", level=1)
    assert curve.contact == "frictionless"
    assert np.all(curve.force > 0.0)
    assert np.all(curve.force < bonded.force), (curve.force, bonded.force)


def test_frictionless_contact_conditions_hold_at_every_depth(frictionless):
    curve, problem, surface, states = frictionless
    for depth, (x, active) in zip(curve.U / PAPER.H, states, strict=True):
        r = problem.residual(x)
        x1 = surface.X1 + x[surface.u1]
        rise, slope, _ = surface.sliding_face(x1)
        above = x[surface.u2] - (rise - depth)
        f2 = r[surface.u2]
        scale = np.max(np.abs(f2))
        # Nodes in contact lie on the punch's face (Newton's round-off, 1e-12 U)...
        assert np.max(np.abs(above[active])) <= 1e-11 * depth
        # ... and the punch pushes on every one of them: no tensile reaction beyond
        # the active set's tolerance (1e-5 of the largest reaction).
        assert np.all(f2[active] <= 1e-5 * scale)
        # No free node inside the punch (beyond the set's tolerance of 1e-8 H).
        assert np.all(above[~active] <= 1e-8)
        # Frictionless: the reaction is normal to the face, r1 + rise' r2 = 0 at every
        # node in contact off the symmetry plane, to Newton's tolerance (1e-9 of the
        # reactions' norm; 1e-7 of the largest leaves two orders).
        sliding = active & (surface.X1 > 0.0)
        tangential = r[surface.u1[sliding]] + slope[sliding] * f2[sliding]
        assert np.max(np.abs(tangential)) <= 1e-7 * scale
        # The material slides outward under the punch.
        assert np.all(x1[active & (surface.X1 > 0.0)] > surface.X1[active & (surface.X1 > 0.0)])


def test_wide_frictionless_punch_on_rollers_is_uniform_compression():
    # A frictionless punch wider than the layer (L_p = 3 H over a layer H wide) on a
    # base on rollers: plane-strain uniaxial compression, homogeneous, in the element
    # space, so exact to Newton's tolerance: P22 = mu0 (lambda - lambda^-3) and the
    # force 2 w_p H |P22| for the half layer of width H.
    from skfem import Basis, ElementQuad1, ElementQuad2, ElementVector, MeshQuad

    design = dataclasses.replace(PAPER, L_p=3.0 * PAPER.H)
    mesh = MeshQuad.init_tensor(np.linspace(0.0, 1.0, 3), np.linspace(0.0, 1.0, 3))
    basis_u = Basis(mesh, ElementVector(ElementQuad2()), intorder=4)
    fem = fe.FEMesh(1, PAPER.H, mesh, basis_u, basis_u.with_element(ElementQuad1()))
    U = np.array([0.05, 0.15, 0.3]) * PAPER.H
    curve = fe.solve_indentation(
        design, MATERIAL, U, contact="frictionless", base="frictionless", fem=fem
    )
    lam = 1.0 - U / PAPER.H
    exact = 2.0 * design.w_p * PAPER.H * MATERIAL.mu0 * (lam**-3 - lam)
    np.testing.assert_allclose(curve.force, exact, rtol=1e-8)
    # The top slides out to x1 = H / lambda at the layer's edge.
    np.testing.assert_allclose(curve.contact_edge, PAPER.H / lam, rtol=1e-9)


def test_thin_layer_limit_of_the_frictionless_punch():
    # A frictionless rigid punch on a thin incompressible layer bonded to its base
    # (lubrication limit, L_p >> H): the flow under the punch is half a Poiseuille
    # profile, flux -p' H^3 / (3 mu) = U x, so p = 3 mu U (L_p^2 - x^2) / (2 H^3) and
    # F / w_p = 2 mu0 U L_p^3 / H^3, a quarter of the bonded punch's. The edge adds a
    # series in H / L_p: from L_p / H = 10, 20, 40, Richardson's extrapolation with
    # the observed order (as mesh_convergence) must give 1.
    ratios = _thin_layer_ratios("frictionless", (10.0, 20.0, 40.0), 2.0)
    d1, d2 = ratios[0] - ratios[1], ratios[1] - ratios[2]
    assert d1 > d2 > 0.0, ratios
    order = np.log2(d1 / d2)
    limit = ratios[2] - d2 / (2.0**order - 1.0)
    # The level-1 mesh and the next term of the series: 2 %, as for the bonded punch.
    assert abs(limit - 1.0) < 0.02, (ratios, limit)


def test_bad_options_are_refused():
    with pytest.raises(ValueError, match="contact"):
        fe.solve_indentation(PAPER, MATERIAL, [30e-6], contact="sliding")
    with pytest.raises(ValueError, match="base"):
        fe.solve_indentation(PAPER, MATERIAL, [30e-6], base="glued")
    with pytest.raises(ValueError, match="ascending"):
        fe.solve_indentation(PAPER, MATERIAL, [60e-6, 30e-6])
    with pytest.raises(ValueError, match="shear modulus"):
        fe.Material(1e3, 2e3)


def test_mesh_study_falls_back_to_two_meshes_when_the_finest_fails(monkeypatch):
    # The study's construction from given level forces: levels 1 and 2 converge,
    # level 4 raises the solver's error; the study is the finer force with the
    # difference of the two as its error, no extrapolation and no order.
    forces = {1: np.array([1.0, 5.054]), 2: np.array([0.9, 4.845])}

    def solve(design, material, U, *, level, **options):
        if level not in forces:
            raise RuntimeError("Newton stalled")
        nan = np.full(2, np.nan)
        return fe.FECurve(
            U=np.asarray(U),
            force=forces[level],
            t_e=nan,
            d_e=nan,
            u_points=np.full((2, 3, 2), np.nan),
            contact_edge=nan,
            newton=(1, 1),
            contact="frictionless",
            level=level,
            elements=level,
            dofs=level,
            corner_radius=0.0,
            bulk_over_mu0=float("inf"),
        )

    monkeypatch.setattr(fe, "solve_indentation", solve)
    study = fe.mesh_convergence(PAPER, MATERIAL, [1e-5, 2e-5], level=1, contact="frictionless")
    assert study.levels == (1, 2)
    assert study.finest.level == 2
    assert "mesh level 4" in study.failure and "Newton stalled" in study.failure
    np.testing.assert_array_equal(study.forces, [forces[1], forces[2]])
    np.testing.assert_allclose(study.error, [0.1, 0.209], rtol=1e-12)
    assert np.all(np.isnan(study.extrapolated)) and np.all(np.isnan(study.order))
    # A coarser mesh that fails is the study's error.
    del forces[2]
    with pytest.raises(RuntimeError, match="Newton stalled"):
        fe.mesh_convergence(PAPER, MATERIAL, [1e-5, 2e-5], level=1, contact="frictionless")
