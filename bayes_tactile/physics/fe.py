"""A finite-element reference of the indentation problem (needs the ``fe`` extra).

The boundary-value problem of the paper's section 4.1 (Fig. 6), solved openly with
scikit-fem: a plane-strain layer ``H x L`` (``L >= 10 H``), bonded at ``x2 = 0``,
symmetric about ``x1 = 0``, pressed by a rigid flat punch of half-width ``L_p`` to
prescribed depths ``U`` (displacement control, load steps, Newton's method).

Formulation
-----------
* Total Lagrangian, finite strain. The layer is a two-term Mooney-Rivlin solid in
  Abaqus's form (the paper's eq. 15: ``C10 = C1 / 2``, ``C01 = -C2 / 2``),
  ``W = C10 (I1b - 3) + C01 (I2b - 3) + p (J - 1) - p^2 / (2 kappa)`` with the
  isochoric invariants ``I1b = J^(-2/3) I1``, ``I2b = J^(-4/3) I2`` of the plane-strain
  ``F = diag(F_2D, 1)``. ``kappa = inf`` (the default) is exact incompressibility, the
  model of eqs. 1-10; a finite ``kappa`` is the slight compressibility Abaqus/Explicit
  needs, its effect shown by :func:`solve_indentation` with ``bulk_over_mu0``.
* Mixed displacement-pressure elements: biquadratic displacement, bilinear pressure
  (Q2-Q1 Taylor-Hood, inf-sup stable: no volumetric locking).
* The tangent is the exact second derivative of ``W`` (Newton converges
  quadratically; ``tests/test_fe.py`` checks it against finite differences).

Punch contact
-------------
The two bounding cases are solved (``contact``); the paper's own FE model took the
frictionless one (its section 4.1):

* **bonded**, the stiffer bound: the material under the punch sticks to it,
  ``u = (0, -U)`` on the reference surface ``0 <= X1 <= L_p``. The rounded corner of
  radius ``r`` (Fig. 6; the paper gives no radius, default ``H / 20``) is
  approximated by prescribing the punch's profile on the reference surface: on
  ``L_p - r < X1 <= L_p`` the surface is pushed down by
  ``U - r + sqrt(r^2 - (X1 - L_p + r)^2)`` where that is positive and left free
  elsewhere (no material rolls onto the corner, no contact beyond ``L_p``).
* **frictionless**: contact in the current configuration, no tangential traction.
  A top node in contact lies on the punch's face, ``u2 = rise(X1 + u1) - U`` with
  ``u1`` free; the constraint is linearised and ``u2`` eliminated in each Newton
  iteration, so its reaction is normal to the face. The face is the flat, the
  corner's circle up to 45 degrees, and its 45-degree tangent beyond (a chamfer:
  its slope stays bounded, so Newton converges on the nodes that slide around the
  corner; a punch with a vertical side has no face beyond ``L_p``, and the material
  that climbs the chamfer past ``L_p`` makes this force an upper estimate of that
  punch's frictionless force: :attr:`FECurve.contact_edge` says how far it climbs).
  The contact set is found by an active set over the load steps: each step starts
  from the last step's set; Newton's method with the set fixed; then the nodes the
  punch pulls are freed and the free nodes inside the punch added, until the set
  stops changing. Newton's tangent includes the face's curvature (the corner's nodes
  converge linearly without it); a step that stalls with it (an indefinite tangent)
  is solved again without it, and one that still does not settle is halved.

Both edges are singular (stick next to free surface; a set that moves by whole
nodes), so the force converges slowly and irregularly under refinement; the error
is estimated from three meshes by :func:`mesh_convergence`, not assumed.

Outputs
-------
The force on the punch, ``F = 2 w_p R``, from the consistent nodal reactions ``R``
(per unit width, half model) of the residual; the displacement at the electrode and
pillar corners of Fig. 5, and the electrode thickness and gap of eqs. 13-14 measured
from the FE field (``t_e`` at the electrode's inner face, ``d_e`` between the pillar's
face and the electrode's inner face at height ``S_b``). The electrodes and pillar are
taken to be of the layer's material, as in the analytical model.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayes_tactile.physics.design import SensorDesign

try:
    from skfem import (
        Basis,
        BilinearForm,
        ElementQuad1,
        ElementQuad2,
        ElementVector,
        LinearForm,
        MeshQuad,
        asm,
    )
except ImportError as error:  # pragma: no cover - exercised only without the extra
    raise ImportError(
        "the finite-element model needs scikit-fem: pip install 'bayes_tactile[fe]'"
    ) from error

from scipy.sparse import bmat, coo_matrix
from scipy.sparse.linalg import spsolve

__all__ = [
    "Contact",
    "FEMesh",
    "FECurve",
    "Material",
    "build_mesh",
    "solve_indentation",
    "solve_homogeneous",
    "mesh_convergence",
    "MeshStudy",
    "stress_and_tangent",
    "DEFAULT_LEVEL",
    "CONTACTS",
]

Contact = Literal["bonded", "frictionless"]
#: The punch-layer interfaces solved, the two bounding cases (module docstring).
CONTACTS: tuple[Contact, ...] = ("bonded", "frictionless")
Array = NDArray[np.float64]
Index = NDArray[np.intp]
Mask = NDArray[np.bool_]

#: The mesh level the model-check uses: its force is within 0.1 % of the
#: Richardson-extrapolated force on the paper's sensor (benchmarks/RESULTS.md).
DEFAULT_LEVEL = 2


@dataclasses.dataclass(frozen=True)
class Material:
    """Two-term Mooney-Rivlin constants in the package's convention (eq. 15), Pa.

    ``C10 = C1 / 2``, ``C01 = -C2 / 2``; the initial shear modulus is
    ``mu0 = C1 - C2 = 2 (C10 + C01)``. ``bulk`` is the bulk modulus ``kappa``
    (``inf``: incompressible).
    """

    C1: float
    C2: float
    bulk: float = math.inf

    @property
    def mu0(self) -> float:
        """Initial shear modulus ``C1 - C2``, Pa."""
        return self.C1 - self.C2

    def __post_init__(self) -> None:
        if not (self.mu0 > 0.0 and math.isfinite(self.mu0)):
            raise ValueError(
                f"C1 - C2 = {self.mu0!r} Pa: the initial shear modulus must be positive"
            )
        if not self.bulk > 0.0:
            raise ValueError(f"bulk = {self.bulk!r} Pa: must be positive (inf: incompressible)")


# --------------------------------------------------------------------------- material


def _cofactor(F: Array) -> Array:
    """``J F^-T`` of the in-plane 2x2 deformation gradient (shape (2, 2, ...))."""
    return np.array([[F[1, 1], -F[1, 0]], [-F[0, 1], F[0, 0]]])


# d cof_ij / d F_kl: a constant tensor in 2-D.
_DCOF = np.zeros((2, 2, 2, 2))
_DCOF[0, 0, 1, 1] = 1.0
_DCOF[1, 1, 0, 0] = 1.0
_DCOF[0, 1, 1, 0] = -1.0
_DCOF[1, 0, 0, 1] = -1.0
_I2 = np.eye(2)


def _energy_derivatives(a: Array, J: Array, C10: float, C01: float) -> tuple[Array, ...]:
    """``W_iso(a, J)`` with ``a = F:F`` (2-D) and its first and second derivatives.

    Plane strain (``F33 = 1``): ``I1 = a + 1``, ``I2 = J^2 + a``, so
    ``W_iso = C10 (J^(-2/3) (a + 1) - 3) + C01 (J^(-4/3) a + J^(2/3) - 3)``.
    Returns ``W, W_a, W_J, W_aJ, W_JJ`` (``W_aa = 0``).
    """
    W = C10 * (J ** (-2 / 3) * (a + 1.0) - 3.0) + C01 * (J ** (-4 / 3) * a + J ** (2 / 3) - 3.0)
    W_a = C10 * J ** (-2 / 3) + C01 * J ** (-4 / 3)
    W_J = -(2 / 3) * C10 * J ** (-5 / 3) * (a + 1.0) + C01 * (
        -(4 / 3) * J ** (-7 / 3) * a + (2 / 3) * J ** (-1 / 3)
    )
    W_aJ = -(2 / 3) * C10 * J ** (-5 / 3) - (4 / 3) * C01 * J ** (-7 / 3)
    W_JJ = (10 / 9) * C10 * J ** (-8 / 3) * (a + 1.0) + C01 * (
        (28 / 9) * J ** (-10 / 3) * a - (2 / 9) * J ** (-4 / 3)
    )
    return W, W_a, W_J, W_aJ, W_JJ


def stress_and_tangent(F: Array, p: Array, material: Material) -> tuple[Array, Array]:
    """First Piola-Kirchhoff stress ``P = dW/dF`` and ``A = d^2 W / dF dF`` (in-plane).

    Parameters
    ----------
    F : ndarray, shape (2, 2, ...)
        In-plane deformation gradient.
    p : ndarray, shape (...)
        Pressure field of the mixed formulation, Pa.
    material : Material

    Returns
    -------
    P : ndarray, shape (2, 2, ...), Pa
    A : ndarray, shape (2, 2, 2, 2, ...), Pa
    """
    C10 = 0.5 * material.C1
    C01 = -0.5 * material.C2
    a = np.einsum("ij...,ij...->...", F, F)
    J = F[0, 0] * F[1, 1] - F[0, 1] * F[1, 0]
    cof = _cofactor(F)
    _, W_a, W_J, W_aJ, W_JJ = _energy_derivatives(a, J, C10, C01)
    W_J = W_J + p
    P = 2.0 * W_a * F + W_J * cof
    eye4 = np.einsum("ik,jl->ijkl", _I2, _I2)
    A = (
        2.0 * W_a * eye4[..., None, None]
        + 2.0
        * W_aJ
        * (np.einsum("ij...,kl...->ijkl...", F, cof) + np.einsum("ij...,kl...->ijkl...", cof, F))
        + W_JJ * np.einsum("ij...,kl...->ijkl...", cof, cof)
        + W_J * _DCOF[..., None, None]
    )
    return P, A


# --------------------------------------------------------------------------- mesh


def _graded(a: float, b: float, n: int, beta: float) -> Array:
    """``n + 1`` points on ``[a, b]``, geometrically graded toward ``b`` (``beta > 0``).

    The mapping is fixed and the parameter uniform, so doubling ``n`` halves every
    element: a mesh family for Richardson extrapolation.
    """
    xi = np.linspace(0.0, 1.0, n + 1)
    if beta == 0.0:
        return a + (b - a) * xi
    s = np.expm1(beta * (1.0 - xi)) / np.expm1(beta)
    return b - (b - a) * s


@dataclasses.dataclass(frozen=True)
class FEMesh:
    """A graded Q2 mesh of the half layer and its bases.

    Attributes
    ----------
    level : int
        Refinement level; doubling it halves every element.
    length : float, metres
        Half-length ``L`` of the modelled layer.
    mesh, basis_u, basis_p :
        The mesh in units of ``H`` and its displacement and pressure bases.
    """

    level: int
    length: float
    mesh: MeshQuad
    basis_u: Basis
    basis_p: Basis

    @property
    def elements(self) -> int:
        """Number of elements."""
        return int(self.mesh.nelements)

    @property
    def dofs(self) -> int:
        """Displacement plus pressure unknowns."""
        return int(self.basis_u.N + self.basis_p.N)


def build_mesh(
    design: SensorDesign,
    level: int = DEFAULT_LEVEL,
    length_over_H: float = 10.0,
    length: float | None = None,
) -> FEMesh:
    """A tensor-product mesh of ``[0, L] x [0, H]``, graded toward the punch edge and the top.

    Level ``k`` has ``6k`` elements under the punch (graded toward ``L_p``), ``8k``
    from ``L_p`` to ``L`` (graded toward ``L_p``) and ``4k`` through the thickness
    (graded toward the top). ``L = max(length_over_H H, L_p + 8 H)`` unless given.
    """
    if level < 1:
        raise ValueError(f"level = {level!r}: the mesh level is a positive integer")
    H, L_p = design.H, design.L_p
    L = length if length is not None else max(length_over_H * H, L_p + 8.0 * H)
    if not L > L_p:
        raise ValueError(f"layer half-length {L!r} m must exceed the punch half-width {L_p!r} m")
    # Coordinates in units of H (and stresses in units of mu0, see _Problem): the
    # tangent's blocks are then of one order and the factorisation accurate.
    lp, ll = L_p / H, L / H
    under = _graded(0.0, lp, 6 * level, 2.0)
    outside = lp + ll - _graded(lp, ll, 8 * level, 4.0)[::-1]
    x = np.concatenate([under, outside[1:]])
    y = _graded(0.0, 1.0, 4 * level, 1.5)
    mesh = MeshQuad.init_tensor(x, y)
    basis_u = Basis(mesh, ElementVector(ElementQuad2()), intorder=4)
    basis_p = basis_u.with_element(ElementQuad1())
    return FEMesh(level=level, length=float(L), mesh=mesh, basis_u=basis_u, basis_p=basis_p)


# --------------------------------------------------------------------------- forms


@BilinearForm
def _k_uu(du, v, w):
    return np.einsum("ijkl...,kl...,ij...->...", w["A"], du.grad, v.grad)


@BilinearForm
def _k_up(dp, v, w):
    # rows: displacement test v; columns: pressure trial dp.
    return np.einsum("ij...,ij...->...", w["cof"], v.grad) * dp


@LinearForm
def _r_u(v, w):
    return np.einsum("ij...,ij...->...", w["P"], v.grad)


@LinearForm
def _r_p(q, w):
    return w["g"] * q


@BilinearForm
def _mass(dp, q, w):
    return dp * q


class _Problem:
    """The discrete residual and tangent of the mixed problem on one mesh."""

    def __init__(self, fem: FEMesh, material: Material):
        self.fem = fem
        # Stresses in units of mu0 (lengths are in units of H on the mesh).
        mu0 = material.mu0
        self.material = Material(material.C1 / mu0, material.C2 / mu0, material.bulk / mu0)
        material = self.material
        bu = fem.basis_u
        # Gradients of every local displacement shape function at the quadrature
        # points, (n_local, 2, 2, elements, points), and the global dof of each.
        self.grads = np.stack([phi[0].grad for phi in bu.basis])
        self.rows = np.broadcast_to(
            bu.element_dofs[:, None, :], self.grads.shape[:1] * 2 + bu.element_dofs.shape[1:]
        )
        self.cols = np.swapaxes(self.rows, 0, 1)
        self.nu = fem.basis_u.N
        self.np = fem.basis_p.N
        inv_bulk = 0.0 if math.isinf(material.bulk) else 1.0 / material.bulk
        self.M_pp = asm(_mass, fem.basis_p) * inv_bulk
        self.inv_bulk = inv_bulk

    def fields(self, x: Array) -> tuple[Array, Array, Array, Array]:
        bu, bp = self.fem.basis_u, self.fem.basis_p
        u = bu.interpolate(x[: self.nu])
        p = np.asarray(bp.interpolate(x[self.nu :]))
        F = u.grad + _I2[:, :, None, None]
        P, A = stress_and_tangent(F, p, self.material)
        J = F[0, 0] * F[1, 1] - F[0, 1] * F[1, 0]
        return F, P, A, J - 1.0 - p * self.inv_bulk

    def residual_and_tangent(self, x: Array):
        bu, bp = self.fem.basis_u, self.fem.basis_p
        F, P, A, g = self.fields(x)
        cof = _cofactor(F)
        r = np.concatenate([asm(_r_u, bu, P=P), asm(_r_p, bp, g=g)])
        K_uu = self.tangent_uu(A)
        K_up = asm(_k_up, bp, bu, cof=cof)
        K = bmat([[K_uu, K_up], [K_up.T, -self.M_pp]], format="csr")
        return r, K

    def tangent_uu(self, A: Array) -> Array:
        """The displacement block ``int grad v : A : grad du`` over all elements at once.

        The same integral as scikit-fem's ``asm`` of the bilinear form ``_k_uu`` (the
        test suite compares them), contracted for every pair of local shape
        functions in one ``einsum`` rather than pair by pair.
        """
        G = self.grads
        AG = np.einsum("ijkleq,bkleq->bijeq", A, G)
        local = np.einsum("aijeq,bijeq,eq->abe", G, AG, self.fem.basis_u.dx)
        n = self.nu
        return coo_matrix(
            (local.ravel(), (self.rows.ravel(), self.cols.ravel())), shape=(n, n)
        ).tocsr()

    def residual(self, x: Array) -> Array:
        bu, bp = self.fem.basis_u, self.fem.basis_p
        _, P, _, g = self.fields(x)
        return np.concatenate([asm(_r_u, bu, P=P), asm(_r_p, bp, g=g)])


def _newton(
    problem: _Problem,
    x: Array,
    fixed: NDArray[np.intp],
    values: Array,
    *,
    tol: float,
    max_iter: int,
) -> tuple[Array, int]:
    """Newton's method from the converged state ``x`` to the Dirichlet values ``values``.

    The first iteration is the consistent linearised predictor: the increment of the
    prescribed values enters the tangent solve (``K_ff dx_f = -(r_f + K_fc dx_c)``)
    instead of being imposed on the boundary alone, which would invert the elements
    along it. A step that would still invert an element (``J <= 0``, where the energy
    is undefined) is halved until it does not. Converged when the norm of the free
    residual (the pressure rows scaled by mu0 to a force) is below ``tol`` times the
    norm of the reactions. Returns the solution and the number of tangent solves.
    """
    x = x.copy()
    free = np.setdiff1d(np.arange(x.size), fixed)
    weight = np.ones(x.size)
    weight[problem.nu :] = problem.material.mu0
    r = problem.residual(x)
    u_scale = max(float(np.max(np.abs(values))), 1e-300)
    for iteration in range(max_iter + 1):
        scale = max(float(np.linalg.norm(r[fixed])), 1e-300)
        dx_c = values - x[fixed]
        imposed = np.max(np.abs(dx_c)) <= 1e-12 * u_scale
        if imposed and iteration > 0 and np.linalg.norm((weight * r)[free]) <= tol * scale:
            return x, iteration
        if iteration == max_iter:
            break
        _, K = problem.residual_and_tangent(x)
        K = K.tocsr()
        dx = np.zeros(x.size)
        dx[fixed] = dx_c
        dx[free] = spsolve(K[free][:, free].tocsc(), -r[free] - K[free][:, fixed] @ dx_c)
        # Backtracking on the free residual's norm (a step that inverts an element
        # has none): near the punch edge the full step can overshoot.
        current = np.linalg.norm((weight * r)[free])
        for _ in range(12):
            trial = x + dx
            with np.errstate(invalid="ignore"):  # an inverted element: NaN, judged below
                r_trial = problem.residual(trial)
            norm = np.linalg.norm((weight * r_trial)[free])
            if np.isfinite(norm) and (iteration == 0 or norm < current):
                break
            dx *= 0.5
            dx[fixed] = dx_c
        x, r = trial, r_trial
    raise RuntimeError(
        f"Newton did not converge in {max_iter} iterations (free residual "
        f"{np.linalg.norm((weight * r)[free]):.3e} against reactions {scale:.3e})"
    )


@dataclasses.dataclass(frozen=True)
class FECurve:
    """The FE solution at each requested depth.

    Attributes
    ----------
    U : ndarray, metres
        The depths, as requested (ascending).
    force : ndarray, newtons
        Force on the punch, positive in compression: twice the half model's reaction
        per unit width, times ``w_p`` (plane strain).
    t_e, d_e : ndarray, metres
        Electrode thickness at its inner face and electrode-pillar gap at height
        ``S_b``, from the FE displacement (the quantities of eqs. 13-14).
    u_points : ndarray, shape (n, 3, 2), metres
        Displacement ``(u1, u2)`` at the electrode's lower and upper inner corners
        ``(D_p/2 + D_e, S_b)``, ``(D_p/2 + D_e, S_b + T_e)`` and the pillar face
        ``(D_p/2, S_b)``.
    contact_edge : ndarray, metres
        Current abscissa ``x1 = X1 + u1`` of the outermost surface node in contact
        (eq. 9's ``L_eff`` is the analytical model's).
    newton : tuple of int
        Newton iterations per load step (summed over the active-set sweeps).
    contact, level, elements, dofs, corner_radius, bulk_over_mu0 :
        What was solved.
    """

    U: Array
    force: Array
    t_e: Array
    d_e: Array
    u_points: Array
    contact_edge: Array
    newton: tuple[int, ...]
    contact: str
    level: int
    elements: int
    dofs: int
    corner_radius: float
    bulk_over_mu0: float


def _components(basis: Basis) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Global dof numbers of ``u1`` and ``u2`` (scikit-fem interleaves them)."""
    n = basis.N
    return np.arange(0, n, 2), np.arange(1, n, 2)


