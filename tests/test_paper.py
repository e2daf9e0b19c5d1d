"""`rocket-jax paper`: figures, summary.json, REPORT.md and the notebook.

The reproduction runs here at N = 200 (the command's default is 1000) at the paper's
dt = 1 ms, with a two-step dt study of 100 realizations (one block: an ensemble of fewer
flies as many, padded) at 4 and 10 ms (the dt study's programs take dt as a traced value:
any step runs them; the longer ones fly fewer steps). The other dt studies of the module
(the literal preset, the command line, the notebook) take one step, 10 ms. Every ensemble
of the module keeps 100 realizations on 2500 saved intervals, so that all run the
reproduction's compiled block program: the literal preset and the command line (both at
dt = 5 ms: the same saved times), the tumbling ensemble and the notebook (N = 100; its
kernel loads the programs from the session's persistent cache, the 100 000 side-load
draws' among them)."""

import dataclasses
import json

import jax
import matplotlib.image as mpimg
import numpy as np
import pytest
from scipy import stats

import rocket_jax as rj
from rocket_jax.analysis import _paper as paper
from rocket_jax.analysis import _paper as paper_mod
from rocket_jax.analysis._claims import CLAIMS
from rocket_jax.cli import main
from rocket_jax.io._figures import FIGURES
from rocket_jax.io._paper import summary, write_paper

STUDY_N = 100
SMALL = dict(dt_study=rj.DtStudy(STUDY_N, (4e-3, 1e-2)), load_draws=100_000)
"""The dt study, and as many side-load draws as the command's default (whose programs
the command line test and the notebook's kernel then reuse)."""
LEFT_OUT_KEYS = {"n_used", "n_left_out", "left_out", "left_out_indices", "first_left_out_time_s"}


@pytest.fixture(scope="module")
def run(tmp_path_factory, paper):
    out = tmp_path_factory.mktemp("paper")
    rep = paper_mod.compute_paper(paper, "paper", n=200, seed=0, **SMALL)
    write_paper(rep, out)
    return out, rep, json.loads((out / "summary.json").read_text())


def distinct_colours(image) -> int:
    """The number of distinct colours of an (H, W, 3) image: each channel's values ranked,
    the three ranks combined into one integer (exact for any bit depth; `np.unique` over
    the pixel rows takes seconds per figure)."""
    codes = np.zeros(image.shape[:2], np.int64)
    for channel in np.moveaxis(image, -1, 0):
        values, ranks = np.unique(channel, return_inverse=True)
        codes = codes * values.size + ranks.reshape(channel.shape)
    return np.unique(codes).size


def test_distinct_colours_counts_each_colour_once():
    image = np.zeros((4, 5, 3), np.float32)
    image[0, 0] = (1.0, 0.0, 0.0)
    image[1, 1] = (0.0, 1.0, 0.0)
    image[2, 2] = (0.0, 0.0, 1.0)
    image[3, 3] = (0.0, 1.0, 0.0)  # again
    image[3, 4] = (0.5, 0.25, 1.0)
    assert distinct_colours(image) == len(np.unique(image.reshape(-1, 3), axis=0)) == 5


@pytest.mark.slow
def test_every_figure_exists_and_is_not_blank(run):
    out, _, _ = run
    for name in FIGURES:
        image = mpimg.imread(out / name)[..., :3]
        not_white = np.mean(np.any(image < 0.9, axis=-1))
        assert image.shape[0] > 300 and image.shape[1] > 400, name
        assert not_white > 0.02, (name, not_white)  # axes, curves and labels, not an empty canvas
        assert distinct_colours(image) > 20, name  # more than a few colours


