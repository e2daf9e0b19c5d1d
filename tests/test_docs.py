"""The documentation site builds strictly, documents every public name, and the project
documents its own model (no citation of material outside the repository)."""

import re
import subprocess
import sys
from pathlib import Path

import rocket_jax as rj

ROOT = Path(__file__).resolve().parents[1]


def test_mkdocs_builds_strictly(tmp_path):
    """`mkdocs build --strict`: a broken link, a missing anchor or a docstring that
    mkdocstrings cannot render fails the build."""
    build = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(tmp_path / "site")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert build.returncode == 0, build.stderr[-3000:]
    assert (tmp_path / "site" / "api" / "index.html").exists()


def test_api_reference_lists_every_public_name():
    listed = set(
        re.findall(r"^::: rocket_jax\.(\w+)$", (ROOT / "docs" / "api.md").read_text(), re.M)
    )
    assert listed == set(rj.__all__)


def test_docstrings_cite_model_sections_that_exist():
    """Every `docs/model.md#...` anchor cited in the package, tests or notebooks names a
    section of the model page."""
    anchors = set(re.findall(r"\{#([a-z0-9-]+)\}", (ROOT / "docs" / "model.md").read_text()))
    files = [
        *ROOT.glob("rocket_jax/**/*.py"),
        *ROOT.glob("tests/*.py"),
        *ROOT.glob("notebooks/*.ipynb"),
    ]
    cited = {a for f in files for a in re.findall(r"docs/model\.md#([a-z0-9-]+)", f.read_text())}
    assert cited and cited <= anchors, sorted(cited - anchors)


def test_nothing_cites_the_reading_notes():
    roots = ["rocket_jax", "tests", "docs", "notebooks", "benchmarks"]
    files = [ROOT / "README.md", *(p for r in roots for p in (ROOT / r).rglob("*") if p.is_file())]
    offenders = [
        str(p.relative_to(ROOT))
        for p in files
        if p.suffix in {".py", ".md", ".ipynb", ".toml", ".yml"}
        and p.name != "test_docs.py"
        and re.search(r"\bNOTES\b", p.read_text())
    ]
    assert not offenders


def test_readme_is_a_front_page():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.encode()) <= 6 * 1024
    assert not re.search(r"#\d+\b", readme), "no issue numbers in the README"
