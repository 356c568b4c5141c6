"""Every example and every code block of the docs runs as written.

* ``docs/examples/*.py`` run as scripts (and must print something); ``docs/examples/test_*.py``
  are test files of the kind a user writes: they run in their own pytest, outside ``tests/``, so
  they get the plugin's fixtures and no conftest.
* Every ```python block of ``docs/*.md`` runs; the blocks of one page share one namespace, in
  order, as a reader pastes them. A block that cannot run here (it needs a GPU, the network, a
  model, hours, or is a signature rather than code) is marked on the line before its fence with
  an HTML comment, invisible on the rendered page:

      <!-- docs-test: skip (needs a GPU) -->

  Such a block is not run; a page must keep at least one block that runs. The ``test_*``
  functions a block defines are called, with the pytest plugin's fixtures by name.
"""

import inspect
import re
import runpy
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parent.parent
EXAMPLES = sorted(p for p in (ROOT / "docs" / "examples").glob("*.py") if not p.name.startswith("test_"))
EXAMPLE_TESTS = sorted((ROOT / "docs" / "examples").glob("test_*.py"))
SKIP = re.compile(r"<!--\s*docs-test:\s*skip\s*\((?P<reason>[^)]*)\)\s*-->")
FENCE = re.compile(r"^```python[^\n]*\n(?P<code>.*?)^```", re.MULTILINE | re.DOTALL)


def doc_blocks(page: Path) -> list[tuple[int, str, str]]:
    """``(number, code, skip reason or "")`` of each ```python block of ``page``."""
    text = page.read_text(encoding="utf-8")
    blocks = []
    for number, found in enumerate(FENCE.finditer(text), start=1):
        before = text[: found.start()].rstrip().rsplit("\n", 1)[-1]
        marker = SKIP.search(before)
        reason = marker.group("reason") if marker else ""
        blocks.append((number, found.group("code"), reason))
    return blocks


PAGES = [page for page in sorted((ROOT / "docs").glob("*.md")) if doc_blocks(page)]


@pytest.mark.parametrize("example", EXAMPLES, ids=lambda p: p.name)
def test_example_runs(example, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    runpy.run_path(str(example), run_name="__main__")
    assert capsys.readouterr().out


@pytest.mark.parametrize("example", EXAMPLE_TESTS, ids=lambda p: p.name)
def test_example_test_file_passes_with_only_the_plugin(example, tmp_path):
    command = [
        sys.executable,
        "-m",
        "pytest",
        str(example),
        "-q",
        "-p",
        "no:cacheprovider",
        "--rootdir",
        str(tmp_path),
    ]
    done = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_doc_code_blocks_run(page, tmp_path, monkeypatch, request):
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, object] = {"__name__": f"docs.{page.stem}"}
    skipped, called = [], set()
    for number, code, reason in doc_blocks(page):
        if reason:
            skipped.append(f"block {number}: {reason}")
            continue
        exec(compile(code, f"{page.name} block {number}", "exec"), namespace)
        for name, value in list(namespace.items()):
            if name.startswith("test_") and inspect.isfunction(value) and name not in called:
                called.add(name)  # the plugin's fixtures, as pytest would hand them
                value(**{arg: request.getfixturevalue(arg) for arg in inspect.signature(value).parameters})
    # A page whose every block is marked skip would test nothing: use a text or bash fence there.
    assert len(skipped) < len(doc_blocks(page)), f"{page.name}: every python block is skipped ({skipped})"


def test_the_push_skill_on_the_skills_page_is_skills_push():
    block = next(code for _, code, _ in doc_blocks(ROOT / "docs" / "skills.md") if "class Push" in code)
    assert block.strip() in (ROOT / "skills" / "push.py").read_text(encoding="utf-8")
