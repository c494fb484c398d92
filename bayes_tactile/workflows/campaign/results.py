"""Results of a campaign, read from its members' files.

The table (one row per member, with elpd-LOO), the LOO comparison of the likelihood
choices and the prior sensitivity of every posterior median. LOO leaves out one
displacement at a time: the observables measured there (force and capacitance) go
together, so PSIS-LOO runs on the sum of their pointwise log-likelihoods, the
package's one joint LOO (:func:`bayes_tactile.inference.loo.joint_loo`).
"""

from __future__ import annotations

import os
import re
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bayes_tactile.inference import loo as model_checking
from bayes_tactile.io import inference_data
from bayes_tactile.physics import parameters as parameter_table
from bayes_tactile.workflows.campaign.execute import member_status
from bayes_tactile.workflows.campaign.members import FINISHED, Member, finished_summary

#: Columns of the table per parameter (``<p>_<suffix>``; the first four carry the SI unit).
_PARAMETER_COLUMNS = ("q05", "q50", "q95", "sd", "r_hat", "ess_bulk")
_LOO_COLUMNS = ("elpd_loo", "elpd_loo_se", "p_loo", "pareto_k_max")


def joint_loo_data(directory: Path) -> tuple[Any, list[str]]:
    """A run's ``posterior.nc`` with ``log_likelihood.joint``, and the observables' names."""
    idata = inference_data.read(directory / "posterior.nc")
    names = [str(v) for v in idata.log_likelihood.data_vars]
    idata.log_likelihood["joint"] = model_checking.joint_log_likelihood(idata, names)
    return idata, names


def member_loo(loaded: tuple[Any, list[str]]) -> dict[str, Any]:
    """PSIS-LOO of a finished run (data from :func:`joint_loo_data`).

    Returns ``elpd_loo``, ``elpd_loo_se``, ``p_loo``, ``pareto_k_max``,
    ``n_pareto_k_high`` (k above ArviZ's threshold ``min(1 - 1/log10(S), 0.7)``),
    ``observables``, ``n_points`` and ``warnings`` (ArviZ's, kept instead of printed).
    """
    idata, names = loaded
    loo = model_checking.joint_loo(idata, names)
    n_samples = idata.posterior.sizes["chain"] * idata.posterior.sizes["draw"]
    khat = np.asarray(loo.pareto_k)
    return {
        "elpd_loo": float(loo.elpd),
        "elpd_loo_se": float(loo.se),
        "p_loo": float(loo.p_loo),
        "pareto_k_max": float(np.max(khat)),
        "n_pareto_k_high": int(np.sum(khat > min(1 - 1 / np.log10(n_samples), 0.7))),
        "observables": names,
        "n_points": int(khat.size),
        "warnings": sorted(loo.warnings),
    }


def member_details(
    members: Sequence[Member],
    *,
    loo: bool = True,
    records: Mapping[str, Mapping[str, Any]] | None = None,
) -> dict[str, dict[str, Any]]:
    """State of every member from its files, by name.

    Each entry: ``status``, ``message``, ``wall_time_s``, ``attempts``, ``summary`` (or
    None) and ``loo`` (or None; ``{"error": ...}`` if it failed). ``records``, this
    call's attempts, stand for members whose directory could not be written.
    """
    records = records or {}
    details: dict[str, Any] = {}
    for member in members:
        status, message, wall, attempts = member_status(member, records.get(member.name))
        summary = finished_summary(member) if status in FINISHED else None
        loo_result = None
        if summary is not None and loo:
            try:
                loaded = joint_loo_data(member.directory)
                loo_result = {**member_loo(loaded), "_loaded": loaded}  # for compare_likelihoods
            except Exception as err:  # a LOO that cannot be computed is a cell, not a crash
                loo_result = {"error": f"{type(err).__name__}: {err}"}
        details[member.name] = {
            "status": status,
            "message": message,
            "wall_time_s": wall,
            "attempts": attempts,
            "summary": summary,
            "loo": loo_result,
        }
    return details


