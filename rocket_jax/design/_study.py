"""The frame every design study shares: which realizations it flies, and how its blocks run.

A study (`AbstractStudy`) is N realizations on common random numbers (`Realizations`),
flown with a fixed step dt for `n_steps` steps; its `outcome(params, index)` is what
one realization gives, a typed PyTree. A job (`AbstractStudyJob`) is one compiled block
program over a study, one subclass per program kind (values, forward mode, reverse
mode): the objectives' (`_objectives`), the controller tuning's (`_control`) and the
authority study's (`_authority`). `block_results` runs a job's blocks on an executor and
hands them back in block order; `merged` adds up block moments, `per_realization`
concatenates per-realization outputs.
"""

from __future__ import annotations

import abc
from collections.abc import Iterator

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from ..ensemble._executor import AbstractExecutor, AbstractReplicatedJob, LocalDevices
from ..ensemble._realizations import Realizations
from ..integrate._grid import TimeGrid, step_count
from ..model._params import RocketParams
from ..model._sideload import SideLoadSpec

DEFAULT_GATE_WIDTH = 0.02
"""Default relative width of the smooth side-load end in design studies (`closure`)."""
DEFAULT_BLOCK = 50
"""Default realizations per compiled block (fewer when the study has fewer)."""


class AbstractStudy(eqx.Module):
    """N realizations flown to T = `n_steps` x `dt`.

    **Fields:** `realizations` (`Realizations`: side load, seed, n, block), `dt` [s] and,
    static, `n_steps` (RK4 steps to T).
    """

    realizations: eqx.AbstractVar[Realizations]
    dt: eqx.AbstractVar[Array]
    n_steps: eqx.AbstractVar[int]

    @property
    def n(self) -> int:
        """Number of realizations."""
        return self.realizations.n

    @property
    def block(self) -> int:
        """Realizations per compiled block."""
        return self.realizations.block

    @property
    def t_final(self) -> float:
        """T [s]."""
        return float(self.dt) * self.n_steps

    def with_keys(self, root_key):
        """The same study flying the realizations of `root_key`."""
        return eqx.tree_at(lambda s: s.realizations.root_key, self, root_key)

    @abc.abstractmethod
    def outcome(self, params: RocketParams, index):
        """What realization `index` gives when flown with `params` (a PyTree)."""


def study_fields(n, seed, grid: TimeGrid | None, side_load, block) -> dict:
    """The fields of an `AbstractStudy` from the arguments of `make_study` and
    `make_control_study` (their defaults: `TimeGrid()`, the smooth side-load end of
    `DEFAULT_GATE_WIDTH`, blocks of min(n, `DEFAULT_BLOCK`))."""
    grid = TimeGrid() if grid is None else grid
    if side_load is None:
        side_load = SideLoadSpec(gate_width=DEFAULT_GATE_WIDTH)
    if isinstance(n, int) and not isinstance(n, bool) and block is None:
        block = min(n, DEFAULT_BLOCK)
    return dict(
        realizations=Realizations.of_seed(side_load, n, seed, block),
        dt=jnp.asarray(grid.dt, float),
        n_steps=step_count(grid.dt, grid.t_final, 1),
    )


class AbstractStudyJob(AbstractReplicatedJob):
    """One block program over a study, for an executor: a subclass says which program
    runs (`block`)."""

    study: eqx.AbstractVar[AbstractStudy]

    @abc.abstractmethod
    def block(self, first):
        """The block program's result for the block starting at realization `first`."""

    def realization_steps_per_block(self) -> int:
        return self.study.block * self.study.n_steps

    def block_outputs(self, block_id: int):
        return self.block(jnp.asarray(block_id * self.study.block))


def block_results(job: AbstractStudyJob, executor: AbstractExecutor | None) -> Iterator:
    """The job's block results in block order, run on `executor` (default
    `LocalDevices()`: every local device, one block per CPU core after
    `use_all_cores`). A block's numbers do not depend on where it ran."""
    executor = LocalDevices() if executor is None else executor
    return executor.results(job, range(-(-job.study.n // job.study.block)))


def merged(job: AbstractStudyJob, executor: AbstractExecutor | None):
    """The merge, in block order, of block results that have a `merge` (moments)."""
    total = None
    for moments in block_results(job, executor):
        total = moments if total is None else total.merge(moments)
    return total


def per_realization(job: AbstractStudyJob, executor: AbstractExecutor | None) -> list:
    """Each output of a block program that returns per-realization arrays and, last,
    the validity mask: the outputs of realizations 0, ..., n - 1."""
    results = list(block_results(job, executor))
    *outputs, valid = (np.concatenate(parts) for parts in zip(*results, strict=True))
    return [np.asarray(out)[valid] for out in outputs]