def _steps(targets: Array, max_step: float) -> Array:
    """The load path: the targets, with increments no larger than ``max_step``."""
    path = []
    previous = 0.0
    for target in targets:
        n = max(1, math.ceil((target - previous) / max_step - 1e-9))
        path.extend(previous + (target - previous) * np.arange(1, n + 1) / n)
        previous = target
    return np.asarray(path)


def _march(problem: _Problem, path: Array, dirichlet, *, tol: float, max_iter: int):
    """Solve along ``path`` (depths); yield ``(U, x, iterations)`` at every step.

    ``dirichlet(U)`` returns ``(fixed, values)``; each step starts from the last
    converged state (:func:`_newton`'s linearised predictor).
    """
    x = np.zeros(problem.nu + problem.np)
    for U in path:
        fixed, values = dirichlet(U)
        x, iterations = _newton(problem, x, fixed, values, tol=tol, max_iter=max_iter)
        yield U, x, iterations


#: Active-set sweeps per load step before the step is split (frictionless contact).
MAX_SWEEPS = 16
#: A frictionless Newton solve has stalled (its step is halved at once rather than
#: after the iteration cap) when, once on the punch's face, its reduced residual is
#: still above ``STALL_RATIO`` of its value ``STALL_WINDOW`` iterations before.
STALL_WINDOW = 5
STALL_RATIO = 0.5
#: Halvings of a load step whose active set or Newton iterations do not converge.
MAX_SPLITS = 4


