"""Monte Carlo ensembles: thousands to millions of realisations with `vmap`, in chunks.

Design, chosen so that results never depend on chunk size or on the number of devices:

- Realisation i draws its side loads from `fold_in(root_key, i)` (`sideload`).
- The compiled unit is a *block* of `BLOCK` = 100 realisations: one jitted program on one
  shape, the same for every block. A chunk is a whole number of blocks, spread
  round-robin over the local devices (each device holds a copy of the parameters) and
  launched from one host thread per device, so that the devices work concurrently (on
  CPU, launching from a single thread ran the devices one after the other: measured).
  Since every block runs the same executable, no result depends on how blocks are
  grouped or placed (a `shard_map` over a varying number of blocks compiles to
  different code and differs in the last bit). On CPU, `use_all_cores()` (called by the
  command line) makes one XLA device per core.
- Each block returns its count, mean, sum of squared deviations (M2), min and max per saved
  time and state variable, and the states at the requested time slices. The host merges
  blocks in block order with Chan's pairwise formulas, so the merged statistics are
  bit-identical for any chunking and device count.
- A chunk holds its realisations' saved states at most once, so its size follows from a
  memory budget; memory stays bounded for any N (statistics only, plus the slices).
"""

from __future__ import annotations

import dataclasses
import os
from concurrent.futures import ThreadPoolExecutor

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._version import __version__
from ..core._errors import check_range
from ..core._progress import progress as progress_bar
from ..integrate._flight import Trajectory, _fly, step_count
from ..model._dynamics import VARIABLES, State
from ..model._params import ParameterError, RocketParams
from ..model._sideload import Direct, PerStep, RandomSideLoad
from ._checkpoint import Checkpoint, fingerprint

BLOCK = 100
"""Realisations per compiled block; chunk sizes are multiples of it."""

DEFAULT_SLICE_TIMES = (1.0, 2.5, 7.0, 15.0, 25.0)
DEFAULT_MEMORY_BUDGET = 1 << 30  # bytes


@dataclasses.dataclass(frozen=True)
class EnsembleResult:
    """Statistics of an ensemble (NumPy arrays; variable order `VARIABLES`).

    **Fields:**

    - `n`, `seed`: number of realisations and root seed.
    - `t`: saved times [s], shape (n_saved,).
    - `mean`, `std` (sample, ddof = 1), `min`, `max`: shape (n_saved, 12).
    - `slice_times`: [s], shape (n_slices,); `slices`: states of every realisation at
      those times, shape (n_slices, n, 12).
    - `kept_indices`, `kept`: the `Trajectory` (stacked) of the realisations asked for.
    - `fault_indices`, `fault_times` [s], `fault_kinds` (k, 3) bool in `FAULTS` order:
      the realisations flagged for a numerical fault (`fault_flags`), the first saved time
      of a fault and its kinds. They are left out of `mean` ... `max` and `slices`, which
      then hold n - n_faulty realisations.
    """

    n: int
    seed: int
    t: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    min: np.ndarray
    max: np.ndarray
    slice_times: np.ndarray
    slices: np.ndarray
    kept_indices: np.ndarray
    kept: Trajectory | None
    fault_indices: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, np.int64))
    fault_times: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    fault_kinds: np.ndarray = dataclasses.field(
        default_factory=lambda: np.zeros((0, len(FAULTS)), bool)
    )

    @property
    def n_faulty(self) -> int:
        """Realisations flagged for a numerical fault and left out of the statistics."""
        return int(self.fault_indices.size)

    def variable(self, name: str) -> int:
        """Column index of a variable name such as `"wy_rad_s"`."""
        if name not in VARIABLES:
            raise ParameterError(f"unknown variable {name!r}; choose from {', '.join(VARIABLES)}")
        return VARIABLES.index(name)

    def kept_states(self, names=None) -> np.ndarray:
        """Kept trajectories as an array (K, n_saved, len(names)); all 12 variables by
        default, else the variables `names` in that order."""
        if self.kept is None:
            raise ParameterError("no trajectories were kept (keep=())")
        states = np.asarray(self.kept.state.as_array())
        names = VARIABLES if names is None else tuple(names)
        return states[..., [self.variable(name) for name in names]]


