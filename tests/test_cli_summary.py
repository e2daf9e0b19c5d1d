"""`summary.json` and the console report of `rocket-jax ensemble`, from a synthetic
`EnsembleResult` built by hand (no flight): every key against a value computed here."""

import dataclasses
import json

import numpy as np
import pytest

import rocket_jax as rj
from rocket_jax.analysis._ensemble_statistics import SUMMARY_VARIABLES
from rocket_jax.cli import _main
from rocket_jax.cli._ensemble import default_slice_times, ensemble_report
from rocket_jax.cli._options import read_parameters, side_load_options, time_grid
from rocket_jax.io._ensemble_summary import SUMMARY_KEYS, EnsembleRun, ensemble_summary
from rocket_jax.io._run_options import ParameterChoice, SideLoadOptions

CURRENT_KEYS = [
    "package_version",
    "preset",
    "thrust_model",
    "overrides",
    "n",
    "seed",
    "spatial",
    "segments",
    "temporal",
    "hold_time_s",
    "correlation_time_s",
    "gate_width",
    "dt_s",
    "t_final_s",
    "save_every",
    "side_load_end_altitude_m",
    "time_slices_s",
    "std_at_slices",
    "std_stderr_at_slices",
    "roll_rate_max_abs_rad_s",
    "wall_time_s",
    "realization_steps_per_s",
    "euler_margin_rad",
    "faulty_realizations",
    "fault_counts",
    "first_fault_time_s",
    "fault_indices",
    "precision",
    "side_load",
    "dispersion",
    "until_stderr",
    "impacted_realizations",
    "impacts",
    "attitude",
]
"""The keys of summary.json as users read them (the contract): this list, in this order."""

COLUMN = {name: k for k, name in enumerate(rj.VARIABLES)}

SIDE_LOAD = SideLoadOptions(
    side_load="on",
    spatial="line",
    segments=16,
    temporal="held",
    hold_time=0.02,
    correlation_time=0.003,
    gate_width=0.02,
)
RUN = EnsembleRun(
    parameters=ParameterChoice("paper", "isentropic", "euler", ("vehicle.mass=1000",)),
    n=6,
    seed=42,
    side_load=SIDE_LOAD,
    grid=rj.TimeGrid(dt=0.25, t_final=1.0, save_every=2),
    faults=rj.FaultPolicy(euler_margin=0.01),
)


def synthetic_result(n_slices=2, faults=True) -> rj.EnsembleResult:
    """n = 6 realizations, two of them faulty (4 usable), saved at 0, 0.5 and 1 s."""
    rng = np.random.default_rng(0)
    usable = 4
    slices = rng.normal(size=(n_slices, usable, 12))
    if n_slices == 2:
        slices[0, :, COLUMN["Y_m"]] = [1.0, 2.0, 3.0, 4.0]  # std (ddof 1) sqrt(5/3)
        slices[1, :, COLUMN["wx_rad_s"]] = [0.1, -0.7, 0.3, 0.0]  # max |w_x| 0.7
        slices[0, :, COLUMN["wx_rad_s"]] = [0.5, -0.2, 0.6, 0.1]
    stats = rng.normal(size=(4, 3, 12))
    kinds = np.array([[False, True, False], [True, True, True]])
    return rj.EnsembleResult(
        n=6,
        seed=42,
        moments=rj.TimeStatistics(
            t=np.array([0.0, 0.5, 1.0]),
            mean=stats[0],
            std=np.abs(stats[1]),
            min=stats[2],
            max=stats[3],
        ),
        slices=rj.SliceStates(times=np.array([0.5, 1.0])[:n_slices], states=slices),
        kept_indices=np.array([0]),
        kept=None,
        faults=rj.FaultedRealizations(
            indices=np.array([1, 4]) if faults else np.zeros(0, np.int64),
            times=np.array([0.75, 0.5]) if faults else np.zeros(0),
            kinds=kinds if faults else np.zeros((0, 3), bool),
        ),
    )


def test_summary_keys_are_the_current_ones():
    summary = ensemble_summary(RUN, synthetic_result(), 2.0, 3851.3)
    assert list(summary) == CURRENT_KEYS
    assert list(SUMMARY_KEYS) == CURRENT_KEYS
    for n_slices, faults in [(0, False), (1, True)]:
        assert list(ensemble_summary(RUN, synthetic_result(n_slices, faults), 1.0, 1.0)) == (
            CURRENT_KEYS
        )


