"""The documentation against the code: the site builds with warnings as errors, every page is in the
navigation, the benchmarks page holds the output of its commands, the README stays a user's README, and
no doc, docstring or comment tells the project's history (that is the CHANGELOG's and git's job).
"""

from __future__ import annotations

import ast
import importlib.util
import io
import re
import shlex
import subprocess
import sys
import tokenize
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def _load(name: str):
    """The script ``docs/<name>.py`` as a module."""
    spec = importlib.util.spec_from_file_location(f"docs_{name}", DOCS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _nav_pages() -> list[str]:
    """The pages named in ``mkdocs.yml``'s nav (``- Title: page.md`` lines)."""
    text = (ROOT / "mkdocs.yml").read_text()
    nav = text[text.index("\nnav:"):].split("\n", 1)[1]
    return re.findall(r"^\s+- [^:]+: (\S+\.md)\s*$", nav.split("\n\n")[0].split("\nmarkdown_extensions")[0], re.M)


def test_every_page_is_in_the_nav_and_every_nav_entry_exists():
    pages = _nav_pages()
    assert pages and pages[0] == "index.md"
    assert sorted(pages) == sorted(p.name for p in DOCS.glob("*.md"))


@pytest.mark.skipif(importlib.util.find_spec("mkdocs") is None or importlib.util.find_spec("mkdocstrings") is None,
                    reason="needs the extra docs (mkdocs, mkdocstrings)")
def test_the_docs_build_with_warnings_as_errors(tmp_path):
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
                          cwd=ROOT, capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-4000:]
    assert "nurbs_env.problem.PathProblem" in (tmp_path / "site" / "api" / "index.html").read_text()
    assert "## 0.1.0" not in (tmp_path / "site" / "changelog" / "index.html").read_text()  # rendered, not raw
    assert "0.1.0" in (tmp_path / "site" / "changelog" / "index.html").read_text()


def test_the_changelog_page_shows_the_changelog():
    hooks = _load("hooks")

    class File:
        src_path = "changelog.md"

    class Page:
        file = File()

    assert hooks.on_page_markdown("stub", Page(), None, None) == (ROOT / "CHANGELOG.md").read_text()
    File.src_path = "index.md"
    assert hooks.on_page_markdown("text", Page(), None, None) == "text"


def test_the_changelog_has_an_unreleased_section_for_this_version():
    import nurbs_env

    text = (ROOT / "CHANGELOG.md").read_text()
    assert re.search(rf"^## {re.escape(nurbs_env.__version__)}\b", text, re.M)
    assert "### Objective" in text


def test_the_benchmarks_page_holds_its_commands_output():
    page = _load("benchmarks")
    from nurbs_env.cli import build_parser

    blocks = page.blocks(page.PAGE.read_text())
    assert {"kinematics", "problem", "env", "optimizers"} <= {shlex.split(c)[2] for c, _ in blocks}
    for command, output in blocks:
        argv = shlex.split(command)
        assert argv[:2] == ["nurbs-env", "bench"], command
        build_parser().parse_args(argv[1:])  # a command the CLI takes
        lines = output.splitlines()
        assert lines[0].startswith("== "), (command, lines[:2])
        keys = [line.split(":", 1)[0] for line in lines[1:6]]
        assert keys == ["machine", "cpu", "threads", "date", "versions"], (command, lines[:6])


def test_the_readme_is_short_and_cites_this_version():
    import nurbs_env

    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 160
    for needed in ("bash install.sh && .venv/bin/nurbs-env reproduce --out results/paper",
                   "bash install.sh && .venv/bin/python -m pytest -q", "CITATION.cff", "docs/index.md"):
        assert needed in text
    assert f"version = {{{nurbs_env.__version__}}}" in text
    assert f"\nversion: {nurbs_env.__version__}\n" in (ROOT / "CITATION.cff").read_text()
    for link in re.findall(r"\]\(((?:docs/)?[\w./-]+\.(?:md|cff))\)", text) + ["LICENSE"]:
        assert (ROOT / link).is_file(), link


# ---------------------------------------------------------------------------- no history in docs or code
HISTORY = [
    (re.compile(r"\b[Ss]ession[- ]\d|\b[Ss]essions \d|\b(?:this|that|an earlier|a previous|the previous) session\b"),
     "a work session"),
    (re.compile(r"\bwork periods?\b", re.I), "a work period"),
    (re.compile(r"\b[Ii]ssues? #?\d+|\bissue's\b|#\d{2,}\b"), "an issue number"),
    (re.compile(r"(?<![\w.\-])(?=[0-9a-f]*[a-f])(?=[0-9a-f]*\d)[0-9a-f]{7,40}(?![\w.\-])"), "a commit hash"),
    (re.compile(r"(?:\bat|\(|,|\bin) (?:[01]?\d|2[0-3]):[0-5]\d\b|\b(?:[01]?\d|2[0-3]):[0-5]\d-(?:[01]?\d|2[0-3]):[0-5]\d\b"),
     "a time of day"),
]


def _docstrings_and_comments(path: Path) -> list[tuple[int, str]]:
    """(line, text) of every docstring and comment of a Python file."""
    source = path.read_text()
    found = [(tok.start[0], tok.string) for tok in tokenize.generate_tokens(io.StringIO(source).readline)
             if tok.type == tokenize.COMMENT]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            doc = ast.get_docstring(node, clean=False)
            if doc:
                found.append((node.body[0].lineno, doc))
    return found


def _texts():
    for path in [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]:
        yield path, [(i + 1, line) for i, line in enumerate(path.read_text().splitlines())
                     if not line.startswith("date: ")]  # the benchmarks' own date line
    for folder in ("nurbs_env", "optimizers", "examples", "tests", "docs"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            yield path, _docstrings_and_comments(path)


def test_no_doc_docstring_or_comment_tells_the_projects_history():
    hits = []
    for path, pieces in _texts():
        for line, text in pieces:
            for pattern, what in HISTORY:
                for match in pattern.finditer(text):
                    hits.append(f"{path.relative_to(ROOT)}:{line}: {what}: {match.group(0)!r}")
    assert not hits, "\n".join(hits)