@pytest.mark.slow
def test_summary_follows_the_schema(run):
    _, _, data = run
    for key, kind in {
        "package_version": str,
        "preset": str,
        "spatial": str,
        "temporal": str,
        "dt_s": float,
        "side_load_end_time_s": float,
        "side_load_end_altitude_m": float,
        "side_load_sigma_N_at_liftoff": float,
        "thrust_sea_level_N": float,
        "mass_flow_kg_s": float,
        "no_side_load": dict,
        "ensemble": dict,
    }.items():
        assert isinstance(data[key], kind), key
    assert set(data["no_side_load"]) == {"altitude_m_at_11s", "altitude_m_at_25s"}
    block = data["ensemble"]
    assert block["n"] == 200 and block["seed"] == 0
    assert block["time_slices_s"] == [1.0, 2.5, 7.0, 15.0, 25.0]
    # none left out at Table I
    assert block["n_used"] == 200 and block["n_left_out"] == 0
    assert block["left_out"] == {kind: 0 for kind in rj.FAULTS}
    assert block["left_out_indices"] == [] and block["first_left_out_time_s"] is None
    for name in ("per_step", "ou"):
        study = data["dt_study"][name]
        assert LEFT_OUT_KEYS <= set(study) and all(len(study[k]) == 2 for k in LEFT_OUT_KEYS)
        assert study["n_used"] == [STUDY_N] * 2 and study["n_left_out"] == [0, 0]
        assert study["left_out"] == [{kind: 0 for kind in rj.FAULTS}] * 2
    for name in ("y_m", "z_m", "vy_m_s", "vz_m_s", "wx_rad_s", "wy_rad_s", "wz_rad_s"):
        entry = block[name]
        assert set(entry) == {
            "mean",
            "std",
            "anderson_darling_stat",
            "anderson_darling_normal_at_5pct",
        }
        assert all(len(entry[k]) == 5 for k in entry)
        assert all(isinstance(flag, bool) for flag in entry["anderson_darling_normal_at_5pct"])


@pytest.mark.slow
def test_summary_is_physically_consistent(run):
    _, _, data = run
    assert data["package_version"] == rj.__version__
    assert 10.0 <= data["side_load_end_time_s"] <= 13.0
    assert data["side_load_end_altitude_m"] == pytest.approx(3850.0, abs=50.0)
    assert data["thrust_sea_level_N"] == pytest.approx(75.5e3, rel=2e-3)
    assert data["mass_flow_kg_s"] == pytest.approx(32.78, abs=0.01)
    assert data["side_load_sigma_N_at_liftoff"] == pytest.approx(780.0, rel=0.02)
    assert data["no_side_load"]["altitude_m_at_11s"] == pytest.approx(3660.0, rel=0.02)
    assert data["no_side_load"]["altitude_m_at_25s"] == pytest.approx(24_700.0, rel=0.02)
    block = data["ensemble"]
    assert block["wx_rad_s"]["mean"] == [0.0] * 5 and block["wx_rad_s"]["std"] == [0.0] * 5
    n = block["n"]
    for a, b in (("y_m", "z_m"), ("vy_m_s", "vz_m_s"), ("wy_rad_s", "wz_rad_s")):
        for sa, sb in zip(block[a]["std"], block[b]["std"], strict=True):
            ratio = (sa / sb) ** 2
            p = 2 * min(stats.f.cdf(ratio, n - 1, n - 1), stats.f.sf(ratio, n - 1, n - 1))
            assert p > 0.001, (a, b, sa, sb)
    assert max(block["wy_rad_s"]["std"]) > 0.01


@pytest.mark.slow
def test_the_figures_physics_is_computed_with_the_result(run, paper):
    _, rep, _ = run
    profile = rep.separation_profile
    assert profile.sigma_N[0] == pytest.approx(780.0, rel=0.02)  # at lift-off
    pressures = profile.ambient_pressure_Pa[:-1]  # the last altitude is the exit's
    exact = jax.jit(jax.vmap(rj.side_load_sigma, in_axes=(0, None)))(pressures, paper)
    np.testing.assert_allclose(profile.sigma_N[:-1], exact, rtol=1e-12)
    ambient = rep.pressure_profile
    assert ambient.altitude_m[[0, -1]].tolist() == [0.0, 30_000.0]
    assert np.all(np.diff(ambient.ambient_pressure_Pa) < 0.0)
    assert rep.exit_pressure == float(rj.exit_state(paper.nozzle, paper.chamber).pressure)