def test_summary_values():
    result = synthetic_result()
    summary = ensemble_summary(RUN, result, 2.0004, 3851.3)
    assert summary["package_version"] == rj.__version__
    assert summary["preset"] == "paper" and summary["thrust_model"] == "isentropic"
    assert summary["overrides"] == ["vehicle.mass=1000"]
    assert summary["n"] == 6 and summary["seed"] == 42
    assert summary["spatial"] == "line" and summary["segments"] == 16
    assert summary["temporal"] == "held" and summary["hold_time_s"] == 0.02
    assert summary["correlation_time_s"] is None  # only for ou
    assert summary["gate_width"] == 0.02 and summary["dt_s"] == 0.25
    assert summary["t_final_s"] == 1.0 and summary["save_every"] == 2
    assert summary["side_load_end_altitude_m"] == 3851.3
    assert summary["time_slices_s"] == [0.5, 1.0]
    assert set(summary["std_at_slices"]) == set(SUMMARY_VARIABLES)
    for name, stds in summary["std_at_slices"].items():
        samples = result.slices.states[:, :, COLUMN[name]]
        mean = samples.mean(axis=1, keepdims=True)
        by_hand = np.sqrt(((samples - mean) ** 2).sum(axis=1) / (samples.shape[1] - 1))
        np.testing.assert_allclose(stds, by_hand, rtol=1e-14)
        np.testing.assert_array_equal(stds, np.std(samples, axis=1, ddof=1))
    assert summary["std_at_slices"]["Y_m"][0] == pytest.approx(np.sqrt(5.0 / 3.0), rel=1e-15)
    assert summary["roll_rate_max_abs_rad_s"] == 0.7
    assert summary["wall_time_s"] == 2.0
    # 6 realizations x (1 s / 0.25 s = 4 steps) in 2.0004 s
    assert summary["realization_steps_per_s"] == round(6 * 4 / 2.0004) == 12
    assert summary["euler_margin_rad"] == 0.01
    assert summary["faulty_realizations"] == 2
    assert summary["fault_counts"] == {"non_finite": 1, "below_pad": 2, "euler_singularity": 1}
    assert list(summary["fault_counts"]) == list(rj.FAULTS)
    assert summary["first_fault_time_s"] == 0.5
    assert summary["fault_indices"] == [1, 4]
    assert json.loads(json.dumps(summary)) == summary  # plain JSON types throughout


def test_summary_names_only_the_options_of_the_chosen_models():
    result = synthetic_result()
    ou = ensemble_summary(_with_side_load(spatial="direct", temporal="ou"), result, 1, 0)
    assert ou["segments"] is None and ou["hold_time_s"] is None
    assert ou["correlation_time_s"] == 0.003
    per_step = ensemble_summary(_with_side_load(temporal="per_step"), result, 1, 0)
    assert per_step["hold_time_s"] is None and per_step["correlation_time_s"] is None


def _with_side_load(**changes) -> EnsembleRun:
    return dataclasses.replace(RUN, side_load=dataclasses.replace(SIDE_LOAD, **changes))


def test_side_loads_off_keep_the_chosen_model_names():
    """--side-load off flies no load; the summary still names the models as given."""
    summary = ensemble_summary(_with_side_load(side_load="off"), synthetic_result(), 1, 0)
    assert summary["side_load"] == "off" and summary["spatial"] == "line"
    assert summary["segments"] == 16
    result = synthetic_result()
    off = _with_side_load(side_load="off")
    assert ensemble_report(off, result, summary, 1.0)[0].startswith(
        "6 realizations, side loads off, dt = 0.25 s"
    )


def test_until_stderr_entry():
    result = dataclasses.replace(synthetic_result(), reached_stderr=0.01)
    run = dataclasses.replace(RUN, until=rj.UntilStderr(0.02))
    assert ensemble_summary(run, result, 1, 0)["until_stderr"] == {
        "target": 0.02,
        "reached": 0.01,
        "stopped_by": "stderr",
        "n_requested": 6,
    }
    entry = ensemble_summary(dataclasses.replace(run, until=rj.UntilStderr(0.005)), result, 1, 0)
    assert entry["until_stderr"]["stopped_by"] == "n"
    assert ensemble_summary(RUN, result, 1, 0)["until_stderr"] is None


