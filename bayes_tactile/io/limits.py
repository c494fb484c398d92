"""Bounds on every size a user gives, in the unit of the resource it uses, checked first.

A size a file or flag sets is refused before any work when the command could not
complete with it, naming the file or flag, the value, its cost and the largest value
allowed: against this machine's physical memory (:func:`check_memory`) or a CPU budget
(:func:`check_time`).
"""

from __future__ import annotations

import os

from bayes_tactile.io.errors import UserError

#: CPU time a command that is not a campaign may take by its sizes alone: one hour.
TIME_BUDGET_S = 3600.0
#: Memory a planned campaign member or SBC replicate holds (measured peak, rounded up).
RUN_MEMBER_BYTES = 64_000
#: Memory per data row of a run: 8000 kept draws x (log-likelihood, predictive) x two
#: observables x float64.
DATA_ROW_BYTES = 8000 * 2 * 2 * 8
#: The arrays, xarray's copy and the file image: about 3 times the arrays at the peak.
DATA_ROW_PEAK = 3
#: CPU per point (draw x U point) of a design's curve in a comparison, rounded up.
CURVE_POINT_S = 4e-8
#: Memory per (inner x outer draw) pair of a plan's nested Monte Carlo, per thread:
#: three float64 log densities for each of two observables.
NESTED_MC_BYTES = 3 * 8 * 2


def machine_memory() -> int | None:
    """Physical memory of this machine, bytes (``os.sysconf``); None where it cannot be read."""
    try:
        pages, size = os.sysconf("SC_PHYS_PAGES"), os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, OSError, ValueError):
        return None
    return pages * size if pages > 0 and size > 0 else None


def check_memory(
    where: str,
    value: int,
    *,
    bytes_each: float,
    what: str,
    peak: float = 1.0,
    low: int = 1,
    error: type[UserError] = UserError,
    memory: int | None = None,
) -> None:
    """Refuse ``value`` items of ``bytes_each`` bytes (``peak`` times that at the peak).

    ``where`` names the file and key or the flag, ``what`` the items, ``low`` the
    smallest value allowed; ``memory`` defaults to :func:`machine_memory` (no check
    when unknown).
    """
    memory = machine_memory() if memory is None else memory
    if memory is None:
        return
    need = value * bytes_each * peak
    if need <= memory:
        return
    top = max(int(memory // (bytes_each * peak)), 0)
    held = f"about {peak:g} times that at the peak, " if peak != 1 else ""
    raise error(
        f"{where} = {value}: {what} take {bytes_each:.3g} bytes each, {value} x "
        f"{bytes_each:.3g} = {value * bytes_each:.3g} bytes, {held}more than this machine's "
        f"{memory:.3g} bytes of memory (os.sysconf); allowed: {low} <= value <= {top}"
    )


def check_time(
    where: str,
    value: int,
    *,
    seconds_each: float,
    what: str,
    low: int = 1,
    error: type[UserError] = UserError,
    budget: float = TIME_BUDGET_S,
) -> None:
    """Refuse ``value`` items of ``seconds_each`` CPU seconds beyond ``budget`` seconds.

    Parameters as :func:`check_memory`; ``what`` says what an item costs.
    """
    need = value * seconds_each
    if need <= budget:
        return
    top = int(budget / seconds_each * (1 + 1e-12))  # 3600 / 0.096 is 37500, not 37499
    raise error(
        f"{where} = {value}: {what} take about {seconds_each:.3g} s of CPU each, {need:.3g} s "
        f"in all, beyond the budget of {budget:g} s of a command; allowed: {low} <= value "
        f"<= {top}"
    )
