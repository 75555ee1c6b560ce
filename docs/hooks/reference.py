"""MkDocs hook: the configuration reference page, generated from the schema at build time.

The page ``reference/configuration.md`` exists only in the built site (never in the
repository), made by :func:`vsasfm.sim.reference.reference_markdown`, the function that
``vsasfm config --list --markdown`` prints: the reference cannot drift from
``vsasfm.sim.config.SCHEMA`` (``tests/test_reference.py`` checks this hook's page is that
output and that no stale copy sits in ``docs/``).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

PAGE = "reference/configuration.md"
#: The checkout's sources: the site documents this tree, whatever vsasfm is installed.
SRC = Path(__file__).resolve().parents[2] / "src"


def page_content() -> str:
    if str(SRC) not in sys.path:
        sys.path.insert(0, str(SRC))
    from vsasfm.sim.reference import reference_markdown

    return reference_markdown()


def on_files(files: Any, config: Any) -> Any:
    from mkdocs.structure.files import File

    files.append(File.generated(config, PAGE, content=page_content()))
    return files