@pytest.mark.slow
def test_literal_preset_ends_side_loads_between_7_and_9_s(literal):
    """At dt = 5 ms: the end of the side loads is the flight's crossing of the exit
    altitude, which RK4 resolves far below 50 m at that step."""
    one_step = dict(SMALL, dt_study=rj.DtStudy(STUDY_N, (1e-2,)))  # only the flight counts
    rep = paper_mod.compute_paper(literal, "literal", n=100, seed=0, dt=5e-3, **one_step)
    data = summary(rep)
    assert 7.0 <= data["side_load_end_time_s"] <= 9.0
    assert data["side_load_end_altitude_m"] == pytest.approx(1840.0, abs=50.0)


@pytest.mark.slow
def test_report_gives_every_statement_a_verdict(run):
    out, _, _ = run
    rows = [line for line in (out / "REPORT.md").read_text().splitlines() if line.startswith("| ")]
    body = rows[2:]
    assert len(body) == len(CLAIMS)
    verdicts = {}
    for row in body:
        cells = [c.strip() for c in row.strip("|").split(" | ")]
        assert len(cells) == 4 and cells[2] in {"agrees", "differs"}, row
        verdicts[cells[0]] = cells[2]
    assert list(verdicts) == [claim.statement for claim in CLAIMS]
    assert verdicts["The roll rate stays zero"] == "agrees"
    exit_row = next(k for k in verdicts if k.startswith("The isentropic exit pressure"))
    assert verdicts[exit_row] == "differs"  # docs/model.md#exit-pressure
    text = (out / "REPORT.md").read_text()
    assert (
        "Each ensemble statistic holds N = 200 of the 200 realizations: none was left out." in text
    )
    assert f"The dt study's runs hold all N = {STUDY_N} realizations each." in text


@pytest.fixture(scope="module")
def tumbling_ensemble(paper):
    """L_s ten times Table I's, on the reproduction's saved times (every 10 ms to 25 s, at
    dt = 5 ms): realizations pitch past pi/2 - 0.01 and are left out (tests/test_ensemble.py).
    As many as the dt study's runs, all kept: the reproduction's block program."""
    tumbling = rj.with_value(paper, "separation.interaction_length", 0.3)
    return rj.run_ensemble(
        tumbling,
        STUDY_N,
        3,
        grid=rj.TimeGrid(5e-3, 25.0, 2),
        output=rj.EnsembleOutput(slice_times=rj.DEFAULT_SLICE_TIMES, keep=tuple(range(STUDY_N))),
    )