def worst_diagnostics(summary: Mapping[str, Any]) -> tuple[float | None, float | None]:
    """The largest R-hat and the smallest bulk ESS over a summary's parameters."""
    pars = summary["parameters"].values()
    rhats = [e["r_hat"] for e in pars if e.get("r_hat") is not None]
    esss = [e["ess_bulk"] for e in pars if e.get("ess_bulk") is not None]
    return (max(rhats) if rhats else None), (min(esss) if esss else None)


def _row(member: Member, d: Mapping[str, Any], setting_keys, parameters, root: Path) -> list:
    summary = d["summary"]
    row: list[Any] = [member.name, *(member.settings.get(k) for k in setting_keys), d["status"]]
    if summary is None:
        row += [None, d["attempts"], d["wall_time_s"], None, None, None, None]
        row += [None] * (len(_PARAMETER_COLUMNS) * len(parameters))
    else:
        row += [
            bool(summary["converged"]),
            d["attempts"],
            d["wall_time_s"],
            summary["steps"],
            summary["tau_max"],
            *worst_diagnostics(summary),
        ]
        for p in parameters:
            entry = summary["parameters"].get(p, {})
            row += [entry.get(column) for column in _PARAMETER_COLUMNS]
    loo_result = d["loo"] or {}
    if "error" in loo_result:
        row += [None] * len(_LOO_COLUMNS) + [loo_result["error"]]
    else:
        row += [loo_result.get(c) for c in _LOO_COLUMNS]
        row.append("; ".join(loo_result["warnings"]) if loo_result else None)
    return row + [d["message"], os.path.relpath(member.directory, root)]


def campaign_table(
    members: Sequence[Member],
    *,
    root: Path,
    loo: bool = True,
    records: Mapping[str, Mapping[str, Any]] | None = None,
) -> tuple[list[str], list[list[Any]], dict[str, Any]]:
    """One row per member from the files on disk: (header, rows, :func:`member_details`).

    Columns: ``member``, the settings, ``status``, ``converged``, ``attempts``,
    ``wall_time_s``, ``steps``, ``tau_max``, ``rhat_max``, ``ess_bulk_min``, per
    parameter ``<p>_q05``, ``<p>_q50``, ``<p>_q95``, ``<p>_sd`` (SI unit in brackets),
    ``<p>_r_hat``, ``<p>_ess_bulk``, then ``elpd_loo``, ``elpd_loo_se``, ``p_loo``,
    ``pareto_k_max``, ``loo_warning``, ``message`` and ``directory`` (relative to ``root``).
    """
    setting_keys = list(dict.fromkeys(k for m in members for k in m.settings))
    details = member_details(members, loo=loo, records=records)
    units: dict[str, str] = {}
    for member in members:
        summary = details[member.name]["summary"]
        for name, entry in (summary or {}).get("parameters", {}).items():
            units.setdefault(name, entry.get("unit", "1"))
    parameters = parameter_table.order(units)
    header = [
        "member",
        *setting_keys,
        "status",
        "converged",
        "attempts",
        "wall_time_s [s]",
        "steps",
        "tau_max [steps]",
        "rhat_max",
        "ess_bulk_min",
    ]
    for p in parameters:
        header += [f"{p}_{c} [{units[p]}]" for c in _PARAMETER_COLUMNS[:4]]
        header += [f"{p}_{c}" for c in _PARAMETER_COLUMNS[4:]]
    header += [*_LOO_COLUMNS, "loo_warning", "message", "directory"]
    rows = [_row(m, details[m.name], setting_keys, parameters, root) for m in members]
    return header, rows, details


def _groups(members: Sequence[Member], vary: str) -> dict[str, list[Member]]:
    """Members that agree on every setting except ``vary``, by a label of what they share."""
    groups: dict[str, list[Member]] = {}
    for member in members:
        key = ", ".join(f"{k} = {v}" for k, v in member.settings.items() if k != vary)
        groups.setdefault(key, []).append(member)
    return groups


def arviz_messages(caught: Sequence[warnings.WarningMessage]) -> list[str]:
    """First sentences of ArviZ's user warnings (Pareto k); library deprecations are dropped."""
    return sorted(
        {
            re.split(r"\.\s", str(w.message).strip(), maxsplit=1)[0].rstrip(".")
            for w in caught
            if issubclass(w.category, UserWarning)
            and not issubclass(w.category, (DeprecationWarning, FutureWarning))
        }
    )


