"""The likelihood's configuration: which observables are used, each with its noise model."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

from bayes_tactile.inference.noise import (
    FAMILIES,
    OBSERVABLES,
    BaselineConfig,
    LikelihoodError,
    NoiseModel,
)
from bayes_tactile.physics import units

_UNITS = {"F": units.FORCE, "dC": units.CAPACITANCE}

#: One observable's part of the likelihood: its noise model (the name the run
#: directory's reader and the configuration use).
ObservableLikelihood = NoiseModel


@dataclasses.dataclass(frozen=True)
class LikelihoodConfig:
    """The joint likelihood: one noise model per observable used."""

    observables: tuple[NoiseModel, ...]
    #: Observables whose model carries a relative discrepancy ``delta_<obs>``.
    discrepancy: tuple[str, ...] = ()
    baseline: BaselineConfig = BaselineConfig()

    def names(self) -> tuple[str, ...]:
        """Return the observables used, in order."""
        return tuple(o.observable_name for o in self.observables)

    def get(self, observable: str) -> NoiseModel | None:
        """Return the model of ``observable``, or None when it is not used."""
        for o in self.observables:
            if o.observable == observable:
                return o
        return None

    def sampled_parameters(self) -> tuple[str, ...]:
        """Noise parameters needed from the prior, in a fixed order."""
        noise = tuple(p for o in self.observables for p in o.sampled_parameters())
        return noise + tuple(discrepancy_name(o) for o in self.discrepancy)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict, keyed by observable; ``discrepancy`` and ``baseline`` (SI) when set."""
        out: dict[str, Any] = {o.observable_name: o.to_dict() for o in self.observables}
        if self.discrepancy:
            out["discrepancy"] = list(self.discrepancy)
        if self.baseline != BaselineConfig():
            out["baseline"] = dataclasses.asdict(self.baseline)
        return out

    @classmethod
    def from_dict(cls, table: Mapping[str, Any]) -> LikelihoodConfig:
        """The configuration :meth:`to_dict` wrote."""
        rest = dict(table)
        discrepancy = tuple(str(o) for o in rest.pop("discrepancy", ()))
        baseline = BaselineConfig(**dict(rest.pop("baseline", {})))
        observables = tuple(NoiseModel(**dict(spec)) for spec in rest.values())
        return cls(observables=observables, discrepancy=discrepancy, baseline=baseline)


#: The default for the paper's five points (README, "Why this likelihood"): a Student-t
#: of fixed nu = 4 for the force (one suspicious point, docs/paper.md §8), Gaussian
#: capacitance noise, both scales absolute and sampled.
DEFAULT_LIKELIHOOD = LikelihoodConfig(
    observables=(
        NoiseModel("F", family="student_t", noise="absolute", nu=4.0),
        NoiseModel("dC", family="normal", noise="absolute"),
    )
)

_OBS_KEYS = {"family", "noise", "sigma", "sigma_unit", "nu"}


def likelihood_from_mapping(table: Mapping[str, Any], *, source: str) -> LikelihoodConfig:
    """Parse a run file's ``[likelihood]`` table."""
    allowed_top = {"observables", "prior_only", "discrepancy", "baseline", *OBSERVABLES}
    unknown = sorted(set(table) - allowed_top)
    if unknown:
        raise LikelihoodError(
            f"{source}: unknown key(s) {unknown} in [likelihood]; allowed: {sorted(allowed_top)}"
        )
    observables = table.get("observables", list(OBSERVABLES))
    if not isinstance(observables, list) or any(o not in OBSERVABLES for o in observables):
        raise LikelihoodError(
            f"{source}: likelihood.observables = {observables!r}; "
            f"allowed: a list drawn from {list(OBSERVABLES)}"
        )
    prior_only = table.get("prior_only", False)
    if not isinstance(prior_only, bool):
        raise LikelihoodError(
            f"{source}: likelihood.prior_only = {prior_only!r}: must be true or false"
        )
    if prior_only and observables:
        raise LikelihoodError(
            f"{source}: likelihood.prior_only = true with observables = {observables!r}; "
            "sampling the prior needs observables = []"
        )
    if not observables and not prior_only:
        raise LikelihoodError(
            f"{source}: likelihood.observables = []: a run needs at least one observable "
            f"from {list(OBSERVABLES)} (with none, the 'posterior' is the prior and nothing "
            "is learned from the data; to sample the prior on purpose add prior_only = true)"
        )
    if len(set(observables)) != len(observables):
        raise LikelihoodError(
            f"{source}: likelihood.observables = {observables!r} repeats an entry"
        )
    result = []
    for name in OBSERVABLES:
        sub = table.get(name, {})
        if not isinstance(sub, Mapping):
            raise LikelihoodError(f"{source}: likelihood.{name} must be a table")
        bad = sorted(set(sub) - _OBS_KEYS)
        if bad:
            raise LikelihoodError(
                f"{source}: unknown key(s) {bad} in [likelihood.{name}]; "
                f"allowed: {sorted(_OBS_KEYS)}"
            )
        if name not in observables:
            continue
        default = DEFAULT_LIKELIHOOD.get(name)
        assert default is not None  # every observable has a default model
        family = sub.get("family", default.family)
        noise = sub.get("noise", default.noise)
        sigma = _sigma_from_table(sub, name, noise, source)
        nu_raw = sub.get("nu")
        dist = FAMILIES.get(family) if isinstance(family, str) else None
        if dist is not None and dist.shape is not None and nu_raw is None:
            nu_raw = dist.default_shape
        nu_sampled = nu_raw == "sampled"
        if (
            nu_raw is not None
            and not nu_sampled
            and (isinstance(nu_raw, bool) or not isinstance(nu_raw, (int, float)))
        ):
            raise LikelihoodError(
                f"{source}: likelihood.{name}.nu = {nu_raw!r}; "
                "allowed: a positive number or 'sampled'"
            )
        try:
            result.append(
                NoiseModel(
                    name,
                    family=family,
                    noise=noise,
                    sigma=sigma,
                    nu=None if nu_sampled or nu_raw is None else float(nu_raw),
                    nu_sampled=nu_sampled,
                )
            )
        except LikelihoodError as err:
            raise LikelihoodError(f"{source}: {err}") from None
    return LikelihoodConfig(
        observables=tuple(result),
        discrepancy=_discrepancy_from_table(table, observables, source),
        baseline=_baseline_from_table(table.get("baseline", {}), source),
    )


