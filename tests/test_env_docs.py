"""The keyword tables of the env docstring and docs/environment.md agree with their single source.

The source is the ``metadata`` of the :class:`EnvConfig` fields (unit, meaning) and their
defaults, collected by :func:`keyword_docs` (plus ``render_mode``).  Regenerate a table
with ``python -c "from piezohyd_gym.envs.config import keyword_table; print(keyword_table())"``.
"""

from __future__ import annotations

import ast
import inspect
from dataclasses import fields
from pathlib import Path

import pytest

from piezohyd_gym.envs import PiezoHydraulicEnv
from piezohyd_gym.envs.config import EnvConfig, format_default, keyword_docs, keyword_table

KEYWORD_PAGE = Path(__file__).resolve().parents[1] / "docs" / "environment.md"
HEADER = "| keyword | default | unit | meaning |"


def _parse_table(text: str, where: str) -> list[tuple[str, str, str, str]]:
    """Rows ``(keyword, default, unit, meaning)`` of the keyword table in ``text``."""
    lines = [ln.strip() for ln in text.splitlines()]
    starts = [i for i, ln in enumerate(lines) if ln == HEADER]
    assert len(starts) == 1, f"{where}: expected one keyword table with header {HEADER!r}, found {len(starts)}"
    rows = []
    for ln in lines[starts[0] + 2 :]:
        if not ln.startswith("|"):
            break
        cells = [c.strip() for c in ln.strip("|").split(" | ")]
        assert len(cells) == 4, f"{where}: row {ln!r} has {len(cells)} cells, not 4"
        name, default, unit, doc = cells
        assert name.startswith("`") and name.endswith("`"), f"{where}: keyword cell {name!r} not in backticks"
        assert default.startswith("`") and default.endswith("`"), f"{where}: default cell {default!r} not in backticks"
        rows.append((name[1:-1], default[1:-1], unit, doc))
    return rows


def _check(rows: list[tuple[str, str, str, str]], where: str) -> None:
    source = keyword_docs()
    names = [r[0] for r in rows]
    expected = [k.name for k in source]
    missing = [n for n in expected if n not in names]
    extra = [n for n in names if n not in expected]
    assert not missing and not extra, f"{where}: missing rows {missing}, extra rows {extra}"
    assert names == expected, f"{where}: rows out of order: {names}"
    for (name, default, unit, doc), k in zip(rows, source):
        value = ast.literal_eval(default)
        assert type(value) is type(k.default) and value == k.default, (
            f"{where}: default of {name!r} is {default}, the config says {format_default(k.default)}"
        )
        assert unit == k.unit, f"{where}: unit of {name!r} is {unit!r}, the config says {k.unit!r}"
        assert doc == k.doc, f"{where}: meaning of {name!r} is {doc!r}, the config says {k.doc!r}"


def test_every_config_field_is_documented():
    for f in fields(EnvConfig):
        assert f.metadata.get("unit") and f.metadata.get("doc"), f"EnvConfig.{f.name} lacks unit/doc metadata"
        assert "|" not in f.metadata["doc"] + f.metadata["unit"], f"EnvConfig.{f.name}: '|' breaks the tables"
    names = [k.name for k in keyword_docs()]
    assert names == [*EnvConfig.field_names(), "render_mode"]


def test_defaults_round_trip_through_the_table_format():
    for k in keyword_docs():
        v = ast.literal_eval(format_default(k.default))
        assert type(v) is type(k.default) and v == k.default, k.name
    assert format_default(2e-5) == "2e-5" and format_default(690e3) == "690e3" and format_default(5e6) == "5e6"


def test_generated_table_parses_back():
    _check(_parse_table(keyword_table(), "keyword_table()"), "keyword_table()")


def test_env_docstring_keyword_table_matches_config():
    doc = inspect.getdoc(PiezoHydraulicEnv)
    assert doc is not None
    for section in (
        "## Description",
        "## Action Space",
        "## Observation Space",
        "## Rewards",
        "## Starting State",
        "## Episode End",
        "## Information",
        "## Invalid input",
        "## Arguments",
        "## Version History",
    ):
        assert section in doc, f"docstring lacks {section!r}"
    _check(_parse_table(doc, "PiezoHydraulicEnv docstring"), "PiezoHydraulicEnv docstring")


def test_docs_keyword_table_matches_config():
    if not KEYWORD_PAGE.is_file():  # an installed copy without the repository
        pytest.skip("docs/environment.md not found")
    _check(_parse_table(KEYWORD_PAGE.read_text(encoding="utf-8"), "docs/environment.md"), "docs/environment.md")