@dataclasses.dataclass(frozen=True)
class _Surface:
    """The top surface's nodes and the punch, in units of ``H``.

    ``u1``, ``u2``: the dofs of each top node; ``X1`` its reference abscissa; ``lp`` the
    punch's half-width; ``r`` its corner radius.
    """

    u1: Index
    u2: Index
    X1: Array
    lp: float
    r: float

    def rise(self, x1: Array) -> Array:
        """Height of the punch's rounded face above its flat part at abscissa ``x1``."""
        if self.r == 0.0:
            return np.zeros_like(x1)
        s = np.clip(x1 - (self.lp - self.r), 0.0, self.r)
        return self.r - np.sqrt(self.r * self.r - s * s)

    def sliding_face(self, x1: Array) -> tuple[Array, Array, Array]:
        """Rise, slope and curvature of the face a frictionless contact slides on.

        The flat face, the corner's circle up to its 45-degree point
        (``x1 = L_p - r (1 - 1/sqrt 2)``) and the circle's tangent beyond: a punch
        with a rounded corner and a 45-degree chamfer. Smooth, with a bounded slope,
        so that Newton's method converges on the nodes that slide around the corner.
        """
        r = self.r
        s = np.clip(x1 - (self.lp - r), 0.0, None)
        s_edge = r * math.sqrt(0.5)
        sc = np.minimum(s, s_edge)
        c = np.sqrt(r * r - sc * sc)
        circle = s <= s_edge
        c_safe = np.where(c > 0.0, c, 1.0)
        rise = np.where(circle, r - c, r - c + (s - s_edge))
        slope = np.where(circle, sc / c_safe, 1.0)
        curvature = np.where(circle & (s > 0.0), r * r / c_safe**3, 0.0)
        return rise, slope, curvature


