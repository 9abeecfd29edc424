"""The documentation speaks of the project: it names only files in the repository, numbers no
work stages and cites no tracker numbers; its guide's code runs; the site builds."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
#: What a reader sees: the landing page, the changelog and every text file of docs/.
TEXT_SUFFIXES = {".md", ".py", ".toml", ".txt", ".cff"}
SKIPPED_DIRS = {"_build", "_generated", "generated", "results", "__pycache__", ".jupyter_cache"}


def doc_files() -> list[Path]:
    files = [ROOT / "README.md", ROOT / "CHANGELOG.md", ROOT / "CITATION.cff"]
    for path in sorted(DOCS.rglob("*")):
        if path.suffix in TEXT_SUFFIXES and not SKIPPED_DIRS & set(path.relative_to(DOCS).parts):
            files.append(path)
    return [f for f in files if f.exists()]


def _name(path: Path) -> str:
    return str(path.relative_to(ROOT))


# Work-log words: a numbered work stage, a tracker number, the internal design notes that are
# not in the repository, and paths of the machine the project was written on.
FORBIDDEN = {
    "a numbered work stage": re.compile(r"\bsessions?\s+\d+", re.I),
    "a tracker number": re.compile(r"\b(issues?|tickets?)\s*#?\s*\d+", re.I),
    "the internal design notes (not in the repository)": re.compile(r"\bSPEC\b"),
    "a path outside the repository": re.compile(r"\.\./shared|/work/|/tmp/|/home/\w"),
}


def forbidden_hits(text: str) -> list[str]:
    hits = []
    for number, line in enumerate(text.splitlines(), 1):
        for what, pattern in FORBIDDEN.items():
            match = pattern.search(line)
            if match:
                hits.append(f"line {number}: {what}: {match.group(0)!r}")
    return hits


@pytest.mark.parametrize("path", doc_files(), ids=_name)
def test_docs_name_no_work_stage_tracker_number_or_outside_file(path):
    hits = forbidden_hits(path.read_text(encoding="utf-8"))
    assert not hits, f"{_name(path)}:\n" + "\n".join(hits)


SOURCES = sorted(p for p in (ROOT / "src" / "flfalcon").rglob("*") if p.suffix in (".py", ".toml"))


@pytest.mark.parametrize("path", SOURCES, ids=_name)
def test_docstrings_name_no_work_stage_tracker_number_or_outside_file(path):
    """The API reference is made of the docstrings: they follow the pages' rules."""
    hits = forbidden_hits(path.read_text(encoding="utf-8"))
    assert not hits, f"{_name(path)}:\n" + "\n".join(hits)


@pytest.mark.parametrize(
    "line",
    [
        "as measured in session 8",
        "Session 7's table",
        "the fix of issue 17",
        "see issue #31",
        "SPEC §2 says",
        "follows SPEC.md",
        "read ../shared/paper.txt",
        "/work/main/docs",
    ],
)
def test_the_forbidden_word_check_catches_each_kind(line):
    assert forbidden_hits(line)


@pytest.mark.parametrize(
    "line",
    ["an issue with the model file", "the spec of the env (env_spec)", "a session of 20 runs"],
)
def test_the_forbidden_word_check_lets_ordinary_words_through(line):
    assert not forbidden_hits(line)


# Relative Markdown links and repository paths in backticks must name files that exist inside
# the repository.
LINK = re.compile(r"\]\(([^)\s]+)\)")
REPO_PATH = re.compile(r"`((?:docs|src|tests|benchmarks|\.ci)/[\w./-]+)`")


def named_files(path: Path, text: str | None = None) -> list[tuple[str, Path]]:
    text = path.read_text(encoding="utf-8") if text is None else text
    named = []
    for target in LINK.findall(text):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue  # a web address, or an anchor on the same page
        file_part = target.split("#", 1)[0]
        if file_part:
            named.append((target, (path.parent / file_part).resolve()))
    for target in REPO_PATH.findall(text):
        named.append((target, (ROOT / target.rstrip(".")).resolve()))
    return named


def _drawn_at_build_time(resolved: Path) -> bool:
    """Whether ``resolved`` is a figure that ``docs/concept_figures.py`` draws during the build
    into ``docs/_generated/`` (ignored by git, so absent from a fresh checkout)."""
    if resolved.parent != DOCS / "_generated":
        return False
    sys.path.insert(0, str(DOCS))
    try:
        import concept_figures
    finally:
        sys.path.remove(str(DOCS))
    return resolved.name in concept_figures.FIGURES


@pytest.mark.parametrize("path", [p for p in doc_files() if p.suffix == ".md"], ids=_name)
def test_every_file_a_page_names_is_in_the_repository(path):
    missing = [
        target
        for target, resolved in named_files(path)
        if not resolved.is_relative_to(ROOT)
        or not (resolved.exists() or _drawn_at_build_time(resolved))
    ]
    assert not missing, f"{_name(path)} names files that are not in the repository: {missing}"


def test_the_file_check_catches_a_missing_and_an_outside_file():
    text = "[a](no-such-page.md) [b](../../shared/SPEC.md) `docs/no_such_script.py` [c](#here)"
    named = named_files(DOCS / "index.md", text)
    assert len(named) == 3
    assert all(not r.is_relative_to(ROOT) or not r.exists() for _, r in named)