def test_summary_without_faults_or_slices():
    summary = ensemble_summary(RUN, synthetic_result(n_slices=0, faults=False), 1.0, 1.0)
    assert summary["time_slices_s"] == []
    assert summary["std_at_slices"] == {name: [] for name in SUMMARY_VARIABLES}
    assert summary["roll_rate_max_abs_rad_s"] is None  # no slices: no value (JSON null)
    assert summary["faulty_realizations"] == 0 and summary["fault_indices"] == []
    assert summary["fault_counts"] == dict.fromkeys(rj.FAULTS, 0)
    assert summary["first_fault_time_s"] is None


def test_report_lines():
    result = synthetic_result()
    summary = ensemble_summary(RUN, result, 2.0004, 3851.3)
    lines = ensemble_report(RUN, result, summary, 2.0004)
    stds = summary["std_at_slices"]
    assert lines == [
        "6 realizations, line/held, dt = 0.25 s, 2.0 s (12 realization-steps/s)",
        "2 realization(s) flagged for numerical faults and left out of the statistics "
        "({'non_finite': 1, 'below_pad': 2, 'euler_singularity': 1}; first at 0.5 s)",
        "ensemble std at the time slices:",
        "  t [s]           Y_m         Z_m      vY_m_s    wy_rad_s    wz_rad_s",
        "    0.5  " + "".join(f"{stds[name][0]:12.4g}" for name in SUMMARY_VARIABLES),
        "    1.0  " + "".join(f"{stds[name][1]:12.4g}" for name in SUMMARY_VARIABLES),
    ]
    assert lines[4].startswith("    0.5         1.291")  # sqrt(5/3) to 4 digits


def test_report_without_faults_or_slices():
    result = synthetic_result(n_slices=0, faults=False)
    summary = ensemble_summary(RUN, result, 1.0, 1.0)
    assert ensemble_report(RUN, result, summary, 1.0) == [
        "6 realizations, line/held, dt = 0.25 s, 1.0 s (24 realization-steps/s)",
        "ensemble std at the time slices:",
        "  (no time slices)",
    ]


def test_options_from_parsed_arguments():
    """The value objects of a parsed command line; reading them leaves the arguments as
    argparse made them (read once, never written)."""
    args = _main.make_parser().parse_args(
        ["ensemble", "--n", "300", "--seed", "3", "--spatial", "line", "--temporal", "ou"]
        + ["--set", "vehicle.mass=1000", "--set", "flight.gravity=9.7", "--t-final", "5"]
    )
    parsed = dict(vars(args))
    parameters = read_parameters(args, disperses=True)
    assert parameters.choice == ParameterChoice(
        preset="paper",
        thrust_model="isentropic",
        attitude="euler",
        overrides=("vehicle.mass=1000", "flight.gravity=9.7"),
    )
    assert float(parameters.params.vehicle.mass) == 1000.0
    assert parameters.dispersion_table is None
    assert side_load_options(args, gate_width=args.gate_width) == SideLoadOptions(
        side_load="on",
        spatial="line",
        segments=64,
        temporal="ou",
        hold_time=0.01,
        correlation_time=rj.DEFAULT_CORRELATION_TIME,
        gate_width=0.0,
    )
    assert time_grid(args) == rj.TimeGrid(dt=0.001, t_final=5.0, save_every=10)
    assert vars(args) == parsed


@pytest.mark.parametrize(
    "t_final, kept, note",
    [
        (25.0, (1.0, 2.5, 7.0, 15.0, 25.0), None),
        (100.0, (1.0, 2.5, 7.0, 15.0, 25.0), None),
        (
            20.0,
            (1.0, 2.5, 7.0, 15.0),
            "default time slice 25 s lies past --t-final 20 and is dropped",
        ),
        (5.0, (1.0, 2.5), "default time slices 7, 15, 25 s lie past --t-final 5 and are dropped"),
        (
            0.5,
            (),
            "default time slices 1, 2.5, 7, 15, 25 s lie past --t-final 0.5 and are dropped",
        ),
    ],
)
def test_default_slice_times(t_final, kept, note):
    assert rj.DEFAULT_SLICE_TIMES == (1.0, 2.5, 7.0, 15.0, 25.0)
    assert default_slice_times(t_final) == (kept, note)