# ``[likelihood] discrepancy = ["F"]``: the likelihood sees ``model (1 + delta_<obs>)``,
# one sampled relative error per observable, its prior from the prior file.


def discrepancy_name(observable: str) -> str:
    """The parameter of ``observable``'s model discrepancy, ``delta_<observable>``."""
    return f"delta_{observable}"


def _discrepancy_from_table(
    table: Mapping[str, Any], observables: list[str], source: str
) -> tuple[str, ...]:
    raw = table.get("discrepancy", [])
    if (
        not isinstance(raw, list)
        or any(o not in OBSERVABLES for o in raw)
        or len(set(raw)) < len(raw)
    ):
        raise LikelihoodError(
            f"{source}: likelihood.discrepancy = {raw!r}; allowed: a list without repeats "
            f"drawn from {list(OBSERVABLES)}"
        )
    unused = [o for o in raw if o not in observables]
    if unused:
        raise LikelihoodError(
            f"{source}: likelihood.discrepancy = {raw!r} names {unused}, which "
            f"likelihood.observables = {observables!r} does not use"
        )
    return tuple(o for o in OBSERVABLES if o in raw)


_BASELINE_KEYS = {"zero_noise", "zero_noise_unit", "drift", "prior_sd", "prior_unit"}


def _baseline_from_table(sub: Any, source: str) -> BaselineConfig:
    """``[likelihood.baseline]``: the zero readings' noise, a drift, a prior on ``C0``."""
    if not isinstance(sub, Mapping):
        raise LikelihoodError(f"{source}: likelihood.baseline must be a table")
    bad = sorted(set(sub) - _BASELINE_KEYS)
    if bad:
        raise LikelihoodError(
            f"{source}: unknown key(s) {bad} in [likelihood.baseline]; "
            f"allowed: {sorted(_BASELINE_KEYS)}"
        )
    drift = sub.get("drift", False)
    if not isinstance(drift, bool):
        raise LikelihoodError(
            f"{source}: likelihood.baseline.drift = {drift!r}: must be true or false"
        )

    def scale(key: str, default: str) -> float | None:
        value = sub.get(key, default)
        if value == default:
            return None
        unit_key = "prior_unit" if key == "prior_sd" else key + "_unit"
        unit = sub.get(unit_key)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise LikelihoodError(
                f"{source}: likelihood.baseline.{key} = {value!r}; "
                f"allowed: {default!r} or a positive number with {unit_key}"
            )
        if unit is None or unit not in _UNITS["dC"]:
            raise LikelihoodError(
                f"{source}: likelihood.baseline.{unit_key} = {unit!r}; "
                f"a number for {key} needs one of {list(_UNITS['dC'])}"
            )
        if not (math.isfinite(value) and value > 0):
            raise LikelihoodError(
                f"{source}: likelihood.baseline.{key} = {value!r} {unit}: "
                "must be positive and finite"
            )
        return float(value) * _UNITS["dC"][unit]

    return BaselineConfig(
        zero_noise=scale("zero_noise", "same"), drift=drift, prior_sd=scale("prior_sd", "flat")
    )


def _sigma_from_table(sub: Mapping[str, Any], name: str, noise: str, source: str) -> float | None:
    """A ``[likelihood.NAME]`` table's fixed noise scale in SI (or a fraction); None if sampled."""
    sigma_raw = sub.get("sigma", "sampled")
    if sigma_raw == "sampled":
        return None
    if not isinstance(sigma_raw, (int, float)) or isinstance(sigma_raw, bool):
        raise LikelihoodError(
            f"{source}: likelihood.{name}.sigma = {sigma_raw!r}; "
            "allowed: 'sampled' or a positive number"
        )
    if noise == "absolute":
        unit = sub.get("sigma_unit")
        if unit is None or unit not in _UNITS[name]:
            raise LikelihoodError(
                f"{source}: likelihood.{name}.sigma_unit = {unit!r}; "
                f"a fixed absolute sigma needs one of {list(_UNITS[name])}"
            )
        if not (math.isfinite(sigma_raw) and sigma_raw > 0):
            raise LikelihoodError(
                f"{source}: likelihood.{name}.sigma = {sigma_raw!r} {unit}: "
                "a fixed noise scale must be positive and finite"
            )
        return float(sigma_raw) * _UNITS[name][unit]
    if "sigma_unit" in sub and sub["sigma_unit"] != "1":
        raise LikelihoodError(
            f"{source}: likelihood.{name}.sigma_unit = {sub['sigma_unit']!r}; "
            "proportional noise is a fraction of the model, unit '1'"
        )
    if not (math.isfinite(sigma_raw) and sigma_raw > 0):
        raise LikelihoodError(
            f"{source}: likelihood.{name}.sigma = {sigma_raw!r} (a fraction of the "
            "model): a fixed noise scale must be positive and finite"
        )
    return float(sigma_raw)
