"""The text report of ``python -m benchmarks.run``: one function per section.

Each ``_section`` function turns that section's results (the dict its ``bench_*``
function returned) into Markdown lines; :func:`report` joins those present, in the
order of :data:`SECTION_ORDER`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from benchmarks.baseline import baseline_lines
from benchmarks.common import fmt
from benchmarks.fe import fe_lines
from benchmarks.peers import peers_lines
from benchmarks.plan import plan_lines
from benchmarks.report_time import report_time_lines
from benchmarks.runscale import runscale_lines
from benchmarks.startup import startup_lines


def _machine(m: dict[str, Any]) -> list[str]:
    lines = [
        f"nproc {m['nproc']}; load average at start {m['load_average']}",
        f"host speed (a fixed workload; compare across sessions): a Python loop of 1e6 "
        f"additions {m['host_speed']['python_loop_ms']:.0f} ms, a small numpy operation "
        f"{m['host_speed']['numpy_op_us']:.2f} us",
        "```",
        m["lscpu"],
        "```",
    ]
    return lines + ["versions: " + ", ".join(f"{k} {v}" for k, v in m["versions"].items()), ""]


def _throughput(r: dict[str, Any]) -> list[str]:
    lines = ["## a. log-posterior throughput (walker-evaluations/s)", ""]
    lines += [
        f"agreement with the naive reference: max rel. difference {r['agreement_max_rel']:.2g}",
        "",
    ]
    lines += ["| walkers | ours | naive | speed-up |", "|---|---|---|---|"]
    for w, row in r["walkers"].items():
        ours, naive = row["ours_walker_evals_per_s"], row["naive_walker_evals_per_s"]
        lines.append(f"| {w} | {fmt(ours)} | {fmt(naive)} | {fmt(row['speedup'], 'x')} |")
    lines.append("")
    for key in ("sampler_overhead", "sampler_overhead_de_snooker"):
        if key in r:
            lines += _sampler_overhead(r[key]) + [""]
    return lines


def _sampler_overhead(o: dict[str, Any]) -> list[str]:
    us = {
        key: {k: v * 1e6 if k != "n" else v for k, v in o[key].items()}
        for key in o
        if (key.endswith("_cpu_s") or key.endswith("_wall_s")) and o[key] is not None
    }
    cpu = o["overhead_cpu_s"]["median"]
    verdict = "met" if cpu < o["target_s"] else "**missed**"
    return [
        f"### a2. sampler overhead per step ({o['ensembles']} x {o['walkers']} walkers, "
        f"{o['moves']}, {o['steps_per_repeat']} steps per repeat)",
        "",
        "| per step | CPU | wall |",
        "|---|---|---|",
        f"| outside the log-posterior | {fmt(us['overhead_cpu_s'], ' us')} | "
        f"{fmt(us['overhead_wall_s'], ' us')} |",
        f"| the log-posterior ({o['log_posterior_calls_per_step']:.2f} calls) | "
        f"{fmt(us['log_posterior_cpu_s'], ' us')} | {fmt(us['log_posterior_wall_s'], ' us')} |",
        "",
        f"target: overhead < {o['target_s'] * 1e6:.0f} us (CPU): {verdict}",
    ]


def _converged(r: dict[str, Any]) -> list[str]:
    o = r["ours"]
    lines = ["## b. time to a converged posterior (runs/paper-table1.toml)", ""]
    lines.append(
        f"ours: wall {fmt(o['wall_s'], ' s')}, CPU {fmt(o['cpu_s'], ' s')}, steps {o['steps']}"
    )
    if "cold_process_wall_s" in o:
        lines.append(
            f"ours, fresh interpreter incl. imports: {fmt(o['cold_process_wall_s'], ' s')}"
        )
    lines.append(f"ours: min bulk ESS {fmt(o['min_ess_bulk'])}, ESS/s {fmt(o['min_ess_per_s'])}")
    if "naive" in r:
        n = r["naive"]
        lines.append(
            f"naive emcee: {n['walkers']} walkers x {n['steps']} steps in {n['wall_s']:.1f} s, "
            f"min bulk ESS {n['min_ess_bulk']:.0f}, ESS/s {n['min_ess_per_s']:.1f}, "
            f"tau {n['tau_max']:.0f}"
        )
        lines.append(f"ESS/s ratio: {r['ess_per_s_ratio']:.1f}x")
    return lines + [""]


def _checkpoint(r: dict[str, Any]) -> list[str]:
    lines = ["## c. checkpoint cost", ""]
    with_, without = fmt(r["with_checkpoint_s"], " s"), fmt(r["without_checkpoint_s"], " s")
    lines.append(f"with {with_}, without {without}")
    lines += [
        f"overhead (pairwise) {fmt(r['overhead_pairwise'])}; "
        f"of medians {r['overhead_of_medians']:.3f}",
    ]
    if "write_seconds_per_run" in r:
        lines.append(
            f"{r['writes_per_run']} writes per run take "
            f"{fmt(r['write_seconds_per_run'], ' s')} = {fmt(r['write_share_of_run'])} "
            "of the run (in the bookkeeping thread)"
        )
    return lines + [""]


def _bands(r: dict[str, Any]) -> list[str]:
    cpu = r.get("dC_bands_at_fixed_force_cpu_s")
    return [
        "## d. predictive bands",
        "",
        f"{r['draws']} draws x {r['force_grid']} forces, dC_bands_at_fixed_force: "
        f"{fmt(r['dC_bands_at_fixed_force_s'], ' s')}"
        + (f", CPU {fmt(cpu, ' s')}" if cpu is not None else ""),
        f"curves + bands_at_fixed_force (mean band only): {fmt(r['bands_at_fixed_force_s'], ' s')}",
        "",
    ]


def _posterior_line(r: dict[str, Any]) -> str:
    return f"posterior: {r['posterior']}" + (
        f" ({r['fit_s']:.1f} s)" if r["fit_s"] is not None else ""
    )


def _compare(r: dict[str, Any]) -> list[str]:
    lines = [
        f"## d. design comparison ({r['config']}, transfer)",
        "",
        _posterior_line(r),
        f"{r['draws']} draws, {r['designs']} designs + a sweep of {r['sweep_values']}",
        f"compute_comparison: {fmt(r['compute_comparison_s'], ' s')}",
        f"compute_comparison without the sweep: "
        f"{fmt(r['compute_comparison_without_sweep_s'], ' s')}",
        f"  read + subsample the posterior: {fmt(r['read_posterior_s'], ' s')}",
        f"  design_metrics of the three designs: {fmt(r['metrics_three_designs_s'], ' s')}",
        f"compare() with report and figures: {fmt(r['compare_in_process_s'], ' s')}",
    ]
    if "compare_command_cold_s" in r:
        cold = fmt(r["compare_command_cold_s"], " s")
        lines.append(f"bayes-tactile compare, fresh interpreter: {cold}")
    return lines + [""]


def _scaling(r: dict[str, Any]) -> list[str]:
    lines = [
        "## e. scaling",
        "",
        "| data points | walkers | per call | ns per walker x point |",
        "|---|---|---|---|",
    ]
    for row in r["rows"]:
        lines.append(
            f"| {row['data_points']} | {row['walkers']} | {fmt(row['per_call_s'], ' s')} "
            f"| {fmt(row['ns_per_walker_point'])} |"
        )
    return lines + [""]


def _options(r: dict[str, Any]) -> list[str]:
    lines = [
        "## f. sampler options",
        "",
        "| moves | walkers | steps | tau max | time to summary | min ESS | ESS/s |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in r["rows"]:
        cells = [row["moves"], row["walkers"], fmt(row["steps"]), fmt(row["tau_max"])]
        cells += [fmt(row["wall_s"], " s"), fmt(row["min_ess_bulk"]), fmt(row["min_ess_per_s"])]
        lines.append("| " + " | ".join(str(c) for c in cells) + " |")
    return lines + [""]


#: Two workers at least this much faster than one, and the
#: 200-replicate SBC on two workers in under this many seconds.
SPEEDUP_TARGET = 1.9
SBC_TARGET_S = 180.0


def _verdict(met: bool) -> str:
    return "met" if met else "MISSED"


def _campaign(r: dict[str, Any]) -> list[str]:
    serial = [
        r["one_worker_s"]["median"] - r["one_worker_fits_span_s"]["median"],
        r["two_workers_s"]["median"] - r["two_workers_fits_span_s"]["median"],
    ]
    small = r["speedup_two_over_one"]["median"]
    lines = [
        f"## g. campaigns and SBC (runs/sbc-default.toml, {r['replicates']} replicates)",
        "",
        f"one worker: {fmt(r['one_worker_s'], ' s')}, "
        f"{fmt(r['replicates_per_minute_one'])} replicates/min",
        f"two workers: {fmt(r['two_workers_s'], ' s')}, "
        f"{fmt(r['replicates_per_minute_two'])} replicates/min",
        f"speed-up of two workers over one: {fmt(r['speedup_two_over_one'], 'x')} (whole call, "
        f"{r['replicates']} replicates, of which {serial[0]:.1f} s and {serial[1]:.1f} s do not "
        "divide over workers: the pool's start, the rank analysis, the report)"
        + (
            ""
            if "full" in r
            else f"; target >= {SPEEDUP_TARGET:g}x: {_verdict(small >= SPEEDUP_TARGET)}"
        ),
        f"fits alone: one worker {fmt(r['one_worker_fits_span_s'], ' s')}, two "
        f"{fmt(r['two_workers_fits_span_s'], ' s')}, speed-up "
        f"{fmt(r['speedup_fits_two_over_one'], 'x')}",
        f"cores one fit keeps busy (CPU s per wall s): {fmt(r['one_fit_cores_busy'])}",
    ]
    if "full" in r:
        f, one = r["full"], r["full_one_worker"]
        lines.append(
            f"full SBC, {f['replicates']} replicates on {f['workers']} workers: "
            f"{f['wall_s']:.0f} s ({f['wall_s'] / 60:.1f} min), {f['counts']}"
            + (
                f" (target < {SBC_TARGET_S:g} s: {_verdict(f['wall_s'] < SBC_TARGET_S)})"
                if (f["replicates"], f["workers"]) == (200, 2)
                else ""
            )
        )
        speedup = one["wall_s"] / f["wall_s"]
        lines.append(
            f"the same on one worker: {one['wall_s']:.0f} s; two workers over one "
            f"{speedup:.2f}x whole call, {one['fits_span_s'] / f['fits_span_s']:.2f}x the fits "
            f"(target >= {SPEEDUP_TARGET:g}x: {_verdict(speedup >= SPEEDUP_TARGET)})"
        )
    return lines + [""]


def _stopping(r: dict[str, Any]) -> list[str]:
    lines = [
        f"## h. stopping rules on fixed {r['steps']}-step chains",
        "",
        '| problem | 50 tau holds (the length condition of stop = "ess") '
        "| + 1% rule, each ensemble (0.1.0) | + 1% rule, pooled (0.2-0.6) | ms per step |",
        "|---|---|---|---|---|",
    ]
    for row in r["rows"]:
        cells = [row["problem"], row["fifty"], row["each"], row["pooled"]]
        cells.append(f"{row['ms_per_step']:.2f}")
        lines.append("| " + " | ".join(str(c) for c in cells) + " |")
    s = r["summary"]

    def steps(k):
        x = s[k]
        return f"{x['median']:,.0f} [{x['min']:,.0f}-{x['max']:,.0f}]" if x else "-"

    lines.append(
        "| median [range] | " + " | ".join(steps(k) for k in ("fifty", "each", "pooled")) + " | |"
    )
    return lines + [""]


def _against(s: dict[str, Any], target: float) -> str:
    """A timing beside its target, and whether the median meets it."""
    verdict = "met" if s["median"] < target else "MISSED"
    return f"{fmt(s, ' s')} (target < {target:g} s: {verdict})"


def _against_both(r: dict[str, Any], wall: str, cpu: str, target: float) -> str:
    """Wall and CPU time beside the target, with the verdict of each."""
    if cpu not in r:
        return _against(r[wall], target)

    def verdict(s: dict[str, Any]) -> str:
        return "met" if s["median"] < target else "MISSED"

    return (
        f"wall {fmt(r[wall], ' s')}, CPU {fmt(r[cpu], ' s')} (target < {target:g} s: "
        f"{verdict(r[cpu])} on CPU, {verdict(r[wall])} on wall)"
    )


def _cpu(r: dict[str, Any], key: str) -> str:
    """``, CPU <spread>`` when the section measured it (steadier on a loaded machine)."""
    return f", CPU {fmt(r[key], ' s')}" if key in r else ""


def _predict(r: dict[str, Any]) -> list[str]:
    lo, hi = r["readings_fF"]
    n, k = r["readings"], r["grid_readings"]
    methods = ", ".join(f"{m} {c}" for m, c in sorted(r["batch_methods"].items()))
    lines = [
        f"## i. batch predictions ({n:,} readings, C0 - C = {lo:g}-{hi:g} fF)",
        "",
        _posterior_line(r) + f"; {r['draws']} draws",
        f"load_run: {fmt(r['load_run_s'], ' s')}",
        f"forces_from_capacitances, {n:,} readings on the loaded run: "
        + _against_both(r, "batch_s", "batch_cpu_s", r["batch_target_s"]),
        f"  of which ForceReadout set-up: {fmt(r['force_readout_setup_s'], ' s')}; "
        f"methods: {methods}",
        f"grid method (predict_force_from_dC), per reading over {k}: "
        f"{fmt(r['grid_per_reading_s'], ' s')}{_cpu(r, 'grid_per_reading_cpu_s')}; "
        f"for {n:,}: {fmt(r['grid_for_all_readings_s'], ' s')}",
        f"grid over batch: {fmt(r['ratio_grid_over_batch'], 'x')}"
        + (
            f", CPU {fmt(r['ratio_grid_over_batch_cpu'], 'x')}"
            if "ratio_grid_over_batch_cpu" in r
            else ""
        )
        + f"; medians differ by at most "
        f"{r['median_max_rel_difference']:.2g} (relative) at those {k} readings",
    ]
    if "batch_ess" in r:
        lines.append(
            f"batch Monte Carlo error: ESS {fmt(r['batch_ess'], '', 3)} per reading; "
            f"standard error of a median {fmt(r['batch_median_se_relative'], '', 2)} "
            "(relative)"
        )
    if "cold_command_s" in r:
        lines.append(
            "bayes-tactile predict RUN_DIR --dC 3, fresh process: "
            + _against_both(r, "cold_command_s", "cold_command_cpu_s", r["cold_target_s"])
        )
    if "load_average" in r:
        before, after = r["load_average"]
        lines.append(
            "load averages (1, 5, 15 min) before / after: "
            + " / ".join(", ".join(f"{x:.2f}" for x in v) for v in (before, after))
        )
    return lines + [""]


#: Sections in the order the report shows them, with the function that writes each.
SECTION_ORDER: tuple[tuple[str, Callable[[dict[str, Any]], list[str]]], ...] = (
    ("throughput", _throughput),
    ("converged", _converged),
    ("checkpoint", _checkpoint),
    ("bands", _bands),
    ("compare", _compare),
    ("scaling", _scaling),
    ("options", _options),
    ("campaign", _campaign),
    ("stopping", _stopping),
    ("predict", _predict),
    ("plan", plan_lines),
    ("runscale", runscale_lines),
    ("report", report_time_lines),
    ("peers", peers_lines),
    ("startup", startup_lines),
    ("fe", fe_lines),
    ("baseline", baseline_lines),
)


def report(results: dict[str, Any]) -> str:
    """The Markdown report of ``results`` (the machine, then each section measured)."""
    lines = ["# bayes_tactile benchmarks", ""] + _machine(results["machine"])
    for name, section in SECTION_ORDER:
        if name in results:
            lines += section(results[name])
    lines.append(f"load average at end {results.get('load_average_end')}")
    end = results.get("host_speed_end")
    if end:
        lines.append(
            f"host speed at end: a Python loop of 1e6 additions {end['python_loop_ms']:.0f} ms, "
            f"a small numpy operation {end['numpy_op_us']:.2f} us"
        )
    return "\n".join(lines)
