"""The `rocket-jax` command line: as a user runs it (`python -m rocket_jax`, a subprocess:
the CSV and plot of `simulate`, and one bad input's exit status), and through
`rocket_jax.cli.main` in this process, which shares the compiled programs between the
tests (a subprocess pays a Python and JAX start and traces every program again).

Sizes, shared so that the runs load each other's programs (in this process, or from the
session's persistent compilation cache): every `simulate` flies `SIMULATE_GRID` (5 s at
the default 1 ms, every 50th step saved; the isentropic and the separated thrust are two
programs); the statistics and the stopping-rule ensembles fly `ENSEMBLE_GRID` (2 s in
steps of 10 ms, every 10th saved) with the same models, slices and kept slots
(`ENSEMBLE_PROGRAM`); the fail-fast ensemble flies tests/test_ensemble.py's long runs'
program (250 saved intervals, the paper's 5 slices, 100 kept); the others fly `TINY`,
test_cli_fuzz's ensemble."""

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

import rocket_jax as rj
from rocket_jax.io._files import TRAJECTORY_COLUMNS
from rocket_jax.model._separation import truncated_nozzle_thrust


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", "rocket_jax", *args], capture_output=True, text=True, timeout=300
    )


SIMULATE_GRID = ["--t-final", "5", "--save-every", "50"]
"""Every `simulate` of the module: 5 s at dt = 1 ms, 101 saved states."""