@dataclasses.dataclass(frozen=True)
class _ContactState:
    """The frictionless contact conditions of one converged state, units of ``H``.

    ``active``: the top nodes in contact; ``x1`` their current abscissa; ``force``
    the punch's vertical force on each node (its nodal reaction, ``<= 0`` pushes
    down); ``above`` how far each lies above the punch's face (``> 0``: inside the
    punch); ``tensile``: nodes in contact the punch pulls; ``penetrating``: free nodes
    inside the punch.
    """

    active: Mask
    x1: Array
    force: Array
    above: Array
    tensile: Mask
    penetrating: Mask

    @property
    def settled(self) -> bool:
        return not (self.tensile.any() or self.penetrating.any())


def _contact_state(
    problem: _Problem, surface: _Surface, x: Array, active: Mask, depth: float, tol: float
) -> _ContactState:
    """Check the contact conditions of the converged state ``x`` with the set ``active``."""
    x1 = surface.X1 + x[surface.u1]
    above = x[surface.u2] - (surface.sliding_face(x1)[0] - depth)
    force = problem.residual(x)[surface.u2]
    # Tolerances: the reactions are converged to tol times their norm, the
    # positions of the nodes in contact to round-off (units of H).
    f_tol = 1e3 * tol * max(float(np.max(np.abs(force))), 1e-300)
    return _ContactState(
        active=active,
        x1=x1,
        force=force,
        above=above,
        tensile=active & (force > f_tol),
        penetrating=~active & (above > tol),
    )


