"""Every ```python block in docs/*.md runs, page by page, so the docs never rot."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parent.parent / "docs"
BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)
PAGES = sorted(p for p in DOCS.glob("*.md") if BLOCK.search(p.read_text()))


def test_docs_have_examples() -> None:
    assert PAGES, "no executable examples found in docs/"


@pytest.mark.parametrize("page", PAGES, ids=[p.stem for p in PAGES])
def test_doc_examples_run(page: Path, tmp_path: Path) -> None:
    namespace: dict = {"__name__": f"docs_{page.stem}"}
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        for i, block in enumerate(BLOCK.findall(page.read_text())):
            code = compile(block, f"{page.name}[block {i}]", "exec")
            exec(code, namespace)  # noqa: S102 - executing our own docs is the point
    finally:
        os.chdir(cwd)