def _slice_indices(slice_times, save_dt: float, n_saved: int) -> np.ndarray:
    indices = []
    for time in slice_times:
        index = round(time / save_dt)
        if not (0 <= index < n_saved) or abs(index * save_dt - time) > 1e-9 * max(1.0, time):
            raise ParameterError(
                f"time slice {time} s is not a saved time: saved times are multiples of "
                f"{save_dt:g} s up to {(n_saved - 1) * save_dt:g} s"
            )
        indices.append(index)
    return np.asarray(indices, dtype=np.int64)


def _merge(total, block):
    """Chan et al. pairwise merge of (count, mean, M2, min, max); empty parts drop out."""
    if total is None or total[0] == 0:
        return block
    if block[0] == 0:
        return total
    na, ma, m2a, mina, maxa = total
    nb, mb, m2b, minb, maxb = block
    n = na + nb
    delta = mb - ma
    mean = ma + delta * (nb / n)
    m2 = m2a + m2b + delta**2 * (na * nb / n)
    return n, mean, m2, np.minimum(mina, minb), np.maximum(maxa, maxb)


FAULTS = ("non_finite", "below_pad", "euler_singularity")
"""Kinds of numerical fault a realisation is flagged for (`fault_flags`)."""
DEFAULT_EULER_MARGIN = 0.01
"""[rad] A realisation with |theta| > pi/2 - margin at a saved time is flagged: there the
Euler-angle rates of Eq. 15 divide by cos(theta) and Eq. 16 takes over."""


class EnsembleFault(RuntimeError):
    """Numerical faults stopped an ensemble (`fail_fast`, or fewer than 2 usable
    realisations)."""


def fault_flags(states, euler_margin):
    """Per realisation: which `FAULTS` occur at any saved time and the first saved index
    where any occurs (n_saved if none).

    **Arguments:** `states` (B, n_saved, 12) in `VARIABLES` order; `euler_margin` [rad].
    Below the pad means X < 0 m (the flight starts at X = 0 and must climb).

    **Returns:** `(kinds, first)`: bool (B, 3) and int (B,).
    """
    per_time = jnp.stack(
        [
            ~jnp.all(jnp.isfinite(states), axis=-1),
            states[..., 0] < 0.0,
            jnp.abs(states[..., 7]) > 0.5 * jnp.pi - euler_margin,
        ],
        axis=-1,
    )  # (B, T, 3); comparisons with NaN are false, so a NaN counts once, as non-finite
    kinds = jnp.any(per_time, axis=1)
    any_fault = jnp.any(per_time, axis=-1)  # (B, T)
    first = jnp.where(jnp.any(any_fault, axis=1), jnp.argmax(any_fault, axis=1), states.shape[1])
    return kinds, first


class _Runner(eqx.Module):
    """The compiled per-chunk computation for one ensemble configuration."""

    params: RocketParams
    spatial: eqx.Module
    temporal: eqx.Module
    root_key: jax.Array
    dt: jax.Array
    gate_width: jax.Array
    euler_margin: jax.Array
    n_steps: int = eqx.field(static=True)
    save_every: int = eqx.field(static=True)
    slice_indices: tuple = eqx.field(static=True)

    def realization(self, index):
        model = RandomSideLoad.of_realization(
            self.spatial, self.temporal, self.root_key, index, self.gate_width
        )
        return _fly(self.params, model, State.at_rest(), self.dt, self.n_steps, self.save_every)

    def block(self, indices, valid):
        states = jax.vmap(self.realization)(indices).state.as_array()  # (B, T, V)
        kinds, first = fault_flags(states, self.euler_margin)
        usable = valid & ~jnp.any(kinds, axis=1)  # faulty realisations stay out of the stats
        mask = usable[:, None, None]
        count = jnp.sum(usable)
        safe_count = jnp.maximum(count, 1)
        mean = jnp.sum(jnp.where(mask, states, 0.0), axis=0) / safe_count
        m2 = jnp.sum(jnp.where(mask, (states - mean) ** 2, 0.0), axis=0)
        low = jnp.min(jnp.where(mask, states, jnp.inf), axis=0)
        high = jnp.max(jnp.where(mask, states, -jnp.inf), axis=0)
        slices = states[:, jnp.asarray(self.slice_indices, dtype=jnp.int32), :]
        return count, mean, m2, low, high, slices, kinds, first


