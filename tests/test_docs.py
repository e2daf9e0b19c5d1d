"""The documentation site builds strictly, documents every public name, and the project
documents its own model (no citation of material outside the repository)."""

import html
import re
import subprocess
import sys
from pathlib import Path

import pytest

import rocket_jax as rj

ROOT = Path(__file__).resolve().parents[1]

# What pymdownx.arithmatex (generic mode) writes for `$...$` and `$$...$$`.
ARITHMATEX = re.compile(r'<(span|div) class="arithmatex">(.*?)</\1>', re.S)


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """The site as `mkdocs build --strict` writes it: a broken link, a missing anchor or a
    docstring that mkdocstrings cannot render fails the build."""
    out = tmp_path_factory.mktemp("docs") / "site"
    build = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert build.returncode == 0, build.stderr[-3000:]
    return out


@pytest.mark.slow
def test_mkdocs_builds_strictly(site):
    assert (site / "api" / "index.html").exists()


def _tex_is_balanced(tex):
    """Braces (not counting `\\{`, `\\}`), `\\left`/`\\right` and `\\begin`/`\\end` pair up."""
    depth, environments = 0, []
    for token in re.findall(r"\\[{}]|\\(?:begin|end)\{\w+\}|[{}]", tex):
        if token in ("{", "}"):
            depth += 1 if token == "{" else -1
            if depth < 0:
                return False
        elif token.startswith("\\begin"):
            environments.append(token[6:])
        elif token.startswith("\\end") and (not environments or environments.pop() != token[4:]):
            return False
    lefts = len(re.findall(r"\\left\b", tex))
    return depth == 0 and not environments and lefts == len(re.findall(r"\\right\b", tex))


@pytest.mark.slow
@pytest.mark.parametrize("page", ["model", "dispersion", "verification"])
def test_equations_reach_the_pages_as_tex(site, page):
    """Each equation is an arithmatex element holding well-formed TeX in KaTeX's
    delimiters, inline `\\(...\\)` in a span, display `\\[...\\]` in a div; the model
    page has both kinds, and the script that renders them ships with the site."""
    found = ARITHMATEX.findall((site / page / "index.html").read_text())
    assert found
    for tag, body in found:
        tex = html.unescape(body).strip()
        opener, closer = ("\\(", "\\)") if tag == "span" else ("\\[", "\\]")
        assert tex.startswith(opener) and tex.endswith(closer), tex
        assert _tex_is_balanced(tex[2:-2]), tex
    if page == "model":
        assert {tag for tag, _ in found} == {"span", "div"}
    assert (site / "javascripts" / "katex.js").exists()


@pytest.mark.slow
def test_the_site_loads_nothing_from_a_network(site):
    """Every script and style sheet a page loads, and every woff2 font KaTeX's style sheet
    names, is a file of the built site: the equations render offline."""
    page = (site / "model" / "index.html").read_text()
    assets = re.findall(r'<(?:script|link)[^>]*(?:src|href)="([^"]+\.(?:js|css))"', page)
    assert any("katex.min.js" in a for a in assets) and any("katex.min.css" in a for a in assets)
    for asset in assets:
        assert "://" not in asset and not asset.startswith("//"), asset
        assert ((site / "model") / asset).resolve().is_file(), asset
    css = next((site / "model" / a).resolve() for a in assets if "katex.min.css" in a)
    fonts = re.findall(r"url\((fonts/[^)]+\.woff2)\)", css.read_text())
    assert len(fonts) >= 20
    assert all((css.parent / font).is_file() for font in fonts)


def test_model_page_writes_no_plain_text_maths():
    """Outside its TeX the model page has no `sqrt(`, `^`, `Mdot` or code-block equations."""
    text = (ROOT / "docs" / "model.md").read_text()
    prose = re.sub(r"\$\$.*?\$\$|\$[^$\n]+\$", "", text, flags=re.S)
    assert not re.findall(r".{0,40}(?:sqrt\(|\^|Mdot|```).{0,20}", prose)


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
