"""The documentation cannot drift from the code: every relative link and image of
README.md and docs/ resolves, every `crjax ...` command line quoted there parses with
the CLI's own parser, every Python snippet runs, and the site builds (`make docs`)."""
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md"] + sorted((ROOT / "docs").rglob("*.md"))
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
FENCE = re.compile(r"^```([^\n`]*)\n(.*?)^```\s*$", re.M | re.S)
SHELL = {"sh", "bash", "console", "shell"}
# what may stand before `crjax` on a quoted command line
PREFIX = re.compile(r"^(?:\$\s+)?(?:nice -n \d+\s+)?(?:\.venv/bin/|(?:\.venv/bin/)?python3? -m )?")


def _rel(p: Path) -> str:
    return str(p.relative_to(ROOT))


def _blocks(page: Path, kinds: set[str]) -> list[str]:
    return [m.group(2) for m in FENCE.finditer(page.read_text())
            if m.group(1).strip().split(" ")[0] in kinds]


def _prose(page: Path) -> str:
    """The page without its fenced code blocks (links in code are not links)."""
    return FENCE.sub("", page.read_text())


def test_the_pages_exist():
    names = {p.name for p in PAGES}
    for page in ("index.md", "getting-started.md", "scenes.md", "simulator.md", "training.md",
                 "evaluation.md", "cluster.md", "speed.md", "dataset-format.md",
                 "architecture.md"):
        assert page in names, page


@pytest.mark.parametrize("page", PAGES, ids=_rel)
def test_every_relative_link_and_image_resolves(page):
    bad = []
    for target in LINK.findall(_prose(page)):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
            continue  # a URL, mailto:, or an anchor of the page itself
        path = target.split("#")[0]
        if not (page.parent / path).exists():
            bad.append(target)
    assert not bad, f"{_rel(page)}: links that resolve to nothing: {bad}"


def command_lines(text: str) -> list[list[str]]:
    """The `crjax` command lines of a shell block's text, as argv lists without the
    program: continuation lines joined, comments dropped, and a `$ `, `nice -n N`,
    `.venv/bin/` or `python -m` before the program allowed."""
    joined = re.sub(r"\\\n\s*", " ", text)
    out = []
    for line in joined.splitlines():
        line = PREFIX.sub("", line.strip())
        if line.startswith("crjax ") or line == "crjax":
            out.append(shlex.split(line, comments=True)[1:])
    return out


def test_command_lines_are_found_as_written():
    text = ("$ crjax data out/d --train 2\n.venv/bin/crjax eval --workdir R \\\n"
            "    --data D   # the test split\npython -m crjax stats D\nmake test\n")
    assert command_lines(text) == [["data", "out/d", "--train", "2"],
                                   ["eval", "--workdir", "R", "--data", "D"],
                                   ["stats", "D"]]


@pytest.mark.parametrize("page", PAGES, ids=_rel)
def test_every_quoted_command_line_parses(page, capsys):
    from crjax.cli import build_parser

    parser = build_parser()
    for block in _blocks(page, SHELL):
        for argv in command_lines(block):
            if argv[:1] == ["bench"] or argv[-1:] in (["--help"], ["-h"]):
                continue  # bench takes its own arguments; --help exits by design
            try:
                parser.parse_args(argv)
            except SystemExit:
                pytest.fail(f"{_rel(page)}: `crjax {shlex.join(argv)}` does not parse: "
                            f"{capsys.readouterr().err.strip()}")


SNIPPET_PAGES = [p for p in PAGES if _blocks(p, {"python"})]


@pytest.mark.parametrize("page", SNIPPET_PAGES, ids=_rel)
def test_every_python_snippet_runs(page, tmp_path):
    """The page's python blocks in order, in one namespace, in a fresh interpreter, from
    an empty directory."""
    blocks = _blocks(page, {"python"})
    script = ["import sys", "ns = {}"]
    for i, code in enumerate(blocks):
        script += [f"print('block {i + 1} of {len(blocks)}', flush=True)",
                   f"exec(compile({code!r}, {f'{_rel(page)} python block {i + 1}'!r}, 'exec'), ns)"]
    env = dict(os.environ, MPLBACKEND="Agg",  # the tests' compilation cache (conftest)
               JAX_COMPILATION_CACHE_DIR=str(ROOT / ".cache" / "jax"),
               JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0.5")
    r = subprocess.run([sys.executable, "-c", "\n".join(script)], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, f"{_rel(page)}:\n{r.stdout[-2000:]}\n{r.stderr[-4000:]}"


def test_the_site_builds_without_warnings(tmp_path):
    # not --quiet: it hides the warnings that --strict counts
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict",
                        "--site-dir", str(tmp_path / "site")], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-4000:]
    assert "WARNING" not in r.stderr, r.stderr[-4000:]
    for page in ("index.html", "getting-started/index.html", "api/sim/index.html"):
        assert (tmp_path / "site" / page).is_file(), page
    api = (tmp_path / "site" / "api" / "sim" / "index.html").read_text()
    assert "crjax.sim.walk.rollout" in api  # the reference is made from the docstrings
