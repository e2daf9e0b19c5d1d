"""Progress meters: objects that say how a long host-side loop reports its progress.

Like diffrax's progress meters, a meter is an option passed to a run, never a flag: the
library's default is `NoProgressMeter()` (silent); the command line passes a
`TqdmProgressMeter` unless `--no-progress` is given.
"""

from __future__ import annotations

import abc
import sys

import equinox as eqx


class AbstractProgressMeter(eqx.Module):
    """How a loop over chunks, objectives or design points reports progress."""

    @abc.abstractmethod
    def open(self, iterable=None, *, total: int | None = None, label: str = "", unit: str = "it"):
        """A bar over `iterable` (or one updated by hand up to `total`), with `update(k)`
        and `close()`. `label` names the loop when the meter has no description of its own.
        """

    @abc.abstractmethod
    def labelled(self, description: str) -> AbstractProgressMeter:
        """The same kind of meter, with its bars labelled `description`."""


class NoProgressMeter(AbstractProgressMeter):
    """Shows nothing."""

    def open(self, iterable=None, *, total: int | None = None, label: str = "", unit: str = "it"):
        return _bar(iterable, total, label, unit, disable=True)

    def labelled(self, description: str) -> NoProgressMeter:
        del description
        return self


class TqdmProgressMeter(AbstractProgressMeter):
    """A tqdm bar on stderr.

    **Fields:** `description`: the bar's label (default: the loop's own label).
    """

    description: str = eqx.field(static=True, default="")

    def open(self, iterable=None, *, total: int | None = None, label: str = "", unit: str = "it"):
        return _bar(iterable, total, self.description or label, unit, disable=False)

    def labelled(self, description: str) -> TqdmProgressMeter:
        return TqdmProgressMeter(description)


def _bar(iterable, total, description, unit, disable: bool):
    from tqdm.auto import tqdm

    return tqdm(
        iterable,
        total=total,
        desc=description,
        unit=unit,
        file=sys.stderr,
        smoothing=0.1,
        disable=disable,
    )
