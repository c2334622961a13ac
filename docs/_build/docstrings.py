"""Griffe extension for the docs build: docstrings written for Sphinx and doctest, shown as Markdown.

mkdocstrings renders docstrings as Markdown, so three habits of this code base would show badly:

* Sphinx roles (``:class:`~otter_gym.scenarios.Scenario```) would appear literally: they become
  code spans. No cross-reference is attempted: many targets (private helpers, numba kernels) are
  on no page, and an unresolved reference fails ``mkdocs build --strict``.
* A singular ``Example`` heading (numpydoc underline or Google ``Example:``) is no section to
  griffe, so the doctest under it would be flowed into one paragraph: it becomes ``Examples``.
* A doctest under a Markdown heading (the env's Gymnasium-style ``## Example``) is plain text to
  Markdown, where ``info["scenario"]["scenario"]`` even reads as a reference link: it is fenced.

The source stays as it is: pytest's --doctest-modules runs these examples.
"""

from __future__ import annotations

import re

import griffe

# :class:`~a.b.C` → `C` (the tilde is Sphinx's "last component only"); :func:`a.b.f` → `a.b.f`
_ROLE = re.compile(r":(?:class|func|meth|attr|data|mod|obj|exc|const):`(~?)([^`]+)`")
_NUMPY_EXAMPLE = re.compile(r"^(\s*)Example\n\1-{7,}$", re.MULTILINE)
_GOOGLE_EXAMPLE = re.compile(r"^(\s*)Example:$", re.MULTILINE)
_DASHES = re.compile(r"^\s*-{3,}\s*$")
_GOOGLE_HEADER = re.compile(r"^\s*([A-Z][a-z]+(?: [a-z]+)?):\s*$")


def _code(match: re.Match) -> str:
    short, target = match.group(1), match.group(2)
    return f"`{target.rsplit('.', 1)[-1] if short else target}`"


def _fence_loose_doctests(text: str) -> str:
    """Fence the doctest blocks that no ``Examples`` section holds (griffe renders those itself)."""
    lines = text.split("\n")
    out: list[str] = []
    in_examples = False
    i = 0
    while i < len(lines):
        line = lines[i]
        if i + 1 < len(lines) and line.strip() and _DASHES.match(lines[i + 1]):  # a numpydoc header
            in_examples = line.strip() == "Examples"
        elif line.lstrip().startswith("#") or _GOOGLE_HEADER.match(line):
            in_examples = line.strip() == "Examples:"
        if line.lstrip().startswith(">>>") and not in_examples:
            indent = line[: len(line) - len(line.lstrip())]
            end = i
            while end < len(lines) and lines[end].strip():  # a doctest block ends at a blank line
                end += 1
            out += [f"{indent}```pycon", *lines[i:end], f"{indent}```"]
            i = end
            continue
        out.append(line)
        i += 1
    return "\n".join(out)


class DocstringsAsMarkdown(griffe.Extension):
    def on_object(self, *, obj: griffe.Object, **kwargs) -> None:
        if obj.docstring is None:
            return
        text = _ROLE.sub(_code, obj.docstring.value)
        text = _NUMPY_EXAMPLE.sub(lambda m: f"{m.group(1)}Examples\n{m.group(1)}--------", text)
        text = _GOOGLE_EXAMPLE.sub(r"\1Examples:", text)
        obj.docstring.value = _fence_loose_doctests(text)
