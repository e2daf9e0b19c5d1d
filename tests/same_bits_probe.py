"""Run by `tests/test_same_bits.py` in this process and in subprocesses of other cores
and devices: a dispersed ensemble, its variance attribution and a forward-mode design
study, small enough to take seconds. `python same_bits_probe.py OUT.npz` writes every
saved number to OUT.npz; with two or more devices it checks that the ensemble gives the
same bits for any chunk size and for any order and subset of the devices, and leaves the
attribution and the one-block design study out.
"""

import sys

import jax
import numpy as np

import rocket_jax as rj

MOMENTS = ("mean", "std", "min", "max", "mean_stderr", "std_stderr")
ATTRIBUTION = (
    "derivative",
    "derivative_stderr",
    "mean_square_derivative",
    "monte_carlo_variance",
    "linearized_variance",
    "share",
    "regression_coefficient",
)
PARAMS = rj.presets.paper()
GRID = rj.TimeGrid(1e-3, 0.6, 10)
DISPERSION = rj.Dispersion(("drag.scale", "launch.azimuth_deg"), (rj.Normal(0.05), rj.Normal(5.0)))
N, SEED = 250, 4


def ensemble_arrays(result: rj.EnsembleResult) -> dict[str, np.ndarray]:
    """The `MOMENTS` arrays of `result.moments` and the slice states (`slices`), by name."""
    arrays = {name: np.asarray(getattr(result.moments, name)) for name in MOMENTS}
    return arrays | {"slices": np.asarray(result.slices.states)}


def ensemble(execution=None) -> rj.EnsembleResult:
    output = rj.EnsembleOutput(slice_times=(0.3, 0.6))
    return rj.run_ensemble(
        PARAMS, N, SEED, grid=GRID, output=output, dispersion=DISPERSION, execution=execution
    )


def check_chunkings_and_devices(result: rj.EnsembleResult) -> None:
    """Chunks of one block or of all, on the first device only, on the devices in
    reverse order: the bits of `result` (the default execution)."""
    devices = jax.local_devices()
    executions = [
        rj.Execution(chunk_size=100),
        rj.Execution(chunk_size=1000, devices=devices[:1]),
        rj.Execution(chunk_size=200, devices=devices[::-1]),
    ]
    expected = ensemble_arrays(result)
    for execution in executions:
        other = ensemble_arrays(ensemble(execution))
        for name in expected:
            assert other[name].tobytes() == expected[name].tobytes(), name


def numbers() -> dict[str, np.ndarray]:
    """Every saved number of the three computations, by name."""
    result = ensemble()
    arrays = ensemble_arrays(result) | {"devices": np.asarray(len(jax.local_devices()))}
    if len(jax.local_devices()) > 1:
        # the ensemble's blocks spread over the devices; the attribution's derivative
        # blocks on two replicas are tests/test_attribution.py's, and the design study
        # is one block, which would run on the first device: their compiles for a
        # second device would test nothing more
        check_chunkings_and_devices(result)
        return arrays
    attribution = rj.variance_attribution(
        PARAMS, result, DISPERSION, grid=GRID, gradient_realizations=60
    )
    arrays |= {f"attribution.{name}": getattr(attribution, name) for name in ATTRIBUTION}
    # one block of 2 to T = 2 s: the forward program of tests/test_design.py's standard
    # errors (in the session's cache)
    study = rj.make_study(2, SEED, grid=rj.TimeGrid(1e-3, 2.0, 1), block=2)
    direction = rj.parameter_direction(PARAMS, "nozzle.exit_radius")
    estimates = rj.estimates_along(PARAMS, direction, study)
    for name, estimate in estimates.items():
        arrays[f"design.{name}"] = np.array(
            [estimate.value, estimate.value_stderr, estimate.derivative, estimate.derivative_stderr]
        )
    return arrays


if __name__ == "__main__":
    np.savez(sys.argv[1], **numbers())
