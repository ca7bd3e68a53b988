"""The Python code blocks of the README, CONTRIBUTING, CHANGELOG and docs/*.md run, and their links lead somewhere.

Every fenced block opened with ```python is executed in a fresh namespace, with
the repository root as working directory (the blocks use repo-relative paths
the way a reader at the root would). A block that is a sketch, not a program
(contract signatures with `...`), opens with ```python no-run instead and is
skipped; ```text, ```bash, ```json etc. are not Python. Every
```json block must parse. Relative links must name an existing file and, with
#anchor, a heading of that page.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", ROOT / "CONTRIBUTING.md", ROOT / "CHANGELOG.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^```(\S*)(.*)$")


def blocks(page: Path) -> list[tuple[int, str, str, str]]:
    """(first line number, language, fence options, source) of every fenced block."""
    out, current = [], None
    for i, line in enumerate(page.read_text().splitlines(), start=1):
        if current is None:
            m = FENCE.match(line)
            if m:
                current = (i, m.group(1), m.group(2).strip(), [])
        elif line.startswith("```"):
            out.append((current[0], current[1], current[2], "\n".join(current[3]) + "\n"))
            current = None
        else:
            current[3].append(line)
    assert current is None, f"{page.name}:{current[0]}: unclosed code block"
    return out


PYTHON_BLOCKS = [pytest.param(page, line, src, id=f"{page.name}:{line}")
                 for page in PAGES for line, lang, opts, src in blocks(page) if lang == "python" and opts != "no-run"]


def test_the_readme_example_is_among_the_blocks() -> None:
    assert any(p.name == "README.md" and "st.TaskHierarchy" in s for p, _, s in (b.values for b in PYTHON_BLOCKS))


def test_fence_options_are_known() -> None:
    for page in PAGES:
        for line, lang, opts, _ in blocks(page):
            assert opts in ("", "no-run") and (opts == "" or lang == "python"), \
                f"{page.relative_to(ROOT)}:{line}: unknown fence ```{lang} {opts}"


@pytest.mark.parametrize(("page", "line", "src"), PYTHON_BLOCKS)
def test_python_block_runs(page: Path, line: int, src: str) -> None:
    # A subprocess per block: a fresh namespace and interpreter, so no block leans on another's imports.
    # The block is padded with blank lines so a traceback's line numbers are those of the page.
    code = "\n" * line + src
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False,
                          cwd=ROOT, env=env, timeout=600)
    assert proc.returncode == 0, f"{page.relative_to(ROOT)}:{line}: the block failed\n{proc.stderr[-3000:]}"


def test_json_blocks_parse() -> None:
    for page in PAGES:
        for line, lang, _, src in blocks(page):
            if lang == "json":
                try:
                    json.loads(src)
                except json.JSONDecodeError as err:
                    pytest.fail(f"{page.relative_to(ROOT)}:{line}: {err}")


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def prose(page: Path) -> str:
    """The page without its code blocks: a '#' or '](' in code is no heading and no link."""
    return re.sub(r"^```.*?^```", "", page.read_text(), flags=re.DOTALL | re.MULTILINE)


def anchors(page: Path) -> set[str]:
    return {slug(m.group(1)) for m in re.finditer(r"^#+ (.+)$", prose(page), flags=re.MULTILINE)}


def test_relative_links_resolve() -> None:
    bad = []
    for page in PAGES:
        for target in re.findall(r"\]\(([^)\s]+)\)", prose(page)):
            if re.match(r"[a-z]+://", target):
                continue
            path, _, anchor = target.partition("#")
            dest = (page.parent / path).resolve() if path else page
            if not dest.exists() or ROOT not in dest.parents:
                bad.append(f"{page.relative_to(ROOT)}: {target} (no such file in the repository)")
            elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
                bad.append(f"{page.relative_to(ROOT)}: {target} (no heading #{anchor})")
    assert not bad, "\n".join(bad)


def _repository_files() -> list[Path]:
    """The files git tracks (what a user's clone holds)."""
    out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    return [ROOT / line for line in out.splitlines()]


def _prose_of(f: Path) -> str:
    """What a reader reads: a whole page or config, or a Python file's comments and strings (not its code)."""
    text = f.read_text(errors="replace")
    if f.suffix != ".py":
        return text
    import io
    import tokenize
    kinds = (tokenize.COMMENT, tokenize.STRING)
    return "\n".join(t.string for t in tokenize.generate_tokens(io.StringIO(text).readline) if t.type in kinds)


def test_nothing_points_outside_the_repository() -> None:
    """Every page name (``*.md``) that docs, code, configs or tests mention is a page of this repository,
    and no doc path climbs out of it: a user has nothing else."""
    files = _repository_files()
    pages = {f.name for f in files if f.suffix == ".md"}
    bad = []
    for f in files:
        if f.suffix not in (".md", ".py", ".yaml", ".toml", ".urdf", ".txt") or not f.is_file():
            continue
        text = _prose_of(f)
        # An output file a user names on the command line (--md NAME.md) is no pointer.
        for name in sorted(set(re.findall(r"(?<!--md )\b([A-Za-z0-9_-]+\.md)\b", text)) - pages):
            bad.append(f"{f.relative_to(ROOT)} names {name}, which is not in the repository")
        if f.suffix == ".md":
            for path in re.findall(r"(?<![\w.])((?:\.\./)+[\w./-]*)", text):
                if ROOT not in (f.parent / path).resolve().parents:
                    bad.append(f"{f.relative_to(ROOT)} points outside the repository: {path}")
    assert not bad, "\n".join(bad)


def test_named_repository_files_exist() -> None:
    """A script, benchmark, example or result file that docs, code or configs name is in the repository
    (CHANGELOG.md names removed ones on purpose: it is history)."""
    files = _repository_files()
    tracked = {f.relative_to(ROOT).as_posix() for f in files}
    named = re.compile(r"\b((?:scripts|benchmarks|examples|docs/results|tests/data)/[\w.-]+"
                       r"\.(?:py|json|png|gif|md|npz))\b")
    bad = []
    for f in files:
        if f.suffix not in (".md", ".py", ".yaml", ".toml") or f.name == "CHANGELOG.md" or not f.is_file():
            continue
        for path in sorted(set(named.findall(_prose_of(f))) - tracked):
            bad.append(f"{f.relative_to(ROOT)} names {path}, which is not in the repository")
    assert not bad, "\n".join(bad)


def test_every_result_file_is_cited() -> None:
    """docs/results/ holds what a page cites, nothing else: each file there is named by a page."""
    text = "\n".join(p.read_text() for p in ROOT.glob("**/*.md") if ".venv" not in p.parts and "results" not in p.parts)
    text += "\n".join(p.read_text() for p in (ROOT / "docs" / "results").glob("*.md"))
    results = ROOT / "docs" / "results"
    uncited = [p.name for p in sorted(results.iterdir()) if p.suffix != ".md" and p.name not in text]
    uncited += [p.name for p in sorted(results.glob("*.md")) if p.name not in text.replace(p.read_text(), "")]
    assert not uncited, f"docs/results files no page cites: {uncited}"
