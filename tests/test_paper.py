"""`rocket-jax paper`: figures, summary.json, REPORT.md and the notebook.

The reproduction runs here at N = 200 (the command's default is 1000) with a two-step dt
study; the literal preset reuses the compiled programs."""

import json
import subprocess
import sys

import matplotlib.image as mpimg
import numpy as np
import pytest
from scipy import stats

import rocket_jax as rj
from rocket_jax.analysis import _paper as paper
from rocket_jax.analysis import _paper as paper_mod
from rocket_jax.io._figures import FIGURES
from rocket_jax.io._paper import write_paper

SMALL = dict(dt_study_n=20, dt_study_steps=(1e-3, 2e-3), load_draws=20_000, progress=False)


@pytest.fixture(scope="module")
def run(tmp_path_factory, paper):
    out = tmp_path_factory.mktemp("paper")
    rep = paper_mod.compute(paper, "paper", n=200, seed=0, **SMALL)
    write_paper(rep, out)
    return out, rep, json.loads((out / "summary.json").read_text())


def test_every_figure_exists_and_is_not_blank(run):
    out, _, _ = run
    for name in FIGURES:
        image = mpimg.imread(out / name)[..., :3]
        not_white = np.mean(np.any(image < 0.9, axis=-1))
        assert image.shape[0] > 300 and image.shape[1] > 400, name
        assert not_white > 0.02, (name, not_white)  # axes, curves and labels, not an empty canvas
        assert len(np.unique(image.reshape(-1, 3), axis=0)) > 20, name  # more than a few colours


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


def test_literal_preset_ends_side_loads_between_7_and_9_s(literal):
    rep = paper_mod.compute(literal, "literal", n=100, seed=0, **SMALL)
    data = paper.summary(rep)
    assert 7.0 <= data["side_load_end_time_s"] <= 9.0
    assert data["side_load_end_altitude_m"] == pytest.approx(1840.0, abs=50.0)


def test_report_gives_every_statement_a_verdict(run):
    out, _, _ = run
    rows = [line for line in (out / "REPORT.md").read_text().splitlines() if line.startswith("| ")]
    body = rows[2:]
    assert len(body) >= 14
    verdicts = {}
    for row in body:
        cells = [c.strip() for c in row.strip("|").split(" | ")]
        assert len(cells) == 4 and cells[2] in {"agrees", "differs"}, row
        verdicts[cells[0]] = cells[2]
    assert verdicts["The roll rate stays zero"] == "agrees"
    exit_row = next(k for k in verdicts if k.startswith("The isentropic exit pressure"))
    assert verdicts[exit_row] == "differs"  # docs/model.md#exit-pressure


def test_paper_command_writes_everything(tmp_path):
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "rocket_jax",
            "paper",
            "--n",
            "100",
            "--dt-study-n",
            "4",
            "--dt-study-steps",
            "0.001",
            "--no-progress",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert result.returncode == 0, result.stderr
    names = {p.name for p in tmp_path.iterdir()}
    assert set(FIGURES) | {"summary.json", "REPORT.md"} <= names
    assert json.loads(result.stdout)["files"] == len(FIGURES) + 2
    study = json.loads((tmp_path / "summary.json").read_text())["dt_study"]
    assert study["n"] == 4 and study["per_step"]["dt_s"] == [0.001]


def test_notebook_runs(tmp_path, run_notebook):
    env = {
        "ROCKET_JAX_NOTEBOOK_N": "20",
        "ROCKET_JAX_NOTEBOOK_DT_STUDY_N": "4",
        "ROCKET_JAX_NOTEBOOK_DT_STUDY_STEPS": "0.001",
        "ROCKET_JAX_NOTEBOOK_OUT": str(tmp_path),
    }
    run_notebook("01_paper_reproduction.ipynb", env)
    assert (tmp_path / "REPORT.md").exists() and (tmp_path / "summary.json").exists()
