"""Execute the notebooks of `notebooks/` and store them, with outputs, in `docs/notebooks/`.

The site renders these copies as they are (mkdocs-jupyter, no execution at build
time); `notebooks/` keeps the copies without outputs that the test suite runs.
`tests/test_docs_site.py` checks that both hold the same cells. Run from the
repository root after changing a notebook: `python docs/render_notebooks.py [NAME ...]`.
"""

import os
import pathlib
import sys
import tempfile

import nbclient
import nbformat

ROOT = pathlib.Path(__file__).resolve().parents[1]
SOURCE, TARGET = ROOT / "notebooks", ROOT / "docs" / "notebooks"


def render(path):
    nb = nbformat.read(path, as_version=4)
    with tempfile.TemporaryDirectory() as scratch:
        nbclient.NotebookClient(
            nb, timeout=1200, kernel_name="python3", resources={"metadata": {"path": scratch}}
        ).execute()
    for cell in nb.cells:
        cell.get("metadata", {}).pop("execution", None)
    nbformat.write(nb, TARGET / path.name)


if __name__ == "__main__":
    os.environ["MPLBACKEND"] = "module://matplotlib_inline.backend_inline"  # figures as outputs
    TARGET.mkdir(exist_ok=True)
    names = sys.argv[1:] or [p.stem for p in sorted(SOURCE.glob("*.ipynb"))]
    for name in names:
        print("rendering", name, flush=True)
        render(SOURCE / f"{name}.ipynb")
