"""The README's quick start and .ci/run stay in step."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    ci_lines = (ROOT / ".ci" / "run").read_text().strip().splitlines()
    command = ci_lines[-1]
    assert "pytest" in command and "ruff check" in command
    assert command in readme
    assert "rocket-jax simulate\n" in readme or "rocket-jax simulate`" in readme
