"""What a command line prints: a module docstring as its ``--help`` text (the reST markup of
the API docs, ``:class:`~a.b.C```, ``:func:`f```, double backquotes, reduced to what a terminal
shows), and :class:`ArgumentParser`, whose usage errors are one line like every other error."""

from __future__ import annotations

import argparse
import re

_ROLE = re.compile(r":(?:class|func|meth|mod|attr|data|exc):`(~?)([^`]+)`")
_LITERAL = re.compile(r"``([^`]+)``")
_STRONG = re.compile(r"\*\*([^*\n]+)\*\*")


def plain(doc: str | None) -> str:
    """``doc`` with reST roles as their target's name (``~`` keeps the last dotted part, as
    Sphinx shows it), ``literal`` and ``**strong**`` as plain text; "::" closing a paragraph
    becomes ":". Line breaks are kept (the parsers print their descriptions raw)."""
    if not doc:
        return ""

    def role(m: re.Match) -> str:
        return m.group(2).rsplit(".", 1)[-1] if m.group(1) else m.group(2)

    text = _ROLE.sub(role, doc)
    text = _LITERAL.sub(r"\1", text)
    text = _STRONG.sub(r"\1", text)
    return re.sub(r"::\n", ":\n", text)


class ArgumentParser(argparse.ArgumentParser):
    """:class:`argparse.ArgumentParser` whose usage errors (a non-integer ``--every``, a bad
    choice, a missing argument, ``parser.error(...)``) are the one line ``error: MESSAGE (PROG
    --help)`` on stderr and exit 2, as the commands' own errors
    (:func:`hybrid_vb.errors.run_cli`), instead of argparse's usage block before the message.
    Sub-commands' parsers (``add_subparsers``) are of this class too."""

    def error(self, message: str):
        message = " ".join(str(message).split())
        self.exit(2, f"error: {message} ({self.prog} --help)\n")
