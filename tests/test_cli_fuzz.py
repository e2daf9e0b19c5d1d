"""Property test of the command line: any argument list ends in exit status 0, 2 or 3,
never in a traceback.

Each example picks a command (or none), starts from a prefix of valid options that keeps
a successful run tiny (2 realizations, 2 steps of 5 ms, no kept trajectory), then appends
0-3 options drawn from a pool per command (valid values, garbage, out-of-range numbers,
bad files and folders, flags without values) and sometimes a random token; later options
override the prefix. `main(argv)` runs in-process; argparse's usage errors (and --help)
exit through `SystemExit`, whose code is taken. Asserted: the status is 0, 2 or 3, no
other exception escapes, stderr holds no traceback, and a status-2 exit of `main` itself
prints exactly one line, `rocket-jax: error: ...`.

The cost is bounded by construction: the valid values in the pools never change what the
ensemble or the flight compiles (grid, slices, models, thrust model and n stay those of
the prefix), so each compiles once per process; `paper` and `design` (which compile for
tens of seconds) get one certainly bad option last, found before any work (so their
success paths are left to test_paper and test_design; their error ordering is fuzzed).

Power, measured with `pytest --hypothesis-show-statistics` (100 examples, Hypothesis'
default count, derandomized: every run draws the same ones; 300 took three times as long
for what the sweep below covers anyway, every option and every poison alone; set
ROCKET_JAX_FUZZ_EXAMPLES for more):

- paths: 35 examples end in a `rocket-jax: error:` line from a check, 43 in an argparse
  usage error, 20 succeed, 2 print help or the version; no numerical fault (exit 3) is
  reachable with 2-step runs.
- commands: ensemble 17 (10 succeed, 6 checked errors, 1 usage), simulate 21 (4 / 3 /
  14), params 17 (3 / 9 / 5), design gradient 12, sensitivity 10, area-ratio 9 (all
  errors, as built), config --dump 7 (3 succeed), paper 4 (usage errors: paper's checked
  errors come from the sweep), config without --dump 1, no command 2 (help).
- checked errors by the field they name: --set 8, n 8, --config 5, unknown parameter 4,
  chamber.gamma 2, dt 2, seed 2, and 1 each for --hold-time, area ratio, vehicle.mass
  and `config: nothing to do`.

A random draw meets a given option of a large pool only about once per run, so
`test_each_option_alone` sweeps every pool option (and every usage error) alone after its
command's prefix, deterministically (about 600 cases, 20 s); there an option given a
non-finite value (nan, inf) must exit with status 2. The pools hold the inputs that
break a careless command line: `--t-final 1e308` and `--dt 5e-324` (an overflowing step
count), `--out FILE/x` (a folder under a file, found only after the flight), `--dt 0`,
and seeds, counts and steps that are checked only after flying.
"""

import contextlib
import io
import os

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from rocket_jax.cli import _main as cli_main
from rocket_jax.cli import main
from rocket_jax.cli._main import make_parser

GRID = ["--t-final", "0.01", "--dt", "0.005", "--save-every", "1"]
STUDY = ["--n", "2", *GRID[:4], "--no-progress"]

PARAMETER_POOL = [
    ["--preset", "paper"],
    ["--preset", "literal"],
    ["--preset", "bogus"],
    ["--preset"],
    ["--thrust", "isentropic"],
    ["--thrust", "bogus"],
    ["--config", "{good_toml}"],
    ["--config", "{bad_syntax_toml}"],
    ["--config", "{bad_value_toml}"],
    ["--config", "{unknown_key_toml}"],
    ["--config", "{work}"],
    ["--config", "{work}/missing.toml"],
    ["--set", "vehicle.mass=1000"],
    ["--set", "vehicle.mass=-1"],
    ["--set", "vehicle.mass=nan"],
    ["--set", "vehicle.mass=inf"],
    ["--set", "vehicle.mass"],
    ["--set", "vehicle.mass=heavy"],
    ["--set", "nozzle.colour=1"],
    ["--set", "=1"],
    ["--set", ""],
    ["--set", "chamber.gamma=1"],
]
"""Options of every command but the top level."""

NO_COMPILE_POOL = [["--thrust", "separated"], ["--set", "vehicle.reference_area=1"]]
"""Valid parameter options that change what a flight compiles (the thrust model, a
parameter that was None): only for the commands that do not fly."""

