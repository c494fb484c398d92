"""Posterior draws as the predictions and checks read them: one validated, immutable type."""

from __future__ import annotations

import functools
import operator
from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayes_tactile.physics import parameters
from bayes_tactile.physics.design import SensorDesign

Array = NDArray[np.float64]
_size = operator.itemgetter(1)


class Draws(Mapping[str, Array]):
    """Posterior draws, SI units, validated once: a read-only mapping of name to array."""

    def __init__(self, values: Mapping[str, ArrayLike], *, model: bool = True) -> None:
        arrays: dict[str, Array] = {}
        for name, raw in values.items():
            array = np.array(raw, dtype=float, ndmin=1)  # a copy: the caller's stays theirs
            if array.size == 0:
                raise ValueError(f"draws[{name!r}] is empty")
            bad, what = ~np.isfinite(array), "is not finite"
            row = parameters.get(name)
            if not bad.any() and row is not None and row.positive:
                bad, what = ~(array > 0), "is not positive"
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise ValueError(f"draws[{name!r}][{i}] = {float(array.flat[i])!r} {what}")
            array.flags.writeable = False
            arrays[str(name)] = array
        if not arrays:
            raise ValueError("posterior draws are empty")
        sizes = {name: a.shape[0] for name, a in arrays.items()}
        if len(set(sizes.values())) > 1:
            (a, na), (b, nb) = min(sizes.items(), key=_size), max(sizes.items(), key=_size)
            raise ValueError(f"posterior draws differ in length: {a!r} has {na}, {b!r} has {nb}")
        self._arrays = arrays
        self.size: int = next(iter(sizes.values()))
        self._q_eps_r: dict[float, Array] = {}
        if model:
            self.mu0, self.gamma  # noqa: B018 (computed once, here: a missing one is named now)
            if "q" not in arrays and "q_eps_r" not in arrays:
                raise KeyError(f"posterior draws need 'q' or 'q_eps_r'; present: {sorted(self)}")

    @classmethod
    def of(cls, draws: Mapping[str, ArrayLike], *, model: bool = True) -> Draws:
        """``draws`` itself if it is a :class:`Draws` (checked already), else one made of it."""
        return draws if isinstance(draws, Draws) else cls(draws, model=model)

    def __getitem__(self, name: str) -> Array:
        try:
            return self._arrays[name]
        except KeyError:
            raise KeyError(f"posterior draws have no {name!r}; present: {sorted(self)}") from None

    def __contains__(self, name: object) -> bool:
        return name in self._arrays

    def __iter__(self) -> Iterator[str]:
        return iter(self._arrays)

    def __len__(self) -> int:
        return len(self._arrays)

    def __repr__(self) -> str:
        return f"Draws({self.size} draws of {', '.join(self._arrays)})"

    @functools.cached_property
    def mu0(self) -> Array:
        """The initial shear modulus ``mu0 = C1 - C2 = 2 (C10 + C01)``, Pa (eq. 15)."""
        a = self._arrays
        if "mu0" in a:
            return a["mu0"]
        if "C1" in a and "C2" in a:
            return _frozen(a["C1"] - a["C2"])
        if "C10" in a and "C01" in a:
            return _frozen(2.0 * (a["C10"] + a["C01"]))
        raise KeyError(
            "posterior draws need 'mu0', or 'C1' and 'C2', or 'C10' and 'C01'; "
            f"present: {sorted(self)}"
        )

    @functools.cached_property
    def gamma(self) -> Array:
        """The capacitance correction exponent of eq. 12, shape (ndraws,)."""
        if "gamma" not in self._arrays:
            raise KeyError(f"posterior draws need 'gamma'; present: {sorted(self)}")
        return self._arrays["gamma"]

    def q_eps_r(self, design: SensorDesign) -> Array:
        """The identifiable product ``q * eps_r``, shape (ndraws,) (eq. 12; docs/paper.md §5)."""
        eps_r = float(design.eps_r)
        if eps_r not in self._q_eps_r:
            a = self._arrays
            if "q_eps_r" in a:
                if "q" in a and not np.allclose(a["q"] * eps_r, a["q_eps_r"], rtol=1e-9, atol=0):
                    raise ValueError(
                        f"draws 'q' and 'q_eps_r' disagree with the design's eps_r = {eps_r:g}"
                    )
                self._q_eps_r[eps_r] = a["q_eps_r"]
            else:
                self._q_eps_r[eps_r] = _frozen(self["q"] * eps_r)
        return self._q_eps_r[eps_r]

    def to_xarray(self) -> Any:
        """The draws as an ``xarray.Dataset``: dimension ``draw``, ``attrs["units"]`` SI."""
        import xarray as xr

        units = parameters.SI_UNITS
        return xr.Dataset(
            {
                name: (
                    ("draw", *(f"{name}_dim_{i}" for i in range(a.ndim - 1))),
                    a,
                    {"units": units[name]} if name in units else {},
                )
                for name, a in self._arrays.items()
            },
            coords={"draw": np.arange(self.size)},
        )


def _frozen(array: Array) -> Array:
    array.flags.writeable = False
    return array
