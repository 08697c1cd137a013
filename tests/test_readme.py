"""The README and the site's pages: every Python block runs as written, and every
quoted output block is what `jaxplate run` prints (docs/gen_quoted.py)."""

import contextlib
import io
import pathlib
import re
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PAGES = [README, *sorted((ROOT / "docs").glob("*.md"))]
BLOCKS = [(page, i, code) for page in PAGES
          for i, code in enumerate(re.findall(r"```python\n(.*?)```", page.read_text(), re.S))]

sys.path.insert(0, str(ROOT / "docs"))
import gen_quoted  # noqa: E402

sys.path.pop(0)


def test_readme_is_short_and_has_a_python_block():
    assert len(README.read_text().splitlines()) <= 250
    assert any(page == README for page, _, _ in BLOCKS)


@pytest.mark.parametrize("page, index, code", BLOCKS,
                         ids=[f"{p.stem}-{i + 1}" for p, i, _ in BLOCKS])
def test_python_block_runs(page, index, code):
    # Each block in a fresh namespace, as a reader would paste it.
    exec(compile(code, f"{page.name} python block {index + 1}", "exec"),
         {"__name__": f"{page.stem}_block_{index + 1}"})


@pytest.mark.parametrize("quote, line, same", [
    ("first divergence: 405.995 m/s", "first divergence: 405.996 m/s", True),
    ("first divergence: 405.995 m/s", "first divergence: 405.997 m/s", False),
    ("608.992     +0.23822", "608.992     -0.23822", False),       # the other member
    ("MODE 1  (1,1)", "MODE 1  (2,1)", False),                      # integers exactly
    ("max |w| = 0.0244 h", "max |w| = 0.0244 h, stable", False),
    ("lambda = 140.62", "lambda = 140.62", True),
])
def test_quoted_lines_compare_to_the_printed_digits(quote, line, same):
    assert gen_quoted.same_line(quote, line) is same


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    """`jaxplate run` on the default scene, as the README's first command runs it."""
    from jaxplate._app.cli import main

    out = tmp_path_factory.mktemp("seed-water")
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        assert main(["run", "--out", str(out), "--quiet"]) == 0
    return gen_quoted.sources(out, stdout.getvalue())


def test_quoted_output_is_what_jaxplate_run_prints(default_run):
    bad, blocks = gen_quoted.mismatches(default_run)
    assert blocks >= 3, "README.md and docs/ quote the default job"
    # Regenerate with `python docs/gen_quoted.py` when the output changes on purpose.
    assert not bad, "\n".join(bad)


def test_benchmarks_write_to_a_scratch_folder_unless_recording(monkeypatch):
    bench = ROOT / "benchmarks"
    monkeypatch.syspath_prepend(str(bench))
    import _output

    monkeypatch.setattr("sys.argv", ["bench.py", "--repeats", "3"])
    scratch = _output.output_dir()
    assert scratch.is_dir() and bench / "results" not in (scratch, *scratch.parents)
    monkeypatch.setattr("sys.argv", ["bench.py", "--record"])
    assert _output.output_dir() == bench / "results"
    # Every script takes its folder from that rule (bench_core.py has its own flag).
    for script in sorted(bench.glob("*.py")):
        if script.name in ("_output.py", "bench_core.py"):
            continue
        src = script.read_text()
        assert "output_dir()" in src and '"results"' not in src, script.name


def test_stress_count_is_the_recorded_one():
    # The README's stress claim against benchmarks/stress/results.md, which the stress
    # run writes: one table row per case, `yes` where its check held.
    readme = (ROOT / "README.md").read_text()
    claim = re.search(r"stress tests \((\d+) cases tried, none returned a wrong answer", readme)
    assert claim, "the README's stress line changed: update this test"
    groups = ("newton", "load", "fault", "bad input", "round two")
    rows = [line.split("|")[-2].strip()
            for line in (ROOT / "benchmarks/stress/results.md").read_text().splitlines()
            if line.count("|") == 6 and line.split("|")[1].strip() in groups]
    assert len(rows) == int(claim[1])
    assert rows == ["yes"] * len(rows)