GRID_POOL = [
    *(["--t-final", v] for v in ["0.01", "1e9", "nan", "inf", "-1", "0", "0.0123", "1e308", "x"]),
    *(["--dt", v] for v in ["0.005", "0", "-0.005", "nan", "inf", "5e-324", "1e-300", "0.003"]),
    *(["--save-every", v] for v in ["1", "0", "-1", "3", "1.5", "99999999999999999999"]),
]
"""Only the prefix's grid (0.01 s in steps of 5 ms, all saved) is valid."""

SEED_POOL = [["--seed", v] for v in ["0", "7", str(2**63 - 1), "-1", str(2**63), "1e3", "x"]]
COUNT_POOL = [["--n", v] for v in ["2", "1", "0", "-3", "2.0", str(2**32 + 1), str(10**20)]]
SIDE_LOAD_POOL = [
    *SEED_POOL,
    *COUNT_POOL,
    ["--spatial", "direct"],
    ["--spatial", "bogus"],
    ["--temporal", "per_step"],
    ["--temporal", "bogus"],
    *(["--segments", v] for v in ["64", "2", "0", "x"]),
    *(["--hold-time", v] for v in ["0.02", "0", "-1", "nan", "inf"]),
    *(["--correlation-time", v] for v in ["0.003", "0", "nan", "x"]),
    ["--no-progress"],
]
"""--n, --seed and the side-load models (other models would compile another program;
--segments, --hold-time and --correlation-time are checked whatever the model)."""

OUT_POOL = [["--out", "{work}/out2"], ["--out", "{blocker}/x"], ["--out"]]

ENSEMBLE_POOL = [
    *PARAMETER_POOL,
    *GRID_POOL,
    *SIDE_LOAD_POOL,
    *OUT_POOL,
    *(["--gate-width", v] for v in ["0", "0.1", "1", "-0.1", "nan"]),
    *(["--slice-times", *v] for v in [["1"], ["0.0123"], ["nan"], ["inf"], ["-1"], ["x"], []]),
    ["--slice-times", "0.005", "1"],
    *(["--keep", v] for v in ["0", "-3", "x", "1.5"]),
    *(["--keep-variables", *v] for v in [["Y_m"], ["wy_rad_s", "Y_m"], ["bogus"], []]),
    *(["--chunk-size", v] for v in ["100", "200", "150", "0", "-100", "x"]),
    *(["--euler-margin", v] for v in ["0.01", "0.2", "-1", "2", "nan"]),
    ["--fail-fast"],
    ["--checkpoint", "{work}/checkpoint"],
    ["--checkpoint", "{blocker}/checkpoint"],
]
"""(No valid --slice-times: the slice indices are compiled in; so the prefix's run has
none, all the default slices lying past 0.01 s.)"""

SIMULATE_POOL = [
    *PARAMETER_POOL,
    *GRID_POOL,
    *OUT_POOL,
    ["--side-force", "10", "-5"],
    ["--side-force", "nan", "0"],
    ["--side-force", "0", "inf"],
    ["--side-force", "1"],
    ["--side-force", "x", "y"],
]

PAPER_POOL = [
    *PARAMETER_POOL,
    *SIDE_LOAD_POOL,
    *OUT_POOL,
    ["--spatial", "line"],
    ["--temporal", "held"],
    ["--temporal", "ou"],
    ["--thrust", "separated"],
    *(["--dt", v] for v in ["0.005", "0", "nan", "0.0007", "5e-324", "x"]),
    *(["--dt-study-n", v] for v in ["2", "0", "-1", "x"]),
    *(["--dt-study-steps", *v] for v in [["0.005"], ["0"], ["nan"], ["100"], ["0.0007"], []]),
    ["--t-final", "5"],  # not an option of paper
]
PAPER_POISON = [
    ["--n", "1"],
    ["--seed", "-1"],
    ["--seed", str(2**63 - 1)],
    ["--dt", "0"],
    ["--dt", "5e-324"],
    ["--dt-study-steps", "0.005", "nan"],
    ["--set", "vehicle.mass=-1"],
    ["--hold-time", "0"],
    ["--correlation-time", "nan"],
]
"""Certainly bad for paper, and found before it flies."""