def _newton_on_face(
    problem: _Problem,
    surface: _Surface,
    held: Index,
    active: Mask,
    x: Array,
    depth: float,
    *,
    tol: float,
    max_iter: int,
    bending: float = 1.0,
) -> tuple[Array, int]:
    """Newton's method with the top nodes ``active`` on the punch's face, sliding freely.

    The dofs ``held`` are zero. A node in contact satisfies
    ``g = u2 - (rise(X1 + u1) - depth) = 0`` with ``u1`` free (no tangential
    traction); the linearisation ``du2 = rise' du1 - g`` eliminates ``u2``
    (``x = x + T dy - g``), so the reaction is normal to the face. The tangent is
    ``T^T K T`` plus the face's curvature times the contact reaction on the sliding
    ``u1`` (times ``bending``; ``0``: quasi-Newton on the corner). Converged when the
    reduced residual ``T^T r`` (pressure rows scaled by mu0) is below ``tol`` times
    the norm of the contact reactions and ``g`` vanishes to round-off. A step that
    would invert an element, or (once on the face) not lower the reduced residual,
    is halved.
    """
    x = x.copy()
    n = x.size
    u1, u2 = surface.u1[active], surface.u2[active]
    X1 = surface.X1[active]
    keep = np.setdiff1d(np.arange(n), np.concatenate([held, u2]))
    # The u1 of a node in contact is an unknown unless held (the symmetry node,
    # on the flat part: slope 0).
    sliding = np.isin(u1, keep)
    column = np.searchsorted(keep, u1[sliding])
    weight = np.ones(n)
    weight[problem.nu :] = problem.material.mu0
    eye = coo_matrix((np.ones(keep.size), (keep, np.arange(keep.size))), shape=(n, keep.size))

    def reduced(r: Array, slope: Array) -> Array:
        rr = weight * r
        rr[u1[sliding]] += slope[sliding] * r[u2[sliding]]
        return rr[keep]

    def state(x: Array) -> tuple[Array, Array, Array, Array]:
        rise, slope, curvature = surface.sliding_face(X1 + x[u1])
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            r = problem.residual(x)
        return r, x[u2] - (rise - depth), slope, curvature

    r, g, slope, curvature = state(x)
    round_off = 1e-12 * max(depth, 1e-300)
    on_face: list[float] = []
    for iteration in range(max_iter + 1):
        scale = max(float(np.linalg.norm(r[u2])), 1e-300)
        current = float(np.linalg.norm(reduced(r, slope)))
        misfit = float(np.max(np.abs(g), initial=0.0))
        if iteration > 0 and misfit <= round_off and current <= tol * scale:
            return x, iteration
        if iteration == max_iter:
            break
        if misfit <= 1e-6 * depth:
            on_face.append(current)
            if len(on_face) > STALL_WINDOW and current > STALL_RATIO * on_face[-1 - STALL_WINDOW]:
                raise RuntimeError(
                    f"Newton stalled after {iteration} iterations (reduced residual "
                    f"{current:.3e} against reactions {scale:.3e}, above "
                    f"{STALL_RATIO:g} of its value {STALL_WINDOW} iterations before)"
                )
        _, K = problem.residual_and_tangent(x)
        T = (
            eye + coo_matrix((slope[sliding], (u2[sliding], column)), shape=(n, keep.size))
        ).tocsc()
        d = np.zeros(n)
        d[u2] = -g
        # The face's curvature: d(slope r_u2)/du1 = curvature r_u2 on the sliding u1.
        bend = bending * curvature[sliding] * r[u2[sliding]]
        bend = coo_matrix((bend, (column, column)), shape=(keep.size,) * 2)
        dx = T @ spsolve((T.T @ (K @ T) + bend).tocsc(), -(T.T @ (r + K @ d)))
        for _ in range(12):
            trial = x + dx + d
            r_t, g_t, slope_t, curvature_t = state(trial)
            norm = float(np.linalg.norm(reduced(r_t, slope_t)))
            if np.isfinite(norm) and (misfit > 1e-6 * depth or norm < current):
                break
            dx *= 0.5
        if not np.isfinite(norm):
            raise RuntimeError(
                f"Newton's line search found no admissible state after {iteration} "
                f"iterations (reduced residual {current:.3e} against reactions {scale:.3e})"
            )
        x, r, g, slope, curvature = trial, r_t, g_t, slope_t, curvature_t
    raise RuntimeError(
        f"Newton did not converge in {max_iter} iterations (reduced residual "
        f"{np.linalg.norm(reduced(r, slope)):.3e} against reactions {scale:.3e}, "
        f"largest distance to the face {misfit:.3e} H)"
    )


