"""Checks of a dataset against a sensor design, before a fit starts.

The model's domain in displacement (eq. 4) and the sign of the capacitance change
(eq. 12): a wrong unit in the U column or a flipped ``dC_convention`` is refused
with the line to fix, rather than fitted.

Scales that are possible but implausible for this sensor give warnings instead
(:func:`scale_warnings`): forces that imply a shear modulus no elastomer has,
capacitance changes that imply a correction factor q far from any this sensor's
eq. 12 can have, and a U column so shallow that it reads as millimetres written
under ``U [um]``. :func:`fitted_warnings` says the same of a finished run's
posterior medians of q and mu0.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from bayes_tactile.data.measurements import DataError, Dataset
from bayes_tactile.physics import model

#: The deepest loading displacement must reach this fraction of H: shallower, a flat
#: punch measures surface roughness; a whole U column that shallow is a unit slip.
MIN_DEEPEST_OVER_H = 1e-4
#: A deepest loading displacement below this fraction of H is warned about: any depth
#: of the model's domain written in mm under 'U [um]' lies below it.
WARN_DEEPEST_OVER_H = 1e-3
#: The shear moduli mu0 = C1 - C2 (Pa) an elastomer can have, from the softest
#: silicone gels to the stiffest polyurethanes; outside, the forces' unit is suspect.
MU0_RANGE = (1e3, 50e6)
#: The plausible correction factors q of eq. 12: two decades either side of the
#: parallel-plate q = 1 (the paper's lie within one decade).
Q_RANGE = (0.01, 100.0)
#: The exponents gamma searched when the data alone are fitted: the paper's -0.27 to
#: 0.13 widened to the weakly-informative prior's one standard deviation.
GAMMA_RANGE = (-1.0, 1.0)
#: Grid of gamma over :data:`GAMMA_RANGE` (steps of 0.01).
_GAMMA_GRID = np.linspace(*GAMMA_RANGE, 201)


def _rounded(quoted: str) -> str:
    """``"889.29847 um"`` to six significant digits (a limit, not a value the user wrote)."""
    number, unit = quoted.split()
    return f"{float(number):.6g} {unit}"


def check_domain(dataset: Dataset, H: float) -> None:
    """Refuse displacements outside the model's domain, pointing at the units of the U column."""
    for part in (dataset, dataset.unloading):
        if part is None:
            continue
        outside = np.flatnonzero(~model.in_domain(part.U, H))
        if outside.size:
            i = int(outside[0])
            limit = model.U_OVER_H_MAX * H
            raise DataError(
                f"{part.source}: {part.where(i)}: U = {part.quote('U', part.U[i])} is outside "
                f"the model's domain 0 < U < {model.U_OVER_H_MAX:.4f} H = "
                f"{_rounded(part.quote('U', limit))} of this sensor "
                "(eq. 4); check the unit in the U column's header ('U [um]', 'U [mm]', 'U [m]') "
                "and the sensor's H"
            )


def check_depth_scale(dataset: Dataset, H: float) -> None:
    """Refuse a U column whose deepest loading displacement is below ``MIN_DEEPEST_OVER_H H``."""
    if dataset.U.size == 0:
        return
    i = int(np.argmax(dataset.U))
    least = MIN_DEEPEST_OVER_H * H
    if dataset.U[i] >= least:
        return
    raise DataError(
        f"{dataset.source}: {dataset.where(i)}: the deepest displacement is U = "
        f"{dataset.quote('U', dataset.U[i])}, below {MIN_DEEPEST_OVER_H:g} H = "
        f"{_rounded(dataset.quote('U', least))} of this sensor, shallower than a flat punch "
        "can indent an elastomer layer measurably; check the unit in the U column's header "
        "('U [um]', 'U [mm]', 'U [m]') and the sensor's H"
    )