def compare_likelihoods(
    members: Sequence[Member], details: Mapping[str, Any]
) -> list[dict[str, Any]]:
    """ArviZ LOO comparison of the likelihood choices within each group sharing data.

    Members that agree on dataset, design, prior and seed are compared with
    :func:`arviz.compare` (the joint pointwise log-likelihood, stacking weights).
    Per group: ``group`` and ``rows`` (per likelihood: rank, elpd_loo, p_loo,
    elpd_diff, dse, weight, se, warning) and ``warnings``, or a ``note`` when fewer
    than two members finished or they use different observables (so different data).
    """
    out: list[dict[str, Any]] = []
    for label, group in _groups(members, "likelihood").items():
        if len(group) < 2:
            continue
        finished = [m for m in group if details[m.name]["summary"] is not None]
        if len(finished) < 2:
            out.append({"group": label, "note": "fewer than two finished members"})
            continue
        datas = {}
        observables = set()
        for m in finished:
            cached = (details[m.name].get("loo") or {}).get("_loaded")
            idata, names = cached if cached is not None else joint_loo_data(m.directory)
            datas[str(m.settings["likelihood"])] = idata
            observables.add(tuple(names))
        if len(observables) > 1:
            note = f"not comparable: the members use different observables {sorted(observables)}"
            out.append({"group": label, "note": note})
            continue
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            table = inference_data.compare(datas, var_name="joint")
        numbers = ("elpd_loo", "p_loo", "elpd_diff", "dse", "se", "weight")
        rows = [
            {
                "likelihood": name,
                "rank": int(r["rank"]),
                **{k: float(r[k]) for k in numbers},
                "warning": bool(r["warning"]),
            }
            for name, r in table.iterrows()
        ]
        out.append({"group": label, "rows": rows, "warnings": arviz_messages(caught)})
    return out


def _shift(entry: Mapping | None, ref: Mapping | None, own: bool) -> float | None:
    """``(median - median_ref)`` in the reference's posterior sd (``own``: in the entry's)."""
    if entry is None or ref is None or ref.get("fixed") or entry.get("fixed"):
        return None
    if not ref["sd"] > 0 or not entry["sd"] > 0:
        return None
    return (entry["q50"] - ref["q50"]) / (entry if own else ref)["sd"]


def prior_sensitivity(
    members: Sequence[Member], details: Mapping[str, Any], prior_order: Sequence[str]
) -> list[dict[str, Any]]:
    """How far each posterior median moves between prior files, in posterior sd.

    Within each group of members that agree on everything but the prior, the
    reference is the first prior of the campaign file; for every other prior and
    parameter, ``shift = (median - median_ref) / sd_ref``: ``|shift| < 1`` means the
    prior moves the answer by less than its own uncertainty. ``shifts_own`` divides
    by the other member's sd instead: a wide reference prior makes a weakly
    identified parameter (C1 or C2 alone, docs/paper.md §6) look stable in its own
    units although a narrow prior moves it by many of its sds. Fixed parameters have
    no shift (None). Per group: ``group``, ``reference``, ``priors`` (the others),
    ``parameters``, ``shifts`` and ``shifts_own`` (parameter -> one value per other prior).
    """
    out = []
    for label, group in _groups(members, "prior").items():
        finished = {
            str(m.settings["prior"]): details[m.name]["summary"]
            for m in group
            if details[m.name]["summary"] is not None
        }
        order = [p for p in prior_order if p in finished]
        if len(order) < 2:
            continue
        reference, others = order[0], order[1:]
        ref = finished[reference]["parameters"]
        names = parameter_table.order(n for s in finished.values() for n in s["parameters"])
        shifts: dict[str, list[float | None]] = {}
        shifts_own: dict[str, list[float | None]] = {}
        for name in names:
            entries = [finished[prior]["parameters"].get(name) for prior in others]
            shifts[name] = [_shift(e, ref.get(name), own=False) for e in entries]
            shifts_own[name] = [_shift(e, ref.get(name), own=True) for e in entries]
        out.append(
            {
                "group": label,
                "reference": reference,
                "priors": others,
                "parameters": names,
                "shifts": shifts,
                "shifts_own": shifts_own,
            }
        )
    return out
