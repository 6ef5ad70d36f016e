r"""Model text made safe for every place it goes: generated code, terminals, system names.

A model file is untrusted input: its ``[meta] name``, ``[meta] source`` and ``sources`` texts
are free text that reaches C comments, Python docstrings, JSON manifests, plot titles,
python-control system names and the terminal. Each destination has one function here; none of
them can produce text that ends the surrounding construct (``*/``, three quotes, a ``$`` of
matplotlib's mathtext, an escape sequence of the terminal). The exact text is kept where a
format escapes it fully (JSON manifest, ``repr`` constants of the exported Python).

Examples
--------
>>> c_comment_text('x */ #error boom /*')
'x *_/ #error boom /_*'
>>> docstring_text('say "hi" \\N')
'say <U+0022>hi<U+0022> <U+005C>N'
>>> system_name("Li et al. 2018 EHA v1.2")
'Li_et_al_2018_EHA_v1_2'
>>> identifier("eha_controller", "basename")
'eha_controller'
>>> print(markdown_text("<b>x</b> [a](b) compact_eha _y_"))
\<b\>x\</b\> \[a\](b) compact_eha \_y\_
"""

from __future__ import annotations

import re
import unicodedata

from .errors import ParameterError

#: Longest text that goes into one generated comment or docstring line [characters].
MAX_COMMENT_CHARS = 200
#: Longest identifier accepted for generated C (C99 guarantees 31 significant characters of an
#: external identifier; the longest function name adds 20 to the prefix, so stems stay short).
MAX_IDENTIFIER_CHARS = 31
_IDENTIFIER = re.compile(r"[A-Za-z][A-Za-z0-9_]*")
#: C99 keywords (an identifier must not be one).
_C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if "
    "inline int long register restrict return short signed sizeof static struct switch typedef "
    "union unsigned void volatile while _Bool _Complex _Imaginary".split())


def shorten(text: str, max_chars: int) -> str:
    """``text`` cut to at most ``max_chars`` characters, an ellipsis marking a cut."""
    text = str(text)
    return text if len(text) <= max_chars else text[: max(max_chars - 3, 0)] + "..."


def _ascii_escaped(text: str, extra: str = "") -> str:
    """Printable ASCII kept (except the characters in ``extra``); everything else ``<U+XXXX>``."""
    out = []
    for ch in unicodedata.normalize("NFC", str(text)):
        if " " <= ch <= "~" and ch not in extra:
            out.append(ch)
        else:
            out.append(f"<U+{ord(ch):04X}>")
    return "".join(out)


def c_comment_text(text: str, max_chars: int = MAX_COMMENT_CHARS) -> str:
    """``text`` for the inside of a C block comment: ASCII only, no ``*/``, ``/*``, trigraph
    (``??``) or backslash (a line splice)."""
    s = _ascii_escaped(shorten(text, max_chars), extra="\\")
    # Replace until stable: "*/*/" must not leave a terminator behind after one pass.
    prev = None
    while prev != s:
        prev = s
        s = s.replace("*/", "*_/").replace("/*", "/_*").replace("??", "?_?")
    return s


def docstring_text(text: str, max_chars: int = MAX_COMMENT_CHARS) -> str:
    """``text`` for the inside of a Python ``\"\"\"`` docstring: ASCII only, no quote or
    backslash (so no escape such as ``\\N`` and no end of the string)."""
    return _ascii_escaped(shorten(text, max_chars), extra='\\"')


def one_line(text: str, max_chars: int | None = None) -> str:
    """``text`` for a terminal or log line: control and format characters (newlines, escape
    sequences, bidirectional overrides) shown as ``\\xNN``/``\\uXXXX``; optionally shortened."""
    out = []
    for ch in str(text):
        if unicodedata.category(ch) in ("Cc", "Cf", "Zl", "Zp", "Cs"):
            out.append(f"\\x{ord(ch):02x}" if ord(ch) < 0x100 else f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    s = "".join(out)
    return s if max_chars is None else shorten(s, max_chars)


#: Markdown's inline syntax characters, each shown literally after a backslash (CommonMark
#: allows the escape before any ASCII punctuation): emphasis, code, links and images, HTML
#: and entities, table cells, strike-through, the ``$`` of GitHub's and pandoc's math; ``_``
#: inside a word is literal already (no emphasis), so ``compact_eha`` stays as written. Model
#: text never starts a line here, so line-start syntax (``#``, ``-``, ``1.``) needs no escape.
_MARKDOWN_SYNTAX = re.compile(r"([\\`*\[\]<>!|~$&]|(?<![A-Za-z0-9])_|_(?![A-Za-z0-9]))")


def markdown_text(text: str) -> str:
    """``text`` for running Markdown text (the study's report.md): every syntax character
    backslash-escaped, so that model text is shown as written and never becomes markup, a
    link, HTML or math (:meth:`eha_design.study.report.Report.html` undoes the escapes after
    HTML-escaping)."""
    return _MARKDOWN_SYNTAX.sub(r"\\\1", one_line(text))


def mathtext_safe(text: str) -> str:
    """``text`` for a matplotlib title or label: ``$`` escaped (no mathtext parsing)."""
    return one_line(text).replace("$", r"\$")


def system_name(text: str, prefix: str = "", max_chars: int = 64) -> str:
    """A python-control system name from free text: ASCII letters, digits and ``_`` only.

    python-control rejects names with ``.`` and reserves some characters; a model name is free
    text, so it is folded to ``[A-Za-z0-9_]`` (runs of anything else become one ``_``).
    """
    folded = unicodedata.normalize("NFKD", str(text)).encode("ascii", "ignore").decode()
    core = re.sub(r"[^A-Za-z0-9_]+", "_", folded).strip("_") or "model"
    return (prefix + core)[:max_chars]


def identifier(text: str, what: str) -> str:
    """``text`` if it is a safe C/Python identifier, else a ParameterError naming ``what``.

    Required: ``[A-Za-z][A-Za-z0-9_]*`` (no leading underscore: reserved in C at file scope),
    at most :data:`MAX_IDENTIFIER_CHARS` characters, not a C99 keyword.
    """
    if not isinstance(text, str) or not _IDENTIFIER.fullmatch(text):
        raise ParameterError(f"{what} must match [A-Za-z][A-Za-z0-9_]* (a C and Python "
                             f"identifier); received {one_line(repr(text), 80)}")
    if len(text) > MAX_IDENTIFIER_CHARS:
        raise ParameterError(f"{what} must have at most {MAX_IDENTIFIER_CHARS} characters; "
                             f"received {len(text)}")
    if text in _C_KEYWORDS:
        raise ParameterError(f"{what} must not be a C keyword; received {text!r}")
    return text


__all__ = ["MAX_COMMENT_CHARS", "MAX_IDENTIFIER_CHARS", "c_comment_text", "docstring_text",
           "identifier", "mathtext_safe", "one_line", "shorten", "system_name"]
