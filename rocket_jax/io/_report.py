"""`REPORT.md`: each quantitative statement of the paper's Sec. IV-V beside our value."""

from __future__ import annotations

import os
from pathlib import Path

from ..analysis._claims import evaluate_all
from ..core._atomic import atomic_write

_FAULT_WORDS = {
    "non_finite": "non-finite state",
    "below_pad": "below the pad",
    "euler_singularity": "at the Euler-angle singularity",
}
_MAX_INDICES = 10  # left-out realizations listed by index


def _verdict(ok: bool) -> str:
    return "agrees" if ok else "differs"


def _rows(rep) -> list[tuple[str, str, str, str]]:
    """(statement, our value, verdict, reason) of each claim of `CLAIMS`."""
    return [
        (claim.statement, finding.value_text, _verdict(finding.agrees), finding.reason)
        for claim, finding in evaluate_all(rep)
    ]


def _left_out_text(block: dict) -> str:
    """How many realizations were left out of a statistic, and why."""
    if not block["n_left_out"]:
        return "none was left out"
    kinds = ", ".join(
        f"{_FAULT_WORDS.get(kind, kind)}: {count}"
        for kind, count in block["left_out"].items()
        if count
    )
    indices = block["left_out_indices"]
    shown = ", ".join(map(str, indices[:_MAX_INDICES])) + (
        ", ..." if len(indices) > _MAX_INDICES else ""
    )
    return (
        f"{block['n_left_out']} left out for a numerical fault ({kinds}; realization(s) "
        f"{shown}; the first at t = {block['first_left_out_time_s']:g} s)"
    )


def _realizations(summary) -> list[str]:
    """Sentences on the realizations behind the statistics, the dt study's included."""
    block = summary["ensemble"]
    lines = [
        f"Each ensemble statistic holds N = {block['n_used']} of the {block['n']} "
        f"realizations: {_left_out_text(block)}."
    ]
    study = summary["dt_study"]
    runs = []
    for name, entry in study.items():
        if isinstance(entry, dict) and "n_used" in entry:
            for k, dt in enumerate(entry["dt_s"]):
                run = {
                    key: values[k] for key, values in entry.items() if key not in ("dt_s", "std")
                }
                runs.append((name, dt, run))
    faulty = [(name, dt, run) for name, dt, run in runs if run["n_left_out"]]
    if runs and not faulty:
        lines.append(f"The dt study's runs hold all N = {study['n']} realizations each.")
    for name, dt, run in faulty:
        lines.append(
            f"The dt study's `{name}` run at dt = {dt * 1e3:g} ms holds N = {run['n_used']} "
            f"of {study['n']}: {_left_out_text(run)}."
        )
    return lines


def write_report(rep, summary, path: str | os.PathLike) -> Path:
    """Write REPORT.md for a `paper.Reproduction` and its summary."""
    lines = [
        "# Paper reproduction report",
        "",
        f"`rocket-jax paper`: preset `{rep.preset}`, spatial `{rep.spatial_name}`, temporal "
        f"`{rep.temporal_name}`, dt = {rep.dt * 1e3:g} ms, N = {rep.ensemble.n}, seed "
        f"{rep.ensemble.seed}, rocket_jax {summary['package_version']}; computed in "
        f"{rep.wall_time:.0f} s.",
        "",
        *_realizations(summary),
        "",
        "| paper (Sec. IV-V) | this run | verdict | reason / note |",
        "| --- | --- | --- | --- |",
    ]
    lines += [
        "| " + " | ".join(cell.replace("|", "\\|") for cell in row) + " |" for row in _rows(rep)
    ]
    lines += [
        "",
        "Figures: `fig05`-`fig16` follow the paper's numbering; `extra_dt_study.png` shows the",
        "spread of w_y at 11 s against dt for `per_step` and `ou`, `extra_separation_line.png`",
        "one random separation line, `extra_amplitude_histogram.png` the amplitude against",
        "the Rayleigh density.",
        "",
    ]
    return atomic_write(path, lambda tmp: tmp.write_text("\n".join(lines)))