@pytest.mark.slow
def test_left_out_realizations_are_counted_in_summary_and_report(run, tumbling_ensemble, tmp_path):
    """The reproduction of `run` with its ensemble, and one dt-study run, replaced by an
    ensemble that drops realizations: summary.json and REPORT.md say how many the
    statistics hold, how many were left out and why."""
    _, rep, _ = run
    ens, n = tumbling_ensemble, STUDY_N
    assert ens.n == n and 0 < ens.n_faulty < n  # the premise
    held = ens.slices.states.shape[1]
    kinds = {kind: int(ens.fault_kinds[:, k].sum()) for k, kind in enumerate(rj.FAULTS)}
    study = {name: list(rows) for name, rows in rep.dt_study.items()}
    study["ou"][1] = dataclasses.replace(study["ou"][1], left_out=paper.left_out(ens))
    faulty = dataclasses.replace(rep, ensemble=ens, dt_study=study)
    data = summary(faulty)
    block = data["ensemble"]
    assert block["n"] == n and block["n_used"] == held == n - block["n_left_out"]
    assert block["left_out"] == kinds and sum(kinds.values()) >= block["n_left_out"]
    assert block["left_out_indices"] == ens.fault_indices.tolist()
    assert block["first_left_out_time_s"] == pytest.approx(float(ens.fault_times.min()))
    assert all(len(block[name]["mean"]) == 5 for name in paper.ENSEMBLE_BLOCK_KEYS.values())
    ou = data["dt_study"]["ou"]
    assert ou["n_used"] == [n, held] and ou["n_left_out"] == [0, n - held]
    assert ou["left_out"][1] == kinds and ou["left_out_indices"][0] == []
    assert ou["first_left_out_time_s"][0] is None
    json.dumps(data, allow_nan=False)  # plain JSON

    write_paper(faulty, tmp_path)
    text = (tmp_path / "REPORT.md").read_text()
    head = text.split("| paper")[0]
    assert f"Each ensemble statistic holds N = {held} of the {n} realizations: " in head
    assert f"{n - held} left out for a numerical fault (at the Euler-angle singularity: " in head
    assert kinds["below_pad"] == 0  # a realization that comes down is kept, not left out
    assert f"the first at t = {block['first_left_out_time_s']:g} s" in head
    dt = study["ou"][1].dt
    assert f"The dt study's `ou` run at dt = {dt * 1e3:g} ms holds N = {held} of {n}: " in head
    rows = {row.split(" | ")[0][2:]: row for row in text.splitlines() if row.startswith("| ")}
    for claim in CLAIMS:
        if claim.ensemble:
            row = rows[claim.statement]
            assert f"N = {held}" in row and f"N = {n}" not in row
    lateral = rows[CLAIMS[6].statement]
    assert ("realization 0 (left out):" in lateral) is (0 in ens.fault_indices)
    assert json.loads((tmp_path / "summary.json").read_text())["ensemble"]["n_used"] == held


@pytest.mark.slow
def test_paper_command_writes_everything(tmp_path, capsys):
    """`rocket-jax paper`, through its `main` in this process (so that it flies with the
    programs the tests above compiled; `python -m rocket_jax` itself is
    tests/test_cli.py's), at dt = 5 ms (a fifth of the default's flying on the same saved
    times: the same block program; the literal preset's flight) with a dt study at 10 ms."""
    status = main(
        ["paper", "--n", "100", "--dt", "0.005", "--dt-study-n", "4", "--dt-study-steps", "0.01"]
        + ["--no-progress", "--out", str(tmp_path), "--json"]
    )
    assert status == 0, capsys.readouterr().err
    names = {p.name for p in tmp_path.iterdir()}
    assert set(FIGURES) | {"summary.json", "REPORT.md"} <= names
    assert json.loads(capsys.readouterr().out)["files"] == len(FIGURES) + 2
    data = json.loads((tmp_path / "summary.json").read_text())
    study = data["dt_study"]
    assert data["dt_s"] == 0.005 and data["ensemble"]["n"] == 100
    assert study["n"] == 4 and study["per_step"]["dt_s"] == [0.01]
    assert LEFT_OUT_KEYS <= set(data["ensemble"]) and LEFT_OUT_KEYS <= set(study["ou"])


@pytest.mark.slow
def test_notebook_runs(tmp_path, run_notebook):
    """N = 100: one block, as few would fly (padded), and it keeps 100 realizations, as
    the reproduction's block program does (fewer would compile another)."""
    env = {
        "ROCKET_JAX_NOTEBOOK_N": "100",
        "ROCKET_JAX_NOTEBOOK_DT_STUDY_N": "4",
        "ROCKET_JAX_NOTEBOOK_DT_STUDY_STEPS": "0.01",
        "ROCKET_JAX_NOTEBOOK_OUT": str(tmp_path),
    }
    run_notebook("01_paper_reproduction.ipynb", env)
    assert (tmp_path / "REPORT.md").exists() and (tmp_path / "summary.json").exists()
