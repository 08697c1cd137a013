"""The documentation site: its sources are complete, and the built pages render.

`.ci/run` builds the site (`mkdocs build --strict`, into `site/`) before the tests;
the browser test opens three built pages in headless Chromium and skips only where
the site has not been built.
"""

import base64
import html.parser
import json
import pathlib
import re
import shutil
import subprocess
import tempfile
import urllib.parse

import pytest

import jaxplate

ROOT = pathlib.Path(__file__).resolve().parents[1]
DOCS, SITE = ROOT / "docs", ROOT / "site"
PNG = b"\x89PNG\r\n\x1a\n"


def test_every_public_name_has_an_api_entry():
    entries = set()
    for page in (DOCS / "api").glob("*.md"):
        entries |= set(re.findall(r"^::: jaxplate\.\S+\.(\w+)$", page.read_text(), re.M))
    assert entries == set(jaxplate._PUBLIC)


@pytest.mark.parametrize("source", sorted((ROOT / "notebooks").glob("*.ipynb")),
                         ids=lambda p: p.stem)
def test_rendered_notebook_is_its_source_with_outputs(source):
    rendered = DOCS / "notebooks" / source.name
    assert rendered.is_file(), f"run `python docs/render_notebooks.py {source.stem}`"
    cells = [json.loads(p.read_text())["cells"] for p in (source, rendered)]
    assert [("".join(c["source"]), c["cell_type"]) for c in cells[0]] == \
        [("".join(c["source"]), c["cell_type"]) for c in cells[1]], \
        f"{rendered} is stale: run `python docs/render_notebooks.py {source.stem}`"
    outputs = [o for c in cells[1] if c["cell_type"] == "code" for o in c["outputs"]]
    assert not [o for o in outputs if o["output_type"] == "error"]
    assert any("image/png" in o.get("data", {}) for o in outputs), "no figure"


def test_benchmark_overview_quotes_its_records():
    hooks = (DOCS / "hooks.py").read_text()
    rows = re.findall(r"^\| \[[^]]+\]\((\w+)\.md\) \|(.*)$",
                      (DOCS / "benchmarks" / "index.md").read_text(), re.M)
    assert len(rows) >= 10
    for stem, row in rows:
        assert f'"{stem}"' in hooks, f"{stem}: no page (docs/hooks.py COMMANDS)"
        record = (ROOT / "benchmarks" / "results" / f"{stem}.md").read_text()
        for number in re.findall(r"\d+(?:\.\d+)?(?:e[-+]\d+)?", row.split("|")[-2]):
            assert number in record, f"{stem}: {number} is not in its record"


class _Dom(html.parser.HTMLParser):
    """Headings' text and image sources of a page."""

    def __init__(self):
        super().__init__()
        self.headings, self.images, self._heading = [], [], None

    def handle_starttag(self, tag, attrs):
        if tag in ("h1", "h2", "h3"):
            self._heading = [tag, ""]
        elif tag == "img":
            self.images.append(dict(attrs).get("src", ""))

    def handle_data(self, data):
        if self._heading is not None:
            self._heading[1] += data

    def handle_endtag(self, tag):
        if self._heading is not None and tag == self._heading[0]:
            self.headings.append((tag, self._heading[1].strip().rstrip("¶").strip()))
            self._heading = None


def _chromium(*args):
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    assert exe, "headless Chromium is needed: apt-get install -y chromium"
    with tempfile.TemporaryDirectory() as profile:  # one profile per call: workers in parallel
        return subprocess.run([exe, "--headless", "--no-sandbox", "--disable-gpu",
                               f"--user-data-dir={profile}", *args],
                              capture_output=True, text=True, timeout=120, check=True).stdout


def _rendered(page):
    path = SITE / page
    if not (SITE / "index.html").is_file():
        pytest.skip("the site is not built: mkdocs build --strict")
    dom = _Dom()
    dom.feed(_chromium("--dump-dom", path.as_uri()))
    figures = []
    for src in dom.images:
        if src.startswith("data:image/png;base64,"):
            figures.append(base64.b64decode(src.split(",", 1)[1])[:8] == PNG)
        elif not src.startswith(("http:", "https:", "data:")):
            target = (path.parent / urllib.parse.unquote(src.split("#")[0])).resolve()
            figures.append(target.is_file() and target.read_bytes()[:8] == PNG)
    return dom.headings, figures


def test_home_page_renders_with_its_figure(tmp_path):
    headings, figures = _rendered("index.html")
    assert ("h1", "jaxplate") in headings and ("h2", "Where to go next") in headings
    assert figures and all(figures)
    shot = tmp_path / "home.png"
    _chromium(f"--screenshot={shot}", "--window-size=1200,900", (SITE / "index.html").as_uri())
    import matplotlib.image

    pixels = matplotlib.image.imread(shot)[..., :3]
    assert pixels.std() > 0.05 and (pixels.reshape(-1, 3) != pixels[0, 0]).any(axis=1).mean() > 0.05


def test_api_page_renders_the_docstrings():
    headings, _ = _rendered("api/models.html")
    assert ("h1", "Plates, fluids and models") in headings
    documented = {text for tag, text in headings if tag == "h3"}
    assert {"Plate", "PotentialFlow", "Design", "build", "linear_model"} <= documented


def test_notebook_page_renders_with_its_figures():
    headings, figures = _rendered("notebooks/seed_plate.html")
    assert ("h1", "The seed plate end to end") in headings
    assert len(figures) >= 3 and all(figures)
