"""The README's quick start and .ci/run stay in step."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    ci_lines = (ROOT / ".ci" / "run").read_text().strip().splitlines()
    command = ci_lines[-1]
    assert "pytest" in command and "ruff check" in command
    assert command in readme
    main_job = "python3 -m venv .venv && .venv/bin/pip install . && .venv/bin/rocket-jax paper\n"
    assert main_job in readme