_run_block = eqx.filter_jit(_Runner.block)


def use_all_cores() -> bool:
    """Ask XLA for one CPU device per core, so that `run_ensemble` runs a block on each.

    Effective only before JAX's first computation (the command line calls it first
    thing); a device count set in `XLA_FLAGS` wins. Returns whether the request was made.
    """
    if "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", ""):
        return False
    try:
        jax.config.update("jax_num_cpu_devices", os.cpu_count() or 1)
    except (AttributeError, RuntimeError):  # older JAX, or backend already running
        return False
    return True


def default_chunk_size(n_saved: int, n_slices: int, memory_budget: int) -> int:
    """Realisations per chunk such that a chunk's saved states (three copies: the
    trajectories, their masked deviations and the reductions) fit `memory_budget` bytes."""
    per_realization = 8 * len(VARIABLES) * (3 * n_saved + n_slices)
    return max(1, memory_budget // (per_realization * BLOCK)) * BLOCK


def run_ensemble(
    params: RocketParams,
    n: int,
    seed: int = 0,
    *,
    spatial: eqx.Module | None = None,
    temporal: eqx.Module | None = None,
    dt: float = 1.0e-3,
    t_final: float = 25.0,
    save_every: int = 10,
    slice_times=DEFAULT_SLICE_TIMES,
    keep=(0,),
    gate_width: float = 0.0,
    chunk_size: int | None = None,
    memory_budget: int = DEFAULT_MEMORY_BUDGET,
    devices=None,
    progress: bool = True,
    description: str = "ensemble",
    euler_margin: float = DEFAULT_EULER_MARGIN,
    fail_fast: bool = False,
    checkpoint=None,
) -> EnsembleResult:
    """Fly `n` realisations of the random side load and reduce them to statistics.

    **Arguments:**

    - `params`: `RocketParams`.
    - `n`: number of realisations (>= 2).
    - `seed`: root seed; realisation i uses `fold_in(PRNGKey(seed), i)`.
    - `spatial`, `temporal`: side-load models (default `Direct()`, `PerStep()`).
    - `dt`, `t_final`, `save_every`: as in `integrate.simulate`.
    - `slice_times`: times [s] at which every realisation's state is kept (saved times);
      `()` keeps none, so that memory does not grow with `n` (statistics only).
    - `keep`: indices of realisations whose whole trajectory is returned.
    - `gate_width`: relative width of the smooth side-load end (`sideload`; default 0,
      the paper's hard switch).
    - `chunk_size`: realisations per chunk, a multiple of `BLOCK`; default from
      `memory_budget` [bytes].
    - `devices`: devices to spread blocks over (default all local devices).
    - `progress`: show a progress bar over chunks (tqdm, on stderr), labelled `description`.
    - `euler_margin` [rad]: flag a realisation once |theta| > pi/2 - margin (see `FAULTS`;
      non-finite states and X < 0 are flagged too). Flagged realisations are left out of
      the statistics and listed in the result; `fail_fast` raises `EnsembleFault` at the
      first one instead. Fewer than 2 usable realisations raise `EnsembleFault`.
    - `checkpoint`: a folder for resumable runs (`rocket_jax.checkpoint`): each finished
      chunk's partial statistics are written there atomically, and a rerun of the same
      call resumes after the last intact chunk with bit-identical final statistics.
    """
    if not (isinstance(n, int) and n >= 2):
        raise ParameterError(f"n = {n!r} is not allowed: it must be an integer >= 2")
    n_steps = step_count(float(dt), float(t_final), save_every)
    n_saved = n_steps // save_every + 1
    slice_idx = _slice_indices(tuple(float(s) for s in slice_times), save_every * dt, n_saved)
    keep = np.asarray(keep, dtype=np.int64).reshape(-1)
    if keep.size and (keep.min() < 0 or keep.max() >= n):
        raise ParameterError(f"keep = {keep.tolist()} must hold indices in [0, {n})")
    devices = list(jax.local_devices() if devices is None else devices)
    check_range("gate_width", gate_width, ge=0.0, lt=1.0)
    check_range("euler_margin", euler_margin, ge=0.0, lt=0.5 * np.pi)
    if chunk_size is None:
        chunk_size = default_chunk_size(n_saved, len(slice_idx), memory_budget)
    if chunk_size % BLOCK or chunk_size <= 0:
        raise ParameterError(f"chunk_size = {chunk_size} must be a positive multiple of {BLOCK}")

    runner = _Runner(
        params=params,
        spatial=Direct() if spatial is None else spatial,
        temporal=PerStep() if temporal is None else temporal,
        root_key=jax.random.PRNGKey(seed),
        dt=jnp.asarray(dt, float),
        gate_width=jnp.asarray(gate_width, float),
        euler_margin=jnp.asarray(euler_margin, float),
        n_steps=n_steps,
        save_every=save_every,
        slice_indices=tuple(int(i) for i in slice_idx),
    )
    replicas = [jax.device_put(runner, device) for device in devices]
    n_blocks = -(-n // BLOCK)
    blocks_per_chunk = min(chunk_size // BLOCK, n_blocks)

    def run_block(block_id):
        position = block_id % len(devices)
        indices = block_id * BLOCK + np.arange(BLOCK)
        valid = indices < n
        inputs = jax.device_put((np.minimum(indices, n - 1), valid), devices[position])
        return valid, jax.device_get(_run_block(replicas[position], *inputs))

    store = None
    if checkpoint is not None:
        store = Checkpoint(
            checkpoint,
            fingerprint(
                package_version=__version__,
                params=params,
                thrust_model=params.thrust_model,
                spatial=runner.spatial,
                temporal=runner.temporal,
                seed=seed,
                n=n,
                dt=float(dt),
                t_final=float(t_final),
                save_every=save_every,
                slice_times=[float(t) for t in slice_times],
                gate_width=float(gate_width),
                euler_margin=float(euler_margin),
                block=BLOCK,
                blocks_per_chunk=blocks_per_chunk,
            ),
        )
    resumed = store.intact_prefix() if store is not None else 0

    total, slices, faults = None, [], []
    bar = progress_bar(total=n, enabled=progress, description=description, unit="realization")
    with ThreadPoolExecutor(max_workers=len(devices)) as pool:
        for chunk, first_block in enumerate(range(0, n_blocks, blocks_per_chunk)):
            block_ids = range(first_block, min(first_block + blocks_per_chunk, n_blocks))
            if chunk < resumed:  # finished before: its running statistics and samples
                total, chunk_slices, chunk_faults = _from_chunk_arrays(store.load(chunk))
            else:
                total, chunk_slices, chunk_faults = _run_chunk(
                    pool.map(run_block, block_ids), block_ids, total
                )
            slices += chunk_slices
            faults += chunk_faults
            if fail_fast and faults:
                bar.close()
                raise EnsembleFault(_describe_faults(faults, save_every * dt, "--fail-fast"))
            if store is not None and chunk >= resumed:
                store.save(chunk, _chunk_arrays(total, chunk_slices, chunk_faults, slice_idx))
            bar.update(sum(int(min(BLOCK, n - b * BLOCK)) for b in block_ids))
    bar.close()

    count, mean, m2, low, high = total
    if count < 2:
        raise EnsembleFault(
            f"only {count} of {n} realisations are usable: "
            + _describe_faults(faults, save_every * dt, "no statistics")
        )
    fault_indices, fault_kinds, fault_first = _joined_faults(faults)
    std = np.sqrt(m2 / (count - 1))
    all_slices = np.concatenate(slices, axis=0).transpose(1, 0, 2)
    kept = _kept_trajectories(runner, keep) if keep.size else None
    return EnsembleResult(
        n=n,
        seed=seed,
        t=np.arange(n_saved) * (save_every * dt),
        mean=mean,
        std=std,
        min=low,
        max=high,
        slice_times=np.asarray(slice_times, dtype=float),
        slices=all_slices,
        kept_indices=keep,
        kept=kept,
        fault_indices=fault_indices,
        fault_times=fault_first * (save_every * dt),
        fault_kinds=fault_kinds,
    )


def _run_chunk(results, block_ids, total):
    """Merge a chunk's block results, in block order, into the running `total`; returns
    (total, the chunk's usable slice samples, its faults)."""
    slices, faults = [], []
    for block_id, (valid, out) in zip(block_ids, results, strict=True):
        count, mean, m2, low, high, block_slices, kinds, first = out
        faulty = valid & kinds.any(axis=1)
        if faulty.any():
            faults.append((block_id * BLOCK + np.flatnonzero(faulty), kinds[faulty], first[faulty]))
        total = _merge(total, (int(count), mean, m2, low, high))
        slices.append(block_slices[valid & ~faulty])
    return total, slices, faults


def _joined_faults(faults) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(indices, kinds (k, 3), first saved index) of a list of per-block fault triples."""
    if not faults:
        return np.zeros(0, np.int64), np.zeros((0, len(FAULTS)), bool), np.zeros(0, np.int64)
    return tuple(np.concatenate(parts) for parts in zip(*faults, strict=True))


def _chunk_arrays(total, slices, faults, slice_idx) -> dict[str, np.ndarray]:
    """What a checkpoint stores for one chunk (`checkpoint` module docstring)."""
    count, mean, m2, low, high = total
    indices, kinds, first = _joined_faults(faults)
    samples = np.concatenate(slices) if slices else np.zeros((0, len(slice_idx), len(VARIABLES)))
    return {
        "count": np.asarray(count),
        "mean": mean,
        "m2": m2,
        "min": low,
        "max": high,
        "slices": samples,
        "fault_indices": indices,
        "fault_kinds": kinds,
        "fault_first": first,
    }


def _from_chunk_arrays(saved) -> tuple:
    """Inverse of `_chunk_arrays`: (running total, [slices], [faults])."""
    total = (int(saved["count"]), saved["mean"], saved["m2"], saved["min"], saved["max"])
    faults = (saved["fault_indices"], saved["fault_kinds"], saved["fault_first"])
    return total, [saved["slices"]], [faults] if faults[0].size else []


def _describe_faults(faults, save_dt: float, action: str) -> str:
    """One line: how many realisations were flagged, for what, and the first of them."""
    indices, kinds, first = _joined_faults(faults)
    if not indices.size:
        return f"{action}: no realisation was flagged"
    earliest = int(np.argmin(first))
    names = [name for name, on in zip(FAULTS, kinds[earliest], strict=True) if on]
    counts = ", ".join(f"{name} {int(kinds[:, k].sum())}" for k, name in enumerate(FAULTS))
    return (
        f"{indices.size} realisation(s) flagged ({counts}); earliest: realisation "
        f"{int(indices[earliest])}, {' and '.join(names)} at t = {first[earliest] * save_dt:g} s "
        f"({action})"
    )


def _kept_trajectories(runner: _Runner, keep: np.ndarray) -> Trajectory:
    @eqx.filter_jit
    def trajectories(runner, indices):
        return jax.vmap(runner.realization)(indices)

    return jax.device_get(trajectories(runner, jnp.asarray(keep)))


def throughput(result: EnsembleResult, seconds: float, dt: float) -> float:
    """Realisation-steps per second of an ensemble that took `seconds`."""
    steps = round(float(result.t[-1]) / dt)
    return result.n * steps / seconds