def check_sign(dataset: Dataset, design: Any) -> None:
    """Refuse a capacitance change of the sign the model cannot produce at most points.

    Eq. 12 with ``q > 0`` has the sign of ``plate`` only: a majority of the other sign
    is a flipped ``dC_convention`` (or a C column of another electrode pair).
    """
    if dataset.dC is None or dataset.metadata.get("simulated") == "true":
        return
    plate, _ = model.capacitance_basis(dataset.U, design)
    wrong = int(np.count_nonzero(dataset.dC * plate < 0))
    if 2 * wrong <= dataset.n:
        return
    model_sign = "negative" if np.median(plate) < 0 else "positive"
    data_sign = "positive" if model_sign == "negative" else "negative"
    if dataset.capacitance == "C":
        raise DataError(
            f"{dataset.source}: C - C0 (C minus each test's zero-displacement reading) is "
            f"{data_sign} at {wrong} of {dataset.n} points, but the model (eq. 12) gives "
            f"C - C0 {model_sign} for this sensor; check that the C column is this sensor's "
            "electrode pair and the sensor file is this sensor's"
        )
    convention = dataset.metadata.get("dC_convention", "")
    other = "C0 - C" if convention == "C - C0" else "C - C0"
    line = dataset.metadata_lines.get("dC_convention")
    where = f"line {line}: " if line is not None else ""
    raise DataError(
        f"{dataset.source}: {where}'# dC_convention: {convention}' makes C - C0 {data_sign} at "
        f"{wrong} of {dataset.n} points, but the model (eq. 12) gives C - C0 {model_sign} for "
        f"this sensor; if the dC column holds {other}, write '# dC_convention: {other}'"
    )


def check_against_design(dataset: Dataset, design: Any) -> None:
    """:func:`check_domain`, :func:`check_depth_scale` and :func:`check_sign`."""
    check_domain(dataset, design.H)
    check_depth_scale(dataset, design.H)
    check_sign(dataset, design)


def force_scale_warnings(dataset: Dataset, design: Any) -> list[str]:
    """Warnings when the forces' least-squares mu0 (``F = mu0 K(U)``) is outside its range."""
    if dataset.F is None or dataset.metadata.get("simulated") == "true":
        return []
    K = model.force_per_mu0(dataset.U, design)
    mu0 = float(np.dot(dataset.F, K) / np.dot(K, K))
    low, high = MU0_RANGE
    if low <= mu0 <= high:
        return []
    if mu0 > high:
        value = f"{mu0 / 1e6:.3g} MPa"
        side = f"above the {high / 1e6:g} MPa of the stiffest elastomers"
        slip = "forces in mN under an 'F [N]' header make it 1000 times too large"
    else:
        value = f"{mu0 / 1e3:.3g} kPa"
        side = f"below the {low / 1e3:g} kPa of the softest silicone gels"
        slip = "forces in N under an 'F [mN]' header make it 1000 times too small"
    return [
        f"{dataset.source}: the forces imply a shear modulus mu0 = C1 - C2 of about "
        f"{value} (least squares of F on the model's force per unit mu0), "
        f"{side}; {slip}: check the unit in the F column's header"
    ]


def _q_from_capacitance(dataset: Dataset, design: Any) -> tuple[float, float, np.ndarray] | None:
    """Least-squares q of eq. 12 from the data's dC alone: ``(q_low, q_high, gammas)``.

    For each gamma of the grid q is linear; with two or more depths the best gamma is
    taken, at one depth the whole grid's q range is returned. None without dC.
    """
    if dataset.dC is None or dataset.dC.size == 0:
        return None
    plate, log_ratio = model.capacitance_basis(dataset.U, design)
    b = design.eps_r * plate[None, :] * np.exp(_GAMMA_GRID[:, None] * log_ratio[None, :])
    q = (b @ dataset.dC) / np.einsum("gn,gn->g", b, b)
    if np.unique(dataset.U).size < 2:
        return float(np.min(q)), float(np.max(q)), _GAMMA_GRID
    residual = np.sum((dataset.dC[None, :] - q[:, None] * b) ** 2, axis=1)
    best = int(np.argmin(residual))
    return float(q[best]), float(q[best]), _GAMMA_GRID[best : best + 1]


