"""mkdocs hooks of this documentation (``hooks:`` in ``mkdocs.yml``).

The changelog page shows the repository's ``CHANGELOG.md``, so the changelog is written once.
"""

from __future__ import annotations

from pathlib import Path

CHANGELOG = Path(__file__).resolve().parents[1] / "CHANGELOG.md"


def on_page_markdown(markdown: str, page, config, files) -> str:
    """The Markdown of ``page``: ``CHANGELOG.md``'s for ``changelog.md``, else unchanged."""
    if Path(page.file.src_path).as_posix() == "changelog.md":
        return CHANGELOG.read_text(encoding="utf-8")
    return markdown
