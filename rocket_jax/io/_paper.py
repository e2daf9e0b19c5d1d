"""Files of `rocket-jax paper`: the figures, `summary.json` and `REPORT.md`."""

from __future__ import annotations

from pathlib import Path

from ..analysis._paper import Reproduction, summary
from ._figures import write_all
from ._files import write_json
from ._report import write_report


def write_paper(rep: Reproduction, out: str | Path) -> list[Path]:
    """Write figures, `summary.json` and `REPORT.md` into `out`."""

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = write_all(rep, out)
    data = summary(rep)
    paths.append(write_json(out / "summary.json", data))
    paths.append(write_report(rep, data, out / "REPORT.md"))
    return paths
