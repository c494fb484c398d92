"""Results of a campaign, read from its members' files.

The table (one row per member), the LOO comparison of the likelihood choices and
the prior sensitivity of every posterior median.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from bayes_tactile.io import inference_data
from bayes_tactile.physics import parameters as parameter_table
from bayes_tactile.workflows.campaign.execute import member_status
from bayes_tactile.workflows.campaign.loo import arviz_messages, joint_loo_data, member_loo
from bayes_tactile.workflows.campaign.members import FINISHED, Member, finished_summary


def member_details(
    members: Sequence[Member],
    *,
    loo: bool = True,
    records: Mapping[str, Mapping[str, Any]] | None = None,
) -> dict[str, dict[str, Any]]:
    """State of every member from its files, by name.

    Parameters
    ----------
    members : sequence of Member
    loo : bool
        Compute elpd-LOO of every finished member.
    records : mapping, optional
        This call's attempts by name (:func:`run_members`): they stand for a member
        whose directory could not be written.

    Returns
    -------
    dict
        By member name: ``status``, ``message``, ``wall_time_s``, ``attempts``,
        ``summary`` (or None) and ``loo`` (or None; ``{"error": ...}`` if it failed).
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
                loo_result = member_loo(member.directory, loaded=loaded)
                loo_result["_loaded"] = loaded  # reused by compare_likelihoods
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


def _header(setting_keys: Sequence[str], parameters: Sequence[str], units: Mapping[str, str]):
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
        unit = units[p]
        header += [
            f"{p}_q05 [{unit}]",
            f"{p}_q50 [{unit}]",
            f"{p}_q95 [{unit}]",
            f"{p}_sd [{unit}]",
            f"{p}_r_hat",
            f"{p}_ess_bulk",
        ]
    return header + [
        "elpd_loo",
        "elpd_loo_se",
        "p_loo",
        "pareto_k_max",
        "loo_warning",
        "message",
        "directory",
    ]


def _row(member: Member, d: Mapping[str, Any], setting_keys, parameters, root: Path) -> list:
    summary = d["summary"]
    row: list[Any] = [member.name, *(member.settings.get(k) for k in setting_keys), d["status"]]
    if summary is None:
        row += [None, d["attempts"], d["wall_time_s"], None, None, None, None]
        row += [None] * (6 * len(parameters))
    else:
        pars = summary["parameters"]
        rhats = [e["r_hat"] for e in pars.values() if e.get("r_hat") is not None]
        esss = [e["ess_bulk"] for e in pars.values() if e.get("ess_bulk") is not None]
        row += [
            bool(summary["converged"]),
            d["attempts"],
            d["wall_time_s"],
            summary["steps"],
            summary["tau_max"],
            max(rhats) if rhats else None,
            min(esss) if esss else None,
        ]
        for p in parameters:
            e = pars.get(p)
            row += (
                [None] * 6
                if e is None
                else [e["q05"], e["q50"], e["q95"], e["sd"], e.get("r_hat"), e.get("ess_bulk")]
            )
    loo_result = d["loo"]
    if loo_result and "error" not in loo_result:
        row += [
            loo_result["elpd_loo"],
            loo_result["elpd_loo_se"],
            loo_result["p_loo"],
            loo_result["pareto_k_max"],
            "; ".join(loo_result["warnings"]),
        ]
    elif loo_result:
        row += [None, None, None, None, loo_result["error"]]
    else:
        row += [None] * 5
    return row + [d["message"], os.path.relpath(member.directory, root)]


def campaign_table(
    members: Sequence[Member],
    *,
    root: Path,
    loo: bool = True,
    records: Mapping[str, Mapping[str, Any]] | None = None,
) -> tuple[list[str], list[list[Any]], dict[str, Any]]:
    """One row per member from the files on disk.

    Parameters
    ----------
    members : sequence of Member
    root : Path
        Directories are shown relative to this folder.
    loo : bool
        Compute elpd-LOO of every finished member.
    records : mapping, optional
        See :func:`member_details`.

    Returns
    -------
    header : list of str
        Settings, ``status``, ``converged``, ``wall_time_s``, ``steps``, ``tau_max``,
        ``rhat_max``, ``ess_bulk_min``, per parameter ``<p>_q05``, ``<p>_q50``,
        ``<p>_q95``, ``<p>_sd`` (SI unit in brackets), ``<p>_r_hat``, ``<p>_ess_bulk``,
        then ``elpd_loo``, ``elpd_loo_se``, ``p_loo``, ``pareto_k_max``,
        ``loo_warning``, ``message``, ``directory``.
    rows : list of lists
    details : dict
        :func:`member_details`.
    """
    setting_keys = list(dict.fromkeys(k for m in members for k in m.settings))
    details = member_details(members, loo=loo, records=records)
    parameters: list[str] = []
    units: dict[str, str] = {}
    for member in members:
        summary = details[member.name]["summary"]
        for name, entry in (summary or {}).get("parameters", {}).items():
            parameters.append(name)
            units.setdefault(name, entry.get("unit", "1"))
    parameters = parameter_table.order(parameters)
    header = _header(setting_keys, parameters, units)
    rows = [_row(m, details[m.name], setting_keys, parameters, root) for m in members]
    return header, rows, details