STUDY_POOL = [
    *PARAMETER_POOL,
    *SIDE_LOAD_POOL,
    *(option for option in GRID_POOL if option[0] != "--save-every"),
    ["--save-every", "1"],  # not an option of design
    ["--spatial", "line"],
    ["--temporal", "ou"],
    ["--thrust", "separated"],
    *(["--gate-width", v] for v in ["0.02", "0", "1", "-0.1", "nan"]),
]
DESIGN_POISON = [
    ["--n", "0"],
    ["--n", str(2**32 + 1)],
    ["--seed", "-1"],
    ["--t-final", "0"],
    ["--t-final", "1e308"],
    ["--dt", "nan"],
    ["--gate-width", "-1"],
    ["--set", "vehicle.mass=-1"],
    ["--hold-time", "nan"],
]
GRADIENT_POOL = [
    *STUDY_POOL,
    *(["--param", v] for v in ["nozzle.exit_radius", "nozzle.colour", "vehicle.reference_area"]),
    *(["--objective", v] for v in ["rms_lateral", "mean_speed", "bogus"]),
    ["--param"],
]
SENSITIVITY_POOL = [
    *STUDY_POOL,
    *OUT_POOL,
    *(["--objectives", *v] for v in [["mean_altitude"], ["bogus"], []]),
]
AREA_RATIO_POOL = [
    *STUDY_POOL,
    *OUT_POOL,
    *(["--area-ratios", *v] for v in [["20"], ["20", "25"], ["0.5"], ["nan"], []]),
    *(["--lambdas", *v] for v in [["0"], ["-1"], ["nan"], ["inf"]]),
    *(["--start", v] for v in ["20", "0.5", "nan", "x"]),
    *(["--steps", v] for v in ["1", "0", "-1", "x"]),
    *(["--learning-rate", v] for v in ["0.05", "0", "nan"]),
]
AREA_RATIO_POISON = [
    *DESIGN_POISON,
    ["--steps", "0"],
    ["--area-ratios", "20", "0.5"],
    ["--start", "nan"],
    ["--lambdas", "nan"],
    ["--learning-rate", "0"],
]

COMMANDS = {
    "simulate": (["simulate", *GRID, "--out", "{work}/simulate"], SIMULATE_POOL, None),
    "ensemble": (
        ["ensemble", "--n", "2", *GRID, "--keep", "0", "--no-progress", "--out", "{work}/ens"],
        ENSEMBLE_POOL,
        None,
    ),
    "paper": (
        ["paper", "--n", "2", "--dt", "0.005", "--dt-study-n", "2", "--dt-study-steps", "0.005"]
        + ["--no-progress", "--out", "{work}/paper"],
        PAPER_POOL,
        PAPER_POISON,
    ),
    "design gradient": (
        ["design", "gradient", "--param", "nozzle.exit_radius", "--objective", "rms_lateral"]
        + STUDY,
        GRADIENT_POOL,
        DESIGN_POISON + [["--param", "nozzle.colour"]],
    ),
    "design sensitivity": (
        ["design", "sensitivity", *STUDY, "--out", "{work}/sensitivity"],
        SENSITIVITY_POOL,
        DESIGN_POISON,
    ),
    "design area-ratio": (
        ["design", "area-ratio", *STUDY, "--area-ratios", "20", "--lambdas", "0"]
        + ["--steps", "1", "--out", "{work}/area_ratio"],
        AREA_RATIO_POOL,
        AREA_RATIO_POISON,
    ),
    "params": (["params"], PARAMETER_POOL + NO_COMPILE_POOL, None),
    "config": (["config", "--dump"], PARAMETER_POOL + NO_COMPILE_POOL, None),
    "config (no --dump)": (["config"], PARAMETER_POOL, None),
    "no command": ([], [["--version"], ["bogus"], ["--help"], ["-x"], ["simulat"]], None),
}

WEIGHTS = {"ensemble": 5, "simulate": 2, "paper": 2, "params": 2, "config": 2}
"""How many times a command is more likely than the others (1)."""
DRAWN = [name for name in COMMANDS for _ in range(WEIGHTS.get(name, 1))]

GARBAGE = st.one_of(
    st.sampled_from(["--bogus", "-x", "--", "--help", "-h", "--n=2", "--seed=", "-1", "nan"]),
    st.text(alphabet="-=.abcdnst019", min_size=1, max_size=6),
)


def _parses(argv) -> bool:
    """Whether argparse takes `argv` (placeholders filled with any path)."""
    argv = [token.format_map(_AnyPath()) for token in argv]
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        try:
            _PARSER.parse_args(argv)
        except SystemExit:
            return False
    return True


class _AnyPath(dict):
    def __missing__(self, key):
        return "/tmp"


_PARSER = make_parser()
SPLIT = {
    name: (
        [option for option in pool if _parses(prefix + option)],
        [option for option in pool if not _parses(prefix + option)],
    )
    for name, (prefix, pool, _) in COMMANDS.items()
}
"""Per command, the pool's options that argparse takes after the prefix (they reach the
command) and those it refuses (usage errors: no value, not a number, not a choice)."""


