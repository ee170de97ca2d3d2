"""The user documentation runs and says what the code says.

* Every ```python fenced block of ``README.md`` and ``docs/**/*.md`` is executed, one test
  per (file, block), each in a fresh namespace, from an empty temporary folder, with
  matplotlib's Agg backend.  A block that is deliberately not runnable (a signature, a
  script that needs arguments) is fenced as ```text instead; there are no skips, except for
  blocks that import torch / Stable-Baselines3 when the ``[rl]`` extra is missing.
* Fences use a known language, so that no Python block hides from the runner as ``py``.
* The README's relative links and images point at files that exist.

The keyword table of ``docs/environment.md`` is checked by ``tests/test_env_docs.py``; the docs
site itself by ``mkdocs build --strict`` (links, anchors, the API pages).
"""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"

if not README.is_file() or not DOCS.is_dir():  # an installed copy without the repository
    pytest.skip("README.md / docs/ not found (not a repository checkout)", allow_module_level=True)

DOC_FILES = [README, *sorted(DOCS.rglob("*.md"))]
FENCE = re.compile(r"^(?P<indent>[ \t]*)(?P<ticks>`{3,})(?P<lang>[^`\s]*)[^\n`]*$")
KNOWN_LANGUAGES = {"python", "text", "bash", "yaml", "toml"}
#: modules that only the [rl] extra brings: a snippet importing one is skipped without it
RL_MODULES = ("torch", "stable_baselines3", "optuna", "rl_zoo3")


def fenced_blocks(text: str) -> list[tuple[str, int, str]]:
    """``(language, first line number, code)`` of every fenced block, code dedented."""
    lines = text.splitlines()
    out = []
    i = 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        indent, ticks, lang = m.group("indent"), m.group("ticks"), m.group("lang")
        start = i + 1
        j = start
        while j < len(lines) and lines[j].strip() != ticks:
            j += 1
        body = [ln[len(indent) :] if ln.startswith(indent) else ln.lstrip() for ln in lines[start:j]]
        out.append((lang, start + 1, "\n".join(body) + "\n"))
        i = j + 1
    return out


def _rel(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def _python_snippets() -> list:
    params = []
    for path in DOC_FILES:
        blocks = fenced_blocks(path.read_text(encoding="utf-8"))
        python = [(line, code) for lang, line, code in blocks if lang == "python"]
        for k, (line, code) in enumerate(python):
            params.append(pytest.param(path, k, line, code, id=f"{_rel(path)}[{k}]"))
    return params


@pytest.mark.parametrize(("path", "index", "line", "code"), _python_snippets())
def test_python_snippet_runs(path: Path, index: int, line: int, code: str, tmp_path, monkeypatch):
    for mod in RL_MODULES:
        if re.search(rf"^\s*(import|from)\s+{mod}\b", code, re.MULTILINE):
            pytest.importorskip(mod)
    monkeypatch.chdir(tmp_path)
    namespace = {"__name__": f"snippet_{index}"}
    exec(compile(code, f"{_rel(path)}, block {index} (line {line})", "exec"), namespace)  # noqa: S102


def test_there_are_snippets():
    assert len(_python_snippets()) >= 5


@pytest.mark.parametrize("path", DOC_FILES, ids=_rel)
def test_fences_use_known_languages(path: Path):
    langs = [(lang, line) for lang, line, _ in fenced_blocks(path.read_text(encoding="utf-8"))]
    unknown = [(lang or "<none>", line) for lang, line in langs if lang not in KNOWN_LANGUAGES]
    assert not unknown, (
        f"{_rel(path)}: fences with languages outside {sorted(KNOWN_LANGUAGES)} at (language, line) {unknown}; "
        "runnable Python is ```python (executed by this test), anything else ```text"
    )


# ----------------------------------------------------------------- README links
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")


def test_readme_links_exist():
    text = README.read_text(encoding="utf-8")
    text = "\n".join(code_free for code_free in re.split(r"^```.*?^```", text, flags=re.DOTALL | re.MULTILINE))
    targets = [t for t in LINK.findall(text) if not re.match(r"[a-z]+:", t) and not t.startswith("#")]
    assert targets, "no relative links found in README.md"
    missing = [t for t in targets if not (ROOT / t.split("#")[0]).exists()]
    assert not missing, f"README.md links to missing files: {missing}"