def _frictionless_step(
    problem: _Problem,
    surface: _Surface,
    held: Index,
    x: Array,
    active: Mask,
    depth: float,
    *,
    tol: float,
    max_iter: int,
    bending: float = 1.0,
) -> tuple[Array, Mask, int]:
    """One load step of the frictionless punch: Newton inside an active-set loop.

    From the last converged state and its contact set: solve with the set fixed,
    free the nodes the punch pulls and add the free nodes inside the punch; repeat
    until the set stops changing.
    """
    history = []
    iterations = 0
    for _ in range(MAX_SWEEPS):
        x, n = _newton_on_face(
            problem, surface, held, active, x, depth, tol=tol, max_iter=max_iter, bending=bending
        )
        iterations += n
        state = _contact_state(problem, surface, x, active, depth, 10.0 * tol)
        history.append(
            f"{int(active.sum())} in contact, {int(state.tensile.sum())} pulled, "
            f"{int(state.penetrating.sum())} penetrating"
        )
        if state.settled:
            return x, active, iterations
        active = (active & ~state.tensile) | state.penetrating
    raise RuntimeError(
        f"the frictionless contact set did not settle in {MAX_SWEEPS} sweeps at U = "
        f"{depth:.4g} H: " + "; ".join(history)
    )


def _frictionless_march(
    problem: _Problem,
    surface: _Surface,
    held: Index,
    path: Array,
    *,
    tol: float,
    max_iter: int,
):
    """Solve the frictionless punch along ``path``; yield ``(U, x, iterations, active)``.

    A step whose Newton iterations or active set fail is halved (at most
    :data:`MAX_SPLITS` times) from the last converged state.
    """
    x = np.zeros(problem.nu + problem.np)
    # The first step's set: the nodes under the punch's face as it reaches the surface.
    active = surface.sliding_face(surface.X1)[0] < path[0]
    previous = 0.0
    for target in path:
        pending = [target]
        iterations = 0
        while pending:
            depth = pending[-1]
            try:
                try:
                    x_new, active_new, n = _frictionless_step(
                        problem, surface, held, x, active, depth, tol=tol, max_iter=max_iter
                    )
                except RuntimeError:
                    # The face's curvature makes the tangent indefinite where the
                    # punch presses hard on the corner: the step again without it.
                    x_new, active_new, n = _frictionless_step(
                        problem,
                        surface,
                        held,
                        x,
                        active,
                        depth,
                        tol=tol,
                        max_iter=max_iter,
                        bending=0.0,
                    )
            except RuntimeError as error:
                if len(pending) > MAX_SPLITS:
                    raise RuntimeError(
                        f"frictionless punch: no convergence from U = {previous:.4g} H to "
                        f"{depth:.4g} H after {MAX_SPLITS} step halvings ({error})"
                    ) from None
                pending.append(0.5 * (previous + depth))
                continue
            x, active, previous = x_new, active_new, depth
            iterations += n
            pending.pop()
        yield target, x, iterations, active


def solve_indentation(design: SensorDesign, material: Material, U: ArrayLike, **options) -> FECurve:
    """Indent the layer of ``design`` with the rigid flat punch to the depths ``U``.

    Parameters
    ----------
    design : SensorDesign
    material : Material
    U : array_like, metres
        Depths, positive, ascending.
    **options
        Keyword options (defaults in :func:`_solve`):
    contact : {"bonded", "frictionless"}
        The punch-layer interface (module docstring).
    level : int
        Mesh level (:func:`build_mesh`).
    corner_radius : float, metres, optional
        Radius of the punch's rounded corner; default ``H / 20`` (the paper gives
        none). ``0`` is a sharp punch.
    length_over_H, length :
        The modelled half-length (:func:`build_mesh`).
    max_step_over_H : float
        Largest load increment, as a fraction of ``H``.
    tol : float
        Newton tolerance on the residual relative to the reactions.
    max_iter : int
        Newton iterations per solve before a step is halved or fails.
    fem : FEMesh, optional
        A mesh to reuse (built from the other arguments otherwise).
    base : {"bonded", "frictionless"}
        The layer's base: bonded (the sensor), or on rollers (``u2 = 0`` only, for
        the uniform-compression check).

    Returns
    -------
    FECurve
    """
    return _solve(design, material, U, **options)[0]


