"""Every Python code block of the README runs as written."""

import pathlib
import re

import pytest

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)


def test_readme_has_python_blocks():
    assert len(BLOCKS) >= 2


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_readme_python_block_runs(index):
    # Each block in a fresh namespace, as a reader would paste it.
    code = compile(BLOCKS[index], f"README.md python block {index + 1}", "exec")
    exec(code, {"__name__": f"readme_block_{index + 1}"})


def test_benchmarks_write_to_a_scratch_folder_unless_recording(monkeypatch):
    bench = README.parent / "benchmarks"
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
