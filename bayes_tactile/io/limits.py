"""Bounds on every size a user gives, in the unit of the resource it uses, checked first.

Each size a file or flag sets (SBC replicates, campaign members, compared designs and
swept values, data rows, plan sample sizes) is refused before any work when the
command could not complete with it, with one line naming the file or flag, the value,
what it costs and the largest value allowed:

* **Memory** (:func:`check_memory`): what the command holds per item, times the
  items and a stated peak factor, against this machine's physical memory
  (``os.sysconf``). No bound where the memory cannot be read.
* **Time** (:func:`check_time`): work whose memory stays small but whose time grows
  with the size (a comparison evaluates the model at every draw and grid point of
  every design) is bounded by :data:`TIME_BUDGET_S` of CPU at a stated cost per unit
  of work.

A size that is legitimate however large (many readings for ``predict``) is streamed
in chunks instead (:mod:`bayes_tactile.rundir.readout`), so its memory stays bounded.
The sampler's own settings are checked the same way in
:mod:`bayes_tactile.inference.sampler.settings`.
"""

from __future__ import annotations

import os

from bayes_tactile.io.errors import UserError

#: CPU time a command that is not a campaign may take by its sizes alone: one hour.
TIME_BUDGET_S = 3600.0
#: Memory a planned campaign member or SBC replicate holds (its run configuration, its
#: data and, for SBC, its simulated truth and ranks): the ``tracemalloc`` peak of
#: planning ``runs/sbc-default.toml``'s replicates, rounded up (benchmarks/RESULTS.md,
#: "size bounds").
RUN_MEMBER_BYTES = 64_000
#: Memory per data row of a run: ``posterior.nc`` keeps up to ``MAX_KEPT_DRAWS`` (8000)
#: draws of the pointwise log-likelihood and predictive of each of two observables,
#: float64: 8000 x 2 x 2 x 8 bytes.
DATA_ROW_BYTES = 8000 * 2 * 2 * 8
#: The file is built in memory from those arrays (the arrays, xarray's copy and the
#: file image): about 3 times the arrays at the peak.
DATA_ROW_PEAK = 3
#: CPU per point of a design's curve in a comparison (``draws x U_points`` points per
#: design): the measured cost on the paper's design, rounded up (benchmarks/RESULTS.md,
#: "size bounds").
CURVE_POINT_S = 4e-8
#: Memory per (inner draw x outer draw) pair of a plan's nested Monte Carlo, per
#: thread: the log densities of the marginal and the conditional and a scratch copy,
#: float64, for each of two observables (F and dC): 3 x 8 x 2 bytes.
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

    Parameters
    ----------
    where : str
        The file and key, or the flag, for the message (``"sbc.toml: replicates"``).
    value : int
        The size given.
    bytes_each : float
        Memory per item; ``what`` says what it is, for the message.
    peak : float
        Memory held at the peak, in units of the items' bytes.
    low : int
        The smallest value allowed, for the message.
    error : type
        The error raised (a :class:`UserError`: one line, exit 2).
    memory : int, optional
        Bytes available (default: :func:`machine_memory`; no check when unknown).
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