def _solve(
    design: SensorDesign,
    material: Material,
    U: ArrayLike,
    *,
    contact: Contact = "bonded",
    level: int = DEFAULT_LEVEL,
    corner_radius: float | None = None,
    length_over_H: float = 10.0,
    length: float | None = None,
    max_step_over_H: float = 0.03,
    tol: float = 1e-9,
    max_iter: int = 25,
    fem: FEMesh | None = None,
    base: Contact = "bonded",
) -> tuple[FECurve, _Problem, _Surface, list[tuple[Array, Array]]]:
    """:func:`solve_indentation`, and the problem, the surface and the states.

    The states: at each requested depth, the solution and the set of top nodes in
    contact (the tests check the contact conditions on them).
    """
    for name, value in (("contact", contact), ("base", base)):
        if value not in CONTACTS:
            raise ValueError(f"{name} = {value!r}; allowed: {list(CONTACTS)}")
    targets = np.asarray(U, dtype=float).ravel()
    if (
        targets.size == 0
        or not np.all(np.isfinite(targets))
        or np.any(targets <= 0.0)
        or np.any(np.diff(targets) <= 0.0)
    ):
        raise ValueError(f"U = {targets!r}: depths must be positive, finite and ascending")
    H, L_p = design.H, design.L_p
    r = H / 20.0 if corner_radius is None else float(corner_radius)
    if not 0.0 <= r < L_p:
        raise ValueError(f"corner_radius = {r!r} m: need 0 <= r < L_p = {L_p!r} m")
    if fem is None:
        fem = build_mesh(design, level, length_over_H, length)
    problem = _Problem(fem, material)
    bu = fem.basis_u
    c1, c2 = _components(bu)
    X = bu.doflocs  # units of H
    atol = 1e-12
    bottom = c2 if base == "frictionless" else np.arange(bu.N)
    held = np.union1d(bottom[np.abs(X[1, bottom]) < atol], c1[np.abs(X[0, c1]) < atol])
    # scikit-fem interleaves the components: node k has dofs 2k (u1) and 2k + 1 (u2).
    top_u2 = c2[np.abs(X[1, c2] - 1.0) < atol]
    surface = _Surface(u1=top_u2 - 1, u2=top_u2, X1=X[0, top_u2], lp=L_p / H, r=r / H)

    path = _steps(targets / H, max_step_over_H)
    if contact == "bonded":
        under = surface.X1 <= surface.lp + atol
        rise = surface.rise(surface.X1)

        def dirichlet(depth: float) -> tuple[NDArray[np.intp], Array]:
            # The material under the punch's face and corner sticks to it: on the
            # reference surface, pushed down to the punch's profile where it reaches.
            pressed = under & (depth - rise > 0.0)
            dofs = np.concatenate([held, surface.u2[pressed], surface.u1[pressed]])
            vals = np.concatenate(
                [np.zeros(held.size), rise[pressed] - depth, np.zeros(int(pressed.sum()))]
            )
            dofs, first = np.unique(dofs, return_index=True)
            return dofs, vals[first]

        def states():
            for depth, x, iterations in _march(
                problem, path, dirichlet, tol=tol, max_iter=max_iter
            ):
                yield depth, x, iterations, under & (depth - rise > 0.0)

    else:

        def states():
            yield from _frictionless_march(problem, surface, held, path, tol=tol, max_iter=max_iter)

    points = np.array(
        [
            [design.D_p / 2 + design.D_e, design.D_p / 2 + design.D_e, design.D_p / 2],
            [design.S_b, design.S_b + design.T_e, design.S_b],
        ]
    )
    probe = bu.probes(points / H)
    forces, t_e, d_e, u_pts, newton, edges, kept = [], [], [], [], [], [], []
    for depth_over_H, x, iterations, active in states():
        depth = depth_over_H * H
        newton.append(iterations)
        if not np.any(np.isclose(depth, targets, rtol=1e-12, atol=0.0)):
            continue
        # The consistent reactions of the nodes in contact, per unit width of the half
        # model in units of mu0 H.
        half = -float(np.sum(problem.residual(x)[surface.u2[active]]))
        forces.append(2.0 * design.w_p * material.mu0 * H * half)
        u = (probe @ x[: problem.nu]).reshape(2, 3).T * H
        u_pts.append(u)
        t_e.append(design.T_e + u[1, 1] - u[0, 1])
        d_e.append(design.D_e + u[0, 0] - u[2, 0])
        edges.append(float(np.max(surface.X1[active] + x[surface.u1[active]])) * H)
        kept.append((x, active))
    curve = FECurve(
        U=targets,
        force=np.asarray(forces),
        t_e=np.asarray(t_e),
        d_e=np.asarray(d_e),
        u_points=np.asarray(u_pts),
        contact_edge=np.asarray(edges),
        newton=tuple(newton),
        contact=contact,
        level=fem.level,
        elements=fem.elements,
        dofs=fem.dofs,
        corner_radius=r,
        bulk_over_mu0=material.bulk / material.mu0,
    )
    return curve, problem, surface, kept


