"""The documentation site's nav (mkdocs.yml) and the pages in docs/ agree.

`mkdocs build --strict` in CI catches the same, but only after installing the docs extra and building
every page; this runs in milliseconds with the tests.
"""

from __future__ import annotations

from pathlib import Path

import pytest

yaml = pytest.importorskip("yaml", reason="PyYAML comes with the rl extra (and with mkdocs)")

ROOT = Path(__file__).resolve().parents[1]


class _TolerantLoader(yaml.SafeLoader):
    """SafeLoader that reads MkDocs' own tags (!ENV, !relative, !!python/name: for Material's emoji
    options) as plain values instead of refusing the file: the nav never uses them."""


def _any_tag(loader, suffix, node):
    if isinstance(node, yaml.ScalarNode):
        return loader.construct_scalar(node)
    if isinstance(node, yaml.SequenceNode):
        return loader.construct_sequence(node)
    return loader.construct_mapping(node)


_TolerantLoader.add_multi_constructor("!", _any_tag)
_TolerantLoader.add_multi_constructor("tag:yaml.org,2002:python/", _any_tag)


def _config() -> dict:
    return yaml.load((ROOT / "mkdocs.yml").read_text(), Loader=_TolerantLoader)


def _nav_files(entries) -> list[str]:
    """Every page of a MkDocs nav: entries are "page.md", {"Title": "page.md"} or {"Section": [...]}."""
    out = []
    for entry in entries:
        if isinstance(entry, str):
            out.append(entry)
        elif isinstance(entry, dict):
            for value in entry.values():
                out += _nav_files(value) if isinstance(value, list) else [value]
    return [page for page in out if "://" not in page]  # an external link is no file


def _docs_dir() -> Path:
    return ROOT / _config().get("docs_dir", "docs")


def _pages() -> set[str]:
    # folders starting with "_" hold the build's helpers (exclude_docs in mkdocs.yml), not pages
    docs = _docs_dir()
    return {
        path.relative_to(docs).as_posix()
        for path in docs.rglob("*.md")
        if not any(part.startswith("_") for part in path.relative_to(docs).parts)
    }


def test_every_page_is_in_the_nav():
    missing = sorted(_pages() - set(_nav_files(_config()["nav"])))
    assert not missing, f"pages in docs/ that mkdocs.yml's nav does not list: {missing}"


def test_every_nav_entry_is_a_page():
    nav = _nav_files(_config()["nav"])
    absent = [page for page in nav if not (_docs_dir() / page).is_file()]
    assert not absent, f"mkdocs.yml's nav names pages that docs/ does not have: {absent}"
    repeated = sorted({page for page in nav if nav.count(page) > 1})
    assert not repeated, f"mkdocs.yml's nav lists pages twice: {repeated}"


def test_the_loader_reads_material_tags():
    # the emoji options Material documents are !!python/name: tags, which yaml.safe_load refuses
    text = "a: !!python/name:material.extensions.emoji.twemoji\nb: !ENV [HOME, x]\nnav: [index.md]\n"
    assert yaml.load(text, Loader=_TolerantLoader)["nav"] == ["index.md"]
