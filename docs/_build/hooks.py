"""MkDocs hooks for the docs build (mkdocs.yml ``hooks:``)."""

from __future__ import annotations

import re

# GitHub renders the Markdown inside a raw <details> block; Python-Markdown leaves it raw unless the
# element asks for it (md_in_html). The generated block of results.md is written for GitHub and is
# not edited by hand, so the site adds the attribute when it reads the page.
_DETAILS = re.compile(r"<details>")


def on_page_markdown(markdown: str, **kwargs) -> str:
    return _DETAILS.sub('<details markdown="1">', markdown)