def capacitance_scale_warnings(dataset: Dataset, design: Any) -> list[str]:
    """Warnings when the capacitance changes alone imply a q of eq. 12 outside :data:`Q_RANGE`."""
    if dataset.metadata.get("simulated") == "true":
        return []
    fit = _q_from_capacitance(dataset, design)
    if fit is None or dataset.dC is None:  # no fit without a dC column
        return []
    q_low, q_high, gammas = fit
    low, high = Q_RANGE
    if q_low <= 0 or low <= q_low <= high or low <= q_high <= high or q_low < low < q_high:
        return []
    key = "C" if dataset.capacitance == "C" else "dC"
    unit = dataset.units.get(key, "F")
    column = f"'{key} [{unit}]'"
    if q_low > high:
        side = f"above the plausible {high:g}"
        slip = (
            f"values in a unit 1000 times smaller than the header's (fF under '{key} [pF]', "
            f"pF under '{key} [nF]') make q 1000 times too large, and so do depths in mm "
            "under 'U [um]'"
        )
        header = f"the units in the {key} and U columns' headers"
    else:
        side = f"below the plausible {low:g}"
        slip = (
            f"values in a unit 1000 times larger than the header's (pF under '{key} [fF]', "
            f"nF under '{key} [pF]') make q 1000 times too small"
        )
        header = f"the unit in the {key} column's header"
    i = int(np.argmax(np.abs(dataset.dC)))
    plate, log_ratio = model.capacitance_basis(dataset.U[i : i + 1], design)
    per_q = design.eps_r * plate[0] * np.exp(gammas * log_ratio[0])
    small, large = low * float(np.min(np.abs(per_q))), high * float(np.max(np.abs(per_q)))
    sign = -1.0 if plate[0] < 0 else 1.0
    implied = f"q = {q_low:.3g}" if q_low == q_high else f"q = {q_low:.3g} to {q_high:.3g}"
    how = (
        f"gamma = {gammas[0]:.2f}"
        if gammas.size == 1
        else f"gamma anywhere in {GAMMA_RANGE[0]:g} to {GAMMA_RANGE[1]:g} (one depth)"
    )
    return [
        f"{dataset.source}: the capacitance changes in the {column} column imply {implied} "
        f"(least squares of eq. 12 on them alone, {how}), {side} for this sensor's eq. 12 "
        f"(q from {low:g} to {high:g}): at {dataset.where(i)}, U = "
        f"{dataset.quote('U', dataset.U[i])}, C - C0 = {dataset.quote('dC', dataset.dC[i])}, "
        f"where eq. 12 gives {_rounded(dataset.quote('dC', sign * small))} to "
        f"{_rounded(dataset.quote('dC', sign * large))}; {slip}: check {header}"
    ]


def depth_scale_warnings(dataset: Dataset, design: Any) -> list[str]:
    """A warning when the deepest loading displacement is below ``WARN_DEEPEST_OVER_H H``."""
    if dataset.U.size == 0:
        return []
    i = int(np.argmax(dataset.U))
    least = WARN_DEEPEST_OVER_H * design.H
    if dataset.U[i] >= least:
        return []
    unit = dataset.units.get("U", "m")
    return [
        f"{dataset.source}: {dataset.where(i)}: the deepest displacement in the 'U [{unit}]' "
        f"column is U = {dataset.quote('U', dataset.U[i])}, below {WARN_DEEPEST_OVER_H:g} H = "
        f"{_rounded(dataset.quote('U', least))} of this sensor (H = "
        f"{_rounded(dataset.quote('U', design.H))}); depths in mm under a 'U [um]' header "
        f"read 1000 times too shallow, below {model.U_OVER_H_MAX / 1000:.4g} H for any depth "
        "the model covers: check the unit in the U column's header"
    ]


def scale_warnings(dataset: Dataset, design: Any) -> list[str]:
    """Every scale warning of ``dataset`` against ``design`` (force, depth, capacitance)."""
    return [
        *force_scale_warnings(dataset, design),
        *depth_scale_warnings(dataset, design),
        *capacitance_scale_warnings(dataset, design),
    ]


def fitted_warnings(parameters: Mapping[str, Mapping[str, Any]], source: str) -> list[str]:
    """Warnings when a run's posterior median of q or mu0 lies outside its plausible range.

    ``parameters``: ``summary.json``'s; ``source``: the data file, named in the message.
    """
    out = []
    checks = (
        (
            "q",
            "q",
            Q_RANGE,
            1.0,
            "",
            "the correction factor of eq. 12",
            "a capacitance 1000 times off (fF under 'C [pF]', pF under 'C [fF]') or depths "
            "in mm under 'U [um]'",
            "the C (or dC) and U columns' headers",
        ),
        (
            "mu0",
            "mu0 = C1 - C2",
            MU0_RANGE,
            1e-3,
            " kPa",
            "elastomers' and gels' shear moduli",
            "forces 1000 times off (mN under 'F [N]', N under 'F [mN]')",
            "the F column's header",
        ),
    )
    for name, label, (low, high), scale, unit, what, slip, header in checks:
        p = parameters.get(name)
        if p is None or p.get("q50") is None:
            continue
        median = float(p["q50"])
        if low <= median <= high:
            continue
        side = "above" if median > high else "below"
        out.append(
            f"the fitted {label} = {median * scale:.4g}{unit} (posterior median; 90% interval "
            f"{float(p['q05']) * scale:.4g} to {float(p['q95']) * scale:.4g}{unit}) lies {side} "
            f"the plausible {low * scale:g} to {high * scale:g}{unit} of {what}; {slip} give "
            f"such a value: check {header} in {source} before using this calibration"
        )
    return out
