"""Checks of a dataset against a sensor design, before a fit starts.

The model's domain in displacement (eq. 4) and the sign of the capacitance change
(eq. 12): a wrong unit in the U column or a flipped ``dC_convention`` is refused
with the line to fix, rather than fitted.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from bayes_tactile.data.measurements import DataError, Dataset
from bayes_tactile.physics import model

__all__ = [
    "check_domain",
    "check_depth_scale",
    "check_sign",
    "check_against_design",
    "force_scale_warnings",
    "MIN_DEEPEST_OVER_H",
    "MU0_RANGE",
]

#: The deepest loading displacement must reach this fraction of the layer thickness
#: H (0.1 um for the paper's 1 mm layer): shallower, a flat punch on an elastomer
#: measures its surface roughness, not the layer; a whole U column that shallow is a
#: unit slip (metres or millimetres written under 'U [um]'), which would otherwise
#: "converge" to a q thousands of times too large.
MIN_DEEPEST_OVER_H = 1e-4


#: The initial shear moduli mu0 = C1 - C2 (Pa) that elastomers and gels span, from
#: the softest hydrogels (about 100 Pa) to the stiffest polyurethane elastomers (tens
#: of MPa); PDMS lies near 0.1-1 MPa. Forces that imply a mu0 outside it are most
#: likely in the wrong unit: mN written under 'F [N]' make mu0 1000 times too large.
MU0_RANGE = (100.0, 50e6)


def _rounded(quoted: str) -> str:
    """``"889.29847 um"`` to six significant digits (a limit, not a value the user wrote)."""
    number, unit = quoted.split()
    return f"{float(number):.6g} {unit}"


def check_domain(dataset: Dataset, H: float) -> None:
    """Refuse displacements outside the model's domain, pointing at the units of the U column.

    Raises
    ------
    DataError
        Naming the data file, the line, the value in the file's unit and the allowed range.
    """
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
    """Refuse a U column whose deepest loading displacement is below ``MIN_DEEPEST_OVER_H H``.

    Raises
    ------
    DataError
        Naming the data file, the deepest value in the file's unit, the least allowed
        and the header to check.
    """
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

    Eq. 12 gives ``C - C0 = q eps_r plate(U) (U/D_e)^gamma`` with ``q > 0``: the sign
    of ``plate`` (negative for this in-plane sensor) is the only one the model has. A
    majority of points of the other sign is a flipped ``dC_convention`` (or a C
    column of another electrode pair), which would otherwise "converge" to nonsense.

    Raises
    ------
    DataError
        Naming the ``dC_convention`` line and the convention to write instead.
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
    """:func:`check_domain`, :func:`check_depth_scale` and :func:`check_sign`.

    The data fit this sensor before a fit starts.
    """
    check_domain(dataset, design.H)
    check_depth_scale(dataset, design.H)
    check_sign(dataset, design)


def force_scale_warnings(dataset: Dataset, design: Any) -> list[str]:
    """Warnings when the forces imply a shear modulus outside :data:`MU0_RANGE`.

    The force is linear in mu0, ``F = mu0 K(U)``
    (:func:`~bayes_tactile.physics.model.force_per_mu0`), so the data alone give the
    least-squares ``mu0 = sum(F K) / sum(K^2)``, before any prior. A stiffness that far
    outside elastomers' is possible in principle, so this warns (the run goes on)
    rather than refuses. Simulated data are not checked.

    Returns
    -------
    list of str
        One line per problem (none or one), naming the data file, the estimate, the
        range and the header to check.
    """
    if dataset.F is None or dataset.metadata.get("simulated") == "true":
        return []
    K = model.force_per_mu0(dataset.U, design)
    mu0 = float(np.dot(dataset.F, K) / np.dot(K, K))
    low, high = MU0_RANGE
    if low <= mu0 <= high:
        return []
    if mu0 > high:
        side = f"above the {high / 1e6:g} MPa of the stiffest elastomers"
        slip = "forces in mN under an 'F [N]' header make it 1000 times too large"
    else:
        side = f"below the {low:g} Pa of the softest gels"
        slip = "forces in N under an 'F [mN]' header make it 1000 times too small"
    return [
        f"{dataset.source}: the forces imply a shear modulus mu0 = C1 - C2 of about "
        f"{mu0 / 1e6:.3g} MPa (least squares of F on the model's force per unit mu0), "
        f"{side}; {slip}: check the unit in the F column's header"
    ]
