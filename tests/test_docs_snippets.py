"""The user documentation runs and says what the code says.

* Every ```python fenced block of ``README.md`` and ``docs/**/*.md`` is executed, one test
  per (file, block), each in a fresh namespace, from an empty temporary folder, with
  matplotlib's Agg backend.  A block that is deliberately not runnable (a signature, a
  script that needs arguments) is fenced as ```text instead; there are no skips, except for
  blocks that import torch / Stable-Baselines3 when the ``[rl]`` extra is missing.
* Fences use a known language, so that no Python block hides from the runner as ``py``.
* The keyword table of ``docs/environment.md`` matches its single source, the field
  metadata of :class:`~piezohyd_gym.envs.config.EnvConfig` (as ``keyword_table()`` prints it).
* The README's relative links and images point at files that exist.

The docs site itself is checked by ``mkdocs build --strict`` (links, anchors, the API pages).
"""

from __future__ import annotations

import ast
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


# ----------------------------------------------------------------- the keyword table
KEYWORD_PAGE = DOCS / "environment.md"
HEADER = "| keyword | default | unit | meaning |"


def _keyword_rows(text: str) -> list[tuple[str, str, str, str]]:
    lines = [ln.strip() for ln in text.splitlines()]
    starts = [i for i, ln in enumerate(lines) if ln == HEADER]
    assert len(starts) == 1, f"{_rel(KEYWORD_PAGE)}: expected one keyword table {HEADER!r}, found {len(starts)}"
    rows = []
    for ln in lines[starts[0] + 2 :]:
        if not ln.startswith("|"):
            break
        cells = [c.strip() for c in ln.strip("|").split(" | ")]
        assert len(cells) == 4, f"row {ln!r} has {len(cells)} cells, not 4"
        name, default, unit, doc = cells
        assert name.startswith("`") and name.endswith("`"), f"keyword cell {name!r} not in backticks"
        assert default.startswith("`") and default.endswith("`"), f"default cell {default!r} not in backticks"
        rows.append((name[1:-1], default[1:-1], unit, doc))
    return rows


def test_docs_keyword_table_matches_config():
    from piezohyd_gym.envs.config import format_default, keyword_docs, keyword_table

    rows = _keyword_rows(KEYWORD_PAGE.read_text(encoding="utf-8"))
    source = keyword_docs()
    names, expected = [r[0] for r in rows], [k.name for k in source]
    missing = [n for n in expected if n not in names]
    extra = [n for n in names if n not in expected]
    hint = 'regenerate it with python -c "from piezohyd_gym.envs.config import keyword_table; print(keyword_table())"'
    assert not missing and not extra, f"{_rel(KEYWORD_PAGE)}: missing rows {missing}, extra rows {extra}; {hint}"
    assert names == expected, f"{_rel(KEYWORD_PAGE)}: rows out of order: {names}; {hint}"
    for (name, default, unit, doc), k in zip(rows, source, strict=True):
        value = ast.literal_eval(default)
        assert type(value) is type(k.default) and value == k.default, (
            f"default of {name!r} is {default}, the config says {format_default(k.default)}; {hint}"
        )
        assert unit == k.unit, f"unit of {name!r} is {unit!r}, the config says {k.unit!r}; {hint}"
        assert doc == k.doc, f"meaning of {name!r} is {doc!r}, the config says {k.doc!r}; {hint}"
    assert _keyword_rows(keyword_table()) == rows


# ----------------------------------------------------------------- README links
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")


def test_readme_links_exist():
    text = README.read_text(encoding="utf-8")
    text = "\n".join(code_free for code_free in re.split(r"^```.*?^```", text, flags=re.DOTALL | re.MULTILINE))
    targets = [t for t in LINK.findall(text) if not re.match(r"[a-z]+:", t) and not t.startswith("#")]
    assert targets, "no relative links found in README.md"
    missing = [t for t in targets if not (ROOT / t.split("#")[0]).exists()]
    assert not missing, f"README.md links to missing files: {missing}"
