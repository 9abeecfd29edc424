"""The README tells the truth: its Python example runs, and its commands are the real ones."""

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), re.S)


def test_readme_has_the_two_commands():
    text = README.read_text(encoding="utf-8")
    assert "pip install . && flfalcon reproduce minefield" in text
    assert 'pip install ".[test]" && pytest' in text


@pytest.mark.parametrize("block", python_blocks())
def test_readme_python_example_runs(block, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # the example saves model.npz
    exec(compile(block, str(README), "exec"), {"__name__": "readme"})
    assert (tmp_path / "model.npz").exists()
    printed = capsys.readouterr().out
    assert "IF " in printed and "THEN action" in printed


def test_ci_runs_the_readme_test_command():
    ci = (README.parent / ".ci" / "run").read_text(encoding="utf-8")
    assert 'pip install ".[test]" && pytest' in ci


def test_readme_is_a_landing_page():
    text = README.read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 120, "the README is a landing page of at most 120 lines"
    assert "![" in text  # one figure
    for page in ("docs/getting-started.md", "docs/which-preset.md", "docs/reproduction.md"):
        assert f"]({page})" in text, f"the README links {page}"