def solve_homogeneous(
    material: Material,
    stretches: ArrayLike,
    *,
    confined: bool = False,
    elements: int = 2,
    max_step: float = 0.05,
    tol: float = 1e-10,
) -> Array:
    """Nominal stress ``P22`` of a unit block compressed between frictionless plates, Pa.

    The patch test of the formulation: bottom ``u2 = 0``, left ``u1 = 0`` (rollers),
    top ``u2 = lambda - 1``; the right side is free (plane-strain uniaxial
    compression, homogeneous: ``lambda1 = 1 / lambda`` when incompressible) or held at
    ``u1 = 0`` (``confined``: uniaxial strain, which needs a finite bulk modulus).
    ``P22`` is the top reaction per unit area. Exact for any mesh: the homogeneous
    deformation lies in the element space.
    """
    lam = np.asarray(stretches, dtype=float).ravel()
    x = np.linspace(0.0, 1.0, elements + 1)
    mesh = MeshQuad.init_tensor(x, x)
    basis_u = Basis(mesh, ElementVector(ElementQuad2()), intorder=4)
    fem = FEMesh(
        level=elements,
        length=1.0,
        mesh=mesh,
        basis_u=basis_u,
        basis_p=basis_u.with_element(ElementQuad1()),
    )
    problem = _Problem(fem, material)
    c1, c2 = _components(basis_u)
    X = basis_u.doflocs
    bottom = c2[np.abs(X[1, c2]) < 1e-12]
    left = c1[np.abs(X[0, c1]) < 1e-12]
    top = c2[np.abs(X[1, c2] - 1.0) < 1e-12]
    right = c1[np.abs(X[0, c1] - 1.0) < 1e-12] if confined else c1[:0]
    held = np.unique(np.concatenate([bottom, left, right]))

    def dirichlet(depth: float) -> tuple[NDArray[np.intp], Array]:
        dofs = np.concatenate([held, top])
        values = np.concatenate([np.zeros(held.size), np.full(top.size, -depth)])
        order = np.argsort(dofs)
        return dofs[order], values[order]

    depths = 1.0 - lam
    wanted = set(depths.tolist())
    stresses = []
    for depth, x_, _ in _march(problem, _steps(depths, max_step), dirichlet, tol=tol, max_iter=25):
        if depth in wanted:
            stresses.append(material.mu0 * float(np.sum(problem.residual(x_)[top])))
    return np.asarray(stresses)


@dataclasses.dataclass(frozen=True)
class MeshStudy:
    """Forces on meshes each halving the last's elements, and their extrapolation.

    Three meshes, or two when the finest did not converge (``failure`` says why):
    a two-mesh estimate, the finer force with the difference of the two as its
    error and no extrapolation.

    Attributes
    ----------
    U : ndarray, metres
    levels : tuple of int
        ``(k, 2k, 4k)``, or ``(k, 2k)``.
    forces : ndarray, shape (len(levels), n), newtons
    order : ndarray, shape (n,)
        Observed order of convergence ``log2((F_k - F_2k) / (F_2k - F_4k))`` (NaN where
        the differences change sign: no asymptotic range; NaN for two meshes).
    extrapolated : ndarray, newtons
        Richardson's extrapolation from the two finer meshes with the observed order
        (the finest force where the order is NaN or below 0.1; NaN for two meshes).
    error : ndarray, newtons
        Estimated discretisation error of the finest mesh's force: its distance to the
        extrapolation or to the middle mesh's force, whichever is larger (for two
        meshes, the difference of their forces).
    finest : FECurve
        The finest converged mesh's solution (its electrode geometry and iterations).
    failure : str
        Why the finest of the three meshes failed ("" when it converged or was not
        asked for).
    """

    U: Array
    levels: tuple[int, ...]
    forces: Array
    order: Array
    extrapolated: Array
    error: Array
    finest: FECurve
    failure: str = ""


def mesh_convergence(
    design: SensorDesign,
    material: Material,
    U: ArrayLike,
    *,
    level: int = 1,
    **options,
) -> MeshStudy:
    """Solve on the meshes ``level``, ``2 level``, ``4 level`` and extrapolate (Richardson).

    If the finest mesh does not converge (a :class:`RuntimeError` of the solver), the
    study is the two-mesh estimate of :class:`MeshStudy`, ``failure`` saying why; if a
    coarser one fails, its error is raised.
    """
    levels = (level, 2 * level, 4 * level)
    curves = [solve_indentation(design, material, U, level=k, **options) for k in levels[:2]]
    try:
        curves.append(solve_indentation(design, material, U, level=levels[2], **options))
    except RuntimeError as failure:
        return _two_mesh_study(U, curves, f"mesh level {levels[2]}: {failure}")
    forces = np.array([curve.force for curve in curves])
    d1, d2 = forces[0] - forces[1], forces[1] - forces[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        order = np.where(d1 * d2 > 0.0, np.log2(d1 / d2), np.nan)
        usable = np.isfinite(order) & (order >= 0.1)
        extrapolated = np.where(usable, forces[2] - d2 / (2.0**order - 1.0), forces[2])
    error = np.maximum(np.abs(extrapolated - forces[2]), np.abs(d2))
    return MeshStudy(
        U=np.asarray(U, dtype=float),
        levels=levels,
        forces=forces,
        order=order,
        extrapolated=extrapolated,
        error=error,
        finest=curves[-1],
    )


def _two_mesh_study(U: ArrayLike, curves: list[FECurve], failure: str) -> MeshStudy:
    """The two-mesh estimate of :class:`MeshStudy` from the converged ``curves``."""
    forces = np.array([curve.force for curve in curves])
    nan = np.full(forces.shape[1], np.nan)
    return MeshStudy(
        U=np.asarray(U, dtype=float),
        levels=tuple(curve.level for curve in curves),
        forces=forces,
        order=nan,
        extrapolated=nan.copy(),
        error=np.abs(forces[1] - forces[0]),
        finest=curves[-1],
        failure=failure,
    )