@pytest.mark.slow
def test_simulate_writes_csv_and_plot(tmp_path):
    result = run(
        "simulate",
        *SIMULATE_GRID,
        "--side-force",
        "10",
        "-5",
        "--set",
        "nozzle.exit_radius=0.26",
        "--out",
        str(tmp_path),
    )
    assert result.returncode == 0, result.stderr
    header = (tmp_path / "trajectory.csv").read_text().splitlines()[0]
    assert header == TRAJECTORY_COLUMNS
    table = np.loadtxt(tmp_path / "trajectory.csv", delimiter=",", skiprows=1)
    assert table.shape == (101, 14)
    np.testing.assert_allclose(table[:, 0], np.linspace(0.0, 5.0, 101))
    assert np.all(table[:, 10] == 0.0)  # roll rate
    assert table[-1, 11] < 0 and table[-1, 12] < 0  # F_sz < 0 -> w_y < 0, F_sy > 0 -> w_z < 0
    png = (tmp_path / "trajectory.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000


@pytest.mark.slow
def test_simulate_with_separated_thrust(tmp_path, capsys):
    """The option reaches the flight: the sea-level thrust is the truncated-nozzle thrust
    (checked against pygasflow in test_separation) and the model is named in the summary
    (in-process; the command as a user runs it is the test above)."""
    results = []
    for model in ("isentropic", "separated"):
        argv = ["simulate", *SIMULATE_GRID, "--json", "--thrust", model]
        code, out, err = cli(capsys, *argv, "--out", str(tmp_path / model))
        assert code == 0, err
        results.append(json.loads(out))
    assert [r["thrust_model"] for r in results] == ["isentropic", "separated"]
    assert results[0]["thrust_sea_level_N"] == pytest.approx(75_532.9, abs=0.5)
    params = dataclasses.replace(rj.presets.paper(), thrust_model="separated")
    sea_level = params.atmosphere.pressure(0.0)
    expected = float(truncated_nozzle_thrust(sea_level, params))
    assert results[1]["thrust_sea_level_N"] == pytest.approx(expected, rel=1e-6)
    assert results[1]["altitude_m"] > results[0]["altitude_m"]


BAD_INPUT = [
    (["--set", "nozzle.exit_radius=0.01"], "nozzle.exit_radius = 0.01"),
    (["--set", "vehicle.mass=-3"], "vehicle.mass = -3.0"),
    (["--set", "chamber.gamma=nan"], "chamber.gamma = nan"),
    (["--set", "engine.size=2"], "unknown parameter 'engine.size'"),
    (["--set", "vehicle.mass"], "expected SECTION.FIELD=VALUE"),
    (["--set", "vehicle.mass=heavy"], "is not a number"),
    (["--dt", "0"], "dt = 0.0"),
    (["--dt", "0.0007"], "whole number of steps"),
]


def status_of(capsys, *argv):
    """(exit status, stdout, stderr) of `main(argv)` in this process, argparse's
    `SystemExit` taken as the status."""
    try:
        return cli(capsys, *argv)
    except SystemExit as exit:
        captured = capsys.readouterr()
        return exit.code, captured.out, captured.err


@pytest.mark.slow
def test_bad_input_from_the_command_line_exits_2(tmp_path):
    """`python -m rocket_jax` itself exits with the status of a bad input (the cases
    below run in-process)."""
    args, message = BAD_INPUT[0]
    result = run("simulate", "--out", str(tmp_path), *args)
    assert result.returncode == 2
    assert message in result.stderr and "Traceback" not in result.stderr


@pytest.mark.parametrize("case", range(len(BAD_INPUT)), ids=[str(a) for a, _ in BAD_INPUT])
def test_bad_input_exits_2_with_one_clear_line(tmp_path, capsys, case):
    args, message = BAD_INPUT[case]
    code, _, err = status_of(capsys, "simulate", "--out", str(tmp_path), *args)
    assert code == 2, err
    assert message in err
    assert "Traceback" not in err


ENSEMBLE_GRID = ["--t-final", "2", "--dt", "0.01", "--save-every", "10"]
"""The statistics and stopping-rule ensembles: 2 s in steps of 10 ms, 21 saved states."""
ENSEMBLE_PROGRAM = [
    *ENSEMBLE_GRID,
    *("--slice-times", "1", "2", "--temporal", "ou", "--spatial", "line", "--segments", "16"),
    *("--keep", "2", "--no-progress"),
]
"""With the same models, 2 slices and 2 kept slots: one compiled block program."""


@pytest.mark.slow
def test_ensemble_writes_statistics_slices_and_summary(tmp_path, capsys):
    code, out, err = cli(
        capsys,
        "ensemble",
        "--n",
        "200",
        *ENSEMBLE_PROGRAM,
        "--keep-variables",
        "Y_m",
        "wy_rad_s",
        "--out",
        str(tmp_path),
    )
    assert code == 0, err
    assert "ensemble std at the time slices" in out
    stats = np.load(tmp_path / "statistics.npz", allow_pickle=False)
    assert stats["mean"].shape == stats["std"].shape == (21, 12)
    assert int(stats["n"]) == 200 and list(stats["variables"])[10] == "wy_rad_s"
    slices = np.load(tmp_path / "slices.npz", allow_pickle=False)
    assert slices["samples"].shape == (2, 200, 12)
    kept = np.load(tmp_path / "kept.npz", allow_pickle=False)
    assert kept["states"].shape == (2, 21, 2) and kept["side_force_N"].shape == (2, 21, 2)
    assert list(kept["variables"]) == ["Y_m", "wy_rad_s"]
    # the kept realisations are members of the ensemble: within its min and max
    assert np.all(kept["states"][:, :, 1] <= stats["max"][:, 10])
    assert np.all(kept["states"][:, :, 1] >= stats["min"][:, 10])
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["n"] == 200 and summary["temporal"] == "ou" and summary["spatial"] == "line"
    assert summary["roll_rate_max_abs_rad_s"] == 0.0
    assert len(summary["std_at_slices"]["wy_rad_s"]) == 2


BAD_ENSEMBLE_INPUT = [
    (["--temporal", "ou", "--correlation-time", "-1"], "--correlation-time = -1.0"),
    (["--slice-times", "0.305"], "time slice 0.305"),
    (["--chunk-size", "150"], "chunk_size = 150"),
    (["--n", "1"], "n = 1"),
]


@pytest.mark.parametrize(
    "case", range(len(BAD_ENSEMBLE_INPUT)), ids=[str(a) for a, _ in BAD_ENSEMBLE_INPUT]
)
def test_bad_ensemble_input_exits_2(tmp_path, capsys, case):
    args, message = BAD_ENSEMBLE_INPUT[case]
    common = ["ensemble", "--t-final", "1", "--slice-times", "1", "--no-progress"]
    code, _, err = status_of(capsys, *common, "--out", str(tmp_path), *args)
    assert code == 2, err
    assert message in err and "Traceback" not in err


@pytest.mark.slow
def test_ensemble_fail_fast_exits_3_with_one_line(tmp_path, capsys):
    """L_s ten times Table I's tips realizations past the Euler-angle margin (tests/
    test_ensemble.py). At dt = 5 ms to 25 s, saved every 0.1 s, with the paper's slices
    and 100 kept: the program of test_ensemble's long runs."""
    argv = ["ensemble", "--set", "separation.interaction_length=0.3", "--n", "100"]
    argv += ["--dt", "0.005", "--save-every", "20", "--slice-times", "1", "2.5", "7", "15"]
    argv += ["25", "--keep", "100", "--no-progress", "--euler-margin", "0.1"]
    code, _, err = cli(capsys, *argv, "--fail-fast", "--out", str(tmp_path))
    assert code == 3
    err = err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rocket-jax: numerical fault:"), err
    assert "euler_singularity" in err[0] and "(--fail-fast)" in err[0]


# ------------------------------------------------- in-process: one clear line, exit 2

TINY = ["--n", "2", "--t-final", "0.01", "--dt", "0.005", "--save-every", "1", "--keep", "0"]
"""A tiny ensemble (2 realizations, 2 steps); test_cli_fuzz flies the same one (one
compilation per process)."""


def cli(capsys, *argv):
    from rocket_jax.cli import main

    code = main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def error_line(code, err):
    """The one line of a bad-input exit."""
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rocket-jax: error: "), err
    return lines[0]


@pytest.fixture
def no_flying(monkeypatch):
    """Fail if a command gets as far as flying (its input errors must come first)."""
    import rocket_jax.analysis._paper as paper
    import rocket_jax.cli._ensemble as ensemble
    import rocket_jax.cli._simulate as simulate
    import rocket_jax.design._area_ratio as area_ratio
    import rocket_jax.design._objectives as objectives

    def flying(*args, **kwargs):
        raise AssertionError("the command started flying before checking its input")

    for module, name in [
        (ensemble, "run_ensemble"),
        (simulate, "simulate_observed"),
        (paper, "compute_paper"),
        (objectives, "estimate_with_grad"),
        (objectives, "sensitivity"),
        (area_ratio, "run_area_ratio_study"),
    ]:
        monkeypatch.setattr(module, name, flying)


DESIGN = [
    ["design", "gradient", "--param", "nozzle.exit_radius", "--objective", "rms_lateral"],
    ["design", "sensitivity"],
    ["design", "area-ratio"],
]
SEEDED = [["ensemble"], ["paper"], *DESIGN]


@pytest.mark.parametrize("command", [["simulate"], ["ensemble"], *DESIGN[:1]], ids=str)
def test_huge_t_final_is_a_clear_error(capsys, no_flying, command):
    line = error_line(*cli(capsys, *command, "--t-final", "1e9")[::2])
    assert line == (
        "rocket-jax: error: t_final / dt = 1e+12 steps is not allowed: a flight takes at most "
        "2147483647 steps (--t-final / --dt)"
    )


@pytest.mark.parametrize("force", [["nan", "0"], ["0", "inf"], ["nan", "nan"]], ids=str)
def test_non_finite_side_force_is_a_clear_error_before_flying(capsys, no_flying, force):
    line = error_line(*cli(capsys, "simulate", "--side-force", *force)[::2])
    assert line == (
        f"rocket-jax: error: --side-force {' '.join(force)} is not allowed: F_sy and F_sz "
        "must be finite"
    )


def test_flags_are_named_from_the_error_field_not_its_message():
    from rocket_jax.cli._options import GRID_FLAGS, naming_flags

    def raised(error, *fields, **kwargs):
        with pytest.raises(rj.ParameterError) as info:
            with naming_flags(*fields, **kwargs):
                raise error
        return info.value

    named = raised(rj.ParameterError("any text", field="n"), "n", "seed")
    assert str(named) == "any text (--n)" and named.field == "n"
    assert str(raised(rj.ParameterError("any text", field="chunk_size"))) == (
        "any text (--chunk-size)"
    )
    for error in [
        rj.ParameterError("n = 3 is about another field", field="vehicle.mass"),
        rj.ParameterError("n = 3 names no field"),
        rj.ParameterError("seed = 3 not asked for", field="seed"),
    ]:
        assert str(raised(error, "n")) == str(error)
    both = raised(rj.ParameterError("x", field="t_final / dt"), flags=GRID_FLAGS)
    assert str(both) == "x (--t-final / --dt)"


def test_subnormal_step_is_a_clear_error(capsys, no_flying):
    line = error_line(*cli(capsys, "simulate", "--dt", "5e-324")[::2])
    assert "t_final / dt = inf steps is not allowed" in line


@pytest.mark.parametrize("command", SEEDED, ids=str)
@pytest.mark.parametrize("seed", ["99999999999999999999", "-1", str(2**63)])
def test_seed_out_of_range_is_a_clear_error_before_any_work(capsys, no_flying, command, seed):
    line = error_line(*cli(capsys, *command, "--seed", seed, "--no-progress")[::2])
    assert f"seed = {seed} is not allowed: it must be an integer in [0, 2**63 - " in line
    assert line.endswith("(--seed)")


def test_seed_range_in_help(capsys):
    for command in SEEDED:
        with pytest.raises(SystemExit) as exit:
            cli(capsys, *command, "--help")
        assert exit.value.code == 0
        help_text = " ".join(capsys.readouterr().out.split())
        bound = "2**63 - 2" if command == ["paper"] else "2**63 - 1"
        assert f"root seed, an integer in [0, {bound}] (default 0)" in help_text, command


def test_largest_seed_reaches_the_ensemble(capsys, no_flying):
    with pytest.raises(AssertionError, match="started flying"):
        cli(capsys, "ensemble", *TINY, "--seed", str(2**63 - 1), "--no-progress")


def test_default_slices_past_t_final_are_dropped_with_a_note(capsys, monkeypatch):
    import rocket_jax.cli._ensemble as ensemble

    seen = {}

    def run_ensemble(params, n, seed, *, grid, output, **kwargs):
        seen["slice_times"] = output.slice_times
        raise rj.ParameterError("stop here")

    monkeypatch.setattr(ensemble, "run_ensemble", run_ensemble)
    line = error_line(*cli(capsys, "ensemble", "--t-final", "5", "--no-progress")[::2])
    assert seen["slice_times"] == (1.0, 2.5) and line == "rocket-jax: error: stop here"
    error_line(*cli(capsys, "ensemble", "--no-progress")[::2])  # the default 25 s: all kept
    assert seen["slice_times"] == rj.DEFAULT_SLICE_TIMES


def test_slice_times_help_says_what_happens(capsys):
    with pytest.raises(SystemExit):
        cli(capsys, "ensemble", "--help")
    help_text = " ".join(capsys.readouterr().out.split())
    assert "(default 1 2.5 7 15 25, those of them up to --t-final, with a note" in help_text


def test_slice_times_asked_for_past_the_end_stay_an_error(capsys):
    line = error_line(*cli(capsys, "ensemble", *TINY, "--slice-times", "1", "--no-progress")[::2])
    assert line == (
        "rocket-jax: error: time slice 1.0 s is not a saved time: saved times are multiples "
        "of 0.005 s up to 0.01 s (--slice-times)"
    )


@pytest.mark.slow
def test_ensemble_with_every_default_slice_dropped(tmp_path, capsys):
    """No time slices at all: the run works and notes the dropped defaults, the summary
    has empty lists and a null roll rate, the console says there are none."""
    code, out, err = cli(capsys, "ensemble", *TINY, "--no-progress", "--out", str(tmp_path))
    assert code == 0, err
    assert err.splitlines()[0] == (
        "rocket-jax: note: default time slices 1, 2.5, 7, 15, 25 s lie past --t-final 0.01 "
        "and are dropped"
    )
    assert out.splitlines()[1:] == ["ensemble std at the time slices:", "  (no time slices)"]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["time_slices_s"] == [] and summary["roll_rate_max_abs_rad_s"] is None
    assert summary["std_at_slices"]["wy_rad_s"] == []
    slices = np.load(tmp_path / "slices.npz", allow_pickle=False)
    assert slices["samples"].shape == (0, 2, 12)


@pytest.mark.parametrize(
    "command, flag",
    [
        (["simulate"], "--out"),
        (["ensemble"], "--out"),
        (["ensemble"], "--checkpoint"),
        (["paper"], "--out"),
        (DESIGN[1], "--out"),
        (DESIGN[2], "--out"),
    ],
    ids=str,
)
def test_output_folder_under_a_file_is_a_clear_error_before_any_work(
    tmp_path, capsys, no_flying, command, flag
):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    bad = str(blocker / "x")
    argv = [*command, "--out", str(tmp_path), flag, bad]
    argv += [] if command == ["simulate"] else ["--no-progress"]
    line = error_line(*cli(capsys, *argv)[::2])
    assert line == f"rocket-jax: error: {flag} {bad}: {blocker} is a file, not a folder"


@pytest.mark.slow
def test_unwritable_output_after_the_run_is_a_clear_error(tmp_path, capsys, monkeypatch):
    """Writing can fail after the checks (here the folder turns into a file meanwhile):
    one error line after the run's note, no traceback."""
    import rocket_jax.cli._ensemble as ensemble

    out = tmp_path / "out"
    write_ensemble = ensemble.write_ensemble

    def write_into_a_file(folder, *args, **kwargs):
        out.write_text("")
        return write_ensemble(folder, *args, **kwargs)

    monkeypatch.setattr(ensemble, "write_ensemble", write_into_a_file)
    code, _, err = cli(capsys, "ensemble", *TINY, "--no-progress", "--out", str(out))
    note, *rest = err.strip().splitlines()
    assert note.startswith("rocket-jax: note: ")  # the run itself went well
    assert str(out) in error_line(code, "\n".join(rest))


@pytest.mark.parametrize(
    "args, message",
    [
        (["--save-every", "3"], "save_every = 3 does not divide the 2 steps"),
        (["--dt", "0.003"], "t_final = 0.01 is not a whole number of steps dt = 0.003"),
        (["--dt", "-1"], "dt = -1.0 is not allowed: it must be finite and > 0 (--dt)"),
        (["--t-final", "nan"], "t_final = nan is not allowed: it must be finite and > 0"),
        (["--chunk-size", "150"], "chunk_size = 150 must be a positive multiple of 100"),
        (["--euler-margin", "2"], "euler_margin = 2.0 is not allowed"),
        (["--gate-width", "1"], "gate_width = 1.0 is not allowed"),
        (["--n", "1"], "n = 1 is not allowed: it must be an integer >= 2"),
        (["--spatial", "line", "--segments", "2"], "Line.segments = 2 is not allowed"),
    ],
)
def test_ensemble_errors_name_the_flag(capsys, args, message):
    line = error_line(*cli(capsys, "ensemble", *TINY, *args, "--no-progress")[::2])
    assert message in line
    flag = next((a for a in args if a.startswith("--") and a != "--spatial"), None)
    if flag != "--segments":  # the library names the model's field, Line.segments
        assert line.endswith(")") and flag in line.rsplit("(", 1)[1], line


@pytest.mark.parametrize(
    "args, message",
    [
        (["--dt", "0"], "dt = 0.0 is not allowed: it must be finite and > 0 (--dt)"),
        (["--dt", "nan"], "dt = nan is not allowed"),
        (
            ["--dt", "0.0007"],
            "steps dt = 0.0007: choose dt so that t_final / dt is an integer (--dt)",
        ),
        (["--dt-study-steps", "0.001", "0"], "--dt-study-steps 0: dt = 0.0 is not allowed"),
        (["--dt-study-steps", "nan"], "--dt-study-steps nan: dt = nan is not allowed"),
        (["--dt-study-steps", "100"], "--dt-study-steps 100: t_final = 11.0 is not a whole"),
        (["--dt-study-steps", "0.0007"], "--dt-study-steps 0.0007: t_final = 11.0 is not"),
        (["--n", "1"], "n = 1 is not allowed: it must be an integer >= 2 (--n)"),
        (["--seed", str(2**63 - 1)], "in [0, 2**63 - 2] (--seed)"),
        (["--temporal", "held", "--hold-time", "0"], "--hold-time = 0.0 is not allowed"),
    ],
)
def test_paper_input_errors_come_before_any_work(capsys, no_flying, args, message):
    line = error_line(*cli(capsys, "paper", *args, "--no-progress")[::2])
    assert message in line


def test_area_ratio_steps_checked_before_the_sweep(capsys, no_flying):
    line = error_line(*cli(capsys, *DESIGN[2], "--steps", "0", "--no-progress")[::2])
    assert line.endswith("steps = 0 is not allowed: it must be an integer >= 1 (--steps)")


def test_checkpoint_of_another_run_names_the_flag(tmp_path, capsys):
    argv = ["ensemble", *TINY, "--checkpoint", str(tmp_path / "ck"), "--no-progress"]
    code, _, err = cli(capsys, *argv, "--out", str(tmp_path / "a"))
    assert code == 0, err
    line = error_line(*cli(capsys, *argv, "--seed", "5", "--out", str(tmp_path / "b"))[::2])
    assert "belongs to another run: seed (checkpoint 0, now 5)" in line
    assert line.endswith("(--checkpoint)")


@pytest.mark.slow
def test_precision_reaches_the_ensemble_and_its_summary(tmp_path, capsys, monkeypatch):
    """--precision float32 is passed to run_ensemble and written to summary.json (the
    numbers themselves are checked in test_precision; here on its float32 program: one
    block, 7 s, the default slices and one realization kept)."""
    import rocket_jax.cli._ensemble as ensemble

    seen = []
    real = ensemble.run_ensemble

    def spy(*args, **kwargs):
        seen.append(kwargs["precision"])
        return real(*args, **kwargs)

    monkeypatch.setattr(ensemble, "run_ensemble", spy)
    argv = ["ensemble", "--n", "100", "--t-final", "7", "--keep", "1", "--no-progress"]
    argv += ["--precision", "float32"]
    assert cli(capsys, *argv, "--out", str(tmp_path))[0] == 0
    assert seen == ["float32"]
    assert json.loads((tmp_path / "summary.json").read_text())["precision"] == "float32"


def test_unknown_precision_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli(capsys, "ensemble", "--precision", "float16")
    assert exit_info.value.code == 2
    assert "invalid choice: 'float16'" in capsys.readouterr().err


@pytest.mark.slow
def test_until_stderr_says_which_condition_held(tmp_path, capsys):
    """The stopping rule on the statistics test's program (`ENSEMBLE_PROGRAM`): at 2 s the
    slice stds' relative standard errors reach 5 % within a few chunks of 200 (about
    1 / sqrt(2 N) for a normal spread); 0.01 % is out of reach at N = 200."""
    base = ["ensemble", *ENSEMBLE_PROGRAM, "--chunk-size", "200"]
    for target, n, held in [("0.05", "2000", "stderr"), ("0.0001", "200", "n")]:
        out = tmp_path / held
        code, stdout, _ = cli(capsys, *base, "--n", n, "--until-stderr", target, "--out", str(out))
        assert code == 0
        summary = json.loads((out / "summary.json").read_text())
        entry = summary["until_stderr"]
        assert entry["stopped_by"] == held and entry["n_requested"] == int(n)
        assert summary["n"] == int(np.load(out / "statistics.npz")["n"])
        if held == "stderr":
            assert summary["n"] < 2000 and entry["reached"] <= 0.05
            assert f"stopped at N = {summary['n']} of --n 2000" in stdout
        else:
            assert summary["n"] == 200 and entry["reached"] > 0.0001
            assert "reached --n 200" in stdout
    code, _, err = cli(capsys, *base, "--n", "200", "--until-stderr", "-1", "--out", str(tmp_path))
    assert "(--until-stderr)" in error_line(code, err)