@st.composite
def argument_lists(draw):
    """(command name, argv with placeholders): the prefix, 0-3 options that parse, with
    probability 1/5 (always, where none parses) one that does not, with probability 1/10
    a random token, then, for paper and design, one certainly bad option."""
    name = draw(st.sampled_from(DRAWN))
    prefix, _, poison = COMMANDS[name]
    parsing, refused = SPLIT[name]
    options = draw(st.lists(st.sampled_from(parsing), max_size=3)) if parsing else []
    if refused and (not parsing or draw(st.integers(0, 4)) == 0):
        options.insert(draw(st.integers(0, len(options))), draw(st.sampled_from(refused)))
    argv = list(prefix)
    for option in options:
        argv += option
    if draw(st.integers(0, 9)) == 0:
        argv.insert(draw(st.integers(len(prefix), len(argv))), draw(GARBAGE))
    if poison is not None:
        argv += draw(st.sampled_from(poison))
    return name, argv


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """A folder with the files the pools name: configs good and bad, and a plain file
    `blocker` that no folder can be made under."""
    folder = tmp_path_factory.mktemp("fuzz")
    files = {
        "good_toml": "[vehicle]\nmass = 1100.0\n",
        "bad_syntax_toml": "[[[ not toml",
        "bad_value_toml": "[nozzle]\nexit_radius = -0.25\n",
        "unknown_key_toml": 'colour = "red"\n',
        "blocker": "",
    }
    paths = {"work": str(folder)}
    for key, text in files.items():
        path = folder / key
        path.write_text(text)
        paths[key] = str(path)
    return paths


@pytest.fixture(scope="module", autouse=True)
def one_parser():
    """`main` builds its parser on every call (0.05-0.1 s: most of the time of a run that
    stops at an error), as a process does once. Here one parser serves every run of the
    module: argparse keeps no state between parses (a namespace per parse; the `append`
    actions of --set and --disperse copy their default lists)."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(cli_main, "make_parser", lambda: _PARSER)
        yield


def run(argv):
    """(status, stdout, stderr, how): `main(argv)` in-process, SystemExit caught."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            status, how = main(argv), "main"
        except SystemExit as exit:
            status, how = exit.code, "argparse"
    return status, out.getvalue(), err.getvalue(), how


@settings(
    max_examples=int(os.environ.get("ROCKET_JAX_FUZZ_EXAMPLES", "100")),
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@pytest.mark.slow
@given(example=argument_lists())
def test_any_argument_list_exits_0_2_or_3_without_a_traceback(work, example):
    name, template = example
    argv = [token.format(**work) for token in template]
    status, _, err, how = run(argv)
    assert status in (0, 2, 3), (argv, status, err)
    assert "Traceback" not in err, (argv, err)
    if how == "main" and status == 2:
        *notes, line = err.strip().splitlines()  # notes only from a run that went well
        assert line.startswith("rocket-jax: error: "), (argv, err)
        assert all(note.startswith("rocket-jax: note: ") for note in notes), (argv, err)
        event(f"error: {line.removeprefix('rocket-jax: error: ').split(' ')[0]}")
    kind = {
        ("main", 0): "success",
        ("main", 2): "rocket-jax error",
        ("main", 3): "numerical fault",
        ("argparse", 0): "help or version",
        ("argparse", 2): "argparse usage error",
    }[how, status]
    event(f"{name}: {kind}")
    event(f"path: {kind}")


SINGLE = [
    pytest.param(name, option, k, id=f"{name}: {' '.join(option) or '(none)'}")
    for name, (parsing, refused) in SPLIT.items()
    for k, option in enumerate([[], *parsing, *refused])
]
"""Every pool option alone after its command's prefix (then, for paper and design, the
k-th poison in turn): the sweep under the random combinations above."""


NON_FINITE = {"nan", "inf", "-inf"}
"""Values no option takes: an option given one of them is an error (exit 2)."""


@pytest.mark.slow
@pytest.mark.parametrize("name, option, k", SINGLE)
def test_each_option_alone_exits_0_2_or_3_without_a_traceback(work, name, option, k):
    prefix, _, poison = COMMANDS[name]
    tail = poison[k % len(poison)] if poison else []
    argv = [token.format(**work) for token in [*prefix, *option, *tail]]
    status, _, err, how = run(argv)
    assert status in (0, 2, 3), (argv, status, err)
    if NON_FINITE & set(option[1:]):
        assert status == 2, (argv, status, err)
    assert "Traceback" not in err, (argv, err)
    if how == "main" and status == 2:
        *notes, line = err.strip().splitlines()
        assert line.startswith("rocket-jax: error: "), (argv, err)
        assert all(note.startswith("rocket-jax: note: ") for note in notes), (argv, err)
