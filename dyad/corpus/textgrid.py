"""Validation of Praat TextGrid text files, line by line, before Praat reads them.

Praat is the reference reader of TextGrids (``dyad.corpus.annotations`` reads them through
``praat-parselmouth``), but it is lenient in ways that corrupt annotations silently, and its
error messages often point at the wrong line. Measured with parselmouth 0.4:

- ``intervals: size = 2`` above three intervals reads two and ignores the rest of the file;
- a tier whose ``xmax`` lies past the grid's ``xmax`` is accepted;
- ``xmin = abc`` is reported as "Wrong xmin 4 and xmax 3" (no line) or at a later line;
- ``xmin 0`` (no ``=``) is accepted.

:func:`scan_textgrid` walks the long ("ooTextFile" with ``key = value`` lines) and short
(values only) text formats and raises :class:`~dyad.corpus.errors.ParseError` naming the
line of the first value that is not what the format puts there: numbers where numbers
belong, counts that match the items that follow, tiers inside the grid, intervals in order
inside their tier, nothing after the last tier. It returns the line of every interval and
point, so an annotation that becomes an event can be traced to its line. Binary TextGrids
(``ooBinaryFile``) and the "chronological" format are not scanned (Praat's reading stands).

Examples:
    >>> grid = scan_textgrid(Path("d1.TextGrid"))  # doctest: +SKIP
    >>> grid.tiers[0].name, grid.tiers[0].items[1]  # doctest: +SKIP
    ('B_smile', (1.0, 2.0, 'smile', 21))
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from dyad.corpus.errors import ParseError

__all__ = ["ScannedGrid", "ScannedTier", "scan_textgrid"]

#: Slack for comparing bounds that Praat writes with 17 significant digits.
_EPS = 1e-9


@dataclass
class ScannedTier:
    """One tier of a scanned TextGrid.

    Args:
        name: tier name.
        interval: ``True`` for an IntervalTier, ``False`` for a TextTier (points).
        xmin, xmax: tier bounds (s).
        line: line of the tier's ``class`` value.
        items: ``(start, end, label, line)`` per interval or point (``start == end``), in
            file order; ``line`` is that of the item's first value.
    """

    name: str
    interval: bool
    xmin: float
    xmax: float
    line: int
    items: list[tuple[float, float, str, int]] = field(default_factory=list)


@dataclass
class ScannedGrid:
    """A scanned TextGrid: its bounds and tiers."""

    xmin: float
    xmax: float
    tiers: list[ScannedTier]
    long_format: bool


@dataclass(frozen=True, slots=True)
class _Token:
    text: str
    line: int
    quoted: bool


def _decode(raw: bytes) -> str:
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        return raw.decode("utf-16")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        return raw.decode("latin-1")  # Praat's other single-byte encoding; labels only


def _tokens(path: Path, text: str) -> list[_Token]:
    """Words and double-quoted strings (``""`` inside a string is a quote), with their lines.

    ``!`` outside a string starts a comment to the end of the line, as in Praat.
    """
    out: list[_Token] = []
    i, n, line = 0, len(text), 1
    while i < n:
        c = text[i]
        if c == "\n":
            line += 1
            i += 1
        elif c.isspace():
            i += 1
        elif c == "!":
            j = text.find("\n", i)
            i = n if j < 0 else j
        elif c == '"':
            start_line, j, buf = line, i + 1, []
            while True:
                k = text.find('"', j)
                if k < 0:
                    raise ParseError(path, start_line, "a closing double quote for the string opened here", text[i:i + 40])
                buf.append(text[j:k])
                if k + 1 < n and text[k + 1] == '"':
                    buf.append('"')
                    j = k + 2
                    continue
                break
            s = "".join(buf)
            line += text.count("\n", i, k + 1)
            out.append(_Token(s, start_line, True))
            i = k + 1
        else:
            j = i
            while j < n and not text[j].isspace() and text[j] != '"':
                j += 1
            out.append(_Token(text[i:j], line, False))
            i = j
    return out


class _Reader:
    """A cursor over the tokens that knows the two text formats."""

    def __init__(self, path: Path, tokens: list[_Token], long_format: bool) -> None:
        self.path, self.toks, self.long, self.pos = path, tokens, long_format, 0

    def _last_line(self) -> int:
        return self.toks[-1].line if self.toks else 1

    def _next(self, what: str) -> _Token:
        if self.pos >= len(self.toks):
            raise ParseError(self.path, self._last_line(), what, "the end of the file")
        tok = self.toks[self.pos]
        self.pos += 1
        return tok

    def _labelled(self, names: tuple[str, ...], what: str) -> _Token:
        """The value token of ``<label> = value`` (long format) or the next token (short)."""
        if not self.long:
            return self._next(what)
        first = None
        label: list[str] = []
        while True:
            tok = self._next(f"'{names[0]} = ...' ({what})")
            first = first or tok
            if not tok.quoted and tok.text == "=":
                break
            if tok.quoted or _is_number(tok.text):
                raise ParseError(self.path, tok.line, f"'{names[0]} = ' before {what}", " ".join(label + [tok.text]))
            label.append(tok.text)
        key = label[-1].rstrip(":?").lower() if label else ""
        if key not in names:
            raise ParseError(self.path, first.line, f"'{names[0]} = ...' ({what})", " ".join(label) + " =")
        return self._next(what)

    def number(self, names: tuple[str, ...], what: str) -> tuple[float, int]:
        tok = self._labelled(names, f"a number: {what}")
        if tok.quoted or not _is_number(tok.text):
            raise ParseError(self.path, tok.line, f"a number for {names[0]} ({what})", tok.text)
        return float(tok.text), tok.line

    def count(self, names: tuple[str, ...], what: str) -> tuple[int, int]:
        tok = self._labelled(names, f"a count: {what}")
        try:
            value = int(tok.text)
        except ValueError:
            value = -1
        if tok.quoted or value < 0:
            raise ParseError(self.path, tok.line, f"a non-negative integer for {names[0]} ({what})", tok.text)
        return value, tok.line

    def string(self, names: tuple[str, ...], what: str) -> tuple[str, int]:
        tok = self._labelled(names, f"a quoted string: {what}")
        if not tok.quoted:
            raise ParseError(self.path, tok.line, f'a quoted string for {names[0]} ({what})', tok.text)
        return tok.text, tok.line

    def flag(self) -> bool:
        """``tiers? <exists>`` (long) / ``<exists>`` (short): whether tiers follow."""
        while True:
            tok = self._next("'tiers? <exists>'")
            if not tok.quoted and tok.text.startswith("<"):
                if tok.text not in ("<exists>", "<absent>"):
                    raise ParseError(self.path, tok.line, "'<exists>' or '<absent>'", tok.text)
                return tok.text == "<exists>"
            if not self.long or tok.quoted or _is_number(tok.text):
                raise ParseError(self.path, tok.line, "'tiers? <exists>'", tok.text)

    def at_end(self) -> bool:
        return self.pos >= len(self.toks)

    def rest(self) -> _Token:
        return self.toks[self.pos]


def _is_number(text: str) -> bool:
    try:
        return math.isfinite(float(text))
    except ValueError:
        return False


def scan_textgrid(path: str | Path) -> ScannedGrid | None:
    """Validate a TextGrid text file and return its structure with line numbers.

    Args:
        path: the ``.TextGrid`` file.

    Returns:
        The :class:`ScannedGrid`, or ``None`` for formats that are not scanned (binary,
        chronological): Praat's own reading decides for those.

    Raises:
        ParseError: the first line whose value is not what the format expects, e.g.
            ``d1.TextGrid:16: expected a number for xmin (tier 1 'B_smile', interval 2 of 3), got 'abc'``.
    """
    p = Path(path)
    raw = p.read_bytes()
    if raw.lstrip().startswith(b"ooBinaryFile"):
        return None
    text = _decode(raw)
    if text.lstrip().startswith('"Praat chronological TextGrid'):
        return None
    toks = _tokens(p, text)
    # header: File type = "ooTextFile"  Object class = "TextGrid"
    strings = [t for t in toks[:8] if t.quoted]
    if len(strings) < 2 or strings[0].text not in ("ooTextFile", "ooTextFile short") or not strings[1].text.startswith("TextGrid"):
        got = " ".join(t.text for t in toks[:6])
        raise ParseError(p, toks[0].line if toks else 1, 'a Praat TextGrid header: File type = "ooTextFile", Object class = "TextGrid"', got)
    start = toks.index(strings[1]) + 1
    body = toks[start:]
    long_format = bool(body) and not body[0].quoted and body[0].text.lower() == "xmin"
    r = _Reader(p, body, long_format)
    gx0, _ = r.number(("xmin",), "start of the grid")
    gx1, gl = r.number(("xmax",), "end of the grid")
    if gx1 < gx0:
        raise ParseError(p, gl, f"the grid's xmax >= xmin ({gx0})", str(gx1))
    # `item []:` (long format) has no value: it is skipped as part of the first tier's label
    n_tiers = r.count(("size",), "number of tiers")[0] if r.flag() else 0
    tiers: list[ScannedTier] = []
    for k in range(1, n_tiers + 1):
        where = f"tier {k} of {n_tiers} (size = {n_tiers})"
        cls, cl = r.string(("class",), where)
        if cls not in ("IntervalTier", "TextTier"):
            raise ParseError(p, cl, f'class "IntervalTier" or "TextTier" ({where})', cls)
        name, _ = r.string(("name",), where)
        where = f"tier {k} {name!r}"
        tx0, t0l = r.number(("xmin",), where)
        tx1, t1l = r.number(("xmax",), where)
        if tx0 < gx0 - _EPS or tx1 > gx1 + _EPS:
            raise ParseError(p, t0l if tx0 < gx0 - _EPS else t1l, f"{where} inside the grid [{gx0}, {gx1}]", f"[{tx0}, {tx1}]")
        if tx1 < tx0:
            raise ParseError(p, t1l, f"{where}: xmax >= xmin ({tx0})", str(tx1))
        tier = ScannedTier(name, cls == "IntervalTier", tx0, tx1, cl)
        kind = "intervals" if tier.interval else "points"
        n_items, _ = r.count(("size",), f"{where}: number of {kind}")
        prev_end = tx0
        for j in range(1, n_items + 1):
            at = f"{where}, {kind[:-1]} {j} of {n_items} ({kind}: size = {n_items})"
            if tier.interval:
                a, al = r.number(("xmin",), at)
                b, bl = r.number(("xmax",), at)
                label, _ = r.string(("text",), at)
                if a < prev_end - _EPS:
                    raise ParseError(p, al, f"{at}: xmin >= the previous interval's xmax ({prev_end})", str(a))
                if b > tx1 + _EPS:
                    raise ParseError(p, bl, f"{at}: xmax <= the tier's xmax ({tx1})", str(b))
                if b < a:
                    raise ParseError(p, bl, f"{at}: xmax >= xmin ({a})", str(b))
                prev_end = b
                tier.items.append((a, b, label, al))
            else:
                t, tl = r.number(("number", "time"), at)
                label, _ = r.string(("mark",), at)
                if t < prev_end - _EPS or t > tx1 + _EPS:
                    raise ParseError(p, tl, f"{at}: a time in order inside the tier [{prev_end}, {tx1}]", str(t))
                prev_end = t
                tier.items.append((t, t, label, tl))
        tiers.append(tier)
    if not r.at_end():
        extra = r.rest()
        raise ParseError(p, extra.line, f"the end of the file after {n_tiers} tier(s) (size = {n_tiers}) "
                         "and the items each tier declares", extra.text)
    return ScannedGrid(gx0, gx1, tiers, long_format)
