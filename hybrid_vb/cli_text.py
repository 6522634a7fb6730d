"""A module docstring as a command's ``--help`` text: the reST markup of the API docs
(``:class:`~a.b.C```, ``:func:`f```, double backquotes) reduced to what a terminal shows."""

from __future__ import annotations

import re

_ROLE = re.compile(r":(?:class|func|meth|mod|attr|data|exc):`(~?)([^`]+)`")
_LITERAL = re.compile(r"``([^`]+)``")


def plain(doc: str | None) -> str:
    """``doc`` with reST roles as their target's name (``~`` keeps the last dotted part, as
    Sphinx shows it) and ``literal`` as plain text; "::" closing a paragraph becomes ":".
    Line breaks are kept (the parsers print their descriptions raw)."""
    if not doc:
        return ""

    def role(m: re.Match) -> str:
        return m.group(2).rsplit(".", 1)[-1] if m.group(1) else m.group(2)

    text = _ROLE.sub(role, doc)
    text = _LITERAL.sub(r"\1", text)
    return re.sub(r"::\n", ":\n", text)