def _groups(members: Sequence[Member], vary: str) -> dict[tuple, list[Member]]:
    """Members that agree on every setting except ``vary``."""
    groups: dict[tuple, list[Member]] = {}
    for member in members:
        key = tuple((k, v) for k, v in member.settings.items() if k != vary)
        groups.setdefault(key, []).append(member)
    return groups


def _group_label(key: tuple) -> str:
    return ", ".join(f"{k} = {v}" for k, v in key)


def compare_likelihoods(
    members: Sequence[Member], details: Mapping[str, Any]
) -> list[dict[str, Any]]:
    """ArviZ LOO comparison of the likelihood choices within each group sharing data.

    Members that agree on dataset, design, prior and seed are compared with
    :func:`arviz.compare` (PSIS-LOO of the joint pointwise log-likelihood, stacking
    weights). Groups with fewer than two finished members, or whose members use
    different observables (so different data), are listed with a note instead.

    Returns
    -------
    list of dict
        Per group: ``group`` (label), ``rows`` (per likelihood: rank, elpd_loo, p_loo,
        elpd_diff, dse, weight, se, warning) or ``note``.
    """
    out: list[dict[str, Any]] = []
    for key, group in _groups(members, "likelihood").items():
        if len(group) < 2:
            continue
        finished = [m for m in group if details[m.name]["summary"] is not None]
        label = _group_label(key)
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
            out.append(
                {
                    "group": label,
                    "note": "not comparable: the members use different observables "
                    f"{sorted(observables)}",
                }
            )
            continue
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            table = inference_data.compare(datas, var_name="joint")
        rows = []
        for name, r in table.iterrows():
            rows.append(
                {
                    "likelihood": name,
                    "rank": int(r["rank"]),
                    "elpd_loo": float(r["elpd_loo"]),
                    "p_loo": float(r["p_loo"]),
                    "elpd_diff": float(r["elpd_diff"]),
                    "dse": float(r["dse"]),
                    "se": float(r["se"]),
                    "weight": float(r["weight"]),
                    "warning": bool(r["warning"]),
                }
            )
        out.append({"group": label, "rows": rows, "warnings": arviz_messages(caught)})
    return out


def prior_sensitivity(
    members: Sequence[Member], details: Mapping[str, Any], prior_order: Sequence[str]
) -> list[dict[str, Any]]:
    """How far each posterior median moves between prior files, in posterior sd.

    Within each group of members that agree on everything but the prior, the
    reference is the first prior of the campaign file; for every other prior and
    every parameter, ``shift = (median - median_ref) / sd_ref`` with ``sd_ref`` the
    reference member's posterior sd. ``|shift| < 1`` means the prior moves the
    answer by less than its own uncertainty. The same difference in units of the
    other member's posterior sd is reported too (``shifts_own``): a wide reference
    prior makes a weakly identified parameter (C1 or C2 alone, docs/paper.md §6)
    look stable in its own units although a narrow prior moves it by many of its
    sds. Fixed parameters have no shift (None).

    Returns
    -------
    list of dict
        Per group: ``group``, ``reference``, ``priors`` (the others), ``parameters``,
        ``shifts`` and ``shifts_own`` (parameter -> list of floats or None, one per
        other prior).
    """
    out = []
    for key, group in _groups(members, "prior").items():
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
            row: list[float | None] = []
            own: list[float | None] = []
            for prior in others:
                entry = finished[prior]["parameters"].get(name)
                r = ref.get(name)
                if (
                    entry is None
                    or r is None
                    or r.get("fixed")
                    or entry.get("fixed")
                    or not r["sd"] > 0
                    or not entry["sd"] > 0
                ):
                    row.append(None)
                    own.append(None)
                else:
                    row.append((entry["q50"] - r["q50"]) / r["sd"])
                    own.append((entry["q50"] - r["q50"]) / entry["sd"])
            shifts[name] = row
            shifts_own[name] = own
        out.append(
            {
                "group": _group_label(key),
                "reference": reference,
                "priors": others,
                "parameters": names,
                "shifts": shifts,
                "shifts_own": shifts_own,
            }
        )
    return out


def write_table(header: Sequence[str], rows: Sequence[Sequence[Any]], path: Path) -> Path:
    """Write the campaign table as CSV (full precision, atomically)."""
    from bayes_tactile.reporting.html import write_table_csv

    path.parent.mkdir(parents=True, exist_ok=True)
    return write_table_csv(rows, header, path)