# The user guide's Python runs: its pages are executed notebooks (MyST-NB), so a bare
# ```python fence, which nothing would run, is not allowed there.
GUIDE_PAGES = sorted((DOCS / "guide").glob("*.md")) + sorted((DOCS / "tutorials").glob("*.md"))


@pytest.mark.parametrize("path", GUIDE_PAGES, ids=_name)
def test_guide_and_tutorial_python_is_executed(path):
    text = path.read_text(encoding="utf-8")
    bare = re.findall(r"^```(?:python|py)\s*$", text, re.M)
    assert not bare, f"{_name(path)} has {len(bare)} ```python block(s) the build does not run"
    if "```{code-cell}" in text:
        assert text.startswith("---") and "kernelspec" in text.split("---")[1], (
            f"{_name(path)} has code cells but no notebook header, so they would not run"
        )


# Every `flfalcon ...` command the pages show parses: a renamed or removed option fails here.
COMMAND = re.compile(r"^\s*(?:\$ )?flfalcon ([a-z].*?)\s*(?:#.*)?$", re.M)


def shown_commands() -> list[tuple[str, str]]:
    commands = []
    for path in doc_files():
        if path.suffix != ".md":
            continue
        text = path.read_text(encoding="utf-8")
        for block in re.findall(r"```(?:sh|bash|console|shell)\n(.*?)```", text, re.S):
            block = re.sub(r"\\\n\s*", " ", block)  # a command continued on the next line
            for match in COMMAND.finditer(block):
                commands.append((_name(path), match.group(1)))
    return commands


@pytest.mark.parametrize(("page", "command"), shown_commands())
def test_shown_commands_parse(page, command):
    import shlex

    from flfalcon.cli import build_parser

    args = shlex.split(command)
    if any(a in ("|", ">", "&&") for a in args):
        args = args[: min(args.index(a) for a in ("|", ">", "&&") if a in args)]
    try:
        build_parser().parse_args(args)
    except SystemExit as exit:
        pytest.fail(f"{page}: `flfalcon {command}` does not parse (exit {exit.code})")


@pytest.mark.skipif(shutil.which("sphinx-build") is None, reason="needs the [docs] extra")
@pytest.mark.skipif(
    not (DOCS / "conf.py").exists() or "FLFALCON_DOCS_BUILD" not in __import__("os").environ,
    reason="the site build runs in .ci/run; set FLFALCON_DOCS_BUILD=1 to run it here",
)
def test_the_site_builds_without_warnings(tmp_path):
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "sphinx",
            "-W",
            "--keep-going",
            "-q",
            "-b",
            "html",
            str(DOCS),
            str(tmp_path / "html"),
        ],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stderr[-4000:]


# The API reference documents every module that holds public names. Compiled internals and
# drawing helpers are documented where they are used.
INTERNAL_MODULES = {
    "flfalcon",
    "flfalcon.agents",
    "flfalcon.art",
    "flfalcon.rules",
    "flfalcon.experiments",
    "flfalcon.agents.falcon_step",
    "flfalcon.art.kernels",
    "flfalcon.envs.grid",
    "flfalcon.envs.rendering",
}


def test_the_api_reference_lists_every_module():
    listed = set(
        re.findall(r"^\s+(flfalcon[\w.]*)\s*$", (DOCS / "api" / "index.md").read_text(), re.M)
    )
    modules = set()
    for path in (ROOT / "src" / "flfalcon").rglob("*.py"):
        parts = path.relative_to(ROOT / "src").with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        if not any(p.startswith("_") and p != "__init__" for p in parts):
            modules.add(name)
    missing = sorted(modules - listed - INTERNAL_MODULES)
    assert not missing, f"docs/api/index.md does not list {missing}"
    assert not listed - modules, (
        f"docs/api/index.md lists modules that do not exist: {sorted(listed - modules)}"
    )


def test_the_executed_pages_leave_no_files_beside_them():
    """The notebooks run in a temporary directory: nothing they write lands in docs/."""
    stray = [
        str(p.relative_to(ROOT))
        for folder in ("guide", "tutorials")
        for p in (DOCS / folder).iterdir()
        if p.suffix != ".md"
    ]
    assert not stray, f"files beside the executed pages: {stray}"


def test_every_page_is_in_the_site_s_table_of_contents():
    """A page outside every toctree fails the site build (-W): name it in docs/index.md."""
    index = (DOCS / "index.md").read_text(encoding="utf-8")
    entries = set()
    for block in re.findall(r"```\{toctree\}\n(.*?)```", index, re.S):
        entries |= {line.strip() for line in block.splitlines() if line.strip()[:1].isalnum()}
    pages = {
        str(p.relative_to(DOCS).with_suffix(""))
        for p in DOCS.rglob("*.md")
        if not {"figures", "results", "experiments", "_build", "api"}
        & set(p.relative_to(DOCS).parts)
    } - {"index"}
    assert not pages - entries, f"pages no toctree lists: {sorted(pages - entries)}"
