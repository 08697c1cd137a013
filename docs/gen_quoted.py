"""The quoted output of the README and the site, generated from `jaxplate run`.

A quoted block is a `text` code block preceded by a marker naming what it quotes:

    <!-- quoted: jaxplate run, stdout lines 1-16 -->
    <!-- quoted: jaxplate run, flutter_summary.txt lines 3-25 -->

(the printed summary, or a file the run writes, 1-based inclusive lines).
`python docs/gen_quoted.py` (from the repository root) runs `jaxplate run` on the
default scene in a scratch folder and rewrites every such block in README.md and
docs/*.md; `tests/test_readme.py` runs the same job and checks every block with
`mismatches`.
"""

import pathlib
import re
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BLOCK = re.compile(
    r"(<!-- quoted: jaxplate run, (?P<source>\S+) lines (?P<first>\d+)-(?P<last>\d+) -->\n"
    r"```text\n)(?P<body>.*?)(?P<end>```)", re.S)
NUMBER = re.compile(r"[-+]?\d+(?:\.(\d+))?(?:[eE]([-+]?\d+))?")


def sources(out_dir, stdout):
    """What a block may quote: the printed summary and the text files of the run."""
    found = {"stdout": stdout.splitlines()}
    for path in pathlib.Path(out_dir).glob("*.txt"):
        found[path.name] = path.read_text().splitlines()
    return found


def quoted(match, found):
    """The lines a block's marker names, or None if its source is not there."""
    lines = found.get(match["source"])
    first, last = int(match["first"]), int(match["last"])
    return None if lines is None else lines[first - 1:last]


def same_line(quote, line):
    """Equal text, integers equal, and each decimal number within one unit of its last
    printed digit (the rounding of the same value on another machine)."""
    if NUMBER.sub("#", quote).rstrip() != NUMBER.sub("#", line).rstrip():
        return False
    for q, o in zip(NUMBER.finditer(quote), NUMBER.finditer(line)):
        if q[1] is None and q[2] is None:
            if q[0].lstrip("+") != o[0].lstrip("+"):
                return False
        else:
            unit = 10.0 ** (-len(q[1] or "") + int(q[2] or 0))
            if abs(float(q[0]) - float(o[0])) > unit * (1 + 1e-9):
                return False
    return True


def mismatches(found, pages=PAGES):
    """Every quoted line that differs from the run's output: 'page: quoted | output'."""
    bad, blocks = [], 0
    for page in pages:
        for match in BLOCK.finditer(page.read_text()):
            blocks += 1
            want = quoted(match, found)
            lines = match["body"].splitlines()
            if want is None or len(want) != len(lines):
                bad.append(f"{page.name}: block of {match['source']} has {len(lines)} lines, "
                           f"the run gives {None if want is None else len(want)}")
                continue
            bad += [f"{page.name}: {q!r} | {o!r}" for q, o in zip(lines, want)
                    if not same_line(q, o)]
    return bad, blocks


def rewrite(found, pages=PAGES):
    for page in pages:
        text = page.read_text()
        new = BLOCK.sub(lambda m: m[1] + "".join(f"{s}\n" for s in quoted(m, found)) + m["end"],
                        text)
        if new != text:
            page.write_text(new)
            print("rewrote", page.relative_to(ROOT))


if __name__ == "__main__":
    with tempfile.TemporaryDirectory() as out:
        run = subprocess.run([sys.executable, "-m", "jaxplate", "run", "--out", out, "--quiet"],
                             capture_output=True, text=True, check=True, cwd=ROOT)
        rewrite(sources(out, run.stdout))
